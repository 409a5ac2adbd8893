//! Cooperative shutdown, in the shape of tokio's mini-redis.
//!
//! The daemon's background tasks (the job runner, the telemetry followers)
//! each hold a [`Shutdown`]: they watch it in their `select!` and, when it
//! fires, finish what they are doing through their normal paths — the job
//! runner records its own unfinished jobs as interrupted, so the stored job
//! and its JSON copy never disagree. Each [`Shutdown`] also holds a clone of
//! a completion sender; [`Coordinator::stop`] signals and then waits until
//! every clone is dropped, i.e. until every task has returned. Nothing is
//! aborted.

use std::time::Duration;
use tokio::sync::{mpsc, watch};

/// A task's view of the stop signal; dropping it tells the coordinator the task is done.
#[derive(Debug, Clone)]
pub struct Shutdown {
    stop: watch::Receiver<bool>,
    _done: mpsc::Sender<()>,
}

impl Shutdown {
    /// Whether the stop signal has been given.
    pub fn is_shutdown(&self) -> bool {
        *self.stop.borrow()
    }

    /// Wait for the stop signal (at once if it was already given).
    pub async fn recv(&mut self) {
        // An error means the coordinator is gone, which is a stop as well.
        let _ = self.stop.wait_for(|stop| *stop).await;
    }
}

/// Gives the stop signal and waits for the tasks.
#[derive(Debug)]
pub struct Coordinator {
    stop: watch::Sender<bool>,
    done_tx: mpsc::Sender<()>,
    done_rx: mpsc::Receiver<()>,
}

impl Default for Coordinator {
    fn default() -> Self {
        let (done_tx, done_rx) = mpsc::channel(1);
        Coordinator {
            stop: watch::channel(false).0,
            done_tx,
            done_rx,
        }
    }
}

impl Coordinator {
    /// A handle for one more task.
    pub fn subscribe(&self) -> Shutdown {
        Shutdown {
            stop: self.stop.subscribe(),
            _done: self.done_tx.clone(),
        }
    }

    /// The bare signal, for handlers that only need to notice it (WebSocket clients, the server).
    pub fn signal(&self) -> watch::Receiver<bool> {
        self.stop.subscribe()
    }

    /// Signal, then wait up to `within` for every subscribed task; false if some did not finish.
    pub async fn stop(self, within: Duration) -> bool {
        let Coordinator {
            stop,
            done_tx,
            mut done_rx,
        } = self;
        let _ = stop.send(true);
        drop(done_tx);
        // recv() yields None once every Shutdown (each holding a sender) is dropped.
        let finished = tokio::time::timeout(within, done_rx.recv()).await.is_ok();
        // Keep the signal alive until here, so late subscribers still see it.
        drop(stop);
        finished
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn stop_waits_for_every_task_to_finish_its_work() {
        let c = Coordinator::default();
        let finished = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        for _ in 0..3 {
            let mut s = c.subscribe();
            let finished = finished.clone();
            tokio::spawn(async move {
                s.recv().await;
                // Clean-up that takes a while.
                tokio::time::sleep(Duration::from_millis(30)).await;
                finished.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            });
        }
        assert!(c.stop(Duration::from_secs(5)).await);
        assert_eq!(finished.load(std::sync::atomic::Ordering::SeqCst), 3);
    }

    #[tokio::test]
    async fn a_task_that_never_finishes_is_reported() {
        let c = Coordinator::default();
        let s = c.subscribe();
        let held = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs(60)).await;
            drop(s);
        });
        assert!(!c.stop(Duration::from_millis(50)).await);
        held.abort();
    }
}
