//! The OpenAPI document, generated from the handlers' annotations (utoipa).
//! `proto/openapi.json` is a committed copy; `tests/api.rs` fails when they drift
//! (regenerate with `smagrip openapi > proto/openapi.json`).

use super::api;
use utoipa::openapi::path::Operation;
use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityRequirement, SecurityScheme};
use utoipa::openapi::{ContentBuilder, Ref, RefOr, ResponseBuilder};
use utoipa::{Modify, OpenApi};

#[derive(OpenApi)]
#[openapi(
    servers((url = "/", description = "the daemon serving this document (by default http://127.0.0.1:8080)")),
    info(
        title = "smagrip",
        description = "Temperature control of SMA-spring grippers: setpoints, controllers, grasp jobs, runs, telemetry. Mutating endpoints and the WebSocket need `Authorization: Bearer <token>` when a token is configured; the WebSocket also accepts `?token=` (percent-encoded). Every request that changes something must send `content-type: application/json` (even without a body) and, from a browser, come from the daemon's own origin or a configured CORS origin; the daemon answers only to its own Host names (docs/api.md, Security). Every error is `{\"error\": {\"code\", \"message\", \"field\"}}`. GET /api/v1/telemetry/ws streams one JSON message per spring per control tick (`{\"type\":\"sample\",\"spring\":…,…}`) plus events (`setpoint_changed`, `controller_changed`, `fault`, `faults_cleared`, `job`, and `lagged` when a slow client skipped samples). GET /metrics serves Prometheus text."
    ),
    paths(
        api::status,
        api::put_setpoint,
        api::delete_setpoint,
        api::put_controller,
        api::list_springs,
        api::get_spring,
        api::put_spring_setpoint,
        api::delete_spring_setpoint,
        api::put_spring_controller,
        api::put_spring_experiment,
        api::clear_faults,
        api::create_job,
        api::list_jobs,
        api::get_job,
        api::cancel_job,
        api::post_verdict,
        api::job_recording,
        api::grasp_objects,
        api::list_runs,
        api::run_recording,
        api::telemetry_history,
        api::healthz,
        api::readyz,
    ),
    modifiers(&CommonResponses),
    tags(
        (name = "control", description = "setpoint, controller, faults: of every spring together"),
        (name = "springs", description = "each spring of the gripper on its own"),
        (name = "grasp", description = "the paper's grasp procedure as jobs"),
        (name = "runs", description = "recorded regulation sessions"),
        (name = "telemetry", description = "recent history; live stream on /api/v1/telemetry/ws"),
        (name = "health", description = "liveness and readiness"),
    )
)]
pub struct ApiDoc;

/// What every operation can answer besides its own responses, and the bearer
/// scheme on the mutating ones — added in one place, so no handler can forget them.
struct CommonResponses;

fn error_response(description: &str) -> RefOr<utoipa::openapi::Response> {
    RefOr::T(
        ResponseBuilder::new()
            .description(description)
            .content(
                "application/json",
                ContentBuilder::new()
                    .schema(Some(Ref::from_schema_name("ErrorBody")))
                    .build(),
            )
            .build(),
    )
}

impl Modify for CommonResponses {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)),
        );
        for (path, item) in doc.paths.paths.iter_mut() {
            let probe = !path.starts_with("/api/");
            let ops: [(&mut Option<Operation>, bool); 4] = [
                (&mut item.get, false),
                (&mut item.put, true),
                (&mut item.post, true),
                (&mut item.delete, true),
            ];
            for (op, mutating) in ops {
                let Some(op) = op.as_mut() else { continue };
                let has_body = op.request_body.is_some();
                let has_params = op.parameters.as_ref().is_some_and(|p| !p.is_empty());
                let mut add = |code: &str, why: &str| {
                    op.responses
                        .responses
                        .entry(code.to_owned())
                        .or_insert_with(|| error_response(why));
                };
                if has_body || has_params {
                    add("400", "malformed JSON, path or query string");
                }
                if !probe {
                    add(
                        "403",
                        "a Host this daemon does not answer to, or (changes only) a foreign Origin",
                    );
                    add(
                        "408",
                        "the request did not complete within request_timeout_s",
                    );
                }
                if mutating {
                    add("401", "a token is configured and the request lacks it");
                    add("415", "no `content-type: application/json`");
                    add("503", "the control engine is stopped or its queue is full");
                    op.security = Some(vec![
                        SecurityRequirement::default(),
                        SecurityRequirement::new("bearer", Vec::<String>::new()),
                    ]);
                }
                if has_body {
                    add("413", "the body exceeds body_limit_bytes");
                    add(
                        "422",
                        "a field is missing, unknown, of the wrong type or out of range",
                    );
                }
                for r in op.responses.responses.values_mut() {
                    if let RefOr::T(r) = r
                        && r.description.is_empty()
                    {
                        r.description = "success".into();
                    }
                }
            }
        }
    }
}

/// The document as pretty JSON with a trailing newline (the committed form).
pub fn openapi_json() -> String {
    ApiDoc::openapi().to_pretty_json().unwrap_or_default() + "\n"
}
