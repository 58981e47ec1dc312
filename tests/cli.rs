//! The `quadtune` binary as a user meets it: output shape, exit codes, errors.

use std::process::{Command, Output};

#[path = "common/cli.rs"]
mod cli_support;

use cli_support::{assert_usage_error, quadtune, quadtune_env, stderr, usage_error};

#[test]
fn simulate_prints_one_json_object_with_the_promised_keys() {
    let o = quadtune(&[
        "simulate",
        "--scenario",
        "gusty",
        "--controller",
        "asmc",
        "--duration",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    for key in [
        "scenario",
        "controller",
        "steps",
        "t_f",
        "diverged",
        "ise_pos",
        "ise_att",
        "tv_att",
        "tv_thr",
        "cost",
        "iae",
        "rms",
        "max",
        "k1_final",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    for key in ["iae", "rms", "max"] {
        for axis in ["x", "y", "z", "phi", "theta", "psi"] {
            assert!(v[key][axis].is_number(), "{key}.{axis}");
        }
    }
    assert_eq!(v["scenario"], "gusty");
    assert_eq!(v["controller"], "asmc");
    assert_eq!(v["steps"], 2000);
    assert_eq!(v["k1_final"].as_array().unwrap().len(), 3);
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    assert_usage_error(
        &["simulate", "--scenario", "windy"],
        &["--scenario", "nominal, mass, gusty, realistic"],
    );
    assert_usage_error(
        &["simulate", "--controller", "pid"],
        &["--controller", "smc, asmc, iasmc"],
    );
    assert_usage_error(&["simulate", "--duration", "-3"], &["--duration", "> 0"]);
    assert_usage_error(&["simulate", "--duration", "nan"], &["--duration"]);
    assert_usage_error(
        &["simulate", "--duration", "1e308"],
        &["duration", "at most"],
    );
    assert_usage_error(&["compare", "--scenario", "x"], &["--scenario"]);
    // A traced flight has its own cap: every step is kept for trace.csv.
    let traced = tempfile::tempdir().unwrap();
    let out = traced.path().join("sim");
    assert_usage_error(
        &[
            "simulate",
            "--duration",
            "86400",
            "--out",
            out.to_str().unwrap(),
        ],
        &["--duration", "--out", "1200"],
    );
    assert!(!out.exists(), "nothing written");
    assert_usage_error(
        &["simulate", "--duration", "1e-9"],
        &["--duration", "one step"],
    );
    let empty = traced.path().join("empty.json");
    std::fs::write(&empty, "[]").unwrap();
    assert_usage_error(
        &["simulate", "--scenario", &format!("{}#0", empty.display())],
        &["--scenario", "holds no scenario"],
    );
    assert_usage_error(
        &["simulate", "--gains", "/nonexistent/gains.json"],
        &["--gains"],
    );

    let dir = tempfile::tempdir().unwrap();
    let bad = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_string_lossy().into_owned()
    };
    let p = bad("eps.json", r#"{"attitude": {"eps": [0.1, -1, 0.1]}}"#);
    assert_usage_error(&["simulate", "--gains", &p], &["attitude.eps[1]", "> 0"]);
    let p = bad("len.json", r#"{"fpid": {"kp": [1, 2]}}"#);
    assert_usage_error(&["simulate", "--gains", &p], &["fpid.kp", "length"]);
    let p = bad("key.json", r#"{"fpid": {"kpp": [1, 2, 3]}}"#);
    assert_usage_error(&["simulate", "--gains", &p], &["fpid.kpp", "unknown field"]);
    let p = bad("fou.json", r#"{"fpid": {"fou": [0.6, 1.2, 0.6]}}"#);
    assert_usage_error(&["simulate", "--gains", &p], &["fpid.fou[1]", "(0, 1]"]);
    let p = bad("syntax.json", "{not json");
    assert_usage_error(&["simulate", "--gains", &p], &["not valid JSON"]);
}

/// clap's own errors are one line too: a negative count names its flag, a
/// missing argument names itself, and so do a conflict and an unknown flag.
#[test]
fn argument_errors_are_one_line_naming_the_argument() {
    assert_usage_error(&["tune", "paper", "--budget", "-1"], &["--budget", "-1"]);
    assert_usage_error(&["tune", "paper", "--seed", "-1"], &["--seed"]);
    assert_usage_error(&["pick", "run", "--index", "-2"], &["--index"]);
    assert_usage_error(&["export", "run"], &["--format"]);
    assert_usage_error(
        &["pick", "run", "--knee", "--min", "ise_pos"],
        &["--knee", "--min"],
    );
    assert_usage_error(&["tune", "paper", "--budgett", "5"], &["--budgett"]);
    // clap's suggestion stays on the line.
    assert_usage_error(&["tunee"], &["tunee", "'tune'"]);
    assert_usage_error(&["tune", "paper", "--budge", "5"], &["--budge", "--budget"]);
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_quadtune"))
            .args(["tune", "--budget", "5"])
            .arg(std::ffi::OsStr::from_bytes(b"paper\xff"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(
            err.contains("UTF-8") && err.contains("argument 4 (after 5)"),
            "{err}"
        );
    }
}

/// An environment variable that is not UTF-8 is named, and is not taken
/// for an unset one: a non-UTF-8 token read as "no token" would have
/// turned authentication off without a word.
#[cfg(unix)]
#[test]
fn a_non_utf8_environment_variable_is_named() {
    use std::os::unix::ffi::OsStrExt;
    let bad = std::ffi::OsStr::from_bytes(b"x\xff");
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().as_os_str();
    // A path may be other bytes: the variable is still the one named.
    let mut data_not_utf8 = tmp.path().join("d").into_os_string();
    data_not_utf8.push(bad);
    let serve = |data: &std::ffi::OsStr| -> Vec<std::ffi::OsString> {
        vec![
            "serve".into(),
            "--data".into(),
            data.into(),
            "--addr".into(),
            "127.0.0.1:0".into(),
        ]
    };
    let worker = |data: &std::ffi::OsStr| -> Vec<std::ffi::OsString> {
        vec!["worker".into(), "--data".into(), data.into()]
    };
    for (var, args) in [
        ("QUADTUNE_STORE", worker(data)),
        ("QUADTUNE_STORE", worker(&data_not_utf8)),
        ("QUADTUNE_TOKEN", serve(data)),
        ("RUST_LOG", serve(data)),
    ] {
        // Under `timeout`: a service that starts anyway fails the test
        // (status 124) instead of hanging it.
        let o = std::process::Command::new("timeout")
            .arg("20")
            .arg(env!("CARGO_BIN_EXE_quadtune"))
            .args(&args)
            .env_remove("QUADTUNE_STORE")
            .env_remove("QUADTUNE_TOKEN")
            .env(var, bad)
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        let err = usage_error(&o, var);
        assert!(err.contains(var) && err.contains("UTF-8"), "{var}: {err}");
        assert!(o.stdout.is_empty(), "{var}: it must not listen");
    }
}

#[test]
fn an_unusable_lane_count_is_one_line_and_exit_2() {
    for bad in ["3", "eight", "8"] {
        let o = quadtune_env(&["simulate", "--duration", "1"], &[("QUADTUNE_LANES", bad)]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        let err = stderr(&o);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(
            err.contains("QUADTUNE_LANES") && err.contains("1 or 4"),
            "{err}"
        );
    }
    let o = quadtune_env(&["simulate", "--duration", "1"], &[("QUADTUNE_LANES", "1")]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn partial_gains_file_changes_only_what_it_names() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.json");
    std::fs::write(&p, r#"{"attitude": {"smc_k1": [0.5, 0.5, 0.5]}}"#).unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["simulate", "--controller", "smc", "--duration", "1"];
        args.extend_from_slice(extra);
        let o = quadtune(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let paper = run(&[]);
    let tuned = run(&["--gains", p.to_str().unwrap()]);
    assert_eq!(paper["k1_final"][0], 2.0);
    assert_eq!(tuned["k1_final"][0], 0.5);
    assert_ne!(paper["tv_att"], tuned["tv_att"]);
}

#[test]
fn compare_prints_a_markdown_table_of_the_three_controllers() {
    let o = quadtune(&["compare", "--scenario", "nominal", "--duration", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8(o.stdout).unwrap();
    let header = out
        .lines()
        .find(|l| l.starts_with("| metric"))
        .expect("table header");
    assert_eq!(header, "| metric | smc | asmc | iasmc |");
    assert!(out.lines().any(|l| l.starts_with("| TV att")));
}

/// Runs quadtune with a stdout whose read end is already closed, so that
/// its first write fails with EPIPE whatever the timing (a pipe still open
/// for a moment would let a short answer through unnoticed).
fn quadtune_closed_stdout(args: &[&str], stdin: Option<&std::path::Path>) -> Output {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let stdin = match stdin {
        Some(p) => std::process::Stdio::from(std::fs::File::open(p).expect("stdin file")),
        None => std::process::Stdio::null(),
    };
    Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .args(args)
        .stdin(stdin)
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("run quadtune")
}

#[test]
fn a_closed_stdout_ends_every_printing_command_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    std::fs::write(path("g.json"), "{}").unwrap();
    std::fs::write(
        path("obj.json"),
        r#"{"name": "pipe", "scenarios": [{"name": "nominal", "duration": 0.5}],
            "space": [{"path": "fpid.kp", "axes": ["x"], "low": 1, "high": 20}]}"#,
    )
    .unwrap();
    // Enough lines that the answers could not all fit in a pipe's buffer.
    std::fs::write(path("lines.jsonl"), "{}\n".repeat(200)).unwrap();

    let (g, obj, run) = (path("g.json"), path("obj.json"), path("run"));
    let cases: Vec<(Vec<&str>, Option<String>)> = vec![
        (vec!["simulate", "--duration", "1"], None),
        (
            vec!["compare", "--scenario", "nominal", "--duration", "1"],
            None,
        ),
        (vec!["export", &g, "--format", "json"], None),
        (vec!["evaluate", &obj, "--gains", &g], None),
        (vec!["evaluate", &obj, "--stdin"], Some(path("lines.jsonl"))),
        (
            vec![
                "tune",
                &obj,
                "--budget",
                "2",
                "--quiet",
                "--no-plots",
                "--out",
                &run,
            ],
            None,
        ),
    ];
    for (args, stdin) in &cases {
        let o = quadtune_closed_stdout(args, stdin.as_deref().map(std::path::Path::new));
        let err = stderr(&o);
        // The chosen convention (see src/cli/stdout.rs): exit 0, nothing said.
        assert_eq!(o.status.code(), Some(0), "{args:?}: {err}");
        assert!(err.is_empty(), "{args:?}: stderr {err:?}");
    }
    // The run directory was written before the summary failed to print.
    assert!(dir.path().join("run").join("best.json").is_file());
}
