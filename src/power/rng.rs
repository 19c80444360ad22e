//! A small seeded generator (SplitMix64): each firing draws from its own stream, keyed by the
//! run's seed and the firing's index, so any firing can be rerun alone and the whole run does not
//! depend on how many threads shared it.

/// SplitMix64 (Steele, Lea & Flood 2014): one 64-bit state, passes BigCrush, and any key gives a
/// good stream, which is what per-firing seeding needs.
#[derive(Debug, Clone)]
pub struct Rng(u64);

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// The stream of firing `index` of a run seeded with `seed`.
    pub fn for_firing(seed: u64, index: u64) -> Self {
        Rng(mix(seed ^ mix(index.wrapping_add(GOLDEN))))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN);
        mix(self.0)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi] (lo when the range is empty).
    pub fn uniform(&mut self, (lo, hi): (f64, f64)) -> f64 {
        if hi > lo {
            lo + (hi - lo) * self.unit()
        } else {
            lo
        }
    }

    /// Log-uniform in [lo, hi], both > 0: as many short stalls per octave as long ones.
    pub fn log_uniform(&mut self, (lo, hi): (f64, f64)) -> f64 {
        if hi > lo && lo > 0.0 {
            (lo.ln() + (hi.ln() - lo.ln()) * self.unit()).exp()
        } else {
            lo
        }
    }

    /// An integer in [lo, hi].
    pub fn int(&mut self, (lo, hi): (u32, u32)) -> u32 {
        if hi > lo {
            lo + (self.next_u64() % u64::from(hi - lo + 1)) as u32
        } else {
            lo
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| Rng::for_firing(7, 3).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(Rng::for_firing(7, 3).next_u64(), Rng::for_firing(7, 4).next_u64());
        assert_ne!(Rng::for_firing(7, 3).next_u64(), Rng::for_firing(8, 3).next_u64());
        let mut r = Rng::for_firing(1, 1);
        let mean = (0..10_000).map(|_| r.unit()).sum::<f64>() / 10_000.0;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
        assert!((0..1000).all(|_| (2..=5).contains(&r.int((2, 5)))));
    }
}
