//! `GET /metrics` in the Prometheus text format (version 0.0.4), hand-written:
//! a handful of atomics does not need a metrics framework.
//!
//! Jobs by status are read from the store at scrape time (they are durable
//! state, not process state). Counters and histograms are per process and
//! start at zero, as Prometheus expects of a restarted target.
//!
//! Evaluation latency comes from two sources: `source="evaluate"` times each
//! `POST /v1/evaluate`; `source="job"` divides the time between two progress
//! reports of a job by the evaluations they cover (engines report in batches,
//! so this is the mean latency within a batch, observed once per evaluation).

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::store::JobStatus;

/// Upper bounds of the latency buckets, seconds.
const BUCKETS: [f64; 12] = [
    0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0, 60.0,
];

#[derive(Debug, Default)]
pub(crate) struct Histogram {
    /// Non-cumulative counts per bucket; the last is +Inf.
    counts: [AtomicU64; BUCKETS.len() + 1],
    count: AtomicU64,
    sum_micros: AtomicU64,
}

impl Histogram {
    /// `n` observations of `seconds` each.
    pub(crate) fn observe_n(&self, seconds: f64, n: u64) {
        if n == 0 || !seconds.is_finite() || seconds < 0.0 {
            return;
        }
        let i = BUCKETS
            .iter()
            .position(|&b| seconds <= b)
            .unwrap_or(BUCKETS.len());
        self.counts[i].fetch_add(n, Ordering::Relaxed);
        self.count.fetch_add(n, Ordering::Relaxed);
        let micros = (seconds * 1e6 * n as f64).min(u64::MAX as f64) as u64;
        self.sum_micros.fetch_add(micros, Ordering::Relaxed);
    }

    fn render(&self, out: &mut String, name: &str, labels: &str) {
        let mut cumulative = 0u64;
        for (i, bound) in BUCKETS.iter().enumerate() {
            cumulative += self.counts[i].load(Ordering::Relaxed);
            let _ = writeln!(out, "{name}_bucket{{{labels},le=\"{bound}\"}} {cumulative}");
        }
        cumulative += self.counts[BUCKETS.len()].load(Ordering::Relaxed);
        let _ = writeln!(out, "{name}_bucket{{{labels},le=\"+Inf\"}} {cumulative}");
        let sum = self.sum_micros.load(Ordering::Relaxed) as f64 / 1e6;
        let _ = writeln!(out, "{name}_sum{{{labels}}} {sum}");
        let _ = writeln!(
            out,
            "{name}_count{{{labels}}} {}",
            self.count.load(Ordering::Relaxed)
        );
    }
}

#[derive(Debug, Default)]
pub(crate) struct Metrics {
    pub evaluations_total: AtomicU64,
    pub job_evaluation: Histogram,
    pub evaluate_request: Histogram,
    pub jobs_started_total: AtomicU64,
    pub jobs_requeued_total: AtomicU64,
}

/// What the scrape shows besides the process counters.
pub(crate) struct Snapshot<'a> {
    pub counts: &'a [(JobStatus, u64)],
    pub running_here: usize,
    pub slots: usize,
    pub queue_limit: u64,
    /// Worker processes (of any node) seen within a lease.
    pub workers_alive: u64,
}

impl Metrics {
    pub(crate) fn render(&self, s: &Snapshot<'_>) -> String {
        let mut out = String::with_capacity(4096);
        out.push_str("# HELP quadtune_jobs Jobs in the store, by status.\n");
        out.push_str("# TYPE quadtune_jobs gauge\n");
        for (status, n) in s.counts {
            let _ = writeln!(out, "quadtune_jobs{{status=\"{status}\"}} {n}");
        }
        let load = |c: &std::sync::atomic::AtomicU64| c.load(Ordering::Relaxed);
        let scalars: [(&str, &str, &str, u64); 7] = [
            (
                "quadtune_workers_alive",
                "gauge",
                "Worker processes sharing the store (serve with --jobs above 0, and quadtune worker) seen within a lease.",
                s.workers_alive,
            ),
            (
                "quadtune_job_threads",
                "gauge",
                "Jobs running in this process.",
                s.running_here as u64,
            ),
            (
                "quadtune_job_slots",
                "gauge",
                "Jobs this process runs at once, at most.",
                s.slots as u64,
            ),
            (
                "quadtune_queue_limit",
                "gauge",
                "Queued jobs beyond which submissions are refused.",
                s.queue_limit,
            ),
            (
                "quadtune_jobs_started_total",
                "counter",
                "Job runs started by this process.",
                load(&self.jobs_started_total),
            ),
            (
                "quadtune_jobs_requeued_total",
                "counter",
                "Job runs this process stopped and put back in the queue.",
                load(&self.jobs_requeued_total),
            ),
            (
                "quadtune_evaluations_total",
                "counter",
                "Objective evaluations done by jobs of this process.",
                load(&self.evaluations_total),
            ),
        ];
        for (name, kind, help, value) in scalars {
            let _ = writeln!(
                out,
                "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {value}"
            );
        }
        out.push_str(
            "# HELP quadtune_evaluation_duration_seconds Latency of one objective evaluation.\n",
        );
        out.push_str("# TYPE quadtune_evaluation_duration_seconds histogram\n");
        self.job_evaluation.render(
            &mut out,
            "quadtune_evaluation_duration_seconds",
            "source=\"job\"",
        );
        self.evaluate_request.render(
            &mut out,
            "quadtune_evaluation_duration_seconds",
            "source=\"evaluate\"",
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_is_cumulative() {
        let m = Metrics::default();
        m.job_evaluation.observe_n(0.003, 10);
        m.job_evaluation.observe_n(100.0, 1);
        let text = m.render(&Snapshot {
            counts: &[(JobStatus::Queued, 2)],
            running_here: 0,
            slots: 1,
            queue_limit: 10,
            workers_alive: 3,
        });
        assert!(text.contains("\nquadtune_workers_alive 3\n"));
        assert!(text.contains("quadtune_jobs{status=\"queued\"} 2\n"));
        assert!(text.contains(
            "quadtune_evaluation_duration_seconds_bucket{source=\"job\",le=\"0.001\"} 0\n"
        ));
        assert!(text.contains(
            "quadtune_evaluation_duration_seconds_bucket{source=\"job\",le=\"0.005\"} 10\n"
        ));
        assert!(text.contains(
            "quadtune_evaluation_duration_seconds_bucket{source=\"job\",le=\"+Inf\"} 11\n"
        ));
        assert!(text.contains("quadtune_evaluation_duration_seconds_count{source=\"job\"} 11\n"));
    }
}
