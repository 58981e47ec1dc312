//! `quadtune tune`, `quadtune evaluate` and `quadtune export` as a user (or
//! an external optimiser) meets them: run directories, determinism,
//! improvement, cancellation, early stopping, exports and bad input.
//!
//! Every run uses a small objective written to a temp dir (two or three
//! 3-second scenarios, five searched gains, a deliberately detuned start) and
//! an explicit seed, so the whole file runs in seconds in release.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

#[path = "common/cli.rs"]
mod cli_support;

use cli_support::{
    BIN, assert_usage_error, f, path_str, quadtune, quadtune_env, quadtune_stdin,
    quadtune_stdin_bytes, read_json, stderr, success, write_json,
};

const OPTIMIZERS: [&str; 6] = ["cmaes", "nelder-mead", "pso", "sa", "de", "random"];
const FORMATS: [&str; 8] = [
    "json", "toml", "yaml", "c", "rust", "matlab", "markdown", "csv",
];
const DURATION: f64 = 3.0;

// ---------------------------------------------------------------- helpers

/// The detuned starting point: sluggish x/y position loops (kp, kd far below
/// the paper's 5 and 4) so that every optimiser has room to improve.
fn start_gains() -> Value {
    json!({
        "fpid": {"kp": [0.7, 0.7, 10.0], "kd": [0.4, 0.4, 3.0]},
        "attitude": {"eps": [0.005, 0.01, 0.02]}
    })
}

/// The small objective: nominal + gusty for 3 s each, five searched gains
/// (four log-scaled, one linear), mean cost.
fn small_objective() -> Value {
    json!({
        "name": "small",
        "description": "tune_cli test objective",
        "controller": "iasmc",
        "scenarios": [
            {"name": "nominal", "duration": DURATION},
            {"name": "gusty", "duration": DURATION}
        ],
        "combine": "mean",
        "space": [
            {"path": "fpid.kp", "axes": ["x", "y"], "low": 0.5, "high": 50, "scale": "log"},
            {"path": "fpid.kd", "axes": ["x", "y"], "low": 0.3, "high": 40, "scale": "log"},
            {"path": "attitude.eps", "axes": ["phi"], "low": 0.001, "high": 0.5, "scale": "linear"}
        ],
        "start": start_gains(),
        "optimizer": {"name": "cmaes", "budget": 50, "seed": 1},
        // A short held-out set of its own: the built-in stress set flies
        // 32 flights of 40 s, too long for tests that tune many times.
        "validation": {"seed": 1, "scenarios": [{"name": "gusty", "duration": DURATION, "draws": 2, "inertia_scale": [{"uniform": [0.9, 1.1]}, 1, 1]}]}
    })
}

/// Runs `tune OBJ --out OUT --json --quiet --no-plots EXTRA...` and returns
/// the printed object. Only the tests that look at figures draw them.
fn tune_env(objective: &Path, out: &Path, extra: &[&str], env: &[(&str, &str)]) -> Value {
    let mut args = vec!["--no-plots"];
    args.extend_from_slice(extra);
    tune_plotted_env(objective, out, &args, env)
}

/// Runs `tune OBJ --out OUT --json --quiet EXTRA...`, figures included.
fn tune_plotted_env(objective: &Path, out: &Path, extra: &[&str], env: &[(&str, &str)]) -> Value {
    let mut args = vec![
        "tune",
        path_str(objective),
        "--out",
        path_str(out),
        "--json",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let o = quadtune_env(&args, env);
    let text = success(&o, &format!("{args:?}"));
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{args:?}: not one JSON object ({e}): {text}"))
}

fn tune(objective: &Path, out: &Path, extra: &[&str]) -> Value {
    tune_env(objective, out, extra, &[])
}

/// `history.csv`: the header and the rows, an empty cell as `None`.
struct History {
    header: Vec<String>,
    rows: Vec<Vec<Option<f64>>>,
    /// Each row's CMA-ES run and why it began (the trailing `restart` and
    /// `restart_reason` columns of a single-objective run).
    restarts: Vec<(usize, String)>,
    /// Whether each row was a model's proposal (the `proposal` column).
    proposals: Vec<bool>,
}

impl History {
    fn read(dir: &Path) -> Self {
        let text = std::fs::read_to_string(dir.join("history.csv")).expect("history.csv");
        let mut lines = text.lines();
        let mut header: Vec<String> = lines
            .next()
            .expect("history header")
            .split(',')
            .map(str::to_owned)
            .collect();
        let numeric = header
            .iter()
            .position(|h| h == "restart")
            .unwrap_or(header.len());
        if numeric < header.len() {
            assert_eq!(
                &header[numeric..],
                ["restart", "restart_reason", "proposal"]
            );
        }
        let width = header.len();
        header.truncate(numeric);
        let mut restarts = Vec::new();
        let mut proposals = Vec::new();
        let rows: Vec<Vec<Option<f64>>> = lines
            .map(|l| {
                let cells: Vec<&str> = l.split(',').collect();
                assert_eq!(cells.len(), width, "row {l:?}");
                if numeric < width {
                    let index = cells[numeric].parse().expect("restart index");
                    restarts.push((index, cells[numeric + 1].to_owned()));
                    proposals.push(match cells[numeric + 2] {
                        "0" => false,
                        "1" => true,
                        other => panic!("proposal {other:?}: 0 or 1"),
                    });
                }
                cells[..numeric]
                    .iter()
                    .map(|c| {
                        (!c.is_empty())
                            .then(|| c.parse().unwrap_or_else(|e| panic!("cell {c:?}: {e}")))
                    })
                    .collect()
            })
            .collect();
        Self {
            header,
            rows,
            restarts,
            proposals,
        }
    }

    fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    fn cost(&self, row: usize) -> f64 {
        self.rows[row][self.col("cost")].expect("cost is never empty")
    }

    /// The per-scenario costs of a row (columns 2 .. 2 + n).
    fn parts(&self, row: usize, n: usize) -> &[Option<f64>] {
        &self.rows[row][2..2 + n]
    }

    fn min_cost(&self) -> f64 {
        (0..self.rows.len())
            .map(|i| self.cost(i))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Splits a history label such as `fpid.kp[x]` into (section, name, axis index).
fn parse_label(label: &str) -> (String, String, usize) {
    let (path, axis) = label
        .trim_end_matches(']')
        .split_once('[')
        .expect("label has an axis");
    let (section, name) = path.split_once('.').unwrap();
    let axes: [&str; 3] = match (section, name) {
        ("fpid", "fou") => ["N", "Z", "P"],
        ("fpid", _) => ["x", "y", "z"],
        _ => ["phi", "theta", "psi"],
    };
    let k = axes.iter().position(|a| *a == axis).expect("known axis");
    (section.into(), name.into(), k)
}

/// The gains a history row evaluated: the start with the searched values set.
fn gains_of_row(h: &History, row: usize, first_param: usize) -> Value {
    let mut g = start_gains();
    for c in first_param..h.header.len() {
        let (section, name, axis) = parse_label(&h.header[c]);
        g[&section][&name][axis] = json!(h.rows[row][c].expect("parameter cell"));
    }
    g
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

/// The gains part of a gains file (drops `provenance`).
fn gains_only(v: &Value) -> Value {
    let mut v = v.clone();
    v.as_object_mut().unwrap().remove("provenance");
    v
}

/// `simulate --scenario S --duration D --gains FILE`: the scenario's cost.
fn simulate_cost(scenario: &str, gains: &Path) -> f64 {
    let d = DURATION.to_string();
    let o = quadtune(&[
        "simulate",
        "--scenario",
        scenario,
        "--controller",
        "iasmc",
        "--duration",
        &d,
        "--gains",
        path_str(gains),
    ]);
    let v: Value = serde_json::from_str(&success(&o, "simulate --gains")).unwrap();
    f(&v["cost"])
}

fn is_png(p: &Path) -> bool {
    std::fs::read(p).is_ok_and(|b| b.len() > 100 && b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

// ------------------------------------------------------------------ tune

#[test]
fn tune_json_and_run_directory_hold_what_was_promised() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let dir = tmp.path().join("run");
    let budget = 40;
    let args = ["--budget", "40", "--seed", "7", "--optimizer", "cmaes"];
    let s = tune_plotted_env(&obj, &dir, &args, &[]);

    // The printed object.
    for key in [
        "best_cost",
        "baseline_cost",
        "evaluations",
        "optimizer",
        "seed",
        "gains",
        "run_dir",
    ] {
        assert!(s.get(key).is_some(), "--json lacks {key}: {s}");
    }
    assert_eq!(s["optimizer"], "cmaes");
    assert_eq!(s["seed"], 7);
    assert_eq!(s["evaluations"], budget);
    assert_eq!(s["stop"], "budget exhausted");
    assert_eq!(Path::new(s["run_dir"].as_str().unwrap()), dir);
    let (best, baseline) = (f(&s["best_cost"]), f(&s["baseline_cost"]));
    assert!(
        best.is_finite() && best > 0.0 && best <= baseline,
        "{best} vs {baseline}"
    );

    // The run directory.
    for file in [
        "objective.json",
        "history.csv",
        "best.json",
        "summary.json",
        "result.json",
        "report.md",
    ] {
        assert!(dir.join(file).is_file(), "missing {file}");
    }
    assert!(is_png(&dir.join("convergence.png")), "convergence.png");
    for scenario in ["nominal", "gusty"] {
        let plots: Vec<PathBuf> = std::fs::read_dir(dir.join("plots").join(scenario))
            .unwrap_or_else(|e| panic!("plots/{scenario}: {e}"))
            .map(|e| e.unwrap().path())
            .collect();
        assert!(!plots.is_empty(), "plots/{scenario} is empty");
        for p in &plots {
            assert!(is_png(p), "{} is not a PNG", p.display());
        }
    }
    let summary = read_json(&dir.join("summary.json"));
    assert_eq!(summary, s, "summary.json differs from the --json output");

    // --no-plots: no figure, and every data file the same to the byte.
    let bare = tmp.path().join("bare");
    tune(&obj, &bare, &args);
    assert!(!bare.join("convergence.png").exists(), "--no-plots drew");
    assert!(!bare.join("plots").exists(), "--no-plots drew plots/");
    for file in ["objective.json", "history.csv", "best.json", "report.md"] {
        assert_eq!(
            std::fs::read(dir.join(file)).unwrap(),
            std::fs::read(bare.join(file)).unwrap(),
            "{file} differs with --no-plots"
        );
    }

    let resolved = read_json(&dir.join("objective.json"));
    assert_eq!(resolved["name"], "small");
    assert_eq!(resolved["scenarios"].as_array().unwrap().len(), 2);

    // history.csv: header, one row per evaluation, numbered 0..N.
    let h = History::read(&dir);
    assert_eq!(
        h.header,
        [
            "index",
            "cost",
            "cost_nominal",
            "cost_gusty",
            "fpid.kp[x]",
            "fpid.kp[y]",
            "fpid.kd[x]",
            "fpid.kd[y]",
            "attitude.eps[phi]"
        ]
    );
    assert_eq!(h.rows.len(), budget);
    for (i, row) in h.rows.iter().enumerate() {
        assert_eq!(row[0], Some(i as f64), "index column");
    }
    assert_eq!(
        h.min_cost(),
        best,
        "best_cost is the best evaluation in the history"
    );

    // best.json: the printed gains, the best row's values, the start elsewhere.
    let best_file = read_json(&dir.join("best.json"));
    assert_eq!(gains_only(&best_file), s["gains"]);
    assert_eq!(best_file["provenance"]["objective"], "small");
    assert_eq!(best_file["provenance"]["seed"], 7);
    let best_row = (0..h.rows.len()).find(|&i| h.cost(i) == best).unwrap();
    for c in 4..h.header.len() {
        let (section, name, axis) = parse_label(&h.header[c]);
        assert_eq!(
            f(&s["gains"][&section][&name][axis]),
            h.rows[best_row][c].unwrap(),
            "best.json {} vs the best history row",
            h.header[c]
        );
    }
    assert_eq!(
        s["gains"]["fpid"]["kp"][2], 10.0,
        "unsearched axis keeps the start"
    );
    assert_eq!(
        s["gains"]["fpid"]["ki"],
        json!([1.0, 1.0, 5.0]),
        "unsearched gain keeps the start"
    );

    // result.json agrees with the summary, and `simulate --gains best.json`
    // reproduces each scenario's tuned cost exactly.
    let result = read_json(&dir.join("result.json"));
    assert_eq!(f(&result["best_cost"]), best);
    assert_eq!(f(&result["baseline_cost"]), baseline);
    let scenarios = result["scenarios"].as_array().unwrap();
    assert_eq!(scenarios.len(), 2);
    let mut mean = 0.0;
    for (sc, name) in scenarios.iter().zip(["nominal", "gusty"]) {
        assert_eq!(sc["name"], name);
        let after = f(&sc["after"]["cost"]);
        mean += after / 2.0;
        assert_eq!(
            simulate_cost(name, &dir.join("best.json")),
            after,
            "simulate --gains best.json on {name}"
        );
        // The start's cost in result.json is the start's simulated cost.
        let start = write_json(tmp.path(), "start.json", &start_gains());
        assert_eq!(
            simulate_cost(name, &start),
            f(&sc["before"]["cost"]),
            "{name} before"
        );
    }
    assert!(
        close(mean, best, 1e-12),
        "mean of scenario costs {mean} vs best {best}"
    );

    // report.md names the objective and shows both costs; the start column
    // is the objective's start (detuned here), not called the paper's.
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("small"), "{report}");
    assert!(
        report.contains("| Gain | Axis | Start | Tuned | Change |"),
        "{report}"
    );
    assert!(!report.contains("Baseline"), "{report}");
    assert!(
        report.contains("nominal") && report.contains("gusty"),
        "{report}"
    );
}

/// An objective file may pin CMA-ES's strategy: the run uses it (the
/// same as asking for it on the command line), `--cmaes-strategy`
/// overrides it, and another optimiser drops it.
#[test]
fn an_objective_pins_its_cmaes_strategy() {
    let tmp = tempfile::tempdir().unwrap();
    let mut pinned = small_objective();
    pinned["optimizer"]["cmaes_strategy"] = "tutorial".into();
    let pinned = write_json(tmp.path(), "pinned.json", &pinned);
    let plain = write_json(tmp.path(), "plain.json", &small_objective());
    let run = |obj: &Path, out: &str, extra: &[&str]| {
        let out = tmp.path().join(out);
        let mut args = vec!["--budget", "30", "--seed", "2"];
        args.extend_from_slice(extra);
        let summary = tune(obj, &out, &args);
        (summary, std::fs::read(out.join("history.csv")).unwrap())
    };
    let (from_file, h_file) = run(&pinned, "file", &[]);
    let (from_flag, h_flag) = run(&plain, "flag", &["--cmaes-strategy", "tutorial"]);
    let (default, h_default) = run(&plain, "default", &[]);
    let default_name = quadtune::optim::Cmaes::DEFAULT_STRATEGY.to_string();
    let (overridden, h_over) = run(&pinned, "over", &["--cmaes-strategy", &default_name]);
    assert_eq!(from_file["cmaes_strategy"], "tutorial");
    assert_eq!(h_file, h_flag, "the pinned strategy is the flag's");
    assert_eq!(default["cmaes_strategy"], default_name.as_str());
    assert_eq!(overridden["cmaes_strategy"], default_name.as_str());
    assert_eq!(h_over, h_default);
    assert_ne!(h_file, h_default);
    assert_eq!(from_flag["best_cost"], from_file["best_cost"]);
    let (de, _) = run(&pinned, "de", &["--optimizer", "de"]);
    assert_eq!(de["optimizer"], "de");
    assert!(de.get("cmaes_strategy").is_none(), "{de}");
}

/// The default strategy's proposals are marked in `history.csv`: none
/// until the archive supports the full quadratic model, then the last
/// candidate of every generation (λ = 8 in five dimensions); `report.md`
/// counts them. `dd` has none, and its report does not mention them.
#[test]
fn model_proposals_are_marked_in_the_history_and_counted_in_the_report() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let run = |name: &str, extra: &[&str]| {
        let out = tmp.path().join(name);
        let mut args = vec![
            "--optimizer",
            "cmaes-no-restart",
            "--budget",
            "150",
            "--seed",
            "1",
        ];
        args.extend_from_slice(extra);
        tune(&obj, &out, &args);
        let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
        (History::read(&out), report)
    };
    let (h, report) = run("model", &[]);
    assert_eq!(h.proposals.len(), h.rows.len());
    let marked: Vec<usize> = (0..h.proposals.len()).filter(|&i| h.proposals[i]).collect();
    let lambda = 8;
    assert!(marked.len() >= 5, "proposals at {marked:?}");
    assert!(
        marked[0] > 3 * lambda,
        "the full model needs an archive first: {marked:?}"
    );
    assert!(
        marked.iter().all(|i| i % lambda == 0),
        "each its generation's last: {marked:?}"
    );
    assert!(
        marked.windows(2).all(|w| w[1] - w[0] == lambda),
        "{marked:?}"
    );
    // Those that lowered the best cost so far, among complete evaluations
    // (a raced loser's cost is only a lower bound, its other parts empty).
    let (cost, parts) = (h.col("cost"), [h.col("cost_nominal"), h.col("cost_gusty")]);
    let mut best = f64::INFINITY;
    let mut lowered = 0;
    for (i, row) in h.rows.iter().enumerate() {
        let c = row[cost].expect("cost");
        if parts.iter().all(|&p| row[p].is_some()) && c < best {
            best = c;
            lowered += usize::from(h.proposals[i]);
        }
    }
    let count = format!(
        "Of the evaluations, {} were the model's proposals (`proposal` in `history.csv`); \
         {lowered} of them lowered the best cost so far.",
        marked.len()
    );
    assert!(report.contains(&count), "{count} in {report}");
    let (h, report) = run("dd", &["--cmaes-strategy", "dd"]);
    assert!(h.proposals.iter().all(|p| !p));
    assert!(!report.contains("proposals"), "{report}");
}

#[test]
fn a_warm_start_continues_from_the_earlier_run_and_a_changed_space_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let first = tmp.path().join("first");
    let a = tune(
        &obj,
        &first,
        &[
            "--optimizer",
            "cmaes-no-restart",
            "--budget",
            "60",
            "--seed",
            "1",
        ],
    );
    let state = read_json(&first.join("optimizer-state.json"));
    assert_eq!(state["version"], 1);
    assert_eq!(state["optimizer"], "cmaes-no-restart");
    let label = state["space"][0]["label"].as_str().unwrap().to_owned();
    assert!(label.starts_with("fpid.kp["), "{label}");
    assert_eq!(state["space"][4]["scale"], "linear");
    let n = state["best_x"].as_array().unwrap().len();
    assert_eq!(n, 5);
    assert_eq!(state["cmaes"]["cov"].as_array().unwrap().len(), n);
    assert!(f(&state["cmaes"]["sigma"]) > 0.0);
    // The warm run evaluates the earlier best first and cannot end worse.
    let second = tmp.path().join("second");
    let warm = path_str(&first);
    let b = tune(
        &obj,
        &second,
        &["--budget", "30", "--seed", "2", "--warm-start", warm],
    );
    let h = History::read(&second);
    // Too short for a restart: every row is of the first CMA-ES run.
    assert_eq!(h.restarts.len(), h.rows.len());
    assert!(h.restarts.iter().all(|(i, r)| *i == 0 && r.is_empty()));
    assert!(
        close(h.cost(0), f(&a["best_cost"]), 1e-12),
        "{} vs {}",
        h.cost(0),
        a["best_cost"]
    );
    assert!(f(&b["best_cost"]) <= f(&a["best_cost"]));
    let best_a = read_json(&first.join("best.json"));
    let k = h.col(&label);
    assert!(close(
        h.rows[0][k].unwrap(),
        f(&best_a["fpid"]["kp"][0]),
        1e-12
    ));
    // Another search space: one line, exit 2, naming the dimension.
    let mut other = small_objective();
    other["space"][0]["high"] = json!(60);
    let other = write_json(tmp.path(), "other.json", &other);
    let out = tmp.path().join("refused");
    let args = [
        "tune",
        path_str(&other),
        "--out",
        path_str(&out),
        "--quiet",
        "--warm-start",
        warm,
    ];
    assert_rejected(
        &args,
        Some(&out),
        &["--warm-start", "space[0]", &label, "60"],
    );
    // A directory without a state.
    let args = [
        "tune",
        path_str(&obj),
        "--quiet",
        "--warm-start",
        path_str(tmp.path()),
    ];
    assert_rejected(&args, None, &["--warm-start", "optimizer-state.json"]);
    // A state's population is data: one too large to allocate is refused,
    // named, before anything is flown.
    let huge = tmp.path().join("huge");
    std::fs::create_dir(&huge).unwrap();
    let mut edited = state.clone();
    edited["cmaes"]["lambda"] = json!(u64::MAX);
    write_json(&huge, "optimizer-state.json", &edited);
    let out = tmp.path().join("huge-run");
    let args = [
        "tune",
        path_str(&obj),
        "--out",
        path_str(&out),
        "--quiet",
        "--warm-start",
        path_str(&huge),
    ];
    assert_rejected(&args, Some(&out), &["--warm-start", "lambda", "from 2 to"]);
}

#[test]
fn thread_count_does_not_change_best_json_or_history() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let files = |dir: &Path| {
        (
            std::fs::read(dir.join("best.json")).unwrap(),
            std::fs::read(dir.join("history.csv")).unwrap(),
        )
    };
    for opt in OPTIMIZERS {
        let args = ["--optimizer", opt, "--budget", "40", "--seed", "11"];
        let one = tmp.path().join(format!("{opt}-1"));
        let two = tmp.path().join(format!("{opt}-2"));
        tune_env(&obj, &one, &args, &[("RAYON_NUM_THREADS", "1")]);
        tune_env(&obj, &two, &args, &[("RAYON_NUM_THREADS", "2")]);
        let (b1, h1) = files(&one);
        let (b2, h2) = files(&two);
        assert!(b1 == b2, "{opt}: best.json differs between 1 and 2 threads");
        assert!(
            h1 == h2,
            "{opt}: history.csv differs between 1 and 2 threads"
        );
    }
    // --threads does the same as RAYON_NUM_THREADS.
    for opt in ["cmaes", "de"] {
        let mut results = Vec::new();
        for t in ["1", "2"] {
            let dir = tmp.path().join(format!("{opt}-threads-{t}"));
            tune(
                &obj,
                &dir,
                &[
                    "--optimizer",
                    opt,
                    "--budget",
                    "40",
                    "--seed",
                    "11",
                    "--threads",
                    t,
                ],
            );
            results.push(files(&dir));
        }
        assert!(results[0] == results[1], "{opt}: --threads 1 and 2 differ");
        assert!(
            results[0] == files(&tmp.path().join(format!("{opt}-1"))),
            "{opt}: --threads 1 differs from RAYON_NUM_THREADS=1"
        );
    }
}

/// Flights four to a register (`QUADTUNE_LANES=4`) give the scalar loop's
/// run byte for byte: `paper`'s three flights fly as one lockstep group,
/// and its validation's 32 stress flights in eight.
#[test]
fn lane_width_does_not_change_best_json_history_or_validation() {
    let tmp = tempfile::tempdir().unwrap();
    let files = |dir: &Path| {
        ["best.json", "history.csv", "validation.json"]
            .map(|f| std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")))
    };
    let args = ["--budget", "20", "--seed", "5"];
    let one = tmp.path().join("lanes-1");
    let four = tmp.path().join("lanes-4");
    tune_env(Path::new("paper"), &one, &args, &[("QUADTUNE_LANES", "1")]);
    tune_env(Path::new("paper"), &four, &args, &[("QUADTUNE_LANES", "4")]);
    for (name, (a, b)) in ["best.json", "history.csv", "validation.json"]
        .iter()
        .zip(files(&one).iter().zip(files(&four).iter()))
    {
        assert!(a == b, "{name} differs between 1 and 4 lanes");
    }
}

#[test]
fn same_seed_same_history_other_seed_other_history() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    for opt in OPTIMIZERS {
        let run = |seed: &str, tag: &str| {
            let dir = tmp.path().join(format!("{opt}-{tag}"));
            tune(
                &obj,
                &dir,
                &["--optimizer", opt, "--budget", "30", "--seed", seed],
            );
            (
                std::fs::read_to_string(dir.join("history.csv")).unwrap(),
                std::fs::read(dir.join("best.json")).unwrap(),
            )
        };
        let a = run("5", "a");
        let b = run("5", "b");
        assert!(a.0 == b.0, "{opt}: same seed, different history");
        assert!(a.1 == b.1, "{opt}: same seed, different best.json");
        if opt == "nelder-mead" {
            // Nelder–Mead's simplex is deterministic: it has no use for a seed.
            continue;
        }
        let c = run("6", "c");
        assert!(a.0 != c.0, "{opt}: seeds 5 and 6 give the same history");
        // Evaluation 0 is the start whatever the seed; the rest differs.
        let first = |h: &str| h.lines().take(2).collect::<Vec<_>>().join("\n");
        assert_eq!(
            first(&a.0),
            first(&c.0),
            "{opt}: evaluation 0 depends on the seed"
        );
    }
}

#[test]
fn every_optimizer_improves_on_a_detuned_start() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let budget = 60;
    let mut baselines = Vec::new();
    for opt in OPTIMIZERS {
        let dir = tmp.path().join(opt);
        let s = tune(
            &obj,
            &dir,
            &["--optimizer", opt, "--budget", "60", "--seed", "3"],
        );
        let (best, baseline) = (f(&s["best_cost"]), f(&s["baseline_cost"]));
        assert_eq!(s["optimizer"], opt);
        assert!(
            best < 0.9 * baseline,
            "{opt}: best {best} is not clearly below the start's {baseline}"
        );
        let evals = s["evaluations"].as_u64().unwrap() as usize;
        assert!(evals > 1 && evals <= budget, "{opt}: {evals} evaluations");
        let h = History::read(&dir);
        assert_eq!(h.rows.len(), evals, "{opt}: history rows vs evaluations");
        assert_eq!(h.min_cost(), best, "{opt}: best_cost vs the history");
        baselines.push(baseline);
    }
    assert!(
        baselines.windows(2).all(|w| w[0] == w[1]),
        "baseline cost depends on the optimiser: {baselines:?}"
    );
}

#[test]
fn tiny_budgets_and_scalar_parameters() {
    let tmp = tempfile::tempdir().unwrap();
    let mut o = small_objective();
    let space = o["space"].as_array_mut().unwrap();
    space.push(json!({"path": "filter.omega_f", "low": 5, "high": 40, "scale": "linear"}));
    space.push(
        json!({"path": "fpid.fou", "axes": ["Z"], "low": 0.2, "high": 1.0, "scale": "linear"}),
    );
    let obj = write_json(tmp.path(), "scalar.json", &o);

    // Budgets of one and two evaluations work for every optimiser.
    for opt in OPTIMIZERS {
        for budget in [1, 2] {
            let dir = tmp.path().join(format!("{opt}-{budget}"));
            let b = budget.to_string();
            let s = tune(
                &obj,
                &dir,
                &["--optimizer", opt, "--budget", &b, "--seed", "1"],
            );
            assert_eq!(s["evaluations"], budget, "{opt} {budget}");
            assert_eq!(s["stop"], "budget exhausted", "{opt} {budget}");
            assert_eq!(History::read(&dir).rows.len(), budget, "{opt} {budget}");
            let (best, baseline) = (f(&s["best_cost"]), f(&s["baseline_cost"]));
            assert!(best <= baseline, "{opt} {budget}: {best} > {baseline}");
            if budget == 1 {
                assert_eq!(best, baseline, "{opt}: only the start was evaluated");
                assert_eq!(f(&s["improvement"]), 0.0, "{opt}");
            }
        }
    }

    // A scalar (no axis in its label) and a FOU axis reach best.json.
    let dir = tmp.path().join("cmaes");
    let s = tune(
        &obj,
        &dir,
        &["--optimizer", "cmaes", "--budget", "20", "--seed", "1"],
    );
    let h = History::read(&dir);
    assert_eq!(&h.header[9..], ["filter.omega_f", "fpid.fou[Z]"]);
    let best = f(&s["best_cost"]);
    let row = (0..h.rows.len()).find(|&i| h.cost(i) == best).unwrap();
    assert_eq!(f(&s["gains"]["filter"]["omega_f"]), h.rows[row][9].unwrap());
    assert_eq!(f(&s["gains"]["fpid"]["fou"][1]), h.rows[row][10].unwrap());
    assert_eq!(
        s["gains"]["fpid"]["fou"][0], 0.6,
        "unsearched FOU axes keep the start"
    );
    let omega = h.rows.iter().map(|r| r[9].unwrap());
    assert!(
        omega.clone().all(|v| (5.0..=40.0).contains(&v)),
        "omega_f leaves its bounds"
    );
    assert!(
        omega.clone().any(|v| v != 20.0),
        "omega_f is never searched"
    );
}

/// Without early stopping, each history row is a full evaluation: every
/// scenario's cost is there and the cost is their (equal-weight) mean.
fn assert_history_rows_complete(opt: &str, seed: &str, budget: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let dir = tmp.path().join(opt);
    tune(
        &obj,
        &dir,
        &["--optimizer", opt, "--budget", budget, "--seed", seed],
    );
    let h = History::read(&dir);
    for i in 0..h.rows.len() {
        let parts = h.parts(i, 2);
        assert!(
            parts.iter().all(Option::is_some),
            "{opt}: evaluation {i} has empty scenario costs without early stopping: {:?}",
            h.rows[i]
        );
        let mean = (parts[0].unwrap() + parts[1].unwrap()) / 2.0;
        assert!(
            close(mean, h.cost(i), 1e-12),
            "{opt}: row {i}: {mean} vs {}",
            h.cost(i)
        );
    }
}

#[test]
fn history_rows_are_complete_without_early_stop() {
    for opt in ["cmaes", "nelder-mead", "pso", "sa", "random"] {
        assert_history_rows_complete(opt, "1", "150");
    }
}

#[test]
fn history_rows_are_complete_without_early_stop_de() {
    assert_history_rows_complete("de", "1", "150");
}

#[test]
fn evaluation_zero_is_the_start_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let dir = tmp.path().join("run");
    let s = tune(
        &obj,
        &dir,
        &["--optimizer", "random", "--budget", "5", "--seed", "1"],
    );
    let h = History::read(&dir);
    let row0 = gains_of_row(&h, 0, 4);
    assert_eq!(
        row0,
        start_gains(),
        "history row 0 is not the objective's start"
    );
    assert_eq!(h.cost(0), f(&s["baseline_cost"]));
}

#[test]
fn run_is_reproduced_from_its_objective_json_with_the_same_flags() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let first = tmp.path().join("first");
    let args = ["--optimizer", "pso", "--budget", "30", "--seed", "9"];
    tune(&obj, &first, &args);
    let again = tmp.path().join("again");
    tune(&first.join("objective.json"), &again, &args);
    for file in ["history.csv", "best.json", "objective.json"] {
        assert!(
            std::fs::read(first.join(file)).unwrap() == std::fs::read(again.join(file)).unwrap(),
            "{file} differs when re-run from the resolved objective"
        );
    }
}

#[test]
fn resolved_objective_alone_reproduces_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let first = tmp.path().join("first");
    tune(
        &obj,
        &first,
        &["--optimizer", "pso", "--budget", "30", "--seed", "9"],
    );
    let resolved = read_json(&first.join("objective.json"));
    assert_eq!(
        resolved["optimizer"],
        json!({"name": "pso", "budget": 30, "seed": 9})
    );
    let again = tmp.path().join("again");
    tune(&first.join("objective.json"), &again, &[]);
    assert!(
        std::fs::read(first.join("history.csv")).unwrap()
            == std::fs::read(again.join("history.csv")).unwrap()
    );
}

// -------------------------------------------------------------- evaluate

fn evaluate_gains(obj: &Path, gains: &Path) -> Value {
    let o = quadtune(&["evaluate", path_str(obj), "--gains", path_str(gains)]);
    serde_json::from_str(&success(&o, "evaluate --gains")).expect("one JSON object")
}

#[test]
fn evaluate_gains_prints_the_cost_and_its_breakdown() {
    let tmp = tempfile::tempdir().unwrap();
    let mut o = small_objective();
    o["scenarios"][1]["weight"] = json!(3.0);
    let obj = write_json(tmp.path(), "small.json", &o);
    let gains = write_json(tmp.path(), "start.json", &start_gains());
    let e = evaluate_gains(&obj, &gains);
    assert_eq!(e["complete"], true);
    let sc = e["scenarios"].as_array().unwrap();
    assert_eq!(sc.len(), 2);
    assert_eq!(sc[0]["label"], "nominal");
    assert_eq!(sc[1]["label"], "gusty");
    assert_eq!(f(&sc[1]["weight"]), 3.0);
    let (a, b) = (f(&sc[0]["result"]["cost"]), f(&sc[1]["result"]["cost"]));
    assert_eq!(a, simulate_cost("nominal", &gains));
    assert_eq!(b, simulate_cost("gusty", &gains));
    assert!(
        close(f(&e["cost"]), (a + 3.0 * b) / 4.0, 1e-12),
        "weighted mean: {e}"
    );
    for key in ["ise_pos", "tv_att", "tv_thr", "diverged"] {
        assert!(sc[0]["result"].get(key).is_some(), "breakdown lacks {key}");
    }

    // combine = max takes the worst scenario.
    o["combine"] = json!("max");
    let obj = write_json(tmp.path(), "max.json", &o);
    assert_eq!(f(&evaluate_gains(&obj, &gains)["cost"]), a.max(b));
}

#[test]
fn evaluate_stdin_answers_every_line_in_order() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let g1 = start_gains();
    let g2 = json!({"fpid": {"kp": [3.0, 4.0, 10.0]}});
    let g3 =
        json!({"provenance": {"objective": "elsewhere"}, "attitude": {"eps": [0.02, 0.02, 0.02]}});
    let lines = [
        g1.to_string(),
        "{\"fpid\": {\"kp\": [1, 2,".to_string(),
        g2.to_string(),
        r#"{"fpid": {"kpp": [1, 2, 3]}}"#.to_string(),
        r#"{"attitude": {"eps": [0.1, 0.0, 0.1]}}"#.to_string(),
        r#"{"attitude": {"eps": [0.1, 0.1, -0.5]}}"#.to_string(),
        "42".to_string(),
        g3.to_string(),
        g1.to_string(),
    ];
    let o = quadtune_stdin(
        &["evaluate", path_str(&obj), "--stdin"],
        &(lines.join("\n") + "\n"),
    );
    let out = success(&o, "evaluate --stdin");
    let answers: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("answer {l:?}: {e}")))
        .collect();
    assert_eq!(answers.len(), lines.len(), "one answer per line: {out}");

    // Good lines: exactly what --gains says for the same gains.
    for (i, g) in [(0, &g1), (2, &g2), (7, &g3), (8, &g1)] {
        let file = write_json(tmp.path(), &format!("g{i}.json"), g);
        assert_eq!(answers[i], evaluate_gains(&obj, &file), "line {}", i + 1);
        assert!(answers[i].get("error").is_none());
    }
    assert_ne!(answers[0]["cost"], answers[2]["cost"]);

    // Bad lines: an error object naming the field (and the line).
    let expect = [
        (1, "gains", "not valid JSON"),
        (3, "fpid.kpp", "unknown field"),
        (4, "attitude.eps[1]", "> 0"),
        (5, "attitude.eps[2]", "> 0"),
        (6, "gains", "must be a JSON object"),
    ];
    for (i, field, message) in expect {
        let a = &answers[i];
        assert!(a.get("cost").is_none(), "line {}: {a}", i + 1);
        assert_eq!(a["line"], i + 1, "{a}");
        assert_eq!(a["error"]["field"], field, "line {}: {a}", i + 1);
        let m = a["error"]["message"].as_str().unwrap();
        assert!(
            m.contains(message),
            "line {}: {m:?} lacks {message:?}",
            i + 1
        );
    }
}

/// A line that is not UTF-8 is a bad line: answered with an error, and the
/// lines after it are answered too.
#[test]
fn evaluate_stdin_answers_a_line_that_is_not_text_and_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let good = start_gains().to_string();
    let mut input = format!("{good}\n").into_bytes();
    input.extend_from_slice(b"{\"fpid\": \xff}\r\n");
    input.extend_from_slice(format!("{good}\r\n").as_bytes());
    let o = quadtune_stdin_bytes(&["evaluate", path_str(&obj), "--stdin"], &input);
    let out = success(&o, "evaluate --stdin");
    let answers: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(answers.len(), 3, "{out}");
    assert_eq!(answers[1]["line"], 2, "{out}");
    assert_eq!(answers[1]["error"]["field"], "gains");
    assert!(
        answers[1]["error"]["message"]
            .as_str()
            .unwrap()
            .contains("UTF-8"),
        "{out}"
    );
    assert_eq!(answers[0], answers[2], "a CRLF line reads as its LF twin");
    assert!(answers[2]["cost"].is_number(), "{out}");
}

/// `evaluate --space` lists the box quadtune's optimisers search, and a
/// JSON array on a `--stdin` line is a point of it: the start's point costs
/// what the start gains cost (and what a run's first evaluation cost), and
/// any other point costs what its gains, mapped by the listed bounds and
/// scales, cost.
#[test]
fn evaluate_stdin_reads_points_of_the_unit_box() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let o = quadtune(&["evaluate", path_str(&obj), "--space"]);
    let space: Value = serde_json::from_str(&success(&o, "evaluate --space")).unwrap();
    assert_eq!(space["objective"], "small");
    let labels: Vec<&str> = space["dimensions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["label"].as_str().unwrap())
        .collect();
    assert_eq!(
        labels,
        [
            "fpid.kp[x]",
            "fpid.kp[y]",
            "fpid.kd[x]",
            "fpid.kd[y]",
            "attitude.eps[phi]"
        ]
    );
    let d4 = &space["dimensions"][4];
    assert_eq!((f(&d4["low"]), f(&d4["high"])), (0.001, 0.5));
    assert_eq!(d4["scale"], "linear");
    assert_eq!(space["dimensions"][0]["scale"], "log");
    // The start's point, by the listed bounds: kp 0.7 in [0.5, 50] (log) …
    let start: Vec<f64> = space["start"].as_array().unwrap().iter().map(f).collect();
    assert!((start[0] - (0.7f64 / 0.5).ln() / 100f64.ln()).abs() < 1e-12);
    assert!((start[4] - (0.005 - 0.001) / (0.5 - 0.001)).abs() < 1e-12);

    let u = [0.25, 0.5, 0.75, 1.0, 0.0];
    let point = serde_json::to_string(&u).unwrap();
    let start_line = serde_json::to_string(&start).unwrap();
    let n_coordinates = "[0.5, 0.5]";
    let outside = "[0.5, 0.5, 1.5, 0.5, 0.5]";
    let lines = [
        start_line.as_str(),
        point.as_str(),
        "[]",
        n_coordinates,
        outside,
        "[{}, {}, {}, {}, {}]",
        "[0.5, 0.5, 0.5, -1e400, 0.5]",
    ];
    let o = quadtune_stdin(
        &["evaluate", path_str(&obj), "--stdin"],
        &(lines.join("\n") + "\n"),
    );
    let out = success(&o, "evaluate --stdin");
    let answers: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(answers.len(), lines.len(), "{out}");

    let start_file = write_json(tmp.path(), "start.json", &start_gains());
    assert_eq!(answers[0], evaluate_gains(&obj, &start_file));
    let run = tmp.path().join("run");
    let summary = tune(&obj, &run, &[]);
    assert_eq!(f(&summary["baseline_cost"]), f(&answers[0]["cost"]));
    assert_eq!(History::read(&run).cost(0), f(&answers[0]["cost"]));

    // u = (0.25, 0.5, 0.75, 1, 0): kp = 0.5·100^u, kd = 0.3·(40/0.3)^u, eps = 0.001 + u·0.499.
    let log = |low: f64, high: f64, u: f64| low * (high / low).powf(u);
    let gains = json!({
        "fpid": {"kp": [log(0.5, 50.0, 0.25), log(0.5, 50.0, 0.5), 10.0],
                 "kd": [log(0.3, 40.0, 0.75), 40.0, 3.0]},
        "attitude": {"eps": [0.001, 0.01, 0.02]}
    });
    let by_hand = evaluate_gains(&obj, &write_json(tmp.path(), "u.json", &gains));
    let (a, b) = (f(&answers[1]["cost"]), f(&by_hand["cost"]));
    assert!((a - b).abs() <= 1e-9 * b.abs(), "{a} vs {b}");
    assert_ne!(answers[1]["cost"], answers[0]["cost"]);

    for (i, field, message) in [
        (2, "point", "has 0 coordinates; the search space has 5"),
        (3, "point", "has 2 coordinates"),
        (4, "point[2]", "must be in [0, 1], got 1.5"),
        (5, "point", "array of 5 numbers"),
        (6, "point[3]", "is a number out of range"),
    ] {
        let a = &answers[i];
        assert_eq!(a["line"], i + 1, "{a}");
        assert_eq!(a["error"]["field"], field, "line {}: {a}", i + 1);
        let m = a["error"]["message"].as_str().unwrap();
        assert!(
            m.contains(message),
            "line {}: {m:?} lacks {message:?}",
            i + 1
        );
    }
}

#[test]
fn evaluate_stdin_with_empty_input_says_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    for input in ["", "\n"] {
        let o = quadtune_stdin(&["evaluate", path_str(&obj), "--stdin"], input);
        let out = success(&o, "evaluate --stdin (empty)");
        assert!(out.is_empty(), "{input:?}: {out}");
        assert!(o.stderr.is_empty(), "{input:?}: {}", stderr(&o));
    }
}

// ---------------------------------------------------------------- export

#[test]
fn export_every_format_from_a_run_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let dir = tmp.path().join("run");
    let s = tune(
        &obj,
        &dir,
        &["--optimizer", "random", "--budget", "12", "--seed", "4242"],
    );
    let best = read_json(&dir.join("best.json"));
    let kp = best["fpid"]["kp"].clone();

    for format in FORMATS {
        let o = quadtune(&["export", path_str(&dir), "--format", format]);
        let text = success(&o, &format!("export --format {format}"));
        assert!(!text.trim().is_empty(), "{format}: empty");
        assert!(text.contains("small"), "{format}: no objective name");
        assert!(text.contains("4242"), "{format}: no seed");
        assert!(text.contains("random"), "{format}: no optimiser");
        // --out writes the same bytes.
        let file = tmp.path().join(format!("gains.{format}"));
        let o = quadtune(&[
            "export",
            path_str(&dir),
            "--format",
            format,
            "--out",
            path_str(&file),
        ]);
        success(&o, &format!("export --format {format} --out"));
        assert_eq!(
            std::fs::read_to_string(&file).unwrap(),
            text,
            "{format}: --out vs stdout"
        );
    }

    // json: byte for byte the run's best.json, and `simulate --gains` reads it.
    let o = quadtune(&["export", path_str(&dir), "--format", "json"]);
    let json_text = success(&o, "export json");
    assert_eq!(
        json_text,
        std::fs::read_to_string(dir.join("best.json")).unwrap()
    );
    let exported = tmp.path().join("exported.json");
    std::fs::write(&exported, &json_text).unwrap();
    assert_eq!(
        simulate_cost("nominal", &exported),
        simulate_cost("nominal", &dir.join("best.json"))
    );
    assert_eq!(
        f(&evaluate_gains(&obj, &exported)["cost"]),
        f(&s["best_cost"])
    );
    // Exporting that gains file again round-trips exactly.
    let o = quadtune(&["export", path_str(&exported), "--format", "json"]);
    assert_eq!(success(&o, "export of a gains file"), json_text);

    // toml and yaml hold the same numbers.
    let toml_text = success(
        &quadtune(&["export", path_str(&dir), "--format", "toml"]),
        "toml",
    );
    let t: toml::Value = toml::from_str(&toml_text).expect("valid TOML");
    let t_kp: Vec<f64> = t["fpid"]["kp"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    assert_eq!(json!(t_kp), kp, "toml fpid.kp");
    let yaml_text = success(
        &quadtune(&["export", path_str(&dir), "--format", "yaml"]),
        "yaml",
    );
    let y: Value = serde_norway::from_str(&yaml_text).expect("valid YAML");
    assert_eq!(y["fpid"]["kp"], kp, "yaml fpid.kp");
    assert_eq!(y["provenance"]["seed"], 4242);
}

#[test]
fn exported_c_header_compiles_with_gcc_and_holds_the_exact_gains() {
    if Command::new("gcc").arg("--version").output().is_err() {
        eprintln!("note: gcc not found, C header compilation not checked");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let dir = tmp.path().join("run");
    tune(
        &obj,
        &dir,
        &["--optimizer", "cmaes", "--budget", "20", "--seed", "2"],
    );
    let best = read_json(&dir.join("best.json"));
    let header = tmp.path().join("quadtune_gains.h");
    let o = quadtune(&[
        "export",
        path_str(&dir),
        "--format",
        "c",
        "--out",
        path_str(&header),
    ]);
    success(&o, "export --format c");

    let gcc = |args: &[&str]| {
        let o = Command::new("gcc")
            .args(args)
            .current_dir(tmp.path())
            .output()
            .expect("run gcc");
        assert!(o.status.success(), "gcc {args:?}: {}", stderr(&o));
    };
    // The header as gcc -c sees it (a precompiled header), as a C file, and
    // included (twice) in a C99 unit that prints the gains back.
    gcc(&[
        "-Wall",
        "-Wextra",
        "-Werror",
        "-c",
        "quadtune_gains.h",
        "-o",
        "quadtune_gains.gch",
    ]);
    // The header compiled as a C file of its own: no constant is used.
    gcc(&[
        "-x",
        "c",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-c",
        "quadtune_gains.h",
        "-o",
        "quadtune_gains.o",
    ]);
    std::fs::write(
        tmp.path().join("main.c"),
        r#"#include <stdio.h>
#include "quadtune_gains.h"
#include "quadtune_gains.h"
int main(void) {
    printf("%s %llu\n", QT_PROVENANCE_OBJECTIVE, (unsigned long long)QT_PROVENANCE_SEED);
    for (int i = 0; i < QT_AXIS_COUNT; i++) printf("%.17g %.17g\n", QT_FPID_KP[i], QT_FPID_KD[i]);
    printf("%.17g %.17g\n", QT_ATTITUDE_EPS[0], QT_FILTER_OMEGA_F);
    return 0;
}
"#,
    )
    .unwrap();
    gcc(&[
        "-std=c99", "-Wall", "-Wextra", "-Werror", "-c", "main.c", "-o", "main.o",
    ]);
    gcc(&["main.o", "-o", "main"]);
    let o = Command::new(tmp.path().join("main")).output().unwrap();
    let out = success(&o, "compiled header program");
    let mut lines = out.lines();
    assert_eq!(lines.next(), Some("small 2"));
    let nums: Vec<f64> = lines
        .flat_map(|l| l.split(' '))
        .map(|v| v.parse().unwrap())
        .collect();
    let g = &best;
    let mut expected = Vec::new();
    for i in 0..3 {
        expected.push(f(&g["fpid"]["kp"][i]));
        expected.push(f(&g["fpid"]["kd"][i]));
    }
    expected.push(f(&g["attitude"]["eps"][0]));
    expected.push(f(&g["filter"]["omega_f"]));
    assert_eq!(nums, expected, "C values differ from best.json");
}

#[test]
fn exported_rust_module_compiles() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let dir = tmp.path().join("run");
    tune(
        &obj,
        &dir,
        &["--optimizer", "random", "--budget", "10", "--seed", "2"],
    );
    let o = quadtune(&["export", path_str(&dir), "--format", "rust"]);
    let module = success(&o, "export --format rust");
    std::fs::write(tmp.path().join("gains.rs"), module).unwrap();
    std::fs::write(
        tmp.path().join("lib.rs"),
        "#![deny(warnings)]\npub mod gains;\npub fn kp() -> [f64; 3] { gains::FPID_KP }\n",
    )
    .unwrap();
    // As the README says: `mod gains;` in a binary, which uses one constant
    // and leaves the others unused.
    std::fs::write(
        tmp.path().join("main.rs"),
        "#![deny(warnings)]\nmod gains;\n\
         fn main() { println!(\"{:?}\", gains::FPID_KP[gains::AXIS_X]); }\n",
    )
    .unwrap();
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let rustc = |args: &[&str]| {
        let o = Command::new(&rustc)
            .args(["--edition", "2021"])
            .args(args)
            .current_dir(tmp.path())
            .output()
            .expect("run rustc");
        assert!(o.status.success(), "rustc {args:?}: {}", stderr(&o));
    };
    rustc(&["--crate-type", "lib", "-o", "libgains.rlib", "lib.rs"]);
    rustc(&["--crate-type", "bin", "-o", "main", "main.rs"]);
    let o = Command::new(tmp.path().join("main")).output().unwrap();
    let printed = success(&o, "binary using the module");
    let best = read_json(&dir.join("best.json"));
    assert_eq!(
        printed.trim().parse::<f64>().unwrap(),
        f(&best["fpid"]["kp"][0])
    );
}

#[test]
fn export_unknown_format_is_one_line_listing_the_valid_names() {
    let tmp = tempfile::tempdir().unwrap();
    let gains = write_json(tmp.path(), "g.json", &start_gains());
    for bad in ["xml", "jsonc", ""] {
        let o = quadtune(&["export", path_str(&gains), "--format", bad]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {err}");
        assert!(o.stdout.is_empty());
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(!err.contains("panicked"));
        assert!(err.contains("--format"), "{err}");
        for name in FORMATS {
            assert!(err.contains(name), "{err} does not list {name}");
        }
    }
}

// ---------------------------------------------------- bad objective files

/// Bad input: exit 2, one line on stderr naming `mentions`, nothing on
/// stdout, no panic, no run directory.
fn assert_rejected(args: &[&str], out: Option<&Path>, mentions: &[&str]) {
    assert_usage_error(args, mentions);
    if let Some(out) = out {
        assert!(!out.exists(), "{args:?}: created {}", out.display());
    }
}

#[test]
fn bad_objective_files_exit_2_naming_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut o = small_objective();
        f(&mut o);
        o
    };
    let cases: Vec<(&str, Value, Vec<&str>)> = vec![
        (
            "unknown key",
            edit(&|o| o["colour"] = json!("red")),
            vec!["colour"],
        ),
        (
            "unknown key in space",
            edit(&|o| o["space"][1]["scal"] = json!("log")),
            vec!["space[1]", "scal"],
        ),
        (
            "inverted bounds",
            edit(&|o| {
                o["space"][0]["low"] = json!(50);
                o["space"][0]["high"] = json!(0.5);
            }),
            vec!["space[0].low", "below"],
        ),
        (
            "log scale with low 0",
            edit(&|o| {
                o["space"][2]["scale"] = json!("log");
                o["space"][2]["low"] = json!(0.0);
            }),
            vec!["space[2].low", "log"],
        ),
        (
            "log scale with low < 0",
            edit(&|o| o["space"][1]["low"] = json!(-1.0)),
            vec!["space[1].low", "log"],
        ),
        (
            "start outside the bounds",
            edit(&|o| o["start"]["fpid"]["kp"][1] = json!(0.1)),
            vec!["start", "fpid.kp[y]"],
        ),
        (
            "unknown parameter path",
            edit(&|o| o["space"][0]["path"] = json!("fpid.kq")),
            vec!["space[0].path", "fpid.kq"],
        ),
        (
            "unknown axis",
            edit(&|o| o["space"][1]["axes"] = json!(["x", "w"])),
            vec!["space[1].axes[1]", "w"],
        ),
        (
            "budget 0 in the file",
            edit(&|o| o["optimizer"]["budget"] = json!(0)),
            vec!["optimizer.budget"],
        ),
        (
            "unknown scenario",
            edit(&|o| o["scenarios"][1]["name"] = json!("windy")),
            vec!["scenarios[1].name", "windy"],
        ),
        (
            "a bound that is not a number",
            edit(&|o| o["space"][0]["low"] = json!(true)),
            vec!["space[0].low", "must be a number"],
        ),
        (
            "a misspelt noise part",
            edit(&|o| o["scenarios"][0]["noise"] = json!({"scal": 1})),
            vec!["scenarios[0].noise", "\"scale\" and \"tau\""],
        ),
        (
            "a label that would split a CSV header",
            edit(&|o| o["scenarios"][0]["label"] = json!("a,b")),
            vec!["scenarios[0].label", "history.csv"],
        ),
        (
            "a label with a line break",
            edit(&|o| o["scenarios"][1]["label"] = json!("a\nb")),
            vec!["scenarios[1].label"],
        ),
        (
            "unknown optimizer in the file",
            edit(&|o| o["optimizer"]["name"] = json!("bfgs")),
            vec!["optimizer.name", "bfgs"],
        ),
        (
            "an array, not an object",
            json!([]),
            vec!["objective: must be a JSON object, got an array"],
        ),
        (
            "unknown key in start",
            edit(&|o| o["start"] = json!({"bogus": 1})),
            vec![
                "start.bogus",
                "unknown field `bogus`",
                "`fpid`, `attitude`, `filter`",
            ],
        ),
    ];
    for (i, (what, objective, mentions)) in cases.iter().enumerate() {
        let p = write_json(tmp.path(), &format!("bad{i}.json"), objective);
        let out = tmp.path().join(format!("out{i}"));
        assert_rejected(
            &[
                "tune",
                path_str(&p),
                "--budget",
                "5",
                "--out",
                path_str(&out),
                "--quiet",
            ],
            Some(&out),
            mentions,
        );
        // The objective is validated the same way by evaluate.
        let gains = write_json(tmp.path(), "g.json", &start_gains());
        assert_rejected(
            &["evaluate", path_str(&p), "--gains", path_str(&gains)],
            None,
            mentions,
        );
        let _ = what;
    }

    // Command-line overrides are checked too.
    let good = write_json(tmp.path(), "good.json", &small_objective());
    let out = tmp.path().join("out-cli");
    let o = path_str(&out);
    assert_rejected(
        &["tune", path_str(&good), "--budget", "0", "--out", o],
        Some(&out),
        &["--budget"],
    );
    assert_rejected(
        &["tune", path_str(&good), "--optimizer", "bfgs", "--out", o],
        Some(&out),
        &[
            "--optimizer",
            "bfgs",
            "cmaes, ipop-cmaes, bipop-cmaes, cmaes-no-restart, lq-cmaes, nelder-mead, pso, sa, de, random",
        ],
    );
    assert_rejected(
        &[
            "tune",
            path_str(&good),
            "--optimizer",
            "de",
            "--cmaes-strategy",
            "tutorial",
            "--out",
            o,
        ],
        Some(&out),
        &["--cmaes-strategy tutorial", "de is not CMA-ES"],
    );
    assert_rejected(
        &[
            "tune",
            path_str(&good),
            "--cmaes-strategy",
            "passive",
            "--out",
            o,
        ],
        Some(&out),
        &["--cmaes-strategy", "passive", "active", "tutorial"],
    );
    for threads in ["0", "100000"] {
        assert_rejected(
            &["tune", path_str(&good), "--threads", threads, "--out", o],
            Some(&out),
            &["--threads", "from 1 to 1024"],
        );
    }
    // The run directory is named in summary.json: a path that is not
    // UTF-8 is refused before the first flight, not after the last.
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let bad = tmp.path().join(std::ffi::OsStr::from_bytes(b"run-\xff"));
        let o = Command::new(BIN)
            .arg("tune")
            .arg(&good)
            .arg("--out")
            .arg(&bad)
            .output()
            .unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("--out") && err.contains("UTF-8"), "{err}");
        assert!(!bad.exists(), "nothing was created");
    }
    // Not JSON, and no such file.
    let p = tmp.path().join("syntax.json");
    std::fs::write(&p, "{\"name\": ").unwrap();
    assert_rejected(
        &["tune", path_str(&p), "--out", o],
        Some(&out),
        &["not valid JSON"],
    );
    let missing = tmp.path().join("missing.json");
    assert_rejected(
        &["tune", path_str(&missing), "--out", o],
        Some(&out),
        &["missing.json"],
    );
    // A directory is not an objective file.
    assert_rejected(
        &["tune", path_str(tmp.path()), "--out", o],
        Some(&out),
        &["is a directory", "objective file"],
    );
}

/// A directory named like a shipped objective, where the command runs,
/// does not hide that objective.
#[test]
fn a_directory_does_not_hide_a_shipped_objective() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir(tmp.path().join("paper")).unwrap();
    let out = Command::new(BIN)
        .current_dir(tmp.path())
        .args([
            "tune",
            "paper",
            "--budget",
            "2",
            "--quiet",
            "--no-plots",
            "--json",
        ])
        .args(["--out", "run"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["evaluations"], 2, "{summary}");
    let objective: Value = serde_json::from_str(
        &std::fs::read_to_string(tmp.path().join("run/objective.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(objective["name"], "paper");
}

/// Runs quadtune, killing it (and failing) if it has not ended in `limit`.
fn quadtune_within(args: &[&str], limit: Duration) -> Output {
    let child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn quadtune");
    wait_at_most(child, limit, &format!("{args:?}"))
}

#[test]
fn an_unusable_out_fails_before_any_evaluation() {
    let tmp = tempfile::tempdir().unwrap();
    // Full 40-s scenarios, a huge budget and random search (which, unlike
    // CMA-ES, never stops early): a run that started evaluating would not
    // end within the limit.
    let mut o = small_objective();
    o["scenarios"] = json!([{"name": "nominal"}, {"name": "gusty"}]);
    let obj = write_json(tmp.path(), "slow.json", &o);
    let file = tmp.path().join("a-file");
    std::fs::write(&file, "keep me").unwrap();
    let full = tmp.path().join("full");
    std::fs::create_dir(&full).unwrap();
    std::fs::write(full.join("notes.txt"), "keep me").unwrap();
    let under_file = file.join("run");
    for (out, mentions) in [
        (&file, "is a file"),
        (&full, "not empty"),
        (&under_file, "cannot create"),
    ] {
        let args = [
            "tune",
            path_str(&obj),
            "--budget",
            "1000000",
            "--optimizer",
            "random",
            "--quiet",
            "--out",
            path_str(out),
        ];
        let o = quadtune_within(&args, Duration::from_secs(30));
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
        for m in [format!("--out {}", out.display()), mentions.to_string()] {
            assert!(err.contains(&m), "{err:?} does not mention {m:?}");
        }
        assert!(!err.contains("panicked"), "{err}");
        assert!(o.stdout.is_empty());
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
    let names: Vec<_> = std::fs::read_dir(&full)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["notes.txt"], "the full directory was written to");

    // An empty directory is a fine place for a run.
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    tune(
        &write_json(tmp.path(), "small.json", &small_objective()),
        &empty,
        &["--budget", "2"],
    );
    assert!(empty.join("best.json").is_file());
}

#[test]
fn export_to_an_unwritable_out_names_it() {
    let tmp = tempfile::tempdir().unwrap();
    let gains = write_json(tmp.path(), "g.json", &start_gains());
    let out = tmp.path().join("no/such/dir/gains.h");
    assert_rejected(
        &[
            "export",
            path_str(&gains),
            "--format",
            "json",
            "--out",
            path_str(&out),
        ],
        Some(&out),
        &[&format!("--out {}", out.display()), "No such file"],
    );
}

// ----------------------------------------------------------------- Ctrl-C

#[test]
fn ctrl_c_stops_the_run_cleanly_with_what_is_done() {
    stops_cleanly_on("INT", false);
}

/// A service manager's stop (systemd, `docker stop`, `timeout`) is SIGTERM:
/// it ends a run as Ctrl-C does, with what is done written, and the exit
/// status says the run was stopped (143; 130 for Ctrl-C).
#[test]
fn sigterm_stops_the_run_cleanly_with_what_is_done() {
    stops_cleanly_on("TERM", false);
}

/// Under `nohup` a hangup is ignored, as nohup promises: the run goes on
/// (and Ctrl-C still stops it cleanly).
#[test]
fn a_hangup_under_nohup_does_not_stop_the_run() {
    stops_cleanly_on("INT", true);
}

/// A signal that arrives after the search, while the run validates its
/// gains, does not cut validation short (a run needs its verdict), but the
/// exit status still says the run was stopped; a second signal ends the
/// process at once.
#[test]
fn a_signal_after_the_search_still_exits_stopped_and_a_second_ends_it() {
    let tmp = tempfile::tempdir().unwrap();
    // One evaluation of 3-s flights, then a validation of 8 flights of
    // 10 000 s, several seconds on any machine (about 15 s on a 2-core
    // AMD EPYC).
    let mut o = small_objective();
    o["name"] = json!("slow_validation");
    o["validation"]["scenarios"][0]["duration"] = json!(10_000.0);
    o["validation"]["scenarios"][0]["draws"] = json!(8);
    let obj = write_json(tmp.path(), "slow.json", &o);
    let run = |dir: &Path, signals: usize| {
        let child = Command::new(BIN)
            .args(["tune", path_str(&obj), "--budget", "1", "--out"])
            .arg(dir)
            .args(["--json", "--quiet", "--no-plots"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn tune");
        let pid = child.id().to_string();
        for _ in 0..signals {
            std::thread::sleep(Duration::from_millis(1000));
            let kill = Command::new("kill").args(["-INT", &pid]).status().unwrap();
            assert!(kill.success(), "kill -INT {pid}: the run ended too soon");
        }
        let sent = Instant::now();
        let out = wait_at_most(child, Duration::from_secs(120), "tune after SIGINT");
        (out, sent.elapsed())
    };

    let dir = tmp.path().join("once");
    let (out, _) = run(&dir, 1);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("stopped by SIGINT"), "{err}");
    let summary = read_json(&dir.join("summary.json"));
    // The search had ended: the signal came during validation.
    assert_eq!(summary["stop"], "budget exhausted", "{summary}");
    assert_eq!(summary["validation"]["flights"], 8, "{summary}");
    let printed: Value = serde_json::from_slice(&out.stdout).expect("the summary is printed");
    assert_eq!(printed, summary);

    let dir = tmp.path().join("twice");
    let (out, took) = run(&dir, 2);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("second SIGINT"), "{err}");
    assert!(
        took < Duration::from_secs(5),
        "took {took:?} after the second SIGINT"
    );
    assert!(!dir.join("summary.json").exists());
}

/// The output of `child` (`what`, for the message), which must end within
/// `limit`; killed, and the test failed, if it does not.
fn wait_at_most(child: std::process::Child, limit: Duration, what: &str) -> Output {
    let pid = child.id().to_string();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(out) => out.expect("wait for quadtune"),
        Err(_) => {
            let _ = Command::new("kill").args(["-KILL", &pid]).status();
            panic!("{what} did not end within {limit:?}");
        }
    }
}

/// Starts a long run (under `nohup` and sent SIGHUP first, if `nohup`),
/// sends `signal`, and checks that the run stopped cleanly with what was
/// done written.
fn stops_cleanly_on(signal: &str, nohup: bool) {
    let tmp = tempfile::tempdir().unwrap();
    // Full 40-s scenarios and a huge budget: the run cannot finish by itself.
    let mut o = small_objective();
    o["name"] = json!("slow");
    o["scenarios"] = json!([{"name": "nominal"}, {"name": "gusty"}]);
    let obj = write_json(tmp.path(), "slow.json", &o);
    let dir = tmp.path().join("run");
    let budget = 1_000_000;
    let mut command = if nohup {
        let mut c = Command::new("nohup");
        c.arg(BIN);
        c
    } else {
        Command::new(BIN)
    };
    let mut child = command
        .args([
            "tune",
            path_str(&obj),
            "--budget",
            &budget.to_string(),
            "--seed",
            "1",
            "--out",
            path_str(&dir),
            "--json",
            "--quiet",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn tune");
    let pid = child.id().to_string();
    std::thread::sleep(Duration::from_millis(1500));
    if nohup {
        let hup = Command::new("kill").args(["-HUP", &pid]).status().unwrap();
        assert!(hup.success(), "kill -HUP {pid}");
        std::thread::sleep(Duration::from_millis(1000));
        assert!(
            child.try_wait().unwrap().is_none(),
            "a hangup under nohup stopped the run"
        );
    }
    let kill = Command::new("kill")
        .args([&format!("-{signal}"), &pid])
        .status()
        .expect("run kill");
    assert!(kill.success(), "kill -{signal} {pid}");
    let sent = Instant::now();

    // Wait (bounded) for the process to finish writing.
    let out = wait_at_most(
        child,
        Duration::from_secs(20),
        &format!("tune after SIG{signal}"),
    );
    let took = sent.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    // A shell's status for a command a signal stopped: 128 + its number.
    let code = match signal {
        "INT" => 130,
        "TERM" => 143,
        other => panic!("no status known for SIG{other}"),
    };
    assert_eq!(
        out.status.code(),
        Some(code),
        "tune after SIG{signal}: {err}"
    );
    assert!(
        err.contains(&format!("stopped by SIG{signal}")) && !err.contains("panicked"),
        "{err}"
    );
    let printed = String::from_utf8(out.stdout).expect("stdout is UTF-8");
    assert!(took < Duration::from_secs(10), "took {took:?} to stop");

    let s: Value = serde_json::from_str(&printed).expect("the summary is printed");
    let summary = read_json(&dir.join("summary.json"));
    assert_eq!(summary, s);
    assert_eq!(summary["stop"], "cancelled");
    let evals = summary["evaluations"].as_u64().unwrap() as usize;
    assert!(evals >= 1 && evals < budget, "{evals} evaluations");
    let h = History::read(&dir);
    assert_eq!(h.rows.len(), evals, "history rows vs evaluations");
    assert_eq!(h.min_cost(), f(&summary["best_cost"]));
    for file in ["best.json", "result.json", "report.md", "objective.json"] {
        assert!(dir.join(file).is_file(), "missing {file} after cancel");
    }
    assert!(is_png(&dir.join("convergence.png")));
}

// --------------------------------------------------------- early stopping

#[test]
fn early_stop_cuts_losers_short_but_keeps_the_best_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let mut o = small_objective();
    o["name"] = json!("early");
    o["early_stop"] = json!(true);
    o["scenarios"] = json!([
        {"name": "gusty", "duration": DURATION},
        {"name": "nominal", "duration": DURATION},
        {"name": "mass", "duration": DURATION}
    ]);
    let obj = write_json(tmp.path(), "early.json", &o);
    let budget = 80;
    let dir = tmp.path().join("run");
    let s = tune(
        &obj,
        &dir,
        &["--optimizer", "cmaes", "--budget", "80", "--seed", "1"],
    );
    assert_eq!(s["evaluations"], budget);
    let best = f(&s["best_cost"]);
    let h = History::read(&dir);
    assert_eq!(h.rows.len(), budget);
    assert_eq!(&h.header[2..5], ["cost_gusty", "cost_nominal", "cost_mass"]);

    // CMA-ES in 5 dimensions: generations of λ = 4 + ⌊3 ln 5⌋ = 8 after the
    // start (row 0), of which the μ = 4 best must be exact.
    let (lambda, mu) = (8, 4);
    let mut cut = Vec::new();
    for i in 0..h.rows.len() {
        let parts = h.parts(i, 3);
        let done = parts.iter().filter(|p| p.is_some()).count();
        assert!(done >= 1, "row {i}: no scenario evaluated");
        // Unflown flights count as 0: the mean of what flew, over all three,
        // is the cost (exact when all flew, else the lower bound reported).
        let partial = parts.iter().flatten().sum::<f64>() / 3.0;
        assert!(
            close(partial, h.cost(i), 1e-12),
            "row {i}: {partial} vs {}",
            h.cost(i)
        );
        if done < 3 {
            assert!(i > 0, "the start was cut short");
            // Cut only once μ exact costs of its own generation beat it.
            let generation = 1 + (i - 1) / lambda * lambda;
            let exact_below = (generation..(generation + lambda).min(h.rows.len()))
                .filter(|&j| h.parts(j, 3).iter().all(Option::is_some) && h.cost(j) < h.cost(i))
                .count();
            assert!(
                exact_below >= mu,
                "row {i}: cut at {} with {exact_below} exact costs of its generation below",
                h.cost(i)
            );
            cut.push(i);
        }
    }
    assert!(
        cut.len() >= 5,
        "early stopping cut only {} of {budget} candidates",
        cut.len()
    );
    assert!(cut.len() < budget - 1, "everything was cut");

    // The best is a complete evaluation, and a full `evaluate` of best.json
    // gives exactly the reported best.
    assert_eq!(h.min_cost(), best);
    let best_row = (0..h.rows.len()).find(|&i| h.cost(i) == best).unwrap();
    assert!(!cut.contains(&best_row), "the best row was cut short");
    let full = evaluate_gains(&obj, &dir.join("best.json"));
    assert_eq!(f(&full["cost"]), best);
    assert_eq!(full["complete"], true);

    // What the optimiser saw for a cut candidate is a lower bound of its
    // full cost, and the scenarios it did run cost what they cost in full.
    let lines: Vec<String> = cut
        .iter()
        .map(|&i| gains_of_row(&h, i, 5).to_string())
        .collect();
    let o = quadtune_stdin(
        &["evaluate", path_str(&obj), "--stdin"],
        &(lines.join("\n") + "\n"),
    );
    let answers: Vec<Value> = success(&o, "evaluate --stdin")
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(answers.len(), cut.len());
    for (&i, a) in cut.iter().zip(&answers) {
        assert_eq!(a["complete"], true);
        let full_cost = f(&a["cost"]);
        assert!(
            full_cost >= h.cost(i),
            "row {i}: full {full_cost} below partial {}",
            h.cost(i)
        );
        assert!(
            full_cost >= best,
            "row {i}: a cut candidate would have beaten the best"
        );
        for (k, p) in h.parts(i, 3).iter().enumerate() {
            if let Some(p) = p {
                assert_eq!(
                    f(&a["scenarios"][k]["result"]["cost"]),
                    *p,
                    "row {i} scenario {k}"
                );
            }
        }
    }

    // Early stopping keeps runs independent of the thread count.
    for opt in ["cmaes", "de"] {
        let runs: Vec<Vec<u8>> = ["1", "2"]
            .iter()
            .map(|t| {
                let d = tmp.path().join(format!("{opt}-{t}"));
                tune_env(
                    &obj,
                    &d,
                    &["--optimizer", opt, "--budget", "40", "--seed", "4"],
                    &[("RAYON_NUM_THREADS", t)],
                );
                std::fs::read(d.join("history.csv")).unwrap()
            })
            .collect();
        assert!(
            runs[0] == runs[1],
            "{opt}: early-stop history depends on the thread count"
        );
    }
}

#[test]
fn every_run_is_validated_and_says_so_everywhere() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = write_json(tmp.path(), "small.json", &small_objective());
    let dir = tmp.path().join("run");
    let s = tune(&obj, &dir, &["--budget", "24", "--seed", "3"]);
    let v = &s["validation"];
    assert_eq!(v["flights"], 2);
    assert_eq!(v["set"], "objective");
    for who in ["start", "tuned"] {
        for k in ["mean", "p90", "worst", "diverged"] {
            assert!(v[who][k].is_number(), "{who}.{k}: {v}");
        }
    }
    assert!(v["passed"].is_boolean());
    assert_eq!(read_json(&dir.join("summary.json"))["validation"], *v);
    assert_eq!(read_json(&dir.join("result.json"))["validation"], *v);
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        report.contains("## Validation") && report.contains("| tuned |"),
        "{report}"
    );
    let best = read_json(&dir.join("best.json"));
    let line = best["provenance"]["validation"].as_str().unwrap();
    assert!(
        line.starts_with(if v["passed"] == true {
            "passed"
        } else {
            "FAILED"
        }),
        "{line}"
    );
    // The drawn flights are on disk, and each one flies on its own.
    let flights = read_json(&dir.join("scenarios.json"));
    assert_eq!(flights.as_array().unwrap().len(), 2);
    let entry = format!("{}#1", dir.join("scenarios.json").display());
    let o = quadtune(&["simulate", "--scenario", &entry]);
    let sim: Value =
        serde_json::from_str(&success(&o, "simulate --scenario scenarios.json#1")).unwrap();
    let e = quadtune(&[
        "evaluate",
        path_str(&obj),
        "--gains",
        path_str(&dir.join("best.json")),
    ]);
    let eval: Value = serde_json::from_str(&success(&e, "evaluate")).unwrap();
    // Start gains differ from best, so compare against a run with the start.
    assert_eq!(eval["scenarios"].as_array().unwrap().len(), 2);
    assert!(sim["cost"].is_number());
    // Same seed, same scenarios.json and validation.
    let again = tmp.path().join("again");
    let s2 = tune(
        &obj,
        &again,
        &["--budget", "24", "--seed", "3", "--threads", "1"],
    );
    assert_eq!(s2["validation"], *v);
    assert_eq!(
        std::fs::read_to_string(dir.join("scenarios.json")).unwrap(),
        std::fs::read_to_string(again.join("scenarios.json")).unwrap()
    );
}

/// Exports `file` as `format`: refused (exit 2, nothing written, the flag
/// named), then written with `--allow-unvalidated`. The refusal's stderr,
/// the export, and the allowed run's stderr.
fn refused_then_allowed(file: &Path, format: &str) -> (String, String, String) {
    let o = quadtune(&["export", path_str(file), "--format", format]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{format}: {err}");
    assert!(err.contains("--allow-unvalidated"), "{err}");
    assert!(o.stdout.is_empty());
    let args = [
        "export",
        path_str(file),
        "--format",
        format,
        "--allow-unvalidated",
    ];
    let o = quadtune(&args);
    let text = success(&o, format);
    (err, text, stderr(&o))
}

/// The value of `key` in a C header's provenance comment (` * key:   value`).
fn header_field<'a>(header: &'a str, key: &str) -> &'a str {
    let prefix = format!(" * {key}:");
    header
        .lines()
        .find_map(|l| l.strip_prefix(prefix.as_str()))
        .unwrap_or_else(|| panic!("no {key} in {header}"))
        .trim()
}

#[test]
fn firmware_exports_of_gains_that_failed_validation_need_a_flag() {
    let tmp = tempfile::tempdir().unwrap();
    let failed = json!({
        "fpid": {"kp": [50, 4, 10]},
        "provenance": {"objective": "paper", "controller": "iasmc", "quadtune_version": "0",
                       "validation": "FAILED on 32 stress flights: tuned mean 4.2e5, 11 diverged"}
    });
    let file = write_json(tmp.path(), "best.json", &failed);
    for format in ["c", "rust", "matlab"] {
        let (err, text, warned) = refused_then_allowed(&file, format);
        assert!(err.contains("warning"), "{err}");
        assert!(
            text.contains("FAILED"),
            "{format}: the verdict is in the provenance"
        );
        assert!(warned.contains("warning"));
    }
    // Data formats are written, with the warning.
    let o = quadtune(&["export", path_str(&file), "--format", "yaml"]);
    success(&o, "yaml");
    assert!(stderr(&o).contains("did not pass"));
    // Gains that passed export quietly.
    let mut passed = failed.clone();
    passed["provenance"]["validation"] = json!("passed on 32 stress flights");
    let file = write_json(tmp.path(), "ok.json", &passed);
    let o = quadtune(&["export", path_str(&file), "--format", "c"]);
    success(&o, "c");
    assert!(stderr(&o).is_empty(), "{}", stderr(&o));

    // Gains no run validated (no verdict, or no provenance at all) need the
    // flag too, and their header does not claim a tuning.
    let mut unknown = passed.clone();
    unknown["provenance"]
        .as_object_mut()
        .unwrap()
        .remove("validation");
    let bare = json!({"fpid": {"kp": [6, 6, 12]}});
    for (name, doc) in [("unknown.json", &unknown), ("bare.json", &bare)] {
        let file = write_json(tmp.path(), name, doc);
        let (err, text, warned) = refused_then_allowed(&file, "c");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("no run validated these gains"), "{err}");
        assert!(warned.contains("no run validated"), "{warned}");
        assert_eq!(header_field(&text, "validation"), "(none)", "{text}");
        success(
            &quadtune(&["export", path_str(&file), "--format", "toml"]),
            name,
        );
    }
    let o = quadtune(&[
        "export",
        path_str(&write_json(tmp.path(), "bare2.json", &bare)),
        "--format",
        "c",
        "--allow-unvalidated",
    ]);
    let text = success(&o, "bare");
    assert!(
        header_field(&text, "objective").starts_with("none (gains read from ")
            && header_field(&text, "objective").ends_with("a gain it does not set is the paper's)"),
        "{text}"
    );
    assert!(
        text.contains("#define QT_PROVENANCE_QUADTUNE_VERSION \"none\""),
        "{text}"
    );

    // A provenance that does not read is refused, by its field: it is
    // not the absence of a verdict.
    for (field, value) in [("evaluations", json!(30.0)), ("seed", json!(-1))] {
        let mut broken = failed.clone();
        broken["provenance"][field] = value;
        let file = write_json(tmp.path(), "broken.json", &broken);
        for format in ["c", "json"] {
            let o = quadtune(&["export", path_str(&file), "--format", format]);
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{field} {format}: {err}");
            assert_eq!(err.trim_end().lines().count(), 1, "{err}");
            assert!(err.contains(&format!("provenance.{field}: ")), "{err}");
            assert!(o.stdout.is_empty());
        }
    }
}
