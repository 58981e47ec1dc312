//! Durable job store of the tuning service.
//!
//! The store is the single source of truth for the queue: a job the service
//! acknowledged (answered `202`) is a committed row, and every state change
//! (claim, progress, finish, cancel, requeue) is one committed write. Memory
//! only holds what can be rebuilt from it (who is subscribed to which job's
//! events, which job threads are running in this process).
//!
//! [`JobStore`] is deliberately small and synchronous. Synchronous, because the
//! callers are either blocking job threads or `spawn_blocking` closures of the
//! HTTP layer, and a blocking client is what both backends offer: SQLite
//! ([`SqliteStore`], embedded, one process) and PostgreSQL
//! ([`PostgresStore`], the `postgres` crate, for API nodes and workers on
//! several machines). Small, because every backend implements it all, and
//! one conformance suite (`tests/store_conformance.rs`) runs unchanged
//! against each: the operations are exactly the queue's state machine
//!
//! ```text
//! create ──▶ queued ──claim_next──▶ running ──finish──▶ succeeded | failed | cancelled
//!              ▲  │                   │
//!              │  └──cancel──▶ cancelled
//!              └──requeue (shutdown) / reclaim_expired (the lease ran out)
//! ```
//!
//! A claim is a **lease**: `claim_next` records the claiming worker and a
//! lease expiry, the worker renews it with `heartbeat` (which also tells it
//! whether a cancel was requested, from whichever API node), and
//! `reclaim_expired` puts back in the queue only jobs whose lease ran out,
//! so one node starting never takes the live jobs of another process.
//!
//! Claims are fenced by `attempt`: `claim_next` increments it, and
//! `update_progress`, `finish`, `requeue` and `heartbeat` only apply to the
//! row while it is still `running` under the attempt the caller claimed. A
//! worker that lost its lease (it was frozen or cut off, and its job was
//! reclaimed) cannot overwrite the newer run's state.
//!
//! Workers also register themselves (`register_worker`, renewed by every
//! heartbeat) so that `/metrics` can count the workers seen alive, and a
//! node starting on a host can release at once the leases of a worker of
//! that host whose process is gone (`release_worker`), instead of waiting
//! for them to expire.
//!
//! Each backend has its own migrations (`migrations/sqlite/`,
//! `migrations/postgres/`), embedded at compile time, applied at open in
//! version order and recorded in a `schema_version` table; a database at a
//! newer version than this build knows is refused ([`StoreError::SchemaTooNew`]).

mod postgres;
mod sqlite;

use std::path::Path;
use std::time::Duration;

/// Creates `dir` (and missing parents) readable by its owner only (0700),
/// and tightens it to that if it already existed: job results can be
/// proprietary, and a data directory is often under a shared home.
pub fn private_dir(dir: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{DirBuilderExt as _, PermissionsExt as _};
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)?;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
    }
    #[cfg(not(unix))]
    {
        std::fs::create_dir_all(dir)
    }
}

/// Creates `file` empty if it does not exist, readable and writable by its
/// owner only (0600), and tightens it to that if it existed.
pub fn private_file(file: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{OpenOptionsExt as _, PermissionsExt as _};
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .mode(0o600)
            .open(file)?;
        std::fs::set_permissions(file, std::fs::Permissions::from_mode(0o600))
    }
    #[cfg(not(unix))]
    {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(file)
            .map(drop)
    }
}

pub use postgres::{POSTGRES_MIGRATIONS, PostgresStore, redact_url};
pub use sqlite::{SQLITE_MIGRATIONS, SqliteStore};

/// One schema migration of a backend, embedded from `migrations/<backend>/`.
#[derive(Debug, Clone, Copy)]
pub struct Migration {
    pub version: i64,
    /// The file name without `.sql`, starting with the zero-padded version.
    pub name: &'static str,
    pub sql: &'static str,
}

/// Milliseconds since the Unix epoch: the API's clock, and SQLite's.
/// (PostgreSQL uses the database server's clock, in the same unit.)
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// Which backend holds the jobs: `--store` / `QUADTUNE_STORE`.
#[derive(Clone, PartialEq, Eq)]
pub enum StoreSpec {
    /// `sqlite:PATH`: the database file (what `--data DIR` gives is
    /// `sqlite:DIR/quadtune.db`).
    Sqlite(std::path::PathBuf),
    /// `postgres://…` or `postgresql://…`, as libpq spells it.
    Postgres(String),
}

impl std::fmt::Debug for StoreSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.to_string())
    }
}

/// Shows a PostgreSQL URL without its password.
impl std::fmt::Display for StoreSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StoreSpec::Sqlite(path) => write!(f, "sqlite:{}", path.display()),
            StoreSpec::Postgres(url) => f.write_str(&redact_url(url)),
        }
    }
}

impl std::str::FromStr for StoreSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if let Some(path) = s.strip_prefix("sqlite:") {
            if path.is_empty() {
                return Err(
                    "sqlite: needs a database file: valid are sqlite:PATH (as in sqlite:runs/quadtune.db) and postgres://USER:PASSWORD@HOST[:PORT]/DATABASE".into(),
                );
            }
            return Ok(StoreSpec::Sqlite(path.into()));
        }
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            return Ok(StoreSpec::Postgres(s.to_owned()));
        }
        Err(format!(
            "'{}' is not a store: valid are sqlite:PATH and postgres://USER:PASSWORD@HOST[:PORT]/DATABASE",
            redact_url(s)
        ))
    }
}

impl StoreSpec {
    /// Opens (creating and migrating as needed) the store it names.
    pub fn open(&self) -> Result<std::sync::Arc<dyn JobStore>, StoreError> {
        Ok(match self {
            StoreSpec::Sqlite(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    private_dir(dir).map_err(|error| StoreError::DataDir {
                        path: dir.to_owned(),
                        error,
                    })?;
                }
                std::sync::Arc::new(SqliteStore::open_file(path)?)
            }
            StoreSpec::Postgres(url) => std::sync::Arc::new(PostgresStore::open(url)?),
        })
    }
}

use serde::{Deserialize, Serialize};

crate::names::named_enum! {
    /// Where a job is in its life (the variants in lifecycle order).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
    #[serde(rename_all = "lowercase")]
    pub enum JobStatus {
        Queued = "queued",
        Running = "running",
        Succeeded = "succeeded",
        Failed = "failed",
        Cancelled = "cancelled",
    }
}

impl JobStatus {
    /// The name, as the database and the API spell it.
    pub fn as_str(self) -> &'static str {
        self.name()
    }

    pub fn parse(s: &str) -> Option<Self> {
        <Self as crate::names::Named>::from_name(s)
    }

    /// Succeeded, failed or cancelled: the job will not change any more.
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

/// One job as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    /// Submission order: the queue order and the pagination cursor.
    pub seq: i64,
    pub id: String,
    pub idempotency_key: Option<String>,
    /// What to run, opaque to the store (the service stores a `PreparedJob`).
    pub request: serde_json::Value,
    pub status: JobStatus,
    /// Unix milliseconds.
    pub created_at_ms: i64,
    pub started_at_ms: Option<i64>,
    pub finished_at_ms: Option<i64>,
    pub updated_at_ms: i64,
    /// How many times the job was claimed; 0 while never run.
    pub attempt: u32,
    pub evaluations: u64,
    /// Where the current (or last) attempt started: the evaluations of the
    /// checkpoint it resumed, made by an earlier attempt; 0 when it started
    /// from the first evaluation. Its rate counts the evaluations after it.
    pub attempt_base_evaluations: u64,
    pub budget: u64,
    pub best_cost: Option<f64>,
    /// A cancel was asked for while the job ran; it becomes `cancelled` when
    /// its worker stops (or at the next start, if the process died first).
    pub cancel_requested: bool,
    pub error: Option<String>,
    /// The worker that claimed it last (kept after it ends, cleared by a
    /// requeue).
    pub worker: Option<String>,
    /// While running: when its lease expires (Unix milliseconds, the store's
    /// clock).
    pub lease_until_ms: Option<i64>,
}

/// A job to create.
#[derive(Debug, Clone, PartialEq)]
pub struct NewJob {
    pub id: String,
    pub idempotency_key: Option<String>,
    pub request: serde_json::Value,
    pub budget: u64,
}

/// What [`JobStore::create`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Created {
    /// A new queued job.
    New(JobRecord),
    /// The idempotency key was already used: the job created then, whatever
    /// its request (the caller compares).
    Existing(JobRecord),
    /// `queue_limit` jobs are already queued; nothing was written.
    QueueFull { queued: u64 },
}

/// Filter and page of [`JobStore::list`]: newest first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ListQuery {
    pub status: Option<JobStatus>,
    pub limit: u32,
    /// Only jobs submitted before this `seq` (the previous page's cursor).
    pub before_seq: Option<i64>,
}

/// One page of jobs, newest first.
#[derive(Debug, Clone, PartialEq)]
pub struct JobPage {
    pub jobs: Vec<JobRecord>,
    /// Pass as `before_seq` for the next page; `None` on the last page.
    pub next_cursor: Option<i64>,
}

/// Progress of a running job.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JobProgress {
    pub evaluations: u64,
    pub budget: u64,
    pub best_cost: Option<f64>,
    /// The evaluations the attempt started from (those of the checkpoint it
    /// resumed), stored as [`JobRecord::attempt_base_evaluations`].
    pub attempt_base_evaluations: u64,
}

/// One file of a job's run directory, as the store keeps it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFile {
    /// Its path inside the run directory, parts joined by `/`.
    pub name: String,
    pub body: Vec<u8>,
}

/// A finished job's run files and the attempt that wrote them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFiles {
    pub attempt: u32,
    /// Ordered by name.
    pub files: Vec<RunFile>,
}

/// How a running job ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Finish {
    Succeeded { best_cost: f64 },
    Failed { error: String },
    Cancelled,
}

impl Finish {
    /// The status it ends in, its error, and the final best cost.
    pub(crate) fn parts(self) -> (JobStatus, Option<String>, Option<f64>) {
        match self {
            Finish::Succeeded { best_cost } => (JobStatus::Succeeded, None, Some(best_cost)),
            Finish::Failed { error } => (JobStatus::Failed, Some(error), None),
            Finish::Cancelled => (JobStatus::Cancelled, None, None),
        }
    }
}

/// The rows `(name, attempt, body)` of one job's run files, by name, as
/// [`RunFiles`]. All rows of a job carry one attempt (they are written
/// together); `None` for none.
pub(crate) fn run_files_from(rows: Vec<(String, u32, Vec<u8>)>) -> Option<RunFiles> {
    let attempt = rows.first()?.1;
    Some(RunFiles {
        attempt,
        files: rows
            .into_iter()
            .map(|(name, _, body)| RunFile { name, body })
            .collect(),
    })
}

/// Every status with its count (zero when absent from `found`, the rows of
/// `SELECT status, COUNT(*) … GROUP BY status`).
pub(crate) fn counts_from(found: &[(String, i64)]) -> Vec<(JobStatus, u64)> {
    JobStatus::ALL
        .into_iter()
        .map(|st| {
            let n = found
                .iter()
                .find(|(s, _)| s == st.as_str())
                .map_or(0, |(_, n)| (*n).max(0) as u64);
            (st, n)
        })
        .collect()
}

/// What [`JobStore::cancel`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum CancelOutcome {
    NotFound,
    /// It was queued and is now cancelled.
    Cancelled(JobRecord),
    /// It is running; `cancel_requested` is now set and its worker must stop it.
    Requested(JobRecord),
    /// It had already finished (a cancelled job stays cancelled).
    AlreadyFinished(JobRecord),
}

/// What [`JobStore::delete`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum DeleteOutcome {
    /// No such job (never was, or already deleted).
    NotFound,
    /// It was finished; its row is gone (its run directory is the caller's).
    Deleted(JobRecord),
    /// It is queued or running: kept.
    NotFinished(JobRecord),
}

/// A finished job, as retention sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FinishedJob {
    pub id: String,
    /// Unix milliseconds.
    pub finished_at: i64,
}

/// What [`JobStore::reclaim_expired`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recovery {
    /// Jobs that were running and are queued again, in submission order.
    pub requeued: Vec<String>,
    /// Jobs that were running with a cancel requested: now cancelled.
    pub cancelled: Vec<String>,
    /// Jobs interrupted on their last allowed attempt: now failed, saying so.
    pub failed: Vec<String>,
}

impl Recovery {
    /// From the rows recovery changed: `(seq, id)` of the failed ones and
    /// `(seq, id, new status)` of the requeued (or cancelled) ones, in any
    /// order; each list comes out in submission order.
    pub(crate) fn from_rows(
        mut failed: Vec<(i64, String)>,
        mut rows: Vec<(i64, String, String)>,
    ) -> Self {
        rows.sort();
        failed.sort();
        let mut recovery = Recovery {
            failed: failed.into_iter().map(|(_, id)| id).collect(),
            ..Recovery::default()
        };
        for (_, id, status) in rows {
            if status == JobStatus::Cancelled.as_str() {
                recovery.cancelled.push(id);
            } else {
                recovery.requeued.push(id);
            }
        }
        recovery
    }
}

/// What [`JobStore::heartbeat`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lease {
    /// Renewed; run on.
    Held,
    /// Renewed, and a cancel was requested (on any API node): stop and
    /// finish the job as cancelled.
    CancelRequested,
    /// The job is not running under this attempt and worker any more (its
    /// lease expired and it was reclaimed, or it ended): write nothing more.
    Lost,
}

/// A running job's checkpoint to write ([`JobStore::save_checkpoint`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewCheckpoint<'a> {
    /// The version of `state`'s format.
    pub format: u32,
    /// The history rows it follows: rows `0..evaluations`.
    pub evaluations: u64,
    /// Opaque to the store (the service writes a `tune::TuneCheckpoint`).
    pub state: &'a str,
    /// History rows since the previous checkpoint, `(index, row)` in
    /// index order and ending at `evaluations − 1`.
    pub rows: &'a [(u64, String)],
}

/// A job's last checkpoint with the history rows it follows.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredCheckpoint {
    /// The attempt that wrote it.
    pub attempt: u32,
    pub format: u32,
    pub evaluations: u64,
    pub state: String,
    /// Rows `0..evaluations`, in index order (fewer only if rows were lost,
    /// which the reader must treat as a checkpoint it cannot use).
    pub history: Vec<String>,
}

/// A worker process, as it registers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerInfo {
    /// Unique per process (a restarted worker is a new one).
    pub id: String,
    pub host: String,
    pub pid: u32,
}

/// A registered worker and when it was seen.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerSeen {
    pub worker: WorkerInfo,
    /// Unix milliseconds, on the store's clock.
    pub started_at_ms: i64,
    pub last_seen_ms: i64,
}

/// Why a job failed after its last attempt, as an SQL string literal (both
/// backends write it in the same statement that fails the job).
pub(crate) const ATTEMPTS_REASON: &str = "'its worker was killed, crashed or lost its lease \
     during each run (raise --max-attempts of serve and worker, or resubmit)'";

/// `d` in whole milliseconds, as the lease columns count.
pub(crate) fn duration_ms(d: Duration) -> i64 {
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX / 4)
}

/// Errors of a store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Sqlite(#[from] rusqlite::Error),
    /// The driver's error with its causes (its `Display` alone says only
    /// "db error" or "error connecting to server").
    #[error("database error: {0}")]
    Postgres(String),
    #[error("bad PostgreSQL URL {url}: {error}")]
    BadUrl { url: String, error: String },
    #[error("cannot connect to PostgreSQL: {error}")]
    Connect { url: String, error: String },
    #[error("job {id} has an unknown stored status {status:?}")]
    BadStatus { id: String, status: String },
    #[error("cannot create the data directory {path}: {error}")]
    DataDir {
        path: std::path::PathBuf,
        /// In the message, so not also the `source()`: printing the error
        /// with its chain (`{:#}`) would repeat it.
        error: std::io::Error,
    },
    #[error(
        "the database schema is version {found}, newer than this quadtune understands ({supported})"
    )]
    SchemaTooNew { found: i64, supported: i64 },
    #[error("the database is not in WAL mode (journal_mode is {0})")]
    NotWal(String),
    #[error("job {id} has an unreadable stored request: {source}")]
    BadRequest {
        id: String,
        source: serde_json::Error,
    },
}

impl From<::postgres::Error> for StoreError {
    fn from(e: ::postgres::Error) -> Self {
        StoreError::Postgres(error_chain(&e))
    }
}

/// `e` and its sources, `: `-separated, each once, on one line (a server's
/// error has its `DETAIL:` and `HINT:` on lines of their own).
pub(crate) fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(cause) = source {
        let more = cause.to_string();
        if !text.ends_with(&more) {
            text.push_str(": ");
            text.push_str(&more);
        }
        source = cause.source();
    }
    text.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// The queue's durable state machine. See the module docs.
///
/// Every method is a blocking call that commits before it returns: call it from
/// a blocking thread, never from async code directly.
pub trait JobStore: Send + Sync + 'static {
    /// Insert a queued job, unless `idempotency_key` already names one
    /// ([`Created::Existing`]) or `queue_limit` jobs are queued already.
    fn create(&self, job: NewJob, queue_limit: Option<u64>) -> Result<Created, StoreError>;
    fn get(&self, id: &str) -> Result<Option<JobRecord>, StoreError>;
    fn list(&self, query: &ListQuery) -> Result<JobPage, StoreError>;
    /// Move the oldest queued job to `running` (incrementing its attempt and
    /// resetting its progress) under a lease of `worker` that expires `lease`
    /// from now, and return it.
    fn claim_next(&self, worker: &str, lease: Duration) -> Result<Option<JobRecord>, StoreError>;
    /// Renew the lease of `worker` on a job it runs to `lease` from now, and
    /// mark the worker seen. [`Lease::Lost`] when the job is no longer
    /// running under that attempt and worker (it was reclaimed, or ended).
    fn heartbeat(
        &self,
        id: &str,
        attempt: u32,
        worker: &str,
        lease: Duration,
    ) -> Result<Lease, StoreError>;
    /// Record progress; false when the claim `attempt` is no longer current.
    fn update_progress(
        &self,
        id: &str,
        attempt: u32,
        progress: JobProgress,
    ) -> Result<bool, StoreError>;
    /// End a running job (with its last progress, if any); false when the
    /// claim `attempt` is no longer current. Keeps no run files: a job that
    /// ran elsewhere before keeps none of that attempt's either.
    fn finish(
        &self,
        id: &str,
        attempt: u32,
        finish: Finish,
        progress: Option<JobProgress>,
    ) -> Result<bool, StoreError> {
        self.finish_with_files(id, attempt, finish, progress, &[])
    }
    /// [`Self::finish`], and in the same transaction the job's run files
    /// become `files` (replacing any of an earlier attempt): nothing is
    /// finished without what it left, nor are files kept of an attempt
    /// that was not the one to finish.
    fn finish_with_files(
        &self,
        id: &str,
        attempt: u32,
        finish: Finish,
        progress: Option<JobProgress>,
        files: &[RunFile],
    ) -> Result<bool, StoreError>;
    /// The run files of a finished job, with the attempt that wrote them;
    /// `None` when it has none (it has not finished, or it finished before
    /// the store kept them).
    fn run_files(&self, id: &str) -> Result<Option<RunFiles>, StoreError>;
    /// Put a running job back in the queue, at its original place (it keeps its
    /// `seq`); a job with a cancel requested becomes cancelled instead. Returns
    /// the new status, or `None` when the claim `attempt` is no longer current.
    fn requeue(&self, id: &str, attempt: u32) -> Result<Option<JobStatus>, StoreError>;
    /// [`Self::requeue`] every running job whose lease has expired (its
    /// worker died, froze or was cut off), except one already claimed
    /// `max_attempts` times: that one fails with the reason, so that a job
    /// which crashes (or is killed) on every run cannot hold the queue
    /// forever. Jobs under a live lease are not touched.
    fn reclaim_expired(&self, max_attempts: u32) -> Result<Recovery, StoreError>;
    /// Record (or renew) a worker process as alive now.
    fn register_worker(&self, worker: &WorkerInfo) -> Result<(), StoreError>;
    /// Every registered worker, with when it was last seen.
    fn workers(&self) -> Result<Vec<WorkerSeen>, StoreError>;
    /// The worker is gone: the leases it holds expire now (so the next
    /// [`Self::reclaim_expired`] takes its jobs) and its row is removed.
    fn release_worker(&self, worker: &str) -> Result<(), StoreError>;
    /// Workers seen (registered or heartbeating) within `within` of now.
    fn workers_alive(&self, within: Duration) -> Result<u64, StoreError>;
    /// In one transaction, only while the job is `running` under `attempt`:
    /// store its history rows `checkpoint.rows` (replacing any row at or
    /// after the first of them, such as those of an earlier attempt that
    /// started from scratch) and make `checkpoint` its checkpoint. False
    /// (and nothing written) when the attempt is no longer current.
    fn save_checkpoint(
        &self,
        id: &str,
        attempt: u32,
        checkpoint: &NewCheckpoint<'_>,
    ) -> Result<bool, StoreError>;
    /// The job's last checkpoint, with its history rows; `None` if it has
    /// none.
    fn load_checkpoint(&self, id: &str) -> Result<Option<StoredCheckpoint>, StoreError>;
    /// At most `limit` of the history rows that the job's last checkpoint
    /// follows, from row `from` on (rows `from..evaluations` of
    /// [`StoredCheckpoint`]), as `(index, row)` in index order, read in one
    /// statement and without the checkpoint's state: what a reader that
    /// follows a job another process runs fetches as it goes. Empty when
    /// the job has no checkpoint.
    fn checkpointed_rows(
        &self,
        id: &str,
        from: u64,
        limit: usize,
    ) -> Result<Vec<(u64, String)>, StoreError>;
    fn cancel(&self, id: &str) -> Result<CancelOutcome, StoreError>;
    /// Remove a finished (succeeded, failed or cancelled) job's row, its
    /// checkpoint and history rows; a queued or running one is kept.
    fn delete(&self, id: &str) -> Result<DeleteOutcome, StoreError>;
    /// Every finished job, the one that finished first first.
    fn finished(&self) -> Result<Vec<FinishedJob>, StoreError>;
    /// Number of jobs in each status (every status present, zeros included).
    fn counts(&self) -> Result<Vec<(JobStatus, u64)>, StoreError>;
    /// Cheap liveness check of the backend.
    fn ping(&self) -> Result<(), StoreError>;
    /// A feed of the jobs that any process changes, where the backend can
    /// announce them (PostgreSQL: `LISTEN`); `None` where readers must poll
    /// (SQLite). Each call opens a feed of its own.
    fn changes(&self) -> Result<Option<Box<dyn ChangeFeed>>, StoreError> {
        Ok(None)
    }
}

/// Job changes as a backend announces them ([`JobStore::changes`]): hints
/// to re-read a job, never its state, and possibly repeated.
pub trait ChangeFeed: Send {
    /// A job whose row changed (was created, updated or deleted), waiting
    /// at most `timeout`: `Ok(None)` when none did. An error means the feed
    /// is gone (its connection broke): open another.
    fn next(&mut self, timeout: Duration) -> Result<Option<Change>, StoreError>;
}

/// One announced change of a job.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Change {
    /// The job's row changed.
    Job(String),
    /// The job is queued after the change (submitted or requeued): a
    /// worker with a free slot may claim it. Announced besides its `Job`.
    Queued(String),
}

impl Change {
    pub fn id(&self) -> &str {
        match self {
            Change::Job(id) | Change::Queued(id) => id,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every `migrations/<backend>/*.sql` is embedded, numbered 1, 2, … in
    /// file order; and both backends are at the same version (the one
    /// contract, two spellings).
    #[test]
    fn migrations_match_the_files_in_the_repo() {
        for (backend, migrations) in [
            ("sqlite", SQLITE_MIGRATIONS),
            ("postgres", POSTGRES_MIGRATIONS),
        ] {
            let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("migrations")
                .join(backend);
            let mut files: Vec<String> = std::fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .filter(|n| n.ends_with(".sql"))
                .collect();
            files.sort();
            let names: Vec<String> = migrations
                .iter()
                .map(|m| format!("{}.sql", m.name))
                .collect();
            assert_eq!(
                files, names,
                "every migrations/{backend}/*.sql must be listed in its MIGRATIONS"
            );
            for (i, m) in migrations.iter().enumerate() {
                assert_eq!(m.version, i as i64 + 1);
                assert!(m.name.starts_with(&format!("{:04}_", m.version)));
            }
        }
        let names = |ms: &[Migration]| ms.iter().map(|m| m.name).collect::<Vec<_>>();
        assert_eq!(names(SQLITE_MIGRATIONS), names(POSTGRES_MIGRATIONS));
    }

    #[test]
    fn error_chains_are_one_line_with_every_cause() {
        #[derive(Debug, thiserror::Error)]
        #[error("db error")]
        struct Outer(#[source] Inner);
        #[derive(Debug, thiserror::Error)]
        #[error("ERROR: duplicate key\nDETAIL: Key (k)=(v) already exists.")]
        struct Inner;
        assert_eq!(
            error_chain(&Outer(Inner)),
            "db error: ERROR: duplicate key; DETAIL: Key (k)=(v) already exists."
        );
    }

    #[test]
    fn store_specs() {
        assert_eq!(
            "sqlite:runs/q.db".parse::<StoreSpec>(),
            Ok(StoreSpec::Sqlite("runs/q.db".into()))
        );
        assert_eq!(
            "postgres://a:b@h/d".parse::<StoreSpec>(),
            Ok(StoreSpec::Postgres("postgres://a:b@h/d".into()))
        );
        assert!("postgresql://h/d".parse::<StoreSpec>().is_ok());
        for bad in ["", "sqlite:", "runs/q.db", "mysql://a:b@h/d", "http://x"] {
            let err = bad.parse::<StoreSpec>().unwrap_err();
            assert!(err.contains("sqlite:PATH"), "{bad}: {err}");
        }
        let err = "mysql://a:hunter2@h/d".parse::<StoreSpec>().unwrap_err();
        assert!(!err.contains("hunter2"), "{err}");
        assert_eq!(
            StoreSpec::Postgres("postgres://a:hunter2@h/d".into()).to_string(),
            "postgres://a:***@h/d"
        );
    }
}
