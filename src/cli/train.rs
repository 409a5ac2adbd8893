//! `smagrip train`: the paper's DQN training in the simulator, then ONNX export.

use super::{PlantArg, TrainingArg};
use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use smagrip::control::Controller;
use smagrip::dqn::card::ModelCard;
use smagrip::dqn::env::{EffectRandomization, Randomization};
use smagrip::dqn::observation::ObservationSpec;
use smagrip::dqn::onnx;
use smagrip::dqn::spec::GoalMode;
use smagrip::dqn::train::{CandleController, TrainConfig, train};
use smagrip::eval::{Protocol, evaluate};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct TrainArgs {
    #[command(flatten)]
    pub training: TrainingArg,
    /// `hold` (default: reward every step in the band) or `terminate` (the paper: end the episode on reaching it).
    #[arg(long, value_enum)]
    pub goal_mode: Option<GoalMode>,
    /// Domain randomisation: a new plant per episode (ranges in docs/training.md).
    #[arg(long)]
    pub randomize: bool,
    /// Domain randomisation including the plant model's effect terms (sensor lag, actuation
    /// delay, latent heat, …) at random strengths; implies --randomize.
    #[arg(long)]
    pub randomize_effects: bool,
    /// What the network sees: `history` (default: [e, ė] + setpoint, error integral,
    /// low-passed duty, last applied actions) or `paper` ([e, ė]; without --config this
    /// is the paper's whole set-up, as models/dqn-paper.onnx was trained; docs/training.md).
    #[arg(long, value_enum)]
    pub observation: Option<ObservationChoice>,
    #[command(flatten)]
    pub plant: PlantArg,
    /// Output directory.
    #[arg(long, default_value = "models")]
    pub out: PathBuf,
    /// File stem of the outputs: NAME.onnx, NAME.card.json, NAME.training-log.csv, NAME.learning-curve.svg.
    #[arg(long, default_value = "dqn")]
    pub name: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObservationChoice {
    Paper,
    History,
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let mut cfg = args.training.resolve(|| match args.observation {
        // The paper's whole set-up, not just its observation (reproduces models/dqn-paper.onnx).
        Some(ObservationChoice::Paper) => TrainConfig::paper(),
        _ => TrainConfig::default(),
    })?;
    if let Some(m) = args.goal_mode {
        cfg.reward.goal_mode = m;
    }
    if (args.randomize || args.randomize_effects) && cfg.randomize.is_none() {
        cfg.randomize = Some(Randomization::default());
    }
    if args.randomize_effects
        && let Some(r) = cfg.randomize.as_mut()
        && r.effects.is_none()
    {
        r.effects = Some(EffectRandomization::default());
    }
    match args.observation {
        Some(ObservationChoice::Paper) => cfg.observation = ObservationSpec::Paper,
        Some(ObservationChoice::History) if cfg.observation == ObservationSpec::Paper => {
            cfg.observation = ObservationSpec::history()
        }
        _ => {}
    }
    cfg.observation
        .validate()
        .map_err(|e| anyhow::anyhow!("invalid training config: {e}"))?;
    let plant = args.plant.load()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    let bar = ProgressBar::new(cfg.episodes as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} episodes  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let outcome = train(&plant, &cfg, |e| {
        bar.set_message(format!(
            "return {:>8.1}  ε {:.3}  loss {:.3}",
            e.episode_return, e.epsilon, e.mean_loss
        ));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let train_s = started.elapsed().as_secs_f64();

    let (report, recordings) = evaluate(&plant, 1, &Protocol::default(), || {
        CandleController::new(&outcome.weights, cfg.observation, cfg.scaling)
            .map(|c| Box::new(c) as Box<dyn Controller>)
    })?;
    let card = ModelCard::new(&cfg, &plant, &outcome, &report.summary);
    let doc = format!(
        "smagrip DQN (Dang et al. 2026, Section 2.3), seed {}, {} episodes, goal mode {:?}{}",
        cfg.seed,
        cfg.episodes,
        cfg.reward.goal_mode,
        if cfg.randomize.is_some() {
            ", domain-randomised"
        } else {
            ""
        }
    );
    let bytes = onnx::export(&outcome.weights, &card.metadata(), &doc);

    let path = |ext: &str| args.out.join(format!("{}.{ext}", args.name));
    std::fs::write(path("onnx"), &bytes)
        .with_context(|| format!("writing {}", path("onnx").display()))?;
    std::fs::write(
        path("card.json"),
        serde_json::to_string_pretty(&card)? + "\n",
    )?;
    smagrip::dqn::train::write_log(&path("training-log.csv"), &outcome.log)
        .with_context(|| format!("writing {}", path("training-log.csv").display()))?;
    let returns: Vec<f64> = outcome.log.iter().map(|e| e.episode_return).collect();
    smagrip::plot::learning_curve(&path("learning-curve.svg"), &returns, 25)?;
    smagrip::plot::trajectory(
        &path("tracking.svg"),
        "DQN: dynamic setpoint tracking (simulation)",
        &recordings.tracking.rows,
    )?;

    tracing::info!(
        train_s,
        episodes = cfg.episodes,
        env_steps = outcome.env_steps,
        gradient_steps = outcome.gradient_steps,
        gradient_steps_per_s = outcome.gradient_steps as f64 / train_s,
        checkpoint_episode = outcome.best_episode,
        "training finished"
    );
    println!("model written to {}", path("onnx").display());
    print!("{}", report.to_table());
    Ok(())
}
