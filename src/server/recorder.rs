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
use std::collections::{BTreeMap, HashMap};
use tokio::sync::{mpsc, watch};

/// Where an engine run landed in the database.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedRun {
    /// The run's id (`GET /runs/{id}`).
    pub id: i64,
    /// Engine time of the recording's `t_s = 0`.
    pub t0_s: f64,
    /// The last row stored in the database (its run-relative `t_s`).
    pub stored_through_s: Option<f64>,
}

/// A run of the engine: (spring index, that spring's run number).
pub type RunKey = (usize, u64);

/// The most recent runs the recorder has stored, by spring and engine run
/// number (the grasp job runner looks its runs up here).
pub type RunDirectory = watch::Receiver<BTreeMap<RunKey, RecordedRun>>;

/// How many runs [`RunDirectory`] remembers per spring.
const DIRECTORY_RUNS_PER_SPRING: usize = 16;

/// What the recorder needs to label a run.
#[derive(Debug, Clone)]
pub struct RunLabels {
    pub backend: String,
    /// Per spring, in spring order: (name, plant file's name).
    pub springs: Vec<(String, String)>,
}

/// Rows kept for retry while the database refuses writes.
pub const RETRY_ROWS: usize = 8192;

pub async fn record_runs(
    mut rx: mpsc::Receiver<RunEvent>,
    store: Store,
    labels: RunLabels,
    dropped: prometheus::IntCounter,
    directory: watch::Sender<BTreeMap<RunKey, RecordedRun>>,
) {
    // (spring, engine run number) → (database id, engine time of the run's start).
    let mut ids: HashMap<RunKey, (i64, f64)> = HashMap::new();
    let directory_runs = DIRECTORY_RUNS_PER_SPRING * labels.springs.len().max(1);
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
                failing = !flush(&store, &mut pending, &dropped, &directory).await;
                continue;
            }
        };
        let Some(event) = event else {
            flush(&store, &mut pending, &dropped, &directory).await;
            break;
        };
        match event {
            RunEvent::Started {
                spring,
                run,
                t_s,
                setpoint_c,
                controller,
            } => {
                failing = !flush(&store, &mut pending, &dropped, &directory).await;
                let (name, plant) = labels
                    .springs
                    .get(spring)
                    .cloned()
                    .unwrap_or_else(|| (format!("spring{spring}"), "?".into()));
                let (backend, ctl) = (labels.backend.clone(), controller.to_string());
                match store
                    .write("run", move |c| {
                        let label = store::RunLabel {
                            spring: &name,
                            controller: &ctl,
                            backend: &backend,
                            plant: &plant,
                        };
                        store::begin_run(c, &label, setpoint_c)
                    })
                    .await
                {
                    Ok(id) => {
                        ids.insert((spring, run), (id, t_s));
                        directory.send_modify(|runs| {
                            runs.insert(
                                (spring, run),
                                RecordedRun {
                                    id,
                                    t0_s: t_s,
                                    stored_through_s: None,
                                },
                            );
                            // Forget the oldest (the lowest database id) beyond the bound.
                            while runs.len() > directory_runs {
                                let oldest = runs.iter().min_by_key(|(_, r)| r.id).map(|(k, _)| *k);
                                if let Some(k) = oldest {
                                    runs.remove(&k);
                                }
                            }
                        });
                    }
                    // Its rows have nowhere to go: each is counted as dropped below.
                    Err(e) => tracing::error!("cannot record run: {e}"),
                }
            }
            RunEvent::Row {
                spring,
                run,
                mut row,
            } => {
                if let Some(&(id, start_s)) = ids.get(&(spring, run)) {
                    // Recordings count time from the start of their run.
                    row.t_s -= start_s;
                    pending.push((id, row));
                    if pending.len() >= 64 && !failing {
                        failing = !flush(&store, &mut pending, &dropped, &directory).await;
                    }
                } else {
                    dropped.inc();
                }
            }
            RunEvent::Ended { spring, run, .. } => {
                failing = !flush(&store, &mut pending, &dropped, &directory).await;
                if let Some((id, _)) = ids.remove(&(spring, run))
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
    directory: &watch::Sender<BTreeMap<RunKey, RecordedRun>>,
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
            directory.send_modify(|runs| {
                for run in runs.values_mut() {
                    let last = pending.iter().rev().find(|(id, _)| *id == run.id);
                    if let Some((_, row)) = last {
                        run.stored_through_s = Some(row.t_s);
                    }
                }
            });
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
