//! `GET /v1/jobs/{id}/events`: a job's progress as server-sent events.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::extract::State;
use axum::http::HeaderMap;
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

/// Where a stream stands, as the `id` of its `progress` events says it:
/// `ATTEMPT.EVALUATIONS`, the job's attempt and the last evaluation whose
/// cost the client was sent. A client that reconnects sends the last one
/// back as `Last-Event-ID`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct EventId {
    pub attempt: u32,
    pub evaluations: u64,
}

impl EventId {
    fn text(self) -> String {
        format!("{}.{}", self.attempt, self.evaluations)
    }

    /// Two whole numbers, the attempt of at most 10 digits and the
    /// evaluations of at most 20 (larger values than any job's saturate:
    /// they are well-formed, and match no attempt or evaluation).
    fn parse(s: &str) -> Option<Self> {
        let (a, e) = s.split_once('.')?;
        let digits = |t: &str, most: usize| {
            (1..=most).contains(&t.len()) && t.bytes().all(|b| b.is_ascii_digit())
        };
        if !digits(a, 10) || !digits(e, 20) {
            return None;
        }
        // Digits only: parsing fails on overflow alone, which saturates.
        Some(Self {
            attempt: a.parse().unwrap_or(u32::MAX),
            evaluations: e.parse().unwrap_or(u64::MAX),
        })
    }
}

/// The `Last-Event-ID` header, if the client sent one.
fn last_event_id(headers: &HeaderMap) -> Result<Option<EventId>, ApiError> {
    let Some(v) = headers.get("last-event-id") else {
        return Ok(None);
    };
    v.to_str()
        .ok()
        .and_then(EventId::parse)
        .map(Some)
        .ok_or_else(|| {
            ApiError::bad_request(
                "invalid_last_event_id",
                "Last-Event-ID must be ATTEMPT.EVALUATIONS (whole numbers of at most 10 and 20 \
                 digits), the id of a progress event of this stream",
            )
            .with_field("Last-Event-ID")
        })
}

pub(crate) async fn job_events(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    check_job_id(&id)?;
    let resume = last_event_id(&headers)?;
    // Subscribe before reading, so the end cannot slip between the two.
    let sub = state.hub.subscribe(&id);
    let job = load_job(&state, &id).await?;
    let (tx, rx) = mpsc::channel(16);
    tokio::spawn(pump_events(state.clone(), sub, job, resume, tx));
    Ok(Sse::new(ReceiverStream::new(rx))
        .keep_alive(KeepAlive::default())
        .into_response())
}

/// Feeds one SSE connection: a `status` event with the job, `progress` events
/// while it runs, `status` on changes, and `end` with the final job, after
/// which the stream closes. Ends early (without `end`) on server shutdown.
///
/// With `resume` (the client's `Last-Event-ID`) of the job's current
/// attempt or an earlier one, the costs the client has not been sent and
/// the store holds (the history up to the job's last checkpoint) come
/// first, in `progress` events after the `status` one.
///
/// A job that this process runs comes with its costs in its events. Of a
/// job that another process runs the store is the only source: its costs
/// reach the stream as that process checkpoints them, a little behind its
/// progress, and each `progress` event's id says how far they go.
async fn pump_events(
    state: Arc<AppState>,
    mut sub: Subscription,
    job: JobRecord,
    resume: Option<EventId>,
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
    // An id of an earlier attempt too: a job's evaluations are the same in
    // every attempt (the engine is deterministic, and a resumed attempt
    // continues its checkpoint), so a client that followed attempt 1 and
    // reconnects after a restart gets what it missed. An id of a later
    // attempt than the job's is no id of this job's.
    // The last evaluation whose cost the client has (or, on a fresh
    // connection, is not asking for): the id of the next progress event.
    // An id beyond the job's budget is no id of this job's either.
    let mut sent = job.evaluations;
    // Since when a resumed stream has waited for the store to fill the gap
    // before the job's live costs ([`forward_live`]).
    let mut gap = None;
    let resume = resume.filter(|r| r.attempt <= job.attempt && r.evaluations <= job.budget);
    let resumed = resume.is_some();
    if let Some(from) = resume {
        sent = from.evaluations;
        let stored =
            |costs: &[(u64, f64)], through| stored_progress(&job, now_ms(), costs, through);
        if !send_stored(&state, &id, &mut sent, false, &tx, stored).await {
            return;
        }
    }
    let mut attempt = job.attempt;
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
            // With the store's change feed, a hint comes with every change;
            // a slow re-read stays, in case one is lost.
            _ = poll.tick() => (!state.workers.runs(&id) && !state.changes_live.load(Ordering::SeqCst))
                || last_read.elapsed() >= LOCAL_POLL,
            ev = sub.recv() => match ev {
                Ok(JobEvent::Progress { evaluations, attempt_base_evaluations, budget, best_cost, hypervolume, restart, proposals, elapsed_seconds, recent }) => {
                    let live = |costs: &[(u64, f64)], through| {
                        let data = ProgressEvent {
                            id: &id,
                            progress: ProgressView::new(
                                JobStatus::Running, evaluations, attempt_base_evaluations, budget, best_cost, Some(elapsed_seconds),
                            ),
                            hypervolume,
                            restart,
                            proposals,
                            recent: costs,
                        };
                        progress_event(EventId { attempt, evaluations: through }, &data)
                    };
                    if !forward_live(&state, &id, (&mut sent, &mut gap), resumed, (evaluations, &recent), &tx, live).await {
                        return;
                    }
                    false
                }
                Ok(JobEvent::Status | JobEvent::End) => true,
                // This process's own jobs come with their events.
                Ok(JobEvent::Stored) => !state.workers.runs(&id),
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
        attempt = job.attempt;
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
            let stored = |costs: &[(u64, f64)], through| stored_progress(&job, now, costs, through);
            if !send_stored(&state, &id, &mut sent, true, &tx, stored).await {
                return;
            }
        }
    }
}

fn progress_event(at: EventId, data: &ProgressEvent<'_>) -> Result<Event, Infallible> {
    sse_event("progress", data).map(|e| e.id(at.text()))
}

/// A `progress` event of a job as the store has it, with `recent` costs
/// and the id of evaluation `through` (of the job's attempt).
fn stored_progress(
    job: &JobRecord,
    now: i64,
    recent: &[(u64, f64)],
    through: u64,
) -> Result<Event, Infallible> {
    let elapsed = job
        .started_at_ms
        .map(|start| (now.max(start) - start) as f64 / 1000.0);
    let data = ProgressEvent {
        id: &job.id,
        progress: ProgressView::new(
            JobStatus::Running,
            job.evaluations,
            job.attempt_base_evaluations,
            job.budget,
            job.best_cost,
            elapsed,
        ),
        // None is in the store: the live plot of a job run elsewhere
        // has the store's points only.
        hypervolume: None,
        restart: None,
        proposals: None,
        recent,
    };
    let at = EventId {
        attempt: job.attempt,
        evaluations: through,
    };
    progress_event(at, &data)
}

/// Costs per `progress` event of stored ones: a long history goes in
/// several.
const REPLAY_CHUNK: usize = 1000;

/// Sends the costs of evaluations `*sent + 1 ..` that the job's last
/// checkpoint holds (of whichever attempt wrote it: each attempt's
/// evaluations are the same), in `progress` events made by `event(costs,
/// through)`, and moves `*sent` past them. With none to send, `always`
/// still sends one such event, with no costs. False when the client left.
///
/// A store error sends nothing more now; `*sent` stays, so a later call
/// starts from the same place and no cost is skipped.
async fn send_stored(
    state: &Arc<AppState>,
    id: &str,
    sent: &mut u64,
    always: bool,
    tx: &mpsc::Sender<Result<Event, Infallible>>,
    event: impl Fn(&[(u64, f64)], u64) -> Result<Event, Infallible>,
) -> bool {
    let mut any = false;
    loop {
        let (key, from) = (id.to_owned(), *sent);
        let Ok(rows) = db(state, move |s| {
            s.checkpointed_rows(&key, from, REPLAY_CHUNK)
        })
        .await
        else {
            break;
        };
        let Some(&(last, _)) = rows.last() else {
            break;
        };
        let costs: Vec<(u64, f64)> = rows.iter().filter_map(|(_, r)| history_cost(r)).collect();
        // Row `last` is evaluation `last + 1`, its cost a number or not.
        *sent = last + 1;
        if tx.send(event(&costs, *sent)).await.is_err() {
            return false;
        }
        any = true;
        if rows.len() < REPLAY_CHUNK {
            break;
        }
    }
    if always && !any {
        return tx.send(event(&[], *sent)).await.is_ok();
    }
    true
}

/// Forwards a progress event of a job this process runs, its evaluation
/// count and its `recent` costs (those since the event before), to the
/// client, which has the costs through `*sent`.
///
/// A stream that began without `Last-Event-ID` asked for no earlier cost:
/// it gets each event as it is, with the event's count as its id. One that
/// `resumed` gets the costs it lacks, each once: where `recent` begins
/// after `*sent + 1` (what it was sent from the store ends before what this
/// process published since), the store's rows come first, as far as they
/// go, and a gap they cannot fill yet leaves this event's costs out (and
/// `*sent` where it was), so that a later event fills it from a later
/// checkpoint. A gap still open after [`GAP_GRACE`] (`*gap` is since
/// when) is left open: the job writes no checkpoints (nelder-mead, pso,
/// sa, a trade-off run) or cannot, and its later costs would otherwise
/// never reach the client. False when the client left.
async fn forward_live(
    state: &Arc<AppState>,
    id: &str,
    (sent, gap): (&mut u64, &mut Option<tokio::time::Instant>),
    resumed: bool,
    (evaluations, recent): (u64, &[(u64, f64)]),
    tx: &mpsc::Sender<Result<Event, Infallible>>,
    event: impl Fn(&[(u64, f64)], u64) -> Result<Event, Infallible>,
) -> bool {
    if !resumed {
        *sent = (*sent).max(evaluations);
        return tx.send(event(recent, evaluations)).await.is_ok();
    }
    let begins = |sent: u64| recent.first().is_none_or(|&(n, _)| n <= sent + 1);
    if !begins(*sent) && !send_stored(state, id, sent, false, tx, &event).await {
        return false;
    }
    let costs: Vec<(u64, f64)> = if begins(*sent) {
        *gap = None;
        recent.iter().copied().filter(|&(n, _)| n > *sent).collect()
    } else if gap.get_or_insert_with(tokio::time::Instant::now).elapsed() >= GAP_GRACE {
        *gap = None;
        recent.to_vec()
    } else {
        Vec::new()
    };
    if let Some(&(last, _)) = costs.last() {
        *sent = last;
    }
    tx.send(event(&costs, *sent)).await.is_ok()
}

/// `(evaluation number, cost)` of a stored history row (a `HistoryRow` as
/// JSON, whose `index` counts from 0), if its cost is a number.
fn history_cost(row: &str) -> Option<(u64, f64)> {
    #[derive(serde::Deserialize)]
    struct Row {
        index: u64,
        cost: Option<f64>,
    }
    let r: Row = serde_json::from_str(row).ok()?;
    Some((r.index + 1, r.cost.filter(|c| c.is_finite())?))
}

/// How long a resumed stream of a job this process runs waits for the
/// store to fill the gap before the job's live costs. A job that writes
/// checkpoints fills it within a generation (lq-CMA-ES within 0.3 s or
/// so); the live costs of one that writes none begin this much late.
const GAP_GRACE: Duration = Duration::from_secs(5);

/// How often the stream re-reads a job that another process runs.
const REMOTE_POLL: Duration = Duration::from_millis(250);
/// How often it re-reads a job of this process (whose events it gets).
const LOCAL_POLL: Duration = Duration::from_secs(2);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_ids_read_back_and_anything_else_is_refused() {
        let at = EventId {
            attempt: 2,
            evaluations: 240,
        };
        assert_eq!(at.text(), "2.240");
        assert_eq!(EventId::parse(&at.text()), Some(at));
        for bad in [
            "",
            "2",
            "2.",
            ".240",
            "2.240.1",
            "-1.3",
            "2.24a",
            " 2.240",
            "12345678901.1",
        ] {
            assert_eq!(EventId::parse(bad), None, "{bad:?}");
        }
        // Well-formed but beyond any job: saturates, matches nothing.
        assert_eq!(
            EventId::parse("9999999999.99999999999999999999"),
            Some(EventId {
                attempt: u32::MAX,
                evaluations: u64::MAX
            })
        );
    }

    #[test]
    fn history_rows_give_their_evaluation_number_and_cost() {
        // Rows as the service stores them: `tune::HistoryRow` as JSON.
        let row = |index, cost| {
            serde_json::to_string(&crate::tune::HistoryRow {
                index,
                cost,
                parts: vec![cost],
                values: vec![1.0],
                objectives: Vec::new(),
                hypervolume: None,
                restart: Default::default(),
                proposal: false,
            })
            .unwrap()
        };
        assert_eq!(history_cost(&row(0, 0.5)), Some((1, 0.5)));
        assert_eq!(history_cost(&row(41, 2e-5)), Some((42, 2e-5)));
        // NaN costs are stored as null: no point to plot.
        assert_eq!(history_cost(&row(4, f64::NAN)), None);
        assert_eq!(history_cost("not json"), None);
    }
}
