//! Model-predictive control over the 12 actions: what a control engineer
//! would put on this plant instead of a learned policy, and the yardstick
//! the DQN is measured against.
//!
//! Each period the [`PlantObserver`] corrects its model of the spring with the
//! reading; then every candidate plan is simulated forward on that model —
//! the plant file's physics with all its effects, the commands still in the
//! actuation delay line, and the estimated unmodelled heat — and the first
//! action of the cheapest plan is applied (receding horizon). A plan is a
//! first action for one period followed by a tail action held to the end of
//! the horizon: 12 × 12 plans. Their cost is the predicted *reading*'s
//! squared error over the horizon — against a first-order reference from the
//! present reading to the setpoint, not the setpoint itself, so that no plan
//! is paid for an approach faster than the model's lag and delay can be
//! trusted with — a steep extra price on rising above the setpoint by more
//! than a margin, and a price per action change (the MOSFET, the fans and the
//! switching figure the paper reports).
//!
//! Because the observer's unmodelled-heat state absorbs model error, the
//! prediction is unbiased at steady state and the plan that minimises it holds
//! the reading at the setpoint on average — offset-free, with the 10 % duty
//! grid dithered the way a sigma-delta modulator would.

use super::observer::{ObserverConfig, PlantObserver};
use super::trim::{SetpointTrim, TrimConfig};
use super::{Controller, ControllerKind, Observation};
use crate::actions::{Action, Actuation};
use crate::plant::{Plant, PlantInput, PlantParams};
use serde::{Deserialize, Serialize};

/// Tuning of the model-predictive controller (`[mpc]` in the controller config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MpcConfig {
    /// How far ahead plans are simulated.
    pub horizon_s: f64,
    /// Step of the forward simulation (the model's RK4 sub-steps are no longer
    /// than this; the plant's fastest time constant still bounds them).
    pub prediction_step_s: f64,
    /// Cost of changing the action, in °C²·s of predicted error.
    pub switch_cost: f64,
    /// Extra cost weight on predicted error above `setpoint + overshoot_margin_c`.
    pub overshoot_weight: f64,
    /// Predicted temperatures more than this above the setpoint cost `overshoot_weight` extra, °C.
    pub overshoot_margin_c: f64,
    /// Time constant of the reference the plans are charged against, s: from
    /// the present reading to the setpoint along `exp(−t / reference_time_s)`
    /// (predictive functional control). A plan is not paid for getting to the
    /// setpoint faster than that, so the approach stops leaning on the model's
    /// lag and delay being exact. 0: charged against the setpoint itself.
    pub reference_time_s: f64,
    /// Integral trim of the target: time constant (0 turns it off).
    pub integral_time_s: f64,
    /// The trim integrates only while the filtered reading is this close to the setpoint.
    pub integral_band_c: f64,
    /// The trim never moves the target further than this.
    pub integral_limit_c: f64,
    /// The state estimator the MPC predicts from.
    pub observer: ObserverConfig,
}

impl Default for MpcConfig {
    fn default() -> Self {
        MpcConfig {
            horizon_s: 40.0,
            prediction_step_s: 0.5,
            switch_cost: 0.5,
            overshoot_weight: 50.0,
            overshoot_margin_c: 0.15,
            reference_time_s: 7.0,
            integral_time_s: TrimConfig::default().integral_time_s,
            integral_band_c: TrimConfig::default().integral_band_c,
            integral_limit_c: TrimConfig::default().integral_limit_c,
            observer: ObserverConfig::default(),
        }
    }
}

impl MpcConfig {
    pub fn validate(&self) -> Result<(), String> {
        let own = [
            ("horizon_s", self.horizon_s, 1.0, 600.0),
            ("prediction_step_s", self.prediction_step_s, 0.05, 5.0),
            ("switch_cost", self.switch_cost, 0.0, 1e6),
            ("overshoot_weight", self.overshoot_weight, 0.0, 1e6),
            ("overshoot_margin_c", self.overshoot_margin_c, 0.0, 10.0),
            ("reference_time_s", self.reference_time_s, 0.0, 600.0),
        ]
        .map(|(field, v, lo, hi)| (format!("mpc.{field}"), v, lo, hi));
        let o = &self.observer;
        let observer = [
            ("spring_noise_c", o.spring_noise_c, 0.0, 10.0),
            ("enclosure_noise_c", o.enclosure_noise_c, 0.0, 10.0),
            ("disturbance_noise_w", o.disturbance_noise_w, 0.0, 10.0),
            ("initial_disturbance_w", o.initial_disturbance_w, 0.0, 100.0),
            ("room_noise_c", o.room_noise_c, 0.0, 10.0),
            ("initial_room_c", o.initial_room_c, 0.0, 50.0),
            ("state_noise_scale", o.state_noise_scale, 0.0, 100.0),
            // Unset: derived from the plant file, always valid.
            (
                "measurement_noise_c",
                o.measurement_noise_c.unwrap_or(0.1),
                0.0,
                10.0,
            ),
        ]
        .map(|(field, v, lo, hi)| (format!("mpc.observer.{field}"), v, lo, hi));
        for (field, v, lo, hi) in own.into_iter().chain(observer) {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!("{field} = {v} (allowed {lo}–{hi})"));
            }
        }
        self.trim().validate("mpc")
    }

    /// The integral trim's part of this table.
    pub fn trim(&self) -> TrimConfig {
        TrimConfig {
            integral_time_s: self.integral_time_s,
            integral_band_c: self.integral_band_c,
            integral_limit_c: self.integral_limit_c,
        }
    }
}

/// The model-predictive controller.
pub struct Mpc {
    cfg: MpcConfig,
    observer: PlantObserver,
    last: Option<Action>,
    /// Integral trim added to the setpoint the plans aim at.
    trim: SetpointTrim,
}

impl Mpc {
    /// An MPC on the model `plant` (the plant file the daemon or eval was given).
    pub fn new(plant: &PlantParams, cfg: MpcConfig) -> Mpc {
        let mut model = plant.clone();
        // Predictions need no finer integration than this (the model still
        // shortens it below its fastest time constant).
        model.integrator.max_substep_s = model
            .integrator
            .max_substep_s
            .max(cfg.prediction_step_s.min(0.25));
        Mpc {
            cfg,
            observer: PlantObserver::new(model, cfg.observer),
            last: None,
            trim: SetpointTrim::new(cfg.trim()),
        }
    }

    /// The duty fraction that holds the model's spring at `setpoint_c`:
    /// the losses of its heat balance at that temperature (convection to the
    /// room or to the chamber air as the observer estimates it now, radiation,
    /// the estimated unmodelled heat) over the heater's power there.
    fn holding_duty(&self, setpoint_c: f64) -> f64 {
        let plant = self.observer.predictor();
        let model = plant.model();
        let ambient_c = plant.ambient_c();
        let mut x = plant.state();
        x.spring_c = setpoint_c;
        x.sensor_c = setpoint_c;
        x.fan_speed = 0.0;
        let input = |duty_pct: f64| PlantInput {
            actuation: Actuation {
                duty_pct,
                fan: false,
            },
            ambient_c,
            unmodelled_w: self.observer.estimate().unmodelled_heat_w,
        };
        // The chamber air stays where the observer has it: it moves over
        // minutes and the horizon is tens of seconds, so the tail's duty is
        // the one that holds the spring with the air it has now. (The air's
        // eventual steady state was used until it was measured to park the
        // MPC 0.7 °C below the setpoint for minutes after a fan-cooled step,
        // on sysid's plants with a chamber: a tail whose duty does not hold
        // the model's own spring skews every plan's cost; docs/controllers.md.)
        let idle = model.heat_flows(&x, &input(0.0));
        let full = model.heat_flows(&x, &input(100.0));
        let losses_w = idle.convection_w + idle.radiation_w + idle.unmodelled_w;
        if full.joule_w <= 0.0 {
            return 0.0;
        }
        (-losses_w / full.joule_w).clamp(0.0, 1.0)
    }

    /// One period's cost of the predicted reading `y`, `ahead_s` into the
    /// plan: error against the reference from the present reading to the
    /// trimmed target, overshoot above the target by more than the margin. The trim is
    /// what the model's prediction is off by at steady state (it moves only
    /// while the real reading sits below or above the setpoint), so the whole
    /// cost moves with it: an overshoot threshold left at the setpoint would,
    /// once the trim exceeds the margin, price every plan that reaches the
    /// target and make waiting below it the cheapest plan.
    fn stage_cost(&self, y: f64, setpoint_c: f64, dt_s: f64, ahead_s: f64) -> f64 {
        let target_c = setpoint_c + self.trim.trim_c();
        let reference_c = if self.cfg.reference_time_s > 0.0 {
            // From the observer's present reading (the plans do not move it).
            let from_c = self.observer.estimate().sensed_c;
            target_c - (target_c - from_c) * (-ahead_s / self.cfg.reference_time_s).exp()
        } else {
            target_c
        };
        let e = y - reference_c;
        let over = y - target_c - self.cfg.overshoot_margin_c;
        let mut c = e * e * dt_s;
        if over > 0.0 {
            c += self.cfg.overshoot_weight * over * over * dt_s;
        }
        c
    }

    /// Cost of holding the holding duty from `plant` over the plan's periods
    /// `periods` (period k ends k·dt into the plan).
    fn tail_cost(
        &self,
        mut plant: Plant,
        setpoint_c: f64,
        holding: f64,
        dt_s: f64,
        periods: std::ops::Range<usize>,
        budget: f64,
    ) -> f64 {
        let mut cost = 0.0;
        let mut carry = 0.0;
        for k in periods {
            if cost >= budget {
                break;
            }
            // Error diffusion onto the 10 % grid: the mean duty is the holding duty.
            let want = holding * 10.0 + carry;
            let level = want.round().clamp(0.0, 10.0);
            carry = want - level;
            plant.step(Action::heat_level(level as u8).actuation(), dt_s);
            cost += self.stage_cost(
                plant.sensed_temp_c(),
                setpoint_c,
                dt_s,
                (k + 1) as f64 * dt_s,
            );
        }
        cost
    }

    /// The cheapest first action from the observer's current estimate.
    fn plan(&self, setpoint_c: f64, period_s: f64) -> Action {
        let holding = self.holding_duty(setpoint_c + self.trim.trim_c());
        let steps = (self.cfg.horizon_s / period_s).ceil().max(1.0) as usize;
        let longest = BLOCKS
            .iter()
            .copied()
            .filter(|&m| m <= steps)
            .max()
            .unwrap_or(1);
        // Try the previous action first: its cost is a tight bound that prunes the rest early.
        let order = self
            .last
            .into_iter()
            .chain(Action::all().filter(|a| Some(*a) != self.last));
        let mut best = (f64::INFINITY, Action::OFF);
        for first in order {
            let mut plant = self.observer.predictor().clone();
            let mut prefix = if self.last.is_some_and(|l| l != first) {
                self.cfg.switch_cost
            } else {
                0.0
            };
            for m in 1..=longest {
                if prefix >= best.0 {
                    break;
                }
                plant.step(first.actuation(), period_s);
                prefix += self.stage_cost(
                    plant.sensed_temp_c(),
                    setpoint_c,
                    period_s,
                    m as f64 * period_s,
                );
                if BLOCKS.contains(&m) {
                    let budget = best.0 - prefix;
                    let cost = prefix
                        + self.tail_cost(
                            plant.clone(),
                            setpoint_c,
                            holding,
                            period_s,
                            m..steps,
                            budget,
                        );
                    if cost < best.0 {
                        best = (cost, first);
                    }
                }
            }
        }
        best.1
    }
}

/// How many periods a plan holds its first action before the holding duty takes over.
pub const BLOCKS: [usize; 11] = [1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48];

impl Controller for Mpc {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Mpc
    }

    fn decide(&mut self, obs: &Observation) -> Action {
        self.observer.update(obs.last_action, obs.dt_s, obs.temp_c);
        if !self.observer.is_primed() {
            // No reading yet: nothing to predict from.
            return Action::OFF;
        }
        let period_s = if obs.dt_s > 0.0 { obs.dt_s } else { 0.5 };
        // The trim integrates the filtered reading (the observer's), not the noisy one.
        self.trim
            .update(obs.setpoint_c, self.observer.estimate().sensed_c, period_s);
        let action = self.plan(obs.setpoint_c, period_s);
        self.last = Some(action);
        action
    }

    fn reset(&mut self) {
        self.observer.reset();
        self.last = None;
        self.trim.reset();
    }

    fn take_over(&mut self, _obs: &Observation, previous: Action) {
        // The observer starts from this tick's reading (in `decide`); the
        // predecessor's last action is what is in flight, and changing it
        // costs like any switch.
        self.reset();
        self.last = Some(previous);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ObservationBuilder;
    use crate::plant::effects::{ActuationDelay, SensorLag};

    /// Closed loop on `truth` with an MPC on `model`; returns measured temperatures.
    fn closed_loop(
        truth: PlantParams,
        model: &PlantParams,
        setpoint_c: f64,
        seconds: f64,
    ) -> Vec<f64> {
        closed_loop_with(truth, model, MpcConfig::default(), setpoint_c, seconds)
    }

    fn closed_loop_with(
        truth: PlantParams,
        model: &PlantParams,
        cfg: MpcConfig,
        setpoint_c: f64,
        seconds: f64,
    ) -> Vec<f64> {
        let mut plant = Plant::new(truth, 3);
        let mut mpc = Mpc::new(model, cfg);
        let mut b = ObservationBuilder::new();
        let mut temps = Vec::new();
        for k in 0..(seconds / 0.5) as usize {
            let y = plant.measure().temp_c;
            temps.push(y);
            let a = mpc.decide(&b.observe(k as f64 * 0.5, 0.5, setpoint_c, y));
            b.applied(a);
            plant.step(a.actuation(), 0.5);
        }
        temps
    }

    /// The plant file `sysid` identified from the 40-minute synth recording
    /// with all eight effects at seed 4 (it named four: a 5.2 s thermistor
    /// lag, latent heat, a chamber of air, power dependence; rounded here),
    /// as both the model and the plant, tracking 70 → 45 °C the way the
    /// evaluation's staircase does (fan-cooled): the MPC holds 45 °C
    /// afterwards. With the tail's duty taken for the chamber air at its
    /// eventual steady state it sat ~0.7 °C low for the rest of the step.
    #[test]
    fn settles_after_a_fan_cooled_step_on_an_identified_plant_with_a_chamber() {
        let p = PlantParams::from_toml_str(IDENTIFIED_SEED_4, "sysid seed 4").expect("plant");
        let mut plant = Plant::new(p.clone(), 5);
        let mut mpc = Mpc::new(&p, MpcConfig::default());
        let mut b = ObservationBuilder::new();
        let mut temps = Vec::new();
        for k in 0..900 {
            let setpoint_c = if k < 600 { 70.0 } else { 45.0 };
            let y = plant.measure().temp_c;
            temps.push(y);
            let a = mpc.decide(&b.observe(k as f64 * 0.5, 0.5, setpoint_c, y));
            b.applied(a);
            plant.step(a.actuation(), 0.5);
        }
        let last = &temps[780..];
        let mean = last.iter().sum::<f64>() / last.len() as f64;
        let worst = last.iter().map(|t| (t - 45.0).abs()).fold(0.0, f64::max);
        assert!(
            (mean - 45.0).abs() < 0.15,
            "mean {mean:.3} °C over the last minute"
        );
        assert!(worst < 0.5, "{worst:.3} °C off in the last minute");
    }

    const IDENTIFIED_SEED_4: &str = r#"
name = "nominal + sysid (sensor_lag, latent_heat, enclosure_heating, power_dependence)"
[spring]
mass_kg = 0.00103
specific_heat_j_per_kg_k = 785.3
surface_area_m2 = 0.000851
[heater]
power_at_full_duty_w = 2.0
[convection]
h_natural_w_per_m2_k = 27.88
h_forced_w_per_m2_k = 123.1
[environment]
ambient_c = 24.65
[sensor]
noise_std_c = 0.051
r25_ohm = 10000.0
beta_k = 3950.0
series_resistor_ohm = 10000.0
adc_bits = 12
[integrator]
max_substep_s = 0.05
[effects.sensor_lag]
tau_s = 5.24
[effects.latent_heat]
enthalpy_j = 7.45
heating_start_c = 48.12
heating_end_c = 56.63
cooling_start_c = 44.66
cooling_end_c = 35.68
kinetics_tau_s = 0.5
[effects.enclosure_heating]
heat_capacity_j_per_k = 57.96
conductance_w_per_k = 0.181
conductance_fan_on_w_per_k = 0.392
[effects.power_dependence]
resistance_temp_coeff_per_k = 0.00295
"#;

    #[test]
    fn holds_a_lagging_late_spring_without_overshoot_or_offset() {
        let mut p = PlantParams::nominal();
        p.effects.sensor_lag = Some(SensorLag::plain(2.5));
        p.effects.actuation_delay = Some(ActuationDelay { delay_s: 1.0 });
        // The real spring loses 10 % more heat than the model says.
        let mut truth = p.clone();
        truth.convection.h_natural_w_per_m2_k *= 1.1;
        truth.convection.h_forced_w_per_m2_k *= 1.1;
        let temps = closed_loop(truth, &p, 55.0, 300.0);
        let peak = temps.iter().copied().fold(f64::MIN, f64::max);
        assert!(peak < 55.6, "overshoot: peak {peak}");
        let window = &temps[400..];
        let mean = window.iter().sum::<f64>() / window.len() as f64;
        assert!((mean - 55.0).abs() < 0.1, "offset: mean {mean}");
    }

    /// The reference is what keeps a model that underrates the lag from
    /// overshooting: the model here knows a 1 s thermistor lag and no delay,
    /// the spring has 2.5 s and 1 s. Charged against the setpoint itself the
    /// plans heat until the model says the reading arrives, and the real
    /// reading runs on past it.
    #[test]
    fn the_reference_trajectory_tempers_an_approach_the_model_gets_wrong() {
        let mut truth = PlantParams::nominal();
        truth.effects.sensor_lag = Some(SensorLag::plain(2.5));
        truth.effects.actuation_delay = Some(ActuationDelay { delay_s: 1.0 });
        let mut model = PlantParams::nominal();
        model.effects.sensor_lag = Some(SensorLag::plain(1.0));
        let peak = |reference_time_s: f64| {
            let cfg = MpcConfig {
                reference_time_s,
                ..MpcConfig::default()
            };
            closed_loop_with(truth.clone(), &model, cfg, 40.0, 120.0)
                .into_iter()
                .fold(f64::MIN, f64::max)
                - 40.0
        };
        let (without, with) = (peak(0.0), peak(MpcConfig::default().reference_time_s));
        assert!(
            with < 0.3 * without,
            "overshoot {without:.2} °C against the setpoint, {with:.2} °C against the reference"
        );
    }

    #[test]
    fn an_observer_setting_out_of_range_is_named() {
        assert_eq!(MpcConfig::default().validate(), Ok(()));
        let mut cfg = MpcConfig::default();
        cfg.observer.room_noise_c = -1.0;
        let err = cfg.validate().unwrap_err();
        assert!(err.starts_with("mpc.observer.room_noise_c = -1"), "{err}");
        let mut cfg = MpcConfig::default();
        cfg.observer.state_noise_scale = f64::NAN;
        let err = cfg.validate().unwrap_err();
        assert!(err.starts_with("mpc.observer.state_noise_scale"), "{err}");
        let mut cfg = MpcConfig::default();
        cfg.observer.measurement_noise_c = Some(-0.1);
        let err = cfg.validate().unwrap_err();
        assert!(err.starts_with("mpc.observer.measurement_noise_c"), "{err}");
        // 0 is allowed: the filter takes at least 1 m°C.
        cfg.observer.measurement_noise_c = Some(0.0);
        assert_eq!(cfg.validate(), Ok(()));
    }
}
