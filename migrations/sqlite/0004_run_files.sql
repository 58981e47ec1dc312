-- A finished job's run directory, file by file, so that any node answers
-- for any job without a shared file system. Written with the job's end, in
-- the same transaction, by the attempt that ran it (`attempt`): a node's
-- local copy is current when it was made from that attempt. `name` is the
-- path inside the run directory, with `/` between its parts. The rows go
-- with their job.
CREATE TABLE run_files (
    job_id  TEXT    NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    name    TEXT    NOT NULL,
    attempt INTEGER NOT NULL,
    body    BLOB    NOT NULL,
    PRIMARY KEY (job_id, name)
);
