//! Open-loop replay: the recorded actuations through the plant model.
//!
//! Row *k* of a canonical recording is "sample at `t_s[k]`, then apply the
//! row's actuation until `t_s[k+1]`" (proto/recording.md), so driving a
//! [`Plant`] with the actuation column from the first sample's temperature
//! reproduces the run without feedback. The simulated trajectory is the
//! thermistor element's temperature before noise and quantisation (a fit
//! against quantised model output would have a piecewise-flat cost).
//! Fitting on this free-run trajectory, rather than one step ahead, is what
//! exposes slow physics: a one-step predictor re-anchors on every measurement
//! and hides a drifting heat balance.

use crate::plant::{Plant, PlantParams};
use crate::recording::RecordingRow;

/// The rows of one recording prepared for repeated replays.
#[derive(Debug, Clone)]
pub struct Trace {
    pub t_s: Vec<f64>,
    pub measured_c: Vec<f64>,
    pub duty_pct: Vec<f64>,
    pub fan: Vec<bool>,
    /// Temperature the replay starts from.
    pub start_c: f64,
}

impl Trace {
    pub fn from_rows(rows: &[RecordingRow]) -> Trace {
        // The first reading, not an average: a recording that heats from its
        // first row would bias an average by the rise over the averaged samples.
        let start_c = rows
            .iter()
            .map(|r| r.temp_c)
            .find(|t| t.is_finite())
            .unwrap_or(25.0);
        Trace {
            t_s: rows.iter().map(|r| r.t_s).collect(),
            measured_c: rows.iter().map(|r| r.temp_c).collect(),
            duty_pct: rows.iter().map(|r| r.duty_pct).collect(),
            fan: rows.iter().map(|r| r.fan).collect(),
            start_c,
        }
    }

    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Duration from the first to the last sample.
    pub fn duration_s(&self) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }
}

/// Simulated sensed temperature at every sample of `trace`.
pub fn replay(params: &PlantParams, trace: &Trace) -> Vec<f64> {
    let mut out = Vec::with_capacity(trace.len());
    replay_into(params, trace, &mut out);
    out
}

/// [`replay`] into a reused buffer (the fitter calls it thousands of times).
pub fn replay_into(params: &PlantParams, trace: &Trace, out: &mut Vec<f64>) {
    out.clear();
    let mut plant = Plant::new(params.clone(), 0);
    plant.set_temperature(trace.start_c);
    let t0 = trace.t_s.first().copied().unwrap_or(0.0);
    for k in 0..trace.len() {
        out.push(plant.sensed_temp_c());
        let Some(&next_t) = trace.t_s.get(k + 1) else {
            break;
        };
        let dt = next_t - t0 - plant.t_s();
        let actuation = crate::actions::Actuation {
            duty_pct: trace.duty_pct[k],
            fan: trace.fan[k],
        };
        plant.step(actuation, dt.max(0.0));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::plant::PlantParams;

    #[test]
    fn replaying_a_noise_free_simulation_reproduces_it() {
        let mut p = PlantParams::nominal();
        p.sensor.noise_std_c = 0.0;
        let mut plant = Plant::new(p.clone(), 0);
        let mut rows = Vec::new();
        for k in 0..400 {
            let action = Action::from_index((k / 40) % 12).unwrap_or(Action::OFF);
            let a = action.actuation();
            rows.push(RecordingRow {
                t_s: k as f64 * 0.5,
                setpoint_c: None,
                action: Some(action),
                duty_pct: a.duty_pct,
                fan: a.fan,
                temp_c: plant.sensed_temp_c(),
                ambient_c: None,
                true_temp_c: None,
            });
            plant.step(a, 0.5);
        }
        let trace = Trace::from_rows(&rows);
        let sim = replay(&p, &trace);
        let worst = sim
            .iter()
            .zip(&trace.measured_c)
            .map(|(s, m)| (s - m).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{worst}");
    }
}
