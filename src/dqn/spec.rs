//! The DQN's definitions: state scaling, reward, actions — one place (the
//! observation variants are in [`super::observation`]).
//!
//! A trained model is only valid for the definitions it was trained with, so
//! [`definition_fingerprint`] summarises them in one string that every model
//! card records; a test compares the shipped model's card with the current
//! code and fails when they drift (retrain then).

use super::observation::ObservationSpec;
use crate::actions::{ACTION_COUNT, Action};
use serde::{Deserialize, Serialize};

/// How `[e_t, ė_t]` is scaled into the network input.
///
/// `e` is divided by 10 °C and `ė` by 1 °C/s, then both are clipped to
/// ±[`STATE_CLIP`]: over the operating range (|e| ≤ 45 °C, |ė| ≤ 3 °C/s at
/// full heat on the nominal plant) the inputs stay within ±5, where ReLU
/// networks initialised for unit-scale inputs train well.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateScaling {
    pub error_scale_c: f64,
    pub error_rate_scale_c_per_s: f64,
    pub clip: f64,
}

/// Clip applied after scaling.
pub const STATE_CLIP: f64 = 10.0;

impl Default for StateScaling {
    fn default() -> Self {
        StateScaling {
            error_scale_c: 10.0,
            error_rate_scale_c_per_s: 1.0,
            clip: STATE_CLIP,
        }
    }
}

/// The reward components of the paper's Section 2.3.2, with its constants.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// r_error = −β·e².
    pub beta: f64,
    /// r_overshoot when T > T_sp + margin.
    pub overshoot_penalty: f64,
    pub overshoot_margin_c: f64,
    /// r_safety outside the envelope.
    pub safety_penalty: f64,
    pub safe_min_c: f64,
    pub safe_max_c: f64,
    /// r_goal inside ±band.
    pub goal_reward: f64,
    pub goal_band_c: f64,
    /// r_switching when the action changes.
    pub switching_penalty: f64,
    /// Charged per percentage point the heater duty jumps between two steps
    /// (≤ 0; 0 in the paper). The flat `switching_penalty` costs a 0 → 60 %
    /// jump the same as 20 → 30 %; this makes holding with neighbouring duty
    /// levels cheaper than a wide limit cycle.
    pub duty_change_penalty_per_pct: f64,
    /// r_cooling for the FAN ON action.
    pub fan_bonus: f64,
    /// How the goal is rewarded (the paper's termination, or holding).
    pub goal_mode: GoalMode,
    /// Which temperature the reward judges.
    pub temperature: RewardedTemperature,
}

/// The temperature the reward is computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardedTemperature {
    /// The spring's true temperature (the quantity the gripper's force follows).
    #[default]
    Spring,
    /// What the thermistor reads, before noise: the quantity every figure and the
    /// paper's steady-state errors are measured on. Differs from the spring's
    /// through a sensor's lag and any static error (coupling to the air).
    Reading,
}

/// The paper ends an episode on reaching the band; `Hold` keeps it running.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum GoalMode {
    /// +goal once and the episode ends when |e| ≤ band (the paper).
    Terminate,
    /// +goal on every step inside the band; the episode runs to its step limit.
    Hold,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            beta: 0.1,
            overshoot_penalty: -60.0,
            overshoot_margin_c: 1.0,
            safety_penalty: -100.0,
            safe_min_c: 25.0,
            safe_max_c: 80.0,
            goal_reward: 10.0,
            goal_band_c: 0.5,
            switching_penalty: -2.0,
            duty_change_penalty_per_pct: 0.0,
            fan_bonus: 2.0,
            goal_mode: GoalMode::Hold,
            temperature: RewardedTemperature::Spring,
        }
    }
}

/// One step's reward, by component.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reward {
    pub total: f64,
    /// The goal band was reached (terminal in `GoalMode::Terminate`).
    pub in_goal: bool,
}

impl RewardConfig {
    /// R(s_t, a_t) at `temp_c` (the [`RewardedTemperature`]) after taking `action`.
    pub fn reward(
        &self,
        temp_c: f64,
        setpoint_c: f64,
        action: Action,
        previous: Option<Action>,
    ) -> Reward {
        let e = setpoint_c - temp_c;
        let mut r = -self.beta * e * e;
        if temp_c > setpoint_c + self.overshoot_margin_c {
            r += self.overshoot_penalty;
        }
        if temp_c > self.safe_max_c || temp_c < self.safe_min_c {
            r += self.safety_penalty;
        }
        let in_goal = e.abs() <= self.goal_band_c;
        if in_goal {
            r += self.goal_reward;
        }
        if let Some(p) = previous.filter(|&p| p != action) {
            r += self.switching_penalty;
            r += self.duty_change_penalty_per_pct * (action.duty_pct() - p.duty_pct()).abs();
        }
        if action.is_fan() {
            r += self.fan_bonus;
        }
        Reward { total: r, in_goal }
    }
}

/// One line that changes whenever the meaning of a model's inputs, outputs or
/// training objective changes.
pub fn definition_fingerprint(
    observation: &ObservationSpec,
    scaling: &StateScaling,
    reward: &RewardConfig,
) -> String {
    let actions: Vec<String> = Action::all()
        .map(|a| {
            format!(
                "{}:{}{}",
                a.index(),
                a.duty_pct(),
                if a.is_fan() { "F" } else { "" }
            )
        })
        .collect();
    format!(
        "{};actions={}[{}];reward=beta{},over{}@{},safe{}[{},{}],goal{}@{}:{:?},switch{},fan{}",
        observation.describe(scaling),
        ACTION_COUNT,
        actions.join(","),
        reward.beta,
        reward.overshoot_penalty,
        reward.overshoot_margin_c,
        reward.safety_penalty,
        reward.safe_min_c,
        reward.safe_max_c,
        reward.goal_reward,
        reward.goal_band_c,
        reward.goal_mode,
        reward.switching_penalty,
        reward.fan_bonus
    ) + match reward.temperature {
        // The paper's (and the first models') wording has no suffix.
        RewardedTemperature::Spring => "",
        RewardedTemperature::Reading => ",on=reading",
    } + &if reward.duty_change_penalty_per_pct == 0.0 {
        // Models trained before the term existed keep their wording.
        String::new()
    } else {
        format!(",dutychange{}", reward.duty_change_penalty_per_pct)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_components_have_the_papers_constants() {
        let r = RewardConfig::default();
        let a3 = Action::heat_level(3);
        // In the band, same action: goal only, minus a tiny error term.
        assert!((r.reward(50.2, 50.0, a3, Some(a3)).total - (10.0 - 0.1 * 0.04)).abs() < 1e-12);
        // Overshoot by more than 1 °C, switching to the fan: −60 −2 +2 −0.1·1.44.
        let fan = r.reward(51.2, 50.0, Action::FAN_ON, Some(a3));
        assert!((fan.total - (-60.0 - 2.0 + 2.0 - 0.144)).abs() < 1e-9);
        assert!(!fan.in_goal);
        // Outside the envelope.
        assert!((r.reward(81.0, 70.0, a3, None).total - (-100.0 - 60.0 - 12.1)).abs() < 1e-9);
        assert!((r.reward(24.0, 35.0, a3, None).total - (-100.0 - 12.1)).abs() < 1e-9);
    }

    #[test]
    fn the_duty_change_penalty_charges_the_size_of_the_jump_not_the_fact_of_it() {
        let r = RewardConfig {
            duty_change_penalty_per_pct: -0.05,
            ..RewardConfig::default()
        };
        let at = |to: Action, from: Action| r.reward(50.0, 50.0, to, Some(from)).total;
        let hold = at(Action::heat_level(3), Action::heat_level(3));
        // 30 → 40 %: the flat −2 and 10 points at −0.05.
        let small = at(Action::heat_level(4), Action::heat_level(3));
        assert!(
            (small - (hold - 2.0 - 0.5)).abs() < 1e-9,
            "{small} vs {hold}"
        );
        // 0 → 60 %: the same flat −2, six times the jump.
        let wide = at(Action::heat_level(6), Action::heat_level(0));
        assert!((wide - (hold - 2.0 - 3.0)).abs() < 1e-9, "{wide}");
        // The fan runs at 0 % duty: 60 % → fan is a 60-point jump (+2 fan bonus).
        let fan = at(Action::FAN_ON, Action::heat_level(6));
        assert!((fan - (hold - 2.0 - 3.0 + 2.0)).abs() < 1e-9, "{fan}");
        // Off by default, and then the definition keeps the wording of older models.
        let paper = RewardConfig::default();
        let obs = ObservationSpec::Paper;
        let scaling = StateScaling::default();
        assert!(!definition_fingerprint(&obs, &scaling, &paper).contains("dutychange"));
        assert!(definition_fingerprint(&obs, &scaling, &r).ends_with(",dutychange-0.05"));
    }
}
