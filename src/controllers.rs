//! Which controllers this process can build: the baselines always, the DQN
//! when a model is loaded. The engine, eval and the daemon ask this factory
//! for fresh controllers by kind.

use crate::control::{Controller, ControllerKind, ControllerSettings, build_baseline};
use crate::dqn::inference::{DqnModel, InferenceBackend, InferenceError, runtime_backend};

/// A controller that cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error("the DQN controller needs a model, and none is loaded")]
    NoModel,
    #[error("cannot start the DQN: {0}")]
    Inference(#[from] InferenceError),
}

/// Settings for every kind, plus the DQN model if one is loaded.
#[derive(Debug, Clone, Default)]
pub struct ControllerFactory {
    pub settings: ControllerSettings,
    pub dqn: Option<DqnModel>,
}

impl ControllerFactory {
    pub fn new(settings: ControllerSettings, dqn: Option<DqnModel>) -> ControllerFactory {
        ControllerFactory { settings, dqn }
    }

    pub fn build(&self, kind: ControllerKind) -> Result<Box<dyn Controller>, ControllerError> {
        if let Some(c) = build_baseline(kind, &self.settings) {
            return Ok(c);
        }
        let model = self.dqn.as_ref().ok_or(ControllerError::NoModel)?;
        Ok(Box::new(model.controller()?))
    }

    /// The inference backend behind the DQN, if it is available.
    pub fn inference_backend(&self) -> Option<InferenceBackend> {
        self.dqn.as_ref().and(runtime_backend())
    }
}
