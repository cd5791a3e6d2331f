//! Seeded PRNG (xoshiro128++, seeded by SplitMix64, both from `rand_xoshiro`, the
//! Rand project's `no_std` reference translations) and standard-normal draws (polar
//! Box–Muller in f32 with [`crate::kernels::fastmath`]): integer and IEEE f32
//! operations only, so the host and the Cortex-M4F draw the same bits.

use crate::kernels::fastmath;
use rand_core::{Rng as _, SeedableRng};
use rand_xoshiro::Xoshiro128PlusPlus;

/// The generator.
#[derive(Debug, Clone)]
pub struct Rng {
    s: Xoshiro128PlusPlus,
    spare: Option<f32>,
}

impl Rng {
    /// A generator for `seed`: the state is two SplitMix64 outputs of `seed`, as four
    /// little-endian words.
    pub fn new(seed: u64) -> Self {
        Self {
            s: Xoshiro128PlusPlus::seed_from_u64(seed),
            spare: None,
        }
    }

    /// Next 32 random bits.
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        self.s.next_u32()
    }

    /// Uniform in the open interval (0, 1), 24-bit resolution.
    #[inline]
    pub fn uniform(&mut self) -> f32 {
        ((self.next_u32() >> 8) as f32 + 0.5) * (1.0 / 16_777_216.0)
    }

    /// A standard-normal draw (Marsaglia's polar form of Box–Muller: no
    /// trigonometry; the second value of each pair is kept for the next call).
    pub fn normal(&mut self) -> f32 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let f = fastmath::sqrt(-2.0 * fastmath::ln(s) / s);
                self.spare = Some(v * f);
                return u * f;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published algorithms written out (Vigna's `splitmix64.c` and
    /// `xoshiro128plusplus.c`, the state filled little-endian from two SplitMix64
    /// words): the oracle the crate's generator must match bit for bit, so that the
    /// shipped models' draws and the golden digests stay what they were.
    fn reference(seed: u64, n: usize) -> impl Iterator<Item = u32> {
        let mut x = seed;
        let mut split = move || {
            x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        };
        let (a, b) = (split(), split());
        let mut s = [a as u32, (a >> 32) as u32, b as u32, (b >> 32) as u32];
        (0..n).map(move |_| {
            let r = s[0].wrapping_add(s[3]).rotate_left(7).wrapping_add(s[0]);
            let t = s[1] << 9;
            s[2] ^= s[0];
            s[3] ^= s[1];
            s[1] ^= s[2];
            s[0] ^= s[3];
            s[2] ^= t;
            s[3] = s[3].rotate_left(11);
            r
        })
    }

    #[test]
    fn the_crate_generator_is_the_published_xoshiro128pp_with_splitmix_seeding() {
        for seed in [0, 1, 7, 42, 2026, u64::MAX] {
            let mut ours = Rng::new(seed);
            for (i, r) in reference(seed, 10_000).enumerate() {
                assert_eq!(ours.next_u32(), r, "seed {seed}, draw {i}");
            }
        }
    }

    #[test]
    fn normals_have_unit_moments_and_repeat_per_seed() {
        let mut a = Rng::new(42);
        let n = 20_000;
        let (mut m, mut v) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let x = f64::from(a.normal());
            m += x;
            v += x * x;
        }
        m /= n as f64;
        v = v / n as f64 - m * m;
        assert!(m.abs() < 0.03 && (v - 1.0).abs() < 0.05, "mean {m} var {v}");
        let (mut b, mut c) = (Rng::new(7), Rng::new(7));
        for _ in 0..100 {
            assert_eq!(b.normal().to_bits(), c.normal().to_bits());
        }
        assert_ne!(Rng::new(1).next_u32(), Rng::new(2).next_u32());
    }
}
