//! PID baseline, mapped onto the 12 actions.
//!
//! - **Derivative on measurement**, low-pass filtered, so setpoint steps do
//!   not kick the output and sensor noise is not amplified.
//! - **Anti-windup by conditional integration**: the integrator is frozen
//!   while the output is saturated in the direction the error pushes, and
//!   clamped to the 0–100 % actuator range.
//! - **Action mapping by error diffusion**: the continuous output (0–100 %)
//!   is rounded to the nearest 10 % level and the rounding error is carried to
//!   the next tick. The grid is coarse — one 10 % step is ≈ 12 °C of
//!   steady-state temperature on the nominal plant — so plain rounding would
//!   limit-cycle; error diffusion makes the *average* duty equal the PID
//!   output, and the spring's thermal mass filters the remaining ripple.
//! - **Fan** (`a11`) when the spring is more than `fan_above_c` over the
//!   setpoint with the PID already asking for zero heat, released once it is
//!   back within `fan_release_c`.

use super::{Controller, ControllerKind, Observation};
use crate::actions::Action;
use serde::{Deserialize, Serialize};

/// PID gains and the fan rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PidConfig {
    /// Proportional gain, % duty per °C of error.
    pub kp_pct_per_c: f64,
    /// Integral gain, % duty per °C·s.
    pub ki_pct_per_c_s: f64,
    /// Derivative gain, % duty per °C/s.
    pub kd_pct_s_per_c: f64,
    /// Time constant of the derivative's low-pass filter.
    pub derivative_filter_s: f64,
    /// The fan comes on when the reading is this far above the setpoint, °C.
    pub fan_above_c: f64,
    /// …and goes off again within this of the setpoint, °C.
    pub fan_release_c: f64,
}

impl Default for PidConfig {
    /// Tuned on the nominal plant (gain K ≈ 1.17 °C/%, τ ≈ 50 s fan off):
    /// `Kp = 10 %/°C` is a closed-loop time constant of τ/(1 + K·Kp) ≈ 4 s,
    /// `Ti = Kp/Ki ≈ 33 s` the fastest integral action that keeps overshoot
    /// below 0.4 °C; the gain sweep is in docs/controllers.md. The small
    /// derivative gain does nothing on the lag-free nominal plant but damps
    /// the thermistor lag of real hardware.
    fn default() -> Self {
        PidConfig {
            kp_pct_per_c: 10.0,
            ki_pct_per_c_s: 0.3,
            kd_pct_s_per_c: 2.0,
            derivative_filter_s: 2.0,
            fan_above_c: 1.0,
            fan_release_c: 0.3,
        }
    }
}

/// PID controller state.
#[derive(Debug, Clone)]
pub struct Pid {
    cfg: PidConfig,
    integral_pct: f64,
    temp_rate_c_per_s: f64,
    residual_pct: f64,
    fan_active: bool,
}

impl Pid {
    pub fn new(cfg: PidConfig) -> Pid {
        Pid {
            cfg,
            integral_pct: 0.0,
            temp_rate_c_per_s: 0.0,
            residual_pct: 0.0,
            fan_active: false,
        }
    }

    /// The continuous output before mapping, 0–100 %.
    fn output_pct(&mut self, obs: &Observation) -> f64 {
        let c = &self.cfg;
        let dt = obs.dt_s.max(0.0);
        // Filtered measurement slope (ė = −dT/dt).
        let alpha = if c.derivative_filter_s > 0.0 {
            dt / (c.derivative_filter_s + dt)
        } else {
            1.0
        };
        self.temp_rate_c_per_s += alpha * (-obs.error_rate_c_per_s - self.temp_rate_c_per_s);

        let p = c.kp_pct_per_c * obs.error_c;
        let d = -c.kd_pct_s_per_c * self.temp_rate_c_per_s;
        let candidate = self.integral_pct + c.ki_pct_per_c_s * obs.error_c * dt;
        let unsat = p + candidate + d;
        let winding_up = (unsat > 100.0 && obs.error_c > 0.0) || (unsat < 0.0 && obs.error_c < 0.0);
        if !winding_up {
            self.integral_pct = candidate.clamp(0.0, 100.0);
        }
        (p + self.integral_pct + d).clamp(0.0, 100.0)
    }
}

impl Controller for Pid {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Pid
    }

    fn decide(&mut self, obs: &Observation) -> Action {
        let u = self.output_pct(obs);
        let above_c = -obs.error_c;
        if self.fan_active {
            self.fan_active = above_c > self.cfg.fan_release_c;
        } else {
            self.fan_active = above_c > self.cfg.fan_above_c && u <= 0.0;
        }
        if self.fan_active {
            self.residual_pct = 0.0;
            return Action::FAN_ON;
        }
        let target = u + self.residual_pct;
        let action = Action::heat_nearest(target);
        self.residual_pct = (target - action.duty_pct()).clamp(-10.0, 10.0);
        action
    }

    fn reset(&mut self) {
        *self = Pid::new(self.cfg);
    }

    fn take_over(&mut self, obs: &Observation, previous: Action) {
        self.reset();
        self.fan_active = previous.is_fan();
        let p = self.cfg.kp_pct_per_c * obs.error_c;
        self.integral_pct = (previous.duty_pct() - p).clamp(0.0, 100.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ObservationBuilder;

    fn obs(b: &mut ObservationBuilder, k: usize, sp: f64, temp: f64) -> Observation {
        b.observe(k as f64 * 0.5, 0.5, sp, temp)
    }

    #[test]
    fn far_below_setpoint_heats_at_full_power() {
        let mut pid = Pid::new(PidConfig::default());
        let mut b = ObservationBuilder::new();
        assert_eq!(pid.decide(&obs(&mut b, 0, 60.0, 25.0)), Action::FULL_HEAT);
    }

    #[test]
    fn integrator_does_not_wind_up_while_saturated() {
        let mut pid = Pid::new(PidConfig::default());
        let mut b = ObservationBuilder::new();
        for k in 0..2000 {
            pid.decide(&obs(&mut b, k, 70.0, 25.0));
        }
        // 1000 s saturated at full heat: an unprotected integrator would hold 100 % now.
        assert_eq!(pid.integral_pct, 0.0);
    }

    #[test]
    fn average_duty_follows_the_continuous_output_by_error_diffusion() {
        let cfg = PidConfig {
            kp_pct_per_c: 0.0,
            ki_pct_per_c_s: 0.0,
            kd_pct_s_per_c: 0.0,
            ..PidConfig::default()
        };
        let mut pid = Pid::new(cfg);
        pid.integral_pct = 37.0;
        let mut b = ObservationBuilder::new();
        let n = 1000;
        let mean: f64 = (0..n)
            .map(|k| pid.decide(&obs(&mut b, k, 50.0, 50.0)).duty_pct())
            .sum::<f64>()
            / n as f64;
        assert!((mean - 37.0).abs() < 0.05, "mean duty {mean}");
    }

    #[test]
    fn fan_comes_on_well_above_setpoint_and_releases_near_it() {
        let mut pid = Pid::new(PidConfig::default());
        let mut b = ObservationBuilder::new();
        assert_eq!(pid.decide(&obs(&mut b, 0, 40.0, 43.0)), Action::FAN_ON);
        assert_eq!(pid.decide(&obs(&mut b, 1, 40.0, 40.6)), Action::FAN_ON);
        assert_ne!(pid.decide(&obs(&mut b, 2, 40.0, 40.1)), Action::FAN_ON);
        // Slightly above the setpoint is not "well above": no fan.
        let mut pid = Pid::new(PidConfig::default());
        assert_ne!(
            pid.decide(&obs(&mut ObservationBuilder::new(), 0, 40.0, 40.5)),
            Action::FAN_ON
        );
    }

    #[test]
    fn take_over_continues_the_previous_action() {
        let mut pid = Pid::new(PidConfig::default());
        let mut b = ObservationBuilder::new();
        let o = obs(&mut b, 0, 50.0, 49.8);
        pid.take_over(&o, Action::heat_level(4));
        assert_eq!(pid.decide(&o), Action::heat_level(4));
    }

    #[test]
    fn derivative_acts_on_measurement_not_setpoint() {
        let cfg = PidConfig {
            kp_pct_per_c: 0.0,
            ki_pct_per_c_s: 0.0,
            kd_pct_s_per_c: 50.0,
            ..PidConfig::default()
        };
        let mut pid = Pid::new(cfg);
        let mut b = ObservationBuilder::new();
        pid.decide(&obs(&mut b, 0, 40.0, 40.0));
        // Setpoint jumps by 20 °C with a constant measurement: no derivative kick.
        assert_eq!(pid.output_pct(&obs(&mut b, 1, 60.0, 40.0)), 0.0);
        // A falling measurement makes the derivative push heat up.
        assert!(pid.output_pct(&obs(&mut b, 2, 60.0, 39.0)) > 0.0);
    }
}
