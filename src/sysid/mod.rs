//! `smagrip sysid`: where simulation and reality differ, and which physics is missing.
//!
//! The paper's sim-to-real transfer rests on its identified thermal
//! parameters (its §4.3), and its first-order model leaves out much of what a
//! real SMA spring does. Given a real recording this module:
//!
//! 1. **calibrates** the nominal model (heat capacity, heater power, h·A fan
//!    off and on, ambient) by least squares on the *open-loop replay* of the
//!    recorded actuations ([`replay`], [`lm`]), and reports its RMSE on the
//!    recording and on held-out data (a second recording, or the last 30 % of
//!    this one); recordings of the experiments [`crate::experiment`] proposes
//!    are fitted together with it, each replayed from its own start, so an
//!    effect the session could not tell apart can be named from both;
//! 2. **locates** the mismatch: the calibrated model's residuals by regime
//!    ([`regimes`]) and a description in words of where they concentrate;
//! 3. **names** it: every candidate term of [`crate::plant::effects`] is fitted
//!    on top of the current model (nominal parameters and every kept effect
//!    free too), and [`select`] keeps what passes its gates against
//!    over-naming — greedy forward selection, pairs when no single term
//!    passes, a backward pass, and every candidate at once when the search
//!    ends far from the noise; its module documentation has the rules. Data
//!    the nominal model already explains yields no findings;
//! 4. **models** it: the improved plant is an ordinary plant file, loadable
//!    with `--plant` by sim, eval, train and serve ([`report`] writes it with
//!    a Markdown report, SVG figures and JSON).
//!
//! `docs/sysid.md` has the method, the proof on concealed-effect recordings
//! from [`crate::synth`] and the retrained-DQN comparison.
//!
//! Layout: [`candidates`] (one row per candidate term: mechanism, parameters,
//! starting grid, plant-file mapping), [`space`] (θ ↔ plant file), [`fit`]
//! (data split, replayed residuals, one LM fit and its scores), [`select`]
//! (the gates and the search), [`verdict`] (what the recording can tell about
//! each candidate), [`regimes`] (residuals by regime), [`predict`] (the
//! held-out prediction from the MPC's observer), [`report`]
//! and [`figures`] (plant file, Markdown, SVG); this file runs them in order.

pub mod candidates;
pub mod figures;
pub mod fit;
pub mod lm;
pub mod predict;
pub mod regimes;
pub mod replay;
pub mod report;
pub mod select;
pub mod space;
pub mod verdict;

pub use fit::{ModelFit, noise_level_c};
pub use select::CandidateTrial;
pub use verdict::{Verdict, VerdictKind};

use crate::plant::{EffectKind, PlantParams};
use crate::recording::Recording;
use candidates::candidate;
use fit::{Data, Fitter};
use regimes::RegimeStat;
use replay::Trace;
use serde::Serialize;
use space::Space;
use std::collections::BTreeMap;
use std::time::Instant;

/// Settings of one analysis.
#[derive(Debug, Clone)]
pub struct SysidOptions {
    /// Without a held-out recording, the last this fraction of the recording is held out.
    pub holdout_fraction: f64,
    /// Smallest relative held-out RMSE reduction that counts as significant.
    pub min_holdout_gain: f64,
    /// Candidates to try.
    pub candidates: Vec<EffectKind>,
    /// RK4 sub-step bound used while fitting (accuracy vs speed; the plant
    /// file written keeps the base plant's own bound).
    pub fit_substep_s: f64,
    /// Each experiment recording ran in a room of its own temperature: fit
    /// one offset from the session's room per experiment (`--room-per-experiment`).
    /// Off, all recordings share one room.
    pub room_per_experiment: bool,
    /// Refit the base plant's own effects, from its values, instead of
    /// searching (`--refit`): the same gripper's model on a new recording, or
    /// a structure the lab already knows. The verdicts still cover every
    /// other candidate.
    pub refit: bool,
}

impl Default for SysidOptions {
    fn default() -> Self {
        SysidOptions {
            holdout_fraction: 0.3,
            min_holdout_gain: 0.10,
            candidates: EffectKind::ALL.to_vec(),
            fit_substep_s: 0.25,
            room_per_experiment: false,
            refit: false,
        }
    }
}

/// An analysis that cannot run.
#[derive(Debug, thiserror::Error)]
pub enum SysidError {
    #[error("the recording has {0} usable samples; at least 200 are needed to fit and hold out")]
    TooShort(usize),
    #[error("the recording never heats (duty is 0 throughout): nothing identifies heater power")]
    NoExcitation,
    #[error("experiment recording {index} has {usable} usable samples; at least 20 are needed")]
    ExperimentTooShort { index: usize, usable: usize },
    #[error("--refit needs a plant file with effects to refit; this one has none")]
    NothingToRefit,
}

/// What one analysis is given.
#[derive(Debug, Clone, Copy)]
pub struct Recordings<'a> {
    /// The session: fitted, and its last part held out unless `holdout` is given.
    pub session: &'a Recording,
    /// A second recording of the same gripper to score on.
    pub holdout: Option<&'a Recording>,
    /// Recordings of experiments on the same gripper (`smagrip excite`): fitted
    /// together with the session, each replayed from its own start, and each
    /// one's last part held out with the session's.
    pub experiments: &'a [Recording],
}

/// How well a model replays one of the fitted recordings.
#[derive(Debug, Clone, Serialize)]
pub struct FittedRecording {
    /// `session` or `experiment N` (1-based, in the order given).
    pub recording: String,
    /// Samples fitted, and their RMSE under the calibrated nominal and the improved model.
    pub samples: usize,
    pub nominal_rmse_c: f64,
    pub improved_rmse_c: f64,
    /// Samples held out (a separate held-out recording counts as the session's), and their RMSE.
    pub holdout_samples: usize,
    pub nominal_holdout_rmse_c: f64,
    pub improved_holdout_rmse_c: f64,
    /// With `room_per_experiment`, an experiment's room relative to the session's
    /// under the improved model, °C, and its standard error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub room_offset_c: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub room_offset_std_c: Option<f64>,
}

/// A named missing mechanism.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    pub effect: EffectKind,
    pub params: BTreeMap<String, f64>,
    /// One standard error per parameter (widened for correlated residuals).
    pub uncertainty: BTreeMap<String, f64>,
    pub evidence: String,
    /// Held-out RMSE once this effect was added.
    pub holdout_rmse_c: f64,
}

/// Parameters and scores of a model in the report.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSummary {
    pub params: BTreeMap<String, f64>,
    pub uncertainty: BTreeMap<String, f64>,
    pub rmse_c: f64,
    pub holdout_rmse_c: f64,
    pub bic: f64,
}

/// The improved model.
#[derive(Debug, Clone, Serialize)]
pub struct Improved {
    pub effects: Vec<EffectKind>,
    pub params: BTreeMap<String, f64>,
    pub rmse_c: f64,
    pub holdout_rmse_c: f64,
    /// Where the plant file was written (set by the report writer).
    pub plant_file: Option<String>,
    /// Residuals by regime after the improvement.
    pub mismatch: Vec<RegimeStat>,
}

/// Everything `sysid` found: the JSON of `--json` and the content of the report.
#[derive(Debug, Clone, Serialize)]
pub struct SysidReport {
    /// Samples of the session recording.
    pub samples: usize,
    /// The fitted recordings one by one (the session's fitted part, then each experiment).
    pub fitted: Vec<FittedRecording>,
    pub holdout_samples: usize,
    /// `split` (last part of the recording) or `recording` (a second file).
    pub holdout: &'static str,
    pub noise_c: f64,
    pub nominal: ModelSummary,
    /// Calibrated nominal model's residuals by regime.
    pub mismatch: Vec<RegimeStat>,
    /// The mismatch in words.
    pub mismatch_summary: Vec<String>,
    pub candidates: Vec<CandidateTrial>,
    pub findings: Vec<Finding>,
    /// One verdict per candidate: found, not needed, or not identifiable (and how to tell).
    pub verdicts: Vec<Verdict>,
    pub improved: Improved,
    /// Held-out error of the reading predicted some seconds ahead from the
    /// MPC's observer, under both models ([`predict`]): what the plant file
    /// is worth to a controller, next to the free run's error above.
    pub prediction: predict::Predictions,
    pub elapsed_s: f64,
    /// The base plant's effects were refitted as they are (`--refit`), without a search.
    pub refit: bool,
    /// The gripper's spring the recording is of (`--spring`; a daemon records each spring's runs
    /// apart), when named.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spring: Option<String>,
}

impl SysidReport {
    /// Samples fitted, over every recording.
    pub fn fitted_samples(&self) -> usize {
        self.fitted.iter().map(|f| f.samples).sum()
    }
}

/// The full analysis with its fitted models (for figures and the plant file).
pub struct Analysis {
    pub report: SysidReport,
    pub nominal: ModelFit,
    pub improved: ModelFit,
    /// The held-out trace and the scored ranges (the session's first, then
    /// one per experiment).
    pub holdout_trace: Trace,
    pub holdout_ranges: Vec<std::ops::Range<usize>>,
    pub fit_trace: Trace,
    /// Each kept step: the effects added together, and the fitted data's
    /// residuals before and after (for the per-effect figures).
    pub steps: Vec<Step>,
}

/// One step of the selection that was kept.
pub struct Step {
    pub effects: Vec<EffectKind>,
    pub before: Vec<f64>,
    pub after: Vec<f64>,
}

fn mechanism(effect: EffectKind) -> &'static str {
    candidates::candidate(effect).mechanism
}

/// Summary parameters in plant-file terms (h rather than h·A, heat capacity and specific heat).
fn nominal_summary(fit: &ModelFit) -> ModelSummary {
    let named = fit.space.params_of(None, &fit.theta, &fit.std_theta);
    let area = fit.plant.spring.surface_area_m2;
    let mut params = BTreeMap::new();
    let mut uncertainty = BTreeMap::new();
    for (name, value, std) in named {
        let (name, value, std) = match name.as_str() {
            "conductance_fan_off_w_per_k" => {
                ("h_natural_w_per_m2_k".to_owned(), value / area, std / area)
            }
            "conductance_fan_on_w_per_k" => {
                ("h_forced_w_per_m2_k".to_owned(), value / area, std / area)
            }
            _ => (name, value, std),
        };
        params.insert(name.clone(), value);
        uncertainty.insert(name, std);
    }
    // Held, not fitted (see sysid::space::NOMINAL): reported with zero uncertainty.
    params.insert(
        "power_at_full_duty_w".to_owned(),
        fit.plant.heater.power_at_full_duty_w,
    );
    uncertainty.insert("power_at_full_duty_w".to_owned(), 0.0);
    ModelSummary {
        params,
        uncertainty,
        rmse_c: fit.rmse_c,
        holdout_rmse_c: fit.holdout_rmse_c,
        bic: fit.bic,
    }
}

fn effect_params(
    fit: &ModelFit,
    effect: EffectKind,
) -> (BTreeMap<String, f64>, BTreeMap<String, f64>) {
    let mut params = BTreeMap::new();
    let mut uncertainty = BTreeMap::new();
    for (name, value, std) in fit
        .space
        .params_of(Some(effect), &fit.theta, &fit.std_theta)
    {
        params.insert(name.clone(), value);
        uncertainty.insert(name, std);
    }
    (params, uncertainty)
}

/// Run the analysis.
pub fn analyse(
    recording: &Recording,
    holdout: Option<&Recording>,
    base: &PlantParams,
    opts: &SysidOptions,
) -> Result<Analysis, SysidError> {
    let recordings = Recordings {
        session: recording,
        holdout,
        experiments: &[],
    };
    analyse_with_progress(&recordings, base, opts, &mut |_| {})
}

/// The same, telling `progress` which round and which candidate it is fitting.
pub fn analyse_with_progress(
    recordings: &Recordings<'_>,
    base: &PlantParams,
    opts: &SysidOptions,
    progress: select::Progress<'_>,
) -> Result<Analysis, SysidError> {
    let started = Instant::now();
    let recording = recordings.session;
    let usable = recording
        .rows
        .iter()
        .filter(|r| r.temp_c.is_finite())
        .count();
    if usable < 200 {
        return Err(SysidError::TooShort(usable));
    }
    if recording.rows.iter().all(|r| r.duty_pct <= 0.0) {
        return Err(SysidError::NoExcitation);
    }
    for (i, e) in recordings.experiments.iter().enumerate() {
        let usable = e.rows.iter().filter(|r| r.temp_c.is_finite()).count();
        if usable < 20 {
            return Err(SysidError::ExperimentTooShort {
                index: i + 1,
                usable,
            });
        }
    }
    let data = Data::new(
        recording,
        recordings.holdout,
        recordings.experiments,
        opts.holdout_fraction,
    );
    let mut fit_base = base.clone();
    fit_base.effects = Default::default();
    fit_base.integrator.max_substep_s = opts.fit_substep_s.clamp(1e-3, 1.0);
    let fitter = Fitter {
        data: &data,
        base: fit_base,
    };
    let noise_c = noise_level_c(&data.fit);

    // 1. Calibrate the paper's model.
    progress("calibrating the nominal model");
    let rooms = if opts.room_per_experiment {
        recordings.experiments.len()
    } else {
        0
    };
    let nominal_space = Space::new(&[]).with_room_offsets(rooms);
    let nominal = fitter.fit(&nominal_space, &nominal_space.theta_of(base));
    let fit_range = 0..data.fit.len();
    let mismatch = regimes::breakdown(&data.fit, &nominal.residuals, fit_range.clone());
    let mismatch_summary = regimes::describe(&mismatch, nominal.rmse_c, noise_c);

    // 2–3. Forward selection over the candidates ([`select`]), or the base
    // plant's own effects refitted together from its values.
    let selection = if opts.refit {
        let effects = base.effects.active();
        if effects.is_empty() {
            return Err(SysidError::NothingToRefit);
        }
        select::refit(&fitter, &nominal, base, &effects, progress)
    } else {
        select::select(
            &fitter,
            &nominal,
            &opts.candidates,
            &select::Gates {
                min_holdout_gain: opts.min_holdout_gain,
                noise_c,
            },
            progress,
        )
    };
    let select::Selection {
        current,
        added,
        trials,
        mut left_out,
    } = selection;
    // The search stopped at the noise floor before trying what is left: fit
    // each on top of the final model anyway, so the report can say whether
    // the recording pins it down or cannot tell.
    let untried: Vec<EffectKind> = opts
        .candidates
        .iter()
        .copied()
        .filter(|e| !current.space.effects.contains(e) && !left_out.iter().any(|(x, _)| x == e))
        .collect();
    let fits = select::fit_each(
        &untried,
        |&e| {
            let (space, theta) = fitter.start_with(&current, e);
            fitter.fit(&space, &theta)
        },
        &mut |e, _| progress(&format!("what the recording can tell about {e}: fitted")),
    );
    left_out.extend(untried.into_iter().zip(fits));
    let verdicts: Vec<Verdict> = opts
        .candidates
        .iter()
        .map(|&e| {
            if current.space.effects.contains(&e) {
                Verdict {
                    effect: e,
                    verdict: VerdictKind::Found,
                    detail: "found (see the findings)".into(),
                    correlated_with: None,
                    experiment: None,
                }
            } else {
                let fit = left_out.iter().find(|(x, _)| *x == e).map(|(_, f)| f);
                verdict::verdict(e, &current, fit, noise_c)
            }
        })
        .collect();

    let improved_mismatch = regimes::breakdown(&data.fit, &current.residuals, fit_range.clone());
    let steps: Vec<Step> = added
        .iter()
        .map(|(effects, before, after)| Step {
            effects: effects.clone(),
            before: before.residuals.clone(),
            after: after.residuals.clone(),
        })
        .collect();
    let findings = added
        .iter()
        .flat_map(|(group, before, after)| group.iter().map(move |e| (e, group, before, after)))
        .map(|(effect, group, before, after)| {
            let kept = kept_trial(&trials, *effect);
            let together = if opts.refit {
                " (refitted from the plant file with all its effects, not searched for)".to_string()
            } else if kept.is_some_and(|t| t.joint) {
                " (fitted with every candidate at once after none passed alone or in a pair, and kept by the backward pass)".to_string()
            } else if group.len() > 1 {
                let others: Vec<&str> = group.iter().filter(|g| *g != effect).map(|g| g.name()).collect();
                format!(" (named together with {}: neither passed alone)", others.join(", "))
            } else {
                String::new()
            };
            // The ΔBIC the search judged the step on (a pair's is on its own
            // footing); a refit has no trials.
            let delta_bic = kept.map_or_else(|| select::delta_bic(before, after), |t| t.delta_bic);
            let tie = kept.map(|t| tie_sentence(&trials, t)).unwrap_or_default()
                + &form_sentence(&trials, *effect);
            let (params, uncertainty) = effect_params(&current, *effect);
            let helped = most_improved_regime(&data.fit, &before.residuals, &after.residuals);
            let gain = 100.0 * (1.0 - after.holdout_rmse_c / before.holdout_rmse_c);
            let param_text: Vec<String> = params
                .iter()
                .map(|(k, v)| format!("{k} = {v:.4} ± {:.2}", uncertainty.get(k).copied().unwrap_or(f64::NAN)))
                .collect();
            Finding {
                effect: *effect,
                evidence: format!(
                    "{}{together}: adding it lowers the held-out RMSE {:.3} → {:.3} °C (−{gain:.0} %) and the fit RMSE {:.3} → {:.3} °C, ΔBIC {:.0}; it helps most in \"{}\" (mean residual {:+.2} → {:+.2} °C).{tie} Fitted: {}.",
                    mechanism(*effect),
                    before.holdout_rmse_c,
                    after.holdout_rmse_c,
                    before.rmse_c,
                    after.rmse_c,
                    delta_bic,
                    helped.0,
                    helped.1,
                    helped.2,
                    param_text.join(", ")
                ),
                params,
                uncertainty,
                holdout_rmse_c: after.holdout_rmse_c,
            }
        })
        .collect();
    let mut improved_params = nominal_summary(&current).params;
    for e in &current.space.effects {
        for (k, v) in effect_params(&current, *e).0 {
            improved_params.insert(format!("{e}.{k}"), v);
        }
    }
    // The improved plant keeps the base's integrator bound and latent-heat kinetics.
    let mut improved_fit = current.clone();
    improved_fit.plant.integrator = base.integrator;
    // The sensor noise the simulator adds: what this recording showed.
    improved_fit.plant.sensor.noise_std_c = (noise_c * 1000.0).round() / 1000.0;
    improved_fit.plant.name = format!(
        "{} + sysid ({})",
        base.name,
        if current.space.effects.is_empty() {
            "no missing physics found".to_owned()
        } else {
            current
                .space
                .effects
                .iter()
                .map(|e| e.name())
                .collect::<Vec<_>>()
                .join(", ")
        }
    );
    // As the held-out replay: the fitted models, with the fit's integrator.
    let predicting = Instant::now();
    let prediction = {
        let (nominal_rooms, improved_rooms) = (
            nominal.space.room_offsets_c(&nominal.theta),
            current.space.room_offsets_c(&current.theta),
        );
        predict::horizon_scores(
            &predict::Scored {
                plant: &nominal.plant,
                rooms_c: &nominal_rooms,
            },
            &predict::Scored {
                plant: &current.plant,
                rooms_c: &improved_rooms,
            },
            &data.fit,
            &data.holdout,
            &data.holdout_ranges,
            noise_c,
        )
    };
    tracing::debug!(
        elapsed_ms = predicting.elapsed().as_secs_f64() * 1e3,
        "held-out predictions from the observer"
    );
    let fitted = data
        .fit
        .segment_ranges()
        .enumerate()
        .zip(&data.holdout_ranges)
        .map(|((i, range), held)| {
            let held_rmse = |m: &ModelFit| data.holdout_rmse_c(&m.holdout_sim, [held]);
            // θ's room offsets are in °C (a linear transform).
            let room = current.space.room_offset_index(i);
            FittedRecording {
                recording: if i == 0 {
                    "session".to_owned()
                } else {
                    format!("experiment {i}")
                },
                samples: range.len(),
                nominal_rmse_c: fit::rms(&nominal.residuals[range.clone()]),
                improved_rmse_c: fit::rms(&current.residuals[range]),
                holdout_samples: held.len(),
                nominal_holdout_rmse_c: held_rmse(&nominal),
                improved_holdout_rmse_c: held_rmse(&current),
                room_offset_c: room.map(|j| current.theta[j]),
                room_offset_std_c: room.map(|j| current.std_theta[j]),
            }
        })
        .collect();
    let report = SysidReport {
        samples: recording.rows.len(),
        fitted,
        holdout_samples: data.holdout_samples(),
        holdout: if data.split { "split" } else { "recording" },
        noise_c,
        nominal: nominal_summary(&nominal),
        mismatch,
        mismatch_summary,
        candidates: trials,
        findings,
        verdicts,
        improved: Improved {
            effects: current.space.effects.clone(),
            params: improved_params,
            rmse_c: current.rmse_c,
            holdout_rmse_c: current.holdout_rmse_c,
            plant_file: None,
            mismatch: improved_mismatch,
        },
        prediction,
        elapsed_s: started.elapsed().as_secs_f64(),
        refit: opts.refit,
        spring: None,
    };
    Ok(Analysis {
        report,
        nominal,
        improved: improved_fit,
        holdout_trace: data.holdout.clone(),
        holdout_ranges: data.holdout_ranges.clone(),
        fit_trace: data.fit.clone(),
        steps,
    })
}

/// The regime whose squared residual fell most between two models: (label, mean before, mean after).
fn most_improved_regime(trace: &Trace, before: &[f64], after: &[f64]) -> (String, f64, f64) {
    let range = 0..trace.len();
    let b = regimes::breakdown(trace, before, range.clone());
    let a = regimes::breakdown(trace, after, range);
    let mut best = ("everywhere".to_owned(), f64::NAN, f64::NAN, 0.0);
    for sb in &b {
        if let Some(sa) = a
            .iter()
            .find(|s| s.family == sb.family && s.regime == sb.regime)
        {
            let drop = sb.samples as f64 * (sb.rms_residual_c.powi(2) - sa.rms_residual_c.powi(2));
            if drop > best.3 {
                best = (
                    sb.regime.clone(),
                    sb.mean_residual_c,
                    sa.mean_residual_c,
                    drop,
                );
            }
        }
    }
    (best.0, best.1, best.2)
}

/// The trial that kept `effect`, found by the effect, not by its group: the
/// backward pass may have dropped the group's other member, and no effect is
/// kept in two rounds.
fn kept_trial(trials: &[CandidateTrial], effect: EffectKind) -> Option<&CandidateTrial> {
    trials
        .iter()
        .find(|t| t.accepted && t.form.is_none() && t.effects.contains(&effect))
}

/// The finding's sentence about `effect`'s richer form, if it was tried.
fn form_sentence(trials: &[CandidateTrial], effect: EffectKind) -> String {
    let Some(t) = trials
        .iter()
        .find(|t| t.form.is_some() && t.effects == [effect])
    else {
        return String::new();
    };
    let (form, before) = (
        t.form.unwrap_or_default(),
        t.holdout_rmse_c / (1.0 - t.holdout_gain),
    );
    let mechanism = candidate(effect)
        .extension
        .as_ref()
        .map_or("", |x| x.mechanism);
    if t.accepted {
        format!(
            " In its richer form ({form}: {mechanism}) it lowers the held-out RMSE further, {before:.3} → {:.3} °C, ΔBIC {:.0}; the parameters are that form's.",
            t.holdout_rmse_c, t.delta_bic
        )
    } else {
        format!(
            " Its richer form ({form}) was tried and not kept: held out {before:.3} → {:.3} °C, ΔBIC {:.0}{}.",
            t.holdout_rmse_c,
            t.delta_bic,
            t.pinned
                .as_ref()
                .map_or(String::new(), |p| format!(", {p}"))
        )
    }
}

/// The finding's sentence when the held-out tie of the round of `kept` was
/// decided by the ΔBIC (`CandidateTrial::kept_over`); empty otherwise.
fn tie_sentence(trials: &[CandidateTrial], kept: &CandidateTrial) -> String {
    let Some(over) = kept.kept_over.as_ref().and_then(|over| {
        trials
            .iter()
            .find(|t| t.round == kept.round && &t.effects == over)
    }) else {
        return String::new();
    };
    format!(
        " It was kept over {}, which held out {:.3} °C: within {:.0} %, a tie the held-out part cannot decide, and this term's ΔBIC is lower by {:.0}.",
        select::describe(&over.effects),
        over.holdout_rmse_c,
        100.0 * select::HOLDOUT_TIE,
        over.delta_bic - kept.delta_bic
    )
}
