//! The seeded generator of weight initialisation, shuffling, window offsets and
//! posterior draws: xoshiro256++ seeded by SplitMix64, both from `rand_xoshiro` (the
//! Rand project's reference translations), so runs are reproducible bit for bit and
//! independent of burn's global generator. What is ours is on top: how named
//! sub-streams are derived ([`derive_seed`]) and the draws made from the bits.

use rand_core::{Rng as _, SeedableRng};
use rand_xoshiro::{SplitMix64, Xoshiro256PlusPlus};

/// One SplitMix64 step from `state`: also used to derive independent stream seeds.
pub fn splitmix64(state: &mut u64) -> u64 {
    let out = SplitMix64::seed_from_u64(*state).next_u64();
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    out
}

/// Mixes a list of words into one seed (order matters).
pub fn derive_seed(parts: &[u64]) -> u64 {
    let mut s = 0x5EED_CA4D_1077_u64;
    let mut out = 0u64;
    for &p in parts {
        s ^= p;
        out = splitmix64(&mut s);
        s = out;
    }
    out
}

/// xoshiro256++ with a cached second normal draw.
#[derive(Debug, Clone)]
pub struct Rng {
    s: Xoshiro256PlusPlus,
    spare_normal: Option<f64>,
}

impl Rng {
    /// Seeds the generator (any seed, including 0, is fine): the state is four
    /// SplitMix64 outputs of `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            s: Xoshiro256PlusPlus::seed_from_u64(seed),
            spare_normal: None,
        }
    }

    /// A generator for a named sub-stream of `seed` (e.g. epoch, purpose).
    pub fn derived(parts: &[u64]) -> Self {
        Self::new(derive_seed(parts))
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.s.next_u64()
    }

    /// Uniform on [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform on [lo, hi).
    pub fn uniform_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in `0..n` (`n > 0`), without modulo bias.
    pub fn below(&mut self, n: u64) -> u64 {
        if n <= 1 {
            return 0;
        }
        let zone = u64::MAX - (u64::MAX % n);
        loop {
            let v = self.next_u64();
            if v < zone {
                return v % n;
            }
        }
    }

    /// Standard normal (Marsaglia polar method, pairs cached).
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare_normal.take() {
            return v;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let m = (-2.0 * s.ln() / s).sqrt();
                self.spare_normal = Some(v * m);
                return u * m;
            }
        }
    }

    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i as u64 + 1) as usize;
            v.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published algorithms, written out (Vigna's `splitmix64.c` and
    /// `xoshiro256plusplus.c`): the oracle the crate's generator must match bit for
    /// bit, so that every dataset, model and draw made before it stays reproducible.
    struct Reference([u64; 4]);

    fn reference_splitmix64(x: &mut u64) -> u64 {
        *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *x;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    impl Reference {
        fn new(seed: u64) -> Self {
            let mut x = seed;
            Self(std::array::from_fn(|_| reference_splitmix64(&mut x)))
        }
        fn next(&mut self) -> u64 {
            let s = &mut self.0;
            let r = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
            let t = s[1] << 17;
            s[2] ^= s[0];
            s[3] ^= s[1];
            s[1] ^= s[2];
            s[0] ^= s[3];
            s[2] ^= t;
            s[3] = s[3].rotate_left(45);
            r
        }
    }

    #[test]
    fn the_crate_generator_is_the_published_xoshiro256pp_with_splitmix_seeding() {
        for seed in [0, 1, 7, 2026, u64::MAX, derive_seed(&[3, 1, 4])] {
            let (mut ours, mut reference) = (Rng::new(seed), Reference::new(seed));
            for i in 0..10_000 {
                assert_eq!(ours.next_u64(), reference.next(), "seed {seed}, draw {i}");
            }
            let (mut a, mut b) = (seed, seed);
            for _ in 0..100 {
                assert_eq!(splitmix64(&mut a), reference_splitmix64(&mut b));
                assert_eq!(a, b);
            }
        }
    }

    #[test]
    fn same_seed_same_stream_and_moments() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut r = Rng::new(1);
        let n = 100_000;
        let (mut m, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let x = r.normal();
            m += x;
            s2 += x * x;
        }
        m /= n as f64;
        s2 = s2 / n as f64 - m * m;
        assert!(
            m.abs() < 0.02 && (s2 - 1.0).abs() < 0.02,
            "mean {m} var {s2}"
        );
        assert_ne!(derive_seed(&[1, 2]), derive_seed(&[2, 1]));
    }
}
