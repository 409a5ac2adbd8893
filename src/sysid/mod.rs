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
//!    this one);
//! 2. **locates** the mismatch: the calibrated model's residuals by regime
//!    ([`regimes`]) and a description in words of where they concentrate;
//! 3. **names** it: every candidate term of [`crate::plant::effects`] is fitted
//!    on top of the current model (nominal parameters free too), and greedy
//!    forward selection keeps the one that lowers the held-out RMSE most, if
//!    it lowers it by at least 10 % *and* lowers the Bayesian information
//!    criterion (computed with the residuals' effective sample size) *and* the error it explains exceeds the measurement noise, and no
//!    parameter of it is pinned at the edge of its physical range (then it
//!    mimics rather than explains), until the held-out error is at the noise
//!    level; a
//!    backward pass then drops any kept effect that a later one made
//!    redundant. Data the nominal model already explains yields no findings;
//! 4. **models** it: the improved plant is an ordinary plant file, loadable
//!    with `--plant` by sim, eval, train and serve ([`report`] writes it with
//!    a Markdown report, SVG figures and JSON).
//!
//! `docs/sysid.md` has the method, the proof on concealed-effect recordings
//! from [`crate::synth`] and the retrained-DQN comparison.

pub mod figures;
pub mod lm;
pub mod regimes;
pub mod replay;
pub mod report;
pub mod space;

use crate::plant::{EffectKind, PlantParams};
use crate::recording::Recording;
use regimes::RegimeStat;
use replay::{Trace, replay_into};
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
}

impl Default for SysidOptions {
    fn default() -> Self {
        SysidOptions {
            holdout_fraction: 0.3,
            min_holdout_gain: 0.10,
            candidates: EffectKind::ALL.to_vec(),
            fit_substep_s: 0.25,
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
}

/// The data: what is fitted and what is held out.
#[derive(Debug, Clone)]
struct Data {
    /// The fitted part (replayed from its start).
    fit: Trace,
    /// The held-out trace and the sample range of it that is scored.
    holdout: Trace,
    holdout_range: std::ops::Range<usize>,
    /// `true` when the held-out part continues the fitted trace in time.
    split: bool,
}

impl Data {
    fn new(recording: &Recording, holdout: Option<&Recording>, fraction: f64) -> Data {
        let full = Trace::from_rows(&recording.rows);
        match holdout {
            Some(h) => {
                let h = Trace::from_rows(&h.rows);
                let n = h.len();
                Data {
                    fit: full,
                    holdout: h,
                    holdout_range: 0..n,
                    split: false,
                }
            }
            None => {
                let n = full.len();
                let cut = ((1.0 - fraction) * n as f64).round() as usize;
                let fit = Trace::from_rows(&recording.rows[..cut]);
                Data {
                    fit,
                    holdout: full,
                    holdout_range: cut..n,
                    split: true,
                }
            }
        }
    }
}

/// One fitted model structure.
#[derive(Debug, Clone)]
pub struct ModelFit {
    pub space: Space,
    pub theta: Vec<f64>,
    pub std_theta: Vec<f64>,
    pub plant: PlantParams,
    pub rmse_c: f64,
    pub holdout_rmse_c: f64,
    pub bic: f64,
    /// Residuals (measured − simulated) on the fitted trace.
    pub residuals: Vec<f64>,
    /// Simulated trajectory over the whole held-out trace.
    pub holdout_sim: Vec<f64>,
}

fn rms(v: &[f64]) -> f64 {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if f.is_empty() {
        return f64::NAN;
    }
    (f.iter().map(|x| x * x).sum::<f64>() / f.len() as f64).sqrt()
}

/// Residuals measured − simulated; samples without a finite measurement count 0.
fn residuals(measured: &[f64], sim: &[f64]) -> Vec<f64> {
    measured
        .iter()
        .zip(sim)
        .map(|(m, s)| {
            let r = m - s;
            if m.is_finite() { r } else { 0.0 }
        })
        .collect()
}

/// White-noise level of the measurement: the robust spread of its second
/// differences (a smooth trajectory contributes ≈ 0 to them).
pub fn noise_level_c(trace: &Trace) -> f64 {
    let mut d: Vec<f64> = trace
        .measured_c
        .windows(3)
        .map(|w| w[2] - 2.0 * w[1] + w[0])
        .filter(|v| v.is_finite())
        .map(f64::abs)
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    d.sort_by(f64::total_cmp);
    // MAD → σ for a normal, then /√6 because a second difference sums three samples (1, −2, 1).
    1.4826 * d[d.len() / 2] / 6f64.sqrt()
}

struct Fitter<'a> {
    data: &'a Data,
    base: PlantParams,
}

impl Fitter<'_> {
    fn fit_residuals(&self, space: &Space, theta: &[f64]) -> Vec<f64> {
        let plant = space.plant(&self.base, theta);
        if plant.validate().is_err() {
            return vec![f64::INFINITY; self.data.fit.len()];
        }
        let mut sim = Vec::new();
        replay_into(&plant, &self.data.fit, &mut sim);
        residuals(&self.data.fit.measured_c, &sim)
    }

    fn cost(&self, space: &Space, theta: &[f64]) -> f64 {
        let r = self.fit_residuals(space, theta);
        let s: f64 = r.iter().map(|v| v * v).sum();
        if s.is_finite() { s } else { f64::INFINITY }
    }

    /// Fit `space` from `theta0` and score it.
    fn fit(&self, space: &Space, theta0: &[f64]) -> ModelFit {
        let f = |t: &[f64]| self.fit_residuals(space, t);
        let fit = lm::minimise(&f, theta0, lm::LmOptions::default());
        let rho = regimes::lag1_autocorrelation(&fit.residuals);
        let inflation = ((1.0 + rho) / (1.0 - rho)).max(1.0);
        let std_theta = lm::standard_errors(&fit, inflation);
        let plant = space.plant(&self.base, &fit.theta);
        let holdout_sim = {
            let mut sim = Vec::new();
            replay_into(&plant, &self.data.holdout, &mut sim);
            sim
        };
        let range = self.data.holdout_range.clone();
        let holdout_res = residuals(
            &self.data.holdout.measured_c[range.clone()],
            &holdout_sim[range],
        );
        let n = fit.residuals.len() as f64;
        let n_eff = (n / inflation).max(10.0);
        let k = space.len() as f64;
        let bic = n_eff * (fit.ssr / n).max(1e-300).ln() + k * n_eff.ln();
        ModelFit {
            space: space.clone(),
            rmse_c: rms(&fit.residuals),
            holdout_rmse_c: rms(&holdout_res),
            bic,
            std_theta,
            plant,
            residuals: fit.residuals,
            theta: fit.theta,
            holdout_sim,
        }
    }

    /// θ for `current` plus `effect`, with the effect's parameters started from
    /// the best point of a coarse grid (the cost is multi-modal in e.g. the
    /// transformation windows, so one starting point is not enough).
    fn start_with(&self, current: &ModelFit, effect: EffectKind) -> (Space, Vec<f64>) {
        let mut effects = current.space.effects.clone();
        effects.push(effect);
        let space = Space::new(&effects);
        // Start from the current model's nominal parameters and from the plant
        // file's: a mis-specified fit can park them far from the truth.
        let mut from_current = current.plant.clone();
        from_current.effects.enable_default(effect);
        let mut from_file = current.plant.clone();
        from_file.spring = self.base.spring;
        from_file.convection = self.base.convection;
        from_file.environment = self.base.environment;
        from_file.effects.enable_default(effect);
        // …and with the effects already kept reset to their defaults: a term
        // fitted alone absorbs part of what the new one explains.
        let mut fresh = from_file.clone();
        fresh.effects = Default::default();
        for e in &space.effects {
            fresh.effects.enable_default(*e);
        }
        let mut best: Option<(f64, Vec<f64>)> = None;
        for origin in [&from_current, &from_file, &fresh] {
            for start in grid(effect) {
                let mut plant = origin.clone();
                start(&mut plant);
                let theta = space.theta_of(&plant);
                let c = self.cost(&space, &theta);
                if best.as_ref().is_none_or(|(b, _)| c < *b) {
                    best = Some((c, theta));
                }
            }
        }
        let base = from_current;
        let theta = best.map_or_else(|| space.theta_of(&base), |(_, t)| t);
        (space, theta)
    }
}

type Start = Box<dyn Fn(&mut PlantParams)>;

/// Starting points for an effect's parameters.
fn grid(effect: EffectKind) -> Vec<Start> {
    let mut out: Vec<Start> = Vec::new();
    match effect {
        EffectKind::SensorLag => {
            for tau in [0.5, 1.5, 4.0, 10.0] {
                out.push(Box::new(move |p| {
                    if let Some(s) = p.effects.sensor_lag.as_mut() {
                        s.tau_s = tau;
                    }
                }));
            }
        }
        EffectKind::ActuationDelay => {
            for d in [0.3, 1.0, 2.5] {
                out.push(Box::new(move |p| {
                    if let Some(s) = p.effects.actuation_delay.as_mut() {
                        s.delay_s = d;
                    }
                }));
            }
        }
        EffectKind::FanDynamics => {
            for tau in [0.5, 2.0, 6.0] {
                out.push(Box::new(move |p| {
                    if let Some(s) = p.effects.fan_dynamics.as_mut() {
                        s.tau_s = tau;
                    }
                }));
            }
        }
        EffectKind::LatentHeat => {
            for hs in [36.0, 42.0, 48.0, 54.0] {
                for offset in [-12.0, -6.0, 0.0] {
                    for enthalpy in [3.0, 10.0] {
                        out.push(Box::new(move |p| {
                            if let Some(l) = p.effects.latent_heat.as_mut() {
                                l.enthalpy_j = enthalpy;
                                l.heating_start_c = hs;
                                l.heating_end_c = hs + 12.0;
                                l.cooling_end_c = hs + offset - 12.0;
                                l.cooling_start_c = hs + offset;
                            }
                        }));
                    }
                }
            }
        }
        EffectKind::EnclosureHeating => {
            for c in [5.0, 20.0, 80.0] {
                for g in [0.03, 0.1, 0.3] {
                    out.push(Box::new(move |p| {
                        if let Some(e) = p.effects.enclosure_heating.as_mut() {
                            e.heat_capacity_j_per_k = c;
                            e.conductance_w_per_k = g;
                        }
                    }));
                }
            }
        }
        EffectKind::AmbientDrift => {
            for r in [-2.0, 0.0, 2.0] {
                out.push(Box::new(move |p| {
                    if let Some(d) = p.effects.ambient_drift.as_mut() {
                        d.rate_c_per_h = r;
                    }
                }));
            }
        }
        EffectKind::Radiation => {
            for e in [0.1, 0.4, 0.8] {
                out.push(Box::new(move |p| {
                    if let Some(r) = p.effects.radiation.as_mut() {
                        r.emissivity = e;
                    }
                }));
            }
        }
        EffectKind::PowerDependence => {
            for a in [0.0, 0.003, 0.008] {
                out.push(Box::new(move |p| {
                    if let Some(d) = p.effects.power_dependence.as_mut() {
                        d.resistance_temp_coeff_per_k = a;
                    }
                }));
            }
        }
    }
    out
}

/// The parameter of `effect` that sits at the edge of its physical range, if any.
fn pinned_parameter(fit: &ModelFit, effect: EffectKind) -> Option<String> {
    use space::Transform;
    fit.space
        .params
        .iter()
        .zip(&fit.theta)
        .filter(|(p, _)| p.effect == Some(effect))
        .find_map(|(p, &theta)| {
            let u = 1.0 / (1.0 + (-theta).exp());
            let pinned = match p.transform {
                Transform::LogBounded { .. } => !(0.01..=0.99).contains(&u),
                Transform::Logistic => !(0.01..=0.99).contains(&u),
                Transform::Log | Transform::LogAbove { .. } | Transform::Linear { .. } => false,
            };
            pinned.then(|| {
                format!(
                    "{} = {:.4} is pinned at the edge of its physical range",
                    p.name,
                    p.transform.to_value(theta)
                )
            })
        })
}

/// How far the BIC must fall. With n_eff (often only tens of independent
/// samples when a term is missing) the penalty is already conservative, so
/// "falls at all" is the criterion; the held-out gain and the
/// explained-above-noise tests carry the significance.
const BIC_EVIDENCE: f64 = 0.0;
/// A model whose held-out RMSE is within this factor of the measurement noise has nothing left to explain.
const NOISE_FLOOR: f64 = 1.15;

/// BIC(larger) − BIC(smaller) on one footing: both with the effective sample
/// size of the smaller model's residuals (autocorrelated residuals carry fewer
/// independent samples than rows; each model's own n_eff would make the two
/// criteria incomparable).
fn delta_bic(smaller: &ModelFit, larger: &ModelFit) -> f64 {
    let n = smaller.residuals.len() as f64;
    let rho = regimes::lag1_autocorrelation(&smaller.residuals);
    let n_eff = (n * (1.0 - rho) / (1.0 + rho)).clamp(10.0, n);
    let ssr = |f: &ModelFit| f.residuals.iter().map(|r| r * r).sum::<f64>().max(1e-300);
    let dk = larger.space.len() as f64 - smaller.space.len() as f64;
    n_eff * (ssr(larger) / ssr(smaller)).ln() + dk * n_eff.ln()
}

/// One candidate tried in one round of the selection.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateTrial {
    pub round: usize,
    pub effect: EffectKind,
    pub rmse_c: f64,
    pub holdout_rmse_c: f64,
    /// Relative held-out RMSE reduction against the model of that round.
    pub holdout_gain: f64,
    pub delta_bic: f64,
    pub accepted: bool,
    /// Set when the fit needs a parameter pinned at the edge of its physical
    /// range: then the term is mimicking something else, not explaining it.
    pub pinned: Option<String>,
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
    pub samples: usize,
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
    pub improved: Improved,
    pub elapsed_s: f64,
}

/// The full analysis with its fitted models (for figures and the plant file).
pub struct Analysis {
    pub report: SysidReport,
    pub nominal: ModelFit,
    pub improved: ModelFit,
    /// The held-out trace and the scored range (for figures).
    pub holdout_trace: Trace,
    pub holdout_range: std::ops::Range<usize>,
    pub fit_trace: Trace,
}

fn mechanism(effect: EffectKind) -> &'static str {
    match effect {
        EffectKind::SensorLag => {
            "the thermistor reads the spring late (a first-order lag of its own thermal mass)"
        }
        EffectKind::ActuationDelay => {
            "commands act late (a dead time between the command and the heater/fan)"
        }
        EffectKind::LatentHeat => {
            "the martensite ↔ austenite transformation absorbs heat while heating through one window and releases it while cooling through a lower one"
        }
        EffectKind::EnclosureHeating => {
            "the chamber air warms up: the spring convects to an enclosure that is a second thermal mass, not to the room"
        }
        EffectKind::FanDynamics => {
            "the fan takes seconds to spin up and down, so forced convection ramps rather than switches"
        }
        EffectKind::AmbientDrift => "the room temperature drifts during the session",
        EffectKind::Radiation => {
            "grey-body radiation (∝ T⁴) adds a loss that grows faster than linearly with temperature"
        }
        EffectKind::PowerDependence => {
            "the heater power falls as the spring heats (its resistance rises under a constant supply voltage)"
        }
    }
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
    let started = Instant::now();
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
    let data = Data::new(recording, holdout, opts.holdout_fraction);
    let mut fit_base = base.clone();
    fit_base.effects = Default::default();
    fit_base.integrator.max_substep_s = opts.fit_substep_s.clamp(1e-3, 1.0);
    let fitter = Fitter {
        data: &data,
        base: fit_base,
    };
    let noise_c = noise_level_c(&data.fit);

    // 1. Calibrate the paper's model.
    let nominal_space = Space::new(&[]);
    let nominal = fitter.fit(&nominal_space, &nominal_space.theta_of(base));
    let fit_range = 0..data.fit.len();
    let mismatch = regimes::breakdown(&data.fit, &nominal.residuals, fit_range.clone());
    let mismatch_summary = regimes::describe(&mismatch, nominal.rmse_c, noise_c);

    // 2–3. Greedy forward selection over the candidates.
    let mut current = nominal.clone();
    let mut trials = Vec::new();
    let mut added: Vec<(EffectKind, ModelFit, ModelFit)> = Vec::new(); // (effect, before, after)
    let mut remaining: Vec<EffectKind> = opts.candidates.clone();
    let mut round = 0;
    while !remaining.is_empty() && current.holdout_rmse_c > NOISE_FLOOR * noise_c {
        round += 1;
        let fits: Vec<(EffectKind, ModelFit)> = remaining
            .iter()
            .map(|&e| {
                let t = Instant::now();
                let (space, theta) = fitter.start_with(&current, e);
                let fit = fitter.fit(&space, &theta);
                tracing::debug!(round, effect = %e, rmse_c = fit.rmse_c, holdout_rmse_c = fit.holdout_rmse_c, elapsed_s = t.elapsed().as_secs_f64(), "candidate fitted");
                (e, fit)
            })
            .collect();
        let mut best: Option<(EffectKind, ModelFit)> = None;
        for (e, f) in fits {
            let gain = 1.0 - f.holdout_rmse_c / current.holdout_rmse_c;
            let delta_bic = delta_bic(&current, &f);
            let edge = pinned_parameter(&f, e);
            // The part of the held-out error the term explains, in quadrature:
            // it must stand above the measurement noise itself, or the term is
            // fitting slow sensor wander rather than physics.
            let explained_c = (current.holdout_rmse_c.powi(2) - f.holdout_rmse_c.powi(2))
                .max(0.0)
                .sqrt();
            let accepted = gain >= opts.min_holdout_gain
                && explained_c >= noise_c
                && delta_bic < -BIC_EVIDENCE
                && f.holdout_rmse_c.is_finite()
                && edge.is_none();
            trials.push(CandidateTrial {
                round,
                effect: e,
                rmse_c: f.rmse_c,
                holdout_rmse_c: f.holdout_rmse_c,
                holdout_gain: gain,
                delta_bic,
                accepted: false,
                pinned: edge,
            });
            if accepted
                && best
                    .as_ref()
                    .is_none_or(|(_, b)| f.holdout_rmse_c < b.holdout_rmse_c)
            {
                best = Some((e, f));
            }
        }
        let Some((effect, fit)) = best else {
            break;
        };
        if let Some(t) = trials
            .iter_mut()
            .rev()
            .find(|t| t.round == round && t.effect == effect)
        {
            t.accepted = true;
        }
        remaining.retain(|e| *e != effect);
        added.push((effect, current.clone(), fit.clone()));
        current = fit;
    }

    // Backward pass: an effect kept early may be redundant once a later one is in.
    if added.len() > 1 {
        loop {
            let effects = current.space.effects.clone();
            let mut dropped = false;
            for &e in &effects {
                let rest: Vec<EffectKind> = effects.iter().copied().filter(|x| *x != e).collect();
                let space = Space::new(&rest);
                let theta = space.theta_of(&current.plant);
                let without = fitter.fit(&space, &theta);
                let loss = 1.0 - current.holdout_rmse_c / without.holdout_rmse_c;
                if loss < opts.min_holdout_gain / 2.0 {
                    tracing::info!(effect = %e, "dropping a redundant effect in the backward pass");
                    added.retain(|(a, _, _)| *a != e);
                    current = without;
                    dropped = true;
                    break;
                }
            }
            if !dropped || current.space.effects.len() <= 1 {
                break;
            }
        }
    }

    let improved_mismatch = regimes::breakdown(&data.fit, &current.residuals, fit_range.clone());
    let findings = added
        .iter()
        .map(|(effect, before, after)| {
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
                    "{}: adding it lowers the held-out RMSE {:.3} → {:.3} °C (−{gain:.0} %) and the fit RMSE {:.3} → {:.3} °C, ΔBIC {:.0}; it helps most in \"{}\" (mean residual {:+.2} → {:+.2} °C). Fitted: {}.",
                    mechanism(*effect),
                    before.holdout_rmse_c,
                    after.holdout_rmse_c,
                    before.rmse_c,
                    after.rmse_c,
                    delta_bic(before, after),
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
    let report = SysidReport {
        samples: recording.rows.len(),
        holdout_samples: data.holdout_range.len(),
        holdout: if data.split { "split" } else { "recording" },
        noise_c,
        nominal: nominal_summary(&nominal),
        mismatch,
        mismatch_summary,
        candidates: trials,
        findings,
        improved: Improved {
            effects: current.space.effects.clone(),
            params: improved_params,
            rmse_c: current.rmse_c,
            holdout_rmse_c: current.holdout_rmse_c,
            plant_file: None,
            mismatch: improved_mismatch,
        },
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    Ok(Analysis {
        report,
        nominal,
        improved: improved_fit,
        holdout_trace: data.holdout.clone(),
        holdout_range: data.holdout_range.clone(),
        fit_trace: data.fit.clone(),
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
