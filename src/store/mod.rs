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
//! HTTP layer, and a blocking client is what both SQLite and a future
//! PostgreSQL backend (the `postgres` crate) offer. Small, because a second
//! backend for workers on several machines must implement it all: the
//! operations are exactly the queue's state machine
//!
//! ```text
//! create ──▶ queued ──claim_next──▶ running ──finish──▶ succeeded | failed | cancelled
//!              ▲  │                   │
//!              │  └──cancel──▶ cancelled
//!              └──requeue / requeue_running (shutdown, restart)
//! ```
//!
//! Claims are fenced by `attempt`: `claim_next` increments it, and
//! `update_progress`, `finish` and `requeue` only apply to the row while it is
//! still `running` under the attempt the caller claimed. A worker that lost its
//! claim (a restart requeued its job while it was frozen, say) cannot overwrite
//! the newer run's state. With several machines this is the lease a
//! PostgreSQL backend would check too.

mod sqlite;

use std::path::Path;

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

pub(crate) use sqlite::now_ms;
pub use sqlite::{MIGRATIONS, Migration, SqliteStore};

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
    pub budget: u64,
    pub best_cost: Option<f64>,
    /// A cancel was asked for while the job ran; it becomes `cancelled` when
    /// its worker stops (or at the next start, if the process died first).
    pub cancel_requested: bool,
    pub error: Option<String>,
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
}

/// How a running job ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Finish {
    Succeeded { best_cost: f64 },
    Failed { error: String },
    Cancelled,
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

/// What [`JobStore::requeue_running`] did at startup.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recovery {
    /// Jobs that were running and are queued again, in submission order.
    pub requeued: Vec<String>,
    /// Jobs that were running with a cancel requested: now cancelled.
    pub cancelled: Vec<String>,
    /// Jobs interrupted on their last allowed attempt: now failed, saying so.
    pub failed: Vec<String>,
}

/// Errors of a store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Sqlite(#[from] rusqlite::Error),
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
    /// resetting its progress) and return it.
    fn claim_next(&self) -> Result<Option<JobRecord>, StoreError>;
    /// Record progress; false when the claim `attempt` is no longer current.
    fn update_progress(
        &self,
        id: &str,
        attempt: u32,
        progress: JobProgress,
    ) -> Result<bool, StoreError>;
    /// End a running job (with its last progress, if any); false when the
    /// claim `attempt` is no longer current.
    fn finish(
        &self,
        id: &str,
        attempt: u32,
        finish: Finish,
        progress: Option<JobProgress>,
    ) -> Result<bool, StoreError>;
    /// Put a running job back in the queue, at its original place (it keeps its
    /// `seq`); a job with a cancel requested becomes cancelled instead. Returns
    /// the new status, or `None` when the claim `attempt` is no longer current.
    fn requeue(&self, id: &str, attempt: u32) -> Result<Option<JobStatus>, StoreError>;
    /// At startup: [`Self::requeue`] every job left running by a previous
    /// process, except one already claimed `max_attempts` times: that one
    /// fails with the reason, so that a job which crashes (or is killed) on
    /// every run cannot hold the queue forever. (Until runs resume from a
    /// checkpoint, every attempt starts from the first evaluation.)
    fn requeue_running(&self, max_attempts: u32) -> Result<Recovery, StoreError>;
    fn cancel(&self, id: &str) -> Result<CancelOutcome, StoreError>;
    /// Number of jobs in each status (every status present, zeros included).
    fn counts(&self) -> Result<Vec<(JobStatus, u64)>, StoreError>;
    /// Cheap liveness check of the backend.
    fn ping(&self) -> Result<(), StoreError>;
}
