//! Shared helpers for poco-robot's tests and benches: a tiny seeded generator (SplitMix64, so the
//! tests need no extra dependency) and the random-pose sets used by the IK round trip.
#![allow(dead_code)]

use poco_robot::Robot;
use poco_robot::nalgebra::Isometry3;

/// SplitMix64 (Steele, Lea and Flood 2014): a fixed seed gives a fixed sequence.
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
}

/// A configuration with every movable joint uniform in [max(lower, −π), min(upper, π)].
pub fn random_configuration(robot: &Robot, rng: &mut SplitMix64) -> Vec<f64> {
    robot
        .movable_joint_limits()
        .iter()
        .map(|l| {
            let lo = l.lower.max(-std::f64::consts::PI);
            let hi = l.upper.min(std::f64::consts::PI);
            rng.range(lo, hi)
        })
        .collect()
}

/// The IK round-trip set: `n` targets, each the pose of `link` at a random configuration.
pub fn round_trip_targets(
    robot: &Robot,
    link: poco_robot::LinkId,
    n: usize,
    seed: u64,
) -> Vec<(Vec<f64>, Isometry3<f64>)> {
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|_| {
            let q = random_configuration(robot, &mut rng);
            let pose = robot.link_pose(&q, link).expect("valid configuration");
            (q, pose)
        })
        .collect()
}
