//! The concealed-effect plant as a control-loop backend, so controllers can be
//! evaluated on it (`smagrip eval --synth-effects …`): the "real gripper" of the
//! close-the-loop experiment in `docs/sysid.md`.

use super::truth::{TruthPlant, TruthSpec};
use crate::actions::Actuation;
use crate::engine::backend::{Backend, BackendError, BackendKind, Sample, SimTruth};

pub struct TruthBackend {
    plant: TruthPlant,
    applied: Actuation,
}

impl TruthBackend {
    pub fn new(spec: TruthSpec, seed: u64) -> TruthBackend {
        TruthBackend {
            plant: TruthPlant::new(spec, seed),
            applied: Actuation {
                duty_pct: 0.0,
                fan: false,
            },
        }
    }
}

impl Backend for TruthBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::Sim
    }

    fn poll(&mut self, t_s: f64) -> Result<Option<Sample>, BackendError> {
        let dt = t_s - self.plant.t_s();
        if dt > 0.0 {
            self.plant.step(self.applied, dt);
        }
        let (adc_counts, temp_c) = self.plant.measure();
        Ok(Some(Sample {
            temp_c,
            adc_counts: Some(adc_counts),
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
