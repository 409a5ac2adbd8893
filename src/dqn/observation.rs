//! What the DQN sees: the observation definitions a model can be trained on,
//! and the one builder that turns the engine's [`Observation`]s into the
//! network's input.
//!
//! A model is only valid for the observation it was trained with, so the
//! definition travels in the model card ([`ObservationSpec`], serialised with
//! a `kind` tag) and the ONNX input width must equal its [`ObservationSpec::dim`].
//! Training ([`super::env`]), checkpoint evaluation, `smagrip eval` and the
//! daemon all build inputs through [`FeatureBuilder`], so the state seen in the
//! simulator is the state seen on hardware.
//!
//! - [`ObservationSpec::Paper`]: the paper's `[e, ė]` (Section 2.3.1). With a
//!   lagging thermistor and a late heater this is not a Markov state: the
//!   spring is already hotter than the reading when the policy decides.
//! - [`ObservationSpec::History`]: `[e, ė]` plus what lag and delay hide and
//!   what holding needs — the last `actions` applied actions (covering delay +
//!   lag), a low-pass of the applied duty (the holding duty at steady state), a
//!   leaky integral of the error (the offset a static map cannot remove), and
//!   the setpoint's place in the operating range.

use super::spec::StateScaling;
use crate::actions::Action;
use crate::control::Observation;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// The observation definitions this build knows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObservationSpec {
    /// `[e / error_scale_c, ė / error_rate_scale_c_per_s]`, clipped (2 inputs).
    Paper,
    /// The paper's two inputs, then (in this order): the setpoint's place in
    /// 35–70 °C, the leaky error integral, the low-passed duty, and the last
    /// `actions` applied actions (duty as a 0–1 fraction, the fan action −1).
    History(HistorySpec),
}

/// Parameters of [`ObservationSpec::History`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistorySpec {
    /// How many past applied actions the state carries.
    pub actions: usize,
    /// Time constant of the leaky error integral (its input is clipped to ±`integral_clip_c`).
    pub integral_tau_s: f64,
    pub integral_clip_c: f64,
    /// The integral input is `mean error / integral_scale_c` (≈ the offset in units of this).
    pub integral_scale_c: f64,
    /// Time constant of the low-passed applied duty.
    pub duty_tau_s: f64,
    /// Start the error integral afresh when the setpoint changes (training
    /// episodes hold one setpoint, so an integral carried over from another
    /// setpoint is a state the policy has never seen).
    #[serde(default = "yes")]
    pub integral_resets_on_setpoint_change: bool,
}

fn yes() -> bool {
    true
}

impl Default for HistorySpec {
    fn default() -> Self {
        HistorySpec {
            actions: 8,
            integral_tau_s: 60.0,
            integral_clip_c: 2.0,
            integral_scale_c: 0.2,
            duty_tau_s: 30.0,
            integral_resets_on_setpoint_change: true,
        }
    }
}

impl Default for ObservationSpec {
    /// The definition a model card without an `observation` field was trained with.
    fn default() -> Self {
        ObservationSpec::Paper
    }
}

/// Centre and half-width of the operating range the setpoint input is scaled by.
const SETPOINT_CENTRE_C: f64 = 52.5;
const SETPOINT_HALF_RANGE_C: f64 = 17.5;

/// The `kind`s this build can build inputs for (what [`ObservationSpec::name`] returns).
pub const KINDS: [&str; 2] = ["paper", "history"];

impl ObservationSpec {
    /// The default extended observation.
    pub fn history() -> ObservationSpec {
        ObservationSpec::History(HistorySpec::default())
    }

    /// Network input width.
    pub fn dim(&self) -> usize {
        match self {
            ObservationSpec::Paper => 2,
            ObservationSpec::History(h) => 5 + h.actions,
        }
    }

    /// Short name (`paper`, `history`), as in `--observation` and the API.
    pub fn name(&self) -> &'static str {
        match self {
            ObservationSpec::Paper => KINDS[0],
            ObservationSpec::History(_) => KINDS[1],
        }
    }

    /// Reject definitions the builder cannot honour.
    pub fn validate(&self) -> Result<(), String> {
        if let ObservationSpec::History(h) = self {
            if h.actions > 64 {
                return Err(format!(
                    "observation.actions = {} (at most 64 past actions)",
                    h.actions
                ));
            }
            for (field, v) in [
                ("integral_tau_s", h.integral_tau_s),
                ("integral_clip_c", h.integral_clip_c),
                ("integral_scale_c", h.integral_scale_c),
                ("duty_tau_s", h.duty_tau_s),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!("observation.{field} = {v} (must be > 0)"));
                }
            }
        }
        Ok(())
    }

    /// The exact definition in one line, for the fingerprint and the card.
    /// The paper's keeps the wording of the models trained before variants existed.
    pub fn describe(&self, scaling: &StateScaling) -> String {
        let paper = format!(
            "state=[e/{},edot/{}]clip{};edot=-dTmeas/dt",
            scaling.error_scale_c, scaling.error_rate_scale_c_per_s, scaling.clip
        );
        match self {
            ObservationSpec::Paper => paper,
            ObservationSpec::History(h) => format!(
                "{paper};history=[(sp-{SETPOINT_CENTRE_C})/{SETPOINT_HALF_RANGE_C},lp{}(clip(e,{}))/{}{},lp{}(duty),a[t-1..t-{}]:duty|fan=-1]",
                h.integral_tau_s,
                h.integral_clip_c,
                h.integral_scale_c,
                if h.integral_resets_on_setpoint_change {
                    "|reset@sp"
                } else {
                    ""
                },
                h.duty_tau_s,
                h.actions
            ),
        }
    }

    /// A fresh builder for this definition.
    pub fn builder(&self, scaling: StateScaling) -> FeatureBuilder {
        FeatureBuilder::new(*self, scaling)
    }
}

/// Encoding of one past action as one input: duty fraction, or −1 for the fan.
fn action_input(a: Action) -> f32 {
    if a.is_fan() {
        -1.0
    } else {
        (a.duty_pct() / 100.0) as f32
    }
}

/// Turns successive observations into network inputs; holds whatever history
/// the definition needs. One per controller instance.
#[derive(Debug, Clone)]
pub struct FeatureBuilder {
    spec: ObservationSpec,
    scaling: StateScaling,
    /// Most recent first.
    actions: VecDeque<Action>,
    integral_c: f64,
    duty: f64,
    primed: bool,
    setpoint_c: Option<f64>,
}

impl FeatureBuilder {
    pub fn new(spec: ObservationSpec, scaling: StateScaling) -> FeatureBuilder {
        FeatureBuilder {
            spec,
            scaling,
            actions: VecDeque::new(),
            integral_c: 0.0,
            duty: 0.0,
            primed: false,
            setpoint_c: None,
        }
    }

    pub fn spec(&self) -> &ObservationSpec {
        &self.spec
    }

    pub fn dim(&self) -> usize {
        self.spec.dim()
    }

    /// Forget the history (regulation starts afresh).
    pub fn reset(&mut self) {
        self.actions.clear();
        self.integral_c = 0.0;
        self.duty = 0.0;
        self.primed = false;
        self.setpoint_c = None;
    }

    /// Start as if `previous` had been applied for a long time (bumpless take-over).
    pub fn seed(&mut self, previous: Action) {
        self.reset();
        if let ObservationSpec::History(h) = self.spec {
            self.actions
                .extend(std::iter::repeat_n(previous, h.actions));
            self.duty = previous.duty_pct() / 100.0;
            self.primed = true;
        }
    }

    fn clip(&self, x: f64) -> f32 {
        (if x.is_finite() {
            x.clamp(-self.scaling.clip, self.scaling.clip)
        } else {
            0.0
        }) as f32
    }

    /// The network input for this observation (and update the history with
    /// the action it reports as applied).
    pub fn features(&mut self, obs: &Observation) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.dim());
        self.features_into(obs, &mut out);
        out
    }

    /// [`Self::features`] into a reused buffer (cleared first).
    pub fn features_into(&mut self, obs: &Observation, out: &mut Vec<f32>) {
        out.clear();
        let [e, de] = obs.dqn_state();
        out.push(self.clip(e / self.scaling.error_scale_c));
        out.push(self.clip(de / self.scaling.error_rate_scale_c_per_s));
        let ObservationSpec::History(h) = self.spec else {
            return;
        };
        let dt = if obs.dt_s.is_finite() && obs.dt_s > 0.0 {
            obs.dt_s
        } else {
            0.0
        };
        if let Some(a) = obs.last_action {
            self.actions.push_front(a);
            self.actions.truncate(h.actions);
            let target = a.duty_pct() / 100.0;
            if self.primed {
                let k = 1.0 - (-dt / h.duty_tau_s).exp();
                self.duty += k * (target - self.duty);
            } else {
                self.duty = target;
                self.primed = true;
            }
        }
        if h.integral_resets_on_setpoint_change
            && self.setpoint_c.is_some_and(|sp| sp != obs.setpoint_c)
        {
            self.integral_c = 0.0;
        }
        self.setpoint_c = Some(obs.setpoint_c);
        if e.is_finite() {
            let k = 1.0 - (-dt / h.integral_tau_s).exp();
            let input = e.clamp(-h.integral_clip_c, h.integral_clip_c);
            self.integral_c += k * (input - self.integral_c);
        }
        out.push(self.clip((obs.setpoint_c - SETPOINT_CENTRE_C) / SETPOINT_HALF_RANGE_C));
        out.push(self.clip(self.integral_c / h.integral_scale_c));
        out.push(self.duty as f32);
        for i in 0..h.actions {
            out.push(self.actions.get(i).map_or(0.0, |&a| action_input(a)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ObservationBuilder;

    #[test]
    fn paper_features_are_the_scaled_error_and_rate() {
        let mut b = ObservationSpec::Paper.builder(StateScaling::default());
        let mut ob = ObservationBuilder::new();
        ob.observe(0.0, 0.5, 50.0, 30.0);
        let obs = ob.observe(0.5, 0.5, 50.0, 31.0);
        assert_eq!(b.features(&obs), vec![1.9, -2.0]);
        assert_eq!(b.dim(), 2);
    }

    #[test]
    fn history_features_carry_the_applied_actions_newest_first() {
        let spec = ObservationSpec::History(HistorySpec {
            actions: 3,
            ..HistorySpec::default()
        });
        let mut b = spec.builder(StateScaling::default());
        let mut ob = ObservationBuilder::new();
        let first = b.features(&ob.observe(0.0, 0.5, 52.5, 40.0));
        assert_eq!(first.len(), spec.dim());
        assert_eq!(first[2], 0.0, "setpoint at the centre of the range");
        assert_eq!(&first[5..], &[0.0, 0.0, 0.0], "no action applied yet");
        ob.applied(Action::FULL_HEAT);
        let second = b.features(&ob.observe(0.5, 0.5, 52.5, 40.5));
        assert_eq!(&second[5..], &[1.0, 0.0, 0.0]);
        assert_eq!(second[4], 1.0, "first applied duty primes the low-pass");
        ob.applied(Action::FAN_ON);
        let third = b.features(&ob.observe(1.0, 0.5, 52.5, 41.0));
        assert_eq!(&third[5..], &[-1.0, 1.0, 0.0]);
        assert!(third[4] < 1.0 && third[4] > 0.9, "duty low-pass decays");
        // The error integral grows towards the (clipped) error.
        assert!(third[3] > second[3] && second[3] > 0.0);
        // A new setpoint starts the integral afresh; the actions stay.
        let moved = b.features(&ob.observe(1.0, 0.5, 60.0, 41.0));
        assert!(moved[3] < second[3], "{} vs {}", moved[3], second[3]);
        assert_eq!(moved[5], -1.0);
        b.reset();
        ob.reset();
        let again = b.features(&ob.observe(1.5, 0.5, 52.5, 41.0));
        assert!(again[3] < third[3], "reset forgets the integral");
        assert_eq!(&again[4..], &[0.0, 0.0, 0.0, 0.0], "and the actions");
    }

    #[test]
    fn seeding_fills_the_history_with_the_previous_action() {
        let spec = ObservationSpec::history();
        let mut b = spec.builder(StateScaling::default());
        b.seed(Action::heat_level(3));
        let mut ob = ObservationBuilder::new();
        let f = b.features(&ob.observe(0.0, 0.5, 50.0, 50.0));
        assert!(f[5..].iter().all(|&x| (x - 0.3).abs() < 1e-6), "{f:?}");
        assert!((f[4] - 0.3).abs() < 1e-6);
    }

    #[test]
    fn definitions_round_trip_and_describe_themselves() {
        for spec in [ObservationSpec::Paper, ObservationSpec::history()] {
            let json = serde_json::to_string(&spec).unwrap();
            assert_eq!(
                serde_json::from_str::<ObservationSpec>(&json).unwrap(),
                spec
            );
            spec.validate().unwrap();
        }
        assert_eq!(
            ObservationSpec::Paper.describe(&StateScaling::default()),
            "state=[e/10,edot/1]clip10;edot=-dTmeas/dt"
        );
        let unknown = serde_json::from_str::<ObservationSpec>(r#"{"kind":"kalman"}"#);
        assert!(unknown.is_err());
        let bad = ObservationSpec::History(HistorySpec {
            duty_tau_s: 0.0,
            ..HistorySpec::default()
        });
        assert!(bad.validate().unwrap_err().contains("duty_tau_s"));
    }
}
