//! DQN training (the paper's Section 2.3.4): replay buffer, target network,
//! ε-greedy with per-episode exponential decay, Huber TD loss, Adam.
//!
//! Deterministic for a seed: weights are initialised from ChaCha8, every
//! random draw (exploration, minibatches, episodes, sensor noise) comes from
//! seeded ChaCha8 streams, and candle's CPU kernels are deterministic for a
//! fixed thread count, so the same seed gives the same model bytes.
//!
//! Checkpoint selection: every `eval_every` episodes the greedy policy runs a
//! short steady-state protocol on the nominal plant and the best-scoring
//! weights are kept — the reward is a proxy, the product needs a low
//! steady-state error without overshoot.

use super::env::{EffectRandomization, EnvConfig, Randomization, TrainingEnv};
use super::network::{QNetwork, QWeights, greedy};
use super::observation::{FeatureBuilder, ObservationSpec};
use super::spec::{RewardConfig, StateScaling};
use crate::actions::{ACTION_COUNT, Action};
use crate::control::{Controller, ControllerKind, Observation};
use crate::eval::{Protocol, evaluate};
use crate::plant::PlantParams;
use candle_core::{D, DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Hyperparameters (docs/training.md says why each default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub episodes: usize,
    pub seed: u64,
    pub gamma: f64,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub replay_capacity: usize,
    /// Transitions collected before the first gradient step.
    pub warmup_steps: usize,
    /// Hard copy of the online network into the target network every this many steps.
    pub target_update_steps: usize,
    pub epsilon_start: f64,
    pub epsilon_min: f64,
    /// ε ← max(ε_min, ε·decay) after every episode.
    pub epsilon_decay: f64,
    pub huber_delta: f64,
    /// Episodes between checkpoint evaluations (0: keep the last weights).
    pub eval_every: usize,
    /// Overshoot the checkpoint score tolerates before it penalises (°C).
    pub checkpoint_overshoot_allowance_c: f64,
    /// Extra plants drawn from `randomize` (with a seed of their own, never a
    /// training episode's) that checkpoints are also scored on.
    pub checkpoint_plants: usize,
    /// Double DQN: the online network picks the next action, the target network values it.
    pub double_dqn: bool,
    /// n-step returns (1 = the paper's one-step TD target).
    pub n_step: usize,
    pub env: EnvConfig,
    pub reward: RewardConfig,
    /// What the network sees (docs/training.md); the paper's `[e, ė]` by default.
    pub observation: ObservationSpec,
    pub scaling: StateScaling,
    /// Domain randomisation; `None` trains on the base plant only.
    pub randomize: Option<Randomization>,
}

impl Default for TrainConfig {
    /// The shipped model's configuration: the history observation, Double
    /// DQN with 3-step returns, domain randomisation over the plant model's
    /// parameters *and* its effect terms, 1000 episodes of 300 s, the
    /// overshoot penalty from 0.5 °C and the goal band ±0.3 °C, checkpoints
    /// scored on three extra randomised plants with a 0.5 °C overshoot
    /// allowance (docs/training.md has the measurements behind each choice).
    fn default() -> Self {
        TrainConfig {
            episodes: 1000,
            double_dqn: true,
            n_step: 3,
            checkpoint_plants: 3,
            checkpoint_overshoot_allowance_c: 0.5,
            env: EnvConfig {
                max_steps: 600,
                ..EnvConfig::default()
            },
            reward: RewardConfig {
                overshoot_margin_c: 0.5,
                goal_band_c: 0.3,
                ..RewardConfig::default()
            },
            observation: ObservationSpec::history(),
            randomize: Some(Randomization {
                effects: Some(EffectRandomization::default()),
                ..Randomization::default()
            }),
            ..TrainConfig::paper()
        }
    }
}

impl TrainConfig {
    /// The paper's set-up (Section 2.3): `[e, ė]`, one-step DQN on the base
    /// plant, as the first shipped model (`models/dqn-paper.onnx`) was trained.
    pub fn paper() -> Self {
        TrainConfig {
            episodes: 500,
            seed: 1,
            gamma: 0.98,
            learning_rate: 5e-4,
            batch_size: 64,
            replay_capacity: 100_000,
            warmup_steps: 1_000,
            target_update_steps: 500,
            epsilon_start: 0.9,
            epsilon_min: 0.02,
            epsilon_decay: 0.99,
            huber_delta: 1.0,
            eval_every: 25,
            checkpoint_overshoot_allowance_c: 1.0,
            checkpoint_plants: 0,
            double_dqn: false,
            n_step: 1,
            env: EnvConfig::default(),
            reward: RewardConfig::default(),
            observation: ObservationSpec::Paper,
            scaling: StateScaling::default(),
            randomize: None,
        }
    }
}

/// A training configuration file that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    #[error("{0}")]
    Toml(#[from] toml::de::Error),
    #[error("cannot represent the base configuration as TOML: {0}")]
    Base(#[from] toml::ser::Error),
    #[error("{field}: {message}")]
    Invalid {
        field: &'static str,
        message: String,
    },
}

impl TrainConfig {
    /// `text` (TOML, `TrainConfig`'s fields) over `base`: every field the file
    /// leaves out keeps `base`'s value, inside nested tables too — a file with
    /// `[reward]` `fan_bonus = 0` changes that one constant, not the whole
    /// reward back to the paper's. `[observation]` names one observation kind
    /// with its own fields, so a file that has it replaces it whole.
    pub fn from_toml_over(base: &TrainConfig, text: &str) -> Result<TrainConfig, ConfigFileError> {
        let overrides: toml::Table = toml::from_str(text)?;
        let sets_randomize = overrides.contains_key("randomize");
        let mut merged = toml::Table::try_from(base)?;
        merge_tables(&mut merged, overrides, true);
        let mut cfg: TrainConfig = toml::Value::Table(merged).try_into()?;
        // TOML has no null: a base without randomisation serialises without the
        // table, which would deserialise as the shipped randomisation.
        if base.randomize.is_none() && !sets_randomize {
            cfg.randomize = None;
        }
        let per_pct = cfg.reward.duty_change_penalty_per_pct;
        if !(per_pct.is_finite() && per_pct <= 0.0) {
            return Err(ConfigFileError::Invalid {
                field: "reward.duty_change_penalty_per_pct",
                message: format!("a penalty is 0 or negative, got {per_pct}"),
            });
        }
        Ok(cfg)
    }
}

/// Merge `over` into `into`, tables field by field (`top`: this is the
/// configuration's top level, where `observation` is replaced whole).
fn merge_tables(into: &mut toml::Table, over: toml::Table, top: bool) {
    for (key, value) in over {
        match (into.get_mut(&key), value) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b))
                if !(top && key == "observation") =>
            {
                merge_tables(a, b, false)
            }
            (_, value) => {
                into.insert(key, value);
            }
        }
    }
}

/// One line of the training log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeLog {
    pub episode: usize,
    pub setpoint_c: f64,
    pub episode_return: f64,
    pub length: usize,
    /// Mean TD loss over the episode's gradient steps (NaN before warm-up ends).
    pub mean_loss: f64,
    pub epsilon: f64,
    /// |T_sp − T| at the end of the episode (true temperature).
    pub final_error_c: f64,
    /// Checkpoint score when evaluated this episode (lower is better).
    pub eval_score: Option<f64>,
}

/// Write the per-episode log as CSV (`NAME.training-log.csv`).
pub fn write_log(path: &std::path::Path, log: &[EpisodeLog]) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    for entry in log {
        w.serialize(entry)?;
    }
    w.flush()
}

/// What training produced.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    pub weights: QWeights,
    pub log: Vec<EpisodeLog>,
    pub gradient_steps: u64,
    pub env_steps: u64,
    /// Episode whose checkpoint was kept.
    pub best_episode: usize,
    pub best_score: f64,
}

/// A training run failed inside the tensor library.
#[derive(Debug, thiserror::Error)]
#[error("training failed: {0}")]
pub struct TrainError(#[from] candle_core::Error);

/// Transitions, stored flat (`dim` inputs per state).
struct Replay {
    dim: usize,
    states: Vec<f32>,
    actions: Vec<u32>,
    rewards: Vec<f32>,
    next_states: Vec<f32>,
    /// γ^(k−1) for a k-step transition, 0 when it ended in a terminal state
    /// (the TD target multiplies by γ once more).
    discount: Vec<f32>,
    capacity: usize,
    next: usize,
}

/// One (possibly n-step) transition.
struct Transition<'a> {
    state: &'a [f32],
    action: u32,
    reward: f32,
    next_state: &'a [f32],
    discount: f32,
}

impl Replay {
    fn new(capacity: usize, dim: usize) -> Replay {
        Replay {
            dim,
            states: Vec::with_capacity(capacity * dim),
            actions: Vec::with_capacity(capacity),
            rewards: Vec::with_capacity(capacity),
            next_states: Vec::with_capacity(capacity * dim),
            discount: Vec::with_capacity(capacity),
            capacity,
            next: 0,
        }
    }

    fn len(&self) -> usize {
        self.actions.len()
    }

    fn push(&mut self, t: Transition<'_>) {
        if self.actions.len() < self.capacity {
            self.states.extend_from_slice(t.state);
            self.actions.push(t.action);
            self.rewards.push(t.reward);
            self.next_states.extend_from_slice(t.next_state);
            self.discount.push(t.discount);
        } else {
            let i = self.next;
            let d = self.dim;
            self.states[i * d..(i + 1) * d].copy_from_slice(t.state);
            self.actions[i] = t.action;
            self.rewards[i] = t.reward;
            self.next_states[i * d..(i + 1) * d].copy_from_slice(t.next_state);
            self.discount[i] = t.discount;
        }
        self.next = (self.next + 1) % self.capacity;
    }
}

/// Folds one-step transitions into n-step ones within an episode.
struct NStep {
    n: usize,
    gamma: f64,
    /// (state, action, reward) of the last steps, oldest first.
    window: std::collections::VecDeque<(Vec<f32>, u32, f64)>,
}

impl NStep {
    fn new(n: usize, gamma: f64) -> NStep {
        NStep {
            n: n.max(1),
            gamma,
            window: std::collections::VecDeque::new(),
        }
    }

    /// Add a step; emit the transitions it completes into `replay`.
    fn push(
        &mut self,
        replay: &mut Replay,
        step: (Vec<f32>, u32, f64),
        next_state: &[f32],
        terminal: bool,
        episode_over: bool,
    ) {
        self.window.push_back(step);
        let mut emit = |w: &std::collections::VecDeque<(Vec<f32>, u32, f64)>, terminal: bool| {
            let (state, action, _) = &w[0];
            let (mut ret, mut g) = (0.0, 1.0);
            for (_, _, r) in w {
                ret += g * r;
                g *= self.gamma;
            }
            let k = w.len() as i32;
            let discount = if terminal {
                0.0
            } else {
                self.gamma.powi(k - 1)
            };
            replay.push(Transition {
                state,
                action: *action,
                reward: ret as f32,
                next_state,
                discount: discount as f32,
            });
        };
        if self.window.len() == self.n {
            emit(&self.window, terminal);
            self.window.pop_front();
        }
        if episode_over {
            while !self.window.is_empty() {
                emit(&self.window, terminal);
                self.window.pop_front();
            }
        }
    }
}

/// The training-side network as a controller (checkpoint evaluation, parity tests).
pub struct CandleController {
    net: QNetwork,
    features: FeatureBuilder,
    device: Device,
}

impl CandleController {
    pub fn new(
        weights: &QWeights,
        observation: ObservationSpec,
        scaling: StateScaling,
    ) -> Result<CandleController, TrainError> {
        let device = Device::Cpu;
        Ok(CandleController {
            net: QNetwork::frozen(weights, &device)?,
            features: observation.builder(scaling),
            device,
        })
    }

    pub fn q_values(&self, state: &[f32]) -> Result<[f32; ACTION_COUNT], TrainError> {
        Ok(self.net.q_values(state, &self.device)?)
    }
}

impl Controller for CandleController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Dqn
    }

    fn decide(&mut self, obs: &Observation) -> Action {
        let state = self.features.features(obs);
        match self.q_values(&state) {
            Ok(q) => Action::from_index(greedy(&q)).unwrap_or(Action::OFF),
            Err(e) => {
                tracing::error!("DQN forward failed, heater off: {e}");
                Action::OFF
            }
        }
    }

    fn reset(&mut self) {
        self.features.reset();
    }

    fn take_over(&mut self, _obs: &Observation, previous: Action) {
        self.features.seed(previous);
    }
}

/// Checkpoint score: mean steady-state error plus a heavy penalty for
/// overshoot beyond `cfg.checkpoint_overshoot_allowance_c` (the paper's 1 °C
/// margin by default) and for never settling, averaged over `plants`.
pub fn checkpoint_score(
    plants: &[PlantParams],
    weights: &QWeights,
    cfg: &TrainConfig,
) -> Result<f64, TrainError> {
    let mut total = 0.0;
    for plant in plants {
        total += plant_score(plant, weights, cfg)?;
    }
    Ok(total / plants.len().max(1) as f64)
}

fn plant_score(
    plant: &PlantParams,
    weights: &QWeights,
    cfg: &TrainConfig,
) -> Result<f64, TrainError> {
    let allowance_c = cfg.checkpoint_overshoot_allowance_c;
    let protocol = Protocol {
        settle_s: 150.0,
        window_s: 150.0,
        tracking_steps: vec![(0.0, 50.0)],
        tracking_duration_s: 0.5,
        ..Protocol::default()
    };
    let (report, _) = evaluate(plant, 7, &protocol, || {
        CandleController::new(weights, cfg.observation, cfg.scaling)
            .map(|c| Box::new(c) as Box<dyn Controller>)
    })?;
    Ok(report
        .setpoints
        .iter()
        .map(|m| {
            m.steady_state_error_c
                + 0.5 * m.mae_c
                + 2.0 * (m.overshoot_c - allowance_c).max(0.0)
                + if m.settling_time_s.is_none() {
                    1.0
                } else {
                    0.0
                }
        })
        .sum::<f64>()
        / report.setpoints.len() as f64)
}

/// Train a DQN on `plant`. `progress` is called after every episode.
pub fn train(
    plant: &PlantParams,
    cfg: &TrainConfig,
    mut progress: impl FnMut(&EpisodeLog),
) -> Result<TrainOutcome, TrainError> {
    let device = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let dim = cfg.observation.dim();
    let init = QWeights::seeded(cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15), dim);
    let online = QNetwork::trainable(&init, &device)?;
    let mut target = QNetwork::frozen(&init, &device)?;
    let mut opt = AdamW::new(
        online.vars(),
        ParamsAdamW {
            lr: cfg.learning_rate,
            weight_decay: 0.0,
            ..ParamsAdamW::default()
        },
    )?;
    let mut env = TrainingEnv::new(
        plant.clone(),
        cfg.env,
        cfg.reward,
        cfg.observation,
        cfg.scaling,
        cfg.randomize,
        cfg.seed.wrapping_add(1),
    );
    let validation = checkpoint_plants(plant, cfg);
    let mut replay = Replay::new(cfg.replay_capacity.max(cfg.batch_size), dim);
    let mut n_step = NStep::new(cfg.n_step, cfg.gamma);
    let mut epsilon = cfg.epsilon_start;
    let mut log = Vec::with_capacity(cfg.episodes);
    let (mut env_steps, mut grad_steps) = (0u64, 0u64);
    let mut best: Option<(f64, usize, QWeights)> = None;

    for episode in 0..cfg.episodes {
        let mut state = env.reset();
        let (mut ret, mut loss_sum, mut loss_n, mut length) = (0.0, 0.0, 0usize, 0usize);
        loop {
            let action = if rng.random::<f64>() < epsilon {
                rng.random_range(0..ACTION_COUNT)
            } else {
                greedy(&online.q_values(&state, &device)?)
            };
            let step = env.step(Action::from_index(action).unwrap_or(Action::OFF));
            n_step.push(
                &mut replay,
                (state, action as u32, step.reward),
                &step.state,
                step.terminal,
                step.terminal || step.truncated,
            );
            ret += step.reward;
            length += 1;
            env_steps += 1;
            state = step.state;

            if replay.len() >= cfg.warmup_steps.max(cfg.batch_size) {
                let loss =
                    gradient_step(&online, &target, &mut opt, &replay, cfg, &mut rng, &device)?;
                loss_sum += loss;
                loss_n += 1;
                grad_steps += 1;
                if grad_steps % cfg.target_update_steps.max(1) as u64 == 0 {
                    target = QNetwork::frozen(&online.weights()?, &device)?;
                }
            }
            if step.terminal || step.truncated {
                break;
            }
        }
        let eval_score = if cfg.eval_every > 0
            && ((episode + 1) % cfg.eval_every == 0 || episode + 1 == cfg.episodes)
        {
            let weights = online.weights()?;
            let score = checkpoint_score(&validation, &weights, cfg)?;
            if best.as_ref().is_none_or(|(s, _, _)| score < *s) {
                best = Some((score, episode, weights));
            }
            Some(score)
        } else {
            None
        };
        let entry = EpisodeLog {
            episode,
            setpoint_c: env.setpoint_c(),
            episode_return: ret,
            length,
            mean_loss: if loss_n > 0 {
                loss_sum / loss_n as f64
            } else {
                f64::NAN
            },
            epsilon,
            final_error_c: (env.setpoint_c() - env.plant().true_temp_c()).abs(),
            eval_score,
        };
        progress(&entry);
        log.push(entry);
        epsilon = (epsilon * cfg.epsilon_decay).max(cfg.epsilon_min);
    }
    let (best_score, best_episode, weights) = match best {
        Some(b) => b,
        None => (f64::NAN, cfg.episodes.saturating_sub(1), online.weights()?),
    };
    Ok(TrainOutcome {
        weights,
        log,
        gradient_steps: grad_steps,
        env_steps,
        best_episode,
        best_score,
    })
}

/// The plants checkpoints are scored on: the base plant, plus
/// `checkpoint_plants` drawn from the randomisation with a validation seed.
fn checkpoint_plants(plant: &PlantParams, cfg: &TrainConfig) -> Vec<PlantParams> {
    let mut plants = vec![plant.clone()];
    if let Some(r) = &cfg.randomize {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x0C4E_C7A0_1D00_0000);
        plants.extend((0..cfg.checkpoint_plants).map(|_| r.sample(plant, &mut rng)));
    }
    plants
}

fn gradient_step(
    online: &QNetwork,
    target: &QNetwork,
    opt: &mut AdamW,
    replay: &Replay,
    cfg: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<f64, candle_core::Error> {
    let b = cfg.batch_size;
    let d = replay.dim;
    let mut s = Vec::with_capacity(b * d);
    let mut s2 = Vec::with_capacity(b * d);
    let mut a = Vec::with_capacity(b);
    let mut r = Vec::with_capacity(b);
    let mut nd = Vec::with_capacity(b);
    for _ in 0..b {
        let i = rng.random_range(0..replay.len());
        s.extend_from_slice(&replay.states[i * d..(i + 1) * d]);
        s2.extend_from_slice(&replay.next_states[i * d..(i + 1) * d]);
        a.push(replay.actions[i]);
        r.push(replay.rewards[i]);
        nd.push(replay.discount[i]);
    }
    let s = Tensor::from_vec(s, (b, d), device)?;
    let s2 = Tensor::from_vec(s2, (b, d), device)?;
    let a = Tensor::from_vec(a, (b, 1), device)?;
    let r = Tensor::from_vec(r, b, device)?;
    let nd = Tensor::from_vec(nd, b, device)?;

    let next_value = if cfg.double_dqn {
        // The online network chooses, the target network evaluates (van Hasselt et al. 2016).
        let choice = online.forward(&s2)?.argmax_keepdim(D::Minus1)?;
        target
            .forward(&s2)?
            .gather(&choice, 1)?
            .squeeze(1)?
            .detach()
    } else {
        target.forward(&s2)?.max(D::Minus1)?.detach()
    };
    let td_target = (r + (next_value * nd)?.affine(cfg.gamma, 0.0)?)?;
    let q = online.forward(&s)?.gather(&a, 1)?.squeeze(1)?;
    let loss = candle_nn::loss::huber(&q, &td_target, cfg.huber_delta)?;
    opt.backward_step(&loss)?;
    loss.to_dtype(DType::F64)?.to_scalar::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_file_is_the_base_configuration() {
        for base in [TrainConfig::default(), TrainConfig::paper()] {
            assert_eq!(
                TrainConfig::from_toml_over(&base, "").expect("parses"),
                base
            );
        }
    }

    #[test]
    fn a_field_of_a_table_changes_only_that_field() {
        let base = TrainConfig::default();
        let cfg =
            TrainConfig::from_toml_over(&base, "[reward]\nfan_bonus = 0.0\n").expect("parses");
        assert_eq!(cfg.reward.fan_bonus, 0.0);
        // The shipped model's narrowed margins stay (the paper's would be 1.0 / 0.5).
        assert_eq!(
            cfg.reward.overshoot_margin_c,
            base.reward.overshoot_margin_c
        );
        assert_eq!(cfg.reward.goal_band_c, base.reward.goal_band_c);
        assert_eq!(
            TrainConfig {
                reward: base.reward,
                ..cfg.clone()
            },
            base
        );
        // The paper set-up keeps having no randomisation unless the file adds it.
        let paper =
            TrainConfig::from_toml_over(&TrainConfig::paper(), "episodes = 3\n").expect("parses");
        assert_eq!(paper.randomize, None);
        assert_eq!(paper.episodes, 3);
        let randomized =
            TrainConfig::from_toml_over(&TrainConfig::paper(), "[randomize]\nh_rel = 0.1\n")
                .expect("parses");
        assert_eq!(randomized.randomize.map(|r| r.h_rel), Some(0.1));
    }

    #[test]
    fn an_observation_table_replaces_the_observation() {
        let cfg = TrainConfig::from_toml_over(
            &TrainConfig::default(),
            "[observation]\nkind = \"paper\"\n",
        )
        .expect("parses");
        assert_eq!(cfg.observation, ObservationSpec::Paper);
    }

    #[test]
    fn an_unknown_field_is_refused_with_its_name() {
        let err =
            TrainConfig::from_toml_over(&TrainConfig::default(), "[reward]\nfan_bonsu = 0.0\n")
                .expect_err("unknown field");
        assert!(err.to_string().contains("fan_bonsu"), "{err}");
    }

    /// docs/training.md's ablation rows are reproduced from these files: each
    /// one loads, and the reward it trains on is the one its row names.
    #[test]
    fn the_ablation_files_load_with_the_rewards_their_rows_name() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/ablation");
        let load = |name: &str| {
            let text =
                std::fs::read_to_string(dir.join(format!("{name}.toml"))).expect("ablation file");
            TrainConfig::from_toml_over(&TrainConfig::default(), &text).expect(name)
        };
        let paper = RewardConfig::default();
        for name in [
            "h1",
            "h1-1-step",
            "h1-no-double",
            "h1-no-effects",
            "h1-paper-observation",
        ] {
            assert_eq!(load(name).reward, paper, "{name}: the paper's reward");
        }
        // h3 is the shipped configuration.
        assert_eq!(
            load("h3"),
            TrainConfig {
                seed: 1,
                ..TrainConfig::default()
            }
        );
        assert_eq!(
            load("h10").reward,
            RewardConfig {
                fan_bonus: 0.0,
                ..TrainConfig::default().reward
            }
        );
        assert_eq!(
            load("h11").reward,
            RewardConfig {
                overshoot_penalty: -200.0,
                ..TrainConfig::default().reward
            }
        );
        let positive = TrainConfig::from_toml_over(
            &TrainConfig::default(),
            "[reward]\nduty_change_penalty_per_pct = 0.5\n",
        )
        .expect_err("a reward for switching");
        assert!(
            positive
                .to_string()
                .contains("reward.duty_change_penalty_per_pct"),
            "{positive}"
        );
        for (name, per_pct) in [("h12", -0.05), ("h13", -0.1)] {
            assert_eq!(
                load(name).reward,
                RewardConfig {
                    duty_change_penalty_per_pct: per_pct,
                    ..TrainConfig::default().reward
                },
                "{name}"
            );
        }
        for entry in std::fs::read_dir(&dir).expect("models/ablation") {
            let path = entry.expect("entry").path();
            let name = path
                .file_stem()
                .and_then(|s| s.to_str())
                .expect("name")
                .to_owned();
            load(&name);
        }
    }
}
