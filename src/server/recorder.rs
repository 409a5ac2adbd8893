//! Persists the engine's runs: consumes [`RunEvent`]s off the control loop
//! and writes them to SQLite in batches — every second, or every 64 rows,
//! whichever comes first — so a slow disk delays this task, never a tick.
//!
//! A failed write (disk full, I/O error) keeps its rows and retries them once
//! a second (not per arriving row), up to [`RETRY_ROWS`] rows (about an hour of one run);
//! beyond that the oldest are dropped and counted
//! (`smagrip_samples_dropped_total`). Every failure is recorded in the
//! store's health, which `/readyz`, the metrics and the event stream report.

use super::store::{self, Store};
use crate::engine::RunEvent;
use crate::recording::RecordingRow;
use std::collections::HashMap;
use tokio::sync::mpsc;

/// What the recorder needs to label a run.
#[derive(Debug, Clone)]
pub struct RunLabels {
    pub backend: String,
    pub plant: String,
}

/// Rows kept for retry while the database refuses writes.
pub const RETRY_ROWS: usize = 8192;

pub async fn record_runs(
    mut rx: mpsc::Receiver<RunEvent>,
    store: Store,
    labels: RunLabels,
    dropped: prometheus::IntCounter,
) {
    // Engine run number → (database id, engine time of the run's start).
    let mut ids: HashMap<u64, (i64, f64)> = HashMap::new();
    let mut pending: Vec<(i64, RecordingRow)> = Vec::new();
    // A fixed one-second cadence, however steadily rows arrive: a crash loses at most ~1 s.
    let mut flush_every = tokio::time::interval(std::time::Duration::from_secs(1));
    flush_every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // While writes fail, retry on the cadence only: a failing write per arriving
    // row would slow this task until the loop's queue to it overflows.
    let mut failing = false;
    loop {
        let event = tokio::select! {
            e = rx.recv() => e,
            _ = flush_every.tick() => {
                failing = !flush(&store, &mut pending, &dropped).await;
                continue;
            }
        };
        let Some(event) = event else {
            flush(&store, &mut pending, &dropped).await;
            break;
        };
        match event {
            RunEvent::Started {
                run,
                t_s,
                setpoint_c,
                controller,
            } => {
                failing = !flush(&store, &mut pending, &dropped).await;
                let (backend, plant, ctl) = (
                    labels.backend.clone(),
                    labels.plant.clone(),
                    controller.to_string(),
                );
                match store
                    .write("run", move |c| {
                        store::begin_run(c, &ctl, &backend, &plant, setpoint_c)
                    })
                    .await
                {
                    Ok(id) => {
                        ids.insert(run, (id, t_s));
                    }
                    // Its rows have nowhere to go: each is counted as dropped below.
                    Err(e) => tracing::error!("cannot record run: {e}"),
                }
            }
            RunEvent::Row { run, mut row } => {
                if let Some(&(id, start_s)) = ids.get(&run) {
                    // Recordings count time from the start of their run.
                    row.t_s -= start_s;
                    pending.push((id, row));
                    if pending.len() >= 64 && !failing {
                        failing = !flush(&store, &mut pending, &dropped).await;
                    }
                } else {
                    dropped.inc();
                }
            }
            RunEvent::Ended { run, .. } => {
                failing = !flush(&store, &mut pending, &dropped).await;
                if let Some((id, _)) = ids.remove(&run)
                    && let Err(e) = store
                        .write("run", move |c| store::end_run(c, id, "ended"))
                        .await
                {
                    tracing::error!("cannot end run {id}: {e}");
                }
            }
        }
    }
}

/// Write the pending rows in one transaction. On failure they stay pending
/// (the oldest beyond [`RETRY_ROWS`] are dropped and counted). `false`: the write failed.
async fn flush(
    store: &Store,
    pending: &mut Vec<(i64, RecordingRow)>,
    dropped: &prometheus::IntCounter,
) -> bool {
    if pending.is_empty() {
        return true;
    }
    let batch = pending.clone();
    let result = store
        .write("samples", move |c| {
            let tx = c.transaction()?;
            for run in batch.chunk_by(|a, b| a.0 == b.0) {
                let rows: Vec<RecordingRow> = run.iter().map(|(_, r)| *r).collect();
                store::insert_rows(&tx, run[0].0, &rows)?;
            }
            tx.commit()
        })
        .await;
    match result {
        Ok(()) => {
            pending.clear();
            true
        }
        Err(_) => {
            if pending.len() > RETRY_ROWS {
                let excess = pending.len() - RETRY_ROWS;
                pending.drain(..excess);
                dropped.inc_by(excess as u64);
            }
            // Logged (once per failure episode) and counted by the store's health.
            false
        }
    }
}
