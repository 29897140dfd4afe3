//! The run's records as it goes: samples of the trajectory at the output stride, ||x - x*|| and
//! ||z - ẑ|| at every step, and `trajectory.csv` (written, and read back), on the step grid
//! ([`grid_time`]).
//!
//! The lowest module of the crate: it uses none of the others. What the records sum up to,
//! `summary.json`, is [`crate::summary`].

use std::io::Write;
use std::path::Path;

use nash_agent::scenario::Scenario;

/// One output sample.
#[derive(Debug, Clone)]
pub struct Sample {
    pub t: f64,
    pub x: Vec<f64>,
    pub ne_error: f64,
    pub z_hat: Vec<f64>,
    pub z: Vec<f64>,
    pub consensus_error: f64,
}

/// Collects the run as it goes.
#[derive(Debug, Clone)]
pub struct Recorder {
    pub x_star: Vec<f64>,
    pub dt: f64,
    pub stride: u64,
    pub samples: Vec<Sample>,
    /// ||x - x*|| at the start of every step (and at T).
    pub ne_errors: Vec<f64>,
    /// ||z - ẑ|| at the start of every step (and at T).
    pub observer_errors: Vec<f64>,
    pub final_action: Vec<f64>,
    /// Samples allocated before the run and filled as it goes, so that recording allocates
    /// nothing in the step loop.
    spare: Vec<Sample>,
}

/// The number of decimals that write the step `dt` exactly (0.001 → 3, 0.0005 → 4, 0.25 → 2;
/// at most 12).
pub fn step_decimals(dt: f64) -> i32 {
    (0..12)
        .find(|&d| {
            let scaled = dt * 10f64.powi(d);
            (scaled - scaled.round()).abs() <= 1e-9 * scaled.abs().max(1.0)
        })
        .unwrap_or(12)
}

/// The time of step `k` on the grid of step `dt`: k·dt rounded to the decimals of dt, so that
/// it prints as the step writes it (0.35, not 0.35000000000000003).
pub fn grid_time(k: u64, dt: f64) -> f64 {
    let scale = 10f64.powi(step_decimals(dt));
    (k as f64 * dt * scale).round() / scale
}

/// The Euclidean distance ||a - b||.
pub fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt()
}

impl Recorder {
    pub fn new(s: &Scenario, x_star: Vec<f64>) -> Recorder {
        let cap = s.integration.steps as usize + 1;
        // A sample at every stride, and one at T.
        let samples = (s.integration.steps / s.integration.output_stride) as usize + 2;
        let nd = s.players * s.dim;
        let blank = Sample {
            t: 0.0,
            x: vec![0.0; nd],
            ne_error: 0.0,
            z_hat: vec![0.0; nd],
            z: vec![0.0; nd],
            consensus_error: 0.0,
        };
        Recorder {
            x_star,
            dt: s.integration.dt,
            stride: s.integration.output_stride,
            samples: Vec::with_capacity(samples),
            spare: vec![blank; samples],
            ne_errors: Vec::with_capacity(cap),
            observer_errors: Vec::with_capacity(cap),
            final_action: s.initial_action.clone(),
        }
    }

    /// Records the state at the start of step `step` (stage 0). `estimates` are the players'
    /// published y_i, concatenated.
    pub fn record<E: AsRef<[f64]>>(
        &mut self,
        step: u64,
        last: bool,
        x: &[f64],
        z_hat: &[f64],
        z: &[f64],
        estimates: &[E],
    ) {
        let e = distance(x, &self.x_star);
        self.ne_errors.push(e);
        self.observer_errors.push(distance(z, z_hat));
        self.final_action.copy_from_slice(x);
        if step.is_multiple_of(self.stride) || last {
            let consensus_error = estimates.iter().map(|y| distance(y.as_ref(), x).powi(2)).sum::<f64>().sqrt();
            let mut smp = self.spare.pop().unwrap_or_else(|| Sample {
                t: 0.0,
                x: vec![0.0; x.len()],
                ne_error: 0.0,
                z_hat: vec![0.0; z_hat.len()],
                z: vec![0.0; z.len()],
                consensus_error: 0.0,
            });
            smp.t = grid_time(step, self.dt);
            smp.x.copy_from_slice(x);
            smp.z_hat.copy_from_slice(z_hat);
            smp.z.copy_from_slice(z);
            (smp.ne_error, smp.consensus_error) = (e, consensus_error);
            self.samples.push(smp);
        }
    }

    /// Writes the trajectory: t, every x coordinate, ||x - x*||, every ẑ and z, consensus error.
    pub fn write_csv(&self, s: &Scenario, path: &Path) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "{}", csv_header(s).join(","))?;
        for smp in &self.samples {
            let mut row = vec![format!("{}", smp.t)];
            row.extend(smp.x.iter().map(|v| format!("{v:e}")));
            row.push(format!("{:e}", smp.ne_error));
            row.extend(smp.z_hat.iter().map(|v| format!("{v:e}")));
            row.extend(smp.z.iter().map(|v| format!("{v:e}")));
            row.push(format!("{:e}", smp.consensus_error));
            writeln!(w, "{}", row.join(","))?;
        }
        w.flush()
    }
}

/// The columns of `trajectory.csv`.
fn csv_header(s: &Scenario) -> Vec<String> {
    let names: Vec<String> = (0..s.players * s.dim).map(|c| s.coordinate_name(c)).collect();
    let mut header = vec!["t".to_string()];
    header.extend(names.iter().cloned());
    header.push("ne_error".into());
    header.extend(names.iter().map(|n| format!("zhat_{}", &n[1..])));
    header.extend(names.iter().map(|n| format!("z_{}", &n[1..])));
    header.push("consensus_error".into());
    header
}

/// Reads the samples of a `trajectory.csv` that [`Recorder::write_csv`] wrote for scenario `s`;
/// the error names the line (its columns must be this scenario's).
pub fn read_csv(s: &Scenario, text: &str) -> Result<Vec<Sample>, String> {
    let mut lines = text.lines();
    let want = csv_header(s).join(",");
    match lines.next() {
        Some(h) if h.trim_end() == want => {}
        Some(h) => return Err(format!("line 1: columns `{h}` are not this scenario's (`{want}`)")),
        None => return Err("empty".into()),
    }
    let nd = s.players * s.dim;
    let mut samples = Vec::new();
    for (k, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("line {}: {e}", k + 2))?;
        if v.len() != 3 * nd + 3 {
            return Err(format!("line {}: {} values, the header has {}", k + 2, v.len(), 3 * nd + 3));
        }
        samples.push(Sample {
            t: v[0],
            x: v[1..=nd].to_vec(),
            ne_error: v[nd + 1],
            z_hat: v[nd + 2..2 * nd + 2].to_vec(),
            z: v[2 * nd + 2..3 * nd + 2].to_vec(),
            consensus_error: v[3 * nd + 2],
        });
    }
    if samples.is_empty() {
        return Err("no samples after the header".into());
    }
    Ok(samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_on_the_step_grid_print_as_the_step_writes_them() {
        assert_eq!(step_decimals(0.001), 3);
        assert_eq!(step_decimals(0.0005), 4);
        assert_eq!(step_decimals(0.25), 2);
        assert_eq!(step_decimals(1.0), 0);
        // 350 * 0.001 is 0.35000000000000003 in floating point, 2667 * 0.001 2.6670000000000003.
        assert_ne!(format!("{}", 350.0 * 0.001), "0.35");
        assert_eq!(format!("{}", grid_time(350, 0.001)), "0.35");
        assert_eq!(format!("{}", grid_time(2667, 0.001)), "2.667");
        assert_eq!(serde_json::to_string(&grid_time(2667, 0.001)).unwrap(), "2.667");
        assert_eq!(format!("{}", grid_time(7, 0.0005)), "0.0035");
        assert_eq!(grid_time(20_000, 0.001), 20.0);
    }
}
