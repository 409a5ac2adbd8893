//! The REST handlers under `/api/v1`, plus health, readiness and metrics.

use super::AppState;
use super::error::{ApiError, ApiJson, ApiPath, ApiQuery, ErrorBody};
use super::jobs::{GraspJob, GraspJobSpec, JobError, Page, validate};
use super::store::{self, RunInfo};
use super::telemetry::HistoryQuery;
use crate::control::ControllerKind;
use crate::engine::{EngineState, TelemetrySample};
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

/// `GET /api/v1/status`.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Status {
    /// `idle`, `regulating`, `grasping` or `fault`.
    pub state: String,
    /// Measured spring temperature, °C; `null` on a sensor fault or before the first tick.
    pub temp_c: Option<f64>,
    /// The accepted setpoint (it reaches the loop at the next tick).
    pub setpoint_c: Option<f64>,
    /// 0–10: PWM 0–100 %, 11: fan on.
    pub action: Option<u8>,
    /// Heater PWM duty applied, %.
    pub duty_pct: Option<f64>,
    /// Fan on.
    pub fan: Option<bool>,
    /// The controller in charge.
    pub controller: Option<ControllerKind>,
    /// `onnxruntime` or `tract` while the DQN is loaded.
    pub inference_backend: Option<String>,
    /// `sim` or `serial`.
    pub backend: String,
    /// The plant file's name (what the simulator, the MPC and the emulator model).
    pub plant: String,
    /// Latched faults: while any is latched the heater is off and the fan on.
    pub faults: Vec<Fault>,
    /// Wall seconds since the daemon started.
    pub uptime_s: f64,
    /// Engine time of the latest tick (plant time in simulation).
    pub engine_time_s: Option<f64>,
    /// Engine seconds per wall second (1 on hardware).
    pub speed: f64,
    /// The grasp job running now, if any.
    pub grasp_job: Option<i64>,
}

/// The loop's state now.
///
/// Temperature, setpoint, the action applied (duty and fan), the controller and inference
/// backend, backend and plant, the state (`idle`, `regulating`, `grasping`, `fault`) with the
/// latched faults, the engine clock and the speed.
#[utoipa::path(get, path = "/api/v1/status", tag = "control", responses((status = 200, body = Status, description = "the state now")))]
pub async fn status(State(s): Shared) -> Json<Status> {
    let latest = s.engine.latest();
    let job = s.jobs.running();
    let state = match (&latest, job) {
        (Some(l), _) if l.state == EngineState::Fault => "fault",
        (_, Some(_)) => "grasping",
        (Some(l), _) if l.state == EngineState::Regulating => "regulating",
        _ => "idle",
    };
    Json(Status {
        state: state.into(),
        temp_c: latest.as_ref().map(|l| l.temp_c).filter(|t| t.is_finite()),
        setpoint_c: s.engine.commanded_setpoint(),
        action: latest.as_ref().map(|l| l.action.index() as u8),
        duty_pct: latest.as_ref().map(|l| l.duty_pct),
        fan: latest.as_ref().map(|l| l.fan),
        controller: latest.as_ref().map(|l| l.controller),
        inference_backend: s.factory.inference_backend().map(|b| b.to_string()),
        backend: s.backend_kind.to_string(),
        plant: s.plant_name.clone(),
        faults: latest
            .as_ref()
            .map(|l| l.faults.clone())
            .unwrap_or_default(),
        uptime_s: s.started.elapsed().as_secs_f64(),
        engine_time_s: latest.as_ref().map(|l| l.t_s),
        speed: s.config.speed,
        grasp_job: job,
    })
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
    let (lo, hi) = (s.config.setpoint_min_c, s.config.setpoint_max_c);
    if !(req.temp_c.is_finite() && (lo..=hi).contains(&req.temp_c)) {
        return Err(ApiError::unprocessable(
            "out_of_range",
            "temp_c",
            format!(
                "temp_c {} °C is outside the allowed {lo}–{hi} °C",
                req.temp_c
            ),
        ));
    }
    if let Some(job) = s.jobs.running() {
        return Err(ApiError::conflict(format!(
            "grasp job {job} is running and owns the setpoint; cancel it first"
        )));
    }
    s.engine.set_setpoint(Some(req.temp_c)).await?;
    Ok(Json(SetpointResponse {
        setpoint_c: Some(req.temp_c),
    }))
}

/// Go idle.
///
/// Heater off, fan on until the spring is below 30 °C; the run ends. 409 while a grasp job owns
/// the setpoint (cancel it first).
#[utoipa::path(delete, path = "/api/v1/setpoint", tag = "control",
    responses((status = 200, body = SetpointResponse, description = "idle: heater off, fan until cool"), (status = 409, body = ErrorBody, description = "a grasp job owns the setpoint")))]
pub async fn delete_setpoint(State(s): Shared) -> Result<Json<SetpointResponse>, ApiError> {
    if let Some(job) = s.jobs.running() {
        return Err(ApiError::conflict(format!(
            "grasp job {job} is running and owns the setpoint; cancel it first"
        )));
    }
    s.engine.set_setpoint(None).await?;
    Ok(Json(SetpointResponse { setpoint_c: None }))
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
    let factory = s.factory.clone();
    let kind = req.kind;
    let controller = tokio::task::spawn_blocking(move || factory.build(kind))
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?
        .map_err(|e| ApiError::conflict(e.to_string()).field("kind"))?;
    s.engine.set_controller(controller).await?;
    let backend = (kind == ControllerKind::Dqn)
        .then(|| s.factory.inference_backend().map(|b| b.to_string()))
        .flatten();
    s.metrics.set_info(
        kind.as_str(),
        backend.as_deref().unwrap_or("none"),
        &s.backend_kind.to_string(),
    );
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
/// or the WebSocket's `job` events. 429 when `max_queued_jobs` are waiting.
#[utoipa::path(post, path = "/api/v1/grasp-jobs", tag = "grasp", request_body = GraspJobSpec,
    responses((status = 202, body = GraspJob, description = "queued: the job with its id"), (status = 422, body = ErrorBody, description = "a field is missing, unknown, of the wrong type or out of range (named in `field`)"), (status = 429, body = ErrorBody, description = "max_queued_jobs jobs are already waiting")))]
pub async fn create_job(
    State(s): Shared,
    ApiJson(spec): ApiJson<GraspJobSpec>,
) -> Result<Response, ApiError> {
    let object = validate(&spec, s.config.setpoint_min_c, s.config.setpoint_max_c)
        .map_err(|(field, message)| ApiError::unprocessable("invalid_field", &field, message))?;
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
#[utoipa::path(get, path = "/api/v1/grasp-jobs/{id}/recording.csv", tag = "grasp", params(("id" = i64, Path, description = "the grasp job's id")),
    responses((status = 200, content_type = "text/csv", body = String, description = "the job's rows of its run (`run_id`), from its first attempt's first sample to its end (so far, while it runs), in the canonical format (proto/recording.md); `t_s` counts from the run's start (engine time = `t_s` + the job's `run_t0_s`)"),
        (status = 404, body = ErrorBody, description = "no such job"), (status = 409, body = ErrorBody, description = "the job has no rows (it has not started heating, or its run was not recorded)"),
        (status = 503, body = ErrorBody, description = "the job's last rows are not stored yet (the database is failing); retry")))]
pub async fn job_recording(
    State(s): Shared,
    ApiPath(id): ApiPath<i64>,
) -> Result<Response, ApiError> {
    let job = s
        .jobs
        .get(id)
        .ok_or_else(|| ApiError::not_found(format!("no grasp job {id}")))?;
    let Some((run, from, to)) = job.recording_window() else {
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

/// List recorded runs, newest first.
///
/// A run is one regulation session: from a setpoint set while idle until idle again.
#[utoipa::path(get, path = "/api/v1/runs", tag = "runs", params(PageQuery),
    responses((status = 200, body = Vec<RunInfo>, description = "newest first")))]
pub async fn list_runs(
    State(s): Shared,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Json<Vec<RunInfo>>, ApiError> {
    let page = q.page()?;
    s.store
        .call(move |c| store::list_runs(c, page.limit as i64, page.before))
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
    responses((status = 200, body = Vec<TelemetrySample>, description = "oldest first"), (status = 422, body = ErrorBody, description = "`seconds` is negative or not a number")))]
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
    Ok(Json(
        s.history.last(seconds.min(s.config.telemetry_history_s)),
    ))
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
    match s.engine.latest() {
        None => reasons.push("no control tick yet".to_owned()),
        Some(l) => {
            if !l.temp_c.is_finite() {
                reasons.push("backend delivers no valid temperature".into());
            }
            if l.state == EngineState::Fault {
                reasons.push(format!(
                    "latched fault: {}",
                    l.faults
                        .iter()
                        .map(|f| f.kind.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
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
