//! The rate limit of every channel: at most one sample per period, the latest one. A sample
//! offered while its channel's period has not elapsed replaces the one pending; the pending one
//! goes out when the period elapses. A pure state machine in the manner of the protocol
//! machines: the caller passes the time (seconds on any monotonic clock), it has no clock of its
//! own and does no I/O.

use std::collections::BTreeMap;

/// Per-channel state.
#[derive(Debug)]
struct Slot<P> {
    /// When the last sample of this channel was handed out by [`Limiter::due`].
    last_sent: Option<f64>,
    /// The latest sample not yet handed out, and when the first sample it replaced arrived.
    pending: Option<(P, f64)>,
}

/// Counts, over all channels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    pub offered: u64,
    pub sent: u64,
    /// Samples replaced by a later one before their period elapsed (never sent).
    pub replaced: u64,
}

/// At most `rate` samples per second per channel `K`, the latest sample `P`.
#[derive(Debug)]
pub struct Limiter<K, P> {
    period: f64,
    slots: BTreeMap<K, Slot<P>>,
    counts: Counts,
}

impl<K: Ord + Clone, P> Limiter<K, P> {
    /// A limiter of `rate` samples per second per channel (`rate` > 0 and finite).
    pub fn new(rate: f64) -> Limiter<K, P> {
        assert!(rate.is_finite() && rate > 0.0, "rate limit must be a positive number of Hz, got {rate}");
        Limiter { period: 1.0 / rate, slots: BTreeMap::new(), counts: Counts::default() }
    }

    /// The minimum interval between two samples of a channel [s].
    pub fn period(&self) -> f64 {
        self.period
    }

    /// A sample of channel `key` arrived at `now`: it becomes the channel's pending sample,
    /// replacing any that is there.
    pub fn offer(&mut self, now: f64, key: K, sample: P) {
        self.counts.offered += 1;
        let slot = self.slots.entry(key).or_insert(Slot { last_sent: None, pending: None });
        let since = match slot.pending.take() {
            Some((_, since)) => {
                self.counts.replaced += 1;
                since
            }
            None => now,
        };
        slot.pending = Some((sample, since));
    }

    /// The pending samples whose channel's period has elapsed at `now`, in channel order; each
    /// counts as sent at `now`.
    pub fn due(&mut self, now: f64) -> Vec<(K, P)> {
        let mut out = Vec::new();
        for (k, slot) in self.slots.iter_mut() {
            if slot.pending.is_some() && slot.last_sent.is_none_or(|l| now >= l + self.period) {
                let (p, _) = slot.pending.take().expect("checked");
                slot.last_sent = Some(now);
                out.push((k.clone(), p));
            }
        }
        self.counts.sent += out.len() as u64;
        out
    }

    /// The earliest time [`Limiter::due`] has something to hand out (None: nothing pending).
    pub fn deadline(&self) -> Option<f64> {
        self.slots
            .values()
            .filter_map(|s| {
                let (_, since) = s.pending.as_ref()?;
                Some(s.last_sent.map_or(*since, |l| l + self.period))
            })
            .min_by(f64::total_cmp)
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type L = Limiter<&'static str, Vec<u8>>;

    #[test]
    fn the_first_sample_goes_at_once() {
        let mut l = L::new(10.0);
        assert_eq!(l.deadline(), None);
        l.offer(5.0, "/a", vec![1]);
        assert_eq!(l.deadline(), Some(5.0));
        assert_eq!(l.due(5.0), vec![("/a", vec![1])]);
        assert_eq!(l.deadline(), None);
        assert!(l.due(5.0).is_empty());
    }

    #[test]
    fn within_a_period_the_latest_sample_replaces_the_pending_one_and_goes_when_it_elapses() {
        let mut l = L::new(10.0);
        l.offer(0.0, "/a", vec![1]);
        assert_eq!(l.due(0.0).len(), 1);
        l.offer(0.02, "/a", vec![2]);
        l.offer(0.05, "/a", vec![3]);
        assert!(l.due(0.05).is_empty());
        assert_eq!(l.deadline(), Some(0.1));
        assert!(l.due(0.099).is_empty());
        assert_eq!(l.due(0.1), vec![("/a", vec![3])]);
        assert_eq!(l.counts(), Counts { offered: 3, sent: 2, replaced: 1 });
        // The next one waits a whole period from the last sent.
        l.offer(0.15, "/a", vec![4]);
        assert_eq!(l.deadline(), Some(0.2));
        assert!(l.due(0.19).is_empty());
        assert_eq!(l.due(0.25), vec![("/a", vec![4])]);
    }

    #[test]
    fn channels_are_limited_each_on_its_own() {
        let mut l = L::new(100.0);
        l.offer(0.0, "/b", vec![1]);
        l.offer(0.0, "/a", vec![2]);
        assert_eq!(l.due(0.0), vec![("/a", vec![2]), ("/b", vec![1])]);
        l.offer(0.001, "/a", vec![3]);
        l.offer(0.005, "/b", vec![4]);
        l.offer(0.015, "/c", vec![5]);
        assert_eq!(l.deadline(), Some(0.01));
        assert_eq!(l.due(0.015), vec![("/a", vec![3]), ("/b", vec![4]), ("/c", vec![5])]);
    }

    #[test]
    fn a_flood_is_sent_at_the_rate_and_never_faster() {
        // 10 kHz of samples for 2 s into a 60 Hz limit, polled every 0.5 ms.
        let mut l = L::new(60.0);
        let mut sent = Vec::new();
        for k in 0..20_000u32 {
            let now = k as f64 * 1e-4;
            l.offer(now, "/a", k.to_le_bytes().to_vec());
            if k % 5 == 0 {
                sent.extend(l.due(now).into_iter().map(|(_, p)| (now, p)));
            }
        }
        for w in sent.windows(2) {
            assert!(w[1].0 - w[0].0 >= 1.0 / 60.0 - 1e-12, "{} then {}", w[0].0, w[1].0);
        }
        // About 60 per second (each interval a period rounded up to the 0.5 ms poll: 17 ms),
        // each the latest at its time.
        assert!((2.0 / (1.0 / 60.0 + 5e-4)) as usize <= sent.len() && sent.len() <= 121, "{}", sent.len());
        for (t, p) in &sent {
            let k = u32::from_le_bytes(p[..4].try_into().unwrap());
            assert!((k as f64 * 1e-4 - t).abs() < 1e-9);
        }
        let c = l.counts();
        assert_eq!(c.offered, 20_000);
        assert_eq!(c.sent + c.replaced + l.slots.values().filter(|s| s.pending.is_some()).count() as u64, 20_000);
    }
}
