//! Controllers: the policy that picks one of the 12 actions each control period.
//!
//! Every controller sees the same [`Observation`] — the paper's DQN state
//! `[e_t, ė_t]` with `e = T_setpoint − T_measured`, plus the raw values a
//! classical controller needs — and answers with an [`Action`]. Controllers
//! know nothing about safety: the supervisor in [`crate::safety`] overrides
//! them independently. Live switching is bumpless: the incoming controller is
//! told the action its predecessor last applied ([`Controller::take_over`]).
//!
//! - [`pid`]: PID with anti-windup and derivative on measurement, mapped onto
//!   the action grid by error diffusion; fan when well above the setpoint.
//! - [`bangbang`]: hysteresis on/off baseline.
//! - [`observer`]: an extended Kalman filter on the plant file's model (the
//!   spring behind a lagging sensor, commands in flight, unmodelled heat).
//! - [`mpc`]: model-predictive control over the 12 actions on that observer.
//! - [`trim`]: the integral trim of the setpoint around the MPC and the DQN.
//! - [`reference`]: the path from the reading to a new setpoint the DQN aims at.
//! - The DQN (ONNX through `ort`) implements the same trait.

pub mod bangbang;
pub mod mpc;
pub mod observer;
pub mod pid;
pub mod reference;
pub mod trim;

pub use bangbang::{BangBang, BangBangConfig};
pub use mpc::{Mpc, MpcConfig};
pub use observer::{ObserverConfig, PlantObserver};
pub use pid::{Pid, PidConfig};
pub use reference::Reference;
pub use trim::{SetpointTrim, TrimConfig};

use crate::actions::Action;
use serde::{Deserialize, Serialize};
use std::fmt;

/// What a controller sees at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Observation {
    /// Seconds since the engine started.
    pub t_s: f64,
    /// Seconds since the previous observation (the control period).
    pub dt_s: f64,
    pub setpoint_c: f64,
    pub temp_c: f64,
    /// `e_t = T_setpoint − T_measured`.
    pub error_c: f64,
    /// `ė_t`, computed as `−dT_measured/dt` (see [`ObservationBuilder`]).
    pub error_rate_c_per_s: f64,
    /// The action applied over the period that just ended, after the
    /// supervisor's say (`None` on the first tick of a regulation). Policies
    /// whose state carries the recent actions (what actuation delay and sensor
    /// lag hide from the reading) read it here.
    pub last_action: Option<Action>,
}

impl Observation {
    /// The DQN's raw state vector `[e_t, ė_t]` (scaling is the policy's business).
    pub fn dqn_state(&self) -> [f64; 2] {
        [self.error_c, self.error_rate_c_per_s]
    }
}

/// Turns successive (setpoint, measurement) pairs into observations.
///
/// `ė` is the finite difference of the *measurement*, `−(T_k − T_{k−1})/dt`,
/// which equals `(e_k − e_{k−1})/dt` whenever the setpoint is constant and
/// avoids a spurious spike of size `ΔT_sp/dt` when it steps (the same reason
/// PID takes its derivative on the measurement). It is 0 on the first tick.
/// Training, evaluation and the daemon all use this builder, so the DQN sees
/// the same state in the simulator and on hardware.
#[derive(Debug, Clone, Default)]
pub struct ObservationBuilder {
    previous_temp_c: Option<f64>,
    last_action: Option<Action>,
}

impl ObservationBuilder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Forget the previous measurement (after a fault or an idle period).
    pub fn reset(&mut self) {
        self.previous_temp_c = None;
        self.last_action = None;
    }

    /// Record the action actually applied for the coming period (after the
    /// supervisor), so the next observation carries it.
    pub fn applied(&mut self, action: Action) {
        self.last_action = Some(action);
    }

    pub fn observe(&mut self, t_s: f64, dt_s: f64, setpoint_c: f64, temp_c: f64) -> Observation {
        let rate = match self.previous_temp_c {
            Some(prev) if dt_s > 0.0 && prev.is_finite() && temp_c.is_finite() => {
                -(temp_c - prev) / dt_s
            }
            _ => 0.0,
        };
        self.previous_temp_c = Some(temp_c);
        Observation {
            t_s,
            dt_s,
            setpoint_c,
            temp_c,
            error_c: setpoint_c - temp_c,
            error_rate_c_per_s: rate,
            last_action: self.last_action,
        }
    }
}

/// The controllers smagrip ships.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    Dqn,
    Pid,
    #[value(name = "bangbang")]
    BangBang,
    /// Model-predictive control on the plant file's model.
    Mpc,
}

impl ControllerKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ControllerKind::Dqn => "dqn",
            ControllerKind::Pid => "pid",
            ControllerKind::BangBang => "bangbang",
            ControllerKind::Mpc => "mpc",
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Tuning of every controller, as one table in a config file.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSettings {
    pub pid: PidConfig,
    pub bangbang: BangBangConfig,
    pub mpc: MpcConfig,
    pub dqn: DqnConfig,
}

/// What smagrip puts around the DQN's network (`[dqn]` in the controller
/// config; the network itself has no tuning): the reference it aims at after
/// a setpoint change and the integral trim of the setpoint.
/// `reference_time_s = 0` and `integral_time_s = 0` run the network alone, as
/// the paper did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Time constant of the reference the network aims at, s: the target goes
    /// to the setpoint through two first-order lags of this time constant each
    /// (a critically damped path, about five time constants to the last 0.5 °C
    /// of a 15 °C step), starting at the reading when regulation starts and
    /// redirected from wherever it is when the setpoint changes. 0: the target
    /// steps with the setpoint.
    pub reference_time_s: f64,
    /// Integral trim of the target: time constant (0 turns it off).
    pub integral_time_s: f64,
    /// The trim integrates only while the reading is this close to the setpoint.
    pub integral_band_c: f64,
    /// The trim never moves the target further than this.
    pub integral_limit_c: f64,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            reference_time_s: 15.0,
            integral_time_s: TrimConfig::default().integral_time_s,
            integral_band_c: TrimConfig::default().integral_band_c,
            integral_limit_c: TrimConfig::default().integral_limit_c,
        }
    }
}

impl DqnConfig {
    /// Reject values outside their ranges, naming the field (`dqn.reference_time_s = …`).
    pub fn validate(&self) -> Result<(), String> {
        let v = self.reference_time_s;
        if !(v.is_finite() && (0.0..=600.0).contains(&v)) {
            return Err(format!("dqn.reference_time_s = {v} (allowed 0–600)"));
        }
        self.trim().validate("dqn")
    }

    /// The integral trim's part of this table.
    pub fn trim(&self) -> TrimConfig {
        TrimConfig {
            integral_time_s: self.integral_time_s,
            integral_band_c: self.integral_band_c,
            integral_limit_c: self.integral_limit_c,
        }
    }
}

impl ControllerSettings {
    /// Reject tuning outside its ranges, naming the field (`mpc.horizon_s = …`).
    pub fn validate(&self) -> Result<(), String> {
        self.mpc.validate()?;
        self.dqn.validate()
    }
}

/// Build a fresh classical controller; `None` for kinds that need a trained
/// model or a plant model (the DQN and the MPC, see [`crate::controllers`]).
pub fn build_baseline(
    kind: ControllerKind,
    settings: &ControllerSettings,
) -> Option<Box<dyn Controller>> {
    match kind {
        ControllerKind::Dqn | ControllerKind::Mpc => None,
        ControllerKind::Pid => Some(Box::new(Pid::new(settings.pid))),
        ControllerKind::BangBang => Some(Box::new(BangBang::new(settings.bangbang))),
    }
}

/// A temperature policy over the 12 actions.
pub trait Controller: Send {
    fn kind(&self) -> ControllerKind;

    /// Pick the action for the coming control period.
    fn decide(&mut self, obs: &Observation) -> Action;

    /// Forget all history (regulation starts afresh, e.g. after idle or a fault).
    fn reset(&mut self);

    /// Start controlling where another controller left off: it last applied
    /// `previous`. Controllers with internal state (PID's integrator) seed it
    /// so the first action continues the previous one instead of jumping.
    fn take_over(&mut self, obs: &Observation, previous: Action) {
        let _ = (obs, previous);
        self.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_rate_is_minus_the_measurement_slope_and_ignores_setpoint_steps() {
        let mut b = ObservationBuilder::new();
        let first = b.observe(0.0, 0.5, 40.0, 30.0);
        assert_eq!(first.error_c, 10.0);
        assert_eq!(first.error_rate_c_per_s, 0.0);
        let second = b.observe(0.5, 0.5, 40.0, 31.0);
        assert_eq!(second.error_rate_c_per_s, -2.0);
        // A setpoint step changes e but not ė.
        let third = b.observe(1.0, 0.5, 60.0, 31.0);
        assert_eq!(third.error_c, 29.0);
        assert_eq!(third.error_rate_c_per_s, 0.0);
        assert_eq!(third.dqn_state(), [29.0, 0.0]);
    }

    #[test]
    fn controller_kind_names_match_the_api() {
        for (k, s) in [
            (ControllerKind::Pid, "\"pid\""),
            (ControllerKind::BangBang, "\"bangbang\""),
            (ControllerKind::Mpc, "\"mpc\""),
        ] {
            assert_eq!(serde_json::to_string(&k).unwrap(), s);
            assert_eq!(serde_json::from_str::<ControllerKind>(s).unwrap(), k);
        }
    }
}
