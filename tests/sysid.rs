//! The mismatch tool's proof: recordings from `smagrip synth`'s concealed-effect
//! plant (each effect made by a law of its own, see `src/synth/truth.rs`) must
//! be diagnosed correctly by `smagrip sysid`:
//!
//! - each effect concealed alone is named — and nothing else — and its
//!   parameters are recovered within the tolerances stated in docs/sysid.md;
//! - combinations are all named;
//! - a recording with no hidden effect yields no findings;
//! - whenever an effect is present the held-out RMSE falls by at least 50 %
//!   (radiation at seed 3, 43 %, is the one exception, tested for its tie).
//!
//! The seeds are fixed so the tests are exact; docs/sysid.md has the same
//! matrix over more seeds, misses included.

mod common_cli;

use common_cli::smagrip;
use smagrip::plant::{EffectKind, PlantParams};
use smagrip::synth::{SynthConfig, TruthSpec, generate};
use smagrip::sysid::{Analysis, Recordings, SysidOptions, analyse};
use std::collections::BTreeMap;

fn analyse_synth(effects: &[EffectKind], seed: u64) -> (Analysis, TruthSpec) {
    analyse_config(&SynthConfig::new(effects.to_vec(), seed, 40.0))
}

fn analyse_config(cfg: &SynthConfig) -> (Analysis, TruthSpec) {
    let (recording, truth) = generate(cfg);
    let analysis = analyse(
        &recording,
        None,
        &PlantParams::nominal(),
        &SysidOptions::default(),
    )
    .expect("analysis runs");
    (analysis, truth)
}

/// "All eight": every candidate but the room cycle, the ninth.
fn all_eight() -> Vec<EffectKind> {
    let all: Vec<EffectKind> = EffectKind::ALL
        .into_iter()
        .filter(|e| *e != EffectKind::RoomCycle)
        .collect();
    assert_eq!(all.len(), 8);
    all
}

/// The kept trial whose number of effects `size` accepts.
fn kept_trial(a: &Analysis, size: impl Fn(usize) -> bool) -> &smagrip::sysid::CandidateTrial {
    a.report
        .candidates
        .iter()
        .find(|t| t.accepted && size(t.effects.len()))
        .unwrap_or_else(|| panic!("no such trial was kept: {:#?}", a.report.candidates))
}

fn assert_held_out_below(a: &Analysis, times_noise: f64) {
    let improved = a.report.improved.holdout_rmse_c;
    assert!(
        improved < times_noise * a.report.noise_c,
        "held out {improved:.3} °C, noise {:.3} °C",
        a.report.noise_c
    );
}

fn assert_a_finding_says(a: &Analysis, text: &str) {
    assert!(
        a.report.findings.iter().any(|f| f.evidence.contains(text)),
        "no finding says {text:?}: {:#?}",
        a.report.findings
    );
}

fn named(a: &Analysis) -> Vec<EffectKind> {
    let mut v: Vec<EffectKind> = a.report.findings.iter().map(|f| f.effect).collect();
    v.sort();
    v
}

fn params(a: &Analysis, effect: EffectKind) -> BTreeMap<String, f64> {
    a.report
        .findings
        .iter()
        .find(|f| f.effect == effect)
        .map(|f| f.params.clone())
        .unwrap_or_default()
}

fn assert_within(what: &str, got: f64, expected: f64, rel: f64) {
    assert!(
        (got - expected).abs() <= rel * expected.abs(),
        "{what}: recovered {got:.4}, truth {expected:.4} (tolerance ±{:.0} %)",
        rel * 100.0
    );
}

fn assert_abs(what: &str, got: f64, expected: f64, tol: f64) {
    assert!(
        (got - expected).abs() <= tol,
        "{what}: recovered {got:.4}, truth {expected:.4} (tolerance ±{tol})"
    );
}

fn assert_halves_holdout_error(a: &Analysis) {
    let (before, after) = (
        a.report.nominal.holdout_rmse_c,
        a.report.improved.holdout_rmse_c,
    );
    assert!(
        after <= 0.5 * before,
        "held-out RMSE only {before:.3} → {after:.3} °C"
    );
}

/// The generator's bead with the fan on, as the lag's air coupling sees it:
/// the share of air in its reading fan off and on, and the fan's part of it
/// (the still air's scales the reading with the fan on and off alike, and h
/// and the heat capacity take it up), as a coupling ratio.
fn fans_part(s: &smagrip::synth::truth::TwoStageSensor) -> f64 {
    let share = |air_tau_s: f64| s.bead_tau_s / (s.bead_tau_s + air_tau_s);
    let (off, on) = (share(s.air_tau_fan_off_s), share(s.air_tau_fan_on_s));
    let fans = (on - off) / (1.0 - off);
    fans / (1.0 - fans)
}

/// The tolerances of docs/sysid.md, against what the generator's own law implies.
fn check_recovery(a: &Analysis, truth: &TruthSpec, effect: EffectKind) {
    let p = params(a, effect);
    let get = |k: &str| p.get(k).copied().unwrap_or(f64::NAN);
    let h = &truth.hidden;
    match effect {
        EffectKind::SensorLag => {
            let s = h.sensor_lag.expect("hidden sensor lag");
            assert_within("tau_s", get("tau_s"), s.bead_tau_s + s.housing_tau_s, 0.25);
            if let Some(a) = p.get("air_coupling_fan_on_ratio") {
                assert_within("air_coupling_fan_on_ratio", *a, fans_part(&s), 0.5);
            }
        }
        EffectKind::ActuationDelay => {
            let d = h.actuation_delay.expect("hidden delay");
            assert_abs("delay_s", get("delay_s"), d.base_s + d.jitter_s / 2.0, 0.3);
        }
        EffectKind::LatentHeat => {
            let l = h.latent_heat.expect("hidden transformation");
            assert_within("enthalpy_j", get("enthalpy_j"), l.enthalpy_j, 0.25);
            assert_abs(
                "heating_start_c",
                get("heating_start_c"),
                l.austenite_start_c,
                3.0,
            );
            assert_abs(
                "heating_end_c",
                get("heating_end_c"),
                l.austenite_finish_c,
                3.0,
            );
            assert_abs(
                "cooling_start_c",
                get("cooling_start_c"),
                l.martensite_start_c,
                3.0,
            );
            assert_abs(
                "cooling_end_c",
                get("cooling_end_c"),
                l.martensite_finish_c,
                3.0,
            );
        }
        EffectKind::EnclosureHeating => {
            let e = h.enclosure_heating.expect("hidden enclosure");
            let series = 1.0
                / (1.0 / e.air_to_wall_w_per_k
                    + 1.0 / e.wall_w_per_k
                    + 1.0 / e.wall_to_room_w_per_k);
            assert_within(
                "conductance_w_per_k",
                get("conductance_w_per_k"),
                series,
                0.35,
            );
            // Fan running, in a ventilated chamber: room air drawn through it plus
            // the wall path with its forced (×3) air film; otherwise as fan off.
            let fan_on = if e.ventilated {
                e.vent_fan_on_w_per_k
                    + 1.0
                        / (1.0 / (3.0 * e.air_to_wall_w_per_k)
                            + 1.0 / e.wall_w_per_k
                            + 1.0 / e.wall_to_room_w_per_k)
            } else {
                series
            };
            assert_within(
                "conductance_fan_on_w_per_k",
                get("conductance_fan_on_w_per_k"),
                fan_on,
                0.5,
            );
            let c = get("heat_capacity_j_per_k");
            let (lo, hi) = (
                e.air_heat_capacity_j_per_k,
                e.air_heat_capacity_j_per_k + e.wall_heat_capacity_j_per_k,
            );
            // With walls of its own the node is the air; the walls' store,
            // one node for the generator's three, holds part of theirs.
            let walls = p.get("wall_heat_capacity_j_per_k").copied();
            if let Some(c_wall) = walls {
                assert_within("heat_capacity_j_per_k (the air)", c, lo, 0.35);
                assert!(
                    (lo..=hi).contains(&(c + c_wall)),
                    "air + walls {:.2} J/K outside air {lo:.2} … air + wall {hi:.2}",
                    c + c_wall
                );
            } else {
                assert!(
                    (lo..=hi).contains(&c),
                    "heat_capacity_j_per_k {c:.2} outside air {lo:.2} … air + wall {hi:.2}"
                );
            }
        }
        EffectKind::FanDynamics => {
            // h ∝ speed^0.8 rises faster than the speed on spin-up and falls slower
            // on coast-down: a term linear in speed sees a shorter spin-up and a
            // longer coast-down than the fan's own.
            let f = h.fan_dynamics.expect("hidden fan");
            let (up, down) = (get("tau_s"), get("coast_down_tau_s"));
            assert!(
                (0.65 * f.spin_up_tau_s..=1.0 * f.spin_up_tau_s).contains(&up),
                "fan tau_s {up:.2} outside 0.65–1.0 × spin-up {:.2}",
                f.spin_up_tau_s
            );
            assert!(
                (1.0 * f.coast_down_tau_s..=1.5 * f.coast_down_tau_s).contains(&down),
                "fan coast_down_tau_s {down:.2} outside 1.0–1.5 × coast-down {:.2}",
                f.coast_down_tau_s
            );
        }
        EffectKind::AmbientDrift => {
            let r = h.ambient_drift.expect("hidden drift");
            // The room's mean slope over the fitted part (the first 70 % of 40 min).
            let t1 = 0.7 * 2400.0;
            let rise = r.amplitude_c
                * ((2.0 * std::f64::consts::PI * t1 / r.period_s + r.phase_rad).sin()
                    - r.phase_rad.sin());
            assert_within(
                "rate_c_per_h",
                get("rate_c_per_h"),
                rise / t1 * 3600.0,
                0.35,
            );
        }
        EffectKind::Radiation => {
            let r = h.radiation.expect("hidden radiation");
            let at_50c = r.emissivity_at_25c + 25.0 * r.per_k;
            assert_abs("emissivity", get("emissivity"), at_50c, 0.2);
        }
        EffectKind::PowerDependence => {
            let r = h.power_dependence.expect("hidden resistance law");
            let resistance = |t: f64| {
                let step = 1.0 / (1.0 + (-(t - r.center_c) / r.width_c).exp());
                (1.0 + r.linear_per_k * (t - 25.0)) * (1.0 + (r.austenite_ratio - 1.0) * step)
            };
            let chord = (resistance(70.0) - resistance(35.0)) / (35.0 * resistance(25.0));
            assert_within(
                "resistance_temp_coeff_per_k",
                get("resistance_temp_coeff_per_k"),
                chord,
                0.4,
            );
        }
        EffectKind::RoomCycle => {
            let r = h.room_cycle.expect("hidden HVAC cycle");
            assert_within("period_s", get("period_s"), r.period_s, 0.05);
            // The least-squares triangle through a sine has π²/8 ≈ 1.23 × its amplitude.
            let a = get("amplitude_c") / r.amplitude_c;
            assert!(
                (1.0..=1.45).contains(&a),
                "amplitude_c {:.3} is {a:.2} × the sine's {:.3}",
                get("amplitude_c"),
                r.amplitude_c
            );
        }
    }
}

/// `effect` is named, nothing else, with its parameters within docs/sysid.md's tolerances.
fn assert_named_alone_and_recovered(a: &Analysis, truth: &TruthSpec, effect: EffectKind) {
    assert_eq!(named(a), vec![effect], "{:#?}", a.report.candidates);
    check_recovery(a, truth, effect);
}

fn single(effect: EffectKind) {
    let (a, truth) = analyse_synth(&[effect], 1);
    assert_named_alone_and_recovered(&a, &truth, effect);
    assert_halves_holdout_error(&a);
    // The improved plant is an ordinary, valid plant file with the effect switched on.
    let text = smagrip::sysid::report::plant_file_text(&a);
    let plant = PlantParams::from_toml_str(&text, "improved").expect("improved plant parses");
    assert_eq!(plant.effects.active(), vec![effect]);
}

/// The report's prediction 40 s ahead from the MPC's observer, under (the
/// nominal, the improved) model.
fn ahead_40_s(a: &Analysis) -> (f64, f64) {
    let h = a
        .report
        .prediction
        .horizons
        .iter()
        .find(|h| h.horizon_s == 40.0)
        .expect("a 40 s horizon");
    assert!(
        h.nominal_predictions > 500 && h.improved_predictions == h.nominal_predictions,
        "{h:?}"
    );
    (h.nominal_rmse_c, h.improved_rmse_c)
}

#[test]
fn sensor_lag_alone_is_named_and_recovered() {
    single(EffectKind::SensorLag);
}

/// What re-anchoring on every reading can and cannot follow: a room that
/// drifts is slow, and the nominal model re-anchored predicts it 40 s ahead
/// almost at the noise although its free run is off by 0.6 °C; a lagging
/// thermistor is fast, and no re-anchoring makes up for the missing lag.
/// Either way the improved model predicts near the noise.
#[test]
fn the_observers_prediction_follows_a_slow_miss_but_not_missing_dynamics() {
    let (drift, _) = analyse_synth(&[EffectKind::AmbientDrift], 1);
    let (lag, _) = analyse_synth(&[EffectKind::SensorLag], 1);
    for (a, what) in [(&drift, "drift"), (&lag, "lag")] {
        let (_, improved) = ahead_40_s(a);
        assert!(
            improved < 2.5 * a.report.noise_c,
            "{what}: improved {improved:.3} °C, noise {:.3}",
            a.report.noise_c
        );
    }
    let (nominal, _) = ahead_40_s(&drift);
    assert!(
        nominal < 0.25 * drift.report.nominal.holdout_rmse_c,
        "drift: re-anchored {nominal:.3} vs free run {:.3}",
        drift.report.nominal.holdout_rmse_c
    );
    let (nominal, _) = ahead_40_s(&lag);
    assert!(
        nominal > 0.8 * lag.report.nominal.holdout_rmse_c,
        "lag: re-anchored {nominal:.3} vs free run {:.3}",
        lag.report.nominal.holdout_rmse_c
    );
}

#[test]
fn actuation_delay_alone_is_named_and_recovered() {
    single(EffectKind::ActuationDelay);
}

#[test]
fn latent_heat_alone_is_named_and_recovered() {
    single(EffectKind::LatentHeat);
}

#[test]
fn enclosure_heating_alone_is_named_and_recovered() {
    single(EffectKind::EnclosureHeating);
}

#[test]
fn fan_dynamics_alone_is_named_and_recovered() {
    single(EffectKind::FanDynamics);
}

#[test]
fn ambient_drift_alone_is_named_and_recovered() {
    single(EffectKind::AmbientDrift);
}

#[test]
fn radiation_alone_is_named_and_recovered() {
    single(EffectKind::Radiation);
}

/// Radiation at seed 3: the power dependence holds out 2 % lower (0.077
/// against 0.078 °C), a tie the held-out tail cannot decide, and radiation
/// fits the other 70 % to the noise (its ΔBIC ~200 lower; the rule asks for
/// more than 10): radiation is kept, and the report says over what and why.
#[test]
fn a_held_out_tie_is_decided_by_the_fitted_evidence_and_the_report_says_so() {
    let (a, truth) = analyse_synth(&[EffectKind::Radiation], 3);
    assert_named_alone_and_recovered(&a, &truth, EffectKind::Radiation);
    let kept = a
        .report
        .candidates
        .iter()
        .find(|t| t.accepted)
        .expect("a kept trial");
    assert_eq!(kept.kept_over, Some(vec![EffectKind::PowerDependence]));
    let over = a
        .report
        .candidates
        .iter()
        .find(|t| t.round == kept.round && t.effects == [EffectKind::PowerDependence])
        .expect("the power dependence's trial");
    assert!(over.holdout_rmse_c < kept.holdout_rmse_c);
    assert!(kept.holdout_rmse_c < 1.05 * over.holdout_rmse_c);
    assert!(kept.delta_bic < over.delta_bic - 10.0);
    let evidence = &a.report.findings[0].evidence;
    let said = format!(
        "kept over power_dependence, which held out {:.3} °C: within 5 %, a tie the held-out part cannot decide, and this term's ΔBIC is lower by {:.0}.",
        over.holdout_rmse_c,
        over.delta_bic - kept.delta_bic
    );
    assert!(evidence.contains(&said), "{evidence}");
    let md = smagrip::sysid::report::markdown(&a, "improved-plant.toml");
    assert!(md.contains("yes, over power_dependence"), "{md}");
    // The note is on the one trial it concerns, and left out of the JSON
    // everywhere else.
    let json = serde_json::to_value(&a.report).expect("report serialises");
    let trials = json["candidates"].as_array().expect("candidates");
    assert_eq!(
        trials
            .iter()
            .filter(|t| t.get("kept_over").is_some())
            .count(),
        1
    );
}

#[test]
fn power_dependence_alone_is_named_and_recovered() {
    single(EffectKind::PowerDependence);
}

#[test]
fn room_cycle_alone_is_named_and_recovered() {
    single(EffectKind::RoomCycle);
}

/// The next experiment works: in a 30-minute session at seed 2 the
/// excitation cannot split radiation from the convection and names the power
/// dependence instead (docs/sysid.md); the experiment `excite` proposes for
/// radiation, run on the same plant, names radiation and nothing else.
#[test]
fn the_proposed_experiment_identifies_what_the_session_could_not() {
    let (before, _) = analyse_config(&radiation_session());
    assert_eq!(named(&before), vec![EffectKind::PowerDependence]);
    let verdict = before
        .report
        .verdicts
        .iter()
        .find(|v| v.effect == EffectKind::Radiation)
        .expect("a verdict on radiation");
    assert_eq!(
        verdict.verdict,
        smagrip::sysid::VerdictKind::NotIdentifiable
    );
    let cfg = SynthConfig {
        session: 1,
        experiment: Some(smagrip::sysid::candidates::experiment_for(&[
            EffectKind::Radiation,
        ])),
        ..SynthConfig::new(vec![EffectKind::Radiation], RADIATION_SEED, 0.0)
    };
    let (after, truth) = analyse_config(&cfg);
    assert_eq!(named(&after), vec![EffectKind::Radiation]);
    check_recovery(&after, &truth, EffectKind::Radiation);
    assert_halves_holdout_error(&after);
}

/// …and fitted together with the session (`sysid --experiment`), the
/// experiment turns the session's wrong answer into the right one: radiation,
/// nothing else, ε within ±0.2 of the generator's (fitted without the
/// experiment the power dependence is named: the test above; both terms
/// replay the session equally well, only the experiment's heater-off
/// stretches split them).
#[test]
fn the_session_and_its_experiment_fitted_together_name_what_the_session_alone_could_not() {
    let (session, experiments, truth) = radiation_session_and_experiment(radiation_session(), 0.0);
    let a = analyse_jointly(&session, &experiments, false);
    assert_eq!(named(&a), vec![EffectKind::Radiation]);
    check_recovery(&a, &truth, EffectKind::Radiation);
    assert_halves_holdout_error(&a);
    let fitted: Vec<&str> = a
        .report
        .fitted
        .iter()
        .map(|f| f.recording.as_str())
        .collect();
    assert_eq!(fitted, ["session", "experiment 1"]);
    // Every row of each recording is either fitted or held out, and the report's
    // held-out count is the two tails together.
    for (f, rows) in a
        .report
        .fitted
        .iter()
        .zip([&session.rows, &experiments[0].rows])
    {
        assert_eq!(f.samples + f.holdout_samples, rows.len(), "{}", f.recording);
    }
    assert_eq!(
        a.report.holdout_samples,
        a.report
            .fitted
            .iter()
            .map(|f| f.holdout_samples)
            .sum::<usize>()
    );
    assert_every_recording_held_out_near_the_noise(&a);
}

/// The radiation case of the experiment tests: a seed and session length at
/// which the session alone names the power dependence instead (at 40 minutes
/// every seed 1–5 names radiation).
const RADIATION_SEED: u64 = 2;

fn radiation_session() -> SynthConfig {
    SynthConfig::new(vec![EffectKind::Radiation], RADIATION_SEED, 30.0)
}

/// A radiation session, and the experiment `excite` proposes for radiation
/// run on the same plant (`--session 1`) in a room `room_offset_c` warmer.
fn radiation_session_and_experiment(
    session: SynthConfig,
    room_offset_c: f64,
) -> (
    smagrip::recording::Recording,
    [smagrip::recording::Recording; 1],
    TruthSpec,
) {
    let seed = session.seed;
    let (session, truth) = generate(&session);
    let (experiment, _) = generate(&SynthConfig {
        session: 1,
        room_offset_c,
        experiment: Some(smagrip::sysid::candidates::experiment_for(&[
            EffectKind::Radiation,
        ])),
        ..SynthConfig::new(vec![EffectKind::Radiation], seed, 0.0)
    });
    (session, [experiment], truth)
}

fn analyse_jointly(
    session: &smagrip::recording::Recording,
    experiments: &[smagrip::recording::Recording],
    room_per_experiment: bool,
) -> Analysis {
    smagrip::sysid::analyse_with_progress(
        &Recordings {
            session,
            holdout: None,
            experiments,
        },
        &PlantParams::nominal(),
        &SysidOptions {
            room_per_experiment,
            ..SysidOptions::default()
        },
        &mut |_| {},
    )
    .expect("analysis runs")
}

/// Each fitted recording's held-out tail replays within 1.5× the noise.
fn assert_every_recording_held_out_near_the_noise(a: &Analysis) {
    for f in &a.report.fitted {
        assert!(
            f.improved_holdout_rmse_c < 1.5 * a.report.noise_c,
            "{}: held out {:.3} °C, noise {:.3} °C",
            f.recording,
            f.improved_holdout_rmse_c,
            a.report.noise_c
        );
    }
}

/// The same experiment run on another day, in a room 3 °C warmer: with one
/// room for both recordings the fit is wrong (the experiment's warmth is taken
/// for something else and its held-out part misses by more than the effect);
/// with `room_per_experiment` the offset comes out at the 3 °C the generator
/// added and radiation is named alone again, ε within tolerance. (On the
/// 40-minute session of seed 3, which names radiation by itself: the 30-minute
/// one of seed 2 above gets the offset and radiation too, but its experiment's
/// tail misses by 2× the noise; docs/sysid.md.)
#[test]
fn an_experiment_in_a_warmer_room_is_fitted_with_a_room_of_its_own() {
    let (session, experiments, truth) = radiation_session_and_experiment(
        SynthConfig::new(vec![EffectKind::Radiation], 3, 40.0),
        3.0,
    );
    let analyse =
        |room_per_experiment| analyse_jointly(&session, &experiments, room_per_experiment);
    let shared = analyse(false);
    let own = analyse(true);
    assert_ne!(named(&shared), vec![EffectKind::Radiation]);
    assert!(
        shared.report.improved.holdout_rmse_c > 5.0 * own.report.improved.holdout_rmse_c,
        "one room: held out {:.3} °C; a room each: {:.3} °C",
        shared.report.improved.holdout_rmse_c,
        own.report.improved.holdout_rmse_c
    );
    assert!(shared.report.fitted[1].room_offset_c.is_none());
    assert_eq!(named(&own), vec![EffectKind::Radiation]);
    check_recovery(&own, &truth, EffectKind::Radiation);
    let room = &own.report.fitted[1];
    let offset = room.room_offset_c.expect("the experiment's room");
    assert!((offset - 3.0).abs() < 0.2, "room offset {offset:.3} °C");
    assert!(room.room_offset_std_c.is_some_and(f64::is_finite));
    assert!(
        own.report.fitted[0].room_offset_c.is_none(),
        "the session's room is the plant's"
    );
    assert_every_recording_held_out_near_the_noise(&own);
    // The plant file is the session's: its room, not the experiment's.
    let ambient_c = own.improved.plant.environment.ambient_c;
    assert!(
        (ambient_c - truth.base.environment.ambient_c).abs() < 0.5,
        "room {ambient_c:.2} °C, truth {:.2} °C",
        truth.base.environment.ambient_c
    );
}

#[test]
fn no_hidden_effect_no_findings() {
    for seed in 1..=3 {
        let (a, _) = analyse_synth(&[], seed);
        assert!(a.report.findings.is_empty(), "seed {seed}: {:?}", named(&a));
        assert!(a.report.mismatch_summary[0].contains("no systematic mismatch"));
        assert!(a.report.nominal.holdout_rmse_c < 1.5 * a.report.noise_c);
    }
}

#[test]
fn combinations_are_all_named() {
    for (effects, seed) in [
        (vec![EffectKind::SensorLag, EffectKind::LatentHeat], 2),
        (
            vec![EffectKind::EnclosureHeating, EffectKind::FanDynamics],
            3,
        ),
        (
            vec![
                EffectKind::ActuationDelay,
                EffectKind::AmbientDrift,
                EffectKind::PowerDependence,
            ],
            3,
        ),
    ] {
        let (a, _) = analyse_synth(&effects, seed);
        let mut expected = effects.clone();
        expected.sort();
        assert_eq!(named(&a), expected, "seed {seed}");
        assert_halves_holdout_error(&a);
    }
}

#[test]
fn latent_heat_mismatch_is_located_as_hysteretic_and_temperature_localised() {
    let (a, _) = analyse_synth(&[EffectKind::LatentHeat], 1);
    let words = a.report.mismatch_summary.join("\n");
    assert!(
        words.contains("hysteretic and temperature-localised"),
        "{words}"
    );
    // Heating through the upper window reads low, cooling through the lower window reads high.
    let band_mean = |prefix: &str, lo: f64, hi: f64, negative: bool| {
        a.report.mismatch.iter().any(|s| {
            let band: Option<f64> = s
                .regime
                .strip_prefix(prefix)
                .and_then(|r| r.trim().split('–').next())
                .and_then(|v| v.parse().ok());
            band.is_some_and(|b| b >= lo && b < hi)
                && if negative {
                    s.mean_residual_c < -0.3
                } else {
                    s.mean_residual_c > 0.3
                }
        })
    };
    assert!(band_mean("heating", 50.0, 65.0, true), "{words}");
    assert!(band_mean("cooling", 35.0, 50.0, false), "{words}");
}

#[test]
fn cli_writes_report_plant_file_and_json_and_the_plant_loads_everywhere() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = |name: &str| dir.path().join(name).display().to_string();
    let (csv, out) = (path("real.csv"), path("report"));
    let synth = smagrip(&[
        "synth",
        "--effects",
        "sensor_lag",
        "--seed",
        "1",
        "--out",
        &csv,
    ]);
    assert!(
        synth.status.success(),
        "{}",
        String::from_utf8_lossy(&synth.stderr)
    );
    assert!(dir.path().join("real.truth.json").exists());
    // One spring's recording of a two-spring gripper (GET /runs?spring=left): named throughout.
    let output = smagrip(&[
        "sysid",
        "--json",
        "--recording",
        &csv,
        "--out",
        &out,
        "--spring",
        "left",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).expect("JSON on stdout");
    assert_eq!(json["samples"], 4800);
    assert_eq!(json["spring"], "left");
    assert!(json["nominal"]["params"]["h_natural_w_per_m2_k"].is_number());
    assert!(json["nominal"]["rmse_c"].is_number() && json["nominal"]["holdout_rmse_c"].is_number());
    assert!(json["mismatch"][0]["regime"].is_string());
    assert!(json["mismatch"][0]["mean_residual_c"].is_number());
    assert_eq!(json["findings"][0]["effect"], "sensor_lag");
    assert!(json["findings"][0]["params"]["tau_s"].is_number());
    assert!(json["findings"][0]["holdout_rmse_c"].is_number());
    assert!(
        json["findings"][0]["evidence"]
            .as_str()
            .is_some_and(|e| e.contains("held-out"))
    );
    assert_eq!(json["improved"]["effects"][0], "sensor_lag");
    assert!(json["improved"]["holdout_rmse_c"].is_number());
    let plant_file = json["improved"]["plant_file"]
        .as_str()
        .expect("plant file path");
    let report_dir = dir.path().join("report");
    for file in [
        "report.md",
        "report.json",
        "trajectories.svg",
        "residual-by-temperature.svg",
        "step-1-sensor_lag.svg",
    ] {
        assert!(report_dir.join(file).exists(), "{file} missing");
    }
    let md = std::fs::read_to_string(report_dir.join("report.md")).expect("report");
    assert!(md.contains("| calibrated nominal (paper's model) |") && md.contains("sensor_lag"));
    // The held-out replay as CSV: one row per held-out sample, and the
    // improved column's RMS error is the report's held-out RMSE.
    let csv = std::fs::read_to_string(report_dir.join("holdout.csv")).expect("holdout.csv");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t_s,measured_c,nominal_c,improved_c"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    assert_eq!(Some(rows.len() as u64), json["holdout_samples"].as_u64());
    let rms = |col: usize| {
        (rows.iter().map(|r| (r[1] - r[col]).powi(2)).sum::<f64>() / rows.len() as f64).sqrt()
    };
    for (col, key) in [(2, "nominal"), (3, "improved")] {
        let reported = json[key]["holdout_rmse_c"].as_f64().expect("held-out RMSE");
        assert!(
            (rms(col) - reported).abs() < 1e-3,
            "{key}: {} vs {reported}",
            rms(col)
        );
    }
    assert!(md.contains("`holdout.csv`"), "{md}");
    assert!(md.contains("Spring **left** of the gripper"), "{md}");
    // --refit on the plant file just written: no search, the same effect.
    let recording = path("real.csv");
    let refit = smagrip(&[
        "sysid",
        "--json",
        "--recording",
        &recording,
        "--plant",
        plant_file,
        "--refit",
    ]);
    assert!(
        refit.status.success(),
        "{}",
        String::from_utf8_lossy(&refit.stderr)
    );
    let refit: serde_json::Value = serde_json::from_slice(&refit.stdout).expect("JSON");
    assert_eq!(refit["candidates"], serde_json::json!([]));
    assert_eq!(refit["improved"]["effects"][0], "sensor_lag");
    let plant_text = std::fs::read_to_string(plant_file).expect("plant file");
    assert!(
        plant_text.contains("spring left's recording"),
        "{plant_text}"
    );
    assert!(md.contains("![step 1](step-1-sensor_lag.svg)"), "{md}");
    assert!(md.contains("## What this recording can tell about each candidate"));
    assert_eq!(json["verdicts"].as_array().map(Vec::len), Some(9));
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("round 1"),
        "progress on stderr"
    );

    // The improved plant drives the simulator like any other plant file.
    let eval = smagrip(&[
        "eval",
        "--controller",
        "pid",
        "--json",
        "--plant",
        plant_file,
    ]);
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).expect("eval JSON");
    assert!(report["summary"]["max_overshoot_c"].is_number());

    // Bad input: a clear error, not a panic.
    let bad = smagrip(&["synth", "--effects", "sensor_lagg", "--out", &path("x.csv")]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown effect `sensor_lagg`"));
    let short = smagrip(&["synth", "--minutes", "1", "--out", &path("short.csv")]);
    assert!(short.status.success());
    let refused = smagrip(&["sysid", "--recording", &path("short.csv")]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("at least 200"));

    // A session and an experiment on the same plant: fitted together, each one's
    // rows accounted for as fitted or held out, both in report.md.
    let session = path("real.csv");
    let both_dir = path("both");
    let both = smagrip(&[
        "sysid",
        "--json",
        "--recording",
        &session,
        "--experiment",
        &path("short.csv"),
        "--out",
        &both_dir,
    ]);
    assert!(
        both.status.success(),
        "{}",
        String::from_utf8_lossy(&both.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&both.stdout).expect("JSON on stdout");
    let fitted = json["fitted"].as_array().expect("fitted recordings");
    assert_eq!(fitted.len(), 2);
    assert_eq!(fitted[1]["recording"], "experiment 1");
    let short_rows = std::fs::read_to_string(path("short.csv"))
        .expect("short.csv")
        .lines()
        .filter(|l| l.starts_with(|c: char| c.is_ascii_digit()))
        .count() as u64;
    assert_eq!(
        fitted[1]["samples"]
            .as_u64()
            .zip(fitted[1]["holdout_samples"].as_u64())
            .map(|(a, b)| a + b),
        Some(short_rows)
    );
    assert_eq!(
        json["holdout_samples"].as_u64(),
        fitted[0]["holdout_samples"]
            .as_u64()
            .zip(fitted[1]["holdout_samples"].as_u64())
            .map(|(a, b)| a + b)
    );
    let md =
        std::fs::read_to_string(std::path::Path::new(&both_dir).join("report.md")).expect("report");
    assert!(md.contains("| experiment 1 |"), "{md}");
    assert!(md.contains("one room for all of them"), "{md}");
    // The experiment on another day, 2 °C warmer, fitted with a room of its own.
    let warm = smagrip(&[
        "synth",
        "--minutes",
        "1",
        "--session",
        "1",
        "--room-offset-c",
        "2",
        "--out",
        &path("warm.csv"),
    ]);
    assert!(
        warm.status.success(),
        "{}",
        String::from_utf8_lossy(&warm.stderr)
    );
    let own_dir = path("own-room");
    let own = smagrip(&[
        "sysid",
        "--recording",
        &session,
        "--experiment",
        &path("warm.csv"),
        "--room-per-experiment",
        "--out",
        &own_dir,
    ]);
    assert!(
        own.status.success(),
        "{}",
        String::from_utf8_lossy(&own.stderr)
    );
    let printed = String::from_utf8_lossy(&own.stdout);
    assert!(printed.contains("its room: +"), "{printed}");
    let own_json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(std::path::Path::new(&own_dir).join("report.json"))
            .expect("report.json"),
    )
    .expect("JSON");
    let offset = own_json["fitted"][1]["room_offset_c"]
        .as_f64()
        .expect("the experiment's room offset");
    assert!(offset > 1.0, "{offset}");
    assert!(own_json["fitted"][0].get("room_offset_c").is_none());
    let own_md =
        std::fs::read_to_string(std::path::Path::new(&own_dir).join("report.md")).expect("report");
    assert!(own_md.contains("room fitted as an offset"), "{own_md}");
    let lonely = smagrip(&["sysid", "--recording", &session, "--room-per-experiment"]);
    assert!(!lonely.status.success());
    assert!(String::from_utf8_lossy(&lonely.stderr).contains("--experiment"));
    let far = smagrip(&["synth", "--room-offset-c", "40", "--out", &path("far.csv")]);
    assert!(!far.status.success());
    assert!(String::from_utf8_lossy(&far.stderr).contains("--room-offset-c must be within"));
    // An experiment too short to fit, and one that is not there: clear errors naming it.
    std::fs::write(
        path("tiny.csv"),
        "t_s,setpoint_c,action,duty_pct,fan,temp_c\n0.0,,0,0,0,25.0\n",
    )
    .expect("write");
    let tiny = smagrip(&[
        "sysid",
        "--recording",
        &session,
        "--experiment",
        &path("tiny.csv"),
    ]);
    assert!(!tiny.status.success());
    let err = String::from_utf8_lossy(&tiny.stderr);
    assert!(
        err.contains("experiment recording 1 has 1 usable samples"),
        "{err}"
    );
    let missing = smagrip(&[
        "sysid",
        "--recording",
        &session,
        "--experiment",
        &path("nope.csv"),
    ]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.csv"));
}

/// `--refit` of a plant file whose chamber the fan does not ventilate (its
/// fan-on conductance equals its fan-off one: the exchange ratio sits at the
/// floor of its range) on a second session of the same gripper. The fit must
/// move from the file's values: with the ratio started at that floor, the
/// first step was refused at every damping and the refit kept the file's
/// values, fitting the second session 0.227 °C (held out 0.474) where a fit
/// that moves reaches 0.140 (0.326).
/// All eight effects at seed 2, analysed once for the tests that read it.
fn all_eight_seed_2() -> &'static Analysis {
    static ANALYSIS: std::sync::OnceLock<Analysis> = std::sync::OnceLock::new();
    ANALYSIS.get_or_init(|| analyse_synth(&all_eight(), 2).0)
}

#[test]
fn refit_moves_from_a_chamber_the_fan_does_not_ventilate() {
    let effects = all_eight();
    let first = all_eight_seed_2();
    let chamber = first
        .improved
        .plant
        .effects
        .enclosure_heating
        .expect("the chamber is named at seed 2");
    let ratio = chamber
        .conductance_fan_on_w_per_k
        .unwrap_or(chamber.conductance_w_per_k)
        / chamber.conductance_w_per_k;
    assert!(ratio < 1.001, "not ventilated: fan-on / fan-off {ratio}");
    let (second, _) = generate(&SynthConfig {
        session: 2,
        ..SynthConfig::new(effects, 2, 40.0)
    });
    let opts = SysidOptions {
        refit: true,
        ..SysidOptions::default()
    };
    let refit = analyse(&second, None, &first.improved.plant, &opts).expect("refit runs");
    let (before, after) = (&first.report.improved, &refit.report.improved);
    assert!(
        after.rmse_c < 1.25 * before.rmse_c && after.holdout_rmse_c < 1.25 * before.holdout_rmse_c,
        "the refit fits the second session {:.3} °C (held out {:.3}), the search the first {:.3} ({:.3})",
        after.rmse_c,
        after.holdout_rmse_c,
        before.rmse_c,
        before.holdout_rmse_c
    );
}

/// `--refit`: the same gripper's model on a new recording. A plant file sysid
/// wrote for one session is refitted, effects and all, on a second session of
/// the same gripper, without a search; every other candidate still gets its
/// verdict, and a plant file without effects is refused.
#[test]
fn refit_refreshes_a_plant_files_effects_on_another_recording_without_a_search() {
    use smagrip::sysid::SysidError;
    let effects = vec![EffectKind::SensorLag, EffectKind::LatentHeat];
    let (first, _) = analyse_synth(&effects, 2);
    assert_eq!(named(&first), effects);
    let (second, truth) = generate(&SynthConfig {
        session: 1,
        ..SynthConfig::new(effects.clone(), 2, 40.0)
    });
    let opts = SysidOptions {
        refit: true,
        ..SysidOptions::default()
    };
    let refit = analyse(&second, None, &first.improved.plant, &opts).expect("refit runs");
    assert!(refit.report.candidates.is_empty(), "no search");
    assert_eq!(named(&refit), effects);
    assert!(
        refit.report.findings[0]
            .evidence
            .contains("refitted from the plant file"),
        "{}",
        refit.report.findings[0].evidence
    );
    let (held_out, noise) = (refit.report.improved.holdout_rmse_c, refit.report.noise_c);
    assert!(
        held_out < 3.0 * noise,
        "held-out {held_out:.3} °C, noise {noise:.3} °C"
    );
    // Against the generator, with the tolerances of the search's own results.
    for effect in &effects {
        check_recovery(&refit, &truth, *effect);
    }
    assert_eq!(refit.report.verdicts.len(), EffectKind::ALL.len());
    // The report says how the model was made: a refit here, a search there
    // (even one that tried nothing: the no-effect recording is at the noise at once).
    let md = |a: &Analysis| smagrip::sysid::report::markdown(a, "improved-plant.toml");
    assert!(refit.report.refit && md(&refit).contains("(`--refit`), without a search"));
    let (none, _) = analyse_synth(&[], 1);
    assert!(
        none.report.candidates.is_empty(),
        "{:#?}",
        none.report.candidates
    );
    assert!(!none.report.refit && !md(&none).contains("--refit"));
    let nothing = analyse(&second, None, &PlantParams::nominal(), &opts);
    assert!(matches!(nothing, Err(SysidError::NothingToRefit)));
}

#[test]
fn a_combination_only_a_pair_explains_is_found_by_the_pair_search() {
    // Seed 1: after the delay, neither the drift nor the power dependence passes
    // alone; together they explain the rest (docs/sysid.md).
    let effects = vec![
        EffectKind::ActuationDelay,
        EffectKind::AmbientDrift,
        EffectKind::PowerDependence,
    ];
    let (a, _) = analyse_synth(&effects, 1);
    assert_eq!(named(&a), effects, "{:#?}", a.report.candidates);
    assert!(
        a.report
            .candidates
            .iter()
            .any(|t| t.accepted && t.effects.len() == 2),
        "a pair was kept: {:#?}",
        a.report.candidates
    );
    assert_a_finding_says(&a, "named together with");
    assert_halves_holdout_error(&a);
}

/// Lag + latent heat at seed 1: once the lag is kept, the grid start with the
/// lowest raw cost puts the transformation windows in the wrong basin (the
/// right ones ranked third, because the nominal parameters had not moved to
/// meet them) and the search stopped at the lag, 0.93 °C held out. A few
/// steps of the whole fit from each of the three cheapest starts pick the
/// right one; both are named with the generator's parameters.
#[test]
fn the_transformation_windows_are_found_from_refined_starts() {
    let effects = vec![EffectKind::SensorLag, EffectKind::LatentHeat];
    let (a, truth) = analyse_synth(&effects, 1);
    let mut expected = effects.clone();
    expected.sort();
    assert_eq!(named(&a), expected, "{:#?}", a.report.candidates);
    for e in effects {
        check_recovery(&a, &truth, e);
    }
    assert!(
        a.report.improved.holdout_rmse_c < 2.5 * a.report.noise_c,
        "held out {:.3} °C against noise {:.3}",
        a.report.improved.holdout_rmse_c,
        a.report.noise_c
    );
}

/// All eight effects at seed 6 (one of #11's adapt recordings): after the lag
/// no single term passes, and the pair latent heat + enclosure takes 71 % off
/// the squared error. On the lag-only model's residuals (n_eff at the clamp)
/// that pair was refused and the search stopped at 20× the noise; judged on
/// its own residuals it is kept, and the search goes on to name every effect.
#[test]
fn a_pair_is_judged_on_its_own_residuals_and_the_search_goes_on() {
    let all = all_eight();
    let (a, _) = analyse_synth(&all, 6);
    let pair = kept_trial(&a, |n| n == 2);
    let mut kept = pair.effects.clone();
    kept.sort();
    assert_eq!(kept, [EffectKind::LatentHeat, EffectKind::EnclosureHeating]);
    assert!(pair.delta_bic < 0.0, "{pair:#?}");
    assert!(named(&a).len() >= 6, "{:?}", named(&a));
    assert_held_out_below(&a, 2.5);
}

/// All eight effects at seed 1: the stepwise search stops at the delay and a
/// room drift, 15× the noise (latent heat, the enclosure and the heater's
/// falling power each hold out worse alone or in pairs). Every candidate
/// fitted at once and pruned names all eight.
#[test]
fn what_explains_the_recording_only_all_together_is_fitted_at_once_and_pruned() {
    let all = all_eight();
    let (a, _) = analyse_synth(&all, 1);
    let joint = kept_trial(&a, |n| n > 2);
    assert!(joint.joint, "{joint:#?}");
    assert!(joint.delta_bic < 0.0, "{joint:#?}");
    assert!(joint.pinned.is_none(), "{joint:#?}");
    // The stepwise part kept fewer than six: the joint step did the work.
    let stepwise: usize = a
        .report
        .candidates
        .iter()
        .filter(|t| t.accepted && t.effects.len() <= 2)
        .map(|t| t.effects.len())
        .sum();
    assert!(stepwise < 6, "{:#?}", a.report.candidates);
    let mut found = named(&a);
    found.sort();
    let mut truth = all.clone();
    truth.sort();
    assert_eq!(found, truth);
    assert_held_out_below(&a, 3.0);
    assert_a_finding_says(&a, "every candidate at once");
}

#[test]
fn the_report_says_what_the_recording_cannot_tell_and_how_to_find_out() {
    use smagrip::sysid::VerdictKind;
    let (a, _) = analyse_synth(&[], 1);
    assert!(named(&a).is_empty());
    let verdict = |e: EffectKind| {
        a.report
            .verdicts
            .iter()
            .find(|v| v.effect == e)
            .unwrap_or_else(|| panic!("no verdict on {e}"))
    };
    assert_eq!(a.report.verdicts.len(), EffectKind::ALL.len());
    // At this excitation radiation's T⁴ loss trades off against h almost perfectly.
    let radiation = verdict(EffectKind::Radiation);
    assert_eq!(
        radiation.verdict,
        VerdictKind::NotIdentifiable,
        "{radiation:?}"
    );
    let (with, r) = radiation.correlated_with.clone().expect("a correlation");
    assert!(with.contains("conductance") && r.abs() > 0.95, "{with} {r}");
    assert!(
        radiation
            .experiment
            .is_some_and(|e| e.contains("heater off"))
    );
    // A lag would show at once: the recording pins it to (practically) zero.
    let lag = verdict(EffectKind::SensorLag);
    assert_eq!(lag.verdict, VerdictKind::NotNeeded, "{lag:?}");
    assert!(lag.experiment.is_none());
}

/// A term that explains a real residual, is refused by the gates and trades
/// off against a kept one is one the recording cannot tell, not one it does
/// not need: all eight at seed 2 keeps the delay (3.3 s, the generator's delay
/// and lag together) and not the lag, whose time constant correlates −0.92
/// with it while it would explain 0.13 °C of the held-out error.
#[test]
fn a_lag_the_delay_stands_in_for_is_not_identifiable_not_unneeded() {
    use smagrip::sysid::VerdictKind;
    let a = all_eight_seed_2();
    assert!(!named(a).contains(&EffectKind::SensorLag), "{:?}", named(a));
    let lag = a
        .report
        .verdicts
        .iter()
        .find(|v| v.effect == EffectKind::SensorLag)
        .expect("a verdict on the lag");
    assert_eq!(lag.verdict, VerdictKind::NotIdentifiable, "{lag:?}");
    let (with, r) = lag.correlated_with.clone().expect("a correlation");
    assert!(
        with.contains("actuation_delay") && r.abs() > 0.9,
        "{with} {r}"
    );
    assert!(lag.experiment.is_some(), "{lag:?}");
}

#[test]
fn a_chamber_the_fan_ventilates_is_named_with_both_conductances() {
    let cfg = SynthConfig {
        ventilated_chamber: true,
        ..SynthConfig::new(vec![EffectKind::EnclosureHeating], 1, 40.0)
    };
    let (a, truth) = analyse_config(&cfg);
    assert_named_alone_and_recovered(&a, &truth, EffectKind::EnclosureHeating);
    assert_halves_holdout_error(&a);
    let p = params(&a, EffectKind::EnclosureHeating);
    assert!(
        p["conductance_fan_on_w_per_k"] > 3.0 * p["conductance_w_per_k"],
        "the fan ventilates: {p:?}"
    );
}

/// The generator's bead is pulled towards the air while the fan runs (time
/// constants of 40–60 s fan on, 150–250 s off, against a 1.5–3 s contact); the
/// plain lag reads the spring only. On the lag alone at seed 3 the plain term
/// leaves 0.129 °C held out (2.5× the noise); the fan's air coupling, tried
/// once the lag is named, takes it to 0.096 °C. What a recording can see of
/// the generator's law is the fan's part: the still air's scales the reading
/// with the fan on and off alike, and h and the heat capacity take it up.
#[test]
fn a_bead_the_fan_blows_over_is_the_lags_richer_form() {
    let (a, truth) = analyse_synth(&[EffectKind::SensorLag], 3);
    // With the coupling kept, check_recovery holds it to the generator's fan part.
    assert_named_alone_and_recovered(&a, &truth, EffectKind::SensorLag);
    assert!(params(&a, EffectKind::SensorLag).contains_key("air_coupling_fan_on_ratio"));
    let plain_held_out = the_richer_form_is_kept(&a, EffectKind::SensorLag, "air coupling", |e| {
        e.sensor_lag.is_some_and(|l| l.air_coupling().is_some())
    });
    assert!(
        plain_held_out > 2.2 * a.report.noise_c
            && a.report.improved.holdout_rmse_c < 0.8 * plain_held_out,
        "the plain lag held out {plain_held_out:.3} °C, the richer {:.3} °C",
        a.report.improved.holdout_rmse_c
    );
    assert_held_out_below(&a, 2.0);
}

/// The one richer form tried is `form` of `effect`, kept, its finding says
/// so, and the improved plant file has it (`in_plant`, on the file as every
/// consumer loads it); the held-out RMSE of the plain form it was judged against.
fn the_richer_form_is_kept(
    a: &Analysis,
    effect: EffectKind,
    form: &str,
    in_plant: impl Fn(&smagrip::plant::effects::Effects) -> bool,
) -> f64 {
    let richer: Vec<_> = a
        .report
        .candidates
        .iter()
        .filter(|t| t.form.is_some())
        .collect();
    assert_eq!(richer.len(), 1, "{richer:?}");
    assert!(richer[0].accepted && richer[0].effects == [effect] && richer[0].form == Some(form));
    assert_a_finding_says(a, &format!("In its richer form ({form}"));
    assert!(
        in_plant(&improved_plant(a).effects),
        "{form} not in the plant file"
    );
    richer[0].holdout_rmse_c / (1.0 - richer[0].holdout_gain)
}

/// The improved plant file, loaded as every consumer loads it.
fn improved_plant(a: &Analysis) -> PlantParams {
    let text = smagrip::sysid::report::plant_file_text(a);
    PlantParams::from_toml_str(&text, "improved").expect("improved plant parses")
}

/// The generator's chamber has air and a wall of three conducting nodes; the
/// plain term is one air node. On enclosure alone, seed 1, the plain term
/// leaves 0.21 °C held out (3.7× the noise) and reads the air as 23 J/K, air
/// and wall lumped; with walls, tried once the enclosure is named, the held-out
/// error falls to the noise and the air node is the air's 7.6 J/K.
#[test]
fn the_chambers_walls_are_kept_when_they_explain_its_slow_warming() {
    let (a, truth) = analyse_synth(&[EffectKind::EnclosureHeating], 1);
    assert_named_alone_and_recovered(&a, &truth, EffectKind::EnclosureHeating);
    let p = params(&a, EffectKind::EnclosureHeating);
    assert!(p.contains_key("wall_heat_capacity_j_per_k"), "{p:?}");
    let plain_held_out = the_richer_form_is_kept(&a, EffectKind::EnclosureHeating, "walls", |e| {
        e.enclosure_heating.is_some_and(|c| c.wall().is_some())
    });
    assert!(
        plain_held_out > 2.5 * a.report.noise_c,
        "the plain term held out {plain_held_out:.3} °C"
    );
    assert_held_out_below(&a, 1.5);
}
