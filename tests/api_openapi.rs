//! The served routes and `api/openapi.yaml` must agree: same paths and
//! methods, same operation ids, and `/healthz`-style routes (no token) marked
//! `security: []` there; and what the server answers must be what the
//! contract describes: every operation's success body and the error body,
//! validated against the contract's schemas, on the fake engine and (result,
//! front, export) on the real one.

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use quadtune::api::routes::ROUTES;
use quadtune::api::tuning::{DEFAULT_MAX_FLIGHTS, TuningEngine};
use quadtune::api::{Engine, ServeConfig, serve};
use serde_norway::Value;

mod common;

use common::contract::Contract;
use common::fake::FakeEngine;

const METHODS: &[&str] = &[
    "get", "put", "post", "delete", "options", "head", "patch", "trace",
];

fn spec() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/api/openapi.yaml");
    let text = std::fs::read_to_string(path).expect("api/openapi.yaml");
    serde_norway::from_str(&text).expect("api/openapi.yaml is YAML")
}

/// (method, path, operationId, needs token) of every operation in the spec.
fn documented(spec: &Value) -> BTreeSet<(String, String, String, bool)> {
    let global_security = spec
        .get("security")
        .and_then(Value::as_sequence)
        .is_some_and(|s| !s.is_empty());
    let paths = spec
        .get("paths")
        .and_then(Value::as_mapping)
        .expect("paths");
    let mut out = BTreeSet::new();
    for (path, item) in paths {
        let path = path.as_str().expect("path key").to_owned();
        let item = item.as_mapping().expect("path item");
        for (method, op) in item {
            let method = method.as_str().expect("method key");
            if !METHODS.contains(&method) {
                continue;
            }
            let op_id = op
                .get("operationId")
                .and_then(Value::as_str)
                .unwrap_or_else(|| panic!("{method} {path} has no operationId"))
                .to_owned();
            let needs_token = match op.get("security").and_then(Value::as_sequence) {
                Some(s) => !s.is_empty(),
                None => global_security,
            };
            out.insert((method.to_owned(), path.clone(), op_id, needs_token));
        }
    }
    out
}

#[test]
fn served_routes_match_the_openapi_file() {
    let spec = spec();
    let version = spec.get("openapi").and_then(Value::as_str).unwrap_or("");
    assert!(version.starts_with("3.1"), "OpenAPI 3.1, found {version:?}");
    let documented = documented(&spec);
    let served: BTreeSet<_> = ROUTES
        .iter()
        .map(|r| {
            (
                r.method.as_str().to_owned(),
                r.path.to_owned(),
                r.operation_id.to_owned(),
                r.auth,
            )
        })
        .collect();
    let missing_in_spec: Vec<_> = served.difference(&documented).collect();
    let missing_in_server: Vec<_> = documented.difference(&served).collect();
    assert!(
        missing_in_spec.is_empty() && missing_in_server.is_empty(),
        "served but not documented (or documented differently): {missing_in_spec:#?}\n\
         documented but not served: {missing_in_server:#?}"
    );
}

/// Resolves a local `$ref` (`#/components/...`).
fn resolve<'a>(spec: &'a Value, v: &'a Value) -> &'a Value {
    match v.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let mut cur = spec;
            for part in r.trim_start_matches("#/").split('/') {
                cur = cur.get(part).unwrap_or_else(|| panic!("dangling $ref {r}"));
            }
            cur
        }
        None => v,
    }
}

#[test]
fn every_path_parameter_is_declared_and_every_error_uses_the_error_schema() {
    let spec = spec();
    let paths = spec.get("paths").and_then(Value::as_mapping).unwrap();
    for (path, item) in paths {
        let path = path.as_str().unwrap();
        let in_path: BTreeSet<&str> = path
            .split('{')
            .skip(1)
            .filter_map(|s| s.split('}').next())
            .collect();
        for (method, op) in item.as_mapping().unwrap() {
            let method = method.as_str().unwrap();
            if !METHODS.contains(&method) {
                continue;
            }
            let declared: BTreeSet<&str> = op
                .get("parameters")
                .and_then(Value::as_sequence)
                .into_iter()
                .flatten()
                .map(|p| resolve(&spec, p))
                .filter(|p| p.get("in").and_then(Value::as_str) == Some("path"))
                .filter_map(|p| p.get("name").and_then(Value::as_str))
                .collect();
            assert_eq!(in_path, declared, "{method} {path}: path parameters");
            let responses = op
                .get("responses")
                .and_then(Value::as_mapping)
                .unwrap_or_else(|| panic!("{method} {path}: no responses"));
            for (code, resp) in responses {
                let code = code.as_str().unwrap_or_default();
                let resp = resolve(&spec, resp);
                if code.starts_with('4') {
                    let schema = resp
                        .get("content")
                        .and_then(|c| c.get("application/json"))
                        .and_then(|c| c.get("schema"))
                        .and_then(|s| s.get("$ref"))
                        .and_then(Value::as_str);
                    assert_eq!(
                        schema,
                        Some("#/components/schemas/Error"),
                        "{method} {path} {code}: errors use the Error schema"
                    );
                }
            }
        }
    }
}

/// The contract's enums and name lists are the server's enums: a status,
/// optimiser or export format added to the code and not to the contract
/// (or the other way round) fails here.
#[test]
fn the_contract_lists_the_names_the_server_derives() {
    use quadtune::export::Format;
    use quadtune::optim::OptimizerKind;
    use quadtune::store::JobStatus;
    let spec = spec();
    let schemas = spec
        .get("components")
        .and_then(|c| c.get("schemas"))
        .unwrap();
    let status: Vec<&str> = schemas["JobStatus"]["enum"]
        .as_sequence()
        .expect("JobStatus has an enum")
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        status,
        JobStatus::NAMES,
        "components.schemas.JobStatus.enum"
    );

    // The export format is a free string (extensions are accepted too); its
    // description lists the names.
    let export = spec["paths"]["/v1/jobs/{id}/export"]["get"]["parameters"]
        .as_sequence()
        .unwrap()
        .iter()
        .find(|p| p["name"].as_str() == Some("format"))
        .expect("export has a format parameter");
    let text = export["description"].as_str().unwrap().replace('\n', " ");
    for name in Format::NAMES {
        assert!(
            text.split(|c: char| !c.is_ascii_alphanumeric())
                .any(|w| w == name),
            "the export format description lacks {name}: {text}"
        );
    }

    // Each format's media type is one of the export's answers.
    let media = spec["paths"]["/v1/jobs/{id}/export"]["get"]["responses"]["200"]["content"]
        .as_mapping()
        .expect("the export's answer has content");
    for format in Format::ALL {
        let base = format.content_type().split(';').next().unwrap();
        assert!(
            media.keys().any(|k| k.as_str() == Some(base)),
            "the export's answer lacks {base} ({format})"
        );
    }

    // So is the optimiser of a submission (`null` keeps the objective's).
    let optimizer = &schemas["JobSubmission"]["properties"]["optimizer"]["description"];
    let text = optimizer.as_str().expect("the optimizer has a description");
    for name in OptimizerKind::NAMES {
        assert!(
            text.split(|c: char| !c.is_ascii_alphanumeric() && c != '-')
                .any(|w| w == name),
            "the optimizer description lacks {name}: {text}"
        );
    }
}

// ------------------------------------------------------------ response bodies

/// A service on loopback, in-process, stopped when dropped.
struct Service {
    base: String,
    client: reqwest::Client,
    _stop: tokio::sync::oneshot::Sender<()>,
}

impl Service {
    async fn start(data: &Path, engine: Arc<dyn Engine>) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let config = ServeConfig {
            addr,
            data_dir: data.to_owned(),
            ..ServeConfig::default()
        };
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        tokio::spawn(serve(config, engine, listener, async {
            let _ = rx.await;
        }));
        let s = Self {
            base: format!("http://{addr}"),
            client: reqwest::Client::new(),
            _stop: tx,
        };
        let deadline = Instant::now() + Duration::from_secs(20);
        while s.client.get(s.url("/healthz")).send().await.is_err() {
            assert!(Instant::now() < deadline, "the service did not come up");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        s
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// Sends `method path` (with `body` as JSON) and checks the answer
    /// against the contract's operation `template`; returns the status and
    /// the body (JSON, or `Null` for another media type).
    async fn call(
        &self,
        contract: &Contract,
        method: &str,
        path: &str,
        template: &str,
        body: Option<serde_json::Value>,
    ) -> (u16, serde_json::Value) {
        let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        let mut req = self.client.request(m, self.url(path));
        if let Some(b) = &body {
            req = req.json(b);
        }
        let r = req.send().await.unwrap();
        let status = r.status().as_u16();
        let media = r.headers().get("content-type").map(|c| {
            c.to_str()
                .unwrap()
                .split(';')
                .next()
                .unwrap()
                .trim()
                .to_owned()
        });
        let bytes = r.bytes().await.unwrap();
        contract.check_media(method, template, status, media.as_deref());
        if media.as_deref() != Some("application/json") {
            return (status, serde_json::Value::Null);
        }
        let value: serde_json::Value = serde_json::from_slice(&bytes)
            .unwrap_or_else(|e| panic!("{method} {path} {status}: not JSON: {e}"));
        contract.check(method, template, status, &value);
        (status, value)
    }

    async fn wait_ended(&self, contract: &Contract, id: &str) -> serde_json::Value {
        let deadline = Instant::now() + Duration::from_secs(300);
        loop {
            let path = format!("/v1/jobs/{id}");
            let (_, job) = self
                .call(contract, "GET", &path, "/v1/jobs/{id}", None)
                .await;
            if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap()) {
                return job;
            }
            assert!(Instant::now() < deadline, "job {id} did not end: {job}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// The events of a job's stream, each checked against the contract (the
    /// event, and its data as a Job or a Progress).
    async fn events(&self, contract: &Contract, id: &str) -> Vec<String> {
        let mut r = self
            .client
            .get(self.url(&format!("/v1/jobs/{id}/events")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let mut text = String::new();
        while let Some(chunk) = r.chunk().await.unwrap() {
            text.push_str(std::str::from_utf8(&chunk).unwrap());
        }
        let mut names = Vec::new();
        for block in text.split("\n\n").filter(|b| b.contains("event:")) {
            let field = |name: &str| {
                block
                    .lines()
                    .find_map(|l| l.strip_prefix(name))
                    .map(|v| v.trim().to_owned())
                    .unwrap_or_default()
            };
            let (event, data) = (field("event:"), field("data:"));
            contract.check_event("/v1/jobs/{id}/events", &event, &data);
            let value: serde_json::Value = serde_json::from_str(&data).unwrap();
            let schema = if event == "progress" {
                "Progress"
            } else {
                "Job"
            };
            contract.check_component(schema, &value, &format!("event {event}"));
            names.push(event);
        }
        names
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answer_of_the_service_matches_the_contract() {
    let contract = Contract::load();
    let dir = tempfile::tempdir().unwrap();
    let engine = FakeEngine::new().with_step(Duration::from_millis(2));
    let s = Service::start(dir.path(), Arc::new(engine)).await;
    let c = &contract;

    s.call(c, "GET", "/healthz", "/healthz", None).await;
    s.call(c, "GET", "/v1/objectives", "/v1/objectives", None)
        .await;
    s.call(
        c,
        "GET",
        "/v1/objectives/quick",
        "/v1/objectives/{name}",
        None,
    )
    .await;
    let gains = serde_json::json!({"fpid": {"kp": [4.0, 4.0, 10.0]}});
    let (status, _) = s
        .call(
            c,
            "POST",
            "/v1/evaluate",
            "/v1/evaluate",
            Some(serde_json::json!({"objective": "quick", "gains": gains})),
        )
        .await;
    assert_eq!(status, 200);

    let submit = serde_json::json!({"objective": "quick", "seed": 3});
    let (status, job) = s
        .call(c, "POST", "/v1/jobs", "/v1/jobs", Some(submit))
        .await;
    assert_eq!(status, 202);
    let id = job["id"].as_str().unwrap().to_owned();
    let events = s.events(c, &id).await;
    assert_eq!(events.last().map(String::as_str), Some("end"), "{events:?}");
    assert!(events.iter().any(|e| e == "progress"), "{events:?}");
    let done = s.wait_ended(c, &id).await;
    assert_eq!(done["status"], "succeeded");
    s.call(c, "GET", "/v1/jobs", "/v1/jobs", None).await;
    let at = |what: &str| format!("/v1/jobs/{id}/{what}");
    let (status, _) = s
        .call(c, "GET", &at("result"), "/v1/jobs/{id}/result", None)
        .await;
    assert_eq!(status, 200);
    // Their media types are the contract's (JSON bodies checked too).
    for (what, template) in [
        ("export?format=c", "/v1/jobs/{id}/export"),
        ("export?format=json", "/v1/jobs/{id}/export"),
        ("history", "/v1/jobs/{id}/history"),
        ("plots/convergence.png", "/v1/jobs/{id}/plots/{name}.png"),
    ] {
        let (status, _) = s.call(c, "GET", &at(what), template, None).await;
        assert_eq!(status, 200, "{what}");
    }
    s.call(c, "GET", "/metrics", "/metrics", None).await;
    // A job of one cost has no front: the error body.
    let (status, body) = s
        .call(c, "GET", &at("pareto"), "/v1/jobs/{id}/pareto", None)
        .await;
    assert_eq!(
        (status, body["error"]["code"].as_str()),
        (409, Some("no_front"))
    );

    // Cancelling: a queued job at once (200), behind a long one.
    let long = serde_json::json!({"objective": "paper", "budget": 100000});
    let (_, running) = s.call(c, "POST", "/v1/jobs", "/v1/jobs", Some(long)).await;
    let (_, queued) = s
        .call(
            c,
            "POST",
            "/v1/jobs",
            "/v1/jobs",
            Some(serde_json::json!({"objective": "quick"})),
        )
        .await;
    for job in [&queued, &running] {
        let id = job["id"].as_str().unwrap();
        let path = format!("/v1/jobs/{id}/cancel");
        let (status, _) = s.call(c, "POST", &path, "/v1/jobs/{id}/cancel", None).await;
        assert!(status == 200 || status == 202, "{status}");
        s.wait_ended(c, id).await;
    }
    let path = format!("/v1/jobs/{id}");
    let (status, _) = s.call(c, "DELETE", &path, "/v1/jobs/{id}", None).await;
    assert_eq!(status, 204);

    // Error bodies: 404, 400, 422.
    for (method, path, template, body, want) in [
        ("GET", path.clone(), "/v1/jobs/{id}", None, 404),
        (
            "GET",
            format!(
                "/v1/jobs/{}/export?format=pdf",
                queued["id"].as_str().unwrap()
            ),
            "/v1/jobs/{id}/export",
            None,
            400,
        ),
        (
            "POST",
            "/v1/jobs".to_owned(),
            "/v1/jobs",
            Some(serde_json::json!({"objective": "quick", "optimizer": "gradient"})),
            422,
        ),
    ] {
        let (status, _) = s.call(c, method, &path, template, body).await;
        assert_eq!(status, want, "{method} {path}");
    }

    // Every operation with a JSON success body, but the front: the fake
    // keeps none (the real engine's test below checks it).
    let mut ops = contract.json_operations();
    ops.remove(&("GET".to_owned(), "/v1/jobs/{id}/pareto".to_owned()));
    let unchecked = contract.unchecked_successes(&ops);
    assert!(
        unchecked.is_empty(),
        "no success body checked for {unchecked:?}"
    );
}

/// The real engine's result, front and export, from small runs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_real_engines_result_front_and_export_match_the_contract() {
    let contract = Contract::load();
    let c = &contract;
    let dir = tempfile::tempdir().unwrap();
    let engine = TuningEngine {
        objectives_dir: None,
        max_flights: DEFAULT_MAX_FLIGHTS,
    };
    let s = Service::start(dir.path(), Arc::new(engine)).await;
    let objective = |objectives: bool| {
        let mut o = serde_json::json!({
            "name": "contract",
            "scenarios": [{"name": "nominal", "duration": 1}],
            "space": [{"path": "fpid.kp", "axes": ["z"], "low": 0.5, "high": 50}]
        });
        if objectives {
            o["objectives"] = serde_json::json!([{"metric": "ise_pos"}, {"metric": "tv_att"}]);
        }
        o
    };
    for (objectives, optimizer) in [(false, "random"), (true, "nsga2")] {
        let body = serde_json::json!({
            "objective": objective(objectives), "optimizer": optimizer, "budget": 8, "seed": 1
        });
        let (status, job) = s.call(c, "POST", "/v1/jobs", "/v1/jobs", Some(body)).await;
        assert_eq!(status, 202, "{job}");
        let id = job["id"].as_str().unwrap().to_owned();
        let done = s.wait_ended(c, &id).await;
        assert_eq!(done["status"], "succeeded", "{done}");
        let at = |what: &str| format!("/v1/jobs/{id}/{what}");
        let (status, result) = s
            .call(c, "GET", &at("result"), "/v1/jobs/{id}/result", None)
            .await;
        assert_eq!(status, 200);
        assert!(result["summary"].get("run_dir").is_none(), "{result}");
        let (status, _) = s
            .call(c, "GET", &at("pareto"), "/v1/jobs/{id}/pareto", None)
            .await;
        assert_eq!(status, if objectives { 200 } else { 409 });
        let (status, _) = s
            .call(
                c,
                "GET",
                &at("export?format=json"),
                "/v1/jobs/{id}/export",
                None,
            )
            .await;
        assert_eq!(status, 200);
        if objectives {
            let (status, _) = s
                .call(
                    c,
                    "GET",
                    &at("export?format=json&pick=min:tv_att"),
                    "/v1/jobs/{id}/export",
                    None,
                )
                .await;
            assert_eq!(status, 200);
        }
    }
}
