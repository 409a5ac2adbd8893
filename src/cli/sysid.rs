//! `smagrip sysid`: locate and name the physics a recording shows and the model lacks.

use super::PlantArg;
use clap::Args;
use smagrip::plant::EffectKind;
use smagrip::sysid::{SysidOptions, analyse_with_progress, report};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct SysidArgs {
    /// Canonical recording (proto/recording.md) to calibrate on and analyse.
    #[arg(long, value_name = "CSV")]
    pub recording: PathBuf,
    /// A second recording of the same gripper to score on; default: hold out the last 30 %.
    #[arg(long, value_name = "CSV")]
    pub holdout: Option<PathBuf>,
    /// A recording of an experiment on the same gripper (`smagrip excite`, played with `smagrip
    /// run --schedule` or the daemon), fitted together with the session; repeat for several.
    /// Its last 30 % is held out with the session's.
    #[arg(long, value_name = "CSV")]
    pub experiment: Vec<PathBuf>,
    /// Each --experiment ran in a room of its own temperature (another day, another hour): fit
    /// one offset from the session's room per experiment instead of one room for all.
    #[arg(long, requires = "experiment")]
    pub room_per_experiment: bool,
    /// Refit the effects the --plant file has, from its values, instead of searching (the same
    /// gripper on a new recording; a model structure you already know). Every other candidate
    /// still gets its verdict.
    #[arg(long)]
    pub refit: bool,
    #[command(flatten)]
    pub plant: PlantArg,
    /// Write improved-plant.toml, report.md, figures and report.json here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the JSON report on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// The spring the recording is of (a `[[springs]]` name; `GET /api/v1/runs?spring=`):
    /// named in the report and the plant file.
    #[arg(long, value_name = "NAME")]
    pub spring: Option<String>,
    /// Candidate effects to try (comma-separated); default: every candidate (nine).
    #[arg(long, value_name = "LIST")]
    pub candidates: Option<String>,
}

pub fn run(args: SysidArgs) -> anyhow::Result<()> {
    let base = args.plant.load()?;
    let inputs =
        super::RecordingArgs::read(&args.recording, args.holdout.as_deref(), &args.experiment)?;
    let mut opts = SysidOptions {
        room_per_experiment: args.room_per_experiment,
        refit: args.refit,
        ..SysidOptions::default()
    };
    if let Some(list) = &args.candidates {
        opts.candidates = EffectKind::parse_list(list).map_err(anyhow::Error::msg)?;
    }
    // Progress on stderr: a spinner with the round and candidate on a terminal,
    // one line per round otherwise (stdout stays the summary or the JSON).
    let tty = std::io::stderr().is_terminal();
    let spinner = indicatif::ProgressBar::new_spinner();
    if tty {
        spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    } else {
        spinner.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = std::time::Instant::now();
    let mut last_round = String::new();
    let recordings = inputs.as_recordings();
    let mut analysis = analyse_with_progress(&recordings, &base, &opts, &mut |what: &str| {
        let elapsed = started.elapsed().as_secs_f64();
        if tty {
            spinner.set_message(format!("{elapsed:5.1} s  {what}"));
        } else {
            let round = what.split(':').next().unwrap_or("").to_owned();
            if round != last_round {
                eprintln!("sysid {elapsed:5.1} s: {what}");
                last_round = round;
            }
        }
    })?;
    spinner.finish_and_clear();
    analysis.report.spring = args.spring.clone();
    if let Some(dir) = &args.out {
        report::write_all(&mut analysis, dir)?;
        tracing::info!(dir = %dir.display(), "report written");
    }
    let r = &analysis.report;
    if args.json {
        println!("{}", serde_json::to_string_pretty(r)?);
        return Ok(());
    }
    println!(
        "calibrated nominal model: RMSE {:.3} °C, held-out {:.3} °C ({} / {} samples, noise {:.3} °C)",
        r.nominal.rmse_c, r.nominal.holdout_rmse_c, r.samples, r.holdout_samples, r.noise_c
    );
    println!("mismatch:");
    for line in &r.mismatch_summary {
        println!("  - {line}");
    }
    if r.findings.is_empty() {
        println!("findings: none — the nominal model explains the recording down to its noise");
    } else {
        println!("findings:");
        for f in &r.findings {
            println!("  - {}: {}", f.effect, f.evidence);
        }
    }
    let unclear: Vec<_> = r
        .verdicts
        .iter()
        .filter(|v| v.verdict == smagrip::sysid::VerdictKind::NotIdentifiable)
        .collect();
    if !unclear.is_empty() {
        println!("not identifiable from this recording:");
        for v in unclear {
            println!(
                "  - {}: {}; to tell: {}",
                v.effect,
                v.detail,
                v.experiment.unwrap_or("-")
            );
        }
    }
    if r.fitted.len() > 1 {
        println!("recordings (RMSE nominal → improved, fitted / held out):");
        for f in &r.fitted {
            println!(
                "  - {}: {:.3} → {:.3} °C over {} samples / {:.3} → {:.3} °C over {}",
                f.recording,
                f.nominal_rmse_c,
                f.improved_rmse_c,
                f.samples,
                f.nominal_holdout_rmse_c,
                f.improved_holdout_rmse_c,
                f.holdout_samples
            );
            if let (Some(v), Some(s)) = (f.room_offset_c, f.room_offset_std_c) {
                println!("    its room: {v:+.2} ± {s:.3} °C from the session's");
            }
        }
    }
    println!(
        "improved model: RMSE {:.3} °C, held-out {:.3} °C{}",
        r.improved.rmse_c,
        r.improved.holdout_rmse_c,
        r.improved
            .plant_file
            .as_ref()
            .map_or(String::new(), |p| format!(", plant file {p}"))
    );
    let ahead: Vec<String> = r
        .prediction
        .horizons
        .iter()
        .map(|h| {
            format!(
                "{:.0} s {} → {} °C",
                h.horizon_s,
                smagrip::sysid::report::c_or_dash(h.nominal_rmse_c),
                smagrip::sysid::report::c_or_dash(h.improved_rmse_c)
            )
        })
        .collect();
    println!(
        "held out, predicted ahead from the MPC's observer (nominal → improved): {}",
        ahead.join(", ")
    );
    println!("analysis took {:.1} s", r.elapsed_s);
    Ok(())
}
