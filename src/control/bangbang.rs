//! Bang-bang (hysteresis) baseline: the simplest thermostat.
//!
//! Heats at `heat_duty_pct` until the spring is `band_c` above the setpoint,
//! then switches the heater off until it is `band_c` below; the fan comes on
//! when the spring is more than `fan_above_c` over the setpoint. Its ripple
//! and overshoot are what the DQN's finer action set is meant to beat.

use super::{Controller, ControllerKind, Observation};
use crate::actions::Action;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BangBangConfig {
    /// Half-width of the hysteresis band.
    pub band_c: f64,
    /// Duty while heating.
    pub heat_duty_pct: f64,
    /// The fan comes on this far above the setpoint, °C.
    pub fan_above_c: f64,
}

impl Default for BangBangConfig {
    fn default() -> Self {
        BangBangConfig {
            band_c: 0.3,
            heat_duty_pct: 100.0,
            fan_above_c: 1.5,
        }
    }
}

#[derive(Debug, Clone)]
pub struct BangBang {
    cfg: BangBangConfig,
    heating: bool,
}

impl BangBang {
    pub fn new(cfg: BangBangConfig) -> BangBang {
        BangBang {
            cfg,
            heating: false,
        }
    }
}

impl Controller for BangBang {
    fn kind(&self) -> ControllerKind {
        ControllerKind::BangBang
    }

    fn decide(&mut self, obs: &Observation) -> Action {
        let e = obs.error_c;
        if e > self.cfg.band_c {
            self.heating = true;
        } else if e < -self.cfg.band_c {
            self.heating = false;
        }
        if self.heating {
            Action::heat_nearest(self.cfg.heat_duty_pct)
        } else if -e > self.cfg.fan_above_c {
            Action::FAN_ON
        } else {
            Action::OFF
        }
    }

    fn reset(&mut self) {
        self.heating = false;
    }

    fn take_over(&mut self, _obs: &Observation, previous: Action) {
        self.heating = previous.duty_pct() > 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ObservationBuilder;

    #[test]
    fn switches_with_hysteresis() {
        let mut c = BangBang::new(BangBangConfig::default());
        let mut b = ObservationBuilder::new();
        let mut at = |temp: f64| c.decide(&b.observe(0.0, 0.5, 50.0, temp));
        assert_eq!(at(45.0), Action::FULL_HEAT);
        assert_eq!(
            at(50.2),
            Action::FULL_HEAT,
            "inside the band it keeps heating"
        );
        assert_eq!(at(50.4), Action::OFF);
        assert_eq!(at(49.9), Action::OFF, "inside the band it stays off");
        assert_eq!(at(49.6), Action::FULL_HEAT);
        assert_eq!(at(52.0), Action::FAN_ON);
    }
}
