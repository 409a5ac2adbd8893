//! `smagrip mcu-emulator`: the firmware of proto/README.md on the shared plant, behind a pty.

use super::PlantArg;
use clap::Args;
use smagrip::mcu::emulator::{EmulatorConfig, run as run_emulator};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct McuEmulatorArgs {
    /// Symlink to create for the pseudo-terminal (what the host opens as its serial port).
    #[arg(long, value_name = "PATH")]
    pub link: PathBuf,
    /// Unix socket for fault injection (`drop P`, `corrupt P`, `mute on|off`,
    /// `sensor ok|open|short [CHANNEL]`, `reset`, `cutoff C`, `freeze on|off`).
    #[arg(long, value_name = "PATH")]
    pub control: Option<PathBuf>,
    #[command(flatten)]
    pub plant: PlantArg,
    /// Seed of the sensor noise (channel i uses seed + i).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Heater/fan/thermistor channels, one spring each (protocol v2); each uses `--plant`
    /// unless `--channel-plant` names its own.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=8))]
    pub channels: u32,
    /// Plant file of channel 0, 1, … in turn (repeat; the rest use `--plant`). A file's
    /// `[coupling]` warms its neighbouring channels' springs.
    #[arg(long = "channel-plant", value_name = "FILE")]
    pub channel_plants: Vec<PathBuf>,
    /// Protocol version to claim (tests of the version check).
    #[arg(long, default_value_t = smagrip::mcu::PROTOCOL_VERSION)]
    pub protocol_version: u32,
    /// Firmware over-temperature cutoff.
    #[arg(long, default_value_t = 85.0)]
    pub cutoff_c: f64,
    /// Start the spring at this temperature instead of ambient.
    #[arg(long)]
    pub start_c: Option<f64>,
    /// Speak the paper's minimal text protocol (action index in, temperature out).
    #[arg(long)]
    pub minimal: bool,
}

pub fn run(args: McuEmulatorArgs) -> anyhow::Result<()> {
    let base = args.plant.load()?;
    if args.channel_plants.len() > args.channels as usize {
        anyhow::bail!(
            "{} --channel-plant files for {} channel(s)",
            args.channel_plants.len(),
            args.channels
        );
    }
    let mut plants = Vec::with_capacity(args.channels as usize);
    for i in 0..args.channels as usize {
        plants.push(match args.channel_plants.get(i) {
            Some(path) => smagrip::plant::PlantParams::load(path)?,
            None => base.clone(),
        });
    }
    if args.channels > 1 && (args.minimal || args.protocol_version < 2) {
        anyhow::bail!("several channels need protocol v2 (not --minimal or --protocol-version 1)");
    }
    let mut cfg = EmulatorConfig::new(args.link, base);
    cfg.plants = plants;
    cfg.control = args.control;
    cfg.seed = args.seed;
    cfg.protocol_version = args.protocol_version;
    cfg.cutoff_c = args.cutoff_c;
    cfg.start_c = args.start_c;
    cfg.minimal = args.minimal;
    run_emulator(cfg)?;
    Ok(())
}
