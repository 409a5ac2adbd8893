//! The paper's grasp procedure (its Fig. 11) as a synchronous state machine,
//! and the small async driver that connects it to the control engine.
//!
//! Heat to `start_c`; wait until five consecutive samples are within ±0.5 °C
//! (engine time, at most `settle_timeout_s`); hold `hold_s` of engine time and
//! reach a verdict — in simulation from the grasp model on every sample of the
//! hold, on hardware from an observer within a (wall-clock) timeout. Not held →
//! `+step_c` and again, up to `max_c`. A fault of the loop ends the procedure.
//!
//! Every spring of the gripper takes part: the setpoints are stepped together,
//! the attempt settles when every spring is inside the band, the hold's mean
//! is over all springs, the grasp model judges the squeeze of the springs
//! together ([`GraspModel::verdict_of`]), and a fault on any spring ends it.
//!
//! [`GraspRun`] is the procedure: it is fed ticks (one telemetry sample per
//! spring) and verdicts and
//! answers with [`Step`]s, knowing nothing of time, tasks, HTTP or the
//! database — like `ControlCore::tick`, so it is tested in lockstep against a
//! real core. [`drive`] plays it against the engine and tells a [`Progress`]
//! (the job runner persists and announces it) what happened; it stops when its
//! `cancel` signal turns true.

use super::{GraspModel, GraspObject, Verdict};
use crate::engine::{EngineEvent, EngineHandle, EngineState, TelemetrySample};
use std::collections::VecDeque;
use tokio::sync::{broadcast, oneshot, watch};

/// Consecutive samples within [`SETTLED_BAND_C`] that count as settled.
pub const SETTLED_SAMPLES: u32 = 5;
/// Half-width of the settling band around the attempt's temperature.
pub const SETTLED_BAND_C: f64 = 0.5;

/// The procedure's parameters (a grasp job's spec, validated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Procedure {
    pub start_c: f64,
    pub step_c: f64,
    /// Engine seconds (wall seconds × the daemon's `speed`).
    pub hold_s: f64,
    pub max_c: f64,
    /// Engine seconds.
    pub settle_timeout_s: f64,
}

/// How verdicts are reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VerdictSource {
    Simulated(GraspModel),
    /// A person, camera or scale answers within `timeout_s` wall seconds.
    Observer {
        timeout_s: f64,
    },
}

/// How a procedure ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Held at this temperature.
    Held(f64),
    Failed(String),
    Cancelled,
}

/// What the procedure asks of whoever drives it, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Command this setpoint.
    SetSetpoint(f64),
    /// The first tick at the attempt's setpoint arrived: the attempt began
    /// (in each spring's engine run, in spring order).
    AttemptStarted {
        temp_c: f64,
        t_s: f64,
        runs: Vec<Option<u64>>,
    },
    /// The hold is over: ask the observer, then call [`GraspRun::on_verdict`].
    AskObserver { timeout_s: f64 },
    /// The attempt ended with this verdict (`None`: the observer gave none in time).
    AttemptFinished {
        verdict: Option<Verdict>,
        mean_temp_c: Option<f64>,
        t_s: f64,
    },
    /// The procedure is over.
    Finished(Outcome),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// The setpoint is commanded; no sample has shown it yet.
    Commanded,
    Settling {
        since_t_s: f64,
        inside: u32,
    },
    Holding {
        since_t_s: f64,
        sum_c: f64,
        n: usize,
    },
    AwaitingVerdict {
        mean_temp_c: Option<f64>,
    },
    Done,
}

/// One grasp procedure for one object, fed samples and verdicts.
#[derive(Debug, Clone)]
pub struct GraspRun {
    procedure: Procedure,
    object: GraspObject,
    source: VerdictSource,
    temp_c: f64,
    phase: Phase,
    last_t_s: Option<f64>,
}

impl GraspRun {
    /// The procedure and the steps that begin it.
    pub fn start(
        procedure: Procedure,
        object: GraspObject,
        source: VerdictSource,
    ) -> (GraspRun, Vec<Step>) {
        let temp_c = procedure.start_c;
        let run = GraspRun {
            procedure,
            object,
            source,
            temp_c,
            phase: Phase::Commanded,
            last_t_s: None,
        };
        (run, vec![Step::SetSetpoint(temp_c)])
    }

    /// Engine time of the last sample this procedure used.
    pub fn last_t_s(&self) -> Option<f64> {
        self.last_t_s
    }

    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    fn finish(&mut self, outcome: Outcome) -> Vec<Step> {
        self.phase = Phase::Done;
        vec![Step::Finished(outcome)]
    }

    /// One telemetry sample of a one-spring loop.
    pub fn on_sample(&mut self, s: &TelemetrySample) -> Vec<Step> {
        self.on_tick(std::slice::from_ref(s))
    }

    /// One tick of the loop: a sample of every spring, at the same engine time.
    pub fn on_tick(&mut self, tick: &[TelemetrySample]) -> Vec<Step> {
        let Some(first) = tick.first() else {
            return Vec::new();
        };
        if self.phase == Phase::Done {
            return Vec::new();
        }
        let t_s = first.t_s;
        if let Some(faulted) = tick.iter().find(|s| s.state == EngineState::Fault) {
            self.last_t_s = Some(t_s);
            let spring = if tick.len() > 1 {
                format!("spring {}: ", faulted.spring)
            } else {
                String::new()
            };
            return self.finish(Outcome::Failed(format!(
                "fault: {spring}{}",
                describe_faults(&faulted.faults)
            )));
        }
        // Samples from before the attempt's setpoint reached the loop (or
        // queued while an observer was asked) are not the attempt's.
        if tick.iter().any(|s| s.setpoint_c != Some(self.temp_c)) {
            return Vec::new();
        }
        self.last_t_s = Some(t_s);
        let n = tick.len() as f64;
        let mean_c = tick.iter().map(|s| s.temp_c).sum::<f64>() / n;
        let p = self.procedure;
        match self.phase {
            Phase::Commanded => {
                self.phase = Phase::Settling {
                    since_t_s: t_s,
                    inside: 0,
                };
                let mut steps = vec![Step::AttemptStarted {
                    temp_c: self.temp_c,
                    t_s,
                    runs: tick.iter().map(|s| s.run).collect(),
                }];
                steps.extend(self.on_tick(tick));
                steps
            }
            Phase::Settling { since_t_s, inside } => {
                let within = tick
                    .iter()
                    .all(|s| (s.temp_c - self.temp_c).abs() <= SETTLED_BAND_C);
                let inside = if within { inside + 1 } else { 0 };
                if inside >= SETTLED_SAMPLES {
                    self.phase = Phase::Holding {
                        since_t_s: t_s,
                        sum_c: 0.0,
                        n: 0,
                    };
                    Vec::new()
                } else if t_s - since_t_s > p.settle_timeout_s {
                    let why = format!(
                        "the spring did not reach {} °C within {} s",
                        self.temp_c, p.settle_timeout_s
                    );
                    self.finish(Outcome::Failed(why))
                } else {
                    self.phase = Phase::Settling { since_t_s, inside };
                    Vec::new()
                }
            }
            Phase::Holding {
                since_t_s,
                sum_c,
                n,
            } => {
                let (sum_c, n) = (sum_c + mean_c, n + 1);
                let mean = Some(sum_c / n as f64);
                if let VerdictSource::Simulated(model) = self.source {
                    let temps: Vec<f64> = tick.iter().map(|s| s.temp_c).collect();
                    let verdict = model.verdict_of(&self.object, &temps);
                    if verdict != Verdict::Held {
                        return self.verdict_reached(Some(verdict), mean, t_s);
                    }
                }
                if t_s - since_t_s < p.hold_s {
                    self.phase = Phase::Holding {
                        since_t_s,
                        sum_c,
                        n,
                    };
                    return Vec::new();
                }
                match self.source {
                    VerdictSource::Simulated(_) => {
                        self.verdict_reached(Some(Verdict::Held), mean, t_s)
                    }
                    VerdictSource::Observer { timeout_s } => {
                        self.phase = Phase::AwaitingVerdict { mean_temp_c: mean };
                        vec![Step::AskObserver { timeout_s }]
                    }
                }
            }
            // The setpoint is held while the observer decides.
            Phase::AwaitingVerdict { .. } | Phase::Done => Vec::new(),
        }
    }

    /// The observer's answer (`None`: none before the timeout) at engine time `t_s`.
    pub fn on_verdict(&mut self, held: Option<bool>, t_s: f64) -> Vec<Step> {
        let Phase::AwaitingVerdict { mean_temp_c } = self.phase else {
            return Vec::new();
        };
        self.last_t_s = Some(t_s);
        let verdict = held.map(|h| if h { Verdict::Held } else { Verdict::Slipped });
        self.verdict_reached(verdict, mean_temp_c, t_s)
    }

    fn verdict_reached(
        &mut self,
        verdict: Option<Verdict>,
        mean_temp_c: Option<f64>,
        t_s: f64,
    ) -> Vec<Step> {
        let mut steps = vec![Step::AttemptFinished {
            verdict,
            mean_temp_c,
            t_s,
        }];
        let t = self.temp_c;
        let outcome = match verdict {
            Some(Verdict::Held) => Outcome::Held(t),
            Some(Verdict::Crushed) => {
                Outcome::Failed(format!("{} crushed at {t} °C", self.object.name))
            }
            None => Outcome::Failed("no verdict from the observer before the timeout".into()),
            Some(Verdict::Slipped) => {
                let next = t + self.procedure.step_c;
                if next > self.procedure.max_c + 1e-9 {
                    Outcome::Failed(format!("not held up to max_c {} °C", self.procedure.max_c))
                } else {
                    self.temp_c = next;
                    self.phase = Phase::Commanded;
                    steps.push(Step::SetSetpoint(next));
                    return steps;
                }
            }
        };
        steps.extend(self.finish(outcome));
        steps
    }
}

/// What the driver reports as the procedure goes.
pub trait Progress {
    /// An attempt at `temp_c` began at engine time `t_s`, in each spring's engine run `runs`.
    fn attempt_started(
        &mut self,
        temp_c: f64,
        t_s: f64,
        runs: Vec<Option<u64>>,
    ) -> impl Future<Output = ()> + Send;
    /// The hold is over and an observer's verdict is awaited: the receiver gets it.
    fn awaiting_verdict(&mut self) -> impl Future<Output = oneshot::Receiver<bool>> + Send;
    /// The attempt ended at engine time `t_s` with this verdict (`None`: the observer gave none in time).
    fn attempt_finished(
        &mut self,
        verdict: Option<Verdict>,
        mean_temp_c: Option<f64>,
        t_s: f64,
    ) -> impl Future<Output = ()> + Send;
}

/// Play `run` against the engine until it is over or `cancel` turns true.
/// Returns the outcome and the engine time of the last sample it used.
pub async fn drive(
    mut run: GraspRun,
    first: Vec<Step>,
    engine: &EngineHandle,
    progress: &mut impl Progress,
    mut cancel: watch::Receiver<bool>,
) -> (Outcome, Option<f64>) {
    let mut events = engine.subscribe();
    let mut steps: VecDeque<Step> = first.into();
    // The loop publishes a sample per spring, in spring order, every tick.
    let springs = engine.springs().len();
    let mut tick: Vec<TelemetrySample> = Vec::with_capacity(springs);
    loop {
        while let Some(step) = steps.pop_front() {
            match step {
                Step::SetSetpoint(t) => {
                    if let Err(e) = engine.set_setpoint(Some(t)).await {
                        let why = format!("setpoint {t} °C refused: {e}");
                        return (Outcome::Failed(why), run.last_t_s());
                    }
                }
                Step::AttemptStarted { temp_c, t_s, runs } => {
                    progress.attempt_started(temp_c, t_s, runs).await
                }
                Step::AskObserver { timeout_s } => {
                    let rx = progress.awaiting_verdict().await;
                    let wait = std::time::Duration::from_secs_f64(timeout_s);
                    let held = tokio::select! {
                        _ = cancel.wait_for(|c| *c) => return (Outcome::Cancelled, run.last_t_s()),
                        r = tokio::time::timeout(wait, rx) => r.ok().and_then(Result::ok),
                    };
                    let now = engine.latest_t_s().or(run.last_t_s()).unwrap_or(0.0);
                    // What queued up while the observer decided is stale.
                    events = events.resubscribe();
                    tick.clear();
                    steps.extend(run.on_verdict(held, now));
                }
                Step::AttemptFinished {
                    verdict,
                    mean_temp_c,
                    t_s,
                } => progress.attempt_finished(verdict, mean_temp_c, t_s).await,
                Step::Finished(outcome) => return (outcome, run.last_t_s()),
            }
        }
        let event = tokio::select! {
            _ = cancel.wait_for(|c| *c) => return (Outcome::Cancelled, run.last_t_s()),
            e = events.recv() => e,
        };
        match event {
            Ok(EngineEvent::Sample(s)) => {
                // A tick whose first samples were lost to a lag is incomplete: dropped.
                if tick.first().is_some_and(|f| f.t_s != s.t_s) {
                    tick.clear();
                }
                tick.push(s);
                if tick.len() == springs {
                    steps.extend(run.on_tick(&tick));
                    tick.clear();
                }
            }
            Ok(_) => {}
            Err(broadcast::error::RecvError::Lagged(_)) => tick.clear(),
            Err(broadcast::error::RecvError::Closed) => {
                return (
                    Outcome::Failed("control engine stopped".into()),
                    run.last_t_s(),
                );
            }
        }
    }
}

fn describe_faults(faults: &[crate::safety::Fault]) -> String {
    let v: Vec<String> = faults
        .iter()
        .map(|f| format!("{} ({})", f.kind, f.detail))
        .collect();
    if v.is_empty() {
        "latched fault".into()
    } else {
        v.join("; ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::catalog;

    fn object(name: &str) -> GraspObject {
        catalog().into_iter().find(|o| o.name == name).unwrap()
    }

    fn sample(t_s: f64, setpoint_c: f64, temp_c: f64) -> TelemetrySample {
        TelemetrySample {
            t_s,
            setpoint_c: Some(setpoint_c),
            temp_c,
            action: crate::actions::Action::OFF,
            duty_pct: 0.0,
            fan: false,
            controller: crate::control::ControllerKind::Pid,
            state: EngineState::Regulating,
            tick_latency_s: 0.0,
            tick_lateness_s: 0.0,
            faults: Vec::new(),
            spring: "default".into(),
            experiment: None,
            run: Some(1),
        }
    }

    const P: Procedure = Procedure {
        start_c: 40.0,
        step_c: 1.0,
        hold_s: 10.0,
        max_c: 42.0,
        settle_timeout_s: 100.0,
    };

    /// The procedure against a real control core on the nominal plant, in
    /// lockstep: every step it asks for is applied before the next tick.
    fn play(object: GraspObject, p: Procedure) -> (Vec<Step>, Vec<TelemetrySample>) {
        use crate::control::{Pid, PidConfig};
        use crate::engine::{ControlCore, CoreConfig, SimBackend};
        use crate::plant::PlantParams;
        use crate::safety::SafetyConfig;
        let period_s = CoreConfig::default().period_s;
        let mut core = ControlCore::new(
            CoreConfig::default(),
            Box::new(SimBackend::new(PlantParams::nominal(), 1)),
            Box::new(Pid::new(PidConfig::default())),
            SafetyConfig::default(),
        );
        let (mut run, first) =
            GraspRun::start(p, object, VerdictSource::Simulated(GraspModel::default()));
        let mut all = Vec::new();
        let mut samples = Vec::new();
        let mut pending: VecDeque<Step> = first.into();
        for k in 0..5000 {
            while let Some(step) = pending.pop_front() {
                if let Step::SetSetpoint(t) = step {
                    core.set_setpoint(Some(t)).unwrap();
                }
                all.push(step);
            }
            if run.is_done() {
                break;
            }
            let tick = core.tick(k as f64 * period_s);
            pending.extend(run.on_sample(&tick.sample));
            samples.push(tick.sample);
        }
        (all, samples)
    }

    #[test]
    fn an_object_that_slips_gets_one_degree_more_until_it_is_held() {
        let p = Procedure { max_c: 60.0, ..P };
        let (steps, samples) = play(object("plug_socket"), p);
        let started: Vec<f64> = steps
            .iter()
            .filter_map(|s| match s {
                Step::AttemptStarted { temp_c, .. } => Some(*temp_c),
                _ => None,
            })
            .collect();
        let verdicts: Vec<Option<Verdict>> = steps
            .iter()
            .filter_map(|s| match s {
                Step::AttemptFinished { verdict, .. } => Some(*verdict),
                _ => None,
            })
            .collect();
        assert!(started.len() >= 2, "{steps:?}");
        assert_eq!(started.len(), verdicts.len());
        for (i, t) in started.iter().enumerate() {
            assert_eq!(*t, 40.0 + i as f64, "one degree at a time");
        }
        assert_eq!(verdicts.last(), Some(&Some(Verdict::Held)));
        assert!(
            verdicts[..verdicts.len() - 1]
                .iter()
                .all(|v| *v == Some(Verdict::Slipped))
        );
        let Some(Step::Finished(Outcome::Held(t))) = steps.last() else {
            panic!("{steps:?}");
        };
        assert_eq!(*t, *started.last().unwrap());
        // Each attempt begins on the first sample at its setpoint and the hold lasts hold_s.
        let times: Vec<(f64, f64)> = steps
            .iter()
            .filter_map(|s| match s {
                Step::AttemptStarted { t_s, .. } => Some((*t_s, f64::NAN)),
                _ => None,
            })
            .collect();
        for (t_s, _) in times {
            let s = samples.iter().find(|s| s.t_s == t_s).unwrap();
            let before = samples.iter().rev().find(|x| x.t_s < t_s);
            assert!(before.is_none_or(|b| b.setpoint_c != s.setpoint_c));
        }
    }

    #[test]
    fn a_fragile_object_heated_too_far_is_crushed_and_the_procedure_fails() {
        // The grape crushes well below 60 °C; starting there, the first hold crushes it.
        let p = Procedure {
            start_c: 60.0,
            max_c: 62.0,
            ..P
        };
        let (steps, _) = play(object("grape"), p);
        assert!(
            matches!(
                steps.last(),
                Some(Step::Finished(Outcome::Failed(why))) if why.contains("crushed")
            ),
            "{steps:?}"
        );
    }

    #[test]
    fn not_held_up_to_max_c_fails_without_exceeding_it() {
        let heavy = GraspObject {
            mass_g: 900.0,
            friction: 0.1,
            ..object("acetone_bottle")
        };
        let (steps, _) = play(heavy, P);
        let setpoints: Vec<f64> = steps
            .iter()
            .filter_map(|s| match s {
                Step::SetSetpoint(t) => Some(*t),
                _ => None,
            })
            .collect();
        assert_eq!(setpoints, vec![40.0, 41.0, 42.0]);
        assert!(matches!(
            steps.last(),
            Some(Step::Finished(Outcome::Failed(why))) if why.contains("max_c 42")
        ));
    }

    #[test]
    fn samples_before_the_setpoint_reaches_the_loop_are_not_the_attempts() {
        let (mut run, _) = GraspRun::start(
            P,
            object("grape"),
            VerdictSource::Observer { timeout_s: 1.0 },
        );
        let mut stale = sample(0.0, 35.0, 40.0);
        stale.setpoint_c = None;
        assert!(run.on_sample(&stale).is_empty());
        assert!(run.on_sample(&sample(1.0, 35.0, 40.0)).is_empty());
        assert_eq!(
            run.on_sample(&sample(2.0, 40.0, 30.0)),
            vec![Step::AttemptStarted {
                temp_c: 40.0,
                t_s: 2.0,
                runs: vec![Some(1)]
            }]
        );
    }

    #[test]
    fn an_observer_is_asked_after_the_hold_and_its_answer_decides() {
        let (mut run, _) = GraspRun::start(
            P,
            object("grape"),
            VerdictSource::Observer { timeout_s: 5.0 },
        );
        let mut steps = Vec::new();
        for k in 0..40 {
            steps.extend(run.on_sample(&sample(k as f64, 40.0, 40.25)));
        }
        // Settled after 5 samples (t = 4), held 10 s → asked at t = 14, nothing after.
        assert_eq!(steps.last(), Some(&Step::AskObserver { timeout_s: 5.0 }));
        assert_eq!(steps.len(), 2);
        let steps = run.on_verdict(Some(false), 20.0);
        assert_eq!(
            steps,
            vec![
                Step::AttemptFinished {
                    verdict: Some(Verdict::Slipped),
                    mean_temp_c: Some(40.25),
                    t_s: 20.0
                },
                Step::SetSetpoint(41.0),
            ]
        );
        // Samples at the old setpoint do not start the next attempt.
        assert!(run.on_sample(&sample(21.0, 40.0, 40.25)).is_empty());
        let mut steps = run.on_sample(&sample(22.0, 41.0, 40.2));
        for k in 23..60 {
            steps.extend(run.on_sample(&sample(k as f64, 41.0, 41.0)));
        }
        assert_eq!(steps.last(), Some(&Step::AskObserver { timeout_s: 5.0 }));
        let end = run.on_verdict(None, 70.0);
        assert!(
            matches!(end.last(), Some(Step::Finished(Outcome::Failed(w))) if w.contains("timeout"))
        );
        assert!(run.is_done());
    }

    #[test]
    fn a_fault_or_a_settle_timeout_ends_the_procedure() {
        let (mut run, _) = GraspRun::start(
            P,
            object("grape"),
            VerdictSource::Simulated(GraspModel::default()),
        );
        let mut faulted = sample(3.0, 40.0, 80.0);
        faulted.state = EngineState::Fault;
        assert!(matches!(
            run.on_sample(&faulted).last(),
            Some(Step::Finished(Outcome::Failed(w))) if w.starts_with("fault")
        ));
        let (mut run, _) = GraspRun::start(
            P,
            object("grape"),
            VerdictSource::Simulated(GraspModel::default()),
        );
        let mut last = Vec::new();
        for k in 0..=102 {
            last = run.on_sample(&sample(k as f64, 40.0, 30.0));
            if !last.is_empty() && k > 0 {
                break;
            }
        }
        assert!(
            matches!(last.last(), Some(Step::Finished(Outcome::Failed(w))) if w.contains("did not reach 40")),
            "{last:?}"
        );
        assert_eq!(run.last_t_s(), Some(101.0));
    }
}
