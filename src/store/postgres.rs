//! [`JobStore`] on PostgreSQL, for API nodes and workers on several machines
//! sharing one queue.
//!
//! The driver is the synchronous `postgres` crate (the blocking wrapper of
//! `tokio-postgres`): the trait is synchronous and its callers are blocking
//! threads, so an async driver (sqlx) would only add a runtime hop per call.
//! Connections come from an `r2d2` pool, so job threads and HTTP handlers do
//! not queue behind one connection. No TLS: the server is expected on
//! loopback or a trusted LAN (the README says so).
//!
//! Times are Unix milliseconds as in SQLite, but taken from the database's
//! clock (`now()`, the transaction's start), not the caller's: nodes on
//! several machines then agree on one clock, which leases will rely on.
//!
//! Concurrency: claims take the oldest queued row with
//! `FOR UPDATE SKIP LOCKED`, so concurrent claimers never wait for each
//! other and never get the same row; every other state change is a
//! conditional `UPDATE` (fenced by `attempt` and `status`) or a transaction
//! that locks the row first. Submissions take a transaction-scoped advisory
//! lock, so the queue limit and idempotency keys hold across API nodes.
//! Migrations run in one transaction under another advisory lock, so nodes
//! starting together migrate once.

use std::str::FromStr as _;
use std::time::Duration;

use postgres::NoTls;
use postgres::types::ToSql;
use r2d2_postgres::PostgresConnectionManager;

use super::{
    ATTEMPTS_REASON, CancelOutcome, Change, ChangeFeed, Created, DeleteOutcome, Finish,
    FinishedJob, JobPage, JobProgress, JobRecord, JobStatus, JobStore, Lease, ListQuery, Migration,
    NewCheckpoint, NewJob, Recovery, RunFile, RunFiles, StoreError, StoredCheckpoint, WorkerInfo,
    WorkerSeen, duration_ms,
};

/// Every PostgreSQL migration, in the order they apply.
pub const POSTGRES_MIGRATIONS: &[Migration] = &[
    Migration {
        version: 1,
        name: "0001_jobs",
        sql: include_str!("../../migrations/postgres/0001_jobs.sql"),
    },
    Migration {
        version: 2,
        name: "0002_leases",
        sql: include_str!("../../migrations/postgres/0002_leases.sql"),
    },
    Migration {
        version: 3,
        name: "0003_checkpoints",
        sql: include_str!("../../migrations/postgres/0003_checkpoints.sql"),
    },
    Migration {
        version: 4,
        name: "0004_run_files",
        sql: include_str!("../../migrations/postgres/0004_run_files.sql"),
    },
    Migration {
        version: 5,
        name: "0005_notify",
        sql: include_str!("../../migrations/postgres/0005_notify.sql"),
    },
    Migration {
        version: 6,
        name: "0006_finished_checkpoints",
        sql: include_str!("../../migrations/postgres/0006_finished_checkpoints.sql"),
    },
    Migration {
        version: 7,
        name: "0007_attempt_base",
        sql: include_str!("../../migrations/postgres/0007_attempt_base.sql"),
    },
];

/// The channels `migrations/postgres/0005_notify.sql` announces job changes
/// on: every change, and those that leave a job queued.
const CHANGES_CHANNEL: &str = "quadtune_jobs";
const QUEUE_CHANNEL: &str = "quadtune_queue";

const COLUMNS: &str = "seq, id, idempotency_key, request, status, created_at, started_at, \
     finished_at, updated_at, attempt, evaluations, budget, best_cost, cancel_requested, error, \
     worker, lease_until, attempt_base_evaluations";

/// A running job's lease has run out (a job from before leases has none).
const EXPIRED: &str =
    "(lease_until IS NULL OR lease_until <= (floor(extract(epoch FROM now()) * 1000))::bigint)";

/// The database clock in Unix milliseconds (truncated, as `now_ms` does).
const NOW_MS: &str = "(floor(extract(epoch FROM now()) * 1000))::bigint";

/// Advisory lock keys (any constant unlikely to clash with other users of
/// the database): one serialises migrations, one submissions.
const MIGRATION_LOCK: i64 = 0x7175_6164_0001;
const SUBMIT_LOCK: i64 = 0x7175_6164_0002;

/// Connections per store: a node's job threads and request handlers share
/// them; more would only hold server slots.
const POOL_SIZE: u32 = 8;
/// How long a call waits for a free connection (or to connect at all).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

type Pool = r2d2::Pool<PostgresConnectionManager<NoTls>>;

/// The PostgreSQL job store. See the module docs.
pub struct PostgresStore {
    pool: Pool,
    /// For connections of their own (the change feed's `LISTEN`).
    config: postgres::Config,
    /// The URL without its password, for messages.
    shown: String,
}

impl std::fmt::Debug for PostgresStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PostgresStore")
            .field("url", &self.shown)
            .finish()
    }
}

/// `url` with the password (if any) replaced by `***`, fit for a log line.
pub fn redact_url(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_owned();
    };
    let (authority, tail) = match rest.find(['/', '?']) {
        Some(i) => rest.split_at(i),
        None => (rest, ""),
    };
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _password)) => format!("{scheme}://{user}:***@{host}{tail}"),
            None => url.to_owned(),
        },
        None => url.to_owned(),
    }
}

fn to_i64(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

fn to_i32(v: u32) -> i32 {
    i32::try_from(v).unwrap_or(i32::MAX)
}

fn row_to_job(row: &postgres::Row) -> Result<JobRecord, StoreError> {
    let id: String = row.try_get(1)?;
    let request_text: String = row.try_get(3)?;
    let request = serde_json::from_str(&request_text).map_err(|source| StoreError::BadRequest {
        id: id.clone(),
        source,
    })?;
    let status_text: String = row.try_get(4)?;
    let status = JobStatus::parse(&status_text).ok_or_else(|| StoreError::BadStatus {
        id: id.clone(),
        status: status_text.clone(),
    })?;
    let attempt: i32 = row.try_get(9)?;
    let evaluations: i64 = row.try_get(10)?;
    let budget: i64 = row.try_get(11)?;
    let attempt_base: i64 = row.try_get(17)?;
    Ok(JobRecord {
        seq: row.try_get(0)?,
        id,
        idempotency_key: row.try_get(2)?,
        request,
        status,
        created_at_ms: row.try_get(5)?,
        started_at_ms: row.try_get(6)?,
        finished_at_ms: row.try_get(7)?,
        updated_at_ms: row.try_get(8)?,
        attempt: attempt.max(0) as u32,
        evaluations: evaluations.max(0) as u64,
        attempt_base_evaluations: attempt_base.max(0) as u64,
        budget: budget.max(0) as u64,
        best_cost: row.try_get(12)?,
        cancel_requested: row.try_get(13)?,
        error: row.try_get(14)?,
        worker: row.try_get(15)?,
        lease_until_ms: row.try_get(16)?,
    })
}

fn get_job(
    client: &mut impl postgres::GenericClient,
    id: &str,
    lock: bool,
) -> Result<Option<JobRecord>, StoreError> {
    let lock = if lock { " FOR UPDATE" } else { "" };
    client
        .query_opt(
            &format!("SELECT {COLUMNS} FROM jobs WHERE id = $1{lock}"),
            &[&id],
        )?
        .as_ref()
        .map(row_to_job)
        .transpose()
}

/// The `requeue` update, shared by [`JobStore::requeue`] and startup recovery.
fn requeue_sql(condition: &str, returning: &str) -> String {
    format!(
        "UPDATE jobs SET
            status = CASE WHEN cancel_requested THEN 'cancelled' ELSE 'queued' END,
            finished_at = CASE WHEN cancel_requested THEN {NOW_MS} ELSE NULL END,
            started_at = CASE WHEN cancel_requested THEN started_at ELSE NULL END,
            evaluations = CASE WHEN cancel_requested THEN evaluations ELSE 0 END,
            attempt_base_evaluations =
                CASE WHEN cancel_requested THEN attempt_base_evaluations ELSE 0 END,
            best_cost = CASE WHEN cancel_requested THEN best_cost ELSE NULL END,
            worker = CASE WHEN cancel_requested THEN worker ELSE NULL END,
            lease_until = NULL,
            updated_at = {NOW_MS}
         WHERE {condition} RETURNING {returning}"
    )
}

fn migrate(client: &mut postgres::Client) -> Result<(), StoreError> {
    let mut tx = client.transaction()?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])?;
    tx.batch_execute(
        "CREATE TABLE IF NOT EXISTS schema_version (
             version    BIGINT PRIMARY KEY,
             name       TEXT   NOT NULL,
             applied_at BIGINT NOT NULL
         )",
    )?;
    let current: i64 = tx
        .query_one("SELECT COALESCE(MAX(version), 0) FROM schema_version", &[])?
        .try_get(0)?;
    let latest = POSTGRES_MIGRATIONS.last().map_or(0, |m| m.version);
    if current > latest {
        return Err(StoreError::SchemaTooNew {
            found: current,
            supported: latest,
        });
    }
    for m in POSTGRES_MIGRATIONS.iter().filter(|m| m.version > current) {
        tx.batch_execute(m.sql)?;
        tx.execute(
            &format!(
                "INSERT INTO schema_version (version, name, applied_at) VALUES ($1, $2, {NOW_MS})"
            ),
            &[&m.version, &m.name],
        )?;
    }
    tx.commit()?;
    Ok(())
}

impl PostgresStore {
    /// Connects to `url` (`postgres://user:password@host[:port]/database`,
    /// any libpq-style parameter such as `?options=-csearch_path%3Dname`)
    /// and migrates the database.
    pub fn open(url: &str) -> Result<Self, StoreError> {
        let shown = redact_url(url);
        let mut config = postgres::Config::from_str(url).map_err(|e| StoreError::BadUrl {
            url: shown.clone(),
            error: e.to_string(),
        })?;
        if config.get_connect_timeout().is_none() {
            config.connect_timeout(CONNECT_TIMEOUT);
        }
        if config.get_application_name().is_none() {
            config.application_name("quadtune");
        }
        // Migrate on a connection of its own first: a server that is down or
        // refuses the login fails here at once with its own reason, where the
        // pool would retry until its timeout.
        let mut first = config.connect(NoTls).map_err(|e| StoreError::Connect {
            url: shown.clone(),
            error: super::error_chain(&e),
        })?;
        migrate(&mut first)?;
        drop(first);
        let manager = PostgresConnectionManager::new(config.clone(), NoTls);
        let pool = r2d2::Pool::builder()
            .max_size(POOL_SIZE)
            .min_idle(Some(1))
            .connection_timeout(CONNECT_TIMEOUT)
            // r2d2 logs through `log`, which this program does not collect:
            // connection errors reach the caller through `get` instead.
            .error_handler(Box::new(r2d2::NopErrorHandler))
            .build_unchecked(manager);
        Ok(Self {
            pool,
            config,
            shown,
        })
    }

    /// The URL without its password.
    pub fn shown_url(&self) -> &str {
        &self.shown
    }

    fn conn(&self) -> Result<r2d2::PooledConnection<PostgresConnectionManager<NoTls>>, StoreError> {
        self.pool.get().map_err(|e| StoreError::Connect {
            url: self.shown.clone(),
            error: e.to_string(),
        })
    }

    /// The schema version the database is at.
    pub fn schema_version(&self) -> Result<i64, StoreError> {
        Ok(self
            .conn()?
            .query_one("SELECT COALESCE(MAX(version), 0) FROM schema_version", &[])?
            .try_get(0)?)
    }
}

impl JobStore for PostgresStore {
    fn create(&self, job: NewJob, queue_limit: Option<u64>) -> Result<Created, StoreError> {
        let mut conn = self.conn()?;
        let mut tx = conn.transaction()?;
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&SUBMIT_LOCK])?;
        if let Some(key) = &job.idempotency_key {
            let existing = tx.query_opt(
                &format!("SELECT {COLUMNS} FROM jobs WHERE idempotency_key = $1"),
                &[key],
            )?;
            if let Some(row) = existing {
                return Ok(Created::Existing(row_to_job(&row)?));
            }
        }
        if let Some(limit) = queue_limit {
            let queued: i64 = tx
                .query_one("SELECT COUNT(*) FROM jobs WHERE status = 'queued'", &[])?
                .try_get(0)?;
            let queued = queued.max(0) as u64;
            if queued >= limit {
                return Ok(Created::QueueFull { queued });
            }
        }
        let row = tx.query_one(
            &format!(
                "INSERT INTO jobs (id, idempotency_key, request, status, created_at, updated_at, budget)
                 VALUES ($1, $2, $3, 'queued', {NOW_MS}, {NOW_MS}, $4)
                 RETURNING {COLUMNS}"
            ),
            &[
                &job.id,
                &job.idempotency_key,
                &job.request.to_string(),
                &to_i64(job.budget),
            ],
        )?;
        let created = row_to_job(&row)?;
        tx.commit()?;
        Ok(Created::New(created))
    }

    fn get(&self, id: &str) -> Result<Option<JobRecord>, StoreError> {
        get_job(&mut *self.conn()?, id, false)
    }

    fn list(&self, query: &ListQuery) -> Result<JobPage, StoreError> {
        let limit = query.limit.max(1);
        let status = query.status.map(JobStatus::as_str);
        let rows = self.conn()?.query(
            &format!(
                "SELECT {COLUMNS} FROM jobs
                 WHERE ($1::text IS NULL OR status = $1) AND ($2::bigint IS NULL OR seq < $2)
                 ORDER BY seq DESC LIMIT $3"
            ),
            &[&status, &query.before_seq, &(i64::from(limit) + 1)],
        )?;
        let mut jobs = rows.iter().map(row_to_job).collect::<Result<Vec<_>, _>>()?;
        let next_cursor = if jobs.len() > limit as usize {
            jobs.truncate(limit as usize);
            jobs.last().map(|j| j.seq)
        } else {
            None
        };
        Ok(JobPage { jobs, next_cursor })
    }

    fn claim_next(&self, worker: &str, lease: Duration) -> Result<Option<JobRecord>, StoreError> {
        self.conn()?
            .query_opt(
                &format!(
                    "UPDATE jobs SET status = 'running', started_at = {NOW_MS},
                         updated_at = {NOW_MS}, attempt = attempt + 1, evaluations = 0,
                         best_cost = NULL, attempt_base_evaluations = 0,
                         finished_at = NULL, error = NULL,
                         worker = $1, lease_until = {NOW_MS} + $2::bigint
                     WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued'
                                  ORDER BY seq LIMIT 1 FOR UPDATE SKIP LOCKED)
                     RETURNING {COLUMNS}"
                ),
                &[&worker, &duration_ms(lease)],
            )?
            .as_ref()
            .map(row_to_job)
            .transpose()
    }

    fn heartbeat(
        &self,
        id: &str,
        attempt: u32,
        worker: &str,
        lease: Duration,
    ) -> Result<Lease, StoreError> {
        let mut conn = self.conn()?;
        let mut tx = conn.transaction()?;
        let row = tx.query_opt(
            &format!(
                "UPDATE jobs SET lease_until = {NOW_MS} + $1::bigint
                 WHERE id = $2 AND attempt = $3 AND worker = $4 AND status = 'running'
                 RETURNING cancel_requested"
            ),
            &[&duration_ms(lease), &id, &to_i32(attempt), &worker],
        )?;
        tx.execute(
            &format!("UPDATE workers SET last_seen = {NOW_MS} WHERE id = $1"),
            &[&worker],
        )?;
        tx.commit()?;
        Ok(match row {
            None => Lease::Lost,
            Some(row) if row.try_get::<_, bool>(0)? => Lease::CancelRequested,
            Some(_) => Lease::Held,
        })
    }

    fn update_progress(
        &self,
        id: &str,
        attempt: u32,
        progress: JobProgress,
    ) -> Result<bool, StoreError> {
        let n = self.conn()?.execute(
            &format!(
                "UPDATE jobs SET evaluations = $1, budget = $2, best_cost = $3,
                     attempt_base_evaluations = $6, updated_at = {NOW_MS}
                 WHERE id = $4 AND attempt = $5 AND status = 'running'"
            ),
            &[
                &to_i64(progress.evaluations),
                &to_i64(progress.budget),
                &progress.best_cost,
                &id,
                &to_i32(attempt),
                &to_i64(progress.attempt_base_evaluations),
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
        let params: [&(dyn ToSql + Sync); 9] = [
            &status.as_str(),
            &error,
            &progress.map(|p| to_i64(p.evaluations)),
            &progress.map(|p| to_i64(p.budget)),
            &final_cost,
            &progress.and_then(|p| p.best_cost),
            &id,
            &to_i32(attempt),
            &progress.map(|p| to_i64(p.attempt_base_evaluations)),
        ];
        let mut conn = self.conn()?;
        let mut tx = conn.transaction()?;
        let n = tx.execute(
            &format!(
                "UPDATE jobs SET status = $1, error = $2, finished_at = {NOW_MS},
                     updated_at = {NOW_MS}, lease_until = NULL,
                     evaluations = COALESCE($3::bigint, evaluations),
                     budget = COALESCE($4::bigint, budget),
                     best_cost = COALESCE($5::double precision, $6::double precision, best_cost),
                     attempt_base_evaluations = COALESCE($9::bigint, attempt_base_evaluations)
                 WHERE id = $7 AND attempt = $8 AND status = 'running'"
            ),
            &params,
        )?;
        if n != 1 {
            return Ok(false);
        }
        tx.execute("DELETE FROM run_files WHERE job_id = $1", &[&id])?;
        if !files.is_empty() {
            let insert = tx.prepare(
                "INSERT INTO run_files (job_id, name, attempt, body) VALUES ($1, $2, $3, $4)",
            )?;
            for file in files {
                tx.execute(&insert, &[&id, &file.name, &to_i32(attempt), &file.body])?;
            }
        }
        tx.commit()?;
        Ok(true)
    }

    fn run_files(&self, id: &str) -> Result<Option<RunFiles>, StoreError> {
        let rows = self.conn()?.query(
            "SELECT name, attempt, body FROM run_files WHERE job_id = $1 ORDER BY name COLLATE \"C\"",
            &[&id],
        )?;
        let rows = rows
            .iter()
            .map(|r| {
                let attempt: i32 = r.try_get(1)?;
                Ok((r.try_get(0)?, attempt.max(0) as u32, r.try_get(2)?))
            })
            .collect::<Result<Vec<_>, StoreError>>()?;
        Ok(super::run_files_from(rows))
    }

    fn requeue(&self, id: &str, attempt: u32) -> Result<Option<JobStatus>, StoreError> {
        let row = self.conn()?.query_opt(
            &requeue_sql("id = $1 AND attempt = $2 AND status = 'running'", "status"),
            &[&id, &to_i32(attempt)],
        )?;
        Ok(match row {
            Some(row) => JobStatus::parse(&row.try_get::<_, String>(0)?),
            None => None,
        })
    }

    fn reclaim_expired(&self, max_attempts: u32) -> Result<Recovery, StoreError> {
        let mut conn = self.conn()?;
        let mut tx = conn.transaction()?;
        // First the jobs that used their last attempt (a cancel requested
        // still wins: it becomes cancelled below).
        let failed = tx.query(
            &format!(
                "UPDATE jobs SET status = 'failed', finished_at = {NOW_MS}, updated_at = {NOW_MS},
                     lease_until = NULL,
                     error = 'stopped after ' || attempt || ' attempts: ' || {ATTEMPTS_REASON}
                 WHERE status = 'running' AND {EXPIRED} AND NOT cancel_requested
                     AND attempt >= $1
                 RETURNING seq, id"
            ),
            &[&to_i32(max_attempts)],
        )?;
        let rows = tx.query(
            &requeue_sql(
                &format!("status = 'running' AND {EXPIRED}"),
                "seq, id, status",
            ),
            &[],
        )?;
        tx.commit()?;
        let failed: Vec<(i64, String)> = failed
            .iter()
            .map(|r| Ok((r.try_get(0)?, r.try_get(1)?)))
            .collect::<Result<_, StoreError>>()?;
        let rows: Vec<(i64, String, String)> = rows
            .iter()
            .map(|r| Ok((r.try_get(0)?, r.try_get(1)?, r.try_get(2)?)))
            .collect::<Result<_, StoreError>>()?;
        Ok(Recovery::from_rows(failed, rows))
    }

    fn register_worker(&self, worker: &WorkerInfo) -> Result<(), StoreError> {
        self.conn()?.execute(
            &format!(
                "INSERT INTO workers (id, host, pid, started_at, last_seen)
                 VALUES ($1, $2, $3, {NOW_MS}, {NOW_MS})
                 ON CONFLICT (id) DO UPDATE SET last_seen = excluded.last_seen"
            ),
            &[&worker.id, &worker.host, &i64::from(worker.pid)],
        )?;
        Ok(())
    }

    fn workers(&self) -> Result<Vec<WorkerSeen>, StoreError> {
        let rows = self.conn()?.query(
            "SELECT id, host, pid, started_at, last_seen FROM workers ORDER BY started_at, id",
            &[],
        )?;
        rows.iter()
            .map(|r| {
                let pid: i64 = r.try_get(2)?;
                Ok(WorkerSeen {
                    worker: WorkerInfo {
                        id: r.try_get(0)?,
                        host: r.try_get(1)?,
                        pid: pid.clamp(0, u32::MAX as i64) as u32,
                    },
                    started_at_ms: r.try_get(3)?,
                    last_seen_ms: r.try_get(4)?,
                })
            })
            .collect()
    }

    fn release_worker(&self, worker: &str) -> Result<(), StoreError> {
        let mut conn = self.conn()?;
        let mut tx = conn.transaction()?;
        tx.execute(
            "UPDATE jobs SET lease_until = 0 WHERE status = 'running' AND worker = $1",
            &[&worker],
        )?;
        tx.execute("DELETE FROM workers WHERE id = $1", &[&worker])?;
        tx.commit()?;
        Ok(())
    }

    fn workers_alive(&self, within: Duration) -> Result<u64, StoreError> {
        let n: i64 = self
            .conn()?
            .query_one(
                &format!("SELECT COUNT(*) FROM workers WHERE last_seen >= {NOW_MS} - $1::bigint"),
                &[&duration_ms(within)],
            )?
            .try_get(0)?;
        Ok(n.max(0) as u64)
    }

    fn cancel(&self, id: &str) -> Result<CancelOutcome, StoreError> {
        let mut conn = self.conn()?;
        let mut tx = conn.transaction()?;
        let Some(job) = get_job(&mut tx, id, true)? else {
            return Ok(CancelOutcome::NotFound);
        };
        let (sql, outcome): (String, fn(JobRecord) -> CancelOutcome) = match job.status {
            JobStatus::Queued => (
                format!(
                    "UPDATE jobs SET status = 'cancelled', cancel_requested = TRUE,
                         finished_at = {NOW_MS}, updated_at = {NOW_MS}
                     WHERE id = $1 RETURNING {COLUMNS}"
                ),
                CancelOutcome::Cancelled,
            ),
            JobStatus::Running => (
                format!(
                    "UPDATE jobs SET cancel_requested = TRUE, updated_at = {NOW_MS}
                     WHERE id = $1 RETURNING {COLUMNS}"
                ),
                CancelOutcome::Requested,
            ),
            _ => return Ok(CancelOutcome::AlreadyFinished(job)),
        };
        let job = row_to_job(&tx.query_one(&sql, &[&id])?)?;
        tx.commit()?;
        Ok(outcome(job))
    }

    fn save_checkpoint(
        &self,
        id: &str,
        attempt: u32,
        checkpoint: &NewCheckpoint<'_>,
    ) -> Result<bool, StoreError> {
        let mut conn = self.conn()?;
        let mut tx = conn.transaction()?;
        // The job's row stays locked until the commit: a reclaim or a finish
        // of the job waits for it, so no checkpoint lands after them.
        let current = tx
            .query_opt(
                "SELECT 1 FROM jobs WHERE id = $1 AND attempt = $2 AND status = 'running'
                 FOR UPDATE",
                &[&id, &to_i32(attempt)],
            )?
            .is_some();
        if !current {
            return Ok(false);
        }
        let first = checkpoint
            .rows
            .first()
            .map_or(checkpoint.evaluations, |r| r.0);
        tx.execute(
            "DELETE FROM job_history WHERE job_id = $1 AND idx >= $2",
            &[&id, &to_i64(first)],
        )?;
        if !checkpoint.rows.is_empty() {
            // One statement for the generation's rows, not one per row.
            let idx: Vec<i64> = checkpoint.rows.iter().map(|r| to_i64(r.0)).collect();
            let rows: Vec<&str> = checkpoint.rows.iter().map(|r| r.1.as_str()).collect();
            tx.execute(
                "INSERT INTO job_history (job_id, idx, row)
                 SELECT $1, i, r FROM unnest($2::bigint[], $3::text[]) AS t (i, r)",
                &[&id, &idx, &rows],
            )?;
        }
        tx.execute(
            &format!(
                "INSERT INTO job_checkpoints (job_id, attempt, format, evaluations, state, updated_at)
                 VALUES ($1, $2, $3, $4, $5, {NOW_MS})
                 ON CONFLICT (job_id) DO UPDATE SET attempt = excluded.attempt,
                     format = excluded.format, evaluations = excluded.evaluations,
                     state = excluded.state, updated_at = excluded.updated_at"
            ),
            &[
                &id,
                &to_i32(attempt),
                &i32::try_from(checkpoint.format).unwrap_or(i32::MAX),
                &to_i64(checkpoint.evaluations),
                &checkpoint.state,
            ],
        )?;
        tx.commit()?;
        Ok(true)
    }

    fn load_checkpoint(&self, id: &str) -> Result<Option<StoredCheckpoint>, StoreError> {
        let mut conn = self.conn()?;
        // One snapshot for the checkpoint and its rows.
        let mut tx = conn
            .build_transaction()
            .isolation_level(postgres::IsolationLevel::RepeatableRead)
            .read_only(true)
            .start()?;
        let Some(row) = tx.query_opt(
            "SELECT attempt, format, evaluations, state FROM job_checkpoints WHERE job_id = $1",
            &[&id],
        )?
        else {
            return Ok(None);
        };
        let attempt: i32 = row.try_get(0)?;
        let format: i32 = row.try_get(1)?;
        let evaluations: i64 = row.try_get(2)?;
        let state: String = row.try_get(3)?;
        let history = tx
            .query(
                "SELECT row FROM job_history WHERE job_id = $1 AND idx < $2 ORDER BY idx",
                &[&id, &evaluations],
            )?
            .iter()
            .map(|r| r.try_get::<_, String>(0))
            .collect::<Result<Vec<_>, _>>()?;
        tx.commit()?;
        Ok(Some(StoredCheckpoint {
            attempt: attempt.max(0) as u32,
            format: format.max(0) as u32,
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
        let mut conn = self.conn()?;
        let rows = conn.query(
            "SELECT h.idx, h.row FROM job_history h \
             JOIN job_checkpoints c ON c.job_id = h.job_id \
             WHERE h.job_id = $1 AND h.idx >= $2 AND h.idx < c.evaluations \
             ORDER BY h.idx LIMIT $3",
            &[&id, &to_i64(from), &to_i64(limit as u64)],
        )?;
        rows.iter()
            .map(|r| Ok((r.try_get::<_, i64>(0)?.max(0) as u64, r.try_get(1)?)))
            .collect()
    }

    fn delete(&self, id: &str) -> Result<DeleteOutcome, StoreError> {
        let mut conn = self.conn()?;
        let mut tx = conn.transaction()?;
        let Some(job) = get_job(&mut tx, id, true)? else {
            return Ok(DeleteOutcome::NotFound);
        };
        if !job.status.is_terminal() {
            return Ok(DeleteOutcome::NotFinished(job));
        }
        tx.execute("DELETE FROM jobs WHERE id = $1", &[&id])?;
        tx.execute("DELETE FROM job_checkpoints WHERE job_id = $1", &[&id])?;
        tx.execute("DELETE FROM job_history WHERE job_id = $1", &[&id])?;
        tx.commit()?;
        Ok(DeleteOutcome::Deleted(job))
    }

    fn finished(&self) -> Result<Vec<FinishedJob>, StoreError> {
        let rows = self.conn()?.query(
            "SELECT id, COALESCE(finished_at, updated_at) AS f FROM jobs
             WHERE status IN ('succeeded', 'failed', 'cancelled')
             ORDER BY f, seq",
            &[],
        )?;
        rows.iter()
            .map(|r| {
                Ok(FinishedJob {
                    id: r.try_get(0)?,
                    finished_at: r.try_get(1)?,
                })
            })
            .collect()
    }

    fn counts(&self) -> Result<Vec<(JobStatus, u64)>, StoreError> {
        let rows = self
            .conn()?
            .query("SELECT status, COUNT(*) FROM jobs GROUP BY status", &[])?;
        let found: Vec<(String, i64)> = rows
            .iter()
            .map(|r| Ok((r.try_get(0)?, r.try_get(1)?)))
            .collect::<Result<_, StoreError>>()?;
        Ok(super::counts_from(&found))
    }

    fn ping(&self) -> Result<(), StoreError> {
        self.conn()?.query_one("SELECT 1", &[])?;
        Ok(())
    }

    fn changes(&self) -> Result<Option<Box<dyn ChangeFeed>>, StoreError> {
        // A connection of its own: LISTEN belongs to a session, and this one
        // stays blocked waiting for notifications.
        let mut client = self
            .config
            .connect(NoTls)
            .map_err(|e| StoreError::Connect {
                url: self.shown.clone(),
                error: super::error_chain(&e),
            })?;
        client.batch_execute(&format!("LISTEN {CHANGES_CHANNEL}; LISTEN {QUEUE_CHANNEL}"))?;
        Ok(Some(Box::new(PgChanges {
            client,
            shown: self.shown.clone(),
        })))
    }
}

/// [`ChangeFeed`] of a connection that listens on [`CHANGES_CHANNEL`].
struct PgChanges {
    client: postgres::Client,
    shown: String,
}

impl ChangeFeed for PgChanges {
    fn next(&mut self, timeout: Duration) -> Result<Option<Change>, StoreError> {
        use postgres::fallible_iterator::FallibleIterator as _;
        let next = self.client.notifications().timeout_iter(timeout).next()?;
        // The iterator ends alike on a timeout and on a closed connection.
        if next.is_none() && self.client.is_closed() {
            return Err(StoreError::Connect {
                url: self.shown.clone(),
                error: "the change feed's connection closed".to_owned(),
            });
        }
        Ok(next.map(|n| {
            let id = n.payload().to_owned();
            if n.channel() == QUEUE_CHANNEL {
                Change::Queued(id)
            } else {
                Change::Job(id)
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passwords_stay_out_of_messages() {
        assert_eq!(
            redact_url("postgres://qt:s3cret@db.lan:5432/jobs?sslmode=disable"),
            "postgres://qt:***@db.lan:5432/jobs?sslmode=disable"
        );
        assert_eq!(
            redact_url("postgres://qt@127.0.0.1/jobs"),
            "postgres://qt@127.0.0.1/jobs"
        );
        assert_eq!(redact_url("postgresql://a:b@h"), "postgresql://a:***@h");
    }

    #[test]
    fn a_malformed_url_is_refused_naming_it_without_its_password() {
        let err = PostgresStore::open("postgres://qt:s3cret@host:notaport/db").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, StoreError::BadUrl { .. }), "{err:?}");
        assert!(!msg.contains("s3cret"), "{msg}");
        assert!(msg.contains("postgres://qt:***@host:notaport/db"), "{msg}");
    }
}
