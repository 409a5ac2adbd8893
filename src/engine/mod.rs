//! The control engine: a tokio task that owns the control loop.
//!
//! ```text
//!            commands (mpsc, try_recv)          events (broadcast) ──▶ WebSocket, logs
//!  API ───────────────────────────▶ ┌────────┐ ──────────────────────▶
//!                                   │ engine │  latest (watch) ───────▶ status, metrics
//!  pacer (interval / lockstep) ───▶ │  task  │  rows (mpsc) ──────────▶ recorder thread
//!                                   └───┬────┘
//!                          Gripper::tick (sync: every spring's ControlCore::tick —
//!                                         backend → safety → controller — then the
//!                                         fault rule across springs)
//! ```
//!
//! One loop drives every spring of the gripper ([`gripper`]): each spring's
//! core ticks in the same period, one after the other, and each publishes its
//! own sample (named by its spring) and recording rows (a run per spring).
//!
//! The loop runs on a dedicated OS thread with its own single-threaded
//! runtime ([`Engine::spawn`]). It awaits only its pacer and, between ticks,
//! the command queue (a command is answered at once and takes effect at the
//! next tick); during a tick, commands are drained with `try_recv`,
//! telemetry goes out with `watch::send_replace` and `broadcast::send` (a
//! lagging subscriber loses samples, the loop never waits for it), recording
//! rows with `try_send` (a full queue drops the row and counts it). Only in
//! lockstep mode, where there is no wall clock to keep, does the loop wait for
//! the recorder, so offline runs never lose rows.
//!
//! Tick timing is measured every tick: compute latency, lateness against the
//! schedule, overruns (a tick that started or finished more than one
//! period late), and skipped periods (a tick so late that the pacer went on
//! with the next one: no sample, no recording row for that period), in
//! [`EngineStats`].

pub mod backend;
pub mod core;
pub mod external_backend;
pub mod gripper;
pub mod recorder;
pub mod serial_backend;
pub mod sim_backend;
pub mod telemetry;

pub use backend::{Backend, BackendError, BackendKind, Sample, SimTruth};
pub use core::{ClearRefused, ControlCore, CoreConfig, SetpointRejected, Tick};
pub use external_backend::ExternalBackend;
pub use gripper::{FaultScope, Gripper, GripperError, Springs};
pub use sim_backend::SimBackend;
pub use telemetry::{EngineEvent, EngineState, TelemetrySample};

use crate::control::Controller;
use crate::experiment::{Experiment, ExperimentError};
use crate::recording::RecordingRow;
use crate::safety::Fault;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio::time::{Instant, MissedTickBehavior};

/// How engine time relates to wall time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Tick every `period / speed` of wall time; the plant advances one period per tick.
    /// `speed = 1` is real time; hardware must run at 1.
    RealTime { speed: f64 },
    /// No sleeping: as fast as the CPU allows (evaluation, training, tests).
    Lockstep,
}

/// Engine settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineConfig {
    pub pacing: Pacing,
    /// Stop by itself after this much engine time.
    pub stop_after_s: Option<f64>,
    /// Broadcast capacity: how far a subscriber may lag before it loses samples.
    pub event_capacity: usize,
    /// Command queue depth.
    pub command_capacity: usize,
    /// SCHED_FIFO priority for the control thread (Linux, needs CAP_SYS_NICE;
    /// 0 = leave the default scheduler). Falls back to the normal scheduler
    /// with a warning when the system refuses.
    pub realtime_priority: i32,
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig {
            pacing: Pacing::RealTime { speed: 1.0 },
            stop_after_s: None,
            event_capacity: 1024,
            command_capacity: 64,
            realtime_priority: 0,
        }
    }
}

/// What the loop tells the recorder: run boundaries and rows. Runs are per
/// spring: `spring` is the spring's index in the gripper, `run` its core's
/// run number.
#[derive(Debug, Clone, PartialEq)]
pub enum RunEvent {
    /// Regulation started from idle: a new run.
    Started {
        spring: usize,
        run: u64,
        t_s: f64,
        setpoint_c: f64,
        controller: crate::control::ControllerKind,
    },
    /// One control period of a run.
    Row {
        spring: usize,
        run: u64,
        row: RecordingRow,
    },
    /// The run ended (back to idle, or the loop stopped).
    Ended { spring: usize, run: u64, t_s: f64 },
}

/// Requests to the loop; each carries a oneshot for the answer.
pub enum EngineCommand {
    SetSetpoint {
        springs: Springs,
        setpoint_c: Option<f64>,
        reply: oneshot::Sender<Result<(), SetpointRejected>>,
    },
    /// A controller for each listed spring (by index).
    SetController {
        controllers: Vec<(usize, Box<dyn Controller>)>,
        reply: oneshot::Sender<()>,
    },
    ClearFaults {
        reply: oneshot::Sender<Result<Vec<Fault>, ClearRefused>>,
    },
    /// Play an identification experiment on one spring (by index).
    StartExperiment {
        spring: usize,
        experiment: Box<Experiment>,
        reply: oneshot::Sender<Result<(), ExperimentRefused>>,
    },
    Shutdown,
}

/// Why the loop did not start an experiment.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentRefused {
    /// A step leaves the spring's safety envelope.
    #[error(transparent)]
    Invalid(#[from] ExperimentError),
    #[error("spring {0:?} has latched faults; clear them first")]
    Faulted(String),
    #[error(
        "spring {0:?} is already playing an experiment; wait for its end or stop it (a new setpoint, or idle)"
    )]
    Playing(String),
}

/// What the loop keeps every handle told about one spring, in the loop's order.
#[derive(Debug)]
struct SpringShared {
    /// The setpoint most recently accepted (f64 bits; NaN = idle or an experiment's).
    commanded: AtomicU64,
    /// An experiment was accepted and has not ended.
    playing: AtomicBool,
}

/// The engine stopped or its queue is full.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    #[error("the control engine is not running")]
    Stopped,
    #[error("the control engine's command queue is full; try again")]
    Busy,
    #[error("the gripper has no spring {0}")]
    NoSuchSpring(usize),
    #[error(transparent)]
    Setpoint(#[from] SetpointRejected),
    #[error(transparent)]
    ClearRefused(#[from] ClearRefused),
    /// The experiment is outside the spring's safety envelope (the message names the step).
    #[error("{message}")]
    ExperimentRefused { field: String, message: String },
    /// The spring cannot start an experiment now (in fault, or playing one).
    #[error("{0}")]
    ExperimentConflict(String),
}

/// Loop timing counters, shared lock-free with whoever exports them.
#[derive(Debug, Default)]
pub struct EngineStats {
    pub ticks: AtomicU64,
    pub overruns: AtomicU64,
    /// Periods without a tick: the loop was over a period late and the pacer
    /// skipped to the next one. Each is a gap in the recording.
    pub skipped_ticks: AtomicU64,
    pub last_latency_ns: AtomicU64,
    pub max_latency_ns: AtomicU64,
    pub max_lateness_ns: AtomicU64,
    pub rows_dropped: AtomicU64,
    pub events_without_subscriber: AtomicU64,
}

impl EngineStats {
    /// Count one tick and the periods skipped before it; returns whether it
    /// overran its budget.
    #[must_use]
    fn record_tick(
        &self,
        latency: Duration,
        lateness: Duration,
        budget: Duration,
        skipped: u64,
    ) -> bool {
        let lat = latency.as_nanos() as u64;
        self.ticks.fetch_add(1, Ordering::Relaxed);
        self.skipped_ticks.fetch_add(skipped, Ordering::Relaxed);
        self.last_latency_ns.store(lat, Ordering::Relaxed);
        self.max_latency_ns.fetch_max(lat, Ordering::Relaxed);
        self.max_lateness_ns
            .fetch_max(lateness.as_nanos() as u64, Ordering::Relaxed);
        let overrun = latency > budget || lateness > budget;
        if overrun {
            self.overruns.fetch_add(1, Ordering::Relaxed);
        }
        overrun
    }
}

/// Sees every tick's timing on the loop thread: must be cheap and lock-free
/// (a Prometheus histogram observation is).
pub trait TickObserver: Send + Sync {
    /// `skipped`: periods missed since the previous tick (0 on time).
    fn tick(&self, latency: Duration, lateness: Duration, overrun: bool, skipped: u64);
}

/// Talk to a running engine.
#[derive(Clone)]
pub struct EngineHandle {
    commands: mpsc::Sender<EngineCommand>,
    events: broadcast::Sender<EngineEvent>,
    /// The latest tick: one sample per spring, in spring order (empty before the first).
    latest: watch::Receiver<Vec<TelemetrySample>>,
    stats: Arc<EngineStats>,
    /// Each spring's accepted setpoint and experiment, written by the loop as it applies them.
    shared: Arc<[SpringShared]>,
    /// The springs' names, in order.
    springs: Arc<[String]>,
}

impl EngineHandle {
    async fn request<T>(
        &self,
        make: impl FnOnce(oneshot::Sender<T>) -> EngineCommand,
    ) -> Result<T, EngineError> {
        let (tx, rx) = oneshot::channel();
        self.commands.try_send(make(tx)).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => EngineError::Busy,
            mpsc::error::TrySendError::Closed(_) => EngineError::Stopped,
        })?;
        rx.await.map_err(|_| EngineError::Stopped)
    }

    /// The springs' names, in order (index = [`Springs::One`]).
    pub fn springs(&self) -> &[String] {
        &self.springs
    }

    fn check_spring(&self, index: usize) -> Result<(), EngineError> {
        if index < self.springs.len() {
            Ok(())
        } else {
            Err(EngineError::NoSuchSpring(index))
        }
    }

    /// The index of the spring named `name`.
    pub fn spring_index(&self, name: &str) -> Option<usize> {
        self.springs.iter().position(|s| s == name)
    }

    /// Set every spring's setpoint (`None`: idle). Takes effect on the next tick.
    pub async fn set_setpoint(&self, setpoint_c: Option<f64>) -> Result<(), EngineError> {
        self.set_springs_setpoint(Springs::All, setpoint_c).await
    }

    /// Set the setpoint of all springs or of one (`None`: idle); all or none
    /// of the targeted springs change. Takes effect on the next tick.
    pub async fn set_springs_setpoint(
        &self,
        springs: Springs,
        setpoint_c: Option<f64>,
    ) -> Result<(), EngineError> {
        if let Springs::One(i) = springs {
            self.check_spring(i)?;
        }
        self.request(|reply| EngineCommand::SetSetpoint {
            springs,
            setpoint_c,
            reply,
        })
        .await??;
        Ok(())
    }

    /// Spring `index`'s setpoint last accepted through any handle (`None`:
    /// idle). It takes effect at the next tick, so it can run one period ahead
    /// of [`Self::latest`].
    pub fn commanded_setpoint(&self, index: usize) -> Option<f64> {
        let v = f64::from_bits(self.shared.get(index)?.commanded.load(Ordering::Relaxed));
        (!v.is_nan()).then_some(v)
    }

    /// The first spring playing an experiment: accepted (the loop has taken
    /// it, so this holds from the moment `start_experiment` returns) and not
    /// yet ended.
    pub fn playing_experiment(&self) -> Option<usize> {
        self.shared
            .iter()
            .position(|s| s.playing.load(Ordering::Relaxed))
    }

    /// Switch controllers live (bumpless): one for each listed spring index.
    pub async fn set_controllers(
        &self,
        controllers: Vec<(usize, Box<dyn Controller>)>,
    ) -> Result<(), EngineError> {
        for (i, _) in &controllers {
            self.check_spring(*i)?;
        }
        self.request(|reply| EngineCommand::SetController { controllers, reply })
            .await
    }

    /// Switch the controller of a one-spring engine (of its first spring).
    pub async fn set_controller(&self, controller: Box<dyn Controller>) -> Result<(), EngineError> {
        self.set_controllers(vec![(0, controller)]).await
    }

    /// Play `experiment` on spring `index` from its next tick: it replaces the
    /// spring's setpoint and ends when its last step does (or on a new
    /// setpoint, or a fault). Refused when a step leaves the spring's safety
    /// envelope, while the spring is in fault, or while it plays one already.
    pub async fn start_experiment(
        &self,
        index: usize,
        experiment: Experiment,
    ) -> Result<(), EngineError> {
        self.check_spring(index)?;
        self.request(|reply| EngineCommand::StartExperiment {
            spring: index,
            experiment: Box::new(experiment),
            reply,
        })
        .await?
        .map_err(|e| match e {
            ExperimentRefused::Invalid(e) => EngineError::ExperimentRefused {
                field: e.field(),
                message: e.to_string(),
            },
            other => EngineError::ExperimentConflict(other.to_string()),
        })
    }

    /// Clear latched faults; returns what was cleared.
    pub async fn clear_faults(&self) -> Result<Vec<Fault>, EngineError> {
        Ok(self
            .request(|reply| EngineCommand::ClearFaults { reply })
            .await??)
    }

    /// Ask the loop to stop (it leaves the plant in the safe state).
    pub fn shutdown(&self) {
        let _ = self.commands.try_send(EngineCommand::Shutdown);
    }

    pub fn subscribe(&self) -> broadcast::Receiver<EngineEvent> {
        self.events.subscribe()
    }

    /// The most recent tick: a sample per spring, in spring order (empty before the first tick).
    pub fn latest(&self) -> Vec<TelemetrySample> {
        self.latest.borrow().clone()
    }

    /// Engine time of the most recent tick.
    pub fn latest_t_s(&self) -> Option<f64> {
        self.latest.borrow().first().map(|s| s.t_s)
    }

    pub fn watch_latest(&self) -> watch::Receiver<Vec<TelemetrySample>> {
        self.latest.clone()
    }

    /// Whether the loop has stopped (its command queue is closed).
    pub fn is_stopped(&self) -> bool {
        self.commands.is_closed()
    }

    pub fn stats(&self) -> &Arc<EngineStats> {
        &self.stats
    }
}

/// A spawned engine: its handle and the task, which returns the springs when it stops.
pub struct Engine {
    pub handle: EngineHandle,
    done: oneshot::Receiver<Gripper>,
    thread: std::thread::JoinHandle<()>,
}

/// The loop's thread died without handing the core back (a panic in it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the control loop thread ended abnormally")]
pub struct EngineCrashed;

impl Engine {
    /// Start the loop on its own OS thread (`smagrip-control`) with a
    /// single-threaded tokio runtime of its own, so API, WebSocket and
    /// database work on the main runtime can never delay a tick by occupying
    /// the worker it would run on. `rows` receives the canonical recording
    /// rows while a setpoint is set.
    pub fn spawn(
        gripper: impl Into<Gripper>,
        cfg: EngineConfig,
        rows: Option<mpsc::Sender<RunEvent>>,
    ) -> std::io::Result<Engine> {
        Engine::spawn_observed(gripper.into(), cfg, rows, None)
    }

    /// [`Engine::spawn`] with a [`TickObserver`] called on every tick.
    pub fn spawn_observed(
        core: Gripper,
        cfg: EngineConfig,
        rows: Option<mpsc::Sender<RunEvent>>,
        observer: Option<Arc<dyn TickObserver>>,
    ) -> std::io::Result<Engine> {
        let (cmd_tx, cmd_rx) = mpsc::channel(cfg.command_capacity.max(1));
        let (events, _) = broadcast::channel(cfg.event_capacity.max(1));
        let (latest_tx, latest_rx) = watch::channel(Vec::new());
        let stats = Arc::new(EngineStats::default());
        let handle = EngineHandle {
            commands: cmd_tx,
            events: events.clone(),
            latest: latest_rx,
            stats: stats.clone(),
            shared: core
                .springs()
                .iter()
                .map(|c| SpringShared {
                    commanded: AtomicU64::new(c.setpoint_c().unwrap_or(f64::NAN).to_bits()),
                    playing: AtomicBool::new(c.experiment_running()),
                })
                .collect(),
            springs: core.springs().iter().map(|c| c.name().to_owned()).collect(),
        };
        let shared = handle.shared.clone();
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()?;
        let (done_tx, done) = oneshot::channel();
        let thread = std::thread::Builder::new()
            .name("smagrip-control".into())
            .spawn(move || {
                if cfg.realtime_priority > 0 && matches!(cfg.pacing, Pacing::RealTime { .. }) {
                    raise_priority(cfg.realtime_priority);
                }
                let io = LoopIo {
                    shared,
                    commands: cmd_rx,
                    events,
                    latest: latest_tx,
                    rows,
                    stats,
                    observer,
                };
                let core = runtime.block_on(run_loop(core, cfg, io));
                let _ = done_tx.send(core);
            })?;
        Ok(Engine {
            handle,
            done,
            thread,
        })
    }

    /// Wait for the loop to stop; returns the springs (backends, controllers, supervisors).
    pub async fn join(self) -> Result<Gripper, EngineCrashed> {
        let core = self.done.await.map_err(|_| EngineCrashed)?;
        // The thread has sent the core and is about to return.
        let _ = self.thread.join();
        Ok(core)
    }
}

/// Put the calling thread under SCHED_FIFO at `priority`, so API, database and
/// WebSocket threads cannot delay a tick by competing for the CPU.
#[cfg(target_os = "linux")]
fn raise_priority(priority: i32) {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: plain syscall on the calling thread (pid 0) with a valid parameter struct.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        tracing::info!(priority, "control thread runs under SCHED_FIFO");
    } else {
        tracing::warn!(
            priority,
            "could not give the control thread real-time priority ({}); running under the normal scheduler",
            std::io::Error::last_os_error()
        );
    }
}

#[cfg(not(target_os = "linux"))]
fn raise_priority(priority: i32) {
    tracing::warn!(priority, "real-time priority is only implemented on Linux");
}

/// Carry out one command; `Break` means stop the loop.
fn apply(
    core: &mut Gripper,
    shared: &[SpringShared],
    command: EngineCommand,
    t_s: f64,
    publish: &mut impl FnMut(EngineEvent),
) -> std::ops::ControlFlow<()> {
    match command {
        EngineCommand::SetSetpoint {
            springs,
            setpoint_c,
            reply,
        } => {
            let result = core.set_setpoint(springs, setpoint_c);
            if result.is_ok() {
                for (i, c) in core.springs().iter().enumerate() {
                    if springs == Springs::All || springs == Springs::One(i) {
                        // A setpoint ends any experiment the spring was playing.
                        if let Some(sh) = shared.get(i) {
                            let bits = setpoint_c.unwrap_or(f64::NAN).to_bits();
                            sh.commanded.store(bits, Ordering::Relaxed);
                            sh.playing.store(false, Ordering::Relaxed);
                        }
                        publish(EngineEvent::SetpointChanged {
                            t_s,
                            spring: c.name().to_owned(),
                            setpoint_c,
                        });
                    }
                }
            }
            let _ = reply.send(result);
        }
        EngineCommand::SetController { controllers, reply } => {
            for (i, controller) in controllers {
                let kind = controller.kind();
                if let Some(c) = core.spring_mut(i) {
                    c.set_controller(controller);
                    publish(EngineEvent::ControllerChanged {
                        t_s,
                        spring: c.name().to_owned(),
                        controller: kind,
                    });
                }
            }
            let _ = reply.send(());
        }
        EngineCommand::ClearFaults { reply } => {
            let result = core.clear_faults();
            if let Ok(cleared) = &result {
                publish(EngineEvent::FaultsCleared {
                    t_s,
                    cleared: cleared.len(),
                });
            }
            let _ = reply.send(result);
        }
        EngineCommand::StartExperiment {
            spring,
            experiment,
            reply,
        } => {
            let result = match core.spring_mut(spring) {
                Some(c) if c.supervisor().is_latched() => {
                    Err(ExperimentRefused::Faulted(c.name().to_owned()))
                }
                Some(c) if c.experiment_running() => {
                    Err(ExperimentRefused::Playing(c.name().to_owned()))
                }
                Some(c) => c.start_experiment(*experiment).map_err(Into::into),
                None => Err(ExperimentError::Invalid(format!("no spring {spring}")).into()),
            };
            if result.is_ok()
                && let (Some(c), Some(sh)) = (core.springs().get(spring), shared.get(spring))
            {
                // The experiment owns the setpoint now; the spring is idle after it.
                sh.commanded.store(f64::NAN.to_bits(), Ordering::Relaxed);
                sh.playing.store(true, Ordering::Relaxed);
                tracing::info!(t_s, spring = c.name(), "experiment started");
            }
            let _ = reply.send(result);
        }
        EngineCommand::Shutdown => return std::ops::ControlFlow::Break(()),
    }
    std::ops::ControlFlow::Continue(())
}

/// The loop's channel ends and counters.
struct LoopIo {
    shared: Arc<[SpringShared]>,
    commands: mpsc::Receiver<EngineCommand>,
    events: broadcast::Sender<EngineEvent>,
    latest: watch::Sender<Vec<TelemetrySample>>,
    rows: Option<mpsc::Sender<RunEvent>>,
    stats: Arc<EngineStats>,
    observer: Option<Arc<dyn TickObserver>>,
}

async fn run_loop(mut core: Gripper, cfg: EngineConfig, io: LoopIo) -> Gripper {
    let LoopIo {
        shared,
        mut commands,
        events,
        latest,
        rows,
        stats,
        observer,
    } = io;
    // Every spring of a gripper shares the period (the daemon configures one).
    let period_s = core.springs()[0].config().period_s;
    let (wall_period, speed) = match cfg.pacing {
        Pacing::RealTime { speed } => (Duration::from_secs_f64(period_s / speed), speed),
        Pacing::Lockstep => (Duration::from_secs_f64(period_s), f64::INFINITY),
    };
    let mut interval = tokio::time::interval(wall_period);
    interval.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let start = Instant::now();
    let publish = |event: EngineEvent| {
        if events.send(event).is_err() {
            stats
                .events_without_subscriber
                .fetch_add(1, Ordering::Relaxed);
        }
    };

    let mut k: u64 = 0;
    let mut current_run: Vec<Option<u64>> = vec![None; core.len()];
    let mut last_t_s = 0.0;
    let mut deferred: Vec<EngineEvent> = Vec::with_capacity(8);
    // Reused every tick: the recorder's messages of the tick.
    let mut messages: Vec<RunEvent> = Vec::with_capacity(4 * core.len());
    'ticks: loop {
        let (t_s, lateness) = match cfg.pacing {
            Pacing::RealTime { .. } => {
                // Between ticks, answer commands as they arrive (they take effect
                // at the next tick); the only other thing awaited is the pacer.
                let scheduled = loop {
                    tokio::select! {
                        biased;
                        scheduled = interval.tick() => break scheduled,
                        command = commands.recv() => match command {
                            // Announced at the next tick: between ticks the loop
                            // touches no lock another thread may hold.
                            Some(c) => {
                                if apply(&mut core, &shared, c, last_t_s, &mut |e| deferred.push(e)).is_break() {
                                    break 'ticks;
                                }
                            }
                            None => break 'ticks,
                        },
                    }
                };
                let engine_t = (scheduled - start).as_secs_f64() * speed;
                // Quantise onto the period grid so the simulated plant stays deterministic.
                (
                    (engine_t / period_s).round() * period_s,
                    scheduled.elapsed(),
                )
            }
            Pacing::Lockstep => {
                if k.is_multiple_of(256) {
                    tokio::task::yield_now().await;
                }
                (k as f64 * period_s, Duration::ZERO)
            }
        };
        if cfg.stop_after_s.is_some_and(|stop| t_s > stop + 1e-9) {
            break;
        }

        loop {
            match commands.try_recv() {
                Ok(c) => {
                    if apply(&mut core, &shared, c, t_s, &mut |e| deferred.push(e)).is_break() {
                        break 'ticks;
                    }
                }
                Err(mpsc::error::TryRecvError::Empty) => break,
                // Every handle is gone: nobody can ever stop us, so stop now.
                Err(mpsc::error::TryRecvError::Disconnected) => break 'ticks,
            }
        }

        for event in deferred.drain(..) {
            publish(event);
        }
        let started = std::time::Instant::now();
        let mut ticks = core.tick(t_s);
        // The whole gripper's compute: every spring, one after the other.
        let latency = started.elapsed();
        // An experiment ends on its own (its last step, a fault).
        for (c, sh) in core.springs().iter().zip(shared.iter()) {
            sh.playing.store(c.experiment_running(), Ordering::Relaxed);
        }
        // The pacer skips a period it is over one period late for; the engine
        // time then jumps by more than one period.
        let skipped = if k == 0 {
            0
        } else {
            (((t_s - last_t_s) / period_s).round() as u64).saturating_sub(1)
        };
        last_t_s = t_s;
        let overrun = stats.record_tick(latency, lateness, wall_period, skipped);
        if let Some(o) = &observer {
            o.tick(latency, lateness, overrun, skipped);
        }
        if overrun {
            tracing::warn!(t_s, ?lateness, ?latency, budget = ?wall_period, "control tick overran its period");
        }
        for tick in &mut ticks {
            tick.sample.tick_lateness_s = lateness.as_secs_f64();
            for fault in tick.new_faults.drain(..) {
                tracing::error!(spring = %fault.spring, kind = %fault.kind, t_s = fault.t_s, "fault latched: {}", fault.detail);
                publish(EngineEvent::Fault { fault });
            }
        }
        // In place: the watch keeps its buffer, the tick allocates no new one.
        latest.send_modify(|all| {
            all.clear();
            all.extend(ticks.iter().map(|t| t.sample.clone()));
        });
        for (spring, tick) in ticks.into_iter().enumerate() {
            let (controller, setpoint) = (tick.sample.controller, tick.run_setpoint_c);
            publish(EngineEvent::Sample(tick.sample));
            if rows.is_none() {
                continue;
            }
            if current_run[spring] != tick.run {
                if let Some(run) = current_run[spring] {
                    messages.push(RunEvent::Ended { spring, run, t_s });
                }
                if let (Some(run), Some(setpoint_c)) = (tick.run, setpoint) {
                    messages.push(RunEvent::Started {
                        spring,
                        run,
                        t_s,
                        setpoint_c,
                        controller,
                    });
                }
                current_run[spring] = tick.run;
            }
            if let (Some(run), Some(row)) = (tick.run, tick.row) {
                messages.push(RunEvent::Row { spring, run, row });
            }
        }
        if let Some(tx) = rows.as_ref() {
            for message in messages.drain(..) {
                let delivered = match cfg.pacing {
                    Pacing::Lockstep => tx.send(message).await.is_ok(),
                    Pacing::RealTime { .. } => tx.try_send(message).is_ok(),
                };
                if !delivered {
                    stats.rows_dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        k += 1;
    }
    if let Some(tx) = rows.as_ref() {
        for (spring, run) in current_run.into_iter().enumerate() {
            if let Some(run) = run {
                // Blocking is fine here: the loop has stopped.
                let _ = tx
                    .send(RunEvent::Ended {
                        spring,
                        run,
                        t_s: last_t_s,
                    })
                    .await;
            }
        }
    }
    core.enter_safe_state();
    tracing::info!(ticks = k, "control loop stopped; heater off, fan on");
    core
}
