//! The paper's 12-action space (its Table 1), the one type every layer shares.
//!
//! `a0 … a10` heat the spring with PWM 0, 10, …, 100 % and keep the fans off;
//! `a11` switches the fans on with the heater off. The simulator, the serial
//! link, the API, the metrics and the recordings all speak [`Action`], so an
//! action index means the same thing everywhere.
//!
//! Below the action space sits [`Actuation`], the physical command (duty and fan)
//! that the MCU executes. Every action maps to one actuation; not every
//! actuation is an action (the calibration runs of the paper's Eq. 3 heat with
//! the fan on), which is why recordings carry both.
//!
//! ```
//! use smagrip::actions::Action;
//!
//! let a = Action::try_from(3u8).unwrap();
//! assert_eq!(a.duty_pct(), 30.0);
//! assert!(!a.is_fan());
//! assert!(Action::FAN_ON.actuation().fan);
//! assert!(Action::try_from(12u8).is_err());
//! ```

use serde::{Deserialize, Serialize};
use std::fmt;

/// Number of discrete actions (the DQN's output width).
pub const ACTION_COUNT: usize = 12;

/// One of the paper's twelve discrete actions. Always valid: construct it with
/// [`Action::from_index`] or `TryFrom<u8>` from untrusted input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub struct Action(u8);

/// The physical command the heater driver and fan pin execute.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Actuation {
    /// Heater PWM duty, 0–100 %.
    pub duty_pct: f64,
    /// Fans on.
    pub fan: bool,
}

/// An action index outside 0–11.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("action index {0} is outside 0–11")]
pub struct InvalidAction(pub i64);

impl Action {
    /// Heater off, fans on: the paper's `a11`, and the safe state.
    pub const FAN_ON: Action = Action(11);
    /// Heater off, fans off.
    pub const OFF: Action = Action(0);
    /// PWM 100 %, fans off.
    pub const FULL_HEAT: Action = Action(10);
    /// The safe state the supervisor forces: heater off, fan on.
    pub const SAFE: Action = Action::FAN_ON;

    /// All twelve actions in index order.
    pub fn all() -> impl Iterator<Item = Action> {
        (0..ACTION_COUNT as u8).map(Action)
    }

    /// The action with this index, if it is one of the twelve.
    pub fn from_index(index: usize) -> Result<Action, InvalidAction> {
        if index < ACTION_COUNT {
            Ok(Action(index as u8))
        } else {
            Err(InvalidAction(index as i64))
        }
    }

    /// The heating action whose duty is `duty_pct` rounded to the nearest 10 %.
    pub fn heat_nearest(duty_pct: f64) -> Action {
        let level = (duty_pct.clamp(0.0, 100.0) / 10.0).round() as u8;
        Action(level.min(10))
    }

    /// The heating action with exactly this PWM level (0–10, i.e. duty / 10 %).
    pub fn heat_level(level: u8) -> Action {
        Action(level.min(10))
    }

    /// Index 0–11, as used by the DQN's output and the wire formats.
    pub fn index(self) -> usize {
        self.0 as usize
    }

    /// Heater duty in percent (0 for the fan action).
    pub fn duty_pct(self) -> f64 {
        if self.is_fan() {
            0.0
        } else {
            f64::from(self.0) * 10.0
        }
    }

    /// Whether this is the fan-on action.
    pub fn is_fan(self) -> bool {
        self.0 == 11
    }

    /// The physical command for this action.
    pub fn actuation(self) -> Actuation {
        Actuation {
            duty_pct: self.duty_pct(),
            fan: self.is_fan(),
        }
    }

    /// The action that produces exactly this actuation, if one does.
    pub fn from_actuation(actuation: Actuation) -> Option<Action> {
        let duty = actuation.duty_pct;
        if actuation.fan {
            return (duty == 0.0).then_some(Action::FAN_ON);
        }
        let level = duty / 10.0;
        (level.fract() == 0.0 && (0.0..=10.0).contains(&level)).then_some(Action(level as u8))
    }
}

impl TryFrom<u8> for Action {
    type Error = InvalidAction;
    fn try_from(value: u8) -> Result<Self, Self::Error> {
        Action::from_index(value as usize)
    }
}

impl TryFrom<i64> for Action {
    type Error = InvalidAction;
    fn try_from(value: i64) -> Result<Self, Self::Error> {
        usize::try_from(value)
            .ok()
            .and_then(|i| Action::from_index(i).ok())
            .ok_or(InvalidAction(value))
    }
}

impl From<Action> for u8 {
    fn from(a: Action) -> u8 {
        a.0
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_fan() {
            write!(f, "a11 (fan on)")
        } else {
            write!(f, "a{} (PWM {} %)", self.0, self.0 as u32 * 10)
        }
    }
}

impl Actuation {
    /// Heater off, fan on.
    pub const SAFE: Actuation = Actuation {
        duty_pct: 0.0,
        fan: true,
    };

    /// Heater duty as a 0–1 fraction.
    pub fn duty_ratio(self) -> f64 {
        self.duty_pct / 100.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_twelve_actions_match_table_1() {
        let all: Vec<Action> = Action::all().collect();
        assert_eq!(all.len(), ACTION_COUNT);
        for (i, a) in all.iter().enumerate().take(11) {
            assert_eq!(a.duty_pct(), i as f64 * 10.0);
            assert!(!a.is_fan());
            assert!(!a.actuation().fan);
        }
        let fan = all[11];
        assert!(fan.is_fan());
        assert_eq!(fan.duty_pct(), 0.0);
        assert_eq!(fan, Action::SAFE);
        assert_eq!(fan.actuation(), Actuation::SAFE);
    }

    #[test]
    fn indices_outside_the_space_are_rejected() {
        assert_eq!(Action::from_index(12), Err(InvalidAction(12)));
        assert_eq!(Action::try_from(-1i64), Err(InvalidAction(-1)));
        assert_eq!(Action::try_from(255u8), Err(InvalidAction(255)));
        assert_eq!(Action::try_from(7u8).map(Action::index), Ok(7));
    }

    #[test]
    fn actuation_round_trips_only_for_the_twelve() {
        for a in Action::all() {
            assert_eq!(Action::from_actuation(a.actuation()), Some(a));
        }
        let calib = Actuation {
            duty_pct: 50.0,
            fan: true,
        };
        assert_eq!(Action::from_actuation(calib), None);
        let odd = Actuation {
            duty_pct: 35.0,
            fan: false,
        };
        assert_eq!(Action::from_actuation(odd), None);
    }

    #[test]
    fn nearest_heat_level_rounds_and_clamps() {
        assert_eq!(Action::heat_nearest(34.9).index(), 3);
        assert_eq!(Action::heat_nearest(35.0).index(), 4);
        assert_eq!(Action::heat_nearest(-5.0), Action::OFF);
        assert_eq!(Action::heat_nearest(250.0), Action::FULL_HEAT);
    }

    #[test]
    fn serde_uses_the_plain_index_and_validates_it() {
        assert_eq!(serde_json::to_string(&Action::FAN_ON).unwrap(), "11");
        let a: Action = serde_json::from_str("4").unwrap();
        assert_eq!(a.duty_pct(), 40.0);
        assert!(serde_json::from_str::<Action>("12").is_err());
    }
}
