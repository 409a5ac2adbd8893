//! Every spring of the gripper, ticked together.
//!
//! The paper's gripper has a spring per jaw, each in its own chamber with its
//! own thermistor, heater and fans. A [`Gripper`] is one [`ControlCore`] per
//! spring — its own backend channel, controller, observation and supervisor —
//! ticked one after the other in the same control period on the control
//! thread, and the one rule that spans them: under [`FaultScope::Gripper`]
//! (the default) a fault latched by any spring's supervisor puts every spring
//! in the safe state within the same tick, each naming the spring that
//! tripped ([`FaultKind::OtherSpring`]). A gripper with one jaw hot still
//! grips.
//!
//! Like [`ControlCore::tick`], [`Gripper::tick`] is synchronous: the async
//! engine ([`super::Engine`]) paces it, tests drive it in lockstep.

use super::core::{ClearRefused, ControlCore, SetpointRejected, Tick};
use crate::safety::FaultKind;
use serde::{Deserialize, Serialize};

/// How far one spring's fault reaches.
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum FaultScope {
    /// A fault on any spring puts every spring in the safe state (default).
    #[default]
    Gripper,
    /// Only the spring that faulted goes safe; the others keep regulating.
    Spring,
}

/// Which springs a command is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Springs {
    All,
    One(usize),
}

/// A set of springs that cannot be a gripper.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GripperError {
    #[error("a gripper needs at least one spring")]
    Empty,
    #[error("two springs are named {0:?}: names must be unique")]
    DuplicateName(String),
}

/// The springs and the fault rule between them.
pub struct Gripper {
    springs: Vec<ControlCore>,
    scope: FaultScope,
}

impl From<ControlCore> for Gripper {
    fn from(core: ControlCore) -> Gripper {
        Gripper {
            springs: vec![core],
            scope: FaultScope::Gripper,
        }
    }
}

impl Gripper {
    /// Springs in channel order; each core's name (its supervisor's) must be unique.
    pub fn new(springs: Vec<ControlCore>, scope: FaultScope) -> Result<Gripper, GripperError> {
        if springs.is_empty() {
            return Err(GripperError::Empty);
        }
        for (i, s) in springs.iter().enumerate() {
            if springs[..i].iter().any(|o| o.name() == s.name()) {
                return Err(GripperError::DuplicateName(s.name().to_owned()));
            }
        }
        Ok(Gripper { springs, scope })
    }

    pub fn springs(&self) -> &[ControlCore] {
        &self.springs
    }

    pub fn spring_mut(&mut self, index: usize) -> Option<&mut ControlCore> {
        self.springs.get_mut(index)
    }

    pub fn into_springs(self) -> Vec<ControlCore> {
        self.springs
    }

    pub fn len(&self) -> usize {
        self.springs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.springs.is_empty()
    }

    pub fn scope(&self) -> FaultScope {
        self.scope
    }

    /// The springs a target names (an index past the end names none: the
    /// engine's handle refuses one before it reaches the loop).
    fn targets(&self, target: Springs) -> std::ops::Range<usize> {
        let n = self.springs.len();
        match target {
            Springs::All => 0..n,
            Springs::One(i) => i.min(n)..(i + 1).min(n),
        }
    }

    /// Set (or clear) the setpoint of the targeted springs: all of them or none
    /// (each spring's envelope is checked before any is changed).
    pub fn set_setpoint(
        &mut self,
        target: Springs,
        setpoint_c: Option<f64>,
    ) -> Result<(), SetpointRejected> {
        let range = self.targets(target);
        for core in &self.springs[range.clone()] {
            core.check_setpoint(setpoint_c)?;
        }
        for core in &mut self.springs[range] {
            core.set_setpoint(setpoint_c)?;
        }
        Ok(())
    }

    /// Clear every spring's latched faults, or none: refused while any
    /// spring's backend is unhealthy (a fault elsewhere would only latch the
    /// others again).
    pub fn clear_faults(&mut self) -> Result<Vec<crate::safety::Fault>, ClearRefused> {
        for core in &self.springs {
            if let Some(reason) = core.clear_blocker() {
                return Err(ClearRefused {
                    reason: if self.springs.len() > 1 {
                        format!("spring {}: {reason}", core.name())
                    } else {
                        reason
                    },
                });
            }
        }
        let mut cleared = Vec::new();
        for core in &mut self.springs {
            cleared.extend(core.clear_faults()?);
        }
        Ok(cleared)
    }

    /// Leave every spring safe: heater off, fan on.
    pub fn enter_safe_state(&mut self) {
        for core in &mut self.springs {
            core.enter_safe_state();
        }
    }

    /// One control period for every spring, in channel order, then the fault
    /// rule: under [`FaultScope::Gripper`] a spring whose supervisor latched a
    /// fault of its own puts every other spring in the safe state now.
    pub fn tick(&mut self, t_s: f64) -> Vec<Tick> {
        let mut ticks: Vec<Tick> = self.springs.iter_mut().map(|c| c.tick(t_s)).collect();
        if self.scope == FaultScope::Spring || self.springs.len() < 2 {
            return ticks;
        }
        // The springs whose own supervisor holds a fault (not one passed on by another spring).
        let tripped: Vec<(String, String)> = self
            .springs
            .iter()
            .filter_map(|c| {
                let own: Vec<&str> = c
                    .supervisor()
                    .faults()
                    .iter()
                    .filter(|f| f.kind != FaultKind::OtherSpring)
                    .map(|f| f.kind.as_str())
                    .collect();
                (!own.is_empty()).then(|| (c.name().to_owned(), own.join(", ")))
            })
            .collect();
        if tripped.is_empty() {
            return ticks;
        }
        let detail = format!(
            "{} latched: every spring is held safe (fault_scope = \"gripper\")",
            tripped
                .iter()
                .map(|(name, kinds)| format!("spring {name} ({kinds})"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        for (core, tick) in self.springs.iter_mut().zip(&mut ticks) {
            if tripped.iter().any(|(n, _)| n == core.name()) {
                continue;
            }
            core.hold_safe(tick, FaultKind::OtherSpring, detail.clone());
        }
        ticks
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::control::{Pid, PidConfig};
    use crate::engine::EngineState;
    use crate::engine::backend::{Backend, BackendError, BackendKind, Sample, SimTruth};
    use crate::engine::core::CoreConfig;
    use crate::engine::sim_backend::SimChannel;
    use crate::plant::{Plant, PlantParams};
    use crate::safety::SafetyConfig;

    /// A simulated spring whose thermistor comes off at `breaks_at_s` (reads NaN from then on).
    struct Breaking {
        inner: SimChannel,
        breaks_at_s: f64,
    }

    impl Backend for Breaking {
        fn kind(&self) -> BackendKind {
            BackendKind::Sim
        }
        fn poll(&mut self, t_s: f64) -> Result<Option<Sample>, BackendError> {
            let s = self.inner.poll(t_s)?;
            Ok(s.map(|s| Sample {
                temp_c: if t_s >= self.breaks_at_s {
                    f64::NAN
                } else {
                    s.temp_c
                },
                ..s
            }))
        }
        fn actuate(&mut self, a: crate::actions::Actuation) -> Result<(), BackendError> {
            self.inner.actuate(a)
        }
        fn truth(&self) -> Option<SimTruth> {
            self.inner.truth()
        }
    }

    fn pair(scope: FaultScope, right_breaks_at_s: f64) -> Gripper {
        let plants = vec![
            Plant::new(PlantParams::nominal(), 1),
            Plant::new(PlantParams::nominal(), 2),
        ];
        let mut channels = SimChannel::set(plants).into_iter();
        let (left, right) = (channels.next().unwrap(), channels.next().unwrap());
        let core = |backend: Box<dyn Backend>, name: &str| {
            ControlCore::new(
                CoreConfig::default(),
                backend,
                Box::new(Pid::new(PidConfig::default())),
                SafetyConfig::default(),
            )
            .with_name(name)
        };
        let right = Breaking {
            inner: right,
            breaks_at_s: right_breaks_at_s,
        };
        Gripper::new(
            vec![core(Box::new(left), "left"), core(Box::new(right), "right")],
            scope,
        )
        .unwrap()
    }

    /// Tick from `from_s` for `seconds`; the last tick.
    fn run(g: &mut Gripper, from_s: f64, seconds: f64) -> Vec<Tick> {
        let mut last = Vec::new();
        let mut t = from_s;
        while t < from_s + seconds {
            last = g.tick(t);
            t += 0.5;
        }
        last
    }

    #[test]
    fn springs_hold_their_own_setpoints_and_the_all_springs_setpoint_moves_both() {
        let mut g = pair(FaultScope::Gripper, f64::INFINITY);
        g.set_setpoint(Springs::One(0), Some(40.0)).unwrap();
        g.set_setpoint(Springs::One(1), Some(55.0)).unwrap();
        let ticks = run(&mut g, 0.0, 300.0);
        let temps: Vec<f64> = ticks.iter().map(|t| t.sample.temp_c).collect();
        assert!(
            (temps[0] - 40.0).abs() < 0.5 && (temps[1] - 55.0).abs() < 0.5,
            "{temps:?}"
        );
        assert_eq!(
            ticks
                .iter()
                .map(|t| t.sample.spring.as_str())
                .collect::<Vec<_>>(),
            ["left", "right"]
        );
        // Each spring's run is its own, numbered by its own core.
        assert_eq!((ticks[0].run, ticks[1].run), (Some(1), Some(1)));
        g.set_setpoint(Springs::All, Some(48.0)).unwrap();
        let ticks = run(&mut g, 300.0, 300.0);
        for t in &ticks {
            assert_eq!(t.sample.setpoint_c, Some(48.0));
            assert!((t.sample.temp_c - 48.0).abs() < 0.5, "{:?}", t.sample);
        }
        // All or none: a setpoint outside the envelope changes neither.
        assert!(g.set_setpoint(Springs::All, Some(95.0)).is_err());
        assert_eq!(g.springs()[0].setpoint_c(), Some(48.0));
    }

    #[test]
    fn a_fault_on_one_spring_puts_both_in_the_safe_state_in_the_same_tick() {
        let mut g = pair(FaultScope::Gripper, 100.0);
        g.set_setpoint(Springs::All, Some(50.0)).unwrap();
        run(&mut g, 0.0, 100.0);
        let ticks = g.tick(100.0);
        let right = &ticks[1];
        assert_eq!(right.sample.state, EngineState::Fault);
        assert_eq!(right.new_faults[0].kind, FaultKind::SensorInvalid);
        assert_eq!(right.new_faults[0].spring, "right");
        let left = &ticks[0];
        assert_eq!(left.sample.state, EngineState::Fault);
        assert_eq!(left.sample.action, Action::SAFE);
        let passed = &left.new_faults[0];
        assert_eq!(
            (passed.kind, passed.spring.as_str()),
            (FaultKind::OtherSpring, "left")
        );
        assert!(
            passed.detail.contains("spring right (sensor_invalid)"),
            "{}",
            passed.detail
        );
        let row = left.row.expect("the run goes on");
        assert_eq!(
            (row.duty_pct, row.fan),
            (0.0, true),
            "the row records the safe state"
        );
        // A simulator always reports healthy, so the clear is taken — and the broken
        // thermistor latches both springs again at the next tick.
        g.clear_faults().unwrap();
        let again = g.tick(100.5);
        assert!(again.iter().all(|t| t.sample.state == EngineState::Fault));
    }

    #[test]
    fn with_the_spring_scope_the_other_spring_keeps_regulating() {
        let mut g = pair(FaultScope::Spring, 100.0);
        g.set_setpoint(Springs::All, Some(50.0)).unwrap();
        let ticks = run(&mut g, 0.0, 200.0);
        assert_eq!(ticks[1].sample.state, EngineState::Fault);
        assert_eq!(ticks[0].sample.state, EngineState::Regulating);
        assert!((ticks[0].sample.temp_c - 50.0).abs() < 0.5);
    }

    #[test]
    fn names_must_be_unique_and_a_gripper_has_a_spring() {
        assert_eq!(
            Gripper::new(Vec::new(), FaultScope::Gripper).err(),
            Some(GripperError::Empty)
        );
        let g = pair(FaultScope::Gripper, f64::INFINITY);
        let mut springs = g.into_springs();
        let right = springs.pop().unwrap().with_name("left");
        springs.push(right);
        assert_eq!(
            Gripper::new(springs, FaultScope::Gripper).err(),
            Some(GripperError::DuplicateName("left".into()))
        );
    }
}
