//! Which candidates to keep: greedy forward selection with gates against
//! over-naming, a pair search when no single candidate passes, and a backward
//! pass that drops what a later term made redundant.
//! (`sysid --refit` skips all of it: [`refit`] fits the plant file's own
//! effects as one group.)
//!
//! A candidate (or pair) is kept when it lowers the held-out RMSE by at least
//! `min_holdout_gain`, lowers the BIC (with the residuals' effective sample
//! size: the round model's residuals for a single, the pair's own for a
//! pair), explains more than the measurement noise, and needs no parameter
//! pinned at the edge of its physical range (then it mimics rather than
//! explains). Of those that pass in a round the one with the lowest held-out
//! RMSE is kept, unless another is within 5 % of it (the held-out part
//! cannot tell them apart) and decisively better on the BIC: then that one.
//! Each round refits every kept effect jointly with the new one,
//! from several starts; the fits of a round are independent and run side by
//! side (`fit_each`). The search stops when the held-out error is at the
//! noise floor or nothing qualifies. If it stopped several times the noise
//! above the floor, every candidate left is fitted together with the kept
//! ones (judged on the same gates as a pair) and the backward pass prunes
//! what that joint model did not need.

use super::candidates::candidate;
use super::fit::{Fitter, ModelFit};
use super::regimes;
use super::space::{Space, Transform};
use crate::plant::{EffectKind, PlantParams};
use serde::Serialize;

/// The parameter of `effect` that sits at the edge of its physical range, if any.
pub(crate) fn pinned_parameter(fit: &ModelFit, effect: EffectKind) -> Option<String> {
    fit.space
        .params
        .iter()
        .zip(&fit.theta)
        .filter(|(p, _)| p.effect == Some(effect))
        .find_map(|(p, &theta)| {
            let u = 1.0 / (1.0 + (-theta).exp());
            let pinned = match p.transform {
                Transform::LogBounded { .. } if p.floor_ok => u > 0.99,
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
pub(crate) const NOISE_FLOOR: f64 = 1.15;
/// What a term explains (in quadrature) must exceed the noise by this factor.
/// At 1.0 a radiation term explaining 1.1× the noise, and a radiation +
/// power pair explaining 1.26× on an enclosure recording, were accepted —
/// both spurious (seeds 2 and 3 of docs/sysid.md); 1.5 was chosen on seeds
/// 1–3 and checked on seeds 4–5.
const EXPLAINED_OVER_NOISE: f64 = 1.5;

/// Whether `explained_c` (the held-out error a term takes away, in
/// quadrature) stands above the measurement noise as the gate asks.
pub(crate) fn explains_a_real_residual(explained_c: f64, noise_c: f64) -> bool {
    explained_c >= EXPLAINED_OVER_NOISE * noise_c
}

/// BIC(larger) − BIC(smaller) on one footing: both with the effective sample
/// size of the smaller model's residuals (autocorrelated residuals carry fewer
/// independent samples than rows; each model's own n_eff would make the two
/// criteria incomparable).
pub(crate) fn delta_bic(smaller: &ModelFit, larger: &ModelFit) -> f64 {
    delta_bic_on(smaller, larger, smaller)
}

/// [`delta_bic`] with both models on the effective sample size of `footing`'s
/// residuals.
fn delta_bic_on(smaller: &ModelFit, larger: &ModelFit, footing: &ModelFit) -> f64 {
    let n = footing.residuals.len() as f64;
    let rho = regimes::lag1_autocorrelation(&footing.residuals);
    let n_eff = (n * (1.0 - rho) / (1.0 + rho)).clamp(10.0, n);
    let ssr = |f: &ModelFit| f.residuals.iter().map(|r| r * r).sum::<f64>().max(1e-300);
    let dk = larger.space.len() as f64 - smaller.space.len() as f64;
    n_eff * (ssr(larger) / ssr(smaller)).ln() + dk * n_eff.ln()
}

/// The ΔBIC a pair is judged on: both models on the *pair's* residuals.
///
/// A pair is tried only when no single term passed, so the round's model
/// still misses most of what is there, and its residuals are a smooth misfit
/// whose lag-1 autocorrelation sits at the 0.99 clamp: n_eff ≈ 17 for a
/// 40-minute recording, whatever the recording holds. On that footing a pair
/// of 6–8 parameters must take ~70 % off the squared error to pass. On all
/// eight effects at seed 6 latent heat + the enclosure take 71 % off (1.15 →
/// 0.62 °C fitted, 1.03 → 0.68 °C held out) and were refused by +1.8 — and
/// the search stopped at the lag alone, 20× the noise. If the pair explains
/// what it claims, its own residuals are the nearer to the noise process,
/// and those are what n_eff is meant to count. Singles keep the smaller
/// model's footing (the conservative one: on the smaller footing the room
/// cycle is refused where it would mimic an enclosure), and a pair must
/// also beat each of its members alone (`select`).
fn pair_delta_bic(smaller: &ModelFit, pair: &ModelFit) -> f64 {
    delta_bic_on(smaller, pair, pair)
}

/// One candidate tried in one round of the selection.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateTrial {
    pub round: usize,
    /// The candidate: one effect, or two tried together when no single one passed.
    pub effects: Vec<EffectKind>,
    pub rmse_c: f64,
    pub holdout_rmse_c: f64,
    /// Relative held-out RMSE reduction against the model of that round.
    pub holdout_gain: f64,
    pub delta_bic: f64,
    pub accepted: bool,
    /// Set when the fit needs a parameter pinned at the edge of its physical
    /// range: then the term is mimicking something else, not explaining it.
    pub pinned: Option<String>,
    /// Set on a kept trial that was kept over another of its round which held
    /// out lower: the two tied on the held-out part and this one's ΔBIC was
    /// decisively lower (`HOLDOUT_TIE`, `BIC_DECISIVE`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kept_over: Option<Vec<EffectKind>>,
    /// Set on the trial of every candidate fitted at once ([`JOINT_ABOVE_NOISE`])
    /// and on the pruned model kept from it.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub joint: bool,
    /// Set on the trial of a named effect's richer form (its candidate's
    /// `extension`, e.g. "walls"), tried once the search has ended.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub form: Option<&'static str>,
}

/// What the search kept: each effect with the model before and after it was added.
pub(crate) struct Selection {
    pub current: ModelFit,
    /// (effects added together, model before, model after), in the order added.
    pub added: Vec<(Vec<EffectKind>, ModelFit, ModelFit)>,
    pub trials: Vec<CandidateTrial>,
    /// The single fits of the last round, when it kept nothing: each candidate
    /// left out, fitted on top of the final model (the evidence for its verdict).
    pub left_out: Vec<(EffectKind, ModelFit)>,
}

/// Gates and search settings.
pub(crate) struct Gates {
    pub min_holdout_gain: f64,
    pub noise_c: f64,
}

/// Reported as the search goes: round, what is being fitted.
pub type Progress<'a> = &'a mut dyn FnMut(&str);

/// One scored try of `effects` on top of `current`.
fn score(
    gates: &Gates,
    round: usize,
    current: &ModelFit,
    effects: &[EffectKind],
    fit: &ModelFit,
) -> (CandidateTrial, bool) {
    let gain = 1.0 - fit.holdout_rmse_c / current.holdout_rmse_c;
    let delta_bic = if effects.len() >= 2 {
        pair_delta_bic(current, fit)
    } else {
        delta_bic(current, fit)
    };
    let edge = effects.iter().find_map(|e| pinned_parameter(fit, *e));
    let trial = CandidateTrial {
        round,
        effects: effects.to_vec(),
        rmse_c: fit.rmse_c,
        holdout_rmse_c: fit.holdout_rmse_c,
        holdout_gain: gain,
        delta_bic,
        accepted: false,
        pinned: edge,
        kept_over: None,
        joint: false,
        form: None,
    };
    let accepted = passes_but_for_pinning(gates, current, fit, &trial) && trial.pinned.is_none();
    (trial, accepted)
}

/// Every gate of [`score`] but the pinned-parameter one.
fn passes_but_for_pinning(
    gates: &Gates,
    current: &ModelFit,
    fit: &ModelFit,
    trial: &CandidateTrial,
) -> bool {
    // The part of the held-out error the term explains, in quadrature: it must
    // stand above the measurement noise itself, or the term is fitting slow
    // sensor wander rather than physics.
    let explained_c = (current.holdout_rmse_c.powi(2) - fit.holdout_rmse_c.powi(2))
        .max(0.0)
        .sqrt();
    trial.holdout_gain >= gates.min_holdout_gain
        && explains_a_real_residual(explained_c, gates.noise_c)
        && trial.delta_bic < -BIC_EVIDENCE
        && fit.holdout_rmse_c.is_finite()
}

/// A start for `current` plus two new effects: each new effect's parameters as
/// its own single fit of this round left them, everything else as `current`.
fn warm_pair(current: &ModelFit, pair: [(EffectKind, &ModelFit); 2]) -> (Space, Vec<f64>) {
    let mut effects = current.space.effects.clone();
    effects.extend(pair.iter().map(|(e, _)| *e));
    let space = current.space.with_effects(&effects);
    let mut plant = current.plant.clone();
    for (e, _) in &pair {
        plant.effects.enable_default(*e);
    }
    let mut theta = space.theta_of(&plant);
    space.carry_room_offsets(&mut theta, &current.space, &current.theta);
    for (e, single) in pair {
        if let (Some(to), Some(from)) = (space.range_of(e), single.space.range_of(e)) {
            theta[to].copy_from_slice(&single.theta[from]);
        }
    }
    (space, theta)
}

/// Held-out RMSEs within this fraction of the round's best are a tie: the
/// held-out tail (30 % of a session, with strongly autocorrelated residuals)
/// cannot tell them apart.
pub(crate) const HOLDOUT_TIE: f64 = 0.05;
/// In a tie the fitted part's evidence decides, but only when it is very
/// strong: a ΔBIC lower by more than 10 (Kass & Raftery's "very strong" on
/// the 2·ln Bayes-factor scale) than the held-out best's. On the radiation
/// recording of seed 3 the power dependence held out 0.0766 °C and radiation
/// 0.0781 °C (2 % apart), while radiation fitted the 70 % to the noise
/// (0.057 °C, ΔBIC −528 against −319): the lower held-out figure named the
/// wrong term. On the lag + latent heat recording of seed 1 a lag (0.928 °C,
/// ΔBIC −6.5) and a delay (0.931 °C, −6.7) tie on both, and the held-out
/// best stays.
pub(crate) const BIC_DECISIVE: f64 = 10.0;

/// A candidate (or pair) that passed every gate in a round: its effects, its
/// fit, and its ΔBIC against the round's model.
type Passed = (Vec<EffectKind>, ModelFit, f64);

/// The option a round keeps, and the effects of the one with the lowest
/// held-out RMSE when that is another.
#[allow(clippy::type_complexity)]
fn choose(
    mut options: Vec<Passed>,
) -> Option<(Vec<EffectKind>, ModelFit, Option<Vec<EffectKind>>)> {
    let scores: Vec<(f64, f64)> = options
        .iter()
        .map(|(_, fit, delta_bic)| (fit.holdout_rmse_c, *delta_bic))
        .collect();
    let (kept, held_out_best) = tie_break(&scores)?;
    let over = (kept != held_out_best).then(|| options[held_out_best].0.clone());
    let (effects, fit, _) = options.swap_remove(kept);
    Some((effects, fit, over))
}

/// Of options scored (held-out RMSE, ΔBIC): the lowest held-out RMSE, unless
/// another is tied with it ([`HOLDOUT_TIE`]) and has a decisively lower ΔBIC
/// ([`BIC_DECISIVE`]); then the tied one with the lowest ΔBIC. Returns (the
/// index kept, the index of the lowest held-out RMSE); `None` for no options.
fn tie_break(scores: &[(f64, f64)]) -> Option<(usize, usize)> {
    let (held_out_best, best) = scores
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0))?;
    let (by_bic, tied) = scores
        .iter()
        .enumerate()
        .filter(|(_, s)| s.0 <= best.0 * (1.0 + HOLDOUT_TIE))
        .min_by(|a, b| a.1.1.total_cmp(&b.1.1))?;
    let kept = if tied.1 < best.1 - BIC_DECISIVE {
        by_bic
    } else {
        held_out_best
    };
    Some((kept, held_out_best))
}

/// `fit` applied to every item, the items spread over the machine's cores
/// as each core comes free (the fits of one round are independent; inside each, the Jacobian's
/// columns are spread too, but the line-search replays and the starting
/// grid are serial). `done` hears of each fit as it finishes, in any order;
/// the fits come back in the items' order, so the search is the same on any
/// number of cores.
pub(crate) fn fit_each<T: Sync>(
    items: &[T],
    fit: impl Fn(&T) -> ModelFit + Sync,
    done: &mut dyn FnMut(&T, &ModelFit),
) -> Vec<ModelFit> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(items.len());
    if threads <= 1 {
        return items
            .iter()
            .map(|item| {
                let f = fit(item);
                done(item, &f);
                f
            })
            .collect();
    }
    let mut out: Vec<Option<ModelFit>> = vec![None; items.len()];
    // Each worker takes the next item when it is free: the fits of a round
    // differ in cost several-fold (a room cycle's against a delay's).
    let next = std::sync::atomic::AtomicUsize::new(0);
    let next = &next;
    std::thread::scope(|s| {
        let (tx, rx) = std::sync::mpsc::channel();
        let fit = &fit;
        for _ in 0..threads {
            let tx = tx.clone();
            s.spawn(move || {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(item) = items.get(k) else { break };
                    // The receiver outlives the workers (same scope).
                    let _ = tx.send((k, fit(item)));
                }
            });
        }
        drop(tx);
        for (k, f) in rx {
            done(&items[k], &f);
            out[k] = Some(f);
        }
    });
    // A worker that panicked has already propagated out of the scope.
    out.into_iter().flatten().collect()
}

/// Forward selection (singles, then pairs when no single passes), the
/// backward pass, and, when that leaves several times the noise, every
/// candidate fitted together and pruned.
pub(crate) fn select(
    fitter: &Fitter<'_>,
    nominal: &ModelFit,
    candidates: &[EffectKind],
    gates: &Gates,
    progress: Progress<'_>,
) -> Selection {
    let mut current = nominal.clone();
    let mut trials: Vec<CandidateTrial> = Vec::new();
    let mut added: Vec<(Vec<EffectKind>, ModelFit, ModelFit)> = Vec::new();
    let mut remaining: Vec<EffectKind> = candidates.to_vec();
    let mut left_out = Vec::new();
    let mut round = 0;
    while !remaining.is_empty() && current.holdout_rmse_c > NOISE_FLOOR * gates.noise_c {
        round += 1;
        let mut singles: Vec<(EffectKind, ModelFit)> = Vec::new();
        let mut options: Vec<Passed> = Vec::new();
        let base = describe(&current.space.effects);
        let fits = fit_each(
            &remaining,
            |&e| {
                let (space, theta) = fitter.start_with(&current, e);
                fitter.fit(&space, &theta)
            },
            &mut |e, fit| {
                progress(&format!(
                    "round {round}: {base} + {e}: held out {:.3} °C",
                    fit.holdout_rmse_c
                ))
            },
        );
        for (&e, fit) in remaining.iter().zip(fits) {
            let (trial, accepted) = score(gates, round, &current, &[e], &fit);
            if accepted {
                options.push((vec![e], fit.clone(), trial.delta_bic));
            }
            trials.push(trial);
            singles.push((e, fit));
        }
        if options.is_empty() && remaining.len() >= 2 {
            // No single term passes: two that only explain the residual together
            // (e.g. a lag and the transformation) may. A pair's members must each
            // have done better than the current model alone, held out or on the
            // fitted part's BIC: a term that fits far better but cannot hold out
            // better alone may be waiting for its partner (all eight at seed 3,
            // every grid refined: the lag at ΔBIC −245 held out 0.400 against
            // 0.399 °C; with the drift, which the held-out tail needs, the pair
            // passed).
            let helpful: Vec<&(EffectKind, ModelFit)> = singles
                .iter()
                .filter(|(_, f)| {
                    f.holdout_rmse_c < current.holdout_rmse_c
                        || delta_bic(&current, f) < -BIC_EVIDENCE
                })
                .collect();
            let pairs: Vec<[&(EffectKind, ModelFit); 2]> = helpful
                .iter()
                .enumerate()
                .flat_map(|(i, a)| helpful[i + 1..].iter().map(move |b| [*a, *b]))
                .collect();
            let fits = fit_each(
                &pairs,
                |[a, b]| {
                    let (space, theta) = warm_pair(&current, [(a.0, &a.1), (b.0, &b.1)]);
                    fitter.fit(&space, &theta)
                },
                &mut |[a, b], fit| {
                    progress(&format!(
                        "round {round}: {base} + {} and {} together: held out {:.3} °C",
                        a.0, b.0, fit.holdout_rmse_c
                    ))
                },
            );
            for ([a, b], fit) in pairs.into_iter().zip(fits) {
                let pair = [a.0, b.0];
                let (trial, mut accepted) = score(gates, round, &current, &pair, &fit);
                // Together they must beat each of them alone by the same margin,
                // or the pair is one term plus a passenger.
                accepted &= [&a.1, &b.1].iter().all(|single| {
                    fit.holdout_rmse_c <= (1.0 - gates.min_holdout_gain) * single.holdout_rmse_c
                });
                if accepted {
                    options.push((pair.to_vec(), fit, trial.delta_bic));
                }
                trials.push(trial);
            }
        }
        let Some((effects, fit, over)) = choose(options) else {
            left_out = singles;
            break;
        };
        if let Some(t) = trials
            .iter_mut()
            .rev()
            .find(|t| t.round == round && t.effects == effects)
        {
            t.accepted = true;
            t.kept_over = over;
        }
        remaining.retain(|e| !effects.contains(e));
        added.push((effects, current.clone(), fit.clone()));
        current = fit;
    }

    let dropped = backward(fitter, gates, &mut current, None, progress);
    forget_dropped(&mut added, &dropped);
    // Still far from the noise: what is left may explain the residual only all
    // together. Fit every candidate at once, then prune what it did not need.
    let left: Vec<EffectKind> = candidates
        .iter()
        .copied()
        .filter(|e| !current.space.effects.contains(e))
        .collect();
    if current.holdout_rmse_c > JOINT_ABOVE_NOISE * gates.noise_c && left.len() >= 3 {
        round += 1;
        let (trial, mut fit) = joint(fitter, gates, round, &current, candidates, &left, progress);
        let promising = passes_but_for_pinning(gates, &current, &fit, &trial);
        trials.push(trial);
        if promising {
            backward(fitter, gates, &mut fit, Some(&left), progress);
            drop_pinned(fitter, &mut fit, &left, progress);
            let kept: Vec<EffectKind> = left
                .iter()
                .copied()
                .filter(|e| fit.space.effects.contains(e))
                .collect();
            // What is left of it must pass every gate a pair passes.
            let (mut trial, accepted) = score(gates, round, &current, &kept, &fit);
            trial.joint = true;
            trial.accepted = accepted && !kept.is_empty();
            let keep = trial.accepted;
            trials.push(trial);
            if keep {
                added.push((kept, current.clone(), fit.clone()));
                current = fit;
                // Their fits were on top of the model before: each candidate
                // still out is fitted again on top of this one for its verdict.
                left_out.clear();
            }
        }
    }
    // A named term with a richer form (the chamber's walls, the lag's air
    // coupling) is tried in it now: nested in the plain term, judged on the
    // same gates against the model as it stands.
    let richer: Vec<EffectKind> = current
        .space
        .effects
        .iter()
        .copied()
        .filter(|e| candidate(*e).extension.is_some() && !current.space.refined.contains(e))
        .collect();
    for effect in richer {
        // The backward pass after an earlier richer form may have dropped it.
        if !current.space.effects.contains(&effect) {
            continue;
        }
        round += 1;
        let (trial, fit) = refine(fitter, gates, round, &current, effect, progress);
        let keep = trial.accepted;
        trials.push(trial);
        if keep {
            current = fit;
            left_out.clear();
            // A term kept only to cover for the plain form may be redundant
            // now (the enclosure alone at seed 4: radiation stood in for the
            // walls' slow warming): the backward pass again, over the others.
            let others = all_but(&current.space.effects, effect);
            let dropped = backward(fitter, gates, &mut current, Some(&others), progress);
            forget_dropped(&mut added, &dropped);
        }
    }
    Selection {
        current,
        added,
        trials,
        left_out,
    }
}

/// `effect`, already in `current`, fitted in its richer form from the
/// current model, and its trial (accepted if it passes every gate).
fn refine(
    fitter: &Fitter<'_>,
    gates: &Gates,
    round: usize,
    current: &ModelFit,
    effect: EffectKind,
    progress: Progress<'_>,
) -> (CandidateTrial, ModelFit) {
    let form = candidate(effect).extension.as_ref().map(|x| x.name);
    let (space, theta) = fitter.start_refined(current, effect);
    let fit = fitter.fit(&space, &theta);
    progress(&format!(
        "round {round}: {} with {effect} in its richer form ({}): held out {:.3} °C",
        describe(&current.space.effects),
        form.unwrap_or("-"),
        fit.holdout_rmse_c
    ));
    let (mut trial, accepted) = score(gates, round, current, &[effect], &fit);
    trial.form = form;
    trial.accepted = accepted;
    (trial, fit)
}

/// When the stepwise search (and its backward pass) leaves more than this
/// many times the measurement noise held out, every candidate is fitted
/// together ([`joint`]). Below it the single effects of docs/sysid.md's
/// matrix end (the worst, an enclosure at seed 1, at 3.8×), and fitting all
/// nine from two starts costs 1–10 s; all eight effects at seed 1 stopped at
/// the delay and a room drift, 15× the noise: its latent heat, enclosure and
/// the heater's falling power explain the recording only together (each alone,
/// or in pairs, held out worse), and the joint fit names all eight.
const JOINT_ABOVE_NOISE: f64 = 4.0;

/// The joint fit's step limit (a fit's default is 40). From the plant file's
/// defaults the 22 parameters of every candidate can wander for all 40 steps:
/// 16 s at all eight seed 11, where it is refused anyway; at 20 seed 1's joint
/// fit holds out the same 0.137 °C. The pruning refits run to convergence.
const JOINT_ITERATIONS: usize = 20;

/// Every candidate fitted at once on top of `current` (the round's number is
/// `round`; `left` are the candidates it lacks), from two starts, the lower
/// fit kept: the plant file's values with every effect at its default (a
/// greedy search can park the nominal parameters far from the truth: at seed
/// 1 a 3.1 s delay and a room 4 °C warm), and `current` with what it lacks at
/// its defaults. It is worth pruning if it passes every gate but the pinned
/// one (with every candidate in, a term that is not there runs to the edge of
/// its range; the pruned model must pass all).
fn joint(
    fitter: &Fitter<'_>,
    gates: &Gates,
    round: usize,
    current: &ModelFit,
    candidates: &[EffectKind],
    left: &[EffectKind],
    progress: Progress<'_>,
) -> (CandidateTrial, ModelFit) {
    let space = current.space.with_effects(candidates);
    let mut fresh = fitter.base.clone();
    fresh.effects = Default::default();
    let starts: Vec<Vec<f64>> = [&fresh, &current.plant]
        .iter()
        .map(|plant| {
            // `theta_of` enables every effect of the space at its default.
            let mut theta = space.theta_of(plant);
            space.carry_room_offsets(&mut theta, &current.space, &current.theta);
            theta
        })
        .collect();
    let base = describe(&current.space.effects);
    let fits = fit_each(
        &starts,
        |t| fitter.fit_within(&space, t, JOINT_ITERATIONS),
        &mut |_, fit| {
            progress(&format!(
                "round {round}: {base} + every other candidate together, one start: held out {:.3} °C",
                fit.holdout_rmse_c
            ))
        },
    );
    let fit = fits
        .into_iter()
        .min_by(|a, b| a.rmse_c.total_cmp(&b.rmse_c))
        .unwrap_or_else(|| current.clone());
    let (mut trial, _) = score(gates, round, current, left, &fit);
    trial.joint = true;
    (trial, fit)
}

/// `effects` but `effect`.
fn all_but(effects: &[EffectKind], effect: EffectKind) -> Vec<EffectKind> {
    effects.iter().copied().filter(|e| *e != effect).collect()
}

/// Takes what a backward pass `dropped` out of the groups the search `added`
/// (a group left empty goes).
fn forget_dropped(added: &mut Vec<(Vec<EffectKind>, ModelFit, ModelFit)>, dropped: &[EffectKind]) {
    for (group, _, _) in added.iter_mut() {
        group.retain(|e| !dropped.contains(e));
    }
    added.retain(|(group, _, _)| !group.is_empty());
}

/// `fit` without `effect`, refitted from `fit`'s values.
fn refit_without(fitter: &Fitter<'_>, fit: &ModelFit, effect: EffectKind) -> ModelFit {
    let space = fit.space.with_effects(&all_but(&fit.space.effects, effect));
    let mut theta = space.theta_of(&fit.plant);
    space.carry_room_offsets(&mut theta, &fit.space, &fit.theta);
    fitter.fit(&space, &theta)
}

/// Drops, one at a time and refitting after each, the effects of `group` that
/// `fit` still needs a parameter pinned at the edge of its range for.
fn drop_pinned(
    fitter: &Fitter<'_>,
    fit: &mut ModelFit,
    group: &[EffectKind],
    progress: Progress<'_>,
) {
    while let Some(e) = group
        .iter()
        .copied()
        .find(|e| fit.space.effects.contains(e) && pinned_parameter(fit, *e).is_some())
    {
        let without = refit_without(fitter, fit, e);
        progress(&format!(
            "{} without {e} (pinned): held out {:.3} °C",
            describe(&fit.space.effects),
            without.holdout_rmse_c
        ));
        *fit = without;
    }
}

/// The backward pass: an effect kept early may be redundant once a later one
/// is in. Each pass refits the model without each effect (of `droppable`, or
/// all) and drops the first in order whose absence costs less than half the
/// held-out gain a term must bring; until none does. Returns what it dropped.
fn backward(
    fitter: &Fitter<'_>,
    gates: &Gates,
    current: &mut ModelFit,
    droppable: Option<&[EffectKind]>,
    progress: Progress<'_>,
) -> Vec<EffectKind> {
    let mut dropped = Vec::new();
    while current.space.effects.len() > 1 {
        let tried: Vec<EffectKind> = current
            .space
            .effects
            .iter()
            .copied()
            .filter(|e| droppable.is_none_or(|d| d.contains(e)))
            .collect();
        let kept = describe(&current.space.effects);
        let withouts = fit_each(
            &tried,
            |&e| refit_without(fitter, current, e),
            &mut |e, fit| {
                progress(&format!(
                    "backward pass: {kept} without {e}: held out {:.3} °C",
                    fit.holdout_rmse_c
                ))
            },
        );
        // The first in order that is redundant goes, as one at a time would.
        let Some((&e, without)) = tried.iter().zip(withouts).find(|(_, without)| {
            1.0 - current.holdout_rmse_c / without.holdout_rmse_c < gates.min_holdout_gain / 2.0
        }) else {
            break;
        };
        tracing::info!(effect = %e, "dropping a redundant effect in the backward pass");
        dropped.push(e);
        *current = without;
    }
    dropped
}

/// No search: `effects` (the base plant's own) refitted together from the
/// base plant's values, kept as one group (`sysid --refit`).
pub(crate) fn refit(
    fitter: &Fitter<'_>,
    nominal: &ModelFit,
    base: &PlantParams,
    effects: &[EffectKind],
    progress: Progress<'_>,
) -> Selection {
    progress(&format!(
        "refitting the plant file's {} effects",
        effects.len()
    ));
    // Each effect in the form the plant file has it (walls and all).
    let space = Space::refined(effects, &Space::of_plant(base).refined)
        .with_room_offsets(nominal.space.room_offsets);
    let mut theta = space.theta_of(base);
    space.carry_room_offsets(&mut theta, &nominal.space, &nominal.theta);
    let fit = fitter.fit(&space, &theta);
    Selection {
        current: fit.clone(),
        added: vec![(fit.space.effects.clone(), nominal.clone(), fit)],
        trials: Vec::new(),
        left_out: Vec::new(),
    }
}

/// Effects as `a + b`, or "nominal" for none.
pub(crate) fn describe(effects: &[EffectKind]) -> String {
    if effects.is_empty() {
        "nominal".into()
    } else {
        effects
            .iter()
            .map(|e| e.name())
            .collect::<Vec<_>>()
            .join(" + ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_out_tie_goes_to_the_fitted_parts_evidence() {
        // Radiation against the power dependence at seed 3: 2 % apart held
        // out, radiation far ahead on ΔBIC.
        assert_eq!(
            tie_break(&[(0.0766, -319.3), (0.0781, -528.1)]),
            Some((1, 0))
        );
    }

    #[test]
    fn a_clear_held_out_win_is_not_overruled_by_the_bic() {
        assert_eq!(tie_break(&[(0.070, -100.0), (0.080, -900.0)]), Some((0, 0)));
        assert_eq!(tie_break(&[(0.090, -900.0), (0.070, -100.0)]), Some((1, 1)));
    }

    #[test]
    fn a_tie_on_both_scores_keeps_the_held_out_best() {
        // A lag against a delay at lag + latent heat seed 1.
        assert_eq!(tie_break(&[(0.9283, -6.5), (0.9313, -6.7)]), Some((0, 0)));
    }

    fn fit_with(effects: &[EffectKind], residuals: Vec<f64>) -> ModelFit {
        let space = Space::new(effects);
        ModelFit {
            theta: vec![0.0; space.len()],
            space,
            std_theta: Vec::new(),
            correlation: Vec::new(),
            plant: PlantParams::nominal(),
            rmse_c: 0.0,
            holdout_rmse_c: 0.0,
            bic: 0.0,
            residuals,
            holdout_sim: Vec::new(),
        }
    }

    #[test]
    fn a_pair_is_judged_on_the_footing_of_its_own_residuals() {
        // The seed-6 numbers: a smooth misfit (lag-1 autocorrelation at the
        // clamp) against a pair that leaves 29 % of its squared error as
        // residuals that change sign from sample to sample.
        let n = 3360;
        let smooth: Vec<f64> = (0..n).map(|k| (k as f64 / 200.0).sin()).collect();
        let ssr = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
        let scale = (0.29 * ssr(&smooth) / n as f64).sqrt();
        // +, −, − repeating: lag-1 autocorrelation −0.5, n_eff at its cap n.
        let rough: Vec<f64> = (0..n)
            .map(|k| if k % 3 == 0 { scale } else { -scale })
            .collect();
        let smaller = fit_with(&[], smooth);
        let pair = fit_with(
            &[EffectKind::LatentHeat, EffectKind::EnclosureHeating],
            rough,
        );
        assert!(pair.space.len() >= 6);
        assert!(
            delta_bic(&smaller, &pair) > 0.0,
            "refused on the smaller footing"
        );
        assert!(pair_delta_bic(&smaller, &pair) < 0.0, "kept on its own");
        // Both footings agree where the two models' residuals are alike.
        let same = fit_with(
            &[EffectKind::LatentHeat, EffectKind::EnclosureHeating],
            smaller.residuals.iter().map(|r| 0.5 * r).collect(),
        );
        assert!((delta_bic(&smaller, &same) - pair_delta_bic(&smaller, &same)).abs() < 1e-9);
    }

    #[test]
    fn fits_come_back_in_the_items_order_and_each_is_reported_once() {
        let items: Vec<usize> = (0..9).collect();
        let mut heard = Vec::new();
        let fits = fit_each(
            &items,
            |&k| fit_with(&[], vec![k as f64]),
            &mut |&k, fit| heard.push((k, fit.residuals[0])),
        );
        let order: Vec<f64> = fits.iter().map(|f| f.residuals[0]).collect();
        assert_eq!(order, (0..9).map(|k| k as f64).collect::<Vec<_>>());
        heard.sort_by_key(|(k, _)| *k);
        assert_eq!(heard, (0..9).map(|k| (k, k as f64)).collect::<Vec<_>>());
        assert!(fit_each(&[] as &[usize], |_| unreachable!(), &mut |_, _| ()).is_empty());
    }

    #[test]
    fn one_option_is_kept_and_none_is_none() {
        assert_eq!(tie_break(&[(0.2, 5.0)]), Some((0, 0)));
        assert_eq!(tie_break(&[]), None);
    }
}
