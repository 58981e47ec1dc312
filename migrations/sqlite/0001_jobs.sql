-- Jobs of the tuning service. One row per submission; the run directory
-- `<data>/jobs/<id>/` holds its artefacts.
--
-- Times are Unix milliseconds (UTC). `seq` gives submission order (the queue
-- order and the pagination cursor); `id` is the public, unguessable id.
-- `attempt` counts claims: progress and finish writes carry the attempt they
-- belong to, so a worker that lost its claim (requeued by a restart or a
-- shutdown) can no longer change the row.
CREATE TABLE jobs (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT    NOT NULL UNIQUE,
    idempotency_key  TEXT    UNIQUE,
    request          TEXT    NOT NULL,
    status           TEXT    NOT NULL
                     CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    created_at       INTEGER NOT NULL,
    started_at       INTEGER,
    finished_at      INTEGER,
    updated_at       INTEGER NOT NULL,
    attempt          INTEGER NOT NULL DEFAULT 0,
    evaluations      INTEGER NOT NULL DEFAULT 0,
    budget           INTEGER NOT NULL,
    best_cost        REAL,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    error            TEXT
);

CREATE INDEX jobs_status_seq ON jobs (status, seq);
