//! The firmware, compiled for the Cortex-M3, in QEMU (`-M stm32vldiscovery`, an STM32F100),
//! against the real daemon over `-serial pty`: handshake, regulation, and the MCU's own
//! dead-man once the daemon is gone (firmware/qemu: USART1 and SysTick are QEMU's, the heater,
//! fan and thermistor a simulated spring).
//!
//! Needs `qemu-system-arm` (Debian's qemu-system-arm) and the image
//! `firmware/target/thumbv7m-none-eabi/release/smagrip-qemu` (`cd firmware && cargo build
//! --release --target thumbv7m-none-eabi`); `.ci/run` provides both. Set
//! `SMAGRIP_TEST_NO_QEMU=1` to skip explicitly.

mod common_server;

use prost::Message;
use smagrip::mcu::frame::Decoder;
use smagrip::mcu::{fault_flags, pb};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tokio::io::AsyncReadExt;

fn image() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("firmware/target/thumbv7m-none-eabi/release/smagrip-qemu")
}

struct Qemu(Child);

impl Drop for Qemu {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// QEMU running the image; the pty its USART1 is on.
fn start_qemu() -> (Qemu, PathBuf) {
    let mut child = Command::new("qemu-system-arm")
        .args(["-M", "stm32vldiscovery", "-nographic", "-monitor", "none"])
        .args(["-serial", "pty", "-kernel"])
        .arg(image())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("qemu-system-arm runs");
    // "char device redirected to /dev/pts/N (label serial0)", on stderr or stdout by version.
    let (tx, rx) = std::sync::mpsc::channel();
    for pipe in [
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn std::io::Read + Send>),
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn std::io::Read + Send>),
    ]
    .into_iter()
    .flatten()
    {
        let tx = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                if let Some(i) = line.find("/dev/pts/") {
                    let path: String = line[i..]
                        .chars()
                        .take_while(|c| !c.is_whitespace())
                        .collect();
                    let _ = tx.send(PathBuf::from(path));
                }
            }
        });
    }
    let pty = rx
        .recv_timeout(Duration::from_secs(10))
        .expect("QEMU names its pty");
    (Qemu(child), pty)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_firmware_in_qemu_handshakes_regulates_and_trips_its_dead_man() {
    if std::env::var_os("SMAGRIP_TEST_NO_QEMU").is_some() {
        eprintln!("SMAGRIP_TEST_NO_QEMU is set: the QEMU smoke test is skipped");
        return;
    }
    assert!(
        Command::new("qemu-system-arm")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success()),
        "qemu-system-arm is missing: apt-get install qemu-system-arm (bash .ci/run does), or SMAGRIP_TEST_NO_QEMU=1"
    );
    assert!(
        image().exists(),
        "{} is missing: cd firmware && cargo build --release --target thumbv7m-none-eabi",
        image().display()
    );
    let (_qemu, pty) = start_qemu();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = common_server::config(&dir.path().join("data"), 1.0);
    cfg.backend = smagrip::server::BackendChoice::Serial;
    cfg.serial_port = Some(pty.clone());
    cfg.grasp_verdicts = smagrip::server::VerdictChoice::Observer;
    cfg.controller = smagrip::control::ControllerKind::Pid;
    let s = common_server::start(cfg).await;

    // Handshake: the daemon talks to the firmware and reads its simulated spring.
    let status = s
        .wait_status("the firmware's samples", |v| {
            v["temp_c"]
                .as_f64()
                .is_some_and(|t| (20.0..30.0).contains(&t))
        })
        .await;
    assert_eq!(status["backend"], "serial");
    assert_eq!(status["faults"], serde_json::json!([]), "{status}");

    // Regulation: the firmware applies the daemon's commands, the spring follows.
    s.set_setpoint(32.0).await;
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let st = s.get_json("/api/v1/status").await;
        let t = st["temp_c"].as_f64().unwrap_or(f64::NAN);
        if (t - 32.0).abs() < 0.5 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "never reached 32 °C through the firmware: {st}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let metrics = s.metrics_text().await;
    assert!(
        metrics.contains("smagrip_serial_frames_total{result=\"ok\"}"),
        "{metrics}"
    );
    assert!(
        common_server::metric_in(
            &metrics,
            "smagrip_serial_frames_total{result=\"crc_error\"}"
        ) == 0.0
    );

    // The daemon goes away: no more commands. The firmware's dead-man (1 s) must trip by itself.
    s.daemon.stop().await;
    let mut port =
        tokio_serial::SerialStream::open(&tokio_serial::new(pty.to_string_lossy(), 115_200))
            .expect("reopen the pty");
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 256];
    let deadline = Instant::now() + Duration::from_secs(10);
    let tripped = loop {
        assert!(
            Instant::now() < deadline,
            "no dead-man fault from the firmware"
        );
        let n = match tokio::time::timeout(Duration::from_millis(500), port.read(&mut buf)).await {
            Ok(Ok(n)) => n,
            _ => continue,
        };
        let mut samples = Vec::new();
        decoder.feed(&buf[..n], |r| {
            if let Ok(p) = r
                && let Ok(f) = pb::McuFrame::decode(p.as_slice())
                && let Some(pb::mcu_frame::Body::Sample(s)) = f.body
            {
                samples.push(s);
            }
        });
        if let Some(s) = samples
            .into_iter()
            .find(|s| s.fault_flags & fault_flags::DEADMAN != 0)
        {
            break s;
        }
    };
    assert_eq!(
        (tripped.duty_permille, tripped.fan),
        (0, true),
        "the dead-man's safe state: heater off, fan on"
    );
}
