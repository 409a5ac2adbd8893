//! The daemon's HTTP and WebSocket API against the real server on a loopback port.

mod common_server;

use common_server::{config, start};
use futures_util::StreamExt;
use serde_json::{Value, json};

async fn put(s: &common_server::TestServer, path: &str, body: &str) -> (u16, Value) {
    let r = s
        .http
        .put(s.url(path))
        .header("content-type", "application/json")
        .body(body.to_owned())
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn setpoint_moves_the_spring_and_every_read_endpoint_answers() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 50.0)).await;

    let status = s
        .wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    assert_eq!(status["state"], "idle");
    assert_eq!(status["controller"], "dqn");
    assert_eq!(status["inference_backend"], "tract");
    assert_eq!(status["backend"], "sim");

    let (code, body) = put(&s, "/api/v1/setpoint", r#"{"temp_c": 50}"#).await;
    assert_eq!((code, body["setpoint_c"].as_f64()), (200, Some(50.0)));
    let status = s
        .wait_status("the spring at 50 °C", |v| {
            v["temp_c"].as_f64().is_some_and(|t| (t - 50.0).abs() < 0.5)
        })
        .await;
    assert_eq!(status["state"], "regulating");

    // Live controller switch, each kind.
    for kind in ["pid", "bangbang", "mpc", "dqn"] {
        let (code, body) = put(&s, "/api/v1/controller", &format!(r#"{{"kind":"{kind}"}}"#)).await;
        assert_eq!(
            (code, body["controller"].as_str()),
            (200, Some(kind)),
            "{body}"
        );
        s.wait_status("controller switched", |v| v["controller"] == kind)
            .await;
    }

    // The history since the setpoint was set (the spring has been heating for tens of
    // engine seconds by now), newest last; a short window keeps only recent samples.
    let history = s.get_json("/api/v1/telemetry?seconds=600").await;
    let samples = history.as_array().unwrap();
    assert!(samples.len() >= 20, "{} samples", samples.len());
    assert!(
        samples
            .windows(2)
            .all(|w| w[0]["t_s"].as_f64() < w[1]["t_s"].as_f64())
    );
    let newest = samples.last().unwrap()["t_s"].as_f64().unwrap();
    let recent = s.get_json("/api/v1/telemetry?seconds=2").await;
    assert!(
        recent
            .as_array()
            .unwrap()
            .iter()
            .all(|x| x["t_s"].as_f64().unwrap() >= newest - 2.0 - 10.0)
    );
    assert!(
        samples
            .iter()
            .all(|x| x["t_s"].is_number() && x["action"].is_number())
    );

    let cleared = s
        .http
        .post(s.url("/api/v1/faults/clear"))
        .header("content-type", "application/json")
        .send()
        .await
        .unwrap();
    assert_eq!(cleared.status(), 200);
    assert_eq!(cleared.json::<Value>().await.unwrap()["cleared"], json!([]));

    assert_eq!(s.get_json("/healthz").await["status"], "ok");
    assert_eq!(s.get_json("/readyz").await["status"], "ready");

    // Back to idle: heater off, fan until cool; the run ends and its recording is canonical.
    let r = s
        .http
        .delete(s.url("/api/v1/setpoint"))
        .header("content-type", "application/json")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    s.wait_status("idle", |v| v["state"] == "idle").await;
    let mut runs = Value::Null;
    for _ in 0..100 {
        runs = s.get_json("/api/v1/runs").await;
        if runs[0]["status"] == "ended" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!(runs[0]["status"], "ended", "{runs}");
    let id = runs[0]["id"].as_i64().unwrap();
    let csv = s
        .http
        .get(s.url(&format!("/api/v1/runs/{id}/recording.csv")))
        .send()
        .await
        .unwrap();
    assert_eq!(csv.headers()["content-type"], "text/csv; charset=utf-8");
    let text = csv.text().await.unwrap();
    assert!(text.starts_with("t_s,setpoint_c,action,duty_pct,fan,temp_c"));
    let rec = smagrip::recording::Recording::read(text.as_bytes()).unwrap();
    assert_eq!(
        rec.rows[0].t_s, 0.0,
        "recordings count from the run's start"
    );
    assert!(rec.rows.len() as i64 == runs[0]["samples"].as_i64().unwrap());
    let missing = s
        .http
        .get(s.url("/api/v1/runs/9999/recording.csv"))
        .send()
        .await
        .unwrap();
    assert_eq!(missing.status(), 404);
    assert_eq!(
        missing.json::<Value>().await.unwrap()["error"]["code"],
        "not_found"
    );

    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_a_json_4xx_naming_the_field_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 20.0)).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    s.set_setpoint(45.0).await;

    let cases: &[(&str, &str, u16, Option<&str>)] = &[
        (
            "/api/v1/setpoint",
            r#"{"temp_c": "hot"}"#,
            422,
            Some("temp_c"),
        ),
        ("/api/v1/setpoint", r#"{"temp_c": 95}"#, 422, Some("temp_c")),
        ("/api/v1/setpoint", r#"{"temp_c": 10}"#, 422, Some("temp_c")),
        (
            "/api/v1/setpoint",
            r#"{"temp_c": 45, "fan": true}"#,
            422,
            Some("fan"),
        ),
        ("/api/v1/setpoint", r#"{}"#, 422, Some("temp_c")),
        ("/api/v1/setpoint", r#"{"temp_c": 4"#, 400, None),
        ("/api/v1/setpoint", "not json", 400, None),
        (
            "/api/v1/controller",
            r#"{"kind": "fuzzy"}"#,
            422,
            Some("kind"),
        ),
    ];
    for (path, body, code, field) in cases {
        let (got, err) = put(&s, path, body).await;
        assert_eq!(got, *code, "{path} {body}: {err}");
        assert!(err["error"]["message"].is_string(), "{err}");
        assert_eq!(
            err["error"]["field"].as_str(),
            *field,
            "{path} {body}: {err}"
        );
    }
    // Oversized body (above the 16 KiB limit, small enough to sit in the socket buffer
    // whole, so the early 413 cannot race the upload into a broken pipe).
    let big = format!(r#"{{"temp_c": 45, "pad": "{}"}}"#, "x".repeat(20 * 1024));
    let (got, err) = put(&s, "/api/v1/setpoint", &big).await;
    assert_eq!(got, 413, "{err}");
    assert_eq!(err["error"]["code"], "payload_too_large");
    // Wrong content type.
    let r = s
        .http
        .put(s.url("/api/v1/setpoint"))
        .body(r#"{"temp_c": 40}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 415);
    // Unknown endpoint.
    let r = s.http.get(s.url("/api/v1/nope")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    assert_eq!(
        r.json::<Value>().await.unwrap()["error"]["code"],
        "not_found"
    );
    // Bad job specs.
    for (body, field) in [
        (r#"{"object": {"name": "anvil"}}"#, "object"),
        (r#"{"object": {"name": "grape"}, "start_c": 20}"#, "start_c"),
        (r#"{"object": {"name": "grape"}, "hold_s": -1}"#, "hold_s"),
        (r#"{"object": {"name": "grape"}, "step_c": 0}"#, "step_c"),
        (r#"{"object": "grape"}"#, "object"),
        // A misspelt property is not silently the catalog grape.
        (
            r#"{"object": {"name": "grape", "crush_force": 2}}"#,
            "object",
        ),
        (
            r#"{"object": {"name": "grape", "crush_force_n": 2}}"#,
            "object",
        ),
        (
            r#"{"object": {"name": "grape"}, "after_job": "drop"}"#,
            "after_job",
        ),
    ] {
        let r = s
            .http
            .post(s.url("/api/v1/grasp-jobs"))
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 422, "{body}");
        let err: Value = r.json().await.unwrap();
        // The field, or a path inside it (`object.crush_force`).
        let named = err["error"]["field"].as_str().unwrap_or_default();
        assert!(named.split('.').next() == Some(field), "{body}: {err}");
        let message = err["error"]["message"].as_str().unwrap();
        assert!(
            !message.contains("untagged") && !message.contains("did not match any variant"),
            "{body}: {message}"
        );
        if body.contains("crush_force\"") {
            assert!(message.contains("crush_force"), "{message}");
        }
        if body.contains("crush_force_n") {
            assert!(message.contains("mass_g and friction"), "{message}");
        }
    }
    // Nothing changed.
    let status = s.get_json("/api/v1/status").await;
    assert_eq!(status["setpoint_c"], 45.0);
    assert_eq!(s.get_json("/api/v1/grasp-jobs").await, json!([]));
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_guards_mutations_and_the_websocket() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path(), 20.0);
    cfg.token = Some("s3cret".into());
    let s = start(cfg).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;

    let (code, err) = put(&s, "/api/v1/setpoint", r#"{"temp_c": 40}"#).await;
    assert_eq!(
        (code, err["error"]["code"].as_str()),
        (401, Some("unauthorized"))
    );
    let r = s
        .http
        .put(s.url("/api/v1/setpoint"))
        .bearer_auth("wrong")
        .header("content-type", "application/json")
        .body(r#"{"temp_c": 40}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    let r = s
        .http
        .put(s.url("/api/v1/setpoint"))
        .bearer_auth("s3cret")
        .header("content-type", "application/json")
        .body(r#"{"temp_c": 40}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    // Reads stay open.
    assert_eq!(s.get_json("/api/v1/status").await["setpoint_c"], 40.0);

    let ws = s.base.replace("http://", "ws://") + "/api/v1/telemetry/ws";
    assert!(
        tokio_tungstenite::connect_async(&ws).await.is_err(),
        "no token: refused"
    );
    let (mut stream, _) = tokio_tungstenite::connect_async(format!("{ws}?token=s3cret"))
        .await
        .unwrap();
    let first = stream.next().await.unwrap().unwrap();
    assert!(first.into_text().unwrap().contains("\"type\""));
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_streams_samples_and_events() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 20.0)).await;
    let ws = s.base.replace("http://", "ws://") + "/api/v1/telemetry/ws";
    let (mut stream, _) = tokio_tungstenite::connect_async(&ws).await.unwrap();
    let mut samples = 0;
    let mut saw_setpoint_event = false;
    let mut last_t = -1.0;
    s.set_setpoint(42.0).await;
    while samples < 30 || !saw_setpoint_event {
        let msg = tokio::time::timeout(std::time::Duration::from_secs(10), stream.next())
            .await
            .expect("a message within 10 s")
            .unwrap()
            .unwrap();
        let v: Value = serde_json::from_str(msg.to_text().unwrap()).unwrap();
        match v["type"].as_str() {
            Some("sample") => {
                let t = v["t_s"].as_f64().unwrap();
                assert!(t > last_t, "samples arrive in order");
                last_t = t;
                samples += 1;
                assert!(
                    v["temp_c"].is_number()
                        && v["action"].is_number()
                        && v["controller"].is_string()
                );
            }
            Some("setpoint_changed") => {
                assert_eq!(v["setpoint_c"], 42.0);
                saw_setpoint_event = true;
            }
            _ => {}
        }
    }
    let metrics = s.metrics_text().await;
    assert!(metrics.contains("smagrip_websocket_clients 1"), "{metrics}");
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grasp_jobs_run_end_to_end_and_can_be_cancelled() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 100.0)).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let post = |body: Value| {
        let req = s.http.post(s.url("/api/v1/grasp-jobs")).json(&body);
        async move { req.send().await.unwrap() }
    };
    let r = post(json!({"object": {"name": "plug_socket"}, "start_c": 40, "step_c": 1, "hold_s": 20, "max_c": 60, "after_job": "hold"})).await;
    assert_eq!(r.status(), 202);
    let job: Value = r.json().await.unwrap();
    let id = job["id"].as_i64().unwrap();
    assert_eq!(job["state"], "queued");
    // A second job queues behind it (FIFO), and is cancelled before it starts.
    let second: Value = post(json!({"object": {"name": "grape"}}))
        .await
        .json()
        .await
        .unwrap();
    let cancelled: Value = s
        .http
        .delete(s.url(&format!("/api/v1/grasp-jobs/{}", second["id"])))
        .header("content-type", "application/json")
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(cancelled["state"], "cancelled");

    let mut job = Value::Null;
    for _ in 0..600 {
        job = s.get_json(&format!("/api/v1/grasp-jobs/{id}")).await;
        if job["state"] == "running" {
            let status = s.get_json("/api/v1/status").await["state"].clone();
            if status != "grasping" {
                // The job may have ended between the two reads (CI saw
                // "regulating" once): then its own record leaves "running"
                // within moments; a job that runs on is the bug.
                let mut ended = false;
                for _ in 0..40 {
                    let again = s.get_json(&format!("/api/v1/grasp-jobs/{id}")).await;
                    if again["state"] != "running" {
                        ended = true;
                        break;
                    }
                    tokio::time::sleep(std::time::Duration::from_millis(25)).await;
                }
                assert!(ended, "status {status} while the job runs");
            }
        }
        if job["state"] != "queued" && job["state"] != "running" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(25)).await;
    }
    assert_eq!(job["state"], "succeeded", "{job}");
    let attempts = job["attempts"].as_array().unwrap();
    assert!(attempts.len() >= 2, "the plug socket slips at 40 °C: {job}");
    assert_eq!(attempts.last().unwrap()["verdict"], "held");
    assert!(
        attempts[..attempts.len() - 1]
            .iter()
            .all(|a| a["verdict"] == "slipped")
    );
    let final_c = job["final_temp_c"].as_f64().unwrap();
    assert!((42.0..=44.0).contains(&final_c), "{final_c}");
    // `after_job: hold`: the setpoint stays at the grasp temperature.
    assert_eq!(s.get_json("/api/v1/status").await["setpoint_c"], final_c);
    assert_eq!(job["after_job"], "hold");
    let metrics = s
        .http
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(metrics.contains("smagrip_grasp_jobs_total{outcome=\"succeeded\"} 1"));
    assert!(metrics.contains("smagrip_grasp_jobs_total{outcome=\"cancelled\"} 1"));
    // Verdicts are the simulator's business here.
    let r = s
        .http
        .post(s.url(&format!("/api/v1/grasp-jobs/{id}/verdict")))
        .json(&json!({"held": true}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 409);
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_jobs_recording_is_exactly_its_rows_of_a_run_shared_with_others() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 100.0)).await;
    // A person regulates by hand first: the run starts before any job.
    assert_eq!(
        put(&s, "/api/v1/setpoint", r#"{"temp_c": 36}"#).await.0,
        200
    );
    s.wait_status("regulating", |v| v["state"] == "regulating")
        .await;
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    // Job 1 keeps its object (the run goes on into job 2); job 2 releases it.
    let submit = |body: Value| {
        let req = s.http.post(s.url("/api/v1/grasp-jobs")).json(&body);
        async move {
            let r = req.send().await.unwrap();
            assert_eq!(r.status(), 202);
            r.json::<Value>().await.unwrap()["id"].as_i64().unwrap()
        }
    };
    let first = submit(json!({"object": {"name": "thread_spool"}, "start_c": 38, "hold_s": 10, "after_job": "hold"})).await;
    let second =
        submit(json!({"object": {"name": "plug_socket"}, "start_c": 40, "hold_s": 10})).await;
    let wait = |id: i64| {
        let url = s.url(&format!("/api/v1/grasp-jobs/{id}?wait_s=120"));
        let http = s.http.clone();
        async move {
            http.get(url)
                .send()
                .await
                .unwrap()
                .json::<Value>()
                .await
                .unwrap()
        }
    };
    let job1 = wait(first).await;
    let job2 = wait(second).await;
    assert_eq!(
        job1["state"], "succeeded",
        "the long-poll answers when final: {job1}"
    );
    assert_eq!(job2["state"], "succeeded", "{job2}");
    // Default `after_job = "idle"`: the gripper lets go.
    assert_eq!(job2["after_job"], "idle");
    s.wait_status("idle after the job", |v| v["setpoint_c"].is_null())
        .await;

    let run = job1["run_id"].as_i64().expect("job 1 records its run");
    assert_eq!(
        job2["run_id"], run,
        "one run spans the manual setpoint and both jobs"
    );
    // Each job's CSV (served once its last row is stored) is exactly its rows of the run.
    let mut windows = Vec::new();
    for job in [&job1, &job2] {
        let id = job["id"].as_i64().unwrap();
        let r = s
            .get(&format!("/api/v1/grasp-jobs/{id}/recording.csv"))
            .await;
        assert_eq!(r.status(), 200);
        let csv = r.text().await.unwrap();
        windows.push(s.assert_is_the_jobs_recording(job, &csv).await);
    }
    assert!(
        windows[0].end_t_s < windows[1].start_t_s,
        "the jobs' windows do not overlap"
    );
    let run_rows = &windows[1].run_rows;
    assert!(
        run_rows.len() > windows.len(),
        "the run holds more than the jobs' rows"
    );
    assert!(
        run_rows[0].0 + windows[0].run_t0_s < windows[0].start_t_s,
        "the manual part is not job 1's"
    );

    // Waiting on a job that does not exist, and a wait out of range.
    let r = s.get("/api/v1/grasp-jobs/999?wait_s=1").await;
    assert_eq!(r.status(), 404);
    let r = s
        .get(&format!("/api/v1/grasp-jobs/{first}?wait_s=301"))
        .await;
    assert_eq!(r.status(), 422);
    assert_eq!(r.json::<Value>().await.unwrap()["error"]["field"], "wait_s");
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_keeps_runs_and_jobs_and_marks_the_unfinished_interrupted() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 20.0)).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let job: Value = s
        .http
        .post(s.url("/api/v1/grasp-jobs"))
        .json(&json!({"object": {"name": "acetone_bottle"}, "hold_s": 600}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    s.wait_status("grasping", |v| v["state"] == "grasping")
        .await;
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    s.daemon.stop().await;

    let s = start(config(dir.path(), 20.0)).await;
    let jobs = s.get_json("/api/v1/grasp-jobs").await;
    assert_eq!(jobs[0]["id"], job["id"]);
    assert_eq!(jobs[0]["state"], "interrupted", "{jobs}");
    let runs = s.get_json("/api/v1/runs").await;
    assert_eq!(runs.as_array().unwrap().len(), 1);
    assert!(runs[0]["samples"].as_i64().unwrap() > 0);
    let status = s.get_json("/api/v1/status").await;
    assert_eq!(
        status["setpoint_c"],
        Value::Null,
        "a restart never resumes heating by itself"
    );
    s.daemon.stop().await;
}

#[test]
fn committed_openapi_matches_the_code() {
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/proto/openapi.json"))
            .unwrap();
    assert!(
        committed == smagrip::server::openapi::openapi_json(),
        "proto/openapi.json is stale: run `cargo run -- openapi > proto/openapi.json`"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_pass_promtool() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 20.0)).await;
    s.set_setpoint(40.0).await;
    tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    let text = s
        .http
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    for name in [
        "smagrip_temperature_celsius",
        "smagrip_setpoint_celsius",
        "smagrip_heater_duty_ratio",
        "smagrip_fan_on",
        "smagrip_actions_total",
        "smagrip_action_switches_total",
        "smagrip_build_info{revision=",
        "process_resident_memory_bytes",
        "smagrip_steady_state_error_celsius",
        "smagrip_overshoot_events_total",
        "smagrip_control_tick_duration_seconds_bucket",
        "smagrip_control_tick_overruns_total",
        "smagrip_control_ticks_skipped_total",
        "smagrip_inference_duration_seconds_bucket",
        "smagrip_faults_total",
        "smagrip_grasp_jobs_total",
        "smagrip_websocket_clients",
        "smagrip_info",
    ] {
        assert!(text.contains(name), "{name} missing");
    }
    let mut child = std::process::Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("promtool (Debian package `prometheus`; .ci/run installs it)");
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "promtool: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_observer_decides_each_attempt_when_configured() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path(), 100.0);
    cfg.grasp_verdicts = smagrip::server::VerdictChoice::Observer;
    let s = start(cfg).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let job: Value = s
        .http
        .post(s.url("/api/v1/grasp-jobs"))
        .json(&json!({"object": {"name": "thread_spool"}, "start_c": 35, "hold_s": 5}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = job["id"].as_i64().unwrap();
    let verdict_url = s.url(&format!("/api/v1/grasp-jobs/{id}/verdict"));
    // Not waiting yet: refused.
    let early = s
        .http
        .post(&verdict_url)
        .json(&json!({"held": true}))
        .send()
        .await
        .unwrap();
    assert_eq!(early.status(), 409);
    for (held, attempts_before) in [(false, 1), (true, 2)] {
        let mut job = Value::Null;
        for _ in 0..600 {
            job = s.get_json(&format!("/api/v1/grasp-jobs/{id}")).await;
            if job["awaiting_verdict"] == true
                && job["attempts"].as_array().unwrap().len() == attempts_before
            {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
        assert_eq!(job["awaiting_verdict"], true, "{job}");
        let r = s
            .http
            .post(&verdict_url)
            .json(&json!({"held": held}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 204);
    }
    let mut job = Value::Null;
    for _ in 0..200 {
        job = s.get_json(&format!("/api/v1/grasp-jobs/{id}")).await;
        if job["state"] == "succeeded" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    assert_eq!(job["state"], "succeeded", "{job}");
    assert_eq!(
        job["final_temp_c"], 36.0,
        "slipped at 35 °C by the observer's word, held at 36 °C"
    );
    assert_eq!(job["attempts"][0]["verdict"], "slipped");
    assert_eq!(job["attempts"][1]["verdict"], "held");
    // The served document is the committed one.
    let served = s
        .http
        .get(s.url("/api/v1/openapi.json"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(served, smagrip::server::openapi::openapi_json());
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_usable_model_the_daemon_falls_back_to_pid() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), 20.0);
    assert_eq!(cfg.controller, smagrip::control::ControllerKind::Dqn);
    // As `smagrip serve` does when the model file is missing or malformed: no DQN in the factory.
    let factory = smagrip::controllers::ControllerFactory::new(cfg.controllers, None);
    let daemon = smagrip::server::Daemon::start(cfg, factory)
        .await
        .expect("starts anyway");
    let http = reqwest::Client::new();
    let base = format!("http://{}", daemon.addr);
    let mut status = Value::Null;
    for _ in 0..200 {
        status = http
            .get(format!("{base}/api/v1/status"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if status["controller"].is_string() {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    assert_eq!(status["controller"], "pid", "{status}");
    assert_eq!(status["inference_backend"], Value::Null);
    // Asking for the DQN is a clear 409, not a crash.
    let r = http
        .put(format!("{base}/api/v1/controller"))
        .json(&json!({"kind": "dqn"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 409);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["error"]["field"], "kind");
    daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn samples_reach_the_database_within_seconds_of_being_taken() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 1.0)).await;
    s.set_setpoint(40.0).await;
    // At 2 samples/s a 64-row batch would take 32 s; the 1 s flush cadence must beat it.
    let mut stored = 0;
    for _ in 0..100 {
        let runs = s.get_json("/api/v1/runs").await;
        stored = runs[0]["samples"].as_i64().unwrap_or(0);
        if stored >= 3 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert!(stored >= 3, "only {stored} samples stored after 5 s");
    s.daemon.stop().await;
}

/// An open-loop hold that would overheat the spring (full heat for ten minutes; the nominal
/// spring would settle near 140 °C, the supervisor's limit here is 50 °C) is capped at the
/// experiment's ceiling (the limit − 2 °C): the experiment plays on, no fault latches, and the
/// spring stays under the limit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_experiment_hold_that_would_overheat_is_capped_and_plays_on() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path(), 10.0);
    cfg.safety.max_temp_c = 50.0;
    cfg.setpoint_max_c = 45.0;
    let s = start(cfg).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let experiment = json!({"step": [
        {"setpoint_c": 30, "duration_s": 2},
        {"duty_pct": 100, "duration_s": 600},
    ]});
    let (code, answer) = s
        .send_json(
            reqwest::Method::PUT,
            "/api/v1/springs/default/experiment",
            Some(experiment),
        )
        .await;
    assert_eq!(code, 202, "{answer}");
    // A minute of the hold: long past the time full heat takes to 50 °C (≈ 10 s).
    let held = s
        .wait_status("a minute of the capped hold", |v| {
            v["springs"][0]["experiment"]["elapsed_s"]
                .as_f64()
                .is_some_and(|t| t > 60.0)
        })
        .await;
    let spring = &held["springs"][0];
    assert_eq!(spring["faults"], json!([]), "{spring}");
    assert_eq!(spring["experiment"]["step"], 2, "{spring}");
    assert!(
        spring["temp_c"].as_f64().is_some_and(|t| t < 50.0),
        "{spring}"
    );
    s.daemon.stop().await;
}

/// An open-loop hold whose heater does not heat (a spring whose heater gives 2.5 % of its
/// power: a loose connection) is stopped by the supervisor, not by the experiment: the
/// heater-runaway fault latches the safe state and ends the experiment and its run, and no
/// experiment starts while the fault holds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_experiment_whose_heater_does_not_heat_ends_in_the_safe_state_and_none_starts_in_fault()
{
    let dir = tempfile::tempdir().unwrap();
    let nominal = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/plant-nominal.toml"
    ))
    .expect("the nominal plant file");
    let loose = nominal.replace("power_at_full_duty_w = 2.0", "power_at_full_duty_w = 0.05");
    assert_ne!(loose, nominal, "the heater's power is in the file");
    let plant = dir.path().join("loose-heater.toml");
    std::fs::write(&plant, loose).expect("write the plant file");
    let mut cfg = config(dir.path(), 10.0);
    cfg.plant = Some(plant);
    let s = start(cfg).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let path = "/api/v1/springs/default/experiment";
    let experiment = json!({"step": [
        {"setpoint_c": 30, "duration_s": 2},
        {"duty_pct": 100, "duration_s": 600},
    ]});
    let (code, answer) = s
        .send_json(reqwest::Method::PUT, path, Some(experiment.clone()))
        .await;
    assert_eq!(code, 202, "{answer}");
    let faulted = s
        .wait_status("the heater-runaway fault", |v| {
            v["springs"][0]["faults"]
                .as_array()
                .is_some_and(|f| !f.is_empty())
        })
        .await;
    let spring = &faulted["springs"][0];
    assert_eq!(spring["faults"][0]["kind"], "heater_runaway", "{spring}");
    assert!(
        spring["experiment"].is_null(),
        "the fault ended it: {spring}"
    );
    assert_eq!(spring["duty_pct"], 0.0, "heater off: {spring}");
    assert_eq!(spring["fan"], true, "fan on: {spring}");

    let (code, answer) = s
        .send_json(reqwest::Method::PUT, path, Some(experiment))
        .await;
    assert_eq!(code, 409, "{answer}");
    assert!(
        answer["error"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("fault")),
        "{answer}"
    );
    // The experiment's run ended with the fault, and the refused one started none.
    let runs = s
        .wait_runs("the run's end", |r| r[0]["status"] == "ended")
        .await;
    assert_eq!(runs.as_array().map(Vec::len), Some(1), "{runs}");
    assert_eq!(runs[0]["status"], "ended", "{runs}");
    s.daemon.stop().await;
}

/// A grasp job and an experiment sent at the same moment: one of them owns the setpoints,
/// never both (each request checks for the other and hands the setpoints over under one lock).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_grasp_job_and_an_experiment_sent_together_are_never_both_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 10.0)).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let experiment = json!({"step": [{"setpoint_c": 35, "duration_s": 600}]});
    let job = json!({"object": {"name": "plug_socket"}, "start_c": 35, "hold_s": 600});
    let (mut jobs_won, mut experiments_won) = (0, 0);
    for round in 0..20 {
        let ((put_code, put_answer), (post_code, post_answer)) = tokio::join!(
            s.send_json(
                reqwest::Method::PUT,
                "/api/v1/springs/default/experiment",
                Some(experiment.clone())
            ),
            s.post_json("/api/v1/grasp-jobs", Some(job.clone())),
        );
        let codes = (put_code, post_code);
        assert!(
            codes == (202, 409) || codes == (409, 202),
            "round {round}: experiment {put_code} {put_answer}, job {post_code} {post_answer}"
        );
        if post_code == 202 {
            jobs_won += 1;
            let id = post_answer["id"].as_i64().unwrap();
            let (code, answer) = s
                .send_json(
                    reqwest::Method::DELETE,
                    &format!("/api/v1/grasp-jobs/{id}"),
                    None,
                )
                .await;
            assert_eq!(code, 200, "{answer}");
            let done = s
                .get_json(&format!("/api/v1/grasp-jobs/{id}?wait_s=10"))
                .await;
            assert_eq!(done["state"], "cancelled", "{done}");
        } else {
            experiments_won += 1;
            let (code, answer) = s
                .send_json(
                    reqwest::Method::DELETE,
                    "/api/v1/springs/default/setpoint",
                    None,
                )
                .await;
            assert_eq!(code, 200, "{answer}");
            s.wait_status("the experiment's end", |v| {
                v["springs"][0]["experiment"].is_null()
            })
            .await;
        }
    }
    eprintln!("jobs won {jobs_won}, experiments won {experiments_won}");
    s.daemon.stop().await;
}

/// `smagrip excite`'s experiment, played on a spring through the API: bad steps are refused
/// naming the field and start nothing; a good one runs as one recorded run (open-loop rows with
/// an empty setpoint, filed under its first setpoint even though it starts open loop), the
/// spring's status shows the step, grasp jobs wait for it, and the spring is idle after it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_identification_experiment_plays_on_a_spring_and_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 10.0)).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let path = "/api/v1/springs/default/experiment";

    for (body, field) in [
        (json!({"step": []}), "step"),
        (
            json!({"step": [{"setpoint_c": 90, "duration_s": 5}]}),
            "step[0].setpoint_c",
        ),
        (
            json!({"step": [{"setpoint_c": 40, "duration_s": 5}, {"duty_pct": 35, "duration_s": 5}]}),
            "step[1].duty_pct",
        ),
        (
            json!({"step": [{"setpoint_c": 40, "duration_s": -1}]}),
            "step[0].duration_s",
        ),
        (
            json!({"step": [{"setpoint_c": 40, "fan": true, "duration_s": 5}]}),
            "step[0]",
        ),
        // Nothing to file the run under.
        (json!({"step": [{"fan": true, "duration_s": 5}]}), "step"),
        // A ceiling for open-loop holds above what the supervisor's limit leaves.
        (
            json!({"ceiling_c": 90, "step": [{"setpoint_c": 40, "duration_s": 5}]}),
            "ceiling_c",
        ),
    ] {
        let (code, answer) = s
            .send_json(reqwest::Method::PUT, path, Some(body.clone()))
            .await;
        assert_eq!(code, 422, "{body}: {answer}");
        assert_eq!(answer["error"]["field"], field, "{body}: {answer}");
    }
    let (code, answer) = s
        .send_json(
            reqwest::Method::PUT,
            path,
            Some(json!({"step": [{"setpiont_c": 40, "duration_s": 5}]})),
        )
        .await;
    assert_eq!(code, 422, "{answer}");
    let (code, _) = s
        .send_json(
            reqwest::Method::PUT,
            "/api/v1/springs/nope/experiment",
            Some(json!({"step": [{"setpoint_c": 40, "duration_s": 5}]})),
        )
        .await;
    assert_eq!(code, 404);
    // Two engine seconds later: a run a refused experiment had started would be there by now.
    let t0 = s.get_json("/api/v1/status").await["engine_time_s"]
        .as_f64()
        .unwrap();
    s.wait_status("two engine seconds", |v| {
        v["engine_time_s"].as_f64().is_some_and(|t| t > t0 + 2.0)
    })
    .await;
    assert_eq!(
        s.get_json("/api/v1/runs").await,
        json!([]),
        "a refused experiment starts nothing"
    );
    assert_eq!(s.get_json("/api/v1/status").await["state"], "idle");

    // Open loop first: 4 s at 30 %, then 30 s at 40 °C, 5 s heater off, 4 s fan.
    let experiment = json!({"step": [
        {"duty_pct": 30, "duration_s": 4, "purpose": "open-loop start"},
        {"setpoint_c": 40, "duration_s": 30},
        {"duty_pct": 0, "duration_s": 5},
        {"fan": true, "duration_s": 4},
    ]});
    let (code, answer) = s
        .send_json(reqwest::Method::PUT, path, Some(experiment))
        .await;
    assert_eq!(code, 202, "{answer}");
    assert_eq!(
        answer,
        json!({"spring": "default", "steps": 4, "duration_s": 43.0})
    );

    let playing = s
        .wait_status("the experiment's closed-loop step", |v| {
            v["springs"][0]["experiment"]["step"] == 2
        })
        .await;
    let spring = &playing["springs"][0];
    assert_eq!(spring["experiment"]["steps"], 4, "{spring}");
    assert_eq!(spring["experiment"]["duration_s"], 43.0, "{spring}");
    assert_eq!(
        spring["setpoint_c"], 40.0,
        "the setpoint in force: {spring}"
    );
    assert_eq!(playing["state"], "regulating");
    let (code, answer) = s
        .post_json(
            "/api/v1/grasp-jobs",
            Some(json!({"object": {"name": "plug_socket"}, "start_c": 40, "hold_s": 10})),
        )
        .await;
    assert_eq!(code, 409, "a grasp job waits for the experiment: {answer}");
    assert!(
        answer["error"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("experiment")),
        "{answer}"
    );
    let (code, answer) = s
        .send_json(
            reqwest::Method::PUT,
            path,
            Some(json!({"step": [{"setpoint_c": 45, "duration_s": 5}]})),
        )
        .await;
    assert_eq!(code, 409, "one experiment at a time: {answer}");

    let idle = s
        .wait_status("the experiment's end", |v| {
            v["springs"][0]["experiment"].is_null() && v["state"] == "idle"
        })
        .await;
    assert!(idle["springs"][0]["setpoint_c"].is_null(), "{idle}");
    let runs = s
        .wait_runs("the run's end", |r| r[0]["status"] == "ended")
        .await;
    assert_eq!(runs.as_array().map(Vec::len), Some(1), "one run: {runs}");
    assert_eq!(runs[0]["status"], "ended", "{runs}");
    assert_eq!(runs[0]["first_setpoint_c"], 40.0, "{runs}");
    let id = runs[0]["id"].as_i64().unwrap();
    let text = s
        .get_text(&format!("/api/v1/runs/{id}/recording.csv"))
        .await;
    let rec = smagrip::recording::Recording::read(text.as_bytes()).unwrap();
    // 43 s at the 0.5 s period (a tick late on a loaded machine skips a period of engine
    // time, so a few rows may be missing), each step's rows as it asked.
    assert!(
        (80..=86).contains(&rec.rows.len()),
        "{} rows",
        rec.rows.len()
    );
    let step = |from_s: f64, to_s: f64| -> Vec<&smagrip::recording::RecordingRow> {
        let rows: Vec<_> = rec
            .rows
            .iter()
            .filter(|r| r.t_s >= from_s - 1e-9 && r.t_s < to_s - 1e-9)
            .collect();
        assert!(!rows.is_empty(), "no rows in {from_s}–{to_s} s");
        rows
    };
    assert_eq!(rec.rows[0].t_s, 0.0);
    assert!(
        step(0.0, 4.0)
            .iter()
            .all(|r| (r.setpoint_c, r.duty_pct, r.fan) == (None, 30.0, false)),
        "open loop at 30 %"
    );
    let closed = step(4.0, 34.0);
    assert!(closed.iter().all(|r| r.setpoint_c == Some(40.0)));
    assert!(
        step(34.0, 39.0)
            .iter()
            .all(|r| (r.setpoint_c, r.duty_pct, r.fan) == (None, 0.0, false)),
        "heater off"
    );
    assert!(
        step(39.0, 43.0)
            .iter()
            .all(|r| (r.setpoint_c, r.duty_pct, r.fan) == (None, 0.0, true)),
        "fan"
    );
    // The spring heated under the controller in the closed-loop step.
    let (before, after) = (rec.rows[0].temp_c, closed[closed.len() - 1].temp_c);
    assert!(after > before + 5.0, "{before} → {after}");

    // A setpoint from elsewhere ends an experiment, and its run with it: the regulation that
    // follows is a run of its own, never part of the experiment's recording.
    let (code, answer) = s
        .send_json(
            reqwest::Method::PUT,
            path,
            Some(json!({"step": [{"setpoint_c": 40, "duration_s": 600}]})),
        )
        .await;
    assert_eq!(code, 202, "{answer}");
    s.wait_status("the second experiment", |v| {
        v["springs"][0]["experiment"]["elapsed_s"]
            .as_f64()
            .is_some_and(|t| t >= 3.0)
    })
    .await;
    let (code, _) = put(&s, "/api/v1/springs/default/setpoint", r#"{"temp_c": 45}"#).await;
    assert_eq!(code, 200);
    let status = s
        .wait_status("regulating at 45 °C", |v| {
            v["springs"][0]["experiment"].is_null() && v["springs"][0]["setpoint_c"] == 45.0
        })
        .await;
    assert_eq!(status["state"], "regulating");
    let runs = s
        .wait_runs("the experiment's end and the 45 °C run", |r| {
            r[1]["status"] == "ended" && r[0]["first_setpoint_c"] == 45.0
        })
        .await;
    assert_eq!(runs.as_array().map(Vec::len), Some(3), "{runs}");
    assert_eq!(
        runs[0]["status"], "active",
        "the setpoint's own run: {runs}"
    );
    assert_eq!(runs[0]["first_setpoint_c"], 45.0, "{runs}");
    assert_eq!(
        runs[1]["status"], "ended",
        "the cut-short experiment's: {runs}"
    );
    let cut = runs[1]["id"].as_i64().unwrap();
    let text = s
        .get_text(&format!("/api/v1/runs/{cut}/recording.csv"))
        .await;
    let cut = smagrip::recording::Recording::read(text.as_bytes()).unwrap();
    assert!(cut.rows.len() >= 6, "{} rows", cut.rows.len());
    assert!(
        cut.rows.iter().all(|r| r.setpoint_c == Some(40.0)),
        "only the experiment's rows"
    );
    let (code, _) = s
        .send_json(reqwest::Method::DELETE, "/api/v1/setpoint", None)
        .await;
    assert_eq!(code, 200);
    s.wait_status("idle", |v| v["state"] == "idle").await;

    // Once it is over, grasp jobs are welcome again.
    let (code, answer) = s
        .post_json(
            "/api/v1/grasp-jobs",
            Some(json!({"object": {"name": "plug_socket"}, "start_c": 40, "hold_s": 10})),
        )
        .await;
    assert_eq!(code, 202, "{answer}");
    s.daemon.stop().await;
}
