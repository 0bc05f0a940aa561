//! The seeded random source of the simulator.
//!
//! Every random choice of an episode (object poses, grasp offsets, sensor noise) is drawn from
//! one [`SimRng`] seeded by the episode seed, in a fixed order, so the same seed gives a
//! bit-identical episode. The bits come from `poco_types::Rng` (xoshiro256**), the workspace's
//! one seeded generator; this wrapper adds the draws the simulator needs.

/// The simulator's seeded random source.
#[derive(Clone, Debug)]
pub struct SimRng {
    inner: poco_types::Rng,
}

impl SimRng {
    /// A generator whose whole stream is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            inner: poco_types::Rng::new(seed),
        }
    }

    /// An independent generator for stream `label` seeded from this one's next output, so
    /// that adding draws to one consumer (e.g. sensor noise) does not shift another's.
    pub fn fork(&mut self, label: u64) -> Self {
        Self {
            inner: poco_types::Rng::with_stream(self.next_u64(), label),
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.inner.next_u64()
    }

    /// A uniform draw in `[0, 1)` with 24 random mantissa bits.
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// A uniform draw in `[lo, hi)`.
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }

    /// A uniform draw in `[-half, half)`.
    pub fn symmetric(&mut self, half: f32) -> f32 {
        self.range(-half, half)
    }

    /// A standard normal draw (Box–Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }

    /// Two independent standard normal draws from one 64-bit output (Box–Muller in f32 on two
    /// 24-bit uniforms; the tails are cut at √(−2 ln 2⁻²⁵) ≈ 5.9 σ). Half the cost per draw
    /// of [`SimRng::normal`]; the tactile pixel noise uses it.
    pub fn normal_pair(&mut self) -> [f32; 2] {
        let bits = self.next_u64();
        let scale = 1.0 / (1u32 << 24) as f32;
        let u1 = ((bits >> 40) as f32 + 0.5) * scale;
        let u2 = ((bits >> 8) & 0xff_ffff) as f32 * scale;
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f32::consts::TAU * u2).sin_cos();
        [r * c, r * s]
    }

    /// A uniform index in `0..n` (`n > 0`).
    pub fn index(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_gives_same_stream() {
        let mut a = SimRng::new(7);
        let mut b = SimRng::new(7);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        assert_ne!(SimRng::new(7).next_u64(), SimRng::new(8).next_u64());
    }

    #[test]
    fn uniform_and_normal_have_the_right_moments() {
        let mut r = SimRng::new(1);
        let n = 200_000;
        let (mut su, mut sn, mut sn2) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            su += u as f64;
            let z = r.normal() as f64;
            sn += z;
            sn2 += z * z;
        }
        let n = n as f64;
        assert!((su / n - 0.5).abs() < 0.005);
        assert!((sn / n).abs() < 0.01);
        assert!((sn2 / n - 1.0).abs() < 0.02);
    }

    #[test]
    fn normal_pairs_have_unit_variance_and_are_uncorrelated() {
        let mut r = SimRng::new(2);
        let n = 100_000;
        let (mut s, mut s2, mut sxy) = ([0.0f64; 2], [0.0f64; 2], 0.0f64);
        for _ in 0..n {
            let z = r.normal_pair();
            for k in 0..2 {
                s[k] += z[k] as f64;
                s2[k] += (z[k] as f64).powi(2);
            }
            sxy += z[0] as f64 * z[1] as f64;
        }
        let n = n as f64;
        for k in 0..2 {
            assert!((s[k] / n).abs() < 0.01, "mean {}", s[k] / n);
            assert!((s2[k] / n - 1.0).abs() < 0.02, "variance {}", s2[k] / n);
        }
        assert!((sxy / n).abs() < 0.01, "correlation {}", sxy / n);
    }
}
