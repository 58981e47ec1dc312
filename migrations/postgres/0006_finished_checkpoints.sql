-- A job's checkpoint and history rows serve only while it can still run:
-- to resume it, and to stream its costs to API nodes that do not run it.
-- Once it has ended (succeeded, failed, cancelled) nothing reads them (a
-- job that ran to its end has its history in its run files), so they go when the
-- job ends, in the same transaction, whichever way it ends (a finish, a
-- cancel of a queued job, a reclaim that fails it, a requeue that cancels
-- it), and those of jobs that had already ended go now.
CREATE FUNCTION quadtune_drop_checkpoint() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    DELETE FROM job_checkpoints WHERE job_id = NEW.id;
    DELETE FROM job_history WHERE job_id = NEW.id;
    RETURN NULL;
END
$$;

CREATE TRIGGER jobs_end_drops_checkpoint AFTER UPDATE OF status ON jobs
    FOR EACH ROW WHEN (NEW.status IN ('succeeded', 'failed', 'cancelled'))
    EXECUTE FUNCTION quadtune_drop_checkpoint();

DELETE FROM job_checkpoints
    WHERE job_id IN (SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled'));
DELETE FROM job_history
    WHERE job_id IN (SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled'));
