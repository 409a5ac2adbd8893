//! Writes the canonical recording off the control loop's thread.
//!
//! The loop hands rows to a bounded queue; a blocking thread drains it into a
//! buffered CSV file and flushes whenever the queue runs dry, so a crash loses
//! at most the rows still in flight.

use super::RunEvent;
use crate::recording::{ExtraColumns, RecordingWriter};
use std::path::PathBuf;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

/// Queue depth: 4096 rows is 34 minutes at the default 0.5 s period.
pub const RECORDER_QUEUE_ROWS: usize = 4096;

/// Start a recorder writing every run's rows to one file at `path` (the
/// `smagrip run` case; the daemon keeps runs apart in its store). Returns the sender and a task that
/// resolves to the number of rows written once every sender is dropped.
pub fn spawn_recorder(
    path: PathBuf,
    extras: ExtraColumns,
) -> std::io::Result<(mpsc::Sender<RunEvent>, JoinHandle<std::io::Result<u64>>)> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let file = std::fs::File::create(&path)?;
    let mut writer = RecordingWriter::new(std::io::BufWriter::new(file), extras)?;
    let (tx, mut rx) = mpsc::channel::<RunEvent>(RECORDER_QUEUE_ROWS);
    let task = tokio::task::spawn_blocking(move || {
        let mut written = 0u64;
        while let Some(event) = rx.blocking_recv() {
            let RunEvent::Row { row, .. } = event else {
                continue;
            };
            writer.write_row(&row)?;
            written += 1;
            if rx.is_empty() {
                writer.flush()?;
            }
        }
        writer.finish()?;
        Ok(written)
    });
    Ok((tx, task))
}
