//! Follows the store's change feed ([`JobStore::changes`]): each job another
//! process changes becomes a [`JobEvent::Stored`] hint to that job's event
//! streams (on an API node), which then re-read it at once, and each job
//! that becomes queued wakes the dispatcher (on a node that runs jobs), which
//! then claims it at once instead of at its next idle poll. With no feed
//! (SQLite), or while it is broken, streams and dispatcher poll the store
//! instead; [`AppState::changes_live`] says which.
//!
//! The feed blocks on its connection, so it runs on a thread of its own,
//! never on the async runtime; it notices shutdown within [`WAIT`].

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use super::AppState;
use super::hub::JobEvent;
use crate::store::Change;

/// How long one wait for a notification lasts (and so how late shutdown
/// is noticed).
const WAIT: Duration = Duration::from_millis(500);
/// The pause before opening a broken feed again.
const RETRY: Duration = Duration::from_secs(1);

/// Starts following the store's changes on a thread, if the store has a
/// feed; the thread ends when `state.shutdown` says so.
pub(crate) fn follow(state: Arc<AppState>) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("store-changes".into())
        .spawn(move || run(&state))
}

fn run(state: &AppState) {
    let stopped = || *state.shutdown.borrow();
    let mut warned = false;
    while !stopped() {
        let mut feed = match state.store.changes() {
            Ok(Some(feed)) => feed,
            Ok(None) => return,
            Err(e) => {
                if !warned {
                    tracing::warn!("store change feed: {e}; event streams poll the store");
                    warned = true;
                }
                std::thread::sleep(RETRY);
                continue;
            }
        };
        state.changes_live.store(true, Ordering::SeqCst);
        if warned {
            tracing::info!("store change feed is back");
            warned = false;
        }
        while !stopped() {
            match feed.next(WAIT) {
                Ok(Some(Change::Job(id))) => state.hub.publish(&id, JobEvent::Stored),
                Ok(Some(Change::Queued(_))) => state.workers.wake.notify_one(),
                Ok(None) => {}
                Err(e) => {
                    tracing::warn!("store change feed: {e}; event streams poll the store");
                    warned = true;
                    break;
                }
            }
        }
        // Until the feed is back, streams must not wait for hints.
        state.changes_live.store(false, Ordering::SeqCst);
    }
}
