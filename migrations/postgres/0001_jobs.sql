-- Jobs of the tuning service on PostgreSQL: the same columns, meanings and
-- units as migrations/sqlite/0001_jobs.sql (times are Unix milliseconds,
-- UTC; `seq` is submission order; `attempt` fences a worker that lost its
-- claim). Booleans are booleans here, and `request` stays text: the store
-- hands back exactly the JSON it was given.
CREATE TABLE jobs (
    seq              BIGINT           GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id               TEXT             NOT NULL UNIQUE,
    idempotency_key  TEXT             UNIQUE,
    request          TEXT             NOT NULL,
    status           TEXT             NOT NULL
                     CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    created_at       BIGINT           NOT NULL,
    started_at       BIGINT,
    finished_at      BIGINT,
    updated_at       BIGINT           NOT NULL,
    attempt          INTEGER          NOT NULL DEFAULT 0,
    evaluations      BIGINT           NOT NULL DEFAULT 0,
    budget           BIGINT           NOT NULL,
    best_cost        DOUBLE PRECISION,
    cancel_requested BOOLEAN          NOT NULL DEFAULT FALSE,
    error            TEXT
);

CREATE INDEX jobs_status_seq ON jobs (status, seq);
