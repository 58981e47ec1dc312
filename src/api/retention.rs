//! What the service keeps: deleting a finished job (`DELETE /v1/jobs/{id}`,
//! and the sweeps of `serve --retain` and `--max-disk`).
//!
//! A job's row goes first, then its run directory: once the row is gone no
//! request can reach the directory, and a crash between the two leaves a
//! directory without a row, which the next sweep removes. Queued and running
//! jobs are never touched. Everything here blocks: call it off the runtime.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::store::{DeleteOutcome, JobStore, StoreError};

use super::views::is_job_id;

/// How much the service keeps of finished jobs (`serve --retain`,
/// `--max-disk`); nothing set keeps everything.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Retention {
    /// A finished job older than this (since it finished) is deleted.
    pub retain: Option<Duration>,
    /// While the run directories hold more bytes than this, finished jobs
    /// are deleted, the one that finished first first.
    pub max_disk: Option<u64>,
}

impl Retention {
    pub fn keeps_everything(&self) -> bool {
        self.retain.is_none() && self.max_disk.is_none()
    }
}

/// Deletes job `id`'s row, if it is finished, and then its run directory
/// under `jobs_dir`.
pub fn delete_job(
    store: &dyn JobStore,
    jobs_dir: &Path,
    id: &str,
) -> Result<DeleteOutcome, StoreError> {
    let outcome = store.delete(id)?;
    if matches!(outcome, DeleteOutcome::Deleted(_)) {
        remove_run_dir(jobs_dir, id);
    }
    Ok(outcome)
}

fn remove_run_dir(jobs_dir: &Path, id: &str) {
    if !is_job_id(id) {
        return;
    }
    let dir = jobs_dir.join(id);
    // `remove_dir_all` does not follow links: a planted one goes, its
    // target stays.
    match std::fs::remove_dir_all(&dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => tracing::warn!("job {id}: removing {}: {e}", dir.display()),
    }
}

/// What one sweep deleted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Swept {
    /// Ids of the finished jobs deleted, in order.
    pub deleted: Vec<String>,
    /// Bytes their directories held.
    pub bytes: u64,
    /// Run directories without a job (left by a crash during a delete).
    pub orphans: usize,
}

/// Applies `policy` once at time `now_ms` (Unix milliseconds).
pub fn sweep(
    store: &dyn JobStore,
    jobs_dir: &Path,
    policy: &Retention,
    now_ms: i64,
) -> Result<Swept, StoreError> {
    let mut swept = Swept::default();
    if policy.keeps_everything() {
        return Ok(swept);
    }
    let finished = store.finished()?;
    // Directories of every job, finished or not, count towards the limit.
    let mut sizes: Vec<(String, u64)> = Vec::new();
    for (id, dir) in run_dirs(jobs_dir) {
        // A directory whose job has no row: a delete that crashed halfway.
        // The row is created before the directory, so this is never a job
        // being submitted.
        if store.get(&id)?.is_none() {
            remove_run_dir(jobs_dir, &id);
            swept.orphans += 1;
            continue;
        }
        sizes.push((id, dir_size(&dir)));
    }
    let size_of = |id: &str| sizes.iter().find(|(i, _)| i == id).map_or(0, |(_, n)| *n);
    let mut total: u64 = sizes.iter().map(|(_, n)| n).sum();
    let cutoff = policy
        .retain
        .map(|d| now_ms.saturating_sub(i64::try_from(d.as_millis()).unwrap_or(i64::MAX)));
    for job in finished {
        let too_old = cutoff.is_some_and(|c| job.finished_at < c);
        let too_big = policy.max_disk.is_some_and(|m| total > m);
        if !too_old && !too_big {
            // Every later job finished later, and the total only shrinks.
            break;
        }
        if let DeleteOutcome::Deleted(_) = delete_job(store, jobs_dir, &job.id)? {
            let n = size_of(&job.id);
            total = total.saturating_sub(n);
            swept.bytes += n;
            swept.deleted.push(job.id);
        }
    }
    Ok(swept)
}

/// The job directories under `jobs_dir` (names that are job ids, real
/// directories, not links).
fn run_dirs(jobs_dir: &Path) -> Vec<(String, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(jobs_dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            is_job_id(&name).then(|| (name, e.path()))
        })
        .collect()
}

/// Bytes of the regular files under `dir`, links not followed.
pub fn dir_size(dir: &Path) -> u64 {
    let mut total = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let Ok(meta) = e.metadata() else { continue };
            if meta.is_dir() {
                stack.push(e.path());
            } else if meta.is_file() {
                total += meta.len();
            }
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::{Finish, JobStatus, NewJob, SqliteStore};

    fn job(store: &SqliteStore, jobs: &Path, id: &str, bytes: usize, finish: bool) {
        store
            .create(
                NewJob {
                    id: id.into(),
                    idempotency_key: None,
                    request: serde_json::json!({}),
                    budget: 1,
                },
                None,
            )
            .unwrap();
        let dir = jobs.join(id);
        std::fs::create_dir_all(dir.join("plots")).unwrap();
        std::fs::write(dir.join("plots/a.png"), vec![0u8; bytes]).unwrap();
        if finish {
            let j = store
                .claim_next("w", Duration::from_secs(60))
                .unwrap()
                .unwrap();
            assert_eq!(j.id, id);
            store
                .finish(id, j.attempt, Finish::Succeeded { best_cost: 1.0 }, None)
                .unwrap();
            // Distinct finishing times, in creation order.
            std::thread::sleep(Duration::from_millis(3));
        }
    }

    fn id(n: u8) -> String {
        format!("{:032x}", n)
    }

    #[test]
    fn max_disk_deletes_the_oldest_finished_first_and_never_a_queued_one() {
        let tmp = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(tmp.path()).unwrap();
        let jobs = tmp.path().join("jobs");
        for n in 1..=3 {
            job(&store, &jobs, &id(n), 1000, true);
        }
        job(&store, &jobs, &id(4), 5000, false);
        // An orphan: a directory without a row.
        std::fs::create_dir_all(jobs.join(id(9))).unwrap();
        let policy = Retention {
            retain: None,
            max_disk: Some(6500),
        };
        let swept = sweep(&store, &jobs, &policy, crate::store::now_ms()).unwrap();
        assert_eq!(swept.deleted, [id(1), id(2)]);
        assert_eq!(swept.bytes, 2000);
        assert_eq!(swept.orphans, 1);
        assert!(!jobs.join(id(1)).exists() && !jobs.join(id(9)).exists());
        assert!(jobs.join(id(3)).exists());
        // Over the limit with only the queued job left: it stays.
        let policy = Retention {
            retain: None,
            max_disk: Some(10),
        };
        let swept = sweep(&store, &jobs, &policy, crate::store::now_ms()).unwrap();
        assert_eq!(swept.deleted, [id(3)]);
        assert_eq!(
            store.get(&id(4)).unwrap().unwrap().status,
            JobStatus::Queued
        );
        assert!(jobs.join(id(4)).exists());
    }

    #[test]
    fn retain_deletes_what_finished_before_the_cutoff() {
        let tmp = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(tmp.path()).unwrap();
        let jobs = tmp.path().join("jobs");
        job(&store, &jobs, &id(1), 10, true);
        std::thread::sleep(Duration::from_millis(50));
        let mid = crate::store::now_ms();
        job(&store, &jobs, &id(2), 10, true);
        job(&store, &jobs, &id(3), 10, false);
        let policy = Retention {
            retain: Some(Duration::from_millis(20)),
            max_disk: None,
        };
        // At `mid + 20 ms` only the first had finished 20 ms before.
        let swept = sweep(&store, &jobs, &policy, mid + 20).unwrap();
        assert_eq!(swept.deleted, [id(1)]);
        assert!(store.get(&id(2)).unwrap().is_some());
        // Much later, the second too; the queued one never.
        let swept = sweep(&store, &jobs, &policy, mid + 3_600_000).unwrap();
        assert_eq!(swept.deleted, [id(2)]);
        assert!(store.get(&id(3)).unwrap().is_some());
        // Keeping everything touches nothing, orphans included.
        std::fs::create_dir_all(jobs.join(id(8))).unwrap();
        let swept = sweep(&store, &jobs, &Retention::default(), mid).unwrap();
        assert_eq!(swept, Swept::default());
        assert!(jobs.join(id(8)).exists());
    }
}
