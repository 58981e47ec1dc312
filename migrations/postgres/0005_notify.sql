-- Every change to a job's row is announced on the channel `quadtune_jobs`,
-- the payload being the job's id, when its transaction commits. API nodes
-- LISTEN on it (`JobStore::changes`) to follow jobs that other processes
-- run: their event streams re-read such a job at once instead of polling
-- it. PostgreSQL folds repeats of one payload within a transaction into
-- one notification. SQLite has no such feed; its readers poll.
CREATE FUNCTION quadtune_notify_job() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF TG_OP = 'DELETE' THEN
        PERFORM pg_notify('quadtune_jobs', OLD.id);
    ELSE
        PERFORM pg_notify('quadtune_jobs', NEW.id);
    END IF;
    RETURN NULL;
END
$$;

CREATE TRIGGER jobs_notify AFTER INSERT OR UPDATE OR DELETE ON jobs
    FOR EACH ROW EXECUTE FUNCTION quadtune_notify_job();
