//! Persistence in SQLite (WAL): runs with their samples, grasp jobs, events.
//!
//! One connection behind a mutex, used only from blocking threads
//! (`spawn_blocking`); the control loop never touches it — its rows reach the
//! store through the recorder task's queue. A restart loses nothing that was
//! committed: runs still marked active and jobs still queued or running when
//! the daemon died are marked `interrupted` at the next start.

use crate::actions::Action;
use crate::recording::RecordingRow;
use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;
use std::path::Path;
use std::sync::{Arc, Mutex};
use utoipa::ToSchema;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Sqlite(#[from] rusqlite::Error),
    #[error("cannot create the data directory {path}: {source}")]
    Dir {
        path: String,
        source: std::io::Error,
    },
    #[error("database task failed: {0}")]
    Task(String),
}

/// A run as listed by the API.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct RunInfo {
    pub id: i64,
    pub started_at: String,
    pub ended_at: Option<String>,
    /// `active`, `ended` or `interrupted` (the daemon stopped without ending it).
    pub status: String,
    pub controller: String,
    pub backend: String,
    pub plant: String,
    pub first_setpoint_c: f64,
    pub samples: i64,
}

/// A persisted grasp job (the job module owns its meaning).
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    pub id: i64,
    pub state: String,
    pub json: String,
}

#[derive(Clone)]
pub struct Store {
    conn: Arc<Mutex<Connection>>,
}

pub fn now_rfc3339() -> String {
    humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string()
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    started_at TEXT NOT NULL,
    ended_at TEXT,
    status TEXT NOT NULL,
    controller TEXT NOT NULL,
    backend TEXT NOT NULL,
    plant TEXT NOT NULL,
    first_setpoint_c REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS samples (
    run_id INTEGER NOT NULL REFERENCES runs(id),
    t_s REAL NOT NULL,
    setpoint_c REAL,
    action INTEGER,
    duty_pct REAL NOT NULL,
    fan INTEGER NOT NULL,
    temp_c REAL,
    ambient_c REAL,
    true_temp_c REAL
);
CREATE INDEX IF NOT EXISTS samples_by_run ON samples(run_id, t_s);
CREATE TABLE IF NOT EXISTS jobs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    state TEXT NOT NULL,
    json TEXT NOT NULL,
    updated_at TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    at TEXT NOT NULL,
    kind TEXT NOT NULL,
    json TEXT NOT NULL
);
";

impl Store {
    /// Open (or create) `dir/smagrip.sqlite3`.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        std::fs::create_dir_all(dir).map_err(|source| StoreError::Dir {
            path: dir.display().to_string(),
            source,
        })?;
        let conn = Connection::open(dir.join("smagrip.sqlite3"))?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        conn.execute_batch(SCHEMA)?;
        Ok(Store {
            conn: Arc::new(Mutex::new(conn)),
        })
    }

    /// Run `f` with the connection on a blocking thread.
    pub async fn call<R: Send + 'static>(
        &self,
        f: impl FnOnce(&mut Connection) -> rusqlite::Result<R> + Send + 'static,
    ) -> Result<R, StoreError> {
        let conn = self.conn.clone();
        tokio::task::spawn_blocking(move || {
            let mut guard = conn.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            f(&mut guard)
        })
        .await
        .map_err(|e| StoreError::Task(e.to_string()))?
        .map_err(StoreError::from)
    }

    /// The same, synchronously (start-up, shutdown).
    pub fn call_sync<R>(
        &self,
        f: impl FnOnce(&mut Connection) -> rusqlite::Result<R>,
    ) -> Result<R, StoreError> {
        let mut guard = self
            .conn
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        Ok(f(&mut guard)?)
    }
}

/// Mark what a previous process left active as interrupted; returns (runs, jobs).
pub fn mark_interrupted(conn: &mut Connection) -> rusqlite::Result<(usize, Vec<i64>)> {
    let now = now_rfc3339();
    let runs = conn.execute(
        "UPDATE runs SET status = 'interrupted', ended_at = ?1 WHERE status = 'active'",
        params![now],
    )?;
    let mut stmt = conn.prepare("SELECT id FROM jobs WHERE state IN ('queued', 'running')")?;
    let jobs: Vec<i64> = stmt
        .query_map([], |r| r.get(0))?
        .collect::<Result<_, _>>()?;
    Ok((runs, jobs))
}

pub fn begin_run(
    conn: &mut Connection,
    controller: &str,
    backend: &str,
    plant: &str,
    first_setpoint_c: f64,
) -> rusqlite::Result<i64> {
    conn.execute(
        "INSERT INTO runs (started_at, status, controller, backend, plant, first_setpoint_c) VALUES (?1, 'active', ?2, ?3, ?4, ?5)",
        params![now_rfc3339(), controller, backend, plant, first_setpoint_c],
    )?;
    Ok(conn.last_insert_rowid())
}

pub fn end_run(conn: &mut Connection, run_id: i64, status: &str) -> rusqlite::Result<()> {
    conn.execute(
        "UPDATE runs SET status = ?2, ended_at = ?3 WHERE id = ?1",
        params![run_id, status, now_rfc3339()],
    )?;
    Ok(())
}

pub fn insert_rows(
    conn: &mut Connection,
    run_id: i64,
    rows: &[RecordingRow],
) -> rusqlite::Result<()> {
    let tx = conn.transaction()?;
    {
        let mut stmt = tx.prepare_cached(
            "INSERT INTO samples (run_id, t_s, setpoint_c, action, duty_pct, fan, temp_c, ambient_c, true_temp_c) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
        )?;
        for r in rows {
            stmt.execute(params![
                run_id,
                r.t_s,
                r.setpoint_c,
                r.action.map(|a| a.index() as i64),
                r.duty_pct,
                r.fan,
                r.temp_c.is_finite().then_some(r.temp_c),
                r.ambient_c,
                r.true_temp_c
            ])?;
        }
    }
    tx.commit()
}

pub fn list_runs(conn: &mut Connection, limit: i64) -> rusqlite::Result<Vec<RunInfo>> {
    let mut stmt = conn.prepare(
        "SELECT r.id, r.started_at, r.ended_at, r.status, r.controller, r.backend, r.plant, r.first_setpoint_c,
                (SELECT COUNT(*) FROM samples s WHERE s.run_id = r.id)
         FROM runs r ORDER BY r.id DESC LIMIT ?1",
    )?;
    stmt.query_map(params![limit], |r| {
        Ok(RunInfo {
            id: r.get(0)?,
            started_at: r.get(1)?,
            ended_at: r.get(2)?,
            status: r.get(3)?,
            controller: r.get(4)?,
            backend: r.get(5)?,
            plant: r.get(6)?,
            first_setpoint_c: r.get(7)?,
            samples: r.get(8)?,
        })
    })?
    .collect()
}

/// A run's rows in order, or `None` when there is no such run.
pub fn run_rows(conn: &mut Connection, run_id: i64) -> rusqlite::Result<Option<Vec<RecordingRow>>> {
    let exists: Option<i64> = conn
        .query_row("SELECT id FROM runs WHERE id = ?1", params![run_id], |r| {
            r.get(0)
        })
        .optional()?;
    if exists.is_none() {
        return Ok(None);
    }
    let mut stmt = conn.prepare(
        "SELECT t_s, setpoint_c, action, duty_pct, fan, temp_c, ambient_c, true_temp_c FROM samples WHERE run_id = ?1 ORDER BY rowid",
    )?;
    let rows = stmt
        .query_map(params![run_id], |r| {
            let action: Option<i64> = r.get(2)?;
            let temp: Option<f64> = r.get(5)?;
            Ok(RecordingRow {
                t_s: r.get(0)?,
                setpoint_c: r.get(1)?,
                action: action.and_then(|a| Action::try_from(a).ok()),
                duty_pct: r.get(3)?,
                fan: r.get(4)?,
                temp_c: temp.unwrap_or(f64::NAN),
                ambient_c: r.get(6)?,
                true_temp_c: r.get(7)?,
            })
        })?
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Some(rows))
}

pub fn insert_job(conn: &mut Connection, state: &str, json: &str) -> rusqlite::Result<i64> {
    conn.execute(
        "INSERT INTO jobs (state, json, updated_at) VALUES (?1, ?2, ?3)",
        params![state, json, now_rfc3339()],
    )?;
    Ok(conn.last_insert_rowid())
}

pub fn update_job(conn: &mut Connection, id: i64, state: &str, json: &str) -> rusqlite::Result<()> {
    conn.execute(
        "UPDATE jobs SET state = ?2, json = ?3, updated_at = ?4 WHERE id = ?1",
        params![id, state, json, now_rfc3339()],
    )?;
    Ok(())
}

pub fn list_jobs(conn: &mut Connection) -> rusqlite::Result<Vec<JobRecord>> {
    let mut stmt = conn.prepare("SELECT id, state, json FROM jobs ORDER BY id")?;
    stmt.query_map([], |r| {
        Ok(JobRecord {
            id: r.get(0)?,
            state: r.get(1)?,
            json: r.get(2)?,
        })
    })?
    .collect()
}

pub fn insert_event(conn: &mut Connection, kind: &str, json: &str) -> rusqlite::Result<()> {
    conn.execute(
        "INSERT INTO events (at, kind, json) VALUES (?1, ?2, ?3)",
        params![now_rfc3339(), kind, json],
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64) -> RecordingRow {
        RecordingRow {
            t_s: t,
            setpoint_c: Some(40.0),
            action: Some(Action::heat_level(2)),
            duty_pct: 20.0,
            fan: false,
            temp_c: 39.5,
            ambient_c: Some(25.0),
            true_temp_c: Some(39.45),
        }
    }

    #[test]
    fn runs_rows_and_interruption_survive_reopening() {
        let dir = tempfile::tempdir().unwrap();
        {
            let store = Store::open(dir.path()).unwrap();
            store
                .call_sync(|c| {
                    let id = begin_run(c, "pid", "sim", "nominal", 40.0)?;
                    insert_rows(c, id, &[row(0.0), row(0.5)])?;
                    insert_job(c, "running", "{}")?;
                    Ok(())
                })
                .unwrap();
        }
        let store = Store::open(dir.path()).unwrap();
        let (runs, jobs) = store.call_sync(mark_interrupted).unwrap();
        assert_eq!((runs, jobs.len()), (1, 1));
        let listed = store.call_sync(|c| list_runs(c, 10)).unwrap();
        assert_eq!(listed[0].status, "interrupted");
        assert_eq!(listed[0].samples, 2);
        let rows = store
            .call_sync(|c| run_rows(c, listed[0].id))
            .unwrap()
            .unwrap();
        assert_eq!(rows, vec![row(0.0), row(0.5)]);
        assert!(store.call_sync(|c| run_rows(c, 999)).unwrap().is_none());
    }
}
