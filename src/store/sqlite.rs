//! [`JobStore`] on an embedded SQLite database, `<data>/quadtune.db`.
//!
//! Durability: WAL journal with `synchronous=FULL`, so a commit is on disk
//! (the WAL is fsynced) before the call returns and the service acknowledges
//! it. `NORMAL`, SQLite's usual WAL pairing, could lose the last commits on a
//! power cut, which the service promises not to do.
//!
//! Two connections: every write goes through the writer (so writes are
//! serialised here rather than through `SQLITE_BUSY` retries), and reads use a
//! separate reader, which in WAL mode never waits for a writer's fsync. That
//! keeps `GET /v1/jobs/{id}` fast while job threads commit progress.
//!
//! Migrations are the SQL files of `migrations/sqlite/`, embedded at compile time and
//! applied in version order, each in its own transaction together with its
//! row in `schema_version`. A database from a newer quadtune is refused rather
//! than half-understood.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use rusqlite::{Connection, OptionalExtension, Row, TransactionBehavior, params};

use super::{
    ATTEMPTS_REASON, CancelOutcome, Created, DeleteOutcome, Finish, FinishedJob, JobPage,
    JobProgress, JobRecord, JobStatus, JobStore, Lease, ListQuery, Migration, NewCheckpoint,
    NewJob, Recovery, RunFile, RunFiles, StoreError, StoredCheckpoint, WorkerInfo, WorkerSeen,
    duration_ms, now_ms,
};

/// A running job's lease has run out (a job from before leases has none).
const EXPIRED: &str = "(lease_until IS NULL OR lease_until <= ?1)";

/// Every SQLite migration, in the order they apply.
pub const SQLITE_MIGRATIONS: &[Migration] = &[
    Migration {
        version: 1,
        name: "0001_jobs",
        sql: include_str!("../../migrations/sqlite/0001_jobs.sql"),
    },
    Migration {
        version: 2,
        name: "0002_leases",
        sql: include_str!("../../migrations/sqlite/0002_leases.sql"),
    },
    Migration {
        version: 3,
        name: "0003_checkpoints",
        sql: include_str!("../../migrations/sqlite/0003_checkpoints.sql"),
    },
    Migration {
        version: 4,
        name: "0004_run_files",
        sql: include_str!("../../migrations/sqlite/0004_run_files.sql"),
    },
    Migration {
        version: 5,
        name: "0005_notify",
        sql: include_str!("../../migrations/sqlite/0005_notify.sql"),
    },
    Migration {
        version: 6,
        name: "0006_finished_checkpoints",
        sql: include_str!("../../migrations/sqlite/0006_finished_checkpoints.sql"),
    },
    Migration {
        version: 7,
        name: "0007_attempt_base",
        sql: include_str!("../../migrations/sqlite/0007_attempt_base.sql"),
    },
];

const COLUMNS: &str = "seq, id, idempotency_key, request, status, created_at, started_at, \
     finished_at, updated_at, attempt, evaluations, budget, best_cost, cancel_requested, error, \
     worker, lease_until, attempt_base_evaluations";

/// The SQLite job store. See the module docs.
pub struct SqliteStore {
    path: PathBuf,
    writer: Mutex<Connection>,
    reader: Mutex<Connection>,
}

impl std::fmt::Debug for SqliteStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SqliteStore")
            .field("path", &self.path)
            .finish()
    }
}

/// Locks a connection; a panic elsewhere while holding it does not make the
/// store unusable (SQLite itself rolled back whatever was half done).
fn lock(m: &Mutex<Connection>) -> MutexGuard<'_, Connection> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// How long a statement waits for another connection's lock.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

fn configure(conn: &Connection) -> Result<(), StoreError> {
    conn.busy_timeout(BUSY_TIMEOUT)?;
    let mode = journal_mode_wal(conn)?;
    if !mode.eq_ignore_ascii_case("wal") {
        return Err(StoreError::NotWal(mode));
    }
    conn.pragma_update(None, "synchronous", "FULL")?;
    conn.pragma_update(None, "foreign_keys", "ON")?;
    Ok(())
}

/// Switches the database to WAL and returns the journal mode it is in.
/// SQLite answers this pragma `SQLITE_BUSY` at once, without calling the
/// busy handler, while another connection that opens the same new file
/// holds its lock (one open in twenty of six at once failed so), so the
/// wait the busy timeout gives every other statement is done here by hand.
fn journal_mode_wal(conn: &Connection) -> Result<String, StoreError> {
    let deadline = std::time::Instant::now() + BUSY_TIMEOUT;
    let mut pause = Duration::from_millis(1);
    loop {
        match conn.query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0)) {
            Err(rusqlite::Error::SqliteFailure(e, _))
                if e.code == rusqlite::ErrorCode::DatabaseBusy
                    && std::time::Instant::now() < deadline =>
            {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(50));
            }
            other => return Ok(other?),
        }
    }
}

/// Applies the missing migrations, one transaction each. Each reads the
/// schema's version under the write lock (`BEGIN IMMEDIATE`) before it
/// applies anything, so processes that open one new database at the same
/// moment (a `serve` and its `worker`s started together) apply each
/// migration once between them; reading the version outside the lock let
/// two of them apply the same one, and the second failed on "table jobs
/// already exists".
fn migrate(conn: &mut Connection) -> Result<(), StoreError> {
    let latest = SQLITE_MIGRATIONS.last().map_or(0, |m| m.version);
    loop {
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        tx.execute_batch(
            "CREATE TABLE IF NOT EXISTS schema_version (
                 version    INTEGER PRIMARY KEY,
                 name       TEXT    NOT NULL,
                 applied_at INTEGER NOT NULL
             )",
        )?;
        let current: i64 = tx.query_row(
            "SELECT COALESCE(MAX(version), 0) FROM schema_version",
            [],
            |r| r.get(0),
        )?;
        if current > latest {
            return Err(StoreError::SchemaTooNew {
                found: current,
                supported: latest,
            });
        }
        let Some(m) = SQLITE_MIGRATIONS.iter().find(|m| m.version > current) else {
            tx.commit()?;
            return Ok(());
        };
        tx.execute_batch(m.sql)?;
        tx.execute(
            "INSERT INTO schema_version (version, name, applied_at) VALUES (?1, ?2, ?3)",
            params![m.version, m.name, now_ms()],
        )?;
        tx.commit()?;
    }
}

fn row_to_job(row: &Row<'_>) -> rusqlite::Result<JobRecord> {
    let id: String = row.get(1)?;
    let request_text: String = row.get(3)?;
    let request = serde_json::from_str(&request_text).map_err(|e| {
        rusqlite::Error::FromSqlConversionFailure(3, rusqlite::types::Type::Text, Box::new(e))
    })?;
    let status_text: String = row.get(4)?;
    let status = JobStatus::parse(&status_text).ok_or_else(|| {
        rusqlite::Error::FromSqlConversionFailure(
            4,
            rusqlite::types::Type::Text,
            format!("unknown job status {status_text:?}").into(),
        )
    })?;
    let attempt: i64 = row.get(9)?;
    let evaluations: i64 = row.get(10)?;
    let budget: i64 = row.get(11)?;
    let cancel_requested: i64 = row.get(13)?;
    let attempt_base: i64 = row.get(17)?;
    Ok(JobRecord {
        seq: row.get(0)?,
        id,
        idempotency_key: row.get(2)?,
        request,
        status,
        created_at_ms: row.get(5)?,
        started_at_ms: row.get(6)?,
        finished_at_ms: row.get(7)?,
        updated_at_ms: row.get(8)?,
        attempt: attempt.clamp(0, u32::MAX as i64) as u32,
        evaluations: evaluations.max(0) as u64,
        attempt_base_evaluations: attempt_base.max(0) as u64,
        budget: budget.max(0) as u64,
        best_cost: row.get(12)?,
        cancel_requested: cancel_requested != 0,
        error: row.get(14)?,
        worker: row.get(15)?,
        lease_until_ms: row.get(16)?,
    })
}

fn to_i64(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

fn get_job(conn: &Connection, id: &str) -> Result<Option<JobRecord>, StoreError> {
    Ok(conn
        .query_row(
            &format!("SELECT {COLUMNS} FROM jobs WHERE id = ?1"),
            [id],
            row_to_job,
        )
        .optional()?)
}

/// The `requeue` update, shared by [`JobStore::requeue`] and startup recovery.
const REQUEUE_SQL: &str = "UPDATE jobs SET
        status = CASE WHEN cancel_requested THEN 'cancelled' ELSE 'queued' END,
        finished_at = CASE WHEN cancel_requested THEN ?1 ELSE NULL END,
        started_at = CASE WHEN cancel_requested THEN started_at ELSE NULL END,
        evaluations = CASE WHEN cancel_requested THEN evaluations ELSE 0 END,
        attempt_base_evaluations =
            CASE WHEN cancel_requested THEN attempt_base_evaluations ELSE 0 END,
        best_cost = CASE WHEN cancel_requested THEN best_cost ELSE NULL END,
        worker = CASE WHEN cancel_requested THEN worker ELSE NULL END,
        lease_until = NULL,
        updated_at = ?1";

impl SqliteStore {
    /// Opens (creating if needed) `<data_dir>/quadtune.db` and migrates it.
    /// The directory is made 0700 and the database 0600 (see
    /// [`Self::open_file`]).
    pub fn open(data_dir: &Path) -> Result<Self, StoreError> {
        super::private_dir(data_dir).map_err(|error| StoreError::DataDir {
            path: data_dir.to_owned(),
            error,
        })?;
        Self::open_file(&data_dir.join("quadtune.db"))
    }

    /// Opens (creating if needed) the database file `path` and migrates it.
    /// The file is created 0600 (an existing one is tightened to that)
    /// before SQLite opens it: SQLite gives its WAL and shared-memory files
    /// the database file's permissions.
    pub fn open_file(path: &Path) -> Result<Self, StoreError> {
        let private = |p: &Path| {
            super::private_file(p).map_err(|error| StoreError::DataDir {
                path: p.to_owned(),
                error,
            })
        };
        private(path)?;
        for suffix in ["-wal", "-shm"] {
            let mut side = path.as_os_str().to_owned();
            side.push(suffix);
            let side = std::path::PathBuf::from(side);
            if side.exists() {
                private(&side)?;
            }
        }
        let mut writer = Connection::open(path)?;
        configure(&writer)?;
        migrate(&mut writer)?;
        let reader = Connection::open(path)?;
        configure(&reader)?;
        reader.pragma_update(None, "query_only", "ON")?;
        Ok(Self {
            path: path.to_owned(),
            writer: Mutex::new(writer),
            reader: Mutex::new(reader),
        })
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The schema version the database is at.
    pub fn schema_version(&self) -> Result<i64, StoreError> {
        Ok(lock(&self.reader).query_row(
            "SELECT COALESCE(MAX(version), 0) FROM schema_version",
            [],
            |r| r.get(0),
        )?)
    }
}

impl JobStore for SqliteStore {
    fn create(&self, job: NewJob, queue_limit: Option<u64>) -> Result<Created, StoreError> {
        let mut conn = lock(&self.writer);
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        if let Some(key) = &job.idempotency_key {
            let existing = tx
                .query_row(
                    &format!("SELECT {COLUMNS} FROM jobs WHERE idempotency_key = ?1"),
                    [key],
                    row_to_job,
                )
                .optional()?;
            if let Some(existing) = existing {
                return Ok(Created::Existing(existing));
            }
        }
        if let Some(limit) = queue_limit {
            let queued: i64 = tx.query_row(
                "SELECT COUNT(*) FROM jobs WHERE status = 'queued'",
                [],
                |r| r.get(0),
            )?;
            let queued = queued.max(0) as u64;
            if queued >= limit {
                return Ok(Created::QueueFull { queued });
            }
        }
        let now = now_ms();
        tx.execute(
            "INSERT INTO jobs (id, idempotency_key, request, status, created_at, updated_at, budget)
             VALUES (?1, ?2, ?3, 'queued', ?4, ?4, ?5)",
            params![
                job.id,
                job.idempotency_key,
                job.request.to_string(),
                now,
                to_i64(job.budget)
            ],
        )?;
        let created = tx.query_row(
            &format!("SELECT {COLUMNS} FROM jobs WHERE id = ?1"),
            [&job.id],
            row_to_job,
        )?;
        tx.commit()?;
        Ok(Created::New(created))
    }

    fn get(&self, id: &str) -> Result<Option<JobRecord>, StoreError> {
        get_job(&lock(&self.reader), id)
    }

    fn list(&self, query: &ListQuery) -> Result<JobPage, StoreError> {
        let conn = lock(&self.reader);
        let limit = query.limit.max(1);
        let mut stmt = conn.prepare_cached(&format!(
            "SELECT {COLUMNS} FROM jobs
             WHERE (?1 IS NULL OR status = ?1) AND (?2 IS NULL OR seq < ?2)
             ORDER BY seq DESC LIMIT ?3"
        ))?;
        let mut jobs = stmt
            .query_map(
                params![
                    query.status.map(JobStatus::as_str),
                    query.before_seq,
                    i64::from(limit) + 1
                ],
                row_to_job,
            )?
            .collect::<Result<Vec<_>, _>>()?;
        let next_cursor = if jobs.len() > limit as usize {
            jobs.truncate(limit as usize);
            jobs.last().map(|j| j.seq)
        } else {
            None
        };
        Ok(JobPage { jobs, next_cursor })
    }

    fn claim_next(&self, worker: &str, lease: Duration) -> Result<Option<JobRecord>, StoreError> {
        let conn = lock(&self.writer);
        let now = now_ms();
        Ok(conn
            .query_row(
                &format!(
                    "UPDATE jobs SET status = 'running', started_at = ?1, updated_at = ?1,
                         attempt = attempt + 1, evaluations = 0, best_cost = NULL,
                         attempt_base_evaluations = 0,
                         finished_at = NULL, error = NULL, worker = ?2, lease_until = ?3
                     WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1)
                     RETURNING {COLUMNS}"
                ),
                params![now, worker, now.saturating_add(duration_ms(lease))],
                row_to_job,
            )
            .optional()?)
    }

    fn heartbeat(
        &self,
        id: &str,
        attempt: u32,
        worker: &str,
        lease: Duration,
    ) -> Result<Lease, StoreError> {
        let mut conn = lock(&self.writer);
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let now = now_ms();
        let cancel: Option<i64> = tx
            .query_row(
                "UPDATE jobs SET lease_until = ?1
                 WHERE id = ?2 AND attempt = ?3 AND worker = ?4 AND status = 'running'
                 RETURNING cancel_requested",
                params![now.saturating_add(duration_ms(lease)), id, attempt, worker],
                |r| r.get(0),
            )
            .optional()?;
        tx.execute(
            "UPDATE workers SET last_seen = ?1 WHERE id = ?2",
            params![now, worker],
        )?;
        tx.commit()?;
        Ok(match cancel {
            None => Lease::Lost,
            Some(0) => Lease::Held,
            Some(_) => Lease::CancelRequested,
        })
    }

    fn update_progress(
        &self,
        id: &str,
        attempt: u32,
        progress: JobProgress,
    ) -> Result<bool, StoreError> {
        let conn = lock(&self.writer);
        let n = conn.execute(
            "UPDATE jobs SET evaluations = ?1, budget = ?2, best_cost = ?3, updated_at = ?4,
                 attempt_base_evaluations = ?7
             WHERE id = ?5 AND attempt = ?6 AND status = 'running'",
            params![
                to_i64(progress.evaluations),
                to_i64(progress.budget),
                progress.best_cost,
                now_ms(),
                id,
                attempt,
                to_i64(progress.attempt_base_evaluations)
            ],
        )?;
        Ok(n == 1)
    }

    fn finish_with_files(
        &self,
        id: &str,
        attempt: u32,
        finish: Finish,
        progress: Option<JobProgress>,
        files: &[RunFile],
    ) -> Result<bool, StoreError> {
        let (status, error, final_cost) = finish.parts();
        let mut conn = lock(&self.writer);
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let now = now_ms();
        let n = tx.execute(
            "UPDATE jobs SET status = ?1, error = ?2, finished_at = ?3, updated_at = ?3,
                 lease_until = NULL,
                 evaluations = COALESCE(?4, evaluations),
                 budget = COALESCE(?5, budget),
                 best_cost = COALESCE(?6, ?7, best_cost),
                 attempt_base_evaluations = COALESCE(?10, attempt_base_evaluations)
             WHERE id = ?8 AND attempt = ?9 AND status = 'running'",
            params![
                status.as_str(),
                error,
                now,
                progress.map(|p| to_i64(p.evaluations)),
                progress.map(|p| to_i64(p.budget)),
                final_cost,
                progress.and_then(|p| p.best_cost),
                id,
                attempt,
                progress.map(|p| to_i64(p.attempt_base_evaluations))
            ],
        )?;
        if n != 1 {
            return Ok(false);
        }
        tx.execute("DELETE FROM run_files WHERE job_id = ?1", params![id])?;
        {
            let mut insert = tx.prepare_cached(
                "INSERT INTO run_files (job_id, name, attempt, body) VALUES (?1, ?2, ?3, ?4)",
            )?;
            for file in files {
                insert.execute(params![id, file.name, attempt, file.body])?;
            }
        }
        tx.commit()?;
        Ok(true)
    }

    fn run_files(&self, id: &str) -> Result<Option<RunFiles>, StoreError> {
        let conn = lock(&self.reader);
        let mut stmt = conn.prepare_cached(
            "SELECT name, attempt, body FROM run_files WHERE job_id = ?1 ORDER BY name",
        )?;
        let rows: Vec<(String, u32, Vec<u8>)> = stmt
            .query_map(params![id], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?
            .collect::<Result<_, _>>()?;
        Ok(super::run_files_from(rows))
    }

    fn requeue(&self, id: &str, attempt: u32) -> Result<Option<JobStatus>, StoreError> {
        let conn = lock(&self.writer);
        let status: Option<String> = conn
            .query_row(
                &format!(
                    "{REQUEUE_SQL} WHERE id = ?2 AND attempt = ?3 AND status = 'running'
                     RETURNING status"
                ),
                params![now_ms(), id, attempt],
                |r| r.get(0),
            )
            .optional()?;
        Ok(status.and_then(|s| JobStatus::parse(&s)))
    }

    fn reclaim_expired(&self, max_attempts: u32) -> Result<Recovery, StoreError> {
        let mut conn = lock(&self.writer);
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let now = now_ms();
        // First the jobs that used their last attempt (a cancel requested
        // still wins: it becomes cancelled below).
        let failed: Vec<(i64, String)> = {
            let mut stmt = tx.prepare(&format!(
                "UPDATE jobs SET status = 'failed', finished_at = ?1, updated_at = ?1,
                     lease_until = NULL,
                     error = 'stopped after ' || attempt || ' attempts: ' || {ATTEMPTS_REASON}
                 WHERE status = 'running' AND {EXPIRED} AND NOT cancel_requested
                     AND attempt >= ?2
                 RETURNING seq, id"
            ))?;
            stmt.query_map(params![now, max_attempts], |r| Ok((r.get(0)?, r.get(1)?)))?
                .collect::<Result<_, _>>()?
        };
        let rows: Vec<(i64, String, String)> = {
            let mut stmt = tx.prepare(&format!(
                "{REQUEUE_SQL} WHERE status = 'running' AND {EXPIRED} RETURNING seq, id, status"
            ))?;
            stmt.query_map([now], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?
                .collect::<Result<_, _>>()?
        };
        tx.commit()?;
        Ok(Recovery::from_rows(failed, rows))
    }

    fn register_worker(&self, worker: &WorkerInfo) -> Result<(), StoreError> {
        let conn = lock(&self.writer);
        conn.execute(
            "INSERT INTO workers (id, host, pid, started_at, last_seen) VALUES (?1, ?2, ?3, ?4, ?4)
             ON CONFLICT (id) DO UPDATE SET last_seen = excluded.last_seen",
            params![worker.id, worker.host, worker.pid, now_ms()],
        )?;
        Ok(())
    }

    fn workers(&self) -> Result<Vec<WorkerSeen>, StoreError> {
        let conn = lock(&self.reader);
        let mut stmt = conn.prepare_cached(
            "SELECT id, host, pid, started_at, last_seen FROM workers ORDER BY started_at, id",
        )?;
        let rows = stmt
            .query_map([], |r| {
                let pid: i64 = r.get(2)?;
                Ok(WorkerSeen {
                    worker: WorkerInfo {
                        id: r.get(0)?,
                        host: r.get(1)?,
                        pid: pid.clamp(0, u32::MAX as i64) as u32,
                    },
                    started_at_ms: r.get(3)?,
                    last_seen_ms: r.get(4)?,
                })
            })?
            .collect::<Result<_, _>>()?;
        Ok(rows)
    }

    fn release_worker(&self, worker: &str) -> Result<(), StoreError> {
        let mut conn = lock(&self.writer);
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        tx.execute(
            "UPDATE jobs SET lease_until = 0 WHERE status = 'running' AND worker = ?1",
            [worker],
        )?;
        tx.execute("DELETE FROM workers WHERE id = ?1", [worker])?;
        tx.commit()?;
        Ok(())
    }

    fn workers_alive(&self, within: Duration) -> Result<u64, StoreError> {
        let n: i64 = lock(&self.reader).query_row(
            "SELECT COUNT(*) FROM workers WHERE last_seen >= ?1",
            [now_ms().saturating_sub(duration_ms(within))],
            |r| r.get(0),
        )?;
        Ok(n.max(0) as u64)
    }

    fn cancel(&self, id: &str) -> Result<CancelOutcome, StoreError> {
        let mut conn = lock(&self.writer);
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let Some(job) = get_job(&tx, id)? else {
            return Ok(CancelOutcome::NotFound);
        };
        let now = now_ms();
        let outcome = match job.status {
            JobStatus::Queued => {
                tx.execute(
                    "UPDATE jobs SET status = 'cancelled', cancel_requested = 1,
                         finished_at = ?1, updated_at = ?1
                     WHERE id = ?2",
                    params![now, id],
                )?;
                CancelOutcome::Cancelled
            }
            JobStatus::Running => {
                tx.execute(
                    "UPDATE jobs SET cancel_requested = 1, updated_at = ?1 WHERE id = ?2",
                    params![now, id],
                )?;
                CancelOutcome::Requested
            }
            _ => return Ok(CancelOutcome::AlreadyFinished(job)),
        };
        let job = get_job(&tx, id)?.ok_or(rusqlite::Error::QueryReturnedNoRows)?;
        tx.commit()?;
        Ok(outcome(job))
    }

    fn save_checkpoint(
        &self,
        id: &str,
        attempt: u32,
        checkpoint: &NewCheckpoint<'_>,
    ) -> Result<bool, StoreError> {
        let mut conn = lock(&self.writer);
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let current = tx
            .query_row(
                "SELECT 1 FROM jobs WHERE id = ?1 AND attempt = ?2 AND status = 'running'",
                params![id, attempt],
                |_| Ok(()),
            )
            .optional()?
            .is_some();
        if !current {
            return Ok(false);
        }
        let first = checkpoint
            .rows
            .first()
            .map_or(checkpoint.evaluations, |r| r.0);
        tx.execute(
            "DELETE FROM job_history WHERE job_id = ?1 AND idx >= ?2",
            params![id, to_i64(first)],
        )?;
        {
            let mut insert = tx
                .prepare_cached("INSERT INTO job_history (job_id, idx, row) VALUES (?1, ?2, ?3)")?;
            for (idx, row) in checkpoint.rows {
                insert.execute(params![id, to_i64(*idx), row])?;
            }
        }
        tx.execute(
            "INSERT INTO job_checkpoints (job_id, attempt, format, evaluations, state, updated_at)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6)
             ON CONFLICT (job_id) DO UPDATE SET attempt = excluded.attempt,
                 format = excluded.format, evaluations = excluded.evaluations,
                 state = excluded.state, updated_at = excluded.updated_at",
            params![
                id,
                attempt,
                checkpoint.format,
                to_i64(checkpoint.evaluations),
                checkpoint.state,
                now_ms()
            ],
        )?;
        tx.commit()?;
        Ok(true)
    }

    fn load_checkpoint(&self, id: &str) -> Result<Option<StoredCheckpoint>, StoreError> {
        let mut conn = lock(&self.reader);
        // One read transaction: the checkpoint and its rows of one commit.
        let tx = conn.transaction()?;
        let Some((attempt, format, evaluations, state)) = tx
            .query_row(
                "SELECT attempt, format, evaluations, state FROM job_checkpoints WHERE job_id = ?1",
                params![id],
                |r| {
                    Ok((
                        r.get::<_, u32>(0)?,
                        r.get::<_, u32>(1)?,
                        r.get::<_, i64>(2)?,
                        r.get::<_, String>(3)?,
                    ))
                },
            )
            .optional()?
        else {
            return Ok(None);
        };
        let history = {
            let mut stmt = tx.prepare_cached(
                "SELECT row FROM job_history WHERE job_id = ?1 AND idx < ?2 ORDER BY idx",
            )?;
            stmt.query_map(params![id, evaluations], |r| r.get::<_, String>(0))?
                .collect::<Result<Vec<_>, _>>()?
        };
        tx.commit()?;
        Ok(Some(StoredCheckpoint {
            attempt,
            format,
            evaluations: evaluations.max(0) as u64,
            state,
            history,
        }))
    }

    fn checkpointed_rows(
        &self,
        id: &str,
        from: u64,
        limit: usize,
    ) -> Result<Vec<(u64, String)>, StoreError> {
        let conn = lock(&self.reader);
        let mut stmt = conn.prepare_cached(
            "SELECT h.idx, h.row FROM job_history h \
             JOIN job_checkpoints c ON c.job_id = h.job_id \
             WHERE h.job_id = ?1 AND h.idx >= ?2 AND h.idx < c.evaluations \
             ORDER BY h.idx LIMIT ?3",
        )?;
        let rows = stmt
            .query_map(params![id, to_i64(from), to_i64(limit as u64)], |r| {
                Ok((r.get::<_, i64>(0)?.max(0) as u64, r.get::<_, String>(1)?))
            })?
            .collect::<Result<Vec<_>, _>>()?;
        Ok(rows)
    }

    fn delete(&self, id: &str) -> Result<DeleteOutcome, StoreError> {
        let mut conn = lock(&self.writer);
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let Some(job) = get_job(&tx, id)? else {
            return Ok(DeleteOutcome::NotFound);
        };
        if !job.status.is_terminal() {
            return Ok(DeleteOutcome::NotFinished(job));
        }
        tx.execute("DELETE FROM jobs WHERE id = ?1", params![id])?;
        tx.execute("DELETE FROM job_checkpoints WHERE job_id = ?1", params![id])?;
        tx.execute("DELETE FROM job_history WHERE job_id = ?1", params![id])?;
        tx.commit()?;
        Ok(DeleteOutcome::Deleted(job))
    }

    fn finished(&self) -> Result<Vec<FinishedJob>, StoreError> {
        let conn = lock(&self.reader);
        let mut stmt = conn.prepare_cached(
            "SELECT id, COALESCE(finished_at, updated_at) AS f FROM jobs
             WHERE status IN ('succeeded', 'failed', 'cancelled')
             ORDER BY f, seq",
        )?;
        let rows = stmt
            .query_map([], |r| {
                Ok(FinishedJob {
                    id: r.get(0)?,
                    finished_at: r.get(1)?,
                })
            })?
            .collect::<Result<_, _>>()?;
        Ok(rows)
    }

    fn counts(&self) -> Result<Vec<(JobStatus, u64)>, StoreError> {
        let conn = lock(&self.reader);
        let mut stmt = conn.prepare_cached("SELECT status, COUNT(*) FROM jobs GROUP BY status")?;
        let found: Vec<(String, i64)> = stmt
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?
            .collect::<Result<_, _>>()?;
        Ok(super::counts_from(&found))
    }

    fn ping(&self) -> Result<(), StoreError> {
        lock(&self.reader).query_row("SELECT 1", [], |r| r.get::<_, i64>(0))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn new_job(id: &str, key: Option<&str>) -> NewJob {
        NewJob {
            id: id.to_owned(),
            idempotency_key: key.map(str::to_owned),
            request: serde_json::json!({"objective_name": id}),
            budget: 100,
        }
    }

    fn open() -> (tempfile::TempDir, SqliteStore) {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(dir.path()).unwrap();
        (dir, store)
    }

    #[test]
    fn opens_in_wal_full_and_reopens_at_the_same_version() {
        let (dir, store) = open();
        let conn = lock(&store.writer);
        let mode: String = conn
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .unwrap();
        let sync: i64 = conn
            .query_row("PRAGMA synchronous", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
        assert_eq!(sync, 2, "synchronous=FULL");
        drop(conn);
        assert_eq!(
            store.schema_version().unwrap(),
            SQLITE_MIGRATIONS.len() as i64
        );
        drop(store);
        let again = SqliteStore::open(dir.path()).unwrap();
        assert_eq!(
            again.schema_version().unwrap(),
            SQLITE_MIGRATIONS.len() as i64
        );
    }

    #[cfg(unix)]
    #[test]
    fn the_directory_the_database_and_its_wal_are_private() {
        use std::os::unix::fs::PermissionsExt as _;
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        let root = tempfile::tempdir().unwrap();
        let data = root.path().join("data");
        let store = SqliteStore::open(&data).unwrap();
        store.create(new_job("a", None), None).unwrap();
        assert_eq!(mode(&data), 0o700);
        assert_eq!(mode(&data.join("quadtune.db")), 0o600);
        assert_eq!(mode(&data.join("quadtune.db-wal")), 0o600);
        assert_eq!(mode(&data.join("quadtune.db-shm")), 0o600);
        drop(store);
        // A data directory made by an older version is tightened.
        std::fs::set_permissions(&data, std::fs::Permissions::from_mode(0o755)).unwrap();
        let db = data.join("quadtune.db");
        std::fs::set_permissions(&db, std::fs::Permissions::from_mode(0o644)).unwrap();
        let _store = SqliteStore::open(&data).unwrap();
        assert_eq!(mode(&data), 0o700);
        assert_eq!(mode(&db), 0o600);
    }
}
