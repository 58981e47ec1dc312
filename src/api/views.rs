//! What a job looks like on the wire, and the identifiers the API accepts.

use serde::Serialize;
use serde_json::Value;

use super::time::rfc3339_ms;
use crate::store::{JobRecord, JobStatus};

/// A new job id: 128 random bits as 32 lowercase hex digits.
pub(crate) fn new_job_id() -> String {
    format!("{:032x}", rand::random::<u128>())
}

/// Exactly what [`new_job_id`] makes; anything else is not a job.
pub(crate) fn is_job_id(s: &str) -> bool {
    s.len() == 32 && s.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

/// Objective names and export formats: `[a-z0-9_-]{1,64}`.
pub(crate) use crate::tune::objective::is_identifier;

/// Progress with rates: part of `GET /v1/jobs/{id}` and of the `progress`
/// events (the contract's `Progress`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct ProgressView {
    pub evaluations: u64,
    pub budget: u64,
    /// `evaluations / budget`, at most 1.
    pub fraction: f64,
    pub best_cost: Option<f64>,
    /// Since the current (or last) attempt started.
    pub elapsed_seconds: Option<f64>,
    /// The attempt's own evaluations over `elapsed_seconds`: not those of
    /// the checkpoint it resumed, which an earlier attempt made.
    pub evaluations_per_second: Option<f64>,
    pub seconds_left: Option<f64>,
}

impl ProgressView {
    /// The progress of a job at `evaluations` whose attempt started from
    /// `attempt_base` (the evaluations of the checkpoint it resumed, else 0)
    /// `elapsed_seconds` ago (or ran that long). No rate while the attempt
    /// has made no evaluation of its own.
    pub(crate) fn new(
        status: JobStatus,
        evaluations: u64,
        attempt_base: u64,
        budget: u64,
        best_cost: Option<f64>,
        elapsed_seconds: Option<f64>,
    ) -> Self {
        let own = evaluations.saturating_sub(attempt_base);
        let rate = match elapsed_seconds {
            Some(t) if t > 0.0 && own > 0 => Some(own as f64 / t),
            _ => None,
        };
        let seconds_left = match status {
            JobStatus::Running => rate.map(|r| budget.saturating_sub(evaluations) as f64 / r),
            JobStatus::Queued => None,
            _ => Some(0.0),
        };
        let fraction = if budget == 0 {
            0.0
        } else {
            (evaluations as f64 / budget as f64).min(1.0)
        };
        Self {
            evaluations,
            budget,
            fraction,
            best_cost: best_cost.filter(|c| c.is_finite()),
            elapsed_seconds,
            evaluations_per_second: rate,
            seconds_left,
        }
    }
}

/// A `progress` event: the job's id, its progress, the hypervolume of a
/// trade-off run, the current run of a restarted CMA-ES, and the costs of
/// the latest evaluations.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct ProgressEvent<'a> {
    pub id: &'a str,
    #[serde(flatten)]
    pub progress: ProgressView,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hypervolume: Option<f64>,
    /// A restarting CMA-ES run's current run and why it began, once it has
    /// restarted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub restart: Option<crate::optim::Restart>,
    /// CMA-ES's model proposals among the evaluations so far, once there is
    /// one (the `model` strategy).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub proposals: Option<u64>,
    /// `[evaluation index, cost]` pairs.
    pub recent: &'a [(u64, f64)],
}

/// A job on the wire (the contract's `Job`): `GET /v1/jobs/{id}`, an item of
/// the list, the answer to a submission, and the `status`/`end` events.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct JobView<'a> {
    pub id: &'a str,
    pub status: JobStatus,
    /// From the stored request, as submitted and resolved.
    pub objective: Option<&'a Value>,
    pub optimizer: Option<&'a Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cmaes_strategy: Option<&'a Value>,
    pub budget: Option<&'a Value>,
    pub seed: Option<&'a Value>,
    pub scenarios: Option<&'a Value>,
    pub sim_seconds_per_eval: Option<&'a Value>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub attempt: u32,
    pub cancel_requested: bool,
    pub error: Option<&'a str>,
    pub best_cost: Option<f64>,
    pub progress: ProgressView,
    pub links: JobLinks,
}

/// Where a job's resources are.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct JobLinks {
    #[serde(rename = "self")]
    pub this: String,
    pub events: String,
    pub cancel: String,
    pub result: String,
    pub history: String,
}

impl<'a> JobView<'a> {
    /// The view of `job`; `now_ms` dates the rate of a running job.
    pub(crate) fn new(job: &'a JobRecord, now_ms: i64) -> Self {
        let elapsed = job.started_at_ms.map(|start| {
            let end = match job.status {
                JobStatus::Running => now_ms,
                _ => job.finished_at_ms.unwrap_or(now_ms),
            };
            (end.max(start) - start) as f64 / 1000.0
        });
        let elapsed = match job.status {
            JobStatus::Queued => None,
            _ => elapsed,
        };
        let req = &job.request;
        let id = job.id.as_str();
        Self {
            id,
            status: job.status,
            objective: req.get("objective_name"),
            optimizer: req.get("optimizer"),
            cmaes_strategy: req.get("cmaes_strategy"),
            budget: req.get("budget"),
            seed: req.get("seed"),
            scenarios: req.get("scenarios"),
            sim_seconds_per_eval: req.get("sim_seconds_per_eval"),
            created_at: rfc3339_ms(job.created_at_ms),
            started_at: job.started_at_ms.map(rfc3339_ms),
            finished_at: job.finished_at_ms.map(rfc3339_ms),
            attempt: job.attempt,
            cancel_requested: job.cancel_requested,
            error: job.error.as_deref(),
            best_cost: job.best_cost.filter(|c| c.is_finite()),
            progress: ProgressView::new(
                job.status,
                job.evaluations,
                job.attempt_base_evaluations,
                job.budget,
                job.best_cost,
                elapsed,
            ),
            links: JobLinks {
                this: format!("/v1/jobs/{id}"),
                events: format!("/v1/jobs/{id}/events"),
                cancel: format!("/v1/jobs/{id}/cancel"),
                result: format!("/v1/jobs/{id}/result"),
                history: format!("/v1/jobs/{id}/history"),
            },
        }
    }
}

/// A page of `GET /v1/jobs`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct JobPage<'a> {
    pub jobs: Vec<JobView<'a>>,
    pub next_cursor: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_identifiers() {
        let id = new_job_id();
        assert!(is_job_id(&id), "{id}");
        assert_ne!(id, new_job_id());
        assert!(!is_job_id("../../etc/passwd"));
        assert!(!is_job_id(&id.to_uppercase()));
        assert!(is_identifier("paper"));
        assert!(is_identifier("step-x_2"));
        for bad in ["", "..", "a/b", "Paper", "a.json", &"a".repeat(65), "é"] {
            assert!(!is_identifier(bad), "{bad:?}");
        }
    }

    #[test]
    fn rates_and_time_left() {
        let p = ProgressView::new(JobStatus::Running, 50, 0, 200, Some(1.0), Some(10.0));
        assert_eq!(p.evaluations_per_second, Some(5.0));
        assert_eq!(p.seconds_left, Some(30.0));
        assert_eq!(p.fraction, 0.25);
        let q = ProgressView::new(JobStatus::Queued, 0, 0, 200, None, None);
        assert_eq!((q.seconds_left, q.evaluations_per_second), (None, None));
        let s = ProgressView::new(JobStatus::Succeeded, 200, 0, 200, Some(0.5), Some(4.0));
        assert_eq!(s.seconds_left, Some(0.0));
        // A cost that is not finite is no cost; the wire has null for it.
        let n = ProgressView::new(JobStatus::Running, 1, 0, 2, Some(f64::INFINITY), Some(1.0));
        let v = serde_json::to_value(&n).unwrap();
        assert!(v["best_cost"].is_null() && v["seconds_left"] == 1.0, "{v}");
    }

    #[test]
    fn a_resumed_attempt_counts_its_own_evaluations_only() {
        // Resumed from a checkpoint of 600 evaluations, 50 more in 10 s: 5/s,
        // not 65/s, and the 350 left take 70 s.
        let p = ProgressView::new(JobStatus::Running, 650, 600, 1000, Some(1.0), Some(10.0));
        assert_eq!(p.evaluations_per_second, Some(5.0));
        assert_eq!(p.seconds_left, Some(70.0));
        assert_eq!((p.evaluations, p.fraction), (650, 0.65));
        // Nothing of its own yet (just restored): no rate, no time left.
        let r = ProgressView::new(JobStatus::Running, 600, 600, 1000, None, Some(0.2));
        assert_eq!((r.evaluations_per_second, r.seconds_left), (None, None));
        // Ended: the rate is still the last attempt's own.
        let s = ProgressView::new(JobStatus::Succeeded, 1000, 600, 1000, Some(0.5), Some(80.0));
        assert_eq!(
            (s.evaluations_per_second, s.seconds_left),
            (Some(5.0), Some(0.0))
        );
    }

    #[test]
    fn a_progress_event_is_the_progress_with_its_id_and_recent_costs() {
        let recent = [(3, 0.5), (4, 0.25)];
        let ev = ProgressEvent {
            id: "ab",
            progress: ProgressView::new(JobStatus::Running, 4, 0, 8, Some(0.25), Some(2.0)),
            hypervolume: None,
            restart: None,
            proposals: None,
            recent: &recent,
        };
        let v = serde_json::to_value(&ev).unwrap();
        assert_eq!(v["id"], "ab");
        assert_eq!(v["evaluations"], 4);
        assert_eq!(v["recent"], serde_json::json!([[3, 0.5], [4, 0.25]]));
        for absent in ["hypervolume", "restart", "proposals"] {
            assert!(
                v.get(absent).is_none(),
                "{absent} absent until it has a value: {v}"
            );
        }
        let with = ProgressEvent {
            hypervolume: Some(1.5),
            restart: None,
            proposals: Some(7),
            ..ev
        };
        let v = serde_json::to_value(&with).unwrap();
        assert_eq!(v["hypervolume"], 1.5);
        assert_eq!(v["proposals"], 7);
    }
}
