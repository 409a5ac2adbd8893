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
    #[error(
        "{path} is empty (0 bytes): refusing to start on a database that lost its history. Restore it from a backup, or move it away to start a new one"
    )]
    Empty { path: String },
    #[error(
        "{path} is not smagrip's database ({why}); point --data-dir at smagrip's own directory"
    )]
    Foreign { path: String, why: String },
}

/// What a failed write was writing (the `op` label of `smagrip_store_errors_total`).
pub const WRITE_OPS: [&str; 4] = ["samples", "run", "job", "event"];

/// Whether writes succeed, for `/readyz`, the metrics and the event stream.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StoreStatus {
    /// The last write failed with this error (cleared by the next success).
    pub failing: Option<String>,
    /// When it started failing (RFC 3339).
    pub failing_since: Option<String>,
    /// Failed writes since start, by [`WRITE_OPS`] index.
    pub errors: [u64; 4],
}

/// Shared write-health of one store.
#[derive(Debug)]
pub struct StoreHealth {
    status: tokio::sync::watch::Sender<StoreStatus>,
}

impl StoreHealth {
    pub fn subscribe(&self) -> tokio::sync::watch::Receiver<StoreStatus> {
        self.status.subscribe()
    }

    pub fn current(&self) -> StoreStatus {
        self.status.borrow().clone()
    }

    fn record(&self, op: &str, result: Result<(), String>) {
        let index = WRITE_OPS.iter().position(|o| *o == op).unwrap_or(0);
        self.status.send_if_modified(|s| match result {
            Ok(()) if s.failing.is_some() => {
                tracing::info!("database writes succeed again");
                s.failing = None;
                s.failing_since = None;
                true
            }
            Ok(()) => false,
            Err(e) => {
                if s.failing.is_none() {
                    tracing::error!(op, "database write failed: {e}");
                    s.failing_since = Some(now_rfc3339());
                }
                s.failing = Some(e);
                s.errors[index] += 1;
                true
            }
        });
    }
}

/// `PRAGMA application_id` of smagrip's database ("SMAG").
const APPLICATION_ID: i32 = 0x534d_4147;
/// A run as listed by the API.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct RunInfo {
    pub id: i64,
    /// Wall time (RFC 3339) regulation started.
    pub started_at: String,
    /// Wall time it ended; `null` while active.
    pub ended_at: Option<String>,
    /// `active`, `ended` or `interrupted` (the daemon stopped without ending it).
    pub status: String,
    /// The controller at the run's start (`dqn`, `mpc`, `pid`, `bangbang`).
    pub controller: String,
    /// `sim` or `serial`.
    pub backend: String,
    /// The plant file's name.
    pub plant: String,
    /// The spring the run is of (`[[springs]]` name; `default` with one spring).
    pub spring: String,
    /// The setpoint that started it, °C.
    pub first_setpoint_c: f64,
    /// Rows stored so far.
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
    health: Arc<StoreHealth>,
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
    first_setpoint_c REAL NOT NULL,
    spring TEXT NOT NULL DEFAULT 'default'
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
    /// Open (or create) `dir/smagrip.sqlite3`. An empty (0-byte) file or a
    /// database that is not smagrip's is refused, never silently replaced.
    /// `max_bytes` caps the file (SQLite's `max_page_count`): writes beyond it
    /// fail as on a full disk.
    pub fn open(dir: &Path, max_bytes: Option<u64>) -> Result<Store, StoreError> {
        std::fs::create_dir_all(dir).map_err(|source| StoreError::Dir {
            path: dir.display().to_string(),
            source,
        })?;
        let path = dir.join("smagrip.sqlite3");
        let shown = path.display().to_string();
        if std::fs::metadata(&path).is_ok_and(|m| m.len() == 0) {
            return Err(StoreError::Empty { path: shown });
        }
        let conn = Connection::open(&path)?;
        let foreign = |why: String| StoreError::Foreign {
            path: shown.clone(),
            why,
        };
        // The first read of a file that is not SQLite fails here ("file is not a database").
        let app_id: i32 = conn
            .pragma_query_value(None, "application_id", |r| r.get(0))
            .map_err(|e| foreign(e.to_string()))?;
        let tables: Vec<String> = conn
            .prepare(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'",
            )?
            .query_map([], |r| r.get(0))?
            .collect::<Result<_, _>>()?;
        let ours = ["runs", "samples", "jobs", "events"];
        match app_id {
            APPLICATION_ID => {}
            0 if tables.is_empty() => {}
            // Written by smagrip before it set its application id.
            0 if tables.iter().all(|t| ours.contains(&t.as_str())) => {}
            0 => {
                return Err(foreign(format!(
                    "it has tables {} that smagrip never creates",
                    tables.join(", ")
                )));
            }
            other => {
                return Err(foreign(format!(
                    "its application id is {other:#x}, smagrip's is {APPLICATION_ID:#x}"
                )));
            }
        }
        conn.pragma_update(None, "application_id", APPLICATION_ID)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        conn.execute_batch(SCHEMA)?;
        // Databases from before springs were named: their runs are of the one spring.
        let has_spring: bool = conn
            .prepare("SELECT 1 FROM pragma_table_info('runs') WHERE name = 'spring'")?
            .exists([])?;
        if !has_spring {
            conn.execute_batch(
                "ALTER TABLE runs ADD COLUMN spring TEXT NOT NULL DEFAULT 'default'",
            )?;
        }
        if let Some(bytes) = max_bytes {
            let page: i64 = conn.pragma_query_value(None, "page_size", |r| r.get(0))?;
            let pages = (bytes as i64 / page.max(512)).max(1);
            conn.pragma_update(None, "max_page_count", pages)?;
        }
        Ok(Store {
            conn: Arc::new(Mutex::new(conn)),
            health: Arc::new(StoreHealth {
                status: tokio::sync::watch::channel(StoreStatus::default()).0,
            }),
        })
    }

    pub fn health(&self) -> &Arc<StoreHealth> {
        &self.health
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

    /// A write: like [`Store::call`], and its success or failure is recorded in
    /// [`StoreHealth`] under `op` (one of [`WRITE_OPS`]).
    pub async fn write<R: Send + 'static>(
        &self,
        op: &'static str,
        f: impl FnOnce(&mut Connection) -> rusqlite::Result<R> + Send + 'static,
    ) -> Result<R, StoreError> {
        let result = self.call(f).await;
        self.health
            .record(op, result.as_ref().map(|_| ()).map_err(|e| e.to_string()));
        result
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

/// Exclusive ownership of a data directory, for the life of one daemon.
///
/// Two daemons on one directory would mark each other's runs interrupted and
/// write one database from two control loops. The lock (`flock` on
/// `smagrip.lock`, released by the kernel when the process dies, so a crash
/// leaves no stale lock) is taken before the database is touched; the file
/// names its owner for the error the second daemon prints.
#[derive(Debug)]
pub struct DataDirLock {
    _file: std::fs::File,
}

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("cannot create the data directory {path}: {source}")]
    Dir {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot lock {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(
        "{dir} is in use by another smagrip ({owner}); stop it, or give this one its own --data-dir"
    )]
    Busy { dir: String, owner: String },
}

impl DataDirLock {
    /// Take the lock, or say who holds it. `me` describes this process (written into the file).
    pub fn acquire(dir: &Path, me: &str) -> Result<DataDirLock, LockError> {
        use std::io::{Read, Seek, Write};
        use std::os::fd::AsRawFd;
        std::fs::create_dir_all(dir).map_err(|source| LockError::Dir {
            path: dir.display().to_string(),
            source,
        })?;
        let path = dir.join("smagrip.lock");
        let io = |source| LockError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        // SAFETY: flock on a descriptor this function owns; no memory is shared.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut owner = String::new();
                let _ = file.read_to_string(&mut owner);
                let owner = owner.trim();
                return Err(LockError::Busy {
                    dir: dir.display().to_string(),
                    owner: if owner.is_empty() {
                        "a process that has not written its name yet".into()
                    } else {
                        owner.to_owned()
                    },
                });
            }
            return Err(io(err));
        }
        file.set_len(0).map_err(io)?;
        file.rewind().map_err(io)?;
        write!(file, "{me}")
            .and_then(|_| file.flush())
            .map_err(io)?;
        Ok(DataDirLock { _file: file })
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

/// What a new run is of.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLabel<'a> {
    pub spring: &'a str,
    pub controller: &'a str,
    pub backend: &'a str,
    pub plant: &'a str,
}

pub fn begin_run(
    conn: &mut Connection,
    label: &RunLabel<'_>,
    first_setpoint_c: f64,
) -> rusqlite::Result<i64> {
    conn.execute(
        "INSERT INTO runs (started_at, status, controller, backend, plant, first_setpoint_c, spring) VALUES (?1, 'active', ?2, ?3, ?4, ?5, ?6)",
        params![
            now_rfc3339(),
            label.controller,
            label.backend,
            label.plant,
            first_setpoint_c,
            label.spring
        ],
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

/// Insert rows of one run; the caller owns the transaction.
pub fn insert_rows(conn: &Connection, run_id: i64, rows: &[RecordingRow]) -> rusqlite::Result<()> {
    let mut stmt = conn.prepare_cached(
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
    Ok(())
}

/// Newest first: `limit` runs with ids below `before`, of one spring or of all (`None`).
pub fn list_runs(
    conn: &mut Connection,
    limit: i64,
    before: Option<i64>,
    spring: Option<&str>,
) -> rusqlite::Result<Vec<RunInfo>> {
    let mut stmt = conn.prepare(
        "SELECT r.id, r.started_at, r.ended_at, r.status, r.controller, r.backend, r.plant, r.first_setpoint_c,
                (SELECT COUNT(*) FROM samples s WHERE s.run_id = r.id), r.spring
         FROM runs r WHERE r.id < ?2 AND (?3 IS NULL OR r.spring = ?3) ORDER BY r.id DESC LIMIT ?1",
    )?;
    stmt.query_map(params![limit, before.unwrap_or(i64::MAX), spring], |r| {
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
            spring: r.get(9)?,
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
        .query_map(params![run_id], row_of)?
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Some(rows))
}

/// Rows of a run with `from_s ≤ t_s ≤ to_s` (run-relative), in order.
pub fn run_rows_between(
    conn: &mut Connection,
    run_id: i64,
    from_s: f64,
    to_s: f64,
) -> rusqlite::Result<Vec<RecordingRow>> {
    // The bounds are computed the way the recorder computed each row's t_s;
    // the margin only absorbs rounding, far below any control period.
    const EPS: f64 = 1e-6;
    let mut stmt = conn.prepare(
        "SELECT t_s, setpoint_c, action, duty_pct, fan, temp_c, ambient_c, true_temp_c FROM samples
         WHERE run_id = ?1 AND t_s >= ?2 AND t_s <= ?3 ORDER BY rowid",
    )?;
    let to = if to_s.is_finite() {
        to_s + EPS
    } else {
        f64::MAX
    };
    stmt.query_map(params![run_id, from_s - EPS, to], row_of)?
        .collect()
}

fn row_of(r: &rusqlite::Row<'_>) -> rusqlite::Result<RecordingRow> {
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

    const TEST_RUN: RunLabel<'static> = RunLabel {
        spring: "default",
        controller: "pid",
        backend: "sim",
        plant: "nominal",
    };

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
    fn a_database_from_before_springs_were_named_keeps_its_runs_as_the_default_springs() {
        let dir = tempfile::tempdir().unwrap();
        {
            let c = Connection::open(dir.path().join("smagrip.sqlite3")).unwrap();
            c.execute_batch(
                "CREATE TABLE runs (id INTEGER PRIMARY KEY AUTOINCREMENT, started_at TEXT NOT NULL, ended_at TEXT,
                   status TEXT NOT NULL, controller TEXT NOT NULL, backend TEXT NOT NULL, plant TEXT NOT NULL,
                   first_setpoint_c REAL NOT NULL);
                 INSERT INTO runs (started_at, status, controller, backend, plant, first_setpoint_c)
                   VALUES ('2026-01-01T00:00:00Z', 'ended', 'pid', 'sim', 'nominal', 40.0);",
            )
            .unwrap();
        }
        let store = Store::open(dir.path(), None).unwrap();
        let left = RunLabel {
            spring: "left",
            ..TEST_RUN
        };
        store.call_sync(|c| begin_run(c, &left, 41.0)).unwrap();
        let all = store.call_sync(|c| list_runs(c, 10, None, None)).unwrap();
        let springs: Vec<&str> = all.iter().map(|r| r.spring.as_str()).collect();
        assert_eq!(springs, ["left", "default"]);
        let only = store
            .call_sync(|c| list_runs(c, 10, None, Some("default")))
            .unwrap();
        assert_eq!((only.len(), only[0].first_setpoint_c), (1, 40.0));
    }

    #[test]
    fn runs_rows_and_interruption_survive_reopening() {
        let dir = tempfile::tempdir().unwrap();
        {
            let store = Store::open(dir.path(), None).unwrap();
            store
                .call_sync(|c| {
                    let id = begin_run(c, &TEST_RUN, 40.0)?;
                    insert_rows(c, id, &[row(0.0), row(0.5)])?;
                    insert_job(c, "running", "{}")?;
                    Ok(())
                })
                .unwrap();
        }
        let store = Store::open(dir.path(), None).unwrap();
        let (runs, jobs) = store.call_sync(mark_interrupted).unwrap();
        assert_eq!((runs, jobs.len()), (1, 1));
        let listed = store.call_sync(|c| list_runs(c, 10, None, None)).unwrap();
        assert_eq!(listed[0].status, "interrupted");
        assert_eq!(listed[0].samples, 2);
        let rows = store
            .call_sync(|c| run_rows(c, listed[0].id))
            .unwrap()
            .unwrap();
        assert_eq!(rows, vec![row(0.0), row(0.5)]);
        assert!(store.call_sync(|c| run_rows(c, 999)).unwrap().is_none());
    }

    #[test]
    fn empty_and_foreign_databases_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("smagrip.sqlite3");
        std::fs::write(&db, b"").unwrap();
        let e = Store::open(dir.path(), None).err().unwrap().to_string();
        assert!(e.contains("0 bytes"), "{e}");
        std::fs::write(
            &db,
            b"this is a text file, not a database, padded out to a page. ".repeat(80),
        )
        .unwrap();
        let e = Store::open(dir.path(), None).err().unwrap().to_string();
        assert!(e.contains("not smagrip's database"), "{e}");
        std::fs::remove_file(&db).unwrap();
        Connection::open(&db)
            .unwrap()
            .execute_batch("CREATE TABLE moz_places (id INTEGER)")
            .unwrap();
        let e = Store::open(dir.path(), None).err().unwrap().to_string();
        assert!(e.contains("moz_places"), "{e}");
    }

    #[test]
    fn a_second_owner_of_a_data_dir_is_told_who_has_it() {
        let dir = tempfile::tempdir().unwrap();
        let first = DataDirLock::acquire(dir.path(), "pid 1, listening on 127.0.0.1:8080").unwrap();
        let e = DataDirLock::acquire(dir.path(), "pid 2")
            .unwrap_err()
            .to_string();
        assert!(e.contains("pid 1, listening on 127.0.0.1:8080"), "{e}");
        drop(first);
        DataDirLock::acquire(dir.path(), "pid 2").unwrap();
    }

    #[test]
    fn a_full_database_fails_writes_loudly_and_recovers() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path(), Some(64 * 1024)).unwrap();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let id = store.call_sync(|c| begin_run(c, &TEST_RUN, 40.0)).unwrap();
        let rows: Vec<RecordingRow> = (0..200).map(|i| row(f64::from(i))).collect();
        let mut failed = false;
        for _ in 0..100 {
            let rows = rows.clone();
            if rt
                .block_on(store.write("samples", move |c| insert_rows(c, id, &rows)))
                .is_err()
            {
                failed = true;
                break;
            }
        }
        assert!(failed, "64 KiB must fill up");
        let status = store.health().current();
        assert!(
            status
                .failing
                .as_deref()
                .is_some_and(|e| e.contains("full")),
            "{status:?}"
        );
        assert_eq!(status.errors[0], 1);
        rt.block_on(store.write("event", |c| c.execute("DELETE FROM samples", [])))
            .unwrap();
        assert_eq!(store.health().current().failing, None);
    }
}
