//! `smagrip calibrate`: the paper's Eq. 3 on a recording.

use super::PlantArg;
use anyhow::Context;
use clap::Args;
use smagrip::plant::calibrate::{CalibrationOptions, calibrate_h};
use smagrip::recording::Recording;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// Canonical recording of constant-power runs held to steady state.
    #[arg(long, value_name = "CSV")]
    pub recording: PathBuf,
    /// Plant whose area and heater power Eq. 3 uses (and which --write-plant updates).
    #[command(flatten)]
    pub plant: PlantArg,
    /// Room temperature, when the recording has no ambient_c column (default: the plant's).
    #[arg(long)]
    pub ambient_c: Option<f64>,
    /// Averaging window at the end of each segment.
    #[arg(long, default_value_t = 60.0)]
    pub window_s: f64,
    /// Write the plant file with the calibrated h values here.
    #[arg(long, value_name = "TOML")]
    pub write_plant: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let plant = args.plant.load()?;
    let recording = Recording::read_path(&args.recording)
        .with_context(|| format!("reading {}", args.recording.display()))?;
    let mut opts = CalibrationOptions::for_plant(&plant);
    opts.window_s = args.window_s;
    if let Some(a) = args.ambient_c {
        opts.ambient_c = a;
    }
    let cal = calibrate_h(&recording, &plant, &opts)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&cal)?);
    } else {
        for s in &cal.segments {
            let verdict = match (&s.h_w_per_m2_k, &s.skipped) {
                (Some(h), _) => format!("h = {h:.2} W/m²K"),
                (None, Some(why)) => format!("skipped: {why}"),
                (None, None) => "skipped".to_owned(),
            };
            println!(
                "{:>7.1}–{:<7.1} s  duty {:>5.1} %  fan {}  T_steady {:>6.2} °C  T_amb {:>5.2} °C  {verdict}",
                s.start_s,
                s.end_s,
                s.duty_pct,
                if s.fan { "on " } else { "off" },
                s.steady_temp_c,
                s.ambient_c
            );
        }
        let show =
            |v: Option<f64>| v.map_or("not measured".to_owned(), |h| format!("{h:.2} W/m²K"));
        println!("h_natural = {}", show(cal.h_natural_w_per_m2_k));
        println!("h_forced  = {}", show(cal.h_forced_w_per_m2_k));
    }
    if let Some(out) = &args.write_plant {
        let calibrated = cal.apply(&plant);
        std::fs::write(out, calibrated.to_toml_string())
            .with_context(|| format!("writing {}", out.display()))?;
        tracing::info!(path = %out.display(), "calibrated plant file written");
    }
    Ok(())
}
