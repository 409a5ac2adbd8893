//! Persists the engine's runs: consumes [`RunEvent`]s off the control loop
//! and writes them to SQLite in batches — every second, or every 64 rows,
//! whichever comes first — so a slow disk delays this task, never a tick.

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

pub async fn record_runs(mut rx: mpsc::Receiver<RunEvent>, store: Store, labels: RunLabels) {
    // Engine run number → (database id, engine time of the run's start).
    let mut ids: HashMap<u64, (i64, f64)> = HashMap::new();
    let mut pending: Vec<(i64, RecordingRow)> = Vec::new();
    // A fixed one-second cadence, however steadily rows arrive: a crash loses at most ~1 s.
    let mut flush_every = tokio::time::interval(std::time::Duration::from_secs(1));
    flush_every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        let event = tokio::select! {
            e = rx.recv() => e,
            _ = flush_every.tick() => {
                flush(&store, &mut pending).await;
                continue;
            }
        };
        let Some(event) = event else {
            flush(&store, &mut pending).await;
            break;
        };
        match event {
            RunEvent::Started {
                run,
                t_s,
                setpoint_c,
                controller,
            } => {
                flush(&store, &mut pending).await;
                let (backend, plant, ctl) = (
                    labels.backend.clone(),
                    labels.plant.clone(),
                    controller.to_string(),
                );
                match store
                    .call(move |c| store::begin_run(c, &ctl, &backend, &plant, setpoint_c))
                    .await
                {
                    Ok(id) => {
                        ids.insert(run, (id, t_s));
                    }
                    Err(e) => tracing::error!("cannot record run: {e}"),
                }
            }
            RunEvent::Row { run, mut row } => {
                if let Some(&(id, start_s)) = ids.get(&run) {
                    // Recordings count time from the start of their run.
                    row.t_s -= start_s;
                    pending.push((id, row));
                    if pending.len() >= 64 {
                        flush(&store, &mut pending).await;
                    }
                }
            }
            RunEvent::Ended { run, .. } => {
                flush(&store, &mut pending).await;
                if let Some((id, _)) = ids.remove(&run)
                    && let Err(e) = store.call(move |c| store::end_run(c, id, "ended")).await
                {
                    tracing::error!("cannot end run {id}: {e}");
                }
            }
        }
    }
}

async fn flush(store: &Store, pending: &mut Vec<(i64, RecordingRow)>) {
    if pending.is_empty() {
        return;
    }
    let batch = std::mem::take(pending);
    let result = store
        .call(move |c| {
            let mut by_run: Vec<(i64, Vec<RecordingRow>)> = Vec::new();
            for (id, row) in batch {
                match by_run.last_mut() {
                    Some((last, rows)) if *last == id => rows.push(row),
                    _ => by_run.push((id, vec![row])),
                }
            }
            for (id, rows) in by_run {
                store::insert_rows(c, id, &rows)?;
            }
            Ok(())
        })
        .await;
    if let Err(e) = result {
        tracing::error!("cannot store samples: {e}");
    }
}
