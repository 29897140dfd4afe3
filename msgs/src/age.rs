//! The wire format of a real-time player's message ages: a histogram of logarithmic bins that
//! a [`crate::Report`] carries (`measurement_ages`, `estimates_ages`) and the coordinator merges.

/// Ages of messages (receiver's clock minus sender's stamp), in a histogram of
/// [`AgeHistogram::PER_OCTAVE`] bins per octave from 1 µs: bin b holds [2^(b/8), 2^((b+1)/8)) µs
/// (bin 0 also everything below 1 µs, the last bin everything above ~16 s).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AgeHistogram {
    pub bins: Vec<u32>,
    pub max: f64,
}

impl AgeHistogram {
    pub const PER_OCTAVE: f64 = 8.0;
    pub const BINS: usize = 8 * 24;

    pub fn add(&mut self, age: f64) {
        let us = (age * 1e6).max(1.0);
        let b = ((us.log2() * Self::PER_OCTAVE) as usize).min(Self::BINS - 1);
        if self.bins.len() <= b {
            self.bins.resize(b + 1, 0);
        }
        self.bins[b] = self.bins[b].saturating_add(1);
        self.max = self.max.max(age);
    }

    /// Adds another histogram's counts (and its max).
    pub fn merge(&mut self, bins: &[u32], max: f64) {
        if self.bins.len() < bins.len() {
            self.bins.resize(bins.len().min(Self::BINS), 0);
        }
        for (a, &b) in self.bins.iter_mut().zip(bins) {
            *a = a.saturating_add(b);
        }
        self.max = self.max.max(max);
    }

    pub fn count(&self) -> u64 {
        self.bins.iter().map(|&c| c as u64).sum()
    }

    /// The q-quantile [s], as the geometric middle of its bin (within 4.4 % of the true value);
    /// None when empty.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let n = self.count();
        if n == 0 {
            return None;
        }
        let rank = ((q * n as f64).ceil() as u64).clamp(1, n);
        let mut seen = 0;
        for (b, &c) in self.bins.iter().enumerate() {
            seen += c as u64;
            if seen >= rank {
                let mid = 2f64.powf((b as f64 + 0.5) / Self::PER_OCTAVE) * 1e-6;
                return Some(mid.min(self.max));
            }
        }
        Some(self.max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_quantiles() {
        let mut h = AgeHistogram::default();
        for k in 1..=1000 {
            h.add(k as f64 * 1e-5);
        }
        let p50 = h.quantile(0.5).unwrap();
        assert!((p50 / 5e-3 - 1.0).abs() < 0.05, "p50 {p50}");
        let p99 = h.quantile(0.99).unwrap();
        assert!((p99 / 9.9e-3 - 1.0).abs() < 0.05, "p99 {p99}");
        assert_eq!(h.max, 1e-2);
        assert_eq!(h.count(), 1000);
        let mut g = AgeHistogram::default();
        g.merge(&h.bins, h.max);
        g.merge(&h.bins, h.max);
        assert_eq!(g.count(), 2000);
        assert_eq!(g.quantile(0.5), h.quantile(0.5));
        assert_eq!(AgeHistogram::default().quantile(0.5), None);
    }
}
