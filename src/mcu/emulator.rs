//! The MCU emulator: firmware behaviour of `proto/README.md` on the shared
//! plant model, behind a pseudo-terminal, so the whole serial path runs
//! without the board.
//!
//! The physics is [`crate::plant::Plant`] (the same model as the simulator);
//! the sensor chain is the firmware's (ADC counts → Beta conversion, open
//! thermistor = full scale, short = 0). The dead-man timer, the firmware
//! over-temperature cutoff and the reset behaviour are implemented as the
//! specification demands. A control socket switches fault injection at run
//! time (one command per line): `drop P`, `corrupt P` (per outgoing byte),
//! `mute on|off` (stop answering), `sensor ok|open|short`, `reset`,
//! `cutoff C` (move the firmware's over-temperature cutoff to C °C),
//! `freeze on|off` (the firmware acknowledges commands but stops applying
//! them, as a hung PWM timer would).

use super::frame::{Decoder, encode_message};
use super::link::command_actuation;
use super::pty::Pty;
use super::{PROTOCOL_VERSION, capabilities, fault_flags, pb};
use crate::actions::Actuation;
use crate::plant::{Plant, PlantParams};
use prost::Message;
use rand::{Rng, SeedableRng};
use std::io::{BufRead, Read, Write};
use std::os::unix::net::UnixListener;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    pub link: PathBuf,
    pub control: Option<PathBuf>,
    pub plant: PlantParams,
    pub seed: u64,
    pub protocol_version: u32,
    pub sample_period_ms: u32,
    pub default_deadman_ms: u32,
    pub cutoff_c: f64,
    /// Simulated time runs this much faster than wall time.
    pub speed: f64,
    /// Initial spring temperature (default: ambient).
    pub start_c: Option<f64>,
    /// Speak the paper's minimal text protocol instead of framed protobuf.
    pub minimal: bool,
}

impl EmulatorConfig {
    pub fn new(link: PathBuf, plant: PlantParams) -> EmulatorConfig {
        EmulatorConfig {
            link,
            control: None,
            plant,
            seed: 1,
            protocol_version: PROTOCOL_VERSION,
            sample_period_ms: 100,
            default_deadman_ms: 1000,
            cutoff_c: 85.0,
            speed: 1.0,
            start_c: None,
            minimal: false,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SensorFault {
    None,
    Open,
    Short,
}

struct Injection {
    drop: f64,
    corrupt: f64,
    mute: bool,
    sensor: SensorFault,
    reset: bool,
    cutoff_c: Option<f64>,
    freeze: bool,
}

struct Firmware {
    plant: Plant,
    applied: Actuation,
    command_seq: u32,
    deadman: Option<(Instant, Duration)>,
    flags: u32,
    boot: Instant,
}

impl Firmware {
    fn new(cfg: &EmulatorConfig) -> Firmware {
        let mut plant = Plant::new(cfg.plant.clone(), cfg.seed);
        if let Some(t) = cfg.start_c {
            plant.set_temperature(t);
        }
        Firmware {
            plant,
            applied: Actuation::SAFE,
            command_seq: 0,
            deadman: None,
            flags: 0,
            boot: Instant::now(),
        }
    }
}

/// Run the emulator until the process is stopped.
pub fn run(cfg: EmulatorConfig) -> std::io::Result<()> {
    let mut pty = Pty::open(&cfg.link)?;
    tracing::info!(link = %cfg.link.display(), slave = %pty.slave_path.display(), "MCU emulator listening");
    let control = match &cfg.control {
        Some(path) => {
            let _ = std::fs::remove_file(path);
            let l = UnixListener::bind(path)?;
            l.set_nonblocking(true)?;
            Some(l)
        }
        None => None,
    };
    let mut control_streams = Vec::new();
    let mut inj = Injection {
        drop: 0.0,
        corrupt: 0.0,
        mute: false,
        sensor: SensorFault::None,
        reset: false,
        cutoff_c: None,
        freeze: false,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xE3);
    let mut fw = Firmware::new(&cfg);
    let mut decoder = Decoder::new();
    let mut out: Vec<u8> = Vec::new();
    let tick = Duration::from_millis(10);
    let mut last = Instant::now();
    let mut next_sample = Instant::now();
    let mut buf = [0u8; 512];
    let mut line = Vec::new();
    if !cfg.minimal {
        send(&mut out, &mcu_hello(&cfg));
    }
    loop {
        // Control commands.
        if let Some(l) = &control
            && let Ok((s, _)) = l.accept()
        {
            s.set_nonblocking(true)?;
            control_streams.push(std::io::BufReader::new(s));
        }
        for s in &mut control_streams {
            let mut line = String::new();
            while let Ok(n) = s.read_line(&mut line) {
                if n == 0 {
                    break;
                }
                apply_control(line.trim(), &mut inj);
                line.clear();
            }
        }
        if inj.reset {
            inj.reset = false;
            let temp = fw.plant.true_temp_c();
            fw = Firmware::new(&cfg);
            fw.plant.set_temperature(temp);
            decoder = Decoder::new();
            send(&mut out, &mcu_hello(&cfg));
        }

        // Incoming bytes.
        match pty.master.read(&mut buf) {
            Ok(n) if n > 0 && cfg.minimal => {
                // The paper's firmware: an action index per line, answered with the temperature.
                for &b in &buf[..n] {
                    if b != b'\n' {
                        line.push(b);
                        continue;
                    }
                    let text = String::from_utf8_lossy(&line).trim().to_owned();
                    line.clear();
                    if let Some(a) = text
                        .parse::<usize>()
                        .ok()
                        .and_then(|i| crate::actions::Action::from_index(i).ok())
                    {
                        fw.applied = a.actuation();
                    }
                    let t = crate::plant::Thermistor::new(&cfg.plant.sensor)
                        .temperature_c(fw.plant.measure().adc_counts);
                    out.extend(format!("{t:.2}\n").into_bytes());
                }
            }
            Ok(n) if n > 0 => {
                let mut frames = Vec::new();
                decoder.feed(&buf[..n], |r| frames.push(r));
                for payload in frames.into_iter().flatten() {
                    if let Ok(frame) = pb::HostFrame::decode(payload.as_slice()) {
                        let before = fw.applied;
                        handle(&cfg, cutoff_c(&cfg, &inj), &mut fw, frame, &mut out);
                        if inj.freeze {
                            fw.applied = before;
                        }
                    }
                }
            }
            _ => {}
        }

        // Physics, then the firmware's own safety.
        let now = Instant::now();
        let dt = (now - last).as_secs_f64() * cfg.speed;
        last = now;
        fw.plant.step(fw.applied, dt);
        if let Some((armed, timeout)) = fw.deadman
            && now.duration_since(armed) > timeout
            && fw.flags & fault_flags::DEADMAN == 0
        {
            fw.flags |= fault_flags::DEADMAN;
            fw.applied = Actuation::SAFE;
            send(
                &mut out,
                &fault(fw.flags, "dead-man timer expired: heater off, fan on"),
            );
        }
        let reading = fw.plant.measure();
        let full = (1u32 << cfg.plant.sensor.adc_bits) - 1;
        let adc = match inj.sensor {
            SensorFault::None => reading.adc_counts,
            SensorFault::Open => full,
            SensorFault::Short => 0,
        };
        let sensor_flags = if adc >= full {
            fault_flags::SENSOR_OPEN
        } else if adc == 0 {
            fault_flags::SENSOR_SHORT
        } else {
            0
        };
        let thermistor = crate::plant::Thermistor::new(&cfg.plant.sensor);
        let temp_c = thermistor.temperature_c(adc);
        if sensor_flags != 0 && fw.flags & sensor_flags == 0 {
            fw.flags |= sensor_flags;
            fw.applied = Actuation::SAFE;
            send(
                &mut out,
                &fault(fw.flags, "thermistor open or shorted: heater off, fan on"),
            );
        } else if sensor_flags == 0 {
            fw.flags &= !(fault_flags::SENSOR_OPEN | fault_flags::SENSOR_SHORT);
        }
        if temp_c.is_finite()
            && temp_c > cutoff_c(&cfg, &inj)
            && fw.flags & fault_flags::OVER_TEMPERATURE == 0
        {
            fw.flags |= fault_flags::OVER_TEMPERATURE;
            fw.applied = Actuation::SAFE;
            send(
                &mut out,
                &fault(fw.flags, "firmware over-temperature cutoff"),
            );
        }
        if now >= next_sample && !cfg.minimal {
            next_sample = now + Duration::from_millis(u64::from(cfg.sample_period_ms));
            let temp_centi_c = if temp_c.is_finite() {
                (temp_c * 100.0)
                    .round()
                    .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
            } else if temp_c > 0.0 {
                i32::MAX
            } else {
                i32::MIN
            };
            let sample = pb::McuFrame {
                body: Some(pb::mcu_frame::Body::Sample(pb::Sample {
                    command_seq: fw.command_seq,
                    mcu_time_ms: fw.boot.elapsed().as_millis() as u32,
                    adc_raw: adc,
                    temp_centi_c,
                    duty_permille: (fw.applied.duty_pct * 10.0).round() as u32,
                    fan: fw.applied.fan,
                    fault_flags: fw.flags,
                })),
            };
            send(&mut out, &sample);
        }

        // Outgoing bytes, through the fault injection.
        if !out.is_empty() {
            let bytes: Vec<u8> = if inj.mute {
                Vec::new()
            } else {
                let mut kept = Vec::with_capacity(out.len());
                for &b in &out {
                    if inj.drop > 0.0 && rng.random::<f64>() < inj.drop {
                        continue;
                    }
                    let flip = inj.corrupt > 0.0 && rng.random::<f64>() < inj.corrupt;
                    kept.push(if flip { b ^ 0x5A } else { b });
                }
                kept
            };
            out.clear();
            // A full pty buffer (no host reading) drops output, as a UART would.
            let _ = pty.master.write_all(&bytes);
        }
        std::thread::sleep(tick);
    }
}

fn send(out: &mut Vec<u8>, frame: &pb::McuFrame) {
    out.extend(encode_message(frame));
}

fn mcu_hello(cfg: &EmulatorConfig) -> pb::McuFrame {
    pb::McuFrame {
        body: Some(pb::mcu_frame::Body::Hello(pb::McuHello {
            protocol_version: cfg.protocol_version,
            firmware_version: format!("smagrip-emulator {}", env!("CARGO_PKG_VERSION")),
            capabilities: capabilities::DUTY_FAN | capabilities::FAN,
            adc_bits: u32::from(cfg.plant.sensor.adc_bits),
            sample_period_ms: cfg.sample_period_ms,
        })),
    }
}

fn fault(flags: u32, detail: &str) -> pb::McuFrame {
    pb::McuFrame {
        body: Some(pb::mcu_frame::Body::Fault(pb::Fault {
            fault_flags: flags,
            detail: detail.into(),
        })),
    }
}

/// The over-temperature cutoff in force (the configured one unless injected).
fn cutoff_c(cfg: &EmulatorConfig, inj: &Injection) -> f64 {
    inj.cutoff_c.unwrap_or(cfg.cutoff_c)
}

fn handle(
    cfg: &EmulatorConfig,
    cutoff_c: f64,
    fw: &mut Firmware,
    frame: pb::HostFrame,
    out: &mut Vec<u8>,
) {
    match frame.body {
        Some(pb::host_frame::Body::Hello(_)) => send(out, &mcu_hello(cfg)),
        Some(pb::host_frame::Body::Ping(p)) => send(
            out,
            &pb::McuFrame {
                body: Some(pb::mcu_frame::Body::Pong(pb::Pong { nonce: p.nonce })),
            },
        ),
        Some(pb::host_frame::Body::Command(cmd)) => {
            let Some(actuation) = command_actuation(&cmd) else {
                return; // invalid: ignored, dead-man not re-armed
            };
            let timeout = Duration::from_millis(u64::from(if cmd.deadman_ms == 0 {
                cfg.default_deadman_ms
            } else {
                cmd.deadman_ms
            }));
            fw.deadman = Some((Instant::now(), timeout));
            fw.command_seq = cmd.seq;
            fw.flags &= !fault_flags::DEADMAN;
            if fw.flags & fault_flags::OVER_TEMPERATURE != 0 {
                let cool = fw.plant.true_temp_c() < cutoff_c - 10.0;
                if cool && actuation.duty_pct == 0.0 {
                    fw.flags &= !fault_flags::OVER_TEMPERATURE;
                } else {
                    return;
                }
            }
            if fw.flags & (fault_flags::SENSOR_OPEN | fault_flags::SENSOR_SHORT) != 0 {
                return;
            }
            fw.applied = actuation;
        }
        None => {}
    }
}

fn apply_control(line: &str, inj: &mut Injection) {
    let mut words = line.split_whitespace();
    let (cmd, arg) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
    match (cmd, arg) {
        ("drop", p) => inj.drop = p.parse().unwrap_or(0.0),
        ("corrupt", p) => inj.corrupt = p.parse().unwrap_or(0.0),
        ("mute", v) => inj.mute = v == "on",
        ("sensor", "open") => inj.sensor = SensorFault::Open,
        ("sensor", "short") => inj.sensor = SensorFault::Short,
        ("sensor", _) => inj.sensor = SensorFault::None,
        ("reset", _) => inj.reset = true,
        ("cutoff", c) => inj.cutoff_c = c.parse().ok(),
        ("freeze", v) => inj.freeze = v == "on",
        _ => tracing::warn!(line, "unknown emulator control command"),
    }
    tracing::info!(line, "fault injection changed");
}
