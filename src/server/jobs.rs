//! Grasp jobs: the paper's procedure ([`crate::grasp::procedure`]) as a queued,
//! persisted job.
//!
//! One job runs at a time, in FIFO order; the procedure heats, holds and asks
//! for verdicts — on hardware from an observer
//! (`POST /api/v1/grasp-jobs/{id}/verdict`) — and this module records each
//! attempt it reports (wall and engine time), the run its rows are in, owns
//! cancellation and the queue. A held object is released (`after_job =
//! "idle"`, the default) or stays held at its grasp temperature (`"hold"`); a
//! failed, cancelled or faulted job always returns the gripper to idle. Every state change is persisted and
//! announced on the event stream. At most `max_queued` jobs wait (429
//! beyond). When the daemon stops, the runner records its running and queued
//! jobs as `interrupted` itself; jobs a crashed process left unfinished are
//! marked `interrupted` at the next start — the daemon never starts heating
//! on its own after a restart.

use super::recorder::RunDirectory;
use super::shutdown::Shutdown;
use super::store::{self, Store};
use crate::engine::EngineHandle;
pub use crate::grasp::procedure::VerdictSource;
use crate::grasp::procedure::{self, GraspRun, Outcome, Procedure, Progress};
use crate::grasp::{GraspObject, ObjectFields, ObjectSpec, Verdict};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Notify, broadcast, oneshot, watch};
use utoipa::ToSchema;

/// What the gripper does once a job has held its object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AfterJob {
    /// Back to idle: heater off, fan until cool — the object is released.
    #[default]
    Idle,
    /// Keep the grasp temperature (the object stays held) until `DELETE /setpoint`.
    Hold,
}

/// Longest `?wait_s=` a client may ask of `GET /grasp-jobs/{id}`.
pub const MAX_WAIT_S: f64 = 300.0;

/// `POST /api/v1/grasp-jobs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GraspJobSpec {
    /// A catalog entry (`{"name": "grape"}`, see `GET /grasp-objects`) or a
    /// custom object with every property (`name`, `mass_g`, `friction`, optional `crush_force_n`).
    #[schema(value_type = ObjectFields)]
    pub object: ObjectSpec,
    /// First attempt's temperature, °C (default 35).
    #[serde(default = "default_start")]
    #[schema(default = 35.0)]
    pub start_c: f64,
    /// Added after each slip, °C (default 1, the paper's step; 0.1–10).
    #[serde(default = "default_step")]
    #[schema(default = 1.0)]
    pub step_c: f64,
    /// Hold per attempt, in **engine** seconds (default 60; 1–3600): at
    /// `speed` × real time this takes `hold_s / speed` wall seconds.
    #[serde(default = "default_hold")]
    #[schema(default = 60.0)]
    pub hold_s: f64,
    /// No attempt above this, °C (default 75).
    #[serde(default = "default_max")]
    #[schema(default = 75.0)]
    pub max_c: f64,
    /// Once held: `idle` (release) or `hold`; default: the daemon's `after_job` setting.
    #[serde(default)]
    #[schema(inline)]
    pub after_job: Option<AfterJob>,
}

fn default_start() -> f64 {
    35.0
}
fn default_step() -> f64 {
    1.0
}
fn default_hold() -> f64 {
    60.0
}
fn default_max() -> f64 {
    75.0
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
    Interrupted,
}

impl JobState {
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Succeeded => "succeeded",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
            JobState::Interrupted => "interrupted",
        }
    }

    pub fn is_final(self) -> bool {
        !matches!(self, JobState::Queued | JobState::Running)
    }
}

/// One attempt at one temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Attempt {
    /// The attempt's setpoint, °C.
    pub temp_c: f64,
    /// `held`, `slipped`, `crushed`; `null` while running or when the verdict timed out.
    pub verdict: Option<Verdict>,
    /// Mean measured temperature during the hold.
    pub mean_temp_c: Option<f64>,
    /// Why the attempt has no verdict, when it has none.
    pub note: Option<String>,
    /// Wall time (RFC 3339) of the first sample at this attempt's setpoint.
    #[serde(default)]
    pub started_at: Option<String>,
    /// Engine time of that sample (the clock of telemetry `t_s`).
    #[serde(default)]
    pub started_t_s: Option<f64>,
    /// Wall time the verdict was reached.
    #[serde(default)]
    pub ended_at: Option<String>,
    /// Engine time the verdict was reached.
    #[serde(default)]
    pub ended_t_s: Option<f64>,
}

/// A grasp job as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct GraspJob {
    pub id: i64,
    /// `queued`, `running`, then one of `succeeded`, `failed`, `cancelled`, `interrupted`.
    pub state: JobState,
    /// The job as submitted.
    pub spec: GraspJobSpec,
    /// The object, resolved (a catalog entry's properties).
    pub object: GraspObject,
    /// What happens once the object is held (the spec's, or the daemon's default).
    #[serde(default)]
    pub after_job: AfterJob,
    /// One per temperature tried, in order.
    pub attempts: Vec<Attempt>,
    /// The temperature at which the object was held.
    pub final_temp_c: Option<f64>,
    /// True while the running attempt waits for `POST …/verdict`.
    #[serde(default)]
    pub awaiting_verdict: bool,
    /// Why it failed or was interrupted.
    pub error: Option<String>,
    /// Wall time (RFC 3339) it was submitted.
    pub created_at: String,
    /// Wall time the first attempt began (its first sample at `start_c`).
    #[serde(default)]
    pub started_at: Option<String>,
    /// Wall time it became final.
    pub finished_at: Option<String>,
    /// The run (`GET /runs/{run_id}/recording.csv`) whose rows this job's
    /// heating is in — the first spring's; the job's own rows: `GET /grasp-jobs/{id}/recording.csv`.
    #[serde(default)]
    pub run_id: Option<i64>,
    /// Engine time of that run's `t_s = 0`: engine time = recording `t_s` + `run_t0_s`.
    #[serde(default)]
    pub run_t0_s: Option<f64>,
    /// Every spring's run, in spring order (a job heats all springs; each has a run of its own).
    #[serde(default)]
    pub runs: Vec<JobRun>,
    /// Engine time of the job's first row (its first attempt's first sample).
    #[serde(default)]
    pub started_t_s: Option<f64>,
    /// Engine time of its last row (the final verdict, the fault, the cancellation).
    #[serde(default)]
    pub finished_t_s: Option<f64>,
}

/// One spring's run in a job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobRun {
    /// The spring (`GET /springs`).
    pub spring: String,
    /// Its run (`GET /runs/{run_id}/recording.csv`).
    pub run_id: i64,
    /// Engine time of that run's `t_s = 0`.
    pub run_t0_s: f64,
}

impl GraspJob {
    /// The job's rows within spring `spring`'s run (the first spring's when
    /// `None`), as (run id, run-relative `t_s` bounds, inclusive; no upper
    /// bound while it runs). `None` before the job has a run of that spring.
    pub fn recording_window(&self, spring: Option<&str>) -> Option<(i64, f64, f64)> {
        let start = self.started_t_s?;
        let (run, t0) = match spring {
            Some(name) => self
                .runs
                .iter()
                .find(|r| r.spring == name)
                .map(|r| (r.run_id, r.run_t0_s))
                // A job stored before springs were named: its run is the one spring's.
                .or_else(|| {
                    (self.runs.is_empty() && name == crate::safety::DEFAULT_SPRING)
                        .then_some((self.run_id?, self.run_t0_s?))
                })?,
            None => (self.run_id?, self.run_t0_s?),
        };
        let end = self.finished_t_s.map_or(f64::INFINITY, |t| t - t0);
        Some((run, start - t0, end))
    }
}

/// Announced on the event stream.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerEvent {
    Job {
        job: Box<GraspJob>,
    },
    /// The database started refusing writes (`ok: false`, with the error) or accepts them again.
    Store {
        ok: bool,
        error: Option<String>,
        since: Option<String>,
    },
}

/// Validate a spec against the allowed setpoint range.
pub fn validate(
    spec: &GraspJobSpec,
    min_c: f64,
    max_c: f64,
) -> Result<GraspObject, (String, String)> {
    let field = |f: &str, m: String| Err((f.to_owned(), m));
    let object = spec
        .object
        .resolve()
        .map_err(|m| ("object".to_owned(), m))?;
    if !(spec.start_c.is_finite() && (min_c..=max_c).contains(&spec.start_c)) {
        return field(
            "start_c",
            format!(
                "{} °C is outside the allowed {min_c}–{max_c} °C",
                spec.start_c
            ),
        );
    }
    if !(spec.max_c.is_finite() && (spec.start_c..=max_c).contains(&spec.max_c)) {
        return field(
            "max_c",
            format!(
                "{} °C must be within start_c {}–{max_c} °C",
                spec.max_c, spec.start_c
            ),
        );
    }
    if !(spec.step_c.is_finite() && (0.1..=10.0).contains(&spec.step_c)) {
        return field("step_c", format!("{} °C is outside 0.1–10 °C", spec.step_c));
    }
    if !(spec.hold_s.is_finite() && (1.0..=3600.0).contains(&spec.hold_s)) {
        return field("hold_s", format!("{} s is outside 1–3600 s", spec.hold_s));
    }
    Ok(object)
}

#[derive(Default)]
struct Inner {
    jobs: BTreeMap<i64, GraspJob>,
    queue: VecDeque<i64>,
    cancel: Option<(i64, watch::Sender<bool>)>,
    verdicts: HashMap<i64, oneshot::Sender<bool>>,
    /// Queue places taken by submissions still being stored.
    reserved: usize,
}

/// The job queue and its runner.
#[derive(Clone)]
pub struct Jobs {
    inner: Arc<Mutex<Inner>>,
    notify: Arc<Notify>,
    store: Store,
    events: broadcast::Sender<ServerEvent>,
    on_finished: Arc<dyn Fn(JobState) + Send + Sync>,
    max_queued: usize,
    after_job: AfterJob,
}

/// What the runner needs besides the queue.
pub struct Runner {
    pub engine: EngineHandle,
    pub source: VerdictSource,
    /// Engine seconds an attempt may take to settle.
    pub settle_timeout_s: f64,
    /// Where the recorder put each engine run.
    pub runs: RunDirectory,
}

/// A page of `GET /grasp-jobs` or `GET /runs`: newest first, `limit` items with ids below `before`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Page {
    pub limit: usize,
    pub before: Option<i64>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum JobError {
    #[error("no grasp job {0}")]
    NotFound(i64),
    #[error("grasp job {0} is already {1}")]
    Finished(i64, &'static str),
    #[error("grasp job {0} is not waiting for a verdict")]
    NoVerdictPending(i64),
    #[error(
        "{0} grasp jobs are already queued (max_queued_jobs); wait for some to finish or cancel them"
    )]
    QueueFull(usize),
    #[error("storage: {0}")]
    Store(String),
}

fn lock(m: &Mutex<Inner>) -> std::sync::MutexGuard<'_, Inner> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Jobs {
    /// Load persisted jobs (marking unfinished ones interrupted) and return the manager.
    pub fn load(
        store: Store,
        events: broadcast::Sender<ServerEvent>,
        on_finished: Arc<dyn Fn(JobState) + Send + Sync>,
        max_queued: usize,
        after_job: AfterJob,
    ) -> Result<Jobs, store::StoreError> {
        let records = store.call_sync(store::list_jobs)?;
        let mut inner = Inner::default();
        for r in records {
            let Ok(mut job) = serde_json::from_str::<GraspJob>(&r.json) else {
                tracing::warn!(id = r.id, "unreadable grasp job record skipped");
                continue;
            };
            if !job.state.is_final() {
                job.state = JobState::Interrupted;
                job.error = Some("the daemon stopped while this job was unfinished".into());
                job.finished_at = Some(store::now_rfc3339());
                let json = serde_json::to_string(&job).unwrap_or_default();
                let id = job.id;
                store.call_sync(|c| store::update_job(c, id, "interrupted", &json))?;
                on_finished(JobState::Interrupted);
            }
            inner.jobs.insert(job.id, job);
        }
        Ok(Jobs {
            inner: Arc::new(Mutex::new(inner)),
            notify: Arc::new(Notify::new()),
            store,
            events,
            on_finished,
            max_queued,
            after_job,
        })
    }

    /// Newest first, as `GET /runs`.
    pub fn list(&self, page: Page) -> Vec<GraspJob> {
        let inner = lock(&self.inner);
        let upper = page
            .before
            .map_or(std::ops::Bound::Unbounded, std::ops::Bound::Excluded);
        inner
            .jobs
            .range((std::ops::Bound::Unbounded, upper))
            .rev()
            .take(page.limit)
            .map(|(_, j)| j.clone())
            .collect()
    }

    pub fn get(&self, id: i64) -> Option<GraspJob> {
        lock(&self.inner).jobs.get(&id).cloned()
    }

    /// The job once it is final, or as it is after `wait` (long-poll).
    pub async fn wait_final(&self, id: i64, wait: Duration) -> Option<GraspJob> {
        // Subscribed before looking, so a change in between is not missed.
        let mut events = self.events.subscribe();
        let deadline = tokio::time::Instant::now() + wait;
        loop {
            let job = self.get(id)?;
            if job.state.is_final() {
                return Some(job);
            }
            loop {
                match tokio::time::timeout_at(deadline, events.recv()).await {
                    Err(_) => return self.get(id),
                    Ok(Ok(ServerEvent::Job { job })) if job.id == id => break,
                    Ok(Ok(_)) => {}
                    Ok(Err(broadcast::error::RecvError::Lagged(_))) => break,
                    Ok(Err(broadcast::error::RecvError::Closed)) => return self.get(id),
                }
            }
        }
    }

    /// A job that is running or waiting to run, if any (the oldest).
    pub fn pending(&self) -> Option<i64> {
        let inner = lock(&self.inner);
        inner
            .jobs
            .values()
            .filter(|j| matches!(j.state, JobState::Running | JobState::Queued))
            .map(|j| j.id)
            .min()
    }

    pub fn running(&self) -> Option<i64> {
        let inner = lock(&self.inner);
        inner
            .jobs
            .values()
            .find(|j| j.state == JobState::Running)
            .map(|j| j.id)
    }

    async fn persist(&self, job: &GraspJob) -> Result<(), JobError> {
        let json = serde_json::to_string(job).map_err(|e| JobError::Store(e.to_string()))?;
        let (id, state) = (job.id, job.state.as_str());
        self.store
            .write("job", move |c| store::update_job(c, id, state, &json))
            .await
            .map_err(|e| JobError::Store(e.to_string()))?;
        let _ = self.events.send(ServerEvent::Job {
            job: Box::new(job.clone()),
        });
        if job.state.is_final() {
            (self.on_finished)(job.state);
        }
        Ok(())
    }

    /// Queue a validated job; returns it with its id.
    pub async fn submit(
        &self,
        spec: GraspJobSpec,
        object: GraspObject,
    ) -> Result<GraspJob, JobError> {
        // A place is reserved under the lock before the job is stored, so
        // concurrent submissions cannot overshoot the cap.
        {
            let mut inner = lock(&self.inner);
            if inner.queue.len() + inner.reserved >= self.max_queued {
                return Err(JobError::QueueFull(self.max_queued));
            }
            inner.reserved += 1;
        }
        let after_job = spec.after_job.unwrap_or(self.after_job);
        let mut job = GraspJob {
            id: 0,
            state: JobState::Queued,
            spec,
            object,
            after_job,
            attempts: Vec::new(),
            final_temp_c: None,
            awaiting_verdict: false,
            error: None,
            created_at: store::now_rfc3339(),
            started_at: None,
            finished_at: None,
            run_id: None,
            run_t0_s: None,
            runs: Vec::new(),
            started_t_s: None,
            finished_t_s: None,
        };
        let stored = match serde_json::to_string(&job) {
            Ok(json) => self
                .store
                .write("job", move |c| store::insert_job(c, "queued", &json))
                .await
                .map_err(|e| JobError::Store(e.to_string())),
            Err(e) => Err(JobError::Store(e.to_string())),
        };
        {
            let mut inner = lock(&self.inner);
            inner.reserved -= 1;
            if let Ok(id) = stored {
                job.id = id;
                inner.jobs.insert(id, job.clone());
                inner.queue.push_back(id);
            }
        }
        stored?;
        self.persist(&job).await?;
        self.notify.notify_one();
        Ok(job)
    }

    /// Cancel a queued or running job.
    pub async fn cancel(&self, id: i64) -> Result<GraspJob, JobError> {
        let queued = {
            let mut inner = lock(&self.inner);
            let job = inner.jobs.get(&id).ok_or(JobError::NotFound(id))?;
            if job.state.is_final() {
                return Err(JobError::Finished(id, job.state.as_str()));
            }
            if job.state == JobState::Queued {
                inner.queue.retain(|j| *j != id);
                let job = inner.jobs.get_mut(&id).ok_or(JobError::NotFound(id))?;
                job.state = JobState::Cancelled;
                job.finished_at = Some(store::now_rfc3339());
                Some(job.clone())
            } else {
                if let Some((running, tx)) = &inner.cancel
                    && *running == id
                {
                    let _ = tx.send(true);
                }
                None
            }
        };
        match queued {
            Some(job) => {
                self.persist(&job).await?;
                Ok(job)
            }
            // The runner records the cancellation; report the job as it is now.
            None => self.get(id).ok_or(JobError::NotFound(id)),
        }
    }

    /// An observer's verdict for the running attempt.
    pub fn verdict(&self, id: i64, held: bool) -> Result<(), JobError> {
        let mut inner = lock(&self.inner);
        if !inner.jobs.contains_key(&id) {
            return Err(JobError::NotFound(id));
        }
        let tx = inner
            .verdicts
            .remove(&id)
            .ok_or(JobError::NoVerdictPending(id))?;
        let _ = tx.send(held);
        Ok(())
    }

    fn update(&self, id: i64, f: impl FnOnce(&mut GraspJob)) -> Option<GraspJob> {
        let mut inner = lock(&self.inner);
        let job = inner.jobs.get_mut(&id)?;
        f(job);
        Some(job.clone())
    }

    /// The runner: one job at a time until `shutdown`, then every unfinished
    /// job is recorded as interrupted through the normal persistence path.
    pub async fn run(self, runner: Runner, mut shutdown: Shutdown) {
        let engine = &runner.engine;
        loop {
            if shutdown.is_shutdown() {
                break;
            }
            let next = lock(&self.inner).queue.pop_front();
            let Some(id) = next else {
                tokio::select! {
                    _ = self.notify.notified() => {}
                    _ = shutdown.recv() => {}
                }
                continue;
            };
            let (cancel_tx, cancel_rx) = watch::channel(false);
            lock(&self.inner).cancel = Some((id, cancel_tx));
            let Some(job) = self.update(id, |j| j.state = JobState::Running) else {
                continue;
            };
            if let Err(e) = self.persist(&job).await {
                tracing::error!("grasp job {id}: {e}");
            }
            let procedure = Procedure {
                start_c: job.spec.start_c,
                step_c: job.spec.step_c,
                hold_s: job.spec.hold_s,
                max_c: job.spec.max_c,
                settle_timeout_s: runner.settle_timeout_s,
            };
            let (run, first) = GraspRun::start(procedure, job.object.clone(), runner.source);
            let mut progress = JobProgress {
                jobs: &self,
                id,
                runs: runner.runs.clone(),
                springs: engine.springs().to_vec(),
            };
            let outcome = tokio::select! {
                o = procedure::drive(run, first, engine, &mut progress, cancel_rx) => Some(o),
                _ = shutdown.recv() => None,
            };
            lock(&self.inner).cancel = None;
            lock(&self.inner).verdicts.remove(&id);
            let now_t_s = engine.latest_t_s();
            let (state, final_temp, error, last_t_s) = match outcome {
                Some((Outcome::Held(t), last)) => (JobState::Succeeded, Some(t), None, last),
                Some((Outcome::Failed(why), last)) => (JobState::Failed, None, Some(why), last),
                Some((Outcome::Cancelled, _)) => (JobState::Cancelled, None, None, now_t_s),
                None => (
                    JobState::Interrupted,
                    None,
                    Some("the daemon stopped while this job was running".into()),
                    now_t_s,
                ),
            };
            let release = state != JobState::Succeeded || job.after_job == AfterJob::Idle;
            if release && let Err(e) = engine.set_setpoint(None).await {
                tracing::error!("grasp job {id}: could not return to idle: {e}");
            }
            if let Some(job) = self.update(id, |j| {
                j.state = state;
                j.final_temp_c = final_temp;
                j.error = error;
                j.awaiting_verdict = false;
                j.finished_at = Some(store::now_rfc3339());
                // A job that never started an attempt has no rows.
                j.finished_t_s = j.started_t_s.and(last_t_s.or(now_t_s));
            }) && let Err(e) = self.persist(&job).await
            {
                tracing::error!("grasp job {id}: {e}");
            }
        }
        // Stopping: what is still queued will not run in this process.
        let queued: Vec<i64> = lock(&self.inner).queue.drain(..).collect();
        for id in queued {
            if let Some(job) = self.update(id, |j| {
                j.state = JobState::Interrupted;
                j.error = Some("the daemon stopped before this job ran".into());
                j.finished_at = Some(store::now_rfc3339());
            }) && let Err(e) = self.persist(&job).await
            {
                tracing::error!("grasp job {id}: {e}");
            }
        }
    }
}

/// Records what the procedure reports on its job: persisted and announced.
struct JobProgress<'a> {
    jobs: &'a Jobs,
    id: i64,
    runs: RunDirectory,
    /// The springs' names, in spring order.
    springs: Vec<String>,
}

/// How long an attempt waits for the recorder to have stored its run's start.
const RUN_LOOKUP: Duration = Duration::from_secs(5);

impl JobProgress<'_> {
    async fn change(&self, f: impl FnOnce(&mut GraspJob)) {
        if let Some(j) = self.jobs.update(self.id, f)
            && let Err(e) = self.jobs.persist(&j).await
        {
            tracing::error!("grasp job {}: {e}", self.id);
        }
    }
}

impl Progress for JobProgress<'_> {
    async fn attempt_started(&mut self, temp_c: f64, t_s: f64, runs: Vec<Option<u64>>) {
        let known = self.jobs.get(self.id).is_some_and(|j| !j.runs.is_empty());
        // Each spring's run, as the recorder stored it (it may take a moment to start it).
        let mut recorded: Vec<JobRun> = Vec::new();
        if !known {
            for (spring, run) in runs.iter().enumerate() {
                let Some(run) = *run else { continue };
                let key = (spring, run);
                let found = tokio::time::timeout(
                    RUN_LOOKUP,
                    self.runs.wait_for(|runs| runs.contains_key(&key)),
                )
                .await;
                match found {
                    Ok(Ok(runs)) => {
                        if let Some(r) = runs.get(&key) {
                            recorded.push(JobRun {
                                spring: self.springs.get(spring).cloned().unwrap_or_default(),
                                run_id: r.id,
                                run_t0_s: r.t0_s,
                            });
                        }
                    }
                    _ => tracing::warn!(
                        "grasp job {}: the run of spring {spring} was not recorded (is the database failing?)",
                        self.id
                    ),
                }
            }
        }
        let now = store::now_rfc3339();
        self.change(|j| {
            if let Some(first) = recorded.first() {
                j.run_id = Some(first.run_id);
                j.run_t0_s = Some(first.run_t0_s);
            }
            if !recorded.is_empty() {
                j.runs = recorded;
            }
            if j.started_t_s.is_none() {
                j.started_t_s = Some(t_s);
                j.started_at = Some(now.clone());
            }
            j.attempts.push(Attempt {
                temp_c,
                verdict: None,
                mean_temp_c: None,
                note: None,
                started_at: Some(now),
                started_t_s: Some(t_s),
                ended_at: None,
                ended_t_s: None,
            })
        })
        .await;
    }

    async fn awaiting_verdict(&mut self) -> oneshot::Receiver<bool> {
        let (tx, rx) = oneshot::channel();
        lock(&self.jobs.inner).verdicts.insert(self.id, tx);
        self.change(|j| j.awaiting_verdict = true).await;
        rx
    }

    async fn attempt_finished(
        &mut self,
        verdict: Option<Verdict>,
        mean_temp_c: Option<f64>,
        t_s: f64,
    ) {
        lock(&self.jobs.inner).verdicts.remove(&self.id);
        let now = store::now_rfc3339();
        self.change(|j| {
            j.awaiting_verdict = false;
            if let Some(a) = j.attempts.last_mut() {
                a.verdict = verdict;
                a.mean_temp_c = mean_temp_c;
                a.ended_at = Some(now);
                a.ended_t_s = Some(t_s);
                if verdict.is_none() {
                    a.note = Some("no verdict before the timeout".into());
                }
            }
        })
        .await;
    }
}
