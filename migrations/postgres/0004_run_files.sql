-- A finished job's run directory, file by file: the same table and meanings
-- as migrations/sqlite/0004_run_files.sql.
CREATE TABLE run_files (
    job_id  TEXT    NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    name    TEXT    NOT NULL,
    attempt INTEGER NOT NULL,
    body    BYTEA   NOT NULL,
    PRIMARY KEY (job_id, name)
);
