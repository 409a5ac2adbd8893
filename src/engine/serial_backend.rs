//! The real MCU over USB-CDC serial (tokio-serial), speaking `proto/mcu.proto`.
//!
//! An I/O task on the main runtime owns the port: it opens it (retrying with
//! exponential backoff, 0.1 s → 2 s, while the device is absent), performs
//! the handshake and version check, then reads frames into a shared "latest
//! sample" slot and writes a `Command` whenever the actuation changes and at
//! least every 250 ms (re-arming the MCU's 1 s dead-man timer). The control
//! loop only ever reads the slot and replaces the desired actuation — both
//! non-blocking. While the link is down `poll` reports the backend
//! disconnected, the supervisor latches a fault and the loop commands the
//! safe state (which the MCU's dead-man enforces anyway once commands stop).

use super::backend::{Backend, BackendError, BackendKind, Sample};
use crate::actions::Actuation;
use crate::mcu::frame::{Decoder, FrameError, encode_message};
use crate::mcu::{PROTOCOL_VERSION, fault_flags, link, pb};
use prost::Message;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::watch;

/// Which wire protocol the MCU speaks.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum SerialProtocol {
    /// proto/mcu.proto over COBS + CRC-16 frames (default).
    Framed,
    /// The paper's text lines: the host sends the action index, the MCU answers
    /// with the temperature. No CRC, dead-man or faults: the host's supervisor
    /// is the only safety layer.
    Minimal,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SerialConfig {
    pub path: PathBuf,
    pub baud: u32,
    pub protocol: SerialProtocol,
    /// Dead-man timeout the MCU is asked to enforce.
    pub deadman_ms: u32,
    /// Longest interval between commands.
    pub keepalive: Duration,
    /// No sample for this long: the link is considered dead and reopened.
    pub sample_timeout: Duration,
}

impl SerialConfig {
    pub fn new(path: PathBuf) -> SerialConfig {
        SerialConfig {
            path,
            baud: 115_200,
            protocol: SerialProtocol::Framed,
            deadman_ms: 1000,
            keepalive: Duration::from_millis(250),
            sample_timeout: Duration::from_secs(1),
        }
    }
}

/// Link counters, exported as metrics.
#[derive(Debug, Default)]
pub struct SerialCounters {
    pub frames_ok: AtomicU64,
    pub crc_errors: AtomicU64,
    pub cobs_errors: AtomicU64,
    pub oversized: AtomicU64,
    pub decode_errors: AtomicU64,
    pub timeouts: AtomicU64,
    pub reconnects: AtomicU64,
}

/// What the MCU said in its hello.
#[derive(Debug, Clone, PartialEq)]
pub struct McuInfo {
    pub protocol_version: u32,
    pub firmware_version: String,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkError {
    #[error(
        "MCU at {path} speaks protocol version {mcu}, this host speaks {host}: update the firmware or smagrip"
    )]
    VersionMismatch { path: String, mcu: u32, host: u32 },
    #[error("no MCU answered at {path} within {waited_s} s ({status})")]
    NoAnswer {
        path: String,
        waited_s: f64,
        status: String,
    },
}

#[derive(Debug, Clone, Copy)]
struct Reading {
    temp_c: f64,
    adc: u32,
    at: Instant,
}

/// State shared by the control loop and the I/O task.
#[derive(Debug, Default)]
pub struct LinkShared {
    latest: Mutex<Option<Reading>>,
    connected: AtomicBool,
    status: Mutex<String>,
    hello: Mutex<Option<Result<McuInfo, LinkError>>>,
    pub counters: SerialCounters,
}

impl LinkShared {
    pub fn connected(&self) -> bool {
        self.connected.load(Ordering::Relaxed)
    }

    fn set_status(&self, s: String) {
        *self.status.lock().unwrap_or_else(|p| p.into_inner()) = s;
    }

    fn status(&self) -> String {
        self.status
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

pub struct SerialBackend {
    shared: Arc<LinkShared>,
    desired: watch::Sender<Actuation>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for SerialBackend {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl SerialBackend {
    /// Start the I/O task on `runtime`.
    pub fn start(cfg: SerialConfig, runtime: &tokio::runtime::Handle) -> SerialBackend {
        let shared = Arc::new(LinkShared::default());
        shared.set_status("connecting".into());
        let (desired, rx) = watch::channel(Actuation::SAFE);
        let task = runtime.spawn(io_task(cfg, shared.clone(), rx));
        SerialBackend {
            shared,
            desired,
            task,
        }
    }

    pub fn shared(&self) -> Arc<LinkShared> {
        self.shared.clone()
    }

    /// Wait for the first handshake: the MCU's identity, a version mismatch, or nothing in `timeout`.
    pub async fn wait_for_hello(
        &self,
        path: &str,
        timeout: Duration,
    ) -> Result<McuInfo, LinkError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(r) = self
                .shared
                .hello
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .clone()
            {
                return r;
            }
            if Instant::now() >= deadline {
                return Err(LinkError::NoAnswer {
                    path: path.into(),
                    waited_s: timeout.as_secs_f64(),
                    status: self.shared.status(),
                });
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

impl SerialBackend {
    /// Wait until a first sample has arrived (start-up), at most `timeout`.
    pub async fn wait_for_sample(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if self
                .shared
                .latest
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .is_some()
            {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        false
    }
}

impl Backend for SerialBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::Serial
    }

    fn poll(&mut self, _t_s: f64) -> Result<Option<Sample>, BackendError> {
        if !self.shared.connected() {
            return Err(BackendError::Disconnected(self.shared.status()));
        }
        let latest = *self.shared.latest.lock().unwrap_or_else(|p| p.into_inner());
        Ok(latest.map(|r| Sample {
            temp_c: r.temp_c,
            adc_counts: Some(r.adc),
            age_s: r.at.elapsed().as_secs_f64(),
        }))
    }

    fn actuate(&mut self, actuation: Actuation) -> Result<(), BackendError> {
        self.desired.send_replace(actuation);
        Ok(())
    }
}

async fn io_task(
    cfg: SerialConfig,
    shared: Arc<LinkShared>,
    mut desired: watch::Receiver<Actuation>,
) {
    let path = cfg.path.display().to_string();
    let mut backoff = Duration::from_millis(100);
    let mut first = true;
    loop {
        let port = tokio_serial::SerialStream::open(&tokio_serial::new(path.clone(), cfg.baud));
        let mut port = match port {
            Ok(p) => p,
            Err(e) => {
                shared.set_status(format!("cannot open {path}: {e}"));
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(2));
                continue;
            }
        };
        if !first {
            shared.counters.reconnects.fetch_add(1, Ordering::Relaxed);
        }
        first = false;
        let reason = match cfg.protocol {
            SerialProtocol::Framed => run_link(&cfg, &shared, &mut port, &mut desired, &path).await,
            SerialProtocol::Minimal => run_minimal(&cfg, &shared, &mut port, &mut desired).await,
        };
        shared.connected.store(false, Ordering::Relaxed);
        *shared.latest.lock().unwrap_or_else(|p| p.into_inner()) = None;
        tracing::warn!(path, "MCU link down: {reason}");
        shared.set_status(reason);
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(Duration::from_secs(2));
    }
}

/// One connection: handshake, then exchange until the link fails; returns why.
async fn run_link(
    cfg: &SerialConfig,
    shared: &LinkShared,
    port: &mut tokio_serial::SerialStream,
    desired: &mut watch::Receiver<Actuation>,
    path: &str,
) -> String {
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 512];
    // Handshake: Hello every 300 ms until McuHello, at most 1 s.
    let deadline = Instant::now() + Duration::from_secs(1);
    let info = 'hello: loop {
        if Instant::now() >= deadline {
            shared.counters.timeouts.fetch_add(1, Ordering::Relaxed);
            return format!("no McuHello from {path}");
        }
        if port
            .write_all(&encode_message(&link::hello(PROTOCOL_VERSION)))
            .await
            .is_err()
        {
            return "write failed during the handshake".into();
        }
        let wait_until = Instant::now() + Duration::from_millis(300);
        while Instant::now() < wait_until {
            let n = match tokio::time::timeout(wait_until - Instant::now(), port.read(&mut buf))
                .await
            {
                Ok(Ok(0)) | Ok(Err(_)) => return "device closed during the handshake".into(),
                Ok(Ok(n)) => n,
                Err(_) => break,
            };
            let mut frames = Vec::new();
            decoder.feed(&buf[..n], |r| frames.push(r));
            for f in frames {
                if let Some(pb::mcu_frame::Body::Hello(h)) = decode(shared, f).and_then(|m| m.body)
                {
                    break 'hello h;
                }
            }
        }
    };
    if info.protocol_version != PROTOCOL_VERSION {
        let e = LinkError::VersionMismatch {
            path: path.into(),
            mcu: info.protocol_version,
            host: PROTOCOL_VERSION,
        };
        *shared.hello.lock().unwrap_or_else(|p| p.into_inner()) = Some(Err(e.clone()));
        return e.to_string();
    }
    tracing::info!(path, firmware = info.firmware_version, "MCU connected");
    *shared.hello.lock().unwrap_or_else(|p| p.into_inner()) = Some(Ok(McuInfo {
        protocol_version: info.protocol_version,
        firmware_version: info.firmware_version,
    }));
    shared.connected.store(true, Ordering::Relaxed);
    shared.set_status("connected".into());

    let mut seq: u32 = 0;
    let mut keepalive = tokio::time::interval(cfg.keepalive);
    let mut last_sample = Instant::now();
    loop {
        let mut send = false;
        tokio::select! {
            // A new actuation, or the keepalive that re-arms the MCU's dead-man.
            changed = desired.changed() => {
                if changed.is_err() {
                    return "backend dropped".into();
                }
                send = true;
            }
            _ = keepalive.tick() => {
                if last_sample.elapsed() > cfg.sample_timeout {
                    shared.counters.timeouts.fetch_add(1, Ordering::Relaxed);
                    return format!("no sample for {:.1} s", last_sample.elapsed().as_secs_f64());
                }
                send = true;
            }
            read = port.read(&mut buf) => {
                let n = match read {
                    Ok(0) => return "device closed".into(),
                    Ok(n) => n,
                    Err(e) => return format!("read failed: {e}"),
                };
                let mut frames = Vec::new();
                decoder.feed(&buf[..n], |r| frames.push(r));
                for f in frames {
                    match decode(shared, f).and_then(|m| m.body) {
                        Some(pb::mcu_frame::Body::Sample(s)) => {
                            last_sample = Instant::now();
                            let sensor = fault_flags::SENSOR_OPEN | fault_flags::SENSOR_SHORT;
                            let temp_c = if s.fault_flags & sensor != 0 { f64::NAN } else { f64::from(s.temp_centi_c) / 100.0 };
                            *shared.latest.lock().unwrap_or_else(|p| p.into_inner()) = Some(Reading { temp_c, adc: s.adc_raw, at: last_sample });
                        }
                        Some(pb::mcu_frame::Body::Fault(f)) => tracing::warn!(flags = f.fault_flags, "MCU fault: {}", f.detail),
                        Some(pb::mcu_frame::Body::Hello(_)) => tracing::info!(path, "MCU hello (after a reset, or a repeated handshake answer)"),
                        _ => {}
                    }
                }
            }
        }
        if send {
            seq = seq.wrapping_add(1);
            let a = *desired.borrow_and_update();
            if port
                .write_all(&encode_message(&link::command(seq, a, cfg.deadman_ms)))
                .await
                .is_err()
            {
                return "write failed".into();
            }
        }
    }
}

/// The paper's line protocol: one action index per line out, one temperature per line back.
async fn run_minimal(
    cfg: &SerialConfig,
    shared: &LinkShared,
    port: &mut tokio_serial::SerialStream,
    desired: &mut watch::Receiver<Actuation>,
) -> String {
    *shared.hello.lock().unwrap_or_else(|p| p.into_inner()) = Some(Ok(McuInfo {
        protocol_version: 0,
        firmware_version: "minimal text protocol".into(),
    }));
    shared.connected.store(true, Ordering::Relaxed);
    shared.set_status("connected (minimal protocol)".into());
    let mut keepalive = tokio::time::interval(cfg.keepalive);
    let mut last_sample = Instant::now();
    let mut line = Vec::new();
    let mut buf = [0u8; 256];
    loop {
        let mut send = false;
        tokio::select! {
            changed = desired.changed() => {
                if changed.is_err() {
                    return "backend dropped".into();
                }
                send = true;
            }
            _ = keepalive.tick() => {
                if last_sample.elapsed() > cfg.sample_timeout {
                    shared.counters.timeouts.fetch_add(1, Ordering::Relaxed);
                    return format!("no temperature line for {:.1} s", last_sample.elapsed().as_secs_f64());
                }
                send = true;
            }
            read = port.read(&mut buf) => {
                let n = match read {
                    Ok(0) => return "device closed".into(),
                    Ok(n) => n,
                    Err(e) => return format!("read failed: {e}"),
                };
                for &b in &buf[..n] {
                    if b != b'\n' {
                        if line.len() < 64 {
                            line.push(b);
                        }
                        continue;
                    }
                    let text = String::from_utf8_lossy(&line).trim().to_owned();
                    line.clear();
                    match text.parse::<f64>() {
                        Ok(temp_c) => {
                            shared.counters.frames_ok.fetch_add(1, Ordering::Relaxed);
                            last_sample = Instant::now();
                            *shared.latest.lock().unwrap_or_else(|p| p.into_inner()) = Some(Reading { temp_c, adc: 0, at: last_sample });
                        }
                        Err(_) => {
                            shared.counters.decode_errors.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }
        }
        if send {
            let a = *desired.borrow_and_update();
            if port.write_all(minimal_line(a).as_bytes()).await.is_err() {
                return "write failed".into();
            }
        }
    }
}

/// The action line for an actuation; actuations outside the 12 actions are
/// sent as the nearest heating action (the minimal protocol has no duty + fan).
fn minimal_line(a: Actuation) -> String {
    let action = crate::actions::Action::from_actuation(a)
        .unwrap_or_else(|| crate::actions::Action::heat_nearest(a.duty_pct));
    format!("{}\n", action.index())
}

fn decode(shared: &LinkShared, frame: Result<Vec<u8>, FrameError>) -> Option<pb::McuFrame> {
    let c = &shared.counters;
    match frame {
        Ok(payload) => match pb::McuFrame::decode(payload.as_slice()) {
            Ok(m) => {
                c.frames_ok.fetch_add(1, Ordering::Relaxed);
                Some(m)
            }
            Err(_) => {
                c.decode_errors.fetch_add(1, Ordering::Relaxed);
                None
            }
        },
        Err(FrameError::Crc) => {
            c.crc_errors.fetch_add(1, Ordering::Relaxed);
            None
        }
        Err(FrameError::Oversized) => {
            c.oversized.fetch_add(1, Ordering::Relaxed);
            None
        }
        Err(FrameError::Cobs) | Err(FrameError::TooShort) => {
            c.cobs_errors.fetch_add(1, Ordering::Relaxed);
            None
        }
    }
}
