//! The simulated plant as a backend.
//!
//! The physics advances to whatever engine time the loop polls at, under the
//! actuation applied last (a zero-order hold, like the MCU's PWM). The same
//! backend therefore serves real time, accelerated time (`--speed`: the loop
//! ticks faster, the plant still advances one period per tick) and lockstep
//! (no sleeping at all), and a run is deterministic for a seed in each.

use super::backend::{Backend, BackendError, BackendKind, Sample, SimTruth};
use crate::actions::Actuation;
use crate::plant::{Plant, PlantParams, Reading};

/// What the backend needs of a simulated plant: the shared [`Plant`], or the
/// concealed-effect plant of [`crate::synth`] that stands in for a real gripper.
pub trait SimulatedPlant: Send {
    /// Simulated seconds since the start.
    fn t_s(&self) -> f64;
    /// Command an actuation now and advance by `dt_s`.
    fn step(&mut self, actuation: Actuation, dt_s: f64);
    /// Read the sensor now.
    fn measure(&mut self) -> Reading;
    fn true_temp_c(&self) -> f64;
    fn ambient_c(&self) -> f64;
}

impl SimulatedPlant for Plant {
    fn t_s(&self) -> f64 {
        Plant::t_s(self)
    }
    fn step(&mut self, actuation: Actuation, dt_s: f64) {
        Plant::step(self, actuation, dt_s);
    }
    fn measure(&mut self) -> Reading {
        Plant::measure(self)
    }
    fn true_temp_c(&self) -> f64 {
        Plant::true_temp_c(self)
    }
    fn ambient_c(&self) -> f64 {
        Plant::ambient_c(self)
    }
}

/// A simulated reading as the loop's sample: taken just now, no device to report an actuation.
fn fresh(r: Reading) -> Sample {
    Sample {
        temp_c: r.temp_c,
        adc_counts: Some(r.adc_counts),
        age_s: 0.0,
        applied: None,
    }
}

pub struct SimBackend<P: SimulatedPlant = Plant> {
    plant: P,
    applied: Actuation,
}

impl SimBackend<Plant> {
    pub fn new(params: PlantParams, seed: u64) -> SimBackend {
        SimBackend::from_plant(Plant::new(params, seed))
    }
}

impl<P: SimulatedPlant> SimBackend<P> {
    /// Start from an existing plant (e.g. one preset to a temperature).
    pub fn from_plant(plant: P) -> SimBackend<P> {
        SimBackend {
            plant,
            applied: Actuation {
                duty_pct: 0.0,
                fan: false,
            },
        }
    }

    pub fn plant(&self) -> &P {
        &self.plant
    }
}

impl<P: SimulatedPlant> Backend for SimBackend<P> {
    fn kind(&self) -> BackendKind {
        BackendKind::Sim
    }

    fn poll(&mut self, t_s: f64) -> Result<Option<Sample>, BackendError> {
        let dt = t_s - self.plant.t_s();
        if dt > 0.0 {
            self.plant.step(self.applied, dt);
        }
        Ok(Some(fresh(self.plant.measure())))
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

/// The simulated springs of a gripper, stepped together (with the coupling
/// between neighbouring chambers their plant files ask for).
struct SimSet {
    plants: crate::plant::CoupledPlants,
    applied: Vec<Actuation>,
}

/// One spring of a simulated gripper: a backend channel onto the shared set.
/// The first channel polled at a new engine time advances every spring to it
/// under the actuations applied last; the lock is only ever taken on the
/// control thread, one channel after the other, so it is never contended.
pub struct SimChannel {
    set: std::sync::Arc<std::sync::Mutex<SimSet>>,
    index: usize,
}

impl SimChannel {
    /// A channel per plant, in chamber order.
    pub fn set(plants: Vec<Plant>) -> Vec<SimChannel> {
        let n = plants.len();
        let set = std::sync::Arc::new(std::sync::Mutex::new(SimSet {
            plants: crate::plant::CoupledPlants::new(plants),
            applied: vec![
                Actuation {
                    duty_pct: 0.0,
                    fan: false,
                };
                n
            ],
        }));
        (0..n)
            .map(|index| SimChannel {
                set: set.clone(),
                index,
            })
            .collect()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, SimSet> {
        self.set.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl Backend for SimChannel {
    fn kind(&self) -> BackendKind {
        BackendKind::Sim
    }

    fn poll(&mut self, t_s: f64) -> Result<Option<Sample>, BackendError> {
        let mut set = self.lock();
        let dt = t_s - set.plants.t_s();
        if dt > 0.0 {
            let applied = set.applied.clone();
            set.plants.step(&applied, dt);
        }
        let index = self.index;
        let r = set
            .plants
            .plant_mut(index)
            .map(Plant::measure)
            .ok_or_else(|| BackendError::Unsupported(format!("no simulated spring {index}")))?;
        Ok(Some(fresh(r)))
    }

    fn actuate(&mut self, actuation: Actuation) -> Result<(), BackendError> {
        let index = self.index;
        if let Some(a) = self.lock().applied.get_mut(index) {
            *a = actuation;
        }
        Ok(())
    }

    fn truth(&self) -> Option<SimTruth> {
        let set = self.lock();
        let p = set.plants.plants().get(self.index)?;
        Some(SimTruth {
            true_temp_c: p.true_temp_c(),
            ambient_c: p.ambient_c(),
        })
    }
}
