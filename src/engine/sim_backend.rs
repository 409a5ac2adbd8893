//! The simulated plant as a backend.
//!
//! The physics advances to whatever engine time the loop polls at, under the
//! actuation applied last (a zero-order hold, like the MCU's PWM). The same
//! backend therefore serves real time, accelerated time (`--speed`: the loop
//! ticks faster, the plant still advances one period per tick) and lockstep
//! (no sleeping at all), and a run is deterministic for a seed in each.

use super::backend::{Backend, BackendError, BackendKind, Sample, SimTruth};
use crate::actions::Actuation;
use crate::plant::{Plant, PlantParams};

pub struct SimBackend {
    plant: Plant,
    applied: Actuation,
}

impl SimBackend {
    pub fn new(params: PlantParams, seed: u64) -> SimBackend {
        SimBackend {
            plant: Plant::new(params, seed),
            applied: Actuation {
                duty_pct: 0.0,
                fan: false,
            },
        }
    }

    /// Start from an existing plant (e.g. one preset to a temperature).
    pub fn from_plant(plant: Plant) -> SimBackend {
        SimBackend {
            plant,
            applied: Actuation {
                duty_pct: 0.0,
                fan: false,
            },
        }
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }
}

impl Backend for SimBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::Sim
    }

    fn poll(&mut self, t_s: f64) -> Result<Option<Sample>, BackendError> {
        let dt = t_s - self.plant.t_s();
        if dt > 0.0 {
            self.plant.step(self.applied, dt);
        }
        let r = self.plant.measure();
        Ok(Some(Sample {
            temp_c: r.temp_c,
            adc_counts: Some(r.adc_counts),
            age_s: 0.0,
        }))
    }

    fn actuate(&mut self, actuation: Actuation) -> Result<(), BackendError> {
        self.applied = actuation;
        Ok(())
    }

    fn truth(&self) -> Option<SimTruth> {
        Some(SimTruth {
            true_temp_c: self.plant.true_temp_c(),
            ambient_c: self.plant.ambient_c(),
        })
    }
}
