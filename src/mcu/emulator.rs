//! The MCU emulator: **the firmware's own core** (`firmware/core`, the code the
//! board runs) on a host board — the shared plant model behind a
//! pseudo-terminal — so every serial test exercises the firmware's logic.
//!
//! The physics is [`crate::plant::Plant`] (the same model as the simulator):
//! the board's outputs drive it, its ADC reads the plant's thermistor chain.
//! With several channels (protocol v2) each channel is a spring of its own
//! plant file, stepped together through [`CoupledPlants`] (so a plant file's
//! `[coupling]` warms the neighbouring chamber).
//! The dead-man timer, the over-temperature cutoff, the thermistor faults and
//! the sample timing are the firmware's ([`smagrip_mcu_core::firmware`]); a
//! reset boots it afresh. A control socket switches fault injection at run
//! time (one command per line): `drop P`, `corrupt P` (per outgoing byte),
//! `mute on|off` (stop answering), `sensor ok|open|short [CHANNEL]` (default
//! channel 0), `reset`,
//! `cutoff C` (move the firmware's over-temperature cutoff to C °C),
//! `freeze on|off` (the firmware acknowledges commands but stops applying
//! them, as a hung PWM timer would).

use super::PROTOCOL_VERSION;
use super::pty::Pty;
use crate::actions::Actuation;
use crate::plant::{CoupledPlants, Plant, PlantParams};
use rand::{Rng, SeedableRng};
use smagrip_mcu_core::firmware::{self, Board, Firmware};
use std::io::{BufRead, Read, Write};
use std::os::unix::net::UnixListener;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    pub link: PathBuf,
    pub control: Option<PathBuf>,
    /// One plant per channel (protocol v2; v1 and the minimal protocol drive the first).
    pub plants: Vec<PlantParams>,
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
    /// One channel with this plant.
    pub fn new(link: PathBuf, plant: PlantParams) -> EmulatorConfig {
        EmulatorConfig {
            link,
            control: None,
            plants: vec![plant],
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
    /// Per channel.
    sensor: Vec<SensorFault>,
    reset: bool,
    cutoff_c: Option<f64>,
    freeze: bool,
}

/// The host board: the plant, the injected faults on its sensor and its line,
/// the bytes waiting for the pty.
struct HostBoard {
    plants: CoupledPlants,
    /// What each channel's heater and fan do (what a frozen PWM timer keeps doing).
    outputs: Vec<(u16, bool)>,
    boot: Instant,
    inj: Injection,
    full_scale: u32,
    out: Vec<u8>,
}

impl Board for HostBoard {
    fn now_ms(&self) -> u32 {
        self.boot.elapsed().as_millis() as u32
    }

    fn apply(&mut self, channel: usize, duty_permille: u16, fan: bool) {
        if !self.inj.freeze
            && let Some(o) = self.outputs.get_mut(channel)
        {
            *o = (duty_permille, fan);
        }
    }

    fn applied(&self, channel: usize) -> (u16, bool) {
        self.outputs.get(channel).copied().unwrap_or(firmware::SAFE)
    }

    fn read_adc(&mut self, channel: usize) -> u32 {
        match self
            .inj
            .sensor
            .get(channel)
            .copied()
            .unwrap_or(SensorFault::None)
        {
            SensorFault::None => self
                .plants
                .plant_mut(channel)
                .map_or(self.full_scale, |p| p.measure().adc_counts),
            SensorFault::Open => self.full_scale,
            SensorFault::Short => 0,
        }
    }

    fn write(&mut self, bytes: &[u8]) {
        self.out.extend_from_slice(bytes);
    }
}

impl HostBoard {
    fn actuations(&self) -> Vec<Actuation> {
        self.outputs
            .iter()
            .map(|&(duty, fan)| Actuation {
                duty_pct: f64::from(duty) / 10.0,
                fan,
            })
            .collect()
    }
}

/// The channels this configuration emulates: one plant each (v1 and the minimal protocol: one).
fn channel_count(cfg: &EmulatorConfig) -> usize {
    if cfg.minimal || cfg.protocol_version < 2 {
        1
    } else {
        cfg.plants.len().max(1)
    }
}

fn firmware_config(cfg: &EmulatorConfig) -> firmware::Config {
    // Every channel's thermistor chain is the first plant file's (one board, one part list).
    let sensor = &cfg.plants[0].sensor;
    firmware::Config {
        protocol_version: cfg.protocol_version,
        firmware_version: format!("smagrip-emulator {}", env!("CARGO_PKG_VERSION")),
        sample_period_ms: cfg.sample_period_ms,
        default_deadman_ms: cfg.default_deadman_ms,
        cutoff_c: cfg.cutoff_c,
        thermistor: crate::plant::Thermistor::from(sensor),
        adc_bits: u32::from(sensor.adc_bits),
        channels: channel_count(cfg) as u32,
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
    let channels = channel_count(&cfg);
    let plants = cfg.plants[..channels]
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut plant = Plant::new(p.clone(), cfg.seed.wrapping_add(i as u64));
            if let Some(t) = cfg.start_c {
                plant.set_temperature(t);
            }
            plant
        })
        .collect();
    let mut board = HostBoard {
        plants: CoupledPlants::new(plants),
        outputs: vec![firmware::SAFE; channels],
        boot: Instant::now(),
        inj: Injection {
            drop: 0.0,
            corrupt: 0.0,
            mute: false,
            sensor: vec![SensorFault::None; channels],
            reset: false,
            cutoff_c: None,
            freeze: false,
        },
        full_scale: (1u32 << cfg.plants[0].sensor.adc_bits) - 1,
        out: Vec::new(),
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xE3);
    // The paper's minimal text firmware has no framing and none of the safety.
    let mut fw = (!cfg.minimal).then(|| Firmware::boot(firmware_config(&cfg), &mut board));
    let tick = Duration::from_millis(10);
    let mut last = Instant::now();
    let mut buf = [0u8; 512];
    let mut line = Vec::new();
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
                apply_control(line.trim(), &mut board.inj);
                line.clear();
            }
        }
        if let Some(fw) = fw.as_mut() {
            fw.set_cutoff_c(board.inj.cutoff_c.unwrap_or(cfg.cutoff_c));
        }
        if board.inj.reset && !cfg.minimal {
            // A reset: the clock restarts, the firmware boots afresh (safe, then hello).
            board.inj.reset = false;
            board.boot = Instant::now();
            board.out.clear();
            let mut booted = Firmware::boot(firmware_config(&cfg), &mut board);
            booted.set_cutoff_c(board.inj.cutoff_c.unwrap_or(cfg.cutoff_c));
            fw = Some(booted);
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
                        let act = a.actuation();
                        board.apply(0, (act.duty_pct * 10.0).round() as u16, act.fan);
                    }
                    let counts = board.read_adc(0);
                    let t =
                        crate::plant::Thermistor::from(&cfg.plants[0].sensor).temperature_c(counts);
                    board.out.extend(format!("{t:.2}\n").into_bytes());
                }
            }
            Ok(n) if n > 0 => {
                if let Some(fw) = fw.as_mut() {
                    fw.receive(&mut board, &buf[..n]);
                }
            }
            _ => {}
        }

        // Physics, then the firmware's periodic work (dead-man, thermistor, cutoff, samples).
        let now = Instant::now();
        let dt = (now - last).as_secs_f64() * cfg.speed;
        last = now;
        let actuations = board.actuations();
        board.plants.step(&actuations, dt);
        if let Some(fw) = fw.as_mut() {
            fw.poll(&mut board);
        }

        // Outgoing bytes, through the fault injection.
        if !board.out.is_empty() {
            let inj = &board.inj;
            let bytes: Vec<u8> = if inj.mute {
                Vec::new()
            } else {
                let mut kept = Vec::with_capacity(board.out.len());
                for &b in &board.out {
                    if inj.drop > 0.0 && rng.random::<f64>() < inj.drop {
                        continue;
                    }
                    let flip = inj.corrupt > 0.0 && rng.random::<f64>() < inj.corrupt;
                    kept.push(if flip { b ^ 0x5A } else { b });
                }
                kept
            };
            board.out.clear();
            // A full pty buffer (no host reading) drops output, as a UART would.
            let _ = pty.master.write_all(&bytes);
        }
        std::thread::sleep(tick);
    }
}

fn apply_control(line: &str, inj: &mut Injection) {
    let mut words = line.split_whitespace();
    let (cmd, arg) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
    match (cmd, arg) {
        ("drop", p) => inj.drop = p.parse().unwrap_or(0.0),
        ("corrupt", p) => inj.corrupt = p.parse().unwrap_or(0.0),
        ("mute", v) => inj.mute = v == "on",
        ("sensor", state) => {
            let channel: usize = words.next().and_then(|c| c.parse().ok()).unwrap_or(0);
            let fault = match state {
                "open" => SensorFault::Open,
                "short" => SensorFault::Short,
                _ => SensorFault::None,
            };
            match inj.sensor.get_mut(channel) {
                Some(s) => *s = fault,
                None => tracing::warn!(line, "no such channel"),
            }
        }
        ("reset", _) => inj.reset = true,
        ("cutoff", c) => inj.cutoff_c = c.parse().ok(),
        ("freeze", v) => inj.freeze = v == "on",
        _ => tracing::warn!(line, "unknown emulator control command"),
    }
    tracing::info!(line, "fault injection changed");
}
