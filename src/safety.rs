//! The safety supervisor: independent of the policy, checked every tick.
//!
//! Whatever the controller asks for, the supervisor watches the sample stream
//! and the actuation actually applied, and latches a fault when
//!
//! - the spring is hotter than the hard limit (`max_temp_c`, default 80 °C, the
//!   top of the paper's 25–80 °C envelope);
//! - the sensor reads NaN/∞ (ADC rail: thermistor open or shorted), or a
//!   temperature outside the physically possible range;
//! - the reading is bit-for-bit stuck for `stuck_window_s` while the heater or
//!   fan is working — a live thermistor always moves by a count or two;
//! - **heater runaway** (as Klipper's `verify_heater`): well below the
//!   setpoint and heated at a high mean duty for `runaway_window_s`, the
//!   temperature rose less than `runaway_min_rise_c` — a detached thermistor
//!   or an open heater circuit;
//! - **uncommanded heating**: the heater has been off, yet the temperature
//!   climbs by more than `uncommanded_rise_c` in a window — a shorted MOSFET;
//! - the latest sample is older than `stale_after_s`, or the backend failed;
//! - **the MCU's own word**: a fault the MCU reports (fault frame or flag:
//!   its dead-man, its over-temperature cutoff), an MCU restart, and the
//!   actuation the MCU says it applies disagreeing with what was commanded
//!   at two checks in a row (i.e. for more than one period).
//!
//! A latched fault forces the safe state, heater off and fan on
//! ([`Action::SAFE`]), until [`Supervisor::clear`]; if the condition persists
//! it latches again on the next tick. The low edge of the envelope
//! (`min_temp_c`, 25 °C) is not a fault — a cold spring is harmless and a lab
//! may be colder than 25 °C — but setpoints below it are refused and the fan
//! is not run to cool the spring below it ([`Supervisor::limit_action`]).

use crate::actions::{Action, Actuation};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Limits and windows. Defaults are the paper's envelope and the nominal plant's time scales.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Hard limit: a reading above it latches `over_temperature` (heater off, fan on).
    pub max_temp_c: f64,
    /// Setpoints below this are refused and the fan does not cool the spring below it, °C (not a fault).
    pub min_temp_c: f64,
    /// Readings below this cannot be a spring in a room: sensor fault (open thermistor).
    pub sensor_min_c: f64,
    /// Readings above this: sensor fault (shorted thermistor).
    pub sensor_max_c: f64,
    /// A reading bit-for-bit unchanged this long while the heater or fan works: sensor stuck.
    pub stuck_window_s: f64,
    /// No valid sample for this long: stale data (MCU or link silent).
    pub stale_after_s: f64,
    /// Heater runaway: over this window, heating at `runaway_min_duty_pct` or more must raise
    /// the reading by `runaway_min_rise_c` (a heater or sensor that came loose).
    pub runaway_window_s: f64,
    /// Duty that counts as heating for the runaway check, %.
    pub runaway_min_duty_pct: f64,
    /// Rise the runaway check expects over its window, °C.
    pub runaway_min_rise_c: f64,
    /// Runaway is only checked this far below the setpoint (near it, a flat trace is the goal).
    pub runaway_margin_c: f64,
    /// Uncommanded heating: a rise of this much with the heater off latches a fault (a stuck MOSFET).
    pub uncommanded_rise_c: f64,
    /// Time after the heater switches off before uncommanded heating is watched
    /// (thermal lag may still raise the sensor briefly).
    pub uncommanded_grace_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            max_temp_c: 80.0,
            min_temp_c: 25.0,
            sensor_min_c: -20.0,
            sensor_max_c: 150.0,
            stuck_window_s: 30.0,
            stale_after_s: 2.0,
            runaway_window_s: 20.0,
            runaway_min_duty_pct: 50.0,
            runaway_min_rise_c: 2.0,
            runaway_margin_c: 3.0,
            uncommanded_rise_c: 5.0,
            uncommanded_grace_s: 10.0,
        }
    }
}

/// What went wrong.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    OverTemperature,
    SensorInvalid,
    SensorOutOfRange,
    SensorStuck,
    HeaterRunaway,
    UncommandedHeating,
    StaleSample,
    Backend,
    /// The MCU reported a fault of its own.
    McuFault,
    /// The MCU restarted while connected.
    McuReset,
    /// The MCU applies something other than what was commanded.
    ActuationMismatch,
    /// Another spring of the gripper latched a fault (`fault_scope = "gripper"`):
    /// a gripper with one jaw hot still grips, so every spring is held safe.
    OtherSpring,
}

/// What the device itself says about its safety, beyond the reading. The
/// supervisor latches a fault of its own kind for each.
#[derive(Debug, Clone, PartialEq)]
pub enum DeviceReport {
    /// The MCU latched a fault of its own (a fault frame, or a fault flag rising in a sample): its reason.
    Fault(String),
    /// The MCU restarted while connected (an unexpected hello, or its clock went backwards).
    Reset(String),
}

impl FaultKind {
    pub const ALL: [FaultKind; 12] = [
        FaultKind::OverTemperature,
        FaultKind::SensorInvalid,
        FaultKind::SensorOutOfRange,
        FaultKind::SensorStuck,
        FaultKind::HeaterRunaway,
        FaultKind::UncommandedHeating,
        FaultKind::StaleSample,
        FaultKind::Backend,
        FaultKind::McuFault,
        FaultKind::McuReset,
        FaultKind::ActuationMismatch,
        FaultKind::OtherSpring,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            FaultKind::OverTemperature => "over_temperature",
            FaultKind::SensorInvalid => "sensor_invalid",
            FaultKind::SensorOutOfRange => "sensor_out_of_range",
            FaultKind::SensorStuck => "sensor_stuck",
            FaultKind::HeaterRunaway => "heater_runaway",
            FaultKind::UncommandedHeating => "uncommanded_heating",
            FaultKind::StaleSample => "stale_sample",
            FaultKind::Backend => "backend",
            FaultKind::McuFault => "mcu_fault",
            FaultKind::McuReset => "mcu_reset",
            FaultKind::ActuationMismatch => "actuation_mismatch",
            FaultKind::OtherSpring => "other_spring",
        }
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A latched fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Fault {
    /// What tripped.
    pub kind: FaultKind,
    /// Engine time when it latched.
    pub t_s: f64,
    /// The evidence, for a person.
    pub detail: String,
    /// The spring whose supervisor latched it (`[[springs]]` name; `default` with one spring).
    #[serde(default = "default_spring_name")]
    pub spring: String,
}

fn default_spring_name() -> String {
    DEFAULT_SPRING.to_owned()
}

/// The name of the one spring of a configuration without `[[springs]]`.
pub const DEFAULT_SPRING: &str = "default";

/// One tick's evidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorInput<'a> {
    pub t_s: f64,
    /// The measured temperature, or `None` when the backend has no sample.
    pub temp_c: Option<f64>,
    /// Age of that sample.
    pub sample_age_s: f64,
    /// The actuation in force over the period that just ended.
    pub applied: Actuation,
    pub setpoint_c: Option<f64>,
    /// Set when the backend reported an error this tick.
    pub backend_error: Option<&'a str>,
    /// What the device says it applies (framed MCU protocol), with the sample.
    pub device_applied: Option<Actuation>,
    /// What the device reported since the last tick.
    pub device_reports: &'a [DeviceReport],
}

/// A rolling window: start time, temperature at the start, duty integral.
#[derive(Debug, Clone, Copy)]
struct Window {
    t0_s: f64,
    temp0_c: f64,
    duty_sum_pct_s: f64,
    last_t_s: f64,
}

impl Window {
    fn start(t_s: f64, temp_c: f64) -> Window {
        Window {
            t0_s: t_s,
            temp0_c: temp_c,
            duty_sum_pct_s: 0.0,
            last_t_s: t_s,
        }
    }

    fn accumulate(&mut self, t_s: f64, duty_pct: f64) {
        self.duty_sum_pct_s += duty_pct * (t_s - self.last_t_s).max(0.0);
        self.last_t_s = t_s;
    }

    fn elapsed_s(&self) -> f64 {
        self.last_t_s - self.t0_s
    }

    fn mean_duty_pct(&self) -> f64 {
        if self.elapsed_s() > 0.0 {
            self.duty_sum_pct_s / self.elapsed_s()
        } else {
            0.0
        }
    }
}

/// The supervisor's state.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SafetyConfig,
    /// The spring this supervisor watches, named in its faults.
    spring: String,
    faults: Vec<Fault>,
    stuck: Option<(u64, f64)>,
    runaway: Option<Window>,
    heater_off_since_s: Option<f64>,
    uncommanded: Option<Window>,
    /// Consecutive checks at which the device's applied actuation differed from the command.
    mismatched_checks: u32,
}

/// Duty difference below which commanded and applied count as the same (the wire carries 0.1 %).
const DUTY_TOLERANCE_PCT: f64 = 0.5;

impl Supervisor {
    pub fn new(cfg: SafetyConfig) -> Supervisor {
        Supervisor::named(cfg, DEFAULT_SPRING)
    }

    /// A supervisor for the spring `spring` (its faults carry the name).
    pub fn named(cfg: SafetyConfig, spring: &str) -> Supervisor {
        Supervisor {
            cfg,
            spring: spring.to_owned(),
            faults: Vec::new(),
            stuck: None,
            runaway: None,
            heater_off_since_s: None,
            uncommanded: None,
            mismatched_checks: 0,
        }
    }

    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// True while any fault is latched: the engine must apply [`Action::SAFE`].
    pub fn is_latched(&self) -> bool {
        !self.faults.is_empty()
    }

    pub fn faults(&self) -> &[Fault] {
        &self.faults
    }

    pub fn spring(&self) -> &str {
        &self.spring
    }

    /// Latch a fault found outside this spring's own checks (another spring's
    /// fault under `fault_scope = "gripper"`); `None` when one of that kind is
    /// already latched.
    pub fn latch(&mut self, kind: FaultKind, t_s: f64, detail: String) -> Option<Fault> {
        if self.faults.iter().any(|f| f.kind == kind) {
            return None;
        }
        let fault = Fault {
            kind,
            t_s,
            detail,
            spring: self.spring.clone(),
        };
        self.faults.push(fault.clone());
        Some(fault)
    }

    /// Forget latched faults and the detectors' history; returns what was cleared.
    pub fn clear(&mut self) -> Vec<Fault> {
        self.stuck = None;
        self.runaway = None;
        self.uncommanded = None;
        self.heater_off_since_s = None;
        self.mismatched_checks = 0;
        std::mem::take(&mut self.faults)
    }

    /// Whether a setpoint lies inside the hard envelope.
    pub fn setpoint_allowed(&self, setpoint_c: f64) -> bool {
        setpoint_c.is_finite() && (self.cfg.min_temp_c..=self.cfg.max_temp_c).contains(&setpoint_c)
    }

    /// Final say on an action: the safe state while latched, and no fan below
    /// the envelope's lower edge.
    pub fn limit_action(&self, proposed: Action, temp_c: f64) -> Action {
        if self.is_latched() {
            Action::SAFE
        } else if proposed.is_fan() && temp_c < self.cfg.min_temp_c {
            Action::OFF
        } else {
            proposed
        }
    }

    /// Check one tick; returns the faults that latched on it.
    pub fn check(&mut self, input: &SupervisorInput<'_>) -> Vec<Fault> {
        let mut found: Vec<(FaultKind, String)> = Vec::new();
        let c = self.cfg;
        if let Some(err) = input.backend_error {
            found.push((FaultKind::Backend, err.to_owned()));
        }
        for report in input.device_reports {
            found.push(match report {
                DeviceReport::Fault(why) => {
                    (FaultKind::McuFault, format!("the MCU reports: {why}"))
                }
                DeviceReport::Reset(why) => (FaultKind::McuReset, why.clone()),
            });
        }
        // Only a fresh sample tells what is applied now.
        let fresh = input.temp_c.is_some() && input.sample_age_s <= c.stale_after_s;
        match input.device_applied.filter(|_| fresh) {
            Some(applied)
                if (applied.duty_pct - input.applied.duty_pct).abs() > DUTY_TOLERANCE_PCT
                    || applied.fan != input.applied.fan =>
            {
                self.mismatched_checks += 1;
                if self.mismatched_checks >= 2 {
                    found.push((
                        FaultKind::ActuationMismatch,
                        format!(
                            "commanded {:.1} % duty, fan {}; the MCU applies {:.1} % duty, fan {} (for more than one period)",
                            input.applied.duty_pct,
                            on_off(input.applied.fan),
                            applied.duty_pct,
                            on_off(applied.fan)
                        ),
                    ));
                }
            }
            Some(_) => self.mismatched_checks = 0,
            None => {}
        }
        match input.temp_c {
            None => found.push((FaultKind::StaleSample, "no sample from the backend".into())),
            Some(_) if input.sample_age_s > c.stale_after_s => found.push((
                FaultKind::StaleSample,
                format!(
                    "latest sample is {:.2} s old (limit {} s)",
                    input.sample_age_s, c.stale_after_s
                ),
            )),
            Some(t) if !t.is_finite() => found.push((
                FaultKind::SensorInvalid,
                format!("sensor reads {t} (thermistor open or shorted)"),
            )),
            Some(t) if t < c.sensor_min_c || t > c.sensor_max_c => found.push((
                FaultKind::SensorOutOfRange,
                format!(
                    "sensor reads {t:.2} °C, outside {}–{} °C",
                    c.sensor_min_c, c.sensor_max_c
                ),
            )),
            Some(t) => {
                if t > c.max_temp_c {
                    found.push((
                        FaultKind::OverTemperature,
                        format!("{t:.2} °C exceeds the {} °C limit", c.max_temp_c),
                    ));
                }
                self.track_plausibility(input, t, &mut found);
            }
        }
        found
            .into_iter()
            .filter_map(|(kind, detail)| self.latch(kind, input.t_s, detail))
            .collect()
    }

    /// The detectors that need history: stuck sensor, runaway, uncommanded heating.
    fn track_plausibility(
        &mut self,
        input: &SupervisorInput<'_>,
        temp_c: f64,
        found: &mut Vec<(FaultKind, String)>,
    ) {
        let c = self.cfg;
        let t_s = input.t_s;
        let duty = input.applied.duty_pct;

        // Stuck: identical reading while the actuators work.
        let active = duty > 0.0 || input.applied.fan;
        let bits = temp_c.to_bits();
        self.stuck = match self.stuck {
            Some((b, since)) if active && b == bits => {
                if t_s - since >= c.stuck_window_s {
                    found.push((
                        FaultKind::SensorStuck,
                        format!(
                            "reading frozen at {temp_c:.3} °C for {:.0} s while actuated",
                            t_s - since
                        ),
                    ));
                }
                Some((b, since))
            }
            _ if active => Some((bits, t_s)),
            _ => None,
        };

        // Runaway: well below the setpoint, heated hard, no rise.
        let below = input
            .setpoint_c
            .is_some_and(|sp| temp_c < sp - c.runaway_margin_c);
        self.runaway = if below {
            let mut w = self.runaway.unwrap_or_else(|| Window::start(t_s, temp_c));
            w.accumulate(t_s, duty);
            if temp_c >= w.temp0_c + c.runaway_min_rise_c {
                Some(Window::start(t_s, temp_c))
            } else if w.elapsed_s() >= c.runaway_window_s {
                if w.mean_duty_pct() >= c.runaway_min_duty_pct {
                    found.push((
                        FaultKind::HeaterRunaway,
                        format!(
                            "heated at {:.0} % mean duty for {:.0} s but rose only {:.2} °C (need {} °C)",
                            w.mean_duty_pct(),
                            w.elapsed_s(),
                            temp_c - w.temp0_c,
                            c.runaway_min_rise_c
                        ),
                    ));
                }
                Some(Window::start(t_s, temp_c))
            } else {
                Some(w)
            }
        } else {
            None
        };

        // Uncommanded heating: heater off (after a grace period), temperature climbing.
        if duty > 0.0 {
            self.heater_off_since_s = None;
            self.uncommanded = None;
        } else {
            let off_since = *self.heater_off_since_s.get_or_insert(t_s);
            if t_s - off_since >= c.uncommanded_grace_s {
                let mut w = self
                    .uncommanded
                    .unwrap_or_else(|| Window::start(t_s, temp_c));
                w.accumulate(t_s, duty);
                let rise = temp_c - w.temp0_c;
                if rise > c.uncommanded_rise_c {
                    found.push((
                        FaultKind::UncommandedHeating,
                        format!(
                            "rose {rise:.2} °C in {:.0} s with the heater off",
                            w.elapsed_s()
                        ),
                    ));
                }
                self.uncommanded = if w.elapsed_s() >= c.runaway_window_s {
                    Some(Window::start(t_s, temp_c))
                } else {
                    Some(w)
                };
            }
        }
    }
}

fn on_off(on: bool) -> &'static str {
    if on { "on" } else { "off" }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.5;

    fn input(
        t_s: f64,
        temp_c: f64,
        duty_pct: f64,
        setpoint_c: Option<f64>,
    ) -> SupervisorInput<'static> {
        SupervisorInput {
            t_s,
            temp_c: Some(temp_c),
            sample_age_s: 0.0,
            applied: Actuation {
                duty_pct,
                fan: false,
            },
            setpoint_c,
            backend_error: None,
            device_applied: None,
            device_reports: &[],
        }
    }

    fn kinds(faults: &[Fault]) -> Vec<FaultKind> {
        faults.iter().map(|f| f.kind).collect()
    }

    /// Every fault must drive the safe state and stay latched until cleared.
    fn assert_safe_state(s: &Supervisor, kind: FaultKind) {
        assert!(s.is_latched());
        assert!(kinds(s.faults()).contains(&kind), "{:?}", s.faults());
        for a in Action::all() {
            assert_eq!(s.limit_action(a, 50.0), Action::SAFE);
        }
        assert_eq!(
            Action::SAFE.actuation(),
            Actuation {
                duty_pct: 0.0,
                fan: true
            }
        );
    }

    #[test]
    fn healthy_regulation_raises_nothing() {
        let mut s = Supervisor::new(SafetyConfig::default());
        // Heating from 25 to 60 at 2 °C/s then holding with a wobbling reading.
        let mut temp: f64 = 25.0;
        for k in 0..2000 {
            let t = k as f64 * DT;
            let duty = if temp < 60.0 { 100.0 } else { 30.0 };
            temp = (temp + 1.0).min(60.0) + if k % 2 == 0 { 0.03 } else { -0.03 };
            assert!(
                s.check(&input(t, temp, duty, Some(60.0))).is_empty(),
                "tick {k}"
            );
        }
        assert!(!s.is_latched());
    }

    #[test]
    fn over_temperature_latches_until_cleared() {
        let mut s = Supervisor::new(SafetyConfig::default());
        assert_eq!(
            kinds(&s.check(&input(0.0, 80.5, 0.0, None))),
            vec![FaultKind::OverTemperature]
        );
        assert_safe_state(&s, FaultKind::OverTemperature);
        // Back in range: still latched.
        assert!(s.check(&input(0.5, 60.0, 0.0, None)).is_empty());
        assert!(s.is_latched());
        assert_eq!(s.clear().len(), 1);
        assert!(!s.is_latched());
        assert!(s.check(&input(1.0, 60.0, 0.0, None)).is_empty());
        // Still hot after a clear: latches again.
        assert!(!s.check(&input(1.5, 81.0, 0.0, None)).is_empty());
    }

    #[test]
    fn nan_and_rail_readings_are_sensor_faults() {
        for (temp, kind) in [
            (f64::NAN, FaultKind::SensorInvalid),
            (f64::INFINITY, FaultKind::SensorInvalid),
            (-273.15, FaultKind::SensorOutOfRange),
            (400.0, FaultKind::SensorOutOfRange),
        ] {
            let mut s = Supervisor::new(SafetyConfig::default());
            assert_eq!(
                kinds(&s.check(&input(0.0, temp, 0.0, None))),
                vec![kind],
                "{temp}"
            );
            assert_safe_state(&s, kind);
        }
    }

    #[test]
    fn frozen_reading_while_actuated_is_stuck() {
        let mut s = Supervisor::new(SafetyConfig::default());
        let mut latched = Vec::new();
        for k in 0..70 {
            latched.extend(s.check(&input(k as f64 * DT, 42.125, 20.0, Some(42.0))));
        }
        assert_eq!(kinds(&latched), vec![FaultKind::SensorStuck]);
        assert_safe_state(&s, FaultKind::SensorStuck);
        // At idle a constant reading is normal.
        let mut s = Supervisor::new(SafetyConfig::default());
        for k in 0..200 {
            assert!(s.check(&input(k as f64 * DT, 24.0, 0.0, None)).is_empty());
        }
    }

    #[test]
    fn heating_without_rise_is_runaway() {
        let mut s = Supervisor::new(SafetyConfig::default());
        let mut latched = Vec::new();
        for k in 0..50 {
            // 100 % duty, far below setpoint, the reading creeps 0.01 °C per tick.
            let temp = 30.0 + 0.01 * k as f64 + if k % 2 == 0 { 0.02 } else { 0.0 };
            latched.extend(s.check(&input(k as f64 * DT, temp, 100.0, Some(60.0))));
        }
        assert_eq!(kinds(&latched), vec![FaultKind::HeaterRunaway]);
        assert_safe_state(&s, FaultKind::HeaterRunaway);
    }

    #[test]
    fn rising_with_heater_off_is_uncommanded_heating() {
        let mut s = Supervisor::new(SafetyConfig::default());
        let mut latched = Vec::new();
        for k in 0..80 {
            let temp = 30.0 + 0.2 * k as f64 + if k % 2 == 0 { 0.02 } else { 0.0 };
            latched.extend(s.check(&input(k as f64 * DT, temp, 0.0, None)));
        }
        assert_eq!(kinds(&latched), vec![FaultKind::UncommandedHeating]);
        assert_safe_state(&s, FaultKind::UncommandedHeating);
    }

    #[test]
    fn stale_missing_and_backend_errors_fault() {
        let mut s = Supervisor::new(SafetyConfig::default());
        let mut i = input(0.0, 40.0, 0.0, None);
        i.sample_age_s = 5.0;
        assert_eq!(kinds(&s.check(&i)), vec![FaultKind::StaleSample]);
        assert_safe_state(&s, FaultKind::StaleSample);

        let mut s = Supervisor::new(SafetyConfig::default());
        let mut i = input(0.0, 40.0, 0.0, None);
        i.temp_c = None;
        assert_eq!(kinds(&s.check(&i)), vec![FaultKind::StaleSample]);

        let mut s = Supervisor::new(SafetyConfig::default());
        let mut i = input(0.0, 40.0, 0.0, None);
        i.backend_error = Some("serial port vanished");
        assert_eq!(kinds(&s.check(&i)), vec![FaultKind::Backend]);
        assert_safe_state(&s, FaultKind::Backend);
    }

    #[test]
    fn the_mcus_faults_and_resets_latch_their_own_kinds() {
        let mut s = Supervisor::new(SafetyConfig::default());
        let reports = [
            DeviceReport::Fault("firmware over-temperature cutoff".into()),
            DeviceReport::Reset("the MCU restarted".into()),
        ];
        let mut i = input(0.0, 40.0, 0.0, None);
        i.device_reports = &reports;
        assert_eq!(
            kinds(&s.check(&i)),
            vec![FaultKind::McuFault, FaultKind::McuReset]
        );
        assert!(s.faults()[0].detail.contains("over-temperature cutoff"));
        assert_safe_state(&s, FaultKind::McuReset);
    }

    #[test]
    fn an_mcu_that_applies_something_else_for_more_than_a_period_faults() {
        let mut s = Supervisor::new(SafetyConfig::default());
        let heat = |t: f64, applied: Actuation| {
            let mut i = input(t, 40.0 + t * 0.1, 60.0, Some(50.0));
            i.device_applied = Some(applied);
            i
        };
        let same = Actuation {
            duty_pct: 60.0,
            fan: false,
        };
        let other = Actuation {
            duty_pct: 0.0,
            fan: true,
        };
        // One period behind (a command in flight) is normal.
        for k in 0..20 {
            let applied = if k % 3 == 0 { other } else { same };
            assert!(
                s.check(&heat(k as f64 * DT, applied)).is_empty(),
                "tick {k}"
            );
        }
        assert!(s.check(&heat(10.0, other)).is_empty());
        let latched = s.check(&heat(10.5, other));
        assert_eq!(kinds(&latched), vec![FaultKind::ActuationMismatch]);
        assert!(
            latched[0]
                .detail
                .contains("the MCU applies 0.0 % duty, fan on"),
            "{}",
            latched[0].detail
        );
        // A stale sample says nothing about what is applied now.
        let mut s = Supervisor::new(SafetyConfig::default());
        for k in 0..4 {
            let mut i = heat(k as f64 * DT, other);
            i.sample_age_s = 5.0;
            assert!(!kinds(&s.check(&i)).contains(&FaultKind::ActuationMismatch));
        }
    }

    #[test]
    fn envelope_refuses_setpoints_and_cooling_below_it() {
        let s = Supervisor::new(SafetyConfig::default());
        assert!(s.setpoint_allowed(50.0));
        assert!(!s.setpoint_allowed(85.0));
        assert!(!s.setpoint_allowed(20.0));
        assert!(!s.setpoint_allowed(f64::NAN));
        assert_eq!(s.limit_action(Action::FAN_ON, 24.0), Action::OFF);
        assert_eq!(s.limit_action(Action::FAN_ON, 40.0), Action::FAN_ON);
    }
}
