//! The REST handlers under `/api/v1`, plus health, readiness and metrics.

use super::AppState;
use super::error::{ApiError, ApiJson, ApiPath, ApiQuery, ErrorBody};
use super::jobs::{GraspJob, GraspJobSpec, JobError, Page, validate};
use super::store::{self, RunInfo};
use super::telemetry::HistoryQuery;
use crate::control::ControllerKind;
use crate::engine::{EngineState, Springs, TelemetrySample};
use crate::experiment::{Experiment, ExperimentProgress};
use crate::recording::{ExtraColumns, RecordingWriter};
use crate::safety::Fault;
use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::ToSchema;

type Shared = State<Arc<AppState>>;

/// `GET /api/v1/status`: the gripper as a whole. With one spring every field is that spring's;
/// with several, `springs` has each and the top-level fields summarise them (see each field).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Status {
    /// `idle`, `regulating`, `grasping` or `fault` (`fault` if any spring is in fault,
    /// `regulating` if any regulates).
    pub state: String,
    /// Measured spring temperature, °C; with several springs their mean; `null` on a sensor
    /// fault (of any spring) or before the first tick.
    pub temp_c: Option<f64>,
    /// The accepted setpoint (it reaches the loop at the next tick); with several springs the
    /// setpoint they share, `null` when they differ (see `springs`).
    pub setpoint_c: Option<f64>,
    /// 0–10: PWM 0–100 %, 11: fan on; `null` when the springs apply different actions.
    pub action: Option<u8>,
    /// Heater PWM duty applied, %; with several springs their mean.
    pub duty_pct: Option<f64>,
    /// Fan on (any spring's, with several).
    pub fan: Option<bool>,
    /// The controller in charge; `null` when the springs run different ones.
    pub controller: Option<ControllerKind>,
    /// `onnxruntime` or `tract` while the DQN is loaded.
    pub inference_backend: Option<String>,
    /// `sim` or `serial`.
    pub backend: String,
    /// The plant file's name (what the simulator, the MPC and the emulator model); with
    /// several springs the distinct names, comma-separated.
    pub plant: String,
    /// Latched faults of every spring (each names its `spring`): while any is latched the
    /// spring's heater is off and its fan on.
    pub faults: Vec<Fault>,
    /// Wall seconds since the daemon started.
    pub uptime_s: f64,
    /// Engine time of the latest tick (plant time in simulation).
    pub engine_time_s: Option<f64>,
    /// Engine seconds per wall second (1 on hardware).
    pub speed: f64,
    /// The grasp job running now, if any.
    pub grasp_job: Option<i64>,
    /// Each spring, in order (`GET /springs`).
    pub springs: Vec<SpringStatus>,
}

/// One spring now (`GET /api/v1/springs/{name}`).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct SpringStatus {
    /// Its name (`[[springs]]`; `default` with one spring).
    pub name: String,
    /// `idle`, `regulating` or `fault`.
    pub state: String,
    /// Measured temperature, °C; `null` on a sensor fault or before the first tick.
    pub temp_c: Option<f64>,
    /// Its accepted setpoint (it reaches the loop at the next tick).
    pub setpoint_c: Option<f64>,
    /// 0–10: PWM 0–100 %, 11: fan on.
    pub action: Option<u8>,
    /// Heater PWM duty applied, %.
    pub duty_pct: Option<f64>,
    /// Fan on.
    pub fan: Option<bool>,
    /// The controller in charge.
    pub controller: Option<ControllerKind>,
    /// `onnxruntime` or `tract` while its controller is the DQN.
    pub inference_backend: Option<String>,
    /// Its plant file's name.
    pub plant: String,
    /// Its MCU channel (serial backend).
    pub channel: u32,
    /// Its latched faults.
    pub faults: Vec<Fault>,
    /// Engine time of its latest sample.
    pub engine_time_s: Option<f64>,
    /// The identification experiment it is playing (`PUT /springs/{name}/experiment`): the
    /// step and the time; `null` when none is.
    pub experiment: Option<ExperimentProgress>,
}

fn spring_status(s: &AppState, index: usize, latest: Option<&TelemetrySample>) -> SpringStatus {
    let info = &s.springs[index];
    let controller = latest.map(|l| l.controller);
    SpringStatus {
        name: info.name.clone(),
        state: latest
            .map_or("idle", |l| match l.state {
                EngineState::Fault => "fault",
                EngineState::Regulating => "regulating",
                EngineState::Idle => "idle",
            })
            .into(),
        temp_c: latest.map(|l| l.temp_c).filter(|t| t.is_finite()),
        // An experiment moves the setpoint itself: the loop's is the one in force.
        setpoint_c: match latest {
            Some(l) if l.experiment.is_some() => l.setpoint_c,
            _ => s.engine.commanded_setpoint(index),
        },
        action: latest.map(|l| l.action.index() as u8),
        duty_pct: latest.map(|l| l.duty_pct),
        fan: latest.map(|l| l.fan),
        controller,
        inference_backend: controller.and_then(|k| info.inference_backend(k)),
        plant: info.plant_name.clone(),
        channel: info.channel,
        faults: latest.map(|l| l.faults.clone()).unwrap_or_default(),
        engine_time_s: latest.map(|l| l.t_s),
        experiment: latest.and_then(|l| l.experiment),
    }
}

/// Every spring's status, in order, from one snapshot of the latest tick.
fn springs_now(s: &AppState, latest: &[TelemetrySample]) -> Vec<SpringStatus> {
    (0..s.springs.len())
        .map(|i| spring_status(s, i, latest.get(i)))
        .collect()
}

/// The one value every spring shares, if they all share it.
fn common<T: PartialEq + Clone>(mut values: impl Iterator<Item = T>) -> Option<T> {
    let first = values.next()?;
    values.all(|v| v == first).then_some(first)
}

/// The gripper's state now.
///
/// Temperature, setpoint, the action applied (duty and fan), the controller and inference
/// backend, backend and plant, the state (`idle`, `regulating`, `grasping`, `fault`) with the
/// latched faults, the engine clock and the speed — and each spring in `springs`. With one
/// spring the top-level fields are that spring's; with several they summarise (mean
/// temperature and duty, the shared setpoint and controller or `null`, every fault).
#[utoipa::path(get, path = "/api/v1/status", tag = "control", responses((status = 200, body = Status, description = "the state now")))]
pub async fn status(State(s): Shared) -> Json<Status> {
    // One snapshot for the whole answer: a second read of the loop's latest tick
    // could see a newer one (or the first, when the snapshot was taken before it),
    // and report an engine time beside springs that have no sample yet.
    let latest = s.engine.latest();
    let springs = springs_now(&s, &latest);
    let job = s.jobs.running();
    let any = |state: &str| springs.iter().any(|sp| sp.state == state);
    let state = if any("fault") {
        "fault"
    } else if job.is_some() {
        "grasping"
    } else if any("regulating") {
        "regulating"
    } else {
        "idle"
    };
    let n = springs.len() as f64;
    let mean = |f: fn(&SpringStatus) -> Option<f64>| {
        springs
            .iter()
            .map(f)
            .sum::<Option<f64>>()
            .map(|sum| sum / n)
    };
    let mut plants: Vec<String> = Vec::new();
    for sp in &springs {
        if !plants.contains(&sp.plant) {
            plants.push(sp.plant.clone());
        }
    }
    Json(Status {
        state: state.into(),
        temp_c: mean(|sp| sp.temp_c),
        setpoint_c: common(springs.iter().map(|sp| sp.setpoint_c)).flatten(),
        action: common(springs.iter().map(|sp| sp.action)).flatten(),
        duty_pct: mean(|sp| sp.duty_pct),
        fan: springs
            .iter()
            .all(|sp| sp.fan.is_some())
            .then(|| springs.iter().any(|sp| sp.fan == Some(true))),
        controller: common(springs.iter().map(|sp| sp.controller)).flatten(),
        inference_backend: common(springs.iter().map(|sp| sp.inference_backend.clone())).flatten(),
        backend: s.backend_kind.to_string(),
        plant: plants.join(", "),
        faults: springs.iter().flat_map(|sp| sp.faults.clone()).collect(),
        uptime_s: s.started.elapsed().as_secs_f64(),
        engine_time_s: latest.first().map(|l| l.t_s),
        speed: s.config.speed,
        grasp_job: job,
        springs,
    })
}

/// The index of the spring named `name`, or what to tell a client that names none.
fn find_spring(s: &AppState, name: &str) -> Result<usize, String> {
    s.engine.spring_index(name).ok_or_else(|| {
        format!(
            "no spring {name:?}; this gripper has {}",
            s.engine.springs().join(", ")
        )
    })
}

/// The spring a path names, or a 404 that lists the springs there are.
fn spring_index(s: &AppState, name: &str) -> Result<usize, ApiError> {
    find_spring(s, name).map_err(ApiError::not_found)
}

/// A `?spring=` filter that names no spring: a 422 naming the field and listing the springs.
fn check_spring_query(s: &AppState, name: &str) -> Result<usize, ApiError> {
    find_spring(s, name).map_err(|m| ApiError::unprocessable("unknown_spring", "spring", m))
}

/// The gripper's springs.
///
/// Each with its state, temperature, setpoint, action, controller, plant, MCU channel and
/// faults. One spring named `default` unless the configuration has `[[springs]]`.
#[utoipa::path(get, path = "/api/v1/springs", tag = "springs", responses((status = 200, body = Vec<SpringStatus>, description = "every spring, in order")))]
pub async fn list_springs(State(s): Shared) -> Json<Vec<SpringStatus>> {
    Json(springs_now(&s, &s.engine.latest()))
}

/// One spring now.
#[utoipa::path(get, path = "/api/v1/springs/{name}", tag = "springs", params(("name" = String, Path, description = "the spring's name (`GET /springs`)")),
    responses((status = 200, body = SpringStatus, description = "the spring now"), (status = 404, body = ErrorBody, description = "no such spring")))]
pub async fn get_spring(
    State(s): Shared,
    ApiPath(name): ApiPath<String>,
) -> Result<Json<SpringStatus>, ApiError> {
    let i = spring_index(&s, &name)?;
    let latest = s.engine.latest();
    Ok(Json(spring_status(&s, i, latest.get(i))))
}

/// `PUT /api/v1/setpoint`.
#[derive(Debug, Clone, PartialEq, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SetpointRequest {
    /// Required. °C, within `setpoint_min_c`–`setpoint_max_c` (default 30–75).
    pub temp_c: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct SetpointResponse {
    /// The accepted setpoint, °C; `null` after `DELETE` (idle).
    pub setpoint_c: Option<f64>,
}

/// Regulate at a temperature.
///
/// Takes effect at the next control tick. From idle this starts a new run (a recording).
/// Refused with 422 naming `temp_c` outside `setpoint_min_c`–`setpoint_max_c` (30–75 °C by
/// default), 409 while a grasp job owns the setpoint.
#[utoipa::path(put, path = "/api/v1/setpoint", tag = "control", request_body = SetpointRequest,
    responses((status = 200, body = SetpointResponse, description = "accepted; the loop applies it at its next tick"), (status = 409, body = ErrorBody, description = "a grasp job owns the setpoint"), (status = 422, body = ErrorBody, description = "`temp_c` is missing or outside the allowed range")))]
pub async fn put_setpoint(
    State(s): Shared,
    ApiJson(req): ApiJson<SetpointRequest>,
) -> Result<Json<SetpointResponse>, ApiError> {
    set_setpoint(&s, Springs::All, Some(req.temp_c)).await
}

/// Go idle.
///
/// Every spring: heater off, fan on until the spring is below 30 °C; the runs end. 409 while a
/// grasp job owns the setpoint (cancel it first).
#[utoipa::path(delete, path = "/api/v1/setpoint", tag = "control",
    responses((status = 200, body = SetpointResponse, description = "idle: heater off, fan until cool"), (status = 409, body = ErrorBody, description = "a grasp job owns the setpoint")))]
pub async fn delete_setpoint(State(s): Shared) -> Result<Json<SetpointResponse>, ApiError> {
    set_setpoint(&s, Springs::All, None).await
}

/// Regulate one spring at a temperature.
///
/// Like `PUT /setpoint`, for this spring alone (the others keep theirs). From idle this starts
/// a new run of this spring. 404 for an unknown spring, 422 naming `temp_c` outside
/// `setpoint_min_c`–`setpoint_max_c`, 409 while a grasp job owns the setpoints.
#[utoipa::path(put, path = "/api/v1/springs/{name}/setpoint", tag = "springs", request_body = SetpointRequest,
    params(("name" = String, Path, description = "the spring's name")),
    responses((status = 200, body = SetpointResponse, description = "accepted; the loop applies it at its next tick"), (status = 404, body = ErrorBody, description = "no such spring"), (status = 409, body = ErrorBody, description = "a grasp job owns the setpoints"), (status = 422, body = ErrorBody, description = "`temp_c` is missing or outside the allowed range")))]
pub async fn put_spring_setpoint(
    State(s): Shared,
    ApiPath(name): ApiPath<String>,
    ApiJson(req): ApiJson<SetpointRequest>,
) -> Result<Json<SetpointResponse>, ApiError> {
    let i = spring_index(&s, &name)?;
    set_setpoint(&s, Springs::One(i), Some(req.temp_c)).await
}

/// Put one spring idle.
///
/// Heater off, fan until cool, its run ends; the other springs keep regulating. 404 for an
/// unknown spring, 409 while a grasp job owns the setpoints.
#[utoipa::path(delete, path = "/api/v1/springs/{name}/setpoint", tag = "springs",
    params(("name" = String, Path, description = "the spring's name")),
    responses((status = 200, body = SetpointResponse, description = "idle"), (status = 404, body = ErrorBody, description = "no such spring"), (status = 409, body = ErrorBody, description = "a grasp job owns the setpoints")))]
pub async fn delete_spring_setpoint(
    State(s): Shared,
    ApiPath(name): ApiPath<String>,
) -> Result<Json<SetpointResponse>, ApiError> {
    let i = spring_index(&s, &name)?;
    set_setpoint(&s, Springs::One(i), None).await
}

async fn set_setpoint(
    s: &AppState,
    springs: Springs,
    temp_c: Option<f64>,
) -> Result<Json<SetpointResponse>, ApiError> {
    let (lo, hi) = (s.config.setpoint_min_c, s.config.setpoint_max_c);
    if let Some(t) = temp_c
        && !(t.is_finite() && (lo..=hi).contains(&t))
    {
        return Err(ApiError::unprocessable(
            "out_of_range",
            "temp_c",
            format!("temp_c {t} °C is outside the allowed {lo}–{hi} °C"),
        ));
    }
    if let Some(job) = s.jobs.running() {
        return Err(ApiError::conflict(format!(
            "grasp job {job} is running and owns the setpoint; cancel it first"
        )));
    }
    s.engine.set_springs_setpoint(springs, temp_c).await?;
    Ok(Json(SetpointResponse { setpoint_c: temp_c }))
}

/// `PUT /api/v1/controller`.
#[derive(Debug, Clone, PartialEq, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerRequest {
    /// Required. `dqn`, `mpc`, `pid` or `bangbang`.
    pub kind: ControllerKind,
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ControllerResponse {
    /// The controller now in charge.
    pub controller: ControllerKind,
    /// `onnxruntime` or `tract` for the DQN; `null` otherwise.
    pub inference_backend: Option<String>,
}

/// Switch the controller, live and bumpless.
///
/// `dqn`, `mpc`, `pid` or `bangbang`. PID's integrator is seeded from the last applied duty, the
/// DQN's action history and the MPC's last action with the last applied action. 409 naming
/// `kind` when the DQN has no model loaded.
#[utoipa::path(put, path = "/api/v1/controller", tag = "control", request_body = ControllerRequest,
    responses((status = 200, body = ControllerResponse, description = "switched; the new controller decides from the next tick"), (status = 409, body = ErrorBody, description = "no DQN model loaded"), (status = 422, body = ErrorBody, description = "`kind` is not a controller")))]
pub async fn put_controller(
    State(s): Shared,
    ApiJson(req): ApiJson<ControllerRequest>,
) -> Result<Json<ControllerResponse>, ApiError> {
    switch_controller(&s, Springs::All, req.kind).await
}

/// The name of a spring playing an experiment, if one is.
fn playing_experiment(s: &AppState) -> Option<String> {
    let i = s.engine.playing_experiment()?;
    s.engine.springs().get(i).cloned()
}

/// `PUT /api/v1/springs/{name}/experiment`: what was started.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ExperimentResponse {
    /// The spring playing it.
    pub spring: String,
    /// Its steps.
    pub steps: usize,
    /// Its whole length, engine seconds.
    pub duration_s: f64,
}

/// Play an identification experiment on one spring.
///
/// The body is the experiment file `smagrip excite` writes, as JSON: `{"step": [{"setpoint_c":
/// 40, "duration_s": 120, "purpose": "warm-up"}, {"duty_pct": 60, "duration_s": 25}, {"fan":
/// true, "duration_s": 8}]}` — each step exactly one of a setpoint (closed loop, the spring's
/// controller), a heater duty (a multiple of 10 %, fan off) or the fan (heater off). The loop
/// plays it tick by tick on engine time from its next tick, as one run recorded like any other
/// (`GET /runs`, its `recording.csv` is what `smagrip sysid` reads; open-loop rows have an empty
/// `setpoint_c`); the supervisor keeps every limit over the open-loop holds. The spring's status
/// shows the step (`experiment`). A new setpoint for the spring, `DELETE …/setpoint` or a fault
/// ends it, and its run with it (what follows is a run of its own); grasp jobs are refused while
/// it plays. 422 naming the field (`step[2].duty_pct`) for a bad step, a setpoint outside
/// `setpoint_min_c`–`setpoint_max_c`, or no setpoint step at all (a run is recorded under its
/// first setpoint); 409 while a grasp job runs or waits, while the spring is in fault or already
/// plays an experiment; 404 for an unknown spring.
#[utoipa::path(put, path = "/api/v1/springs/{name}/experiment", tag = "springs", request_body = Experiment,
    params(("name" = String, Path, description = "the spring's name")),
    responses((status = 202, body = ExperimentResponse, description = "accepted; the loop starts it at its next tick"), (status = 404, body = ErrorBody, description = "no such spring"), (status = 409, body = ErrorBody, description = "a grasp job owns the setpoints, or the spring is in fault or already plays an experiment"), (status = 422, body = ErrorBody, description = "a step is invalid (named in `field`)")))]
pub async fn put_spring_experiment(
    State(s): Shared,
    ApiPath(name): ApiPath<String>,
    ApiJson(experiment): ApiJson<Experiment>,
) -> Result<Response, ApiError> {
    let i = spring_index(&s, &name)?;
    experiment
        .validate(s.config.setpoint_min_c, s.config.setpoint_max_c)
        .map_err(|e| ApiError::unprocessable("invalid_experiment", &e.field(), e.to_string()))?;
    if experiment.first_setpoint_c().is_none() {
        return Err(ApiError::unprocessable(
            "invalid_experiment",
            "step",
            "the experiment has no setpoint_c step: the daemon records a run under its first setpoint, so give at least one (a warm-up)",
        ));
    }
    // Until the loop has started it: a job submitted meanwhile waits, then sees it.
    let _owner = s.setpoint_owner.lock().await;
    if let Some(job) = s.jobs.pending() {
        return Err(ApiError::conflict(format!(
            "grasp job {job} is running or queued and owns the setpoints; wait for it or cancel it"
        )));
    }
    let response = ExperimentResponse {
        spring: name,
        steps: experiment.steps.len(),
        duration_s: experiment.duration_s(),
    };
    s.engine.start_experiment(i, experiment).await?;
    Ok((StatusCode::ACCEPTED, Json(response)).into_response())
}

/// Switch one spring's controller, live and bumpless.
///
/// As `PUT /controller`, for this spring alone (built with its plant file and model). 404 for an
/// unknown spring.
#[utoipa::path(put, path = "/api/v1/springs/{name}/controller", tag = "springs", request_body = ControllerRequest,
    params(("name" = String, Path, description = "the spring's name")),
    responses((status = 200, body = ControllerResponse, description = "switched; the new controller decides from the next tick"), (status = 404, body = ErrorBody, description = "no such spring"), (status = 409, body = ErrorBody, description = "no DQN model loaded"), (status = 422, body = ErrorBody, description = "`kind` is not a controller")))]
pub async fn put_spring_controller(
    State(s): Shared,
    ApiPath(name): ApiPath<String>,
    ApiJson(req): ApiJson<ControllerRequest>,
) -> Result<Json<ControllerResponse>, ApiError> {
    let i = spring_index(&s, &name)?;
    switch_controller(&s, Springs::One(i), req.kind).await
}

async fn switch_controller(
    s: &Arc<AppState>,
    springs: Springs,
    kind: ControllerKind,
) -> Result<Json<ControllerResponse>, ApiError> {
    let targets: Vec<usize> = match springs {
        Springs::All => (0..s.springs.len()).collect(),
        Springs::One(i) => vec![i],
    };
    // Built off the async runtime (starting a model session can take a while).
    let state = s.clone();
    let list = targets.clone();
    let controllers = tokio::task::spawn_blocking(move || {
        list.iter()
            .map(|&i| state.springs[i].factory.build(kind).map(|c| (i, c)))
            .collect::<Result<Vec<_>, _>>()
    })
    .await
    .map_err(|e| ApiError::internal(e.to_string()))?
    .map_err(|e| ApiError::conflict(e.to_string()).field("kind"))?;
    s.engine.set_controllers(controllers).await?;
    let mut backend = None;
    for &i in &targets {
        let info = &s.springs[i];
        backend = info.inference_backend(kind);
        let shown = backend.as_deref().unwrap_or("none");
        s.metrics.set_info(
            &info.name,
            kind.as_str(),
            shown,
            &s.backend_kind.to_string(),
        );
    }
    Ok(Json(ControllerResponse {
        controller: kind,
        inference_backend: backend,
    }))
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ClearedResponse {
    /// The faults that were latched and are now cleared.
    pub cleared: Vec<Fault>,
}

/// Clear latched faults.
///
/// They latch again at once if their condition persists. 409 (nothing cleared) while the backend
/// is unhealthy: the MCU link down, no fresh valid sample, the MCU still reporting a fault flag.
/// No body.
#[utoipa::path(post, path = "/api/v1/faults/clear", tag = "control",
    responses((status = 200, body = ClearedResponse, description = "the faults that were cleared (empty when none were latched)"), (status = 409, body = ErrorBody, description = "the backend is not healthy (MCU link down, no valid sample): faults stay latched")))]
pub async fn clear_faults(State(s): Shared) -> Result<Json<ClearedResponse>, ApiError> {
    Ok(Json(ClearedResponse {
        cleared: s.engine.clear_faults().await?,
    }))
}

/// Queue a grasp job: the paper's procedure for one object.
///
/// Heat to `start_c`, wait until five consecutive samples are within ±0.5 °C, hold `hold_s`
/// (engine seconds), verdict; not held → `+step_c` and again, up to `max_c`. Jobs run one at a
/// time, in order. 202 with the job as queued; wait for it with `GET /grasp-jobs/{id}?wait_s=`
/// or the WebSocket's `job` events. 429 when `max_queued_jobs` are waiting; 409 while a spring
/// plays an identification experiment.
#[utoipa::path(post, path = "/api/v1/grasp-jobs", tag = "grasp", request_body = GraspJobSpec,
    responses((status = 202, body = GraspJob, description = "queued: the job with its id"), (status = 409, body = ErrorBody, description = "a spring is playing an identification experiment"), (status = 422, body = ErrorBody, description = "a field is missing, unknown, of the wrong type or out of range (named in `field`)"), (status = 429, body = ErrorBody, description = "max_queued_jobs jobs are already waiting")))]
pub async fn create_job(
    State(s): Shared,
    ApiJson(spec): ApiJson<GraspJobSpec>,
) -> Result<Response, ApiError> {
    let object = validate(&spec, s.config.setpoint_min_c, s.config.setpoint_max_c)
        .map_err(|(field, message)| ApiError::unprocessable("invalid_field", &field, message))?;
    // Until the job is in the queue: an experiment sent meanwhile waits, then sees it.
    let _owner = s.setpoint_owner.lock().await;
    if let Some(name) = playing_experiment(&s) {
        return Err(ApiError::conflict(format!(
            "spring {name:?} is playing an identification experiment; wait for it to end or stop it with DELETE /api/v1/springs/{name}/setpoint"
        )));
    }
    let job = s.jobs.submit(spec, object).await.map_err(job_error)?;
    Ok((StatusCode::ACCEPTED, Json(job)).into_response())
}

/// The object catalog a job can name.
///
/// `{"object": {"name": …}}` picks one; each with its mass, friction and crush force (the
/// dashboard's job form lists it).
#[utoipa::path(get, path = "/api/v1/grasp-objects", tag = "grasp", responses((status = 200, body = Vec<crate::grasp::GraspObject>, description = "the catalog")))]
pub async fn grasp_objects() -> Json<Vec<crate::grasp::GraspObject>> {
    Json(crate::grasp::catalog())
}

/// `?limit=&before=` on the job and run lists.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PageQuery {
    /// How many, newest first: 1–1000, default 100.
    pub limit: Option<usize>,
    /// Only ids below this one (the last id of the previous page).
    pub before: Option<i64>,
}

impl PageQuery {
    fn page(self) -> Result<Page, ApiError> {
        let limit = self.limit.unwrap_or(100);
        if !(1..=1000).contains(&limit) {
            return Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                "invalid_query",
                format!("limit {limit} is outside 1–1000"),
            )
            .field("limit"));
        }
        Ok(Page {
            limit,
            before: self.before,
        })
    }
}

/// List grasp jobs, newest first.
#[utoipa::path(get, path = "/api/v1/grasp-jobs", tag = "grasp", params(PageQuery),
    responses((status = 200, body = Vec<GraspJob>, description = "newest first")))]
pub async fn list_jobs(
    State(s): Shared,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Json<Vec<GraspJob>>, ApiError> {
    Ok(Json(s.jobs.list(q.page()?)))
}

/// `?wait_s=` on `GET /grasp-jobs/{id}`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct WaitQuery {
    /// Long-poll: answer as soon as the job is final (succeeded, failed,
    /// cancelled, interrupted), or after this many wall seconds with the job as
    /// it is then (0–300, default 0: at once).
    pub wait_s: Option<f64>,
}

/// One grasp job; with `wait_s`, a long-poll until it is final.
///
/// The job's state, every attempt (temperature, verdict, mean temperature, wall and engine start
/// and end), the grasp temperature, its run (`run_id`, `run_t0_s`) and engine-time window.
#[utoipa::path(get, path = "/api/v1/grasp-jobs/{id}", tag = "grasp", params(("id" = i64, Path, description = "the grasp job's id"), WaitQuery),
    responses((status = 200, body = GraspJob, description = "the job (final, or as it is when `wait_s` ran out)"), (status = 404, body = ErrorBody, description = "no such job"), (status = 422, body = ErrorBody, description = "`wait_s` is outside 0–300")))]
pub async fn get_job(
    State(s): Shared,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<WaitQuery>,
) -> Result<Json<GraspJob>, ApiError> {
    let wait_s = q.wait_s.unwrap_or(0.0);
    if !(wait_s.is_finite() && (0.0..=super::jobs::MAX_WAIT_S).contains(&wait_s)) {
        return Err(ApiError::unprocessable(
            "out_of_range",
            "wait_s",
            format!("wait_s {wait_s} is outside 0–{} s", super::jobs::MAX_WAIT_S),
        ));
    }
    let job = if wait_s > 0.0 {
        let mut stopping = s.stopping.clone();
        tokio::select! {
            job = s.jobs.wait_final(id, std::time::Duration::from_secs_f64(wait_s)) => job,
            // A stopping daemon answers with the job as it is.
            _ = stopping.wait_for(|stop| *stop) => s.jobs.get(id),
        }
    } else {
        s.jobs.get(id)
    };
    job.map(Json)
        .ok_or_else(|| ApiError::not_found(format!("no grasp job {id}")))
}

/// The job's own rows of its run, as CSV.
///
/// Exactly the rows from the job's first attempt's first sample to its end (its final verdict,
/// fault or cancellation); while the job runs, the rows so far. Served once the job's last row is
/// stored.
#[utoipa::path(get, path = "/api/v1/grasp-jobs/{id}/recording.csv", tag = "grasp", params(("id" = i64, Path, description = "the grasp job's id"), SpringQuery),
    responses((status = 200, content_type = "text/csv", body = String, description = "the job's rows of its run (`run_id`), from its first attempt's first sample to its end (so far, while it runs), in the canonical format (proto/recording.md); `t_s` counts from the run's start (engine time = `t_s` + the job's `run_t0_s`)"),
        (status = 400, body = ErrorBody, description = "several springs and no `spring` named"), (status = 404, body = ErrorBody, description = "no such job"), (status = 422, body = ErrorBody, description = "`spring` names no spring"), (status = 409, body = ErrorBody, description = "the job has no rows (it has not started heating, or its run was not recorded)"),
        (status = 503, body = ErrorBody, description = "the job's last rows are not stored yet (the database is failing); retry")))]
pub async fn job_recording(
    State(s): Shared,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<SpringQuery>,
) -> Result<Response, ApiError> {
    let job = s
        .jobs
        .get(id)
        .ok_or_else(|| ApiError::not_found(format!("no grasp job {id}")))?;
    let spring = match (q.spring, s.springs.len()) {
        (Some(name), _) => {
            check_spring_query(&s, &name)?;
            Some(name)
        }
        (None, 1) => None,
        (None, _) => {
            return Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                "invalid_query",
                format!(
                    "a job has a recording per spring: name one with ?spring= ({})",
                    s.engine.springs().join(", ")
                ),
            )
            .field("spring"));
        }
    };
    let Some((run, from, to)) = job.recording_window(spring.as_deref()) else {
        return Err(ApiError::conflict(format!(
            "grasp job {id} has no recording: it is {} and {}",
            job.state.as_str(),
            if job.started_t_s.is_none() {
                "never started an attempt"
            } else {
                "its run was not recorded (see /readyz)"
            }
        )));
    };
    if to.is_finite() {
        // The recorder stores rows once a second: wait until it has the job's last one.
        let mut runs = s.runs.clone();
        let stored = tokio::time::timeout(
            std::time::Duration::from_secs(5),
            runs.wait_for(|runs| {
                runs.values()
                    .find(|r| r.id == run)
                    .is_none_or(|r| r.stored_through_s.is_some_and(|t| t >= to - 1e-6))
            }),
        )
        .await
        // (consumed here: the directory's lock is not held past this line)
        .is_ok_and(|found| found.is_ok());
        if !stored {
            return Err(ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "not_stored",
                format!(
                    "grasp job {id}'s last rows are not in the database yet (see /readyz); retry"
                ),
            ));
        }
    }
    let rows = s
        .store
        .call(move |c| store::run_rows_between(c, run, from, to))
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?;
    csv_response(&rows)
}

/// Cancel a queued or running job.
///
/// A running job stops heating (the gripper goes idle); 409 when the job is already final.
#[utoipa::path(delete, path = "/api/v1/grasp-jobs/{id}", tag = "grasp", params(("id" = i64, Path, description = "the grasp job's id")),
    responses((status = 200, body = GraspJob, description = "the job: `cancelled` if it was queued; a running job reports `cancelled` once the runner has stopped it"), (status = 404, body = ErrorBody, description = "no such job"), (status = 409, body = ErrorBody, description = "the job is already final")))]
pub async fn cancel_job(
    State(s): Shared,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<GraspJob>, ApiError> {
    s.jobs.cancel(id).await.map(Json).map_err(job_error)
}

/// `POST /api/v1/grasp-jobs/{id}/verdict` (hardware: an observer's word).
#[derive(Debug, Clone, PartialEq, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct VerdictRequest {
    /// Required. `true`: the object is held (the job succeeds at this temperature); `false`: it
    /// slipped (the next attempt is `step_c` hotter).
    pub held: bool,
}

/// An observer's verdict on the running attempt.
///
/// With `grasp_verdicts = "observer"` (always on hardware): after each hold the job shows
/// `"awaiting_verdict": true` and waits up to `grasp_verdict_timeout_s` wall seconds for this.
/// 409 when the grasp model decides (simulation) or no verdict is pending.
#[utoipa::path(post, path = "/api/v1/grasp-jobs/{id}/verdict", tag = "grasp", params(("id" = i64, Path, description = "the grasp job's id")), request_body = VerdictRequest,
    responses((status = 204, description = "taken: the attempt ends with this verdict"), (status = 404, body = ErrorBody, description = "no such job"), (status = 409, body = ErrorBody, description = "verdicts come from the grasp model, or none is pending")))]
pub async fn post_verdict(
    State(s): Shared,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<VerdictRequest>,
) -> Result<StatusCode, ApiError> {
    if s.verdicts_simulated {
        return Err(ApiError::conflict(
            "the simulated plant decides grasp verdicts itself",
        ));
    }
    s.jobs.verdict(id, req.held).map_err(job_error)?;
    Ok(StatusCode::NO_CONTENT)
}

fn job_error(e: JobError) -> ApiError {
    match e {
        JobError::NotFound(_) => ApiError::not_found(e.to_string()),
        JobError::Finished(..) | JobError::NoVerdictPending(_) => ApiError::conflict(e.to_string()),
        JobError::QueueFull(_) => {
            ApiError::new(StatusCode::TOO_MANY_REQUESTS, "queue_full", e.to_string())
        }
        JobError::Store(_) => ApiError::internal(e.to_string()),
    }
}

/// `?spring=` on a job's recording.
#[derive(Debug, Clone, PartialEq, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct SpringQuery {
    /// The spring whose rows to return (`GET /springs`); required with several springs.
    pub spring: Option<String>,
}

/// `?limit=&before=&spring=` on the run list.
#[derive(Debug, Clone, PartialEq, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct RunsQuery {
    /// How many, newest first: 1–1000, default 100.
    pub limit: Option<usize>,
    /// Only ids below this one (the last id of the previous page).
    pub before: Option<i64>,
    /// Only this spring's runs (default: every spring's).
    pub spring: Option<String>,
}

/// List recorded runs, newest first.
///
/// A run is one regulation session of one spring: from a setpoint set while it is idle until
/// it is idle again. Each spring has runs of its own (`spring`).
#[utoipa::path(get, path = "/api/v1/runs", tag = "runs", params(RunsQuery),
    responses((status = 200, body = Vec<RunInfo>, description = "newest first"), (status = 422, body = ErrorBody, description = "`spring` names no spring")))]
pub async fn list_runs(
    State(s): Shared,
    ApiQuery(q): ApiQuery<RunsQuery>,
) -> Result<Json<Vec<RunInfo>>, ApiError> {
    let page = PageQuery {
        limit: q.limit,
        before: q.before,
    }
    .page()?;
    if let Some(name) = &q.spring {
        check_spring_query(&s, name)?;
    }
    let spring = q.spring;
    s.store
        .call(move |c| store::list_runs(c, page.limit as i64, page.before, spring.as_deref()))
        .await
        .map(Json)
        .map_err(|e| ApiError::internal(e.to_string()))
}

/// A run's recording, as CSV.
///
/// The canonical format of proto/recording.md, `t_s` from the run's start; an active run's rows
/// as stored so far (the recorder writes once a second).
#[utoipa::path(get, path = "/api/v1/runs/{id}/recording.csv", tag = "runs", params(("id" = i64, Path, description = "the run's id (`GET /runs`, or a job's `run_id`)")),
    responses((status = 200, content_type = "text/csv", body = String, description = "the canonical recording (proto/recording.md)"), (status = 404, body = ErrorBody, description = "no such run")))]
pub async fn run_recording(
    State(s): Shared,
    ApiPath(id): ApiPath<i64>,
) -> Result<Response, ApiError> {
    let rows = s
        .store
        .call(move |c| store::run_rows(c, id))
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?
        .ok_or_else(|| ApiError::not_found(format!("no run {id}")))?;
    csv_response(&rows)
}

/// Rows as the canonical CSV (proto/recording.md).
fn csv_response(rows: &[crate::recording::RecordingRow]) -> Result<Response, ApiError> {
    let extras = ExtraColumns {
        ambient_c: rows.iter().any(|r| r.ambient_c.is_some()),
        true_temp_c: rows.iter().any(|r| r.true_temp_c.is_some()),
    };
    let mut buf = Vec::new();
    let mut write = || -> std::io::Result<()> {
        let mut w = RecordingWriter::new(&mut buf, extras)?;
        for r in rows {
            w.write_row(r)?;
        }
        w.finish()
    };
    write().map_err(|e| ApiError::internal(e.to_string()))?;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], buf).into_response())
}

/// Recent telemetry samples, oldest first.
///
/// One per control tick, at most `telemetry_history_s` back: to fill a chart on load. The live
/// stream is the WebSocket `/api/v1/telemetry/ws`.
#[utoipa::path(get, path = "/api/v1/telemetry", tag = "telemetry", params(HistoryQuery),
    responses((status = 200, body = Vec<TelemetrySample>, description = "oldest first"), (status = 422, body = ErrorBody, description = "`seconds` is negative or not a number, or `spring` names no spring")))]
pub async fn telemetry_history(
    State(s): Shared,
    ApiQuery(q): ApiQuery<HistoryQuery>,
) -> Result<Json<Vec<TelemetrySample>>, ApiError> {
    let seconds = q.seconds.unwrap_or(300.0);
    if !(seconds.is_finite() && seconds >= 0.0) {
        return Err(ApiError::unprocessable(
            "out_of_range",
            "seconds",
            "seconds must be a non-negative number",
        ));
    }
    if let Some(name) = &q.spring {
        check_spring_query(&s, name)?;
    }
    Ok(Json(s.history.last(
        seconds.min(s.config.telemetry_history_s),
        q.spring.as_deref(),
    )))
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Health {
    /// `ok` (healthz); `ready`, `not_ready`, or `degraded` (the loop is fine but the database refuses writes).
    pub status: String,
    /// Why the daemon is not ready (empty when ready).
    pub reasons: Vec<String>,
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "health", responses((status = 200, body = Health, description = "`ok`")))]
pub async fn healthz() -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        reasons: Vec::new(),
    })
}

/// Readiness: ticking, a valid temperature, no latched fault, database writes succeeding.
///
/// 503 with the reasons otherwise: `not_ready` (the loop), `degraded` (the loop is fine, the
/// database refuses writes).
#[utoipa::path(get, path = "/readyz", tag = "health", responses((status = 200, body = Health, description = "`ready`"), (status = 503, body = Health, description = "`not_ready` or `degraded`, with the reasons")))]
pub async fn readyz(State(s): Shared) -> Response {
    let mut reasons = Vec::new();
    let latest = s.engine.latest();
    if latest.is_empty() {
        reasons.push("no control tick yet".to_owned());
    }
    let several = latest.len() > 1;
    for l in &latest {
        let spring = if several {
            format!("spring {}: ", l.spring)
        } else {
            String::new()
        };
        if !l.temp_c.is_finite() {
            reasons.push(format!("{spring}backend delivers no valid temperature"));
        }
        if l.state == EngineState::Fault {
            reasons.push(format!(
                "{spring}latched fault: {}",
                l.faults
                    .iter()
                    .map(|f| f.kind.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    }
    if s.engine.is_stopped() {
        reasons.push("control loop stopped".into());
    }
    let loop_ok = reasons.is_empty();
    let store = s.store.health().current();
    if let Some(e) = &store.failing {
        reasons.push(format!(
            "database writes failing since {}: {e} (recordings are kept in memory for a while, then dropped)",
            store.failing_since.as_deref().unwrap_or("?")
        ));
    }
    let status = if reasons.is_empty() {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    let body = Health {
        status: match (reasons.is_empty(), loop_ok) {
            (true, _) => "ready",
            (false, true) => "degraded",
            (false, false) => "not_ready",
        }
        .into(),
        reasons,
    };
    (status, Json(body)).into_response()
}

pub async fn metrics(State(s): Shared) -> Response {
    if let Some(link) = &s.serial {
        s.metrics.sync_serial(link);
    }
    s.metrics.sync_rows_dropped(
        s.engine
            .stats()
            .rows_dropped
            .load(std::sync::atomic::Ordering::Relaxed),
    );
    s.metrics.sync_store(&s.store.health().current());
    // The admission count is the one counter of WebSocket clients.
    s.metrics
        .websocket_clients
        .set(s.ws_clients.load(std::sync::atomic::Ordering::Relaxed) as i64);
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        s.metrics.encode(),
    )
        .into_response()
}
