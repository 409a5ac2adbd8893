//! `smagrip adapt`: sysid → improved plant → DQN trained on it → comparison → report.

use super::{ControllerArg, PlantArg, TrainingArg};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use smagrip::adapt::{AdaptOptions, Stage, adapt, comparison_table, write_all};
use smagrip::sysid::SysidOptions;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct AdaptArgs {
    /// Canonical recording of the gripper at hand (proto/recording.md), e.g. 40 minutes.
    #[arg(long, value_name = "CSV")]
    pub recording: PathBuf,
    /// A second recording to score the identification on; default: the last 30 % is held out.
    #[arg(long, value_name = "CSV")]
    pub holdout: Option<PathBuf>,
    /// A recording of an experiment on the same gripper (`smagrip excite`), identified together
    /// with the recording (as `sysid --experiment`); repeat for several.
    #[arg(long, value_name = "CSV")]
    pub experiment: Vec<PathBuf>,
    /// Each --experiment ran in a room of its own temperature (as `sysid --room-per-experiment`).
    #[arg(long, requires = "experiment")]
    pub room_per_experiment: bool,
    /// Write dqn.onnx, dqn.card.json, improved-plant.toml, report.md, sysid/ and figures here.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The plant file identification starts from; default: the nominal plant.
    #[command(flatten)]
    pub plant: PlantArg,
    /// The spring the recording is of (a `[[springs]]` name): named in the reports, and the
    /// result is that spring's `plant` and `model`.
    #[arg(long, value_name = "NAME")]
    pub spring: Option<String>,
    /// Training; without --config the shipped model's configuration on 600 episodes of 200 s
    /// (so the whole run fits in ten minutes).
    #[command(flatten)]
    pub training: TrainingArg,
    /// The DQN compared as "before" (`--model`, default the embedded one), PID/MPC tuning.
    #[command(flatten)]
    pub controller: ControllerArg,
    /// Keep the previous DQN, whatever the comparison says, when the improved plant's held-out
    /// RMSE is above this (°C): a model that misses the recording by more than the figures being
    /// compared cannot rank the controllers on them.
    #[arg(long, value_name = "C", default_value_t = smagrip::adapt::DEFAULT_TRUSTED_HOLDOUT_RMSE_C)]
    pub trusted_holdout_rmse_c: f64,
}

pub fn run(args: AdaptArgs) -> anyhow::Result<()> {
    let base = args.plant.load()?;
    let inputs =
        super::RecordingArgs::read(&args.recording, args.holdout.as_deref(), &args.experiment)?;
    let train = args.training.resolve(smagrip::adapt::default_training)?;
    let old = args.controller.model.load()?;
    let settings = args.controller.settings()?;
    anyhow::ensure!(
        args.trusted_holdout_rmse_c.is_finite() && args.trusted_holdout_rmse_c > 0.0,
        "--trusted-holdout-rmse-c must be a positive number of °C, not {}",
        args.trusted_holdout_rmse_c
    );
    let opts = AdaptOptions {
        sysid: SysidOptions {
            room_per_experiment: args.room_per_experiment,
            ..SysidOptions::default()
        },
        train,
        eval_seed: 1,
        controllers: settings,
        trusted_holdout_rmse_c: args.trusted_holdout_rmse_c,
    };

    // Progress: a bar on a terminal, a line every 10 % of training otherwise.
    let tty = std::io::stderr().is_terminal();
    let bar = ProgressBar::new(opts.train.episodes as u64);
    if tty {
        bar.set_style(
            ProgressStyle::with_template(
                "training {elapsed_precise} [{bar:30}] {pos}/{len} episodes  {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = std::time::Instant::now();
    let recordings = inputs.as_recordings();
    let mut adapted = adapt(&recordings, &base, Some(&old), &opts, |stage| match stage {
        Stage::Identifying => eprintln!("[1/3] identifying the plant (sysid) …"),
        Stage::Identified { effects } => eprintln!(
            "[1/3] identified in {:.1} s: {}",
            started.elapsed().as_secs_f64(),
            if effects.is_empty() {
                "no missing physics".to_owned()
            } else {
                effects.join(", ")
            }
        ),
        Stage::Training { log, episodes } => {
            if log.episode == 0 {
                eprintln!("[2/3] training the DQN on the improved plant ({episodes} episodes) …");
            }
            bar.set_message(format!("return {:>8.1}", log.episode_return));
            bar.inc(1);
            let done = log.episode + 1;
            if !tty && (done * 10 / episodes.max(1) != log.episode * 10 / episodes.max(1)) {
                eprintln!(
                    "[2/3] {done}/{episodes} episodes ({:.0} s)",
                    started.elapsed().as_secs_f64()
                );
            }
        }
        Stage::Evaluating { controller } => {
            bar.finish_and_clear();
            eprintln!("[3/3] evaluating {controller} on the improved plant …");
        }
    })?;
    adapted.analysis.report.spring = args.spring.clone();
    let name = args.recording.display().to_string();
    write_all(&mut adapted, &args.out, &name)?;
    println!("{}", comparison_table(&adapted.compared));
    println!(
        "{}\n",
        smagrip::adapt::choice_sentence(&adapted).replace("**", "")
    );
    println!(
        "written to {} in {:.0} s: load it with `smagrip serve --model {}/dqn.onnx --plant {}/improved-plant.toml`",
        args.out.display(),
        adapted.total_s,
        args.out.display(),
        args.out.display()
    );
    Ok(())
}
