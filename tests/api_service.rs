//! The tuning service over real HTTP, in-process, with the fake engine.
//!
//! Each test binds `127.0.0.1:0`, runs `quadtune::api::serve` on a temporary
//! data directory and talks to it with reqwest. Crashes are imitated by running
//! the server on a runtime of its own and dropping it with the engine frozen
//! (nothing more is written, as after SIGKILL); the binary-level SIGKILL test
//! belongs with the `quadtune serve` command.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use quadtune::api::{BindError, EngineError, ServeConfig, check_bind, serve};
use quadtune::store::{JobStatus, JobStore, SqliteStore};
use reqwest::StatusCode;
use serde_json::{Value, json};
use tokio::sync::oneshot;

mod common;

use common::fake::FakeEngine;

const WAIT: Duration = Duration::from_secs(20);

/// A "long" objective: 400 evaluations in batches of 10.
fn long_objective() -> Value {
    json!({
        "name": "long",
        "description": "Fake: long enough to watch",
        "scenarios": [{"name": "hover", "duration_s": 10.0}],
        "budget": 400,
        "optimizer": "cmaes"
    })
}

fn engine(step_ms: u64) -> Arc<FakeEngine> {
    Arc::new(
        FakeEngine::new()
            .with_step(Duration::from_millis(step_ms))
            .with_objective("long", long_objective()),
    )
}

struct Server {
    base: String,
    client: reqwest::Client,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<Result<(), quadtune::api::NodeError>>>,
    token: Option<String>,
}

async fn start_with(
    data: &Path,
    engine: Arc<FakeEngine>,
    tweak: impl FnOnce(&mut ServeConfig),
) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let mut config = ServeConfig {
        addr,
        data_dir: data.to_owned(),
        ..ServeConfig::default()
    };
    tweak(&mut config);
    let token = config.token.clone();
    let (tx, rx) = oneshot::channel::<()>();
    let task = tokio::spawn(serve(config, engine, listener, async {
        let _ = rx.await;
    }));
    let server = Server {
        base: format!("http://{addr}"),
        client: reqwest::Client::new(),
        stop: Some(tx),
        task: Some(task),
        token,
    };
    server.wait_healthy().await;
    server
}

async fn start(data: &Path, engine: Arc<FakeEngine>) -> Server {
    start_with(data, engine, |_| {}).await
}

impl Server {
    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    fn req(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let b = self.client.request(method, self.url(path));
        match &self.token {
            Some(t) => b.bearer_auth(t),
            None => b,
        }
    }

    async fn wait_healthy(&self) {
        let deadline = Instant::now() + WAIT;
        loop {
            let r = self.client.get(self.url("/healthz")).send().await;
            if r.is_ok_and(|r| r.status() == StatusCode::OK) {
                return;
            }
            assert!(Instant::now() < deadline, "server did not come up");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    async fn get(&self, path: &str) -> reqwest::Response {
        self.req(reqwest::Method::GET, path).send().await.unwrap()
    }

    async fn get_json(&self, path: &str) -> Value {
        let r = self.get(path).await;
        assert_eq!(r.status(), StatusCode::OK, "GET {path}");
        r.json().await.unwrap()
    }

    async fn post(&self, path: &str, body: &Value) -> reqwest::Response {
        self.req(reqwest::Method::POST, path)
            .json(body)
            .send()
            .await
            .unwrap()
    }

    /// Submits and returns the job id.
    async fn submit(&self, body: Value) -> String {
        let r = self.post("/v1/jobs", &body).await;
        assert_eq!(r.status(), StatusCode::ACCEPTED, "submit {body}");
        let job: Value = r.json().await.unwrap();
        job["id"].as_str().unwrap().to_owned()
    }

    async fn job(&self, id: &str) -> Value {
        self.get_json(&format!("/v1/jobs/{id}")).await
    }

    async fn wait_job(&self, id: &str, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + WAIT;
        loop {
            let job = self.job(id).await;
            if pred(&job) {
                return job;
            }
            assert!(
                Instant::now() < deadline,
                "job {id} never became {what}: {job}"
            );
            tokio::time::sleep(Duration::from_millis(15)).await;
        }
    }

    async fn wait_status(&self, id: &str, status: &str) -> Value {
        self.wait_job(id, status, |j| j["status"] == status).await
    }

    /// Resolves the shutdown future and waits for `serve` to return.
    async fn shutdown(mut self) -> Duration {
        let t = Instant::now();
        let _ = self.stop.take().unwrap().send(());
        self.task.take().unwrap().await.unwrap().unwrap();
        t.elapsed()
    }
}

fn assert_error(body: &Value, code: &str) {
    assert_eq!(body["error"]["code"], code, "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .is_some_and(|m| !m.is_empty()),
        "{body}"
    );
    assert!(
        body["error"].get("field").is_some(),
        "field is always present: {body}"
    );
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

// ------------------------------------------------------------------ happy path

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_poll_and_fetch_every_artefact() {
    let dir = tmp();
    let s = start(dir.path(), engine(2)).await;

    let r = s
        .post("/v1/jobs", &json!({"objective": "quick", "seed": 3}))
        .await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let location = r.headers()["location"].to_str().unwrap().to_owned();
    let job: Value = r.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_owned();
    assert_eq!(location, format!("/v1/jobs/{id}"));
    assert!(["queued", "running"].contains(&job["status"].as_str().unwrap()));
    assert_eq!(job["objective"], "quick");
    assert_eq!(job["budget"], 40);

    let done = s.wait_status(&id, "succeeded").await;
    assert_eq!(done["progress"]["evaluations"], 40);
    assert_eq!(done["progress"]["fraction"], 1.0);
    assert_eq!(done["progress"]["seconds_left"], 0.0);
    assert!(done["progress"]["evaluations_per_second"].as_f64().unwrap() > 0.0);
    assert!(done["best_cost"].as_f64().is_some());
    assert!(done["finished_at"].as_str().unwrap().ends_with('Z'));
    assert_eq!(done["attempt"], 1);

    let result = s.get_json(&format!("/v1/jobs/{id}/result")).await;
    assert!(result["gains"]["fpid"]["kp"].is_array(), "{result}");
    assert!(result["table"].as_str().unwrap().contains("| gain |"));
    assert_eq!(result["scenarios"][0]["name"], "hover");
    assert!(result["scenarios"][0]["before"].is_object());
    assert!(result["scenarios"][0]["after"].is_object());

    let c = s.get(&format!("/v1/jobs/{id}/export?format=c")).await;
    assert_eq!(c.status(), StatusCode::OK);
    assert!(
        c.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/x-c")
    );
    assert_eq!(
        c.headers()["content-disposition"],
        "attachment; filename=\"quadtune-quick.h\""
    );
    let c = c.text().await.unwrap();
    assert!(c.contains("#define"));
    // The spellings of `quadtune export --format` reach the engine as its
    // canonical name.
    for spelling in ["C", "h", "%20c%20"] {
        let r = s
            .get(&format!("/v1/jobs/{id}/export?format={spelling}"))
            .await;
        assert_eq!(r.status(), StatusCode::OK, "{spelling}");
        assert_eq!(r.text().await.unwrap(), c, "{spelling}");
    }
    let j = s.get(&format!("/v1/jobs/{id}/export?format=json")).await;
    assert_eq!(j.headers()["content-type"], "application/json");
    let gains: Value = j.json().await.unwrap();
    assert!(gains["attitude"].is_object());

    let h = s.get(&format!("/v1/jobs/{id}/history")).await;
    assert_eq!(h.status(), StatusCode::OK);
    assert!(
        h.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    assert!(
        h.text()
            .await
            .unwrap()
            .starts_with("evaluation,best_cost\n")
    );

    let p = s.get(&format!("/v1/jobs/{id}/plots/convergence.png")).await;
    assert_eq!(p.status(), StatusCode::OK);
    assert_eq!(p.headers()["content-type"], "image/png");
    assert_eq!(&p.bytes().await.unwrap()[..4], b"\x89PNG");
    let p = s
        .get(&format!("/v1/jobs/{id}/plots/attitude.png?scenario=hover"))
        .await;
    assert_eq!(p.status(), StatusCode::OK);
    assert_eq!(&p.bytes().await.unwrap()[..4], b"\x89PNG");

    let list = s.get_json("/v1/jobs").await;
    assert_eq!(list["jobs"][0]["id"], id.as_str());
    assert!(list["next_cursor"].is_null());

    let objectives = s.get_json("/v1/objectives").await;
    let names: Vec<_> = objectives["objectives"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["name"].as_str().unwrap())
        .collect();
    assert!(
        names.contains(&"paper") && names.contains(&"quick"),
        "{names:?}"
    );
    let paper = s.get_json("/v1/objectives/paper").await;
    assert_eq!(paper["scenarios"].as_array().unwrap().len(), 4);

    let m = s.get("/metrics").await;
    assert_eq!(m.status(), StatusCode::OK);
    assert!(
        m.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain")
    );
    let text = m.text().await.unwrap();
    assert!(
        text.contains("quadtune_jobs{status=\"succeeded\"} 1\n"),
        "{text}"
    );
    assert!(
        text.contains("quadtune_jobs{status=\"queued\"} 0\n"),
        "{text}"
    );
    assert!(text.contains("quadtune_evaluations_total 40\n"), "{text}");
    assert!(text.contains("quadtune_evaluation_duration_seconds_count{source=\"job\"} 40\n"));

    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn running_job_reports_rate_and_time_left() {
    let dir = tmp();
    let s = start(dir.path(), engine(50)).await;
    let id = s.submit(json!({"objective": "long"})).await;
    let job = s
        .wait_job(&id, "running with progress", |j| {
            j["status"] == "running" && j["progress"]["evaluations"].as_u64() >= Some(30)
        })
        .await;
    let p = &job["progress"];
    assert!(p["evaluations_per_second"].as_f64().unwrap() > 0.0, "{p}");
    assert!(p["seconds_left"].as_f64().unwrap() > 0.0, "{p}");
    assert!(p["fraction"].as_f64().unwrap() < 1.0);
    assert!(job["started_at"].is_string());
    // Results only exist once it succeeded.
    let r = s.get(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    assert_error(&r.json().await.unwrap(), "job_not_finished");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evaluate_one_gains_set() {
    let dir = tmp();
    let s = start(dir.path(), engine(1)).await;
    let r = s
        .post(
            "/v1/evaluate",
            &json!({"objective": "paper", "gains": {"fpid": {"kp": [6.0, 5.0, 10.0]}}}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["objective"], "paper");
    assert_eq!(v["sim_seconds"], 85.0);
    assert!(
        (v["result"]["cost"].as_f64().unwrap() - 1.01).abs() < 1e-9,
        "{v}"
    );
    let text = s.get("/metrics").await.text().await.unwrap();
    assert!(text.contains("quadtune_evaluation_duration_seconds_count{source=\"evaluate\"} 1\n"));
    s.shutdown().await;
}

// ------------------------------------------------------------------ idempotency, cancel, queue

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idempotent_resubmission_returns_the_same_job() {
    let dir = tmp();
    let s = start(dir.path(), engine(2)).await;
    let body = json!({"objective": "quick", "budget": 20});
    let send = |key: &'static str, body: Value| {
        s.req(reqwest::Method::POST, "/v1/jobs")
            .header("Idempotency-Key", key)
            .json(&body)
            .send()
    };
    let first = send("retry-me-1", body.clone()).await.unwrap();
    assert_eq!(first.status(), StatusCode::ACCEPTED);
    assert_eq!(first.headers()["idempotency-key"], "retry-me-1");
    let first: Value = first.json().await.unwrap();

    let again = send("retry-me-1", body.clone()).await.unwrap();
    assert_eq!(again.status(), StatusCode::ACCEPTED);
    assert_eq!(again.headers()["idempotent-replayed"], "true");
    let again: Value = again.json().await.unwrap();
    assert_eq!(first["id"], again["id"]);

    // Same key, other request: refused, not silently the old job.
    let other = send("retry-me-1", json!({"objective": "quick", "budget": 30}))
        .await
        .unwrap();
    assert_eq!(other.status(), StatusCode::CONFLICT);
    let other: Value = other.json().await.unwrap();
    assert_error(&other, "idempotency_conflict");
    assert_eq!(other["error"]["field"], "Idempotency-Key");

    let new = send("retry-me-2", body.clone()).await.unwrap();
    let new: Value = new.json().await.unwrap();
    assert_ne!(first["id"], new["id"]);

    let list = s.get_json("/v1/jobs").await;
    assert_eq!(list["jobs"].as_array().unwrap().len(), 2);
    // Still the same job after it finished.
    let id = first["id"].as_str().unwrap();
    s.wait_status(id, "succeeded").await;
    let late: Value = send("retry-me-1", body)
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(late["id"], id);
    assert_eq!(late["status"], "succeeded");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_queued_and_running_jobs() {
    let dir = tmp();
    let e = engine(50);
    let s = start(dir.path(), e.clone()).await;
    let a = s.submit(json!({"objective": "long"})).await;
    let b = s.submit(json!({"objective": "long"})).await;

    let r = s.post(&format!("/v1/jobs/{b}/cancel"), &json!({})).await;
    assert_eq!(r.status(), StatusCode::OK);
    let jb: Value = r.json().await.unwrap();
    assert_eq!(jb["status"], "cancelled");

    s.wait_job(&a, "running", |j| {
        j["status"] == "running" && j["progress"]["evaluations"].as_u64() > Some(0)
    })
    .await;
    let r = s.post(&format!("/v1/jobs/{a}/cancel"), &json!({})).await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let ja: Value = r.json().await.unwrap();
    assert_eq!(ja["cancel_requested"], true);
    let ja = s.wait_status(&a, "cancelled").await;
    assert!(ja["progress"]["evaluations"].as_u64().unwrap() < 400);
    assert!(ja["finished_at"].is_string());

    // Cancelling again is fine; a cancelled job has no result.
    let r = s.post(&format!("/v1/jobs/{a}/cancel"), &json!({})).await;
    assert_eq!(r.status(), StatusCode::OK);
    for what in ["result", "plots/convergence.png"] {
        let r = s.get(&format!("/v1/jobs/{a}/{what}")).await;
        assert_eq!(r.status(), StatusCode::CONFLICT, "{what}");
        assert_error(&r.json().await.unwrap(), "no_result");
    }
    // b never ran.
    assert_eq!(e.runs_started(), 1);

    // A succeeded job cannot be cancelled.
    let c = s.submit(json!({"objective": "quick"})).await;
    s.wait_status(&c, "succeeded").await;
    let r = s.post(&format!("/v1/jobs/{c}/cancel"), &json!({})).await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    assert_error(&r.json().await.unwrap(), "job_finished");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_queue_is_429() {
    let dir = tmp();
    let s = start_with(dir.path(), engine(50), |c| c.queue_limit = 2).await;
    let running = s.submit(json!({"objective": "long"})).await;
    s.wait_status(&running, "running").await;
    let r = s
        .req(reqwest::Method::POST, "/v1/jobs")
        .header("Idempotency-Key", "q1")
        .json(&json!({"objective": "long"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    s.submit(json!({"objective": "long"})).await;
    let r = s.post("/v1/jobs", &json!({"objective": "long"})).await;
    assert_eq!(r.status(), StatusCode::TOO_MANY_REQUESTS);
    assert!(r.headers().contains_key("retry-after"));
    assert_error(&r.json().await.unwrap(), "queue_full");
    // A retry of an acknowledged submission still gets its job.
    let r = s
        .req(reqwest::Method::POST, "/v1/jobs")
        .header("Idempotency-Key", "q1")
        .json(&json!({"objective": "long"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_run_one_at_a_time_in_submission_order_and_list_pages() {
    let dir = tmp();
    let s = start(dir.path(), engine(1)).await;
    let mut ids = Vec::new();
    for seed in 0..5 {
        ids.push(s.submit(json!({"objective": "quick", "seed": seed})).await);
    }
    for id in &ids {
        s.wait_status(id, "succeeded").await;
    }
    let mut runs = Vec::new();
    for id in &ids {
        let j = s.job(id).await;
        runs.push((
            j["started_at"].as_str().unwrap().to_owned(),
            j["finished_at"].as_str().unwrap().to_owned(),
        ));
    }
    for w in runs.windows(2) {
        assert!(w[0].1 <= w[1].0, "one at a time, in order: {runs:?}");
    }
    // Pages of 2, newest first.
    let mut seen = Vec::new();
    let mut cursor: Option<String> = None;
    loop {
        let path = match &cursor {
            Some(c) => format!("/v1/jobs?limit=2&cursor={c}"),
            None => "/v1/jobs?limit=2".to_owned(),
        };
        let page = s.get_json(&path).await;
        for j in page["jobs"].as_array().unwrap() {
            seen.push(j["id"].as_str().unwrap().to_owned());
        }
        match page["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_owned()),
            None => break,
        }
    }
    let mut expected = ids.clone();
    expected.reverse();
    assert_eq!(seen, expected);
    let filtered = s.get_json("/v1/jobs?status=queued").await;
    assert!(filtered["jobs"].as_array().unwrap().is_empty());
    let filtered = s.get_json("/v1/jobs?status=succeeded&limit=100").await;
    assert_eq!(filtered["jobs"].as_array().unwrap().len(), 5);
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_slots_run_jobs_concurrently() {
    let dir = tmp();
    let s = start_with(dir.path(), engine(50), |c| c.jobs = 2).await;
    let a = s.submit(json!({"objective": "long"})).await;
    let b = s.submit(json!({"objective": "long"})).await;
    let c = s.submit(json!({"objective": "long"})).await;
    s.wait_status(&a, "running").await;
    s.wait_status(&b, "running").await;
    assert_eq!(s.job(&c).await["status"], "queued");
    let text = s.get("/metrics").await.text().await.unwrap();
    assert!(text.contains("quadtune_job_threads 2\n"), "{text}");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failing_and_panicking_engines_fail_the_job_only() {
    let dir = tmp();
    let s = start(dir.path(), engine(1)).await;
    let objective = |knob: &str| {
        json!({"objective": {
            "scenarios": [{"name": "hover", "duration_s": 1.0}],
            "budget": 50,
            "fake": {knob: 20}
        }})
    };
    let f = s.submit(objective("fail_at")).await;
    let p = s.submit(objective("panic_at")).await;
    let ok = s.submit(json!({"objective": "quick"})).await;
    let jf = s.wait_status(&f, "failed").await;
    assert!(
        jf["error"].as_str().unwrap().contains("fake failure"),
        "{jf}"
    );
    let jp = s.wait_status(&p, "failed").await;
    assert!(jp["error"].as_str().unwrap().contains("panicked"), "{jp}");
    s.wait_status(&ok, "succeeded").await;
    let r = s.get(&format!("/v1/jobs/{f}/result")).await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    s.shutdown().await;
}

// ------------------------------------------------------------------ SSE

/// Reads server-sent events until the stream closes: (event, data) pairs.
async fn read_events(mut resp: reqwest::Response) -> Vec<(String, Value)> {
    let mut buf = String::new();
    let mut events = Vec::new();
    let deadline = Instant::now() + WAIT;
    loop {
        let chunk = tokio::time::timeout_at(deadline.into(), resp.chunk())
            .await
            .expect("event stream did not end")
            .unwrap();
        let Some(chunk) = chunk else { break };
        buf.push_str(std::str::from_utf8(&chunk).unwrap());
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            let mut name = String::new();
            let mut data = String::new();
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("event:") {
                    name = v.trim().to_owned();
                } else if let Some(v) = line.strip_prefix("data:") {
                    data.push_str(v.trim_start());
                }
            }
            if !name.is_empty() {
                events.push((name, serde_json::from_str(&data).unwrap()));
            }
        }
    }
    events
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_stream_progress_until_the_end() {
    let dir = tmp();
    let s = start(dir.path(), engine(15)).await;
    let blocker = s.submit(json!({"objective": "quick"})).await;
    let id = s.submit(json!({"objective": "quick"})).await;
    let resp = s.get(&format!("/v1/jobs/{id}/events")).await;
    assert_eq!(resp.status(), StatusCode::OK);
    assert!(
        resp.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    let events = read_events(resp).await;
    let names: Vec<&str> = events.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names.first(), Some(&"status"), "{names:?}");
    assert_eq!(names.last(), Some(&"end"), "{names:?}");
    assert_eq!(names.iter().filter(|n| **n == "end").count(), 1);
    let progress: Vec<u64> = events
        .iter()
        .filter(|(n, _)| n == "progress")
        .map(|(_, d)| d["evaluations"].as_u64().unwrap())
        .collect();
    assert!(!progress.is_empty(), "{names:?}");
    assert!(progress.windows(2).all(|w| w[0] <= w[1]), "{progress:?}");
    // Each progress event lists the evaluations reported since the previous
    // one (the fake reports every 10th), ending with the event's own count.
    let mut listed = Vec::new();
    for (_, d) in events.iter().filter(|(n, _)| n == "progress") {
        let recent = d["recent"].as_array().expect("recent is an array");
        let numbers: Vec<u64> = recent.iter().map(|p| p[0].as_u64().unwrap()).collect();
        assert!(
            recent
                .iter()
                .all(|p| p[1].as_f64().is_some_and(|c| c > 0.0)),
            "{d}"
        );
        if let Some(&n) = numbers.last() {
            assert_eq!(n, d["evaluations"].as_u64().unwrap(), "{d}");
        }
        listed.extend(numbers);
    }
    assert!(listed.windows(2).all(|w| w[0] < w[1]), "{listed:?}");
    assert!(listed.iter().all(|n| n % 10 == 0 && *n <= 40), "{listed:?}");
    assert_eq!(listed.last(), Some(&40), "{listed:?}");
    let (_, last) = events.last().unwrap();
    assert_eq!(last["status"], "succeeded");
    assert_eq!(last["id"], id.as_str());
    assert_eq!(last["progress"]["evaluations"], 40);
    // It went through `running` (a status event) after starting queued or running.
    assert!(
        events
            .iter()
            .any(|(n, d)| n == "status" && d["status"] == "running")
            || events[0].1["status"] == "running"
    );

    // A finished job: status then end, at once.
    s.wait_status(&blocker, "succeeded").await;
    let events = read_events(s.get(&format!("/v1/jobs/{blocker}/events")).await).await;
    let names: Vec<&str> = events.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["status", "end"]);
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_of_a_cancelled_queued_job_end() {
    let dir = tmp();
    let s = start(dir.path(), engine(50)).await;
    let _running = s.submit(json!({"objective": "long"})).await;
    let queued = s.submit(json!({"objective": "long"})).await;
    let resp = s.get(&format!("/v1/jobs/{queued}/events")).await;
    let reader = tokio::spawn(read_events(resp));
    tokio::time::sleep(Duration::from_millis(100)).await;
    let r = s
        .post(&format!("/v1/jobs/{queued}/cancel"), &json!({}))
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let events = reader.await.unwrap();
    let (name, data) = events.last().unwrap();
    assert_eq!(name, "end");
    assert_eq!(data["status"], "cancelled");
    s.shutdown().await;
}

// ------------------------------------------------------------------ restart, shutdown

fn store_status(data: &Path, id: &str) -> (JobStatus, u32, u64) {
    let store = SqliteStore::open(data).unwrap();
    let j = store.get(id).unwrap().unwrap();
    (j.status, j.attempt, j.evaluations)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn graceful_shutdown_requeues_the_running_job_quickly() {
    let dir = tmp();
    let s = start(dir.path(), engine(50)).await;
    let a = s.submit(json!({"objective": "long"})).await;
    let b = s.submit(json!({"objective": "long"})).await;
    s.wait_job(&a, "running", |j| {
        j["progress"]["evaluations"].as_u64() > Some(0)
    })
    .await;
    // An open event stream must not hold the shutdown up.
    let events = s.get(&format!("/v1/jobs/{a}/events")).await;
    let reader = tokio::spawn(read_events(events));
    let took = s.shutdown().await;
    assert!(took < Duration::from_secs(5), "shutdown took {took:?}");
    let events = reader.await.unwrap();
    assert!(
        events.iter().all(|(n, _)| n != "end"),
        "the job did not end"
    );

    // Re-queued, not cancelled; the queued one untouched.
    assert_eq!(store_status(dir.path(), &a), (JobStatus::Queued, 1, 0));
    assert_eq!(store_status(dir.path(), &b), (JobStatus::Queued, 0, 0));

    // The next server runs it again from the start, before b.
    let s = start(dir.path(), engine(1)).await;
    let ja = s.wait_status(&a, "succeeded").await;
    assert_eq!(ja["attempt"], 2);
    assert_eq!(ja["progress"]["evaluations"], 400);
    let jb = s.wait_status(&b, "succeeded").await;
    assert!(ja["finished_at"].as_str() <= jb["started_at"].as_str());
    s.shutdown().await;
}

/// A server on a runtime of its own, so that it can be dropped like a killed process.
struct Crashable {
    base: String,
    rt: tokio::runtime::Runtime,
}

fn start_crashable(data: &Path, engine: Arc<FakeEngine>) -> Crashable {
    start_crashable_with(data, engine, |_| {})
}

fn start_crashable_with(
    data: &Path,
    engine: Arc<FakeEngine>,
    tweak: impl FnOnce(&mut ServeConfig),
) -> Crashable {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let std_listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    std_listener.set_nonblocking(true).unwrap();
    let addr = std_listener.local_addr().unwrap();
    let config = ServeConfig {
        addr,
        data_dir: data.to_owned(),
        ..ServeConfig::default()
    };
    let mut config = config;
    tweak(&mut config);
    rt.spawn(async move {
        let listener = tokio::net::TcpListener::from_std(std_listener).unwrap();
        serve(config, engine, listener, std::future::pending()).await
    });
    Crashable {
        base: format!("http://{addr}"),
        rt,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crash_keeps_queued_jobs_reruns_the_running_one_and_keeps_results() {
    let dir = tmp();
    let data: PathBuf = dir.path().to_owned();
    let engine1 = engine(50);
    let c = start_crashable(&data, engine1.clone());
    let client = reqwest::Client::new();
    let s = Server {
        base: c.base.clone(),
        client: client.clone(),
        stop: None,
        task: None,
        token: None,
    };
    s.wait_healthy().await;

    let done = s.submit(json!({"objective": "quick", "seed": 7})).await;
    s.wait_status(&done, "succeeded").await;
    let done_result = s.get_json(&format!("/v1/jobs/{done}/result")).await;
    let running = s.submit(json!({"objective": "long", "seed": 1})).await;
    let q1 = s.submit(json!({"objective": "quick", "seed": 1})).await;
    let q2 = s.submit(json!({"objective": "quick", "seed": 2})).await;
    s.wait_job(&running, "running", |j| {
        j["progress"]["evaluations"].as_u64() >= Some(20)
    })
    .await;

    // "SIGKILL": nothing more is written, the runtime is gone.
    engine1.freeze();
    c.rt.shutdown_background();
    assert!(
        client
            .get(format!("{}/healthz", c.base))
            .send()
            .await
            .is_err()
    );

    // On disk: queued still queued, the running job still marked running.
    assert_eq!(store_status(&data, &q1).0, JobStatus::Queued);
    assert_eq!(store_status(&data, &q2).0, JobStatus::Queued);
    let (st, attempt, _) = store_status(&data, &running);
    assert_eq!((st, attempt), (JobStatus::Running, 1));

    let s = start(&data, engine(1)).await;
    let jr = s.wait_status(&running, "succeeded").await;
    assert_eq!(jr["attempt"], 2, "it ran again");
    assert_eq!(jr["progress"]["evaluations"], 400);
    let j1 = s.wait_status(&q1, "succeeded").await;
    let j2 = s.wait_status(&q2, "succeeded").await;
    assert_eq!(
        (j1["attempt"].as_u64(), j2["attempt"].as_u64()),
        (Some(1), Some(1))
    );
    assert!(
        jr["finished_at"].as_str() <= j1["started_at"].as_str(),
        "the interrupted job first"
    );
    // The finished result is intact.
    let again = s.get_json(&format!("/v1/jobs/{done}/result")).await;
    assert_eq!(again, done_result);
    assert_eq!(s.job(&done).await["attempt"], 1);
    // The re-run gives what an uninterrupted run gives (deterministic engine).
    let fresh = s.submit(json!({"objective": "long", "seed": 1})).await;
    s.wait_status(&fresh, "succeeded").await;
    let a = s.get_json(&format!("/v1/jobs/{running}/result")).await;
    let b = s.get_json(&format!("/v1/jobs/{fresh}/result")).await;
    assert_eq!(a, b);
    s.shutdown().await;
}

// ------------------------------------------------------------------ bad input

struct Case {
    method: &'static str,
    path: String,
    content_type: Option<&'static str>,
    headers: Vec<(&'static str, String)>,
    body: Option<String>,
    status: u16,
    code: &'static str,
    field: Option<&'static str>,
}

fn case(
    method: &'static str,
    path: impl Into<String>,
    body: Option<Value>,
    status: u16,
    code: &'static str,
    field: Option<&'static str>,
) -> Case {
    Case {
        method,
        path: path.into(),
        content_type: body.as_ref().map(|_| "application/json"),
        headers: Vec::new(),
        body: body.map(|b| b.to_string()),
        status,
        code,
        field,
    }
}

fn raw(method: &'static str, path: &str, body: &str, status: u16, code: &'static str) -> Case {
    Case {
        method,
        path: path.into(),
        content_type: Some("application/json"),
        headers: Vec::new(),
        body: Some(body.to_owned()),
        status,
        code,
        field: None,
    }
}

fn scenarios(n: usize, seconds: f64) -> Value {
    Value::Array(
        (0..n)
            .map(|i| json!({"name": format!("s{i}"), "duration_s": seconds}))
            .collect(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_input_is_a_clear_4xx() {
    let dir = tmp();
    let s = start(dir.path(), engine(1)).await;
    let done = s.submit(json!({"objective": "quick"})).await;
    s.wait_status(&done, "succeeded").await;
    let unknown = "0123456789abcdef0123456789abcdef";
    let big_pad = "x".repeat(1024 * 1024 + 10);
    let jobs = "/v1/jobs";

    #[rustfmt::skip]
    let mut cases = vec![
        raw("POST", jobs, "{", 400, "invalid_json"),
        raw("POST", jobs, "{\"objective\": \"quick\"} trailing", 400, "invalid_json"),
        raw("POST", jobs, "", 400, "invalid_json"),
        raw("POST", jobs, &"[".repeat(100_000), 400, "invalid_json"),
        case("POST", jobs, Some(json!({"objective": "quick", "budget": "lots"})), 422, "invalid_request", Some("budget")),
        case("POST", jobs, Some(json!({"objective": "quick", "budget": -5})), 422, "invalid_budget", Some("budget")),
        case("POST", jobs, Some(json!({"objective": "quick", "budget": 1.5})), 422, "invalid_budget", Some("budget")),
        case("POST", jobs, Some(json!({"objective": "quick", "seed": "x"})), 422, "invalid_request", Some("seed")),
        case("POST", jobs, Some(json!({"objective": "quick", "optimizer": 3})), 422, "invalid_request", Some("optimizer")),
        case("POST", jobs, Some(json!({"objective": "quick", "colour": "red"})), 422, "invalid_request", Some("colour")),
        case("POST", jobs, Some(json!({})), 422, "invalid_request", Some("objective")),
        case("POST", jobs, Some(json!([])), 422, "invalid_request", None),
        case("POST", jobs, Some(json!({"objective": 42})), 422, "invalid_request", Some("objective")),
        case("POST", jobs, Some(json!({"objective": "../../etc/passwd"})), 422, "invalid_objective_name", Some("objective")),
        case("POST", jobs, Some(json!({"objective": "nope"})), 422, "unknown_objective", Some("objective")),
        case("POST", jobs, Some(json!({"objective": "quick", "optimizer": "gradient-descent"})), 422, "unknown_optimizer", Some("optimizer")),
        case("POST", jobs, Some(json!({"objective": "quick", "cmaes_strategy": "passive"})), 422, "unknown_cmaes_strategy", Some("cmaes_strategy")),
        case("POST", jobs, Some(json!({"objective": "quick", "cmaes_strategy": 1})), 422, "invalid_request", Some("cmaes_strategy")),
        case("POST", jobs, Some(json!({"objective": "quick", "optimizer": "de", "cmaes_strategy": "tutorial"})), 422, "invalid_cmaes_strategy", Some("cmaes_strategy")),
        case("POST", jobs, Some(json!({"objective": "quick", "budget": 100_001})), 422, "limit_exceeded", Some("budget")),
        case("POST", jobs, Some(json!({"objective": "quick", "budget": 0})), 422, "invalid_budget", Some("budget")),
        case("POST", jobs, Some(json!({"objective": "quick", "budget": 1e30})), 422, "limit_exceeded", Some("budget")),
        case("POST", jobs, Some(json!({"objective": {"scenarios": scenarios(1, 10.0), "budget": 200_000}})), 422, "limit_exceeded", Some("objective.optimizer.budget")),
        case("POST", jobs, Some(json!({"objective": {"scenarios": scenarios(1, 601.0)}})), 422, "limit_exceeded", Some("objective")),
        case("POST", jobs, Some(json!({"objective": {"scenarios": scenarios(3, 250.0)}})), 422, "limit_exceeded", Some("objective")),
        case("POST", jobs, Some(json!({"objective": {"scenarios": scenarios(17, 1.0)}})), 422, "limit_exceeded", Some("objective.scenarios")),
        case("POST", jobs, Some(json!({"objective": {"scenarios": scenarios(1, 1.0), "search_space": {"fpid.kp": [9.0, 1.0]}}})), 422, "invalid_objective", Some("objective.search_space.fpid.kp")),
        case("POST", jobs, Some(json!({"objective": {"scenarios": "none"}})), 422, "invalid_objective", Some("objective.scenarios")),
        case("POST", jobs, Some(json!({"objective": {"scenarios": scenarios(1, 1.0), "pad": big_pad}})), 413, "payload_too_large", None),
        case("POST", "/v1/jobs?priority=high", Some(json!({"objective": "quick"})), 400, "unknown_parameter", Some("priority")),
        case("POST", jobs, Some(json!({"objective": "quick", "warm_start": unknown})), 422, "unknown_warm_start", Some("warm_start")),
        case("POST", jobs, Some(json!({"objective": "quick", "warm_start": "../../etc"})), 422, "unknown_warm_start", Some("warm_start")),
        case("POST", jobs, Some(json!({"objective": "quick", "warm_start": 7})), 422, "invalid_request", Some("warm_start")),
        // The fake engine's jobs leave no optimiser state.
        case("POST", jobs, Some(json!({"objective": "quick", "warm_start": done.clone()})), 422, "no_warm_start", Some("warm_start")),
        // evaluate
        case("POST", "/v1/evaluate", Some(json!({"objective": "paper"})), 422, "invalid_request", Some("gains")),
        case("POST", "/v1/evaluate", Some(json!({"objective": "paper", "gains": []})), 422, "invalid_request", Some("gains")),
        case("POST", "/v1/evaluate", Some(json!({"objective": "paper", "gains": {}, "extra": 1})), 422, "invalid_request", Some("extra")),
        case("POST", "/v1/evaluate", Some(json!({"objective": "paper", "gains": {"fpid": {"kp": "x"}}})), 422, "invalid_gains", Some("gains.fpid.kp")),
        case("POST", "/v1/evaluate", Some(json!({"objective": "paper", "gains": {"attitude": {"eps": [0.0, 0.1, 0.1]}}})), 422, "invalid_gains", Some("gains.attitude.eps[0]")),
        case("POST", "/v1/evaluate", Some(json!({"objective": {"scenarios": scenarios(2, 301.0)}, "gains": {}})), 422, "limit_exceeded", Some("objective")),
        case("POST", "/v1/evaluate", Some(json!({"objective": {"scenarios": scenarios(17, 1.0)}, "gains": {}})), 422, "limit_exceeded", Some("objective.scenarios")),
        case("POST", "/v1/evaluate", Some(json!({"objective": "nope", "gains": {}})), 422, "unknown_objective", Some("objective")),
        case("POST", "/v1/evaluate", Some(json!({"objective": "paper", "gains": {}, "pad": "x".repeat(1024 * 1024)})), 413, "payload_too_large", None),
        raw("POST", "/v1/evaluate", "{\"objective\": ", 400, "invalid_json"),
        // listing
        case("GET", "/v1/jobs?status=done", None, 400, "invalid_status", Some("status")),
        case("GET", "/v1/jobs?limit=0", None, 400, "invalid_limit", Some("limit")),
        case("GET", "/v1/jobs?limit=101", None, 400, "invalid_limit", Some("limit")),
        case("GET", "/v1/jobs?limit=abc", None, 400, "invalid_limit", Some("limit")),
        case("GET", "/v1/jobs?cursor=-1", None, 400, "invalid_cursor", Some("cursor")),
        case("GET", "/v1/jobs?cursor=abc", None, 400, "invalid_cursor", Some("cursor")),
        case("GET", "/v1/jobs?offset=3", None, 400, "unknown_parameter", Some("offset")),
        case("GET", "/v1/jobs?limit=1&limit=2", None, 400, "duplicate_parameter", Some("limit")),
        // unknown jobs and ids that are not ids
        case("GET", format!("/v1/jobs/{unknown}"), None, 404, "job_not_found", Some("id")),
        case("GET", "/v1/jobs/not-a-job", None, 404, "job_not_found", Some("id")),
        case("GET", "/v1/jobs/..%2F..%2Fquadtune.db", None, 404, "job_not_found", Some("id")),
        case("POST", format!("/v1/jobs/{unknown}/cancel"), None, 404, "job_not_found", Some("id")),
        case("GET", format!("/v1/jobs/{unknown}/events"), None, 404, "job_not_found", Some("id")),
        case("GET", format!("/v1/jobs/{unknown}/result"), None, 404, "job_not_found", Some("id")),
        case("GET", format!("/v1/jobs/{unknown}/export?format=c"), None, 404, "job_not_found", Some("id")),
        case("GET", format!("/v1/jobs/{unknown}/history"), None, 404, "job_not_found", Some("id")),
        case("GET", format!("/v1/jobs/{unknown}/plots/convergence.png"), None, 404, "job_not_found", Some("id")),
        // exports and plots of a real job
        case("GET", format!("/v1/jobs/{done}/export"), None, 400, "missing_parameter", Some("format")),
        case("GET", format!("/v1/jobs/{done}/export?format=pdf"), None, 400, "unknown_format", Some("format")),
        case("GET", format!("/v1/jobs/{done}/export?format=..%2Fbest.json"), None, 400, "unknown_format", Some("format")),
        case("GET", format!("/v1/jobs/{done}/plots/secret.png"), None, 404, "unknown_plot", Some("name")),
        case("GET", format!("/v1/jobs/{done}/plots/convergence"), None, 404, "unknown_plot", Some("name")),
        case("GET", format!("/v1/jobs/{done}/plots/..%2F..%2Fquadtune.db"), None, 404, "unknown_plot", Some("name")),
        case("GET", format!("/v1/jobs/{done}/plots/attitude.png"), None, 404, "not_available", None),
        case("GET", format!("/v1/jobs/{done}/plots/attitude.png?scenario=nope"), None, 404, "unknown_scenario", Some("scenario")),
        case("GET", format!("/v1/jobs/{done}/plots/attitude.png?scenario=.."), None, 404, "unknown_scenario", Some("scenario")),
        case("GET", format!("/v1/jobs/{done}/plots/attitude.png?scenario=hover%2F..%2F.."), None, 404, "unknown_scenario", Some("scenario")),
        case("GET", format!("/v1/jobs/{done}/plots/attitude.png?size=big"), None, 400, "unknown_parameter", Some("size")),
        case("GET", format!("/v1/jobs/{done}?verbose=1"), None, 400, "unknown_parameter", Some("verbose")),
        // objectives
        case("GET", "/v1/objectives/nope", None, 404, "objective_not_found", Some("name")),
        case("GET", "/v1/objectives/Paper", None, 404, "objective_not_found", Some("name")),
        case("GET", "/v1/objectives/..%2F..%2Fetc%2Fpasswd", None, 404, "objective_not_found", Some("name")),
        // routing
        case("GET", "/v1/nothing", None, 404, "not_found", None),
        case("DELETE", jobs, None, 405, "method_not_allowed", None),
        case("GET", "/v1/evaluate", None, 405, "method_not_allowed", None),
    ];
    let mut text_plain = case("POST", jobs, None, 415, "unsupported_media_type", None);
    text_plain.content_type = Some("text/plain");
    text_plain.body = Some(json!({"objective": "quick"}).to_string());
    cases.push(text_plain);
    let mut no_type = case(
        "POST",
        "/v1/evaluate",
        None,
        415,
        "unsupported_media_type",
        None,
    );
    no_type.body = Some("{}".into());
    cases.push(no_type);
    for key in ["", "é", &"k".repeat(256), "two words"] {
        let mut c = case(
            "POST",
            jobs,
            Some(json!({"objective": "quick"})),
            400,
            "invalid_idempotency_key",
            Some("Idempotency-Key"),
        );
        c.headers.push(("Idempotency-Key", key.to_owned()));
        cases.push(c);
    }

    let mut failures = Vec::new();
    for c in &cases {
        let method = reqwest::Method::from_bytes(c.method.as_bytes()).unwrap();
        let mut req = s.req(method, &c.path);
        if let Some(ct) = c.content_type {
            req = req.header("content-type", ct);
        }
        for (k, v) in &c.headers {
            req = req.header(
                *k,
                reqwest::header::HeaderValue::from_bytes(v.as_bytes()).unwrap(),
            );
        }
        if let Some(b) = &c.body {
            req = req.body(b.clone());
        }
        let resp = req.send().await.unwrap();
        let status = resp.status().as_u16();
        let body: Value = resp.json().await.unwrap_or(Value::Null);
        let got = (
            status,
            body["error"]["code"].as_str(),
            body["error"]["field"].as_str(),
        );
        if got != (c.status, Some(c.code), c.field) || body["error"]["message"].as_str().is_none() {
            failures.push(format!(
                "{} {}: expected {} {} {:?}, got {status} {body}",
                c.method,
                &c.path[..c.path.len().min(80)],
                c.status,
                c.code,
                c.field
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} case(s) failed:\n{}",
        failures.len(),
        failures.join("\n")
    );

    // Nothing of that was queued, and the server is fine.
    let list = s.get_json("/v1/jobs").await;
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);
    assert_eq!(s.get("/healthz").await.status(), StatusCode::OK);
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queued_jobs_have_no_history_or_result_yet() {
    let dir = tmp();
    let s = start(dir.path(), engine(50)).await;
    let a = s.submit(json!({"objective": "long"})).await;
    let b = s.submit(json!({"objective": "long"})).await;
    s.wait_status(&a, "running").await;
    // History, result, export and plots agree: 409 until the job has
    // finished.
    for id in [&a, &b] {
        for what in [
            "history",
            "result",
            "export?format=c",
            "plots/convergence.png",
        ] {
            let r = s.get(&format!("/v1/jobs/{id}/{what}")).await;
            assert_eq!(r.status(), StatusCode::CONFLICT, "{what}");
            assert_error(&r.json().await.unwrap(), "job_not_finished");
        }
    }
    let r = s.get(&format!("/v1/jobs/{b}/export?format=c")).await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    assert_error(&r.json().await.unwrap(), "job_not_finished");
    s.shutdown().await;
}

// ------------------------------------------------------------------ slow clients

/// Timeouts short enough to wait for in a test.
const SHORT: Duration = Duration::from_millis(300);

async fn start_impatient(data: &Path, engine: Arc<FakeEngine>) -> Server {
    start_with(data, engine, |c| {
        c.header_read_timeout = SHORT;
        c.body_read_timeout = SHORT;
    })
    .await
}

/// A raw client on a blocking thread (the runtime's workers serve the
/// server): connects, writes `chunks` with `pause` after each (ignoring
/// write errors: the server may have closed already), and reads until the
/// server closes the connection, at most [`WAIT`]. Returns what it read and
/// how long after connecting the connection was closed.
async fn raw_exchange(addr: &str, chunks: Vec<Vec<u8>>, pause: Duration) -> (String, Duration) {
    use std::io::Write as _;
    let addr = addr.to_owned();
    tokio::task::spawn_blocking(move || {
        let started = Instant::now();
        let mut sock = std::net::TcpStream::connect(&addr).unwrap();
        sock.set_read_timeout(Some(WAIT)).unwrap();
        let mut reader = sock.try_clone().unwrap();
        let read = std::thread::spawn(move || {
            // In the dripped head a byte lands just before the server's
            // timer fires now and then: its close is a reset.
            let (answer, closed) = common::net::read_until_closed(&mut reader);
            (answer, closed, started.elapsed())
        });
        for chunk in chunks {
            if sock.write_all(&chunk).is_err() {
                break;
            }
            std::thread::sleep(pause);
        }
        let (answer, closed, took) = read.join().unwrap();
        let answer = String::from_utf8_lossy(&answer).into_owned();
        if let Err(e) = closed {
            panic!("not closed within {WAIT:?} ({e}); got {answer:?}");
        }
        (answer, took)
    })
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn late_heads_are_closed_unanswered() {
    let dir = tmp();
    let s = start_impatient(dir.path(), engine(1)).await;
    let addr = s.base.strip_prefix("http://").unwrap().to_owned();

    // Nothing at all.
    let (answer, took) = raw_exchange(&addr, vec![], Duration::ZERO).await;
    assert_eq!(answer, "");
    assert!(took >= SHORT, "closed after {took:?}");

    // A head dripped a byte every 50 ms would take about 2 s; the timer
    // counts from the start of the head, not from its last byte.
    let head = format!("GET /healthz HTTP/1.1\r\nHost: {addr}\r\n\r\n");
    assert!(head.len() > 30);
    let bytes = head.bytes().map(|b| vec![b]).collect();
    let (answer, took) = raw_exchange(&addr, bytes, Duration::from_millis(50)).await;
    assert_eq!(answer, "");
    assert!(
        took >= SHORT && took < Duration::from_millis(1200),
        "closed after {took:?}"
    );

    // An idle keep-alive connection is closed the same way; a client's pool
    // notices and opens another. The wait is well past the timeout: were the
    // server's close still on its way when the pool reused the connection,
    // the request would fail, and a loaded machine fires timers late.
    assert_eq!(s.get("/healthz").await.status(), StatusCode::OK);
    tokio::time::sleep(SHORT * 5).await;
    assert_eq!(s.get("/healthz").await.status(), StatusCode::OK);
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_body_is_408_and_a_long_stream_is_not_cut() {
    let dir = tmp();
    let s = start_impatient(dir.path(), engine(20)).await;
    let addr = s.base.strip_prefix("http://").unwrap().to_owned();

    for path in ["/v1/jobs", "/v1/evaluate"] {
        // 10 of the 100 bytes promised.
        let request = format!(
            "POST {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
             Content-Length: 100\r\n\r\n{{\"objectiv"
        );
        let (answer, took) = raw_exchange(&addr, vec![request.into_bytes()], Duration::ZERO).await;
        assert!(answer.starts_with("HTTP/1.1 408 "), "{path}: {answer}");
        assert!(
            answer
                .to_ascii_lowercase()
                .contains("\r\nconnection: close\r\n"),
            "{path}: {answer}"
        );
        let body: Value = serde_json::from_str(answer.split_once("\r\n\r\n").unwrap().1).unwrap();
        assert_error(&body, "request_timeout");
        assert!(took >= SHORT, "{path}: answered after {took:?}");
    }

    // A job of about 800 ms: its event stream outlives both timeouts, since
    // the connection is not waiting for a head while it streams.
    let id = s.submit(json!({"objective": "long"})).await;
    let events = read_events(s.get(&format!("/v1/jobs/{id}/events")).await).await;
    let (last, end) = events.last().expect("events");
    assert_eq!(last, "end", "{events:?}");
    assert_eq!(end["status"], "succeeded");
    let jobs = s.get_json("/v1/jobs").await;
    assert_eq!(jobs["jobs"].as_array().map(Vec::len), Some(1), "{jobs}");
    s.shutdown().await;
}

// ------------------------------------------------------------------ token

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn token_guards_everything_but_healthz() {
    let dir = tmp();
    let s = start_with(dir.path(), engine(1), |c| {
        c.token = Some("s3cret-token".into())
    })
    .await;
    let anon = reqwest::Client::new();
    let url = |p: &str| s.url(p);

    let r = anon.get(url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);

    for path in ["/v1/objectives", "/v1/jobs", "/metrics", "/v1/nothing"] {
        let r = anon.get(url(path)).send().await.unwrap();
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "{path}");
        assert!(
            r.headers()["www-authenticate"]
                .to_str()
                .unwrap()
                .starts_with("Bearer")
        );
        assert_error(&r.json().await.unwrap(), "unauthorized");
    }
    for bad in [
        "Bearer wrong",
        "Bearer s3cret-toke",
        "Bearer s3cret-token-and-more",
        "Basic s3cret-token",
        "s3cret-token",
    ] {
        let r = anon
            .get(url("/v1/objectives"))
            .header("authorization", bad)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "{bad}");
    }
    let r = anon
        .post(url("/v1/jobs"))
        .json(&json!({"objective": "quick"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);

    // The right token, in either case of the scheme.
    for good in ["Bearer s3cret-token", "bearer s3cret-token"] {
        let r = anon
            .get(url("/v1/objectives"))
            .header("authorization", good)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{good}");
    }
    let id = s.submit(json!({"objective": "quick"})).await;
    s.wait_status(&id, "succeeded").await;
    assert_eq!(s.get("/metrics").await.status(), StatusCode::OK);
    // Nothing was submitted without the token.
    assert_eq!(
        s.get_json("/v1/jobs").await["jobs"]
            .as_array()
            .unwrap()
            .len(),
        1
    );
    s.shutdown().await;
}

#[test]
fn binding_beyond_loopback_needs_a_token() {
    let a = |s: &str| s.parse().unwrap();
    assert_eq!(check_bind(a("127.0.0.1:8080"), None), Ok(()));
    assert_eq!(check_bind(a("127.3.2.1:8080"), None), Ok(()));
    assert_eq!(check_bind(a("[::1]:8080"), None), Ok(()));
    assert_eq!(check_bind(a("[::ffff:127.0.0.1]:8080"), None), Ok(()));
    assert_eq!(
        check_bind(a("0.0.0.0:8080"), None),
        Err(BindError::NonLoopbackWithoutToken(a("0.0.0.0:8080")))
    );
    assert!(check_bind(a("[::]:8080"), None).is_err());
    assert!(check_bind(a("192.0.2.10:8080"), None).is_err());
    assert_eq!(
        check_bind(a("0.0.0.0:8080"), Some("t")),
        Err(BindError::ShortToken {
            addr: a("0.0.0.0:8080"),
            len: 1
        })
    );
    assert_eq!(check_bind(a("127.0.0.1:8080"), Some("t")), Ok(()));
    assert_eq!(
        check_bind(a("0.0.0.0:8080"), Some(&"é".repeat(31))),
        Err(BindError::ShortToken {
            addr: a("0.0.0.0:8080"),
            len: 31
        }),
        "31 characters (62 bytes) are one short"
    );
    assert_eq!(check_bind(a("0.0.0.0:8080"), Some(&"t".repeat(32))), Ok(()));
    assert_eq!(
        check_bind(a("127.0.0.1:8080"), Some("")),
        Err(BindError::EmptyToken)
    );
}

#[test]
fn tokens_come_from_a_file_trimmed_and_never_empty() {
    use quadtune::api::{TokenError, load_token};
    let dir = tmp();
    let file = dir.path().join("token");
    std::fs::write(&file, "  s3cret\n").unwrap();
    assert_eq!(load_token(Some(&file)).unwrap().as_deref(), Some("s3cret"));
    std::fs::write(&file, "\n").unwrap();
    assert!(matches!(load_token(Some(&file)), Err(TokenError::Empty(_))));
    assert!(matches!(
        load_token(Some(&dir.path().join("missing"))),
        Err(TokenError::Read { .. })
    ));
}

/// The service's tests run on the fake engine and its contract documents
/// one code for a refused objective: both engines must give it for
/// inverted or equal bounds.
#[test]
fn inverted_bounds_are_invalid_objective_in_both_engines() {
    use quadtune::api::tuning::TuningEngine;
    use quadtune::api::{Engine, JobRequest, ObjectiveRef};
    let inline = |objective: Value| JobRequest {
        objective: ObjectiveRef::Inline(objective),
        optimizer: None,
        budget: None,
        seed: None,
        warm_start: None,
        cmaes_strategy: None,
    };
    let real = |low: f64, high: f64| {
        TuningEngine::default()
            .prepare(&inline(json!({
                "name": "t",
                "scenarios": [{"name": "nominal", "duration": 1}],
                "space": [{"path": "fpid.kp", "low": low, "high": high}],
            })))
            .unwrap_err()
    };
    let invalid = |e: EngineError| match e {
        EngineError::Invalid(f) => f,
        other => panic!("expected invalid input, got {other:?}"),
    };
    let fake = |low: f64, high: f64| {
        FakeEngine::new()
            .prepare(&inline(json!({
                "scenarios": [{"name": "hover", "duration_s": 1.0}],
                "search_space": {"fpid.kp": [low, high]},
            })))
            .unwrap_err()
    };
    for (low, high) in [(5.0, 1.0), (3.0, 3.0)] {
        let (r, f) = (invalid(real(low, high)), invalid(fake(low, high)));
        assert_eq!(r.code, "invalid_objective", "{r}");
        assert_eq!(r.field.as_deref(), Some("objective.space[0].low[0]"));
        assert_eq!(f.code, r.code, "{f}");
        assert_eq!(f.field.as_deref(), Some("objective.search_space.fpid.kp"));
    }
}

/// The real engine refuses a warm start from another search space, naming
/// `warm_start` and the differing dimension, and takes one from the same.
#[test]
fn a_warm_start_from_another_space_is_refused_by_the_real_engine() {
    use quadtune::api::tuning::TuningEngine;
    use quadtune::api::{Engine, JobRequest, ObjectiveRef};
    use quadtune::tune::Objective;
    use quadtune::tune::warm::OptimizerState;
    let objective = |high: f64| {
        json!({
            "name": "t",
            "scenarios": [{"name": "nominal", "duration": 1}],
            "space": [{"path": "fpid.kp", "low": 1, "high": high}],
        })
    };
    let space = Objective::from_value(&objective(20.0)).unwrap().space;
    let state = OptimizerState::new(
        &space,
        quadtune::optim::OptimizerKind::Cmaes,
        vec![0.5; 3],
        1.0,
        None,
    );
    let request = |high: f64| JobRequest {
        objective: ObjectiveRef::Inline(objective(high)),
        optimizer: None,
        budget: None,
        seed: None,
        warm_start: Some(state.clone()),
        cmaes_strategy: None,
    };
    let engine = TuningEngine {
        objectives_dir: None,
        max_flights: u64::MAX,
    };
    let p = engine.prepare(&request(20.0)).unwrap();
    // fpid.kp on its three axes: three dimensions.
    assert_eq!(p.warm.as_ref().map(|w| w.x.clone()), Some(vec![0.5; 3]));
    match engine.prepare(&request(30.0)) {
        Err(EngineError::Invalid(f)) => {
            assert_eq!(f.code, "warm_start_mismatch", "{f}");
            assert_eq!(f.field.as_deref(), Some("warm_start"));
            assert!(
                f.message.contains("space[0]") && f.message.contains("[1, 30]"),
                "{f}"
            );
        }
        other => panic!("expected invalid input, got {other:?}"),
    }
}

/// The fake accepts exactly the real engine's optimisers (it once lacked `sa`).
#[test]
fn the_fake_accepts_the_real_optimisers() {
    use quadtune::api::{Engine, JobRequest, ObjectiveRef};
    use quadtune::optim::OptimizerKind;
    let e = FakeEngine::new();
    let with = |objective: ObjectiveRef, optimizer: Option<OptimizerKind>| JobRequest {
        objective,
        optimizer,
        budget: None,
        seed: None,
        warm_start: None,
        cmaes_strategy: None,
    };
    for kind in OptimizerKind::ALL {
        let p = e
            .prepare(&with(ObjectiveRef::Named("quick".into()), Some(kind)))
            .unwrap_or_else(|err| panic!("{kind}: {err}"));
        assert_eq!(p.optimizer, kind);
        // And as an objective's own optimiser, by name.
        let own =
            json!({"scenarios": [{"name": "hover", "duration_s": 1.0}], "optimizer": kind.name()});
        let p = e.prepare(&with(ObjectiveRef::Inline(own), None)).unwrap();
        assert_eq!(p.optimizer, kind);
    }
    // A request's unknown name never reaches an engine (the service parses
    // it); an objective's own is the fake's to refuse.
    let own = json!({"scenarios": [{"name": "hover", "duration_s": 1.0}], "optimizer": "bfgs"});
    match e.prepare(&with(ObjectiveRef::Inline(own), None)) {
        Err(EngineError::Invalid(f)) => assert_eq!(f.code, "unknown_optimizer"),
        other => panic!("expected unknown_optimizer, got {other:?}"),
    }
}

// ------------------------------------------------------------------ files

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn data_run_directories_and_database_are_private() {
    use std::os::unix::fs::PermissionsExt as _;
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    let dir = tmp();
    let data = dir.path().join("data");
    // Left world-readable by an older version: tightened at start.
    std::fs::create_dir_all(data.join("jobs")).unwrap();
    for d in [data.clone(), data.join("jobs")] {
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let s = start(&data, engine(1)).await;
    assert_eq!(mode(&data.join("jobs")), 0o700, "jobs directory at start");
    let id = s.submit(json!({"objective": "quick"})).await;
    s.wait_status(&id, "succeeded").await;
    assert_eq!(mode(&data), 0o700, "data directory");
    assert_eq!(mode(&data.join("jobs")), 0o700, "jobs directory");
    assert_eq!(mode(&data.join("jobs").join(&id)), 0o700, "run directory");
    for db in ["quadtune.db", "quadtune.db-wal", "quadtune.db-shm"] {
        assert_eq!(mode(&data.join(db)), 0o600, "{db}");
    }
    s.shutdown().await;
}

/// `--store` elsewhere (a SQLite file in another directory, or
/// PostgreSQL): the data directory, which holds the run directories, is
/// still made private.
#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_data_directory_is_private_when_the_store_is_elsewhere() {
    use std::os::unix::fs::PermissionsExt as _;
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    let dir = tmp();
    let data = dir.path().join("data");
    std::fs::create_dir_all(&data).unwrap();
    std::fs::set_permissions(&data, std::fs::Permissions::from_mode(0o755)).unwrap();
    let db = dir.path().join("store").join("jobs.db");
    let s = start_with(&data, engine(1), |c| {
        c.store = Some(quadtune::store::StoreSpec::Sqlite(db.clone()));
    })
    .await;
    assert_eq!(mode(&data), 0o700, "data directory");
    assert_eq!(mode(&data.join("jobs")), 0o700, "jobs directory");
    assert!(!data.join("quadtune.db").exists(), "the store is elsewhere");
    assert_eq!(mode(&db), 0o600, "the store's file");
    s.shutdown().await;
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_planted_link_in_a_job_directory_is_not_followed() {
    use std::os::unix::fs::symlink;
    let dir = tmp();
    let data = dir.path().join("data");
    let secret = dir.path().join("passwd");
    std::fs::write(&secret, "root:x:0:0:secret").unwrap();
    let s = start(&data, engine(1)).await;
    let id = s.submit(json!({"objective": "quick"})).await;
    s.wait_status(&id, "succeeded").await;
    let run = data.join("jobs").join(&id);
    for file in ["history.csv", "result.json", "convergence.png"] {
        std::fs::remove_file(run.join(file)).unwrap();
        symlink(&secret, run.join(file)).unwrap();
    }
    // A scenario's plot directory replaced by a link to elsewhere.
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    std::fs::write(elsewhere.join("attitude.png"), "root:x:0:0:secret").unwrap();
    let plots = run.join("plots");
    let scenario = std::fs::read_dir(&plots)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .file_name();
    std::fs::remove_dir_all(plots.join(&scenario)).unwrap();
    symlink(&elsewhere, plots.join(&scenario)).unwrap();
    let scenario = scenario.to_str().unwrap().to_owned();
    for path in [
        format!("/v1/jobs/{id}/history"),
        format!("/v1/jobs/{id}/result"),
        format!("/v1/jobs/{id}/plots/convergence.png"),
        format!("/v1/jobs/{id}/plots/attitude.png?scenario={scenario}"),
    ] {
        let r = s.get(&path).await;
        let status = r.status();
        let text = r.text().await.unwrap();
        assert!(!text.contains("secret"), "{path} served the link's target");
        assert!(status.is_client_error(), "{path}: {status} {text}");
        let body: Value = serde_json::from_str(&text).unwrap();
        assert!(body["error"]["code"].is_string(), "{path}: {text}");
    }
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_that_crashes_on_every_attempt_fails_after_max_attempts() {
    let dir = tmp();
    let data: PathBuf = dir.path().to_owned();
    let client = reqwest::Client::new();
    let mut crashing = None;
    let mut behind = None;
    for attempt in 1..=2 {
        let e = engine(50);
        let c = start_crashable_with(&data, e.clone(), |c| c.max_attempts = 2);
        let s = Server {
            base: c.base.clone(),
            client: client.clone(),
            stop: None,
            task: None,
            token: None,
        };
        s.wait_healthy().await;
        if crashing.is_none() {
            crashing = Some(s.submit(json!({"objective": "long", "seed": 1})).await);
            behind = Some(s.submit(json!({"objective": "quick", "seed": 1})).await);
        }
        let id = crashing.clone().unwrap();
        let job = s.wait_status(&id, "running").await;
        assert_eq!(job["attempt"], attempt);
        // "SIGKILL" while it runs.
        e.freeze();
        c.rt.shutdown_background();
    }
    let (crashing, behind) = (crashing.unwrap(), behind.unwrap());
    let s = start_with(&data, engine(1), |c| c.max_attempts = 2).await;
    let job = s.job(&crashing).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["attempt"], 2, "{job}");
    let why = job["error"].as_str().unwrap_or_default();
    assert!(why.contains("2 attempts"), "{job}");
    // The queue behind it is not held.
    s.wait_status(&behind, "succeeded").await;
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn expect_continue_with_a_body_over_the_limit_is_413_at_once() {
    let dir = tmp();
    let s = start_impatient(dir.path(), engine(1)).await;
    let addr = s.base.trim_start_matches("http://").to_owned();
    let head = format!(
        "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nExpect: 100-continue\r\nConnection: close\r\n\r\n",
        2 * 1024 * 1024
    );
    // The head only: a client that asked for 100 waits for it before the body.
    let (answer, _) = raw_exchange(&addr, vec![head.into_bytes()], Duration::ZERO).await;
    assert!(
        answer.starts_with("HTTP/1.1 413"),
        "expected 413 first, got {answer:?}"
    );
    assert!(!answer.contains("100 Continue"), "{answer:?}");
    assert!(answer.contains("payload_too_large"), "{answer:?}");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_empty_status_filter_is_400_as_its_enum_says() {
    let dir = tmp();
    let s = start(dir.path(), engine(1)).await;
    let r = s.get("/v1/jobs?status=").await;
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    let body: Value = r.json().await.unwrap();
    assert_error(&body, "invalid_status");
    assert_eq!(body["error"]["field"], "status");
    // The cursor's pattern, `^[1-9][0-9]{0,17}$`, is what the server takes.
    for bad in ["", "0", "01", "-1", "+1", "1234567890123456789", "x"] {
        let r = s.get(&format!("/v1/jobs?cursor={bad}")).await;
        assert_eq!(r.status(), StatusCode::BAD_REQUEST, "cursor {bad:?}");
        assert_error(&r.json().await.unwrap(), "invalid_cursor");
    }
    for good in ["1", "123456789012345678"] {
        let r = s.get(&format!("/v1/jobs?cursor={good}")).await;
        assert_eq!(r.status(), StatusCode::OK, "cursor {good:?}");
    }
    // The format's pattern allows ASCII whitespace around a name, not the
    // Unicode whitespace `str::trim` would also take (U+0085, U+00A0) nor
    // JSON Schema's `\s` (U+FEFF). Refused before the job is looked up.
    for format in [
        "",
        "%C2%85json",
        "%C2%A0json",
        "%EF%BB%BFjson",
        "json%C2%85",
    ] {
        let r = s
            .get(&format!(
                "/v1/jobs/0123456789abcdef0123456789abcdef/export?format={format}"
            ))
            .await;
        assert_eq!(r.status(), StatusCode::BAD_REQUEST, "format={format}");
        assert_error(&r.json().await.unwrap(), "unknown_format");
    }
    // ASCII whitespace is ignored: the format is fine, the job unknown.
    let r = s
        .get("/v1/jobs/0123456789abcdef0123456789abcdef/export?format=%20json%09")
        .await;
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    assert_error(&r.json().await.unwrap(), "job_not_found");
    s.shutdown().await;
}
