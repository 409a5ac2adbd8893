//! `smagrip adapt`: from a recording of the gripper at hand to a controller
//! trained for it, in one procedure — the path from "sysid found the physics"
//! to "the gripper is controlled better".
//!
//! 1. **Identify**: [`crate::sysid::analyse_with_progress`] calibrates the
//!    model to the recording (and any experiments on the same gripper) and
//!    names the missing physics; its improved plant is the model of this gripper.
//! 2. **Train**: the DQN (the shipped model's configuration: history
//!    observation, Double DQN, n-step) on that plant, randomised over what the
//!    identification left uncertain — h, heat capacity and ambient by the fit's
//!    standard errors (never less than a floor), the identified effects
//!    jittered by their relative uncertainty, and the effects it did *not*
//!    name switched on at random, because an identification can miss one.
//! 3. **Compare**: the protocol of `smagrip eval` on the improved plant for the
//!    old DQN, the new one (run from the exported ONNX bytes, so the artifact
//!    itself is what is measured), PID and the MPC on the same plant file.
//!
//! 4. **Choose**: the DQN that scores better on the improved plant
//!    ([`comparison_score`]) is the one written as `dqn.onnx` — the new one,
//!    unless the previous model does better on the model of this gripper, or
//!    the new one better by less than that model's own held-out RMSE (a lead
//!    inside what the model gets wrong ranks nothing), in which case the
//!    previous one is kept and the new one is written beside it as
//!    `dqn-trained.onnx`. The choice is made on the improved plant only
//!    (the recording's model), never on anything adapt was not given — and
//!    only when that plant predicts the held-out data to within
//!    [`AdaptOptions::trusted_holdout_rmse_c`]: a model that misses the
//!    recording by more than the figures being compared cannot rank two
//!    controllers on them, so then the previous model is kept.
//!
//! [`write_all`] then writes the model, its card, the plant file, sysid's
//! report and a Markdown report with the before/after table and figures.

use crate::control::{Controller, ControllerKind, ControllerSettings};
use crate::controllers::{ControllerError, ControllerFactory};
use crate::dqn::card::ModelCard;
use crate::dqn::env::{EffectRandomization, Randomization};
use crate::dqn::inference::{DqnModel, InferenceError};
use crate::dqn::onnx;
use crate::dqn::train::{EpisodeLog, TrainConfig, TrainError, TrainOutcome, train};
use crate::eval::{EvalReport, Protocol, evaluate};
use crate::plant::PlantParams;
use crate::recording::RecordingRow;
use crate::sysid::{Analysis, Recordings, SysidError, SysidOptions, analyse_with_progress, report};
use std::fmt::Write as _;
use std::path::Path;

/// The training adapt runs unless told otherwise: the shipped model's
/// configuration on 600 episodes of 200 s instead of 1000 of 300 s, so that
/// the whole procedure fits in ten minutes on two cores (docs/benchmarks.md).
pub fn default_training() -> TrainConfig {
    let shipped = TrainConfig::default();
    TrainConfig {
        episodes: 600,
        env: crate::dqn::env::EnvConfig {
            max_steps: 400,
            ..shipped.env
        },
        ..shipped
    }
}

/// The longest RK4 sub-step training integrates the identified plant with
/// (sysid fits with the same; the model still shortens it below 0.4 × its
/// fastest time constant). Evaluation keeps the plant file's own bound.
pub const TRAINING_SUBSTEP_S: f64 = 0.25;

/// What adapt is told.
#[derive(Debug, Clone)]
pub struct AdaptOptions {
    pub sysid: SysidOptions,
    /// Training configuration; its `randomize` is replaced by the identified uncertainty's.
    pub train: TrainConfig,
    /// Seed of the comparison's sensor noise.
    pub eval_seed: u64,
    /// Controller tuning for PID and the MPC in the comparison.
    pub controllers: ControllerSettings,
    /// The improved plant's held-out RMSE up to which the comparison on it may
    /// replace the previous DQN, °C ([`DEFAULT_TRUSTED_HOLDOUT_RMSE_C`]).
    pub trusted_holdout_rmse_c: f64,
}

/// The default of [`AdaptOptions::trusted_holdout_rmse_c`]: 0.5 °C, the
/// overshoot issue #11 allows — a model that mispredicts the held-out part of
/// the recording by more than that cannot tell which controller overshoots less.
pub const DEFAULT_TRUSTED_HOLDOUT_RMSE_C: f64 = 0.5;

/// Where adapt is, for a progress display.
#[derive(Debug, Clone)]
pub enum Stage<'a> {
    Identifying,
    Identified {
        effects: Vec<String>,
    },
    Training {
        log: &'a EpisodeLog,
        episodes: usize,
    },
    Evaluating {
        controller: &'a str,
    },
}

/// One controller's line of the comparison.
#[derive(Debug, Clone)]
pub struct Compared {
    pub name: String,
    pub report: EvalReport,
    pub tracking: Vec<RecordingRow>,
}

/// How one controller did on the improved plant, as one number (lower is
/// better, °C): both steady-state errors, the worst overshoot, the tracking
/// error, and 1 °C for every tracking step that never settled. It weighs
/// overshoot as much as error because on this spring the overshoot is what a
/// grasp feels.
pub fn comparison_score(r: &EvalReport) -> f64 {
    let s = &r.summary;
    let t = &r.tracking;
    s.sse_below_50_c
        + s.sse_50_to_70_c
        + s.max_overshoot_c
        + t.mae_c
        + t.steps.saturating_sub(t.steps_settled) as f64
}

/// The [`comparison_score`] of the controller named `name` in the comparison.
fn score_of(compared: &[Compared], name: &str) -> Option<f64> {
    compared
        .iter()
        .find(|c| c.name == name)
        .map(|c| comparison_score(&c.report))
}

/// Which DQN adapt writes as `dqn.onnx`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chosen {
    /// The model trained on the improved plant.
    Trained,
    /// The model adapt started from: it scored better on the improved plant,
    /// or the trained one better by no more than the replacement margin.
    Previous,
    /// The model adapt started from: the improved plant predicts the recording
    /// too poorly for the comparison on it to replace it.
    PreviousUntrusted,
}

/// Everything adapt produced.
pub struct Adapted {
    pub analysis: Analysis,
    pub plant: PlantParams,
    pub config: TrainConfig,
    pub outcome: TrainOutcome,
    /// The trained model's card and ONNX bytes.
    pub card: ModelCard,
    pub onnx: Vec<u8>,
    /// The model adapt started from, when there was one.
    pub previous: Option<DqnModel>,
    pub compared: Vec<Compared>,
    /// [`AdaptOptions::trusted_holdout_rmse_c`] of the run.
    pub trusted_holdout_rmse_c: f64,
    pub train_s: f64,
    pub total_s: f64,
}

impl Adapted {
    /// Which DQN is written as `dqn.onnx`: the previous one when the improved
    /// plant predicts the recording too poorly to judge by, or when the
    /// trained one does not score better on it by more than
    /// [`Adapted::replacement_margin_c`].
    pub fn chosen(&self) -> Chosen {
        choose(
            self.previous
                .as_ref()
                .and(score_of(&self.compared, PREVIOUS_DQN)),
            score_of(&self.compared, ADAPTED_DQN),
            self.previous.is_some() && !self.model_is_trusted(),
            self.replacement_margin_c(),
        )
    }

    /// How much better than the previous model the trained one must score to
    /// replace it: the improved plant's held-out RMSE, °C. A smaller lead is
    /// inside what the model of the gripper gets wrong, so it cannot say
    /// which of two controllers is better on the gripper itself.
    pub fn replacement_margin_c(&self) -> f64 {
        self.model_holdout_rmse_c()
    }

    /// The improved plant's held-out RMSE, °C.
    pub fn model_holdout_rmse_c(&self) -> f64 {
        self.analysis.report.improved.holdout_rmse_c
    }

    /// Whether the improved plant predicts the held-out data well enough for
    /// the comparison on it to decide (a NaN error is not).
    pub fn model_is_trusted(&self) -> bool {
        self.model_holdout_rmse_c() <= self.trusted_holdout_rmse_c
    }
}

/// The choice of [`Adapted::chosen`], from the two scores on the improved
/// plant (`previous`: `None` when adapt started from no model), whether that
/// plant is too poor a model to decide by, and the lead the trained model
/// needs to replace the previous one.
fn choose(
    previous: Option<f64>,
    trained: Option<f64>,
    untrusted: bool,
    replacement_margin_c: f64,
) -> Chosen {
    if untrusted {
        return Chosen::PreviousUntrusted;
    }
    match (previous, trained) {
        (Some(previous), Some(trained)) if trained > previous - replacement_margin_c => {
            Chosen::Previous
        }
        _ => Chosen::Trained,
    }
}

/// The names of the two DQNs in the comparison.
pub const PREVIOUS_DQN: &str = "previous DQN";
pub const ADAPTED_DQN: &str = "adapted DQN";

/// Why adapt stopped.
#[derive(Debug, thiserror::Error)]
pub enum AdaptError {
    #[error("identification failed: {0}")]
    Sysid(#[from] SysidError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error("the adapted model cannot run: {0}")]
    Inference(#[from] InferenceError),
    #[error("cannot build a controller for the comparison: {0}")]
    Controller(#[from] ControllerError),
    #[error(transparent)]
    Report(#[from] report::ReportError),
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
}

/// `2σ / |value|`, clamped to `[lo, hi]`; `lo` when the value is unknown.
fn relative_spread(value: Option<f64>, std: Option<f64>, lo: f64, hi: f64) -> f64 {
    match (value, std) {
        (Some(v), Some(s)) if v.abs() > 1e-12 && s.is_finite() => (2.0 * s / v.abs()).clamp(lo, hi),
        _ => lo,
    }
}

/// Domain randomisation over what the identification left uncertain (see the module doc).
pub fn randomization_for(analysis: &Analysis) -> Randomization {
    let r = &analysis.report;
    let get = |k: &str| r.nominal.params.get(k).copied();
    let std = |k: &str| r.nominal.uncertainty.get(k).copied();
    let h_rel = relative_spread(
        get("conductance_fan_off_w_per_k"),
        std("conductance_fan_off_w_per_k"),
        0.1,
        0.3,
    )
    .max(relative_spread(
        get("conductance_fan_on_w_per_k"),
        std("conductance_fan_on_w_per_k"),
        0.1,
        0.3,
    ));
    let heat_capacity_rel = relative_spread(
        get("heat_capacity_j_per_k"),
        std("heat_capacity_j_per_k"),
        0.1,
        0.3,
    );
    let ambient_c = analysis.improved.plant.environment.ambient_c;
    let ambient_spread = (2.0 * std("ambient_c").unwrap_or(1.0)).clamp(2.0, 6.0);
    let noise_c = r.noise_c.max(0.01);
    let effect_rel = r
        .findings
        .iter()
        .flat_map(|f| {
            f.params
                .iter()
                .map(|(k, v)| relative_spread(Some(*v), f.uncertainty.get(k).copied(), 0.15, 0.5))
        })
        .fold(0.15, f64::max);
    Randomization {
        h_rel,
        // Heater power is measured electrically, not fitted (docs/sysid.md).
        power_rel: 0.1,
        heat_capacity_rel,
        ambient_min_c: ambient_c - ambient_spread,
        ambient_max_c: ambient_c + ambient_spread,
        noise_std_min_c: 0.5 * noise_c,
        noise_std_max_c: 2.0 * noise_c,
        effects: Some(EffectRandomization {
            base_jitter_rel: Some(effect_rel),
            ..EffectRandomization::default()
        }),
    }
}

/// Run the whole procedure. `old` is the model in use before (compared, not changed).
pub fn adapt(
    recordings: &Recordings<'_>,
    base: &PlantParams,
    old: Option<&DqnModel>,
    opts: &AdaptOptions,
    mut progress: impl FnMut(Stage<'_>),
) -> Result<Adapted, AdaptError> {
    let started = std::time::Instant::now();
    progress(Stage::Identifying);
    let analysis = analyse_with_progress(recordings, base, &opts.sysid, &mut |_| {})?;
    let plant = analysis.improved.plant.clone();
    progress(Stage::Identified {
        effects: plant
            .effects
            .active()
            .iter()
            .map(|k| k.to_string())
            .collect(),
    });

    let mut config = opts.train.clone();
    config.randomize = Some(randomization_for(&analysis));
    let mut training_plant = plant.clone();
    training_plant.integrator.max_substep_s = training_plant
        .integrator
        .max_substep_s
        .max(TRAINING_SUBSTEP_S);
    let train_started = std::time::Instant::now();
    let episodes = config.episodes;
    let outcome = train(&training_plant, &config, |log| {
        progress(Stage::Training { log, episodes })
    })?;
    let train_s = train_started.elapsed().as_secs_f64();

    let protocol = Protocol::default();
    let mut compared = Vec::new();
    let mut run = |name: &str,
                   make: &mut dyn FnMut() -> Result<Box<dyn Controller>, AdaptError>|
     -> Result<(), AdaptError> {
        progress(Stage::Evaluating { controller: name });
        let (report, recordings) = evaluate(&plant, opts.eval_seed, &protocol, make)?;
        compared.push(Compared {
            name: name.to_owned(),
            report,
            tracking: recordings.tracking.rows,
        });
        Ok(())
    };
    if let Some(old) = old {
        run(PREVIOUS_DQN, &mut || {
            Ok(Box::new(old.controller(opts.controllers.dqn)?) as Box<dyn Controller>)
        })?;
    }
    // The summary the card carries is the new model's on the improved plant; evaluate
    // the candle network for it first, then the exported bytes through ONNX.
    let (card_eval, _) = evaluate(&plant, opts.eval_seed, &protocol, || {
        crate::dqn::train::CandleController::new(
            &outcome.weights,
            config.observation,
            config.scaling,
        )
        .map(|c| Box::new(c) as Box<dyn Controller>)
    })?;
    let card = ModelCard::new(&config, &plant, &outcome, &card_eval.summary);
    let doc = format!(
        "smagrip DQN adapted by `smagrip adapt` (seed {}, {} episodes, observation {})",
        config.seed,
        config.episodes,
        config.observation.name()
    );
    let bytes = onnx::export(&outcome.weights, &card.metadata(), &doc);
    let adapted_model = DqnModel::from_bytes(bytes.clone(), "<adapted dqn.onnx>")?;
    run(ADAPTED_DQN, &mut || {
        Ok(Box::new(adapted_model.controller(opts.controllers.dqn)?) as Box<dyn Controller>)
    })?;
    let factory = ControllerFactory::new(opts.controllers, None).with_model_plant(plant.clone());
    for kind in [ControllerKind::Pid, ControllerKind::Mpc] {
        let name = kind.to_string().to_uppercase();
        run(&name, &mut || Ok(factory.build(kind)?))?;
    }
    Ok(Adapted {
        analysis,
        plant,
        config,
        outcome,
        card,
        onnx: bytes,
        previous: old.cloned(),
        compared,
        trusted_holdout_rmse_c: opts.trusted_holdout_rmse_c,
        train_s,
        total_s: started.elapsed().as_secs_f64(),
    })
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), AdaptError> {
    std::fs::write(path, bytes).map_err(|source| AdaptError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// The before/after table, one line per controller, on the improved plant.
pub fn comparison_table(compared: &[Compared]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| controller | SSE < 50 °C | SSE 50–70 °C | max overshoot | tracking settled | tracking MAE | switches/min (steady) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for c in compared {
        let m = &c.report.summary;
        let t = &c.report.tracking;
        let _ = writeln!(
            s,
            "| {} | {:.3} °C | {:.3} °C | {:.2} °C | {}/{} | {:.2} °C | {:.1} |",
            c.name,
            m.sse_below_50_c,
            m.sse_50_to_70_c,
            m.max_overshoot_c,
            t.steps_settled,
            t.steps,
            t.mae_c,
            m.mean_switches_per_min
        );
    }
    s
}

/// The Markdown report.
pub fn markdown(a: &Adapted, recording_name: &str) -> String {
    let r = &a.analysis.report;
    let mut s = String::new();
    let _ = writeln!(s, "# Adaptation report\n");
    let _ = writeln!(
        s,
        "Recording `{recording_name}`{} ({} samples fitted, {} held out). Whole run {:.0} s, of which training {:.0} s.\n",
        r.spring.as_ref().map_or(String::new(), |s| format!(
            " of spring `{s}`: the result is that spring's `plant` and `model` in `[[springs]]`"
        )),
        r.samples,
        r.holdout_samples,
        a.total_s,
        a.train_s
    );
    let _ = writeln!(s, "## 1. What the identification found\n");
    if r.findings.is_empty() {
        let _ = writeln!(
            s,
            "No missing physics named: the calibrated nominal model is the plant (held-out RMSE {:.3} °C).\n",
            r.improved.holdout_rmse_c
        );
    } else {
        for f in &r.findings {
            let _ = writeln!(s, "- **{}**: {}", f.effect, f.evidence);
        }
        let _ = writeln!(
            s,
            "\nHeld-out RMSE {:.3} °C (calibrated nominal model) → {:.3} °C (improved). Details: [sysid/report.md](sysid/report.md); the plant file: [improved-plant.toml](improved-plant.toml).\n",
            r.nominal.holdout_rmse_c, r.improved.holdout_rmse_c
        );
    }
    let _ = writeln!(s, "## 2. Training\n");
    let rz = a.config.randomize.as_ref();
    let _ = writeln!(
        s,
        "DQN, observation `{}` ({} inputs), {} episodes, seed {}, Double DQN {}, {}-step returns; checkpoint of episode {} kept. Randomised per episode around the improved plant: h ±{:.0} %, heat capacity ±{:.0} %, heater power ±{:.0} %, ambient {:.1}–{:.1} °C, identified effects jittered ±{:.0} %, the others switched on at random. Learning curve: ![learning curve](dqn.learning-curve.svg)\n",
        a.config.observation.name(),
        a.config.observation.dim(),
        a.config.episodes,
        a.config.seed,
        if a.config.double_dqn { "on" } else { "off" },
        a.config.n_step,
        a.outcome.best_episode,
        rz.map_or(0.0, |r| r.h_rel * 100.0),
        rz.map_or(0.0, |r| r.heat_capacity_rel * 100.0),
        rz.map_or(0.0, |r| r.power_rel * 100.0),
        rz.map_or(0.0, |r| r.ambient_min_c),
        rz.map_or(0.0, |r| r.ambient_max_c),
        rz.and_then(|r| r.effects)
            .and_then(|e| e.base_jitter_rel)
            .map_or(0.0, |j| j * 100.0),
    );
    let _ = writeln!(
        s,
        "## 3. Before and after, on the improved plant\n\nThe protocol of `smagrip eval` (8 setpoints, 300 s settle + 300 s window, the tracking staircase) on `improved-plant.toml`, sensor-noise seed {}.\n",
        a.compared.first().map_or(1, |c| c.report.seed)
    );
    s.push_str(&comparison_table(&a.compared));
    let _ = writeln!(s);
    let _ = writeln!(s, "{}\n", choice_sentence(a));
    for c in &a.compared {
        let file = figure_name(&c.name);
        let _ = writeln!(s, "- {}: ![{} tracking]({file})", c.name, c.name);
    }
    let _ = writeln!(
        s,
        "\n## Using it\n\n```sh\nsmagrip serve --model {dir}/dqn.onnx --plant {dir}/improved-plant.toml\nsmagrip serve --controller mpc --plant {dir}/improved-plant.toml   # the model-predictive controller on the same model\n```\n\nThese figures are on the *model* of the gripper; measure on the gripper itself before trusting them (a new recording through `smagrip sysid --holdout` tells how well the model predicts it).",
        dir = "DIR"
    );
    s
}

/// What `dqn.onnx` is, and why (the report and the command line say it).
pub fn choice_sentence(a: &Adapted) -> String {
    let score = |name| score_of(&a.compared, name).unwrap_or(f64::NAN);
    let (previous, trained) = (score(PREVIOUS_DQN), score(ADAPTED_DQN));
    match (a.chosen(), a.previous.is_some()) {
        (Chosen::PreviousUntrusted, _) => format!(
            "**`dqn.onnx` is the previous model**: the improved plant predicts the held-out data with {rmse:.3} °C RMS error, more than the {limit:.2} °C up to which its comparison may replace a model (`--trusted-holdout-rmse-c`), so adapt keeps the previous one whatever the scores (previous {previous:.3}, newly trained {trained:.3}; lower is better). The newly trained model is `dqn-trained.onnx` (card `dqn-trained.card.json`); identify from a better recording (`smagrip excite` proposes one) before trusting either ranking.",
            rmse = a.model_holdout_rmse_c(),
            limit = a.trusted_holdout_rmse_c
        ),
        (Chosen::Previous, _) if trained <= previous => format!(
            "**`dqn.onnx` is the previous model**: on the improved plant the newly trained model scores {trained:.3} against the previous model's {previous:.3} (score: both steady-state errors + worst overshoot + tracking MAE + 1 per unsettled step, °C; lower is better), a lead of {lead:.3} °C, less than the improved plant's own held-out RMSE ({margin:.3} °C) that a new model must beat the previous one by to replace it, so adapt keeps the previous one. The newly trained model is `dqn-trained.onnx` (card `dqn-trained.card.json`).",
            lead = previous - trained,
            margin = a.replacement_margin_c()
        ),
        (Chosen::Previous, _) => format!(
            "**`dqn.onnx` is the previous model**: on the improved plant it scores {previous:.3} against the newly trained model's {trained:.3} (score: both steady-state errors + worst overshoot + tracking MAE + 1 per unsettled step, °C; lower is better), so adapt keeps it. The newly trained model is `dqn-trained.onnx` (card `dqn-trained.card.json`)."
        ),
        (Chosen::Trained, true) => format!(
            "**`dqn.onnx` is the newly trained model**: on the improved plant it scores {trained:.3} against the previous model's {previous:.3} (score: both steady-state errors + worst overshoot + tracking MAE + 1 per unsettled step, °C; lower is better)."
        ),
        (Chosen::Trained, false) => "`dqn.onnx` is the newly trained model.".to_owned(),
    }
}

fn figure_name(controller: &str) -> String {
    format!(
        "tracking-{}.svg",
        controller.to_lowercase().replace(' ', "-")
    )
}

/// Write everything into `dir`: `dqn.onnx`, `dqn.card.json`,
/// `improved-plant.toml`, `sysid/`, `report.md`, figures, the training log.
pub fn write_all(a: &mut Adapted, dir: &Path, recording_name: &str) -> Result<(), AdaptError> {
    std::fs::create_dir_all(dir).map_err(|source| AdaptError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let card_text =
        |card: &ModelCard| serde_json::to_string_pretty(card).unwrap_or_default() + "\n";
    match (a.chosen(), &a.previous) {
        (Chosen::Previous | Chosen::PreviousUntrusted, Some(previous)) => {
            write(&dir.join("dqn.onnx"), previous.bytes())?;
            write(
                &dir.join("dqn.card.json"),
                card_text(previous.card()).as_bytes(),
            )?;
            write(&dir.join("dqn-trained.onnx"), &a.onnx)?;
            write(
                &dir.join("dqn-trained.card.json"),
                card_text(&a.card).as_bytes(),
            )?;
        }
        _ => {
            write(&dir.join("dqn.onnx"), &a.onnx)?;
            write(&dir.join("dqn.card.json"), card_text(&a.card).as_bytes())?;
        }
    }
    write(
        &dir.join("improved-plant.toml"),
        report::plant_file_text(&a.analysis).as_bytes(),
    )?;
    report::write_all(&mut a.analysis, &dir.join("sysid"))?;
    let log_path = dir.join("dqn.training-log.csv");
    crate::dqn::train::write_log(&log_path, &a.outcome.log).map_err(|source| AdaptError::Io {
        path: log_path.display().to_string(),
        source,
    })?;
    let returns: Vec<f64> = a.outcome.log.iter().map(|e| e.episode_return).collect();
    crate::plot::learning_curve(&dir.join("dqn.learning-curve.svg"), &returns, 25)?;
    for c in &a.compared {
        crate::plot::trajectory(
            &dir.join(figure_name(&c.name)),
            &format!("{}: dynamic setpoint tracking (improved plant)", c.name),
            &c.tracking,
        )?;
    }
    write(
        &dir.join("report.md"),
        markdown(a, recording_name).as_bytes(),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trained_model_replaces_the_previous_one_only_by_more_than_the_margin() {
        // Lower scores are better; the margin is the improved plant's held-out RMSE.
        assert_eq!(choose(Some(2.0), Some(1.0), false, 0.1), Chosen::Trained);
        assert_eq!(choose(Some(2.0), Some(1.95), false, 0.1), Chosen::Previous);
        assert_eq!(choose(Some(1.0), Some(2.0), false, 0.1), Chosen::Previous);
        assert_eq!(
            choose(Some(2.0), Some(1.0), true, 0.1),
            Chosen::PreviousUntrusted
        );
        // Nothing to keep: the trained model, whatever its score.
        assert_eq!(choose(None, Some(5.0), false, 0.1), Chosen::Trained);
        // A comparison that did not run for the trained model keeps nothing back.
        assert_eq!(choose(Some(1.0), None, false, 0.1), Chosen::Trained);
    }
}
