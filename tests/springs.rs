//! Two springs on the simulated gripper, against the real daemon on a loopback port: each
//! spring its own setpoint, the all-springs setpoint moving both, a grasp job heating both and
//! recording each, per-spring runs, telemetry and metrics. (The fault rule across springs is
//! tested in src/engine/gripper.rs and, with a real sensor fault, over the pty in tests/serial.rs.)

mod common_server;

use common_server::{TestServer, config, start};
use serde_json::{Value, json};

fn two_springs(dir: &std::path::Path) -> smagrip::server::ServeConfig {
    let mut c = config(dir, 100.0);
    c.controller = smagrip::control::ControllerKind::Pid;
    common_server::with_springs(c, &["left", "right"])
}

fn spring<'a>(status: &'a Value, name: &str) -> &'a Value {
    status["springs"]
        .as_array()
        .and_then(|s| s.iter().find(|s| s["name"] == name))
        .unwrap_or_else(|| panic!("no spring {name} in {status}"))
}

fn near(v: &Value, name: &str, target: f64) -> bool {
    let s = spring(v, name);
    s["state"] == "regulating"
        && s["temp_c"]
            .as_f64()
            .is_some_and(|t| (t - target).abs() < 0.5)
}

async fn put(s: &TestServer, path: &str, body: Value) -> (u16, Value) {
    s.send_json(reqwest::Method::PUT, path, Some(body)).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_spring_holds_its_own_setpoint_and_the_all_springs_setpoint_moves_both() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(two_springs(dir.path())).await;
    let springs = s.get_json("/api/v1/springs").await;
    let names: Vec<&str> = springs
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["left", "right"]);
    assert_eq!(
        (
            springs[0]["channel"].as_u64(),
            springs[1]["channel"].as_u64()
        ),
        (Some(0), Some(1))
    );

    assert_eq!(
        put(&s, "/api/v1/springs/left/setpoint", json!({"temp_c": 40}))
            .await
            .0,
        200
    );
    assert_eq!(
        put(&s, "/api/v1/springs/right/setpoint", json!({"temp_c": 52}))
            .await
            .0,
        200
    );
    let st = s
        .wait_status("each spring at its own setpoint", |v| {
            near(v, "left", 40.0) && near(v, "right", 52.0)
        })
        .await;
    assert!(st["setpoint_c"].is_null(), "the springs differ: {st}");
    assert_eq!(st["state"], "regulating");
    let mean = st["temp_c"].as_f64().unwrap();
    assert!((mean - 46.0).abs() < 0.6, "the mean of both: {st}");
    assert_eq!(
        s.get_json("/api/v1/springs/right").await["setpoint_c"],
        52.0
    );

    // The all-springs setpoint moves both.
    s.set_setpoint(45.0).await;
    let st = s
        .wait_status("both at 45 °C", |v| {
            near(v, "left", 45.0) && near(v, "right", 45.0)
        })
        .await;
    assert_eq!(st["setpoint_c"], 45.0);

    // One spring idle, the other regulating.
    let (code, _) = s
        .send_json(
            reqwest::Method::DELETE,
            "/api/v1/springs/right/setpoint",
            None,
        )
        .await;
    assert_eq!(code, 200);
    let st = s
        .wait_status("right idle", |v| spring(v, "right")["state"] == "idle")
        .await;
    assert_eq!(spring(&st, "left")["state"], "regulating");

    // Telemetry, runs and metrics name their spring.
    let left = s.get_json("/api/v1/telemetry?seconds=5&spring=left").await;
    let left = left.as_array().unwrap();
    assert!(!left.is_empty() && left.iter().all(|x| x["spring"] == "left"));
    let all = s.get_json("/api/v1/telemetry?seconds=5").await;
    assert!(
        all.as_array()
            .unwrap()
            .iter()
            .any(|x| x["spring"] == "right")
    );
    let runs = s.get_json("/api/v1/runs?spring=right").await;
    let runs = runs.as_array().unwrap();
    assert_eq!(runs.len(), 1, "right ran once: {runs:?}");
    assert_eq!(runs[0]["spring"], "right");
    let text = s.metrics_text().await;
    for series in [
        "smagrip_temperature_celsius{spring=\"left\"}",
        "smagrip_temperature_celsius{spring=\"right\"}",
        "smagrip_info{backend=\"sim\",controller=\"pid\",inference_backend=\"none\",spring=\"right\"}",
        "smagrip_faults_total{kind=\"other_spring\",spring=\"left\"}",
    ] {
        assert!(text.contains(series), "{series} missing from /metrics");
    }

    // A spring that does not exist, and one spring's controller.
    let r = s.get("/api/v1/springs/middle").await;
    assert_eq!(r.status(), 404);
    let e: Value = r.json().await.unwrap();
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains("left, right"),
        "{e}"
    );
    for path in [
        "/api/v1/telemetry?spring=middle",
        "/api/v1/runs?spring=middle",
        "/api/v1/grasp-jobs/1/recording.csv?spring=middle",
    ] {
        let r = s.get(path).await;
        let status = r.status().as_u16();
        let e: Value = r.json().await.unwrap();
        // A filter naming no spring is a bad parameter (a missing job is still a 404).
        let expected = if path.contains("grasp-jobs") {
            404
        } else {
            422
        };
        assert_eq!(status, expected, "{path}: {e}");
        if expected == 422 {
            assert_eq!(e["error"]["field"], "spring", "{path}: {e}");
        }
    }
    let (code, body) = put(
        &s,
        "/api/v1/springs/left/controller",
        json!({"kind": "bangbang"}),
    )
    .await;
    assert_eq!(
        (code, &body["controller"]),
        (200, &json!("bangbang")),
        "{body}"
    );
    let st = s
        .wait_status("left on bang-bang", |v| {
            spring(v, "left")["controller"] == "bangbang"
        })
        .await;
    assert_eq!(spring(&st, "right")["controller"], "pid");
    assert!(
        st["controller"].is_null(),
        "the springs run different controllers"
    );
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_grasp_job_heats_both_springs_together_and_records_each() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(two_springs(dir.path())).await;
    let (code, job) = s
        .post_json(
            "/api/v1/grasp-jobs",
            Some(json!({"object": {"name": "plug_socket"}, "start_c": 40, "hold_s": 10})),
        )
        .await;
    assert_eq!(code, 202, "{job}");
    let id = job["id"].as_i64().unwrap();
    let job = s
        .get_json(&format!("/api/v1/grasp-jobs/{id}?wait_s=120"))
        .await;
    assert_eq!(job["state"], "succeeded", "{job}");
    let runs = job["runs"].as_array().expect("a run per spring");
    let springs: Vec<&str> = runs.iter().map(|r| r["spring"].as_str().unwrap()).collect();
    assert_eq!(springs, ["left", "right"], "{job}");
    assert_ne!(runs[0]["run_id"], runs[1]["run_id"]);

    // With two springs the recording must be named…
    let r = s
        .get(&format!("/api/v1/grasp-jobs/{id}/recording.csv"))
        .await;
    assert_eq!(r.status(), 400);
    assert_eq!(r.json::<Value>().await.unwrap()["error"]["field"], "spring");
    // … and each is exactly that spring's rows of its run, stepped through the same setpoints.
    let mut setpoints = Vec::new();
    for run in runs {
        let name = run["spring"].as_str().unwrap();
        let csv = s
            .get_text(&format!(
                "/api/v1/grasp-jobs/{id}/recording.csv?spring={name}"
            ))
            .await;
        let mut as_that_spring = job.clone();
        as_that_spring["run_id"] = run["run_id"].clone();
        as_that_spring["run_t0_s"] = run["run_t0_s"].clone();
        s.assert_is_the_jobs_recording(&as_that_spring, &csv).await;
        let (_, rows) = common_server::csv_rows(&csv);
        setpoints.push(
            rows.iter()
                .map(|(_, l)| l.split(',').nth(1).unwrap().to_owned())
                .collect::<Vec<_>>(),
        );
    }
    assert_eq!(
        setpoints[0], setpoints[1],
        "the setpoints were stepped together"
    );
    assert!(
        setpoints[0].iter().any(|sp| sp != &setpoints[0][0]),
        "the plug socket needs more than one attempt"
    );
    s.daemon.stop().await;
}
