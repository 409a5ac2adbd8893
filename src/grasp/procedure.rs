//! The paper's grasp procedure (its Fig. 11), driving the control engine.
//!
//! Heat to `start_c`; wait until five consecutive samples are within ±0.5 °C
//! (engine time, at most `settle_timeout_s`); hold `hold_s` and reach a
//! verdict — in simulation from the grasp model on every tick of the hold, on
//! hardware from an observer within a timeout. Not held → `+step_c` and again,
//! up to `max_c`. A fault of the loop ends the procedure.
//!
//! The procedure knows nothing of HTTP or the database: what it does is told
//! to a [`Progress`] (the job runner persists and announces it), and it stops
//! when its `cancel` signal turns true.

use super::{GraspModel, GraspObject, Verdict};
use crate::engine::{EngineEvent, EngineHandle, EngineState, TelemetrySample};
use tokio::sync::{broadcast, oneshot, watch};

/// The procedure's parameters (a grasp job's spec, validated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Procedure {
    pub start_c: f64,
    pub step_c: f64,
    pub hold_s: f64,
    pub max_c: f64,
    pub settle_timeout_s: f64,
}

/// How verdicts are reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VerdictSource {
    Simulated(GraspModel),
    Observer { timeout_s: f64 },
}

/// How a procedure ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Held at this temperature; the setpoint stays there.
    Held(f64),
    Failed(String),
    Cancelled,
}

/// What the procedure reports as it goes.
pub trait Progress {
    /// An attempt at `temp_c` begins.
    fn attempt_started(&mut self, temp_c: f64) -> impl Future<Output = ()> + Send;
    /// The hold is over and an observer's verdict is awaited: the receiver gets it.
    fn awaiting_verdict(&mut self) -> impl Future<Output = oneshot::Receiver<bool>> + Send;
    /// The attempt ended with this verdict (`None`: the observer gave none in time).
    fn attempt_finished(
        &mut self,
        verdict: Option<Verdict>,
        mean_temp_c: Option<f64>,
    ) -> impl Future<Output = ()> + Send;
}

impl Procedure {
    /// Run it for `object` until held, failed or cancelled.
    pub async fn run(
        &self,
        object: &GraspObject,
        engine: &EngineHandle,
        source: VerdictSource,
        progress: &mut impl Progress,
        mut cancel: watch::Receiver<bool>,
    ) -> Outcome {
        let mut events = engine.subscribe();
        let mut temp = self.start_c;
        while temp <= self.max_c + 1e-9 {
            progress.attempt_started(temp).await;
            if let Err(e) = engine.set_setpoint(Some(temp)).await {
                return Outcome::Failed(format!("setpoint {temp} °C refused: {e}"));
            }
            if let Err(outcome) = self.settle(temp, &mut events, &mut cancel).await {
                return outcome;
            }
            // Hold.
            let mut hold_start = None;
            let (mut sum, mut n) = (0.0, 0usize);
            let mut verdict = None;
            loop {
                let s = match next_sample(&mut events, &mut cancel).await {
                    Ok(s) => s,
                    Err(outcome) => return outcome,
                };
                let t0 = *hold_start.get_or_insert(s.t_s);
                sum += s.temp_c;
                n += 1;
                if let VerdictSource::Simulated(model) = source {
                    match model.verdict(object, s.temp_c) {
                        Verdict::Held => {}
                        other => {
                            verdict = Some(other);
                            break;
                        }
                    }
                }
                if s.t_s - t0 >= self.hold_s {
                    break;
                }
            }
            let verdict = match (verdict, source) {
                (Some(v), _) => Some(v),
                (None, VerdictSource::Simulated(_)) => Some(Verdict::Held),
                (None, VerdictSource::Observer { timeout_s }) => {
                    let rx = progress.awaiting_verdict().await;
                    tokio::select! {
                        _ = cancel.wait_for(|c| *c) => return Outcome::Cancelled,
                        r = tokio::time::timeout(std::time::Duration::from_secs_f64(timeout_s), rx) => match r {
                            Ok(Ok(true)) => Some(Verdict::Held),
                            Ok(Ok(false)) => Some(Verdict::Slipped),
                            _ => None,
                        },
                    }
                }
            };
            let mean = (n > 0).then(|| sum / n as f64);
            progress.attempt_finished(verdict, mean).await;
            match verdict {
                Some(Verdict::Held) => return Outcome::Held(temp),
                Some(Verdict::Crushed) => {
                    return Outcome::Failed(format!("{} crushed at {temp} °C", object.name));
                }
                Some(Verdict::Slipped) => temp += self.step_c,
                None => {
                    return Outcome::Failed(
                        "no verdict from the observer before the timeout".into(),
                    );
                }
            }
        }
        Outcome::Failed(format!("not held up to max_c {} °C", self.max_c))
    }

    /// Until five consecutive samples are within ±0.5 °C of `temp`, in engine time.
    async fn settle(
        &self,
        temp: f64,
        events: &mut broadcast::Receiver<EngineEvent>,
        cancel: &mut watch::Receiver<bool>,
    ) -> Result<(), Outcome> {
        let mut start_t = None;
        let mut inside = 0;
        loop {
            let s = next_sample(events, cancel).await?;
            let t0 = *start_t.get_or_insert(s.t_s);
            inside = if (s.temp_c - temp).abs() <= 0.5 {
                inside + 1
            } else {
                0
            };
            if inside >= 5 {
                return Ok(());
            }
            if s.t_s - t0 > self.settle_timeout_s {
                return Err(Outcome::Failed(format!(
                    "the spring did not reach {temp} °C within {} s",
                    self.settle_timeout_s
                )));
            }
        }
    }
}

/// The next telemetry sample of a healthy loop, or why the procedure must end.
async fn next_sample(
    events: &mut broadcast::Receiver<EngineEvent>,
    cancel: &mut watch::Receiver<bool>,
) -> Result<TelemetrySample, Outcome> {
    loop {
        let event = tokio::select! {
            _ = cancel.wait_for(|c| *c) => return Err(Outcome::Cancelled),
            e = events.recv() => e,
        };
        match event {
            Ok(EngineEvent::Sample(s)) if s.state == EngineState::Fault => {
                return Err(Outcome::Failed(format!(
                    "fault: {}",
                    describe_faults(&s.faults)
                )));
            }
            Ok(EngineEvent::Sample(s)) => return Ok(s),
            Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => continue,
            Err(broadcast::error::RecvError::Closed) => {
                return Err(Outcome::Failed("control engine stopped".into()));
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
