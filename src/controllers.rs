//! Which controllers this process can build: the baselines always, the MPC
//! on the plant model it is given, the DQN when a model is loaded. The
//! engine, eval and the daemon ask this factory for fresh controllers by kind.

use crate::control::{Controller, ControllerKind, ControllerSettings, Mpc, build_baseline};
use crate::dqn::inference::{DqnModel, InferenceBackend, InferenceError, runtime_backend};
use crate::plant::PlantParams;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A controller that cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error("the DQN controller needs a model, and none is loaded")]
    NoModel,
    #[error("cannot start the DQN: {0}")]
    Inference(#[from] InferenceError),
}

/// Called with the duration of every DQN decision (on the loop thread: keep it cheap).
pub type DecisionObserver = Arc<dyn Fn(Duration) + Send + Sync>;

/// Settings for every kind, the plant model, and the DQN model if one is loaded.
#[derive(Clone)]
pub struct ControllerFactory {
    pub settings: ControllerSettings,
    pub dqn: Option<DqnModel>,
    /// The plant file the model-based controller predicts with (on the
    /// simulator: the simulated plant's; on hardware or an external plant:
    /// `--plant`, e.g. `sysid`'s improved plant).
    pub model_plant: PlantParams,
    /// Times DQN decisions (the inference-duration metric).
    pub dqn_observer: Option<DecisionObserver>,
}

/// A controller whose decisions are timed.
struct Timed {
    inner: Box<dyn Controller>,
    observer: DecisionObserver,
}

impl Controller for Timed {
    fn kind(&self) -> ControllerKind {
        self.inner.kind()
    }
    fn decide(&mut self, obs: &crate::control::Observation) -> crate::actions::Action {
        let started = Instant::now();
        let a = self.inner.decide(obs);
        (self.observer)(started.elapsed());
        a
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
    fn take_over(&mut self, obs: &crate::control::Observation, previous: crate::actions::Action) {
        self.inner.take_over(obs, previous)
    }
}

impl Default for ControllerFactory {
    fn default() -> Self {
        ControllerFactory::new(ControllerSettings::default(), None)
    }
}

impl ControllerFactory {
    pub fn new(settings: ControllerSettings, dqn: Option<DqnModel>) -> ControllerFactory {
        ControllerFactory {
            settings,
            dqn,
            model_plant: PlantParams::nominal(),
            dqn_observer: None,
        }
    }

    /// The plant file the MPC predicts with.
    pub fn with_model_plant(mut self, plant: PlantParams) -> ControllerFactory {
        self.model_plant = plant;
        self
    }

    pub fn build(&self, kind: ControllerKind) -> Result<Box<dyn Controller>, ControllerError> {
        if let Some(c) = build_baseline(kind, &self.settings) {
            return Ok(c);
        }
        if kind == ControllerKind::Mpc {
            return Ok(Box::new(Mpc::new(&self.model_plant, self.settings.mpc)));
        }
        let model = self.dqn.as_ref().ok_or(ControllerError::NoModel)?;
        let dqn: Box<dyn Controller> = Box::new(model.controller(self.settings.dqn)?);
        Ok(match &self.dqn_observer {
            Some(observer) => Box::new(Timed {
                inner: dqn,
                observer: observer.clone(),
            }),
            None => dqn,
        })
    }

    /// The inference backend behind the DQN, if it is available.
    pub fn inference_backend(&self) -> Option<InferenceBackend> {
        self.dqn.as_ref().and(runtime_backend())
    }
}
