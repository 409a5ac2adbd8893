//! The paper's calibration (its Eq. 3): `h = P_in / (A · (T_steady − T_amb))`.
//!
//! Input is a recording of constant-power runs, each held until the spring
//! reaches thermal equilibrium, some with the fan off (→ `h_natural`) and some
//! with it on (→ `h_forced`). The recording is cut into segments of constant
//! actuation; each heated segment whose last `window_s` seconds are flat
//! (|slope| ≤ `max_slope_c_per_s`) yields one estimate of `h`. Segments still
//! drifting are reported and skipped rather than silently biasing the result:
//! a slope of 0.002 °C/s with τ ≈ 50 s means the spring is still ≈ 0.1 °C from
//! equilibrium, i.e. ≈ 0.2 % of a 50 °C rise.

use super::params::PlantParams;
use crate::recording::{Recording, RecordingRow};
use serde::Serialize;

/// How steady-state segments are recognised.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationOptions {
    /// Length of the tail of each segment that is averaged.
    pub window_s: f64,
    /// Largest |dT/dt| over that window still counted as equilibrium.
    pub max_slope_c_per_s: f64,
    /// Room temperature when the recording has no `ambient_c` column.
    pub ambient_c: f64,
}

impl CalibrationOptions {
    pub fn for_plant(params: &PlantParams) -> CalibrationOptions {
        CalibrationOptions {
            window_s: 60.0,
            max_slope_c_per_s: 0.002,
            ambient_c: params.environment.ambient_c,
        }
    }
}

/// One constant-actuation segment of the recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Segment {
    pub start_s: f64,
    pub end_s: f64,
    pub duty_pct: f64,
    pub fan: bool,
    pub steady_temp_c: f64,
    pub ambient_c: f64,
    pub slope_c_per_s: f64,
    /// `h` from this segment; `None` when it was skipped.
    pub h_w_per_m2_k: Option<f64>,
    /// Why the segment was skipped, if it was.
    pub skipped: Option<String>,
}

/// Calibrated heat-transfer coefficients and the evidence behind them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    pub segments: Vec<Segment>,
    pub h_natural_w_per_m2_k: Option<f64>,
    pub h_forced_w_per_m2_k: Option<f64>,
}

impl Calibration {
    /// The plant with the calibrated coefficients substituted where found.
    pub fn apply(&self, params: &PlantParams) -> PlantParams {
        let mut p = params.clone();
        if let Some(h) = self.h_natural_w_per_m2_k {
            p.convection.h_natural_w_per_m2_k = h;
        }
        if let Some(h) = self.h_forced_w_per_m2_k {
            p.convection.h_forced_w_per_m2_k = h;
        }
        p
    }
}

/// Errors that leave nothing to calibrate.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CalibrationError {
    #[error(
        "no heated constant-power segment reached steady state; hold each power level for several time constants (≥ 5·m·c/(h·A))"
    )]
    NoSteadySegment,
}

/// Apply Eq. 3 to every steady, heated segment of `recording`.
pub fn calibrate_h(
    recording: &Recording,
    params: &PlantParams,
    opts: &CalibrationOptions,
) -> Result<Calibration, CalibrationError> {
    let area = params.spring.surface_area_m2;
    let p_full = params.heater.power_at_full_duty_w;
    let mut segments = Vec::new();
    for rows in constant_actuation_segments(&recording.rows) {
        let first = &rows[0];
        let last = &rows[rows.len() - 1];
        let tail: Vec<&RecordingRow> = rows
            .iter()
            .filter(|r| r.t_s >= last.t_s - opts.window_s && r.temp_c.is_finite())
            .collect();
        let steady_temp_c = mean(tail.iter().map(|r| r.temp_c));
        let ambient_c = {
            let a: Vec<f64> = tail.iter().filter_map(|r| r.ambient_c).collect();
            if a.is_empty() {
                opts.ambient_c
            } else {
                mean(a.iter().copied())
            }
        };
        let slope = slope(&tail);
        let mut seg = Segment {
            start_s: first.t_s,
            end_s: last.t_s,
            duty_pct: first.duty_pct,
            fan: first.fan,
            steady_temp_c,
            ambient_c,
            slope_c_per_s: slope,
            h_w_per_m2_k: None,
            skipped: None,
        };
        let rise = steady_temp_c - ambient_c;
        seg.skipped = if first.duty_pct <= 0.0 {
            Some("no heating power".into())
        } else if last.t_s - first.t_s < opts.window_s || tail.len() < 10 {
            Some(format!("shorter than the {} s window", opts.window_s))
        } else if slope.abs() > opts.max_slope_c_per_s {
            Some(format!(
                "not at steady state (slope {slope:.4} °C/s > {} °C/s)",
                opts.max_slope_c_per_s
            ))
        } else if rise <= 0.5 {
            Some(format!(
                "steady temperature only {rise:.2} °C above ambient"
            ))
        } else {
            None
        };
        if seg.skipped.is_none() {
            let p_in = first.duty_pct / 100.0 * p_full;
            seg.h_w_per_m2_k = Some(p_in / (area * rise));
        }
        segments.push(seg);
    }
    let h_for = |fan: bool| {
        let hs: Vec<f64> = segments
            .iter()
            .filter(|s| s.fan == fan)
            .filter_map(|s| s.h_w_per_m2_k)
            .collect();
        (!hs.is_empty()).then(|| mean(hs.iter().copied()))
    };
    let cal = Calibration {
        h_natural_w_per_m2_k: h_for(false),
        h_forced_w_per_m2_k: h_for(true),
        segments,
    };
    if cal.h_natural_w_per_m2_k.is_none() && cal.h_forced_w_per_m2_k.is_none() {
        return Err(CalibrationError::NoSteadySegment);
    }
    Ok(cal)
}

fn constant_actuation_segments(rows: &[RecordingRow]) -> Vec<&[RecordingRow]> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=rows.len() {
        let boundary = i == rows.len()
            || rows[i].duty_pct != rows[start].duty_pct
            || rows[i].fan != rows[start].fan;
        if boundary {
            out.push(&rows[start..i]);
            start = i;
        }
    }
    out
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

/// Least-squares slope of temperature against time.
fn slope(rows: &[&RecordingRow]) -> f64 {
    if rows.len() < 2 {
        return f64::NAN;
    }
    let tm = mean(rows.iter().map(|r| r.t_s));
    let ym = mean(rows.iter().map(|r| r.temp_c));
    let (num, den) = rows.iter().fold((0.0, 0.0), |(n, d), r| {
        let dt = r.t_s - tm;
        (n + dt * (r.temp_c - ym), d + dt * dt)
    });
    num / den
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Actuation;
    use crate::plant::Plant;

    /// A calibration run on a plant with known h: fan off at 30 %, fan on at 80 %.
    fn calibration_recording(params: &PlantParams, seed: u64) -> Recording {
        let mut plant = Plant::new(params.clone(), seed);
        let mut rows = Vec::new();
        let plan = [
            (30.0, false, 700.0),
            (0.0, false, 60.0),
            (80.0, true, 200.0),
        ];
        let dt = 0.5;
        let mut t = 0.0;
        for (duty_pct, fan, duration_s) in plan {
            let act = Actuation { duty_pct, fan };
            let n = (duration_s / dt) as usize;
            for _ in 0..n {
                let r = plant.measure();
                rows.push(RecordingRow {
                    t_s: t,
                    setpoint_c: None,
                    action: crate::actions::Action::from_actuation(act),
                    duty_pct,
                    fan,
                    temp_c: r.temp_c,
                    ambient_c: Some(params.environment.ambient_c),
                    true_temp_c: None,
                });
                plant.step(act, dt);
                t += dt;
            }
        }
        Recording { rows }
    }

    #[test]
    fn recovers_both_coefficients_within_one_percent() {
        let mut truth = PlantParams::nominal();
        truth.convection.h_natural_w_per_m2_k = 23.7;
        truth.convection.h_forced_w_per_m2_k = 131.0;
        let rec = calibration_recording(&truth, 3);
        let nominal = PlantParams::nominal();
        let cal = calibrate_h(&rec, &nominal, &CalibrationOptions::for_plant(&nominal)).unwrap();
        let nat = cal.h_natural_w_per_m2_k.unwrap();
        let forced = cal.h_forced_w_per_m2_k.unwrap();
        assert!((nat / 23.7 - 1.0).abs() < 0.01, "h_natural {nat}");
        assert!((forced / 131.0 - 1.0).abs() < 0.01, "h_forced {forced}");
        // The unheated segment is reported and skipped.
        assert_eq!(cal.segments.len(), 3);
        assert!(cal.segments[1].skipped.is_some());
        let applied = cal.apply(&nominal);
        assert_eq!(applied.convection.h_natural_w_per_m2_k, nat);
    }

    #[test]
    fn refuses_segments_that_never_settled() {
        let params = PlantParams::nominal();
        let mut rec = calibration_recording(&params, 1);
        // Keep only the first 60 s of the fan-off heating: far from equilibrium.
        rec.rows.retain(|r| r.t_s < 60.0);
        let err = calibrate_h(&rec, &params, &CalibrationOptions::for_plant(&params)).unwrap_err();
        assert_eq!(err, CalibrationError::NoSteadySegment);
    }
}
