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

/// The rows of one or more recordings prepared for repeated replays.
///
/// Several recordings (a session and the experiments `smagrip excite`
/// proposed for it) are one trace of consecutive **segments**: each is
/// replayed from its own first reading with a fresh plant, and its times are
/// shifted to follow the previous segment's, so the time axis of the regime
/// breakdown and the figures stays monotonic.
#[derive(Debug, Clone)]
pub struct Trace {
    pub t_s: Vec<f64>,
    pub measured_c: Vec<f64>,
    pub duty_pct: Vec<f64>,
    pub fan: Vec<bool>,
    /// Where each recording starts, in order; the first starts at sample 0.
    pub segments: Vec<Segment>,
}

/// One recording within a [`Trace`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Index of its first sample.
    pub start: usize,
    /// Temperature its replay starts from.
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
            segments: vec![Segment { start: 0, start_c }],
        }
    }

    /// `self` followed by `next` as a further segment, its times shifted to
    /// start one median sample interval after `self` ends.
    pub fn then(mut self, next: &Trace) -> Trace {
        if next.is_empty() {
            return self;
        }
        let offset = self.len();
        let gap_s = self.median_interval_s();
        let shift = match (self.t_s.last(), next.t_s.first()) {
            (Some(end), Some(first)) => end + gap_s - first,
            _ => 0.0,
        };
        self.t_s.extend(next.t_s.iter().map(|t| t + shift));
        self.measured_c.extend_from_slice(&next.measured_c);
        self.duty_pct.extend_from_slice(&next.duty_pct);
        self.fan.extend_from_slice(&next.fan);
        self.segments.extend(next.segments.iter().map(|s| Segment {
            start: s.start + offset,
            start_c: s.start_c,
        }));
        self
    }

    fn median_interval_s(&self) -> f64 {
        let mut d: Vec<f64> = self.t_s.windows(2).map(|w| w[1] - w[0]).collect();
        if d.is_empty() {
            return 0.5;
        }
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    }

    /// The sample ranges of the segments, in order.
    pub fn segment_ranges(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        self.segments.iter().enumerate().map(|(i, s)| {
            let end = self.segments.get(i + 1).map_or(self.len(), |n| n.start);
            s.start..end
        })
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
    replay_into(params, trace, &[], &mut out);
    out
}

/// [`replay`] into a reused buffer (the fitter calls it thousands of times).
/// Each segment starts a fresh plant at its first reading, in a room
/// `room_offsets_c[k]` warmer than `params`' for segment `k` (missing: 0).
pub fn replay_into(
    params: &PlantParams,
    trace: &Trace,
    room_offsets_c: &[f64],
    out: &mut Vec<f64>,
) {
    out.clear();
    for (k, (segment, range)) in trace
        .segments
        .iter()
        .zip(trace.segment_ranges())
        .enumerate()
    {
        let mut segment_params = params.clone();
        segment_params.environment.ambient_c += room_offsets_c.get(k).copied().unwrap_or(0.0);
        let mut plant = Plant::new(segment_params, 0);
        plant.set_temperature(segment.start_c);
        let t0 = trace.t_s.get(range.start).copied().unwrap_or(0.0);
        for k in range.clone() {
            out.push(plant.sensed_temp_c());
            if k + 1 >= range.end {
                break;
            }
            let dt = trace.t_s[k + 1] - t0 - plant.t_s();
            let actuation = crate::actions::Actuation {
                duty_pct: trace.duty_pct[k],
                fan: trace.fan[k],
            };
            plant.step(actuation, dt.max(0.0));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::plant::PlantParams;

    /// A noise-free simulation from `start_c`, the action changing every `hold` samples.
    fn simulate(p: &PlantParams, start_c: f64, hold: usize) -> Vec<RecordingRow> {
        let mut plant = Plant::new(p.clone(), 0);
        plant.set_temperature(start_c);
        let mut rows = Vec::new();
        for k in 0..400 {
            let action = Action::from_index((k / hold) % 12).unwrap_or(Action::OFF);
            rows.push(RecordingRow::open_loop(
                k as f64 * 0.5,
                action,
                plant.sensed_temp_c(),
            ));
            plant.step(action.actuation(), 0.5);
        }
        rows
    }

    fn noise_free() -> PlantParams {
        let mut p = PlantParams::nominal();
        p.sensor.noise_std_c = 0.0;
        p
    }

    #[test]
    fn replaying_a_noise_free_simulation_reproduces_it() {
        let p = noise_free();
        let trace = Trace::from_rows(&simulate(&p, 25.0, 40));
        let sim = replay(&p, &trace);
        let worst = sim
            .iter()
            .zip(&trace.measured_c)
            .map(|(s, m)| (s - m).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{worst}");
    }

    #[test]
    fn each_segment_replays_from_its_own_start_as_if_alone() {
        let p = noise_free();
        let first = Trace::from_rows(&simulate(&p, 25.0, 40));
        let second = Trace::from_rows(&simulate(&p, 41.0, 25));
        let both = first.clone().then(&second);
        assert_eq!(both.segments.len(), 2);
        assert_eq!(
            both.segment_ranges().collect::<Vec<_>>(),
            [0..400, 400..800]
        );
        assert!(
            both.t_s.windows(2).all(|w| w[1] > w[0]),
            "times stay monotonic"
        );
        let sim = replay(&p, &both);
        let alone: Vec<f64> = [replay(&p, &first), replay(&p, &second)].concat();
        assert_eq!(sim.len(), alone.len());
        let worst = sim
            .iter()
            .zip(&alone)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{worst}");
        // A second segment in a room 3 °C warmer is the second recording replayed in that room.
        let mut warmer = p.clone();
        warmer.environment.ambient_c += 3.0;
        let shifted = {
            let mut out = Vec::new();
            replay_into(&p, &both, &[0.0, 3.0], &mut out);
            out
        };
        assert_eq!(shifted[..400], sim[..400]);
        let worst_warm = shifted[400..]
            .iter()
            .zip(&replay(&warmer, &second))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst_warm < 1e-9, "{worst_warm}");
        assert!(shifted[799] > sim[799] + 0.5, "the warmer room shows");
        // …and it reproduces the measured second recording, started at 41 °C.
        assert!((sim[400] - 41.0).abs() < 1e-9);
        let worst_measured = sim[400..]
            .iter()
            .zip(&second.measured_c)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst_measured < 1e-9, "{worst_measured}");
    }
}
