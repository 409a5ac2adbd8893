//! The Deep Q-Network controller of the paper (Section 2.3): training in the
//! simulator, ONNX export, and inference through ONNX Runtime (`ort`).
//!
//! - [`spec`]: what the network is rewarded for — the state scaling,
//!   the reward constants, the action table — and the fingerprint of those
//!   definitions that every shipped model card carries;
//! - [`observation`]: what the network sees — the paper's `[e, ė]` or the
//!   history observation — and the one builder of its input;
//! - [`env`]: the training environment on the shared plant model;
//! - [`network`]: the n → 128 → 128 → 12 ReLU MLP in candle, seeded init;
//! - [`train`]: DQN with replay buffer, target network and ε-greedy (Double
//!   DQN and n-step returns as options);
//! - [`onnx`]: export to ONNX (`state` [batch, n] → `q_values` [batch, 12]);
//! - [`card`]: the model card written beside the model and embedded in it;
//! - [`inference`]: the ONNX Runtime session (real ORT or ort-tract) and the
//!   [`inference::DqnController`] that implements [`crate::control::Controller`].

pub mod card;
pub mod env;
pub mod inference;
pub mod network;
pub mod observation;
pub mod onnx;
pub mod spec;
pub mod train;
