//! Grasp jobs: the paper's procedure (Fig. 11) as a queued job.
//!
//! One job runs at a time, in FIFO order. A job heats the springs to
//! `start_c`, waits for the temperature to settle, holds for `hold_s`, and asks
//! for a verdict: in simulation from the grasp model ([`crate::grasp`]) every
//! tick of the hold, on hardware from an observer
//! (`POST /api/v1/grasp-jobs/{id}/verdict`) within a timeout. Not held → the
//! setpoint rises by `step_c` and the attempt repeats, up to `max_c`. A held
//! object stays held at its grasp temperature; a failed, cancelled or faulted
//! job returns the gripper to idle. Every state change is persisted and
//! announced on the event stream. Jobs left queued or running by a previous
//! process are marked `interrupted` at start — the daemon never starts heating
//! on its own after a restart.

use super::store::{self, Store};
use crate::engine::{EngineEvent, EngineHandle, EngineState};
use crate::grasp::{GraspModel, GraspObject, ObjectSpec, Verdict};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use tokio::sync::{Notify, broadcast, oneshot, watch};
use utoipa::ToSchema;

/// `POST /api/v1/grasp-jobs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GraspJobSpec {
    pub object: ObjectSpec,
    #[serde(default = "default_start")]
    pub start_c: f64,
    #[serde(default = "default_step")]
    pub step_c: f64,
    #[serde(default = "default_hold")]
    pub hold_s: f64,
    #[serde(default = "default_max")]
    pub max_c: f64,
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
    pub temp_c: f64,
    /// `held`, `slipped`, `crushed`; `null` while running or when the verdict timed out.
    pub verdict: Option<Verdict>,
    /// Mean measured temperature during the hold.
    pub mean_temp_c: Option<f64>,
    pub note: Option<String>,
}

/// A grasp job as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct GraspJob {
    pub id: i64,
    pub state: JobState,
    pub spec: GraspJobSpec,
    pub object: GraspObject,
    pub attempts: Vec<Attempt>,
    /// The temperature at which the object was held.
    pub final_temp_c: Option<f64>,
    /// True while the running attempt waits for `POST …/verdict`.
    #[serde(default)]
    pub awaiting_verdict: bool,
    pub error: Option<String>,
    pub created_at: String,
    pub finished_at: Option<String>,
}

/// Announced on the event stream.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerEvent {
    Job { job: GraspJob },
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

/// How verdicts are reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VerdictSource {
    Simulated(GraspModel),
    Observer { timeout_s: f64 },
}

#[derive(Default)]
struct Inner {
    jobs: BTreeMap<i64, GraspJob>,
    queue: VecDeque<i64>,
    cancel: Option<(i64, watch::Sender<bool>)>,
    verdicts: HashMap<i64, oneshot::Sender<bool>>,
}

/// The job queue and its runner.
#[derive(Clone)]
pub struct Jobs {
    inner: Arc<Mutex<Inner>>,
    notify: Arc<Notify>,
    store: Store,
    events: broadcast::Sender<ServerEvent>,
    on_finished: Arc<dyn Fn(JobState) + Send + Sync>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum JobError {
    #[error("no grasp job {0}")]
    NotFound(i64),
    #[error("grasp job {0} is already {1}")]
    Finished(i64, &'static str),
    #[error("grasp job {0} is not waiting for a verdict")]
    NoVerdictPending(i64),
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
        })
    }

    pub fn list(&self) -> Vec<GraspJob> {
        lock(&self.inner).jobs.values().cloned().collect()
    }

    pub fn get(&self, id: i64) -> Option<GraspJob> {
        lock(&self.inner).jobs.get(&id).cloned()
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
            .call(move |c| store::update_job(c, id, state, &json))
            .await
            .map_err(|e| JobError::Store(e.to_string()))?;
        let _ = self.events.send(ServerEvent::Job { job: job.clone() });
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
        let mut job = GraspJob {
            id: 0,
            state: JobState::Queued,
            spec,
            object,
            attempts: Vec::new(),
            final_temp_c: None,
            awaiting_verdict: false,
            error: None,
            created_at: store::now_rfc3339(),
            finished_at: None,
        };
        let json = serde_json::to_string(&job).map_err(|e| JobError::Store(e.to_string()))?;
        let id = self
            .store
            .call(move |c| store::insert_job(c, "queued", &json))
            .await
            .map_err(|e| JobError::Store(e.to_string()))?;
        job.id = id;
        self.persist(&job).await?;
        {
            let mut inner = lock(&self.inner);
            inner.jobs.insert(id, job.clone());
            inner.queue.push_back(id);
        }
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

    /// The runner: forever, one job at a time.
    pub async fn run(self, engine: EngineHandle, source: VerdictSource, settle_timeout_s: f64) {
        loop {
            let next = lock(&self.inner).queue.pop_front();
            let Some(id) = next else {
                self.notify.notified().await;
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
            let outcome = self
                .execute(&job, &engine, source, settle_timeout_s, cancel_rx)
                .await;
            lock(&self.inner).cancel = None;
            lock(&self.inner).verdicts.remove(&id);
            let (state, final_temp, error) = match outcome {
                Outcome::Held(t) => (JobState::Succeeded, Some(t), None),
                Outcome::Failed(why) => (JobState::Failed, None, Some(why)),
                Outcome::Cancelled => (JobState::Cancelled, None, None),
            };
            if state != JobState::Succeeded
                && let Err(e) = engine.set_setpoint(None).await
            {
                tracing::error!("grasp job {id}: could not return to idle: {e}");
            }
            if let Some(job) = self.update(id, |j| {
                j.state = state;
                j.final_temp_c = final_temp;
                j.error = error;
                j.finished_at = Some(store::now_rfc3339());
            }) && let Err(e) = self.persist(&job).await
            {
                tracing::error!("grasp job {id}: {e}");
            }
        }
    }

    async fn execute(
        &self,
        job: &GraspJob,
        engine: &EngineHandle,
        source: VerdictSource,
        settle_timeout_s: f64,
        mut cancel: watch::Receiver<bool>,
    ) -> Outcome {
        let mut events = engine.subscribe();
        let spec = &job.spec;
        let mut temp = spec.start_c;
        while temp <= spec.max_c + 1e-9 {
            let attempt = self.update(job.id, |j| {
                j.attempts.push(Attempt {
                    temp_c: temp,
                    verdict: None,
                    mean_temp_c: None,
                    note: None,
                })
            });
            if let Some(j) = attempt {
                let _ = self.persist(&j).await;
            }
            if let Err(e) = engine.set_setpoint(Some(temp)).await {
                return Outcome::Failed(format!("setpoint {temp} °C refused: {e}"));
            }
            // Settle: five consecutive samples within ±0.5 °C, in engine time.
            let mut start_t = None;
            let mut inside = 0;
            loop {
                let s = match next_sample(&mut events, &mut cancel).await {
                    Ok(s) => s,
                    Err(outcome) => return outcome,
                };
                let t0 = *start_t.get_or_insert(s.t_s);
                inside = if (s.temp_c - temp).abs() <= 0.5 {
                    inside + 1
                } else {
                    0
                };
                if inside >= 5 {
                    break;
                }
                if s.t_s - t0 > settle_timeout_s {
                    return Outcome::Failed(format!(
                        "the spring did not reach {temp} °C within {settle_timeout_s} s"
                    ));
                }
            }
            // Hold.
            let object = &job.object;
            let mut hold_start = None;
            let (mut sum, mut n) = (0.0, 0usize);
            let mut verdict = None;
            loop {
                let s = match next_sample(&mut events, &mut cancel).await {
                    Ok(s) => s,
                    Err(outcome) => return outcome,
                };
                let t0 = *hold_start.get_or_insert(s.t_s);
                sum += s.temp_c;
                n += 1;
                if let VerdictSource::Simulated(model) = source {
                    match model.verdict(object, s.temp_c) {
                        Verdict::Held => {}
                        other => {
                            verdict = Some(other);
                            break;
                        }
                    }
                }
                if s.t_s - t0 >= spec.hold_s {
                    break;
                }
            }
            let verdict = match (verdict, source) {
                (Some(v), _) => Some(v),
                (None, VerdictSource::Simulated(_)) => Some(Verdict::Held),
                (None, VerdictSource::Observer { timeout_s }) => {
                    let (tx, rx) = oneshot::channel();
                    lock(&self.inner).verdicts.insert(job.id, tx);
                    if let Some(j) = self.update(job.id, |j| j.awaiting_verdict = true) {
                        let _ = self.persist(&j).await;
                    }
                    let verdict = tokio::select! {
                        _ = cancel.changed() => return Outcome::Cancelled,
                        r = tokio::time::timeout(std::time::Duration::from_secs_f64(timeout_s), rx) => match r {
                            Ok(Ok(true)) => Some(Verdict::Held),
                            Ok(Ok(false)) => Some(Verdict::Slipped),
                            _ => None,
                        },
                    };
                    self.update(job.id, |j| j.awaiting_verdict = false);
                    verdict
                }
            };
            let mean = (n > 0).then(|| sum / n as f64);
            if let Some(j) = self.update(job.id, |j| {
                if let Some(a) = j.attempts.last_mut() {
                    a.verdict = verdict;
                    a.mean_temp_c = mean;
                    if verdict.is_none() {
                        a.note = Some("no verdict before the timeout".into());
                    }
                }
            }) {
                let _ = self.persist(&j).await;
            }
            match verdict {
                Some(Verdict::Held) => return Outcome::Held(temp),
                Some(Verdict::Crushed) => {
                    return Outcome::Failed(format!("{} crushed at {temp} °C", object.name));
                }
                Some(Verdict::Slipped) => temp += spec.step_c,
                None => {
                    return Outcome::Failed(
                        "no verdict from the observer before the timeout".into(),
                    );
                }
            }
        }
        Outcome::Failed(format!("not held up to max_c {} °C", spec.max_c))
    }
}

/// The next telemetry sample of a healthy loop, or why the job must end.
async fn next_sample(
    events: &mut broadcast::Receiver<EngineEvent>,
    cancel: &mut watch::Receiver<bool>,
) -> Result<crate::engine::TelemetrySample, Outcome> {
    loop {
        let event = tokio::select! {
            _ = cancel.changed() => return Err(Outcome::Cancelled),
            e = events.recv() => e,
        };
        match event {
            Ok(EngineEvent::Sample(s)) if s.state == EngineState::Fault => {
                return Err(Outcome::Failed(format!(
                    "fault: {}",
                    describe_faults(&s.faults)
                )));
            }
            Ok(EngineEvent::Sample(s)) => return Ok(s),
            Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => continue,
            Err(broadcast::error::RecvError::Closed) => {
                return Err(Outcome::Failed("control engine stopped".into()));
            }
        }
    }
}

enum Outcome {
    Held(f64),
    Failed(String),
    Cancelled,
}

fn describe_faults(faults: &[crate::safety::Fault]) -> String {
    let v: Vec<String> = faults
        .iter()
        .map(|f| format!("{} ({})", f.kind, f.detail))
        .collect();
    if v.is_empty() {
        "latched fault".into()
    } else {
        v.join("; ")
    }
}
