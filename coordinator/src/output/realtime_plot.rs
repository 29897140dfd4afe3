//! The figure of a real-time study: the Nash error ||x - x*|| over time of several runs (player
//! rates, the lockstep reference, a kill and restart), on a log axis; and the map of runs under
//! network faults (loss × delay), each cell coloured by its band; into PNG and SVG.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::output::plot::{log_label, palette, register_font, PlotError, REFERENCE};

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
        // Upper right: every curve starts high on the left and settles low on the right.
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| fail(&e))?;
    root.present().map_err(|e| fail(&e))
}

/// One cell of a fault map: the run's band (max of ||x - x*|| over the last 10 %), its final
/// error, its time to 0.05, and whether it failed.
pub struct FaultCell {
    pub band: f64,
    pub final_error: f64,
    pub time_to_0_05: Option<f64>,
    pub failed: bool,
}

/// A map of runs under faults (rows × columns, e.g. loss × delay), each cell coloured by
/// log10 of its band (green 1e-3 or less, red 1 or more) and labelled with its numbers, into
/// `<stem>.png` and `<stem>.svg`.
pub fn write_fault_map(
    dir: &Path,
    stem: &str,
    title: &str,
    rows: &[String],
    cols: &[String],
    cells: &[Vec<FaultCell>],
) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let size = (260 + 250 * cols.len() as u32, 120 + 110 * rows.len() as u32);
    let (png, svg) = (dir.join(format!("{stem}.png")), dir.join(format!("{stem}.svg")));
    draw_map(BitMapBackend::new(&png, size).into_drawing_area(), title, rows, cols, cells)
        .map_err(|message| PlotError { file: png.display().to_string(), message })?;
    draw_map(SVGBackend::new(&svg, size).into_drawing_area(), title, rows, cols, cells)
        .map_err(|message| PlotError { file: svg.display().to_string(), message })?;
    Ok(vec![png, svg])
}

/// Green (band ≤ 1e-3) through yellow to red (band ≥ 1), on log10 of the band.
fn heat(band: f64) -> RGBColor {
    let u = ((band.max(1e-12).log10() + 3.0) / 3.0).clamp(0.0, 1.0);
    let (r, g) = if u < 0.5 { (2.0 * u, 1.0) } else { (1.0, 2.0 * (1.0 - u)) };
    RGBColor((90.0 + 160.0 * r) as u8, (90.0 + 150.0 * g) as u8, 110)
}

fn draw_map<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    rows: &[String],
    cols: &[String],
    cells: &[Vec<FaultCell>],
) -> Result<(), String> {
    let fail = |e: &dyn std::fmt::Display| e.to_string();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let (w, _) = root.dim_in_pixel();
    root.draw(&Text::new(title.to_string(), (16, 14), ("sans-serif", 18))).map_err(|e| fail(&e))?;
    let (x0, y0, cw, ch) = (200i32, 80i32, ((w as i32 - 240) / cols.len().max(1) as i32), 110i32);
    root.draw(&Text::new("one-way delay ± jitter:".to_string(), (16, y0 - 26), ("sans-serif", 16)))
        .map_err(|e| fail(&e))?;
    for (j, c) in cols.iter().enumerate() {
        root.draw(&Text::new(c.clone(), (x0 + j as i32 * cw + 12, y0 - 26), ("sans-serif", 16)))
            .map_err(|e| fail(&e))?;
    }
    for (i, r) in rows.iter().enumerate() {
        let y = y0 + i as i32 * ch;
        root.draw(&Text::new(r.clone(), (16, y + ch / 2 - 8), ("sans-serif", 16))).map_err(|e| fail(&e))?;
        for (j, cell) in cells.get(i).into_iter().flatten().enumerate().take(cols.len()) {
            let x = x0 + j as i32 * cw;
            let fill = if cell.failed || !cell.band.is_finite() { RGBColor(200, 200, 200) } else { heat(cell.band) };
            root.draw(&Rectangle::new([(x, y), (x + cw - 6, y + ch - 6)], fill.filled())).map_err(|e| fail(&e))?;
            let lines = if cell.failed {
                vec!["failed".to_string()]
            } else {
                vec![
                    format!("band {:.1e}", cell.band),
                    format!("final {:.1e}", cell.final_error),
                    format!("t0.05 {}", cell.time_to_0_05.map_or("never".into(), |t| format!("{t:.2} s"))),
                ]
            };
            for (k, l) in lines.iter().enumerate() {
                root.draw(&Text::new(l.clone(), (x + 12, y + 14 + 26 * k as i32), ("sans-serif", 17)))
                    .map_err(|e| fail(&e))?;
            }
        }
    }
    root.present().map_err(|e| fail(&e))
}
