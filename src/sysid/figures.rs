//! The report's figures (SVG via plotters, like [`crate::plot`]).

use super::Analysis;
use super::regimes::measured_slope;
use crate::plot::{PlotError, plot_err as err, range as span};
use plotters::prelude::*;
use std::path::Path;

/// Every n-th point, so a 40-minute recording stays a light SVG.
const STRIDE: usize = 2;

/// Measured vs nominal vs improved on the held-out data (top) and the residuals (bottom).
pub fn trajectories(path: &Path, a: &Analysis) -> Result<(), PlotError> {
    let e = err(path);
    let trace = &a.holdout_trace;
    // The session's held-out part (experiments' tails are in holdout.csv).
    let range = a.holdout_ranges.first().cloned().unwrap_or(0..0);
    let t: Vec<f64> = trace.t_s[range.clone()].to_vec();
    let measured = &trace.measured_c[range.clone()];
    let nominal = &a.nominal.holdout_sim[range.clone()];
    let improved = &a.improved.holdout_sim[range];
    let root = SVGBackend::new(path, (1100, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let (top, bottom) = root.split_vertically(440);
    let (t0, t1) = (
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(1.0),
    );
    let (lo, hi) = span(measured.iter().chain(nominal).chain(improved).copied());
    let mut chart = ChartBuilder::on(&top)
        .caption(
            "held-out data: measured vs calibrated nominal vs improved",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(56)
        .build_cartesian_2d(t0..t1.max(t0 + 1.0), lo..hi)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .y_desc("temperature (°C)")
        .draw()
        .map_err(|x| e(x.to_string()))?;
    let series: [(&str, &[f64], RGBColor, u32); 3] = [
        // Wide and light, drawn first: it shows as a halo where a model follows it exactly.
        ("measured", measured, RGBColor(170, 170, 170), 4),
        ("nominal (calibrated)", nominal, RED, 1),
        ("improved", improved, BLUE, 1),
    ];
    for (label, y, color, width) in series {
        chart
            .draw_series(LineSeries::new(
                t.iter()
                    .zip(y)
                    .step_by(STRIDE)
                    .filter(|(_, v)| v.is_finite())
                    .map(|(a, b)| (*a, *b)),
                color.stroke_width(width),
            ))
            .map_err(|x| e(x.to_string()))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|x| e(x.to_string()))?;

    let res_nominal: Vec<f64> = measured.iter().zip(nominal).map(|(m, s)| m - s).collect();
    let res_improved: Vec<f64> = measured.iter().zip(improved).map(|(m, s)| m - s).collect();
    let (rlo, rhi) = span(res_nominal.iter().chain(&res_improved).copied());
    let mut res = ChartBuilder::on(&bottom)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(t0..t1.max(t0 + 1.0), rlo..rhi)
        .map_err(|x| e(x.to_string()))?;
    res.configure_mesh()
        .x_desc("time (s)")
        .y_desc("residual (°C)")
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (y, color) in [(&res_nominal, RED), (&res_improved, BLUE)] {
        res.draw_series(LineSeries::new(
            t.iter()
                .zip(y.iter())
                .step_by(STRIDE)
                .filter(|(_, v)| v.is_finite())
                .map(|(a, b)| (*a, *b)),
            color.stroke_width(1),
        ))
        .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// Mean residual by 5 °C band, heating and cooling, before and after: the
/// hysteresis signature of a phase transformation is two opposite-signed humps.
pub fn residual_by_temperature(path: &Path, a: &Analysis) -> Result<(), PlotError> {
    let e = err(path);
    let trace = &a.fit_trace;
    let slope = measured_slope(trace);
    let bands = |res: &[f64], heating: bool| -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        for band in (20..90).step_by(5) {
            let lo = f64::from(band);
            let v: Vec<f64> = (0..trace.len())
                .filter(|&k| {
                    let m = trace.measured_c[k];
                    m >= lo
                        && m < lo + 5.0
                        && if heating {
                            slope[k] > 0.03
                        } else {
                            slope[k] < -0.03
                        }
                })
                .map(|k| res[k])
                .collect();
            if v.len() >= 20 {
                out.push((lo + 2.5, v.iter().sum::<f64>() / v.len() as f64));
            }
        }
        out
    };
    let lines = [
        (
            "heating, nominal",
            bands(&a.nominal.residuals, true),
            RED,
            true,
        ),
        (
            "cooling, nominal",
            bands(&a.nominal.residuals, false),
            RGBColor(240, 140, 0),
            true,
        ),
        (
            "heating, improved",
            bands(&a.improved.residuals, true),
            BLUE,
            false,
        ),
        (
            "cooling, improved",
            bands(&a.improved.residuals, false),
            RGBColor(0, 160, 160),
            false,
        ),
    ];
    let (lo, hi) = span(
        lines
            .iter()
            .flat_map(|l| l.1.iter().map(|p| p.1))
            .chain([0.0]),
    );
    let root = SVGBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "mean residual (measured − model) by temperature and direction",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(20f64..90f64, lo..hi)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("measured temperature (°C)")
        .y_desc("mean residual (°C)")
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (label, pts, color, solid) in lines {
        let style = if solid {
            color.stroke_width(2)
        } else {
            color.stroke_width(1)
        };
        chart
            .draw_series(LineSeries::new(pts.clone(), style))
            .map_err(|x| e(x.to_string()))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
        chart
            .draw_series(pts.into_iter().map(|p| Circle::new(p, 3, color.filled())))
            .map_err(|x| e(x.to_string()))?;
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))
}

/// One kept step: RMS residual by regime on the fitted data before and after
/// the step's effects were added — where each named effect did its work.
pub fn residual_by_regime(path: &Path, a: &Analysis, step: &super::Step) -> Result<(), PlotError> {
    let e = err(path);
    let range = 0..a.fit_trace.len();
    let before = super::regimes::breakdown(&a.fit_trace, &step.before, range.clone());
    let after = super::regimes::breakdown(&a.fit_trace, &step.after, range);
    let rows: Vec<(String, f64, f64)> = before
        .iter()
        .filter_map(|b| {
            after
                .iter()
                .find(|x| x.family == b.family && x.regime == b.regime)
                .map(|x| {
                    (
                        format!("{}: {}", b.family, b.regime),
                        b.rms_residual_c,
                        x.rms_residual_c,
                    )
                })
        })
        .collect();
    let n = rows.len().max(1);
    let hi = rows
        .iter()
        .map(|r| r.1.max(r.2))
        .fold(0.0f64, f64::max)
        .max(1e-3)
        * 1.1;
    let names: Vec<String> = step.effects.iter().map(|x| x.name().to_owned()).collect();
    let root = SVGBackend::new(path, (900, (70 + 26 * n) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    // Three units per row from the bottom: after (blue), before (red), a gap; the
    // label sits on the line between the two bars.
    let rows_i32 = n as i32;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "RMS residual by regime, before (red) / after (blue) {}",
                names.join(" + ")
            ),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(32)
        .y_label_area_size(300)
        .build_cartesian_2d(0f64..hi, 0i32..3 * rows_i32)
        .map_err(|x| e(x.to_string()))?;
    let labels: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels((3 * n + 1).min(400))
        .y_label_formatter(&|y: &i32| {
            if y.rem_euclid(3) == 1 {
                let k = (y / 3) as usize;
                labels
                    .get(n.saturating_sub(k + 1))
                    .cloned()
                    .unwrap_or_default()
            } else {
                String::new()
            }
        })
        .x_desc("RMS residual on the fitted data (°C)")
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (i, (_, b, a)) in rows.iter().enumerate() {
        let k = (n - i - 1) as i32;
        chart
            .draw_series([
                Rectangle::new([(0.0, 3 * k + 1), (*b, 3 * k + 2)], RED.mix(0.7).filled()),
                Rectangle::new([(0.0, 3 * k), (*a, 3 * k + 1)], BLUE.mix(0.7).filled()),
            ])
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))
}
