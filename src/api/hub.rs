//! In-memory fan-out of job events to `GET /v1/jobs/{id}/events` subscribers.
//!
//! A channel exists only while someone listens: created by the first
//! subscriber, removed when the last one leaves, so jobs nobody watches cost
//! nothing and the map cannot grow without bound. Events are hints, not
//! state: a subscriber that lags (or any `Status`/`End`) re-reads the job from
//! the store, which stays the source of truth. Publishers write the store
//! *before* publishing, and subscribers subscribe *before* their first read,
//! so a subscriber cannot miss the end of a job.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use tokio::sync::broadcast;

/// Events of one job.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum JobEvent {
    Progress {
        evaluations: u64,
        /// Where the attempt started (the evaluations of the checkpoint it
        /// resumed): the rate counts the evaluations after it.
        attempt_base_evaluations: u64,
        budget: u64,
        best_cost: Option<f64>,
        /// A trade-off job's hypervolume so far.
        hypervolume: Option<f64>,
        /// A restarting CMA-ES job's current run, once it has restarted.
        restart: Option<crate::optim::Restart>,
        /// CMA-ES's model proposals so far, once there is one.
        proposals: Option<u64>,
        elapsed_seconds: f64,
        /// `(evaluation number, cost)` of the evaluations reported since the
        /// previous progress event, for a live plot of every evaluation.
        recent: Vec<(u64, f64)>,
    },
    /// The job's status changed (it started, or was re-queued).
    Status,
    /// The job reached a terminal status.
    End,
    /// The store announced that some process changed the job's row
    /// (`api::changes`).
    Stored,
}

const CAPACITY: usize = 64;

#[derive(Debug, Default)]
pub(crate) struct Hub {
    channels: Mutex<HashMap<String, broadcast::Sender<JobEvent>>>,
}

impl Hub {
    pub(crate) fn subscribe(self: &Arc<Self>, id: &str) -> Subscription {
        let mut map = self.channels.lock().unwrap_or_else(|p| p.into_inner());
        let rx = map
            .entry(id.to_owned())
            .or_insert_with(|| broadcast::channel(CAPACITY).0)
            .subscribe();
        Subscription {
            hub: self.clone(),
            id: id.to_owned(),
            rx: Some(rx),
        }
    }

    pub(crate) fn publish(&self, id: &str, event: JobEvent) {
        let map = self.channels.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(tx) = map.get(id) {
            // No receivers left is fine: they are leaving.
            let _ = tx.send(event);
        }
    }

    #[cfg(test)]
    fn len(&self) -> usize {
        self.channels.lock().unwrap().len()
    }
}

/// A receiver that removes its job's channel when it is the last one.
pub(crate) struct Subscription {
    hub: Arc<Hub>,
    id: String,
    rx: Option<broadcast::Receiver<JobEvent>>,
}

impl Subscription {
    pub(crate) async fn recv(&mut self) -> Result<JobEvent, broadcast::error::RecvError> {
        match self.rx.as_mut() {
            Some(rx) => rx.recv().await,
            None => Err(broadcast::error::RecvError::Closed),
        }
    }
}

impl Drop for Subscription {
    fn drop(&mut self) {
        drop(self.rx.take());
        let mut map = self.hub.channels.lock().unwrap_or_else(|p| p.into_inner());
        if map.get(&self.id).is_some_and(|tx| tx.receiver_count() == 0) {
            map.remove(&self.id);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn channels_live_while_subscribed() {
        let hub = Arc::new(Hub::default());
        hub.publish("a", JobEvent::Status); // nobody listens: dropped
        let mut s1 = hub.subscribe("a");
        let s2 = hub.subscribe("a");
        assert_eq!(hub.len(), 1);
        hub.publish("a", JobEvent::End);
        assert_eq!(s1.recv().await.unwrap(), JobEvent::End);
        drop(s2);
        assert_eq!(hub.len(), 1);
        drop(s1);
        assert_eq!(hub.len(), 0);
    }
}
