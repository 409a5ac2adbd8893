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

use super::env::{EnvConfig, Randomization, TrainingEnv};
use super::network::{QNetwork, QWeights, greedy};
use super::spec::{RewardConfig, STATE_DIM, StateScaling};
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
    pub env: EnvConfig,
    pub reward: RewardConfig,
    pub scaling: StateScaling,
    /// Domain randomisation; `None` trains on the base plant only.
    pub randomize: Option<Randomization>,
}

impl Default for TrainConfig {
    fn default() -> Self {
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
            env: EnvConfig::default(),
            reward: RewardConfig::default(),
            scaling: StateScaling::default(),
            randomize: None,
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

struct Replay {
    states: Vec<[f32; STATE_DIM]>,
    actions: Vec<u32>,
    rewards: Vec<f32>,
    next_states: Vec<[f32; STATE_DIM]>,
    not_done: Vec<f32>,
    capacity: usize,
    next: usize,
}

impl Replay {
    fn new(capacity: usize) -> Replay {
        Replay {
            states: Vec::with_capacity(capacity),
            actions: Vec::with_capacity(capacity),
            rewards: Vec::with_capacity(capacity),
            next_states: Vec::with_capacity(capacity),
            not_done: Vec::with_capacity(capacity),
            capacity,
            next: 0,
        }
    }

    fn len(&self) -> usize {
        self.states.len()
    }

    fn push(&mut self, s: [f32; STATE_DIM], a: u32, r: f32, s2: [f32; STATE_DIM], terminal: bool) {
        let nd = if terminal { 0.0 } else { 1.0 };
        if self.states.len() < self.capacity {
            self.states.push(s);
            self.actions.push(a);
            self.rewards.push(r);
            self.next_states.push(s2);
            self.not_done.push(nd);
        } else {
            let i = self.next;
            self.states[i] = s;
            self.actions[i] = a;
            self.rewards[i] = r;
            self.next_states[i] = s2;
            self.not_done[i] = nd;
        }
        self.next = (self.next + 1) % self.capacity;
    }
}

/// The training-side network as a controller (checkpoint evaluation, parity tests).
pub struct CandleController {
    net: QNetwork,
    scaling: StateScaling,
    device: Device,
}

impl CandleController {
    pub fn new(weights: &QWeights, scaling: StateScaling) -> Result<CandleController, TrainError> {
        let device = Device::Cpu;
        Ok(CandleController {
            net: QNetwork::frozen(weights, &device)?,
            scaling,
            device,
        })
    }

    pub fn q_values(&self, state: [f32; STATE_DIM]) -> Result<[f32; ACTION_COUNT], TrainError> {
        Ok(self.net.q_values(state, &self.device)?)
    }
}

impl Controller for CandleController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Dqn
    }

    fn decide(&mut self, obs: &Observation) -> Action {
        let state = self.scaling.state(obs);
        match self.q_values(state) {
            Ok(q) => Action::from_index(greedy(&q)).unwrap_or(Action::OFF),
            Err(e) => {
                tracing::error!("DQN forward failed, heater off: {e}");
                Action::OFF
            }
        }
    }

    fn reset(&mut self) {}
}

/// Checkpoint score: mean steady-state error plus a heavy penalty for
/// overshoot beyond the paper's 1 °C margin and for never settling.
pub fn checkpoint_score(
    plant: &PlantParams,
    weights: &QWeights,
    scaling: StateScaling,
) -> Result<f64, TrainError> {
    let protocol = Protocol {
        settle_s: 150.0,
        window_s: 150.0,
        tracking_steps: vec![(0.0, 50.0)],
        tracking_duration_s: 0.5,
        ..Protocol::default()
    };
    let (report, _) = evaluate(plant, 7, &protocol, || {
        CandleController::new(weights, scaling).map(|c| Box::new(c) as Box<dyn Controller>)
    })?;
    Ok(report
        .setpoints
        .iter()
        .map(|m| {
            m.steady_state_error_c
                + 0.5 * m.mae_c
                + 2.0 * (m.overshoot_c - 1.0).max(0.0)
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
    let init = QWeights::seeded(cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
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
        cfg.scaling,
        cfg.randomize,
        cfg.seed.wrapping_add(1),
    );
    let mut replay = Replay::new(cfg.replay_capacity.max(cfg.batch_size));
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
                greedy(&online.q_values(state, &device)?)
            };
            let step = env.step(Action::from_index(action).unwrap_or(Action::OFF));
            replay.push(
                state,
                action as u32,
                step.reward as f32,
                step.state,
                step.terminal,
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
            let score = checkpoint_score(plant, &weights, cfg.scaling)?;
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
    let mut s = Vec::with_capacity(b * STATE_DIM);
    let mut s2 = Vec::with_capacity(b * STATE_DIM);
    let mut a = Vec::with_capacity(b);
    let mut r = Vec::with_capacity(b);
    let mut nd = Vec::with_capacity(b);
    for _ in 0..b {
        let i = rng.random_range(0..replay.len());
        s.extend_from_slice(&replay.states[i]);
        s2.extend_from_slice(&replay.next_states[i]);
        a.push(replay.actions[i]);
        r.push(replay.rewards[i]);
        nd.push(replay.not_done[i]);
    }
    let s = Tensor::from_vec(s, (b, STATE_DIM), device)?;
    let s2 = Tensor::from_vec(s2, (b, STATE_DIM), device)?;
    let a = Tensor::from_vec(a, (b, 1), device)?;
    let r = Tensor::from_vec(r, b, device)?;
    let nd = Tensor::from_vec(nd, b, device)?;

    let next_max = target.forward(&s2)?.max(D::Minus1)?.detach();
    let td_target = (r + (next_max * nd)?.affine(cfg.gamma, 0.0)?)?;
    let q = online.forward(&s)?.gather(&a, 1)?.squeeze(1)?;
    let loss = candle_nn::loss::huber(&q, &td_target, cfg.huber_delta)?;
    opt.backward_step(&loss)?;
    loss.to_dtype(DType::F64)?.to_scalar::<f64>()
}
