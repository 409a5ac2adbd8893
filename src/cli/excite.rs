//! `smagrip excite`: the experiment that would tell apart what a recording could not.
//!
//! From `sysid`'s report (the candidates it calls *not identifiable*) or a
//! list of effects, write the steps of each one's experiment
//! ([`smagrip::sysid::candidates`]) as one `experiment.toml`, which
//! `smagrip run --schedule` plays and records for the next `sysid`.

use anyhow::Context;
use clap::Args;
use smagrip::plant::EffectKind;
use smagrip::safety::SafetyConfig;
use smagrip::sysid::candidates::{candidate, experiment_for};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ExciteArgs {
    /// A sysid report (`report.json` of `sysid --out DIR`, or the output of `sysid --json`):
    /// excite every candidate it calls not identifiable.
    #[arg(long, value_name = "JSON")]
    pub report: Option<PathBuf>,
    /// Effects to excite, comma-separated (as for `synth --effects`), in addition to the report's.
    #[arg(long, value_name = "LIST")]
    pub effects: Option<String>,
    /// Experiment file to write (TOML; play it with `smagrip run --schedule FILE`).
    #[arg(long, value_name = "TOML", default_value = "experiment.toml")]
    pub out: PathBuf,
}

/// The effects a sysid report calls not identifiable.
fn unidentified(report: &serde_json::Value) -> anyhow::Result<Vec<EffectKind>> {
    let verdicts = report
        .get("verdicts")
        .and_then(|v| v.as_array())
        .context("the report has no `verdicts` list (is it sysid's report.json?)")?;
    let mut out = Vec::new();
    for v in verdicts {
        if v.get("verdict").and_then(|k| k.as_str()) != Some("not_identifiable") {
            continue;
        }
        let name = v.get("effect").and_then(|e| e.as_str()).unwrap_or_default();
        let kind = EffectKind::parse(name)
            .with_context(|| format!("the report names an unknown effect `{name}`"))?;
        out.push(kind);
    }
    Ok(out)
}

pub fn run(args: ExciteArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.report.is_some() || args.effects.is_some(),
        "give --report (a sysid report.json) or --effects LIST"
    );
    let mut effects = Vec::new();
    if let Some(path) = &args.report {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let report: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{} is not JSON", path.display()))?;
        effects = unidentified(&report).with_context(|| format!("in {}", path.display()))?;
        if effects.is_empty() && args.effects.is_none() {
            anyhow::bail!(
                "{} calls no candidate not identifiable: the recording told everything it could; \
                 give --effects LIST to excite some anyway",
                path.display()
            );
        }
    }
    if let Some(list) = &args.effects {
        for e in EffectKind::parse_list(list).map_err(anyhow::Error::msg)? {
            if !effects.contains(&e) {
                effects.push(e);
            }
        }
    }
    anyhow::ensure!(!effects.is_empty(), "no effect to excite");
    let experiment = experiment_for(&effects);
    experiment.validate_for(&SafetyConfig::default())?;
    let mut text = String::from(
        "# An identification experiment written by `smagrip excite`.\n\
         # Play it: smagrip run --schedule THIS_FILE --record experiment.csv  (then smagrip sysid on the CSV)\n\
         # Steps: setpoint_c = closed loop with the run's controller; duty_pct / fan = open loop\n\
         # (the supervisor's limits still apply).\n",
    );
    for e in &effects {
        text.push_str(&format!("# {e}: {}\n", candidate(*e).experiment));
    }
    text.push('\n');
    text.push_str(&experiment.to_toml_string()?);
    std::fs::write(&args.out, text).with_context(|| format!("writing {}", args.out.display()))?;
    let minutes = experiment.duration_s() / 60.0;
    let names: Vec<&str> = effects.iter().map(|e| e.name()).collect();
    println!(
        "{}: {} steps, {minutes:.1} minutes, exciting {}",
        args.out.display(),
        experiment.steps.len(),
        names.join(", ")
    );
    Ok(())
}
