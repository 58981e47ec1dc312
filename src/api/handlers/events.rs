//! `GET /v1/jobs/{id}/events`: a job's progress as server-sent events.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::State;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;

use super::super::error::ApiError;
use super::super::extract::{ApiPath, NoQueryParams};
use super::super::hub::{JobEvent, Subscription};
use super::super::time::now_ms;
use super::super::views::{JobView, ProgressEvent, ProgressView};
use super::super::{AppState, wait_shutdown};
use super::{AppStateRef, check_job_id, db, load_job};
use crate::store::{JobRecord, JobStatus};

fn sse_event(name: &str, data: &impl serde::Serialize) -> Result<Event, Infallible> {
    let text = serde_json::to_string(data).expect("a view serialises");
    Ok(Event::default().event(name).data(text))
}

pub(crate) async fn job_events(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    check_job_id(&id)?;
    // Subscribe before reading, so the end cannot slip between the two.
    let sub = state.hub.subscribe(&id);
    let job = load_job(&state, &id).await?;
    let (tx, rx) = mpsc::channel(16);
    tokio::spawn(pump_events(state.clone(), sub, job, tx));
    Ok(Sse::new(ReceiverStream::new(rx))
        .keep_alive(KeepAlive::default())
        .into_response())
}

/// Feeds one SSE connection: a `status` event with the job, `progress` events
/// while it runs, `status` on changes, and `end` with the final job, after
/// which the stream closes. Ends early (without `end`) on server shutdown.
async fn pump_events(
    state: Arc<AppState>,
    mut sub: Subscription,
    job: JobRecord,
    tx: mpsc::Sender<Result<Event, Infallible>>,
) {
    let id = job.id.clone();
    let mut shutdown = state.shutdown.clone();
    let first = JobView::new(&job, now_ms());
    if job.status.is_terminal() {
        let _ = tx.send(sse_event("status", &first)).await;
        let _ = tx.send(sse_event("end", &first)).await;
        return;
    }
    if tx.send(sse_event("status", &first)).await.is_err() {
        return;
    }
    let mut last_status = job.status;
    // What the last progress event read from the store said, so that a job
    // of another process sends each change once.
    let mut last_progress = (
        job.attempt,
        job.evaluations,
        job.best_cost.map(f64::to_bits),
    );
    // Events are hints; a re-read also catches changes made elsewhere: every
    // `REMOTE_POLL` while another process runs the job (the store is then
    // the only source of its progress), else every `LOCAL_POLL`.
    let mut poll = tokio::time::interval(REMOTE_POLL);
    poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    poll.tick().await;
    let mut last_read = tokio::time::Instant::now();
    loop {
        let reread = tokio::select! {
            _ = wait_shutdown(&mut shutdown) => return,
            _ = tx.closed() => return,
            _ = poll.tick() => !state.workers.runs(&id) || last_read.elapsed() >= LOCAL_POLL,
            ev = sub.recv() => match ev {
                Ok(JobEvent::Progress { evaluations, budget, best_cost, hypervolume, restart, elapsed_seconds, recent }) => {
                    let data = ProgressEvent {
                        id: &id,
                        progress: ProgressView::new(
                            JobStatus::Running, evaluations, budget, best_cost, Some(elapsed_seconds),
                        ),
                        hypervolume,
                        restart,
                        recent: &recent,
                    };
                    if tx.send(sse_event("progress", &data)).await.is_err() {
                        return;
                    }
                    false
                }
                Ok(JobEvent::Status | JobEvent::End) => true,
                Err(broadcast::error::RecvError::Lagged(_)) => true,
                Err(broadcast::error::RecvError::Closed) => return,
            },
        };
        if !reread {
            continue;
        }
        let key = id.clone();
        last_read = tokio::time::Instant::now();
        let job = match db(&state, move |s| s.get(&key)).await {
            Ok(Some(job)) => job,
            Ok(None) => return,
            Err(_) => continue,
        };
        let now = now_ms();
        let data = JobView::new(&job, now);
        if job.status.is_terminal() {
            let _ = tx.send(sse_event("end", &data)).await;
            return;
        }
        if job.status != last_status {
            last_status = job.status;
            if tx.send(sse_event("status", &data)).await.is_err() {
                return;
            }
        }
        let progress = (
            job.attempt,
            job.evaluations,
            job.best_cost.map(f64::to_bits),
        );
        if job.status == JobStatus::Running && progress != last_progress && !state.workers.runs(&id)
        {
            last_progress = progress;
            let elapsed = job
                .started_at_ms
                .map(|start| (now.max(start) - start) as f64 / 1000.0);
            let data = ProgressEvent {
                id: &id,
                progress: ProgressView::new(
                    JobStatus::Running,
                    job.evaluations,
                    job.budget,
                    job.best_cost,
                    elapsed,
                ),
                // None of these is in the store: the live plot of a job run
                // elsewhere has the store's points only.
                hypervolume: None,
                restart: None,
                recent: &[],
            };
            if tx.send(sse_event("progress", &data)).await.is_err() {
                return;
            }
        }
    }
}

/// How often the stream re-reads a job that another process runs.
const REMOTE_POLL: Duration = Duration::from_millis(250);
/// How often it re-reads a job of this process (whose events it gets).
const LOCAL_POLL: Duration = Duration::from_secs(2);
