//! The dashboard in a real headless browser (`docs/dashboard.md`).
//!
//! This test is the referee: it starts the real daemon on a loopback port and
//! runs `web/tests/dashboard.e2e.mjs`, which drives Debian's chromium through
//! playwright-core and reports each step as a JSON line. Whatever the page
//! claims is checked here through the API — the spring really moved to the
//! setpoint clicked on the page, the job submitted from the form really
//! succeeded — and the daemon is stopped and started again on the same port
//! to see the page reconnect by itself. The screenshot lands in
//! `target/test-artifacts/dashboard.png`.
//!
//! Chromium and web/node_modules are prerequisites, not options: without them
//! the test fails and says how to install them (`bash .ci/run` does).

mod common_emulator;
#[allow(dead_code)] // shared helpers: this test sets the setpoint from the page, not through them
mod common_server;

use common_server::{TestServer, config, start};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Accelerated plant: heating 25 → 50 °C takes a few seconds of wall time.
const SPEED: f64 = 20.0;
/// One browser at a time: two chromiums and two accelerated daemons on a 2-core
/// machine would make the timing checks a matter of luck.
static ONE_BROWSER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Longest a single step may take (the grasp job is the slowest, ≈ 10 s).
const STEP_TIMEOUT: Duration = Duration::from_secs(120);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn chromium() -> PathBuf {
    std::env::var_os("SMAGRIP_CHROMIUM").map_or_else(|| "/usr/bin/chromium".into(), PathBuf::from)
}

/// Fail (never skip) with instructions when the browser tooling is missing.
fn check_prerequisites() {
    const HOW: &str = "`bash .ci/run` installs everything; by hand: \
        `apt-get install -y chromium chromium-driver` and `cd web && npm ci`";
    let chromium = chromium();
    assert!(
        chromium.exists(),
        "{} is missing: the dashboard test needs Debian's chromium. {HOW}",
        chromium.display()
    );
    let node = Command::new("node").arg("--version").output();
    assert!(
        node.is_ok_and(|o| o.status.success()),
        "node is not on PATH: the dashboard test drives chromium from node. {HOW}"
    );
    let playwright = root().join("web/node_modules/playwright-core/package.json");
    assert!(
        playwright.exists(),
        "{} is missing: run `npm ci` in web/. {HOW}",
        playwright.display()
    );
}

/// The node driver: its stdout lines arrive on a channel, stderr is kept for the report.
struct Driver {
    child: Child,
    stdin: ChildStdin,
    lines: tokio::sync::mpsc::UnboundedReceiver<String>,
    stderr: Arc<Mutex<String>>,
}

impl Driver {
    fn spawn(url: &str, screenshot: &Path, scenario: &str, token: Option<&str>) -> Driver {
        let mut child = Command::new("node")
            .arg("tests/dashboard.e2e.mjs")
            .arg(url)
            .arg(screenshot)
            .arg(format!("--scenario={scenario}"))
            .env("SMAGRIP_E2E_TOKEN", token.unwrap_or_default())
            .current_dir(root().join("web"))
            .env("SMAGRIP_CHROMIUM", chromium())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("node starts");
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = child.stdout.take().expect("piped stdout");
        let mut stderr_pipe = child.stderr.take().expect("piped stderr");
        let (tx, lines) = tokio::sync::mpsc::unbounded_channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stderr = Arc::new(Mutex::new(String::new()));
        let sink = stderr.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = stderr_pipe.read(&mut buf) {
                if n == 0 {
                    break;
                }
                let text = String::from_utf8_lossy(&buf[..n]);
                eprint!("{text}");
                sink.lock().unwrap().push_str(&text);
            }
        });
        Driver {
            child,
            stdin,
            lines,
            stderr,
        }
    }

    fn log(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// The next step the page reports; it must be `step`.
    async fn expect(&mut self, step: &str) -> Value {
        let line = tokio::time::timeout(STEP_TIMEOUT, self.lines.recv()).await;
        let line = match line {
            Ok(Some(line)) => line,
            Ok(None) => {
                // Give the stderr reader a moment to catch the driver's last words.
                tokio::time::sleep(Duration::from_millis(200)).await;
                panic!(
                    "the browser driver ended before step {step:?} ({:?}):\n{}",
                    self.child.try_wait(),
                    self.log()
                )
            }
            Err(_) => panic!("no step {step:?} within {STEP_TIMEOUT:?}:\n{}", self.log()),
        };
        let v: Value = serde_json::from_str(&line)
            .unwrap_or_else(|e| panic!("driver printed {line:?} ({e}):\n{}", self.log()));
        assert_eq!(v["step"], step, "{v}\n{}", self.log());
        println!("page: {v}");
        v
    }

    fn ok(&mut self) {
        writeln!(self.stdin, "ok").expect("driver reads stdin");
        self.stdin.flush().expect("flush");
    }

    async fn wait(mut self) -> std::process::ExitStatus {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(status) = self.child.try_wait().expect("driver status") {
                return status;
            }
            assert!(Instant::now() < deadline, "the driver did not exit");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        // On a failed assertion: SIGTERM lets playwright close chromium itself.
        if let Ok(None) = self.child.try_wait() {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
            for _ in 0..50 {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_drives_the_daemon_in_a_real_browser() {
    check_prerequisites();
    let _one = ONE_BROWSER.lock().await;
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let mut s: TestServer = start(config(dir.path(), SPEED)).await;
    let addr = s.daemon.addr;
    let artifacts = root().join("target/test-artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    let screenshot = artifacts.join("dashboard.png");
    let _ = std::fs::remove_file(&screenshot);

    // The page and its assets load without any token.
    let index = s.http.get(s.url("/")).send().await.unwrap();
    assert_eq!(index.status(), 200);
    assert_eq!(
        index.headers()["content-type"],
        "text/html; charset=utf-8",
        "{:?}",
        index.headers()
    );

    let mut page = Driver::spawn(&format!("{}/", s.base), &screenshot, "main", None);

    let live = page.expect("live").await;
    assert!(live["samples"].as_u64() >= Some(20), "{live}");

    // The page clicked the 50 °C preset: the spring must get there.
    let step = page.expect("setpoint").await;
    assert_eq!(step["temp_c"], 50.0);
    let from = s.get_json("/api/v1/status").await["temp_c"]
        .as_f64()
        .unwrap();
    let status = s
        .wait_status("the setpoint from the page", |v| v["setpoint_c"] == 50.0)
        .await;
    assert_eq!(status["state"], "regulating");
    let mut reached = false;
    for _ in 0..1200 {
        let t = s.get_json("/api/v1/status").await["temp_c"]
            .as_f64()
            .unwrap();
        if (t - 50.0).abs() < 1.0 {
            reached = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    assert!(
        reached,
        "the spring never reached 50 °C (from {from:.1} °C)"
    );
    page.ok();

    // The job submitted from the form: succeeded for the daemon too.
    let step = page.expect("job").await;
    let id = step["id"].as_i64().expect("job id");
    let job = s.get_json(&format!("/api/v1/grasp-jobs/{id}")).await;
    assert_eq!(job["state"], "succeeded", "{job}");
    assert_eq!(job["object"]["name"], "grape");
    assert_eq!(job["spec"]["hold_s"], 20.0, "the form's hold time: {job}");
    page.ok();

    page.expect("runs").await;
    let shot = page.expect("screenshot").await;
    assert_eq!(shot["path"], screenshot.display().to_string());
    let narrow = page.expect("narrow").await;
    assert!(
        narrow["page"].as_f64() <= Some(390.0) && narrow["jobs"].as_u64() >= Some(1),
        "{narrow}"
    );

    // Restart the daemon behind the page, on the same port and data.
    page.expect("restart").await;
    s.daemon.stop().await;
    let mut cfg = config(dir.path(), SPEED);
    cfg.listen = addr;
    s = start(cfg).await;
    page.ok();
    let after = page.expect("reconnected").await;
    assert!(after["connects"].as_u64() >= Some(2), "{after}");
    let metrics = s.http.get(s.url("/metrics")).send().await.unwrap();
    let metrics = metrics.text().await.unwrap();
    assert!(
        metrics.contains("smagrip_websocket_clients 1"),
        "the new daemon has the page as its client: {after}"
    );
    page.ok();
    let done = page.expect("done").await;

    let status = page.wait().await;
    assert!(status.success(), "driver: {status}");
    let png = std::fs::read(&screenshot).expect("the screenshot");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "{} bytes",
        png.len()
    );
    println!(
        "dashboard test: {:.1} s ({} s in the browser); screenshot {}",
        started.elapsed().as_secs_f64(),
        done["seconds"],
        screenshot.display()
    );
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_token_the_page_asks_for_it_and_keeps_it() {
    check_prerequisites();
    let _one = ONE_BROWSER.lock().await;
    const TOKEN: &str = "dash-s3cret";
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path(), SPEED);
    cfg.token = Some(TOKEN.into());
    let s = start(cfg).await;
    // The assets need no token; the API's mutations still do.
    for path in ["/", "/app.js", "/app.css"] {
        let r = s.http.get(s.url(path)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
    }
    let r = s
        .http
        .put(s.url("/api/v1/setpoint"))
        .json(&serde_json::json!({"temp_c": 40}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);

    let shot = root().join("target/test-artifacts/dashboard-token.png");
    let mut page = Driver::spawn(&format!("{}/", s.base), &shot, "token", Some(TOKEN));
    let step = page.expect("unauthorized").await;
    assert!(step["notice"].as_str().is_some_and(|n| n.contains("token")));
    page.expect("setpoint").await;
    s.wait_status("the setpoint from the page, with the token", |v| {
        v["setpoint_c"] == 40.0
    })
    .await;
    page.ok();
    page.expect("stopped").await;
    s.wait_status("idle after the page's Stop", |v| {
        v["setpoint_c"].is_null() && v["state"] == "idle"
    })
    .await;
    page.ok();
    page.expect("done").await;
    let status = page.wait().await;
    assert!(status.success(), "driver: {status}");
    s.daemon.stop().await;
}

/// A real fault — the emulated MCU's thermistor opens — shows as a banner across the top
/// and a red FAULT in the header; once the sensor is back, the banner's Clear button clears
/// the latch, for the daemon too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_latched_fault_is_a_banner_that_cannot_be_missed() {
    check_prerequisites();
    let _one = ONE_BROWSER.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let emu = common_emulator::Emulator::start(dir.path(), &[]);
    let mut cfg = config(&dir.path().join("data"), 1.0);
    cfg.backend = smagrip::server::BackendChoice::Serial;
    cfg.serial_port = Some(emu.link.clone());
    cfg.grasp_verdicts = smagrip::server::VerdictChoice::Observer;
    let s = start(cfg).await;
    s.wait_status("the link up", |v| v["temp_c"].is_number())
        .await;
    let shot = root().join("target/test-artifacts/dashboard-fault.png");
    let mut page = Driver::spawn(&format!("{}/", s.base), &shot, "fault", None);
    page.expect("healthy").await;
    emu.control("sensor open");
    s.wait_status("the sensor fault latched", |v| v["state"] == "fault")
        .await;
    page.ok();
    let shown = page.expect("fault").await;
    assert!(
        shown["text"].as_str().unwrap().contains("sensor"),
        "{shown}"
    );
    let status = s.get_json("/api/v1/status").await;
    let kind = status["faults"][0]["kind"].as_str().unwrap().to_owned();
    assert!(
        shown["text"].as_str().unwrap().contains(&kind),
        "the banner names the daemon's fault {kind}: {shown}"
    );
    emu.control("sensor ok");
    // The link must deliver a valid sample again before a clear is accepted.
    s.wait_status("a valid reading", |v| v["temp_c"].is_number())
        .await;
    page.ok();
    page.expect("cleared").await;
    let status = s.get_json("/api/v1/status").await;
    assert_eq!(status["faults"], serde_json::json!([]), "{status}");
    page.ok();
    page.expect("done").await;
    assert!(page.wait().await.success());
    s.daemon.stop().await;
}

/// A two-spring gripper: a trace and a row per spring, each spring's own setpoint from its
/// row, the presets setting both, one spring stopped alone — checked against the daemon.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_springs_each_have_a_trace_and_their_own_controls() {
    check_prerequisites();
    let _one = ONE_BROWSER.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("data"), 100.0);
    cfg.controller = smagrip::control::ControllerKind::Pid;
    let cfg = common_server::with_springs(cfg, &["left", "right"]);
    let s = start(cfg).await;
    let shot = root().join("target/test-artifacts/dashboard-springs.png");
    let mut page = Driver::spawn(&format!("{}/", s.base), &shot, "springs", None);
    let setpoint = |v: &serde_json::Value, name: &str| {
        v["springs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == name)
            .unwrap()["setpoint_c"]
            .clone()
    };
    page.expect("own setpoints").await;
    let st = s.get_json("/api/v1/status").await;
    assert_eq!(
        (setpoint(&st, "left"), setpoint(&st, "right")),
        (serde_json::json!(40.0), serde_json::json!(52.0)),
        "{st}"
    );
    page.ok();
    page.expect("all springs").await;
    let st = s.get_json("/api/v1/status").await;
    assert_eq!(st["setpoint_c"], 45.0, "{st}");
    page.ok();
    page.expect("right stopped").await;
    let st = s.get_json("/api/v1/status").await;
    assert_eq!(
        (setpoint(&st, "left"), setpoint(&st, "right")),
        (serde_json::json!(45.0), serde_json::Value::Null),
        "{st}"
    );
    page.ok();
    page.expect("done").await;
    assert!(page.wait().await.success());
    s.daemon.stop().await;
}
