-- Per-generation checkpoints: a running job's optimiser state after its
-- latest generation, and the history rows up to it, written in one
-- transaction (fenced by the attempt that claimed the job), so that a job
-- reclaimed by another worker, or interrupted on a single node, resumes
-- where it stopped. `format` is the blob's version (`tune::CHECKPOINT_FORMAT`):
-- a checkpoint of another one is refused and the job starts again.
-- `evaluations` is the number of history rows it follows (rows
-- 0..evaluations). Both tables are emptied with the job's row.
CREATE TABLE job_checkpoints (
    job_id      TEXT    PRIMARY KEY,
    attempt     INTEGER NOT NULL,
    format      INTEGER NOT NULL,
    evaluations INTEGER NOT NULL,
    state       TEXT    NOT NULL,
    updated_at  INTEGER NOT NULL
);

-- One row of a job's `history.csv` (`tune::HistoryRow` as JSON).
CREATE TABLE job_history (
    job_id TEXT    NOT NULL,
    idx    INTEGER NOT NULL,
    row    TEXT    NOT NULL,
    PRIMARY KEY (job_id, idx)
) WITHOUT ROWID;
