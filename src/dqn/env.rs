//! The training environment: the shared plant model, the daemon's observation
//! builder, and the paper's reward.
//!
//! An episode draws a setpoint uniformly from the operating range and a start
//! temperature anywhere between ambient and 75 °C (so the agent learns to cool
//! as well as to heat, as the tracking task demands), then runs up to
//! `max_steps` control periods. The agent observes the *measured* temperature
//! through [`ObservationBuilder`], exactly as in deployment; the reward is
//! computed without noise on the spring's true temperature (the paper's set-up)
//! or on the thermistor's noise-free reading (`reward.temperature = "reading"`,
//! what the figures are measured on; sensor noise is never punished).
//!
//! With `randomize`, every episode samples its own plant (domain
//! randomisation, the paper's future work in Section 4.3) — optionally with
//! the plant model's effect terms (sensor lag, actuation delay, latent heat …)
//! switched on at random strengths, so a policy learns to hold a spring whose
//! physics it is not told.

use super::observation::{FeatureBuilder, ObservationSpec};
use super::spec::{GoalMode, RewardConfig, RewardedTemperature, StateScaling};
use crate::actions::Action;
use crate::control::ObservationBuilder;
use crate::plant::effects::{
    ActuationDelay, AmbientDrift, EnclosureHeating, FanDynamics, LatentHeat, PowerDependence,
    Radiation, SensorLag,
};
use crate::plant::{Plant, PlantParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Ranges for domain randomisation, relative to the base plant where marked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomization {
    /// h (both fan states) scaled by 1 ± this.
    pub h_rel: f64,
    /// Heater power scaled by 1 ± this.
    pub power_rel: f64,
    /// Heat capacity (mass) scaled by 1 ± this.
    pub heat_capacity_rel: f64,
    pub ambient_min_c: f64,
    pub ambient_max_c: f64,
    pub noise_std_min_c: f64,
    pub noise_std_max_c: f64,
    /// Effect terms drawn per episode; `None` keeps the base plant's effects.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub effects: Option<EffectRandomization>,
}

/// Ranges `[low, high]` of the plant model's effect terms for domain
/// randomisation. Sensor lag and actuation delay are always drawn (a range
/// that starts at 0 includes their absence); every other effect is on with
/// probability `probability`. The ranges are physical ones for a small NiTi
/// spring in a printed chamber, wider than any one gripper's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EffectRandomization {
    pub probability: f64,
    pub sensor_lag_tau_s: [f64; 2],
    pub actuation_delay_s: [f64; 2],
    pub latent_enthalpy_j: [f64; 2],
    /// Austenite start A_s.
    pub latent_heating_start_c: [f64; 2],
    /// A_f − A_s and M_s − M_f.
    pub latent_window_c: [f64; 2],
    /// M_s − A_s.
    pub latent_cooling_offset_c: [f64; 2],
    pub enclosure_heat_capacity_j_per_k: [f64; 2],
    pub enclosure_conductance_w_per_k: [f64; 2],
    pub fan_tau_s: [f64; 2],
    pub ambient_drift_c_per_h: [f64; 2],
    pub emissivity: [f64; 2],
    pub resistance_temp_coeff_per_k: [f64; 2],
    /// When set, effects the *base* plant already has (e.g. those `sysid`
    /// identified) stay on with their parameters jittered by ±this fraction
    /// (temperatures by ±this × 10 °C) instead of being drawn from the ranges;
    /// effects it lacks are drawn as usual, since an identification can miss one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base_jitter_rel: Option<f64>,
}

impl Default for EffectRandomization {
    fn default() -> Self {
        EffectRandomization {
            probability: 0.5,
            sensor_lag_tau_s: [0.0, 4.0],
            actuation_delay_s: [0.0, 2.0],
            latent_enthalpy_j: [2.0, 14.0],
            latent_heating_start_c: [38.0, 52.0],
            latent_window_c: [8.0, 16.0],
            latent_cooling_offset_c: [-4.0, 2.0],
            enclosure_heat_capacity_j_per_k: [5.0, 40.0],
            enclosure_conductance_w_per_k: [0.05, 0.4],
            fan_tau_s: [0.5, 4.0],
            ambient_drift_c_per_h: [-4.0, 4.0],
            emissivity: [0.0, 0.95],
            resistance_temp_coeff_per_k: [0.0, 0.004],
            base_jitter_rel: None,
        }
    }
}

impl EffectRandomization {
    /// Switch effects on in `p` with parameters drawn from the ranges (or,
    /// with `base_jitter_rel`, jitter the ones `p` has).
    pub fn apply<R: Rng>(&self, p: &mut PlantParams, rng: &mut R) {
        let base = p.effects;
        self.draw(p, rng);
        if let Some(j) = self.base_jitter_rel {
            jitter_base_effects(&base, &mut p.effects, j, rng);
        }
    }

    fn draw<R: Rng>(&self, p: &mut PlantParams, rng: &mut R) {
        let mut u = |r: [f64; 2]| {
            if r[1] > r[0] {
                rng.random_range(r[0]..=r[1])
            } else {
                r[0]
            }
        };
        let e = &mut p.effects;
        let tau_s = u(self.sensor_lag_tau_s);
        e.sensor_lag = (tau_s > 0.05).then_some(SensorLag::plain(tau_s));
        let delay_s = u(self.actuation_delay_s);
        e.actuation_delay = (delay_s > 0.01).then_some(ActuationDelay { delay_s });
        // Draw every parameter whether or not its effect is on, so the
        // stream of draws does not depend on earlier coin flips.
        let latent = {
            let start = u(self.latent_heating_start_c);
            let cooling_start = start + u(self.latent_cooling_offset_c);
            LatentHeat {
                enthalpy_j: u(self.latent_enthalpy_j),
                heating_start_c: start,
                heating_end_c: start + u(self.latent_window_c),
                cooling_start_c: cooling_start,
                cooling_end_c: cooling_start - u(self.latent_window_c),
                kinetics_tau_s: 0.5,
            }
        };
        let enclosure = EnclosureHeating {
            heat_capacity_j_per_k: u(self.enclosure_heat_capacity_j_per_k),
            conductance_w_per_k: u(self.enclosure_conductance_w_per_k),
            // Randomised plants keep one conductance (training stays as it was).
            conductance_fan_on_w_per_k: None,
            wall_heat_capacity_j_per_k: None,
            wall_conductance_w_per_k: None,
        };
        let fan = FanDynamics {
            tau_s: u(self.fan_tau_s),
            coast_down_tau_s: None,
        };
        let drift = AmbientDrift {
            rate_c_per_h: u(self.ambient_drift_c_per_h),
        };
        let radiation = Radiation {
            emissivity: u(self.emissivity),
        };
        let power = PowerDependence {
            resistance_temp_coeff_per_k: u(self.resistance_temp_coeff_per_k),
        };
        let coins: Vec<bool> = (0..6)
            .map(|_| rng.random::<f64>() < self.probability)
            .collect();
        e.latent_heat = coins[0].then_some(latent);
        e.enclosure_heating = coins[1].then_some(enclosure);
        e.fan_dynamics = coins[2].then_some(fan);
        e.ambient_drift = coins[3].then_some(drift);
        e.radiation = coins[4].then_some(radiation);
        e.power_dependence = coins[5].then_some(power);
    }
}

impl Default for Randomization {
    /// Somewhat wider than the evaluation's perturbations (h ±20 %, power
    /// ±10 %, ambient 18–30 °C) so those lie inside the training distribution.
    fn default() -> Self {
        Randomization {
            h_rel: 0.25,
            power_rel: 0.15,
            heat_capacity_rel: 0.15,
            ambient_min_c: 17.0,
            ambient_max_c: 31.0,
            noise_std_min_c: 0.02,
            noise_std_max_c: 0.12,
            effects: None,
        }
    }
}

impl Randomization {
    /// One plant drawn from the ranges around `base`.
    pub fn sample<R: Rng>(&self, base: &PlantParams, rng: &mut R) -> PlantParams {
        let mut p = base.clone();
        let mut rel = |r: f64| 1.0 + rng.random_range(-r..=r);
        let h = rel(self.h_rel);
        p.convection.h_natural_w_per_m2_k *= h;
        p.convection.h_forced_w_per_m2_k *= h;
        p.heater.power_at_full_duty_w *= rel(self.power_rel);
        p.spring.mass_kg *= rel(self.heat_capacity_rel);
        p.environment.ambient_c = rng.random_range(self.ambient_min_c..=self.ambient_max_c);
        p.sensor.noise_std_c = rng.random_range(self.noise_std_min_c..=self.noise_std_max_c);
        if let Some(effects) = &self.effects {
            effects.apply(&mut p, rng);
        }
        p
    }
}

/// Put the base plant's effects back, each parameter scaled by `1 ± rel`
/// (temperatures shifted by `± rel · 10 °C`), every draw made whatever is on.
fn jitter_base_effects<R: Rng>(
    base: &crate::plant::Effects,
    out: &mut crate::plant::Effects,
    rel: f64,
    rng: &mut R,
) {
    let rel = rel.clamp(0.0, 0.9);
    let mut scale = |v: f64| v * (1.0 + rng.random_range(-rel..=rel));
    let scaled: [f64; 9] = std::array::from_fn(|_| scale(1.0));
    let mut shift = |v: f64| v + rng.random_range(-rel..=rel) * 10.0;
    let shifts: [f64; 2] = std::array::from_fn(|_| shift(0.0));
    // The room's cycle is kept as identified, without a draw of its own (so that
    // training on plants without one stays exactly as it was).
    out.room_cycle = base.room_cycle.or(out.room_cycle);
    if let Some(e) = base.sensor_lag {
        out.sensor_lag = Some(SensorLag {
            tau_s: e.tau_s * scaled[0],
            ..e
        });
    }
    if let Some(e) = base.actuation_delay {
        out.actuation_delay = Some(ActuationDelay {
            delay_s: e.delay_s * scaled[1],
        });
    }
    if let Some(e) = base.latent_heat {
        out.latent_heat = Some(LatentHeat {
            enthalpy_j: e.enthalpy_j * scaled[2],
            heating_start_c: e.heating_start_c + shifts[0],
            heating_end_c: e.heating_end_c + shifts[0],
            cooling_start_c: e.cooling_start_c + shifts[1],
            cooling_end_c: e.cooling_end_c + shifts[1],
            kinetics_tau_s: e.kinetics_tau_s,
        });
    }
    if let Some(e) = base.enclosure_heating {
        out.enclosure_heating = Some(EnclosureHeating {
            heat_capacity_j_per_k: e.heat_capacity_j_per_k * scaled[3],
            conductance_w_per_k: e.conductance_w_per_k * scaled[4],
            conductance_fan_on_w_per_k: e.conductance_fan_on_w_per_k.map(|g| g * scaled[4]),
            wall_heat_capacity_j_per_k: e.wall_heat_capacity_j_per_k.map(|c| c * scaled[3]),
            wall_conductance_w_per_k: e.wall_conductance_w_per_k.map(|g| g * scaled[4]),
        });
    }
    if let Some(e) = base.fan_dynamics {
        out.fan_dynamics = Some(FanDynamics {
            tau_s: e.tau_s * scaled[5],
            coast_down_tau_s: e.coast_down_tau_s.map(|t| t * scaled[5]),
        });
    }
    if let Some(e) = base.ambient_drift {
        out.ambient_drift = Some(AmbientDrift {
            rate_c_per_h: e.rate_c_per_h * scaled[6],
        });
    }
    if let Some(e) = base.radiation {
        out.radiation = Some(Radiation {
            emissivity: (e.emissivity * scaled[7]).clamp(0.0, 1.0),
        });
    }
    if let Some(e) = base.power_dependence {
        out.power_dependence = Some(PowerDependence {
            resistance_temp_coeff_per_k: e.resistance_temp_coeff_per_k * scaled[8],
        });
    }
}

/// Episode set-up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    pub max_steps: usize,
    pub period_s: f64,
    pub setpoint_min_c: f64,
    pub setpoint_max_c: f64,
    /// Start temperatures are drawn from [ambient, this].
    pub start_max_c: f64,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            max_steps: 300,
            period_s: 0.5,
            setpoint_min_c: 35.0,
            setpoint_max_c: 70.0,
            start_max_c: 75.0,
        }
    }
}

/// The outcome of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub state: Vec<f32>,
    pub reward: f64,
    /// A true terminal state (goal reached in the paper's mode): no bootstrap.
    pub terminal: bool,
    /// The step limit: the episode stops but the state is not terminal.
    pub truncated: bool,
}

pub struct TrainingEnv {
    base: PlantParams,
    cfg: EnvConfig,
    reward: RewardConfig,
    features: FeatureBuilder,
    randomize: Option<Randomization>,
    rng: ChaCha8Rng,
    plant: Plant,
    observer: ObservationBuilder,
    setpoint_c: f64,
    previous: Option<Action>,
    steps: usize,
}

impl TrainingEnv {
    pub fn new(
        base: PlantParams,
        cfg: EnvConfig,
        reward: RewardConfig,
        observation: ObservationSpec,
        scaling: StateScaling,
        randomize: Option<Randomization>,
        seed: u64,
    ) -> TrainingEnv {
        let plant = Plant::new(base.clone(), seed);
        TrainingEnv {
            base,
            cfg,
            reward,
            features: observation.builder(scaling),
            randomize,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_E11F),
            plant,
            observer: ObservationBuilder::new(),
            setpoint_c: 50.0,
            previous: None,
            steps: 0,
        }
    }

    pub fn setpoint_c(&self) -> f64 {
        self.setpoint_c
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Start a new episode; returns the first state.
    pub fn reset(&mut self) -> Vec<f32> {
        let params = match &self.randomize {
            Some(r) => r.sample(&self.base, &mut self.rng),
            None => self.base.clone(),
        };
        let ambient = params.environment.ambient_c;
        let noise_seed = self.rng.random();
        self.plant = Plant::new(params, noise_seed);
        self.setpoint_c = self
            .rng
            .random_range(self.cfg.setpoint_min_c..=self.cfg.setpoint_max_c);
        let start = self
            .rng
            .random_range(ambient..=self.cfg.start_max_c.max(ambient));
        self.plant.set_temperature(start);
        self.observer.reset();
        self.features.reset();
        self.previous = None;
        self.steps = 0;
        self.observe()
    }

    fn observe(&mut self) -> Vec<f32> {
        let temp = self.plant.measure().temp_c;
        let obs = self
            .observer
            .observe(self.plant.t_s(), self.cfg.period_s, self.setpoint_c, temp);
        self.features.features(&obs)
    }

    /// Apply `action` for one control period.
    pub fn step(&mut self, action: Action) -> Step {
        self.plant.step(action.actuation(), self.cfg.period_s);
        self.observer.applied(action);
        let judged_c = match self.reward.temperature {
            RewardedTemperature::Spring => self.plant.true_temp_c(),
            RewardedTemperature::Reading => self.plant.sensed_temp_c(),
        };
        let r = self
            .reward
            .reward(judged_c, self.setpoint_c, action, self.previous);
        self.previous = Some(action);
        self.steps += 1;
        let terminal = r.in_goal && self.reward.goal_mode == GoalMode::Terminate;
        Step {
            state: self.observe(),
            reward: r.total,
            terminal,
            truncated: !terminal && self.steps >= self.cfg.max_steps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episodes_are_reproducible_and_varied() {
        let make = || {
            TrainingEnv::new(
                PlantParams::nominal(),
                EnvConfig::default(),
                RewardConfig::default(),
                ObservationSpec::history(),
                StateScaling::default(),
                Some(Randomization {
                    effects: Some(EffectRandomization::default()),
                    ..Randomization::default()
                }),
                11,
            )
        };
        let (mut a, mut b) = (make(), make());
        let mut setpoints = Vec::new();
        for _ in 0..5 {
            assert_eq!(a.reset(), b.reset());
            assert_eq!(a.plant().params(), b.plant().params());
            assert_eq!(a.setpoint_c(), b.setpoint_c());
            setpoints.push(a.setpoint_c());
            for k in 0..20 {
                let act = Action::from_index(k % 12).unwrap();
                assert_eq!(a.step(act), b.step(act));
            }
        }
        assert!(setpoints.windows(2).all(|w| w[0] != w[1]));
        assert!(setpoints.iter().all(|s| (35.0..=70.0).contains(s)));
    }

    #[test]
    fn effect_randomisation_draws_valid_varied_plants() {
        let r = EffectRandomization::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut seen = std::collections::BTreeMap::new();
        for _ in 0..200 {
            let mut p = PlantParams::nominal();
            r.apply(&mut p, &mut rng);
            p.validate().unwrap();
            for k in p.effects.active() {
                *seen.entry(k).or_insert(0) += 1;
            }
        }
        // Lag and delay nearly always; every other effect about half the time.
        for (k, n) in &seen {
            assert!(*n > 60, "{k} on in {n}/200 episodes");
        }
        assert_eq!(seen.len(), 8);
    }

    #[test]
    fn identified_effects_are_kept_and_jittered() {
        let mut base = PlantParams::nominal();
        base.effects.sensor_lag = Some(SensorLag::plain(3.0));
        let r = EffectRandomization {
            base_jitter_rel: Some(0.2),
            probability: 0.0,
            ..EffectRandomization::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let taus: Vec<f64> = (0..50)
            .map(|_| {
                let mut p = base.clone();
                r.apply(&mut p, &mut rng);
                assert!(p.effects.latent_heat.is_none(), "probability 0");
                p.effects.sensor_lag.map_or(f64::NAN, |l| l.tau_s)
            })
            .collect();
        assert!(taus.iter().all(|t| (2.4..=3.6).contains(t)), "{taus:?}");
        assert!(taus.iter().any(|t| (t - 3.0).abs() > 0.1));
        // An identified room cycle is kept as it is.
        base.effects
            .enable_default(crate::plant::EffectKind::RoomCycle);
        let mut p = base.clone();
        r.apply(&mut p, &mut rng);
        assert_eq!(p.effects.room_cycle, base.effects.room_cycle);
    }

    #[test]
    fn paper_mode_terminates_in_the_band_hold_mode_truncates() {
        let mut reward = RewardConfig {
            goal_mode: GoalMode::Terminate,
            ..RewardConfig::default()
        };
        let mut env = TrainingEnv::new(
            PlantParams::nominal(),
            EnvConfig::default(),
            reward,
            ObservationSpec::Paper,
            StateScaling::default(),
            None,
            1,
        );
        env.reset();
        env.plant.set_temperature(env.setpoint_c());
        let s = env.step(Action::OFF);
        assert!(s.terminal && !s.truncated);

        reward.goal_mode = GoalMode::Hold;
        let mut env = TrainingEnv::new(
            PlantParams::nominal(),
            EnvConfig::default(),
            reward,
            ObservationSpec::Paper,
            StateScaling::default(),
            None,
            1,
        );
        env.reset();
        let mut last = None;
        for _ in 0..300 {
            let s = env.step(Action::OFF);
            assert!(!s.terminal);
            last = Some(s);
        }
        assert!(last.unwrap().truncated);
    }
}
