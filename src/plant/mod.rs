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
pub mod model;
pub mod params;
pub mod sensor;

pub use model::{HeatTerm, PlantInput, PlantState, ThermalModel};
pub use params::{PlantFileError, PlantParams};
pub use sensor::{Sensor, Thermistor};

use crate::actions::Actuation;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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
}

impl Plant {
    /// A plant at rest at ambient temperature.
    pub fn new(params: PlantParams, seed: u64) -> Plant {
        let sensor = Sensor::new(&params.sensor);
        let state = PlantState {
            spring_c: params.environment.ambient_c,
        };
        Plant {
            model: ThermalModel::new(params),
            sensor,
            state,
            t_s: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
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

    /// The spring's true temperature (not what the sensor reports).
    pub fn true_temp_c(&self) -> f64 {
        self.state.spring_c
    }

    pub fn ambient_c(&self) -> f64 {
        self.model.params().environment.ambient_c
    }

    /// Put the spring at a temperature (episode resets, test set-ups).
    pub fn set_temperature(&mut self, temp_c: f64) {
        self.state.spring_c = temp_c;
    }

    /// Advance the physics by `dt_s` under a constant actuation.
    pub fn step(&mut self, actuation: Actuation, dt_s: f64) {
        let u = PlantInput {
            actuation,
            ambient_c: self.ambient_c(),
        };
        self.state = self.model.step(self.state, &u, dt_s);
        self.t_s += dt_s;
    }

    /// Read the thermistor now (noise, then ADC quantisation).
    pub fn measure(&mut self) -> Reading {
        let (adc_counts, temp_c) = self.sensor.read(self.state.spring_c, &mut self.rng);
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
