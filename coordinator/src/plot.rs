//! Figures of a run, like the paper's: the actions over time with x* marked, ||x - x*|| on a log
//! axis, and the observation errors z - ẑ; outage windows are shaded. PNG and SVG, with an
//! embedded font (DejaVu Sans) so they render on machines with no fonts installed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use nash_agent::scenario::Scenario;

use crate::record::Recorder;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {file}: {message}")]
pub struct PlotError {
    pub file: String,
    pub message: String,
}

/// Writes `actions`, `error` and `observer` figures (PNG and SVG) into `dir`; returns the paths.
pub fn write_figures(s: &Scenario, rec: &Recorder, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let mut out = Vec::new();
    for (stem, kind) in [("actions", Kind::Actions), ("ne_error", Kind::Error), ("observer_error", Kind::Observer)] {
        let png = dir.join(format!("{stem}.png"));
        let svg = dir.join(format!("{stem}.svg"));
        // Drawn under a temporary name and renamed when complete: a reader never sees half a figure.
        let (png_tmp, svg_tmp) = (dir.join(format!("{stem}.partial.png")), dir.join(format!("{stem}.partial.svg")));
        let err = |p: &Path, e: String| PlotError { file: p.display().to_string(), message: e };
        {
            let root = BitMapBackend::new(&png_tmp, (1000, 620)).into_drawing_area();
            draw(&root, s, rec, kind).map_err(|e| err(&png, e))?;
            root.present().map_err(|e| err(&png, e.to_string()))?;
        }
        std::fs::rename(&png_tmp, &png).map_err(|e| err(&png, e.to_string()))?;
        {
            let root = SVGBackend::new(&svg_tmp, (1000, 620)).into_drawing_area();
            draw(&root, s, rec, kind).map_err(|e| err(&svg, e))?;
            root.present().map_err(|e| err(&svg, e.to_string()))?;
        }
        std::fs::rename(&svg_tmp, &svg).map_err(|e| err(&svg, e.to_string()))?;
        out.push(png);
        out.push(svg);
    }
    Ok(out)
}

#[derive(Clone, Copy)]
enum Kind {
    Actions,
    Error,
    Observer,
}

fn palette(k: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    C[k % C.len()]
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, s: &Scenario, rec: &Recorder, kind: Kind) -> Result<(), String> {
    let e = |x: &dyn std::fmt::Display| x.to_string();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let smp = &rec.samples;
    let t_end = s.integration.horizon;
    let nd = s.players * s.dim;
    let what = match kind {
        Kind::Actions => "actions x(t), x* dashed",
        Kind::Error => "distance to the Nash equilibrium",
        Kind::Observer => "observation errors z - ẑ",
    };
    let title = format!("{} — {}: {} ({})", s.name, s.observer.name(), what, s.gains_label());
    let series: Vec<(String, Vec<(f64, f64)>)> = match kind {
        Kind::Actions => (0..nd).map(|c| (s.coordinate_name(c), smp.iter().map(|p| (p.t, p.x[c])).collect())).collect(),
        Kind::Error => vec![("||x - x*||".to_string(), smp.iter().map(|p| (p.t, p.ne_error.max(1e-12))).collect())],
        Kind::Observer => {
            (0..nd).map(|c| (format!("z{} - ẑ{}", &s.coordinate_name(c)[1..], &s.coordinate_name(c)[1..]), smp.iter().map(|p| (p.t, p.z[c] - p.z_hat[c])).collect())).collect()
        }
    };
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    let (mut lo, mut hi) = series.iter().flat_map(|(_, v)| v.iter().map(|p| finite(p.1))).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if matches!(kind, Kind::Actions) {
        for &v in &rec.x_star {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if !lo.is_finite() || !hi.is_finite() {
        lo = -1.0;
        hi = 1.0;
    }
    if hi - lo < 1e-12 {
        hi += 1.0;
        lo -= 1.0;
    }
    let pad = 0.05 * (hi - lo);
    let mut chart_builder = ChartBuilder::on(root);
    chart_builder.caption(title, ("sans-serif", 20)).margin(12).x_label_area_size(45).y_label_area_size(70);
    let outages: Vec<(f64, f64)> = s.schedule.outages.iter().map(|o| (o.from.max(0.0), o.to.min(t_end))).collect();
    // One body for the log (error) and the linear (actions, observer) charts.
    macro_rules! body {
        ($c:expr, $lo:expr, $hi:expr, $ydesc:expr) => {{
            let (lo, hi) = ($lo, $hi);
            let mut c = $c;
            c.configure_mesh().x_desc("t [s]").y_desc($ydesc).label_style(("sans-serif", 14)).draw().map_err(|x| e(&x))?;
            for &(a, b) in &outages {
                c.draw_series(std::iter::once(Rectangle::new([(a, lo), (b, hi)], RGBColor(255, 200, 200).mix(0.5).filled())))
                    .map_err(|x| e(&x))?
                    .label("communication lost")
                    .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], RGBColor(255, 200, 200).filled()));
            }
            for (k, (name, pts)) in series.iter().enumerate() {
                let col = palette(k);
                c.draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2)))
                    .map_err(|x| e(&x))?
                    .label(name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2)));
                if matches!(kind, Kind::Actions) {
                    let xs = rec.x_star[k];
                    c.draw_series(DashedLineSeries::new(vec![(0.0, xs), (t_end, xs)], 8, 5, col.mix(0.6).stroke_width(1))).map_err(|x| e(&x))?;
                }
            }
            c.configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|x| e(&x))?;
        }};
    }
    match kind {
        Kind::Error => {
            let (lo, hi) = (lo.max(1e-12) * 0.5, hi * 2.0);
            body!(chart_builder.build_cartesian_2d(0.0..t_end, (lo..hi).log_scale()).map_err(|x| e(&x))?, lo, hi, "||x - x*|| (log)");
        }
        Kind::Actions | Kind::Observer => {
            let (lo, hi) = (lo - pad, hi + pad);
            let ydesc = if matches!(kind, Kind::Actions) { "action x_ik" } else { "z_ik - ẑ_ik" };
            body!(chart_builder.build_cartesian_2d(0.0..t_end, lo..hi).map_err(|x| e(&x))?, lo, hi, ydesc);
        }
    }
    Ok(())
}

/// A sweep's figure: `metric` against the first parameter (one line per value of the second),
/// on log axes when the values are positive and span more than a decade.
pub fn write_sweep_figure(params: &[crate::sweep::Param], rows: &[crate::sweep::Row], metric: &str, title: &str, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let png = dir.join("sweep.png");
    let svg = dir.join("sweep.svg");
    let err = |p: &Path, e: String| PlotError { file: p.display().to_string(), message: e };
    let series: Vec<(String, Vec<(f64, f64)>)> = match params.get(1) {
        None => vec![(metric.to_string(), rows.iter().map(|r| (r.point[0], crate::sweep::row_metric(r, metric))).collect())],
        Some(p2) => p2
            .values
            .iter()
            .map(|&v2| (format!("{} = {v2}", p2.path), rows.iter().filter(|r| r.point[1] == v2).map(|r| (r.point[0], crate::sweep::row_metric(r, metric))).collect()))
            .collect(),
    };
    for (path, is_png) in [(&png, true), (&svg, false)] {
        let r = if is_png {
            let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
            draw_sweep(&root, &params[0].path, metric, title, &series).and_then(|_| root.present().map_err(|e| e.to_string()))
        } else {
            let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
            draw_sweep(&root, &params[0].path, metric, title, &series).and_then(|_| root.present().map_err(|e| e.to_string()))
        };
        r.map_err(|e| err(path, e))?;
    }
    Ok(vec![png, svg])
}

fn draw_sweep<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, xname: &str, metric: &str, title: &str, series: &[(String, Vec<(f64, f64)>)]) -> Result<(), String> {
    let e = |x: &dyn std::fmt::Display| x.to_string();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let pts: Vec<(f64, f64)> = series.iter().flat_map(|(_, v)| v.iter().copied()).filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
    if pts.is_empty() {
        return Err(format!("no finite values of {metric} to plot"));
    }
    let (x0, x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let logx = x0 > 0.0 && x1 / x0 > 10.0;
    let logy = y0 > 0.0 && y1 / y0 > 10.0;
    let widen = |a: f64, b: f64, log: bool| {
        if log {
            (a / 1.5, b * 1.5)
        } else if b - a < 1e-300 {
            (a - 1.0, b + 1.0)
        } else {
            (a - 0.05 * (b - a), b + 0.05 * (b - a))
        }
    };
    let (x0, x1) = widen(x0, x1, logx);
    let (y0, y1) = widen(y0, y1, logy);
    let mut cb = ChartBuilder::on(root);
    cb.caption(title, ("sans-serif", 18)).margin(12).x_label_area_size(45).y_label_area_size(80);
    macro_rules! body {
        ($c:expr) => {{
            let mut c = $c;
            let fx = |v: &f64| compact(*v);
            let fy = |v: &f64| compact(*v);
            c.configure_mesh()
                .x_desc(xname)
                .y_desc(metric)
                .x_labels(8)
                .y_labels(8)
                .x_label_formatter(&fx)
                .y_label_formatter(&fy)
                .light_line_style(WHITE)
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(|x| e(&x))?;
            for (k, (name, v)) in series.iter().enumerate() {
                let col = palette(k);
                let v: Vec<(f64, f64)> = v.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
                c.draw_series(LineSeries::new(v.clone(), col.stroke_width(2)))
                    .map_err(|x| e(&x))?
                    .label(name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2)));
                c.draw_series(v.iter().map(|&p| Circle::new(p, 4, col.filled()))).map_err(|x| e(&x))?;
            }
            c.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).label_font(("sans-serif", 13)).draw().map_err(|x| e(&x))?;
        }};
    }
    match (logx, logy) {
        (true, true) => body!(cb.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale()).map_err(|x| e(&x))?),
        (true, false) => body!(cb.build_cartesian_2d((x0..x1).log_scale(), y0..y1).map_err(|x| e(&x))?),
        (false, true) => body!(cb.build_cartesian_2d(x0..x1, (y0..y1).log_scale()).map_err(|x| e(&x))?),
        (false, false) => body!(cb.build_cartesian_2d(x0..x1, y0..y1).map_err(|x| e(&x))?),
    }
    Ok(())
}

/// A short tick label: 3 significant digits, scientific outside [1e-2, 1e4).
fn compact(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if !(1e-2..1e4).contains(&a) {
        format!("{v:.2e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}
