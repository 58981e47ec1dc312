//! A real `quadtune serve` (the fake engine, a temporary data directory) on
//! loopback, started once per fuzzing process, and the one property every
//! answer must have: no 5xx, and every error in the API's JSON shape.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, LazyLock};
use std::time::Duration;

use quadtune::api::{ServeConfig, serve};

// The tests' fake engine (it lives with the tests so that no release build
// serves it): what is fuzzed here is the HTTP layer, not the simulator.
#[allow(dead_code)]
#[path = "../../tests/common/fake.rs"]
mod fake;
use fake::FakeEngine;

pub struct Server {
    pub addr: SocketAddr,
    /// A succeeded job, for the routes under `/v1/jobs/{id}`.
    pub job: String,
}

pub static SERVER: LazyLock<Server> = LazyLock::new(start);

fn start() -> Server {
    let dir = tempfile::tempdir().expect("a temporary directory").keep();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .expect("a runtime");
        rt.block_on(async move {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            tx.send(listener.local_addr().unwrap()).unwrap();
            let config = ServeConfig {
                addr: listener.local_addr().unwrap(),
                data_dir: dir,
                queue_limit: 50,
                ..ServeConfig::default()
            };
            let engine = Arc::new(FakeEngine::new().with_step(Duration::from_millis(1)));
            serve(config, engine, listener, std::future::pending())
                .await
                .unwrap();
        });
    });
    let addr = rx.recv().expect("the server's address");
    let body = br#"{"objective": "quick", "seed": 1}"#;
    let (status, text) = request(addr, "POST", "/v1/jobs", Some(body));
    assert_eq!(status, 202, "{text}");
    let job: serde_json::Value = serde_json::from_str(&text).unwrap();
    let id = job["id"].as_str().unwrap().to_owned();
    for _ in 0..200 {
        let (_, text) = request(addr, "GET", &format!("/v1/jobs/{id}"), None);
        if text.contains("\"succeeded\"") {
            return Server { addr, job: id };
        }
        std::thread::sleep(Duration::from_millis(25));
    }
    panic!("the seed job did not finish");
}

/// One request on its own connection; the status and the body.
pub fn request(addr: SocketAddr, method: &str, target: &str, body: Option<&[u8]>) -> (u16, String) {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut head = format!("{method} {target} HTTP/1.1\r\nHost: fuzz\r\nConnection: close\r\n");
    if let Some(b) = body {
        head.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            b.len()
        ));
    }
    head.push_str("\r\n");
    let mut bytes = head.into_bytes();
    bytes.extend_from_slice(body.unwrap_or_default());
    s.write_all(&bytes).expect("send");
    let mut answer = Vec::new();
    s.read_to_end(&mut answer).expect("an answer within 20 s");
    let text = String::from_utf8_lossy(&answer).into_owned();
    let status: u16 = text
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line in {text:?}"));
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b).unwrap_or("");
    (status, body.to_owned())
}

/// No 5xx; an error is `{"error": {"code", "message", ...}}`.
pub fn check(target: &str, status: u16, body: &str) {
    assert!(status < 500, "{target}: {status} {body}");
    if status >= 400 {
        let v: serde_json::Value = serde_json::from_str(body)
            .unwrap_or_else(|e| panic!("{target}: {status} with a non-JSON body {body:?}: {e}"));
        assert!(v["error"]["code"].is_string(), "{target}: {status} {body}");
        assert!(
            v["error"]["message"].is_string(),
            "{target}: {status} {body}"
        );
    }
}

#[allow(dead_code)] // http_body does not use it
/// `bytes` as a query string: the characters of a query's syntax kept, the
/// rest percent-encoded, so that what arrives is the parser's problem.
pub fn query(bytes: &[u8]) -> String {
    let mut q = String::new();
    for &b in bytes {
        if b.is_ascii_alphanumeric() || b"=&%+._-~".contains(&b) {
            q.push(b as char);
        } else {
            q.push_str(&format!("%{b:02X}"));
        }
    }
    q
}
