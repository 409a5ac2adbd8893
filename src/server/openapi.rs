//! The OpenAPI document, generated from the handlers' annotations (utoipa).
//! `proto/openapi.json` is a committed copy; `tests/api.rs` fails when they drift
//! (regenerate with `smagrip openapi > proto/openapi.json`).

use super::api;
use utoipa::OpenApi;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "smagrip",
        description = "Temperature control of SMA-spring grippers: setpoints, controllers, grasp jobs, runs, telemetry. Mutating endpoints and the WebSocket need `Authorization: Bearer <token>` when a token is configured; the WebSocket also accepts `?token=`. GET /api/v1/telemetry/ws streams one JSON message per control tick (`{\"type\":\"sample\",…}`) plus events (`setpoint_changed`, `controller_changed`, `fault`, `faults_cleared`, `job`, and `lagged` when a slow client skipped samples). GET /metrics serves Prometheus text."
    ),
    paths(
        api::status,
        api::put_setpoint,
        api::delete_setpoint,
        api::put_controller,
        api::clear_faults,
        api::create_job,
        api::list_jobs,
        api::get_job,
        api::cancel_job,
        api::post_verdict,
        api::grasp_objects,
        api::list_runs,
        api::run_recording,
        api::telemetry_history,
        api::healthz,
        api::readyz,
    ),
    tags(
        (name = "control", description = "setpoint, controller, faults"),
        (name = "grasp", description = "the paper's grasp procedure as jobs"),
        (name = "runs", description = "recorded regulation sessions"),
        (name = "telemetry", description = "recent history; live stream on /api/v1/telemetry/ws"),
        (name = "health", description = "liveness and readiness"),
    )
)]
pub struct ApiDoc;

/// The document as pretty JSON with a trailing newline (the committed form).
pub fn openapi_json() -> String {
    ApiDoc::openapi().to_pretty_json().unwrap_or_default() + "\n"
}
