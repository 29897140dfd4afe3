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
        let err = |p: &Path, e: String| PlotError { file: p.display().to_string(), message: e };
        {
            let root = BitMapBackend::new(&png, (1000, 620)).into_drawing_area();
            draw(&root, s, rec, kind).map_err(|e| err(&png, e))?;
            root.present().map_err(|e| err(&png, e.to_string()))?;
        }
        {
            let root = SVGBackend::new(&svg, (1000, 620)).into_drawing_area();
            draw(&root, s, rec, kind).map_err(|e| err(&svg, e))?;
            root.present().map_err(|e| err(&svg, e.to_string()))?;
        }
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
        Kind::Observer => (0..nd)
            .map(|c| (format!("z{} - ẑ{}", &s.coordinate_name(c)[1..], &s.coordinate_name(c)[1..]), smp.iter().map(|p| (p.t, p.z[c] - p.z_hat[c])).collect()))
            .collect(),
    };
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    let (mut lo, mut hi) = series
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| finite(p.1)))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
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
    match kind {
        Kind::Error => {
            let lo = lo.max(1e-12) * 0.5;
            let hi = hi * 2.0;
            let mut c = chart_builder.build_cartesian_2d(0.0..t_end, (lo..hi).log_scale()).map_err(|x| e(&x))?;
            c.configure_mesh().x_desc("t [s]").y_desc("||x - x*|| (log)").label_style(("sans-serif", 14)).draw().map_err(|x| e(&x))?;
            for &(a, b) in &outages {
                c.draw_series(std::iter::once(Rectangle::new([(a, lo), (b, hi)], RGBColor(255, 200, 200).mix(0.5).filled())))
                    .map_err(|x| e(&x))?
                    .label("communication lost")
                    .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], RGBColor(255, 200, 200).filled()));
            }
            for (k, (name, pts)) in series.iter().enumerate() {
                let col = palette(k);
                c.draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2))).map_err(|x| e(&x))?.label(name.clone()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2)));
            }
            c.configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|x| e(&x))?;
        }
        _ => {
            let (lo, hi) = (lo - pad, hi + pad);
            let mut c = chart_builder.build_cartesian_2d(0.0..t_end, lo..hi).map_err(|x| e(&x))?;
            let ydesc = if matches!(kind, Kind::Actions) { "action x_ik" } else { "z_ik - ẑ_ik" };
            c.configure_mesh().x_desc("t [s]").y_desc(ydesc).label_style(("sans-serif", 14)).draw().map_err(|x| e(&x))?;
            for &(a, b) in &outages {
                c.draw_series(std::iter::once(Rectangle::new([(a, lo), (b, hi)], RGBColor(255, 200, 200).mix(0.5).filled())))
                    .map_err(|x| e(&x))?
                    .label("communication lost")
                    .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], RGBColor(255, 200, 200).filled()));
            }
            for (k, (name, pts)) in series.iter().enumerate() {
                let col = palette(k);
                c.draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2))).map_err(|x| e(&x))?.label(name.clone()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2)));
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
        }
    }
    Ok(())
}
