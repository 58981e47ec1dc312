-- Where the running attempt started: the same column and meaning as
-- migrations/sqlite/0007_attempt_base.sql (the evaluations of the
-- checkpoint the attempt resumed, which its rate and time left do not
-- count).
ALTER TABLE jobs ADD COLUMN attempt_base_evaluations BIGINT NOT NULL DEFAULT 0;
