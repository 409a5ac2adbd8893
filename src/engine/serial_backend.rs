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
//!
//! What the MCU says counts: its fault frames and rising fault flags, and a
//! restart while connected (its sample clock going backwards), reach the
//! supervisor as [`DeviceReport`]s; every
//! sample carries the actuation the MCU applies, which the supervisor checks
//! against the command. Faults can only be cleared while the link is up with
//! a fresh, valid sample and no MCU fault flag ([`Backend::clear_blocker`]).
//!
//! Both wire protocols run through one exchange loop (`exchange`); a
//! `Dialect` says how bytes become readings and actuations become bytes.
//!
//! One link serves every spring: [`SerialLink`] owns the port, and each spring
//! drives its own [`SerialChannel`] (protocol v2: the MCU's channel count is
//! in its hello, every command, sample and fault names its channel). A v1
//! board has one channel; a board with fewer channels than the springs
//! configured is refused with [`LinkError::Channels`].

use super::backend::{Backend, BackendError, BackendKind, DeviceReport, Sample};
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
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
    utoipa::ToSchema,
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
    /// The MCU channel of each spring, in spring order (default: one spring on channel 0).
    pub channels: Vec<u32>,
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
            channels: vec![0],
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
    /// Heater/fan/thermistor channels (1 for a v1 board).
    pub channels: u32,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkError {
    #[error(
        "MCU at {path} speaks protocol version {mcu}, this host speaks {host}: update the firmware or smagrip"
    )]
    VersionMismatch { path: String, mcu: u32, host: u32 },
    #[error(
        "MCU at {path} speaks protocol v{mcu_version} with {mcu_channels} channel(s), but the configuration drives {} spring(s) on channel(s) {}: {}",
        wanted.len(),
        wanted.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(", "),
        if *mcu_version < 2 { "a v1 board has one channel; flash firmware that speaks protocol v2 with enough channels, or configure one spring" } else { "use a board with more channels or fewer springs" }
    )]
    Channels {
        path: String,
        mcu_version: u32,
        mcu_channels: u32,
        wanted: Vec<u32>,
    },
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
    /// What the MCU applies (framed protocol only).
    applied: Option<Actuation>,
    /// The MCU's fault flags in force.
    flags: u32,
}

/// Reports kept for the control loop at most (it drains them every tick).
const MAX_PENDING_REPORTS: usize = 16;

/// State shared by the control loop and the I/O task; per-spring slots in spring order.
#[derive(Debug)]
pub struct LinkShared {
    /// The MCU channel of each slot.
    channels: Vec<u32>,
    latest: Mutex<Vec<Option<Reading>>>,
    connected: AtomicBool,
    status: Mutex<String>,
    hello: Mutex<Option<Result<McuInfo, LinkError>>>,
    reports: Mutex<Vec<Vec<DeviceReport>>>,
    pub counters: SerialCounters,
}

impl LinkShared {
    fn new(channels: Vec<u32>) -> LinkShared {
        let n = channels.len();
        LinkShared {
            channels,
            latest: Mutex::new(vec![None; n]),
            connected: AtomicBool::new(false),
            status: Mutex::new("connecting".into()),
            hello: Mutex::new(None),
            reports: Mutex::new(vec![Vec::new(); n]),
            counters: SerialCounters::default(),
        }
    }

    /// The slot (spring) of an MCU channel, if one is configured on it.
    fn slot(&self, channel: u32) -> Option<usize> {
        self.channels.iter().position(|&c| c == channel)
    }

    /// A report for one spring's slot, or (`None`) for every spring (a restart of the MCU).
    fn report(&self, slot: Option<usize>, r: DeviceReport) {
        tracing::warn!(?slot, "MCU: {r:?}");
        let mut q = self.reports.lock().unwrap_or_else(|p| p.into_inner());
        for (i, q) in q.iter_mut().enumerate() {
            if slot.is_none_or(|s| s == i) && q.len() < MAX_PENDING_REPORTS {
                q.push(r.clone());
            }
        }
    }

    fn set_latest(&self, slot: usize, r: Reading) {
        if let Some(l) = self
            .latest
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get_mut(slot)
        {
            *l = Some(r);
        }
    }

    fn clear_latest(&self) {
        for l in self
            .latest
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .iter_mut()
        {
            *l = None;
        }
    }

    fn latest(&self, slot: usize) -> Option<Reading> {
        self.latest
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(slot)
            .copied()
            .flatten()
    }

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

/// The link: the I/O task and what the springs' channels share. Dropping
/// every channel closes the `desired` channel: the I/O task writes the last
/// actuations it was given (the safe state, when the engine stops) and ends;
/// nothing is aborted.
pub struct SerialLink {
    shared: Arc<LinkShared>,
    desired: Arc<watch::Sender<Vec<Actuation>>>,
    stale_after: Duration,
}

impl SerialLink {
    /// Start the I/O task on `runtime`.
    pub fn start(cfg: SerialConfig, runtime: &tokio::runtime::Handle) -> SerialLink {
        let shared = Arc::new(LinkShared::new(cfg.channels.clone()));
        let (desired, rx) = watch::channel(vec![Actuation::SAFE; cfg.channels.len()]);
        let stale_after = cfg.sample_timeout;
        runtime.spawn(io_task(cfg, shared.clone(), rx));
        SerialLink {
            shared,
            desired: Arc::new(desired),
            stale_after,
        }
    }

    pub fn shared(&self) -> Arc<LinkShared> {
        self.shared.clone()
    }

    /// A backend per configured spring, in spring order.
    pub fn into_channels(self) -> Vec<SerialChannel> {
        (0..self.shared.channels.len())
            .map(|slot| SerialChannel {
                shared: self.shared.clone(),
                desired: self.desired.clone(),
                slot,
                stale_after: self.stale_after,
            })
            .collect()
    }

    /// Wait for the first handshake: the MCU's identity, a version or channel mismatch, or nothing in `timeout`.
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

    /// Wait until every spring has a first sample (start-up), at most `timeout`.
    pub async fn wait_for_sample(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if (0..self.shared.channels.len()).all(|slot| self.shared.latest(slot).is_some()) {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        false
    }
}

/// One spring's end of the link: its channel's latest sample and its command.
pub struct SerialChannel {
    shared: Arc<LinkShared>,
    desired: Arc<watch::Sender<Vec<Actuation>>>,
    slot: usize,
    stale_after: Duration,
}

impl Backend for SerialChannel {
    fn kind(&self) -> BackendKind {
        BackendKind::Serial
    }

    fn poll(&mut self, _t_s: f64) -> Result<Option<Sample>, BackendError> {
        if !self.shared.connected() {
            return Err(BackendError::Disconnected(self.shared.status()));
        }
        Ok(self.shared.latest(self.slot).map(|r| Sample {
            temp_c: r.temp_c,
            adc_counts: Some(r.adc),
            age_s: r.at.elapsed().as_secs_f64(),
            applied: r.applied,
        }))
    }

    fn actuate(&mut self, actuation: Actuation) -> Result<(), BackendError> {
        let slot = self.slot;
        // Wakes the I/O task only when this channel's command changed.
        self.desired
            .send_if_modified(|all| match all.get_mut(slot) {
                Some(a) if *a != actuation => {
                    *a = actuation;
                    true
                }
                _ => false,
            });
        Ok(())
    }

    fn device_reports(&mut self) -> Vec<DeviceReport> {
        self.shared
            .reports
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get_mut(self.slot)
            .map(std::mem::take)
            .unwrap_or_default()
    }

    fn clear_blocker(&self) -> Option<String> {
        if !self.shared.connected() {
            return Some(format!("the MCU link is down ({})", self.shared.status()));
        }
        let Some(r) = self.shared.latest(self.slot) else {
            return Some(format!(
                "no sample from the MCU's channel {} since it connected",
                self.shared.channels[self.slot]
            ));
        };
        let age = r.at.elapsed();
        if age > self.stale_after {
            return Some(format!(
                "the MCU's latest sample is {:.1} s old",
                age.as_secs_f64()
            ));
        }
        if !r.temp_c.is_finite() {
            return Some("the thermistor reading is invalid (open or shorted)".into());
        }
        if r.flags != 0 {
            return Some(format!("the MCU still reports {}", describe_flags(r.flags)));
        }
        None
    }
}

/// `fault_flags` as words.
pub fn describe_flags(flags: u32) -> String {
    let names = [
        (fault_flags::DEADMAN, "its dead-man timer expired"),
        (fault_flags::OVER_TEMPERATURE, "its over-temperature cutoff"),
        (fault_flags::SENSOR_OPEN, "thermistor open"),
        (fault_flags::SENSOR_SHORT, "thermistor shorted"),
    ];
    let mut words: Vec<String> = names
        .iter()
        .filter(|(bit, _)| flags & bit != 0)
        .map(|(_, n)| (*n).to_owned())
        .collect();
    let known = names.iter().fold(0, |acc, (bit, _)| acc | bit);
    if flags & !known != 0 {
        words.push(format!("unknown flags {:#x}", flags & !known));
    }
    words.join(", ")
}

async fn io_task(
    cfg: SerialConfig,
    shared: Arc<LinkShared>,
    mut desired: watch::Receiver<Vec<Actuation>>,
) {
    let path = cfg.path.display().to_string();
    let mut backoff = Duration::from_millis(100);
    let mut first = true;
    loop {
        // The control loop is gone (the engine stopped): nothing left to drive.
        if desired.has_changed().is_err() {
            return;
        }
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
        // What the line held before this open (a board's boot hello and samples buffered by the
        // adapter or a pty) belongs to no connection of ours: the handshake starts on fresh bytes.
        if let Err(e) = tokio_serial::SerialPort::clear(&port, tokio_serial::ClearBuffer::Input) {
            tracing::debug!("could not flush {path}'s input: {e}");
        }
        if !first {
            shared.counters.reconnects.fetch_add(1, Ordering::Relaxed);
        }
        first = false;
        let end = match cfg.protocol {
            SerialProtocol::Framed => {
                match handshake(&shared, &mut port, &path, &cfg.channels).await {
                    Ok(decoder) => {
                        let mut d = Framed::new(decoder, cfg.channels.len());
                        exchange(&cfg, &shared, &mut port, &mut desired, &mut d).await
                    }
                    Err(reason) => LinkEnd::Failed(reason),
                }
            }
            SerialProtocol::Minimal => {
                *shared.hello.lock().unwrap_or_else(|p| p.into_inner()) = Some(Ok(McuInfo {
                    protocol_version: 0,
                    firmware_version: "minimal text protocol".into(),
                    channels: 1,
                }));
                shared.connected.store(true, Ordering::Relaxed);
                shared.set_status("connected (minimal protocol)".into());
                let mut d = Minimal::default();
                exchange(&cfg, &shared, &mut port, &mut desired, &mut d).await
            }
        };
        shared.connected.store(false, Ordering::Relaxed);
        shared.clear_latest();
        match end {
            LinkEnd::BackendDropped => {
                shared.set_status("stopped".into());
                return;
            }
            LinkEnd::Failed(reason) => {
                tracing::warn!(path, "MCU link down: {reason}");
                shared.set_status(reason);
            }
        }
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(Duration::from_secs(2));
    }
}

/// Why one connection ended.
enum LinkEnd {
    /// The control loop dropped the backend; the last actuation was written.
    BackendDropped,
    Failed(String),
}

/// Framed protocol: Hello every 300 ms until McuHello, at most 1 s; then the
/// version and channel check. Returns the decoder (which may hold the start of
/// the next frame) or why it failed.
async fn handshake(
    shared: &LinkShared,
    port: &mut tokio_serial::SerialStream,
    path: &str,
    wanted: &[u32],
) -> Result<Decoder, String> {
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 512];
    let deadline = Instant::now() + Duration::from_secs(1);
    let info = 'hello: loop {
        if Instant::now() >= deadline {
            shared.counters.timeouts.fetch_add(1, Ordering::Relaxed);
            return Err(format!("no McuHello from {path}"));
        }
        if port
            .write_all(&encode_message(&link::hello(PROTOCOL_VERSION)))
            .await
            .is_err()
        {
            return Err("write failed during the handshake".into());
        }
        let wait_until = Instant::now() + Duration::from_millis(300);
        while Instant::now() < wait_until {
            let n = match tokio::time::timeout(wait_until - Instant::now(), port.read(&mut buf))
                .await
            {
                Ok(Ok(0)) | Ok(Err(_)) => return Err("device closed during the handshake".into()),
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
    let refuse = |e: LinkError| {
        *shared.hello.lock().unwrap_or_else(|p| p.into_inner()) = Some(Err(e.clone()));
        Err(e.to_string())
    };
    // The host speaks v1 (one channel, no channel fields) and v2.
    let channels = match info.protocol_version {
        1 => 1,
        PROTOCOL_VERSION => info.channels.max(1),
        mcu => {
            return refuse(LinkError::VersionMismatch {
                path: path.into(),
                mcu,
                host: PROTOCOL_VERSION,
            });
        }
    };
    if wanted.iter().any(|&c| c >= channels) {
        return refuse(LinkError::Channels {
            path: path.into(),
            mcu_version: info.protocol_version,
            mcu_channels: channels,
            wanted: wanted.to_vec(),
        });
    }
    tracing::info!(
        path,
        firmware = info.firmware_version,
        protocol = info.protocol_version,
        channels,
        "MCU connected"
    );
    *shared.hello.lock().unwrap_or_else(|p| p.into_inner()) = Some(Ok(McuInfo {
        protocol_version: info.protocol_version,
        firmware_version: info.firmware_version,
        channels,
    }));
    shared.connected.store(true, Ordering::Relaxed);
    shared.set_status("connected".into());
    Ok(decoder)
}

/// How one wire protocol reads and writes; the loop around it is [`exchange`].
trait Dialect {
    /// Bytes from the MCU; returns whether a sample arrived.
    fn receive(&mut self, bytes: &[u8], shared: &LinkShared) -> bool;
    /// The bytes that command each channel's actuation (`channels[i]` gets `actuations[i]`).
    fn command(&mut self, channels: &[u32], actuations: &[Actuation], deadman_ms: u32) -> Vec<u8>;
    /// What the MCU's samples are called, for the silence error.
    const SAMPLE: &'static str;
}

/// Exchange until the link fails or the backend is dropped: write a command
/// whenever the actuation changes and at least every `keepalive`, read
/// whatever arrives, give up after `sample_timeout` without a sample.
async fn exchange<D: Dialect>(
    cfg: &SerialConfig,
    shared: &LinkShared,
    port: &mut tokio_serial::SerialStream,
    desired: &mut watch::Receiver<Vec<Actuation>>,
    dialect: &mut D,
) -> LinkEnd {
    let mut keepalive = tokio::time::interval(cfg.keepalive);
    let mut last_sample = Instant::now();
    let mut buf = [0u8; 512];
    loop {
        let mut send = false;
        let mut closing = false;
        tokio::select! {
            // A new actuation, or the keepalive that re-arms the MCU's dead-man.
            changed = desired.changed() => {
                // Closed: the engine dropped the backend; write its last word (the safe state) first.
                closing = changed.is_err();
                send = true;
            }
            _ = keepalive.tick() => {
                if last_sample.elapsed() > cfg.sample_timeout {
                    shared.counters.timeouts.fetch_add(1, Ordering::Relaxed);
                    return LinkEnd::Failed(format!("no {} for {:.1} s", D::SAMPLE, last_sample.elapsed().as_secs_f64()));
                }
                send = true;
            }
            read = port.read(&mut buf) => {
                let n = match read {
                    Ok(0) => return LinkEnd::Failed("device closed".into()),
                    Ok(n) => n,
                    Err(e) => return LinkEnd::Failed(format!("read failed: {e}")),
                };
                if dialect.receive(&buf[..n], shared) {
                    last_sample = Instant::now();
                }
            }
        }
        if send {
            let a = desired.borrow_and_update().clone();
            let bytes = dialect.command(&cfg.channels, &a, cfg.deadman_ms);
            let written = port.write_all(&bytes).await.and(port.flush().await);
            if closing {
                return LinkEnd::BackendDropped;
            }
            if written.is_err() {
                return LinkEnd::Failed("write failed".into());
            }
        }
    }
}

/// proto/mcu.proto over COBS + CRC-16 frames.
struct Framed {
    decoder: Decoder,
    seq: u32,
    last_mcu_time_ms: Option<u32>,
    /// Each slot's fault flags in its last sample.
    last_flags: Vec<u32>,
}

impl Framed {
    fn new(decoder: Decoder, slots: usize) -> Framed {
        Framed {
            decoder,
            seq: 0,
            last_mcu_time_ms: None,
            last_flags: vec![0; slots],
        }
    }
}

impl Dialect for Framed {
    const SAMPLE: &'static str = "sample";

    fn receive(&mut self, bytes: &[u8], shared: &LinkShared) -> bool {
        let mut frames = Vec::new();
        self.decoder.feed(bytes, |r| frames.push(r));
        let mut sampled = false;
        for f in frames {
            match decode(shared, f).and_then(|m| m.body) {
                Some(pb::mcu_frame::Body::Sample(s)) => {
                    sampled = true;
                    let now = Instant::now();
                    // A channel no spring is configured on (a board with spare channels).
                    let Some(slot) = shared.slot(s.channel) else {
                        continue;
                    };
                    // The MCU's clock only wraps after 49 days: going back otherwise is a
                    // restart — the one sign of it. A hello on a live link is not: the host
                    // repeats its hello until answered, so answers can arrive late or twice,
                    // and an adapter may still hold the boot hello from before the port opened.
                    if let Some(prev) = self.last_mcu_time_ms
                        && s.mcu_time_ms < prev
                        && !(prev > u32::MAX - 60_000 && s.mcu_time_ms < 60_000)
                    {
                        shared.report(
                            None,
                            DeviceReport::Reset(format!(
                                "the MCU restarted: its clock went from {prev} ms back to {} ms",
                                s.mcu_time_ms
                            )),
                        );
                    }
                    self.last_mcu_time_ms = Some(s.mcu_time_ms);
                    let rising = s.fault_flags & !self.last_flags[slot];
                    // Sensor flags read as an invalid temperature (the supervisor's own fault).
                    let own = rising & (fault_flags::DEADMAN | fault_flags::OVER_TEMPERATURE);
                    if own != 0 {
                        shared.report(Some(slot), DeviceReport::Fault(describe_flags(own)));
                    }
                    self.last_flags[slot] = s.fault_flags;
                    let sensor = fault_flags::SENSOR_OPEN | fault_flags::SENSOR_SHORT;
                    let temp_c = if s.fault_flags & sensor != 0 {
                        f64::NAN
                    } else {
                        f64::from(s.temp_centi_c) / 100.0
                    };
                    shared.set_latest(
                        slot,
                        Reading {
                            temp_c,
                            adc: s.adc_raw,
                            at: now,
                            applied: Some(Actuation {
                                duty_pct: f64::from(s.duty_permille) / 10.0,
                                fan: s.fan,
                            }),
                            flags: s.fault_flags,
                        },
                    );
                }
                Some(pb::mcu_frame::Body::Fault(f)) => {
                    let Some(slot) = shared.slot(f.channel) else {
                        continue;
                    };
                    let flags = describe_flags(f.fault_flags);
                    shared.report(
                        Some(slot),
                        DeviceReport::Fault(if f.detail.is_empty() {
                            flags
                        } else {
                            format!("{} ({flags})", f.detail)
                        }),
                    );
                }
                // A late or repeated answer to our own hello, or a stale boot hello; a real
                // restart shows in the next sample's clock.
                _ => {}
            }
        }
        sampled
    }

    fn command(&mut self, channels: &[u32], actuations: &[Actuation], deadman_ms: u32) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(16 * channels.len());
        for (&channel, &a) in channels.iter().zip(actuations) {
            self.seq = self.seq.wrapping_add(1);
            bytes.extend(encode_message(&link::command(
                self.seq, channel, a, deadman_ms,
            )));
        }
        bytes
    }
}

/// The paper's line protocol: one action index per line out, one temperature per line back.
#[derive(Default)]
struct Minimal {
    line: Vec<u8>,
}

impl Dialect for Minimal {
    const SAMPLE: &'static str = "temperature line";

    fn receive(&mut self, bytes: &[u8], shared: &LinkShared) -> bool {
        let mut sampled = false;
        for &b in bytes {
            if b != b'\n' {
                if self.line.len() < 64 {
                    self.line.push(b);
                }
                continue;
            }
            let text = String::from_utf8_lossy(&self.line).trim().to_owned();
            self.line.clear();
            match text.parse::<f64>() {
                Ok(temp_c) => {
                    shared.counters.frames_ok.fetch_add(1, Ordering::Relaxed);
                    sampled = true;
                    shared.set_latest(
                        0,
                        Reading {
                            temp_c,
                            adc: 0,
                            at: Instant::now(),
                            applied: None,
                            flags: 0,
                        },
                    );
                }
                Err(_) => {
                    shared
                        .counters
                        .decode_errors
                        .fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        sampled
    }

    /// One spring only (the configuration refuses more with this protocol).
    fn command(
        &mut self,
        _channels: &[u32],
        actuations: &[Actuation],
        _deadman_ms: u32,
    ) -> Vec<u8> {
        actuations
            .first()
            .map(|&a| minimal_line(a).into_bytes())
            .unwrap_or_default()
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
