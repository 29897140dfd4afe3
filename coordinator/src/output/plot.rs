//! Figures of a run, like the paper's: the actions over time with x* marked, ||x - x*|| on a log
//! axis, the observation errors z - ẑ, and the players' paths in the plane of their actions
//! (the paper's actions are sensor positions) with x* marked; outage windows are shaded. The
//! start-up, where most of a run happens, gets its own panel beside the rest of the run (each on
//! its own scale), the legend sits beside the panels so that it covers no data, and every axis
//! labels its ticks alike (one number of decimals per axis, powers of ten on log axes). A
//! real-time run has its lockstep reference drawn beside it, thin dark-grey dots over its lines.
//! PNG and SVG, with an embedded font (DejaVu Sans) so they render on machines with no fonts
//! installed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use nash_agent::scenario::Scenario;

use crate::record::{Recorder, Sample};

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Registers the embedded font as `sans-serif` (once).
pub fn register_font() {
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

const SIZE: (u32, u32) = (1200, 640);
const PATHS_SIZE: (u32, u32) = (1400, 700);
const LEGEND_WIDTH: u32 = 200;
/// Tick labels per axis (the formatters compute the same ticks as plotters, to pick decimals).
const X_LABELS: usize = 8;
const Y_LABELS: usize = 9;

/// Writes the figures (PNG and SVG) into `dir`: `actions`, `ne_error`, `observer_error`, and
/// `paths` when the actions have two or more coordinates; returns the paths. The samples of a
/// real-time run's lockstep `reference`, when given, are drawn beside the run's in `actions`,
/// `ne_error` and the whole-run panel of `paths`.
pub fn write_figures(
    s: &Scenario,
    rec: &Recorder,
    reference: Option<&[Sample]>,
    dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut figures = vec![("actions", Kind::Actions), ("ne_error", Kind::Error), ("observer_error", Kind::Observer)];
    if s.dim >= 2 {
        figures.push(("paths", Kind::Paths));
    }
    if rec.samples.is_empty() {
        // A run that integrated no step has nothing to draw: no figure, and none of an earlier
        // run in this directory left to pass for this one's.
        for (stem, _) in figures {
            for ext in ["png", "svg"] {
                let f = dir.join(format!("{stem}.{ext}"));
                if f.exists() {
                    std::fs::remove_file(&f)
                        .map_err(|e| PlotError { file: f.display().to_string(), message: e.to_string() })?;
                }
            }
        }
        return Ok(Vec::new());
    }
    register_font();
    let mut out = Vec::new();
    for (stem, kind) in figures {
        let size = if matches!(kind, Kind::Paths) { PATHS_SIZE } else { SIZE };
        let png = dir.join(format!("{stem}.png"));
        let svg = dir.join(format!("{stem}.svg"));
        // Drawn under a temporary name and renamed when complete: a reader never sees half a figure.
        let (png_tmp, svg_tmp) = (dir.join(format!("{stem}.partial.png")), dir.join(format!("{stem}.partial.svg")));
        let err = |p: &Path, e: String| PlotError { file: p.display().to_string(), message: e };
        {
            let root = BitMapBackend::new(&png_tmp, size).into_drawing_area();
            draw(&root, s, rec, reference, kind).map_err(|e| err(&png, e))?;
            root.present().map_err(|e| err(&png, e.to_string()))?;
        }
        std::fs::rename(&png_tmp, &png).map_err(|e| err(&png, e.to_string()))?;
        {
            let root = SVGBackend::new(&svg_tmp, size).into_drawing_area();
            draw(&root, s, rec, reference, kind).map_err(|e| err(&svg, e))?;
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
    Paths,
}

pub(crate) fn palette(k: usize) -> RGBColor {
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

const OUTAGE: RGBColor = RGBColor(255, 200, 200);
pub(crate) const REFERENCE: RGBColor = RGBColor(20, 20, 20);
/// The lockstep reference of a real-time run, in dots (the palette has a solid grey, x* is black
/// dashes).
pub(crate) const LOCKSTEP: RGBColor = RGBColor(50, 50, 50);
pub const LOCKSTEP_LABEL: &str = "lockstep (reference)";

/// The lockstep reference's line through `pts`: one-pixel dots every 4 px, drawn over the run's
/// lines, which show between them where the two coincide.
fn lockstep_line<I: Iterator<Item = (f64, f64)> + Clone>(pts: I) -> DottedLineSeries<I, i32, Pixel<(i32, i32)>> {
    DottedLineSeries::new(pts, 0, 4, |c| Pixel::new(c, LOCKSTEP.filled()))
}

fn fail(x: impl std::fmt::Display) -> String {
    x.to_string()
}

// ---------------------------------------------------------------------------------------------
// Tick labels

/// Ticks written alike on a linear axis from `lo` to `hi`: the same ticks plotters draws for
/// `n` labels, each with the decimals the finest of them needs (no `-0.0`, no `0.0001` beside
/// `1e-5`); in scientific notation with one exponent when every tick is below 1e-4 or some is
/// at or above 1e5.
pub fn linear_labels(lo: f64, hi: f64, n: usize) -> impl Fn(&f64) -> String {
    let ticks = RangedCoordf64::from(lo..hi).key_points(n);
    let big = ticks.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    let exponent = if big > 0.0 && !(1e-4..1e5).contains(&big) { Some(big.log10().floor() as i32) } else { None };
    let scale = exponent.map_or(1.0, |e| 10f64.powi(-e));
    let decimals = (0..=8).find(|&d| ticks.iter().all(|t| on_decimals(t * scale, d))).unwrap_or(8) as usize;
    move |v: &f64| {
        let v = v * scale;
        let text = format!("{v:.decimals$}");
        // "-0.00" is zero.
        let text = if text.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
            text.trim_start_matches('-').to_string()
        } else {
            text
        };
        match exponent {
            Some(e) if text.chars().any(|c| c.is_ascii_digit() && c != '0') => format!("{text}·10{}", superscript(e)),
            _ => text,
        }
    }
}

fn on_decimals(v: f64, d: i32) -> bool {
    let scaled = v * 10f64.powi(d);
    (scaled - scaled.round()).abs() < 1e-6 * scaled.abs().max(1.0)
}

fn superscript(e: i32) -> String {
    e.to_string()
        .chars()
        .map(|c| match c {
            '-' => '⁻',
            '0' => '⁰',
            '1' => '¹',
            '2' => '²',
            '3' => '³',
            '4' => '⁴',
            '5' => '⁵',
            '6' => '⁶',
            '7' => '⁷',
            '8' => '⁸',
            _ => '⁹',
        })
        .collect()
}

/// A tick of a log axis: a power of ten as 10ᵏ, anything else as m·10ᵏ.
pub fn log_label(v: &f64) -> String {
    if *v <= 0.0 || !v.is_finite() {
        return String::new();
    }
    let mut e = v.log10().floor() as i32;
    let mut m = v / 10f64.powi(e);
    if m >= 9.95 {
        m /= 10.0;
        e += 1;
    }
    let m = format!("{m:.1}");
    let m = m.trim_end_matches('0').trim_end_matches('.');
    if m == "1" {
        format!("10{}", superscript(e))
    } else {
        format!("{m}·10{}", superscript(e))
    }
}

// ---------------------------------------------------------------------------------------------
// The legend, beside the panels

enum Mark {
    Line(RGBColor),
    Dashed(RGBColor),
    Dotted(RGBColor),
    Swatch(RGBColor),
    Circle(RGBColor),
    Cross(RGBColor),
}

struct Entry {
    mark: Mark,
    label: String,
}

fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, entries: &[Entry], top: i32) -> Result<(), String> {
    let font = ("sans-serif", 14).into_font();
    let (w, _) = area.dim_in_pixel();
    let row = 21;
    let height = row * entries.len() as i32 + 12;
    area.draw(&Rectangle::new([(4, top), (w as i32 - 8, top + height)], BLACK.stroke_width(1))).map_err(fail)?;
    for (k, e) in entries.iter().enumerate() {
        let y = top + 16 + row * k as i32;
        let (x0, x1) = (14, 44);
        match e.mark {
            Mark::Line(c) => area.draw(&PathElement::new(vec![(x0, y), (x1, y)], c.stroke_width(3))).map_err(fail)?,
            Mark::Dashed(c) => {
                for a in [x0, x0 + 12, x0 + 24] {
                    area.draw(&PathElement::new(vec![(a, y), (a + 7, y)], c.stroke_width(2))).map_err(fail)?;
                }
            }
            Mark::Dotted(c) => {
                for a in (x0..=x1).step_by(5) {
                    area.draw(&Circle::new((a, y), 1, c.filled())).map_err(fail)?;
                }
            }
            Mark::Swatch(c) => area.draw(&Rectangle::new([(x0, y - 6), (x1, y + 6)], c.filled())).map_err(fail)?,
            Mark::Circle(c) => area.draw(&Circle::new(((x0 + x1) / 2, y), 5, c.stroke_width(2))).map_err(fail)?,
            Mark::Cross(c) => area.draw(&Cross::new(((x0 + x1) / 2, y), 6, c.stroke_width(3))).map_err(fail)?,
        }
        area.draw(&Text::new(e.label.clone(), (x1 + 8, y - 8), font.clone())).map_err(fail)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Time figures

/// Where the start-up ends, for its own panel: twice the time after which the error `e` (one
/// value per step: ||x - x*|| for the actions, ||z - ẑ|| for the observers) stays below the
/// larger of 1 % of its initial value and twice its level over the last tenth of the run,
/// rounded up to a round number; None when that is more than half the run (one panel then).
pub fn startup_end(e: &[f64], rec: &Recorder, horizon: f64) -> Option<f64> {
    let e0 = *e.first()?;
    let tail = e.len() / 10;
    let band = e.iter().rev().take(tail.max(1)).copied().fold(0.0, f64::max);
    let threshold = (0.01 * e0).max(2.0 * band);
    let k = e.iter().rposition(|&v| v >= threshold).map_or(0, |k| k + 1);
    if k >= e.len() {
        return None;
    }
    let settled = k as f64 * rec.dt;
    let end = round_up(2.0 * settled).max(25.0 * rec.dt * rec.stride as f64);
    (end <= 0.5 * horizon).then_some(end)
}

/// The smallest of 1, 2, 2.5, 3, 4, 5, 6, 8 (times a power of ten) at or above `v`, as the
/// nearest float (0.6, not 6 × 0.1 = 0.6000000000000001: it is written in a panel's caption).
fn round_up(v: f64) -> f64 {
    if v <= 0.0 {
        return 0.0;
    }
    let e = v.log10().floor() as i32;
    // A division by an exact power of ten rounds once.
    let times = |m: f64| if e < 0 { m / 10f64.powi(-e) } else { m * 10f64.powi(e) };
    for m in [1.0, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0] {
        if times(m) >= v * (1.0 - 1e-12) {
            return times(m);
        }
    }
    times(10.0)
}

struct Panel<'a> {
    caption: String,
    from: f64,
    to: f64,
    series: &'a [(String, Vec<(f64, f64)>)],
    /// The same series of the lockstep reference (a real-time run), dotted over the run's.
    lockstep: &'a [Vec<(f64, f64)>],
    /// Horizontal dashed reference lines (x*), drawn over the data.
    references: &'a [f64],
    outages: &'a [(f64, f64)],
    y_desc: &'a str,
    log: bool,
    /// Line width: 1 where the lines chatter (the RISE observer's sgn): plotters joins thick
    /// polylines with mitres, which overshoot far at the sharp corners of a zigzag.
    width: u32,
}

fn y_range(p: &Panel) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for pts in p.series.iter().map(|(_, pts)| pts).chain(p.lockstep) {
        for &(t, v) in pts {
            if t >= p.from - 1e-12 && t <= p.to + 1e-12 && v.is_finite() && (!p.log || v > 0.0) {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    for &r in p.references {
        lo = lo.min(r);
        hi = hi.max(r);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return if p.log { (1e-6, 1.0) } else { (-1.0, 1.0) };
    }
    if p.log {
        return (lo * 0.5, hi * 2.0);
    }
    let span = hi - lo;
    let span = if span < 1e-12 * hi.abs().max(lo.abs()).max(1e-300) { hi.abs().max(1e-6) } else { span };
    (lo - 0.06 * span, hi + 0.06 * span)
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> Result<(), String> {
    let (lo, hi) = y_range(p);
    let mut cb = ChartBuilder::on(area);
    cb.caption(&p.caption, ("sans-serif", 15)).margin(8).x_label_area_size(42).y_label_area_size(78);
    let fx = linear_labels(p.from, p.to, X_LABELS);
    macro_rules! body {
        ($c:expr, $fy:expr) => {{
            let mut c = $c;
            c.configure_mesh()
                .x_desc("t [s]")
                .y_desc(p.y_desc)
                .x_labels(X_LABELS)
                .y_labels(Y_LABELS)
                .x_label_formatter(&fx)
                .y_label_formatter($fy)
                .light_line_style(RGBColor(235, 235, 235))
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(fail)?;
            for &(a, b) in p.outages {
                let (a, b) = (a.max(p.from), b.min(p.to));
                if a < b {
                    c.draw_series(std::iter::once(Rectangle::new([(a, lo), (b, hi)], OUTAGE.mix(0.5).filled())))
                        .map_err(fail)?;
                }
            }
            for (k, (_, pts)) in p.series.iter().enumerate() {
                let pts =
                    pts.iter().copied().filter(|&(t, v)| t >= p.from - 1e-12 && t <= p.to + 1e-12 && v.is_finite());
                c.draw_series(LineSeries::new(pts, palette(k).stroke_width(p.width))).map_err(fail)?;
            }
            for pts in p.lockstep {
                let pts =
                    pts.iter().copied().filter(|&(t, v)| t >= p.from - 1e-12 && t <= p.to + 1e-12 && v.is_finite());
                c.draw_series(lockstep_line(pts)).map_err(fail)?;
            }
            for &r in p.references {
                c.draw_series(DashedLineSeries::new(vec![(p.from, r), (p.to, r)], 9, 6, REFERENCE.stroke_width(2)))
                    .map_err(fail)?;
            }
        }};
    }
    if p.log {
        body!(cb.build_cartesian_2d(p.from..p.to, (lo..hi).log_scale()).map_err(fail)?, &log_label);
    } else {
        let fy = linear_labels(lo, hi, Y_LABELS);
        body!(cb.build_cartesian_2d(p.from..p.to, lo..hi).map_err(fail)?, &fy);
    }
    Ok(())
}

/// The distinct values of x* (to 1e-9 relative), for one dashed line each.
fn distinct(values: &[f64]) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for &v in values {
        if !out.iter().any(|&w| (w - v).abs() <= 1e-9 * v.abs().max(1.0)) {
            out.push(v);
        }
    }
    out
}

fn series_of(samples: &[Sample], f: impl Fn(&Sample) -> f64) -> Vec<(f64, f64)> {
    samples.iter().map(|p| (p.t, f(p))).collect()
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: &Scenario,
    rec: &Recorder,
    reference: Option<&[Sample]>,
    kind: Kind,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(fail)?;
    if let Kind::Paths = kind {
        return draw_paths(root, s, rec, reference);
    }
    let smp = &rec.samples;
    let t_end = s.integration.horizon;
    let nd = s.players * s.dim;
    let what = match kind {
        Kind::Actions => "actions x(t), x* dashed",
        Kind::Error => "distance to the Nash equilibrium",
        _ => "observation error of each player, ‖z_i − ẑ_i‖",
    };
    let title = format!("{} — {}: {} ({})", s.name, s.observer.name(), what, s.gains_label());
    let series_from = |smp: &[Sample]| -> Vec<(String, Vec<(f64, f64)>)> {
        match kind {
            Kind::Actions => (0..nd).map(|c| (s.coordinate_name(c), series_of(smp, |p| p.x[c]))).collect(),
            Kind::Error => vec![("‖x − x*‖".to_string(), series_of(smp, |p| p.ne_error.max(1e-300)))],
            // One line per player, its norm on a log axis: the N·n signed coordinates of a run
            // with loss or RISE's chatter overlap into one band where only the envelope reads.
            _ => (0..s.players)
                .map(|i| {
                    let norm = |p: &Sample| {
                        (0..s.dim).map(|k| (p.z[i * s.dim + k] - p.z_hat[i * s.dim + k]).powi(2)).sum::<f64>().sqrt()
                    };
                    (format!("player {}", i + 1), series_of(smp, |p| norm(p).max(1e-300)))
                })
                .collect(),
        }
    };
    let series = series_from(smp);
    // Not beside z − ẑ: it chatters in both runs (RISE's sgn), and the reference's would fill the
    // middle of the run's band.
    let lockstep: Vec<Vec<(f64, f64)>> = match reference {
        Some(r) if !matches!(kind, Kind::Observer) => series_from(r).into_iter().map(|(_, pts)| pts).collect(),
        _ => Vec::new(),
    };
    let references = if matches!(kind, Kind::Actions) { distinct(&rec.x_star) } else { Vec::new() };
    let outages: Vec<(f64, f64)> =
        s.schedule.outages.iter().map(|o| (o.from.max(0.0), o.to.min(t_end))).filter(|o| o.0 < o.1).collect();

    let body = root.margin(6, 0, 0, 0).titled(&title, ("sans-serif", 20)).map_err(fail)?;
    let (w, _) = body.dim_in_pixel();
    let (panels, legend) = body.split_horizontally(w - LEGEND_WIDTH);
    let mut entries: Vec<Entry> = series
        .iter()
        .enumerate()
        .map(|(k, (name, _))| Entry { mark: Mark::Line(palette(k)), label: name.clone() })
        .collect();
    if !lockstep.is_empty() {
        entries.push(Entry { mark: Mark::Dotted(LOCKSTEP), label: LOCKSTEP_LABEL.into() });
    }
    if !references.is_empty() {
        entries.push(Entry { mark: Mark::Dashed(REFERENCE), label: "x* (Nash eq.)".into() });
    }
    if !outages.is_empty() {
        entries.push(Entry { mark: Mark::Swatch(OUTAGE), label: "communication lost".into() });
    }
    draw_legend(&legend, &entries, 36)?;

    let (y_desc, log) = match kind {
        Kind::Actions => ("action x_ik", false),
        Kind::Error => ("‖x − x*‖ (log)", true),
        _ => ("‖z_i − ẑ_i‖ (log)", true),
    };
    let panel = |caption: String, from: f64, to: f64, width: u32| Panel {
        caption,
        from,
        to,
        series: &series,
        lockstep: &lockstep,
        references: &references,
        outages: &outages,
        y_desc,
        log,
        width,
    };
    // ||x - x*|| on a log axis shows the start-up and the rest at once; the linear figures split.
    let error = if matches!(kind, Kind::Observer) { &rec.observer_errors } else { &rec.ne_errors };
    match startup_end(error, rec, t_end).filter(|_| !log) {
        Some(t1) => {
            let (pw, _) = panels.dim_in_pixel();
            let (left, right) = panels.split_horizontally((pw as f64 * 0.55) as u32);
            draw_panel(&left, &panel(format!("start-up, 0 to {t1} s"), 0.0, t1, 2))?;
            draw_panel(&right, &panel(format!("the rest, {t1} to {t_end} s (own scale)"), t1, t_end, 1))?;
        }
        None => draw_panel(&panels, &panel(format!("0 to {t_end} s"), 0.0, t_end, 1))?,
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Paths in the plane

/// Each player's path (x_i1, x_i2) from x_i(0) to x_i(T), with x_i* marked, on equal axes;
/// beside it, after the start-up, each player's distance from its x_i* in the plane,
/// x_i - x_i* (where the PI band and the RISE residual show, every player around 0). For n > 2 the plane of the first two coordinates of each action (a projection; the
/// title says so). Not drawn for n = 1.
fn draw_paths<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: &Scenario,
    rec: &Recorder,
    reference: Option<&[Sample]>,
) -> Result<(), String> {
    let n = s.dim;
    let what = if n == 2 {
        "paths of the actions in the plane".to_string()
    } else {
        format!("paths in the plane of the first 2 of {n} coordinates")
    };
    let title = format!("{} — {}: {what} ({})", s.name, s.observer.name(), s.gains_label());
    let body = root.margin(6, 0, 0, 0).titled(&title, ("sans-serif", 20)).map_err(fail)?;
    let (w, _) = body.dim_in_pixel();
    let (plot, legend) = body.split_horizontally(w - LEGEND_WIDTH);

    let stars: Vec<(f64, f64)> = (0..s.players).map(|i| (rec.x_star[i * n], rec.x_star[i * n + 1])).collect();
    // Player i's path in `samples` from `from` on, less `origin`.
    let path_in = |samples: &[Sample], i: usize, from: f64, origin: (f64, f64)| -> Vec<(f64, f64)> {
        samples
            .iter()
            .filter(|p| p.t >= from - 1e-12)
            .map(|p| (p.x[i * n] - origin.0, p.x[i * n + 1] - origin.1))
            .filter(|q| q.0.is_finite() && q.1.is_finite())
            .collect()
    };
    let path_of = |i: usize, from: f64, origin: (f64, f64)| path_in(&rec.samples, i, from, origin);
    let whole: Vec<Vec<(f64, f64)>> = (0..s.players).map(|i| path_of(i, 0.0, (0.0, 0.0))).collect();
    let whole_lockstep: Vec<Vec<(f64, f64)>> =
        reference.map_or(Vec::new(), |r| (0..s.players).map(|i| path_in(r, i, 0.0, (0.0, 0.0))).collect());
    let plain = ("x_i1, first coordinate of player i's action", "x_i2, second coordinate");
    match startup_end(&rec.ne_errors, rec, s.integration.horizon) {
        Some(t1) => {
            let (pw, _) = plot.dim_in_pixel();
            let (left, right) = plot.split_horizontally(pw / 2);
            draw_plane(&left, "the whole run", &whole, &whole_lockstep, &stars, true, plain)?;
            // Without the reference: its orbits after the start-up retrace themselves (PI's band)
            // and would bury the run's, or sit on x_i* below a pixel (RISE's residual).
            let late: Vec<Vec<(f64, f64)>> = (0..s.players).map(|i| path_of(i, t1, stars[i])).collect();
            let caption = format!("x_i − x_i* from t = {t1} s on (own scale)");
            let desc = ("x_i1 − x_i1*", "x_i2 − x_i2*");
            draw_plane(&right, &caption, &late, &[], &[(0.0, 0.0)], false, desc)?;
        }
        None => draw_plane(&plot, "the whole run", &whole, &whole_lockstep, &stars, true, plain)?,
    }
    let mut entries: Vec<Entry> =
        (0..s.players).map(|i| Entry { mark: Mark::Line(palette(i)), label: format!("player {}", i + 1) }).collect();
    if reference.is_some() {
        entries.push(Entry { mark: Mark::Dotted(LOCKSTEP), label: LOCKSTEP_LABEL.into() });
    }
    entries.push(Entry { mark: Mark::Circle(REFERENCE), label: "x_i(0), numbered".into() });
    entries.push(Entry { mark: Mark::Cross(REFERENCE), label: "x_i* (Nash eq.)".into() });
    draw_legend(&legend, &entries, 36)?;
    Ok(())
}

/// One panel of paths in the plane, on equal scales (a distance looks the same either way), with
/// the lockstep reference's paths (a real-time run; none otherwise) dotted over them.
fn draw_plane<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    paths: &[Vec<(f64, f64)>],
    lockstep: &[Vec<(f64, f64)>],
    stars: &[(f64, f64)],
    starts: bool,
    (x_desc, y_desc): (&str, &str),
) -> Result<(), String> {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in paths.iter().chain(lockstep).flatten().chain(stars) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    let pad = 0.06 * (x1 - x0).max(y1 - y0).max(1e-9 * x0.abs().max(y0.abs()).max(1.0));
    let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    // Widen the narrower range to the plotting area's aspect ratio.
    let (margin, x_area, y_area, caption_h) = (8u32, 42u32, 78u32, 26u32);
    let (pw, ph) = area.dim_in_pixel();
    let aw = (pw as f64 - 2.0 * margin as f64 - y_area as f64).max(1.0);
    let ah = (ph as f64 - 2.0 * margin as f64 - x_area as f64 - caption_h as f64).max(1.0);
    let per_px = ((x1 - x0) / aw).max((y1 - y0) / ah);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (x0, x1) = (cx - per_px * aw / 2.0, cx + per_px * aw / 2.0);
    let (y0, y1) = (cy - per_px * ah / 2.0, cy + per_px * ah / 2.0);

    let (top, rest) = area.split_vertically(caption_h);
    let (cw, _) = top.dim_in_pixel();
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    let style = TextStyle::from(("sans-serif", 15).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    top.draw(&Text::new(caption.to_string(), ((cw / 2) as i32, 6), style)).map_err(fail)?;
    let mut cb = ChartBuilder::on(&rest);
    cb.margin(margin).x_label_area_size(x_area).y_label_area_size(y_area);
    let mut c = cb.build_cartesian_2d(x0..x1, y0..y1).map_err(fail)?;
    let (fx, fy) = (linear_labels(x0, x1, X_LABELS), linear_labels(y0, y1, Y_LABELS));
    c.configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_labels(X_LABELS)
        .y_labels(Y_LABELS)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .light_line_style(RGBColor(235, 235, 235))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(fail)?;
    let font = ("sans-serif", 15).into_font();
    for (i, path) in paths.iter().enumerate() {
        let col = palette(i);
        let width = if starts { 2 } else { 1 };
        c.draw_series(LineSeries::new(path.iter().copied(), col.stroke_width(width))).map_err(fail)?;
        if let (true, Some(&a)) = (starts, path.first()) {
            c.draw_series([Circle::new(a, 6, col.stroke_width(2))]).map_err(fail)?;
            c.draw_series([EmptyElement::at(a) + Text::new(format!("{}", i + 1), (8, -20), font.clone())])
                .map_err(fail)?;
        }
    }
    for path in lockstep {
        c.draw_series(lockstep_line(path.iter().copied())).map_err(fail)?;
    }
    for &p in stars {
        c.draw_series([Cross::new(p, 6, REFERENCE.stroke_width(2))]).map_err(fail)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Sweeps

/// How a swept parameter is written on an axis: the paper's symbol (`strategy.sigma` is σ,
/// `strategy.k1[2]` is k1 of player 3), the step as dt [s]; any other path as itself.
pub fn parameter_label(path: &str) -> String {
    let (last, index) = match path.rsplit('.').next().unwrap_or(path).split_once('[') {
        Some((k, rest)) => (k, rest.trim_end_matches(']').parse::<usize>().ok()),
        None => (path.rsplit('.').next().unwrap_or(path), None),
    };
    let symbol = match (path.split('.').next(), last) {
        (Some("strategy"), "sigma") => "σ",
        (Some("strategy"), "beta") => "β",
        (Some("strategy"), "theta") => "θ",
        (Some("strategy"), "ks") => "kˢ",
        (Some("strategy"), "c") => "c",
        (Some("strategy"), "k1") => "k₁",
        (Some("strategy"), "k2") => "k₂",
        (Some("integration"), "dt") => "dt [s]",
        (Some("integration"), "horizon") => "T [s]",
        _ => return path.to_string(),
    };
    match index {
        Some(i) => format!("{symbol} of player {}", i + 1),
        None => symbol.to_string(),
    }
}

/// How a summary metric is written on an axis.
pub fn metric_label(metric: &str) -> String {
    match metric {
        "ne_error_final" => "‖x(T) − x*‖".into(),
        "ne_error_max_last_10pct" => "max ‖x − x*‖ over the last 10 %".into(),
        "ne_error_max_last_period" => "max ‖x − x*‖ over the last period".into(),
        "time_to_0_05" => "time to ‖x − x*‖ < 0.05 for good [s]".into(),
        "time_to_0_01" => "time to ‖x − x*‖ < 0.01 for good [s]".into(),
        "observer_error_final" => "‖z(T) − ẑ(T)‖".into(),
        "observer_error_max_last_10pct" => "max ‖z − ẑ‖ over the last 10 %".into(),
        "steps_per_second" => "steps per second".into(),
        m => m.to_string(),
    }
}

/// A sweep's figure: `metric` against the first parameter (one line per value of the second),
/// on log axes when the values are positive and span more than a decade.
pub fn write_sweep_figure(
    params: &[crate::output::sweep::Param],
    rows: &[crate::output::sweep::Row],
    metric: &str,
    title: &str,
    dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let png = dir.join("sweep.png");
    let svg = dir.join("sweep.svg");
    let err = |p: &Path, e: String| PlotError { file: p.display().to_string(), message: e };
    let series: Vec<(String, Vec<(f64, f64)>)> = match params.get(1) {
        None => vec![(
            metric_label(metric),
            rows.iter().map(|r| (r.point[0], crate::output::sweep::row_metric(r, metric))).collect(),
        )],
        Some(p2) => {
            let name = parameter_label(&p2.path);
            // "dt [s] = 0.001" reads better as "dt = 0.001 s".
            let (sym, unit) = name.split_once(" [").map_or((name.as_str(), ""), |(a, u)| (a, u.trim_end_matches(']')));
            p2.values
                .iter()
                .map(|&v2| {
                    let label = if unit.is_empty() { format!("{sym} = {v2}") } else { format!("{sym} = {v2} {unit}") };
                    (
                        label,
                        rows.iter()
                            .filter(|r| r.point[1] == v2)
                            .map(|r| (r.point[0], crate::output::sweep::row_metric(r, metric)))
                            .collect(),
                    )
                })
                .collect()
        }
    };
    let xname = parameter_label(&params[0].path);
    let yname = metric_label(metric);
    for (path, is_png) in [(&png, true), (&svg, false)] {
        let r = if is_png {
            let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
            draw_sweep(&root, &xname, &yname, title, &series).and_then(|_| root.present().map_err(|e| e.to_string()))
        } else {
            let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
            draw_sweep(&root, &xname, &yname, title, &series).and_then(|_| root.present().map_err(|e| e.to_string()))
        };
        r.map_err(|e| err(path, e))?;
    }
    Ok(vec![png, svg])
}

fn draw_sweep<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    xname: &str,
    yname: &str,
    title: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(fail)?;
    let pts: Vec<(f64, f64)> =
        series.iter().flat_map(|(_, v)| v.iter().copied()).filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
    if pts.is_empty() {
        return Err(format!("no finite values of {yname} to plot"));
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
    let body = root.titled(title, ("sans-serif", 18)).map_err(fail)?;
    let (w, _) = body.dim_in_pixel();
    let legend_w = if series.len() > 1 { 170 } else { 0 };
    let (plot, legend) = body.split_horizontally(w - legend_w);
    let mut cb = ChartBuilder::on(&plot);
    cb.margin(12).x_label_area_size(45).y_label_area_size(80);
    let linx = linear_labels(x0, x1, 8);
    let liny = linear_labels(y0, y1, 8);
    macro_rules! body {
        ($c:expr) => {{
            let mut c = $c;
            // A log parameter axis is labelled at the swept values, below.
            let fx = |v: &f64| if logx { String::new() } else { linx(v) };
            let fy = |v: &f64| if logy { log_label(v) } else { liny(v) };
            c.configure_mesh()
                .x_desc(xname)
                .y_desc(yname)
                .x_labels(8)
                .y_labels(8)
                .x_label_formatter(&fx)
                .y_label_formatter(&fy)
                .light_line_style(WHITE)
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(fail)?;
            for (k, (_, v)) in series.iter().enumerate() {
                let col = palette(k);
                let v: Vec<(f64, f64)> = v.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
                c.draw_series(LineSeries::new(v.clone(), col.stroke_width(2))).map_err(fail)?;
                c.draw_series(v.iter().map(|&p| Circle::new(p, 4, col.filled()))).map_err(fail)?;
            }
            if logx {
                use plotters::style::text_anchor::{HPos, Pos, VPos};
                let style = TextStyle::from(("sans-serif", 14).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
                let mut xs: Vec<f64> = pts.iter().map(|p| p.0).collect();
                xs.sort_by(f64::total_cmp);
                xs.dedup();
                for &x in &xs {
                    c.draw_series([PathElement::new(vec![(x, y0), (x, y1)], RGBColor(225, 225, 225).stroke_width(1))])
                        .map_err(fail)?;
                    c.draw_series([EmptyElement::at((x, y0)) + Text::new(plain(x), (0, 8), style.clone())])
                        .map_err(fail)?;
                }
            }
        }};
    }
    match (logx, logy) {
        (true, true) => body!(cb.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale()).map_err(fail)?),
        (true, false) => body!(cb.build_cartesian_2d((x0..x1).log_scale(), y0..y1).map_err(fail)?),
        (false, true) => body!(cb.build_cartesian_2d(x0..x1, (y0..y1).log_scale()).map_err(fail)?),
        (false, false) => body!(cb.build_cartesian_2d(x0..x1, y0..y1).map_err(fail)?),
    }
    if legend_w > 0 {
        let entries: Vec<Entry> = series
            .iter()
            .enumerate()
            .map(|(k, (name, _))| Entry { mark: Mark::Line(palette(k)), label: name.clone() })
            .collect();
        draw_legend(&legend, &entries, 20)?;
    }
    Ok(())
}

/// A swept value under a log axis, written plainly (25, 50, 100, ...) from 1e-3 to 1e5, as the
/// reader wrote the values asked for.
fn plain(v: f64) -> String {
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let t = format!("{v:.3}");
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        log_label(&v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ticks_share_their_decimals_and_never_say_minus_zero() {
        let f = linear_labels(-0.25, 0.25, 9);
        let ticks = RangedCoordf64::from(-0.25..0.25).key_points(9);
        let labels: Vec<String> = ticks.iter().map(&f).collect();
        let decimals: Vec<usize> = labels.iter().map(|l| l.split_once('.').map_or(0, |(_, d)| d.len())).collect();
        assert!(decimals.windows(2).all(|w| w[0] == w[1]), "{labels:?}");
        assert!(
            labels.iter().all(|l| !(l.starts_with('-') && l.chars().all(|c| "-0.".contains(c)))),
            "minus zero in {labels:?}"
        );
        assert!(labels.contains(&"0.00".to_string()) || labels.contains(&"0.0".to_string()), "{labels:?}");
        assert!(!labels.iter().any(|l| l.contains('e')), "{labels:?}");
        assert_eq!(f(&-0.0), f(&0.0));
        // Tiny values: one exponent for the axis.
        let f = linear_labels(-3e-5, 3e-5, 7);
        let ticks = RangedCoordf64::from(-3e-5..3e-5).key_points(7);
        let labels: Vec<String> = ticks.iter().map(&f).collect();
        assert!(
            labels
                .iter()
                .filter(|l| *l != "0" && !l.chars().all(|c| c == '0' || c == '.'))
                .all(|l| l.ends_with("·10⁻⁵")),
            "{labels:?}"
        );
        // Around -0.5, at 1e-4: enough decimals, all alike.
        let f = linear_labels(-0.5003, -0.4997, 9);
        let ticks = RangedCoordf64::from(-0.5003..-0.4997).key_points(9);
        let labels: Vec<String> = ticks.iter().map(&f).collect();
        assert!(labels.iter().all(|l| l.len() == labels[0].len()), "{labels:?}");
        assert!(labels.iter().any(|l| l == "-0.5000"), "{labels:?}");
    }

    #[test]
    fn log_ticks_are_powers_of_ten() {
        assert_eq!(log_label(&1e-4), "10⁻⁴");
        assert_eq!(log_label(&1.0), "10⁰");
        assert_eq!(log_label(&10.0), "10¹");
        assert_eq!(log_label(&0.001), "10⁻³");
        assert_eq!(log_label(&2e-3), "2·10⁻³");
    }

    #[test]
    fn sweep_axes_use_the_papers_symbols() {
        assert_eq!(parameter_label("strategy.sigma"), "σ");
        assert_eq!(parameter_label("strategy.beta"), "β");
        assert_eq!(parameter_label("strategy.k1[2]"), "k₁ of player 3");
        assert_eq!(parameter_label("integration.dt"), "dt [s]");
        assert_eq!(parameter_label("communication.outages[0].to"), "communication.outages[0].to");
        assert_eq!(metric_label("ne_error_max_last_period"), "max ‖x − x*‖ over the last period");
    }

    #[test]
    fn round_numbers_for_the_start_up_panel() {
        assert_eq!(round_up(2.4), 2.5);
        assert_eq!(round_up(2.6), 3.0);
        assert_eq!(round_up(0.7), 0.8);
        assert_eq!(round_up(9.0), 10.0);
        assert_eq!(round_up(3.0), 3.0);
        // A real-time run's observer start-up: "0 to 0.6 s", not 0.6000000000000001.
        assert_eq!(format!("{}", round_up(0.55)), "0.6");
        assert_eq!(format!("{}", round_up(0.0021)), "0.0025");
        assert_eq!(format!("{}", round_up(0.07)), "0.08");
    }

    fn scenario(horizon: f64) -> Scenario {
        crate::fixtures::example1_rise(horizon)
    }

    #[test]
    fn the_figures_of_a_run_with_a_reference_draw_and_label_it() {
        let s = scenario(2.0);
        let (_, done) = crate::sim::in_process::run_scenario(&s).unwrap();
        let reference = done.lockstep.recorder.samples.clone();
        // A synthetic real-time run: the lockstep one with a band around x* after 1 s.
        let mut rec = done.lockstep.recorder;
        for (k, p) in rec.samples.iter_mut().enumerate().filter(|(_, p)| p.t > 1.0) {
            for (c, x) in p.x.iter_mut().enumerate() {
                *x += 0.01 * ((k + 3 * c) as f64).sin();
            }
            p.ne_error = crate::record::distance(&p.x, &rec.x_star);
        }
        let dir = std::env::temp_dir().join(format!("nash-reference-figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let grey = format!("#{:02X}{:02X}{:02X}", LOCKSTEP.0, LOCKSTEP.1, LOCKSTEP.2);
        for with in [true, false] {
            let files = write_figures(&s, &rec, with.then_some(reference.as_slice()), &dir).unwrap();
            assert_eq!(files.len(), 8, "actions, ne_error, observer_error, paths: {files:?}");
            for f in files.iter().filter(|f| f.extension().is_some_and(|e| e == "svg")) {
                let svg = std::fs::read_to_string(f).unwrap();
                let (label, dots) = (svg.contains(LOCKSTEP_LABEL), svg.matches(&grey).count());
                // Not beside z − ẑ (plot.rs says why).
                if with && !f.ends_with("observer_error.svg") {
                    // The legend's mark and the curves' dots.
                    assert!(label && dots > 100, "{}: label {label}, {dots} grey dots", f.display());
                } else {
                    assert!(!label && dots == 0, "{}: label {label}, {dots} grey dots", f.display());
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
