//! Fitting one model structure: the data split, the replayed residuals, the
//! Levenberg–Marquardt fit and its scores (RMSE on the fit and held out, BIC
//! with the residuals' effective sample size), and the starting points a new
//! candidate is fitted from.

use super::candidates::{Param, candidate};
use super::replay::{Trace, replay_into};
use super::space::Space;
use super::{lm, regimes};
use crate::plant::{EffectKind, PlantParams};
use crate::recording::Recording;

/// The data: what is fitted and what is held out.
#[derive(Debug, Clone)]
pub(crate) struct Data {
    /// The fitted part (each segment replayed from its start).
    pub fit: Trace,
    /// The held-out trace and the sample ranges of it that are scored.
    pub holdout: Trace,
    /// The first range is the session's (or the held-out recording's); one
    /// more per experiment.
    pub holdout_ranges: Vec<std::ops::Range<usize>>,
    /// `true` when the held-out part continues the fitted trace in time.
    pub split: bool,
}

impl Data {
    /// Fitted: the session (all of it when a held-out recording is given,
    /// else all but its last `fraction`), then every experiment but its last
    /// `fraction`, each a segment of its own. Held out: the second recording
    /// or the session's tail, and every experiment's tail — each replayed on
    /// from its recording's start, so an experiment that tells two effects
    /// apart is also where the held-out gate sees the difference.
    pub fn new(
        recording: &Recording,
        holdout: Option<&Recording>,
        experiments: &[Recording],
        fraction: f64,
    ) -> Data {
        let cut_of = |n: usize| ((1.0 - fraction) * n as f64).round() as usize;
        let (mut fit, mut held, first, split) = match holdout {
            Some(h) => {
                let h = Trace::from_rows(&h.rows);
                let n = h.len();
                (Trace::from_rows(&recording.rows), h, 0..n, false)
            }
            None => {
                let n = recording.rows.len();
                let cut = cut_of(n);
                (
                    Trace::from_rows(&recording.rows[..cut]),
                    Trace::from_rows(&recording.rows),
                    cut..n,
                    true,
                )
            }
        };
        let mut ranges = Vec::with_capacity(1 + experiments.len());
        ranges.push(first);
        for e in experiments {
            let n = e.rows.len();
            let cut = cut_of(n);
            fit = fit.then(&Trace::from_rows(&e.rows[..cut]));
            let offset = held.len();
            held = held.then(&Trace::from_rows(&e.rows));
            ranges.push(offset + cut..offset + n);
        }
        Data {
            fit,
            holdout: held,
            holdout_ranges: ranges,
            split,
        }
    }

    /// Held-out samples scored.
    pub fn holdout_samples(&self) -> usize {
        self.holdout_ranges.iter().map(|r| r.len()).sum()
    }

    /// RMS of measured − `sim` (a replay of the held-out trace) over `ranges`.
    pub fn holdout_rmse_c<'r>(
        &self,
        sim: &[f64],
        ranges: impl IntoIterator<Item = &'r std::ops::Range<usize>>,
    ) -> f64 {
        let r: Vec<f64> = ranges
            .into_iter()
            .flat_map(|range| {
                residuals(&self.holdout.measured_c[range.clone()], &sim[range.clone()])
            })
            .collect();
        rms(&r)
    }
}

/// Write physical `values` of `params` into their slice of θ.
fn set_values(theta: &mut [f64], params: &[Param], values: &[f64]) {
    for ((t, v), p) in theta.iter_mut().zip(values).zip(params) {
        *t = p.transform.to_theta(*v);
    }
}

/// One fitted model structure.
#[derive(Debug, Clone)]
pub struct ModelFit {
    pub space: Space,
    pub theta: Vec<f64>,
    pub std_theta: Vec<f64>,
    /// Correlations of the estimates, in θ order.
    pub correlation: Vec<Vec<f64>>,
    pub plant: PlantParams,
    pub rmse_c: f64,
    pub holdout_rmse_c: f64,
    pub bic: f64,
    /// Residuals (measured − simulated) on the fitted trace.
    pub residuals: Vec<f64>,
    /// Simulated trajectory over the whole held-out trace.
    pub holdout_sim: Vec<f64>,
}

pub(crate) fn rms(v: &[f64]) -> f64 {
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

/// The largest room offset between recordings a fit may take, °C (a recording
/// of the same gripper 20 °C warmer is another set-up, not another day).
const MAX_ROOM_OFFSET_C: f64 = 20.0;

/// How many of a candidate's cheapest grid points are refined before one is
/// chosen, and by how many steps of the whole model's fit. On lag + latent
/// heat at seed 1 two starts missed the windows and three found them (a
/// fourth changed nothing); one step left 0.27 °C held out, two 0.105 °C
/// (measured with every grid refined, before the windows' width bound;
/// docs/sysid.md, "Refined starts").
const REFINED_STARTS: usize = 3;
const REFINE_ITERATIONS: usize = 2;

pub(crate) struct Fitter<'a> {
    pub data: &'a Data,
    pub base: PlantParams,
}

impl Fitter<'_> {
    fn fit_residuals(&self, space: &Space, theta: &[f64]) -> Vec<f64> {
        let plant = space.plant(&self.base, theta);
        let rooms = space.room_offsets_c(theta);
        if plant.validate().is_err()
            || rooms
                .iter()
                .any(|o| o.is_nan() || o.abs() > MAX_ROOM_OFFSET_C)
        {
            return vec![f64::INFINITY; self.data.fit.len()];
        }
        let mut sim = Vec::new();
        replay_into(&plant, &self.data.fit, &rooms, &mut sim);
        residuals(&self.data.fit.measured_c, &sim)
    }

    pub fn cost(&self, space: &Space, theta: &[f64]) -> f64 {
        let r = self.fit_residuals(space, theta);
        let s: f64 = r.iter().map(|v| v * v).sum();
        if s.is_finite() { s } else { f64::INFINITY }
    }

    /// Fit `space` from `theta0` and score it.
    pub fn fit(&self, space: &Space, theta0: &[f64]) -> ModelFit {
        self.fit_within(space, theta0, lm::LmOptions::default().max_iterations)
    }

    /// [`Fitter::fit`], stopped after at most `max_iterations` steps.
    pub fn fit_within(&self, space: &Space, theta0: &[f64], max_iterations: usize) -> ModelFit {
        let f = |t: &[f64]| self.fit_residuals(space, t);
        let opts = lm::LmOptions {
            max_iterations,
            ..Default::default()
        };
        let fit = lm::minimise(&f, theta0, opts);
        let rho = regimes::lag1_autocorrelation(&fit.residuals);
        let inflation = ((1.0 + rho) / (1.0 - rho)).max(1.0);
        let std_theta = lm::standard_errors(&fit, inflation);
        let correlation = lm::correlations(&fit);
        let plant = space.plant(&self.base, &fit.theta);
        let holdout_sim = {
            let mut sim = Vec::new();
            let rooms = space.room_offsets_c(&fit.theta);
            replay_into(&plant, &self.data.holdout, &rooms, &mut sim);
            sim
        };
        let holdout_rmse_c = self
            .data
            .holdout_rmse_c(&holdout_sim, &self.data.holdout_ranges);
        let n = fit.residuals.len() as f64;
        let n_eff = (n / inflation).max(10.0);
        let k = space.len() as f64;
        let bic = n_eff * (fit.ssr / n).max(1e-300).ln() + k * n_eff.ln();
        ModelFit {
            space: space.clone(),
            rmse_c: rms(&fit.residuals),
            holdout_rmse_c,
            bic,
            std_theta,
            correlation,
            plant,
            residuals: fit.residuals,
            theta: fit.theta,
            holdout_sim,
        }
    }

    /// A start for `current` with `effect` (already in it) in its richer
    /// form: the extra parameters at each point of the extension's grid, the
    /// rest where the current fit left them; the cheapest.
    pub fn start_refined(&self, current: &ModelFit, effect: EffectKind) -> (Space, Vec<f64>) {
        let space = current.space.with_refined(effect);
        let mut theta = space.theta_of(&current.plant);
        space.carry_room_offsets(&mut theta, &current.space, &current.theta);
        let c = candidate(effect);
        let (Some(x), Some(range)) = (c.extension.as_ref(), space.range_of(effect)) else {
            return (space, theta);
        };
        let extra = range.start + c.params.len()..range.end;
        let mut best: Option<(f64, Vec<f64>)> = None;
        for start in (x.grid)() {
            let mut t = theta.clone();
            set_values(&mut t[extra.clone()], x.params, &start);
            let cost = self.cost(&space, &t);
            if cost.is_finite() && best.as_ref().is_none_or(|(b, _)| cost < *b) {
                best = Some((cost, t));
            }
        }
        (space, best.map_or(theta, |(_, t)| t))
    }

    /// θ for `current` plus `effect`, with the effect's parameters started from
    /// a coarse grid (the cost is multi-modal in e.g. the transformation
    /// windows, so one starting point is not enough). Each grid point is taken
    /// from the best of three origins; where the candidate asks for it
    /// (`refine_start`) the [`REFINED_STARTS`] cheapest points each get
    /// [`REFINE_ITERATIONS`] steps of the whole model's fit, and the one that
    /// ends lowest is the start. Ranked on the raw cost alone, the
    /// grid can pick a point whose windows sit in the wrong basin only because
    /// the nominal parameters have not yet moved to meet it (lag + latent heat
    /// at seed 1: the right windows ranked third, and the search stopped at the
    /// lag, 0.93 °C held out).
    pub fn start_with(&self, current: &ModelFit, effect: EffectKind) -> (Space, Vec<f64>) {
        let mut effects = current.space.effects.clone();
        effects.push(effect);
        let space = current.space.with_effects(&effects);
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
        // θ of each origin; the first (the current model's) is the fallback.
        let origins: Vec<Vec<f64>> = [&from_current, &from_file, &fresh]
            .iter()
            .map(|o| {
                let mut t = space.theta_of(o);
                space.carry_room_offsets(&mut t, &current.space, &current.theta);
                t
            })
            .collect();
        let c = candidate(effect);
        let Some(range) = space.range_of(effect) else {
            return (space, origins[0].clone());
        };
        let mut starts: Vec<(f64, Vec<f64>)> = Vec::new();
        for start in (c.grid)() {
            let mut best: Option<(f64, Vec<f64>)> = None;
            for origin_theta in &origins {
                let mut theta = origin_theta.clone();
                set_values(&mut theta[range.clone()], c.params, &start);
                let cost = self.cost(&space, &theta);
                if cost.is_finite() && best.as_ref().is_none_or(|(b, _)| cost < *b) {
                    best = Some((cost, theta));
                }
            }
            starts.extend(best);
        }
        starts.sort_by(|a, b| a.0.total_cmp(&b.0));
        starts.truncate(REFINED_STARTS);
        if c.refine_start && starts.len() > 1 {
            let f = |x: &[f64]| self.fit_residuals(&space, x);
            let short = lm::LmOptions {
                max_iterations: REFINE_ITERATIONS,
                ..Default::default()
            };
            starts = starts
                .iter()
                .map(|(_, t)| {
                    let r = lm::minimise(&f, t, short);
                    (r.ssr, r.theta)
                })
                .collect();
            starts.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let theta = starts
            .into_iter()
            .next()
            .map_or_else(|| origins[0].clone(), |(_, t)| t);
        (space, theta)
    }
}
