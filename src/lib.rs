//! # smagrip
//!
//! Holds the two-way NiTi springs of a tendon-driven gripper at a commanded
//! temperature — with the Deep Q-Network of Dang et al. (2026), or PID and
//! bang-bang baselines — on a simulated plant or the real MCU.
//!
//! ## Layout
//!
//! | module | job |
//! |---|---|
//! | [`actions`] | the paper's 12 discrete actions and the physical actuation behind them |
//! | [`plant`] | the one physics model: heat balance of composable terms, RK4, sensor, Eq. 3 calibration |
//! | [`control`] | the controller trait, the observation, PID, bang-bang, the model observer, the MPC and the setpoint trim |
//! | [`controllers`] | the factory that builds any controller kind (baselines, MPC on a plant file, DQN when a model is loaded) |
//! | [`dqn`] | the paper's DQN and its extended observation: training in the simulator, ONNX export, inference through `ort` |
//! | [`safety`] | the supervisor: limits, sensor faults, heater runaway, stale data, safe state |
//! | [`experiment`] | identification experiments: schedules of setpoints and open-loop holds that `excite` writes and the loop plays |
//! | [`engine`] | the control loop: backends (simulator, MCU, external process), one synchronous tick, the async task and its channels |
//! | [`recording`] | the canonical CSV every run writes and every tool reads |
//! | [`eval`] | the paper's evaluation protocol and metrics |
//! | [`synth`] | recordings from a plant with concealed physics of its own laws (the mismatch tool's proof) |
//! | [`sysid`] | the mismatch tool: calibrate, locate residuals by regime, name and fit missing physics, report |
//! | [`adapt`] | the whole loop for one gripper: sysid → improved plant → DQN trained on it → comparison, the better DQN kept, report |
//!
//! The dependency direction is strictly downward in that table: `engine`
//! knows controllers and backends only through their traits, and nothing
//! below `engine` knows about tokio.

pub mod actions;
pub mod adapt;
pub mod control;
pub mod controllers;
pub mod dqn;
pub mod engine;
pub mod eval;
pub mod experiment;
pub mod grasp;
pub mod mcu;
pub mod plant;
pub mod plot;
pub mod recording;
pub mod safety;
pub mod server;
pub mod synth;
pub mod sysid;
