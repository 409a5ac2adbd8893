//! `smagrip eval`: the paper's evaluation protocol on the simulator.
//!
//! 1. **Steady-state tests** at 35, 40, …, 70 °C (the paper's Fig. 7): the
//!    spring starts at rest at ambient, the setpoint is applied at t = 0, the
//!    run settles for `settle_s` and is then averaged over a `window_s`
//!    (5-minute) window, as the paper averaged its thermistor readings.
//! 2. **Dynamic setpoint tracking** (the paper's Fig. 5): a staircase of
//!    setpoint changes up and down across the range.
//!
//! Every test drives the real [`ControlCore`] — the same supervisor, observation
//! builder and controller code as the daemon — against the simulated plant in
//! lockstep, so the whole protocol takes well under a second. Each test's
//! plant noise is seeded from `--seed` and the test's index.

pub mod metrics;

pub use metrics::SetpointMetrics;

use crate::control::Controller;
use crate::engine::{Backend, ControlCore, CoreConfig, SimBackend};
use crate::plant::PlantParams;
use crate::recording::{Recording, RecordingRow};
use crate::safety::SafetyConfig;
use serde::Serialize;

/// Timing of the protocol.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Protocol {
    pub setpoints_c: Vec<f64>,
    pub settle_s: f64,
    pub window_s: f64,
    pub period_s: f64,
    /// (time, setpoint) steps of the tracking task.
    pub tracking_steps: Vec<(f64, f64)>,
    pub tracking_duration_s: f64,
}

impl Default for Protocol {
    fn default() -> Self {
        Protocol {
            setpoints_c: (0..8).map(|i| 35.0 + 5.0 * i as f64).collect(),
            settle_s: 300.0,
            window_s: 300.0,
            period_s: 0.5,
            tracking_steps: vec![
                (0.0, 35.0),
                (150.0, 45.0),
                (300.0, 40.0),
                (450.0, 55.0),
                (600.0, 50.0),
                (750.0, 65.0),
                (900.0, 60.0),
                (1050.0, 70.0),
                (1200.0, 45.0),
            ],
            tracking_duration_s: 1350.0,
        }
    }
}

/// The machine-readable result (`--json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    pub controller: String,
    pub plant: String,
    pub seed: u64,
    pub protocol: Protocol,
    pub setpoints: Vec<SetpointMetrics>,
    pub summary: Summary,
    pub tracking: TrackingMetrics,
}

/// The rows comparable with the paper's 0.26 °C and 0.41 °C.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Mean steady-state error over the setpoints below 50 °C.
    pub sse_below_50_c: f64,
    /// Mean steady-state error over the setpoints 50–70 °C.
    pub sse_50_to_70_c: f64,
    pub max_overshoot_c: f64,
    pub mean_switches_per_min: f64,
}

/// Metrics of the tracking task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingMetrics {
    pub duration_s: f64,
    pub mae_c: f64,
    pub rms_c: f64,
    /// Largest excursion above the current setpoint after an upward step.
    pub max_overshoot_c: f64,
    /// Mean time to enter ±0.5 °C for good after each step (steps that never settle excluded).
    pub mean_settling_time_s: Option<f64>,
    pub steps_settled: usize,
    pub steps: usize,
    pub switches_per_min: f64,
    pub fan_toggles_per_min: f64,
    pub energy_j: f64,
}

/// Full trajectories, for `--record-dir` and plots.
pub struct EvalRecordings {
    pub setpoints: Vec<(f64, Recording)>,
    pub tracking: Recording,
}

/// A plant that broke off a test (an external plant that exited, answered
/// garbage or fell silent); the test ends with this error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct PlantFailure(pub String);

/// Builds the plant of one test from the test's seed.
pub type BackendMaker<'a> = dyn Fn(u64) -> Result<Box<dyn Backend>, PlantFailure> + 'a;

/// Run a schedule of setpoints against any backend, in lockstep; one row per tick.
pub fn run_schedule_on(
    backend: Box<dyn Backend>,
    controller: Box<dyn Controller>,
    period_s: f64,
    steps: &[(f64, f64)],
    duration_s: f64,
) -> Result<Vec<RecordingRow>, PlantFailure> {
    let cfg = CoreConfig {
        period_s,
        ..CoreConfig::default()
    };
    let mut core = ControlCore::new(cfg, backend, controller, SafetyConfig::default());
    let ticks = (duration_s / period_s).round() as usize;
    let mut rows = Vec::with_capacity(ticks);
    let mut next_step = 0;
    for k in 0..ticks {
        let t_s = k as f64 * period_s;
        while next_step < steps.len() && steps[next_step].0 <= t_s + 1e-9 {
            // Protocol setpoints are inside the envelope; a rejection is a protocol bug.
            if let Err(e) = core.set_setpoint(Some(steps[next_step].1)) {
                tracing::error!("eval protocol setpoint refused: {e}");
            }
            next_step += 1;
        }
        let tick = core.tick(t_s);
        if let Some(failure) = core.backend().failure() {
            return Err(PlantFailure(format!("at t = {t_s} s: {failure}")));
        }
        if let Some(row) = tick.row {
            rows.push(row);
        }
    }
    Ok(rows)
}

/// The controller's error, or the plant's.
enum SimOrController<E> {
    Controller(E),
    Plant(PlantFailure),
}

impl<E> From<PlantFailure> for SimOrController<E> {
    fn from(f: PlantFailure) -> Self {
        SimOrController::Plant(f)
    }
}

/// Run the whole protocol on the simulated `plant`. `make_controller` builds a
/// fresh controller per test.
pub fn evaluate<E>(
    plant: &PlantParams,
    seed: u64,
    protocol: &Protocol,
    mut make_controller: impl FnMut() -> Result<Box<dyn Controller>, E>,
) -> Result<(EvalReport, EvalRecordings), E> {
    let result = evaluate_on(
        plant,
        &|s| Ok(Box::new(SimBackend::new(plant.clone(), s)) as Box<dyn Backend>),
        seed,
        protocol,
        || make_controller().map_err(SimOrController::Controller),
    );
    match result {
        Ok(r) => Ok(r),
        Err(SimOrController::Controller(e)) => Err(e),
        // The simulator has no failure path (SimBackend::failure is always None).
        Err(SimOrController::Plant(f)) => unreachable!("the simulated plant failed: {f}"),
    }
}

/// [`evaluate`] on plants that `make_backend(seed)` builds (the
/// concealed-effect plant of [`crate::synth`], an external process);
/// `plant` names it in the report and gives the heater power the energy
/// figures use.
pub fn evaluate_on<E: From<PlantFailure>>(
    plant: &PlantParams,
    make_backend: &BackendMaker<'_>,
    seed: u64,
    protocol: &Protocol,
    mut make_controller: impl FnMut() -> Result<Box<dyn Controller>, E>,
) -> Result<(EvalReport, EvalRecordings), E> {
    let power = plant.heater.power_at_full_duty_w;
    let mut setpoints = Vec::new();
    let mut recordings = Vec::new();
    let mut kind = String::new();
    for (i, &sp) in protocol.setpoints_c.iter().enumerate() {
        let controller = make_controller()?;
        kind = controller.kind().to_string();
        let duration = protocol.settle_s + protocol.window_s;
        let rows = run_schedule_on(
            make_backend(seed.wrapping_add(i as u64))?,
            controller,
            protocol.period_s,
            &[(0.0, sp)],
            duration,
        )
        .map_err(|f| PlantFailure(format!("steady-state test at {sp} °C: {f}")))?;
        setpoints.push(metrics::setpoint_metrics(
            &rows,
            sp,
            protocol.settle_s,
            power,
        ));
        recordings.push((sp, Recording { rows }));
    }
    let mean_of = |pred: &dyn Fn(f64) -> bool| {
        let v: Vec<f64> = setpoints
            .iter()
            .filter(|m| pred(m.setpoint_c))
            .map(|m| m.steady_state_error_c)
            .collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let summary = Summary {
        sse_below_50_c: mean_of(&|sp| sp < 50.0),
        sse_50_to_70_c: mean_of(&|sp| (50.0..=70.0).contains(&sp)),
        max_overshoot_c: setpoints.iter().map(|m| m.overshoot_c).fold(0.0, f64::max),
        mean_switches_per_min: setpoints.iter().map(|m| m.switches_per_min).sum::<f64>()
            / setpoints.len().max(1) as f64,
    };

    let tracking_rows = run_schedule_on(
        make_backend(seed.wrapping_add(1000))?,
        make_controller()?,
        protocol.period_s,
        &protocol.tracking_steps,
        protocol.tracking_duration_s,
    )
    .map_err(|f| PlantFailure(format!("tracking test: {f}")))?;
    let tracking = tracking_metrics(&tracking_rows, protocol, power);
    let report = EvalReport {
        controller: kind,
        plant: plant.name.clone(),
        seed,
        protocol: protocol.clone(),
        setpoints,
        summary,
        tracking,
    };
    Ok((
        report,
        EvalRecordings {
            setpoints: recordings,
            tracking: Recording {
                rows: tracking_rows,
            },
        },
    ))
}

fn tracking_metrics(rows: &[RecordingRow], protocol: &Protocol, power: f64) -> TrackingMetrics {
    let errors: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.setpoint_c.map(|sp| r.temp_c - sp))
        .collect();
    let n = errors.len().max(1) as f64;
    let mut max_overshoot: f64 = 0.0;
    let mut settling = Vec::new();
    let steps = &protocol.tracking_steps;
    for (i, &(t_start, sp)) in steps.iter().enumerate() {
        let t_end = steps
            .get(i + 1)
            .map_or(protocol.tracking_duration_s, |s| s.0);
        let segment: Vec<RecordingRow> = rows
            .iter()
            .filter(|r| r.t_s >= t_start && r.t_s < t_end)
            .copied()
            .collect();
        let upward = i == 0 || sp > steps[i - 1].1;
        if upward {
            max_overshoot = segment
                .iter()
                .map(|r| r.temp_c - sp)
                .fold(max_overshoot, f64::max);
        }
        if let Some(t) = metrics::settling_time_s(&segment, sp) {
            settling.push(t - t_start);
        }
    }
    let all: Vec<&RecordingRow> = rows.iter().collect();
    let minutes = protocol.tracking_duration_s / 60.0;
    TrackingMetrics {
        duration_s: protocol.tracking_duration_s,
        mae_c: errors.iter().map(|e| e.abs()).sum::<f64>() / n,
        rms_c: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        max_overshoot_c: max_overshoot,
        mean_settling_time_s: (!settling.is_empty())
            .then(|| settling.iter().sum::<f64>() / settling.len() as f64),
        steps_settled: settling.len(),
        steps: steps.len(),
        switches_per_min: metrics::action_switches(&all) as f64 / minutes,
        fan_toggles_per_min: metrics::fan_toggles(&all) as f64 / minutes,
        energy_j: metrics::energy_j(rows, power),
    }
}

impl EvalReport {
    /// A human-readable table.
    pub fn to_table(&self) -> String {
        use std::fmt::Write;
        let opt = |v: Option<f64>| v.map_or("—".to_owned(), |v| format!("{v:.1}"));
        let mut s = String::new();
        let _ = writeln!(
            s,
            "controller {} on plant {} (seed {})",
            self.controller, self.plant, self.seed
        );
        let _ = writeln!(
            s,
            "{:>6} {:>8} {:>7} {:>7} {:>9} {:>7} {:>8} {:>8} {:>7} {:>8}",
            "sp °C",
            "SSE °C",
            "MAE",
            "RMS",
            "overshoot",
            "rise s",
            "settle s",
            "sw/min",
            "fan/min",
            "energy J"
        );
        for m in &self.setpoints {
            let _ = writeln!(
                s,
                "{:>6.1} {:>8.4} {:>7.3} {:>7.3} {:>9.3} {:>7} {:>8} {:>8.1} {:>7.2} {:>8.0}",
                m.setpoint_c,
                m.steady_state_error_c,
                m.mae_c,
                m.rms_c,
                m.overshoot_c,
                opt(m.rise_time_s),
                opt(m.settling_time_s),
                m.switches_per_min,
                m.fan_toggles_per_min,
                m.energy_j
            );
        }
        let _ = writeln!(
            s,
            "summary: SSE below 50 °C {:.4} °C (paper 0.26), 50–70 °C {:.4} °C (paper 0.41), max overshoot {:.3} °C",
            self.summary.sse_below_50_c, self.summary.sse_50_to_70_c, self.summary.max_overshoot_c
        );
        let t = &self.tracking;
        let _ = writeln!(
            s,
            "tracking: MAE {:.3} °C, RMS {:.3} °C, max overshoot {:.3} °C, settled {}/{} steps (mean {} s), {:.1} switches/min",
            t.mae_c,
            t.rms_c,
            t.max_overshoot_c,
            t.steps_settled,
            t.steps,
            opt(t.mean_settling_time_s),
            t.switches_per_min
        );
        s
    }
}

/// The perturbed plants of the robustness study (the paper's Section 4.3
/// risk): every corner of h ±20 %, heater power ±10 % and ambient 18 / 30 °C.
pub fn perturbed_plants(base: &PlantParams) -> Vec<(String, PlantParams)> {
    let mut out = Vec::new();
    for h in [0.8, 1.2] {
        for power in [0.9, 1.1] {
            for ambient in [18.0, 30.0] {
                let mut p = base.clone();
                p.convection.h_natural_w_per_m2_k *= h;
                p.convection.h_forced_w_per_m2_k *= h;
                p.heater.power_at_full_duty_w *= power;
                p.environment.ambient_c = ambient;
                p.name = format!("h×{h} P×{power} T_amb {ambient} °C");
                out.push((p.name.clone(), p));
            }
        }
    }
    out
}

/// One plant's line in the robustness table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobustnessRow {
    pub plant: String,
    pub summary: Summary,
    pub tracking_mae_c: f64,
}

/// The protocol on every perturbed plant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobustnessReport {
    pub controller: String,
    pub rows: Vec<RobustnessRow>,
    /// Means over the perturbed plants.
    pub mean_sse_below_50_c: f64,
    pub mean_sse_50_to_70_c: f64,
    pub worst_overshoot_c: f64,
    pub mean_tracking_mae_c: f64,
}

/// Run the protocol on each of [`perturbed_plants`].
pub fn robustness<E>(
    base: &PlantParams,
    seed: u64,
    protocol: &Protocol,
    mut make_controller: impl FnMut() -> Result<Box<dyn Controller>, E>,
) -> Result<RobustnessReport, E> {
    let mut rows = Vec::new();
    let mut controller = String::new();
    for (name, plant) in perturbed_plants(base) {
        let (report, _) = evaluate(&plant, seed, protocol, &mut make_controller)?;
        controller = report.controller.clone();
        rows.push(RobustnessRow {
            plant: name,
            summary: report.summary,
            tracking_mae_c: report.tracking.mae_c,
        });
    }
    let n = rows.len().max(1) as f64;
    Ok(RobustnessReport {
        controller,
        mean_sse_below_50_c: rows.iter().map(|r| r.summary.sse_below_50_c).sum::<f64>() / n,
        mean_sse_50_to_70_c: rows.iter().map(|r| r.summary.sse_50_to_70_c).sum::<f64>() / n,
        worst_overshoot_c: rows
            .iter()
            .map(|r| r.summary.max_overshoot_c)
            .fold(0.0, f64::max),
        mean_tracking_mae_c: rows.iter().map(|r| r.tracking_mae_c).sum::<f64>() / n,
        rows,
    })
}

impl RobustnessReport {
    pub fn to_table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "controller {} on perturbed plants", self.controller);
        let _ = writeln!(
            s,
            "{:<32} {:>10} {:>10} {:>10} {:>10}",
            "plant", "SSE<50", "SSE50-70", "overshoot", "track MAE"
        );
        for r in &self.rows {
            let _ = writeln!(
                s,
                "{:<32} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
                r.plant,
                r.summary.sse_below_50_c,
                r.summary.sse_50_to_70_c,
                r.summary.max_overshoot_c,
                r.tracking_mae_c
            );
        }
        let _ = writeln!(
            s,
            "{:<32} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
            "mean (overshoot: worst)",
            self.mean_sse_below_50_c,
            self.mean_sse_50_to_70_c,
            self.worst_overshoot_c,
            self.mean_tracking_mae_c
        );
        s
    }
}
