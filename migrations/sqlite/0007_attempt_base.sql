-- Where the running attempt started: the evaluations of the checkpoint it
-- resumed (made by an earlier attempt), 0 for a job that started from its
-- first evaluation. The job's rate and time left count from it (the
-- evaluations its attempt made itself, over the attempt's time), whichever
-- process reads the row. A claim resets it with the progress; the worker
-- writes it with the progress once it has resumed.
ALTER TABLE jobs ADD COLUMN attempt_base_evaluations INTEGER NOT NULL DEFAULT 0;
