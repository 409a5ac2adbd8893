//! Figures as SVG (plotters): the learning curve and control trajectories
//! like the paper's Fig. 4, 5 and 7. SVG needs no fonts or native libraries
//! and renders in any browser and on code-hosting sites.

use crate::recording::RecordingRow;
use plotters::prelude::*;
use std::path::Path;

/// A figure that could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {reason}")]
pub struct PlotError {
    pub path: String,
    pub reason: String,
}

/// Error constructor naming the figure's file (shared with the sysid report's figures).
pub(crate) fn plot_err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |reason| PlotError {
        path: path.display().to_string(),
        reason,
    }
}

/// Finite range of `values` padded by 5 %, or 0–1 when there is none.
pub(crate) fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo.is_finite() && hi > lo {
        let pad = (hi - lo) * 0.05;
        (lo - pad, hi + pad)
    } else {
        (0.0, 1.0)
    }
}

/// Episode return and its moving average against episode number.
pub fn learning_curve(path: &Path, returns: &[f64], window: usize) -> Result<(), PlotError> {
    let err = plot_err(path);
    let root = SVGBackend::new(path, (900, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let (lo, hi) = range(returns.iter().copied());
    let mut chart = ChartBuilder::on(&root)
        .caption("DQN training: return per episode", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0f64..returns.len().max(1) as f64, lo..hi)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("episode")
        .y_desc("total reward")
        .draw()
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(LineSeries::new(
            returns.iter().enumerate().map(|(i, &r)| (i as f64, r)),
            RGBColor(160, 190, 230).stroke_width(1),
        ))
        .map_err(|e| err(e.to_string()))?
        .label("return")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(160, 190, 230)));
    let w = window.max(1);
    let avg: Vec<(f64, f64)> = (0..returns.len())
        .map(|i| {
            let from = i.saturating_sub(w - 1);
            let slice = &returns[from..=i];
            (i as f64, slice.iter().sum::<f64>() / slice.len() as f64)
        })
        .collect();
    chart
        .draw_series(LineSeries::new(avg, BLUE.stroke_width(2)))
        .map_err(|e| err(e.to_string()))?
        .label(format!("moving average ({w})"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))
}

/// Temperature and setpoint over time (top) and the chosen action (bottom).
pub fn trajectory(path: &Path, title: &str, rows: &[RecordingRow]) -> Result<(), PlotError> {
    let err = plot_err(path);
    let root = SVGBackend::new(path, (1000, 620)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let (top, bottom) = root.split_vertically(420);
    let t_end = rows.last().map_or(1.0, |r| r.t_s.max(1.0));
    let (lo, hi) = range(
        rows.iter()
            .flat_map(|r| [r.temp_c, r.setpoint_c.unwrap_or(f64::NAN)]),
    );
    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(56)
        .build_cartesian_2d(0f64..t_end, lo..hi)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .y_desc("temperature (°C)")
        .draw()
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(LineSeries::new(
            rows.iter().filter_map(|r| r.setpoint_c.map(|s| (r.t_s, s))),
            BLACK.stroke_width(1),
        ))
        .map_err(|e| err(e.to_string()))?
        .label("setpoint")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
    chart
        .draw_series(LineSeries::new(
            rows.iter()
                .filter(|r| r.temp_c.is_finite())
                .map(|r| (r.t_s, r.temp_c)),
            RED.stroke_width(2),
        ))
        .map_err(|e| err(e.to_string()))?
        .label("measured temperature")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| err(e.to_string()))?;

    let mut actions = ChartBuilder::on(&bottom)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0f64..t_end, -0.5f64..11.5)
        .map_err(|e| err(e.to_string()))?;
    actions
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("action")
        .y_labels(7)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    actions
        .draw_series(rows.iter().filter_map(|r| {
            r.action
                .map(|a| Circle::new((r.t_s, a.index() as f64), 1, BLUE.filled()))
        }))
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))
}
