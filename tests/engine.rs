//! The async control engine end to end: lockstep and accelerated real time,
//! commands, telemetry channels and the recorder.

use smagrip::actions::Action;
use smagrip::control::{Controller, ControllerKind, ControllerSettings, build_baseline};
use smagrip::engine::recorder::spawn_recorder;
use smagrip::engine::{
    ControlCore, CoreConfig, Engine, EngineConfig, EngineEvent, EngineState, Pacing, SimBackend,
};
use smagrip::plant::{Plant, PlantParams};
use smagrip::recording::{ExtraColumns, Recording};
use smagrip::safety::SafetyConfig;
use std::sync::atomic::Ordering;
use tokio::sync::broadcast::error::TryRecvError;

/// A fresh baseline controller.
fn baseline(kind: ControllerKind) -> Box<dyn Controller> {
    build_baseline(kind, &ControllerSettings::default()).expect("baseline kind")
}

fn core(kind: ControllerKind, seed: u64) -> ControlCore {
    let backend = Box::new(SimBackend::new(PlantParams::nominal(), seed));
    ControlCore::new(
        CoreConfig::default(),
        backend,
        baseline(kind),
        SafetyConfig::default(),
    )
}

fn hot_core(temp_c: f64) -> ControlCore {
    let mut plant = Plant::new(PlantParams::nominal(), 3);
    plant.set_temperature(temp_c);
    ControlCore::new(
        CoreConfig::default(),
        Box::new(SimBackend::from_plant(plant)),
        baseline(ControllerKind::Pid),
        SafetyConfig::default(),
    )
}

#[tokio::test]
async fn lockstep_run_regulates_records_and_ends_safe() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.csv");
    let (rows, recorder) = spawn_recorder(
        path.clone(),
        ExtraColumns {
            ambient_c: true,
            true_temp_c: true,
        },
    )
    .unwrap();
    let mut c = core(ControllerKind::Pid, 5);
    c.set_setpoint(Some(45.0)).unwrap();
    let engine = Engine::spawn(
        c,
        EngineConfig {
            pacing: Pacing::Lockstep,
            stop_after_s: Some(400.0),
            ..EngineConfig::default()
        },
        Some(rows),
    )
    .unwrap();
    let handle = engine.handle.clone();
    let core = engine.join().await.unwrap();
    let written = recorder.await.unwrap().unwrap();

    // 0, 0.5, …, 400 s: 801 ticks, every one recorded (lockstep never drops rows).
    assert_eq!(handle.stats().ticks.load(Ordering::Relaxed), 801);
    assert_eq!(handle.stats().rows_dropped.load(Ordering::Relaxed), 0);
    assert_eq!(written, 801);
    let rec = Recording::read_path(&path).unwrap();
    assert_eq!(rec.rows.len(), 801);
    assert_eq!(rec.period_s(), Some(0.5));
    let tail: Vec<f64> = rec.rows.iter().rev().take(200).map(|r| r.temp_c).collect();
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    assert!((mean - 45.0).abs() < 0.3, "held {mean} °C");
    assert!(
        rec.rows
            .iter()
            .all(|r| r.setpoint_c == Some(45.0) && r.ambient_c == Some(25.0))
    );

    assert_eq!(handle.latest()[0].state, EngineState::Regulating);
    // Leaving the loop commands heater off, fan on.
    assert_eq!(core.springs()[0].last_action(), Action::SAFE);
}

#[tokio::test]
async fn commands_take_effect_and_are_announced() {
    let c = core(ControllerKind::Pid, 1);
    let engine = Engine::spawn(
        c,
        EngineConfig {
            pacing: Pacing::RealTime { speed: 200.0 },
            ..EngineConfig::default()
        },
        None,
    )
    .unwrap();
    let h = engine.handle.clone();
    let mut events = h.subscribe();
    h.set_setpoint(Some(40.0)).await.unwrap();
    // Out of the envelope: refused with the limits in the message.
    let err = h.set_setpoint(Some(95.0)).await.unwrap_err();
    assert!(err.to_string().contains("25–80"), "{err}");
    // A spring this engine does not have is refused before it reaches the loop.
    assert_eq!(
        h.set_springs_setpoint(smagrip::engine::Springs::One(1), Some(40.0))
            .await,
        Err(smagrip::engine::EngineError::NoSuchSpring(1))
    );
    assert_eq!(h.commanded_setpoint(0), Some(40.0));
    h.set_controller(baseline(ControllerKind::BangBang))
        .await
        .unwrap();
    assert!(h.clear_faults().await.unwrap().is_empty());

    let mut saw_setpoint = false;
    let mut saw_controller = false;
    let mut bangbang_samples = 0;
    while bangbang_samples < 20 {
        match events.recv().await.unwrap() {
            EngineEvent::SetpointChanged { setpoint_c, .. } => {
                assert_eq!(setpoint_c, Some(40.0));
                saw_setpoint = true;
            }
            EngineEvent::ControllerChanged { controller, .. } => {
                assert_eq!(controller, ControllerKind::BangBang);
                saw_controller = true;
            }
            EngineEvent::Sample(s) if s.controller == ControllerKind::BangBang => {
                assert_eq!(s.state, EngineState::Regulating);
                assert_eq!(s.setpoint_c, Some(40.0));
                bangbang_samples += 1;
            }
            _ => {}
        }
    }
    assert!(saw_setpoint && saw_controller);
    h.set_setpoint(None).await.unwrap();
    h.shutdown();
    engine.join().await.unwrap();
    assert!(
        h.set_setpoint(Some(40.0)).await.is_err(),
        "a stopped engine refuses commands"
    );
}

#[tokio::test]
async fn a_subscriber_that_never_reads_only_loses_samples() {
    let c = core(ControllerKind::Pid, 2);
    // Real time at 100x (5 ms per tick), so the subscriber below is certainly
    // in place long before the 201 ticks are done (lockstep could finish first).
    let engine = Engine::spawn(
        c,
        EngineConfig {
            pacing: Pacing::RealTime { speed: 100.0 },
            stop_after_s: Some(100.0),
            event_capacity: 16,
            ..EngineConfig::default()
        },
        None,
    )
    .unwrap();
    let mut sleeper = engine.handle.subscribe();
    let stats = engine.handle.stats().clone();
    engine.join().await.unwrap();
    let ticks = stats.ticks.load(Ordering::Relaxed);
    assert!(ticks > 100, "the loop ran to its end ({ticks} ticks)");
    // It lost samples (a lag is reported) but still sees the freshest ones, up to the last tick.
    assert!(matches!(sleeper.try_recv(), Err(TryRecvError::Lagged(n)) if n > 0));
    let mut last_t = None;
    while let Ok(event) = sleeper.try_recv() {
        if let EngineEvent::Sample(s) = event {
            last_t = Some(s.t_s);
        }
    }
    assert!(
        last_t.is_some_and(|t| t >= 99.0),
        "freshest sample {last_t:?}"
    );
}

/// Stalls the loop thread once, for `stall`, on its `at`-th tick (as a starved
/// control thread would be).
struct StallOnce {
    at: u64,
    stall: std::time::Duration,
    seen: std::sync::atomic::AtomicU64,
}

impl smagrip::engine::TickObserver for StallOnce {
    fn tick(
        &self,
        _latency: std::time::Duration,
        _lateness: std::time::Duration,
        _overrun: bool,
        _skipped: u64,
    ) {
        if self.seen.fetch_add(1, Ordering::Relaxed) + 1 == self.at {
            std::thread::sleep(self.stall);
        }
    }
}

#[tokio::test]
async fn a_stalled_loop_skips_periods_and_counts_each_one() {
    // 100x: 5 ms a period, so a 40 ms stall misses at least 6 of them (the late
    // tick itself still runs, then the pacer goes on with the next period due).
    let engine = Engine::spawn_observed(
        core(ControllerKind::Pid, 2).into(),
        EngineConfig {
            pacing: Pacing::RealTime { speed: 100.0 },
            stop_after_s: Some(100.0),
            event_capacity: 4096,
            ..EngineConfig::default()
        },
        None,
        Some(std::sync::Arc::new(StallOnce {
            at: 20,
            stall: std::time::Duration::from_millis(40),
            seen: Default::default(),
        })),
    )
    .unwrap();
    let mut events = engine.handle.subscribe();
    let stats = engine.handle.stats().clone();
    engine.join().await.unwrap();
    let mut times = Vec::new();
    while let Ok(event) = events.try_recv() {
        if let EngineEvent::Sample(s) = event {
            times.push(s.t_s);
        }
    }
    let missing: u64 = times
        .windows(2)
        .map(|w| ((w[1] - w[0]) / 0.5).round() as u64 - 1)
        .sum();
    let skipped = stats.skipped_ticks.load(Ordering::Relaxed);
    assert!(skipped >= 6, "{skipped} periods skipped by a 40 ms stall");
    // Every period without a sample is counted, and nothing else is.
    assert_eq!(missing, skipped, "gaps in the samples vs periods counted");
    assert!(stats.overruns.load(Ordering::Relaxed) >= 1);
}

#[tokio::test]
async fn idle_engine_cools_with_the_fan_then_rests() {
    // Start hot, as after a grasp.
    let mut c = hot_core(60.0);
    let first = c.tick(0.0);
    assert_eq!(first.sample.state, EngineState::Idle);
    assert_eq!(first.sample.action, Action::FAN_ON);
    assert!(first.row.is_none(), "idle ticks are not part of a run");
    let mut t = 0.0;
    let mut last = first.sample;
    while t < 300.0 {
        t += 0.5;
        last = c.tick(t).sample;
    }
    assert!(last.temp_c < 30.5, "cooled to {}", last.temp_c);
    assert_eq!(last.action, Action::OFF);
}

#[test]
fn over_temperature_forces_the_safe_state_until_cleared_and_cooled() {
    let mut c = hot_core(85.0);
    c.set_setpoint(Some(70.0)).unwrap();
    let t = c.tick(0.0);
    assert_eq!(t.sample.state, EngineState::Fault);
    assert_eq!(t.sample.action, Action::SAFE);
    assert_eq!(t.new_faults.len(), 1);
    // Latched: the setpoint is still set, yet the fan runs and the heater stays off.
    let mut tick = t;
    for k in 1..120 {
        tick = c.tick(k as f64 * 0.5);
        assert_eq!(tick.sample.action, Action::SAFE);
    }
    assert!(
        tick.sample.temp_c < 75.0,
        "the fan cooled it to {}",
        tick.sample.temp_c
    );
    assert_eq!(c.clear_faults().unwrap().len(), 1);
    let after = c.tick(60.0);
    assert_eq!(after.sample.state, EngineState::Regulating);
    assert!(after.new_faults.is_empty());
}
