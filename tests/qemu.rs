//! The firmware, compiled for the Cortex-M3, in QEMU (`-M stm32vldiscovery`, an STM32F100),
//! against the real daemon over a serial line: handshake, regulation, and the MCU's own
//! dead-man once the daemon is gone (firmware/qemu: USART1 and SysTick are QEMU's, the heater,
//! fan and thermistor a simulated spring). QEMU's USART is on a socket the test bridges to a
//! pty, which the daemon opens as it would open the board's /dev/ttyUSB0.
//!
//! Needs `qemu-system-arm` (Debian's qemu-system-arm) and the image
//! `firmware/target/thumbv7m-none-eabi/release/smagrip-qemu` (`cd firmware && cargo build
//! --release --target thumbv7m-none-eabi`); `.ci/run` provides both. Set
//! `SMAGRIP_TEST_NO_QEMU=1` to skip explicitly.

mod common_server;

use prost::Message;
use smagrip::mcu::frame::Decoder;
use smagrip::mcu::{fault_flags, pb};
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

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

/// QEMU running the image with its USART1 on a TCP socket it waits on (`wait=on`: the guest
/// starts only once connected, so not a byte of the boot is lost — QEMU's own `-serial pty`
/// drops the guest's output until it notices a client, about a second late, which would eat
/// the handshake), bridged to a pty the daemon opens as it opens /dev/ttyUSB0. The bridge also
/// decodes what the firmware sends and reports every sample on the channel.
fn start_qemu(dir: &std::path::Path) -> (Qemu, PathBuf, std::sync::mpsc::Receiver<pb::Sample>) {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let child = Command::new("qemu-system-arm")
        .args(["-M", "stm32vldiscovery", "-nographic", "-monitor", "none"])
        .arg("-serial")
        .arg(format!("tcp:127.0.0.1:{port},server=on,wait=on"))
        .arg("-kernel")
        .arg(image())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("qemu-system-arm runs");
    let qemu = Qemu(child);
    let deadline = Instant::now() + Duration::from_secs(10);
    let tcp = loop {
        match std::net::TcpStream::connect(("127.0.0.1", port)) {
            Ok(t) => break t,
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => panic!("QEMU's serial socket: {e}"),
        }
    };
    let link = dir.join("ttyQEMU");
    let pty = smagrip::mcu::pty::Pty::open(&link).expect("a pty");
    // The slave stays open for the test's lifetime, so the master never reads EIO.
    std::mem::forget(pty.slave_handle().expect("the pty's slave"));
    let (tx, samples) = std::sync::mpsc::channel();
    let (mut from_qemu, mut to_qemu) = (tcp.try_clone().unwrap(), tcp);
    let (mut to_host, mut from_host) = (pty.master.try_clone().unwrap(), pty.master);
    std::thread::spawn(move || {
        let mut decoder = Decoder::new();
        let mut buf = [0u8; 512];
        while let Ok(n) = from_qemu.read(&mut buf) {
            if n == 0 {
                break;
            }
            // A full pty (nobody reading) drops bytes, as a UART would.
            let _ = to_host.write_all(&buf[..n]);
            decoder.feed(&buf[..n], |r| {
                if let Ok(p) = r
                    && let Ok(f) = pb::McuFrame::decode(p.as_slice())
                    && let Some(pb::mcu_frame::Body::Sample(s)) = f.body
                {
                    let _ = tx.send(s);
                }
            });
        }
    });
    std::thread::spawn(move || {
        let mut buf = [0u8; 512];
        loop {
            match from_host.read(&mut buf) {
                Ok(0) => std::thread::sleep(Duration::from_millis(1)),
                Ok(n) => {
                    if to_qemu.write_all(&buf[..n]).is_err() {
                        break;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_millis(1))
                }
                // EIO while no host has the slave open: wait for one.
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    });
    (qemu, link, samples)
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
    let dir = tempfile::tempdir().unwrap();
    let (_qemu, pty, samples) = start_qemu(dir.path());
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
    while samples.try_recv().is_ok() {}
    let deadline = Instant::now() + Duration::from_secs(10);
    let tripped = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match samples.recv_timeout(left) {
            Ok(s) if s.fault_flags & fault_flags::DEADMAN != 0 => break s,
            Ok(_) => {}
            Err(_) => panic!("no dead-man fault from the firmware"),
        }
    };
    assert_eq!(
        (tripped.duty_permille, tripped.fan),
        (0, true),
        "the dead-man's safe state: heater off, fan on"
    );
}
