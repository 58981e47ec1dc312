//! The `JobStore` contract, one suite run unchanged against every backend:
//! each test below is a function of a [`Fixture`], and `conformance!`
//! instantiates it once for SQLite (a temporary directory) and once for
//! PostgreSQL (a fresh schema on `QUADTUNE_TEST_POSTGRES`; see
//! `tests/common/postgres.rs`: in CI these never skip).
//!
//! The stores are opened through `StoreSpec`, as `--store` opens them.

#[path = "common/postgres.rs"]
mod pg;

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

use quadtune::store::{
    CancelOutcome, Change, ChangeFeed, Created, DeleteOutcome, Finish, JobProgress, JobRecord,
    JobStatus, JobStore, Lease, ListQuery, NewCheckpoint, NewJob, RunFile, StoreError, StoreSpec,
    WorkerInfo, now_ms,
};

/// One backend's store, reopenable, with raw SQL access for set-ups that
/// the contract cannot produce (a database from a future version).
enum Fixture {
    Sqlite { dir: tempfile::TempDir },
    Postgres { schema: pg::Schema },
}

impl Fixture {
    fn sqlite() -> Self {
        Fixture::Sqlite {
            dir: tempfile::tempdir().unwrap(),
        }
    }

    fn postgres(test: &str) -> Option<Self> {
        pg::fresh_schema(test).map(|schema| Fixture::Postgres { schema })
    }

    fn spec(&self) -> StoreSpec {
        match self {
            Fixture::Sqlite { dir } => StoreSpec::Sqlite(dir.path().join("quadtune.db")),
            Fixture::Postgres { schema } => StoreSpec::Postgres(schema.url.clone()),
        }
    }

    fn try_open(&self) -> Result<Arc<dyn JobStore>, StoreError> {
        self.spec().open()
    }

    fn open(&self) -> Arc<dyn JobStore> {
        self.try_open().unwrap()
    }

    fn execute(&self, sql: &str) {
        match self {
            Fixture::Sqlite { dir } => {
                let conn = rusqlite::Connection::open(dir.path().join("quadtune.db")).unwrap();
                conn.execute_batch(sql).unwrap();
            }
            Fixture::Postgres { schema } => schema.execute(sql),
        }
    }
}

macro_rules! conformance {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(#[test] fn $name() { super::$name(super::Fixture::sqlite()) })*
        }
        mod postgres {
            $(#[test] fn $name() {
                if let Some(f) = super::Fixture::postgres(stringify!($name)) {
                    super::$name(f)
                }
            })*
        }
    };
}

conformance!(
    create_then_get_returns_what_was_stored,
    idempotency_key_returns_the_first_job,
    queue_limit_counts_queued_jobs_only,
    lists_newest_first_with_cursor_and_filter,
    claims_in_submission_order_and_fences_old_attempts,
    racing_claimers_never_get_the_same_job,
    racing_submitters_keep_the_queue_limit_and_idempotency_keys,
    progress_is_recorded_only_for_the_current_attempt,
    finish_records_each_ending_once,
    requeue_keeps_the_place_and_resets_the_progress,
    the_attempt_base_comes_with_the_progress_and_a_claim_resets_it,
    cancel_queued_running_and_finished,
    delete_takes_finished_jobs_only_and_finished_lists_oldest_first,
    reclaim_requeues_expired_leases_only_and_keeps_order,
    a_job_interrupted_max_attempts_times_fails_with_the_reason,
    heartbeats_renew_the_lease_of_its_holder_only,
    an_unrenewed_lease_expires_and_the_job_is_reclaimed,
    a_reclaimed_job_is_fenced_against_its_old_worker,
    a_cancel_reaches_the_worker_through_its_heartbeat,
    workers_register_heartbeat_and_release,
    counts_name_every_status,
    reopening_keeps_every_job,
    handles_opening_a_new_store_at_once_migrate_it_once,
    refuses_a_newer_schema,
    checkpoints_keep_the_last_state_and_every_history_row,
    a_stale_attempt_cannot_write_a_checkpoint_or_history,
    a_fresh_start_replaces_the_rows_of_an_earlier_attempt,
    deleting_a_job_deletes_its_checkpoint_and_history,
    checkpointed_rows_page_through_the_rows_the_checkpoint_follows,
    a_job_that_ends_keeps_no_checkpoint_however_it_ends,
    run_files_come_with_the_finish_of_the_current_attempt_only,
    a_change_feed_announces_every_change_of_a_job,
);

/// The worker of the tests that are not about leases, and a lease they
/// never outlive.
const W: &str = "worker-a";
const LONG: Duration = Duration::from_secs(600);

fn new_job(id: &str, key: Option<&str>) -> NewJob {
    NewJob {
        id: id.to_owned(),
        idempotency_key: key.map(str::to_owned),
        request: serde_json::json!({"objective_name": id}),
        budget: 100,
    }
}

fn created(c: Created) -> JobRecord {
    match c {
        Created::New(j) => j,
        other => panic!("expected a new job, got {other:?}"),
    }
}

fn progress(evaluations: u64, best_cost: Option<f64>) -> JobProgress {
    JobProgress {
        evaluations,
        budget: 100,
        best_cost,
        attempt_base_evaluations: 0,
    }
}

fn ids(jobs: &[JobRecord]) -> Vec<&str> {
    jobs.iter().map(|j| j.id.as_str()).collect()
}

fn page(
    store: &dyn JobStore,
    status: Option<JobStatus>,
    limit: u32,
    before: Option<i64>,
) -> (Vec<String>, Option<i64>) {
    let p = store
        .list(&ListQuery {
            status,
            limit,
            before_seq: before,
        })
        .unwrap();
    (p.jobs.iter().map(|j| j.id.clone()).collect(), p.next_cursor)
}

fn create_then_get_returns_what_was_stored(f: Fixture) {
    let store = f.open();
    store.ping().unwrap();
    let before = now_ms();
    // Floats that only survive an exact round trip, and non-ASCII text.
    let request = serde_json::json!({
        "objective": {"name": "grüße", "weights": [0.1, 1e-300, 0.30000000000000004, 2.5e-8]},
        "seed": 7
    });
    let job = created(
        store
            .create(
                NewJob {
                    id: "a1".into(),
                    idempotency_key: Some("key-1".into()),
                    request: request.clone(),
                    budget: 250,
                },
                None,
            )
            .unwrap(),
    );
    let after = now_ms();
    assert_eq!(job.id, "a1");
    assert_eq!(job.idempotency_key.as_deref(), Some("key-1"));
    assert_eq!(job.request, request);
    assert_eq!(job.status, JobStatus::Queued);
    assert_eq!((job.attempt, job.evaluations, job.budget), (0, 0, 250));
    assert_eq!((job.best_cost, job.error.as_deref()), (None, None));
    assert!(!job.cancel_requested);
    assert_eq!((job.started_at_ms, job.finished_at_ms), (None, None));
    // Unix milliseconds, as the test's own clock reads them.
    assert!(
        (before - 1000..=after + 1000).contains(&job.created_at_ms),
        "created_at {} not within [{before}, {after}]",
        job.created_at_ms
    );
    assert_eq!(job.updated_at_ms, job.created_at_ms);
    assert_eq!(store.get("a1").unwrap(), Some(job.clone()));
    assert_eq!(store.get("nope").unwrap(), None);
    let second = created(store.create(new_job("a2", None), None).unwrap());
    assert!(second.seq > job.seq, "seq gives submission order");
}

fn idempotency_key_returns_the_first_job(f: Fixture) {
    let store = f.open();
    let a = created(store.create(new_job("a", Some("k1")), None).unwrap());
    match store.create(new_job("b", Some("k1")), None).unwrap() {
        Created::Existing(j) => assert_eq!(j, a),
        other => panic!("{other:?}"),
    }
    assert!(store.get("b").unwrap().is_none());
    // Even when the queue is full, a repeated key answers with its job.
    match store.create(new_job("c", Some("k1")), Some(1)).unwrap() {
        Created::Existing(j) => assert_eq!(j.id, "a"),
        other => panic!("{other:?}"),
    }
    // A different key is a different job.
    created(store.create(new_job("d", Some("k2")), None).unwrap());
}

fn queue_limit_counts_queued_jobs_only(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), Some(2)).unwrap());
    created(store.create(new_job("b", None), Some(2)).unwrap());
    assert_eq!(
        store.create(new_job("c", None), Some(2)).unwrap(),
        Created::QueueFull { queued: 2 }
    );
    assert!(store.get("c").unwrap().is_none(), "nothing written");
    store.claim_next(W, LONG).unwrap().unwrap();
    created(store.create(new_job("c", None), Some(2)).unwrap());
    // Without a limit anything goes.
    created(store.create(new_job("d", None), None).unwrap());
}

fn lists_newest_first_with_cursor_and_filter(f: Fixture) {
    let store = f.open();
    for i in 0..5 {
        created(store.create(new_job(&format!("j{i}"), None), None).unwrap());
    }
    store.claim_next(W, LONG).unwrap(); // j0 running
    let (p1, c1) = page(store.as_ref(), None, 2, None);
    assert_eq!(p1, ["j4", "j3"]);
    let (p2, c2) = page(store.as_ref(), None, 2, c1);
    assert_eq!(p2, ["j2", "j1"]);
    let (p3, c3) = page(store.as_ref(), None, 2, c2);
    assert_eq!((p3, c3), (vec!["j0".to_owned()], None));
    // An exact last page has no cursor either.
    let (all, cursor) = page(store.as_ref(), None, 5, None);
    assert_eq!((all.len(), cursor), (5, None));
    let (running, _) = page(store.as_ref(), Some(JobStatus::Running), 10, None);
    assert_eq!(running, ["j0"]);
    // Filter and cursor together.
    let (q1, qc) = page(store.as_ref(), Some(JobStatus::Queued), 3, None);
    assert_eq!(q1, ["j4", "j3", "j2"]);
    let (q2, qc2) = page(store.as_ref(), Some(JobStatus::Queued), 3, qc);
    assert_eq!((q2, qc2), (vec!["j1".to_owned()], None));
    let (none, _) = page(store.as_ref(), Some(JobStatus::Failed), 3, None);
    assert!(none.is_empty());
    // A limit of 0 is read as 1.
    assert_eq!(page(store.as_ref(), None, 0, None).0, ["j4"]);
}

fn claims_in_submission_order_and_fences_old_attempts(f: Fixture) {
    let store = f.open();
    for id in ["a", "b", "c"] {
        created(store.create(new_job(id, None), None).unwrap());
    }
    let before = now_ms();
    let a = store.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!(
        (a.id.as_str(), a.status, a.attempt),
        ("a", JobStatus::Running, 1)
    );
    let started = a.started_at_ms.unwrap();
    assert!(started >= before - 1000 && started <= now_ms() + 1000);
    let p = progress(10, Some(1.5));
    assert!(store.update_progress("a", 1, p).unwrap());
    assert_eq!(store.requeue("a", 1).unwrap(), Some(JobStatus::Queued));
    // The old attempt can no longer write.
    assert!(!store.update_progress("a", 1, p).unwrap());
    assert!(!store.finish("a", 1, Finish::Cancelled, None).unwrap());
    assert_eq!(store.requeue("a", 1).unwrap(), None);
    let again = store.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!(
        (
            again.id.as_str(),
            again.attempt,
            again.evaluations,
            again.best_cost
        ),
        ("a", 2, 0, None)
    );
    assert!(
        store
            .finish("a", 2, Finish::Succeeded { best_cost: 0.5 }, Some(p))
            .unwrap()
    );
    let a = store.get("a").unwrap().unwrap();
    assert_eq!(a.status, JobStatus::Succeeded);
    assert_eq!(a.best_cost, Some(0.5));
    assert_eq!(a.evaluations, 10);
    assert!(a.finished_at_ms.is_some());
    assert_eq!(store.claim_next(W, LONG).unwrap().unwrap().id, "b");
    assert_eq!(store.claim_next(W, LONG).unwrap().unwrap().id, "c");
    assert!(store.claim_next(W, LONG).unwrap().is_none());
}

/// Several stores on one database (as several workers would be), each on
/// its own thread, claim until the queue is empty: every job is claimed
/// exactly once.
fn racing_claimers_never_get_the_same_job(f: Fixture) {
    const JOBS: usize = 60;
    const CLAIMERS: usize = 4;
    let store = f.open();
    for i in 0..JOBS {
        created(
            store
                .create(new_job(&format!("r{i:02}"), None), None)
                .unwrap(),
        );
    }
    let stores: Vec<_> = (0..CLAIMERS).map(|_| f.open()).collect();
    let barrier = Arc::new(std::sync::Barrier::new(CLAIMERS));
    let threads: Vec<_> = stores
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            let barrier = barrier.clone();
            std::thread::spawn(move || {
                let me = format!("claimer-{i}");
                barrier.wait();
                let mut got = Vec::new();
                while let Some(job) = s.claim_next(&me, LONG).unwrap() {
                    assert_eq!(job.attempt, 1, "{} claimed twice", job.id);
                    assert_eq!(job.worker.as_deref(), Some(me.as_str()));
                    got.push(job.id);
                }
                got
            })
        })
        .collect();
    let mut all = Vec::new();
    let mut busy = 0;
    for t in threads {
        let got = t.join().unwrap();
        busy += usize::from(!got.is_empty());
        all.extend(got);
    }
    let unique: HashSet<_> = all.iter().cloned().collect();
    assert_eq!(all.len(), JOBS, "claims: {all:?}");
    assert_eq!(unique.len(), JOBS);
    assert!(busy >= 1);
    let counts = store.counts().unwrap();
    assert_eq!(counts[0], (JobStatus::Queued, 0));
    assert_eq!(counts[1], (JobStatus::Running, JOBS as u64));
    // Each job's lease is its claimer's: only that one renews it.
    for i in 0..JOBS {
        let job = store.get(&format!("r{i:02}")).unwrap().unwrap();
        let holder = job.worker.clone().unwrap();
        assert_eq!(
            store.heartbeat(&job.id, 1, &holder, LONG).unwrap(),
            Lease::Held
        );
        let other = if holder == "claimer-0" {
            "claimer-1"
        } else {
            "claimer-0"
        };
        assert_eq!(
            store.heartbeat(&job.id, 1, other, LONG).unwrap(),
            Lease::Lost
        );
    }
}

/// Several stores on one database (as several API nodes would be) submit
/// at once: the queue limit holds exactly, and one idempotency key makes one
/// job whoever submits it.
fn racing_submitters_keep_the_queue_limit_and_idempotency_keys(f: Fixture) {
    const NODES: usize = 4;
    const LIMIT: u64 = 10;
    drop(f.open());
    let stores: Vec<_> = (0..NODES).map(|_| f.open()).collect();
    let barrier = Arc::new(std::sync::Barrier::new(NODES));
    let threads: Vec<_> = stores
        .into_iter()
        .enumerate()
        .map(|(node, s)| {
            let barrier = barrier.clone();
            std::thread::spawn(move || {
                barrier.wait();
                let keyed = s
                    .create(new_job(&format!("k{node}"), Some("same-key")), None)
                    .unwrap();
                let mut new = 0;
                for i in 0..LIMIT {
                    match s
                        .create(new_job(&format!("n{node}-{i}"), None), Some(LIMIT))
                        .unwrap()
                    {
                        Created::New(_) => new += 1,
                        Created::QueueFull { queued } => assert!(queued >= LIMIT),
                        other => panic!("{other:?}"),
                    }
                }
                (keyed, new)
            })
        })
        .collect();
    let mut keyed_ids = HashSet::new();
    let (mut fresh, mut new_total) = (0, 0);
    for t in threads {
        let (keyed, new) = t.join().unwrap();
        match keyed {
            Created::New(j) => {
                fresh += 1;
                keyed_ids.insert(j.id);
            }
            Created::Existing(j) => {
                keyed_ids.insert(j.id);
            }
            other => panic!("{other:?}"),
        }
        new_total += new;
    }
    assert_eq!(fresh, 1, "one key, one new job");
    assert_eq!(
        keyed_ids.len(),
        1,
        "every node got the same job: {keyed_ids:?}"
    );
    // The keyed job counts as queued too.
    assert_eq!(new_total, LIMIT - 1);
    let store = f.open();
    assert_eq!(store.counts().unwrap()[0], (JobStatus::Queued, LIMIT));
}

fn progress_is_recorded_only_for_the_current_attempt(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    // Not running yet: nothing to record.
    assert!(!store.update_progress("a", 0, progress(1, None)).unwrap());
    assert!(!store.update_progress("a", 1, progress(1, None)).unwrap());
    let a = store.claim_next(W, LONG).unwrap().unwrap();
    let p = JobProgress {
        evaluations: 42,
        budget: 120,
        best_cost: Some(0.25),
        attempt_base_evaluations: 0,
    };
    assert!(store.update_progress("a", a.attempt, p).unwrap());
    let got = store.get("a").unwrap().unwrap();
    assert_eq!(
        (got.evaluations, got.budget, got.best_cost),
        (42, 120, Some(0.25))
    );
    assert!(got.updated_at_ms >= a.updated_at_ms);
    // Another attempt number, or a job that does not exist, writes nothing.
    assert!(
        !store
            .update_progress("a", a.attempt + 1, progress(99, Some(0.1)))
            .unwrap()
    );
    assert!(!store.update_progress("zzz", 1, progress(99, None)).unwrap());
    assert_eq!(store.get("a").unwrap().unwrap().evaluations, 42);
    store
        .finish("a", a.attempt, Finish::Failed { error: "x".into() }, None)
        .unwrap();
    assert!(
        !store
            .update_progress("a", a.attempt, progress(50, None))
            .unwrap()
    );
    assert_eq!(store.get("a").unwrap().unwrap().evaluations, 42);
}

fn finish_records_each_ending_once(f: Fixture) {
    let store = f.open();
    for id in ["s", "f", "c"] {
        created(store.create(new_job(id, None), None).unwrap());
    }
    let s = store.claim_next(W, LONG).unwrap().unwrap();
    let fl = store.claim_next(W, LONG).unwrap().unwrap();
    let c = store.claim_next(W, LONG).unwrap().unwrap();
    store
        .update_progress("f", fl.attempt, progress(30, Some(2.0)))
        .unwrap();
    store
        .update_progress("c", c.attempt, progress(5, Some(3.0)))
        .unwrap();
    // The final cost wins over the last progress's.
    assert!(
        store
            .finish(
                "s",
                s.attempt,
                Finish::Succeeded { best_cost: 0.125 },
                Some(progress(100, Some(0.5)))
            )
            .unwrap()
    );
    // Without progress, the recorded one stays.
    assert!(
        store
            .finish(
                "f",
                fl.attempt,
                Finish::Failed {
                    error: "boom: ünicode".into()
                },
                None
            )
            .unwrap()
    );
    assert!(
        store
            .finish("c", c.attempt, Finish::Cancelled, None)
            .unwrap()
    );
    let s = store.get("s").unwrap().unwrap();
    assert_eq!(
        (s.status, s.best_cost, s.evaluations, s.error.as_deref()),
        (JobStatus::Succeeded, Some(0.125), 100, None)
    );
    assert!(s.finished_at_ms.unwrap() >= s.started_at_ms.unwrap());
    let fl2 = store.get("f").unwrap().unwrap();
    assert_eq!(
        (
            fl2.status,
            fl2.best_cost,
            fl2.evaluations,
            fl2.error.as_deref()
        ),
        (JobStatus::Failed, Some(2.0), 30, Some("boom: ünicode"))
    );
    let c2 = store.get("c").unwrap().unwrap();
    assert_eq!((c2.status, c2.best_cost), (JobStatus::Cancelled, Some(3.0)));
    // A second end, for any attempt, is refused and changes nothing.
    assert!(
        !store
            .finish(
                "s",
                s.attempt,
                Finish::Failed {
                    error: "late".into()
                },
                None
            )
            .unwrap()
    );
    assert_eq!(store.get("s").unwrap().unwrap(), s);
    assert!(!store.finish("zzz", 1, Finish::Cancelled, None).unwrap());
    // A queued job cannot be finished.
    created(store.create(new_job("q", None), None).unwrap());
    assert!(!store.finish("q", 0, Finish::Cancelled, None).unwrap());
    assert_eq!(store.get("q").unwrap().unwrap().status, JobStatus::Queued);
}

fn requeue_keeps_the_place_and_resets_the_progress(f: Fixture) {
    let store = f.open();
    for id in ["a", "b", "c"] {
        created(store.create(new_job(id, None), None).unwrap());
    }
    let a = store.claim_next(W, LONG).unwrap().unwrap();
    store
        .update_progress("a", a.attempt, progress(7, Some(1.0)))
        .unwrap();
    assert_eq!(
        store.requeue("a", a.attempt).unwrap(),
        Some(JobStatus::Queued)
    );
    let q = store.get("a").unwrap().unwrap();
    assert_eq!(
        (
            q.status,
            q.evaluations,
            q.best_cost,
            q.started_at_ms,
            q.finished_at_ms
        ),
        (JobStatus::Queued, 0, None, None, None)
    );
    assert_eq!(
        (q.seq, q.attempt),
        (a.seq, 1),
        "same place, attempts counted"
    );
    // Back at its original place: ahead of b and c.
    assert_eq!(store.claim_next(W, LONG).unwrap().unwrap().id, "a");
    // A queued job or an unknown one is not requeued.
    assert_eq!(store.requeue("b", 0).unwrap(), None);
    assert_eq!(store.requeue("zzz", 1).unwrap(), None);
}

/// The evaluations an attempt started from (those of the checkpoint it
/// resumed), which its rate does not count: written with its progress and
/// its finish, read back by every reader, reset with the progress by a
/// requeue and by a claim.
fn the_attempt_base_comes_with_the_progress_and_a_claim_resets_it(f: Fixture) {
    let store = f.open();
    for id in ["a", "b"] {
        created(store.create(new_job(id, None), None).unwrap());
    }
    assert_eq!(store.get("a").unwrap().unwrap().attempt_base_evaluations, 0);
    let a = store.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!((a.id.as_str(), a.attempt_base_evaluations), ("a", 0));
    // Resumed from a checkpoint of 40 evaluations, then 15 of its own.
    let resumed = |evaluations| JobProgress {
        attempt_base_evaluations: 40,
        ..progress(evaluations, Some(1.0))
    };
    assert!(store.update_progress("a", a.attempt, resumed(40)).unwrap());
    assert!(store.update_progress("a", a.attempt, resumed(55)).unwrap());
    let got = store.get("a").unwrap().unwrap();
    assert_eq!((got.evaluations, got.attempt_base_evaluations), (55, 40));
    let listed = store
        .list(&ListQuery {
            status: Some(JobStatus::Running),
            limit: 10,
            before_seq: None,
        })
        .unwrap();
    assert_eq!(listed.jobs, [got]);
    // A stale attempt writes none.
    let stale = JobProgress {
        attempt_base_evaluations: 7,
        ..progress(9, None)
    };
    assert!(!store.update_progress("a", a.attempt + 1, stale).unwrap());
    assert_eq!(
        store.get("a").unwrap().unwrap().attempt_base_evaluations,
        40
    );
    // A requeue resets it with the progress.
    assert_eq!(
        store.requeue("a", a.attempt).unwrap(),
        Some(JobStatus::Queued)
    );
    let q = store.get("a").unwrap().unwrap();
    assert_eq!((q.evaluations, q.attempt_base_evaluations), (0, 0));
    // So does a claim, even of a row that kept one (queued again by hand).
    let a2 = store.claim_next(W, LONG).unwrap().unwrap();
    assert!(store.update_progress("a", a2.attempt, resumed(70)).unwrap());
    f.execute("UPDATE jobs SET status = 'queued' WHERE id = 'a'");
    assert_eq!(
        store.get("a").unwrap().unwrap().attempt_base_evaluations,
        40
    );
    let a3 = store.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!(
        (
            a3.id.as_str(),
            a3.attempt,
            a3.evaluations,
            a3.attempt_base_evaluations
        ),
        ("a", 3, 0, 0)
    );
    assert_eq!(store.get("a").unwrap().unwrap(), a3);
    // A finish writes its progress's base; without progress the recorded
    // one stays.
    assert!(store.update_progress("a", a3.attempt, resumed(60)).unwrap());
    let last = JobProgress {
        attempt_base_evaluations: 45,
        ..progress(100, Some(0.5))
    };
    assert!(
        store
            .finish(
                "a",
                a3.attempt,
                Finish::Succeeded { best_cost: 0.5 },
                Some(last)
            )
            .unwrap()
    );
    let done = store.get("a").unwrap().unwrap();
    assert_eq!((done.evaluations, done.attempt_base_evaluations), (100, 45));
    let b = store.claim_next(W, LONG).unwrap().unwrap();
    assert!(store.update_progress("b", b.attempt, resumed(50)).unwrap());
    assert!(
        store
            .finish("b", b.attempt, Finish::Failed { error: "x".into() }, None)
            .unwrap()
    );
    let b = store.get("b").unwrap().unwrap();
    assert_eq!((b.evaluations, b.attempt_base_evaluations), (50, 40));
}

fn cancel_queued_running_and_finished(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    created(store.create(new_job("b", None), None).unwrap());
    store.claim_next(W, LONG).unwrap();
    match store.cancel("a").unwrap() {
        CancelOutcome::Requested(j) => {
            assert!(j.cancel_requested);
            assert_eq!(j.status, JobStatus::Running)
        }
        other => panic!("{other:?}"),
    }
    // Asking again is the same answer.
    assert!(matches!(
        store.cancel("a").unwrap(),
        CancelOutcome::Requested(_)
    ));
    match store.cancel("b").unwrap() {
        CancelOutcome::Cancelled(j) => {
            assert_eq!(j.status, JobStatus::Cancelled);
            assert!(j.finished_at_ms.is_some());
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        store.cancel("b").unwrap(),
        CancelOutcome::AlreadyFinished(j) if j.status == JobStatus::Cancelled
    ));
    assert_eq!(store.cancel("zzz").unwrap(), CancelOutcome::NotFound);
    // A cancelled queued job is never claimed.
    assert!(store.claim_next(W, LONG).unwrap().is_none());
    // A running job with a cancel pending is cancelled, not requeued.
    assert_eq!(store.requeue("a", 1).unwrap(), Some(JobStatus::Cancelled));
    assert!(store.claim_next(W, LONG).unwrap().is_none());
}

fn delete_takes_finished_jobs_only_and_finished_lists_oldest_first(f: Fixture) {
    let store = f.open();
    for id in ["a", "b", "c"] {
        created(store.create(new_job(id, Some(id)), None).unwrap());
    }
    let a = store.claim_next(W, LONG).unwrap().unwrap();
    let b = store.claim_next(W, LONG).unwrap().unwrap();
    store
        .finish(&b.id, b.attempt, Finish::Failed { error: "x".into() }, None)
        .unwrap();
    std::thread::sleep(Duration::from_millis(5));
    assert!(matches!(
        store.delete("a").unwrap(),
        DeleteOutcome::NotFinished(j) if j.status == JobStatus::Running
    ));
    store
        .finish(&a.id, a.attempt, Finish::Failed { error: "y".into() }, None)
        .unwrap();
    let finished = store.finished().unwrap();
    let order: Vec<&str> = finished.iter().map(|f| f.id.as_str()).collect();
    assert_eq!(order, ["b", "a"]);
    assert!(finished[0].finished_at <= finished[1].finished_at);
    assert!(matches!(
        store.delete("c").unwrap(),
        DeleteOutcome::NotFinished(j) if j.status == JobStatus::Queued
    ));
    assert!(matches!(store.delete("b").unwrap(), DeleteOutcome::Deleted(j) if j.id == "b"));
    assert_eq!(store.delete("b").unwrap(), DeleteOutcome::NotFound);
    assert!(store.get("b").unwrap().is_none());
    // Its idempotency key is free again; the others are untouched.
    assert!(matches!(
        store.create(new_job("b2", Some("b")), None).unwrap(),
        Created::New(_)
    ));
    assert_eq!(store.finished().unwrap().len(), 1);
    assert!(store.get("c").unwrap().is_some());
}

/// A claim whose lease is already over: what a worker that died right
/// after claiming leaves behind.
fn claim_expired(store: &dyn JobStore, worker: &str) -> JobRecord {
    store.claim_next(worker, Duration::ZERO).unwrap().unwrap()
}

fn reclaim_requeues_expired_leases_only_and_keeps_order(f: Fixture) {
    let store = f.open();
    for id in ["a", "b", "c", "d", "e"] {
        created(store.create(new_job(id, None), None).unwrap());
    }
    claim_expired(store.as_ref(), "dead"); // a
    claim_expired(store.as_ref(), "dead"); // b
    store.cancel("b").unwrap();
    // c runs under a live lease of another worker: not touched.
    let c = store.claim_next("alive", LONG).unwrap().unwrap();
    assert_eq!((c.id.as_str(), c.worker.as_deref()), ("c", Some("alive")));
    assert!(c.lease_until_ms.unwrap() >= now_ms() + 500_000);
    drop(store);
    let store = f.open();
    let r = store.reclaim_expired(5).unwrap();
    assert_eq!(r.requeued, ["a"]);
    assert_eq!(r.cancelled, ["b"]);
    assert!(r.failed.is_empty());
    let a = store.get("a").unwrap().unwrap();
    assert_eq!(
        (a.status, a.worker, a.lease_until_ms),
        (JobStatus::Queued, None, None)
    );
    assert_eq!(store.get("c").unwrap().unwrap().status, JobStatus::Running);
    // a runs first again: it kept its place.
    let a = store.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!((a.id.as_str(), a.attempt), ("a", 2));
    // Nothing expired now: a second reclaim changes nothing.
    assert_eq!(store.reclaim_expired(5).unwrap(), Default::default());
    assert_eq!(store.claim_next(W, LONG).unwrap().unwrap().id, "d");
}

fn a_job_interrupted_max_attempts_times_fails_with_the_reason(f: Fixture) {
    {
        let store = f.open();
        created(store.create(new_job("a", None), None).unwrap());
        created(store.create(new_job("b", None), None).unwrap());
    }
    // Each worker claims `a` and dies while it runs.
    for attempt in 1..=3u32 {
        let store = f.open();
        let r = store.reclaim_expired(3).unwrap();
        assert!(r.failed.is_empty(), "attempt {attempt}: {r:?}");
        let job = claim_expired(store.as_ref(), &format!("w{attempt}"));
        assert_eq!((job.id.as_str(), job.attempt), ("a", attempt));
    }
    let store = f.open();
    let r = store.reclaim_expired(3).unwrap();
    assert_eq!(r.failed, ["a"]);
    assert!(r.requeued.is_empty());
    let a = store.get("a").unwrap().unwrap();
    assert_eq!(a.status, JobStatus::Failed);
    assert!(a.finished_at_ms.is_some());
    let why = a.error.unwrap();
    assert!(
        why.contains("3 attempts") && why.contains("--max-attempts"),
        "{why}"
    );
    // The queue behind it moves on.
    assert_eq!(store.claim_next(W, LONG).unwrap().unwrap().id, "b");
}

/// A heartbeat renews the lease of the worker that holds it, and only its:
/// a reclaim after renewals finds nothing to take.
fn heartbeats_renew_the_lease_of_its_holder_only(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    let a = store
        .claim_next(W, Duration::from_millis(1500))
        .unwrap()
        .unwrap();
    let first = a.lease_until_ms.unwrap();
    assert_eq!(
        store.heartbeat("a", a.attempt, W, LONG).unwrap(),
        Lease::Held
    );
    let renewed = store.get("a").unwrap().unwrap().lease_until_ms.unwrap();
    assert!(renewed >= first + 500_000, "{first} -> {renewed}");
    // Another worker, or an old attempt, holds nothing.
    assert_eq!(
        store.heartbeat("a", a.attempt, "worker-b", LONG).unwrap(),
        Lease::Lost
    );
    assert_eq!(
        store.heartbeat("a", a.attempt + 1, W, LONG).unwrap(),
        Lease::Lost
    );
    assert_eq!(store.heartbeat("nope", 1, W, LONG).unwrap(), Lease::Lost);
    // Past the first lease, the renewal keeps it.
    std::thread::sleep(Duration::from_millis(1600));
    assert_eq!(store.reclaim_expired(5).unwrap(), Default::default());
    assert_eq!(store.get("a").unwrap().unwrap().status, JobStatus::Running);
    // A job that ended holds no lease.
    assert!(
        store
            .finish("a", a.attempt, Finish::Cancelled, None)
            .unwrap()
    );
    assert_eq!(
        store.heartbeat("a", a.attempt, W, LONG).unwrap(),
        Lease::Lost
    );
    assert_eq!(store.get("a").unwrap().unwrap().lease_until_ms, None);
}

/// A short lease that is not renewed expires on the store's clock.
fn an_unrenewed_lease_expires_and_the_job_is_reclaimed(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    let a = store
        .claim_next(W, Duration::from_millis(1000))
        .unwrap()
        .unwrap();
    assert_eq!(store.reclaim_expired(5).unwrap(), Default::default());
    std::thread::sleep(Duration::from_millis(1200));
    assert_eq!(store.reclaim_expired(5).unwrap().requeued, ["a"]);
    // The worker that lost it hears so at its next heartbeat.
    assert_eq!(
        store.heartbeat("a", a.attempt, W, LONG).unwrap(),
        Lease::Lost
    );
}

/// The worker whose job was reclaimed (it froze past its lease) writes
/// nothing more: not progress, not an ending, not a requeue; while the
/// queued job waits and after another worker claimed it.
fn a_reclaimed_job_is_fenced_against_its_old_worker(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    let old = claim_expired(store.as_ref(), "frozen");
    assert!(
        store
            .update_progress("a", old.attempt, progress(5, Some(2.0)))
            .unwrap()
    );
    assert_eq!(store.reclaim_expired(5).unwrap().requeued, ["a"]);
    let stale = |store: &dyn JobStore| {
        assert!(
            !store
                .update_progress("a", old.attempt, progress(9, Some(0.1)))
                .unwrap()
        );
        assert!(
            !store
                .finish("a", old.attempt, Finish::Succeeded { best_cost: 0.1 }, None)
                .unwrap()
        );
        assert_eq!(store.requeue("a", old.attempt).unwrap(), None);
        assert_eq!(
            store.heartbeat("a", old.attempt, "frozen", LONG).unwrap(),
            Lease::Lost
        );
    };
    stale(store.as_ref());
    let queued = store.get("a").unwrap().unwrap();
    assert_eq!(
        (queued.status, queued.evaluations, queued.best_cost),
        (JobStatus::Queued, 0, None)
    );
    let new = store.claim_next("fresh", LONG).unwrap().unwrap();
    assert_eq!(new.attempt, old.attempt + 1);
    stale(store.as_ref());
    assert!(
        store
            .update_progress("a", new.attempt, progress(3, Some(1.0)))
            .unwrap()
    );
    let a = store.get("a").unwrap().unwrap();
    assert_eq!(
        (a.status, a.evaluations, a.best_cost, a.worker.as_deref()),
        (JobStatus::Running, 3, Some(1.0), Some("fresh"))
    );
}

/// A cancel submitted through any store handle (any API node) reaches the
/// worker as the answer to its next heartbeat, which still renews.
fn a_cancel_reaches_the_worker_through_its_heartbeat(f: Fixture) {
    let worker_side = f.open();
    let api_side = f.open();
    created(api_side.create(new_job("a", None), None).unwrap());
    let a = worker_side.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!(
        worker_side.heartbeat("a", a.attempt, W, LONG).unwrap(),
        Lease::Held
    );
    assert!(matches!(
        api_side.cancel("a").unwrap(),
        CancelOutcome::Requested(_)
    ));
    assert_eq!(
        worker_side.heartbeat("a", a.attempt, W, LONG).unwrap(),
        Lease::CancelRequested
    );
    assert!(
        worker_side
            .finish("a", a.attempt, Finish::Cancelled, None)
            .unwrap()
    );
    assert_eq!(
        api_side.get("a").unwrap().unwrap().status,
        JobStatus::Cancelled
    );
}

/// Workers register, are seen alive while they heartbeat, and a released
/// worker's leases expire at once (its row gone).
fn workers_register_heartbeat_and_release(f: Fixture) {
    let store = f.open();
    let info = |id: &str, pid: u32| WorkerInfo {
        id: id.to_owned(),
        host: "host-1".to_owned(),
        pid,
    };
    assert_eq!(store.workers_alive(LONG).unwrap(), 0);
    store.register_worker(&info("w1", 11)).unwrap();
    store.register_worker(&info("w2", 12)).unwrap();
    store.register_worker(&info("w1", 11)).unwrap(); // a renewal, not a second row
    assert_eq!(store.workers_alive(LONG).unwrap(), 2);
    let seen = store.workers().unwrap();
    let mut ids: Vec<_> = seen.iter().map(|w| w.worker.clone()).collect();
    ids.sort_by(|a, b| a.id.cmp(&b.id));
    assert_eq!(ids, [info("w1", 11), info("w2", 12)]);
    let w2_seen = seen
        .iter()
        .find(|w| w.worker.id == "w2")
        .unwrap()
        .last_seen_ms;
    std::thread::sleep(Duration::from_millis(1100));
    assert_eq!(store.workers_alive(Duration::from_millis(1000)).unwrap(), 0);
    // A heartbeat marks its worker seen.
    created(store.create(new_job("a", None), None).unwrap());
    created(store.create(new_job("b", None), None).unwrap());
    let a = store.claim_next("w2", LONG).unwrap().unwrap();
    store.heartbeat("a", a.attempt, "w2", LONG).unwrap();
    assert_eq!(store.workers_alive(Duration::from_millis(1000)).unwrap(), 1);
    let w2 = store.workers().unwrap();
    let w2 = w2.iter().find(|w| w.worker.id == "w2").unwrap();
    assert!(w2.last_seen_ms >= w2_seen + 1000, "{w2:?}");
    // w1's job is under a live lease until w1 is released.
    let b = store.claim_next("w1", LONG).unwrap().unwrap();
    assert_eq!(store.reclaim_expired(5).unwrap(), Default::default());
    store.release_worker("w1").unwrap();
    assert_eq!(b.id, "b");
    assert_eq!(store.reclaim_expired(5).unwrap().requeued, ["b"]);
    assert_eq!(store.get("a").unwrap().unwrap().status, JobStatus::Running);
    assert_eq!(store.workers_alive(LONG).unwrap(), 1);
    assert!(store.workers().unwrap().iter().all(|w| w.worker.id != "w1"));
}

fn counts_name_every_status(f: Fixture) {
    let store = f.open();
    assert_eq!(
        store.counts().unwrap(),
        JobStatus::ALL
            .into_iter()
            .map(|s| (s, 0))
            .collect::<Vec<_>>()
    );
    for id in ["s", "f", "c", "r", "q1", "q2"] {
        created(store.create(new_job(id, None), None).unwrap());
    }
    for (id, end) in [
        ("s", Finish::Succeeded { best_cost: 1.0 }),
        ("f", Finish::Failed { error: "e".into() }),
        ("c", Finish::Cancelled),
    ] {
        let j = store.claim_next(W, LONG).unwrap().unwrap();
        assert_eq!(j.id, id);
        store.finish(id, j.attempt, end, None).unwrap();
    }
    store.claim_next(W, LONG).unwrap(); // r
    assert_eq!(
        store.counts().unwrap(),
        [
            (JobStatus::Queued, 2),
            (JobStatus::Running, 1),
            (JobStatus::Succeeded, 1),
            (JobStatus::Failed, 1),
            (JobStatus::Cancelled, 1),
        ]
    );
}

/// Handles that open one new store at the same moment (a `serve` and its
/// `worker`s started together) migrate it once between them: every open
/// succeeds, and each handle sees what another wrote.
fn handles_opening_a_new_store_at_once_migrate_it_once(f: Fixture) {
    let stores: Vec<Arc<dyn JobStore>> = std::thread::scope(|s| {
        let opening: Vec<_> = (0..6).map(|_| s.spawn(|| f.try_open())).collect();
        opening
            .into_iter()
            .enumerate()
            .map(|(k, h)| {
                h.join()
                    .expect("opening does not panic")
                    .unwrap_or_else(|e| panic!("handle {k} of 6 failed to open: {e}"))
            })
            .collect()
    });
    created(stores[0].create(new_job("at-once", None), None).unwrap());
    for (k, store) in stores.iter().enumerate() {
        let job = store.get("at-once").unwrap();
        assert!(job.is_some(), "handle {k} does not see the job");
    }
}

fn reopening_keeps_every_job(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", Some("ka")), None).unwrap());
    created(store.create(new_job("b", None), None).unwrap());
    store.claim_next(W, LONG).unwrap().unwrap();
    let before = store
        .list(&ListQuery {
            status: None,
            limit: 10,
            before_seq: None,
        })
        .unwrap();
    drop(store);
    let again = f.open();
    let after = again
        .list(&ListQuery {
            status: None,
            limit: 10,
            before_seq: None,
        })
        .unwrap();
    assert_eq!(before, after);
    assert_eq!(ids(&after.jobs), ["b", "a"]);
    // Migrations ran once: a new job still gets the next seq.
    let c = created(again.create(new_job("c", None), None).unwrap());
    assert!(c.seq > after.jobs[0].seq);
}

fn refuses_a_newer_schema(f: Fixture) {
    drop(f.open());
    f.execute("INSERT INTO schema_version (version, name, applied_at) VALUES (999, 'future', 0)");
    match f.try_open() {
        Err(e @ StoreError::SchemaTooNew { found: 999, .. }) => {
            let msg = e.to_string();
            assert!(!msg.contains('\n'), "one line: {msg}");
            assert!(msg.contains("999") && msg.contains("newer"), "{msg}");
        }
        Err(other) => panic!("expected SchemaTooNew, got {other:?}"),
        Ok(_) => panic!("a schema from the future was opened"),
    }
}

// ---- checkpoints ----

/// History rows `from..to` of a run, as the service writes them.
fn rows(from: u64, to: u64, tag: &str) -> Vec<(u64, String)> {
    (from..to)
        .map(|i| (i, format!("{{\"index\":{i},\"run\":\"{tag}\"}}")))
        .collect()
}

fn save(
    store: &dyn JobStore,
    attempt: u32,
    state: &str,
    rows: &[(u64, String)],
    evaluations: u64,
) -> bool {
    store
        .save_checkpoint(
            "a",
            attempt,
            &NewCheckpoint {
                format: 7,
                evaluations,
                state,
                rows,
            },
        )
        .unwrap()
}

fn texts(rows: &[(u64, String)]) -> Vec<String> {
    rows.iter().map(|r| r.1.clone()).collect()
}

/// Each checkpoint replaces the last; its history rows add to the earlier
/// ones, and a reader gets the rows the checkpoint follows, in order, from
/// any handle (another node), after a reopen too.
fn checkpoints_keep_the_last_state_and_every_history_row(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    assert_eq!(store.load_checkpoint("a").unwrap(), None);
    let job = store.claim_next(W, LONG).unwrap().unwrap();
    assert!(save(store.as_ref(), job.attempt, "s1", &rows(0, 5, "x"), 5));
    assert!(save(
        store.as_ref(),
        job.attempt,
        "s2",
        &rows(5, 12, "x"),
        12
    ));
    // A generation with no evaluation left to record still moves the state.
    assert!(save(store.as_ref(), job.attempt, "s3", &[], 12));
    for reader in [store.clone(), f.open()] {
        let c = reader.load_checkpoint("a").unwrap().unwrap();
        assert_eq!(
            (c.attempt, c.format, c.evaluations, c.state.as_str()),
            (job.attempt, 7, 12, "s3")
        );
        assert_eq!(c.history, texts(&rows(0, 12, "x")));
    }
    assert_eq!(store.load_checkpoint("other").unwrap(), None);
    // Checkpointing changes nothing of the job's row.
    let a = store.get("a").unwrap().unwrap();
    assert_eq!(
        (a.status, a.attempt, a.evaluations),
        (JobStatus::Running, job.attempt, 0)
    );
}

/// Fencing: once the job was reclaimed, its old attempt writes neither a
/// checkpoint nor history rows, before and after the new attempt claims it;
/// nor does anyone once the job has finished.
fn a_stale_attempt_cannot_write_a_checkpoint_or_history(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    let old = claim_expired(store.as_ref(), "frozen");
    assert!(save(
        store.as_ref(),
        old.attempt,
        "old",
        &rows(0, 4, "old"),
        4
    ));
    assert_eq!(store.reclaim_expired(5).unwrap().requeued, ["a"]);
    // Queued: no attempt may write.
    assert!(!save(
        store.as_ref(),
        old.attempt,
        "late",
        &rows(4, 9, "late"),
        9
    ));
    let new = store.claim_next("fresh", LONG).unwrap().unwrap();
    assert!(!save(
        store.as_ref(),
        old.attempt,
        "late",
        &rows(4, 9, "late"),
        9
    ));
    // The new attempt resumes from what the old one left.
    let c = store.load_checkpoint("a").unwrap().unwrap();
    assert_eq!(
        (c.attempt, c.evaluations, c.state.as_str()),
        (old.attempt, 4, "old")
    );
    assert_eq!(c.history, texts(&rows(0, 4, "old")));
    assert!(save(
        store.as_ref(),
        new.attempt,
        "new",
        &rows(4, 8, "new"),
        8
    ));
    assert!(!save(
        store.as_ref(),
        old.attempt,
        "late",
        &rows(8, 9, "late"),
        9
    ));
    let c = store.load_checkpoint("a").unwrap().unwrap();
    assert_eq!(
        (c.attempt, c.evaluations, c.state.as_str()),
        (new.attempt, 8, "new")
    );
    let mut expected = texts(&rows(0, 4, "old"));
    expected.extend(texts(&rows(4, 8, "new")));
    assert_eq!(c.history, expected);
    store
        .finish("a", new.attempt, Finish::Succeeded { best_cost: 1.0 }, None)
        .unwrap();
    assert!(!save(
        store.as_ref(),
        new.attempt,
        "after",
        &rows(8, 9, "after"),
        9
    ));
    // The job has ended: its checkpoint went with it, and the late write
    // made none.
    assert_eq!(store.load_checkpoint("a").unwrap(), None);
}

/// An attempt that starts again from the first evaluation (its checkpoint
/// was refused) replaces the rows of the earlier one from where its own
/// begin, and none of those are left beyond its checkpoint.
fn a_fresh_start_replaces_the_rows_of_an_earlier_attempt(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    let old = claim_expired(store.as_ref(), "gone");
    assert!(save(
        store.as_ref(),
        old.attempt,
        "old",
        &rows(0, 10, "old"),
        10
    ));
    store.reclaim_expired(5).unwrap();
    let new = store.claim_next(W, LONG).unwrap().unwrap();
    assert!(save(
        store.as_ref(),
        new.attempt,
        "new",
        &rows(0, 3, "new"),
        3
    ));
    let c = store.load_checkpoint("a").unwrap().unwrap();
    assert_eq!((c.evaluations, c.history), (3, texts(&rows(0, 3, "new"))));
    assert!(save(
        store.as_ref(),
        new.attempt,
        "new2",
        &rows(3, 11, "new"),
        11
    ));
    let c = store.load_checkpoint("a").unwrap().unwrap();
    assert_eq!(c.history, texts(&rows(0, 11, "new")));
}

/// Deleting a finished job leaves nothing of its checkpoints: a job created
/// later under the same id starts without one.
fn deleting_a_job_deletes_its_checkpoint_and_history(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    let job = store.claim_next(W, LONG).unwrap().unwrap();
    assert!(save(store.as_ref(), job.attempt, "s", &rows(0, 6, "x"), 6));
    store
        .finish("a", job.attempt, Finish::Failed { error: "e".into() }, None)
        .unwrap();
    assert!(matches!(
        store.delete("a").unwrap(),
        DeleteOutcome::Deleted(_)
    ));
    assert_eq!(store.load_checkpoint("a").unwrap(), None);
    created(store.create(new_job("a", None), None).unwrap());
    let again = store.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!(store.load_checkpoint("a").unwrap(), None);
    assert!(save(
        store.as_ref(),
        again.attempt,
        "t",
        &rows(0, 2, "y"),
        2
    ));
    assert_eq!(
        store.load_checkpoint("a").unwrap().unwrap().history,
        texts(&rows(0, 2, "y"))
    );
}

/// A reader following a job pages through the rows its last checkpoint
/// follows, from any row on, and gets none beyond them: not those of a
/// later generation whose checkpoint was not written, nor any of a job
/// without a checkpoint.
fn checkpointed_rows_page_through_the_rows_the_checkpoint_follows(f: Fixture) {
    let store = f.open();
    created(store.create(new_job("a", None), None).unwrap());
    assert_eq!(store.checkpointed_rows("a", 0, 100).unwrap(), []);
    // Claimed under a lease that is over already, to start again below.
    let job = claim_expired(store.as_ref(), "gone");
    assert_eq!(store.checkpointed_rows("a", 0, 100).unwrap(), []);
    assert!(save(store.as_ref(), job.attempt, "s1", &rows(0, 5, "x"), 5));
    assert!(save(
        store.as_ref(),
        job.attempt,
        "s2",
        &rows(5, 12, "x"),
        12
    ));
    for reader in [store.clone(), f.open()] {
        assert_eq!(
            reader.checkpointed_rows("a", 0, 100).unwrap(),
            rows(0, 12, "x")
        );
        assert_eq!(
            reader.checkpointed_rows("a", 3, 4).unwrap(),
            rows(3, 7, "x")
        );
        assert_eq!(
            reader.checkpointed_rows("a", 10, 4).unwrap(),
            rows(10, 12, "x")
        );
        for past in [12, 13, u64::MAX] {
            assert_eq!(
                reader.checkpointed_rows("a", past, 4).unwrap(),
                [],
                "{past}"
            );
        }
        assert_eq!(reader.checkpointed_rows("a", 0, 0).unwrap(), []);
        assert_eq!(reader.checkpointed_rows("other", 0, 100).unwrap(), []);
    }
    // An attempt that starts again: its rows, as far as its checkpoint.
    assert_eq!(store.reclaim_expired(5).unwrap().requeued, ["a"]);
    let new = store.claim_next(W, LONG).unwrap().unwrap();
    assert!(save(
        store.as_ref(),
        new.attempt,
        "n",
        &rows(0, 3, "new"),
        3
    ));
    assert_eq!(
        store.checkpointed_rows("a", 0, 100).unwrap(),
        rows(0, 3, "new")
    );
}

/// A job's checkpoint and history rows go when it ends, whichever way:
/// its run files keep its history, and nothing resumes an ended job. A
/// job still queued or running keeps them.
fn a_job_that_ends_keeps_no_checkpoint_however_it_ends(f: Fixture) {
    let store = f.open();
    let has = |id: &str| {
        let c = store.load_checkpoint(id).unwrap();
        assert_eq!(
            c.is_some(),
            !store.checkpointed_rows(id, 0, 10).unwrap().is_empty(),
            "{id}: the rows go with the checkpoint"
        );
        c.is_some()
    };
    let checkpointed = |id: &str, worker: &str, lease: Duration| {
        let job = store.claim_next(worker, lease).unwrap().unwrap();
        assert_eq!(job.id, id);
        let new = NewCheckpoint {
            format: 7,
            evaluations: 3,
            state: "s",
            rows: &rows(0, 3, id),
        };
        assert!(store.save_checkpoint(id, job.attempt, &new).unwrap());
        assert!(has(id));
        job
    };
    for id in ["done", "queued-cancel", "failed", "requeue-cancel", "live"] {
        created(store.create(new_job(id, None), None).unwrap());
    }
    // Finished by its worker.
    let done = checkpointed("done", W, LONG);
    store
        .finish(
            "done",
            done.attempt,
            Finish::Succeeded { best_cost: 1.0 },
            None,
        )
        .unwrap();
    assert!(!has("done"));
    // Interrupted, back in the queue with its checkpoint, then cancelled
    // there.
    let q = checkpointed("queued-cancel", W, LONG);
    assert_eq!(
        store.requeue("queued-cancel", q.attempt).unwrap(),
        Some(JobStatus::Queued)
    );
    assert!(has("queued-cancel"), "a queued job resumes from it");
    assert!(matches!(
        store.cancel("queued-cancel").unwrap(),
        CancelOutcome::Cancelled(_)
    ));
    assert!(!has("queued-cancel"));
    // Interrupted on its last attempt: failed by the reclaim.
    checkpointed("failed", "gone", Duration::ZERO);
    assert_eq!(store.reclaim_expired(1).unwrap().failed, ["failed"]);
    assert!(!has("failed"));
    // Cancelled while running, then handed back: cancelled.
    let r = checkpointed("requeue-cancel", W, LONG);
    store.cancel("requeue-cancel").unwrap();
    assert_eq!(
        store.requeue("requeue-cancel", r.attempt).unwrap(),
        Some(JobStatus::Cancelled)
    );
    assert!(!has("requeue-cancel"));
    // Still running: kept.
    checkpointed("live", W, LONG);
    assert!(has("live"));
}

fn run_file(name: &str, body: &[u8]) -> RunFile {
    RunFile {
        name: name.to_owned(),
        body: body.to_vec(),
    }
}

/// A job's run files are written with its end, in one transaction, by the
/// attempt that ends it: a stale attempt writes neither its end nor its
/// files, every byte comes back as it went in (names in byte order), and
/// the files go with the job.
fn run_files_come_with_the_finish_of_the_current_attempt_only(f: Fixture) {
    let store = f.open();
    for id in ["a", "b"] {
        created(store.create(new_job(id, None), None).unwrap());
    }
    let old = claim_expired(store.as_ref(), "frozen");
    assert_eq!(old.id, "a");
    assert_eq!(store.run_files("a").unwrap(), None, "not finished yet");
    assert_eq!(store.reclaim_expired(5).unwrap().requeued, ["a"]);
    let new = store.claim_next("fresh", LONG).unwrap().unwrap();
    assert_eq!((new.id.as_str(), new.attempt), ("a", old.attempt + 1));

    let every_byte: Vec<u8> = (0..=255u8).chain((0..=255u8).rev()).collect();
    let theirs = [run_file("best.json", b"{\"stale\":true}")];
    assert!(
        !store
            .finish_with_files(
                "a",
                old.attempt,
                Finish::Succeeded { best_cost: 9.0 },
                None,
                &theirs
            )
            .unwrap(),
        "the frozen attempt is fenced"
    );
    assert_eq!(store.run_files("a").unwrap(), None);
    // Out of order on purpose: they come back sorted by name, bytewise
    // ("Z" < "_" < "a"), as on every backend.
    let ours = vec![
        run_file("plots/gusty/attitude.png", &every_byte),
        run_file("best.json", b"{\"fresh\":true}"),
        run_file("Zeta", b""),
        run_file("_x", b"\0"),
    ];
    assert!(
        store
            .finish_with_files(
                "a",
                new.attempt,
                Finish::Succeeded { best_cost: 1.0 },
                None,
                &ours
            )
            .unwrap()
    );
    let stored = store.run_files("a").unwrap().expect("files of a");
    assert_eq!(stored.attempt, new.attempt);
    let names: Vec<&str> = stored.files.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(
        names,
        ["Zeta", "_x", "best.json", "plots/gusty/attitude.png"]
    );
    let mut want = ours.clone();
    want.sort_by(|x, y| x.name.cmp(&y.name));
    assert_eq!(stored.files, want);
    // A finished job cannot be finished again, so its files stay.
    assert!(
        !store
            .finish_with_files("a", new.attempt, Finish::Cancelled, None, &theirs)
            .unwrap()
    );
    assert_eq!(store.run_files("a").unwrap().unwrap().files, want);
    // Another handle (another node) reads the same.
    drop(store);
    let store = f.open();
    assert_eq!(store.run_files("a").unwrap().unwrap().files, want);

    // `finish` keeps no files.
    let b = store.claim_next(W, LONG).unwrap().unwrap();
    assert!(
        store
            .finish("b", b.attempt, Finish::Cancelled, None)
            .unwrap()
    );
    assert_eq!(store.run_files("b").unwrap(), None);

    assert!(matches!(
        store.delete("a").unwrap(),
        DeleteOutcome::Deleted(_)
    ));
    assert_eq!(
        store.run_files("a").unwrap(),
        None,
        "the files went with the job"
    );
    assert_eq!(store.run_files("b").unwrap(), None);
}

/// The changes of `id` that `feed` announces: those that come within
/// 300 ms of the first, which must come within 10 s (none then). Other
/// ids (other tests' jobs: PostgreSQL's channels span the database) are
/// passed over.
fn heard(feed: &mut dyn ChangeFeed, id: &str) -> Vec<Change> {
    let mut deadline = std::time::Instant::now() + Duration::from_secs(10);
    let mut got = Vec::new();
    while let Some(left) = deadline.checked_duration_since(std::time::Instant::now()) {
        match feed.next(left).unwrap() {
            Some(c) if c.id() == id => {
                if got.is_empty() {
                    deadline = std::time::Instant::now() + Duration::from_millis(300);
                }
                got.push(c);
            }
            _ => {}
        }
    }
    got
}

/// PostgreSQL announces each change of a job's row, whichever handle made
/// it (API nodes follow jobs of other processes so), and those that leave
/// it queued besides (workers claim new jobs so); SQLite has no feed, and
/// its readers poll.
fn a_change_feed_announces_every_change_of_a_job(f: Fixture) {
    let store = f.open();
    let Some(mut feed) = store.changes().unwrap() else {
        assert!(
            matches!(f, Fixture::Sqlite { .. }),
            "PostgreSQL must have a change feed"
        );
        return;
    };
    // Another handle, as another process's: the feed hears them all.
    let other = f.open();
    let id = "changes-feed-job";
    let feed = feed.as_mut();
    let job = || Change::Job(id.to_owned());
    let queued = || Change::Queued(id.to_owned());
    created(other.create(new_job(id, None), None).unwrap());
    assert_eq!(heard(feed, id), [job(), queued()], "created");
    let claimed = other.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!(claimed.id, id);
    assert_eq!(heard(feed, id), [job()], "claimed");
    let p = progress(3, Some(0.5));
    assert!(other.update_progress(id, claimed.attempt, p).unwrap());
    assert_eq!(heard(feed, id), [job()], "progress");
    assert_eq!(
        other.requeue(id, claimed.attempt).unwrap(),
        Some(JobStatus::Queued)
    );
    assert_eq!(heard(feed, id), [job(), queued()], "requeued");
    let again = other.claim_next(W, LONG).unwrap().unwrap();
    assert_eq!(heard(feed, id), [job()], "claimed again");
    let done = Finish::Succeeded { best_cost: 0.5 };
    assert!(other.finish(id, again.attempt, done, None).unwrap());
    assert_eq!(heard(feed, id), [job()], "finished");
    assert!(matches!(
        other.delete(id).unwrap(),
        DeleteOutcome::Deleted(_)
    ));
    assert_eq!(heard(feed, id), [job()], "deleted");
}
