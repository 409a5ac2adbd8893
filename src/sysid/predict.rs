//! Held-out prediction from the observer's estimate: what a plant file is
//! worth to the model-predictive controller.
//!
//! The open-loop replay ([`super::replay`]) is what the fit minimises and the
//! gates compare, because a free run is what exposes slow physics. It also
//! charges a model with what no model can follow: a random process — the
//! jitter of a late heater's commands, a room that wanders — accumulates in
//! a free run for as long as the recording lasts. A controller never
//! predicts that far. The MPC ([`crate::control::mpc`]) predicts
//! `horizon_s` ahead from its observer's estimate
//! ([`crate::control::observer`]), re-anchored on every reading. This scores
//! a plant file the same way: the same observer runs along the held-out
//! trace, and from every scored sample the model predicts the reading some
//! seconds ahead through the recorded actuations. The score is reported next
//! to the replay's and selects nothing.

use super::replay::Trace;
use crate::actions::Actuation;
use crate::control::observer::{ObserverConfig, PlantObserver};
use crate::plant::PlantParams;
use serde::Serialize;
use std::ops::Range;

/// Horizons the report gives: a short look ahead, the MPC's default horizon,
/// and three of the spring's time constants.
pub const HORIZONS_S: [f64; 3] = [10.0, 40.0, 120.0];

/// One horizon's held-out prediction error under both models.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HorizonScore {
    pub horizon_s: f64,
    /// RMS of measured − predicted reading `horizon_s` ahead, °C.
    pub nominal_rmse_c: f64,
    pub improved_rmse_c: f64,
    /// Predictions scored under each (origins whose target is held out too;
    /// fewer where a model's prediction was not a number).
    pub nominal_predictions: usize,
    pub improved_predictions: usize,
}

/// RMS error of `params`' predictions `horizons_s` ahead (ascending; one
/// figure per horizon, and the number of predictions), from every
/// `origin_every`-th sample of each of `ranges` whose target is in the same
/// range. Each segment of `trace` is filtered by an `observer` of its own
/// from its first reading, in a room `room_offsets_c[k]` warmer than
/// `params`' (missing: 0).
pub fn prediction_rmse_c(
    params: &PlantParams,
    trace: &Trace,
    ranges: &[Range<usize>],
    room_offsets_c: &[f64],
    horizons_s: &[f64],
    observer: ObserverConfig,
    origin_every: usize,
) -> Vec<(f64, usize)> {
    debug_assert!(horizons_s.is_sorted(), "horizons ascending: {horizons_s:?}");
    let origin_every = origin_every.max(1);
    let longest_s = horizons_s.iter().copied().fold(0.0, f64::max);
    let mut sq = vec![0.0; horizons_s.len()];
    let mut n = vec![0usize; horizons_s.len()];
    let actuation = |k: usize| Actuation {
        duty_pct: trace.duty_pct[k],
        fan: trace.fan[k],
    };
    for (seg, segment) in trace.segment_ranges().enumerate() {
        let mut segment_params = params.clone();
        segment_params.environment.ambient_c += room_offsets_c.get(seg).copied().unwrap_or(0.0);
        let mut observer = PlantObserver::new(segment_params, observer);
        let scored: Vec<&Range<usize>> = ranges
            .iter()
            .filter(|r| r.start >= segment.start && r.end <= segment.end)
            .collect();
        for k in segment.clone() {
            // What acted over the period that ended at this reading.
            let (applied, dt_s) = match k.checked_sub(1).filter(|&j| j >= segment.start) {
                Some(j) => (Some(actuation(j)), trace.t_s[k] - trace.t_s[j]),
                None => (None, 0.0),
            };
            observer.update_actuated(applied, dt_s, trace.measured_c[k]);
            let Some(range) = scored.iter().find(|r| r.contains(&k)) else {
                continue;
            };
            if (k - range.start) % origin_every != 0 {
                continue;
            }
            // From the estimate now, through what was applied next.
            let mut plant = observer.predictor().clone();
            let mut next = 0;
            for j in k..range.end - 1 {
                plant.step(actuation(j), (trace.t_s[j + 1] - trace.t_s[j]).max(0.0));
                let ahead_s = trace.t_s[j + 1] - trace.t_s[k];
                while next < horizons_s.len() && ahead_s >= horizons_s[next] - 1e-9 {
                    let e = trace.measured_c[j + 1] - plant.sensed_temp_c();
                    if e.is_finite() {
                        sq[next] += e * e;
                        n[next] += 1;
                    }
                    next += 1;
                }
                if ahead_s >= longest_s - 1e-9 {
                    break;
                }
            }
        }
    }
    sq.iter()
        .zip(&n)
        .map(|(s, &n)| {
            if n == 0 {
                (f64::NAN, 0)
            } else {
                ((s / n as f64).sqrt(), n)
            }
        })
        .collect()
}

/// How fast an observer lets its estimates move: the rates [`tune_observer`]
/// chooses, each from a small grid that starts at still (0).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ObserverRates {
    /// Of the model's own states, as a multiple of the MPC's defaults.
    pub state_noise_scale: f64,
    /// Of the unmodelled heat, W/√s.
    pub disturbance_noise_w: f64,
    /// Of a room offset, °C/√s (0: none estimated).
    pub room_noise_c: f64,
}

impl ObserverRates {
    /// The MPC's observer with these rates and `noise_c` as its measurement noise.
    pub fn config(self, noise_c: f64) -> ObserverConfig {
        ObserverConfig {
            measurement_noise_c: Some(noise_c),
            state_noise_scale: self.state_noise_scale,
            disturbance_noise_w: self.disturbance_noise_w,
            room_noise_c: self.room_noise_c,
            initial_room_c: if self.room_noise_c > 0.0 {
                INITIAL_ROOM_C
            } else {
                0.0
            },
            ..ObserverConfig::default()
        }
    }
}

/// The room offset's initial uncertainty when one is estimated, °C: a room a
/// degree off the plant file's is a large error.
pub const INITIAL_ROOM_C: f64 = 1.0;

/// The model's own states' random walk, × the MPC's defaults. 0 makes the
/// filter a least-squares fit of the starting state: its prediction is the
/// free run's from there, so re-anchoring never costs more than it gains on
/// the part the rates are chosen on.
pub const STATE_GRID: [f64; 3] = [0.0, 0.3, 1.0];

/// The unmodelled heat's random walk, W/√s. A perfect model predicts its
/// reading 40 s ahead at the noise with a still disturbance and at 2.2× it
/// with the MPC's default 0.003 (the estimate wanders by milliwatts, and a
/// milliwatt is ≈ 0.05 °C in equilibrium); a model that is off needs it to move.
pub const DISTURBANCE_GRID_W: [f64; 3] = [0.0, 1e-4, 1e-3];

/// A room offset's random walk, °C/√s. A room ±1.5 °C on a 20-minute cycle
/// is followed at 0.03.
pub const ROOM_GRID_C: [f64; 4] = [0.0, 1e-2, 3e-2, 1e-1];

/// The horizon the observer's rates are chosen at: the MPC's default.
pub const TUNING_HORIZON_S: f64 = 40.0;

/// A model in the comparison: its plant and each recording's room offset
/// (the fitted and the held-out trace have their segments in the same order).
pub struct Scored<'a> {
    pub plant: &'a PlantParams,
    pub rooms_c: &'a [f64],
}

/// The observer's rates that predict `fit` best [`TUNING_HORIZON_S`] ahead
/// (every segment whole, one origin in eight), one rate at a time: the
/// states' with still disturbances, then the room's, then the heat's.
pub fn tune_observer(model: &Scored, fit: &Trace, noise_c: f64) -> ObserverRates {
    let whole: Vec<Range<usize>> = fit.segment_ranges().collect();
    let score = |rates: ObserverRates| {
        prediction_rmse_c(
            model.plant,
            fit,
            &whole,
            model.rooms_c,
            &[TUNING_HORIZON_S],
            rates.config(noise_c),
            8,
        )[0]
        .0
    };
    let best = |grid: &[f64], with: &dyn Fn(f64) -> ObserverRates| {
        grid.iter()
            .map(|&q| (score(with(q)), q))
            .filter(|(e, _)| e.is_finite())
            .fold(
                (f64::INFINITY, grid[0]),
                |a, b| if b.0 < a.0 { b } else { a },
            )
            .1
    };
    let mut rates = ObserverRates {
        state_noise_scale: 0.0,
        disturbance_noise_w: 0.0,
        room_noise_c: 0.0,
    };
    rates.state_noise_scale = best(&STATE_GRID, &|k| ObserverRates {
        state_noise_scale: k,
        ..rates
    });
    rates.room_noise_c = best(&ROOM_GRID_C, &|r| ObserverRates {
        room_noise_c: r,
        ..rates
    });
    rates.disturbance_noise_w = best(&DISTURBANCE_GRID_W, &|h| ObserverRates {
        disturbance_noise_w: h,
        ..rates
    });
    rates
}

/// [`HORIZONS_S`] held out under the nominal and the improved model, each
/// with the observer's rates that predict its fitted part best.
pub fn horizon_scores(
    nominal: &Scored,
    improved: &Scored,
    fit: &Trace,
    holdout: &Trace,
    ranges: &[Range<usize>],
    noise_c: f64,
) -> Predictions {
    let score = |m: &Scored| {
        let rates = tune_observer(m, fit, noise_c);
        let scores = prediction_rmse_c(
            m.plant,
            holdout,
            ranges,
            m.rooms_c,
            &HORIZONS_S,
            rates.config(noise_c),
            2,
        );
        (rates, scores)
    };
    // The two models side by side (the machine this runs on has two cores or more).
    let ((nominal_observer, a), (improved_observer, b)) = std::thread::scope(|s| {
        let first = s.spawn(|| score(nominal));
        let second = score(improved);
        let first = first
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (first, second)
    });
    Predictions {
        nominal_observer,
        improved_observer,
        horizons: HORIZONS_S
            .iter()
            .zip(a.iter().zip(&b))
            .map(
                |(&horizon_s, (&(nom, n_nom), &(imp, n_imp)))| HorizonScore {
                    horizon_s,
                    nominal_rmse_c: nom,
                    improved_rmse_c: imp,
                    nominal_predictions: n_nom,
                    improved_predictions: n_imp,
                },
            )
            .collect(),
    }
}

/// The report's prediction figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Predictions {
    /// The observer's rates each model was scored with (chosen on the fitted part).
    pub nominal_observer: ObserverRates,
    pub improved_observer: ObserverRates,
    pub horizons: Vec<HorizonScore>,
}

#[cfg(test)]
// `&[a..b]` is a list of one scored range here, not a range's values.
#[allow(clippy::single_range_in_vec_init)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::plant::Plant;
    use crate::plant::effects::{ActuationDelay, RoomCycle, SensorLag};
    use crate::recording::RecordingRow;

    /// A noisy run of `truth`, 0.5 s a sample: duty levels and the fan in
    /// turn, `hold` samples each, between ≈ 30 and 65 °C.
    fn record(truth: &PlantParams, seed: u64, samples: usize, hold: usize) -> Trace {
        let mut plant = Plant::new(truth.clone(), seed);
        plant.set_temperature(30.0);
        let mut rows = Vec::new();
        for k in 0..samples {
            let action = match (k / hold) % 4 {
                0 => Action::heat_level(3),
                1 => Action::heat_level(5),
                2 => Action::FAN_ON,
                _ => Action::heat_level(4),
            };
            rows.push(RecordingRow::open_loop(
                k as f64 * 0.5,
                action,
                plant.measure().temp_c,
            ));
            plant.step(action.actuation(), 0.5);
        }
        Trace::from_rows(&rows)
    }

    /// The MPC's own state noise, with these disturbance rates.
    fn observer_for(noise_c: f64, heat: f64, room: f64) -> ObserverConfig {
        ObserverRates {
            state_noise_scale: 1.0,
            disturbance_noise_w: heat,
            room_noise_c: room,
        }
        .config(noise_c)
    }

    fn lagged() -> PlantParams {
        let mut p = PlantParams::nominal();
        p.effects.sensor_lag = Some(SensorLag::plain(3.0));
        p.effects.actuation_delay = Some(ActuationDelay { delay_s: 1.5 });
        p
    }

    fn free_run_rmse_c(model: &PlantParams, trace: &Trace, held: Range<usize>) -> f64 {
        let sim = super::super::replay::replay(model, trace);
        let r: Vec<f64> = trace.measured_c[held.clone()]
            .iter()
            .zip(&sim[held])
            .map(|(m, s)| m - s)
            .collect();
        crate::sysid::fit::rms(&r)
    }

    #[test]
    fn the_right_model_predicts_to_the_noise_and_a_wrong_one_does_not() {
        let truth = lagged();
        let noise_c = truth.sensor.noise_std_c;
        let trace = record(&truth, 7, 2400, 60);
        let held = [1600..2400];
        let still = observer_for(noise_c, 0.0, 0.0);
        let right = prediction_rmse_c(&truth, &trace, &held, &[], &HORIZONS_S, still, 1);
        for (h, &(rmse, n)) in HORIZONS_S.iter().zip(&right) {
            assert!(n > 500, "{h} s: {n} predictions");
            // The reading's noise (and one ADC count) is the floor.
            assert!(
                rmse < 1.3 * noise_c && rmse > 0.8 * noise_c,
                "{h} s: {rmse} against noise {noise_c}"
            );
        }
        // The default's wandering disturbance costs the perfect model at long horizons.
        let agile = observer_for(noise_c, ObserverConfig::default().disturbance_noise_w, 0.0);
        let wandering = prediction_rmse_c(&truth, &trace, &held, &[], &[40.0], agile, 1);
        assert!(wandering[0].0 > 1.5 * right[1].0, "{wandering:?} {right:?}");
        // The paper's model (no lag, no delay), with its best rates: however
        // it is re-anchored, it predicts a lagging, late reading early.
        let nominal = PlantParams::nominal();
        let model = Scored {
            plant: &nominal,
            rooms_c: &[],
        };
        let rates = tune_observer(&model, &trace, noise_c);
        let wrong = prediction_rmse_c(
            &nominal,
            &trace,
            &held,
            &[],
            &HORIZONS_S,
            rates.config(noise_c),
            1,
        );
        for ((h, &(w, _)), &(r, _)) in HORIZONS_S.iter().zip(&wrong).zip(&right) {
            assert!(w > 2.0 * r, "{h} s: wrong {w} vs right {r}");
        }
    }

    #[test]
    fn a_room_the_model_lacks_is_followed_where_a_free_run_is_charged_for_it() {
        // The room swings ±1.5 °C on a 20-minute triangle the model does not have.
        let model = lagged();
        let mut truth = model.clone();
        truth.effects.room_cycle = Some(RoomCycle {
            amplitude_c: 1.5,
            period_s: 1200.0,
            phase_s: 300.0,
        });
        let noise_c = truth.sensor.noise_std_c;
        let trace = record(&truth, 11, 2400, 60);
        let free_run = free_run_rmse_c(&model, &trace, 1600..2400);
        let scored = Scored {
            plant: &model,
            rooms_c: &[],
        };
        let rates = tune_observer(&scored, &trace, noise_c);
        assert!(
            rates.room_noise_c > 0.0,
            "a moving room needs a room that may move: {rates:?}"
        );
        let predict = |rates: ObserverRates| {
            prediction_rmse_c(
                &model,
                &trace,
                &[1600..2400],
                &[],
                &[40.0],
                rates.config(noise_c),
                1,
            )[0]
            .0
        };
        let ahead = predict(rates);
        assert!(free_run > 0.5, "free run {free_run}");
        assert!(ahead < 0.25 * free_run, "{ahead} vs {free_run}");
        // The heat flow alone, at its best rate, follows it less well: a
        // room's error is a heat flow the fan scales at every switch.
        let heat_only = DISTURBANCE_GRID_W
            .iter()
            .map(|&q| {
                predict(ObserverRates {
                    disturbance_noise_w: q,
                    room_noise_c: 0.0,
                    ..rates
                })
            })
            .fold(f64::INFINITY, f64::min);
        assert!(heat_only > 2.0 * ahead, "{heat_only} vs {ahead}");
    }

    /// Two recordings, the second in a room 3 °C warmer: each is filtered
    /// from its own start in its own room, as if alone, and scored on its own range.
    #[test]
    fn each_segment_is_predicted_alone_in_its_own_room() {
        let model = lagged();
        let mut warmer = model.clone();
        warmer.environment.ambient_c += 3.0;
        let first = record(&model, 5, 800, 60);
        let second = record(&warmer, 6, 800, 50);
        let both = first.clone().then(&second);
        let cfg = observer_for(0.05, 0.0, 0.0);
        let together = prediction_rmse_c(
            &model,
            &both,
            &[400..800, 1200..1600],
            &[0.0, 3.0],
            &[40.0],
            cfg,
            1,
        );
        let alone = |p: &PlantParams, t: &Trace| {
            prediction_rmse_c(p, t, &[400..800], &[], &[40.0], cfg, 1)[0]
        };
        let (a, b) = (alone(&model, &first), alone(&warmer, &second));
        assert_eq!(together[0].1, a.1 + b.1);
        let pooled =
            ((a.0 * a.0 * a.1 as f64 + b.0 * b.0 * b.1 as f64) / (a.1 + b.1) as f64).sqrt();
        assert!(
            (together[0].0 - pooled).abs() < 1e-9,
            "{together:?} vs {pooled}"
        );
        // Without its room the second recording is predicted worse.
        let roomless = prediction_rmse_c(&model, &both, &[1200..1600], &[], &[40.0], cfg, 1);
        assert!(roomless[0].0 > 2.0 * b.0, "{roomless:?} vs {b:?}");
    }

    #[test]
    fn only_targets_inside_the_scored_range_count() {
        let truth = lagged();
        let trace = record(&truth, 3, 400, 40);
        let cfg = observer_for(0.05, 0.0, 0.0);
        // 100 samples scored, 0.5 s apart: a 10 s horizon reaches 20 on, so 80 origins.
        let r = prediction_rmse_c(&truth, &trace, &[300..400], &[], &[10.0, 60.0], cfg, 1);
        assert_eq!(r[0].1, 80);
        assert_eq!(r[1].1, 0);
        assert!(r[1].0.is_nan());
        // Every fourth of them.
        let r = prediction_rmse_c(&truth, &trace, &[300..400], &[], &[10.0], cfg, 4);
        assert_eq!(r[0].1, 20);
    }
}
