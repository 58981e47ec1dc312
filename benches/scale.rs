//! The job service at scale (issue 9's targets), on SQLite and PostgreSQL.
//!
//! ```text
//! QUADTUNE_TEST_POSTGRES=postgres://USER:PASSWORD@127.0.0.1/DATABASE cargo bench --bench scale
//! cargo bench --bench scale -- queue        # one part: queue, dispatch or workers
//! ```
//!
//! PostgreSQL is the server `QUADTUNE_TEST_POSTGRES` names (a fresh schema
//! per part, dropped after); without it only SQLite is measured. Three parts:
//!
//! - **queue**: 10 000 queued jobs in the store, then `QT_BENCH_OPS`
//!   (default 300) of each queue operation, one at a time, through the
//!   `JobStore` API the service uses: `create` (a submission), `get`, the
//!   first page of `list` (50 jobs, newest first) with and without a
//!   status filter, `claim_next` and `cancel` of a queued job. p50, p99 and
//!   max in ms. Target: p99 < 20 ms for list, claim and cancel.
//! - **dispatch**: real processes, an idle worker waiting: `QT_BENCH_JOBS`
//!   (default 50) jobs submitted one after the other over HTTP; each is
//!   timed from just before its `POST` until the API node's event stream
//!   shows its first evaluation (so the figure includes the worker's claim,
//!   the engine's set-up, one 1 s flight, the progress write and the
//!   stream's read of it). On PostgreSQL an API-only node and a `quadtune
//!   worker`; on SQLite one `serve` that runs its own jobs. Target: p99 <
//!   100 ms.
//! - **workers**: jobs per hour with one and with two worker processes
//!   (each `--jobs 1`, single-threaded: `RAYON_NUM_THREADS=1`), the same 6
//!   jobs each time (1500 evaluations of one 20 s flight, several seconds
//!   each), timed from the first submission until the last one
//!   finished. Target: a ratio of at least 1.8 on a 2-core machine.
//!
//! A benchmark, not a test: it reports, and fails only when the service
//! misbehaves (an error, a job that does not finish). Without `--bench` (as
//! under `cargo test --benches`) it runs a smoke version of each part.

#[path = "../tests/common/postgres.rs"]
#[allow(dead_code)]
mod pg;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use quadtune::store::{JobStatus, JobStore, ListQuery, NewJob, StoreSpec};
use reqwest::blocking::Client;
use serde_json::{Value, json};

fn env_num(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn binary() -> PathBuf {
    std::env::var_os("QUADTUNE_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_quadtune")))
}

/// Latencies in ms, printed as p50 / p99 / max.
fn report(label: &str, mut ms: Vec<f64>) -> f64 {
    ms.sort_by(f64::total_cmp);
    let at = |p: f64| ms[((ms.len() - 1) as f64 * p).round() as usize];
    let p99 = at(0.99);
    println!(
        "{label:<44} n={:<5} p50 {:>8.3} ms  p99 {:>8.3} ms  max {:>8.3} ms",
        ms.len(),
        at(0.5),
        p99,
        ms[ms.len() - 1]
    );
    p99
}

fn timed(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64() * 1e3
}

/// The backends to measure: SQLite in `dir`, and PostgreSQL if configured.
/// The schema (when there is one) lives as long as the returned value.
fn backends(dir: &Path, part: &str) -> Vec<(String, StoreSpec, Option<pg::Schema>)> {
    let mut out = vec![(
        "sqlite".to_owned(),
        StoreSpec::Sqlite(dir.join(format!("{part}.db"))),
        None,
    )];
    if std::env::var(pg::URL_VAR).is_ok_and(|v| !v.trim().is_empty()) {
        let schema = pg::fresh_schema(&format!("bench_{part}")).expect("a schema");
        out.push((
            "postgres".to_owned(),
            StoreSpec::Postgres(schema.url.clone()),
            Some(schema),
        ));
    } else {
        println!("({} not set: PostgreSQL not measured)", pg::URL_VAR);
    }
    out
}

fn new_job(id: String) -> NewJob {
    NewJob {
        id,
        idempotency_key: None,
        request: json!({"objective": "paper", "budget": 100}),
        budget: 100,
    }
}

// ------------------------------------------------------------------ queue

fn queue(bench: bool, dir: &Path) {
    let queued = if bench { 10_000 } else { 200 };
    let ops = if bench {
        env_num("QT_BENCH_OPS", 300) as usize
    } else {
        20
    };
    println!("\n== queue: {queued} queued jobs, {ops} of each operation");
    for (name, spec, _schema) in backends(dir, "queue") {
        let store: Arc<dyn JobStore> = spec.open().expect("open the store");
        let t = Instant::now();
        for i in 0..queued {
            store
                .create(new_job(format!("fill-{i:06}")), None)
                .expect("create");
        }
        println!(
            "{name}: {queued} submissions in {:.1} s",
            t.elapsed().as_secs_f64()
        );
        let page = |status| ListQuery {
            status,
            limit: 50,
            before_seq: None,
        };
        let mut create = Vec::new();
        let mut get = Vec::new();
        let mut list = Vec::new();
        let mut list_queued = Vec::new();
        let mut claim = Vec::new();
        let mut cancel = Vec::new();
        for i in 0..ops {
            create.push(timed(|| {
                store
                    .create(new_job(format!("more-{i:06}")), None)
                    .expect("create");
            }));
            let id = format!("fill-{:06}", (i * 7919) % queued);
            get.push(timed(|| {
                store.get(&id).expect("get").expect("the job");
            }));
            list.push(timed(|| {
                assert_eq!(store.list(&page(None)).expect("list").jobs.len(), 50);
            }));
            list_queued.push(timed(|| {
                store.list(&page(Some(JobStatus::Queued))).expect("list");
            }));
            claim.push(timed(|| {
                store
                    .claim_next("bench-worker", Duration::from_secs(600))
                    .expect("claim")
                    .expect("a queued job");
            }));
            // The newest of the first fill: queued still (claims take the oldest).
            let id = format!("fill-{:06}", queued - 1 - i);
            cancel.push(timed(|| {
                store.cancel(&id).expect("cancel");
            }));
        }
        report(&format!("{name}: create"), create);
        report(&format!("{name}: get"), get);
        let worst = [
            report(&format!("{name}: list (first page of 50)"), list),
            report(&format!("{name}: list status=queued"), list_queued),
            report(&format!("{name}: claim_next"), claim),
            report(&format!("{name}: cancel (a queued job)"), cancel),
        ];
        let ok = worst.iter().all(|&p| p < 20.0);
        println!(
            "{name}: list, claim and cancel p99 < 20 ms: {}",
            if ok { "met" } else { "NOT met" }
        );
    }
}

// ------------------------------------------------------------------ processes

/// Kills its child when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn quadtune(args: &[&str], data: &Path, threads: Option<u32>) -> Command {
    let mut c = Command::new(binary());
    c.args(args)
        .arg("--data")
        .arg(data)
        .env_remove("QUADTUNE_TOKEN")
        .env_remove("QUADTUNE_STORE")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stderr(Stdio::null());
    if let Some(n) = threads {
        c.env("RAYON_NUM_THREADS", n.to_string());
    }
    c
}

/// `serve` with `args`; its base URL.
fn serve(args: &[&str], data: &Path) -> (Proc, String) {
    let mut all = vec!["serve", "--addr", "127.0.0.1:0"];
    all.extend_from_slice(args);
    let mut child = quadtune(&all, data, None)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn serve");
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("serve's first line");
    let url = line
        .trim()
        .rsplit(' ')
        .next()
        .expect("an address")
        .to_owned();
    assert!(url.starts_with("http://"), "{line}");
    (Proc(child), url)
}

/// A `quadtune worker` of one job slot; its log goes to `data/worker.log`,
/// to read when [`wait_finished`] reports that a process died.
fn worker(store: &str, data: &Path) -> Proc {
    std::fs::create_dir_all(data).expect("worker data dir");
    let log = std::fs::File::create(data.join("worker.log")).expect("worker log");
    let child = quadtune(&["worker", "--jobs", "1", "--store", store], data, Some(1))
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("spawn worker");
    Proc(child)
}

/// A job of one flight of `seconds` per evaluation, 2 gains.
fn small_job(seconds: u32, budget: u64, seed: u64) -> Value {
    json!({
        "objective": {
            "name": "scale",
            "description": "benches/scale.rs",
            "scenarios": [{"name": "nominal", "seed": 0, "duration": seconds, "weight": 1}],
            "space": [
                {"path": "fpid.kp", "axes": ["z"], "low": 0.5, "high": 50, "scale": "log"},
                {"path": "fpid.kd", "axes": ["z"], "low": 0.3, "high": 40, "scale": "log"}
            ],
            "optimizer": {"name": "random", "budget": budget, "seed": seed}
        },
        "budget": budget,
        "seed": seed
    })
}

fn submit(client: &Client, base: &str, body: &Value) -> String {
    let r = client
        .post(format!("{base}/v1/jobs"))
        .json(body)
        .send()
        .expect("POST /v1/jobs");
    assert_eq!(r.status().as_u16(), 202, "{:?}", r.text());
    r.json::<Value>().expect("a job")["id"]
        .as_str()
        .expect("an id")
        .to_owned()
}

/// Reads `id`'s event stream until it shows an evaluation done.
fn wait_first_evaluation(client: &Client, base: &str, id: &str) {
    let r = client
        .get(format!("{base}/v1/jobs/{id}/events"))
        .send()
        .expect("events");
    let mut event = String::new();
    for line in BufReader::new(r).lines() {
        let line = line.expect("event stream");
        if let Some(v) = line.strip_prefix("event:") {
            event = v.trim().to_owned();
        } else if let Some(v) = line.strip_prefix("data:") {
            let d: Value = serde_json::from_str(v.trim()).expect("JSON");
            let evaluations = match event.as_str() {
                "progress" => d["evaluations"].as_u64(),
                _ => d["progress"]["evaluations"].as_u64(),
            };
            if evaluations.unwrap_or(0) >= 1 {
                return;
            }
            assert_ne!(event, "end", "{id} ended without evaluations: {d}");
        }
    }
    panic!("{id}: the stream closed before an evaluation");
}

/// Waits until every job of `ids` succeeded; a job that failed, a process
/// of `procs` that exited (the jobs would then wait forever) or half an hour
/// is a panic.
fn wait_finished(client: &Client, base: &str, ids: &[String], procs: &mut [Proc]) {
    let deadline = Instant::now() + Duration::from_secs(1800);
    for id in ids {
        loop {
            for p in procs.iter_mut() {
                if let Ok(Some(status)) = p.0.try_wait() {
                    panic!(
                        "a quadtune process exited ({status}) while {id} waited; see its worker.log"
                    );
                }
            }
            let j: Value = client
                .get(format!("{base}/v1/jobs/{id}"))
                .send()
                .and_then(|r| r.json())
                .expect("GET job");
            match j["status"].as_str() {
                Some("succeeded") => break,
                Some("queued" | "running") => {}
                other => panic!("{id} ended {other:?}: {j}"),
            }
            assert!(Instant::now() < deadline, "{id} did not finish");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

fn client() -> Client {
    Client::builder()
        .timeout(Duration::from_secs(600))
        .build()
        .expect("client")
}

// ------------------------------------------------------------------ dispatch

fn dispatch(bench: bool, dir: &Path) {
    let jobs = if bench {
        env_num("QT_BENCH_JOBS", 50)
    } else {
        3
    };
    println!("\n== dispatch: submit → first evaluation shown, {jobs} jobs, idle worker");
    let client = client();
    for (name, spec, _schema) in backends(dir, "dispatch") {
        let data = dir.join(format!("dispatch-{name}"));
        let (mut procs, base) = match &spec {
            StoreSpec::Postgres(url) => {
                let (api, base) = serve(&["--jobs", "0", "--store", url], &data.join("api"));
                let w = worker(url, &data.join("worker"));
                (vec![api, w], base)
            }
            StoreSpec::Sqlite(_) => {
                let (node, base) = serve(&["--jobs", "1"], &data);
                (vec![node], base)
            }
        };
        // One job first, so the worker is registered and idle.
        let warm = submit(&client, &base, &small_job(1, 2, 0));
        wait_finished(&client, &base, std::slice::from_ref(&warm), &mut procs);
        let mut ms = Vec::new();
        for i in 0..jobs {
            std::thread::sleep(Duration::from_millis(200));
            let t = Instant::now();
            let id = submit(&client, &base, &small_job(1, 2, i + 1));
            wait_first_evaluation(&client, &base, &id);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            wait_finished(&client, &base, std::slice::from_ref(&id), &mut procs);
        }
        let label = match spec {
            StoreSpec::Postgres(_) => "postgres: API node + worker process",
            StoreSpec::Sqlite(_) => "sqlite: one serve",
        };
        let p99 = report(label, ms);
        println!(
            "{name}: submit → first evaluation p99 < 100 ms: {}",
            if p99 < 100.0 { "met" } else { "NOT met" }
        );
    }
}

// ------------------------------------------------------------------ workers

fn workers(bench: bool, dir: &Path) {
    let (jobs, budget) = if bench { (6, 1500) } else { (2, 4) };
    println!(
        "\n== workers: {jobs} single-threaded jobs of {budget} evaluations (one 20 s flight each)"
    );
    let client = client();
    for (name, spec, _schema) in backends(dir, "workers") {
        let store = match &spec {
            StoreSpec::Postgres(url) => url.clone(),
            StoreSpec::Sqlite(path) => format!("sqlite:{}", path.display()),
        };
        let mut rates = Vec::new();
        for n in [1, 2] {
            let data = dir.join(format!("workers-{name}-{n}"));
            let (api, base) = serve(&["--jobs", "0", "--store", &store], &data.join("api"));
            let mut procs: Vec<Proc> = std::iter::once(api)
                .chain((0..n).map(|k| worker(&store, &data.join(format!("w{k}")))))
                .collect();
            let t = Instant::now();
            let ids: Vec<String> = (0..jobs)
                .map(|k| submit(&client, &base, &small_job(20, budget, 100 + k)))
                .collect();
            wait_finished(&client, &base, &ids, &mut procs);
            let secs = t.elapsed().as_secs_f64();
            let per_hour = jobs as f64 * 3600.0 / secs;
            println!("{name}: {n} worker(s): {jobs} jobs in {secs:.1} s, {per_hour:.0} jobs/hour");
            rates.push(per_hour);
        }
        println!(
            "{name}: 2 workers / 1 worker = {:.2} (target ≥ 1.8)",
            rates[1] / rates[0]
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let bench = args.iter().any(|a| a == "--bench");
    let parts: Vec<&str> = args
        .iter()
        .map(String::as_str)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let wants = |p: &str| parts.is_empty() || parts.contains(&p);
    println!(
        "cpu: {}",
        std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
            })
            .unwrap_or_default()
    );
    let dir = tempfile::tempdir().expect("tempdir");
    if wants("queue") {
        queue(bench, dir.path());
    }
    if wants("dispatch") {
        dispatch(bench, dir.path());
    }
    if wants("workers") {
        workers(bench, dir.path());
    }
}
