//! The daemon as an attacker or an unlucky lab meets it (issue #13): web pages
//! that try to drive it, a second daemon on its data dir, slowloris, a job
//! flood, a full disk. Each against the real daemon on a loopback port.

mod common_server;

use futures_util::StreamExt;
use serde_json::{Value, json};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// Until `/readyz` says ready (bounded).
async fn wait_ready(s: &common_server::TestServer) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let r = s.http.get(s.url("/readyz")).send().await.unwrap();
        let body: Value = r.json().await.unwrap();
        if body["status"] == "ready" {
            return;
        }
        assert!(Instant::now() < deadline, "not ready: {body}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn kinds(status: &Value) -> Vec<String> {
    status["faults"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|f| f["kind"].as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn web_pages_cannot_drive_the_heater_but_the_dashboard_and_scripts_can() {
    let dir = tempfile::tempdir().unwrap();
    // A low envelope so that bang-bang's overshoot latches a real over-temperature fault.
    let mut c = common_server::config(dir.path(), 20.0);
    c.safety.max_temp_c = 30.0;
    c.setpoint_min_c = 26.0;
    c.setpoint_max_c = 30.0;
    c.controller = smagrip::control::ControllerKind::BangBang;
    let s = common_server::start(c).await;
    let port = s.daemon.addr.port();

    // DNS rebinding: the attacker's name, resolved to 127.0.0.1.
    let r = s
        .http
        .put(s.url("/api/v1/setpoint"))
        .header("host", format!("attacker.example:{port}"))
        .header("content-type", "application/json")
        .body(r#"{"temp_c": 30}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "forbidden_host", "{body}");
    assert_eq!(
        s.get_json("/api/v1/status").await["setpoint_c"],
        Value::Null
    );
    // Probes answer under any name (Prometheus scrapes by service name).
    let r = s
        .http
        .get(s.url("/healthz"))
        .header("host", "smagrip.monitoring.svc:8080")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);

    // A latched fault: heat past the 30 °C limit.
    s.set_setpoint(29.8).await;
    let st = s
        .wait_status("an over-temperature fault", |v| v["state"] == "fault")
        .await;
    assert!(kinds(&st).contains(&"over_temperature".to_owned()), "{st}");

    // A cross-site form post (text/plain, the evil page's Origin), and the same without Origin.
    for (origin, code) in [
        (Some("http://evil.example"), "forbidden_origin"),
        (None, "unsupported_media_type"),
    ] {
        let mut r = s
            .http
            .post(s.url("/api/v1/faults/clear"))
            .header("content-type", "text/plain")
            .body("x");
        if let Some(o) = origin {
            r = r.header("origin", o);
        }
        let r = r.send().await.unwrap();
        let status = r.status();
        let body: Value = r.json().await.unwrap();
        assert_eq!(
            (status.as_u16(), body["error"]["code"].as_str()),
            (if origin.is_some() { 403 } else { 415 }, Some(code)),
            "{body}"
        );
    }
    // JSON from a foreign page is refused as well (it would need a preflight the daemon denies).
    let r = s
        .http
        .post(s.url("/api/v1/faults/clear"))
        .header("content-type", "application/json")
        .header("origin", "http://evil.example")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    assert_eq!(s.get_json("/api/v1/status").await["state"], "fault");

    // The dashboard (same origin) and a script (no Origin) may.
    let (status, body) = s
        .send_json(reqwest::Method::DELETE, "/api/v1/setpoint", None)
        .await;
    assert_eq!(status, 200, "{body}");
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let r = s
            .http
            .post(s.url("/api/v1/faults/clear"))
            .header("content-type", "application/json")
            .header("origin", format!("http://127.0.0.1:{port}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let st = s.get_json("/api/v1/status").await;
        if st["state"] != "fault" {
            break;
        }
        assert!(Instant::now() < deadline, "the fault keeps latching: {st}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_websocket_checks_origin_and_takes_the_token_as_the_dashboard_sends_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = common_server::config(dir.path(), 20.0);
    c.token = Some("a+b/c==".into());
    c.max_websocket_clients = 2;
    let s = common_server::start(c).await;
    let ws = |query: &str, origin: Option<&str>| {
        let mut req = format!("ws://{}/api/v1/telemetry/ws{query}", s.daemon.addr)
            .into_client_request()
            .unwrap();
        if let Some(o) = origin {
            req.headers_mut().insert("origin", o.parse().unwrap());
        }
        tokio_tungstenite::connect_async(req)
    };
    // URLSearchParams' encoding of the token.
    let (mut a, _) = ws("?token=a%2Bb%2Fc%3D%3D", None)
        .await
        .expect("encoded token accepted");
    let first = tokio::time::timeout(Duration::from_secs(10), a.next())
        .await
        .unwrap();
    assert!(first.is_some_and(|m| m.is_ok()));
    let own = format!("http://{}", s.daemon.addr);
    let (_b, _) = ws("?token=a%2Bb%2Fc%3D%3D", Some(&own))
        .await
        .expect("same origin");
    // Capped: a third client is refused with 503.
    match ws("?token=a%2Bb%2Fc%3D%3D", None).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 503),
        other => panic!("a third client must be refused: {other:?}"),
    }
    drop(a);
    match ws("?token=a%2Bb%2Fc%3D%3D", Some("http://evil.example")).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 403),
        other => panic!("a foreign origin must be refused: {other:?}"),
    }
    // The bearer scheme is case-insensitive.
    let r = s
        .http
        .put(s.url("/api/v1/setpoint"))
        .header("authorization", "bearer a+b/c==")
        .header("content-type", "application/json")
        .body(r#"{"temp_c": 40}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    s.daemon.stop().await;

    // A blank token is refused at start, not accepted as a token.
    let mut c = common_server::config(dir.path(), 1.0);
    c.token = Some("   ".into());
    let factory = smagrip::controllers::ControllerFactory::new(c.controllers, None);
    let err = smagrip::server::Daemon::start(c, factory)
        .await
        .err()
        .expect("a blank token must refuse to start")
        .to_string();
    assert!(err.contains("token") && err.contains("blank"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_daemon_on_the_same_data_dir_is_refused_and_harms_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let s = common_server::start(common_server::config(dir.path(), 20.0)).await;
    s.set_setpoint(40.0).await;
    let deadline = Instant::now() + Duration::from_secs(10);
    while s.get_json("/api/v1/runs").await[0]["status"] != "active" {
        assert!(Instant::now() < deadline, "no active run recorded");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let c = common_server::config(dir.path(), 20.0);
    let factory = smagrip::controllers::ControllerFactory::new(c.controllers, None);
    let err = smagrip::server::Daemon::start(c, factory)
        .await
        .err()
        .expect("a second daemon must refuse the data dir")
        .to_string();
    assert!(
        err.contains("in use by another smagrip")
            && err.contains(&format!("pid {}", std::process::id())),
        "{err}"
    );
    let runs = s.get_json("/api/v1/runs").await;
    assert_eq!(
        runs[0]["status"], "active",
        "the live run is untouched: {runs}"
    );
    s.daemon.stop().await;

    // After it stopped, the directory is free again.
    let s = common_server::start(common_server::config(dir.path(), 20.0)).await;
    s.daemon.stop().await;

    // A database truncated to nothing is refused, not silently replaced.
    let empty = tempfile::tempdir().unwrap();
    std::fs::write(empty.path().join("smagrip.sqlite3"), b"").unwrap();
    let c = common_server::config(empty.path(), 1.0);
    let factory = smagrip::controllers::ControllerFactory::new(c.controllers, None);
    let err = smagrip::server::Daemon::start(c, factory)
        .await
        .err()
        .expect("an empty database must refuse to start")
        .to_string();
    assert!(err.contains("0 bytes"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_flood_is_bounded_and_every_rejection_is_json() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = common_server::config(dir.path(), 1.0);
    c.max_queued_jobs = 3;
    let s = common_server::start(c).await;
    let job = json!({"object": {"name": "grape"}, "hold_s": 3600});
    assert_eq!(
        s.post_json("/api/v1/grasp-jobs", Some(job.clone())).await.0,
        202
    );
    s.wait_status("the first job running", |v| v["grasp_job"].is_number())
        .await;
    let mut codes = Vec::new();
    for _ in 0..5 {
        codes.push(s.post_json("/api/v1/grasp-jobs", Some(job.clone())).await);
    }
    let statuses: Vec<u16> = codes.iter().map(|c| c.0).collect();
    // One runs, three wait, the rest are refused.
    assert_eq!(statuses, [202, 202, 202, 429, 429], "{codes:?}");
    assert_eq!(codes[4].1["error"]["code"], "queue_full", "{:?}", codes[4]);

    let long = "x".repeat(8192);
    let (status, body) = s
        .post_json(
            "/api/v1/grasp-jobs",
            Some(json!({"object": {"name": long, "mass_g": 5, "friction": 0.5, "crush_force_n": null}})),
        )
        .await;
    assert_eq!(
        (status, body["error"]["field"].as_str()),
        (422, Some("object")),
        "{body}"
    );
    assert!(
        body.to_string().len() < 1000,
        "the error does not echo the name"
    );

    // Newest first, paged, in the same order as the runs.
    let page = s.get_json("/api/v1/grasp-jobs?limit=2").await;
    let ids: Vec<i64> = page
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_i64().unwrap())
        .collect();
    assert_eq!(ids.len(), 2);
    assert!(ids[0] > ids[1], "{ids:?}");
    let next = s
        .get_json(&format!("/api/v1/grasp-jobs?limit=2&before={}", ids[1]))
        .await;
    assert!(
        next.as_array()
            .unwrap()
            .iter()
            .all(|j| j["id"].as_i64().unwrap() < ids[1])
    );
    s.get_json("/api/v1/runs?limit=5").await;

    // Rejections of the path, the query and the method are JSON too.
    for (method, path, status, code, field) in [
        (
            "GET",
            "/api/v1/grasp-jobs/99999999999999999999",
            400,
            "invalid_path",
            Some("id"),
        ),
        (
            "GET",
            "/api/v1/grasp-jobs/abc",
            400,
            "invalid_path",
            Some("id"),
        ),
        (
            "GET",
            "/api/v1/grasp-jobs?limit=0",
            400,
            "invalid_query",
            Some("limit"),
        ),
        (
            "GET",
            "/api/v1/runs?limit=many",
            400,
            "invalid_query",
            Some("limit"),
        ),
        (
            "GET",
            "/api/v1/telemetry?seconds=x",
            400,
            "invalid_query",
            Some("seconds"),
        ),
        (
            "GET",
            "/api/v1/runs?colour=red",
            400,
            "invalid_query",
            Some("colour"),
        ),
        ("PATCH", "/api/v1/setpoint", 405, "method_not_allowed", None),
        ("POST", "/healthz", 405, "method_not_allowed", None),
        ("GET", "/api/v1/nothing-here", 404, "not_found", None),
    ] {
        let r = s
            .http
            .request(method.parse().unwrap(), s.url(path))
            .header("content-type", "application/json")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), status, "{method} {path}");
        let body: Value = r.json().await.unwrap_or(Value::Null);
        assert_eq!(body["error"]["code"], code, "{method} {path}: {body}");
        assert_eq!(
            body["error"]["field"].as_str(),
            field,
            "{method} {path}: {body}"
        );
    }

    // Stopping records the running and the queued jobs as interrupted, in the
    // state column and in the stored JSON alike.
    s.daemon.stop().await;
    let db = rusqlite::Connection::open(dir.path().join("smagrip.sqlite3")).unwrap();
    let mut stmt = db.prepare("SELECT state, json FROM jobs").unwrap();
    let rows: Vec<(String, String)> = stmt
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let interrupted = rows
        .iter()
        .filter(|(state, _)| state == "interrupted")
        .count();
    assert_eq!(interrupted, 4, "{rows:?}");
    for (state, text) in &rows {
        let job: Value = serde_json::from_str(text).unwrap();
        assert_eq!(job["state"].as_str(), Some(state.as_str()), "{text}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_database_is_loud_on_readyz_metrics_and_the_websocket() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = common_server::config(dir.path(), 100.0);
    c.store_max_bytes = Some(64 * 1024);
    let s = common_server::start(c).await;
    let (mut ws, _) =
        tokio_tungstenite::connect_async(format!("ws://{}/api/v1/telemetry/ws", s.daemon.addr))
            .await
            .unwrap();
    wait_ready(&s).await;
    s.set_setpoint(45.0).await;
    // ≈ 200 rows/s against a 64 KiB cap: full within seconds.
    let event = tokio::time::timeout(Duration::from_secs(60), async {
        while let Some(Ok(m)) = ws.next().await {
            let v: Value =
                serde_json::from_str(m.to_text().unwrap_or("null")).unwrap_or(Value::Null);
            if v["type"] == "store" {
                return v;
            }
        }
        Value::Null
    })
    .await
    .expect("a store event on the WebSocket");
    assert_eq!(event["ok"], false, "{event}");
    assert!(
        event["error"].as_str().is_some_and(|e| e.contains("full")),
        "{event}"
    );

    let r = s.http.get(s.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 503);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["status"], "degraded", "{body}");
    assert!(
        body["reasons"][0]
            .as_str()
            .unwrap()
            .contains("database writes failing"),
        "{body}"
    );
    let metrics = s.metrics_text().await;
    let value = |name: &str| common_server::metric_in(&metrics, name);
    assert!(
        value("smagrip_store_errors_total{op=\"samples\"}") >= 1.0,
        "{metrics}"
    );
    assert_eq!(value("smagrip_store_healthy"), 0.0);
    // The control loop does not care: it still regulates.
    assert_eq!(s.get_json("/api/v1/status").await["state"], "regulating");
    s.daemon.stop().await;
}

/// Slowloris under the container's descriptor limit: the real binary with
/// `ulimit -n 1024`, 1,100 connections that never finish their headers, and
/// `/healthz` must still answer within a second.
#[test]
fn a_slowloris_of_1100_connections_under_ulimit_1024_leaves_healthz_reachable() {
    use std::io::{Read, Write};
    // This process holds the attacker's 1,100 sockets.
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: plain getrlimit/setrlimit on this process with a valid struct.
    unsafe {
        libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim);
        lim.rlim_cur = lim.rlim_max.min(4096);
        libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
    }
    assert!(
        lim.rlim_cur >= 1200,
        "this test needs 1,200 descriptors (hard limit {})",
        lim.rlim_max
    );
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("127.0.0.1:{port}");
    let mut daemon = std::process::Command::new("sh")
        .args([
            "-c",
            "ulimit -n 1024 && exec \"$0\" serve --listen \"$1\" --data-dir \"$2\" --controller pid",
            env!("CARGO_BIN_EXE_smagrip"),
            &addr,
            dir.path().to_str().unwrap(),
        ])
        .env("SMAGRIP_LOG", "warn")
        .spawn()
        .unwrap();
    let get = |path: &str, timeout: Duration| -> std::io::Result<String> {
        let mut c = std::net::TcpStream::connect_timeout(&addr.parse().unwrap(), timeout)?;
        c.set_read_timeout(Some(timeout))?;
        write!(
            c,
            "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
        )?;
        let mut out = String::new();
        c.read_to_string(&mut out)?;
        Ok(out)
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    while get("/healthz", Duration::from_secs(1)).is_err() {
        assert!(Instant::now() < deadline, "the daemon did not start");
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut held = Vec::new();
    for _ in 0..1100 {
        match std::net::TcpStream::connect(&addr) {
            Ok(mut c) => {
                // Headers begun, never finished.
                let _ = c.write_all(b"GET /api/v1/status HTTP/1.1\r\nHost: 127.0.0.1\r\nX-a: ");
                held.push(c);
            }
            Err(e) => panic!("connect {}: {e}", held.len()),
        }
    }
    let started = Instant::now();
    let answer = get("/healthz", Duration::from_secs(1)).expect("healthz answers within 1 s");
    let took = started.elapsed();
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    let status = get("/api/v1/status", Duration::from_secs(1)).expect("the API answers too");
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    let metrics = get("/metrics", Duration::from_secs(2)).unwrap();
    let evicted = common_server::metric_in(
        &metrics,
        "smagrip_http_connections_closed_total{reason=\"evicted\"}",
    );
    assert!(
        evicted >= 800.0,
        "idle connections were evicted for new ones: {evicted}"
    );
    eprintln!("healthz under 1,100 slowloris connections: {took:?}, {evicted} evicted");
    drop(held);
    // SAFETY: signalling our own child.
    unsafe {
        libc::kill(daemon.id() as i32, libc::SIGTERM);
    }
    let status = daemon.wait().unwrap();
    assert!(status.success(), "clean shutdown: {status}");
}

/// Unmounts its tmpfs when dropped (also when the test fails).
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(at: &std::path::Path, size: &str) -> Tmpfs {
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "this test mounts a small tmpfs as a full disk and needs root; set SMAGRIP_TEST_NO_MOUNT=1 to skip it where mounting is impossible"
        );
        Tmpfs(at.to_path_buf())
    }

    fn resize(&self, size: &str) {
        let ok = std::process::Command::new("mount")
            .args(["-o", &format!("remount,size={size}")])
            .arg(&self.0)
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "remount {size}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.0)
            .status();
    }
}

/// The same on a real full disk: a 256 KiB tmpfs. When space comes back, the
/// rows kept for retry are stored and the daemon says it is ready again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_tmpfs_is_loud_and_nothing_kept_is_lost_when_space_returns() {
    if std::env::var_os("SMAGRIP_TEST_NO_MOUNT").is_some() {
        eprintln!("SMAGRIP_TEST_NO_MOUNT set: the tmpfs full-disk test is skipped");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let disk = Tmpfs::mount(dir.path(), "256k");
    let s = common_server::start(common_server::config(dir.path(), 100.0)).await;
    s.set_setpoint(45.0).await;
    let deadline = Instant::now() + Duration::from_secs(60);
    let body = loop {
        let r = s.http.get(s.url("/readyz")).send().await.unwrap();
        let body: Value = r.json().await.unwrap();
        if body["status"] == "degraded" {
            break body;
        }
        assert!(Instant::now() < deadline, "the disk never filled: {body}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert!(
        body["reasons"][0].as_str().unwrap().contains("full"),
        "{body}"
    );
    // Space returns: the kept rows are written, and the daemon is ready again.
    disk.resize("64m");
    wait_ready(&s).await;
    let (status, _) = s
        .send_json(reqwest::Method::DELETE, "/api/v1/setpoint", None)
        .await;
    assert_eq!(status, 200);
    let dropped = s.metric("smagrip_samples_dropped_total").await;
    assert_eq!(dropped, 0.0, "a few seconds of failure lose nothing");
    // …not even on the way in: the recorder retries on its cadence, not per row,
    // so it keeps up with the loop while the disk is full.
    let queue_dropped = s.metric("smagrip_recording_rows_dropped_total").await;
    assert_eq!(
        queue_dropped, 0.0,
        "the loop dropped rows: the recorder fell behind"
    );
    // The run's rows are contiguous: one row per period the loop ticked, no gap where the
    // disk was full. A period the loop itself skipped (it was over a period late on a
    // loaded machine, 5 ms a period at 100x) has no row, and is counted as skipped.
    let runs = s.get_json("/api/v1/runs").await;
    let id = runs[0]["id"].as_i64().unwrap();
    let csv = s
        .http
        .get(s.url(&format!("/api/v1/runs/{id}/recording.csv")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let times: Vec<f64> = csv
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next()?.parse().ok())
        .collect();
    assert!(times.len() > 100, "{} rows", times.len());
    let missing: f64 = times
        .windows(2)
        .map(|w| ((w[1] - w[0]) / 0.5).round() - 1.0)
        .sum();
    let skipped = s.metric("smagrip_control_ticks_skipped_total").await;
    assert!(
        missing <= skipped,
        "{missing} rows missing from the recording, {skipped} periods skipped by the loop"
    );
    s.daemon.stop().await;
    drop(disk);
}
