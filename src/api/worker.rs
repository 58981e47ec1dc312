//! Job execution: one dispatcher task, one OS thread per running job.
//!
//! The dispatcher holds a semaphore of [`super::AppState::slots`] permits. For
//! each permit it claims the oldest queued job from the store and hands job
//! and permit to a new thread; the permit returns when the thread ends, which
//! wakes the dispatcher for the next job. The queue order is the store's, so
//! it survives restarts. A submission wakes the dispatcher through `wake`;
//! a slow poll covers anything else that could add work.
//!
//! Tuning runs on plain `std::thread`s rather than `spawn_blocking`, because a
//! job can take hours and the blocking pool is shared with short calls (SQLite,
//! `/v1/evaluate`); a named thread also shows up in a debugger as the job.
//!
//! Stopping: on shutdown each running job's `cancel` flag is set; a job that
//! returns then is re-queued (not cancelled) by its own thread. A job thread
//! that ignores the flag past the grace period is re-queued by [`stop`] and
//! left to die with the process; the attempt fence of the store makes its late
//! writes no-ops.
//!
//! Leases: every claim is a lease of this process ([`Node`]), and
//! [`maintain`] renews the leases of the running jobs every heartbeat. The
//! heartbeat's answer carries a cancel requested on any API node (the job is
//! then cancelled as a local cancel would) or says the lease was lost (the
//! job thread is stopped and records nothing: the job belongs to another
//! attempt now). The same loop reclaims the jobs of any process whose lease
//! ran out. The whole of this is the same in `quadtune serve` and
//! `quadtune worker`: the latter is this module without the HTTP service.

use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore};
use tokio::task::JoinHandle;

use super::engine::{PreparedJob, RunOutcome, RunProgress};
use super::hub::JobEvent;
use super::{AppState, PROGRESS_WRITES_PER_SECOND, artefact, wait_shutdown};
use crate::store::{
    Finish, JobProgress, JobRecord, JobStatus, JobStore, Lease, RunFile, WorkerInfo,
};

/// When nothing woke the dispatcher, it looks at the queue this often anyway:
/// rarely while a change feed announces every queued job (PostgreSQL's
/// NOTIFY, [`super::changes`]), often without one, where a job submitted by
/// another process (several `worker`s on one SQLite file, or a PostgreSQL
/// feed that is down) is found only by looking. A look at an empty queue is
/// one short write transaction that finds no row (claim p50 about 1 ms on
/// SQLite, `cargo bench --bench scale`).
const IDLE_POLL_WITH_FEED: Duration = Duration::from_secs(5);
const IDLE_POLL_WITHOUT_FEED: Duration = Duration::from_millis(250);

fn idle_poll(state: &AppState) -> Duration {
    if state.changes_live.load(Ordering::SeqCst) {
        IDLE_POLL_WITH_FEED
    } else {
        IDLE_POLL_WITHOUT_FEED
    }
}
/// Progress events to subscribers, at most one per this interval (and the last).
const PUBLISH_INTERVAL: Duration = Duration::from_millis(100);

/// A job thread of this process.
#[derive(Debug)]
pub(crate) struct RunningJob {
    pub attempt: u32,
    /// Polled by the engine.
    pub cancel: AtomicBool,
    /// Set with `cancel` when a user cancelled (rather than a shutdown).
    pub user_cancel: AtomicBool,
    /// Set with `cancel` when the heartbeat found the lease gone: the job
    /// thread then records nothing.
    pub lost: AtomicBool,
}

/// This process as a worker: who claims, for how long, how often it renews.
#[derive(Debug, Clone)]
pub(crate) struct Node {
    pub info: WorkerInfo,
    /// Each claim and each heartbeat hold the job this long.
    pub lease: Duration,
    /// Time between two heartbeats (shorter than `lease`).
    pub heartbeat: Duration,
    /// See [`crate::store::JobStore::reclaim_expired`].
    pub max_attempts: u32,
}

impl Node {
    /// A new worker identity for this process: unique even when a pid is
    /// reused, since a restarted process must not inherit the old leases.
    pub(crate) fn new(lease: Duration, heartbeat: Duration, max_attempts: u32) -> Self {
        let host = hostname();
        let pid = std::process::id();
        Node {
            info: WorkerInfo {
                id: format!("{host}-{pid}-{:08x}", rand::random::<u32>()),
                host,
                pid,
            },
            lease,
            heartbeat,
            max_attempts,
        }
    }
}

/// The host's name (Linux), else `localhost`: only compared with itself, to
/// find workers of this host.
fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "localhost".to_owned())
}

/// True only when a process `pid` of this host surely does not exist
/// (Linux's `/proc`); anywhere else nothing is known and the lease has to
/// expire on its own.
fn process_gone(pid: u32) -> bool {
    let proc = Path::new("/proc");
    proc.join("self").exists() && !proc.join(pid.to_string()).exists()
}

/// At start, before the first claim: the workers of this host whose process
/// is gone (a SIGKILLed or crashed `serve` or `worker`) give up their leases
/// now, then every expired lease is reclaimed. A restarted single node thus
/// runs its interrupted jobs again at once, while live jobs of other
/// processes (on this host or another) keep running.
pub(crate) fn recover(
    store: &dyn JobStore,
    node: &Node,
) -> Result<crate::store::Recovery, crate::store::StoreError> {
    let me = &node.info;
    for seen in store.workers()? {
        let w = &seen.worker;
        // Our own pid under another id was a previous process (a container
        // restarted with the same pid): gone as well.
        let gone = w.pid == me.pid || process_gone(w.pid);
        if w.id != me.id && w.host == me.host && gone {
            tracing::info!(worker = %w.id, "releasing the leases of a worker of this host that is gone");
            store.release_worker(&w.id)?;
        }
    }
    store.reclaim_expired(node.max_attempts)
}

/// Logs what a reclaim did.
pub(crate) fn log_recovery(recovery: &crate::store::Recovery, max_attempts: u32) {
    if !recovery.requeued.is_empty() || !recovery.cancelled.is_empty() {
        tracing::info!(
            "{} interrupted job(s) re-queued (each resumes from its last checkpoint, or starts again where it has none), {} cancelled",
            recovery.requeued.len(),
            recovery.cancelled.len()
        );
    }
    for id in &recovery.failed {
        tracing::warn!("job {id} failed: interrupted on each of its {max_attempts} attempts");
    }
}

/// Every heartbeat: renew this process's registration and the leases of its
/// running jobs (acting on the answers), then reclaim expired leases, until
/// shutdown. Each round runs on a blocking thread.
pub(crate) async fn maintain(state: Arc<AppState>) {
    let mut shutdown = state.shutdown.clone();
    let every = state.node.heartbeat;
    let mut tick = tokio::time::interval_at(tokio::time::Instant::now() + every, every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = wait_shutdown(&mut shutdown) => return,
            _ = tick.tick() => {}
        }
        let s = state.clone();
        if let Err(e) = tokio::task::spawn_blocking(move || beat(&s)).await {
            tracing::error!("heartbeat: {e}");
        }
    }
}

fn beat(state: &AppState) {
    let node = &state.node;
    if state.slots > 0
        && let Err(e) = state.store.register_worker(&node.info)
    {
        tracing::warn!("cannot renew this worker's registration: {e}");
    }
    let running: Vec<(String, Arc<RunningJob>)> = state
        .workers
        .map()
        .iter()
        .map(|(id, job)| (id.clone(), job.clone()))
        .collect();
    for (id, job) in running {
        match state
            .store
            .heartbeat(&id, job.attempt, &node.info.id, node.lease)
        {
            Ok(Lease::Held) => {}
            Ok(Lease::CancelRequested) => {
                job.user_cancel.store(true, Ordering::SeqCst);
                job.cancel.store(true, Ordering::SeqCst);
            }
            Ok(Lease::Lost) => {
                tracing::warn!(job = %id, attempt = job.attempt, "lease lost: stopping the job, which records nothing more");
                job.lost.store(true, Ordering::SeqCst);
                job.cancel.store(true, Ordering::SeqCst);
            }
            Err(e) => tracing::warn!(job = %id, "cannot renew the lease: {e}"),
        }
    }
    match state.store.reclaim_expired(node.max_attempts) {
        Ok(recovery) => {
            log_recovery(&recovery, node.max_attempts);
            for id in recovery
                .requeued
                .iter()
                .chain(&recovery.cancelled)
                .chain(&recovery.failed)
            {
                state.hub.publish(id, JobEvent::Status);
            }
        }
        Err(e) => tracing::warn!("cannot reclaim expired leases: {e}"),
    }
}

#[derive(Debug, Default)]
pub(crate) struct Workers {
    running: Mutex<HashMap<String, Arc<RunningJob>>>,
    shutting_down: AtomicBool,
    /// Wakes the dispatcher: a job was submitted, or shutdown began.
    pub wake: Notify,
}

impl Workers {
    fn map(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<RunningJob>>> {
        self.running.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(crate) fn shutting_down(&self) -> bool {
        self.shutting_down.load(Ordering::SeqCst)
    }

    /// Job `id` runs in this process (its events come through the hub).
    pub(crate) fn runs(&self, id: &str) -> bool {
        self.map().contains_key(id)
    }

    pub(crate) fn running_count(&self) -> usize {
        self.map().len()
    }

    /// A user cancelled job `id`: true when it runs here and was told to stop.
    pub(crate) fn cancel(&self, id: &str) -> bool {
        match self.map().get(id) {
            Some(job) => {
                job.user_cancel.store(true, Ordering::SeqCst);
                job.cancel.store(true, Ordering::SeqCst);
                true
            }
            None => false,
        }
    }

    fn cancel_all_for_shutdown(&self) {
        for job in self.map().values() {
            job.cancel.store(true, Ordering::SeqCst);
        }
    }
}

/// Claims queued jobs and starts them, until shutdown.
pub(crate) async fn dispatch(state: Arc<AppState>) {
    let slots = Arc::new(Semaphore::new(state.slots));
    let mut shutdown = state.shutdown.clone();
    loop {
        if state.workers.shutting_down() {
            return;
        }
        let permit = tokio::select! {
            biased;
            _ = wait_shutdown(&mut shutdown) => return,
            p = slots.clone().acquire_owned() => match p {
                Ok(p) => p,
                Err(_) => return,
            },
            // All slots busy: a wake-up only matters for the shutdown check.
            _ = state.workers.wake.notified() => continue,
        };
        let store = state.store.clone();
        let (worker, lease) = (state.node.info.id.clone(), state.node.lease);
        let claimed = tokio::task::spawn_blocking(move || store.claim_next(&worker, lease)).await;
        match claimed {
            Ok(Ok(Some(job))) => {
                if state.workers.shutting_down() || *shutdown.borrow() {
                    requeue_blocking(&state, job.id, job.attempt).await;
                    return;
                }
                start(state.clone(), job, permit).await;
            }
            Ok(Ok(None)) => {
                drop(permit);
                tokio::select! {
                    _ = wait_shutdown(&mut shutdown) => return,
                    _ = state.workers.wake.notified() => {}
                    _ = tokio::time::sleep(idle_poll(&state)) => {}
                }
            }
            Ok(Err(e)) => {
                tracing::error!("cannot claim a job: {e}");
                drop(permit);
                tokio::select! {
                    _ = wait_shutdown(&mut shutdown) => return,
                    _ = state.workers.wake.notified() => {}
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                }
            }
            Err(e) => {
                tracing::error!("cannot claim a job: {e}");
                drop(permit);
            }
        }
    }
}

async fn requeue_blocking(state: &Arc<AppState>, id: String, attempt: u32) {
    let s = state.clone();
    let r = tokio::task::spawn_blocking(move || {
        let r = s.store.requeue(&id, attempt);
        (id, r)
    })
    .await;
    match r {
        Ok((id, Ok(_))) => state.hub.publish(&id, JobEvent::Status),
        Ok((id, Err(e))) => tracing::error!(job = %id, "cannot re-queue the job: {e}"),
        Err(e) => tracing::error!("cannot re-queue a job: {e}"),
    }
}

async fn start(state: Arc<AppState>, job: JobRecord, permit: OwnedSemaphorePermit) {
    let handle = Arc::new(RunningJob {
        attempt: job.attempt,
        cancel: AtomicBool::new(false),
        user_cancel: AtomicBool::new(false),
        lost: AtomicBool::new(false),
    });
    let id = job.id.clone();
    let attempt = job.attempt;
    state.workers.map().insert(id.clone(), handle.clone());
    state
        .metrics
        .jobs_started_total
        .fetch_add(1, Ordering::Relaxed);
    let thread_state = state.clone();
    let spawned = std::thread::Builder::new()
        .name(format!("quadtune-job-{}", &id[..id.len().min(8)]))
        .spawn(move || {
            let _permit = permit;
            let id = job.id.clone();
            run_job(&thread_state, job, &handle);
            // Only this attempt's entry: after a lost lease this process may
            // already run the job's next attempt.
            let mut running = thread_state.workers.map();
            if running.get(&id).is_some_and(|j| Arc::ptr_eq(j, &handle)) {
                running.remove(&id);
            }
        });
    if let Err(e) = spawned {
        tracing::error!(job = %id, "cannot start a thread for the job: {e}");
        state.workers.map().remove(&id);
        requeue_blocking(&state, id, attempt).await;
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
}

/// Throttles database progress writes and feeds the metrics.
struct Tracker {
    last_evaluations: u64,
    /// The evaluations this attempt started from (the last restored
    /// count): its rate counts those after it.
    base: u64,
    last_report: Instant,
    last_write: Option<Instant>,
    last_publish: Option<Instant>,
    last: Option<JobProgress>,
    /// Evaluations not yet published: `(number, cost)`.
    recent: Vec<(u64, f64)>,
}

/// At most this many evaluations ride on one progress event; a faster
/// engine leaves gaps in the live plot rather than growing the buffer.
const MAX_RECENT: usize = 4096;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_owned()
    }
}

/// An empty run directory: a job that runs again starts from scratch.
fn fresh_dir(dir: &Path) -> std::io::Result<()> {
    match std::fs::remove_dir_all(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    crate::store::private_dir(dir)
}

enum Decision {
    Finish(Finish),
    Requeue,
}

/// The body of a job thread: runs the engine, then records how it ended.
fn run_job(state: &AppState, job: JobRecord, handle: &RunningJob) {
    // Everything this job's thread logs carries its id and attempt.
    let _span = tracing::info_span!("job", id = %job.id, attempt = job.attempt).entered();
    tracing::info!("started");
    let id = job.id.as_str();
    let attempt = job.attempt;
    // A cancel may have been committed between the claim and this thread
    // appearing in `running`.
    let cancelled = state.store.get(id).ok().flatten();
    if cancelled.is_some_and(|current| current.cancel_requested) {
        handle.user_cancel.store(true, Ordering::SeqCst);
        handle.cancel.store(true, Ordering::SeqCst);
    }
    if state.workers.shutting_down() && !handle.user_cancel.load(Ordering::SeqCst) {
        record(state, id, attempt, Decision::Requeue, None, &[]);
        return;
    }
    // A job that cannot even start fails with the reason, and is not retried.
    let fail = |error: String| {
        record(
            state,
            id,
            attempt,
            Decision::Finish(Finish::Failed { error }),
            None,
            &[],
        );
    };
    let prepared: PreparedJob = match serde_json::from_value(job.request.clone()) {
        Ok(p) => p,
        Err(e) => {
            fail(format!("the stored request cannot be read: {e}"));
            return;
        }
    };
    let Some(run_dir) = state.run_dir(id) else {
        fail("invalid job id".to_owned());
        return;
    };
    if let Err(e) = fresh_dir(&run_dir) {
        let error = format!("cannot create the run directory: {e}");
        tracing::error!("{error}");
        fail(error);
        return;
    }
    state.hub.publish(id, JobEvent::Status);

    let started = Instant::now();
    let write_interval = Duration::from_secs(1) / PROGRESS_WRITES_PER_SECOND.max(1);
    let tracker = Mutex::new(Tracker {
        last_evaluations: 0,
        base: 0,
        last_report: started,
        last_write: None,
        last_publish: None,
        last: None,
        recent: Vec::new(),
    });
    let progress = |p: RunProgress| {
        let now = Instant::now();
        let mut t = lock(&tracker);
        let delta = p.evaluations.saturating_sub(t.last_evaluations);
        if p.restored {
            // An earlier attempt's evaluations: the count starts there.
            t.last_evaluations = p.evaluations;
            t.base = p.evaluations;
            t.last_report = now;
        } else if delta > 0 {
            let each = now.duration_since(t.last_report).as_secs_f64() / delta as f64;
            state
                .metrics
                .evaluations_total
                .fetch_add(delta, Ordering::Relaxed);
            state.metrics.job_evaluation.observe_n(each, delta);
            t.last_evaluations = p.evaluations;
            t.last_report = now;
        }
        let jp = p.job_progress(t.base);
        t.last = Some(jp);
        if let Some(c) = p.cost.filter(|c| c.is_finite())
            && t.recent.len() < MAX_RECENT
        {
            t.recent.push((p.evaluations, c));
        }
        if (p.restored
            || t.last_write
                .is_none_or(|w| now.duration_since(w) >= write_interval))
            && !handle.lost.load(Ordering::SeqCst)
        {
            t.last_write = Some(now);
            if let Err(e) = state.store.update_progress(id, attempt, jp) {
                tracing::warn!("cannot record progress: {e}");
            }
        }
        // Engines may report every evaluation; watchers need a few a second.
        let publish = p.restored
            || jp.evaluations >= jp.budget
            || t.last_publish
                .is_none_or(|w| now.duration_since(w) >= PUBLISH_INTERVAL);
        let recent = if publish {
            t.last_publish = Some(now);
            std::mem::take(&mut t.recent)
        } else {
            Vec::new()
        };
        drop(t);
        if publish {
            state.hub.publish(
                id,
                JobEvent::Progress {
                    evaluations: jp.evaluations,
                    attempt_base_evaluations: jp.attempt_base_evaluations,
                    budget: jp.budget,
                    best_cost: jp.best_cost,
                    hypervolume: p.hypervolume.filter(|h| h.is_finite()),
                    restart: p.restart,
                    proposals: p.proposals,
                    elapsed_seconds: started.elapsed().as_secs_f64(),
                    recent,
                },
            );
        }
    };

    let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| {
        state.engine.run(
            &prepared,
            &run_dir,
            &progress,
            &handle.cancel,
            &super::engine::JobCheckpoints::new(state.store.as_ref(), id, attempt),
        )
    }));
    let last = lock(&tracker).last;
    if handle.lost.load(Ordering::SeqCst) {
        // Another attempt owns the job now (or will): any write would be
        // fenced anyway, and its events are that attempt's to send.
        tracing::warn!("stopped after losing its lease; nothing recorded");
        return;
    }
    let user_cancel = handle.user_cancel.load(Ordering::SeqCst);
    let decision = match outcome {
        Ok(Ok(RunOutcome::Succeeded { best_cost })) => {
            Decision::Finish(Finish::Succeeded { best_cost })
        }
        _ if user_cancel => Decision::Finish(Finish::Cancelled),
        _ if state.workers.shutting_down() => Decision::Requeue,
        Ok(Ok(RunOutcome::Cancelled)) => Decision::Finish(Finish::Failed {
            error: "the engine stopped without being asked to".to_owned(),
        }),
        Ok(Err(error)) => Decision::Finish(Finish::Failed {
            error: error.to_string(),
        }),
        Err(panic) => Decision::Finish(Finish::Failed {
            error: format!("the engine panicked: {}", panic_message(panic.as_ref())),
        }),
    };
    // What the run left goes into the store with its end, so that any API
    // node can serve it; a run whose directory cannot be read has nothing
    // to serve and fails.
    let (decision, files) = match decision {
        Decision::Finish(finish) => match artefact::collect(&run_dir) {
            Ok(files) => (Decision::Finish(finish), files),
            Err(e) => {
                let error = format!("cannot read its run directory: {e}");
                tracing::error!("{error}");
                (Decision::Finish(Finish::Failed { error }), Vec::new())
            }
        },
        requeue => (requeue, Vec::new()),
    };
    let kept = !files.is_empty();
    if record(state, id, attempt, decision, last, &files) && kept {
        // This node's run directory is now a whole copy of what the store
        // holds: nothing to bring back for requests here.
        if let Err(e) = artefact::mark_copy(&run_dir, attempt) {
            tracing::warn!("cannot mark its run directory: {e}");
        }
    }
}

/// Retries a store write a few times: a job whose end is not recorded stays
/// `running` until the next start, which reruns it.
fn with_retries<T>(
    what: &str,
    id: &str,
    mut f: impl FnMut() -> Result<T, crate::store::StoreError>,
) -> Result<T, crate::store::StoreError> {
    let mut delay = Duration::from_millis(100);
    for _ in 0..3 {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => {
                tracing::warn!(job = %id, "cannot {what} (retrying): {e}");
                std::thread::sleep(delay);
                delay *= 4;
            }
        }
    }
    f()
}

/// Commits how a run ended (a finish with the run's `files`), then tells
/// the subscribers. True when the job ended so.
fn record(
    state: &AppState,
    id: &str,
    attempt: u32,
    decision: Decision,
    last: Option<JobProgress>,
    files: &[RunFile],
) -> bool {
    match decision {
        Decision::Finish(finish) => match with_retries("record its end", id, || {
            state
                .store
                .finish_with_files(id, attempt, finish.clone(), last, files)
        }) {
            Ok(true) => {
                state.hub.publish(id, JobEvent::End);
                true
            }
            Ok(false) => {
                tracing::warn!("attempt {attempt} is no longer current");
                false
            }
            Err(e) => {
                tracing::error!("cannot record its end: {e}");
                false
            }
        },
        Decision::Requeue => {
            match with_retries("re-queue", id, || state.store.requeue(id, attempt)) {
                Ok(Some(JobStatus::Cancelled)) => state.hub.publish(id, JobEvent::End),
                Ok(Some(_)) => {
                    state
                        .metrics
                        .jobs_requeued_total
                        .fetch_add(1, Ordering::Relaxed);
                    state.hub.publish(id, JobEvent::Status);
                }
                Ok(None) => {
                    tracing::warn!("attempt {attempt} is no longer current")
                }
                Err(e) => tracing::error!("cannot re-queue: {e}"),
            }
            false
        }
    }
}

/// Shutdown: stop claiming, ask running jobs to stop, wait up to `grace`,
/// re-queue whatever did not stop.
pub(crate) async fn stop(
    state: &Arc<AppState>,
    dispatcher: Option<JoinHandle<()>>,
    grace: Duration,
) {
    state.workers.shutting_down.store(true, Ordering::SeqCst);
    state.workers.wake.notify_one();
    state.workers.cancel_all_for_shutdown();
    if let Some(dispatcher) = dispatcher {
        let _ = dispatcher.await;
    }
    // The dispatcher may have started one more job before it saw the flag.
    state.workers.cancel_all_for_shutdown();
    let deadline = tokio::time::Instant::now() + grace;
    while state.workers.running_count() > 0 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let stuck: Vec<(String, u32)> = state
        .workers
        .map()
        .iter()
        .map(|(id, job)| (id.clone(), job.attempt))
        .collect();
    for (id, attempt) in stuck {
        tracing::warn!(job = %id, "did not stop in time; re-queued");
        requeue_blocking(state, id, attempt).await;
    }
    if state.slots > 0 {
        // Gone from the workers seen alive at once, rather than a lease later.
        let s = state.clone();
        match tokio::task::spawn_blocking(move || s.store.release_worker(&s.node.info.id)).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!("cannot unregister this worker: {e}"),
            Err(e) => tracing::warn!("cannot unregister this worker: {e}"),
        }
    }
}
