//! The model card: what a trained model is, how it was made, how well it did.
//!
//! Written as JSON beside the model (`dqn.card.json`) and embedded in the ONNX
//! file's `metadata_props` (`smagrip.card`), so a model file on its own says
//! which state, reward and action definitions it expects.

use super::network::HIDDEN;
use super::observation::ObservationSpec;
use super::spec::{RewardConfig, StateScaling, definition_fingerprint};
use super::train::{TrainConfig, TrainOutcome};
use crate::actions::{ACTION_COUNT, Action};
use crate::eval::Summary;
use crate::plant::PlantParams;
use serde::{Deserialize, Serialize};

pub const CARD_FORMAT: &str = "smagrip-dqn-card/1";
/// Metadata key holding the whole card.
pub const CARD_KEY: &str = "smagrip.card";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionInfo {
    pub index: usize,
    pub duty_pct: f64,
    pub fan: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingFacts {
    pub episodes: usize,
    pub env_steps: u64,
    pub gradient_steps: u64,
    /// Episode whose checkpoint this model is.
    pub checkpoint_episode: usize,
    pub checkpoint_score: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalFacts {
    pub sse_below_50_c: f64,
    pub sse_50_to_70_c: f64,
    pub max_overshoot_c: f64,
    pub mean_switches_per_min: f64,
}

impl From<&Summary> for EvalFacts {
    fn from(s: &Summary) -> Self {
        EvalFacts {
            sse_below_50_c: s.sse_below_50_c,
            sse_50_to_70_c: s.sse_50_to_70_c,
            max_overshoot_c: s.max_overshoot_c,
            mean_switches_per_min: s.mean_switches_per_min,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    pub format: String,
    /// [`definition_fingerprint`] at training time; must equal the running code's.
    pub definition: String,
    pub architecture: String,
    pub input: String,
    pub output: String,
    pub actions: Vec<ActionInfo>,
    /// What the network sees; absent in cards written before variants existed (= the paper's).
    #[serde(default)]
    pub observation: ObservationSpec,
    pub state_scaling: StateScaling,
    pub reward: RewardConfig,
    pub hyperparameters: TrainConfig,
    pub plant: PlantParams,
    pub seed: u64,
    pub training: TrainingFacts,
    /// The evaluation protocol's summary on the training plant.
    pub eval_summary: EvalFacts,
}

impl ModelCard {
    pub fn new(
        cfg: &TrainConfig,
        plant: &PlantParams,
        outcome: &TrainOutcome,
        eval: &Summary,
    ) -> ModelCard {
        let dim = cfg.observation.dim();
        ModelCard {
            format: CARD_FORMAT.into(),
            definition: definition_fingerprint(&cfg.observation, &cfg.scaling, &cfg.reward),
            architecture: format!("MLP {dim} -> {HIDDEN} -> {HIDDEN} -> {ACTION_COUNT}, ReLU"),
            input: format!(
                "state: float32 [batch, {dim}] = observation `{}`: {}",
                cfg.observation.name(),
                cfg.observation.describe(&cfg.scaling)
            ),
            output: "q_values: float32 [batch, 12], one per action; greedy = argmax".into(),
            actions: Action::all()
                .map(|a| ActionInfo {
                    index: a.index(),
                    duty_pct: a.duty_pct(),
                    fan: a.is_fan(),
                })
                .collect(),
            observation: cfg.observation,
            state_scaling: cfg.scaling,
            reward: cfg.reward,
            hyperparameters: cfg.clone(),
            plant: plant.clone(),
            seed: cfg.seed,
            training: TrainingFacts {
                episodes: cfg.episodes,
                env_steps: outcome.env_steps,
                gradient_steps: outcome.gradient_steps,
                checkpoint_episode: outcome.best_episode,
                checkpoint_score: outcome.best_score,
            },
            eval_summary: EvalFacts::from(eval),
        }
    }

    /// `metadata_props` for the ONNX file.
    pub fn metadata(&self) -> Vec<(String, String)> {
        vec![
            (CARD_KEY.into(), json(self)),
            ("smagrip.definition".into(), self.definition.clone()),
            ("smagrip.seed".into(), self.seed.to_string()),
            ("smagrip.observation".into(), json(&self.observation)),
            ("smagrip.state_scaling".into(), json(&self.state_scaling)),
            ("smagrip.reward".into(), json(&self.reward)),
            (
                "smagrip.hyperparameters".into(),
                json(&self.hyperparameters),
            ),
            ("smagrip.plant".into(), self.plant.to_toml_string()),
            ("smagrip.eval_summary".into(), json(&self.eval_summary)),
        ]
    }

    /// Whether this build reads the card's observation, scaling, reward and
    /// actions as they were meant when the model was trained: the fingerprint
    /// this code derives from the card's own parameters is the recorded one.
    pub fn matches_current_definitions(&self) -> bool {
        self.definition
            == definition_fingerprint(&self.observation, &self.state_scaling, &self.reward)
    }
}

/// Compact JSON of plain data (serialising these structs cannot fail).
fn json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}
