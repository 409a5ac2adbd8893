//! `smagrip synth`: a recording from a plant with concealed physics, plus its answer key.

use anyhow::Context;
use clap::Args;
use smagrip::experiment::Experiment;
use smagrip::plant::EffectKind;
use smagrip::synth::{SynthConfig, generate};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Hidden effects, comma-separated (sensor_lag, actuation_delay, latent_heat,
    /// enclosure_heating, fan_dynamics, ambient_drift, radiation, power_dependence,
    /// room_cycle), or `none`.
    #[arg(long, value_name = "LIST", default_value = "none")]
    pub effects: String,
    /// Draws the hidden plant (its parameters); the same seed is the same plant.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Draws the session (excitation and noise) on that plant.
    #[arg(long, default_value_t = 0)]
    pub session: u64,
    /// Length of the recording.
    #[arg(long, default_value_t = 40.0)]
    pub minutes: f64,
    /// With `enclosure_heating` hidden: the fan ventilates the chamber (room air is drawn
    /// through it while the fan runs), as a fan-cooled chamber would (docs/sysid.md).
    #[arg(long)]
    pub ventilated_chamber: bool,
    /// Drive the plant with this experiment (`smagrip excite` writes one) instead of the
    /// random excitation; the recording lasts as long as the experiment (--minutes is ignored).
    #[arg(long, value_name = "TOML")]
    pub schedule: Option<PathBuf>,
    /// This session's room is this much warmer (°C; negative: colder) than the plant's: the
    /// same gripper recorded on another day.
    #[arg(
        long,
        value_name = "C",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub room_offset_c: f64,
    /// Diagnostic: draw these hidden effects in the form `sysid` fits instead of the
    /// generator's own law (sensor_lag, actuation_delay, enclosure_heating, fan_dynamics,
    /// ambient_drift, radiation, power_dependence), to tell a term's form from the search
    /// (docs/sysid.md, "Form or search"). Not proof data: the proof is laws sysid lacks.
    #[arg(long, value_name = "LIST")]
    pub candidate_forms: Option<String>,
    /// Diagnostic: leave out the thermistor electronics' slow wander (±0.04 °C over minutes,
    /// which the noise estimate does not see; docs/sysid.md, "The electronics' wander").
    #[arg(long)]
    pub without_wander: bool,
    /// Canonical CSV to write; the answer key goes beside it as FILE.truth.json.
    #[arg(long, value_name = "CSV")]
    pub out: PathBuf,
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let effects = EffectKind::parse_list(&args.effects).map_err(anyhow::Error::msg)?;
    anyhow::ensure!(
        args.minutes.is_finite() && args.minutes >= 1.0 && args.minutes <= 24.0 * 60.0,
        "--minutes must be between 1 and 1440, got {}",
        args.minutes
    );
    let safety = smagrip::safety::SafetyConfig::default();
    let experiment = args
        .schedule
        .as_ref()
        .map(|p| Experiment::load(p, &safety))
        .transpose()?;
    anyhow::ensure!(
        args.room_offset_c.is_finite() && args.room_offset_c.abs() <= 15.0,
        "--room-offset-c must be within ±15 °C, got {}",
        args.room_offset_c
    );
    let candidate_forms = match &args.candidate_forms {
        Some(list) => {
            let kinds = EffectKind::parse_list(list)
                .map_err(|e| anyhow::anyhow!("--candidate-forms: {e}"))?;
            smagrip::synth::truth::check_candidate_forms(&kinds)
                .map_err(|e| anyhow::anyhow!("--candidate-forms: {e}"))?;
            kinds
        }
        None => Vec::new(),
    };
    let cfg = SynthConfig {
        session: args.session,
        candidate_forms,
        without_wander: args.without_wander,
        room_offset_c: args.room_offset_c,
        ventilated_chamber: args.ventilated_chamber,
        experiment,
        ..SynthConfig::new(effects, args.seed, args.minutes)
    };
    let (recording, truth) = generate(&cfg);
    recording
        .write_path(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let key = truth_path(&args.out);
    std::fs::write(&key, serde_json::to_string_pretty(&truth)?)
        .with_context(|| format!("writing {}", key.display()))?;
    tracing::info!(
        rows = recording.rows.len(),
        out = %args.out.display(),
        truth = %key.display(),
        "synthetic recording written"
    );
    Ok(())
}

/// `FILE.csv` → `FILE.truth.json`.
pub fn truth_path(csv: &std::path::Path) -> PathBuf {
    let mut name = csv
        .file_stem()
        .map(|s| s.to_os_string())
        .unwrap_or_default();
    name.push(".truth.json");
    csv.with_file_name(name)
}
