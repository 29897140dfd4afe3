//! Progress of a long run on a terminal: one line, rewritten in place (sim time, how fast the run
//! goes: rounds per second in lockstep, the real-time factor in real time, ||x - x*||, players), on
//! stderr when it is a terminal, or on stdout with `--progress` when stdout is
//! (launch_scripts/run.sh sends the coordinator's stderr to its log file). When neither is a
//! terminal (CI logs) it prints nothing here; the final summary line is printed by the caller.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use nash_coordinator::proto::{Progress as Point, Rate};

/// The progress line, without the carriage return that rewrites it.
fn line(t: f64, horizon: f64, rate: Rate, ne_error: f64, players: usize) -> String {
    let rate = match rate {
        Rate::RoundsPerSecond(r) => format!("{r:8.0} rounds/s"),
        Rate::RealTimeFactor(f) => format!("real-time factor {f:.3}"),
    };
    format!("  t = {t:8.3} / {horizon} s  {rate}  ||x - x*|| = {ne_error:.3e}  players {players}   ")
}

#[derive(Debug)]
pub struct Progress {
    enabled: bool,
    to_stdout: bool,
    last: std::cell::Cell<Option<Instant>>,
    drawn: std::cell::Cell<bool>,
}

impl Progress {
    /// Enabled when stderr is a terminal and `quiet` is false; with `on_stdout`, when stdout is.
    pub fn new(quiet: bool, on_stdout: bool) -> Progress {
        let to_stdout = on_stdout && std::io::stdout().is_terminal();
        Progress {
            enabled: !quiet && (to_stdout || std::io::stderr().is_terminal()),
            to_stdout,
            last: Default::default(),
            drawn: Default::default(),
        }
    }

    /// Redraws the line with the run at `p` (at most every 200 ms).
    pub fn update(&self, p: &Point, players: usize) {
        if !self.enabled || self.last.get().is_some_and(|l| l.elapsed() < Duration::from_millis(200)) {
            return;
        }
        self.last.set(Some(Instant::now()));
        self.drawn.set(true);
        let mut w = self.writer();
        let _ = write!(w, "\r{}", line(p.t, p.horizon, p.rate, p.ne_error, players));
        let _ = w.flush();
    }

    pub fn finish(&self) {
        if self.drawn.get() {
            let _ = writeln!(self.writer());
        }
    }

    fn writer(&self) -> Box<dyn Write> {
        if self.to_stdout {
            Box::new(std::io::stdout())
        } else {
            Box::new(std::io::stderr())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lockstep_runs_line_says_its_rounds_per_second() {
        assert_eq!(
            line(1.5, 20.0, Rate::RoundsPerSecond(12345.4), 0.0123, 5),
            "  t =    1.500 / 20 s     12345 rounds/s  ||x - x*|| = 1.230e-2  players 5   "
        );
    }

    #[test]
    fn a_real_time_runs_line_says_its_real_time_factor_not_a_step_count() {
        // 2.5 s of plant time (2500 steps of 1 ms) 2.5 s after the start: the plant keeps to the
        // wall clock. (The line said "2500 rounds/s": the step count, as rounds per second.)
        let l = line(2.5, 20.0, Rate::real_time(2.5, 2.5), 0.5, 5);
        assert_eq!(l, "  t =    2.500 / 20 s  real-time factor 1.000  ||x - x*|| = 5.000e-1  players 5   ");
        assert!(!l.contains("rounds/s") && !l.contains("2500"), "{l}");
        // Behind the wall clock (the plant's process starved): below 1.
        assert_eq!(Rate::real_time(1.0, 2.0), Rate::RealTimeFactor(0.5));
        // At the very start, no division by zero.
        assert!(matches!(Rate::real_time(0.0, 0.0), Rate::RealTimeFactor(f) if f == 0.0));
    }
}
