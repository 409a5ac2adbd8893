//! Integral trim of the setpoint: the slow outer loop that removes what a
//! controller without an integrator leaves as a steady-state offset.
//!
//! A policy that chooses among 12 fixed actions holds a setpoint through a
//! limit cycle, and the cycle's mean sits where the policy's switching
//! boundaries put it — offset from the setpoint by model error, a thermistor
//! that reads below the spring, or the grid level the holding duty falls
//! between. The trim integrates the remaining error while the reading is
//! close to the setpoint and moves the target the policy aims at by that
//! much, within a limit: a classical integral action around the policy,
//! which the policy itself does not need to know about. It starts afresh at
//! every setpoint change and integrates only near the setpoint, so it does
//! not act on most of a step's approach; at steady state the limit cycle's
//! mean moves onto the setpoint, and its peaks with it. The MPC aims its plans
//! at the trimmed target; the DQN controller hands its network the error
//! against it plus its reference path ([`super::reference`]). Behind that
//! path the reading spends the last tens of seconds of an approach inside the
//! band but below the setpoint, and the trim learns a positive offset there
//! that it unlearns at steady state; the DQN's figures are measured with it,
//! and holding the trim until the path has arrived was tried and not kept
//! (docs/results.md).

use serde::{Deserialize, Serialize};

/// The integral trim of the setpoint: three keys of `[dqn]` and of `[mpc]` in
/// the controller config (`integral_time_s = 0` turns it off).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrimConfig {
    /// Integral trim of the target: time constant (0 turns it off).
    pub integral_time_s: f64,
    /// The trim integrates only while the reading is this close to the setpoint.
    pub integral_band_c: f64,
    /// The trim never moves the target further than this.
    pub integral_limit_c: f64,
}

impl Default for TrimConfig {
    fn default() -> Self {
        TrimConfig {
            integral_time_s: 60.0,
            integral_band_c: 0.5,
            integral_limit_c: 0.5,
        }
    }
}

impl TrimConfig {
    /// Reject values outside their ranges, naming the field under `table`.
    pub fn validate(&self, table: &str) -> Result<(), String> {
        for (field, v, lo, hi) in [
            ("integral_time_s", self.integral_time_s, 0.0, 1e5),
            ("integral_band_c", self.integral_band_c, 0.0, 20.0),
            ("integral_limit_c", self.integral_limit_c, 0.0, 5.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!("{table}.{field} = {v} (allowed {lo}–{hi})"));
            }
        }
        Ok(())
    }
}

/// The trim's state: how far the target currently sits from the setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointTrim {
    cfg: TrimConfig,
    trim_c: f64,
    /// The setpoint the trim was learnt at.
    learnt_at_c: Option<f64>,
}

impl SetpointTrim {
    pub fn new(cfg: TrimConfig) -> SetpointTrim {
        SetpointTrim {
            cfg,
            trim_c: 0.0,
            learnt_at_c: None,
        }
    }

    /// Integrate one period of the reading `measured_c` against `setpoint_c`;
    /// returns the trim to add to the setpoint (°C).
    pub fn update(&mut self, setpoint_c: f64, measured_c: f64, dt_s: f64) -> f64 {
        if self.learnt_at_c != Some(setpoint_c) {
            self.trim_c = 0.0;
            self.learnt_at_c = Some(setpoint_c);
        }
        let e = measured_c - setpoint_c;
        if self.cfg.integral_time_s > 0.0
            && dt_s.is_finite()
            && dt_s > 0.0
            && e.is_finite()
            && e.abs() <= self.cfg.integral_band_c
        {
            let limit = self.cfg.integral_limit_c;
            self.trim_c = (self.trim_c - e * dt_s / self.cfg.integral_time_s).clamp(-limit, limit);
        }
        self.trim_c
    }

    /// The current trim, °C.
    pub fn trim_c(&self) -> f64 {
        self.trim_c
    }

    /// Forget what was learnt.
    pub fn reset(&mut self) {
        self.trim_c = 0.0;
        self.learnt_at_c = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let bad = TrimConfig {
            integral_limit_c: 9.0,
            ..TrimConfig::default()
        };
        assert!(
            bad.validate("dqn")
                .unwrap_err()
                .starts_with("dqn.integral_limit_c")
        );
        TrimConfig::default().validate("dqn").unwrap();
    }
}
