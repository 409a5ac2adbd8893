//! The simulated plant: one NiTi spring, its heater, its fans and its thermistor.
//!
//! This is the single source of truth for the physics. The simulator backend,
//! the evaluation protocol, DQN training, the MCU emulator and the mismatch
//! tool all build a [`Plant`] (or a [`ThermalModel`]) from the same
//! [`PlantParams`], so a calibrated or improved plant file changes all of them
//! at once.
//!
//! - [`params`]: the plant file (TOML), physical names, SI units, validation.
//! - [`model`]: the heat balance as a sum of physics terms, and the RK4 integrator.
//! - [`effects`]: the optional physics (sensor lag, latent heat, enclosure …) the mismatch tool fits.
//! - [`sensor`]: thermistor, divider and ADC quantisation, plus white noise.
//! - [`calibrate`]: the paper's Eq. 3, `h = P_in / (A·(T_steady − T_amb))`, as code.
//!
//! ```
//! use smagrip::actions::Action;
//! use smagrip::plant::{Plant, PlantParams};
//!
//! let mut plant = Plant::new(PlantParams::nominal(), 42);
//! for _ in 0..60 {
//!     plant.step(Action::FULL_HEAT.actuation(), 0.5); // 30 s at 100 % duty
//! }
//! let reading = plant.measure();
//! assert!(reading.temp_c > 70.0);
//! ```

pub mod calibrate;
pub mod coupled;
pub mod effects;
pub mod model;
pub mod params;
pub mod sensor;

pub use coupled::CoupledPlants;
pub use effects::{EffectKind, Effects};
pub use model::{HeatFlows, PlantInput, PlantState, ThermalModel};
pub use params::{CouplingParams, PlantFileError, PlantParams};
pub use sensor::{Sensor, Thermistor};

use crate::actions::Actuation;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// One sensor reading: the raw ADC value and the temperature it converts to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub adc_counts: u32,
    pub temp_c: f64,
}

/// A running simulation of the plant: state, clock and a seeded sensor.
///
/// Deterministic: the same parameters, seed and actuation sequence give the
/// same readings on every machine (ChaCha8 noise, fixed-step RK4).
#[derive(Debug, Clone)]
pub struct Plant {
    model: ThermalModel,
    sensor: Sensor,
    state: PlantState,
    t_s: f64,
    rng: ChaCha8Rng,
    /// Commands not yet acting (`actuation_delay`): (time it acts from, actuation).
    pending: VecDeque<(f64, Actuation)>,
    /// The actuation acting on the plant now.
    acting: Actuation,
    /// Heat no term models (W): zero in simulation, an observer's disturbance estimate.
    unmodelled_w: f64,
    /// Heat from neighbouring springs' chambers (W), set by [`CoupledPlants`] each step.
    coupled_w: f64,
    /// The room's error no term models (°C): zero in simulation, an observer's estimate.
    room_offset_c: f64,
}

const IDLE: Actuation = Actuation {
    duty_pct: 0.0,
    fan: false,
};

impl Plant {
    /// A plant at rest at ambient temperature.
    pub fn new(params: PlantParams, seed: u64) -> Plant {
        let sensor = Sensor::new(&params.sensor);
        let ambient_c = params.environment.ambient_c;
        let state = PlantState::at_rest(ambient_c, ambient_c, &params.effects);
        Plant {
            model: ThermalModel::new(params),
            sensor,
            state,
            t_s: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            pending: VecDeque::new(),
            acting: IDLE,
            unmodelled_w: 0.0,
            coupled_w: 0.0,
            room_offset_c: 0.0,
        }
    }

    pub fn params(&self) -> &PlantParams {
        self.model.params()
    }

    pub fn model(&self) -> &ThermalModel {
        &self.model
    }

    /// Simulated seconds since the start.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    pub fn state(&self) -> PlantState {
        self.state
    }

    /// Replace the continuous state (a state observer's correction); commands
    /// still in flight through an actuation delay are kept.
    pub fn set_state(&mut self, state: PlantState) {
        self.state = state;
    }

    /// Add a constant heat flow into the spring that no term models (W).
    pub fn set_unmodelled_heat_w(&mut self, watts: f64) {
        self.unmodelled_w = watts;
    }

    /// The heat flow set by [`Plant::set_unmodelled_heat_w`] (W).
    pub fn unmodelled_heat_w(&self) -> f64 {
        self.unmodelled_w
    }

    /// A room this much warmer than the plant file's and its effects say (°C).
    pub fn set_room_offset_c(&mut self, offset_c: f64) {
        self.room_offset_c = offset_c;
    }

    /// The offset set by [`Plant::set_room_offset_c`] (°C).
    pub fn room_offset_c(&self) -> f64 {
        self.room_offset_c
    }

    /// Heat flowing in from neighbouring chambers over the next steps (W).
    pub fn set_coupled_heat_w(&mut self, watts: f64) {
        self.coupled_w = watts;
    }

    /// The command acting on the plant now (after any actuation delay).
    pub fn acting(&self) -> Actuation {
        self.acting
    }

    /// The spring's true temperature (not what the sensor reports).
    pub fn true_temp_c(&self) -> f64 {
        self.state.spring_c
    }

    /// The temperature of the thermistor element before noise and quantisation.
    pub fn sensed_temp_c(&self) -> f64 {
        self.model.sensed_c(&self.state)
    }

    /// Room temperature now (the plant file's, plus any drift and HVAC cycle).
    pub fn ambient_c(&self) -> f64 {
        self.ambient_at(self.t_s)
    }

    fn ambient_at(&self, t_s: f64) -> f64 {
        let p = self.model.params();
        let drift = p
            .effects
            .ambient_drift
            .map_or(0.0, |d| d.rate_c_per_h * t_s / 3600.0);
        let cycle = p.effects.room_cycle.map_or(0.0, |c| c.offset_c(t_s));
        p.environment.ambient_c + drift + cycle + self.room_offset_c
    }

    /// Put the spring (and its sensor) at a temperature, the chamber air at
    /// the room's (episode resets, test set-ups, the first sample of a
    /// replayed recording).
    pub fn set_temperature(&mut self, temp_c: f64) {
        let fan_speed = self.state.fan_speed;
        let ambient_c = self.ambient_c();
        self.state = PlantState::at_rest(temp_c, ambient_c, &self.model.params().effects);
        self.state.fan_speed = fan_speed;
    }

    /// Command `actuation` now and advance the physics by `dt_s`. With an
    /// actuation delay the command acts `delay_s` later; the step is then
    /// integrated piecewise between the moments the acting command changes.
    pub fn step(&mut self, actuation: Actuation, dt_s: f64) {
        let delay_s = self
            .model
            .params()
            .effects
            .actuation_delay
            .map_or(0.0, |d| d.delay_s);
        if delay_s <= 0.0 {
            self.acting = actuation;
            self.advance(dt_s);
            return;
        }
        self.pending.push_back((self.t_s + delay_s, actuation));
        let end_s = self.t_s + dt_s;
        while let Some(&(from_s, next)) = self.pending.front() {
            if from_s > end_s {
                break;
            }
            self.advance(from_s - self.t_s);
            self.acting = next;
            self.pending.pop_front();
        }
        self.advance(end_s - self.t_s);
    }

    fn advance(&mut self, dt_s: f64) {
        if dt_s <= 0.0 {
            return;
        }
        // Drift is minutes-to-hours slow: the mid-step value is exact enough.
        let u = PlantInput {
            actuation: self.acting,
            ambient_c: self.ambient_at(self.t_s + dt_s / 2.0),
            unmodelled_w: self.unmodelled_w + self.coupled_w,
        };
        self.state = self.model.step(self.state, &u, dt_s);
        self.t_s += dt_s;
    }

    /// Read the thermistor now (noise, then ADC quantisation).
    pub fn measure(&mut self) -> Reading {
        let (adc_counts, temp_c) = self.sensor.read(self.sensed_temp_c(), &mut self.rng);
        Reading { adc_counts, temp_c }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_readings_different_seed_different_noise() {
        let run = |seed| {
            let mut p = Plant::new(PlantParams::nominal(), seed);
            (0..50)
                .map(|_| {
                    p.step(
                        Actuation {
                            duty_pct: 50.0,
                            fan: false,
                        },
                        0.5,
                    );
                    p.measure().temp_c
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    fn heat(p: &mut Plant, seconds: usize) -> Vec<(f64, f64)> {
        (0..seconds * 2)
            .map(|_| {
                p.step(
                    Actuation {
                        duty_pct: 80.0,
                        fan: false,
                    },
                    0.5,
                );
                (p.true_temp_c(), p.sensed_temp_c())
            })
            .collect()
    }

    #[test]
    fn sensor_lag_makes_the_reading_trail_the_spring() {
        let mut params = PlantParams::nominal();
        params.effects.sensor_lag = Some(effects::SensorLag::plain(3.0));
        let mut p = Plant::new(params, 0);
        let trace = heat(&mut p, 20);
        let (truth, sensed) = trace[19];
        // While heating at ~1.5 °C/s the reading trails by ≈ rate · τ.
        assert!(truth - sensed > 2.0, "{truth} vs {sensed}");
    }

    /// The fan blowing over the bead pulls it towards the air: with the fan on
    /// it settles at `(T + a·T_air) / (1 + a)`; with it off it reads the spring.
    #[test]
    fn a_fan_over_the_bead_makes_it_read_a_hot_spring_low() {
        let hold = |fan: bool| {
            let mut params = PlantParams::nominal();
            params.effects.sensor_lag = Some(effects::SensorLag {
                air_coupling_fan_on_ratio: Some(0.05),
                ..effects::SensorLag::plain(2.0)
            });
            let ambient = params.environment.ambient_c;
            let mut p = Plant::new(params, 0);
            let duty_pct = if fan { 100.0 } else { 30.0 };
            for _ in 0..2400 {
                p.step(Actuation { duty_pct, fan }, 0.5);
            }
            (p.true_temp_c(), p.sensed_temp_c(), ambient)
        };
        for (fan, a) in [(false, 0.0), (true, 0.05)] {
            let (spring, sensed, air) = hold(fan);
            assert!(spring > air + 10.0, "fan {fan}: {spring} °C");
            let expected = (spring + a * air) / (1.0 + a);
            assert!(
                (sensed - expected).abs() < 1e-6,
                "fan {fan}: {sensed} vs {expected}"
            );
        }
    }

    #[test]
    fn actuation_delay_postpones_the_response_by_the_delay() {
        let mut params = PlantParams::nominal();
        params.effects.actuation_delay = Some(effects::ActuationDelay { delay_s: 1.25 });
        let mut p = Plant::new(params, 0);
        let trace = heat(&mut p, 3);
        let ambient = p.params().environment.ambient_c;
        assert!(
            (trace[1].0 - ambient).abs() < 1e-12,
            "no heat before 1.25 s"
        );
        assert!(trace[2].0 > ambient + 0.1, "heating from 1.25 s on");
    }

    #[test]
    fn latent_heat_slows_heating_through_its_window_only() {
        let mut params = PlantParams::nominal();
        let plain = heat(&mut Plant::new(params.clone(), 0), 60);
        params.effects.enable_default(EffectKind::LatentHeat);
        let latent = heat(&mut Plant::new(params, 0), 60);
        let at = |trace: &[(f64, f64)], temp: f64| trace.iter().position(|s| s.0 >= temp);
        // Same time to 40 °C (below the 45–60 °C window), later to 65 °C (above it).
        assert_eq!(at(&plain, 40.0), at(&latent, 40.0));
        assert!(at(&latent, 65.0) > at(&plain, 65.0).map(|i| i + 4));
    }

    #[test]
    fn a_plant_file_with_effects_round_trips() {
        let mut params = PlantParams::nominal();
        for k in EffectKind::ALL {
            params.effects.enable_default(k);
        }
        let back = PlantParams::from_toml_str(&params.to_toml_string(), "effects.toml").unwrap();
        assert_eq!(back, params);
        // Every effect on at once still integrates to something finite and physical.
        let trace = heat(&mut Plant::new(back, 0), 120);
        assert!(trace.iter().all(|(t, s)| t.is_finite() && s.is_finite()));
        assert!(trace[239].0 > 40.0 && trace[239].0 < 150.0);
    }

    #[test]
    fn starts_at_ambient_and_heats_under_power() {
        let mut p = Plant::new(PlantParams::nominal(), 0);
        assert_eq!(p.true_temp_c(), p.ambient_c());
        p.step(
            Actuation {
                duty_pct: 100.0,
                fan: false,
            },
            10.0,
        );
        assert!(p.true_temp_c() > p.ambient_c() + 15.0);
        assert!((p.t_s() - 10.0).abs() < 1e-12);
    }
}
