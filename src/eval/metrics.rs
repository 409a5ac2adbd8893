//! The paper's performance measures, computed from a recorded trajectory.
//!
//! All temperatures are as *measured* (the paper averaged thermistor
//! readings), so sensor noise is part of every figure, as on hardware.

use crate::recording::RecordingRow;
use serde::Serialize;

/// Band for "settled", the paper's goal tolerance.
pub const SETTLING_BAND_C: f64 = 0.5;

/// Metrics of one steady-state test (one setpoint).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SetpointMetrics {
    pub setpoint_c: f64,
    /// |mean(T) − T_sp| over the averaging window.
    pub steady_state_error_c: f64,
    /// mean |T − T_sp| over the window.
    pub mae_c: f64,
    /// sqrt(mean (T − T_sp)²) over the window.
    pub rms_c: f64,
    /// max(T) − T_sp over the whole test, floored at 0.
    pub overshoot_c: f64,
    /// 10 % → 90 % of the step from the initial temperature; null if never reached.
    pub rise_time_s: Option<f64>,
    /// From the step until T stays within ±0.5 °C for good; null if it never does.
    pub settling_time_s: Option<f64>,
    /// Action changes per minute inside the window.
    pub switches_per_min: f64,
    /// Fan on/off changes per minute inside the window.
    pub fan_toggles_per_min: f64,
    /// Heater electrical energy over the whole test.
    pub energy_j: f64,
}

/// Compute [`SetpointMetrics`] for rows of one test: the step happens at
/// `rows[0].t_s`, the averaging window is `t ≥ window_start_s`.
pub fn setpoint_metrics(
    rows: &[RecordingRow],
    setpoint_c: f64,
    window_start_s: f64,
    heater_power_w: f64,
) -> SetpointMetrics {
    let t0 = rows.first().map_or(0.0, |r| r.t_s);
    let window: Vec<&RecordingRow> = rows.iter().filter(|r| r.t_s >= window_start_s).collect();
    let errors: Vec<f64> = window.iter().map(|r| r.temp_c - setpoint_c).collect();
    let n = errors.len().max(1) as f64;
    let mean_err = errors.iter().sum::<f64>() / n;
    let mae = errors.iter().map(|e| e.abs()).sum::<f64>() / n;
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let overshoot = rows
        .iter()
        .map(|r| r.temp_c - setpoint_c)
        .fold(0.0, f64::max);
    let window_min = window_minutes(&window);
    SetpointMetrics {
        setpoint_c,
        steady_state_error_c: mean_err.abs(),
        mae_c: mae,
        rms_c: rms,
        overshoot_c: overshoot,
        rise_time_s: rise_time_s(rows, setpoint_c),
        settling_time_s: settling_time_s(rows, setpoint_c).map(|t| t - t0),
        switches_per_min: action_switches(&window) as f64 / window_min,
        fan_toggles_per_min: fan_toggles(&window) as f64 / window_min,
        energy_j: energy_j(rows, heater_power_w),
    }
}

fn window_minutes(rows: &[&RecordingRow]) -> f64 {
    match (rows.first(), rows.last()) {
        (Some(a), Some(b)) if b.t_s > a.t_s => (b.t_s - a.t_s + period(rows)) / 60.0,
        _ => f64::INFINITY,
    }
}

fn period(rows: &[&RecordingRow]) -> f64 {
    if rows.len() >= 2 {
        rows[1].t_s - rows[0].t_s
    } else {
        0.0
    }
}

/// The `p`-th percentile (nearest rank) of ascending `sorted` values; NaN when empty.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (p / 100.0 * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

/// Number of times the action differs from the previous row's.
pub fn action_switches(rows: &[&RecordingRow]) -> usize {
    rows.windows(2)
        .filter(|w| w[0].action != w[1].action)
        .count()
}

/// Number of fan state changes.
pub fn fan_toggles(rows: &[&RecordingRow]) -> usize {
    rows.windows(2).filter(|w| w[0].fan != w[1].fan).count()
}

/// ∑ duty · P_full · Δt, each row's actuation held until the next row.
pub fn energy_j(rows: &[RecordingRow], heater_power_w: f64) -> f64 {
    rows.windows(2)
        .map(|w| w[0].duty_pct / 100.0 * heater_power_w * (w[1].t_s - w[0].t_s))
        .sum()
}

/// 10–90 % rise time of the step from the first row's temperature to the setpoint.
pub fn rise_time_s(rows: &[RecordingRow], setpoint_c: f64) -> Option<f64> {
    let first = rows.first()?;
    let step = setpoint_c - first.temp_c;
    if step.abs() < 1.0 {
        return None;
    }
    let crossing = |fraction: f64| {
        let level = first.temp_c + fraction * step;
        rows.iter()
            .find(|r| {
                if step > 0.0 {
                    r.temp_c >= level
                } else {
                    r.temp_c <= level
                }
            })
            .map(|r| r.t_s)
    };
    Some(crossing(0.9)? - crossing(0.1)?)
}

/// Time of the first row after which every row stays within the settling band.
pub fn settling_time_s(rows: &[RecordingRow], setpoint_c: f64) -> Option<f64> {
    let last_outside = rows
        .iter()
        .rposition(|r| (r.temp_c - setpoint_c).abs() > SETTLING_BAND_C);
    match last_outside {
        None => rows.first().map(|r| r.t_s),
        Some(i) if i + 1 < rows.len() => Some(rows[i + 1].t_s),
        Some(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;

    fn rows(temps: &[f64], actions: &[usize]) -> Vec<RecordingRow> {
        temps
            .iter()
            .zip(actions)
            .enumerate()
            .map(|(k, (&temp_c, &a))| {
                let a = Action::from_index(a).unwrap();
                RecordingRow {
                    t_s: k as f64,
                    setpoint_c: Some(50.0),
                    action: Some(a),
                    duty_pct: a.duty_pct(),
                    fan: a.is_fan(),
                    temp_c,
                    ambient_c: None,
                    true_temp_c: None,
                }
            })
            .collect()
    }

    #[test]
    fn metrics_of_a_hand_made_trajectory() {
        let temps = [30.0, 40.0, 48.0, 51.0, 50.2, 49.8, 50.2, 49.8];
        let acts = [10, 10, 5, 11, 3, 4, 3, 4];
        let r = rows(&temps, &acts);
        let m = setpoint_metrics(&r, 50.0, 4.0, 2.0);
        assert!((m.steady_state_error_c - 0.0).abs() < 1e-12);
        assert!((m.mae_c - 0.2).abs() < 1e-12);
        assert!((m.rms_c - 0.2).abs() < 1e-12);
        assert!((m.overshoot_c - 1.0).abs() < 1e-12);
        // 10 % of the 20 °C step is 32 °C (t = 1), 90 % is 48 °C (t = 2).
        assert_eq!(m.rise_time_s, Some(1.0));
        // Last excursion beyond ±0.5 °C is at t = 3 (51 °C).
        assert_eq!(m.settling_time_s, Some(4.0));
        // Window rows t = 4..7: 3 switches, no fan change, over 4 s.
        assert!((m.switches_per_min - 3.0 / (4.0 / 60.0)).abs() < 1e-9);
        assert_eq!(m.fan_toggles_per_min, 0.0);
        // Energy: duties 100,100,50,0,30,40,30 % over 1 s each at 2 W.
        assert!((m.energy_j - 2.0 * (1.0 + 1.0 + 0.5 + 0.0 + 0.3 + 0.4 + 0.3)).abs() < 1e-9);
    }

    #[test]
    fn never_settling_is_reported_as_none() {
        let r = rows(&[30.0, 35.0, 40.0], &[10, 10, 10]);
        assert_eq!(settling_time_s(&r, 50.0), None);
        assert_eq!(rise_time_s(&r, 50.0), None);
    }
}
