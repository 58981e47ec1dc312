-- Leases: the same columns and meanings as migrations/sqlite/0002_leases.sql
-- (times are Unix milliseconds on the database server's clock, so workers on
-- several machines agree on when a lease expires).
ALTER TABLE jobs ADD COLUMN worker TEXT;
ALTER TABLE jobs ADD COLUMN lease_until BIGINT;

CREATE INDEX jobs_running_lease ON jobs (status, lease_until);

CREATE TABLE workers (
    id         TEXT    PRIMARY KEY,
    host       TEXT    NOT NULL,
    pid        BIGINT  NOT NULL,
    started_at BIGINT  NOT NULL,
    last_seen  BIGINT  NOT NULL
);
