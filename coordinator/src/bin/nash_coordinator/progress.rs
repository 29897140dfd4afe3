//! Progress of a long run on a terminal: one line, rewritten in place (sim time, rounds per
//! second, ||x - x*||, players), on stderr when it is a terminal, or on stdout with `--progress`
//! when stdout is (launch_scripts/run.sh sends the coordinator's stderr to its log file). When
//! neither is a terminal (CI logs) it prints nothing here; the final summary line is printed by
//! the caller.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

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

    pub fn update(&self, t: f64, horizon: f64, rounds_per_second: f64, ne_error: f64, players: usize) {
        if !self.enabled || self.last.get().is_some_and(|l| l.elapsed() < Duration::from_millis(200)) {
            return;
        }
        self.last.set(Some(Instant::now()));
        self.drawn.set(true);
        let mut w = self.writer();
        let _ = write!(w, "\r  t = {t:8.3} / {horizon} s  {rounds_per_second:8.0} rounds/s  ||x - x*|| = {ne_error:.3e}  players {players}   ");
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
