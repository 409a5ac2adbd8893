//! The candidate terms `sysid` can name: one table row per effect.
//!
//! Everything the fitting, the selection and the report need to know about a
//! candidate lives in its row: the mechanism in one sentence, its free
//! parameters with the transforms that keep them physical, the coarse grid its
//! fit starts from, and how its values are read from, written to and reported
//! in plant-file terms. Adding a candidate is adding a row; nothing else in
//! `sysid` matches on [`EffectKind`].

use super::space::Transform;
use crate::experiment::{Experiment, Step};
use crate::plant::PlantParams;
use crate::plant::effects::{
    ActuationDelay, AmbientDrift, EffectKind, Effects, EnclosureHeating, FanDynamics, LatentHeat,
    PowerDependence, Radiation, RoomCycle, SensorLag,
};

/// One named free parameter of a candidate, in θ order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    pub name: &'static str,
    pub transform: Transform,
    /// Its lower edge is a physical value, not mimicry (see `space::FreeParam`).
    pub floor_ok: bool,
}

/// A parameter under its plant-file name: (name, value, standard error).
pub type Named = (&'static str, f64, f64);

/// Fitted values with their standard errors, in `params` order.
pub type Fitted<'a> = &'a [(f64, f64)];

/// A candidate term.
pub struct Candidate {
    pub kind: EffectKind,
    /// What the term means physically, for the report.
    pub mechanism: &'static str,
    /// The excitation that would tell it apart from the nominal parameters,
    /// for a report that finds it not identifiable from the recording at hand.
    pub experiment: &'static str,
    /// That excitation as steps a lab can run (`smagrip excite` writes them;
    /// [`crate::experiment`]). Safe on the nominal plant: no open-loop hold
    /// that could pass 75 °C.
    pub plan: fn() -> Vec<Step>,
    /// Its free parameters, in θ order (internal names; [`Candidate::report`] gives the plant file's).
    pub params: &'static [Param],
    /// Starting points of its fit, as values in `params` order: the cost is
    /// multi-modal (e.g. in the transformation windows), one start is not enough.
    pub grid: fn() -> Vec<Vec<f64>>,
    /// Whether the grid's cheapest points are refined by a short fit before one
    /// is chosen ([`crate::sysid::fit`]): for grids over coupled parameters whose
    /// raw cost ranks the basins wrongly until the nominal parameters move.
    pub refine_start: bool,
    /// Its values in a plant where it is switched on.
    pub values: fn(&Effects) -> Vec<f64>,
    /// Switch it on in `plant` with these values (`base`: what the fit holds fixed).
    pub apply: fn(&mut PlantParams, &[f64], &PlantParams),
    /// (name, value, standard error) under the plant file's names, from `params` order.
    pub report: fn(&[(f64, f64)]) -> Vec<Named>,
    /// A richer form of the term, tried only once the term is named
    /// ([`crate::sysid::select`]): more parameters than a search over every
    /// candidate can afford to carry, nested so that the plain term is its edge.
    pub extension: Option<Extension>,
}

/// A richer form of a candidate: extra parameters on top of its own.
pub struct Extension {
    /// What the richer form adds, for the report ("walls").
    pub name: &'static str,
    pub mechanism: &'static str,
    /// The extra parameters, after the candidate's own in θ.
    pub params: &'static [Param],
    /// Starting points for the extra parameters, the rest from the current fit.
    pub grid: fn() -> Vec<Vec<f64>>,
    /// Their values where the effect has the richer form (`None`: it has not).
    pub values: fn(&Effects) -> Option<Vec<f64>>,
    /// Their values where it has not: the plain term, or next to it.
    pub plain: fn() -> Vec<f64>,
    /// Add them to the effect (already switched on with its own values).
    pub apply: fn(&mut PlantParams, &[f64]),
    /// (name, value, standard error) under the plant file's names, from the
    /// candidate's own values and the extra ones.
    pub report: fn(Fitted<'_>, Fitted<'_>) -> Vec<Named>,
}

/// The experiment that excites `effects`: each one's steps in turn, tagged with its name.
pub fn experiment_for(effects: &[EffectKind]) -> Experiment {
    let steps = effects
        .iter()
        .flat_map(|e| Experiment::tagged((candidate(*e).plan)(), e.name()))
        .collect();
    Experiment::new(steps)
}

/// Lags shorter than this are invisible at a 0.5 s sampling period.
const FAST_TAU: Transform = Transform::LogAbove { min: 0.1 };

/// A transformation window's span. NiTi springs typically transform over some
/// 5–20 °C (general materials knowledge; the paper gives no windows, and the
/// generator of `synth` draws 10–14 °C); a window stretched over the whole
/// working range, or one narrower than the thermistor can resolve, is the term
/// mimicking something else (on an enclosure recording, a 44 °C heating window
/// stood in for the chamber air). At either edge the fit is refused as pinned.
const WIDTH: Transform = Transform::LogBounded {
    min: 2.0,
    max: 30.0,
};

const fn param(name: &'static str, transform: Transform) -> Param {
    Param {
        name,
        transform,
        floor_ok: false,
    }
}

/// The chamber's walls and fittings as a heat store of the air: a chamber
/// warms on two time scales, its air in tens of seconds and its walls over
/// minutes (`synth`'s chamber has a wall of three conducting nodes). Tried on
/// a named enclosure only: in the search, its two more parameters changed
/// which term the greedy path took first at all eight effects (seeds 1 and 2
/// held out 0.51 / 0.85 °C instead of 0.14 / 0.34; docs/sysid.md).
const WALLS: Extension = Extension {
    name: "walls",
    mechanism: "the chamber's walls store heat the air gives them, so the chamber warms on two time scales",
    params: &[
        // The air's exchange with the wall over the air's heat capacity (1/s):
        // the floor is no wall to speak of; the ceiling keeps the air node's
        // exchange time ≥ 2 s, as for the room.
        Param {
            name: "wall_exchange_per_s",
            transform: Transform::LogBounded {
                min: 1e-5,
                max: 0.5,
            },
            floor_ok: true,
        },
        // The wall's own time constant C_wall / G_wall; at the floor the wall
        // follows the air and the two are one node.
        Param {
            name: "wall_time_constant_s",
            transform: Transform::LogBounded {
                min: 10.0,
                max: 20_000.0,
            },
            floor_ok: true,
        },
    ],
    grid: || vec![vec![0.01, 300.0], vec![0.03, 60.0], vec![0.15, 30.0]],
    values: |e| {
        let c = e.enclosure_heating?;
        let (c_wall, g_wall) = c.wall()?;
        Some(vec![g_wall / c.heat_capacity_j_per_k, c_wall / g_wall])
    },
    plain: || vec![2e-5, 600.0],
    apply: |p, v| {
        if let Some(c) = p.effects.enclosure_heating.as_mut() {
            let g_wall = c.heat_capacity_j_per_k * v[0];
            c.wall_conductance_w_per_k = Some(g_wall);
            c.wall_heat_capacity_j_per_k = Some(g_wall * v[1]);
        }
    },
    report: |own, ext| {
        let ((c, sc), (k, sk), (tau, st)) = (own[0], ext[0], ext[1]);
        let g = c * k;
        let sg = relative_quadrature(g, &[(c, sc), (k, sk)]);
        let cw = g * tau;
        let scw = relative_quadrature(cw, &[(g, sg), (tau, st)]);
        vec![
            ("wall_heat_capacity_j_per_k", cw, scw),
            ("wall_conductance_w_per_k", g, sg),
        ]
    },
};

/// A thermistor bead the fan blows over: the moving air pulls it towards the
/// air's temperature, so with the fan on it reads a hot spring a little low
/// (`synth`'s bead couples to the air with time constants of 40–60 s fan on,
/// 150–250 s off, against a 1.5–3 s contact). Only the fan's part: the still
/// air's was a second parameter at first, and it trades off exactly with h
/// and the heat capacity (to a heat balance, a reading a fixed fraction nearer
/// the air is a spring of larger heat capacity and h), so its standard error
/// was 140× its value and the lag's own τ's ±50 %. Tried on a named lag only,
/// like the walls.
const AIR_COUPLING: Extension = Extension {
    name: "air coupling",
    mechanism: "the fan blowing over the thermistor bead pulls it towards the air, so with the fan on it reads a hot spring a little low",
    params: &[
        // The bead's exchange with the air while the fan runs over its exchange
        // with the spring: at the floor the fan does not reach it; at the
        // ceiling a third of what it reads is the air, no sensor on the spring.
        Param {
            name: "air_coupling_fan_on_ratio",
            transform: Transform::LogBounded {
                min: 1e-4,
                max: 0.5,
            },
            floor_ok: true,
        },
    ],
    grid: || singles(&[0.01, 0.03, 0.1]),
    values: |e| {
        let a = e.sensor_lag?.air_coupling()?;
        Some(vec![a])
    },
    plain: || vec![1.2e-4],
    apply: |p, v| {
        if let Some(s) = p.effects.sensor_lag.as_mut() {
            s.air_coupling_fan_on_ratio = Some(v[0]);
        }
    },
    report: |_own, ext| as_named(AIR_COUPLING.params, ext),
};

/// The row for `kind`.
pub fn candidate(kind: EffectKind) -> &'static Candidate {
    TABLE
        .iter()
        .find(|c| c.kind == kind)
        .expect("every effect kind has a row (checked by a unit test)")
}

/// The standard error of a product or quotient `value` of the `factors`
/// (value, standard error): relative errors added in quadrature.
fn relative_quadrature(value: f64, factors: &[(f64, f64)]) -> f64 {
    value
        * factors
            .iter()
            .map(|(x, s)| (s / x).powi(2))
            .sum::<f64>()
            .sqrt()
}

fn singles(values: &[f64]) -> Vec<Vec<f64>> {
    values.iter().map(|v| vec![*v]).collect()
}

fn as_named(names: &'static [Param], rows: &[(f64, f64)]) -> Vec<Named> {
    names
        .iter()
        .zip(rows)
        .map(|(p, (v, s))| (p.name, *v, *s))
        .collect()
}

static TABLE: [Candidate; 9] = [
    Candidate {
        kind: EffectKind::SensorLag,
        plan: || {
            let mut steps = vec![Step::setpoint(40.0, 120.0)];
            for _ in 0..6 {
                steps.push(Step::duty(60.0, 25.0));
                steps.push(Step::duty(0.0, 25.0));
            }
            steps
        },
        experiment: "fast open-loop duty steps (0 ↔ 60 % every 25 s) from 40 °C with the fan off, so the reading's delay against the heater is visible at the sampling period",
        mechanism: "the thermistor reads the spring late (a first-order lag of its own thermal mass)",
        params: &[param("tau_s", FAST_TAU)],
        grid: || singles(&[0.5, 1.5, 4.0, 10.0]),
        refine_start: false,
        values: |e| vec![e.sensor_lag.map_or(1.0, |s| s.tau_s)],
        apply: |p, v, _| p.effects.sensor_lag = Some(SensorLag::plain(v[0])),
        extension: Some(AIR_COUPLING),
        report: |r| as_named(candidate(EffectKind::SensorLag).params, r),
    },
    Candidate {
        kind: EffectKind::ActuationDelay,
        plan: || {
            vec![
                Step::setpoint(45.0, 150.0),
                Step::duty(100.0, 6.0),
                Step::duty(0.0, 30.0),
                Step::setpoint(45.0, 90.0),
                Step::fan(8.0),
                Step::setpoint(45.0, 90.0),
                Step::fan(5.0),
                Step::setpoint(45.0, 60.0),
            ]
        },
        experiment: "a single 100 % duty pulse and short fan pulses (5–8 s) from a steady 45 °C, so the time from command to the first response can be timed",
        mechanism: "commands act late (a dead time between the command and the heater/fan)",
        params: &[param("delay_s", Transform::Log)],
        grid: || singles(&[0.3, 1.0, 2.5]),
        refine_start: false,
        values: |e| vec![e.actuation_delay.map_or(0.5, |d| d.delay_s)],
        apply: |p, v, _| p.effects.actuation_delay = Some(ActuationDelay { delay_s: v[0] }),
        extension: None,
        report: |r| as_named(candidate(EffectKind::ActuationDelay).params, r),
    },
    Candidate {
        kind: EffectKind::LatentHeat,
        plan: || {
            let up = (0..=10).map(|i| Step::setpoint(32.0 + 4.0 * f64::from(i), 60.0));
            let down = (0..10)
                .rev()
                .map(|i| Step::setpoint(32.0 + 4.0 * f64::from(i), 60.0));
            up.chain(down).collect()
        },
        experiment: "slow heating and cooling staircases through 32–72 °C (4 °C a minute, ≈ 0.07 °C/s), crossing both transformation windows in each direction",
        mechanism: "the martensite ↔ austenite transformation absorbs heat while heating through one window and releases it while cooling through a lower one",
        // Windows as start + width, so that their order cannot flip.
        params: &[
            param("enthalpy_j", Transform::Log),
            param("heating_start_c", Transform::Linear { scale: 10.0 }),
            param("heating_width_c", WIDTH),
            param("cooling_end_c", Transform::Linear { scale: 10.0 }),
            param("cooling_width_c", WIDTH),
        ],
        grid: || {
            let mut out = Vec::new();
            for hs in [36.0, 42.0, 48.0, 54.0] {
                for offset in [-12.0, -6.0, 0.0] {
                    for enthalpy in [3.0, 10.0] {
                        out.push(vec![enthalpy, hs, 12.0, hs + offset - 12.0, 12.0]);
                    }
                }
            }
            out
        },
        // Two windows of start and width: the lowest raw cost put them in the
        // wrong basin at lag + latent heat seed 1 (the right ones ranked third).
        refine_start: true,
        values: |e| {
            e.latent_heat.map_or_else(Vec::new, |l| {
                vec![
                    l.enthalpy_j,
                    l.heating_start_c,
                    l.heating_end_c - l.heating_start_c,
                    l.cooling_end_c,
                    l.cooling_start_c - l.cooling_end_c,
                ]
            })
        },
        apply: |p, v, base| {
            p.effects.latent_heat = Some(LatentHeat {
                enthalpy_j: v[0],
                heating_start_c: v[1],
                heating_end_c: v[1] + v[2],
                cooling_end_c: v[3],
                cooling_start_c: v[3] + v[4],
                // The kinetics are the plant file's, not fitted.
                kinetics_tau_s: base.effects.latent_heat.map_or(0.5, |l| l.kinetics_tau_s),
            })
        },
        extension: None,
        report: |r| {
            let combine = |a: f64, b: f64| (a * a + b * b).sqrt();
            let (l, hs, hw, ce, cw) = (r[0], r[1], r[2], r[3], r[4]);
            vec![
                ("enthalpy_j", l.0, l.1),
                ("heating_start_c", hs.0, hs.1),
                ("heating_end_c", hs.0 + hw.0, combine(hs.1, hw.1)),
                ("cooling_start_c", ce.0 + cw.0, combine(ce.1, cw.1)),
                ("cooling_end_c", ce.0, ce.1),
            ]
        },
    },
    Candidate {
        kind: EffectKind::EnclosureHeating,
        plan: || {
            let mut steps = vec![Step::setpoint(60.0, 600.0)];
            for _ in 0..3 {
                steps.push(Step::fan(60.0));
                steps.push(Step::setpoint(60.0, 180.0));
            }
            steps
        },
        experiment: "a 10-minute hold at 60 °C followed by one-minute fan steps at that steady state: a second thermal mass warms and cools on its own time scale",
        mechanism: "the chamber air warms up: the spring convects to an enclosure that is a second thermal mass, not to the room, and the fan ventilates it",
        params: &[
            // 0.5 J/K (half a litre of air) to 5 kJ/K (a few kilograms of housing).
            param(
                "heat_capacity_j_per_k",
                Transform::LogBounded {
                    min: 0.5,
                    max: 5000.0,
                },
            ),
            // Fitted as the enclosure's own time constant C/G (≥ 2 s) rather than G,
            // so that no θ makes the air node stiffer than the integrator's step;
            // reported as the plant file's conductance_w_per_k.
            param(
                "time_constant_s",
                Transform::LogBounded {
                    min: 2.0,
                    max: 20_000.0,
                },
            ),
            // Exchange with the fan running over exchange with it off: a ventilated
            // chamber exchanges far faster, and no fan slows the exchange down, so 1
            // (not ventilated) is the floor — and a legitimate fit, not mimicry.
            Param {
                name: "fan_exchange_ratio",
                transform: Transform::LogBounded {
                    min: 1.0,
                    max: 200.0,
                },
                floor_ok: true,
            },
        ],
        grid: || {
            let mut out = Vec::new();
            for c in [5.0, 20.0, 80.0] {
                for g in [0.03, 0.1, 0.3] {
                    for ratio in [1.05, 5.0] {
                        out.push(vec![c, c / g, ratio]);
                    }
                }
            }
            out
        },
        // Refined too at first: as many exact on the 70-recording matrix, but at
        // all eight seed 6 the refined enclosure held out worse than the lag
        // alone, its pair with latent heat went untried and the search stopped
        // at the lag (1.03 °C held out; docs/sysid.md, "Refined starts").
        refine_start: false,
        values: |e| {
            e.enclosure_heating.map_or_else(Vec::new, |c| {
                vec![
                    c.heat_capacity_j_per_k,
                    c.heat_capacity_j_per_k / c.conductance_w_per_k,
                    c.conductance_at_w_per_k(1.0) / c.conductance_w_per_k,
                ]
            })
        },
        apply: |p, v, _| {
            let g = v[0] / v[1];
            p.effects.enclosure_heating = Some(EnclosureHeating {
                heat_capacity_j_per_k: v[0],
                conductance_w_per_k: g,
                conductance_fan_on_w_per_k: Some(g * v[2]),
                wall_heat_capacity_j_per_k: None,
                wall_conductance_w_per_k: None,
            })
        },
        extension: Some(WALLS),
        report: |r| {
            let ((c, sc), (tau, st), (ratio, sr)) = (r[0], r[1], r[2]);
            let g = c / tau;
            let sg = relative_quadrature(g, &[(c, sc), (tau, st)]);
            let g_on = g * ratio;
            let sg_on = relative_quadrature(g_on, &[(g, sg), (ratio, sr)]);
            vec![
                ("heat_capacity_j_per_k", c, sc),
                ("conductance_w_per_k", g, sg),
                ("conductance_fan_on_w_per_k", g_on, sg_on),
            ]
        },
    },
    Candidate {
        kind: EffectKind::FanDynamics,
        plan: || {
            let mut steps = vec![Step::setpoint(50.0, 150.0)];
            for pulse_s in [5.0, 10.0, 20.0, 5.0, 10.0, 20.0] {
                steps.push(Step::fan(pulse_s));
                steps.push(Step::setpoint(50.0, 60.0));
            }
            steps
        },
        experiment: "fan on/off pulses of 5–20 s at a steady 50 °C: the convection ramps rather than switches",
        mechanism: "the fan takes seconds to spin up and down, so forced convection ramps rather than switches",
        params: &[
            param("tau_s", FAST_TAU),
            // Coast-down over spin-up: 1 is a symmetric fan, inside the range.
            param(
                "coast_down_ratio",
                Transform::LogBounded {
                    min: 0.25,
                    max: 10.0,
                },
            ),
        ],
        grid: || {
            let mut out = Vec::new();
            for tau in [0.5, 2.0, 6.0] {
                for ratio in [0.7, 1.0, 1.5] {
                    out.push(vec![tau, ratio]);
                }
            }
            out
        },
        refine_start: false,
        values: |e| {
            e.fan_dynamics.map_or_else(Vec::new, |f| {
                vec![f.tau_s, f.coast_down_tau_s.unwrap_or(f.tau_s) / f.tau_s]
            })
        },
        apply: |p, v, _| {
            p.effects.fan_dynamics = Some(FanDynamics {
                tau_s: v[0],
                coast_down_tau_s: Some(v[0] * v[1]),
            })
        },
        extension: None,
        report: |r| {
            let ((tau, st), (ratio, sr)) = (r[0], r[1]);
            let coast = tau * ratio;
            vec![
                ("tau_s", tau, st),
                (
                    "coast_down_tau_s",
                    coast,
                    coast * ((st / tau).powi(2) + (sr / ratio).powi(2)).sqrt(),
                ),
            ]
        },
    },
    Candidate {
        kind: EffectKind::AmbientDrift,
        plan: || {
            vec![
                Step::duty(0.0, 300.0),
                Step::setpoint(45.0, 600.0),
                Step::duty(0.0, 300.0),
                Step::setpoint(45.0, 600.0),
                Step::duty(0.0, 300.0),
            ]
        },
        experiment: "idle (heater off, fan off) stretches of 5 minutes at the start, middle and end of the session, so the room's own temperature is read",
        mechanism: "the room temperature drifts during the session",
        params: &[param("rate_c_per_h", Transform::Linear { scale: 1.0 })],
        grid: || singles(&[-2.0, 0.0, 2.0]),
        refine_start: false,
        values: |e| vec![e.ambient_drift.map_or(0.0, |d| d.rate_c_per_h)],
        apply: |p, v, _| p.effects.ambient_drift = Some(AmbientDrift { rate_c_per_h: v[0] }),
        extension: None,
        report: |r| as_named(candidate(EffectKind::AmbientDrift).params, r),
    },
    Candidate {
        kind: EffectKind::Radiation,
        plan: || {
            // At each steady state: the heater off for 30 s (the cooling rate is
            // the loss alone, whatever the heater's power), then a 100 % pulse
            // (the heating rate is power minus loss).
            let mut steps = Vec::new();
            for temp_c in [40.0, 55.0, 70.0] {
                steps.push(Step::setpoint(temp_c, 150.0));
                steps.push(Step::duty(0.0, 30.0));
                steps.push(Step::setpoint(temp_c, 60.0));
                if temp_c < 70.0 {
                    steps.push(Step::duty(100.0, 4.0));
                    steps.push(Step::duty(0.0, 20.0));
                }
            }
            steps
        },
        experiment: "steady states at 40, 55 and 70 °C, each followed by 30 s with the heater off (the cooling rate is the loss alone) and a 100 % pulse from the lower two: the loss must grow faster than linearly",
        mechanism: "grey-body radiation (∝ T⁴) adds a loss that grows faster than linearly with temperature",
        params: &[param("emissivity", Transform::Logistic)],
        grid: || singles(&[0.1, 0.4, 0.8]),
        refine_start: false,
        values: |e| vec![e.radiation.map_or(0.3, |r| r.emissivity)],
        apply: |p, v, _| p.effects.radiation = Some(Radiation { emissivity: v[0] }),
        extension: None,
        report: |r| as_named(candidate(EffectKind::Radiation).params, r),
    },
    Candidate {
        kind: EffectKind::PowerDependence,
        plan: || {
            vec![
                Step::setpoint(30.0, 180.0),
                Step::duty(100.0, 8.0),
                Step::duty(0.0, 40.0),
                Step::setpoint(60.0, 150.0),
                Step::duty(100.0, 4.0),
                Step::duty(0.0, 40.0),
            ]
        },
        experiment: "open-loop 100 % duty pulses from a steady 30 °C and from 60 °C: the initial heating rate must fall with temperature",
        mechanism: "the heater power falls as the spring heats (its resistance rises under a constant supply voltage)",
        params: &[param(
            "resistance_temp_coeff_per_k",
            Transform::Linear { scale: 0.001 },
        )],
        grid: || singles(&[0.0, 0.003, 0.008]),
        refine_start: false,
        values: |e| {
            vec![
                e.power_dependence
                    .map_or(0.0, |d| d.resistance_temp_coeff_per_k),
            ]
        },
        apply: |p, v, _| {
            p.effects.power_dependence = Some(PowerDependence {
                resistance_temp_coeff_per_k: v[0],
            })
        },
        extension: None,
        report: |r| as_named(candidate(EffectKind::PowerDependence).params, r),
    },
    Candidate {
        kind: EffectKind::RoomCycle,
        plan: || {
            let mut steps = Vec::new();
            for _ in 0..4 {
                steps.push(Step::setpoint(40.0, 900.0));
                steps.push(Step::duty(0.0, 120.0));
            }
            steps
        },
        experiment: "an hour at one setpoint (40 °C) broken by 2-minute idle stretches every 15 minutes: longer than two of the room's cycles, so its swing is sampled at several phases",
        mechanism: "the room's air conditioning cycles: the room warms and cools by a degree or so every tens of minutes, and the spring's losses follow it",
        params: &[
            // Below 0.02 °C the cycle is lost in the noise; above 10 °C it is no room.
            param(
                "amplitude_c",
                Transform::LogBounded {
                    min: 0.02,
                    max: 10.0,
                },
            ),
            // 5 minutes to an hour: a slower cycle is, over a session, one ramp of
            // it — `ambient_drift`, which says the same with one parameter.
            param(
                "period_s",
                Transform::LogBounded {
                    min: 300.0,
                    max: 3600.0,
                },
            ),
            // The phase as a fraction of the period (periodic, so unbounded).
            param("phase_fraction", Transform::Linear { scale: 0.25 }),
        ],
        grid: || {
            let mut out = Vec::new();
            for period in [600.0, 1000.0, 1600.0, 2500.0] {
                for sixth in 0..6 {
                    out.push(vec![0.8, period, f64::from(sixth) / 6.0]);
                }
            }
            out
        },
        // Period and phase: 24 points over a cost that folds with the phase.
        refine_start: true,
        values: |e| {
            e.room_cycle.map_or_else(Vec::new, |c| {
                vec![c.amplitude_c, c.period_s, c.phase_s / c.period_s]
            })
        },
        apply: |p, v, _| {
            p.effects.room_cycle = Some(RoomCycle {
                amplitude_c: v[0],
                period_s: v[1],
                phase_s: v[2] * v[1],
            })
        },
        extension: None,
        report: |r| {
            let ((a, sa), (period, sp), (phase, sf)) = (r[0], r[1], r[2]);
            vec![
                ("amplitude_c", a, sa),
                ("period_s", period, sp),
                // Folded into one period; its error from the fraction's.
                ("phase_s", phase.rem_euclid(1.0) * period, sf * period),
            ]
        },
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_effect_has_one_consistent_row() {
        for kind in EffectKind::ALL {
            let c = candidate(kind);
            assert_eq!(TABLE.iter().filter(|r| r.kind == kind).count(), 1);
            let mut plant = PlantParams::nominal();
            plant.effects.enable_default(kind);
            let values = (c.values)(&plant.effects);
            assert_eq!(values.len(), c.params.len(), "{kind}");
            for start in (c.grid)() {
                assert_eq!(start.len(), c.params.len(), "{kind}");
            }
            // apply ∘ values is the identity on the fitted parameters.
            let mut again = PlantParams::nominal();
            (c.apply)(&mut again, &values, &plant);
            let back = (c.values)(&again.effects);
            for (a, b) in values.iter().zip(&back) {
                assert!((a - b).abs() < 1e-9, "{kind}: {a} vs {b}");
            }
            assert_eq!(again.effects.active(), vec![kind]);
            let rows: Vec<(f64, f64)> = values.iter().map(|v| (*v, 0.0)).collect();
            assert!(!(c.report)(&rows).is_empty());
        }
    }

    #[test]
    fn a_richer_form_round_trips_and_its_plain_values_are_next_to_the_plain_term() {
        for kind in EffectKind::ALL {
            let c = candidate(kind);
            let Some(x) = c.extension.as_ref() else {
                continue;
            };
            let mut plant = PlantParams::nominal();
            plant.effects.enable_default(kind);
            assert_eq!((x.values)(&plant.effects), None, "{kind}: plain by default");
            let own = (c.values)(&plant.effects);
            for start in (x.grid)() {
                assert_eq!(start.len(), x.params.len(), "{kind}");
                let mut richer = PlantParams::nominal();
                (c.apply)(&mut richer, &own, &plant);
                (x.apply)(&mut richer, &start);
                richer.validate().unwrap();
                let back = (x.values)(&richer.effects).expect("the richer form is on");
                for (a, b) in start.iter().zip(&back) {
                    assert!(
                        (a - b).abs() < 1e-9 * a.abs().max(1.0),
                        "{kind}: {a} vs {b}"
                    );
                }
                // Its own parameters are untouched by the extra ones.
                let again = (c.values)(&richer.effects);
                for (a, b) in own.iter().zip(&again) {
                    assert!((a - b).abs() < 1e-9, "{kind}: {a} vs {b}");
                }
                let rows = |v: &[f64]| v.iter().map(|v| (*v, 0.0)).collect::<Vec<_>>();
                assert_eq!((x.report)(&rows(&own), &rows(&start)).len(), x.params.len());
            }
            // The plain values are a form that changes the model by almost
            // nothing: 500 s of heating differ by < 0.05 °C.
            let model = |p: &PlantParams| crate::plant::ThermalModel::new(p.clone());
            let mut near = plant.clone();
            (x.apply)(&mut near, &(x.plain)());
            let u = crate::plant::PlantInput {
                actuation: crate::actions::Actuation {
                    duty_pct: 40.0,
                    fan: false,
                },
                ambient_c: 25.0,
                unmodelled_w: 0.0,
            };
            let (mut a, mut b) = (
                crate::plant::PlantState::at_rest(30.0, 25.0, &plant.effects),
                crate::plant::PlantState::at_rest(30.0, 25.0, &near.effects),
            );
            for _ in 0..1000 {
                a = model(&plant).step(a, &u, 0.5);
                b = model(&near).step(b, &u, 0.5);
            }
            assert!(
                (a.spring_c - b.spring_c).abs() < 0.05,
                "{kind}: {a:?} vs {b:?}"
            );
        }
    }

    /// Every candidate's experiment is a valid file and safe on the nominal
    /// plant: played by the control core (PID for its setpoints), it never
    /// faults and never passes 75 °C.
    #[test]
    fn every_experiment_is_valid_and_safe_on_the_nominal_plant() {
        use crate::control::{Pid, PidConfig};
        use crate::engine::{ControlCore, CoreConfig, SimBackend};
        use crate::safety::SafetyConfig;
        for kind in EffectKind::ALL {
            let experiment = experiment_for(&[kind]);
            experiment.validate(25.0, 80.0).unwrap();
            assert!(
                experiment
                    .steps
                    .iter()
                    .all(|s| s.purpose.as_deref() == Some(kind.name()))
            );
            let mut core = ControlCore::new(
                CoreConfig::default(),
                Box::new(SimBackend::new(PlantParams::nominal(), 1)),
                Box::new(Pid::new(PidConfig::default())),
                SafetyConfig::default(),
            );
            core.start_experiment(experiment.clone()).unwrap();
            let ticks = (experiment.duration_s() / 0.5) as usize;
            let mut hottest = f64::MIN;
            let mut open_loop_rows = 0;
            for k in 0..ticks + 4 {
                let tick = core.tick(k as f64 * 0.5);
                assert!(tick.new_faults.is_empty(), "{kind}: {:?}", tick.new_faults);
                hottest = hottest.max(tick.sample.temp_c);
                if let Some(row) = tick.row {
                    assert_eq!(
                        tick.run,
                        Some(1),
                        "{kind}: one run for the whole experiment"
                    );
                    open_loop_rows += usize::from(row.setpoint_c.is_none());
                } else {
                    assert!(k >= ticks, "{kind}: the run ended early, at tick {k}");
                }
            }
            assert!(!core.experiment_running(), "{kind}");
            assert!(hottest < 75.0, "{kind}: reached {hottest:.1} °C");
            let holds = experiment
                .steps
                .iter()
                .filter(|s| s.setpoint_c.is_none())
                .count();
            assert_eq!(open_loop_rows > 0, holds > 0, "{kind}");
        }
    }
}
