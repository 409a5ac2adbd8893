//! Where the model is wrong: residuals broken down by operating regime.
//!
//! A residual (measured − simulated) that is white noise everywhere means the
//! model is complete; missing physics shows up as a bias that concentrates in
//! one regime, and *which* regime names the mechanism: a bias that flips sign
//! between heating and cooling inside one temperature window is a hysteretic
//! transformation; one that appears right after every actuation change and
//! fades is a lag or a delay; one that follows the fan's switching is fan
//! dynamics; one that grows with elapsed time is a drifting room or a warming
//! enclosure. Each sample belongs to one regime per family:
//!
//! - temperature band (5 °C) × direction (heating / cooling / holding),
//! - fan state and the 10 s after a fan switch,
//! - duty level,
//! - time since the last actuation change,
//! - elapsed time (quarters of the recording).

use super::replay::Trace;
use serde::Serialize;

/// Seconds after a fan switch counted as its transition.
const FAN_TRANSITION_S: f64 = 10.0;
/// |dT/dt| below this is "holding".
const HOLDING_C_PER_S: f64 = 0.03;
/// Regimes with fewer samples are not reported.
const MIN_SAMPLES: usize = 20;

/// The residual statistics of one regime.
#[derive(Debug, Clone, Serialize)]
pub struct RegimeStat {
    /// Family: `temperature`, `fan`, `duty`, `since_change`, `elapsed`.
    pub family: &'static str,
    pub regime: String,
    pub samples: usize,
    pub mean_residual_c: f64,
    pub rms_residual_c: f64,
    /// This regime's share of the total squared residual.
    pub share_of_error: f64,
    /// Share of error over share of samples; > 1 means the error concentrates here.
    pub concentration: f64,
    /// Mean over its standard error, with the standard error widened for the
    /// residuals' autocorrelation.
    pub t_stat: f64,
}

/// Smoothed measured slope, °C/s (central difference over ±2 samples).
pub fn measured_slope(trace: &Trace) -> Vec<f64> {
    // Within each recording: a slope across the seam of two would be meaningless.
    trace
        .segment_ranges()
        .flat_map(|range| range.clone().map(move |k| (k, range.clone())))
        .map(|(k, range)| {
            let a = k.saturating_sub(2).max(range.start);
            let b = (k + 2).min(range.end.saturating_sub(1));
            let dt = trace.t_s[b] - trace.t_s[a];
            let (ya, yb) = (trace.measured_c[a], trace.measured_c[b]);
            if dt > 0.0 && ya.is_finite() && yb.is_finite() {
                (yb - ya) / dt
            } else {
                0.0
            }
        })
        .collect()
}

/// Lag-1 autocorrelation of a series (finite values only).
pub fn lag1_autocorrelation(r: &[f64]) -> f64 {
    let v: Vec<f64> = r.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 3 {
        return 0.0;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let var: f64 = v.iter().map(|x| (x - mean).powi(2)).sum();
    if var <= 0.0 {
        return 0.0;
    }
    let cov: f64 = v.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum();
    (cov / var).clamp(-0.99, 0.99)
}

/// Regime labels of every sample, one list per family.
// Sample k is read together with k − 1 and k − 2 of several columns: an index loop.
#[allow(clippy::needless_range_loop)]
fn labels(trace: &Trace) -> Vec<(&'static str, Vec<String>)> {
    let n = trace.len();
    let slope = measured_slope(trace);
    let t0 = trace.t_s.first().copied().unwrap_or(0.0);
    let duration = trace.duration_s().max(1e-9);
    let mut temperature = Vec::with_capacity(n);
    let mut fan = Vec::with_capacity(n);
    let mut duty = Vec::with_capacity(n);
    let mut since = Vec::with_capacity(n);
    let mut elapsed = Vec::with_capacity(n);
    let mut last_fan_switch: Option<(f64, bool)> = None;
    let mut last_change_s = t0;
    for k in 0..n {
        let t = trace.t_s[k];
        let temp = trace.measured_c[k];
        let band = (temp / 5.0).floor() * 5.0;
        let direction = if slope[k] > HOLDING_C_PER_S {
            "heating"
        } else if slope[k] < -HOLDING_C_PER_S {
            "cooling"
        } else {
            "holding"
        };
        temperature.push(format!("{direction} {band:.0}–{:.0} °C", band + 5.0));
        // The actuation that produced sample k was applied after sample k − 1.
        if k > 0 {
            let changed = trace.duty_pct[k - 1] != trace.duty_pct[k.saturating_sub(2)]
                || trace.fan[k - 1] != trace.fan[k.saturating_sub(2)];
            if changed && k >= 2 {
                last_change_s = trace.t_s[k - 1];
            }
            if k >= 2 && trace.fan[k - 1] != trace.fan[k - 2] {
                last_fan_switch = Some((trace.t_s[k - 1], trace.fan[k - 1]));
            }
        }
        let acting_fan = k > 0 && trace.fan[k - 1];
        let acting_duty = if k > 0 { trace.duty_pct[k - 1] } else { 0.0 };
        fan.push(match last_fan_switch {
            Some((at, true)) if t - at <= FAN_TRANSITION_S => "fan switched on ≤ 10 s ago".into(),
            Some((at, false)) if t - at <= FAN_TRANSITION_S => "fan switched off ≤ 10 s ago".into(),
            _ if acting_fan => "fan on".into(),
            _ => "fan off".into(),
        });
        duty.push(
            match acting_duty {
                d if d <= 0.0 => "duty 0 %",
                d if d <= 30.0 => "duty 10–30 %",
                d if d <= 60.0 => "duty 40–60 %",
                _ => "duty 70–100 %",
            }
            .into(),
        );
        let age = t - last_change_s;
        since.push(
            match age {
                a if a <= 1.0 => "≤ 1 s after an actuation change",
                a if a <= 5.0 => "1–5 s after an actuation change",
                a if a <= 20.0 => "5–20 s after an actuation change",
                _ => "> 20 s after an actuation change",
            }
            .into(),
        );
        let q = (((t - t0) / duration) * 4.0).floor().clamp(0.0, 3.0) as usize;
        elapsed.push(
            [
                "elapsed 0–25 %",
                "elapsed 25–50 %",
                "elapsed 50–75 %",
                "elapsed 75–100 %",
            ][q]
                .into(),
        );
    }
    vec![
        ("temperature", temperature),
        ("fan", fan),
        ("duty", duty),
        ("since_change", since),
        ("elapsed", elapsed),
    ]
}

/// Residual statistics by regime over the samples `range` of `trace`.
pub fn breakdown(
    trace: &Trace,
    residual: &[f64],
    range: std::ops::Range<usize>,
) -> Vec<RegimeStat> {
    let families = labels(trace);
    let rho = lag1_autocorrelation(&residual[range.clone()]);
    let inflation = ((1.0 + rho) / (1.0 - rho)).max(1.0);
    let total_sq: f64 = residual[range.clone()]
        .iter()
        .filter(|r| r.is_finite())
        .map(|r| r * r)
        .sum();
    let total_n = residual[range.clone()]
        .iter()
        .filter(|r| r.is_finite())
        .count()
        .max(1);
    let mut out = Vec::new();
    for (family, labels) in families {
        let mut groups: Vec<(String, Vec<f64>)> = Vec::new();
        for k in range.clone() {
            let r = residual[k];
            if !r.is_finite() {
                continue;
            }
            match groups.iter_mut().find(|(l, _)| *l == labels[k]) {
                Some((_, v)) => v.push(r),
                None => groups.push((labels[k].clone(), vec![r])),
            }
        }
        groups.sort_by(|a, b| a.0.cmp(&b.0));
        for (regime, v) in groups {
            if v.len() < MIN_SAMPLES {
                continue;
            }
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            let sq: f64 = v.iter().map(|r| r * r).sum();
            let var = v.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
            let se = (var * inflation / n).sqrt();
            let share_err = if total_sq > 0.0 { sq / total_sq } else { 0.0 };
            let share_n = n / total_n as f64;
            out.push(RegimeStat {
                family,
                regime,
                samples: v.len(),
                mean_residual_c: mean,
                rms_residual_c: (sq / n).sqrt(),
                share_of_error: share_err,
                concentration: share_err / share_n,
                t_stat: if se > 0.0 { mean / se } else { 0.0 },
            });
        }
    }
    out
}

/// Parse the band and direction back out of a temperature regime label.
fn band_of(regime: &str) -> Option<(&str, f64)> {
    let (dir, rest) = regime.split_once(' ')?;
    let lo: f64 = rest.split('–').next()?.parse().ok()?;
    Some((dir, lo))
}

/// The mismatch in words: where the error concentrates, with numbers.
pub fn describe(stats: &[RegimeStat], rmse_c: f64, noise_c: f64) -> Vec<String> {
    let mut out = Vec::new();
    if rmse_c <= 1.5 * noise_c {
        out.push(format!(
            "residual RMSE {rmse_c:.3} °C is at the sensor's noise level ({noise_c:.3} °C): no systematic mismatch"
        ));
        return out;
    }
    // Hysteresis: opposite-signed significant bias heating vs cooling over neighbouring bands.
    let temp: Vec<&RegimeStat> = stats.iter().filter(|s| s.family == "temperature").collect();
    // A regime's bias is worth a sentence when it stands well above the noise
    // and is a sizeable part of the overall error. (The t statistic, widened for
    // the residuals' autocorrelation, is reported but too conservative here: a
    // missing term makes the residual a slow bias, so n_eff is small.)
    let material = |s: &RegimeStat| s.mean_residual_c.abs() > (3.0 * noise_c).max(0.25 * rmse_c);
    let significant = |s: &&RegimeStat| material(s);
    // Direction-dependent bias: negative while heating (the measurement or the
    // spring falls behind the model) and positive while cooling. Confined to a
    // window of bands it is a phase transformation's signature; spread over the
    // whole range it is a lag or a delay.
    let branch = |dir: &str, negative: bool| -> Option<(f64, f64, f64, bool)> {
        let mut bands: Vec<(f64, &RegimeStat)> = temp
            .iter()
            .filter(|s| s.regime.starts_with(dir))
            .filter_map(|s| band_of(&s.regime).map(|(_, lo)| (lo, *s)))
            .collect();
        bands.sort_by(|a, b| a.0.total_cmp(&b.0));
        let hit = |s: &RegimeStat| significant(&s) && (s.mean_residual_c < 0.0) == negative;
        // The longest run of adjacent significant bands.
        let mut best: Option<(usize, usize)> = None;
        let mut i = 0;
        while i < bands.len() {
            if hit(bands[i].1) {
                let mut j = i;
                while j + 1 < bands.len()
                    && hit(bands[j + 1].1)
                    && bands[j + 1].0 - bands[j].0 <= 5.0
                {
                    j += 1;
                }
                if best.is_none_or(|(a, b)| j - i > b - a) {
                    best = Some((i, j));
                }
                i = j + 1;
            } else {
                i += 1;
            }
        }
        let (a, b) = best?;
        let run = &bands[a..=b];
        let n: usize = run.iter().map(|x| x.1.samples).sum();
        let mean = run
            .iter()
            .map(|x| x.1.mean_residual_c * x.1.samples as f64)
            .sum::<f64>()
            / n as f64;
        let localised = run.len() * 5 <= bands.len() * 3 && run.len() < bands.len();
        Some((run[0].0, run[run.len() - 1].0 + 5.0, mean, localised))
    };
    if let (Some(h), Some(c)) = (branch("heating", true), branch("cooling", false)) {
        let kind = if h.3 && c.3 {
            "opposite signs on the two branches, each confined to a window: hysteretic and temperature-localised"
        } else {
            "opposite signs on the two branches across most of the range: the reading or the actuation trails the model (rate-dependent)"
        };
        out.push(format!(
            "{:+.2} °C mean residual while heating through {:.0}–{:.0} °C, {:+.2} °C while cooling through {:.0}–{:.0} °C: {kind}",
            h.2, h.0, h.1, c.2, c.0, c.1
        ));
    }
    let mut ranked: Vec<&RegimeStat> = stats
        .iter()
        .filter(|s| material(s) && s.concentration > 1.2)
        .collect();
    ranked.sort_by(|a, b| b.concentration.total_cmp(&a.concentration));
    for s in ranked.iter().take(4) {
        out.push(format!(
            "{}: mean residual {:+.2} °C, RMS {:.2} °C over {} samples — {:.0} % of the squared error in {:.0} % of the samples",
            s.regime,
            s.mean_residual_c,
            s.rms_residual_c,
            s.samples,
            100.0 * s.share_of_error,
            100.0 * s.share_of_error / s.concentration.max(1e-9)
        ));
    }
    let elapsed: Vec<&RegimeStat> = stats.iter().filter(|s| s.family == "elapsed").collect();
    if let (Some(first), Some(last)) = (elapsed.first(), elapsed.last())
        && (last.mean_residual_c - first.mean_residual_c).abs() > (3.0 * noise_c).max(0.25 * rmse_c)
    {
        out.push(format!(
            "the bias moves from {:+.2} °C in the first quarter to {:+.2} °C in the last: something slow (room, enclosure) drifts over the session",
            first.mean_residual_c, last.mean_residual_c
        ));
    }
    if out.is_empty() {
        out.push(format!(
            "residual RMSE {rmse_c:.3} °C is above the noise level ({noise_c:.3} °C) but spread evenly over every regime"
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(n: usize) -> Trace {
        Trace {
            t_s: (0..n).map(|k| k as f64 * 0.5).collect(),
            measured_c: (0..n)
                .map(|k| {
                    if k < n / 2 {
                        30.0 + k as f64 * 0.1
                    } else {
                        30.0 + (n - k) as f64 * 0.1
                    }
                })
                .collect(),
            duty_pct: (0..n).map(|k| if k < n / 2 { 80.0 } else { 0.0 }).collect(),
            fan: (0..n).map(|k| k >= n / 2).collect(),
            segments: vec![crate::sysid::replay::Segment {
                start: 0,
                start_c: 30.0,
            }],
        }
    }

    #[test]
    fn a_bias_on_heating_only_is_located_there() {
        let t = trace(400);
        let slope = measured_slope(&t);
        let residual: Vec<f64> = slope
            .iter()
            .enumerate()
            .map(|(k, s)| {
                if *s > 0.0 {
                    -1.0
                } else {
                    0.01 * ((k % 3) as f64 - 1.0)
                }
            })
            .collect();
        let stats = breakdown(&t, &residual, 0..400);
        let heating: Vec<&RegimeStat> = stats
            .iter()
            .filter(|s| s.regime.starts_with("heating"))
            .collect();
        assert!(!heating.is_empty());
        assert!(
            heating
                .iter()
                .all(|s| (s.mean_residual_c + 1.0).abs() < 1e-9)
        );
        let fan_on = stats.iter().find(|s| s.regime == "fan on").unwrap();
        assert!(fan_on.mean_residual_c.abs() < 0.05);
        let words = describe(&stats, 0.7, 0.05);
        assert!(words.iter().any(|w| w.contains("heating")), "{words:?}");
    }

    #[test]
    fn noise_only_is_called_noise() {
        let words = describe(&[], 0.055, 0.05);
        assert!(words[0].contains("no systematic mismatch"));
    }

    #[test]
    fn autocorrelation_of_a_slow_wave_is_high_and_of_alternation_negative() {
        let wave: Vec<f64> = (0..500).map(|k| (k as f64 / 50.0).sin()).collect();
        assert!(lag1_autocorrelation(&wave) > 0.95);
        let alt: Vec<f64> = (0..500)
            .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert!(lag1_autocorrelation(&alt) < -0.9);
    }
}
