//! Parameter sweeps: one scenario over a grid of one or two parameters (any gain, dt, or another
//! scenario field), run in process, in parallel on all cores; a table of the summaries' metrics.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use serde_norway::Value;

use nash_agent::scenario::Scenario;

use crate::sim::in_process;
use crate::summary::Summary;

/// Why a sweep cannot run.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("--param `{0}`: expected PATH=V1,V2,... (for example strategy.sigma=100,200,400)")]
    Syntax(String),
    #[error("--param `{path}`: {message}")]
    Parameter { path: String, message: String },
    #[error("--param `{0}`: the grid is empty")]
    EmptyGrid(String),
    #[error("at most two parameters can be swept, got {0}")]
    TooMany(usize),
    #[error("--metric `{name}` is not a numeric summary field; known: {known}")]
    Metric { name: String, known: String },
    #[error("{0}")]
    Scenario(#[from] nash_agent::ScenarioError),
    #[error("the run with {point} failed: {message}")]
    Run { point: String, message: String },
}

/// One swept parameter: a dotted path into the scenario (`strategy.sigma`, `integration.dt`,
/// `strategy.k1[2]`) and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    pub path: String,
    pub values: Vec<f64>,
}

impl Param {
    pub fn parse(spec: &str) -> Result<Param, SweepError> {
        let (path, list) = spec.split_once('=').ok_or_else(|| SweepError::Syntax(spec.to_string()))?;
        let path = path.trim();
        if path.is_empty() {
            return Err(SweepError::Syntax(spec.to_string()));
        }
        let mut values = Vec::new();
        for v in list.split(',').map(str::trim).filter(|v| !v.is_empty()) {
            let x: f64 = v
                .parse()
                .map_err(|_| SweepError::Parameter { path: path.into(), message: format!("`{v}` is not a number") })?;
            values.push(x);
        }
        if values.is_empty() {
            return Err(SweepError::EmptyGrid(path.into()));
        }
        Ok(Param { path: path.to_string(), values })
    }
}

/// Sets `path` in the YAML document to `value`. The parent of the last component must exist; a
/// missing last key is added (the scenario validation then refuses names it does not know).
pub fn set_field(doc: &mut Value, path: &str, value: f64) -> Result<(), String> {
    let mut parts: Vec<(String, Option<usize>)> = Vec::new();
    for comp in path.split('.') {
        let (key, idx) = match comp.split_once('[') {
            Some((k, rest)) => {
                let i = rest
                    .strip_suffix(']')
                    .and_then(|r| r.parse::<usize>().ok())
                    .ok_or_else(|| format!("bad index in `{comp}`"))?;
                (k.to_string(), Some(i))
            }
            None => (comp.to_string(), None),
        };
        if key.is_empty() {
            return Err("empty path component".into());
        }
        parts.push((key, idx));
    }
    let mut cur = doc;
    let last = parts.len() - 1;
    for (n, (key, idx)) in parts.iter().enumerate() {
        let map = cur.as_mapping_mut().ok_or_else(|| format!("`{key}` is not inside a mapping"))?;
        let k = Value::String(key.clone());
        if n == last && idx.is_none() {
            map.insert(k, Value::from(value));
            return Ok(());
        }
        cur = map.get_mut(&k).ok_or_else(|| format!("the scenario has no field `{key}`"))?;
        if let Some(i) = idx {
            let seq = cur.as_sequence_mut().ok_or_else(|| format!("`{key}` is not a list"))?;
            let len = seq.len();
            cur = seq.get_mut(*i).ok_or_else(|| format!("`{key}` has {len} entries, no index {i}"))?;
            if n == last {
                *cur = Value::from(value);
                return Ok(());
            }
        }
    }
    Ok(())
}

/// One point of the grid and its run.
#[derive(Debug, Clone)]
pub struct Row {
    pub point: Vec<f64>,
    pub summary: Summary,
}

/// The names of the numeric fields of a summary (the metrics a sweep can report).
pub fn numeric_metrics(s: &Summary) -> Vec<String> {
    let v = serde_json::to_value(s).expect("a summary serialises");
    v.as_object()
        .map(|o| o.iter().filter(|(_, x)| x.is_number() || x.is_null()).map(|(k, _)| k.clone()).collect())
        .unwrap_or_default()
}

/// The value of `metric` in a summary (NaN when null, for example a settling time never reached).
pub fn metric(s: &Summary, metric: &str) -> f64 {
    serde_json::to_value(s).ok().and_then(|v| v.get(metric).and_then(|x| x.as_f64())).unwrap_or(f64::NAN)
}

/// The metric of a row: NaN for a failed run (its partial metrics would mislead).
pub fn row_metric(r: &Row, name: &str) -> f64 {
    if r.summary.failure.is_some() {
        f64::NAN
    } else {
        metric(&r.summary, name)
    }
}

/// Checks every point of the grid (so a bad parameter fails before anything runs), then runs
/// them on `threads` threads.
pub fn run(base: &str, file: &str, params: &[Param], threads: usize) -> Result<Vec<Row>, SweepError> {
    if params.len() > 2 {
        return Err(SweepError::TooMany(params.len()));
    }
    let doc: Value = serde_norway::from_str(base)
        .map_err(|e| nash_agent::ScenarioError::Syntax { file: file.into(), message: e.to_string() })?;
    let mut points: Vec<Vec<f64>> = vec![vec![]];
    for p in params {
        points =
            points.into_iter().flat_map(|pt| p.values.iter().map(move |&v| [pt.clone(), vec![v]].concat())).collect();
    }
    let mut scenarios = Vec::with_capacity(points.len());
    for pt in &points {
        let mut d = doc.clone();
        for (p, &v) in params.iter().zip(pt) {
            set_field(&mut d, &p.path, v).map_err(|m| SweepError::Parameter { path: p.path.clone(), message: m })?;
        }
        let text = serde_norway::to_string(&d).expect("a YAML value serialises");
        let label = format!("{file} with {}", describe(params, pt));
        let s = Scenario::from_yaml(&text, &label)?;
        scenarios.push(s);
    }
    // A point whose run fails (diverges) is a row with its failure; the sweep goes on.
    let results = parallel_map(&scenarios, threads, |k, s| {
        in_process::run_scenario(s)
            .map(|(summary, _)| Row { point: points[k].clone(), summary })
            .map_err(|e| SweepError::Run { point: describe(params, &points[k]), message: e.to_string() })
    });
    results.into_iter().collect()
}

/// Applies `f` to every item on `threads` threads; results in item order.
pub fn parallel_map<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(usize, &T) -> R + Sync) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|sc| {
        for _ in 0..threads.max(1).min(items.len()) {
            sc.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                if k >= items.len() {
                    break;
                }
                let r = f(k, &items[k]);
                results.lock().unwrap()[k] = Some(r);
            });
        }
    });
    results.into_inner().unwrap().into_iter().map(|r| r.expect("every item ran")).collect()
}

fn describe(params: &[Param], pt: &[f64]) -> String {
    params.iter().zip(pt).map(|(p, v)| format!("{} = {v}", p.path)).collect::<Vec<_>>().join(", ")
}

/// Writes the table: the parameters, then `metric` first, then the standard metrics.
pub fn write_csv(path: &std::path::Path, params: &[Param], rows: &[Row], chosen: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut cols = vec![chosen.to_string()];
    for m in [
        "ne_error_final",
        "ne_error_max_last_10pct",
        "ne_error_max_last_period",
        "time_to_0_05",
        "time_to_0_01",
        "observer_error_final",
        "observer_error_max_last_10pct",
        "steps_per_second",
    ] {
        if m != chosen {
            cols.push(m.into());
        }
    }
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    let header: Vec<String> =
        params.iter().map(|p| p.path.clone()).chain(cols.iter().cloned()).chain(["failure".to_string()]).collect();
    writeln!(w, "{}", header.join(","))?;
    for r in rows {
        let mut f: Vec<String> = r.point.iter().map(|v| format!("{v}")).collect();
        // A failed run has no metrics: its row says why, in the last column.
        f.extend(cols.iter().map(|c| {
            let v = row_metric(r, c);
            if v.is_nan() {
                String::new()
            } else {
                format!("{v:e}")
            }
        }));
        f.push(r.summary.failure.as_ref().map(|m| format!("\"{}\"", m.replace('"', "'"))).unwrap_or_default());
        writeln!(w, "{}", f.join(","))?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_parse_and_refuse() {
        assert_eq!(
            Param::parse("strategy.sigma=100, 200").unwrap(),
            Param { path: "strategy.sigma".into(), values: vec![100.0, 200.0] }
        );
        assert!(matches!(Param::parse("strategy.sigma="), Err(SweepError::EmptyGrid(_))));
        assert!(matches!(Param::parse("strategy.sigma"), Err(SweepError::Syntax(_))));
        assert!(matches!(Param::parse("strategy.sigma=1,x"), Err(SweepError::Parameter { .. })));
    }

    #[test]
    fn set_field_paths() {
        let mut d: Value = serde_norway::from_str("a: {b: 1, c: [1, 2]}\n").unwrap();
        set_field(&mut d, "a.b", 5.0).unwrap();
        set_field(&mut d, "a.c[1]", 7.0).unwrap();
        assert_eq!(d["a"]["b"].as_f64(), Some(5.0));
        assert_eq!(d["a"]["c"][1].as_f64(), Some(7.0));
        assert!(set_field(&mut d, "x.y", 1.0).unwrap_err().contains("no field `x`"));
        assert!(set_field(&mut d, "a.c[5]", 1.0).is_err());
    }
}
