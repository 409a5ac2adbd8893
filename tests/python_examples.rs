//! The Python client (`clients/python`) and the lab examples (`examples/`) against the real
//! daemon on a loopback port, at `speed` × real time.
//!
//! Needs `python3` with the client's dependencies (`pip install ./clients/python`, which
//! `.ci/run` does). The client's code is taken from this checkout (PYTHONPATH), never from
//! an installed copy. Set `SMAGRIP_TEST_NO_PYTHON=1` to skip these tests explicitly.

mod common_server;

use common_server::{TestServer, config, start};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The grasp sweeps check that no row of a job's run is missing at 100× real time, which a
/// saturated CPU can break (a late tick skips a period); the experiment test's daemon and its
/// sysid analysis would saturate it, so these run one at a time.
static ONE_HEAVY: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn skipped() -> bool {
    if std::env::var_os("SMAGRIP_TEST_NO_PYTHON").is_some() {
        eprintln!("SMAGRIP_TEST_NO_PYTHON is set: Python client tests skipped");
        return true;
    }
    false
}

/// `python3 ARGS` with the checkout's client on the path and the daemon in $SMAGRIP_URL.
async fn python(s: &TestServer, args: &[&str]) -> Output {
    let mut cmd = Command::new("python3");
    cmd.args(args)
        .current_dir(repo())
        .env("PYTHONPATH", repo().join("clients/python"))
        .env("SMAGRIP_URL", &s.base)
        .env_remove("SMAGRIP_TOKEN");
    let out = tokio::task::spawn_blocking(move || cmd.output())
        .await
        .unwrap()
        .expect("python3 runs");
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let hint = if stderr.contains("ModuleNotFoundError") {
            "\n(install the client's dependencies: python3 -m pip install ./clients/python, or set SMAGRIP_TEST_NO_PYTHON=1)"
        } else {
            ""
        };
        panic!(
            "python3 {args:?} failed ({}):\n{}\n{stderr}{hint}",
            out.status,
            String::from_utf8_lossy(&out.stdout)
        );
    }
    out
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_grasp_sweep_saves_exactly_each_jobs_rows() {
    if skipped() {
        return;
    }
    let _one = ONE_HEAVY.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 100.0)).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let out = dir.path().join("sweep");
    let o = python(
        &s,
        &[
            "examples/grasp_sweep.py",
            "--out",
            out.to_str().unwrap(),
            "--objects",
            "grape,plug_socket,thread_spool",
            "--start-c",
            "38",
            "--hold-s",
            "10",
        ],
    )
    .await;
    let printed = stdout(&o);
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let lines: Vec<&str> = summary.lines().collect();
    assert_eq!(
        lines[0],
        "object,state,grasp_temp_c,attempts,job_id,run_id,recording"
    );
    assert_eq!(lines.len(), 4, "{summary}\n{printed}");
    for line in &lines[1..] {
        let f: Vec<&str> = line.split(',').collect();
        let (object, state, job_id, file) = (f[0], f[1], f[4], f[6]);
        assert!(
            printed.contains(object),
            "the sweep prints each object: {printed}"
        );
        let job = s.get_json(&format!("/api/v1/grasp-jobs/{job_id}")).await;
        assert_eq!(job["state"], state, "{job}");
        assert_eq!(job["object"]["name"], object);
        // The saved file is exactly the job's rows of its run: nothing before the job's
        // first attempt, nothing after its end, none missing.
        let saved = std::fs::read_to_string(out.join(file)).unwrap();
        s.assert_is_the_jobs_recording(&job, &saved).await;
        assert_eq!(
            job["attempts"][0]["temp_c"], 38.0,
            "{object}: the first attempt at start_c"
        );
    }
    // `--after-job idle` (the default): nothing is left heating.
    s.wait_status("idle after the sweep", |v| v["setpoint_c"].is_null())
        .await;
    s.daemon.stop().await;
}

/// Two springs: the client sets each spring's setpoint and waits for both; the sweep saves a
/// recording per spring, each exactly that spring's rows of its run.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_two_springs_the_client_names_them_and_the_sweep_saves_each() {
    if skipped() {
        return;
    }
    let _one = ONE_HEAVY.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path(), 100.0);
    cfg.controller = smagrip::control::ControllerKind::Pid;
    let cfg = common_server::with_springs(cfg, &["left", "right"]);
    let s = start(cfg).await;
    let code = "from smagrip_client import Client\n\
        with Client() as c:\n\
        \x20   print(','.join(x.name for x in c.springs()))\n\
        \x20   c.set_setpoint(41, spring='left')\n\
        \x20   c.wait_settled(41, spring='left', timeout_s=60)\n\
        \x20   c.set_setpoint(43)\n\
        \x20   last = c.wait_settled(43, timeout_s=60)\n\
        \x20   st = c.status()\n\
        \x20   print(st.setpoint_c, sorted(x.setpoint_c for x in st.springs), len(c.telemetry(5, spring='right')) > 0)\n\
        \x20   c.idle(spring='right')\n\
        \x20   print(c.spring('right').setpoint_c, c.runs(spring='left')[0].spring)\n";
    let o = python(&s, &["-c", code]).await;
    let printed = stdout(&o);
    assert_eq!(
        printed.lines().collect::<Vec<_>>(),
        ["left,right", "43.0 [43.0, 43.0] True", "None left"],
        "{printed}"
    );
    s.set_setpoint(38.0).await;
    let out = dir.path().join("sweep");
    let o = python(
        &s,
        &[
            "examples/grasp_sweep.py",
            "--out",
            out.to_str().unwrap(),
            "--objects",
            "thread_spool",
            "--start-c",
            "38",
            "--hold-s",
            "10",
        ],
    )
    .await;
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let line = summary
        .lines()
        .nth(1)
        .unwrap_or_else(|| panic!("{summary}\n{}", stdout(&o)));
    let f: Vec<&str> = line.split(',').collect();
    let job = s.get_json(&format!("/api/v1/grasp-jobs/{}", f[4])).await;
    let files: Vec<&str> = f[6].split(';').collect();
    assert_eq!(files.len(), 2, "{line}");
    for (file, run) in files.iter().zip(job["runs"].as_array().unwrap()) {
        assert!(
            file.ends_with(&format!("-{}.csv", run["spring"].as_str().unwrap())),
            "{file}"
        );
        let mut as_spring = job.clone();
        as_spring["run_id"] = run["run_id"].clone();
        as_spring["run_t0_s"] = run["run_t0_s"].clone();
        let saved = std::fs::read_to_string(out.join(file)).unwrap();
        s.assert_is_the_jobs_recording(&as_spring, &saved).await;
    }
    s.daemon.stop().await;
}

/// The lab's identification loop through the daemon: `smagrip excite`'s experiment (here the
/// sensor-lag one, as `excite --effects sensor_lag` writes it) played on the spring by
/// `examples/run_experiment.py`, whose saved CSV is the run's whole recording, and which
/// `sysid` reads (the daemon's plant is the nominal one, so it names nothing).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_experiment_runs_on_the_daemon_and_its_recording_feeds_sysid() {
    if skipped() {
        return;
    }
    let _one = ONE_HEAVY.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 50.0)).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let experiment =
        smagrip::sysid::candidates::experiment_for(&[smagrip::plant::EffectKind::SensorLag]);
    let file = dir.path().join("experiment.toml");
    std::fs::write(&file, experiment.to_toml_string().unwrap()).unwrap();
    let csv = dir.path().join("experiment.csv");
    let o = python(
        &s,
        &[
            "examples/run_experiment.py",
            file.to_str().unwrap(),
            "--out",
            csv.to_str().unwrap(),
        ],
    )
    .await;
    let printed = stdout(&o);
    assert!(
        printed.contains("next: smagrip sysid --recording"),
        "{printed}"
    );
    let runs = s.get_json("/api/v1/runs").await;
    assert_eq!(runs[0]["status"], "ended", "{runs}");
    let saved = std::fs::read_to_string(&csv).unwrap();
    let id = runs[0]["id"].as_i64().unwrap();
    assert_eq!(
        saved,
        s.get_text(&format!("/api/v1/runs/{id}/recording.csv"))
            .await,
        "the saved file is the run's recording"
    );
    let rec = smagrip::recording::Recording::read(saved.as_bytes()).unwrap();
    // One row per tick over the experiment's 420 s (a tick late on a loaded machine skips a
    // period of engine time, so a few may be missing), every step in its place.
    let period_s = 0.5;
    let expected = (experiment.duration_s() / period_s).round() as usize;
    assert!(
        rec.rows.len() <= expected && rec.rows.len() >= expected * 9 / 10,
        "{} rows of {expected}: {printed}",
        rec.rows.len()
    );
    let last = rec.rows.last().unwrap().t_s;
    assert!(
        last >= experiment.duration_s() - 10.0 * period_s,
        "last row at {last} s"
    );
    for r in &rec.rows {
        let (warm_up, cycle_s) = (120.0, (r.t_s - 120.0).rem_euclid(50.0));
        let (setpoint, duty) = match () {
            _ if r.t_s < warm_up => (Some(40.0), None),
            _ if cycle_s < 25.0 => (None, Some(60.0)),
            _ => (None, Some(0.0)),
        };
        assert_eq!(r.setpoint_c, setpoint, "row at {} s", r.t_s);
        if let Some(d) = duty {
            assert_eq!((r.duty_pct, r.fan), (d, false), "row at {} s", r.t_s);
        }
    }
    let analysis = smagrip::sysid::analyse(
        &rec,
        None,
        &smagrip::plant::PlantParams::nominal(),
        &smagrip::sysid::SysidOptions::default(),
    )
    .unwrap();
    assert!(
        analysis.report.findings.is_empty(),
        "the nominal plant has no missing physics: {:?}",
        analysis.report.findings
    );
    s.wait_status("idle after the experiment", |v| v["state"] == "idle")
        .await;
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn set_and_wait_and_the_telemetry_logger_and_errors() {
    if skipped() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(dir.path(), 50.0)).await;
    s.wait_status("first tick", |v| v["engine_time_s"].is_number())
        .await;
    let o = python(&s, &["examples/setpoint_and_wait.py", "44"]).await;
    let printed = stdout(&o);
    assert!(printed.starts_with("settled at 4"), "{printed}");
    // Settled means five samples within ±0.5 °C: the daemon agrees it is close.
    let status = s.get_json("/api/v1/status").await;
    assert_eq!(status["setpoint_c"], 44.0);
    assert!(
        (status["temp_c"].as_f64().unwrap() - 44.0).abs() < 1.5,
        "{status}"
    );

    let csv = dir.path().join("telemetry.csv");
    let o = python(
        &s,
        &[
            "examples/telemetry_to_csv.py",
            "--out",
            csv.to_str().unwrap(),
            "--seconds",
            "1",
        ],
    )
    .await;
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    // 1 s at 50× and a 0.5 s period is about 100 ticks; a loaded CI machine may deliver fewer.
    assert!(rows.len() > 10, "{} rows: {}", rows.len(), stdout(&o));
    let t: Vec<f64> = rows
        .iter()
        .map(|r| r.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!(
        t.windows(2).all(|w| w[1] > w[0]),
        "engine time increases row by row"
    );
    assert!(rows.iter().all(|r| r.split(',').nth(2) == Some("44.0")));

    // Errors reach a script as SmagripError naming the field.
    let o = python(
        &s,
        &[
            "-c",
            "from smagrip_client import Client, SmagripError\n\
             c = Client()\n\
             try:\n    c.set_setpoint(120)\nexcept SmagripError as e:\n    print(e.status, e.field)\n\
             try:\n    c.submit_grasp_job({'name': 'grape', 'crush_force': 1})\nexcept SmagripError as e:\n    print(e.status, e.field)\n\
             try:\n    c.grasp_job(999)\nexcept SmagripError as e:\n    print(e.status, e.code)\n\
             print(c.status().setpoint_c, len(c.telemetry(5)) > 0, c.runs()[0].status)\n",
        ],
    )
    .await;
    assert_eq!(
        stdout(&o),
        "422 temp_c\n422 object.crush_force\n404 not_found\n44.0 True active\n"
    );
    s.daemon.stop().await;
}

#[test]
fn every_example_says_how_to_run_it() {
    for e in std::fs::read_dir(repo().join("examples")).unwrap() {
        let path = e.unwrap().path();
        if path.extension().and_then(|x| x.to_str()) != Some("py") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let name = path.file_name().unwrap().to_str().unwrap();
        assert!(
            text.contains(&format!("python3 examples/{name}")),
            "{}: its docstring shows the command",
            Path::new(name).display()
        );
        assert!(
            std::fs::read_to_string(repo().join("tests/python_examples.rs"))
                .unwrap()
                .contains(&format!("examples/{name}\"")),
            "{name} is run by this test file"
        );
    }
}
