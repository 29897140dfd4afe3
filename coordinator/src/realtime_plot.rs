//! The figure of a real-time study: the Nash error ||x - x*|| over time of several runs (player
//! rates, the lockstep reference, a kill and restart), on a log axis, into PNG and SVG.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::plot::{log_label, palette, register_font, PlotError, REFERENCE};

/// One curve: its label and ||x - x*|| at every step of `dt`.
pub struct Curve<'a> {
    pub label: String,
    pub dt: f64,
    pub error: &'a [f64],
}

/// The first curve (the reference) in the colour of x* in the run figures, then the run palette.
fn colour(k: usize) -> RGBColor {
    if k == 0 {
        REFERENCE
    } else {
        palette(k - 1)
    }
}

/// Writes `<stem>.png` and `<stem>.svg` into `dir`; returns their paths.
pub fn write_error_curves(dir: &Path, stem: &str, title: &str, curves: &[Curve]) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let (png, svg) = (dir.join(format!("{stem}.png")), dir.join(format!("{stem}.svg")));
    draw(BitMapBackend::new(&png, (1000, 560)).into_drawing_area(), title, curves)
        .map_err(|message| PlotError { file: png.display().to_string(), message })?;
    draw(SVGBackend::new(&svg, (1000, 560)).into_drawing_area(), title, curves)
        .map_err(|message| PlotError { file: svg.display().to_string(), message })?;
    Ok(vec![png, svg])
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    curves: &[Curve],
) -> Result<(), String> {
    let horizon = curves.iter().map(|c| c.error.len() as f64 * c.dt).fold(0.0, f64::max).max(1e-3);
    let lo = curves
        .iter()
        .flat_map(|c| c.error.iter().copied())
        .filter(|e| *e > 0.0)
        .fold(f64::INFINITY, f64::min)
        .max(1e-6);
    let hi = curves
        .iter()
        .flat_map(|c| c.error.iter().copied())
        .filter(|e| e.is_finite())
        .fold(0.0, f64::max)
        .max(lo * 10.0);
    let fail = |e: &dyn std::fmt::Display| e.to_string();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..horizon, (lo..hi).log_scale())
        .map_err(|e| fail(&e))?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("||x - x*||")
        .y_label_formatter(&log_label)
        .draw()
        .map_err(|e| fail(&e))?;
    for (k, c) in curves.iter().enumerate() {
        let colour = colour(k);
        // At most about 4000 points a curve.
        let every = (c.error.len() / 4000).max(1);
        let pts: Vec<(f64, f64)> = c
            .error
            .iter()
            .enumerate()
            .step_by(every)
            .filter(|(_, e)| **e > 0.0)
            .map(|(i, e)| (i as f64 * c.dt, *e))
            .collect();
        chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
            .map_err(|e| fail(&e))?
            .label(c.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| fail(&e))?;
    root.present().map_err(|e| fail(&e))
}
