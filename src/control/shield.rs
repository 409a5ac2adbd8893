//! The overshoot shield: a veto, on the plant file's model, over the heating
//! actions a learned policy picks.
//!
//! The DQN holds a setpoint through a limit cycle, and on this spring (a few
//! tenths of a joule per kelvin, heated at up to ~3 °C/s) one period of a
//! strong heating action near the setpoint is a peak of half a degree or
//! more. The shield runs the [`PlantObserver`] on the model the daemon was
//! given and, before an action is applied, predicts the reading if that
//! action is held for one period and the heater is then switched off; an
//! action whose predicted peak rises above `setpoint + margin` is refused,
//! and the policy's next-best action is taken instead (safe reinforcement
//! learning by shielding). Switching the heater off and the fan are never
//! refused, so the shield can only remove heat — it cannot make the policy
//! heat more than it wants — and everything the supervisor guards is
//! unchanged.

use super::Observation;
use super::observer::{ObserverConfig, PlantObserver};
use crate::actions::{ACTION_COUNT, Action};
use crate::plant::PlantParams;
use crate::plant::effects::{ActuationDelay, SensorLag};

/// Tuning of the DQN's overshoot shield (`[dqn_shield]` in the controller
/// config; `shield_margin_c = 0`, the default, turns it off).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ShieldConfig {
    /// A heating action is refused when its predicted reading rises more than
    /// this above the setpoint, °C (0 turns the shield off).
    pub shield_margin_c: f64,
    /// How long after the action's period, heater off, the prediction looks
    /// for the peak (what the model's lag and delay take to show it), s.
    pub shield_lookahead_s: f64,
    /// Where the plant file has no sensor lag, the shield also predicts with
    /// one of this time constant, and refuses what either model says
    /// overshoots (0: the plant file alone), s.
    pub shield_assumed_lag_s: f64,
    /// Likewise for an actuation delay the plant file does not have, s.
    pub shield_assumed_delay_s: f64,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        ShieldConfig {
            shield_margin_c: 0.0,
            shield_lookahead_s: 5.0,
            shield_assumed_lag_s: 2.0,
            shield_assumed_delay_s: 1.0,
        }
    }
}

impl ShieldConfig {
    pub fn enabled(&self) -> bool {
        self.shield_margin_c > 0.0
    }
}

/// The shield's state: an observer per model it predicts with.
#[derive(Debug, Clone)]
pub struct OvershootShield {
    cfg: ShieldConfig,
    observers: Vec<PlantObserver>,
}

impl OvershootShield {
    /// The shield on `model`; `None` when `cfg` turns it off.
    pub fn on(model: &PlantParams, cfg: ShieldConfig) -> Option<OvershootShield> {
        cfg.enabled().then(|| OvershootShield::new(model, cfg))
    }

    pub fn new(model: &PlantParams, cfg: ShieldConfig) -> OvershootShield {
        let mut observers = vec![PlantObserver::new(model.clone(), ObserverConfig::default())];
        let mut assumed = model.clone();
        let e = &mut assumed.effects;
        let mut differs = false;
        if e.sensor_lag.is_none() && cfg.shield_assumed_lag_s > 0.0 {
            e.sensor_lag = Some(SensorLag {
                tau_s: cfg.shield_assumed_lag_s,
            });
            differs = true;
        }
        if e.actuation_delay.is_none() && cfg.shield_assumed_delay_s > 0.0 {
            e.actuation_delay = Some(ActuationDelay {
                delay_s: cfg.shield_assumed_delay_s,
            });
            differs = true;
        }
        if differs {
            observers.push(PlantObserver::new(assumed, ObserverConfig::default()));
        }
        OvershootShield { cfg, observers }
    }

    /// Correct the model with this tick's reading (call once per tick, before [`Self::choose`]).
    pub fn observe(&mut self, obs: &Observation) {
        for o in &mut self.observers {
            o.update(obs.last_action, obs.dt_s, obs.temp_c);
        }
    }

    /// The highest peak reading any of the models predicts if `action` is
    /// held for `period_s` and the heater is then off for the lookahead.
    pub fn predicted_peak_c(&self, action: Action, period_s: f64) -> f64 {
        let steps = (self.cfg.shield_lookahead_s / period_s).ceil() as usize;
        let mut peak = f64::NEG_INFINITY;
        for o in &self.observers {
            let mut plant = o.predictor().clone();
            plant.step(action.actuation(), period_s);
            peak = peak.max(plant.sensed_temp_c());
            for _ in 0..steps {
                plant.step(Action::OFF.actuation(), period_s);
                peak = peak.max(plant.sensed_temp_c());
            }
        }
        peak
    }

    /// The best action by `q` (highest first) that the shield allows at `setpoint_c`.
    pub fn choose(&self, q: &[f32; ACTION_COUNT], setpoint_c: f64, period_s: f64) -> Action {
        let mut order: Vec<usize> = (0..ACTION_COUNT).collect();
        order.sort_by(|&a, &b| q[b].total_cmp(&q[a]));
        let limit_c = setpoint_c + self.cfg.shield_margin_c;
        for i in order {
            let Ok(action) = Action::from_index(i) else {
                continue;
            };
            if !self.observers.iter().all(PlantObserver::is_primed)
                || action.duty_pct() <= 0.0
                || self.predicted_peak_c(action, period_s) <= limit_c
            {
                return action;
            }
        }
        Action::OFF
    }

    pub fn reset(&mut self) {
        for o in &mut self.observers {
            o.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ObservationBuilder;
    use crate::plant::Plant;

    #[test]
    fn refuses_heat_that_would_overshoot_and_never_refuses_cooling() {
        let model = PlantParams::nominal();
        let mut plant = Plant::new(model.clone(), 1);
        let mut shield = OvershootShield::new(&model, ShieldConfig::default());
        let mut b = ObservationBuilder::new();
        // Heat at full power until 0.2 °C below 45 °C, watched by the shield.
        let mut k = 0;
        loop {
            let y = plant.measure().temp_c;
            shield.observe(&b.observe(k as f64 * 0.5, 0.5, 45.0, y));
            if y > 44.8 {
                break;
            }
            b.applied(Action::FULL_HEAT);
            plant.step(Action::FULL_HEAT.actuation(), 0.5);
            k += 1;
        }
        // The policy wants full heat most, then 10 %, then off.
        let mut q = [0.0f32; ACTION_COUNT];
        q[10] = 3.0;
        q[1] = 2.0;
        q[0] = 1.0;
        let chosen = shield.choose(&q, 45.0, 0.5);
        assert!(
            chosen.duty_pct() < 100.0,
            "full heat 0.2 °C below the setpoint must be refused"
        );
        assert!(shield.predicted_peak_c(chosen, 0.5) <= 45.25 || chosen.duty_pct() == 0.0);
        // The fan first: never refused.
        q[11] = 5.0;
        assert_eq!(shield.choose(&q, 45.0, 0.5), Action::FAN_ON);
        // Far below the setpoint full heat passes.
        let mut heat = [0.0f32; ACTION_COUNT];
        heat[10] = 1.0;
        assert_eq!(shield.choose(&heat, 70.0, 0.5), Action::FULL_HEAT);
        // Off, it passes whatever the policy asks.
        let off = ShieldConfig {
            shield_margin_c: 0.0,
            ..ShieldConfig::default()
        };
        assert!(OvershootShield::on(&model, off).is_none());
    }
}
