//! The real `quadtune serve` binary over HTTP, with the real tuning engine.
//!
//! Each test starts `quadtune serve --addr 127.0.0.1:0 --data <tempdir>/data`
//! as a child process, reads the bound address from the first line of its
//! stdout, and talks to it with reqwest's blocking client. The objectives are
//! small inline ones (one `nominal` scenario of 2 simulated seconds, two or
//! three searched gains), so that a job takes seconds; budgets scale with the
//! build profile ([`budget`]) so that a job is neither minutes long in a debug
//! build nor over before it can be observed in a release build.
//!
//! Every child is owned by a [`Server`] (or a [`ChildGuard`]) whose `Drop`
//! kills it, so a failing assertion never leaves a server behind; on a
//! failure the server's stderr is printed. Tests run in parallel, each on its
//! own temporary directory and port 0.

#[path = "common/net.rs"]
mod net;
#[path = "common/postgres.rs"]
mod pg;

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::ExitStatusExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use reqwest::StatusCode;
use reqwest::blocking::{Client, RequestBuilder, Response};
use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_quadtune");
/// How long the server may take to print its address.
const STARTUP: Duration = Duration::from_secs(30);
/// How long a small job may take to reach a state (debug build, both cores
/// shared with the other tests): only reached when something is wrong.
const JOB_WAIT: Duration = Duration::from_secs(300);
/// SIGTERM must end the process within this.
const TERM_DEADLINE: Duration = Duration::from_secs(5);
const POLL: Duration = Duration::from_millis(25);

/// An evaluation budget: `debug` evaluations in a debug build, `release` in
/// an optimised one (about 50 times faster per evaluation).
fn budget(debug: u64, release: u64) -> u64 {
    if cfg!(debug_assertions) {
        debug
    } else {
        release
    }
}

/// A small objective: `nominal` for 2 s, fpid.kp[z] and fpid.kd[z] (and,
/// with `three`, attitude.eps[phi]); the paper's gains are inside the bounds.
fn small_objective(name: &str, three: bool) -> Value {
    let mut space = vec![
        json!({"path": "fpid.kp", "axes": ["z"], "low": 0.5, "high": 50, "scale": "log"}),
        json!({"path": "fpid.kd", "axes": ["z"], "low": 0.3, "high": 40, "scale": "log"}),
    ];
    if three {
        space.push(json!({"path": "attitude.eps", "axes": ["phi"], "low": 0.001, "high": 0.5, "scale": "linear"}));
    }
    json!({
        "name": name,
        "description": "api_binary test objective",
        "scenarios": [{"name": "nominal", "seed": 0, "duration": 2, "weight": 1}],
        "space": space,
        "optimizer": {"name": "cmaes", "budget": 20, "seed": 1},
    })
}

/// [`small_objective`] with three dimensions and 10 s flights, for the
/// tests that kill a job part-way: five times the work of the 2 s flights,
/// so that a job lasts long enough (seconds, since candidates fly in
/// lockstep groups) to be caught a third through.
fn killable_objective(name: &str) -> Value {
    let mut o = small_objective(name, true);
    o["scenarios"][0]["duration"] = 10.into();
    o
}

fn job_body(name: &str, budget: u64, seed: u64) -> Value {
    json!({"objective": small_objective(name, false), "budget": budget, "seed": seed})
}

/// A random search over [`killable_objective`]'s 10 s flights: it never
/// converges early, so it uses its whole budget, a few seconds in either
/// build, long enough to be killed or cancelled while it runs.
fn long_job(name: &str, budget: u64, seed: u64) -> Value {
    json!({
        "objective": killable_objective(name),
        "budget": budget,
        "seed": seed,
        "optimizer": "random",
    })
}

// ------------------------------------------------------------------ processes

/// Kills (SIGKILL) and reaps its child when dropped.
struct ChildGuard(Option<Child>);

impl ChildGuard {
    fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("the child was already reaped")
    }

    fn pid(&self) -> u32 {
        self.0.as_ref().expect("no child").id()
    }

    /// Waits for the child to exit by itself, at most `limit`.
    fn wait_exit(&mut self, limit: Duration) -> Option<(ExitStatus, Duration)> {
        let t = Instant::now();
        loop {
            if let Some(status) = self.child().try_wait().expect("try_wait") {
                return Some((status, t.elapsed()));
            }
            if t.elapsed() > limit {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGKILL (what `Child::kill` sends on Unix) and reap.
    fn kill9(&mut self) -> ExitStatus {
        let child = self.child();
        child.kill().expect("kill -9");
        child.wait().expect("wait")
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// A test's directory: `data/` for the server, logs beside it.
struct TestDir {
    root: tempfile::TempDir,
    logs: AtomicUsize,
}

impl TestDir {
    fn new() -> Self {
        Self {
            root: tempfile::tempdir().expect("tempdir"),
            logs: AtomicUsize::new(0),
        }
    }

    fn data(&self) -> PathBuf {
        self.root.path().join("data")
    }

    fn next_log(&self) -> PathBuf {
        let n = self.logs.fetch_add(1, Ordering::SeqCst);
        self.root.path().join(format!("serve-{n}.stderr"))
    }
}

/// How to start a server.
#[derive(Default, Clone)]
struct Opts {
    args: Vec<String>,
    /// `QUADTUNE_TOKEN` for the child (never inherited from the test's environment).
    env_token: Option<String>,
    /// The token the test client sends.
    client_token: Option<String>,
    /// More environment for the child (`RUST_LOG`, say).
    env: Vec<(&'static str, String)>,
}

/// `quadtune serve` on `--data <dir>/data` with `args`, stdout piped and
/// stderr to a log file.
fn spawn_serve(dir: &TestDir, opts: &Opts) -> (ChildGuard, PathBuf) {
    let log = dir.next_log();
    let stderr = std::fs::File::create(&log).expect("log file");
    let mut cmd = Command::new(BIN);
    cmd.arg("serve")
        .arg("--data")
        .arg(dir.data())
        .args(&opts.args)
        .env_remove("QUADTUNE_TOKEN")
        .env_remove("QUADTUNE_STORE")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(stderr);
    if !opts.args.iter().any(|a| a == "--addr") {
        cmd.args(["--addr", "127.0.0.1:0"]);
    }
    if let Some(t) = &opts.env_token {
        cmd.env("QUADTUNE_TOKEN", t);
    }
    cmd.envs(opts.env.iter().map(|(k, v)| (k, v)));
    let child = cmd.spawn().expect("spawning quadtune serve");
    (ChildGuard(Some(child)), log)
}

/// A running `quadtune serve`.
struct Server {
    child: ChildGuard,
    /// `http://127.0.0.1:PORT`
    base: String,
    /// The address as printed on the first stdout line.
    printed: String,
    client: Client,
    token: Option<String>,
    log: PathBuf,
}

impl Drop for Server {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let log = std::fs::read_to_string(&self.log).unwrap_or_default();
            eprintln!("--- stderr of quadtune serve ({}):\n{log}---", self.base);
        }
        // ChildGuard's own Drop kills the process.
    }
}

/// Reads the first stdout line within [`STARTUP`]; keeps draining the rest.
fn first_line(child: &mut ChildGuard, log: &Path) -> String {
    let stdout = child.child().stdout.take().expect("stdout piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        let first = lines.next().and_then(Result::ok).unwrap_or_default();
        let _ = tx.send(first);
        for _ in lines {}
    });
    match rx.recv_timeout(STARTUP) {
        Ok(line) if !line.is_empty() => line,
        other => panic!(
            "no address line from quadtune serve ({other:?}); stderr:\n{}",
            std::fs::read_to_string(log).unwrap_or_default()
        ),
    }
}

fn client() -> Client {
    Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .expect("reqwest client")
}

impl Server {
    fn start(dir: &TestDir) -> Self {
        Self::start_with(dir, &Opts::default())
    }

    fn start_with(dir: &TestDir, opts: &Opts) -> Self {
        let (mut child, log) = spawn_serve(dir, opts);
        let line = first_line(&mut child, &log);
        let printed = line
            .strip_prefix("quadtune serve: listening on http://")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_owned();
        let port = printed
            .rsplit_once(':')
            .and_then(|(_, p)| p.parse::<u16>().ok())
            .unwrap_or_else(|| panic!("no port in {line:?}"));
        assert_ne!(port, 0, "{line}");
        let server = Server {
            child,
            base: format!("http://127.0.0.1:{port}"),
            printed,
            client: client(),
            token: opts.client_token.clone(),
            log,
        };
        // The address is printed before the store is opened: wait until it answers.
        let deadline = Instant::now() + STARTUP;
        loop {
            let r = server.client.get(server.url("/healthz")).send();
            if r.is_ok_and(|r| r.status() == StatusCode::OK) {
                break;
            }
            assert!(Instant::now() < deadline, "/healthz never answered 200");
            std::thread::sleep(POLL);
        }
        server
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    fn req(&self, method: reqwest::Method, path: &str) -> RequestBuilder {
        let b = self.client.request(method, self.url(path));
        match &self.token {
            Some(t) => b.bearer_auth(t),
            None => b,
        }
    }

    fn get(&self, path: &str) -> Response {
        self.req(reqwest::Method::GET, path)
            .send()
            .unwrap_or_else(|e| panic!("GET {path}: {e}"))
    }

    fn get_ok(&self, path: &str) -> Response {
        let r = self.get(path);
        assert_eq!(r.status(), StatusCode::OK, "GET {path}");
        r
    }

    fn get_json(&self, path: &str) -> Value {
        self.get_ok(path).json().expect("a JSON body")
    }

    fn get_bytes(&self, path: &str) -> Vec<u8> {
        self.get_ok(path).bytes().expect("a body").to_vec()
    }

    fn post(&self, path: &str, body: &Value) -> Response {
        self.req(reqwest::Method::POST, path)
            .json(body)
            .send()
            .unwrap_or_else(|e| panic!("POST {path}: {e}"))
    }

    /// Submits and returns the job id.
    fn submit(&self, body: &Value) -> String {
        let r = self.post("/v1/jobs", body);
        let status = r.status();
        let text = r.text().unwrap_or_default();
        assert_eq!(status, StatusCode::ACCEPTED, "submit: {text}");
        let job: Value = serde_json::from_str(&text).expect("job JSON");
        job["id"].as_str().expect("an id").to_owned()
    }

    fn job(&self, id: &str) -> Value {
        self.get_json(&format!("/v1/jobs/{id}"))
    }

    fn wait_job(&self, id: &str, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + JOB_WAIT;
        loop {
            let job = self.job(id);
            if pred(&job) {
                return job;
            }
            assert!(
                job["status"] != "failed" && job["status"] != "cancelled",
                "job {id} ended while waiting for {what}: {job}"
            );
            assert!(
                Instant::now() < deadline,
                "job {id} never became {what}: {job}"
            );
            std::thread::sleep(POLL);
        }
    }

    fn wait_status(&self, id: &str, status: &str) -> Value {
        self.wait_job(id, status, |j| j["status"] == status)
    }

    /// Running with at least one evaluation recorded.
    fn wait_evaluating(&self, id: &str) -> Value {
        self.wait_job(id, "running with progress", |j| {
            j["status"] == "running" && j["progress"]["evaluations"].as_u64() > Some(0)
        })
    }

    fn pid(&self) -> u32 {
        self.child.pid()
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

fn status_of(job: &Value) -> &str {
    job["status"].as_str().unwrap_or("?")
}

fn header<'a>(r: &'a Response, name: &str) -> &'a str {
    r.headers()
        .get(name)
        .unwrap_or_else(|| panic!("no {name} header"))
        .to_str()
        .expect("ASCII header")
}

const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

fn assert_png(r: Response, what: &str) {
    assert_eq!(r.status(), StatusCode::OK, "{what}");
    assert_eq!(header(&r, "content-type"), "image/png", "{what}");
    let bytes = r.bytes().unwrap();
    assert!(
        bytes.len() > 1000 && bytes.starts_with(PNG_MAGIC),
        "{what}: not a PNG ({} bytes)",
        bytes.len()
    );
}

/// Reads server-sent events until the stream ends: `(event, id, data)`,
/// the id `""` where the event has none.
fn read_events(r: Response) -> Vec<(String, String, Value)> {
    sse_events(r, usize::MAX)
}

/// Server-sent events of `r`, `(event, id, data)`, until the stream ends
/// or up to its `progress_events`-th `progress` event.
fn sse_events(r: Response, progress_events: usize) -> Vec<(String, String, Value)> {
    let mut progress_seen = 0;
    let mut events = Vec::new();
    let (mut name, mut event_id, mut data) = (String::new(), String::new(), String::new());
    for line in BufReader::new(r).lines() {
        let line = line.expect("event stream");
        if let Some(v) = line.strip_prefix("event:") {
            name = v.trim().to_owned();
        } else if let Some(v) = line.strip_prefix("id:") {
            event_id = v.trim().to_owned();
        } else if let Some(v) = line.strip_prefix("data:") {
            data.push_str(v.trim_start());
        } else if line.is_empty() && !name.is_empty() {
            let value = serde_json::from_str(&data).expect("event data is JSON");
            let progress = name == "progress";
            events.push((
                std::mem::take(&mut name),
                std::mem::take(&mut event_id),
                value,
            ));
            data.clear();
            progress_seen += usize::from(progress);
            if progress_seen == progress_events {
                break;
            }
        }
    }
    events
}

// ------------------------------------------------------------------ happy path

#[test]
fn submit_poll_and_fetch_every_artefact() {
    let dir = TestDir::new();
    let s = Server::start(&dir);
    let n = budget(30, 200);
    let body = json!({"objective": small_objective("small", true), "budget": n, "seed": 7});

    let r = s
        .req(reqwest::Method::POST, "/v1/jobs")
        .header("Idempotency-Key", "happy-1")
        .json(&body)
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let location = header(&r, "location").to_owned();
    let job: Value = r.json().unwrap();
    let id = job["id"].as_str().unwrap().to_owned();
    assert_eq!(location, format!("/v1/jobs/{id}"));
    assert!(["queued", "running"].contains(&status_of(&job)), "{job}");
    assert_eq!(job["objective"], "small");
    assert_eq!(job["budget"], n);
    assert_eq!(job["seed"], 7);
    assert_eq!(job["scenarios"], 1);
    assert_eq!(job["sim_seconds_per_eval"], 2.0);
    // The default strategy, written out at submission.
    assert_eq!(
        job["cmaes_strategy"],
        quadtune::optim::Cmaes::DEFAULT_STRATEGY
            .to_string()
            .as_str()
    );

    // The retried submission is the same job.
    let r = s
        .req(reqwest::Method::POST, "/v1/jobs")
        .header("Idempotency-Key", "happy-1")
        .json(&body)
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    assert_eq!(header(&r, "idempotent-replayed"), "true");
    assert_eq!(r.json::<Value>().unwrap()["id"], id.as_str());

    // Events until the end, while it runs.
    let events = s
        .req(reqwest::Method::GET, &format!("/v1/jobs/{id}/events"))
        .timeout(JOB_WAIT)
        .send()
        .unwrap();
    assert_eq!(events.status(), StatusCode::OK);
    assert!(header(&events, "content-type").starts_with("text/event-stream"));
    let events = read_events(events);
    let (last, _, end) = events.last().expect("some events");
    assert_eq!(last, "end", "{events:?}");
    assert_eq!(end["status"], "succeeded");
    assert_eq!(events[0].0, "status");

    let job = s.wait_status(&id, "succeeded");
    // The budget is small enough for CMA-ES not to converge before it is spent.
    assert_eq!(job["attempt"], 1);
    assert_eq!(job["progress"]["evaluations"], n);
    assert_eq!(job["progress"]["fraction"], 1.0);
    assert!(
        job["best_cost"].as_f64().is_some_and(f64::is_finite),
        "{job}"
    );

    // The result: gains (the gains-file schema), the table, scenarios before/after.
    let result = s.get_json(&format!("/v1/jobs/{id}/result"));
    let kp = result["gains"]["fpid"]["kp"]
        .as_array()
        .expect("gains.fpid.kp");
    assert_eq!(kp.len(), 3);
    let kp_z = kp[2].as_f64().unwrap();
    assert!(
        (0.5..=50.0).contains(&kp_z),
        "kp[z] = {kp_z} outside its bounds"
    );
    // Unsearched gains stay the paper's.
    assert_eq!(
        result["gains"]["fpid"]["kp"][0],
        result["baseline_gains"]["fpid"]["kp"][0]
    );
    // What README's `jq -r .table` step shows.
    let table = result["table"].as_str().expect("table");
    assert!(table.lines().count() > 3 && table.contains('|'), "{table}");
    assert!(
        table.starts_with("### Table 4: IT2 fuzzy PID position loop (per axis x, y, z)\n\n| Gain | Axis | Start (paper) | Tuned | Change |\n|:--|:--|--:|--:|--:|\n"),
        "{table}"
    );
    assert_eq!(
        result["summary"]["stop"], "budget exhausted",
        "{}",
        result["summary"]
    );
    assert_eq!(result["summary"]["evaluations"], n);
    assert_eq!(
        result["summary"]["cmaes_strategy"],
        quadtune::optim::Cmaes::DEFAULT_STRATEGY
            .to_string()
            .as_str()
    );
    let scenarios = result["scenarios"].as_array().expect("scenarios");
    assert_eq!(scenarios.len(), 1);
    assert_eq!(scenarios[0]["name"], "nominal");
    for side in ["before", "after"] {
        let cost = scenarios[0][side]["cost"].as_f64();
        assert!(
            cost.is_some_and(|c| c.is_finite() && c >= 0.0),
            "{side}: {}",
            scenarios[0]
        );
    }
    assert_eq!(
        scenarios[0]["after"]["cost"], result["best_cost"],
        "one scenario: its cost is the objective's"
    );
    assert_eq!(scenarios[0]["before"]["cost"], result["baseline_cost"]);
    assert_eq!(result["best_cost"], job["best_cost"]);

    // A job this short does not pass its validation, so the firmware
    // formats are refused (409, naming the parameter that overrides it),
    // as `quadtune export` refuses them; the data formats are not.
    assert_eq!(
        result["validation"]["passed"], false,
        "{}",
        result["validation"]
    );
    for format in ["c", "rust", "matlab", "C"] {
        let r = s.get(&format!("/v1/jobs/{id}/export?format={format}"));
        assert_eq!(r.status(), StatusCode::CONFLICT, "{format}");
        let e: Value = r.json().unwrap();
        assert_eq!(e["error"]["code"], "unvalidated_gains", "{e}");
        assert_eq!(e["error"]["field"], "allow_unvalidated", "{e}");
        assert!(
            e["error"]["message"]
                .as_str()
                .is_some_and(|m| m.contains("did not pass") && m.contains("allow_unvalidated=true")),
            "{e}"
        );
    }
    let r = s.get(&format!(
        "/v1/jobs/{id}/export?format=c&allow_unvalidated=false"
    ));
    assert_eq!(r.status(), StatusCode::CONFLICT);
    let r = s.get(&format!(
        "/v1/jobs/{id}/export?format=c&allow_unvalidated=yes"
    ));
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    let e: Value = r.json().unwrap();
    assert_eq!(e["error"]["field"], "allow_unvalidated", "{e}");
    let allow = "&allow_unvalidated=true";

    // The C header, as a download.
    let r = s.get_ok(&format!("/v1/jobs/{id}/export?format=c{allow}"));
    assert!(
        header(&r, "content-type").starts_with("text/x-c"),
        "{:?}",
        r.headers()
    );
    assert_eq!(
        header(&r, "content-disposition"),
        "attachment; filename=\"quadtune-small.h\""
    );
    let c = r.text().unwrap();
    assert!(
        c.contains("#ifndef QUADTUNE_GAINS_") && c.contains("#endif /* QUADTUNE_GAINS_"),
        "{c}"
    );
    let kp_line = c
        .lines()
        .find(|l| l.starts_with("static const double QT_FPID_KP[3]"))
        .expect("QT_FPID_KP");
    assert!(kp_line.contains(&format!("{kp_z:?} /* z */")), "{kp_line}");

    // Every other format, with its type and file name; the JSON one is the
    // gains file of the result.
    for (format, content_type, ext) in [
        ("json", "application/json", "json"),
        ("toml", "application/toml", "toml"),
        ("yaml", "application/yaml", "yaml"),
        ("rust", "text/x-rust", "rs"),
        ("matlab", "text/x-matlab", "m"),
        ("markdown", "text/markdown", "md"),
        ("csv", "text/csv", "csv"),
    ] {
        let r = s.get_ok(&format!("/v1/jobs/{id}/export?format={format}{allow}"));
        assert!(
            header(&r, "content-type").starts_with(content_type),
            "{format}: {:?}",
            r.headers()
        );
        assert_eq!(
            header(&r, "content-disposition"),
            format!("attachment; filename=\"quadtune-small.{ext}\""),
            "{format}"
        );
        let body = r.text().unwrap();
        assert!(body.len() > 100, "{format}: {body}");
        if format == "json" {
            let gains: Value = serde_json::from_str(&body).unwrap();
            assert_eq!(gains["fpid"], result["gains"]["fpid"], "{body}");
            assert_eq!(gains["attitude"], result["gains"]["attitude"], "{body}");
        }
    }

    // The URL takes every spelling `quadtune export --format` takes (any
    // case, an extension), and answers what the command writes.
    let run_dir = dir.data().join("jobs").join(&id);
    for (spelling, canonical) in [
        ("C", "c"),
        ("h", "c"),
        ("JSON", "json"),
        ("Yaml", "yaml"),
        ("yml", "yaml"),
        ("RS", "rust"),
        ("MarkDown", "markdown"),
    ] {
        let r = s.get_ok(&format!("/v1/jobs/{id}/export?format={spelling}{allow}"));
        let canonical_r = s.get_ok(&format!("/v1/jobs/{id}/export?format={canonical}{allow}"));
        for h in ["content-type", "content-disposition"] {
            assert_eq!(header(&r, h), header(&canonical_r, h), "{spelling}: {h}");
        }
        let body = r.bytes().unwrap();
        assert!(body == canonical_r.bytes().unwrap(), "{spelling}");
        let cli = Command::new(BIN)
            .arg("export")
            .arg(&run_dir)
            .args(["--format", spelling])
            // A job this short does not pass validation; the gate itself
            // is tested in tune_cli.
            .arg("--allow-unvalidated")
            .output()
            .expect("quadtune export");
        assert!(
            cli.status.success(),
            "quadtune export --format {spelling}: {}",
            String::from_utf8_lossy(&cli.stderr)
        );
        assert!(
            cli.stdout == body,
            "--format {spelling}: the command and the API differ"
        );
    }
    let r = s.get(&format!("/v1/jobs/{id}/export?format=pdf"));
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    let e: Value = r.json().unwrap();
    assert_eq!(e["error"]["code"], "unknown_format", "{e}");
    assert_eq!(e["error"]["field"], "format", "{e}");
    assert!(
        e["error"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("json, toml, yaml, c, rust, matlab, markdown, csv")),
        "the message lists the formats: {e}"
    );

    // What a finished job keeps: no figures until one is asked for.
    assert!(run_dir.join("history.csv").is_file());
    for drawn in ["plots", "convergence.png"] {
        assert!(!run_dir.join(drawn).exists(), "{drawn} before any request");
    }

    // The history: a header and one row per evaluation.
    let r = s.get_ok(&format!("/v1/jobs/{id}/history"));
    assert!(header(&r, "content-type").starts_with("text/csv"));
    let csv = r.text().unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len() as u64, n + 1, "{csv}");
    assert!(lines[0].starts_with("index,cost,"), "{}", lines[0]);
    assert!(lines[0].contains("fpid.kp[z]"), "{}", lines[0]);
    assert!(lines[1].starts_with("0,") && lines[n as usize].starts_with(&format!("{},", n - 1)));
    // A long history is kept gzipped (as the server does past 64 KiB) and
    // served as it was written.
    {
        use std::io::Write as _;
        let plain = std::fs::read(run_dir.join("history.csv")).unwrap();
        assert_eq!(plain, csv.as_bytes());
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        gz.write_all(&plain).unwrap();
        std::fs::write(run_dir.join("history.csv.gz"), gz.finish().unwrap()).unwrap();
        std::fs::remove_file(run_dir.join("history.csv")).unwrap();
    }
    let r = s.get_ok(&format!("/v1/jobs/{id}/history"));
    assert!(header(&r, "content-type").starts_with("text/csv"));
    assert_eq!(r.text().unwrap(), csv, "the gzipped history, served");

    // Plots, drawn on the first request: concurrent first requests get the
    // same whole file, drawn once and kept in the run directory.
    let paths = [
        format!("/v1/jobs/{id}/plots/attitude.png?scenario=nominal"),
        format!("/v1/jobs/{id}/plots/convergence.png"),
    ];
    let got: Vec<(usize, Vec<u8>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..6)
            .map(|i| {
                let (s, path) = (&s, &paths[i % 2]);
                scope.spawn(move || {
                    let r = s.get(path);
                    assert_eq!(r.status(), StatusCode::OK, "{path}");
                    assert_eq!(header(&r, "content-type"), "image/png");
                    (i % 2, r.bytes().unwrap().to_vec())
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let kept = [
        std::fs::read(run_dir.join("plots/nominal/attitude.png")).unwrap(),
        std::fs::read(run_dir.join("convergence.png")).unwrap(),
    ];
    for (which, bytes) in got {
        assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 1000);
        assert!(bytes == kept[which], "{}: not the kept file", paths[which]);
    }
    let leftovers: Vec<String> = std::fs::read_dir(&run_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        // The copy marker (`.attempt`) is no leftover.
        .filter(|n| n.starts_with('.') && n != ".attempt")
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    assert_png(
        s.get(&format!("/v1/jobs/{id}/plots/inputs.png?scenario=nominal")),
        "inputs of nominal, cached",
    );
}

/// `POST /v1/evaluate` answers synchronously with the engine's evaluation,
/// queues nothing, uses the gains it is given, and gives the same answer to
/// the same request (a simulation is a pure function of its config).
/// A job's `cmaes_strategy` reaches its optimiser: the same job under the
/// two strategies says which it ran and searches differently; a job of
/// another optimiser has none.
#[test]
fn a_jobs_cmaes_strategy_is_the_one_it_runs() {
    let dir = TestDir::new();
    let s = Server::start(&dir);
    let n = budget(30, 60);
    let with = |strategy: &str| {
        let mut body = job_body("strategy", n, 4);
        body["cmaes_strategy"] = strategy.into();
        s.submit(&body)
    };
    let (tutorial, active) = (with("tutorial"), with("active"));
    let mut random = job_body("strategy", 5, 4);
    random["optimizer"] = "random".into();
    let random = s.submit(&random);
    let mut histories = Vec::new();
    for (id, strategy) in [(&tutorial, "tutorial"), (&active, "active")] {
        let job = s.wait_status(id, "succeeded");
        assert_eq!(job["cmaes_strategy"], strategy, "{job}");
        let result = s.get_json(&format!("/v1/jobs/{id}/result"));
        assert_eq!(result["summary"]["cmaes_strategy"], strategy);
        histories.push(s.get_bytes(&format!("/v1/jobs/{id}/history")));
    }
    // The first generation is the start and samples from the same normal
    // draws, so the runs part once the strategies' updates (or box
    // handling) differ.
    assert_ne!(histories[0], histories[1]);
    let job = s.wait_status(&random, "succeeded");
    assert!(job.get("cmaes_strategy").is_none(), "{job}");
}

#[test]
fn evaluate_answers_synchronously_and_deterministically() {
    let dir = TestDir::new();
    let s = Server::start(&dir);
    let evaluate = |gains: Value| -> Value {
        let body = json!({"objective": small_objective("eval", false), "gains": gains});
        let r = s.post("/v1/evaluate", &body);
        let status = r.status();
        let text = r.text().unwrap_or_default();
        assert_eq!(status, StatusCode::OK, "evaluate: {text}");
        serde_json::from_str(&text).expect("JSON")
    };
    let paper = evaluate(json!({}));
    assert_eq!(paper["objective"], "eval", "{paper}");
    assert_eq!(paper["scenarios"], 1, "{paper}");
    assert_eq!(paper["sim_seconds"], 2.0, "{paper}");
    assert!(paper["elapsed_seconds"].as_f64().is_some_and(|t| t >= 0.0));
    let result = &paper["result"];
    let cost = result["cost"].as_f64().expect("result.cost");
    assert!(cost.is_finite() && cost >= 0.0, "{result}");
    assert_eq!(result["complete"], true, "{result}");
    let scenarios = result["scenarios"].as_array().expect("result.scenarios");
    assert_eq!(scenarios.len(), 1, "{result}");
    assert_eq!(scenarios[0]["label"], "nominal", "{result}");

    assert_eq!(evaluate(json!({}))["result"], paper["result"]);
    let other = evaluate(json!({"fpid": {"kp": [1.0, 1.0, 1.0]}}));
    assert_ne!(
        other["result"]["cost"], paper["result"]["cost"],
        "the gains were not used"
    );
    assert_eq!(s.get_json("/v1/jobs")["jobs"], json!([]));
}

/// `serve --max-flights` caps budget × flights per evaluation: a robust
/// submission above it is a 422 naming the budget and the draws, one at the
/// cap is queued.
#[test]
fn the_flight_cap_refuses_oversized_robust_jobs() {
    let dir = TestDir::new();
    let s = Server::start_with(
        &dir,
        &Opts {
            args: vec!["--max-flights".into(), "1600".into()],
            ..Opts::default()
        },
    );
    // robust.json flies 16 flights per evaluation.
    let r = s.post("/v1/jobs", &json!({"objective": "robust", "budget": 101}));
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let e: Value = r.json().expect("JSON");
    assert_eq!(e["error"]["code"], "too_many_flights", "{e}");
    assert_eq!(e["error"]["field"], "budget", "{e}");
    let message = e["error"]["message"].as_str().unwrap_or_default();
    assert!(
        message.contains("101 × 16 = 1616") && message.contains("1600"),
        "{e}"
    );
    assert!(message.contains("draws"), "{e}");
    // Inline: 40 draws of one scenario at budget 50 is 2000 flights.
    let mut inline = small_objective("drawn", false);
    inline["scenarios"] = json!([{"name": "nominal", "duration": 2, "draws": 40,
        "inertia_scale": [{"uniform": [0.9, 1.1]}, 1, 1]}]);
    let r = s.post("/v1/jobs", &json!({"objective": inline, "budget": 50}));
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let e: Value = r.json().expect("JSON");
    assert_eq!(e["error"]["code"], "too_many_flights", "{e}");
    let r = s.post("/v1/jobs", &json!({"objective": "robust", "budget": 100}));
    assert_eq!(r.status(), StatusCode::ACCEPTED, "at the cap");
    let job: Value = r.json().expect("JSON");
    assert_eq!(
        s.get_json("/v1/jobs")["jobs"].as_array().map(Vec::len),
        Some(1)
    );
    let id = job["id"].as_str().expect("id");
    s.post(&format!("/v1/jobs/{id}/cancel"), &json!({}));
}

// ------------------------------------------------------------------ SIGKILL

#[test]
fn sigkill_keeps_the_queue_reruns_the_running_job_and_keeps_results() {
    let dir = TestDir::new();
    let s = Server::start_with(
        &dir,
        &Opts {
            args: vec!["--jobs".into(), "1".into()],
            ..Opts::default()
        },
    );

    // One job finished before the crash.
    let done = s.submit(&job_body("done", budget(20, 100), 11));
    s.wait_status(&done, "succeeded");
    let done_result = s.get_bytes(&format!("/v1/jobs/{done}/result"));
    let done_header = s.get_bytes(&format!(
        "/v1/jobs/{done}/export?format=c&allow_unvalidated=true"
    ));
    let done_history = s.get_bytes(&format!("/v1/jobs/{done}/history"));

    // Three more: the first runs, the others wait. `twin` is the same
    // request as `interrupted`, to compare the re-run with an uninterrupted run.
    // Random search: it never converges early, so it uses its whole budget
    // (a few seconds in either build).
    let long = budget(40, 2000);
    let long_body = long_job("long", long, 5);
    let interrupted = s.submit(&long_body);
    let twin = s.submit(&long_body);
    let last = s.submit(&job_body("last", budget(20, 100), 6));
    let before = s.wait_evaluating(&interrupted);
    assert_eq!(before["attempt"], 1);
    for id in [&twin, &last] {
        assert_eq!(status_of(&s.job(id)), "queued");
    }

    let mut s = s;
    let status = s.child.kill9();
    assert_eq!(status.signal(), Some(9), "{status:?}");
    // The interrupted job had not finished when it was killed.
    let evaluations_at_kill = before["progress"]["evaluations"].as_u64().unwrap();
    assert!(evaluations_at_kill < long);
    drop(s);

    let s = Server::start_with(
        &dir,
        &Opts {
            args: vec!["--jobs".into(), "1".into()],
            ..Opts::default()
        },
    );
    let j = s.job(&interrupted);
    match status_of(&j) {
        "queued" => assert_eq!(j["attempt"], 1, "{j}"),
        "running" => assert_eq!(j["attempt"], 2, "{j}"),
        other => panic!("the interrupted job is {other} after the restart: {j}"),
    }
    assert_eq!(j["cancel_requested"], false);
    for id in [&twin, &last] {
        let j = s.job(id);
        assert_eq!(status_of(&j), "queued", "{j}");
        assert_eq!(j["attempt"], 0);
    }
    assert!(
        s.stderr().contains("1 interrupted job(s) re-queued"),
        "{}",
        s.stderr()
    );

    // The finished job is untouched, byte for byte.
    let j = s.job(&done);
    assert_eq!(
        (status_of(&j), j["attempt"].as_u64()),
        ("succeeded", Some(1))
    );
    assert!(
        s.get_bytes(&format!("/v1/jobs/{done}/result")) == done_result,
        "result changed"
    );
    assert!(
        s.get_bytes(&format!(
            "/v1/jobs/{done}/export?format=c&allow_unvalidated=true"
        )) == done_header
    );
    assert!(s.get_bytes(&format!("/v1/jobs/{done}/history")) == done_history);

    // Everything runs, in submission order, one at a time.
    let ji = s.wait_status(&interrupted, "succeeded");
    let jt = s.wait_status(&twin, "succeeded");
    let jl = s.wait_status(&last, "succeeded");
    assert_eq!(ji["attempt"], 2, "it ran again: {ji}");
    assert_eq!(
        (jt["attempt"].as_u64(), jl["attempt"].as_u64()),
        (Some(1), Some(1))
    );
    let at = |j: &Value, k: &str| j[k].as_str().unwrap().to_owned();
    assert!(
        at(&ji, "finished_at") <= at(&jt, "started_at"),
        "{ji}\n{jt}"
    );
    assert!(
        at(&jt, "finished_at") <= at(&jl, "started_at"),
        "{jt}\n{jl}"
    );

    // It resumed from its last checkpoint (random search checkpoints):
    // one history row per evaluation, no more.
    let history =
        String::from_utf8(s.get_bytes(&format!("/v1/jobs/{interrupted}/history"))).unwrap();
    assert_eq!(history.lines().count() as u64, long + 1);
    assert_eq!(ji["progress"]["evaluations"], long);
    assert_eq!(ji["optimizer"], "random");
    // And found what an uninterrupted run of the same request finds.
    let ri = s.get_json(&format!("/v1/jobs/{interrupted}/result"));
    let rt = s.get_json(&format!("/v1/jobs/{twin}/result"));
    assert_eq!(ri["gains"], rt["gains"]);
    assert_eq!(ri["best_cost"], rt["best_cost"]);
    assert_eq!(ri["scenarios"], rt["scenarios"]);
    let twin_history = String::from_utf8(s.get_bytes(&format!("/v1/jobs/{twin}/history"))).unwrap();
    assert_eq!(history, twin_history);
}

/// The value of `key=` in a log line (tracing's text format).
fn log_field(line: &str, key: &str) -> Option<u64> {
    let at = line.find(&format!(" {key}="))? + key.len() + 2;
    let digits: String = line[at..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    digits.parse().ok()
}

/// `history.csv` of a finished job's run directory, gzipped or not.
fn run_dir_history(dir: &TestDir, id: &str) -> Vec<u8> {
    let run = dir.data().join("jobs").join(id);
    match std::fs::read(run.join("history.csv")) {
        Ok(bytes) => bytes,
        Err(_) => {
            let gz = std::fs::File::open(run.join("history.csv.gz")).expect("a history");
            let mut out = Vec::new();
            std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(gz), &mut out)
                .expect("gzip");
            out
        }
    }
}

/// A CMA-ES job whose server is SIGKILLed mid-run resumes, on the restarted
/// server (attempt 2), from the checkpoint of its last generation: its
/// `best.json` and `history.csv` are byte for byte those of an uninterrupted
/// run of the same request, and it repeats at most one generation.
#[test]
fn a_killed_job_resumes_from_its_last_checkpoint_byte_identical() {
    killed_job_resumes("cmaes");
}

/// The same for lq-CMA-ES, whose checkpoint carries its surrogate's archive:
/// a resumed model that differed in one point would rank, and so fly,
/// different candidates.
#[test]
fn a_killed_lq_cmaes_job_resumes_byte_identical() {
    killed_job_resumes("lq-cmaes");
}

/// Runs `body` once to the end (the twin), then again on a fresh server of
/// `opts` until a third of its `n` evaluations, and SIGKILLs that server:
/// the twin's id, the killed job's id and the killed server's log.
fn twin_and_killed_a_third_through(
    dir: &TestDir,
    opts: &Opts,
    body: &Value,
    n: u64,
) -> (String, String, String) {
    let mut s = Server::start_with(dir, opts);
    let twin = s.submit(body);
    s.wait_status(&twin, "succeeded");
    let id = s.submit(body);
    s.wait_job(&id, "a third through", |j| {
        j["status"] == "running" && j["progress"]["evaluations"].as_u64() >= Some(n / 3)
    });
    assert_eq!(s.child.kill9().signal(), Some(9));
    let log = s.stderr();
    (twin, id, log)
}

fn killed_job_resumes(optimizer: &str) {
    let dir = TestDir::new();
    let opts = Opts {
        args: vec!["--jobs".into(), "1".into()],
        env: vec![("RUST_LOG", "quadtune=debug".into())],
        ..Opts::default()
    };
    let n = budget(80, 1500);
    let body = json!({
        "objective": killable_objective("resume"),
        "budget": n,
        "seed": 3,
        "optimizer": optimizer,
    });
    let (twin, id, first_log) = twin_and_killed_a_third_through(&dir, &opts, &body, n);
    // What the killed attempt had checkpointed last, read from the store:
    // its log cannot say, since the lines it had not yet written out died
    // with it.
    let db = rusqlite::Connection::open(dir.data().join("quadtune.db")).unwrap();
    let reached: i64 = db
        .query_row(
            "SELECT evaluations FROM job_checkpoints WHERE job_id = ?1",
            [&id],
            |r| r.get(0),
        )
        .expect("the killed attempt left a checkpoint");
    let reached = reached as u64;
    drop(db);

    let s = Server::start_with(&dir, &opts);
    // Soon after it resumed (unless it ended first): its rate counts this
    // attempt's evaluations only, not the checkpoint's too, which made it
    // thousands a second at first.
    let early = s.wait_job(&id, "resumed and evaluating", |j| {
        j["status"] == "succeeded"
            || (j["attempt"] == 2
                && j["status"] == "running"
                && j["progress"]["evaluations"].as_u64() > Some(reached))
    });
    let j = s.wait_status(&id, "succeeded");
    assert_eq!(j["attempt"], 2, "{j}");
    assert_eq!(j["progress"]["evaluations"], n);
    let rate = |j: &Value| j["progress"]["evaluations_per_second"].as_f64();
    let twin_rate = rate(&s.job(&twin)).expect("the twin's rate");
    eprintln!(
        "resume ({optimizer}): {twin_rate:.1}/s uninterrupted; resumed: {:?}/s at {}, {:?}/s at the end",
        rate(&early),
        early["progress"]["evaluations"],
        rate(&j)
    );
    if early["status"] == "running" {
        let r = rate(&early).expect("a rate once it evaluated");
        assert!(
            r <= 4.0 * twin_rate,
            "{r}/s resumed, {twin_rate}/s uninterrupted: {early}"
        );
    }
    // At the end: the rate times the attempt's time is its own evaluations.
    let p = &j["progress"];
    let own = rate(&j).expect("a rate") * p["elapsed_seconds"].as_f64().expect("elapsed");
    assert!(
        (own - (n - reached) as f64).abs() < 0.5,
        "rate × elapsed = {own}, this attempt made {}: {j}",
        n - reached
    );
    assert!(rate(&j).unwrap() <= 4.0 * twin_rate, "{j}");
    let log = s.stderr();
    let resumed = log
        .lines()
        .find(|l| l.contains("resuming from the checkpoint"))
        .unwrap_or_else(|| panic!("the job did not resume:\n{log}"));
    let from = log_field(resumed, "evaluations").expect("evaluations in the log");
    eprintln!(
        "resume ({optimizer}): killed with {reached} evaluations checkpointed of {n}; \
         resumed from {from}"
    );
    assert_eq!(from, reached, "the job resumes from its last checkpoint");
    // This process made the evaluations after the checkpoint, and its
    // metrics count those only (they counted the checkpoint's too).
    assert_eq!(gauge(&s, "quadtune_evaluations_total"), n - reached);
    let j = s.get_json(&format!("/v1/jobs/{id}"));
    assert_eq!(j["optimizer"], optimizer, "{j}");
    let run = |id: &str| dir.data().join("jobs").join(id);
    let best = std::fs::read(run(&id).join("best.json")).unwrap();
    assert!(
        best == std::fs::read(run(&twin).join("best.json")).unwrap(),
        "best.json differs"
    );
    assert!(
        run_dir_history(&dir, &id) == run_dir_history(&dir, &twin),
        "history.csv differs"
    );
    assert!(
        s.get_bytes(&format!("/v1/jobs/{id}/history"))
            == s.get_bytes(&format!("/v1/jobs/{twin}/history"))
    );
    // Checkpoint writes, as logged (milliseconds each).
    let mut ms: Vec<f64> = first_log
        .lines()
        .chain(log.lines())
        .filter(|l| l.contains(" checkpoint ") || l.ends_with("checkpoint"))
        .filter_map(|l| {
            let at = l.find(" ms=")? + 4;
            l[at..].split_whitespace().next()?.parse().ok()
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    if !ms.is_empty() {
        eprintln!(
            "resume ({optimizer}): {} checkpoint writes on SQLite, median {:.3} ms, max {:.3} ms",
            ms.len(),
            ms[ms.len() / 2],
            ms[ms.len() - 1]
        );
    }
}

/// A stored checkpoint that reads but does not fit its job (here: of another
/// dimension) is refused like one of another version: the job starts again
/// from its first evaluation and finds what an uninterrupted run finds,
/// rather than failing every attempt alike.
#[test]
fn a_checkpoint_that_does_not_fit_its_job_is_refused_and_the_job_starts_again() {
    let dir = TestDir::new();
    let opts = Opts {
        args: vec!["--jobs".into(), "1".into()],
        ..Opts::default()
    };
    let n = budget(80, 600);
    let body = json!({"objective": killable_objective("misfit"), "budget": n, "seed": 4});
    let (twin, id, _) = twin_and_killed_a_third_through(&dir, &opts, &body, n);
    let db = rusqlite::Connection::open(dir.data().join("quadtune.db")).unwrap();
    let changed = db
        .execute(
            "UPDATE job_checkpoints SET state = replace(state, '\"dim\":3', '\"dim\":4')
             WHERE job_id = ?1",
            [&id],
        )
        .unwrap();
    assert_eq!(changed, 1, "the killed attempt left a checkpoint");
    drop(db);

    let s = Server::start_with(&dir, &opts);
    let j = s.wait_status(&id, "succeeded");
    assert_eq!(j["attempt"], 2, "{j}");
    let log = s.stderr();
    assert!(
        log.contains("cannot resume from the checkpoint (it has 4 dimensions, the run 3)"),
        "{log}"
    );
    let ri = s.get_json(&format!("/v1/jobs/{id}/result"));
    let rt = s.get_json(&format!("/v1/jobs/{twin}/result"));
    assert_eq!(ri["gains"], rt["gains"]);
    assert_eq!(ri["best_cost"], rt["best_cost"]);
    assert!(
        s.get_bytes(&format!("/v1/jobs/{id}/history"))
            == s.get_bytes(&format!("/v1/jobs/{twin}/history"))
    );
}

// ------------------------------------------------------------------ SIGTERM

#[test]
fn sigterm_exits_quickly_and_requeues_the_running_job() {
    let dir = TestDir::new();
    let mut s = Server::start(&dir);
    // Far more than the test will wait for.
    let id = s.submit(&job_body("endless", 100_000, 3));
    let queued = s.submit(&job_body("after", 20, 4));
    s.wait_evaluating(&id);

    let term = Command::new("kill")
        .arg("-TERM")
        .arg(s.pid().to_string())
        .status()
        .expect("kill -TERM");
    assert!(term.success());
    let exited = s.child.wait_exit(TERM_DEADLINE + Duration::from_secs(10));
    let (status, took) = exited.unwrap_or_else(|| {
        panic!(
            "quadtune serve did not exit after SIGTERM; stderr:\n{}",
            s.stderr()
        )
    });
    assert!(
        status.success(),
        "exit status {status:?}; stderr:\n{}",
        s.stderr()
    );
    assert!(
        took <= TERM_DEADLINE,
        "SIGTERM took {took:?} to exit; stderr:\n{}",
        s.stderr()
    );
    eprintln!("SIGTERM with a job running: exited in {took:?}");
    drop(s);

    let s = Server::start(&dir);
    let j = s.job(&id);
    match status_of(&j) {
        // Re-queued by the shutdown (attempt 1), claimed again by the new server (attempt 2).
        "queued" => assert_eq!(j["attempt"], 1, "{j}"),
        "running" => assert_eq!(j["attempt"], 2, "{j}"),
        other => panic!("after SIGTERM and a restart the job is {other}: {j}"),
    }
    assert_eq!(j["cancel_requested"], false, "{j}");
    assert!(j["error"].is_null(), "{j}");
    // Nothing to recover at startup: the shutdown re-queued it itself.
    assert!(
        !s.stderr().contains("interrupted job(s) re-queued"),
        "{}",
        s.stderr()
    );
    assert_eq!(status_of(&s.job(&queued)), "queued");
    // It runs again (from its last checkpoint).
    let j = s.wait_evaluating(&id);
    assert_eq!(j["attempt"], 2, "{j}");
    // A client that followed attempt 1 and reconnects gets the evaluations
    // it missed: the same in every attempt.
    let deadline = Instant::now() + JOB_WAIT;
    loop {
        let events = events_to_first_progress(&s, &id, "1.1");
        let numbers = match events.last() {
            Some((name, _, data)) if name == "progress" => recent_numbers(data),
            _ => Vec::new(),
        };
        if numbers.first() == Some(&2) {
            assert!(numbers.windows(2).all(|w| w[1] == w[0] + 1), "{numbers:?}");
            break;
        }
        assert!(
            Instant::now() < deadline,
            "attempt 1's evaluations were not replayed: {events:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // Done with it: a user cancel is what makes it `cancelled`.
    let r = s.post(&format!("/v1/jobs/{id}/cancel"), &json!({}));
    assert!(r.status().is_success(), "{:?}", r.text());
    let j = s.wait_status(&id, "cancelled");
    assert_eq!(j["cancel_requested"], true);
}

// ------------------------------------------------------------------ queue

/// `--jobs 1 --max-queue N`: the server for the queue tests.
fn queue_opts(max_queue: u32) -> Opts {
    Opts {
        args: ["--jobs", "1", "--max-queue", &max_queue.to_string()]
            .map(String::from)
            .to_vec(),
        ..Opts::default()
    }
}

/// Submits a job far longer than any test and waits until it runs, so that
/// every later submission stays queued behind it (`--jobs 1`).
fn occupy_the_slot(s: &Server) -> String {
    let id = s.submit(&job_body("blocker", 100_000, 1));
    s.wait_status(&id, "running");
    id
}

/// Cancels the blocker and waits until it stopped (it would otherwise hold
/// a core until the server is killed).
fn release_the_slot(s: &Server, id: &str) {
    let r = s.post(&format!("/v1/jobs/{id}/cancel"), &json!({}));
    assert_eq!(r.status(), StatusCode::ACCEPTED, "{:?}", r.text());
    s.wait_status(id, "cancelled");
}

#[test]
fn a_full_queue_is_429_with_retry_after() {
    let dir = TestDir::new();
    let s = Server::start_with(&dir, &queue_opts(2));
    assert!(
        s.get_ok("/metrics")
            .text()
            .unwrap()
            .lines()
            .any(|l| l == "quadtune_queue_limit 2"),
        "--max-queue did not reach the service"
    );
    // The running job does not count against the limit: two more fit.
    let blocker = occupy_the_slot(&s);
    let queued: Vec<String> = (0..2)
        .map(|i| s.submit(&job_body("queued", 5, i)))
        .collect();

    let r = s.post("/v1/jobs", &job_body("one-too-many", 5, 9));
    assert_eq!(r.status(), StatusCode::TOO_MANY_REQUESTS);
    assert_eq!(header(&r, "retry-after"), "10");
    let body: Value = r.json().unwrap();
    assert_eq!(body["error"]["code"], "queue_full", "{body}");
    assert!(
        body["error"].get("field").is_some_and(Value::is_null),
        "{body}"
    );
    assert!(
        body["error"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("2 jobs are queued")),
        "{body}"
    );
    // The refused submission created nothing.
    let list = s.get_json("/v1/jobs");
    assert_eq!(list["jobs"].as_array().map(Vec::len), Some(3), "{list}");

    // A cancelled queued job frees its place.
    let r = s.post(&format!("/v1/jobs/{}/cancel", queued[0]), &json!({}));
    assert_eq!(r.status(), StatusCode::OK);
    s.submit(&job_body("fits-again", 5, 10));
    let r = s.post("/v1/jobs", &job_body("one-too-many", 5, 11));
    assert_eq!(r.status(), StatusCode::TOO_MANY_REQUESTS);

    release_the_slot(&s, &blocker);
}

#[test]
fn cancelling_a_queued_job_cancels_it_at_once_and_it_never_runs() {
    let dir = TestDir::new();
    let s = Server::start_with(&dir, &queue_opts(10));
    let blocker = occupy_the_slot(&s);
    let victim = s.submit(&job_body("victim", 5, 2));
    assert_eq!(status_of(&s.job(&victim)), "queued");

    // Queued: cancelled at once (200, not 202), never started.
    let r = s.post(&format!("/v1/jobs/{victim}/cancel"), &json!({}));
    assert_eq!(r.status(), StatusCode::OK);
    let j: Value = r.json().unwrap();
    assert_eq!(status_of(&j), "cancelled", "{j}");
    assert_eq!(j["attempt"], 0, "{j}");
    assert!(j["started_at"].is_null(), "{j}");
    // Again: still 200, nothing changes.
    let r = s.post(&format!("/v1/jobs/{victim}/cancel"), &json!({}));
    assert_eq!(r.status(), StatusCode::OK);

    // Free the slot. Jobs are claimed in submission order, so once `after`
    // (submitted later) has run, the victim would have run before it.
    let after = s.submit(&job_body("after", 5, 3));
    release_the_slot(&s, &blocker);
    s.wait_status(&after, "succeeded");

    let j = s.job(&victim);
    assert_eq!(status_of(&j), "cancelled", "{j}");
    assert_eq!(j["attempt"], 0, "{j}");
    assert!(j["started_at"].is_null(), "{j}");
    assert_eq!(j["progress"]["evaluations"], 0, "{j}");
    assert!(
        !dir.data().join("jobs").join(&victim).exists(),
        "the cancelled job got a run directory"
    );
    let r = s.get(&format!("/v1/jobs/{victim}/result"));
    assert_eq!(r.status(), StatusCode::CONFLICT);
    assert_eq!(r.json::<Value>().unwrap()["error"]["code"], "no_result");
    // Two runs started in this process: the blocker and `after`.
    let metrics = s.get_ok("/metrics").text().unwrap();
    assert!(
        metrics
            .lines()
            .any(|l| l == "quadtune_jobs_started_total 2"),
        "{metrics}"
    );
}

#[test]
fn max_queue_max_attempts_and_max_flights_must_be_at_least_one() {
    let dir = TestDir::new();
    // (`--jobs 0` is an API-only node: see the role tests.)
    for flag in ["--max-queue", "--max-attempts", "--max-flights"] {
        let (status, out, err) = refused_start(&dir, &[flag, "0"], None);
        assert_eq!(status.code(), Some(2), "{flag}: {status:?}, stderr {err:?}");
        assert_eq!(out, "", "{flag}: it must not listen");
        assert_eq!(err.lines().count(), 1, "{flag}: one line: {err:?}");
        assert!(
            err.starts_with("error: ") && err.contains(flag) && err.contains("at least 1"),
            "{err:?}"
        );
        assert!(!dir.data().join("quadtune.db").exists(), "{flag}");
    }
}

/// A store that cannot be opened, or an objectives directory that is not
/// one, is refused before the port is announced: a launcher reading the
/// first line of stdout is never told of a service that then fails.
#[test]
fn a_store_or_objectives_it_cannot_use_is_refused_before_listening() {
    let dir = TestDir::new();
    let junk = dir.data().with_file_name("junk.db");
    std::fs::write(&junk, "not a database").unwrap();
    let store = format!("sqlite:{}", junk.display());
    let missing = dir.data().with_file_name("no-such-objectives");
    let cases: [(Vec<&str>, &str); 2] = [
        (vec!["--store", &store], "--store"),
        (
            vec!["--objectives", missing.to_str().unwrap()],
            "--objectives",
        ),
    ];
    for (args, flag) in cases {
        let (status, out, err) = refused_start(&dir, &args, None);
        assert_eq!(
            status.code(),
            Some(2),
            "{args:?}: {status:?}, stderr {err:?}"
        );
        assert_eq!(out, "", "{args:?}: it must not listen");
        assert_eq!(err.lines().count(), 1, "{args:?}: one line: {err:?}");
        assert!(err.starts_with("error: ") && err.contains(flag), "{err:?}");
    }
    // A worker is told the same, before it logs a start or claims a job.
    let o = Command::new(BIN)
        .args(["worker", "--store", &store, "--data"])
        .arg(dir.data())
        .env_remove("QUADTUNE_STORE")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .output()
        .expect("run quadtune worker");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "worker: {err:?}");
    assert_eq!(err.lines().count(), 1, "worker: one line: {err:?}");
    assert!(
        err.starts_with("error: --store") && err.contains("cannot be opened"),
        "{err:?}"
    );
}

// ------------------------------------------------------------------ bad input

struct Case {
    what: &'static str,
    method: reqwest::Method,
    path: String,
    body: Option<Vec<u8>>,
    status: u16,
    code: &'static str,
    field: Option<&'static str>,
}

fn post_case(
    what: &'static str,
    body: Value,
    status: u16,
    code: &'static str,
    field: Option<&'static str>,
) -> Case {
    Case {
        what,
        method: reqwest::Method::POST,
        path: "/v1/jobs".into(),
        body: Some(body.to_string().into_bytes()),
        status,
        code,
        field,
    }
}

fn evaluate_case(
    what: &'static str,
    body: Value,
    status: u16,
    code: &'static str,
    field: Option<&'static str>,
) -> Case {
    Case {
        path: "/v1/evaluate".into(),
        ..post_case(what, body, status, code, field)
    }
}

fn get_case(
    what: &'static str,
    path: String,
    status: u16,
    code: &'static str,
    field: Option<&'static str>,
) -> Case {
    Case {
        what,
        method: reqwest::Method::GET,
        path,
        body: None,
        status,
        code,
        field,
    }
}

/// The small objective with `edit` applied.
fn objective_with(edit: impl FnOnce(&mut Value)) -> Value {
    let mut o = small_objective("bad", false);
    edit(&mut o);
    o
}

/// Sends every case; returns the descriptions of those that did not get the
/// expected status, code and field.
fn run_cases(s: &Server, cases: &[Case]) -> Vec<String> {
    let mut failures = Vec::new();
    for c in cases {
        let mut req = s.req(c.method.clone(), &c.path);
        if let Some(b) = &c.body {
            req = req
                .header("content-type", "application/json")
                .body(b.clone());
        }
        let resp = req.send().unwrap_or_else(|e| panic!("{}: {e}", c.what));
        let status = resp.status().as_u16();
        let json_type = resp
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .is_some_and(|t| t.starts_with("application/json"));
        let body: Value = resp.json().unwrap_or(Value::Null);
        let e = &body["error"];
        // serde's own words ("expected struct SubmitBody", "u64", "at line
        // 1 column 9") are not the contract's.
        let message = e["message"].as_str().unwrap_or("");
        let internal = [
            "struct ", "u64", "usize", "f64", " line ", "column", "sequence",
        ]
        .iter()
        .find(|w| message.contains(*w));
        if let Some(w) = internal {
            failures.push(format!("{}: the message says {w:?}: {message}", c.what));
        }
        let ok = status == c.status
            && json_type
            && e["code"] == c.code
            && e["field"].as_str() == c.field
            && e.get("field").is_some()
            && e["message"].as_str().is_some_and(|m| !m.is_empty());
        if !ok {
            failures.push(format!(
                "{}: expected {} {} {:?}, got {status} {body}",
                c.what, c.status, c.code, c.field
            ));
        }
    }
    failures
}

#[test]
fn bad_input_to_the_real_engine_is_a_4xx_naming_the_field() {
    let dir = TestDir::new();
    let s = Server::start(&dir);
    let unknown_id = "0123456789abcdef0123456789abcdef";
    let scenarios = |n: u64| -> Value {
        (0..n)
            .map(|i| json!({"name": "nominal", "seed": i, "duration": 1}))
            .collect()
    };
    let big = objective_with(|o| o["description"] = "x".repeat(1024 * 1024 + 1).into());

    #[rustfmt::skip]
    let mut cases = vec![
        post_case("inverted bounds",
            json!({"objective": objective_with(|o| { o["space"][0]["low"] = 50.into(); o["space"][0]["high"] = 0.5.into(); })}),
            422, "invalid_objective", Some("objective.space[0].low")),
        post_case("inverted bounds of one of three axes",
            json!({"objective": objective_with(|o| o["space"][0] = json!({"path": "fpid.kp", "low": [9, 1, 1], "high": 5}))}),
            422, "invalid_objective", Some("objective.space[0].low[0]")),
        post_case("inverted bounds on all three axes",
            json!({"objective": objective_with(|o| o["space"][0] = json!({"path": "fpid.kp", "low": 9, "high": 5}))}),
            422, "invalid_objective", Some("objective.space[0].low[0]")),
        evaluate_case("evaluate: inverted bounds",
            json!({"objective": objective_with(|o| o["space"][0] = json!({"path": "fpid.kp", "low": 9, "high": 5})), "gains": {}}),
            422, "invalid_objective", Some("objective.space[0].low[0]")),
        post_case("equal bounds",
            json!({"objective": objective_with(|o| { o["space"][1]["low"] = 3.into(); o["space"][1]["high"] = 3.into(); })}),
            422, "invalid_objective", Some("objective.space[1].low")),
        post_case("unknown scenario",
            json!({"objective": objective_with(|o| o["scenarios"][0]["name"] = "windy".into())}),
            422, "invalid_objective", Some("objective.scenarios[0].name")),
        post_case("unknown optimizer",
            json!({"objective": small_objective("bad", false), "optimizer": "gradient-descent"}),
            422, "unknown_optimizer", Some("optimizer")),
        post_case("unknown optimizer in the objective",
            json!({"objective": objective_with(|o| o["optimizer"]["name"] = "bfgs".into())}),
            422, "invalid_objective", Some("objective.optimizer.name")),
        post_case("budget 0",
            json!({"objective": small_objective("bad", false), "budget": 0}),
            422, "invalid_budget", Some("budget")),
        post_case("budget 100001",
            json!({"objective": small_objective("bad", false), "budget": 100_001}),
            422, "limit_exceeded", Some("budget")),
        post_case("negative budget",
            json!({"objective": small_objective("bad", false), "budget": -1}),
            422, "invalid_budget", Some("budget")),
        post_case("a budget past what a u64 holds",
            json!({"objective": small_objective("bad", false), "budget": 1e30}),
            422, "limit_exceeded", Some("budget")),
        post_case("budget of the wrong type",
            json!({"objective": small_objective("bad", false), "budget": "ten"}),
            422, "invalid_request", Some("budget")),
        post_case("two weights of 1e308 (their sum overflows)",
            json!({"objective": objective_with(|o| o["scenarios"] = json!([
                {"name": "nominal", "duration": 1, "weight": 1e308}, {"name": "gusty", "duration": 1, "weight": 1e308}]))}),
            422, "invalid_objective", Some("objective.scenarios[0].weight")),
        post_case("a budget with a fraction",
            json!({"objective": small_objective("bad", false), "budget": 1.5}),
            422, "invalid_budget", Some("budget")),
        post_case("a body that is an array",
            json!([1, 2]),
            422, "invalid_request", None),
        post_case("a missing objective",
            json!({"budget": 3}),
            422, "invalid_request", Some("objective")),
        post_case("seed of the wrong type",
            json!({"objective": small_objective("bad", false), "seed": [1]}),
            422, "invalid_request", Some("seed")),
        evaluate_case("evaluate: 601 simulated seconds",
            json!({"objective": objective_with(|o| o["scenarios"][0]["duration"] = 601.into()), "gains": {}}),
            422, "limit_exceeded", Some("objective")),
        evaluate_case("evaluate: gains of the wrong type",
            json!({"objective": small_objective("bad", false), "gains": [1, 2]}),
            422, "invalid_request", Some("gains")),
        evaluate_case("evaluate: an unknown gain",
            json!({"objective": small_objective("bad", false), "gains": {"fpid": {"kq": [1, 1, 1]}}}),
            422, "invalid_gains", Some("gains.fpid.kq")),
        evaluate_case("evaluate: no gains",
            json!({"objective": small_objective("bad", false)}),
            422, "invalid_request", Some("gains")),
        post_case("700 simulated seconds per evaluation",
            json!({"objective": objective_with(|o| o["scenarios"][0]["duration"] = 700.into())}),
            422, "limit_exceeded", Some("objective")),
        post_case("601 simulated seconds over two scenarios",
            json!({"objective": objective_with(|o| o["scenarios"] = json!([
                {"name": "nominal", "duration": 300}, {"name": "gusty", "duration": 301}]))}),
            422, "limit_exceeded", Some("objective")),
        post_case("17 scenarios",
            json!({"objective": objective_with(|o| o["scenarios"] = scenarios(17))}),
            422, "limit_exceeded", Some("objective.scenarios")),
        post_case("negative duration",
            json!({"objective": objective_with(|o| o["scenarios"][0]["duration"] = (-2).into())}),
            422, "invalid_objective", Some("objective.scenarios[0].duration")),
        post_case("unknown gains path",
            json!({"objective": objective_with(|o| o["space"][0]["path"] = "fpid.nope".into())}),
            422, "invalid_objective", Some("objective.space[0].path")),
        post_case("unknown axis",
            json!({"objective": objective_with(|o| o["space"][0]["axes"] = json!(["w"]))}),
            422, "invalid_objective", Some("objective.space[0].axes[0]")),
        post_case("unknown objective field",
            json!({"objective": objective_with(|o| o["colour"] = "red".into())}),
            422, "invalid_objective", Some("objective.colour")),
        post_case("unknown request field",
            json!({"objective": small_objective("bad", false), "priority": 1}),
            422, "invalid_request", Some("priority")),
        post_case("unknown objective name",
            json!({"objective": "nope"}),
            422, "unknown_objective", Some("objective")),
        post_case("objective name that is a path",
            json!({"objective": "../../etc/passwd"}),
            422, "invalid_objective_name", Some("objective")),
        post_case("body over 1 MiB",
            json!({"objective": big}),
            413, "payload_too_large", None),
        Case {
            what: "malformed JSON",
            method: reqwest::Method::POST,
            path: "/v1/jobs".into(),
            body: Some(b"{\"objective\": ".to_vec()),
            status: 400,
            code: "invalid_json",
            field: None,
        },
    ];
    for (what, path) in [
        ("unknown job", format!("/v1/jobs/{unknown_id}")),
        (
            "result of an unknown job",
            format!("/v1/jobs/{unknown_id}/result"),
        ),
        (
            "export of an unknown job",
            format!("/v1/jobs/{unknown_id}/export?format=c"),
        ),
        (
            "history of an unknown job",
            format!("/v1/jobs/{unknown_id}/history"),
        ),
        (
            "plot of an unknown job",
            format!("/v1/jobs/{unknown_id}/plots/convergence.png"),
        ),
        (
            "events of an unknown job",
            format!("/v1/jobs/{unknown_id}/events"),
        ),
        (
            "a job id that is not one",
            "/v1/jobs/..%2Fquadtune.db".to_owned(),
        ),
    ] {
        cases.push(get_case(what, path, 404, "job_not_found", Some("id")));
    }
    // A key given twice: which value was meant is not guessed (serde_json
    // would keep the last), wherever in the body it is.
    for (what, path, body, field) in [
        (
            "a budget given twice",
            "/v1/jobs",
            r#"{"objective": "paper", "budget": 5, "budget": 50000}"#.to_owned(),
            "budget",
        ),
        (
            "a key given twice in an inline objective",
            "/v1/jobs",
            {
                let text = small_objective("twice", false).to_string();
                let i = text.find(r#""scenarios""#).unwrap();
                format!(
                    r#"{{"objective": {}"name": "again", {}}}"#,
                    &text[..i],
                    &text[i..]
                )
            },
            "objective.name",
        ),
        (
            "a gain given twice",
            "/v1/evaluate",
            r#"{"objective": "paper", "gains": {"fpid": {"kp": [1, 1, 1], "kp": [2, 2, 2]}}}"#
                .to_owned(),
            "gains.fpid.kp",
        ),
        // A number no double holds: serde_json refuses it with a line and
        // a column; the answer names the field, as for any other value.
        (
            "a budget of 1e400",
            "/v1/jobs",
            r#"{"objective": "paper", "budget": 1e400}"#.to_owned(),
            "budget",
        ),
        (
            "a gain of -1e400",
            "/v1/evaluate",
            r#"{"objective": "paper", "gains": {"fpid": {"kp": [1, -1e400, 1]}}}"#.to_owned(),
            "gains.fpid.kp[1]",
        ),
    ] {
        cases.push(Case {
            what,
            method: reqwest::Method::POST,
            path: path.into(),
            body: Some(body.into_bytes()),
            status: 422,
            code: "invalid_request",
            field: Some(field),
        });
    }
    cases.push(Case {
        what: "cancel of an unknown job",
        method: reqwest::Method::POST,
        path: format!("/v1/jobs/{unknown_id}/cancel"),
        body: None,
        status: 404,
        code: "job_not_found",
        field: Some("id"),
    });

    let failures = run_cases(&s, &cases);
    assert!(
        failures.is_empty(),
        "{} of {} case(s) failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );

    // None of that was queued, and the server still serves.
    let list = s.get_json("/v1/jobs");
    assert_eq!(list["jobs"], json!([]), "{list}");
    assert_eq!(s.get("/healthz").status(), StatusCode::OK);
    // A valid submission after all that is accepted (the cases were not
    // refused for some other reason).
    let id = s.submit(&job_body("good", 5, 1));
    assert_eq!(s.job(&id)["budget"], 5);
    // `type: integer` in the contract: 6.0 and 7e0 are the integers 6 and 7.
    let mut body = job_body("whole", 5, 1);
    body["budget"] = json!(6.0);
    body["seed"] = json!(7e0);
    let id = s.submit(&body);
    assert_eq!(s.job(&id)["budget"], 6);
    // Bodies as written (serde_json would write 1e30 otherwise).
    let answer = |body: &'static str| {
        s.req(reqwest::Method::POST, "/v1/jobs")
            .header("content-type", "application/json")
            .body(body)
            .send()
            .unwrap()
            .text()
            .unwrap()
    };
    let text = answer(r#"{"objective": "paper", "budget": 1.5}"#);
    assert!(text.contains("a whole number from 1 to 100000"), "{text}");
    // Past what a u64 holds: the service's limit, not the type's range.
    let text = answer(r#"{"objective": "paper", "budget": 1e30}"#);
    assert!(text.contains("over the limit of 100000"), "{text}");
    assert!(!s.stderr().contains("panicked"), "{}", s.stderr());
}

/// The budget limit also holds for the budget an inline objective brings
/// (`optimizer.budget`), and it should name that field.
#[test]
fn budget_limit_in_an_inline_objective_names_its_field() {
    let dir = TestDir::new();
    let s = Server::start(&dir);
    let cases = [post_case(
        "objective.optimizer.budget 100001",
        json!({"objective": objective_with(|o| o["optimizer"]["budget"] = 100_001.into())}),
        422,
        "limit_exceeded",
        Some("objective.optimizer.budget"),
    )];
    let failures = run_cases(&s, &cases);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// An objective file of `--objectives` is read as `quadtune tune` reads
/// one: a key it gives twice is refused by its path when the objective is
/// named, and the file is neither listed nor served.
#[test]
fn a_served_objective_file_with_a_key_given_twice_is_refused() {
    let dir = TestDir::new();
    let objectives = dir.root.path().join("objectives");
    std::fs::create_dir(&objectives).unwrap();
    let text = small_objective("twice", false).to_string();
    let once = text.replace(r#""budget":20"#, r#""budget":20000"#);
    let twice = text.replace(r#""budget":20"#, r#""budget":20000,"budget":5"#);
    assert_ne!(twice, text);
    std::fs::write(objectives.join("once.json"), &once).unwrap();
    std::fs::write(objectives.join("twice.json"), &twice).unwrap();
    let s = Server::start_with(
        &dir,
        &Opts {
            args: vec!["--objectives".into(), objectives.display().to_string()],
            ..Opts::default()
        },
    );
    let cases = [
        post_case(
            "a named objective with a key given twice",
            json!({"objective": "twice"}),
            422,
            "invalid_objective",
            Some("objective.optimizer.budget"),
        ),
        get_case(
            "the file itself",
            "/v1/objectives/twice".into(),
            404,
            "objective_not_found",
            Some("name"),
        ),
    ];
    let failures = run_cases(&s, &cases);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let names: Vec<String> = s.get_json("/v1/objectives")["objectives"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["name"].as_str().unwrap().to_owned())
        .collect();
    assert!(names.contains(&"once".to_owned()), "{names:?}");
    assert!(!names.contains(&"twice".to_owned()), "{names:?}");
    assert_eq!(
        s.get_json("/v1/objectives/once")["optimizer"]["budget"],
        20000
    );
}

// ------------------------------------------------------------------ slow clients

/// A raw HTTP answer: status line, lowercased headers, body.
struct RawAnswer {
    status_line: String,
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

fn parse_raw(bytes: &[u8]) -> RawAnswer {
    let text = String::from_utf8_lossy(bytes);
    let (head, body) = text
        .split_once("\r\n\r\n")
        .unwrap_or_else(|| panic!("not an HTTP answer: {text:?}"));
    let mut lines = head.lines();
    let status_line = lines.next().unwrap_or_default().to_owned();
    let headers = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_owned()))
        .collect();
    RawAnswer {
        status_line,
        headers,
        body: body.as_bytes().to_vec(),
    }
}

/// A client that promises 100 bytes and sends 10 gets `408` with the API's
/// error body once the body timeout passed, and the connection is closed:
/// it is not held open for as long as the client keeps quiet.
#[test]
fn a_body_shorter_than_its_content_length_is_408_and_closed() {
    use quadtune::api::limits::BODY_READ_TIMEOUT;
    use std::io::Write as _;

    let dir = TestDir::new();
    let s = Server::start(&dir);
    let addr = s.base.strip_prefix("http://").unwrap();
    let mut sock = std::net::TcpStream::connect(addr).expect("connect");
    let patience = BODY_READ_TIMEOUT + Duration::from_secs(10);
    sock.set_read_timeout(Some(patience)).unwrap();
    let body = b"{\"objectiv";
    assert_eq!(body.len(), 10);
    let started = Instant::now();
    write!(
        sock,
        "POST /v1/jobs HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: 100\r\n\r\n"
    )
    .unwrap();
    sock.write_all(body).unwrap();
    // Until the server closes the connection: a read timeout here is the bug.
    let (answer, closed) = net::read_until_closed(&mut sock);
    if let Err(e) = closed {
        panic!(
            "no answer and still open after {patience:?} ({e}); got {:?}",
            String::from_utf8_lossy(&answer)
        );
    }
    let took = started.elapsed();

    let a = parse_raw(&answer);
    assert!(
        a.status_line.starts_with("HTTP/1.1 408 "),
        "{}",
        a.status_line
    );
    let has = |k: &str, v: &str| {
        a.headers
            .iter()
            .any(|(hk, hv)| hk == k && hv.starts_with(v))
    };
    assert!(has("connection", "close"), "{:?}", a.headers);
    assert!(has("content-type", "application/json"), "{:?}", a.headers);
    let e: Value = serde_json::from_slice(&a.body).expect("a JSON body");
    assert_eq!(e["error"]["code"], "request_timeout", "{e}");
    assert!(e["error"].get("field").is_some_and(Value::is_null), "{e}");
    // It was the body timeout that answered, not something sooner.
    assert!(
        took + Duration::from_millis(100) >= BODY_READ_TIMEOUT,
        "answered after {took:?}"
    );
    // The server is fine and queued nothing.
    assert_eq!(s.get_json("/v1/jobs")["jobs"], json!([]));
}

/// Sends `raw` on a new connection and reads until the server closes it.
fn raw_exchange(addr: &str, raw: &[u8]) -> RawAnswer {
    use std::io::Write as _;
    let mut sock = std::net::TcpStream::connect(addr).expect("connect");
    sock.set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    // A refused head may be answered before all of it is sent.
    let _ = sock.write_all(raw);
    let (answer, closed) = net::read_until_closed(&mut sock);
    if let Err(e) = closed {
        panic!(
            "no close within 20 s ({e}); got {:?}",
            String::from_utf8_lossy(&answer)
        );
    }
    parse_raw(&answer)
}

/// Heads that hyper refuses before axum sees them get the contract's JSON
/// error, not hyper's empty body, and so does a URL over the limit.
#[test]
fn a_refused_request_head_gets_the_json_error_body() {
    use quadtune::api::limits::{MAX_HEAD_BYTES, MAX_HEADERS, MAX_URL_BYTES};

    let dir = TestDir::new();
    let s = Server::start(&dir);
    let addr = s.base.strip_prefix("http://").unwrap().to_owned();
    let ok = "GET /v1/jobs HTTP/1.1\r\nHost: t\r\n";
    let many: String = (0..=MAX_HEADERS)
        .map(|i| format!("x-h{i}: 1\r\n"))
        .collect();
    let cases: Vec<(&str, Vec<u8>, u16, &str)> = vec![
        (
            "a Content-Length that is not a number",
            b"POST /v1/jobs HTTP/1.1\r\nHost: t\r\nContent-Length: abc\r\n\r\n".to_vec(),
            400,
            "malformed_request",
        ),
        (
            "two different Content-Lengths",
            b"POST /v1/jobs HTTP/1.1\r\nHost: t\r\nContent-Length: 2\r\nContent-Length: 3\r\n\r\n{}"
                .to_vec(),
            400,
            "malformed_request",
        ),
        (
            "a malformed request line",
            b"GE\x01T /v1/jobs HTTP/1.1\r\nHost: t\r\n\r\n".to_vec(),
            400,
            "malformed_request",
        ),
        (
            "a header name with a space",
            format!("{ok}Bad Header: 1\r\nConnection: close\r\n\r\n").into(),
            400,
            "malformed_request",
        ),
        (
            "more headers than the limit",
            format!("{ok}{many}\r\n").into(),
            431,
            "request_head_too_large",
        ),
        (
            // hyper checks its buffer only while a head is incomplete: a
            // head between one and two buffers may fit in the last read.
            "a head over twice the limit",
            format!("{ok}x-big: {}\r\n\r\n", "a".repeat(2 * MAX_HEAD_BYTES)).into(),
            431,
            "request_head_too_large",
        ),
        (
            "a 64 KiB URL",
            format!("GET /v1/jobs?{} HTTP/1.1\r\nHost: t\r\n\r\n", "a".repeat(64 * 1024)).into(),
            414,
            "uri_too_long",
        ),
        (
            "a URL over the limit that hyper lets through",
            format!(
                "GET /v1/jobs?{} HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n",
                "a".repeat(MAX_URL_BYTES)
            )
            .into(),
            414,
            "uri_too_long",
        ),
    ];
    for (what, raw, status, code) in &cases {
        let a = raw_exchange(&addr, raw);
        assert!(
            a.status_line.starts_with(&format!("HTTP/1.1 {status} ")),
            "{what}: {}",
            a.status_line
        );
        let has = |k: &str, v: &str| {
            a.headers
                .iter()
                .any(|(hk, hv)| hk == k && hv.starts_with(v))
        };
        assert!(
            has("content-type", "application/json"),
            "{what}: {:?}",
            a.headers
        );
        let e: Value = serde_json::from_slice(&a.body).unwrap_or_else(|err| {
            panic!("{what}: body {:?}: {err}", String::from_utf8_lossy(&a.body))
        });
        assert_eq!(e["error"]["code"], *code, "{what}: {e}");
        assert!(
            e["error"]["message"]
                .as_str()
                .is_some_and(|m| !m.is_empty()),
            "{what}: {e}"
        );
        assert!(
            e["error"].get("field").is_some_and(Value::is_null),
            "{what}: {e}"
        );
    }

    // The second request of a keep-alive connection: the first answer is
    // untouched, the refusal of the second gets the body too.
    let raw = format!("{ok}\r\nPOST /v1/jobs HTTP/1.1\r\nHost: t\r\nContent-Length: x\r\n\r\n");
    let mut sock = std::net::TcpStream::connect(&addr).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    std::io::Write::write_all(&mut sock, raw.as_bytes()).unwrap();
    let (answer, closed) = net::read_until_closed(&mut sock);
    closed.expect("closed after the refusal");
    let text = String::from_utf8_lossy(&answer);
    let second = text
        .find("HTTP/1.1 400 ")
        .unwrap_or_else(|| panic!("{text}"));
    assert!(text.starts_with("HTTP/1.1 200 "), "{text}");
    assert!(
        text[..second].ends_with(r#"{"jobs":[],"next_cursor":null}"#),
        "{text}"
    );
    let refusal = parse_raw(text[second..].as_bytes());
    let e: Value = serde_json::from_slice(&refusal.body).expect("JSON");
    assert_eq!(e["error"]["code"], "malformed_request", "{text}");

    // And the server still answers.
    assert_eq!(s.get_json("/v1/jobs")["jobs"], json!([]));
}

// ------------------------------------------------------------------ token

fn assert_unauthorized(r: Response, what: &str) {
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "{what}");
    assert!(
        header(&r, "www-authenticate").starts_with("Bearer"),
        "{what}"
    );
    let body: Value = r.json().unwrap();
    assert_eq!(body["error"]["code"], "unauthorized", "{what}: {body}");
}

#[test]
fn the_token_guards_everything_but_healthz() {
    let dir = TestDir::new();
    let s = Server::start_with(
        &dir,
        &Opts {
            env_token: Some("secret".into()),
            client_token: Some("secret".into()),
            ..Opts::default()
        },
    );
    let anon = client();
    let url = |p: &str| s.url(p);

    let r = anon.get(url("/healthz")).send().unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.json::<Value>().unwrap()["status"], "ok");

    let unknown = "/v1/jobs/0123456789abcdef0123456789abcdef";
    for path in [
        "/v1/jobs",
        "/v1/objectives",
        "/v1/objectives/paper",
        "/metrics",
        unknown,
        "/v1/nothing",
    ] {
        assert_unauthorized(anon.get(url(path)).send().unwrap(), path);
    }
    assert_unauthorized(
        anon.post(url("/v1/jobs"))
            .json(&job_body("anon", 5, 1))
            .send()
            .unwrap(),
        "POST /v1/jobs",
    );
    for bad in [
        "Bearer secrets",
        "Bearer secre",
        "Bearer SECRET",
        "Basic secret",
        "secret",
        "Bearer",
    ] {
        let r = anon
            .get(url("/v1/objectives"))
            .header("authorization", bad)
            .send()
            .unwrap();
        assert_unauthorized(r, bad);
    }
    // With the token.
    for good in ["Bearer secret", "bearer secret"] {
        let r = anon
            .get(url("/v1/objectives"))
            .header("authorization", good)
            .send()
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{good}");
    }
    let objectives = s.get_json("/v1/objectives");
    assert!(
        objectives["objectives"]
            .as_array()
            .unwrap()
            .iter()
            .any(|o| o["name"] == "paper"),
        "{objectives}"
    );
    let id = s.submit(&job_body("authorised", 5, 1));
    assert_eq!(s.get("/metrics").status(), StatusCode::OK);
    // The anonymous submission created nothing.
    let list = s.get_json("/v1/jobs");
    let ids: Vec<&str> = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|j| j["id"].as_str())
        .collect();
    assert_eq!(ids, vec![id.as_str()]);
}

#[test]
fn a_token_file_works_like_the_environment_variable() {
    let dir = TestDir::new();
    let file = dir.root.path().join("token");
    std::fs::write(&file, "from-file\n").unwrap();
    {
        use std::os::unix::fs::PermissionsExt as _;
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o644)).unwrap();
    }
    let s = Server::start_with(
        &dir,
        &Opts {
            args: vec!["--token-file".into(), file.display().to_string()],
            client_token: Some("from-file".into()),
            ..Opts::default()
        },
    );
    assert_unauthorized(client().get(s.url("/v1/jobs")).send().unwrap(), "no token");
    let r = client()
        .get(s.url("/v1/jobs"))
        .bearer_auth("from-file\n")
        .send();
    // A newline cannot be in a header value; reqwest refuses to send it.
    assert!(r.is_err() || r.unwrap().status() == StatusCode::UNAUTHORIZED);
    assert_eq!(s.get_json("/v1/jobs")["jobs"], json!([]));
    // The file is readable by others (0644 here): the token is not secret.
    assert!(
        s.stderr().contains("warning: the token file") && s.stderr().contains("0644"),
        "{}",
        s.stderr()
    );
}

#[test]
fn a_private_token_file_gets_no_warning_and_two_authorization_headers_are_refused() {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = TestDir::new();
    let file = dir.root.path().join("token");
    std::fs::write(&file, "secret\n").unwrap();
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();
    let s = Server::start_with(
        &dir,
        &Opts {
            args: vec!["--token-file".into(), file.display().to_string()],
            client_token: Some("secret".into()),
            ..Opts::default()
        },
    );
    assert!(!s.stderr().contains("warning"), "{}", s.stderr());
    // Which of two credentials counts is the server's guess: refuse both.
    for (first, second) in [
        ("Bearer secret", "Bearer wrong"),
        ("Bearer wrong", "Bearer secret"),
        ("Bearer secret", "Bearer secret"),
    ] {
        let r = client()
            .get(s.url("/v1/jobs"))
            .header("authorization", first)
            .header("authorization", second)
            .send()
            .unwrap();
        assert_eq!(r.status(), StatusCode::BAD_REQUEST, "{first} + {second}");
        let body: Value = r.json().unwrap();
        assert_eq!(body["error"]["code"], "ambiguous_credentials", "{body}");
        assert_eq!(body["error"]["field"], "Authorization", "{body}");
    }
    assert_eq!(s.get_json("/v1/jobs")["jobs"], json!([]));
}

/// Runs `quadtune serve` that is expected to refuse to start: (exit status, stdout, stderr).
fn refused_start(
    dir: &TestDir,
    args: &[&str],
    token: Option<&str>,
) -> (ExitStatus, String, String) {
    let mut cmd = Command::new(BIN);
    cmd.arg("serve")
        .arg("--data")
        .arg(dir.data())
        .args(args)
        .env_remove("QUADTUNE_TOKEN")
        .env_remove("QUADTUNE_STORE")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if let Some(t) = token {
        cmd.env("QUADTUNE_TOKEN", t);
    }
    let mut child = ChildGuard(Some(cmd.spawn().expect("spawn")));
    let (status, _) = child
        .wait_exit(STARTUP)
        .unwrap_or_else(|| panic!("quadtune serve {args:?} kept running"));
    let (mut out, mut err) = (String::new(), String::new());
    let c = child.child();
    c.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status, out, err)
}

#[test]
fn a_non_loopback_address_needs_a_token() {
    let dir = TestDir::new();
    for (args, token) in [
        (["--addr", "0.0.0.0:0"], None),
        (["--addr", "[::]:0"], None),
        (["--addr", "0.0.0.0:0"], Some("")),
        (["--addr", "127.0.0.1:0"], Some("  ")),
    ] {
        let (status, out, err) = refused_start(&dir, &args, token);
        let what = format!("{args:?} with token {token:?}");
        assert_eq!(status.code(), Some(2), "{what}: {status:?}, stderr {err:?}");
        assert_eq!(out, "", "{what}: it must not listen");
        assert_eq!(err.lines().count(), 1, "{what}: one line: {err:?}");
        assert!(err.starts_with("error: "), "{what}: {err:?}");
        assert!(err.contains("token"), "{what}: {err:?}");
        if token.is_none() {
            assert!(err.contains("refusing to listen"), "{what}: {err:?}");
        }
    }
    // Nothing was created for a server that refused to start.
    assert!(!dir.data().join("quadtune.db").exists());

    // A token for a non-loopback address has at least 32 characters.
    let (status, out, err) = refused_start(&dir, &["--addr", "0.0.0.0:0"], Some("secret"));
    assert_eq!(status.code(), Some(2), "short token: {err:?}");
    assert_eq!(out, "");
    assert!(err.contains("at least 32 characters"), "{err:?}");
    assert!(!dir.data().join("quadtune.db").exists());

    // With a long enough token the same address is fine.
    let long = "s".repeat(32);
    let s = Server::start_with(
        &dir,
        &Opts {
            args: vec!["--addr".into(), "0.0.0.0:0".into()],
            env_token: Some(long.clone()),
            client_token: Some(long),
            ..Opts::default()
        },
    );
    assert!(s.printed.starts_with("0.0.0.0:"), "{}", s.printed);
    assert_eq!(s.get_json("/v1/jobs")["jobs"], json!([]));
}

/// `--log-format json`: every stderr line is one JSON object, and what a
/// job's thread logs carries the job's span (id, attempt).
#[test]
fn the_json_log_has_a_span_per_job() {
    let dir = TestDir::new();
    let opts = Opts {
        args: vec!["--log-format".into(), "json".into()],
        ..Opts::default()
    };
    let s = Server::start_with(&dir, &opts);
    let id = s.submit(&job_body("logged", budget(4, 10), 1));
    s.wait_status(&id, "succeeded");
    let log = s.stderr();
    let lines: Vec<Value> = log
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    assert!(
        lines.iter().any(|l| l["span"]["name"] == "job"
            && l["span"]["id"] == id.as_str()
            && l["span"]["attempt"] == 1),
        "no line in the span of job {id}:\n{log}"
    );

    let (status, out, err) = refused_start(&dir, &["--log-format", "xml"], None);
    assert_eq!(status.code(), Some(2), "{status:?}, stderr {err:?}");
    assert_eq!(out, "");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err:?}");
    assert!(
        err.contains("--log-format") && err.contains("text, json"),
        "{err:?}"
    );
}

// ------------------------------------------------------------------ retention

fn delete(s: &Server, id: &str) -> Response {
    s.req(reqwest::Method::DELETE, &format!("/v1/jobs/{id}"))
        .send()
        .unwrap_or_else(|e| panic!("DELETE {id}: {e}"))
}

fn error_code(r: Response) -> (u16, String) {
    let status = r.status().as_u16();
    let e: Value = r.json().expect("a JSON error");
    (
        status,
        e["error"]["code"].as_str().unwrap_or_default().to_owned(),
    )
}

fn jobs_opts(extra: &[&str]) -> Opts {
    let mut args = vec!["--jobs".to_owned(), "1".to_owned()];
    args.extend(extra.iter().map(|a| a.to_string()));
    Opts {
        args,
        ..Opts::default()
    }
}

/// `DELETE /v1/jobs/{id}` takes a finished job's row and files, once (then
/// 404), and refuses queued and running ones; `--retain` deletes finished
/// jobs at start and periodically, never queued or running ones.
#[test]
fn finished_jobs_are_deleted_on_request_and_by_retention() {
    let dir = TestDir::new();
    let s = Server::start_with(&dir, &jobs_opts(&[]));
    let done = s.submit(&job_body("done", budget(10, 40), 1));
    s.wait_status(&done, "succeeded");
    let run_dir = dir.data().join("jobs").join(&done);
    assert!(run_dir.join("history.csv").is_file());

    let blocker = occupy_the_slot(&s);
    let queued = s.submit(&job_body("queued", budget(10, 40), 2));
    assert_eq!(
        error_code(delete(&s, &blocker)),
        (409, "job_not_finished".into())
    );
    assert_eq!(
        error_code(delete(&s, &queued)),
        (409, "job_not_finished".into())
    );
    assert_eq!(status_of(&s.job(&queued)), "queued");

    let r = delete(&s, &done);
    assert_eq!(r.status(), StatusCode::NO_CONTENT, "{:?}", r.text());
    assert!(!run_dir.exists(), "its run directory is gone");
    assert_eq!(
        error_code(s.get(&format!("/v1/jobs/{done}"))),
        (404, "job_not_found".into())
    );
    // A second DELETE: the job is gone, and it says so.
    assert_eq!(error_code(delete(&s, &done)), (404, "job_not_found".into()));
    let listed = s.get_json("/v1/jobs");
    assert!(!listed.to_string().contains(&done), "{listed}");

    // Retention at start: the finished ones (the blocker, cancelled, and
    // the queued job, which ran after it) go; the job running at the crash
    // stays, and runs again.
    release_the_slot(&s, &blocker);
    s.wait_status(&queued, "succeeded");
    let blocker2 = occupy_the_slot(&s);
    let mut s = s;
    s.child.kill9();
    drop(s);
    std::thread::sleep(Duration::from_millis(1100));
    let s = Server::start_with(&dir, &jobs_opts(&["--retain", "1s", "--sweep-every", "1s"]));
    for gone in [&blocker, &queued] {
        let r = s.get(&format!("/v1/jobs/{gone}"));
        assert_eq!(error_code(r), (404, "job_not_found".into()));
        assert!(!dir.data().join("jobs").join(gone).exists());
    }
    let j = s.job(&blocker2);
    assert!(matches!(status_of(&j), "queued" | "running"), "{j}");

    // Periodically: once cancelled (finished), the blocker goes within a
    // few sweeps.
    release_the_slot(&s, &blocker2);
    let deadline = Instant::now() + Duration::from_secs(30);
    while s.get(&format!("/v1/jobs/{blocker2}")).status() != StatusCode::NOT_FOUND {
        assert!(
            Instant::now() < deadline,
            "retention never deleted {blocker2}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(s.stderr().contains("retention: deleted"), "{}", s.stderr());
}

#[test]
fn bad_retention_flags_name_the_flag_and_the_form() {
    let dir = TestDir::new();
    for (args, flag, form) in [
        (["--retain", "soon"], "--retain", "30d"),
        (["--retain", "0s"], "--retain", "at least 1s"),
        (["--max-disk", "lots"], "--max-disk", "500MB"),
        (["--max-disk", "0"], "--max-disk", "at least 1 byte"),
    ] {
        let (status, out, err) = refused_start(&dir, &args, None);
        assert_eq!(status.code(), Some(2), "{args:?}: {status:?}, {err:?}");
        assert_eq!(out, "", "it must not listen");
        assert_eq!(err.lines().count(), 1, "one line: {err:?}");
        assert!(
            err.contains(flag) && err.contains(form),
            "{args:?}: {err:?}"
        );
    }
}

// ------------------------------------------------------------------ trade-off jobs

#[test]
fn a_trade_off_job_serves_its_front_its_plots_and_picked_exports() {
    let dir = TestDir::new();
    let s = Server::start(&dir);
    let mut objective = small_objective("front", true);
    objective["objectives"] = json!([{"metric": "ise_pos"}, {"metric": "tv_att"}]);
    objective["optimizer"] = json!({"budget": 40, "seed": 2});
    objective["validation"] = json!({"scenarios": [{"name": "nominal", "duration": 2}]});
    // A single-cost optimiser for it is refused at submission, naming the field.
    let r = s.post(
        "/v1/jobs",
        &json!({"objective": objective.clone(), "optimizer": "cmaes"}),
    );
    assert!(r.status().is_client_error(), "{}", r.status());
    let id = s.submit(&json!({"objective": objective, "budget": 400}));
    // The progress events carry the hypervolume so far (the last one at
    // least: it is published whatever the interval).
    let events = read_events(s.get(&format!("/v1/jobs/{id}/events")));
    let hv: Vec<f64> = events
        .iter()
        .filter(|(name, _, _)| name == "progress")
        .filter_map(|(_, _, d)| d["hypervolume"].as_f64())
        .collect();
    assert!(!hv.is_empty(), "{events:?}");
    assert!(hv.windows(2).all(|w| w[1] >= w[0]), "{hv:?}");
    let job = s.wait_status(&id, "succeeded");
    assert_eq!(job["optimizer"], "nsga2", "{job}");
    let front = s.get_json(&format!("/v1/jobs/{id}/pareto"));
    let points = front["points"].as_array().unwrap();
    assert!(!points.is_empty());
    assert_eq!(front["metrics"], json!(["ise_pos", "tv_att"]));
    assert!(front["hypervolume"].as_f64().unwrap() > 0.0);
    assert_png(
        s.get(&format!("/v1/jobs/{id}/plots/pareto.png")),
        "pareto.png",
    );
    assert_png(
        s.get(&format!("/v1/jobs/{id}/plots/hypervolume.png")),
        "hypervolume.png",
    );
    // A plain export is the knee; pick=min:tv_att is the last point.
    let knee = front["knee"].as_u64().unwrap() as usize;
    let plain: Value = s.get_json(&format!("/v1/jobs/{id}/export?format=json"));
    assert_eq!(plain["fpid"], points[knee]["gains"]["fpid"]);
    let picked: Value = s.get_json(&format!("/v1/jobs/{id}/export?format=json&pick=min:tv_att"));
    assert_eq!(picked["fpid"], points[points.len() - 1]["gains"]["fpid"]);
    assert!(
        picked["provenance"]["pick"]
            .as_str()
            .unwrap()
            .starts_with("min tv_att of")
    );
    let knee_pick: Value = s.get_json(&format!("/v1/jobs/{id}/export?format=json&pick=knee"));
    assert_eq!(knee_pick["fpid"], plain["fpid"]);
    // A condition no point satisfies: 422 naming `where`.
    let r = s.get(&format!(
        "/v1/jobs/{id}/export?format=json&pick=min:ise_pos&where=tv_att%3C%3D1e-12"
    ));
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let e: Value = r.json().unwrap();
    assert_eq!(e["error"]["field"], "where", "{e}");
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains("no point of the front satisfies it"),
        "{e}"
    );
    let r = s.get(&format!("/v1/jobs/{id}/export?format=json&pick=best"));
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    let e: Value = r.json().unwrap();
    assert_eq!(e["error"]["field"], "pick", "{e}");
    // A single-cost job has no front.
    let single = s.submit(&job_body("single", 6, 1));
    s.wait_status(&single, "succeeded");
    let r = s.get(&format!("/v1/jobs/{single}/pareto"));
    assert_eq!(r.status(), StatusCode::CONFLICT);
    let r = s.get(&format!("/v1/jobs/{single}/export?format=json&pick=knee"));
    assert_eq!(r.status(), StatusCode::CONFLICT);
    let e: Value = r.json().unwrap();
    assert_eq!(e["error"]["code"], "no_front", "{e}");
}

/// The real binary on a PostgreSQL store (a fresh schema): jobs run and
/// their results are served; SIGKILLed while a job runs, a restarted server
/// finds its queue in PostgreSQL and reruns the job (attempt 2); nothing is
/// written to the default SQLite file.
#[test]
fn serve_on_postgres_runs_jobs_and_keeps_them_across_a_sigkill() {
    let Some(schema) = pg::fresh_schema("serve_on_postgres") else {
        return;
    };
    let dir = TestDir::new();
    let opts = Opts {
        args: vec!["--store".into(), schema.url.clone()],
        ..Opts::default()
    };
    let s = Server::start_with(&dir, &opts);
    let done = s.submit(&job_body("pg_done", budget(20, 100), 11));
    let finished = s.wait_status(&done, "succeeded");
    assert_eq!(finished["attempt"], 1);
    let result = s.get_bytes(&format!("/v1/jobs/{done}/result"));

    let long_body = long_job("pg_long", budget(40, 2000), 5);
    let interrupted = s.submit(&long_body);
    let queued = s.submit(&job_body("pg_last", budget(20, 100), 6));
    let before = s.wait_evaluating(&interrupted);
    assert_eq!(before["attempt"], 1);
    assert_eq!(status_of(&s.job(&queued)), "queued");
    let mut s = s;
    assert_eq!(s.child.kill9().signal(), Some(9));
    drop(s);

    let s = Server::start_with(&dir, &opts);
    let rerun = s.wait_status(&interrupted, "succeeded");
    assert_eq!(rerun["attempt"], 2, "{rerun}");
    s.wait_status(&queued, "succeeded");
    assert_eq!(s.get_bytes(&format!("/v1/jobs/{done}/result")), result);
    let listed = s.get_json("/v1/jobs");
    assert_eq!(listed["jobs"].as_array().map(Vec::len), Some(3), "{listed}");
    assert!(
        !dir.data().join("quadtune.db").exists(),
        "the jobs went to SQLite, not PostgreSQL"
    );
}

/// A `--store` that is not one, from the flag or from `QUADTUNE_STORE`, is
/// refused with exit 2 and one line naming the flag and the valid forms;
/// an unreachable PostgreSQL is exit 1 with one line; neither prints the
/// password.
#[test]
fn a_bad_store_is_refused_with_one_line_and_no_password() {
    let dir = TestDir::new();
    let (status, _, err) = refused_start(&dir, &["--store", "mysql://qt:hunter2@h/db"], None);
    assert_eq!(status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("--store") && err.contains("sqlite:PATH"),
        "{err}"
    );
    assert!(!err.contains("hunter2"), "{err}");

    let mut cmd = Command::new(BIN);
    cmd.args(["serve", "--addr", "127.0.0.1:0", "--data"])
        .arg(dir.data())
        .env("QUADTUNE_STORE", "postgres://qt:hunter2@127.0.0.1:1/db")
        .env_remove("QUADTUNE_TOKEN")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = ChildGuard(Some(cmd.spawn().expect("spawn")));
    let (status, _) = child
        .wait_exit(STARTUP)
        .expect("serve on an unreachable PostgreSQL kept running");
    let mut err = String::new();
    let c = child.child();
    c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert_eq!(status.code(), Some(1), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("cannot connect to PostgreSQL") && err.contains("127.0.0.1:1"),
        "{err}"
    );
    assert!(!err.contains("hunter2"), "{err}");
}

// ------------------------------------------------------------------ roles

/// Lease and heartbeat of the workers of the role tests: a quick heartbeat,
/// so that a cancel arrives within a second; a lease that even the busiest
/// test machine renews in time (a killed worker's lease is released by the
/// next worker of the host at its start, without waiting for it).
const QUICK_HEARTBEAT: [&str; 4] = ["--lease", "10s", "--heartbeat", "200ms"];

/// `quadtune worker --data <dir>/data` with `args` (the store too, unless
/// the default SQLite file of `--data` is meant), stderr to a log file.
struct Worker {
    child: ChildGuard,
    log: PathBuf,
}

impl Worker {
    fn start(dir: &TestDir, args: &[&str]) -> Self {
        Self::start_at(dir, &dir.data(), args)
    }

    /// A worker whose `--data` is `data`.
    fn start_at(dir: &TestDir, data: &Path, args: &[&str]) -> Self {
        let log = dir.next_log();
        let stderr = std::fs::File::create(&log).expect("log file");
        let child = Command::new(BIN)
            .arg("worker")
            .arg("--data")
            .arg(data)
            .args(args)
            .env_remove("QUADTUNE_STORE")
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("spawning quadtune worker");
        Worker {
            child: ChildGuard(Some(child)),
            log,
        }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("--- stderr of quadtune worker:\n{}---", self.stderr());
        }
    }
}

/// The value of an unlabelled gauge in `/metrics`.
fn gauge(s: &Server, name: &str) -> u64 {
    let text = s.get_ok("/metrics").text().unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("no {name} in /metrics:\n{text}"))
}

fn wait_gauge(s: &Server, name: &str, want: u64) {
    let deadline = Instant::now() + STARTUP;
    while gauge(s, name) != want {
        assert!(Instant::now() < deadline, "{name} never became {want}");
        std::thread::sleep(POLL);
    }
}

/// An API-only node and one worker on the store `store` (the flags for
/// both), each with its own `--data`, as on two machines: the worker runs
/// what the API node takes, the API node serves its progress (GET and SSE),
/// every artefact from the store (result, history, exports, plots, the
/// front's absence), and a cancel that reaches the worker.
fn an_api_node_and_a_worker_share_the_store(dir: &TestDir, store: &[&str]) {
    let api_args: Vec<String> = ["--jobs", "0"]
        .iter()
        .chain(store)
        .map(|s| s.to_string())
        .collect();
    let s = Server::start_with(
        dir,
        &Opts {
            args: api_args,
            ..Opts::default()
        },
    );
    assert_eq!(gauge(&s, "quadtune_job_slots"), 0);
    assert_eq!(gauge(&s, "quadtune_workers_alive"), 0);
    // Nothing runs it yet: an API-only node has no dispatcher.
    let n = budget(40, 1500);
    let body = long_job("roles", n, 7);
    let id = s.submit(&body);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(status_of(&s.job(&id)), "queued");
    // Subscribed before the worker starts: every event comes from the store.
    let events = s
        .req(reqwest::Method::GET, &format!("/v1/jobs/{id}/events"))
        .timeout(JOB_WAIT)
        .send()
        .unwrap();
    let reader = std::thread::spawn(move || read_events(events));

    let worker_args: Vec<&str> = QUICK_HEARTBEAT
        .iter()
        .copied()
        .chain(store.iter().copied())
        .collect();
    let worker_data = dir.root.path().join("worker-data");
    let w = Worker::start_at(dir, &worker_data, &worker_args);
    wait_gauge(&s, "quadtune_workers_alive", 1);
    let live = s.wait_evaluating(&id);
    assert_eq!(live["attempt"], 1, "{live}");
    let done = s.wait_status(&id, "succeeded");
    assert_eq!(done["progress"]["evaluations"], n, "{done}");
    let events = reader.join().unwrap();
    let names: Vec<&str> = events.iter().map(|(e, _, _)| e.as_str()).collect();
    assert_eq!(names.first(), Some(&"status"), "{names:?}");
    assert_eq!(names.last(), Some(&"end"), "{names:?}");
    assert!(
        events
            .iter()
            .any(|(e, _, d)| e == "status" && d["status"] == "running"),
        "{names:?}"
    );
    let progress: Vec<(&str, u64, Vec<u64>)> = events
        .iter()
        .filter(|(e, _, _)| e == "progress")
        .map(|(_, at, d)| {
            (
                at.as_str(),
                d["evaluations"].as_u64().unwrap(),
                recent_numbers(d),
            )
        })
        .collect();
    assert!(!progress.is_empty(), "no progress events: {names:?}");
    assert!(
        progress.windows(2).all(|w| w[0].1 <= w[1].1),
        "{progress:?}"
    );
    // The costs came along, as the worker checkpointed them: every
    // evaluation once, in order, each event's id the last one it sent
    // (what a reconnect resumes after).
    let mut sent = 0;
    for (at, _, numbers) in &progress {
        assert_eq!(
            *numbers,
            (sent + 1..=sent + numbers.len() as u64).collect::<Vec<_>>(),
            "{at}"
        );
        sent += numbers.len() as u64;
        assert_eq!(*at, format!("1.{sent}"));
    }
    assert!(sent >= n / 2, "{sent} of {n} costs streamed");
    // The result, written by the worker, served by the API node.
    let result = s.get_json(&format!("/v1/jobs/{id}/result"));
    assert_eq!(result["best_cost"], done["best_cost"], "{result}");
    let history = String::from_utf8(s.get_bytes(&format!("/v1/jobs/{id}/history"))).unwrap();
    assert_eq!(history.lines().count() as u64, n + 1);
    // The API node shares no file with the worker: what it served came
    // from the store, byte for byte what the worker's run left.
    let theirs = worker_data.join("jobs").join(&id);
    let ours = dir.data().join("jobs").join(&id);
    assert_ne!(theirs, ours);
    let read = |file: &str| std::fs::read(theirs.join(file)).unwrap();
    // The JSON export is the tuned table with its provenance: best.json.
    let exported: Value =
        serde_json::from_slice(&s.get_bytes(&format!("/v1/jobs/{id}/export?format=json"))).unwrap();
    let best: Value = serde_json::from_slice(&read("best.json")).unwrap();
    assert_eq!(exported, best);
    // The API node's copy is the worker's run directory, file for file.
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&theirs).unwrap() {
        let entry = entry.unwrap();
        let name = entry.file_name().into_string().unwrap();
        if entry.file_type().unwrap().is_file() && name != ".attempt" {
            assert_eq!(
                std::fs::read(ours.join(&name)).unwrap(),
                read(&name),
                "{name}"
            );
            names.push(name);
        }
    }
    for needed in ["result.json", "best.json", "optimizer-state.json"] {
        assert!(
            names.iter().any(|n| n == needed),
            "{needed} not in {names:?}"
        );
    }
    assert!(
        names.iter().any(|n| n.starts_with("history.csv")),
        "{names:?}"
    );
    let header = String::from_utf8(s.get_bytes(&format!(
        "/v1/jobs/{id}/export?format=c&allow_unvalidated=true"
    )))
    .unwrap();
    assert!(header.contains("#define"), "{header}");
    assert_png(
        s.get_ok(&format!("/v1/jobs/{id}/plots/convergence.png")),
        "convergence plot drawn on the API node",
    );
    assert_eq!(
        std::fs::read_to_string(ours.join(".attempt")).unwrap(),
        "1",
        "the API node's copy is of attempt 1"
    );
    let r = s.get(&format!("/v1/jobs/{id}/pareto"));
    assert_eq!(
        r.status(),
        StatusCode::CONFLICT,
        "a single-cost job has no front"
    );

    // A cancel on the API node reaches the worker at its next heartbeat.
    // Random search: CMA-ES could converge before the cancel arrives.
    let endless_body = long_job("roles-endless", 100_000, 3);
    let endless = s.submit(&endless_body);
    s.wait_evaluating(&endless);
    resumes_after_the_last_event_id(&s, &endless);
    let asked = Instant::now();
    let r = s.post(&format!("/v1/jobs/{endless}/cancel"), &json!({}));
    assert_eq!(r.status(), StatusCode::ACCEPTED, "{:?}", r.text());
    let j = s.wait_status(&endless, "cancelled");
    eprintln!(
        "cancel through the store: cancelled after {:?}",
        asked.elapsed()
    );
    assert!(
        asked.elapsed() < Duration::from_secs(10),
        "{:?}",
        asked.elapsed()
    );
    assert_eq!(j["attempt"], 1, "{j}");
    assert_eq!(
        gauge(&s, "quadtune_jobs_started_total"),
        0,
        "the API node ran a job"
    );
    drop(w);
}

/// The events of `id` up to the first `progress` one, `(event, id, data)`,
/// asking to resume after `last` (`Last-Event-ID`).
fn events_to_first_progress(s: &Server, id: &str, last: &str) -> Vec<(String, String, Value)> {
    resumed_events(s, id, last, 1)
}

/// The events of `id` resumed after `last` (`Last-Event-ID`), up to the
/// `progress`-th `progress` one.
fn resumed_events(
    s: &Server,
    id: &str,
    last: &str,
    progress: usize,
) -> Vec<(String, String, Value)> {
    let r = s
        .req(reqwest::Method::GET, &format!("/v1/jobs/{id}/events"))
        .header("last-event-id", last)
        .timeout(JOB_WAIT)
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    sse_events(r, progress)
}

/// A client that reconnects to the stream of a job this node runs gets
/// each cost once and none skipped: the store's up to the checkpoint, then
/// what the running job publishes after them (which began before the
/// checkpoint's end, or after it).
#[test]
fn a_resumed_stream_of_a_local_job_gets_each_cost_once() {
    let dir = TestDir::new();
    let s = Server::start(&dir);
    let id = s.submit(&long_job("resumed", 100_000, 5));
    s.wait_job(&id, "40 evaluations", |j| {
        j["progress"]["evaluations"].as_u64() >= Some(40)
    });
    let events = resumed_events(&s, &id, "1.5", 12);
    let mut sent = 5;
    for (name, at, data) in events.iter().filter(|e| e.0 == "progress") {
        let numbers = recent_numbers(data);
        assert_eq!(
            numbers,
            (sent + 1..=sent + numbers.len() as u64).collect::<Vec<_>>(),
            "{name} {at}: after {sent}"
        );
        sent += numbers.len() as u64;
        assert_eq!(*at, format!("1.{sent}"), "{data}");
    }
    assert!(sent > 40, "costs through {sent} in 12 events");
    s.post(&format!("/v1/jobs/{id}/cancel"), &json!({}));
    s.wait_status(&id, "cancelled");
}

/// A resumed stream of a job that writes no checkpoint (pso) gets its
/// live costs once the store has had time to fill the gap before them and
/// has not: the gap stays, the costs after it come, each once, in order.
#[test]
fn a_resumed_stream_of_a_job_without_checkpoints_gets_its_live_costs() {
    let dir = TestDir::new();
    let s = Server::start(&dir);
    let mut body = long_job("unsaved", 100_000, 3);
    body["optimizer"] = "pso".into();
    let id = s.submit(&body);
    s.wait_job(&id, "20 evaluations", |j| {
        j["progress"]["evaluations"].as_u64() >= Some(20)
    });
    // Events come every 100 ms while the job runs: 8 s of them, past the
    // 5 s the stream waits for the store.
    let events = resumed_events(&s, &id, "1.0", 80);
    let numbers: Vec<u64> = events
        .iter()
        .filter(|e| e.0 == "progress")
        .flat_map(|e| recent_numbers(&e.2))
        .collect();
    assert!(numbers.len() >= 20, "costs after the wait: {numbers:?}");
    assert!(numbers[0] > 20, "the gap stays: {numbers:?}");
    assert!(
        numbers.windows(2).all(|w| w[1] == w[0] + 1),
        "each once, in order: {numbers:?}"
    );
    let (_, last_id, _) = events.last().unwrap();
    assert_eq!(*last_id, format!("1.{}", numbers.last().unwrap()));
    s.post(&format!("/v1/jobs/{id}/cancel"), &json!({}));
    s.wait_status(&id, "cancelled");
}

/// The evaluation numbers of a progress event's `recent` costs.
fn recent_numbers(data: &Value) -> Vec<u64> {
    data["recent"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p[0].as_u64().unwrap())
        .collect()
}

/// A client that reconnects with `Last-Event-ID` gets the costs it missed
/// that the store holds (the running job `id`'s checkpointed history),
/// from the one after that id, on an API node that does not run the job.
fn resumes_after_the_last_event_id(s: &Server, id: &str) {
    let deadline = Instant::now() + JOB_WAIT;
    // From the start, once the job has a checkpoint of a few evaluations.
    let (event_id, numbers) = loop {
        let events = events_to_first_progress(s, id, "1.0");
        assert_eq!(events[0].0, "status", "{events:?}");
        assert_eq!(events[0].1, "", "status events carry no id");
        let (name, event_id, data) = events.last().unwrap();
        assert_eq!(name, "progress", "{events:?}");
        let numbers = recent_numbers(data);
        if numbers.first() == Some(&1) && numbers.len() >= 4 {
            break (event_id.clone(), numbers);
        }
        assert!(Instant::now() < deadline, "no replay: {events:?}");
        std::thread::sleep(Duration::from_millis(200));
    };
    let k = numbers.len() as u64;
    assert_eq!(
        numbers,
        (1..=k).collect::<Vec<_>>(),
        "every evaluation, in order"
    );
    assert_eq!(event_id, format!("1.{k}"));
    // From the middle: only what comes after.
    let events = events_to_first_progress(s, id, &format!("1.{}", k / 2));
    let numbers = recent_numbers(&events.last().unwrap().2);
    assert_eq!(numbers.first(), Some(&(k / 2 + 1)), "{numbers:?}");
    assert!(numbers.windows(2).all(|w| w[1] == w[0] + 1), "{numbers:?}");
    // An id of another attempt replays nothing: the stream goes on from
    // the evaluations the job had (its first event says how many), as a
    // new one does, with the costs checkpointed after them; a malformed
    // id is refused.
    let events = events_to_first_progress(s, id, "7.0");
    let had = events[0].2["progress"]["evaluations"].as_u64().unwrap();
    let numbers = recent_numbers(&events.last().unwrap().2);
    assert!(
        numbers.first().is_none_or(|&n| n == had + 1),
        "{had}: {numbers:?}"
    );
    let r = s
        .req(reqwest::Method::GET, &format!("/v1/jobs/{id}/events"))
        .header("last-event-id", "one")
        .send()
        .unwrap();
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    let err: Value = r.json().unwrap();
    assert_eq!(err["error"]["field"], "Last-Event-ID", "{err}");
}

#[test]
fn an_api_node_and_a_worker_share_a_sqlite_store() {
    let dir = TestDir::new();
    let store = format!("sqlite:{}", dir.root.path().join("store.db").display());
    an_api_node_and_a_worker_share_the_store(&dir, &["--store", &store]);
}

#[test]
fn an_api_node_and_a_worker_share_a_postgres_store() {
    let Some(schema) = pg::fresh_schema("api_node_and_worker") else {
        return;
    };
    let dir = TestDir::new();
    an_api_node_and_a_worker_share_the_store(&dir, &["--store", &schema.url]);
    assert!(
        !dir.data().join("quadtune.db").exists(),
        "the jobs went to SQLite"
    );
}

/// A worker killed mid-job: the next worker reclaims the job and runs it
/// once, from the start (attempt 2), to the same result as an
/// uninterrupted run of the same request.
#[test]
fn a_killed_workers_job_is_reclaimed_and_finishes_exactly_once() {
    let dir = TestDir::new();
    let s = Server::start_with(
        &dir,
        &Opts {
            args: ["--jobs", "0"].map(String::from).to_vec(),
            ..Opts::default()
        },
    );
    let long = budget(40, 2000);
    let body = long_job("reclaimed", long, 5);
    let id = s.submit(&body);
    let mut w1 = Worker::start(&dir, &QUICK_HEARTBEAT);
    let before = s.wait_evaluating(&id);
    assert_eq!(before["attempt"], 1);
    assert_eq!(w1.child.kill9().signal(), Some(9));
    // Still `running` under the dead worker's lease until someone reclaims it.
    assert_eq!(status_of(&s.job(&id)), "running");
    let _w2 = Worker::start(&dir, &QUICK_HEARTBEAT);
    let done = s.wait_status(&id, "succeeded");
    assert_eq!(done["attempt"], 2, "{done}");
    assert_eq!(done["progress"]["evaluations"], long, "{done}");
    let history = String::from_utf8(s.get_bytes(&format!("/v1/jobs/{id}/history"))).unwrap();
    assert_eq!(history.lines().count() as u64, long + 1, "one run's rows");
    // The same request, uninterrupted, on the surviving worker.
    let twin = s.submit(&body);
    let twin_done = s.wait_status(&twin, "succeeded");
    assert_eq!(twin_done["attempt"], 1);
    let twin_history = String::from_utf8(s.get_bytes(&format!("/v1/jobs/{twin}/history"))).unwrap();
    assert_eq!(history, twin_history);
    assert_eq!(
        s.get_json(&format!("/v1/jobs/{id}/result"))["gains"],
        s.get_json(&format!("/v1/jobs/{twin}/result"))["gains"]
    );
    wait_gauge(&s, "quadtune_workers_alive", 1);
}

/// SIGTERM on a worker mid-job: it exits 0 within the deadline, its job is
/// queued again (not cancelled), and it is no longer counted alive.
#[test]
fn sigterm_on_a_worker_requeues_its_job_and_exits_zero() {
    let dir = TestDir::new();
    let s = Server::start_with(
        &dir,
        &Opts {
            args: ["--jobs", "0"].map(String::from).to_vec(),
            ..Opts::default()
        },
    );
    let id = s.submit(&job_body("worker-term", 100_000, 3));
    let mut w = Worker::start(&dir, &[]);
    s.wait_evaluating(&id);
    wait_gauge(&s, "quadtune_workers_alive", 1);
    let term = Command::new("kill")
        .arg("-TERM")
        .arg(w.child.pid().to_string())
        .status()
        .expect("kill -TERM");
    assert!(term.success());
    let (status, took) = w
        .child
        .wait_exit(TERM_DEADLINE + Duration::from_secs(10))
        .unwrap_or_else(|| panic!("the worker did not exit after SIGTERM:\n{}", w.stderr()));
    assert!(status.success(), "{status:?}:\n{}", w.stderr());
    assert!(took <= TERM_DEADLINE, "took {took:?}:\n{}", w.stderr());
    eprintln!("SIGTERM on a worker with a job running: exited in {took:?}");
    let j = s.job(&id);
    assert_eq!(
        (status_of(&j), j["attempt"].as_u64(), &j["cancel_requested"]),
        ("queued", Some(1), &json!(false)),
        "{j}"
    );
    assert_eq!(gauge(&s, "quadtune_workers_alive"), 0);
    let r = s.post(&format!("/v1/jobs/{id}/cancel"), &json!({}));
    assert_eq!(r.status(), StatusCode::OK);
}

#[test]
fn worker_flags_are_checked_like_serve_flags() {
    let dir = TestDir::new();
    for (args, names) in [
        (&["--jobs", "0"][..], "--jobs"),
        (&["--max-attempts", "0"][..], "--max-attempts"),
        (&["--lease", "10s", "--heartbeat", "6s"][..], "--heartbeat"),
        (&["--lease", "500ms"][..], "--lease"),
        (&["--store", "mysql://qt:hunter2@h/db"][..], "--store"),
    ] {
        let out = Command::new(BIN)
            .arg("worker")
            .arg("--data")
            .arg(dir.data())
            .args(args)
            .env_remove("QUADTUNE_STORE")
            .stdin(Stdio::null())
            .output()
            .expect("quadtune worker");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(names), "{args:?}: {err}");
        assert!(!err.contains("hunter2"), "{err}");
    }
    assert!(!dir.data().join("quadtune.db").exists());
}

// ------------------------------------------------------------------ soak

/// `(job id, attempt)` of every job a worker's log says it started.
fn started_attempts(log: &str) -> Vec<(String, u64)> {
    log.lines()
        .filter(|l| l.trim_end().ends_with(": started"))
        .filter_map(|l| {
            let at = l.find("job{id=")? + "job{id=".len();
            let (id, rest) = l[at..].split_once(" attempt=")?;
            let attempt = rest.split('}').next()?.parse().ok()?;
            Some((id.to_owned(), attempt))
        })
        .collect()
}

#[test]
fn started_attempts_are_read_from_the_log_lines() {
    let log = "2026-12-21T21:00:00Z  INFO job{id=ab12 attempt=2}: quadtune::api::worker: started\n\
               2026-12-21T21:00:01Z  INFO job{id=ab12 attempt=2}: quadtune::api::worker: checkpoint evaluations=7\n\
               2026-12-21T21:00:02Z  INFO job{id=cd34 attempt=1}: quadtune::api::worker: started";
    assert_eq!(
        started_attempts(log),
        [("ab12".to_owned(), 2), ("cd34".to_owned(), 1)]
    );
}

/// The soak (issue 9): one PostgreSQL, two API-only nodes and three worker
/// processes; 12 jobs submitted through both nodes; a worker SIGKILLed and
/// restarted at 10 moments drawn from a seeded generator. Every job
/// finishes, once (its history is one run's); its `best.json` and history
/// are byte for byte those of the same request on one node that nobody
/// interrupted; no attempt of a job was started by two workers; nothing is
/// left running.
#[test]
fn soak_two_api_nodes_three_workers_ten_kills() {
    use rand::{Rng as _, SeedableRng as _};
    let Some(schema) = pg::fresh_schema("soak") else {
        return;
    };
    // Ten kills may all hit one job, whose attempts would run out at the
    // default 5 (every node that reclaims applies the limit).
    let store: Vec<String> = ["--store", &schema.url, "--max-attempts", "20"]
        .map(String::from)
        .to_vec();
    let api_args: Vec<String> = ["--jobs", "0"]
        .iter()
        .map(|s| s.to_string())
        .chain(store.clone())
        .collect();
    let (dir_a, dir_b, dir_w) = (TestDir::new(), TestDir::new(), TestDir::new());
    let api = |d: &TestDir| {
        Server::start_with(
            d,
            &Opts {
                args: api_args.clone(),
                ..Opts::default()
            },
        )
    };
    let nodes = [api(&dir_a), api(&dir_b)];
    let worker_args: Vec<&str> = QUICK_HEARTBEAT
        .iter()
        .copied()
        .chain(store.iter().map(String::as_str))
        .collect();
    let worker_data = |k: usize| dir_w.root.path().join(format!("w{k}"));
    let mut workers: Vec<Worker> = (0..3)
        .map(|k| Worker::start_at(&dir_w, &worker_data(k), &worker_args))
        .collect();
    let mut logs: Vec<PathBuf> = workers.iter().map(|w| w.log.clone()).collect();

    // Resumable optimisers, a few seconds each: 20 s flights.
    let n = budget(20, 300);
    let bodies: Vec<Value> = (0..12)
        .map(|k| {
            let mut objective = small_objective(&format!("soak-{k}"), k % 3 == 0);
            objective["scenarios"][0]["duration"] = 20.into();
            let optimizer = if k % 2 == 0 { "cmaes" } else { "random" };
            json!({"objective": objective, "budget": n, "seed": k + 1, "optimizer": optimizer})
        })
        .collect();
    let ids: Vec<String> = bodies
        .iter()
        .enumerate()
        .map(|(k, b)| nodes[k % 2].submit(b))
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for _ in 0..10 {
        std::thread::sleep(Duration::from_millis(rng.random_range(200..1200)));
        let k = rng.random_range(0..3);
        assert_eq!(workers[k].child.kill9().signal(), Some(9));
        workers[k] = Worker::start_at(&dir_w, &worker_data(k), &worker_args);
        logs.push(workers[k].log.clone());
    }
    let mut attempts = 0;
    for (k, id) in ids.iter().enumerate() {
        // Through the other node than the one that took it.
        let j = nodes[(k + 1) % 2].wait_status(id, "succeeded");
        assert_eq!(j["progress"]["evaluations"], n, "{j}");
        attempts += j["attempt"].as_u64().unwrap();
    }
    for s in &nodes {
        let running = s.get_json("/v1/jobs?status=running");
        assert_eq!(running["jobs"], json!([]), "{running}");
    }
    drop(workers);
    // No attempt was started twice, by any worker.
    let mut started: Vec<(String, u64)> = logs
        .iter()
        .flat_map(|p| started_attempts(&std::fs::read_to_string(p).unwrap_or_default()))
        .collect();
    let total = started.len();
    started.sort();
    started.dedup();
    assert_eq!(
        started.len(),
        total,
        "an attempt started twice: {started:?}"
    );
    for id in &ids {
        assert!(started.iter().any(|(s, _)| s == id), "{id} never started");
    }
    eprintln!(
        "soak: 12 jobs, 10 worker kills: {total} attempts started, {} beyond the first",
        attempts - 12
    );

    // The same requests on one node, uninterrupted.
    let dir_r = TestDir::new();
    let single = Server::start_with(
        &dir_r,
        &Opts {
            args: ["--jobs", "2"].map(String::from).to_vec(),
            ..Opts::default()
        },
    );
    let twins: Vec<String> = bodies.iter().map(|b| single.submit(b)).collect();
    for (k, (id, twin)) in ids.iter().zip(&twins).enumerate() {
        single.wait_status(twin, "succeeded");
        let s = &nodes[k % 2];
        for path in ["history", "export?format=json"] {
            assert!(
                s.get_bytes(&format!("/v1/jobs/{id}/{path}"))
                    == single.get_bytes(&format!("/v1/jobs/{twin}/{path}")),
                "job {k}: {path} differs from the uninterrupted run's"
            );
        }
    }
}
