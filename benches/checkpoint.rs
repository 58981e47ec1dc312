//! Time to write one generation's checkpoint through the job store, SQLite
//! and PostgreSQL side by side.
//!
//! ```text
//! QUADTUNE_TEST_POSTGRES=postgres://quadtune_ci:quadtune_ci@127.0.0.1/quadtune_ci \
//!     cargo bench --bench checkpoint
//! ```
//!
//! The checkpoints are real ones: a CMA-ES run of the given dimension on a
//! sphere (`quadtune::optim::minimize_from`), each one stored with its
//! generation's λ history rows of the size a job writes (a `HistoryRow` of
//! `n` values and 3 flights), as `api::tuning` stores them. For each
//! dimension (3: the test objectives; 24: `paper`; 30) the generations are
//! written alternately to an SQLite store in a temporary directory and to a
//! fresh schema on `QUADTUNE_TEST_POSTGRES` (skipped, saying so, without it),
//! and the median, p90 and max per write are printed with the checkpoint's
//! size. Without `--bench` (as under `cargo test --benches`) it writes a few
//! generations only.

#[path = "../tests/common/postgres.rs"]
mod pg;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use quadtune::optim::{self, Checkpoint, Observer, OptimizerKind, Settings, Trial};
use quadtune::store::{JobStore, NewCheckpoint, NewJob, StoreSpec};

struct Sphere(usize);

impl optim::BoxCost for Sphere {
    fn dim(&self) -> usize {
        self.0
    }
    fn cost(&self, x: &[f64]) -> f64 {
        x.iter().map(|v| (v - 0.3).powi(2)).sum()
    }
}

/// One generation's checkpoint (JSON), its history rows (index, CSV line)
/// and the evaluation count.
type Generation = (String, Vec<(u64, String)>, u64);

/// Every checkpoint of a run with the rows of its generation.
struct Gather {
    n: usize,
    rows: Vec<String>,
    saved: usize,
    out: Vec<Generation>,
}

impl Observer for Gather {
    fn evaluated(&mut self, t: &Trial) {
        // The shape of a job's row: cost, flights, the gains' values.
        let row = serde_json::json!({
            "index": t.index, "cost": t.cost, "parts": [t.cost, t.cost * 0.5, null],
            "values": t.x.iter().map(|v| v * 40.0).collect::<Vec<_>>(),
            "restart": {"index": t.restart.index},
        });
        self.rows.push(row.to_string());
        let _ = self.n;
    }
    fn generation(&mut self, c: &Checkpoint) {
        // What `tune` adds: the racing leaders (8 of them at most).
        let leaders: Vec<(f64, Vec<u64>, Vec<f64>)> = (0..8)
            .map(|i| (i as f64, vec![i; self.n], vec![1.0; 3]))
            .collect();
        let state = serde_json::json!({"format": 1, "optim": c, "leaders": leaders}).to_string();
        let rows = (self.saved..self.rows.len())
            .map(|i| (i as u64, self.rows[i].clone()))
            .collect();
        self.saved = self.rows.len();
        self.out.push((state, rows, c.evaluations as u64));
    }
}

fn checkpoints(n: usize, generations: usize) -> Vec<Generation> {
    let lambda = optim::Cmaes::default_lambda(n);
    let budget = 1 + lambda * generations;
    let mut g = Gather {
        n,
        rows: Vec::new(),
        saved: 0,
        out: Vec::new(),
    };
    let settings = Settings::new(OptimizerKind::CmaesNoRestart, budget, 1, vec![0.5; n]);
    optim::minimize_from(&Sphere(n), &settings, &mut g, &AtomicBool::new(false), None)
        .expect("the run");
    g.out
}

fn stats(mut v: Vec<Duration>) -> String {
    v.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    format!(
        "median {:.3} ms, p90 {:.3} ms, max {:.3} ms ({} writes)",
        ms(v[v.len() / 2]),
        ms(v[v.len() * 9 / 10]),
        ms(v[v.len() - 1]),
        v.len()
    )
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let generations = if full { 400 } else { 5 };
    let dir = tempfile::tempdir().expect("tempdir");
    let mut stores: Vec<(&str, Arc<dyn JobStore>, Option<pg::Schema>)> = vec![(
        "sqlite",
        StoreSpec::Sqlite(dir.path().join("quadtune.db"))
            .open()
            .expect("sqlite"),
        None,
    )];
    match pg::fresh_schema("bench_checkpoint") {
        Some(schema) => {
            let store = StoreSpec::Postgres(schema.url.clone())
                .open()
                .expect("postgres");
            stores.push(("postgres", store, Some(schema)));
        }
        None => eprintln!("PostgreSQL skipped: set {}", pg::URL_VAR),
    }
    println!(
        "checkpoint writes, {} (load from other processes is likely)",
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
    );
    for n in [3, 24, 30] {
        let all = checkpoints(n, generations);
        let mut times: Vec<Vec<Duration>> = vec![Vec::new(); stores.len()];
        let mut attempts = Vec::new();
        for (_, store, _) in &stores {
            let id = format!("bench-{n}");
            store
                .create(
                    NewJob {
                        id: id.clone(),
                        idempotency_key: None,
                        request: serde_json::json!({}),
                        budget: 1,
                    },
                    None,
                )
                .expect("create");
            let job = store
                .claim_next("bench", Duration::from_secs(3600))
                .expect("claim")
                .expect("the job");
            attempts.push((id, job.attempt));
        }
        for (state, rows, evaluations) in &all {
            // Side by side: each generation to every store in turn.
            for (k, (_, store, _)) in stores.iter().enumerate() {
                let (id, attempt) = &attempts[k];
                let t = Instant::now();
                let written = store
                    .save_checkpoint(
                        id,
                        *attempt,
                        &NewCheckpoint {
                            format: 1,
                            evaluations: *evaluations,
                            state,
                            rows,
                        },
                    )
                    .expect("save");
                times[k].push(t.elapsed());
                assert!(written);
            }
        }
        let size = all.last().map_or(0, |c| c.0.len());
        let lambda = optim::Cmaes::default_lambda(n);
        for (k, (name, _, _)) in stores.iter().enumerate() {
            println!(
                "n = {n:2} (λ = {lambda:2}, checkpoint {size} bytes + {lambda} rows): {name:8} {}",
                stats(std::mem::take(&mut times[k]))
            );
        }
    }
}
