//! Progress of a long run on a terminal: one line, rewritten in place (sim time, rounds per
//! second, ||x - x*||, players). When stderr is not a terminal (CI logs) it prints nothing here;
//! the final summary line is printed by the caller.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

#[derive(Debug)]
pub struct Progress {
    enabled: bool,
    last: std::cell::Cell<Option<Instant>>,
    drawn: std::cell::Cell<bool>,
}

impl Progress {
    /// Enabled when stderr is a terminal and `quiet` is false.
    pub fn new(quiet: bool) -> Progress {
        Progress { enabled: !quiet && std::io::stderr().is_terminal(), last: Default::default(), drawn: Default::default() }
    }

    pub fn update(&self, t: f64, horizon: f64, rounds_per_second: f64, ne_error: f64, players: usize) {
        if !self.enabled || self.last.get().is_some_and(|l| l.elapsed() < Duration::from_millis(200)) {
            return;
        }
        self.last.set(Some(Instant::now()));
        self.drawn.set(true);
        let mut e = std::io::stderr();
        let _ = write!(e, "\r  t = {t:8.3} / {horizon} s  {rounds_per_second:8.0} rounds/s  ||x - x*|| = {ne_error:.3e}  players {players}   ");
        let _ = e.flush();
    }

    pub fn finish(&self) {
        if self.drawn.get() {
            eprintln!();
        }
    }
}
