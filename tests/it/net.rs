//! The simulated network the protocol machines of both clocks are tested through (the way
//! `quinn-proto` tests itself): deliveries in virtual time (seconds, one event queue ordered by
//! time, then by the order they were sent), with seeded faults. Round traffic (measurements,
//! estimates, control inputs) can be lost, duplicated and delayed by a uniform random delay
//! (different delays reorder it); traffic on reliable QoS (status, join, reports) is never
//! lost, and is either delayed, duplicated and reordered like round traffic or, when the faults
//! say so, delivered in order after the longest delay (as a reliable DDS writer delivers).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nash_tests::Rng;

/// What the network does to messages.
#[derive(Debug, Clone, Copy)]
pub struct Faults {
    /// The probability that a round message is lost.
    pub loss: f64,
    /// The probability that a message is delivered twice.
    pub duplication: f64,
    /// Delays are uniform in [min, max] s.
    pub min_delay: f64,
    pub max_delay: f64,
    /// Reliable traffic in order, after `max_delay` (else delayed and duplicated as round
    /// traffic is, but never lost).
    pub reliable_in_order: bool,
}

struct Event<D>(f64, u64, D);

impl<D> PartialEq for Event<D> {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl<D> Eq for Event<D> {}
impl<D> PartialOrd for Event<D> {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl<D> Ord for Event<D> {
    fn cmp(&self, o: &Self) -> Ordering {
        // A min-heap on (time, sequence).
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}

/// The messages in flight, and the virtual clock.
pub struct Net<D> {
    pub now: f64,
    pub rng: Rng,
    pub faults: Faults,
    queue: BinaryHeap<Event<D>>,
    seq: u64,
}

impl<D: Clone> Net<D> {
    pub fn new(now: f64, seed: u64, faults: Faults) -> Net<D> {
        Net { now, rng: Rng::new(seed), faults, queue: BinaryHeap::new(), seq: 0 }
    }

    /// Puts `d` on the wire now, with the network's faults (`round`: round traffic, which can
    /// be lost).
    pub fn send(&mut self, d: D, round: bool) {
        let f = self.faults;
        if round && self.rng.unit() < f.loss {
            return;
        }
        let in_order = !round && f.reliable_in_order;
        let copies = if !in_order && f.duplication > 0.0 && self.rng.unit() < f.duplication { 2 } else { 1 };
        for _ in 0..copies {
            let delay =
                if in_order { f.max_delay } else { f.min_delay + (f.max_delay - f.min_delay) * self.rng.unit() };
            self.deliver_at(self.now + delay, d.clone());
        }
    }

    /// Delivers `d` at `at` (a message held while its receiver is suspended, as a socket buffer
    /// holds it).
    pub fn deliver_at(&mut self, at: f64, d: D) {
        self.seq += 1;
        self.queue.push(Event(at, self.seq, d));
    }

    /// When the next delivery is due.
    pub fn next_at(&self) -> Option<f64> {
        self.queue.peek().map(|e| e.0)
    }

    /// The next delivery due by now.
    pub fn due(&mut self) -> Option<D> {
        if self.queue.peek().is_some_and(|e| e.0 <= self.now) {
            self.queue.pop().map(|e| e.2)
        } else {
            None
        }
    }
}
