//! The hardware path without hardware: `smagrip serve --backend serial` against
//! `smagrip mcu-emulator` on a real pseudo-terminal.

mod common_emulator;
mod common_server;

use common_emulator::Emulator;

use prost::Message;
use smagrip::mcu::frame::{Decoder, encode_message};
use smagrip::mcu::{fault_flags, link, pb};
use std::path::Path;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

fn serial_config(dir: &Path, port: &Path) -> smagrip::server::ServeConfig {
    let mut c = common_server::config(&dir.join("data"), 1.0);
    c.backend = smagrip::server::BackendChoice::Serial;
    c.serial_port = Some(port.to_path_buf());
    c.grasp_verdicts = smagrip::server::VerdictChoice::Observer;
    // These tests are about the link; they wait (in real time) for the spring to reach
    // 35 °C. The paper DQN aiming at the setpoint itself gets there in ≈ 4 s; the default
    // reference path to a new setpoint takes about a minute and a half (docs/controllers.md).
    c.model = Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/dqn-paper.onnx"));
    c.controllers.dqn.reference_time_s = 0.0;
    c
}

/// An emulated MCU, the daemon on it, a setpoint, and the status `until` says so.
async fn on_the_link(
    setpoint_c: f64,
    what: &str,
    until: impl Fn(&serde_json::Value) -> bool,
) -> (tempfile::TempDir, Emulator, common_server::TestServer) {
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &[]);
    let s = common_server::start(serial_config(dir.path(), &emu.link)).await;
    s.set_setpoint(setpoint_c).await;
    s.wait_status(what, until).await;
    (dir, emu, s)
}

/// … at 45 °C with the heater on.
async fn heating_at_45_c() -> (tempfile::TempDir, Emulator, common_server::TestServer) {
    on_the_link(45.0, "heating", |v| {
        v["duty_pct"].as_f64().is_some_and(|d| d > 0.0)
    })
    .await
}

/// … regulating at 40 °C.
async fn regulating_at_40_c() -> (tempfile::TempDir, Emulator, common_server::TestServer) {
    on_the_link(40.0, "regulating", |v| v["state"] == "regulating").await
}

/// `POST /api/v1/faults/clear`, retried (bounded) while the link is not yet
/// healthy (409: connected, but no fresh sample yet); asserts it succeeds.
async fn clear_when_healthy(s: &common_server::TestServer) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let r = s.post_json("/api/v1/faults/clear", None).await;
        if r.0 == 200 {
            return r.1;
        }
        assert_eq!(r.0, 409, "{}", r.1);
        assert!(Instant::now() < deadline, "clear still refused: {}", r.1);
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn metric(s: &common_server::TestServer, name: &str) -> f64 {
    s.metric(name).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn regulates_over_the_pty_and_resynchronises_after_corruption() {
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &[]);
    let s = common_server::start(serial_config(dir.path(), &emu.link)).await;
    let st = s.get_json("/api/v1/status").await;
    assert_eq!(st["backend"], "serial");
    s.set_setpoint(35.0).await;
    s.wait_status("35 °C over the serial link", |v| {
        v["state"] == "regulating" && v["temp_c"].as_f64().is_some_and(|t| (t - 35.0).abs() < 0.7)
    })
    .await;

    let ok_before = metric(&s, "smagrip_serial_frames_total{result=\"ok\"}").await;
    emu.control("corrupt 0.004");
    emu.control("drop 0.004");
    tokio::time::sleep(Duration::from_secs(3)).await;
    emu.control("corrupt 0");
    emu.control("drop 0");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let crc = metric(&s, "smagrip_serial_frames_total{result=\"crc_error\"}").await;
    let cobs = metric(&s, "smagrip_serial_frames_total{result=\"cobs_error\"}").await;
    let ok_after = metric(&s, "smagrip_serial_frames_total{result=\"ok\"}").await;
    assert!(
        crc + cobs > 0.0,
        "corruption was counted (crc {crc}, cobs {cobs})"
    );
    assert!(
        ok_after > ok_before + 20.0,
        "good frames kept flowing ({ok_before} → {ok_after})"
    );
    assert_eq!(metric(&s, "smagrip_serial_connected").await, 1.0);
    let st = s.get_json("/api/v1/status").await;
    assert_eq!(
        st["state"], "regulating",
        "lost frames cost samples, not the link: {st}"
    );
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reconnects_after_the_mcu_vanishes_holding_the_safe_state_meanwhile() {
    let (dir, mut emu, s) = regulating_at_40_c().await;

    emu.kill(); // the USB cable is pulled
    let st = s
        .wait_status("a fault while the MCU is gone", |v| v["state"] == "fault")
        .await;
    assert_eq!(st["action"], 11, "safe state: heater off, fan on: {st}");
    let kinds: Vec<&str> = st["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| f["kind"].as_str())
        .collect();
    assert!(
        kinds.contains(&"backend") || kinds.contains(&"stale_sample"),
        "{st}"
    );

    let _emu = Emulator::start(dir.path(), &[]); // plugged back in
    let deadline = Instant::now() + Duration::from_secs(15);
    while metric(&s, "smagrip_serial_connected").await != 1.0 {
        assert!(Instant::now() < deadline, "the daemon did not reconnect");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(metric(&s, "smagrip_serial_reconnects_total").await >= 1.0);
    // Still latched after the reconnect; cleared once a fresh sample has arrived.
    assert_eq!(s.get_json("/api/v1/status").await["state"], "fault");
    clear_when_healthy(&s).await;
    s.wait_status("regulating again", |v| v["state"] == "regulating")
        .await;
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_open_thermistor_faults_and_the_heater_goes_off() {
    sensor_fault_turns_the_heater_off("open").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_shorted_thermistor_faults_and_the_heater_goes_off() {
    sensor_fault_turns_the_heater_off("short").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_mcu_that_stops_answering_is_a_fault() {
    let (_dir, emu, s) = regulating_at_40_c().await;
    emu.control("mute on");
    let st = s
        .wait_status("a fault once samples stop", |v| v["state"] == "fault")
        .await;
    assert_eq!(st["action"], 11, "{st}");
    s.daemon.stop().await;
}

async fn sensor_fault_turns_the_heater_off(kind: &str) {
    let (_dir, emu, s) = heating_at_45_c().await;
    emu.control(&format!("sensor {kind}"));
    let st = s
        .wait_status("sensor fault", |v| v["state"] == "fault")
        .await;
    let kinds: Vec<&str> = st["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| f["kind"].as_str())
        .collect();
    assert!(kinds.contains(&"sensor_invalid"), "{st}");
    assert_eq!(st["duty_pct"], 0.0);
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_protocol_version_mismatch_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--protocol-version", "3"]);
    smagrip::dqn::inference::init_runtime(&smagrip::dqn::inference::BackendRequest::Tract).unwrap();
    let cfg = serial_config(dir.path(), &emu.link);
    let factory = smagrip::controllers::ControllerFactory::new(cfg.controllers, None);
    let err = match smagrip::server::Daemon::start(cfg, factory).await {
        Ok(_) => panic!("a version mismatch must refuse to start"),
        Err(e) => e.to_string(),
    };
    assert!(
        err.contains("protocol version 3") && err.contains("speaks 2"),
        "{err}"
    );
}

#[tokio::test]
async fn the_dead_man_turns_the_heater_off_when_the_host_goes_quiet() {
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &[]);
    let mut port =
        tokio_serial::SerialStream::open(&tokio_serial::new(emu.link.to_str().unwrap(), 115_200))
            .unwrap();
    port.write_all(&encode_message(&link::hello(1)))
        .await
        .unwrap();
    let heat = smagrip::actions::Action::FULL_HEAT.actuation();
    port.write_all(&encode_message(&link::command(1, 0, heat, 300)))
        .await
        .unwrap();
    let sent = Instant::now();
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 512];
    let (mut heated, mut tripped_after) = (false, None);
    while tripped_after.is_none() && sent.elapsed() < Duration::from_secs(5) {
        let n = tokio::time::timeout(Duration::from_secs(2), port.read(&mut buf))
            .await
            .unwrap()
            .unwrap();
        let mut frames = Vec::new();
        decoder.feed(&buf[..n], |r| frames.push(r));
        for f in frames.into_iter().flatten() {
            if let Some(pb::mcu_frame::Body::Sample(s)) =
                pb::McuFrame::decode(f.as_slice()).unwrap().body
            {
                if s.duty_permille == 1000 && s.command_seq == 1 {
                    heated = true;
                }
                if heated && s.fault_flags & fault_flags::DEADMAN != 0 {
                    assert_eq!((s.duty_permille, s.fan), (0, true), "dead-man safe state");
                    tripped_after = Some(sent.elapsed());
                }
            }
        }
    }
    assert!(heated, "the command was applied");
    let after = tripped_after.expect("the dead-man tripped");
    assert!(
        after >= Duration::from_millis(300),
        "not before its timeout ({after:?})"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_papers_minimal_text_protocol_still_regulates() {
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--minimal"]);
    let mut cfg = serial_config(dir.path(), &emu.link);
    cfg.serial_protocol = smagrip::engine::serial_backend::SerialProtocol::Minimal;
    let s = common_server::start(cfg).await;
    s.set_setpoint(35.0).await;
    s.wait_status("35 °C over the minimal protocol", |v| {
        v["state"] == "regulating" && v["temp_c"].as_f64().is_some_and(|t| (t - 35.0).abs() < 0.7)
    })
    .await;
    s.daemon.stop().await;
}

fn fault_of(st: &serde_json::Value, kind: &str) -> Option<String> {
    st["faults"]
        .as_array()?
        .iter()
        .find(|f| f["kind"] == kind)
        .and_then(|f| f["detail"].as_str().map(str::to_owned))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mcus_own_cutoff_is_a_fault_with_its_reason_not_a_runaway_guess() {
    let (_dir, emu, s) = heating_at_45_c().await;
    // The firmware's over-temperature cutoff trips below the host's limit.
    emu.control("cutoff 28");
    let st = s
        .wait_status("the MCU's fault", |v| fault_of(v, "mcu_fault").is_some())
        .await;
    let detail = fault_of(&st, "mcu_fault").unwrap();
    assert!(detail.contains("over-temperature cutoff"), "{st}");
    assert_eq!(st["action"], 11, "safe state: {st}");
    assert!(fault_of(&st, "heater_runaway").is_none(), "{st}");
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_mcu_restart_latches_and_holds_across_reconnects_until_a_clear_while_the_link_is_up() {
    let (_dir, emu, s) = regulating_at_40_c().await;
    emu.control("reset");
    let st = s
        .wait_status("the restart is a fault", |v| {
            fault_of(v, "mcu_reset").is_some()
        })
        .await;
    assert_eq!(st["action"], 11, "{st}");

    // The link goes down: a clear now is refused, not banked for the reconnect.
    emu.control("mute on");
    let deadline = Instant::now() + Duration::from_secs(10);
    while metric(&s, "smagrip_serial_connected").await != 0.0 {
        assert!(Instant::now() < deadline, "the link did not go down");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let (status, body) = s.post_json("/api/v1/faults/clear", None).await;
    assert_eq!(status, 409, "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("link is down"),
        "{body}"
    );

    // Back within a second: still latched, heater off, until a clear with the link up.
    emu.control("mute off");
    let deadline = Instant::now() + Duration::from_secs(15);
    while metric(&s, "smagrip_serial_connected").await != 1.0 {
        assert!(Instant::now() < deadline, "the daemon did not reconnect");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_secs(1)).await;
    let st = s.get_json("/api/v1/status").await;
    assert_eq!(
        (st["state"].as_str(), st["action"].as_u64()),
        (Some("fault"), Some(11)),
        "{st}"
    );
    clear_when_healthy(&s).await;
    s.wait_status("regulating again", |v| v["state"] == "regulating")
        .await;
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_mcu_that_stops_applying_commands_is_an_actuation_mismatch() {
    let (_dir, emu, s) = heating_at_45_c().await;
    // The firmware keeps acknowledging commands but its PWM no longer follows them.
    emu.control("freeze on");
    s.set_setpoint(30.0).await;
    let st = s
        .wait_status("a mismatch", |v| {
            fault_of(v, "actuation_mismatch").is_some()
        })
        .await;
    let detail = fault_of(&st, "actuation_mismatch").unwrap();
    assert!(detail.contains("the MCU applies"), "{detail}");
    s.daemon.stop().await;
}

/// Two springs on one MCU link (protocol v2), each on its channel.
fn two_spring_config(dir: &Path, port: &Path) -> smagrip::server::ServeConfig {
    let mut c = serial_config(dir, port);
    c.controller = smagrip::control::ControllerKind::Pid;
    common_server::with_springs(c, &["left", "right"])
}

/// Wait (at most 60 s: this is real time) until the status satisfies `pred`.
async fn wait_real_time(
    s: &common_server::TestServer,
    what: &str,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let st = s.get_json("/api/v1/status").await;
        if pred(&st) {
            return st;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {st}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn spring_of<'a>(status: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    status["springs"]
        .as_array()
        .and_then(|s| s.iter().find(|s| s["name"] == name))
        .unwrap_or_else(|| panic!("no spring {name}: {status}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_springs_on_one_link_regulate_apart_and_a_sensor_fault_on_one_makes_both_safe() {
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--channels", "2"]);
    let s = common_server::start(two_spring_config(dir.path(), &emu.link)).await;
    for (name, t) in [("left", 32.0), ("right", 36.0)] {
        let (code, body) = s
            .send_json(
                reqwest::Method::PUT,
                &format!("/api/v1/springs/{name}/setpoint"),
                Some(serde_json::json!({ "temp_c": t })),
            )
            .await;
        assert_eq!(code, 200, "{body}");
    }
    let near = |v: &serde_json::Value, name: &str, t: f64| {
        spring_of(v, name)["temp_c"]
            .as_f64()
            .is_some_and(|x| (x - t).abs() < 1.0)
    };
    wait_real_time(&s, "each channel at its own setpoint", |v| {
        near(v, "left", 32.0) && near(v, "right", 36.0)
    })
    .await;
    // The all-springs setpoint moves both.
    s.set_setpoint(34.0).await;
    wait_real_time(&s, "both at 34 °C", |v| {
        near(v, "left", 34.0) && near(v, "right", 34.0)
    })
    .await;

    // The right spring's thermistor comes off: both springs go safe, the fault names it.
    emu.control("sensor open 1");
    let st = s
        .wait_status("both safe", |v| {
            ["left", "right"]
                .iter()
                .all(|n| spring_of(v, n)["state"] == "fault" && spring_of(v, n)["duty_pct"] == 0.0)
        })
        .await;
    let faults = st["faults"].as_array().unwrap();
    let right_own = faults
        .iter()
        .find(|f| f["spring"] == "right" && f["kind"] != "other_spring")
        .unwrap_or_else(|| panic!("right's own fault: {st}"));
    assert!(
        ["sensor_invalid", "mcu_fault"].contains(&right_own["kind"].as_str().unwrap()),
        "{right_own}"
    );
    let passed = faults
        .iter()
        .find(|f| f["spring"] == "left")
        .unwrap_or_else(|| panic!("left holds a fault too: {st}"));
    assert_eq!(passed["kind"], "other_spring");
    assert!(
        passed["detail"].as_str().unwrap().contains("spring right"),
        "{passed}"
    );
    // The MCU applies the safe state on both channels (what it reports counts).
    tokio::time::sleep(Duration::from_millis(400)).await;
    for n in ["left", "right"] {
        let sp = &s.get_json(&format!("/api/v1/springs/{n}")).await;
        assert_eq!(
            (sp["duty_pct"].as_f64(), sp["fan"].as_bool()),
            (Some(0.0), Some(true)),
            "{sp}"
        );
    }
    // Clearing is refused while right's thermistor is open, and taken once it is back.
    let (code, body) = s.post_json("/api/v1/faults/clear", None).await;
    assert_eq!(code, 409, "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("spring right"),
        "{body}"
    );
    emu.control("sensor ok 1");
    clear_when_healthy(&s).await;
    wait_real_time(&s, "both regulating again", |v| {
        ["left", "right"]
            .iter()
            .all(|n| spring_of(v, n)["state"] == "regulating")
    })
    .await;
    s.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_v1_board_or_too_few_channels_for_two_springs_is_refused_by_name() {
    for (extra, says) in [
        (
            &["--protocol-version", "1"][..],
            "speaks protocol v1 with 1 channel",
        ),
        (&["--channels", "1"][..], "v2 with 1 channel"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let emu = Emulator::start(dir.path(), extra);
        smagrip::dqn::inference::init_runtime(&smagrip::dqn::inference::BackendRequest::Tract)
            .unwrap();
        let cfg = two_spring_config(dir.path(), &emu.link);
        let factory = smagrip::controllers::ControllerFactory::new(cfg.controllers, None);
        let err = match smagrip::server::Daemon::start(cfg, factory).await {
            Ok(_) => panic!("{extra:?}: two springs on too few channels must refuse to start"),
            Err(e) => e.to_string(),
        };
        assert!(
            err.contains(says) && err.contains("2 spring(s) on channel(s) 0, 1"),
            "{err}"
        );
    }
    // A v1 board still drives a one-spring configuration.
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--protocol-version", "1"]);
    let s = common_server::start(serial_config(dir.path(), &emu.link)).await;
    s.set_setpoint(33.0).await;
    s.wait_status("regulating on a v1 board", |v| {
        v["state"] == "regulating" && v["temp_c"].as_f64().is_some_and(|t| (t - 33.0).abs() < 1.0)
    })
    .await;
    s.daemon.stop().await;
}
