//! Running the `quadtune` binary and reading what it leaves, for the tests
//! of the command line (`cli.rs`, `tune_cli.rs`, `pareto_cli.rs`). Each test
//! binary uses only some of these, hence the `dead_code` allowance.
#![allow(dead_code)]

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use serde_json::Value;

pub const BIN: &str = env!("CARGO_BIN_EXE_quadtune");

/// Runs the binary with extra environment variables and no stdin.
pub fn quadtune_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(BIN)
        .args(args)
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .output()
        .expect("run quadtune")
}

pub fn quadtune(args: &[&str]) -> Output {
    quadtune_env(args, &[])
}

/// Runs the binary with `input` on its stdin.
pub fn quadtune_stdin(args: &[&str], input: &str) -> Output {
    quadtune_stdin_bytes(args, input.as_bytes())
}

/// As [`quadtune_stdin`], with input that need not be text.
pub fn quadtune_stdin_bytes(args: &[&str], input: &[u8]) -> Output {
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn quadtune");
    let mut stdin = child.stdin.take().unwrap();
    let input = input.to_owned();
    // Write from another thread so that a large answer cannot deadlock us.
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let out = child.wait_with_output().expect("wait for quadtune");
    writer.join().unwrap().expect("write stdin");
    out
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts success without a panic and returns stdout.
pub fn success(o: &Output, what: &str) -> String {
    let err = stderr(o);
    assert!(o.status.success(), "{what}: {:?}: {err}", o.status);
    assert!(!err.contains("panicked"), "{what}: {err}");
    String::from_utf8(o.stdout.clone()).expect("stdout is UTF-8")
}

/// Asserts exit code 2 with one line on stderr, no panic and no backtrace,
/// and returns that line.
pub fn usage_error(o: &Output, what: &str) -> String {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{what}: {err}");
    assert!(
        !err.contains("panicked") && !err.contains("backtrace"),
        "{what}: {err}"
    );
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{what}: not one line: {err}"
    );
    err
}

/// Bad input: [`usage_error`], the line names every one of `mentions`, and
/// nothing is printed on stdout.
pub fn assert_usage_error(args: &[&str], mentions: &[&str]) -> Output {
    let o = quadtune(args);
    let err = usage_error(&o, &format!("{args:?}"));
    for m in mentions {
        assert!(err.contains(m), "{args:?}: {err:?} does not mention {m:?}");
    }
    assert!(
        o.stdout.is_empty(),
        "{args:?}: stdout {:?}",
        String::from_utf8_lossy(&o.stdout)
    );
    o
}

pub fn path_str(p: &Path) -> &str {
    p.to_str().expect("UTF-8 temp path")
}

pub fn write_json(dir: &Path, name: &str, v: &Value) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_string_pretty(v).unwrap()).unwrap();
    p
}

pub fn read_json(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A JSON number, or a panic naming what it was.
pub fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}
