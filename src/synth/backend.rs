//! The concealed-effect plant as a control-loop backend, so controllers can be
//! evaluated on it (`smagrip eval --synth-effects …`): the "real gripper" of the
//! close-the-loop experiment in `docs/sysid.md`. It is the simulator backend
//! over a [`TruthPlant`] instead of the shared model.

use super::truth::{TruthPlant, TruthSpec};
use crate::actions::Actuation;
use crate::engine::sim_backend::{SimBackend, SimulatedPlant};
use crate::plant::Reading;

/// The simulator backend driving a concealed-effect plant.
pub type TruthBackend = SimBackend<TruthPlant>;

/// A concealed-effect plant with a fresh noise seed, as a backend.
pub fn truth_backend(spec: TruthSpec, seed: u64) -> TruthBackend {
    SimBackend::from_plant(TruthPlant::new(spec, seed))
}

impl SimulatedPlant for TruthPlant {
    fn t_s(&self) -> f64 {
        TruthPlant::t_s(self)
    }
    fn step(&mut self, actuation: Actuation, dt_s: f64) {
        TruthPlant::step(self, actuation, dt_s);
    }
    fn measure(&mut self) -> Reading {
        let (adc_counts, temp_c) = TruthPlant::measure(self);
        Reading { adc_counts, temp_c }
    }
    fn true_temp_c(&self) -> f64 {
        TruthPlant::true_temp_c(self)
    }
    fn ambient_c(&self) -> f64 {
        TruthPlant::ambient_c(self)
    }
}
