//! One control tick, synchronously: the heart of the engine.
//!
//! `poll backend → supervisor → controller → supervisor's final say →
//! actuate → telemetry`. The async engine ([`super::Engine`]) wraps this with
//! a pacer and channels; evaluation and training drive it directly in
//! lockstep. Nothing here blocks or allocates beyond the returned sample.

use super::backend::{Backend, BackendError};
use super::telemetry::{EngineState, TelemetrySample};
use crate::actions::Action;
use crate::control::{Controller, ControllerKind, ObservationBuilder};
use crate::experiment::{Directive, Experiment, ExperimentError, Player};
use crate::recording::RecordingRow;
use crate::safety::{Fault, SafetyConfig, Supervisor, SupervisorInput};
use std::time::Instant;

/// Loop settings that are not the controller's or the supervisor's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreConfig {
    /// Control period.
    pub period_s: f64,
    /// While idle the fan runs until the spring is below this.
    pub idle_cool_to_c: f64,
}

impl Default for CoreConfig {
    fn default() -> Self {
        CoreConfig {
            period_s: 0.5,
            idle_cool_to_c: 30.0,
        }
    }
}

/// A setpoint the supervisor's envelope refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("setpoint {setpoint_c} °C is outside the safety envelope {min_c}–{max_c} °C")]
pub struct SetpointRejected {
    pub setpoint_c: f64,
    pub min_c: f64,
    pub max_c: f64,
}

/// Faults stay latched: the backend cannot confirm the plant is safe to drive.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("faults stay latched: {reason}; clear them once the backend is healthy")]
pub struct ClearRefused {
    pub reason: String,
}

/// The outcome of one tick.
#[derive(Debug, Clone)]
pub struct Tick {
    pub sample: TelemetrySample,
    /// The run this tick belongs to: a run is one regulation session, from
    /// setting a setpoint while idle to returning to idle. `None` while idle.
    pub run: Option<u64>,
    /// The canonical recording row, while a setpoint is set (a run is in progress).
    pub row: Option<RecordingRow>,
    /// The setpoint a run is recorded under: this tick's, or during an
    /// experiment's open-loop hold its first setpoint step.
    pub run_setpoint_c: Option<f64>,
    pub new_faults: Vec<Fault>,
}

/// Backend, controller and supervisor wired together.
pub struct ControlCore {
    cfg: CoreConfig,
    backend: Box<dyn Backend>,
    controller: Box<dyn Controller>,
    supervisor: Supervisor,
    observer: ObservationBuilder,
    setpoint_c: Option<f64>,
    last_action: Action,
    last_t_s: Option<f64>,
    pending_backend_error: Option<BackendError>,
    /// Regulation restarts from scratch on the next tick (after idle or a fault).
    fresh_start: bool,
    /// A new controller takes over bumplessly on the next tick.
    handover: bool,
    /// Number of the current (or last) run; increments when regulation starts from idle.
    run_seq: u64,
    /// An identification experiment holds this action instead of asking the
    /// controller (the run goes on; its rows carry no setpoint).
    open_loop: Option<Action>,
    /// The experiment being played, if any: it sets the setpoint or the
    /// open-loop hold at every tick.
    program: Option<Player>,
}

impl ControlCore {
    pub fn new(
        cfg: CoreConfig,
        backend: Box<dyn Backend>,
        controller: Box<dyn Controller>,
        safety: SafetyConfig,
    ) -> Self {
        ControlCore {
            cfg,
            backend,
            controller,
            supervisor: Supervisor::new(safety),
            observer: ObservationBuilder::new(),
            setpoint_c: None,
            last_action: Action::OFF,
            last_t_s: None,
            pending_backend_error: None,
            fresh_start: true,
            handover: false,
            run_seq: 0,
            open_loop: None,
            program: None,
        }
    }

    /// Name the spring this core controls (its supervisor's faults and its
    /// telemetry carry the name); `default` until named.
    pub fn with_name(mut self, name: &str) -> Self {
        self.supervisor = Supervisor::named(*self.supervisor.config(), name);
        self
    }

    /// The spring's name.
    pub fn name(&self) -> &str {
        self.supervisor.spring()
    }

    pub fn config(&self) -> &CoreConfig {
        &self.cfg
    }

    pub fn setpoint_c(&self) -> Option<f64> {
        self.setpoint_c
    }

    pub fn controller_kind(&self) -> ControllerKind {
        self.controller.kind()
    }

    pub fn backend(&self) -> &dyn Backend {
        self.backend.as_ref()
    }

    /// The action applied most recently (the safe state after the loop stops).
    pub fn last_action(&self) -> Action {
        self.last_action
    }

    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// Whether [`Self::set_setpoint`] would accept this setpoint.
    pub fn check_setpoint(&self, setpoint_c: Option<f64>) -> Result<(), SetpointRejected> {
        match setpoint_c {
            Some(sp) if !self.supervisor.setpoint_allowed(sp) => {
                let c = self.supervisor.config();
                Err(SetpointRejected {
                    setpoint_c: sp,
                    min_c: c.min_temp_c,
                    max_c: c.max_temp_c,
                })
            }
            _ => Ok(()),
        }
    }

    /// Set or clear (`None` → idle) the setpoint.
    pub fn set_setpoint(&mut self, setpoint_c: Option<f64>) -> Result<(), SetpointRejected> {
        self.check_setpoint(setpoint_c)?;
        // A setpoint from outside (the API, a job) ends an experiment being
        // played, and with it the experiment's run: what follows is a run of
        // its own, never appended to the experiment's recording.
        if self.program.take().is_some() {
            tracing::info!("experiment stopped by a new setpoint");
            self.open_loop = None;
            self.setpoint_c = None;
            self.fresh_start = true;
        }
        if self.open_loop.take().is_some() {
            self.fresh_start = true;
        }
        if !self.in_run() && setpoint_c.is_some() {
            self.fresh_start = true;
            self.run_seq += 1;
        }
        self.setpoint_c = setpoint_c;
        Ok(())
    }

    /// A run is in progress: regulating to a setpoint or holding an experiment's open-loop action.
    fn in_run(&self) -> bool {
        self.setpoint_c.is_some() || self.open_loop.is_some()
    }

    /// Play `experiment` from the next tick, as a run of its own (a setpoint
    /// already set is replaced by the experiment's steps; idle when it ends).
    /// Refused when a setpoint of it is outside the supervisor's envelope.
    pub fn start_experiment(&mut self, experiment: Experiment) -> Result<(), ExperimentError> {
        experiment.validate_for(self.supervisor.config())?;
        self.setpoint_c = None;
        self.open_loop = None;
        self.program = Some(Player::new(experiment, self.supervisor.config().max_temp_c));
        Ok(())
    }

    /// An experiment is being played.
    pub fn experiment_running(&self) -> bool {
        self.program.is_some()
    }

    /// Take this tick's step from the experiment being played.
    fn follow_program(&mut self, t_s: f64) {
        let starting = !self.in_run();
        let Some(player) = self.program.as_mut() else {
            return;
        };
        match player.at(t_s) {
            Some(Directive::Setpoint(sp)) => {
                if self.open_loop.take().is_some() {
                    // Back from an open-loop hold: the controller starts afresh.
                    self.fresh_start = true;
                }
                if starting {
                    self.fresh_start = true;
                    self.run_seq += 1;
                }
                self.setpoint_c = Some(sp);
            }
            Some(Directive::Hold(action)) => {
                if starting {
                    self.run_seq += 1;
                }
                self.setpoint_c = None;
                self.open_loop = Some(action);
            }
            None => {
                tracing::info!(t_s, "experiment finished; idle");
                self.program = None;
                self.open_loop = None;
                self.setpoint_c = None;
                self.fresh_start = true;
            }
        }
    }

    /// Replace the controller; it takes over from the last applied action.
    pub fn set_controller(&mut self, controller: Box<dyn Controller>) {
        self.controller = controller;
        self.handover = true;
    }

    /// Clear latched faults; regulation restarts fresh. Refused (nothing is
    /// cleared) while the backend is unhealthy — the MCU link down, no valid
    /// sample, the MCU still in its own fault — so a fault can never be
    /// cleared ahead of a reconnect.
    pub fn clear_faults(&mut self) -> Result<Vec<Fault>, ClearRefused> {
        if let Some(reason) = self.backend.clear_blocker() {
            return Err(ClearRefused { reason });
        }
        self.fresh_start = true;
        Ok(self.supervisor.clear())
    }

    /// Why faults must not be cleared now (the backend is unhealthy), if so.
    pub fn clear_blocker(&self) -> Option<String> {
        self.backend.clear_blocker()
    }

    /// Latch a fault found outside this spring (another spring's, under
    /// `fault_scope = "gripper"`) after this tick's `tick`, and command the
    /// safe state now: the tick's action, sample and row become the safe
    /// state's, and the fault joins its new faults if it newly latched.
    pub fn hold_safe(&mut self, tick: &mut Tick, kind: crate::safety::FaultKind, detail: String) {
        let t_s = tick.sample.t_s;
        if let Some(fault) = self.supervisor.latch(kind, t_s, detail) {
            tick.new_faults.push(fault);
        }
        self.fresh_start = true;
        if self.program.take().is_some() {
            tracing::warn!(t_s, spring = self.name(), "experiment stopped by a fault");
            self.open_loop = None;
            self.setpoint_c = None;
        }
        let safe = Action::SAFE;
        if self.last_action != safe {
            self.last_action = safe;
            if let Err(e) = self.backend.actuate(safe.actuation()) {
                self.pending_backend_error = Some(e);
            }
        }
        let s = &mut tick.sample;
        s.state = EngineState::Fault;
        (s.action, s.duty_pct, s.fan) = (safe, safe.duty_pct(), safe.is_fan());
        s.faults = self.supervisor.faults().to_vec();
        if let Some(row) = tick.row.as_mut() {
            (row.action, row.duty_pct, row.fan) = (Some(safe), safe.duty_pct(), safe.is_fan());
        }
    }

    /// Leave the plant safe: heater off, fan on (shutdown, loop exit).
    pub fn enter_safe_state(&mut self) {
        self.last_action = Action::SAFE;
        if let Err(e) = self.backend.actuate(Action::SAFE.actuation()) {
            tracing::error!("could not command the safe state: {e}");
        }
    }

    /// Run one control period starting at engine time `t_s`.
    pub fn tick(&mut self, t_s: f64) -> Tick {
        let started = Instant::now();
        let dt_s = self.last_t_s.map_or(self.cfg.period_s, |last| t_s - last);
        self.last_t_s = Some(t_s);
        self.follow_program(t_s);

        let polled = self.backend.poll(t_s);
        let (sample, poll_error) = match polled {
            Ok(s) => (s, None),
            Err(e) => (None, Some(e)),
        };
        let backend_error = poll_error.or_else(|| self.pending_backend_error.take());
        let error_text = backend_error.as_ref().map(|e| e.to_string());
        let temp_c = sample.map(|s| s.temp_c);
        let device_reports = self.backend.device_reports();
        let new_faults = self.supervisor.check(&SupervisorInput {
            t_s,
            temp_c,
            sample_age_s: sample.map_or(f64::INFINITY, |s| s.age_s),
            applied: self.last_action.actuation(),
            // An open-loop hold is checked for heater runaway as if it aimed at
            // the experiment's ceiling (where the player caps it): heating hard
            // without a rise is a fault there too, holding at the cap is not.
            setpoint_c: self.setpoint_c.or(self.open_loop.map(|_| {
                self.program
                    .as_ref()
                    .map_or(self.supervisor.config().max_temp_c, Player::ceiling_c)
            })),
            backend_error: error_text.as_deref(),
            device_applied: sample.and_then(|s| s.applied),
            device_reports: &device_reports,
        });
        let temp = temp_c.unwrap_or(f64::NAN);

        let (state, proposed) = if self.supervisor.is_latched() {
            self.fresh_start = true;
            if self.program.take().is_some() {
                tracing::warn!(t_s, "experiment stopped by a fault");
                self.open_loop = None;
                self.setpoint_c = None;
            }
            (EngineState::Fault, Action::SAFE)
        } else if let Some(hold) = self.open_loop {
            let action = match self.program.as_mut() {
                Some(player) => player.limit_hold(hold, temp),
                None => hold,
            };
            (EngineState::Regulating, action)
        } else if let Some(sp) = self.setpoint_c {
            if self.fresh_start {
                self.controller.reset();
                self.observer.reset();
                self.fresh_start = false;
                self.handover = false;
            }
            let obs = self.observer.observe(t_s, dt_s, sp, temp);
            if self.handover {
                self.controller.take_over(&obs, self.last_action);
                self.handover = false;
            }
            (EngineState::Regulating, self.controller.decide(&obs))
        } else {
            let cooling = temp > self.cfg.idle_cool_to_c;
            (
                EngineState::Idle,
                if cooling { Action::FAN_ON } else { Action::OFF },
            )
        };
        let action = self.supervisor.limit_action(proposed, temp);
        if let Err(e) = self.backend.actuate(action.actuation()) {
            self.pending_backend_error = Some(e);
        }
        self.last_action = action;
        self.observer.applied(action);
        let tick_latency_s = started.elapsed().as_secs_f64();

        let row = self.in_run().then(|| {
            let truth = self.backend.truth();
            RecordingRow {
                t_s,
                setpoint_c: self.setpoint_c,
                action: Some(action),
                duty_pct: action.duty_pct(),
                fan: action.is_fan(),
                temp_c: temp,
                ambient_c: truth.map(|t| t.ambient_c),
                true_temp_c: truth.map(|t| t.true_temp_c),
            }
        });
        let experiment = self.program.as_ref().map(Player::progress);
        let run_setpoint_c = self
            .setpoint_c
            .or_else(|| self.program.as_ref().and_then(Player::first_setpoint_c));
        Tick {
            run: self.in_run().then_some(self.run_seq),
            run_setpoint_c,
            sample: TelemetrySample {
                t_s,
                setpoint_c: self.setpoint_c,
                temp_c: temp,
                action,
                duty_pct: action.duty_pct(),
                fan: action.is_fan(),
                controller: self.controller.kind(),
                state,
                tick_latency_s,
                tick_lateness_s: 0.0,
                faults: self.supervisor.faults().to_vec(),
                spring: self.supervisor.spring().to_owned(),
                experiment,
                run: self.in_run().then_some(self.run_seq),
            },
            row,
            new_faults,
        }
    }
}
