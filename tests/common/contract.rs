//! `api/openapi.yaml` as a checker of real answers: the JSON body of a
//! response must match the schema the contract gives for that operation and
//! status, with every `$ref` resolved against the contract's `components`.
//! The contract is OpenAPI 3.1, whose schemas are JSON Schema 2020-12
//! (`type: [string, 'null']`, `prefixItems`): no `nullable` to translate.
#![allow(dead_code)]

use std::collections::BTreeSet;
use std::sync::Mutex;

use serde_json::Value;

pub struct Contract {
    spec: Value,
    /// `(method, path template, status)` of every body checked so far.
    checked: Mutex<BTreeSet<(String, String, u16)>>,
}

impl Contract {
    pub fn load() -> Self {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/api/openapi.yaml");
        let text = std::fs::read_to_string(path).expect("api/openapi.yaml");
        let spec: Value = serde_norway::from_str(&text).expect("api/openapi.yaml is YAML");
        Self {
            spec,
            checked: Mutex::new(BTreeSet::new()),
        }
    }

    pub fn spec(&self) -> &Value {
        &self.spec
    }

    /// Follows a local `$ref` (`#/components/...`).
    fn resolve<'a>(&'a self, v: &'a Value) -> &'a Value {
        match v.get("$ref").and_then(Value::as_str) {
            Some(r) => r
                .trim_start_matches("#/")
                .split('/')
                .fold(&self.spec, |cur, part| {
                    cur.get(part).unwrap_or_else(|| panic!("dangling $ref {r}"))
                }),
            None => v,
        }
    }

    /// The JSON schema of the answer `status` to `method path` (`path` as
    /// the contract writes it: `/v1/jobs/{id}`), if it has one.
    pub fn schema(&self, method: &str, path: &str, status: u16) -> Option<Value> {
        let op = self.spec["paths"]
            .get(path)
            .unwrap_or_else(|| panic!("{path} is not in the contract"))
            .get(method.to_ascii_lowercase())
            .unwrap_or_else(|| panic!("{method} {path} is not in the contract"));
        let response = op["responses"]
            .get(status.to_string())
            .unwrap_or_else(|| panic!("{method} {path}: the contract has no {status} answer"));
        let schema = self.resolve(response)["content"]
            .get("application/json")?
            .get("schema")?
            .clone();
        Some(schema)
    }

    /// Asserts that the contract's answer `status` to `method path` has the
    /// media type `media` (`None`: an answer without a body, which the
    /// contract gives no content).
    pub fn check_media(&self, method: &str, path: &str, status: u16, media: Option<&str>) {
        let op = &self.spec["paths"][path][method.to_ascii_lowercase()];
        let response = self.resolve(&op["responses"][status.to_string()]);
        assert!(
            response.is_object(),
            "{method} {path}: the contract has no {status} answer"
        );
        let content = response.get("content").and_then(Value::as_object);
        match (media, content) {
            (None, None) => {}
            (Some(m), Some(c)) => assert!(
                c.contains_key(m),
                "{method} {path} {status}: {m} is not among the contract's {:?}",
                c.keys().collect::<Vec<_>>()
            ),
            (m, c) => panic!("{method} {path} {status}: answered {m:?}, the contract has {c:?}"),
        }
    }

    /// Asserts that `value` matches `components.schemas.<name>`.
    pub fn check_component(&self, name: &str, value: &Value, what: &str) {
        let schema = serde_json::json!({"$ref": format!("#/components/schemas/{name}")});
        self.validate(schema, value, what);
    }

    /// Asserts that one event of a `text/event-stream` answer matches the
    /// contract's schema of an event (`{event, data}`, `data` as text).
    pub fn check_event(&self, path: &str, event: &str, data: &str) {
        let op = &self.spec["paths"][path]["get"];
        let schema = op["responses"]["200"]["content"]["text/event-stream"]["schema"].clone();
        assert!(schema.is_object(), "GET {path}: no event schema");
        let value = serde_json::json!({"event": event, "data": data});
        self.validate(schema, &value, &format!("GET {path} event {event}"));
    }

    fn validate(&self, schema: Value, value: &Value, what: &str) {
        let doc = serde_json::json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "components": self.spec["components"].clone(),
            "allOf": [schema],
        });
        let validator = jsonschema::draft202012::new(&doc)
            .unwrap_or_else(|e| panic!("{what}: schema does not compile: {e}"));
        let errors: Vec<String> = validator
            .iter_errors(value)
            .map(|e| format!("{e} at {}", e.instance_path()))
            .collect();
        assert!(
            errors.is_empty(),
            "{what}: breaks the contract:\n  {}\nvalue: {value:#}",
            errors.join("\n  ")
        );
    }

    /// Asserts that `body` is what the contract promises for `status` of
    /// `method path`; a status the contract gives no JSON schema for fails.
    pub fn check(&self, method: &str, path: &str, status: u16, body: &Value) {
        let schema = self
            .schema(method, path, status)
            .unwrap_or_else(|| panic!("{method} {path} {status}: the contract has no JSON body"));
        self.validate(schema, body, &format!("{method} {path} {status}"));
        self.checked
            .lock()
            .unwrap()
            .insert((method.to_ascii_uppercase(), path.to_owned(), status));
    }

    /// Every `(METHOD, path)` whose 2xx answer the contract describes with
    /// a JSON schema.
    pub fn json_operations(&self) -> BTreeSet<(String, String)> {
        let mut out = BTreeSet::new();
        for (path, item) in self.spec["paths"].as_object().expect("paths") {
            for (method, op) in item.as_object().expect("path item") {
                let Some(responses) = op.get("responses").and_then(Value::as_object) else {
                    continue;
                };
                for (status, response) in responses {
                    if status.starts_with('2')
                        && self.resolve(response)["content"]
                            .get("application/json")
                            .is_some()
                    {
                        out.insert((method.to_ascii_uppercase(), path.clone()));
                    }
                }
            }
        }
        out
    }

    /// The operations among `ops` whose success body no call to
    /// [`Contract::check`] has looked at.
    pub fn unchecked_successes(&self, ops: &BTreeSet<(String, String)>) -> Vec<(String, String)> {
        let checked = self.checked.lock().unwrap();
        ops.iter()
            .filter(|(m, p)| {
                !checked
                    .iter()
                    .any(|(cm, cp, s)| cm == m && cp == p && (200..300).contains(s))
            })
            .cloned()
            .collect()
    }
}
