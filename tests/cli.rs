//! The binary's subcommands, run as a user runs them.

mod common_cli;

use common_cli::smagrip;

#[test]
fn eval_json_meets_the_pid_acceptance_on_every_setpoint() {
    let out = smagrip(&["eval", "--controller", "pid", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["controller"], "pid");
    let setpoints = report["setpoints"].as_array().unwrap();
    let expected: Vec<f64> = (0..8).map(|i| 35.0 + 5.0 * i as f64).collect();
    assert_eq!(
        setpoints
            .iter()
            .map(|s| s["setpoint_c"].as_f64().unwrap())
            .collect::<Vec<_>>(),
        expected
    );
    for s in setpoints {
        for key in [
            "steady_state_error_c",
            "mae_c",
            "rms_c",
            "overshoot_c",
            "rise_time_s",
            "settling_time_s",
            "switches_per_min",
            "fan_toggles_per_min",
            "energy_j",
        ] {
            assert!(s[key].is_number(), "{key} missing in {s}");
        }
        assert!(s["steady_state_error_c"].as_f64().unwrap() <= 0.3, "{s}");
        assert!(s["overshoot_c"].as_f64().unwrap() <= 1.0, "{s}");
    }
    assert!(report["summary"]["sse_below_50_c"].is_number());
    assert!(report["summary"]["sse_50_to_70_c"].is_number());
}

#[test]
fn eval_is_deterministic_for_a_seed() {
    let a = smagrip(&["eval", "--controller", "bangbang", "--json", "--seed", "9"]);
    let b = smagrip(&["eval", "--controller", "bangbang", "--json", "--seed", "9"]);
    assert!(a.status.success());
    assert_eq!(a.stdout, b.stdout);
}

#[test]
fn a_bad_plant_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(
        &path,
        smagrip::plant::params::NOMINAL_PLANT_TOML.replace("mass_kg = 1.030e-3", "mass_kg = 0.0"),
    )
    .unwrap();
    let out = smagrip(&["eval", "--plant", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("spring.mass_kg"), "{err}");
}

#[test]
fn calibrate_recovers_h_from_a_recorded_run() {
    // Record fan-off heating at 30 % with the simulator, then calibrate from the file.
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("cal.csv");
    let mut plant = smagrip::plant::Plant::new(smagrip::plant::PlantParams::nominal(), 4);
    let act = smagrip::actions::Action::heat_level(3);
    let rows = (0..1400)
        .map(|k| {
            let r = plant.measure();
            plant.step(act.actuation(), 0.5);
            smagrip::recording::RecordingRow {
                t_s: k as f64 * 0.5,
                setpoint_c: None,
                action: Some(act),
                duty_pct: act.duty_pct(),
                fan: false,
                temp_c: r.temp_c,
                ambient_c: None,
                true_temp_c: None,
            }
        })
        .collect();
    smagrip::recording::Recording { rows }
        .write_path(&rec)
        .unwrap();
    let out_plant = dir.path().join("calibrated.toml");
    let out = smagrip(&[
        "calibrate",
        "--recording",
        rec.to_str().unwrap(),
        "--json",
        "--write-plant",
        out_plant.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cal: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let h = cal["h_natural_w_per_m2_k"].as_f64().unwrap();
    assert!((h / 20.0 - 1.0).abs() < 0.01, "h {h}");
    assert!(cal["h_forced_w_per_m2_k"].is_null());
    let written = smagrip::plant::PlantParams::load(&out_plant).unwrap();
    assert_eq!(written.convection.h_natural_w_per_m2_k, h);
}

#[test]
fn run_records_a_lockstep_session() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("run.csv");
    let out = smagrip(&[
        "run",
        "--lockstep",
        "--duration-s",
        "120",
        "--setpoint-c",
        "40",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&rec).unwrap();
    assert!(text.starts_with("t_s,setpoint_c,action,duty_pct,fan,temp_c,ambient_c,true_temp_c\n"));
    let recording = smagrip::recording::Recording::read_path(&rec).unwrap();
    assert_eq!(recording.rows.len(), 241);
}

#[test]
fn errors_say_each_cause_once_and_redirected_logs_carry_no_colour_codes() {
    let out = smagrip(&["sysid", "--recording", "/nonexistent/recording.csv"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.matches("No such file or directory").count(),
        1,
        "the cause is said once: {err}"
    );
    // A command that logs at info, with stderr captured (not a terminal).
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("r.csv");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_smagrip"))
        .args(["synth", "--minutes", "2", "--out", csv.to_str().unwrap()])
        .env("SMAGRIP_LOG", "info")
        .output()
        .unwrap();
    assert!(out.status.success());
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("synthetic recording written"), "{log}");
    assert!(
        !log.contains('\u{1b}'),
        "no ANSI escapes in a redirected log: {log:?}"
    );
}

/// `synth --candidate-forms` refuses, naming it, an effect it has no candidate form for.
#[test]
fn synth_names_an_effect_without_a_candidate_form() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("r.csv");
    let out = smagrip(&[
        "synth",
        "--effects",
        "latent_heat,sensor_lag",
        "--candidate-forms",
        "sensor_lag,latent_heat",
        "--minutes",
        "2",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--candidate-forms: latent_heat has no candidate-form version"),
        "{err}"
    );
    assert!(!csv.exists());
    let out = smagrip(&[
        "synth",
        "--effects",
        "latent_heat,sensor_lag",
        "--candidate-forms",
        "sensor_lag",
        "--minutes",
        "2",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let key: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("r.truth.json")).unwrap())
            .unwrap();
    assert_eq!(key["candidate_forms"], serde_json::json!(["sensor_lag"]));
}

/// `excite` writes the experiment a sysid report asks for; `run --schedule`
/// plays it (open-loop rows carry no setpoint) and stops when it ends;
/// `synth --schedule` drives the concealed plant with it.
#[test]
fn excite_writes_an_experiment_that_run_and_synth_play() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).display().to_string();
    // A report that calls radiation not identifiable (the shape of sysid's report.json).
    std::fs::write(
        path("report.json"),
        r#"{"verdicts": [{"effect": "radiation", "verdict": "not_identifiable"},
                          {"effect": "sensor_lag", "verdict": "found"}]}"#,
    )
    .unwrap();
    let out = smagrip(&[
        "excite",
        "--report",
        &path("report.json"),
        "--effects",
        "actuation_delay",
        "--out",
        &path("experiment.toml"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("exciting radiation, actuation_delay"),
        "{said}"
    );
    let text = std::fs::read_to_string(path("experiment.toml")).unwrap();
    assert!(text.contains("# radiation: steady states"), "{text}");
    let experiment = smagrip::experiment::Experiment::load(
        std::path::Path::new(&path("experiment.toml")),
        &smagrip::safety::SafetyConfig::default(),
    )
    .unwrap();
    let duration_s = experiment.duration_s();

    let out = smagrip(&[
        "run",
        "--lockstep",
        "--schedule",
        &path("experiment.toml"),
        "--record",
        &path("run.csv"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run =
        smagrip::recording::Recording::read_path(std::path::Path::new(&path("run.csv"))).unwrap();
    assert_eq!(run.rows.len(), (duration_s / 0.5).round() as usize);
    let open_loop = run.rows.iter().filter(|r| r.setpoint_c.is_none()).count();
    let holds: f64 = experiment
        .steps
        .iter()
        .filter(|s| s.setpoint_c.is_none())
        .map(|s| s.duration_s)
        .sum();
    assert_eq!(open_loop, (holds / 0.5).round() as usize);
    assert!(
        run.rows
            .iter()
            .any(|r| r.duty_pct == 100.0 && r.setpoint_c.is_none())
    );

    let out = smagrip(&[
        "synth",
        "--effects",
        "radiation",
        "--schedule",
        &path("experiment.toml"),
        "--out",
        &path("synth.csv"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let synth =
        smagrip::recording::Recording::read_path(std::path::Path::new(&path("synth.csv"))).unwrap();
    assert_eq!(synth.rows.len(), run.rows.len());

    // A report with nothing to excite, and a bad step: clear errors.
    std::fs::write(path("done.json"), r#"{"verdicts": []}"#).unwrap();
    let out = smagrip(&[
        "excite",
        "--report",
        &path("done.json"),
        "--out",
        &path("x.toml"),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no candidate not identifiable"));
    std::fs::write(
        path("bad.toml"),
        "[[step]]\nduty_pct = 55\nduration_s = 5\n",
    )
    .unwrap();
    let out = smagrip(&["run", "--lockstep", "--schedule", &path("bad.toml")]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("step 1") && err.contains("duty_pct"), "{err}");
}

/// An open-loop hold the plant cannot take (100 % for a minute from 45 °C on the
/// nominal plant, which would reach the supervisor's 80 °C limit and latch)
/// is capped at the experiment's ceiling: the heater goes off and the fan on
/// at 75 °C, the rows record what was applied, and the experiment plays to its
/// end; a ceiling too close to the supervisor's limit is refused, naming it.
#[test]
fn an_open_loop_hold_is_capped_at_the_ceiling_and_the_experiment_plays_on() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).display().to_string();
    let steps = "[[step]]\nsetpoint_c = 45.0\nduration_s = 60.0\n\n\
                 [[step]]\nduty_pct = 100\nduration_s = 60.0\n\n\
                 [[step]]\nsetpoint_c = 40.0\nduration_s = 60.0\n";
    std::fs::write(path("hot.toml"), steps).unwrap();
    let out = smagrip(&[
        "run",
        "--lockstep",
        "--schedule",
        &path("hot.toml"),
        "--record",
        &path("hot.csv"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run =
        smagrip::recording::Recording::read_path(std::path::Path::new(&path("hot.csv"))).unwrap();
    // A latched fault would have ended the experiment (and the run) at the hold.
    assert_eq!(run.rows.len(), 360, "all three steps played");
    let hottest = run.rows.iter().map(|r| r.temp_c).fold(f64::MIN, f64::max);
    assert!((75.0..78.0).contains(&hottest), "hottest reading {hottest}");
    let hold: Vec<_> = run
        .rows
        .iter()
        .filter(|r| (60.0..120.0).contains(&r.t_s))
        .collect();
    assert!(
        hold.iter().any(|r| r.fan && r.duty_pct == 0.0),
        "the cap is recorded"
    );
    assert!(
        hold.iter().any(|r| r.duty_pct == 100.0),
        "the hold heats below the cap"
    );
    assert!(
        run.rows
            .iter()
            .any(|r| r.t_s > 120.0 && r.setpoint_c == Some(40.0))
    );

    std::fs::write(path("ceiling.toml"), format!("ceiling_c = 79.5\n{steps}")).unwrap();
    let out = smagrip(&["run", "--lockstep", "--schedule", &path("ceiling.toml")]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("ceiling_c") && err.contains("at most 78"),
        "{err}"
    );
}

/// A `smagrip` started as a script starts a background job (`trap '' INT;
/// exec …`: SIGINT ignored until the process installs its own handler), its
/// stderr collected line by line, killed and reaped if the test fails first.
struct Background {
    child: std::process::Child,
    lines: std::sync::mpsc::Receiver<String>,
    log: Vec<String>,
    /// One bound on the whole test's liveness, not a speed figure.
    deadline: std::time::Instant,
}

impl Background {
    fn start(args: &[&str]) -> Background {
        use std::io::{BufRead, BufReader};
        let mut child = std::process::Command::new("sh")
            .arg("-c")
            .arg("trap '' INT; exec \"$0\" \"$@\"")
            .arg(env!("CARGO_BIN_EXE_smagrip"))
            .args(args)
            .env("SMAGRIP_LOG", "info")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = BufReader::new(child.stderr.take().unwrap());
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in stderr.lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        Background {
            child,
            lines,
            log: Vec::new(),
            deadline: std::time::Instant::now() + std::time::Duration::from_secs(90),
        }
    }

    fn left(&self) -> std::time::Duration {
        self.deadline
            .saturating_duration_since(std::time::Instant::now())
    }

    /// Reads its log up to the first line containing `text`, and what has come since.
    fn wait_for(&mut self, text: &str) {
        while !self.said(text) {
            match self.lines.recv_timeout(self.left()) {
                Ok(line) => self.log.push(line),
                Err(e) => panic!("never said {text:?} ({e}): {:#?}", self.log),
            }
        }
        self.log.extend(self.lines.try_iter());
    }

    fn said(&self, text: &str) -> bool {
        self.log.iter().any(|l| l.contains(text))
    }

    fn signal(&self, signal: i32) {
        // SAFETY: signalling our own child.
        unsafe {
            libc::kill(self.child.id() as i32, signal);
        }
    }

    /// Its exit status, once its stderr has been read to the end.
    fn exit(&mut self, why: &str) -> std::process::ExitStatus {
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            assert!(!self.left().is_zero(), "{why}: {:#?}", self.log);
            std::thread::sleep(std::time::Duration::from_millis(100));
        };
        // The reader ends at the process's end of its stderr.
        self.log.extend(self.lines.iter());
        status
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A stop asked for while the daemon is still starting (here in its 3 s wait
/// for an MCU that is not plugged in) stops it once it has started. Until the
/// daemon installs its handler a SIGINT to a background job is lost, and a
/// script that then `wait`s for it waits for ever.
#[test]
fn a_sigint_while_the_daemon_starts_stops_it_once_it_has_started() {
    let dir = tempfile::tempdir().unwrap();
    let mut daemon = Background::start(&[
        "serve",
        // Any free port: the test never connects.
        "--listen",
        "127.0.0.1:0",
        "--data-dir",
        dir.path().to_str().unwrap(),
        "--serial-port",
        "/nonexistent/ttyMCU",
    ]);
    // The model is loaded once the handlers are in place, before the MCU's probe.
    daemon.wait_for("DQN inference backend ready");
    assert!(
        !daemon.said("smagrip serving"),
        "signalled while starting: {:#?}",
        daemon.log
    );
    daemon.signal(libc::SIGINT);
    let status = daemon.exit("the SIGINT sent while starting was lost");
    assert!(status.success(), "{status}: {:#?}", daemon.log);
    assert!(
        daemon.said("smagrip serving") && daemon.said("shutting down: heater off, fan on"),
        "{:#?}",
        daemon.log
    );
}

/// `smagrip run` without a duration runs until it is told to stop: SIGTERM (a
/// supervisor's stop) and SIGINT (Ctrl-C, or a script's `kill -INT` to its
/// background job) both end it cleanly, its recording written to the last
/// tick. Before, SIGTERM killed it outright (that half fails on the old code
/// every time) and SIGINT was only caught once it was running. The SIGINT goes
/// as soon as the model is loaded, which may be just before the loop starts
/// or just after: set-up is milliseconds here, so which is a race, and either
/// way the run must stop.
#[test]
fn run_stops_cleanly_on_sigterm_and_on_a_sigint_during_set_up() {
    let dir = tempfile::tempdir().unwrap();
    for (signal, when) in [
        (libc::SIGTERM, "control loop running"),
        (libc::SIGINT, "DQN inference backend ready"),
    ] {
        let rec = dir.path().join(format!("run-{signal}.csv"));
        let mut run =
            Background::start(&["run", "--speed", "20", "--record", rec.to_str().unwrap()]);
        run.wait_for(when);
        run.signal(signal);
        let status = run.exit(&format!("signal {signal} after {when:?} did not stop it"));
        assert!(
            status.success(),
            "signal {signal}: {status}: {:#?}",
            run.log
        );
        assert!(
            run.said("interrupted; stopping the loop") && run.said("run recorded to"),
            "{:#?}",
            run.log
        );
        // The file is complete: every row the loop ran is in it (none if the
        // stop came before its first tick: then the header alone).
        let rows = run
            .log
            .iter()
            .find(|l| l.contains("run recorded to"))
            .and_then(|l| l.split("rows=").nth(1))
            .and_then(|r| r.split_whitespace().next())
            .and_then(|n| n.parse::<usize>().ok())
            .unwrap_or_else(|| panic!("no row count: {:#?}", run.log));
        let text = std::fs::read_to_string(&rec).unwrap();
        assert_eq!(text.lines().count(), rows + 1, "signal {signal}: {text}");
        if rows > 0 {
            let recording = smagrip::recording::Recording::read_path(&rec).unwrap();
            assert_eq!(recording.rows.len(), rows, "signal {signal}");
        }
    }
}

/// `serve --check-config` says whether the daemon would start, and with what;
/// `--listen` takes host names.
#[test]
fn serve_check_config_prints_the_effective_configuration_or_the_reason() {
    let out = smagrip(&[
        "serve",
        "--check-config",
        "--listen",
        "localhost:8099",
        "--token",
        "s3cret",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let toml = String::from_utf8_lossy(&out.stdout);
    assert!(toml.contains("listen = \"127.0.0.1:8099\""), "{toml}");
    assert!(
        toml.contains("token = \"(set)\"") && !toml.contains("s3cret"),
        "{toml}"
    );
    assert!(toml.contains("[safety]"), "{toml}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("configuration OK"));

    let open = smagrip(&["serve", "--check-config", "--listen", "0.0.0.0:8099"]);
    assert!(!open.status.success());
    assert!(String::from_utf8_lossy(&open.stderr).contains("without an API token"));

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[spring]\nmass_kg = -1\n").unwrap();
    let out = smagrip(&["serve", "--check-config", "--plant", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.toml"));

    let out = smagrip(&["serve", "--check-config", "--listen", "8080"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("HOST:PORT"));
}

/// docs/api-reference.md and docs/config.md are generated from the code; a change to an
/// endpoint, a setting, a default, a flag or a doc comment must regenerate them.
#[test]
fn committed_reference_pages_match_the_code() {
    for (what, page) in [
        ("api", "docs/api-reference.md"),
        ("config", "docs/config.md"),
    ] {
        let out = smagrip(&["reference", what]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let committed =
            std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(page))
                .unwrap();
        assert!(
            String::from_utf8_lossy(&out.stdout) == committed,
            "{page} is stale: regenerate it with `cargo run --release -- reference {what} > {page}`"
        );
    }
    // Every ServeConfig field is in the page, with its default.
    let page = String::from_utf8_lossy(&smagrip(&["reference", "config"]).stdout).into_owned();
    let defaults = serde_json::to_value(smagrip::server::ServeConfig::default()).unwrap();
    for (key, value) in defaults.as_object().unwrap() {
        if value.is_object() {
            for sub in value.as_object().unwrap().keys() {
                assert!(page.contains(&format!("`{sub}`")), "{key}.{sub} missing");
            }
        } else {
            assert!(page.contains(&format!("| `{key}` |")), "{key} missing");
        }
    }
    assert!(page.contains("| `max_temp_c` | number | `80.0` |"));
    assert!(
        page.contains(
            "| `listen` | string | `\"127.0.0.1:8080\"` | `SMAGRIP_LISTEN` | `--listen` |"
        )
    );
}
