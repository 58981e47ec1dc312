-- Per-generation checkpoints: the same tables and meanings as
-- migrations/sqlite/0003_checkpoints.sql.
CREATE TABLE job_checkpoints (
    job_id      TEXT    PRIMARY KEY,
    attempt     INTEGER NOT NULL,
    format      INTEGER NOT NULL,
    evaluations BIGINT  NOT NULL,
    state       TEXT    NOT NULL,
    updated_at  BIGINT  NOT NULL
);

CREATE TABLE job_history (
    job_id TEXT   NOT NULL,
    idx    BIGINT NOT NULL,
    row    TEXT   NOT NULL,
    PRIMARY KEY (job_id, idx)
);
