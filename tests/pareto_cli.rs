//! Trade-off runs as a user meets them: `tune` of an objective with
//! `objectives`, its run directory, `pick`, `export --pick`, `fronts`, and
//! the promise that every front point, evaluated again, gives the metrics
//! stored for it.
//!
//! Every run uses a small objective (two 3-second scenarios, four searched
//! gains) and an explicit seed.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

#[path = "common/cli.rs"]
mod cli_support;

use cli_support::{f, path_str as s, quadtune, read_json, success, usage_error};

fn objective(controller: &str) -> Value {
    let first = if controller == "asmc" {
        json!({"path": "attitude.beta", "low": 0.001, "high": 10})
    } else {
        json!({"path": "attitude.alpha", "low": 0.05, "high": 1000})
    };
    json!({
        "name": format!("small-{controller}"),
        "controller": controller,
        "scenarios": [{"name": "nominal", "duration": 3}, {"name": "gusty", "duration": 3}],
        "objectives": [{"metric": "ise_pos"}, {"metric": "tv_att"}],
        "space": [
            first,
            {"path": "fpid.kp", "axes": ["x", "y"], "tie": true, "low": 0.5, "high": 50},
            {"path": "fpid.kd", "axes": ["x", "y"], "tie": true, "low": 0.3, "high": 40},
            {"path": "fpid.ku", "axes": ["x", "y"], "tie": true, "low": 1, "high": 100}
        ],
        "optimizer": {"budget": 120, "seed": 4},
        "validation": {"scenarios": [{"name": "gusty", "duration": 3}]}
    })
}

fn write_objective(dir: &Path, v: &Value) -> PathBuf {
    let p = dir.join(format!("{}.json", v["name"].as_str().unwrap()));
    std::fs::write(&p, serde_json::to_string_pretty(v).unwrap()).unwrap();
    p
}

fn tune(obj: &Path, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["tune", s(obj), "--out", s(out), "--json", "--quiet"];
    args.extend_from_slice(extra);
    let stdout = success(&quadtune(&args), "tune");
    serde_json::from_str(&stdout).expect("--json prints JSON")
}

#[test]
fn a_trade_off_run_leaves_its_front_and_the_knee_as_best_json() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_objective(tmp.path(), &objective("iasmc"));
    let run = tmp.path().join("run");
    let summary = tune(&obj, &run, &[]);
    assert_eq!(summary["optimizer"], "nsga2", "the default for objectives");
    assert_eq!(summary["evaluations"], 120);
    let front = &summary["front"];
    assert_eq!(front["metrics"], json!(["ise_pos", "tv_att"]));
    assert_eq!(front["reference_source"], json!(["start", "start"]));
    for name in [
        "pareto.json",
        "pareto.csv",
        "pareto.png",
        "hypervolume.png",
        "best.json",
    ] {
        assert!(run.join(name).is_file(), "{name}");
    }
    let pareto = read_json(&run.join("pareto.json"));
    let points = pareto["points"].as_array().unwrap();
    assert!(points.len() >= 3, "{}", points.len());
    assert_eq!(front["points"], points.len());
    // The reference is twice the start's objectives.
    for k in 0..2 {
        assert_eq!(f(&pareto["reference"][k]), 2.0 * f(&pareto["start"][k]));
    }
    // Non-dominated, sorted along the first objective.
    let obj_of = |p: &Value| (f(&p["objectives"][0]), f(&p["objectives"][1]));
    for w in points.windows(2) {
        let (a, b) = (obj_of(&w[0]), obj_of(&w[1]));
        assert!(a.0 <= b.0 && a.1 > b.1, "{a:?} then {b:?}");
    }
    // best.json holds the knee's gains, and its provenance says so.
    let best = read_json(&run.join("best.json"));
    let knee = &points[pareto["knee"].as_u64().unwrap() as usize];
    assert_eq!(best["fpid"], knee["gains"]["fpid"]);
    assert_eq!(best["attitude"], knee["gains"]["attitude"]);
    assert!(
        best["provenance"]["pick"]
            .as_str()
            .unwrap()
            .starts_with("knee of")
    );
    // history.csv: the objectives and a hypervolume that never falls.
    let history = std::fs::read_to_string(run.join("history.csv")).unwrap();
    let mut lines = history.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let n = header.len();
    assert_eq!(&header[n - 3..], ["ise_pos", "tv_att", "hypervolume"]);
    let hv: Vec<f64> = lines
        .map(|l| l.split(',').next_back().unwrap().parse().unwrap())
        .collect();
    assert_eq!(hv.len(), 120);
    assert!(hv.windows(2).all(|w| w[1] >= w[0]));
    assert_eq!(*hv.last().unwrap(), f(&pareto["hypervolume"]));
    assert!(f(&pareto["hypervolume"]) > 0.0);
    let csv = std::fs::read_to_string(run.join("pareto.csv")).unwrap();
    assert_eq!(csv.lines().count(), points.len() + 1);
}

#[test]
fn every_front_point_evaluated_again_gives_its_stored_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_objective(tmp.path(), &objective("iasmc"));
    let run = tmp.path().join("run");
    tune(&obj, &run, &["--no-plots", "--budget", "60"]);
    let pareto = read_json(&run.join("pareto.json"));
    for (i, p) in pareto["points"].as_array().unwrap().iter().enumerate() {
        let gains = tmp.path().join(format!("p{i}.json"));
        success(
            &quadtune(&[
                "pick",
                s(&run),
                "--index",
                &i.to_string(),
                "--out",
                s(&gains),
            ]),
            "pick",
        );
        let eval: Value = serde_json::from_str(&success(
            &quadtune(&["evaluate", s(&obj), "--gains", s(&gains)]),
            "evaluate",
        ))
        .unwrap();
        let stored = p["scenarios"].as_array().unwrap();
        let again = eval["scenarios"].as_array().unwrap();
        assert_eq!(stored.len(), again.len());
        for (a, b) in stored.iter().zip(again) {
            assert_eq!(a["result"]["metrics"], b["result"]["metrics"], "point {i}");
        }
    }
}

#[test]
fn the_same_seed_gives_the_same_front_at_any_thread_count() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_objective(tmp.path(), &objective("iasmc"));
    for opt in ["nsga2", "sms-emoa", "random"] {
        let (a, b) = (
            tmp.path().join(format!("{opt}1")),
            tmp.path().join(format!("{opt}2")),
        );
        let common = ["--no-plots", "--budget", "48", "--optimizer", opt];
        let mut one = common.to_vec();
        one.extend(["--threads", "1"]);
        let mut two = common.to_vec();
        two.extend(["--threads", "2"]);
        tune(&obj, &a, &one);
        tune(&obj, &b, &two);
        for name in ["pareto.json", "history.csv", "best.json"] {
            assert_eq!(
                std::fs::read(a.join(name)).unwrap(),
                std::fs::read(b.join(name)).unwrap(),
                "{opt}: {name}"
            );
        }
    }
}

#[test]
fn pick_rules_and_a_where_no_point_satisfies() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_objective(tmp.path(), &objective("iasmc"));
    let run = tmp.path().join("run");
    tune(&obj, &run, &["--no-plots", "--budget", "60"]);
    let pareto = read_json(&run.join("pareto.json"));
    let points = pareto["points"].as_array().unwrap();
    let pick = |args: &[&str]| -> Value {
        let mut all = vec!["pick", s(&run)];
        all.extend_from_slice(args);
        serde_json::from_str(&success(&quadtune(&all), "pick")).unwrap()
    };
    let same = |g: &Value, i: usize| g["fpid"] == points[i]["gains"]["fpid"];
    let knee = pareto["knee"].as_u64().unwrap() as usize;
    assert!(same(&pick(&["--knee"]), knee));
    // Least ise_pos: the first point (sorted by it); least tv_att: the last.
    assert!(same(&pick(&["--min", "ise_pos"]), 0));
    assert!(same(&pick(&["--min", "tv_att"]), points.len() - 1));
    // A condition: the least ise_pos among points with tv_att at most the
    // median point's.
    let mid = points.len() / 2;
    let limit = f(&points[mid]["objectives"][1]);
    let g = pick(&["--min", "ise_pos", "--where", &format!("tv_att<={limit:e}")]);
    assert!(same(&g, mid), "{g}");
    assert!(
        g["provenance"]["pick"]
            .as_str()
            .unwrap()
            .contains("where tv_att<=")
    );
    let o = quadtune(&[
        "pick",
        s(&run),
        "--min",
        "ise_pos",
        "--where",
        "tv_att<=1e-9",
    ]);
    let err = usage_error(&o, "unsatisfiable --where");
    assert!(
        err.contains("--where \"tv_att<=0.000000001\"") || err.contains("tv_att<="),
        "{err}"
    );
    assert!(err.contains("no point of the front satisfies it"), "{err}");
    let err = usage_error(
        &quadtune(&["pick", s(&run), "--index", "999"]),
        "index past the front",
    );
    assert!(err.contains("index"), "{err}");
    let err = usage_error(
        &quadtune(&["pick", s(&run), "--min", "speed"]),
        "unknown metric",
    );
    assert!(err.contains("ise_pos"), "{err}");
    let err = usage_error(
        &quadtune(&["pick", s(&run), "--min", "ise_pos", "--where", "tv_att=3"]),
        "bad condition",
    );
    assert!(err.contains("METRIC<=VALUE"), "{err}");
    for rule in [&["--knee"][..], &["--index", "0"]] {
        let mut args = vec!["pick", s(&run)];
        args.extend_from_slice(rule);
        args.extend_from_slice(&["--where", "tv_att<=1"]);
        let err = usage_error(&quadtune(&args), "--where without --min");
        assert!(err.contains("--where") && err.contains("--min"), "{err}");
    }
    // export --pick: the picked point, with its objectives in the provenance.
    let out = success(
        &quadtune(&[
            "export",
            s(&run),
            "--pick",
            "min:tv_att",
            "--format",
            "json",
        ]),
        "export --pick",
    );
    let v: Value = serde_json::from_str(&out).unwrap();
    assert!(same(&v, points.len() - 1));
    let line = v["provenance"]["pick"].as_str().unwrap();
    assert!(
        line.starts_with("min tv_att of") && line.contains("ise_pos="),
        "{line}"
    );
    let err = usage_error(
        &quadtune(&["export", s(&run), "--pick", "best", "--format", "json"]),
        "bad --pick",
    );
    assert!(err.contains("knee, index:N or min:METRIC"), "{err}");

    // A damaged pareto.json is named, field and all, by every command that
    // reads it; none indexes past it or exports what it holds.
    let damaged = |name: &str, edit: &dyn Fn(&mut Value)| {
        let dir = tmp.path().join(name);
        std::fs::create_dir(&dir).unwrap();
        for f in ["objective.json", "best.json"] {
            std::fs::copy(run.join(f), dir.join(f)).unwrap();
        }
        let mut p = pareto.clone();
        edit(&mut p);
        std::fs::write(dir.join("pareto.json"), p.to_string()).unwrap();
        dir
    };
    let cases: Vec<(PathBuf, &str)> = vec![
        (damaged("knee", &|p| p["knee"] = json!(99)), "knee: is 99"),
        (
            damaged("objectives", &|p| {
                p["points"][0]["objectives"] = json!([1.0])
            }),
            "points[0].objectives",
        ),
        (
            damaged("reference", &|p| p["reference"] = json!([1.0])),
            "reference",
        ),
        (
            damaged("gains", &|p| {
                p["points"][0]["gains"]["fpid"]["kp"] = json!([-1, -1, -1])
            }),
            "points[0].gains.fpid.kp[0]",
        ),
    ];
    for (dir, field) in &cases {
        let commands: [Vec<&str>; 3] = [
            vec!["pick", s(dir), "--index", "0"],
            vec!["export", s(dir), "--pick", "knee", "--format", "c"],
            vec!["fronts", s(dir), s(&run)],
        ];
        for args in commands {
            let err = usage_error(&quadtune(&args), field);
            assert!(
                err.contains("pareto.json") && err.contains(field),
                "{args:?}: {err}"
            );
        }
    }
}

#[test]
fn fronts_compares_two_small_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("iasmc"), tmp.path().join("asmc"));
    tune(
        &write_objective(tmp.path(), &objective("iasmc")),
        &a,
        &["--no-plots", "--budget", "60"],
    );
    tune(
        &write_objective(tmp.path(), &objective("asmc")),
        &b,
        &["--no-plots", "--budget", "60"],
    );
    let fig = tmp.path().join("fronts.png");
    let out = success(
        &quadtune(&["fronts", s(&a), s(&b), "--out", s(&fig), "--json"]),
        "fronts",
    );
    let c: Value = serde_json::from_str(&out).unwrap();
    assert!(std::fs::read(&fig).unwrap().starts_with(b"\x89PNG"));
    let (pa, pb) = (
        read_json(&a.join("pareto.json")),
        read_json(&b.join("pareto.json")),
    );
    for k in 0..2 {
        assert_eq!(
            f(&c["reference"][k]),
            f(&pa["reference"][k]).max(f(&pb["reference"][k]))
        );
    }
    let fronts = c["fronts"].as_array().unwrap();
    assert_eq!(fronts.len(), 2);
    assert_eq!(fronts[0]["controller"], "iasmc");
    assert_eq!(fronts[1]["controller"], "asmc");
    // Shares by hand: a point of A is dominated when some point of B is no
    // worse in both and better in one.
    let pts = |p: &Value| -> Vec<(f64, f64)> {
        p["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|q| (f(&q["objectives"][0]), f(&q["objectives"][1])))
            .collect()
    };
    let (xa, xb) = (pts(&pa), pts(&pb));
    let share = |x: &[(f64, f64)], y: &[(f64, f64)]| {
        x.iter()
            .filter(|p| {
                y.iter()
                    .any(|q| q.0 <= p.0 && q.1 <= p.1 && (q.0 < p.0 || q.1 < p.1))
            })
            .count() as f64
            / x.len() as f64
    };
    assert_eq!(f(&fronts[0]["dominated_by"][1]), share(&xa, &xb));
    assert_eq!(f(&fronts[1]["dominated_by"][0]), share(&xb, &xa));
    assert_eq!(f(&fronts[0]["dominated_by"][0]), 0.0);
    let table = success(&quadtune(&["fronts", s(&a), s(&b)]), "fronts table");
    assert!(
        table.contains("| iasmc | iasmc |") && table.contains("dominated by asmc"),
        "{table}"
    );
    // A single-cost run has no front.
    let err = usage_error(&quadtune(&["fronts", s(&a), s(tmp.path())]), "not a run");
    assert!(err.contains("not a trade-off run"), "{err}");
    let txt = tmp.path().join("overlay.txt");
    let err = usage_error(
        &quadtune(&["fronts", s(&a), s(&b), "--out", s(&txt)]),
        "not a PNG",
    );
    assert!(err.contains("--out") && err.contains(".png"), "{err}");
    assert!(!txt.exists());
}

#[test]
fn bad_objectives_sections_name_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: Vec<(Value, &str)> = vec![
        (json!([{"metric": "ise_pos"}]), "objectives"),
        (
            json!([{"metric": "ise_pos"}, {"metric": "speed"}]),
            "objectives[1].metric",
        ),
        (
            json!([{"metric": "ise_pos"}, {"metric": "tv_att", "reference": -1}]),
            "objectives[1].reference",
        ),
        (
            json!([{"metric": "ise_pos", "combine": "cvar"}, {"metric": "tv_att"}]),
            "objectives[0].alpha",
        ),
        (
            json!([{"metric": "ise_pos"}, {"metric": "ise_pos"}]),
            "objectives[1].metric",
        ),
    ];
    for (objectives, field) in cases {
        let mut v = objective("iasmc");
        v["objectives"] = objectives;
        let p = write_objective(tmp.path(), &v);
        let err = usage_error(&quadtune(&["evaluate", s(&p), "--gains", s(&p)]), field);
        assert!(err.contains(&format!("{field}:")), "{field}: {err}");
    }
    let mut v = objective("iasmc");
    v["optimizer"]["name"] = "cmaes".into();
    let p = write_objective(tmp.path(), &v);
    let err = usage_error(&quadtune(&["tune", s(&p), "--quiet"]), "cmaes");
    assert!(err.contains("optimizer.name"), "{err}");
    let v = objective("iasmc");
    let p = write_objective(tmp.path(), &v);
    let out = tmp.path().join("never");
    let err = usage_error(
        &quadtune(&[
            "tune",
            s(&p),
            "--optimizer",
            "de",
            "--out",
            s(&out),
            "--quiet",
        ]),
        "--optimizer de",
    );
    assert!(err.contains("nsga2"), "{err}");
    let mut v = objective("iasmc");
    v["early_stop"] = true.into();
    let p = write_objective(tmp.path(), &v);
    let err = usage_error(&quadtune(&["tune", s(&p), "--quiet"]), "early_stop");
    assert!(err.contains("early_stop"), "{err}");
}
