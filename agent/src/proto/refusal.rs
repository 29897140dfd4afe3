//! Refused messages, logged without flooding the log: each kind in full once, then at most one
//! summary line a second. A forged, stale or malformed message costs one counter increment,
//! never a line of its own, so a flood of them fills no disk (nor `/rosout`), while the
//! counters stay exact. Used by the players' [`super::session::Session`] and by the
//! coordinator's machines alike; like them it reads no clock: every call takes `now`.

use std::collections::BTreeMap;

use super::Time;

/// A refused message: its kind, a short fixed name that its refusals are counted and
/// summarised under ("control from an unpinned participant"), and why this one was refused, in
/// full.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub kind: &'static str,
    pub why: String,
}

impl Refusal {
    pub fn new(kind: &'static str, why: String) -> Refusal {
        Refusal { kind, why }
    }

    /// A message on `topic` that could not be decoded.
    pub fn undecodable(topic: &str, error: &str) -> Refusal {
        Refusal::new("undecodable message", format!("malformed message on {topic} refused: {error}"))
    }
}

/// The refusals of one kind so far.
#[derive(Debug, Clone)]
struct Kind {
    total: u64,
    /// Refused since the last line about this kind, which was logged at `since`.
    pending: u64,
    since: Time,
}

/// What to log of the refused messages: [`RefusalLog::refuse`] at every refusal,
/// [`RefusalLog::tick`] at the machine's ticks (to summarise a burst that stopped), and a tick
/// by [`RefusalLog::deadline`] at the latest.
#[derive(Debug, Clone)]
pub struct RefusalLog {
    kinds: BTreeMap<&'static str, Kind>,
    /// The time of the latest call.
    latest: Time,
}

impl RefusalLog {
    /// The shortest time between two lines about one kind [s].
    pub const INTERVAL: Time = 1.0;

    /// A log made at `now`.
    pub fn new(now: Time) -> RefusalLog {
        RefusalLog { kinds: BTreeMap::new(), latest: now }
    }

    /// The time of the latest call (or of the making): the time to count a refusal at that its
    /// caller cannot date (the node shells report an undecodable message without one).
    pub fn latest(&self) -> Time {
        self.latest
    }

    /// Counts refusal `r` at `now`: the line to log, if any (the first of its kind in full, or
    /// the summary of its kind when the last line about it is [`RefusalLog::INTERVAL`] old).
    pub fn refuse(&mut self, now: Time, r: &Refusal) -> Option<String> {
        self.latest = now;
        let Some(k) = self.kinds.get_mut(r.kind) else {
            self.kinds.insert(r.kind, Kind { total: 1, pending: 0, since: now });
            return Some(r.why.clone());
        };
        k.total += 1;
        k.pending += 1;
        due_summary(r.kind, k, now)
    }

    /// At a tick at `now`: the summaries that are due (none when nothing was refused since).
    pub fn tick(&mut self, now: Time) -> Vec<String> {
        self.latest = now;
        self.kinds.iter_mut().filter_map(|(kind, k)| due_summary(kind, k, now)).collect()
    }

    /// At the end at `now`: the summaries of every kind with refusals pending, due or not.
    pub fn flush(&mut self, now: Time) -> Vec<String> {
        self.latest = now;
        self.kinds.iter_mut().filter_map(|(kind, k)| summary(kind, k, now)).collect()
    }

    /// When the next summary is due (None: none is pending).
    pub fn deadline(&self) -> Option<Time> {
        self.kinds.values().filter(|k| k.pending > 0).map(|k| k.since + Self::INTERVAL).min_by(f64::total_cmp)
    }

    /// The refusals of each kind so far.
    pub fn totals(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        self.kinds.iter().map(|(kind, k)| (*kind, k.total))
    }

    /// Every refusal so far.
    pub fn total(&self) -> u64 {
        self.kinds.values().map(|k| k.total).sum()
    }
}

/// The summary line of `kind` at `now`, if refusals of it are pending and the last line about
/// it is [`RefusalLog::INTERVAL`] old (a clock stepped back starts the interval again).
fn due_summary(kind: &str, k: &mut Kind, now: Time) -> Option<String> {
    if now < k.since {
        k.since = now;
    }
    if now < k.since + RefusalLog::INTERVAL {
        return None;
    }
    summary(kind, k, now)
}

/// The summary line of `kind` at `now`, if refusals of it are pending.
fn summary(kind: &str, k: &mut Kind, now: Time) -> Option<String> {
    if k.pending == 0 {
        return None;
    }
    let line = format!(
        "refused {} more messages ({kind}) in the last {:.1} s (total {})",
        k.pending,
        (now - k.since).max(0.0),
        k.total
    );
    k.pending = 0;
    k.since = now;
    Some(line)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn control(n: u64) -> Refusal {
        Refusal::new("control from an unpinned participant", format!("control {n} refused: forged"))
    }

    /// The count a summary line says came in since the last line.
    fn more(line: &str) -> u64 {
        line.strip_prefix("refused ").and_then(|s| s.split(' ').next()).and_then(|n| n.parse().ok()).unwrap()
    }

    #[test]
    fn a_flood_of_one_kind_is_one_full_line_and_a_summary_a_second() {
        let mut log = RefusalLog::new(0.0);
        let mut lines = Vec::new();
        let n = 10_000;
        for i in 0..n {
            // 3 s of virtual time, and a tick every 0.2 s as the coordinators have.
            let now = 3.0 * i as f64 / n as f64;
            lines.extend(log.refuse(now, &control(i)));
            if i % 667 == 0 {
                lines.extend(log.tick(now));
            }
        }
        lines.extend(log.tick(3.5));
        assert_eq!(lines[0], "control 0 refused: forged");
        assert!((2..=4).contains(&(lines.len() - 1)), "{lines:#?}");
        assert!(lines[1..].iter().all(|l| l.contains("more messages (control from an unpinned participant)")));
        assert_eq!(1 + lines[1..].iter().map(|l| more(l)).sum::<u64>(), n);
        assert!(lines.last().unwrap().ends_with(&format!("(total {n})")), "{lines:#?}");
        assert_eq!(log.total(), n);
        assert_eq!(log.deadline(), None, "everything was summarised");
    }

    #[test]
    fn a_burst_that_stops_is_summarised_once_at_a_tick_after_its_second() {
        let mut log = RefusalLog::new(0.0);
        let first: Vec<_> = (0..100).filter_map(|i| log.refuse(10.0 + i as f64 * 1e-3, &control(i))).collect();
        assert_eq!(first, vec!["control 0 refused: forged".to_string()]);
        assert_eq!(log.deadline(), Some(11.0));
        assert!(log.tick(10.9).is_empty(), "not before the second has elapsed");
        let at = log.tick(11.2);
        assert_eq!(
            at,
            vec!["refused 99 more messages (control from an unpinned participant) in the last 1.2 s (total 100)"]
        );
        assert!(log.tick(20.0).is_empty() && log.deadline().is_none(), "once");
    }

    #[test]
    fn kinds_are_logged_and_counted_independently() {
        let mut log = RefusalLog::new(0.0);
        let join = |n: u64| Refusal::new("join of another run", format!("join {n} refused"));
        let mut lines = Vec::new();
        for i in 0..50 {
            lines.extend(log.refuse(i as f64 * 0.01, &control(i)));
            lines.extend(log.refuse(i as f64 * 0.01, &join(i)));
        }
        assert_eq!(lines, vec!["control 0 refused: forged", "join 0 refused"]);
        lines = log.tick(1.5);
        assert_eq!(lines.len(), 2, "{lines:#?}");
        assert!(lines[0].contains("(control from an unpinned participant)") && lines[0].contains("49 more"));
        assert!(lines[1].contains("(join of another run)") && lines[1].contains("(total 50)"));
        let totals: Vec<_> = log.totals().collect();
        assert_eq!(totals, vec![("control from an unpinned participant", 50), ("join of another run", 50)]);
    }

    #[test]
    fn no_refusal_no_line() {
        let mut log = RefusalLog::new(0.0);
        assert!((0..100).all(|i| log.tick(i as f64 * 0.5).is_empty()));
        assert_eq!((log.total(), log.deadline()), (0, None));
        // One refusal alone: its full line, and no summary ever.
        assert!(log.refuse(1.0, &control(0)).is_some());
        assert!((0..100).all(|i| log.tick(1.0 + i as f64).is_empty()));
    }

    #[test]
    fn the_end_flushes_what_is_pending() {
        let mut log = RefusalLog::new(0.0);
        log.refuse(0.0, &control(0));
        log.refuse(0.1, &control(1));
        log.refuse(0.2, &control(2));
        let lines = log.flush(0.5);
        assert_eq!(
            lines,
            vec!["refused 2 more messages (control from an unpinned participant) in the last 0.5 s (total 3)"]
        );
        assert!(log.flush(0.6).is_empty());
    }

    #[test]
    fn a_clock_stepped_back_delays_no_summary_beyond_its_interval() {
        let mut log = RefusalLog::new(0.0);
        log.refuse(100.0, &control(0));
        log.refuse(100.1, &control(1));
        assert!(log.tick(50.0).is_empty(), "stepped back: the interval starts again");
        assert_eq!(log.tick(51.0).len(), 1);
    }
}
