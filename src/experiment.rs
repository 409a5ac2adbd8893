//! Identification experiments: a schedule of setpoints and open-loop holds.
//!
//! `smagrip sysid` can only name physics its recording excites; when a
//! candidate trades off against the nominal parameters it says which
//! excitation would tell them apart. This module makes that excitation a
//! file a lab runs: `smagrip excite` writes it (each candidate's steps come
//! from its row in [`crate::sysid::candidates`]), `smagrip run --schedule`
//! plays it on the simulated plant and the daemon on a spring of the gripper
//! (`PUT /api/v1/springs/{name}/experiment`), recording the canonical CSV
//! that `sysid` then reads. The control core plays it
//! tick by tick ([`Player`]), so the steps are timed on engine time whatever
//! the pacing, and the supervisor keeps its say over every open-loop hold.
//!
//! The file (`experiment.toml`):
//!
//! ```toml
//! [[step]]
//! setpoint_c = 40.0      # closed loop, the run's controller
//! duration_s = 120.0
//! purpose = "warm-up"
//!
//! [[step]]
//! duty_pct = 60          # open loop: this heater duty (a multiple of 10 %), fan off
//! duration_s = 25.0
//! purpose = "sensor_lag"
//!
//! [[step]]
//! fan = true             # open loop: heater off, fan on
//! duration_s = 8.0
//! ```
//!
//! An open-loop heating hold is blind to the spring it heats: on a gripper
//! with more power or a warmer room than the one it was designed on, it can
//! run into the supervisor's hard limit, which latches the safe state and
//! ends the experiment. So the player caps it: while a heating hold's reading
//! is at or above the experiment's `ceiling_c` (top-level key; default
//! [`DEFAULT_CEILING_C`], always at least [`CEILING_MARGIN_C`] under the
//! supervisor's limit) the heater is off and the fan on, until the reading is
//! [`CEILING_HYSTERESIS_C`] below it — what a lab's excitation script does,
//! recorded as applied, so `sysid` fits what really happened.

use crate::actions::Action;
use crate::safety::SafetyConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Longest experiment a file may ask for.
pub const MAX_DURATION_S: f64 = 24.0 * 3600.0;
/// Most steps a file may hold.
pub const MAX_STEPS: usize = 2000;
/// Reading above which an open-loop heating hold is replaced by the fan, °C.
pub const DEFAULT_CEILING_C: f64 = 75.0;
/// The ceiling stays at least this far below the supervisor's hard limit, °C.
pub const CEILING_MARGIN_C: f64 = 2.0;
/// A capped hold heats again once the reading is this far below the ceiling, °C.
pub const CEILING_HYSTERESIS_C: f64 = 3.0;
/// Lowest ceiling a file may set, °C. A hold is checked for heater runaway as
/// if it aimed at the ceiling (below it by more than the runaway margin, heating
/// must raise the reading); a ceiling this high keeps a detached thermistor,
/// which reads the room, inside that check in any room up to 40 °C.
pub const MIN_CEILING_C: f64 = 45.0;

/// One step of an experiment: exactly one of a setpoint, a duty or the fan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Closed loop: regulate to this temperature with the run's controller.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setpoint_c: Option<f64>,
    /// Open loop: hold this heater duty (0–100 %, a multiple of 10), fan off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duty_pct: Option<f64>,
    /// Open loop: heater off, fan on.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fan: bool,
    pub duration_s: f64,
    /// Why the step is there (an effect's name, `warm-up`), for the reader.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub purpose: Option<String>,
}

/// What the loop does during a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Directive {
    Setpoint(f64),
    Hold(Action),
}

impl Step {
    pub fn setpoint(setpoint_c: f64, duration_s: f64) -> Step {
        Step {
            setpoint_c: Some(setpoint_c),
            duty_pct: None,
            fan: false,
            duration_s,
            purpose: None,
        }
    }

    pub fn duty(duty_pct: f64, duration_s: f64) -> Step {
        Step {
            setpoint_c: None,
            duty_pct: Some(duty_pct),
            fan: false,
            duration_s,
            purpose: None,
        }
    }

    pub fn fan(duration_s: f64) -> Step {
        Step {
            setpoint_c: None,
            duty_pct: None,
            fan: true,
            duration_s,
            purpose: None,
        }
    }

    fn with_purpose(mut self, purpose: &str) -> Step {
        self.purpose = Some(purpose.to_owned());
        self
    }

    /// The step's directive (the step is valid).
    pub fn directive(&self) -> Directive {
        match (self.setpoint_c, self.duty_pct) {
            (Some(sp), _) => Directive::Setpoint(sp),
            (None, Some(duty)) => Directive::Hold(Action::heat_nearest(duty)),
            (None, None) => Directive::Hold(Action::FAN_ON),
        }
    }
}

/// A file that is not a valid experiment; the message names the step and field.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("reading {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    /// Step `index` (from 1) is wrong in `field` (empty: the step as a whole).
    #[error("step {index}: {message}")]
    Step {
        index: usize,
        field: &'static str,
        message: String,
    },
    #[error("{0}")]
    Invalid(String),
    /// The top-level `ceiling_c` is wrong.
    #[error("ceiling_c: {0}")]
    Ceiling(String),
}

impl ExperimentError {
    /// The field at fault as the API names it in a JSON body shaped like the
    /// file (`step[0].setpoint_c`: the array index counts from 0).
    pub fn field(&self) -> String {
        match self {
            ExperimentError::Step { index, field, .. } => {
                let at = format!("step[{}]", index.saturating_sub(1));
                if field.is_empty() {
                    at
                } else {
                    format!("{at}.{field}")
                }
            }
            ExperimentError::Ceiling(_) => "ceiling_c".to_owned(),
            _ => "step".to_owned(),
        }
    }
}

/// A schedule of steps, played in order from the start of the run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Open-loop heating holds are replaced by the fan while the reading is at
    /// or above this, °C (default 75, and at most the supervisor's limit − 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ceiling_c: Option<f64>,
    /// The steps, in the order they are played (`[[step]]` in the file).
    #[serde(rename = "step", default)]
    pub steps: Vec<Step>,
}

/// Where a running experiment is (published with every tick's sample).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ExperimentProgress {
    /// The step being played, counted from 1.
    pub step: usize,
    /// Steps in the experiment.
    pub steps: usize,
    /// Seconds since the experiment started.
    pub elapsed_s: f64,
    /// Its whole length, s.
    pub duration_s: f64,
}

impl Experiment {
    pub fn new(steps: Vec<Step>) -> Experiment {
        Experiment {
            ceiling_c: None,
            steps,
        }
    }

    /// The ceiling the player caps heating holds at under a supervisor whose
    /// hard limit is `max_c`.
    pub fn ceiling_under(&self, max_c: f64) -> f64 {
        self.ceiling_c
            .unwrap_or(DEFAULT_CEILING_C)
            .min(max_c - CEILING_MARGIN_C)
    }

    /// Every step, under `purpose`.
    pub fn tagged(steps: Vec<Step>, purpose: &str) -> Vec<Step> {
        steps.into_iter().map(|s| s.with_purpose(purpose)).collect()
    }

    pub fn duration_s(&self) -> f64 {
        self.steps.iter().map(|s| s.duration_s).sum()
    }

    /// The first closed-loop setpoint, wherever it is (a run that starts
    /// with an open-loop hold is recorded under it).
    pub fn first_setpoint_c(&self) -> Option<f64> {
        self.steps.iter().find_map(|s| s.setpoint_c)
    }

    /// Setpoints inside `min_c..=max_c` (the supervisor's envelope), durations
    /// positive, exactly one of setpoint / duty / fan per step.
    pub fn validate(&self, min_c: f64, max_c: f64) -> Result<(), ExperimentError> {
        if self.steps.is_empty() {
            return Err(ExperimentError::Invalid(
                "the experiment has no [[step]]".into(),
            ));
        }
        if self.steps.len() > MAX_STEPS {
            return Err(ExperimentError::Invalid(format!(
                "{} steps; at most {MAX_STEPS}",
                self.steps.len()
            )));
        }
        if let Some(c) = self.ceiling_c {
            let top = max_c - CEILING_MARGIN_C;
            let bottom = MIN_CEILING_C.max(min_c);
            if !(c.is_finite() && c >= bottom && c <= top) {
                return Err(ExperimentError::Ceiling(format!(
                    "{c} °C; it must be at least {bottom} °C (so the heater-runaway check \
                     still sees a detached sensor) and at most {top} °C \
                     ({CEILING_MARGIN_C} °C under the supervisor's {max_c} °C limit)"
                )));
            }
        }
        for (i, s) in self.steps.iter().enumerate() {
            let index = i + 1;
            let bad = |field: &'static str, message: String| ExperimentError::Step {
                index,
                field,
                message,
            };
            let kinds = usize::from(s.setpoint_c.is_some())
                + usize::from(s.duty_pct.is_some())
                + usize::from(s.fan);
            if kinds != 1 {
                return Err(bad(
                    "",
                    "give exactly one of setpoint_c, duty_pct or fan = true".into(),
                ));
            }
            if !(s.duration_s.is_finite() && s.duration_s > 0.0) {
                return Err(bad(
                    "duration_s",
                    format!(
                        "duration_s must be a positive number of seconds, got {}",
                        s.duration_s
                    ),
                ));
            }
            if let Some(sp) = s.setpoint_c
                && !(sp.is_finite() && (min_c..=max_c).contains(&sp))
            {
                return Err(bad(
                    "setpoint_c",
                    format!("setpoint_c {sp} °C is outside the allowed {min_c}–{max_c} °C"),
                ));
            }
            if let Some(d) = s.duty_pct {
                let level = d / 10.0;
                if !(d.is_finite()
                    && (0.0..=100.0).contains(&d)
                    && (level - level.round()).abs() < 1e-9)
                {
                    return Err(bad(
                        "duty_pct",
                        format!(
                            "duty_pct must be one of 0, 10, …, 100 (the heater's PWM levels), got {d}"
                        ),
                    ));
                }
            }
        }
        let total = self.duration_s();
        if total > MAX_DURATION_S {
            return Err(ExperimentError::Invalid(format!(
                "the steps last {total:.0} s; at most {MAX_DURATION_S:.0} s (24 h)"
            )));
        }
        Ok(())
    }

    /// [`Experiment::validate`] against a supervisor's envelope.
    pub fn validate_for(&self, safety: &SafetyConfig) -> Result<(), ExperimentError> {
        self.validate(safety.min_temp_c, safety.max_temp_c)
    }

    /// Read a file and validate it against `safety`'s envelope.
    pub fn load(path: &Path, safety: &SafetyConfig) -> Result<Experiment, ExperimentError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Read {
            path: shown.clone(),
            source,
        })?;
        let e: Experiment = toml::from_str(&text).map_err(|err| ExperimentError::Parse {
            path: shown,
            message: err.to_string(),
        })?;
        e.validate_for(safety)?;
        Ok(e)
    }

    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// The step at `elapsed_s` since the start and the time it ends, searched
    /// from step `from` on (steps are half-open intervals); `None` once every
    /// step is over.
    pub fn step_at(&self, elapsed_s: f64, from: usize) -> Option<(usize, f64)> {
        let mut end_s: f64 = self.steps[..from.min(self.steps.len())]
            .iter()
            .map(|s| s.duration_s)
            .sum();
        for (i, s) in self.steps.iter().enumerate().skip(from) {
            end_s += s.duration_s;
            if elapsed_s < end_s - 1e-9 {
                return Some((i, end_s));
            }
        }
        None
    }
}

/// Plays an experiment on engine time: the control core asks it at every
/// tick. It keeps its place, so a tick costs a comparison, not a search.
#[derive(Debug, Clone)]
pub struct Player {
    experiment: Experiment,
    ceiling_c: f64,
    /// A heating hold is being replaced by the fan (until the reading falls
    /// `CEILING_HYSTERESIS_C` below the ceiling).
    capped: bool,
    /// How many times a hold was capped.
    caps: u32,
    duration_s: f64,
    first_setpoint_c: Option<f64>,
    start_t_s: Option<f64>,
    /// The current step and when it ends (elapsed seconds).
    current: Option<(usize, f64)>,
    elapsed_s: f64,
}

impl Player {
    /// A player for `experiment` under a supervisor whose hard limit is `max_c`.
    pub fn new(experiment: Experiment, max_c: f64) -> Player {
        Player {
            ceiling_c: experiment.ceiling_under(max_c),
            capped: false,
            caps: 0,
            duration_s: experiment.duration_s(),
            first_setpoint_c: experiment.first_setpoint_c(),
            experiment,
            start_t_s: None,
            current: None,
            elapsed_s: 0.0,
        }
    }

    /// Where it is: the step of the latest tick (the first before any).
    pub fn progress(&self) -> ExperimentProgress {
        ExperimentProgress {
            step: self.current.map_or(1, |(i, _)| i + 1),
            steps: self.experiment.steps.len(),
            elapsed_s: self.elapsed_s,
            duration_s: self.duration_s,
        }
    }

    /// The directive for the tick at `t_s` (the first call starts the clock;
    /// time only moves forward); `None`: the experiment is over.
    pub fn at(&mut self, t_s: f64) -> Option<Directive> {
        let elapsed_s = t_s - *self.start_t_s.get_or_insert(t_s);
        self.elapsed_s = elapsed_s;
        let (index, end_s) = match self.current {
            Some((i, end_s)) if elapsed_s < end_s - 1e-9 => (i, end_s),
            Some((i, _)) => self.experiment.step_at(elapsed_s, i + 1)?,
            None => self.experiment.step_at(elapsed_s, 0)?,
        };
        self.current = Some((index, end_s));
        let directive = self.experiment.steps[index].directive();
        if matches!(directive, Directive::Setpoint(_)) {
            // A closed-loop step ends any cap: the next hold starts as written.
            self.capped = false;
        }
        Some(directive)
    }

    /// [`Experiment::first_setpoint_c`], found once (the loop asks every tick).
    pub fn first_setpoint_c(&self) -> Option<f64> {
        self.first_setpoint_c
    }

    /// What an open-loop hold applies at `temp_c`: the hold, unless it heats
    /// at or above the ceiling (then the fan, until the reading is
    /// [`CEILING_HYSTERESIS_C`] below it). A hold that does not heat is never
    /// changed; a reading that is not a number stops the heating (the
    /// supervisor judges the sensor).
    pub fn limit_hold(&mut self, hold: Action, temp_c: f64) -> Action {
        if hold.duty_pct() <= 0.0 {
            self.capped = false;
            return hold;
        }
        if !temp_c.is_finite() {
            return Action::OFF;
        }
        let release_c = self.ceiling_c - CEILING_HYSTERESIS_C;
        let was = self.capped;
        self.capped = temp_c >= self.ceiling_c || (self.capped && temp_c > release_c);
        if self.capped && !was {
            self.caps += 1;
            if self.caps == 1 {
                tracing::info!(
                    temp_c,
                    ceiling_c = self.ceiling_c,
                    "experiment hold capped at its ceiling: heater off, fan on (logged once)"
                );
            }
        }
        if self.capped { Action::FAN_ON } else { hold }
    }

    /// How many times a heating hold has been capped so far.
    pub fn caps(&self) -> u32 {
        self.caps
    }

    /// The ceiling heating holds are capped at, °C.
    pub fn ceiling_c(&self) -> f64 {
        self.ceiling_c
    }

    pub fn experiment(&self) -> &Experiment {
        &self.experiment
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Experiment {
        Experiment::new(vec![
            Step::setpoint(40.0, 10.0),
            Step::duty(60.0, 2.0),
            Step::fan(1.0),
        ])
    }

    #[test]
    fn steps_follow_each_other_on_engine_time() {
        let mut p = Player::new(sample(), 80.0);
        assert_eq!(p.at(100.0), Some(Directive::Setpoint(40.0)));
        assert_eq!(p.at(109.5), Some(Directive::Setpoint(40.0)));
        assert_eq!(p.at(110.0), Some(Directive::Hold(Action::heat_level(6))));
        assert_eq!(p.at(112.0), Some(Directive::Hold(Action::FAN_ON)));
        assert_eq!(p.at(113.0), None);
        assert_eq!(sample().duration_s(), 13.0);
        // A tick that jumps over a whole step lands in the right one.
        let mut q = Player::new(sample(), 80.0);
        assert_eq!(q.at(0.0), Some(Directive::Setpoint(40.0)));
        assert_eq!(q.at(12.5), Some(Directive::Hold(Action::FAN_ON)));
        assert_eq!(q.at(13.0), None);
        assert_eq!(sample().step_at(11.0, 0), Some((1, 12.0)));
        let mut r = Player::new(sample(), 80.0);
        assert_eq!(r.progress().step, 1);
        r.at(5.0);
        r.at(15.5);
        let p = r.progress();
        assert_eq!(
            (p.step, p.steps, p.elapsed_s, p.duration_s),
            (2, 3, 10.5, 13.0)
        );
    }

    #[test]
    fn a_heating_hold_is_capped_at_the_ceiling_with_hysteresis() {
        let mut p = Player::new(sample(), 80.0);
        assert_eq!(p.ceiling_c(), DEFAULT_CEILING_C);
        let full = Action::heat_level(10);
        assert_eq!(p.limit_hold(full, 74.9), full);
        assert_eq!(p.limit_hold(full, 75.0), Action::FAN_ON);
        // Below the ceiling but inside the hysteresis: still cooling.
        assert_eq!(p.limit_hold(full, 73.0), Action::FAN_ON);
        assert_eq!(p.limit_hold(full, 72.0), full);
        // Holds that do not heat are the experiment's own, whatever the reading.
        assert_eq!(p.limit_hold(Action::FAN_ON, 79.0), Action::FAN_ON);
        assert_eq!(p.limit_hold(Action::OFF, 79.0), Action::OFF);
        assert_eq!(p.limit_hold(full, f64::NAN), Action::OFF);
        // The file's ceiling, and never closer than the margin to the supervisor's limit.
        let own = Experiment {
            ceiling_c: Some(60.0),
            ..sample()
        };
        assert_eq!(Player::new(own, 80.0).ceiling_c(), 60.0);
        assert_eq!(Player::new(sample(), 70.0).ceiling_c(), 68.0);
        // A closed-loop step ends a cap: the next heating hold starts as written.
        let mut q = Player::new(
            Experiment::new(vec![
                Step::duty(100.0, 1.0),
                Step::setpoint(40.0, 1.0),
                Step::duty(100.0, 1.0),
            ]),
            80.0,
        );
        assert_eq!(q.at(0.0), Some(Directive::Hold(full)));
        assert_eq!(q.limit_hold(full, 76.0), Action::FAN_ON);
        assert_eq!(q.at(1.0), Some(Directive::Setpoint(40.0)));
        assert_eq!(q.at(2.0), Some(Directive::Hold(full)));
        assert_eq!(q.limit_hold(full, 73.0), full);
        // Ceilings a file may not set: too low for the runaway check, too close to the limit.
        for (ceiling_c, words) in [(40.0, "at least 45"), (79.0, "at most 78")] {
            let e = Experiment {
                ceiling_c: Some(ceiling_c),
                ..sample()
            };
            let err = e.validate(25.0, 80.0).expect_err("refused");
            assert_eq!(err.field(), "ceiling_c");
            assert!(err.to_string().contains(words), "{err}");
        }
    }

    #[test]
    fn files_round_trip_and_bad_steps_are_named() {
        let e = sample();
        let back: Experiment = toml::from_str(&e.to_toml_string().unwrap()).unwrap();
        assert_eq!(back, e);
        back.validate(25.0, 80.0).unwrap();

        let err = |text: &str| {
            let e: Experiment = toml::from_str(text).unwrap();
            e.validate(25.0, 80.0).unwrap_err().to_string()
        };
        let two = err("[[step]]\nsetpoint_c = 40\nduty_pct = 10\nduration_s = 5\n");
        assert!(
            two.contains("step 1") && two.contains("exactly one"),
            "{two}"
        );
        let e: Experiment = toml::from_str(
            "[[step]]\nfan = true\nduration_s = 5\n[[step]]\nsetpoint_c = 95\nduration_s = 5\n",
        )
        .unwrap();
        assert_eq!(
            e.validate(25.0, 80.0).unwrap_err().field(),
            "step[1].setpoint_c"
        );
        assert_eq!(e.first_setpoint_c(), Some(95.0));
        let duty =
            err("[[step]]\nfan = true\nduration_s = 5\n[[step]]\nduty_pct = 55\nduration_s = 5\n");
        assert!(
            duty.contains("step 2") && duty.contains("duty_pct"),
            "{duty}"
        );
        let hot = err("[[step]]\nsetpoint_c = 95\nduration_s = 5\n");
        assert!(hot.contains("25–80 °C"), "{hot}");
        let zero = err("[[step]]\nsetpoint_c = 40\nduration_s = 0\n");
        assert!(zero.contains("duration_s"), "{zero}");
        assert!(err("").contains("no [[step]]"));
        let unknown = toml::from_str::<Experiment>("[[step]]\nsetpiont_c = 40\nduration_s = 5\n")
            .unwrap_err()
            .to_string();
        assert!(unknown.contains("setpiont_c"), "{unknown}");
    }
}
