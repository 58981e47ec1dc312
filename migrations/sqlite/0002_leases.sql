-- Leases: a running job names the worker that claimed it and when that
-- claim expires (Unix milliseconds). The worker renews it by heartbeat; a
-- job whose lease ran out is reclaimed by any node, so several processes can
-- share the store without one requeueing another's live jobs. `worker` is
-- kept after the job ends (who ran it last); a requeue clears both.
ALTER TABLE jobs ADD COLUMN worker TEXT;
ALTER TABLE jobs ADD COLUMN lease_until INTEGER;

CREATE INDEX jobs_running_lease ON jobs (status, lease_until);

-- Worker processes, for liveness (`quadtune_workers_alive`) and so that a
-- node starting on a host can release the leases of a dead process of that
-- host at once. `id` is unique per process; times are Unix milliseconds.
CREATE TABLE workers (
    id         TEXT    PRIMARY KEY,
    host       TEXT    NOT NULL,
    pid        INTEGER NOT NULL,
    started_at INTEGER NOT NULL,
    last_seen  INTEGER NOT NULL
);
