//! `smagrip run`: the control loop on the simulated plant, in real or accelerated
//! time (or lockstep), holding one setpoint or playing an identification
//! experiment (`--schedule`), with the run recorded in the canonical CSV.

use super::signals::StopSignals;
use super::{ControllerArg, PlantArg};
use anyhow::Context;
use clap::Args;
use smagrip::engine::recorder::spawn_recorder;
use smagrip::engine::{
    ControlCore, CoreConfig, Engine, EngineConfig, EngineEvent, Pacing, SimBackend,
};
use smagrip::experiment::Experiment;
use smagrip::recording::ExtraColumns;
use smagrip::safety::SafetyConfig;
use std::path::PathBuf;
use tokio::sync::broadcast::error::RecvError;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Temperature to hold.
    #[arg(long, default_value_t = 50.0, conflicts_with = "schedule")]
    pub setpoint_c: f64,
    /// Play an identification experiment (`smagrip excite` writes one) instead of holding
    /// one setpoint; the run stops when it ends.
    #[arg(long, value_name = "TOML")]
    pub schedule: Option<PathBuf>,
    #[command(flatten)]
    pub controller: ControllerArg,
    #[command(flatten)]
    pub plant: PlantArg,
    /// Wall-clock acceleration of the simulated plant (1 = real time).
    #[arg(long, default_value_t = 1.0, conflicts_with = "lockstep")]
    pub speed: f64,
    /// No sleeping at all: run as fast as the CPU allows.
    #[arg(long)]
    pub lockstep: bool,
    /// Control period.
    #[arg(long, default_value_t = 0.5)]
    pub period_s: f64,
    /// Stop after this much plant time (default: until Ctrl-C or SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Canonical recording of the run.
    #[arg(long, default_value = "data/run.csv")]
    pub record: PathBuf,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print a status line every this many seconds of plant time.
    #[arg(long, default_value_t = 10.0)]
    pub report_every_s: f64,
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.speed.is_finite() && args.speed > 0.0,
        "--speed must be a positive number, got {}",
        args.speed
    );
    anyhow::ensure!(
        args.period_s.is_finite() && (0.01..=10.0).contains(&args.period_s),
        "--period-s must be within 0.01–10 s, got {}",
        args.period_s
    );
    let plant = args.plant.load()?;
    let safety = SafetyConfig::default();
    let experiment = args
        .schedule
        .as_ref()
        .map(|path| Experiment::load(path, &safety))
        .transpose()?;
    // An experiment ends the run when its last step does.
    let stop_after_s = match &experiment {
        Some(e) => Some(args.duration_s.unwrap_or(f64::INFINITY).min(e.duration_s())),
        None => args.duration_s,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        // Before the model loads: a stop asked for while the run sets up stops
        // it as soon as the loop is running, in the safe state, recorded.
        let stop = StopSignals::listen();
        let cfg = CoreConfig {
            period_s: args.period_s,
            ..CoreConfig::default()
        };
        let controller = args
            .controller
            .factory(&plant)?
            .build(args.controller.controller)?;
        let backend = Box::new(SimBackend::new(plant.clone(), args.seed));
        let mut core = ControlCore::new(cfg, backend, controller, safety);
        match &experiment {
            Some(e) => core.start_experiment(e.clone())?,
            None => core.set_setpoint(Some(args.setpoint_c))?,
        }
        let (rows, recorder) = spawn_recorder(
            args.record.clone(),
            ExtraColumns {
                ambient_c: true,
                true_temp_c: true,
            },
        )
        .with_context(|| format!("creating {}", args.record.display()))?;
        let pacing = if args.lockstep {
            Pacing::Lockstep
        } else {
            Pacing::RealTime { speed: args.speed }
        };
        let engine = Engine::spawn(
            core,
            EngineConfig {
                pacing,
                stop_after_s,
                ..EngineConfig::default()
            },
            Some(rows),
        )?;
        tracing::info!(
            plant = %plant.name,
            controller = %args.controller.controller,
            setpoint_c = args.setpoint_c,
            schedule = ?args.schedule,
            ?pacing,
            record = %args.record.display(),
            "control loop running; Ctrl-C or SIGTERM stops it in the safe state"
        );
        let mut events = engine.handle.subscribe();
        let handle = engine.handle.clone();
        let reporter = tokio::spawn(async move {
            let mut next_report = 0.0;
            loop {
                match events.recv().await {
                    Ok(EngineEvent::Sample(s)) if s.t_s >= next_report => {
                        next_report = s.t_s + args.report_every_s;
                        println!(
                            "t={:>7.1}s  T={:>6.2}°C  sp={:>5.1}°C  {}  {:?}",
                            s.t_s,
                            s.temp_c,
                            s.setpoint_c.unwrap_or(f64::NAN),
                            s.action,
                            s.state
                        );
                    }
                    Ok(_) => {}
                    Err(RecvError::Lagged(_)) => {}
                    Err(RecvError::Closed) => break,
                }
            }
        });
        let stats = engine.handle.stats().clone();
        let finished = engine.join();
        tokio::pin!(finished);
        let core = tokio::select! {
            core = &mut finished => core,
            () = stop.recv() => {
                tracing::info!("interrupted; stopping the loop");
                handle.shutdown();
                finished.await
            }
        }
        .context("control loop")?;
        drop(core);
        // The recording first: nothing the status lines do may cut it short.
        let written = recorder.await.context("recorder task failed")??;
        // The loop's last events reach the reporter; it ends when the last
        // handle is gone and the channel closes. A reporter that failed (its
        // stdout closed) costs status lines, not the run.
        drop(handle);
        if let Err(e) = reporter.await {
            tracing::warn!("status lines stopped: {e}");
        }
        tracing::info!(
            rows = written,
            ticks = stats.ticks.load(std::sync::atomic::Ordering::Relaxed),
            overruns = stats.overruns.load(std::sync::atomic::Ordering::Relaxed),
            skipped = stats
                .skipped_ticks
                .load(std::sync::atomic::Ordering::Relaxed),
            "run recorded to {}",
            args.record.display()
        );
        Ok(())
    })
}
