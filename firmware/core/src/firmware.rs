//! The firmware's behaviour (proto/README.md), independent of the chip: link handling,
//! command application, the dead-man timer, the over-temperature cutoff, thermistor faults
//! and sample timing. The chip (or the host's emulator) is a [`Board`]; the board's loop
//! calls [`Firmware::receive`] with the bytes that arrived and [`Firmware::poll`] often
//! (every millisecond or so).
//!
//! A board has one or more **channels** (protocol v2): each a spring's heater, fan and
//! thermistor, with its own command, dead-man timer, faults and samples. The paper's board has
//! one.
//!
//! Safe state = heater off, fan on: from boot until the channel's first valid command, when its
//! dead-man expires, on its thermistor fault and above the cutoff.

use crate::frame::{Decoder, encode_message};
use crate::pb;
use crate::thermistor::{Reading, Thermistor};
use crate::{capabilities, fault_flags};
use alloc::string::String;
use alloc::vec::Vec;

/// What the firmware needs of the hardware. `channel` is below [`Config::channels`].
pub trait Board {
    /// Milliseconds since boot (wrapping at 2³²).
    fn now_ms(&self) -> u32;
    /// Drive a channel's heater PWM (0–1000 ‰) and fan.
    fn apply(&mut self, channel: usize, duty_permille: u16, fan: bool);
    /// What a channel's outputs actually do (read back from the timer and the pin), reported in
    /// samples.
    fn applied(&self, channel: usize) -> (u16, bool);
    /// One conversion of a channel's thermistor ADC.
    fn read_adc(&mut self, channel: usize) -> u32;
    /// Bytes to the host (dropped when the line is full, as a UART would).
    fn write(&mut self, bytes: &[u8]);
}

/// Heater off, fan on.
pub const SAFE: (u16, bool) = (0, true);

/// Build-time settings of one firmware image.
#[derive(Debug, Clone)]
pub struct Config {
    pub protocol_version: u32,
    pub firmware_version: String,
    pub sample_period_ms: u32,
    /// Used when a command's `deadman_ms` is 0.
    pub default_deadman_ms: u32,
    /// Above this reading the firmware cuts the heater by itself.
    pub cutoff_c: f64,
    pub thermistor: Thermistor,
    pub adc_bits: u32,
    /// Heater/fan/thermistor channels (1..=[`MAX_CHANNELS`]).
    pub channels: u32,
}

/// Most channels a firmware image drives.
pub const MAX_CHANNELS: u32 = 8;

impl Config {
    /// The paper's board: a 10 kΩ NTC (Beta 3950) under a 10 kΩ resistor on a 12-bit ADC, a
    /// sample every 100 ms, a 1 s dead-man, the 85 °C cutoff (proto/README.md).
    pub fn paper_board(firmware_version: String) -> Config {
        Config {
            protocol_version: crate::PROTOCOL_VERSION,
            firmware_version,
            sample_period_ms: 100,
            default_deadman_ms: 1000,
            cutoff_c: 85.0,
            thermistor: Thermistor::new(10_000.0, 3950.0, 10_000.0, 12),
            adc_bits: 12,
            channels: 1,
        }
    }
}

/// Bytes waiting for a UART that is slower than the firmware writes: bounded, and when full
/// the oldest go first, as a full line would lose them (a sample is ~25 bytes per 100 ms).
#[derive(Debug, Default)]
pub struct TxQueue {
    bytes: Vec<u8>,
}

impl TxQueue {
    pub const CAPACITY: usize = 512;

    pub fn push(&mut self, bytes: &[u8]) {
        let over = (self.bytes.len() + bytes.len()).saturating_sub(Self::CAPACITY);
        self.bytes.drain(..over.min(self.bytes.len()));
        let keep = bytes.len().min(Self::CAPACITY);
        self.bytes.extend_from_slice(&bytes[bytes.len() - keep..]);
    }

    /// Hand bytes to `send` while it takes them (`false`: the UART is busy); never waits.
    pub fn drain_into(&mut self, mut send: impl FnMut(u8) -> bool) {
        let sent = self.bytes.iter().take_while(|&&b| send(b)).count();
        self.bytes.drain(..sent);
    }
}

/// One channel's state.
#[derive(Debug, Clone)]
struct Channel {
    command_seq: u32,
    /// (armed at, timeout), milliseconds.
    deadman: Option<(u32, u32)>,
    flags: u32,
    last_temp_c: f64,
}

/// The firmware's state.
#[derive(Debug)]
pub struct Firmware {
    cfg: Config,
    decoder: Decoder,
    channels: Vec<Channel>,
    next_sample_ms: u32,
}

/// An action index (0–10: PWM 0–100 % fan off, 11: fan on) or duty + fan, as ‰ and fan.
pub fn command_outputs(cmd: &pb::Command) -> Option<(u16, bool)> {
    match cmd.actuation.as_ref()? {
        pb::command::Actuation::Action(i @ 0..=10) => Some((*i as u16 * 100, false)),
        pb::command::Actuation::Action(11) => Some((0, true)),
        pb::command::Actuation::Action(_) => None,
        pb::command::Actuation::DutyFan(d) if d.duty_permille <= 1000 => {
            Some((d.duty_permille as u16, d.fan))
        }
        pb::command::Actuation::DutyFan(_) => None,
    }
}

impl Firmware {
    /// Start after a reset: every channel in the safe state, then the hello.
    pub fn boot(mut cfg: Config, board: &mut impl Board) -> Firmware {
        cfg.channels = cfg.channels.clamp(1, MAX_CHANNELS);
        // Protocol v1 has no channels: a v1 image drives one.
        if cfg.protocol_version < 2 {
            cfg.channels = 1;
        }
        for ch in 0..cfg.channels as usize {
            board.apply(ch, SAFE.0, SAFE.1);
        }
        let fw = Firmware {
            decoder: Decoder::new(),
            channels: alloc::vec![
                Channel {
                    command_seq: 0,
                    deadman: None,
                    flags: 0,
                    last_temp_c: f64::NAN,
                };
                cfg.channels as usize
            ],
            next_sample_ms: board.now_ms(),
            cfg,
        };
        fw.send(board, &fw.hello());
        fw
    }

    /// Every channel's fault flags together (the board's fault LED).
    pub fn flags(&self) -> u32 {
        self.channels.iter().fold(0, |acc, c| acc | c.flags)
    }

    /// One channel's fault flags (0 for a channel the board does not have).
    pub fn channel_flags(&self, channel: usize) -> u32 {
        self.channels.get(channel).map_or(0, |c| c.flags)
    }

    pub fn channel_count(&self) -> usize {
        self.channels.len()
    }

    /// Move the over-temperature cutoff (the emulator's fault injection).
    pub fn set_cutoff_c(&mut self, cutoff_c: f64) {
        self.cfg.cutoff_c = cutoff_c;
    }

    fn hello(&self) -> pb::McuFrame {
        pb::McuFrame {
            body: Some(pb::mcu_frame::Body::Hello(pb::McuHello {
                protocol_version: self.cfg.protocol_version,
                firmware_version: self.cfg.firmware_version.clone(),
                capabilities: capabilities::DUTY_FAN | capabilities::FAN,
                adc_bits: self.cfg.adc_bits,
                sample_period_ms: self.cfg.sample_period_ms,
                // v1 has no channel count (a v1 host reads one channel).
                channels: if self.cfg.protocol_version >= 2 {
                    self.cfg.channels
                } else {
                    0
                },
            })),
        }
    }

    fn send(&self, board: &mut impl Board, frame: &pb::McuFrame) {
        board.write(&encode_message(frame));
    }

    fn fault(&mut self, board: &mut impl Board, ch: usize, flag: u32, detail: &str) {
        let c = &mut self.channels[ch];
        c.flags |= flag;
        board.apply(ch, SAFE.0, SAFE.1);
        let frame = pb::McuFrame {
            body: Some(pb::mcu_frame::Body::Fault(pb::Fault {
                fault_flags: c.flags,
                detail: detail.into(),
                channel: ch as u32,
            })),
        };
        self.send(board, &frame);
    }

    /// Bytes from the host.
    pub fn receive(&mut self, board: &mut impl Board, bytes: &[u8]) {
        let mut frames = Vec::new();
        self.decoder.feed(bytes, |r| frames.push(r));
        for payload in frames.into_iter().flatten() {
            if let Ok(frame) = <pb::HostFrame as prost::Message>::decode(payload.as_slice()) {
                self.handle(board, frame);
            }
        }
    }

    fn handle(&mut self, board: &mut impl Board, frame: pb::HostFrame) {
        match frame.body {
            Some(pb::host_frame::Body::Hello(_)) => self.send(board, &self.hello()),
            Some(pb::host_frame::Body::Ping(p)) => {
                let pong = pb::McuFrame {
                    body: Some(pb::mcu_frame::Body::Pong(pb::Pong { nonce: p.nonce })),
                };
                self.send(board, &pong);
            }
            Some(pb::host_frame::Body::Command(cmd)) => {
                // An invalid command, or one for a channel this board does not have, is
                // ignored and re-arms no dead-man.
                let ch = cmd.channel as usize;
                let Some((duty, fan)) = command_outputs(&cmd) else {
                    return;
                };
                let timeout = match cmd.deadman_ms {
                    0 => self.cfg.default_deadman_ms,
                    ms => ms,
                };
                let cutoff_c = self.cfg.cutoff_c;
                let now = board.now_ms();
                let Some(c) = self.channels.get_mut(ch) else {
                    return;
                };
                c.deadman = Some((now, timeout));
                c.command_seq = cmd.seq;
                c.flags &= !fault_flags::DEADMAN;
                if c.flags & fault_flags::OVER_TEMPERATURE != 0 {
                    // Latched until the spring has cooled well below the cutoff and the host
                    // asks for no heat.
                    let cool = c.last_temp_c < cutoff_c - 10.0;
                    if cool && duty == 0 {
                        c.flags &= !fault_flags::OVER_TEMPERATURE;
                    } else {
                        return;
                    }
                }
                if c.flags & (fault_flags::SENSOR_OPEN | fault_flags::SENSOR_SHORT) != 0 {
                    return;
                }
                board.apply(ch, duty, fan);
            }
            None => {}
        }
    }

    /// The periodic work: each channel's dead-man, and at each sample period each channel's
    /// thermistor, its faults, the cutoff and a sample to the host.
    pub fn poll(&mut self, board: &mut impl Board) {
        let now = board.now_ms();
        for ch in 0..self.channels.len() {
            let c = &self.channels[ch];
            if let Some((armed, timeout)) = c.deadman
                && now.wrapping_sub(armed) > timeout
                && c.flags & fault_flags::DEADMAN == 0
            {
                self.fault(
                    board,
                    ch,
                    fault_flags::DEADMAN,
                    "dead-man timer expired: heater off, fan on",
                );
            }
        }
        // Not yet time for a sample (wrapping-safe: "due" is at most half the clock away).
        if now.wrapping_sub(self.next_sample_ms) > u32::MAX / 2 {
            return;
        }
        self.next_sample_ms = now.wrapping_add(self.cfg.sample_period_ms);
        for ch in 0..self.channels.len() {
            self.sample(board, ch, now);
        }
    }

    /// One channel's sample: its thermistor, its faults, the cutoff, the frame.
    fn sample(&mut self, board: &mut impl Board, ch: usize, now: u32) {
        let adc = board.read_adc(ch);
        let temp_c = self.cfg.thermistor.temperature_c(adc);
        let sensor_flag = match self.cfg.thermistor.read(adc) {
            Reading::Open => fault_flags::SENSOR_OPEN,
            Reading::Short => fault_flags::SENSOR_SHORT,
            Reading::Celsius(_) => 0,
        };
        let flags = self.channels[ch].flags;
        if sensor_flag != 0 && flags & sensor_flag == 0 {
            self.fault(
                board,
                ch,
                sensor_flag,
                "thermistor open or shorted: heater off, fan on",
            );
        } else if sensor_flag == 0 {
            let c = &mut self.channels[ch];
            c.flags &= !(fault_flags::SENSOR_OPEN | fault_flags::SENSOR_SHORT);
            c.last_temp_c = temp_c;
        }
        if temp_c.is_finite()
            && temp_c > self.cfg.cutoff_c
            && self.channels[ch].flags & fault_flags::OVER_TEMPERATURE == 0
        {
            self.fault(
                board,
                ch,
                fault_flags::OVER_TEMPERATURE,
                "firmware over-temperature cutoff",
            );
        }
        let temp_centi_c = if temp_c.is_finite() {
            let centi = (temp_c * 100.0).clamp(f64::from(i32::MIN), f64::from(i32::MAX));
            crate::float::round(centi) as i32
        } else if temp_c > 0.0 {
            i32::MAX
        } else {
            i32::MIN
        };
        let (duty, fan) = board.applied(ch);
        let c = &self.channels[ch];
        let sample = pb::McuFrame {
            body: Some(pb::mcu_frame::Body::Sample(pb::Sample {
                command_seq: c.command_seq,
                mcu_time_ms: now,
                adc_raw: adc,
                temp_centi_c,
                duty_permille: u32::from(duty),
                fan,
                fault_flags: c.flags,
                channel: ch as u32,
            })),
        };
        self.send(board, &sample);
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::frame::Decoder;
    use alloc::vec::Vec;
    use prost::Message;

    /// A board on the bench: a clock we move, outputs we read, an ADC we set.
    struct Bench {
        now: u32,
        /// Channel 0's outputs and ADC.
        out: (u16, bool),
        adc: u32,
        /// Channel 1's.
        out1: (u16, bool),
        adc1: u32,
        tx: Vec<u8>,
    }

    impl Board for Bench {
        fn now_ms(&self) -> u32 {
            self.now
        }
        fn apply(&mut self, ch: usize, duty: u16, fan: bool) {
            match ch {
                0 => self.out = (duty, fan),
                1 => self.out1 = (duty, fan),
                _ => panic!("the bench has two channels, not {ch}"),
            }
        }
        fn applied(&self, ch: usize) -> (u16, bool) {
            if ch == 0 { self.out } else { self.out1 }
        }
        fn read_adc(&mut self, ch: usize) -> u32 {
            if ch == 0 { self.adc } else { self.adc1 }
        }
        fn write(&mut self, bytes: &[u8]) {
            self.tx.extend_from_slice(bytes);
        }
    }

    fn config() -> Config {
        Config::paper_board("test".into())
    }

    #[test]
    fn the_tx_queue_is_bounded_keeps_the_newest_and_sends_while_the_uart_takes() {
        let mut q = TxQueue::default();
        q.push(&[1; 400]);
        q.push(&[2; 200]);
        let mut out = Vec::new();
        // The UART takes 99 bytes, then is busy.
        q.drain_into(|b| {
            let free = out.len() < 99;
            if free {
                out.push(b);
            }
            free
        });
        assert_eq!(out.len(), 99);
        assert!(
            out.iter().all(|&b| b == 1),
            "the oldest 88 were dropped, the rest go in order"
        );
        let mut rest = Vec::new();
        q.drain_into(|b| {
            rest.push(b);
            true
        });
        assert_eq!(rest.len(), TxQueue::CAPACITY - 99);
        assert_eq!(rest[..213], [1; 213]);
        assert_eq!(rest[213..], [2; 200]);
        q.push(&[3; 600]);
        let mut all = Vec::new();
        q.drain_into(|b| {
            all.push(b);
            true
        });
        assert_eq!(all, [3; TxQueue::CAPACITY]);
    }

    fn frames(bench: &mut Bench) -> Vec<pb::McuFrame> {
        let mut d = Decoder::new();
        let mut out = Vec::new();
        d.feed(&bench.tx, |r| {
            out.push(pb::McuFrame::decode(r.unwrap().as_slice()).unwrap())
        });
        bench.tx.clear();
        out
    }

    fn command(seq: u32, action: u32, deadman_ms: u32) -> Vec<u8> {
        command_for(0, seq, action, deadman_ms)
    }

    fn command_for(channel: u32, seq: u32, action: u32, deadman_ms: u32) -> Vec<u8> {
        crate::frame::encode_message(&pb::HostFrame {
            body: Some(pb::host_frame::Body::Command(pb::Command {
                seq,
                actuation: Some(pb::command::Actuation::Action(action)),
                deadman_ms,
                channel,
            })),
        })
    }

    fn bench() -> Bench {
        // 2047 counts ≈ 25 °C.
        Bench {
            now: 0,
            out: (500, false),
            adc: 2047,
            out1: (500, false),
            adc1: 2047,
            tx: Vec::new(),
        }
    }

    #[test]
    fn boots_safe_says_hello_and_applies_the_first_valid_command() {
        let mut b = bench();
        let mut fw = Firmware::boot(config(), &mut b);
        assert_eq!(b.out, SAFE, "heater off from reset");
        assert!(matches!(
            frames(&mut b)[0].body,
            Some(pb::mcu_frame::Body::Hello(_))
        ));
        fw.receive(&mut b, &command(1, 12, 0));
        assert_eq!(b.out, SAFE, "action 12 is not an action: ignored");
        fw.receive(&mut b, &command(2, 3, 0));
        assert_eq!(b.out, (300, false));
        fw.poll(&mut b);
        let Some(pb::mcu_frame::Body::Sample(s)) = frames(&mut b).pop().unwrap().body else {
            panic!("a sample");
        };
        assert_eq!(
            (s.command_seq, s.duty_permille, s.fan, s.fault_flags),
            (2, 300, false, 0)
        );
        assert!((s.temp_centi_c - 2500).abs() < 10, "{}", s.temp_centi_c);
    }

    #[test]
    fn the_dead_man_cuts_the_heater_when_commands_stop_and_a_command_rearms_it() {
        let mut b = bench();
        let mut fw = Firmware::boot(config(), &mut b);
        fw.receive(&mut b, &command(1, 10, 500));
        b.now = 500;
        fw.poll(&mut b);
        assert_eq!(b.out, (1000, false), "not yet");
        b.now = 501;
        fw.poll(&mut b);
        assert_eq!(b.out, SAFE);
        assert_eq!(fw.flags(), fault_flags::DEADMAN);
        assert!(frames(&mut b).iter().any(|f| matches!(&f.body, Some(pb::mcu_frame::Body::Fault(x)) if x.detail.contains("dead-man"))));
        fw.receive(&mut b, &command(2, 2, 500));
        assert_eq!((b.out, fw.flags()), ((200, false), 0));
    }

    #[test]
    fn an_open_or_shorted_thermistor_and_the_cutoff_latch_the_safe_state() {
        let mut b = bench();
        let mut fw = Firmware::boot(config(), &mut b);
        fw.receive(&mut b, &command(1, 10, 0));
        b.adc = 4095;
        b.now = 100;
        fw.poll(&mut b);
        assert_eq!((b.out, fw.flags()), (SAFE, fault_flags::SENSOR_OPEN));
        fw.receive(&mut b, &command(2, 10, 0));
        assert_eq!(b.out, SAFE, "no heat while the sensor is open");
        b.adc = 2047;
        b.now = 200;
        fw.poll(&mut b);
        assert_eq!(fw.flags(), 0, "the sensor is back");
        fw.receive(&mut b, &command(3, 10, 0));
        assert_eq!(b.out, (1000, false));
        // ≈ 105 °C: above the 85 °C cutoff.
        b.adc = 230;
        b.now = 300;
        fw.poll(&mut b);
        assert_eq!((b.out, fw.flags()), (SAFE, fault_flags::OVER_TEMPERATURE));
        fw.receive(&mut b, &command(4, 0, 0));
        assert_eq!(
            fw.flags(),
            fault_flags::OVER_TEMPERATURE,
            "still hot: latched"
        );
        b.adc = 2047;
        b.now = 400;
        fw.poll(&mut b);
        fw.receive(&mut b, &command(5, 5, 0));
        assert_eq!(b.out, SAFE, "cool, but heat asked for: still latched");
        fw.receive(&mut b, &command(6, 0, 0));
        assert_eq!(
            (b.out, fw.flags()),
            ((0, false), 0),
            "cool and no heat: cleared"
        );
    }

    #[test]
    fn samples_come_once_per_period_across_the_clock_wrapping() {
        let mut b = bench();
        b.now = u32::MAX - 150;
        let mut fw = Firmware::boot(config(), &mut b);
        frames(&mut b);
        let mut samples = 0;
        for step in 0..400u32 {
            b.now = (u32::MAX - 150).wrapping_add(step);
            fw.poll(&mut b);
            samples += frames(&mut b).len();
        }
        assert_eq!(samples, 4, "t = 0, 100, 200, 300 ms after boot");
    }

    fn host_hello(version: u32) -> Vec<u8> {
        crate::frame::encode_message(&pb::HostFrame {
            body: Some(pb::host_frame::Body::Hello(pb::Hello {
                protocol_version: version,
            })),
        })
    }

    #[test]
    fn a_corrupted_command_is_ignored_and_does_not_rearm_the_dead_man() {
        let mut b = bench();
        let mut fw = Firmware::boot(config(), &mut b);
        fw.receive(&mut b, &command(1, 2, 300));
        let mut bad = command(2, 10, 300);
        bad[2] ^= 0x40; // one flipped bit: the CRC (or COBS) fails
        b.now = 200;
        fw.receive(&mut b, &bad);
        assert_eq!(b.out, (200, false), "the corrupted command did not apply");
        b.now = 301;
        fw.poll(&mut b);
        assert_eq!(
            fw.flags(),
            fault_flags::DEADMAN,
            "nor re-arm the dead-man (armed at 0)"
        );
        // The stream is back in step at the next frame.
        fw.receive(&mut b, &command(3, 10, 300));
        assert_eq!((b.out, fw.flags()), ((1000, false), 0));
    }

    #[test]
    fn a_hello_of_another_version_is_answered_with_ours_and_changes_nothing() {
        let mut b = bench();
        let mut fw = Firmware::boot(config(), &mut b);
        frames(&mut b);
        fw.receive(&mut b, &host_hello(7));
        let answers = frames(&mut b);
        let [
            pb::McuFrame {
                body: Some(pb::mcu_frame::Body::Hello(h)),
            },
        ] = answers.as_slice()
        else {
            panic!("{answers:?}");
        };
        assert_eq!(
            (h.protocol_version, h.channels),
            (crate::PROTOCOL_VERSION, 1),
            "the host decides; it refuses a mismatch (tests/serial.rs)"
        );
        assert_eq!(h.capabilities, capabilities::DUTY_FAN | capabilities::FAN);
        assert_eq!((h.adc_bits, h.sample_period_ms), (12, 100));
        assert_eq!(b.out, SAFE, "still safe: a hello is not a command");
    }

    #[test]
    fn a_reset_starts_safe_with_a_hello_before_any_sample_and_a_fresh_clock() {
        let mut b = bench();
        let mut fw = Firmware::boot(config(), &mut b);
        fw.receive(&mut b, &command(7, 5, 0));
        b.now = 1_000;
        fw.poll(&mut b);
        frames(&mut b);
        // The chip resets (the watchdog, a brown-out): its clock restarts, the core boots again.
        b.now = 0;
        let mut fw = Firmware::boot(config(), &mut b);
        assert_eq!(b.out, SAFE);
        fw.poll(&mut b);
        let seen = frames(&mut b);
        assert!(
            matches!(seen[0].body, Some(pb::mcu_frame::Body::Hello(_))),
            "{seen:?}"
        );
        let Some(pb::mcu_frame::Body::Sample(s)) = &seen[1].body else {
            panic!("{seen:?}");
        };
        assert_eq!(
            (s.command_seq, s.mcu_time_ms, s.duty_permille),
            (0, 0, 0),
            "nothing survives a reset"
        );
        // A host hello is answered at any time (the host re-handshakes after a reset).
        fw.receive(&mut b, &host_hello(1));
        assert!(matches!(
            frames(&mut b)[0].body,
            Some(pb::mcu_frame::Body::Hello(_))
        ));
    }

    fn two_channels() -> Config {
        Config {
            channels: 2,
            ..config()
        }
    }

    fn samples(bench: &mut Bench) -> Vec<pb::Sample> {
        frames(bench)
            .into_iter()
            .filter_map(|f| match f.body {
                Some(pb::mcu_frame::Body::Sample(s)) => Some(s),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn each_channel_has_its_own_command_dead_man_and_sample() {
        let mut b = bench();
        let mut fw = Firmware::boot(two_channels(), &mut b);
        assert_eq!((b.out, b.out1), (SAFE, SAFE), "every channel boots safe");
        let Some(pb::mcu_frame::Body::Hello(h)) = frames(&mut b).remove(0).body else {
            panic!("a hello");
        };
        assert_eq!(h.channels, 2);
        fw.receive(&mut b, &command_for(1, 1, 4, 500));
        assert_eq!((b.out, b.out1), (SAFE, (400, false)), "only channel 1");
        fw.receive(&mut b, &command_for(0, 2, 7, 300));
        fw.receive(&mut b, &command_for(5, 3, 10, 300));
        assert_eq!(
            (b.out, b.out1),
            ((700, false), (400, false)),
            "channel 5 does not exist"
        );
        b.adc1 = 4095;
        fw.poll(&mut b);
        let s = samples(&mut b);
        assert_eq!(
            s.iter()
                .map(|s| (s.channel, s.command_seq, s.duty_permille, s.fault_flags))
                .collect::<Vec<_>>(),
            [(0, 2, 700, 0), (1, 1, 0, fault_flags::SENSOR_OPEN)],
            "a sample per channel; channel 1's open thermistor is its own"
        );
        assert_eq!(b.out, (700, false), "channel 0 keeps heating");
        // Channel 0's dead-man (300 ms) expires; channel 1's (500 ms) not yet.
        // The thermistor is back at the next sample; then channel 1 takes commands again.
        b.adc1 = 2047;
        b.now = 100;
        fw.poll(&mut b);
        fw.receive(&mut b, &command_for(1, 4, 4, 500));
        b.now = 301;
        fw.poll(&mut b);
        assert_eq!(
            (fw.channel_flags(0), fw.channel_flags(1)),
            (fault_flags::DEADMAN, 0)
        );
        assert_eq!((b.out, b.out1), (SAFE, (400, false)));
        let faults: Vec<u32> = frames(&mut b)
            .into_iter()
            .filter_map(|f| match f.body {
                Some(pb::mcu_frame::Body::Fault(x)) => Some(x.channel),
                _ => None,
            })
            .collect();
        assert_eq!(faults, [0], "the fault names its channel");
    }

    #[test]
    fn a_protocol_v1_image_has_one_channel_and_no_channel_count() {
        let mut b = bench();
        let cfg = Config {
            protocol_version: 1,
            ..two_channels()
        };
        let mut fw = Firmware::boot(cfg, &mut b);
        let Some(pb::mcu_frame::Body::Hello(h)) = frames(&mut b).remove(0).body else {
            panic!("a hello");
        };
        assert_eq!((h.protocol_version, h.channels), (1, 0));
        assert_eq!(fw.channel_count(), 1);
        fw.poll(&mut b);
        assert_eq!(samples(&mut b).len(), 1);
    }
}
