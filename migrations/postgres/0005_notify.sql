-- Every change to a job's row is announced on the channel `quadtune_jobs`,
-- the payload being the job's id, when its transaction commits; a change
-- that leaves it queued (a submission, a requeue) on `quadtune_queue` too.
-- Nodes LISTEN on both (`JobStore::changes`): API nodes to follow jobs
-- that other processes run (their event streams re-read such a job at
-- once instead of polling it), workers to claim a new job at once instead
-- of at their next idle poll. PostgreSQL folds repeats of one payload
-- within a transaction into one notification. SQLite has no such feed.
CREATE FUNCTION quadtune_notify_job() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF TG_OP = 'DELETE' THEN
        PERFORM pg_notify('quadtune_jobs', OLD.id);
    ELSE
        PERFORM pg_notify('quadtune_jobs', NEW.id);
        IF NEW.status = 'queued' THEN
            PERFORM pg_notify('quadtune_queue', NEW.id);
        END IF;
    END IF;
    RETURN NULL;
END
$$;

CREATE TRIGGER jobs_notify AFTER INSERT OR UPDATE OR DELETE ON jobs
    FOR EACH ROW EXECUTE FUNCTION quadtune_notify_job();
