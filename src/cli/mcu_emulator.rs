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
    /// Unix socket for fault injection (`drop P`, `corrupt P`, `mute on|off`, `sensor ok|open|short`, `reset`).
    #[arg(long, value_name = "PATH")]
    pub control: Option<PathBuf>,
    #[command(flatten)]
    pub plant: PlantArg,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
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
    let mut cfg = EmulatorConfig::new(args.link, args.plant.load()?);
    cfg.control = args.control;
    cfg.seed = args.seed;
    cfg.protocol_version = args.protocol_version;
    cfg.cutoff_c = args.cutoff_c;
    cfg.start_c = args.start_c;
    cfg.minimal = args.minimal;
    run_emulator(cfg)?;
    Ok(())
}
