//! Summary statistics of evaluations: the Wilson score interval of a success rate, quantiles of
//! latencies, and the mean with a Student-t confidence interval over training seeds.
//!
//! ```
//! use poco_eval::stats::wilson_interval;
//! let ci = wilson_interval(5, 10, 0.95).unwrap();
//! assert!((ci.low - 0.2366).abs() < 1e-4 && (ci.high - 0.7634).abs() < 1e-4);
//! ```

use serde::{Deserialize, Serialize};

/// A two-sided interval `[low, high]` at a confidence level.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
}

/// The standard normal quantile `z` with `P(|Z| ≤ z) = level`, for the levels reports use
/// (0.90, 0.95, 0.99); `None` for other levels.
pub fn normal_quantile_two_sided(level: f64) -> Option<f64> {
    // Φ⁻¹(0.95), Φ⁻¹(0.975), Φ⁻¹(0.995).
    [
        (0.90, 1.644_853_626_951_472_2),
        (0.95, 1.959_963_984_540_054),
        (0.99, 2.575_829_303_548_900_4),
    ]
    .iter()
    .find(|(l, _)| (l - level).abs() < 1e-12)
    .map(|&(_, z)| z)
}

/// The Wilson score interval of a binomial proportion: `successes` out of `trials` at
/// confidence `level` (0.90, 0.95 or 0.99).
///
/// With `p̂ = k/n` and `z` the normal quantile,
/// `centre = (p̂ + z²/2n) / (1 + z²/n)`, `half = z/(1 + z²/n) · √(p̂(1−p̂)/n + z²/4n²)`.
/// Unlike the normal approximation it stays inside `[0, 1]` and is not degenerate at 0/n or
/// n/n, which matters for the small episode counts of policy evaluation. `None` when
/// `trials == 0`, `successes > trials` or the level is not one of the three.
pub fn wilson_interval(successes: usize, trials: usize, level: f64) -> Option<Interval> {
    if trials == 0 || successes > trials {
        return None;
    }
    let z = normal_quantile_two_sided(level)?;
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let denominator = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denominator;
    let half = z / denominator * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    Some(Interval {
        low: (centre - half).max(0.0),
        high: (centre + half).min(1.0),
    })
}

/// Two-sided 95 % quantiles of Student's t distribution, `t_{0.975, df}` for df = 1 … 30.
const T_975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// `t_{0.975, df}` (the 95 % two-sided Student-t quantile); beyond 30 degrees of freedom the
/// normal 1.96 (the difference is below 4 %). `None` for `df == 0`.
pub fn student_t_975(df: usize) -> Option<f64> {
    match df {
        0 => None,
        1..=30 => Some(T_975[df - 1]),
        _ => Some(1.959_963_984_540_054),
    }
}

/// Mean, sample standard deviation and the 95 % Student-t confidence interval of the mean.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    /// Values averaged.
    pub n: usize,
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation (n − 1 in the denominator); 0 for one value.
    pub std: f64,
    /// Half-width of the 95 % interval `t_{0.975,n−1} · std / √n`; `None` for one value.
    pub ci95_half: Option<f64>,
}

/// [`MeanCi`] of `values`; `None` when empty or any value is not finite.
pub fn mean_ci(values: &[f64]) -> Option<MeanCi> {
    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let n = values.len();
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some(MeanCi {
            n,
            mean,
            std: 0.0,
            ci95_half: None,
        });
    }
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
    let std = var.sqrt();
    let t = student_t_975(n - 1)?;
    Some(MeanCi {
        n,
        mean,
        std,
        ci95_half: Some(t * std / (n as f64).sqrt()),
    })
}

/// The `q`-quantile (0 ≤ q ≤ 1) of `values` with linear interpolation between order statistics
/// (position `q·(n−1)`, numpy's default); `None` when empty, `q` is outside [0, 1] or a value is
/// NaN.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() || !(0.0..=1.0).contains(&q) || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let position = q * (sorted.len() - 1) as f64;
    let below = position.floor() as usize;
    let above = position.ceil() as usize;
    let fraction = position - below as f64;
    Some(sorted[below] + (sorted[above] - sorted[below]) * fraction)
}

/// Median, 95th percentile and mean of a set of durations, in milliseconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatencyStats {
    /// Samples.
    pub count: usize,
    /// Median, ms.
    pub median_ms: f64,
    /// 95th percentile, ms.
    pub p95_ms: f64,
    /// Mean, ms.
    pub mean_ms: f64,
    /// Fastest, ms.
    pub min_ms: f64,
}

impl LatencyStats {
    /// Statistics of durations given in seconds; `None` when empty or a value is NaN.
    pub fn from_seconds(seconds: &[f64]) -> Option<Self> {
        let ms: Vec<f64> = seconds.iter().map(|s| s * 1e3).collect();
        Some(Self {
            count: ms.len(),
            median_ms: quantile(&ms, 0.5)?,
            p95_ms: quantile(&ms, 0.95)?,
            mean_ms: ms.iter().sum::<f64>() / ms.len() as f64,
            min_ms: quantile(&ms, 0.0)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn wilson_interval_matches_hand_worked_values() {
        // 5/10: p̂ = 0.5, z² = 3.841459, centre 0.5, half = 1.959964/1.3841459 · √0.0346036.
        let ci = wilson_interval(5, 10, 0.95).unwrap();
        assert!(
            close(ci.low, 0.236_593, 1e-5) && close(ci.high, 0.763_407, 1e-5),
            "{ci:?}"
        );
        // 0/10: [0, z²/n / (1 + z²/n)] = [0, 0.384146/1.384146].
        let ci = wilson_interval(0, 10, 0.95).unwrap();
        assert!(
            close(ci.low, 0.0, 1e-12) && close(ci.high, 0.277_533, 1e-5),
            "{ci:?}"
        );
        // n/n mirrors 0/n.
        let ci = wilson_interval(10, 10, 0.95).unwrap();
        assert!(
            close(ci.low, 1.0 - 0.277_533, 1e-5) && close(ci.high, 1.0, 1e-12),
            "{ci:?}"
        );
        // 41/50 (the paper's 0.82 over 50 initialisations): centre (0.82 + 0.038415)/1.076829.
        let ci = wilson_interval(41, 50, 0.95).unwrap();
        assert!(
            close(ci.low, 0.692_2, 1e-3) && close(ci.high, 0.902_3, 1e-3),
            "{ci:?}"
        );
    }

    #[test]
    fn wilson_interval_rejects_impossible_counts_and_unknown_levels() {
        assert!(wilson_interval(0, 0, 0.95).is_none());
        assert!(wilson_interval(3, 2, 0.95).is_none());
        assert!(wilson_interval(1, 2, 0.5).is_none());
    }

    #[test]
    fn wilson_interval_narrows_with_more_trials_at_the_same_rate() {
        let a = wilson_interval(5, 10, 0.95).unwrap();
        let b = wilson_interval(50, 100, 0.95).unwrap();
        assert!(b.high - b.low < a.high - a.low);
        let c = wilson_interval(5, 10, 0.99).unwrap();
        assert!(c.high - c.low > a.high - a.low);
    }

    #[test]
    fn mean_ci_uses_student_t_with_n_minus_one_degrees_of_freedom() {
        // 0.6, 0.8, 1.0: mean 0.8, s = 0.2, half = 4.303 · 0.2 / √3 = 0.49687.
        let m = mean_ci(&[0.6, 0.8, 1.0]).unwrap();
        assert!(close(m.mean, 0.8, 1e-12) && close(m.std, 0.2, 1e-12));
        assert!(close(
            m.ci95_half.unwrap(),
            4.303 * 0.2 / 3f64.sqrt(),
            1e-12
        ));
        let one = mean_ci(&[0.5]).unwrap();
        assert_eq!(one.ci95_half, None);
        assert!(mean_ci(&[]).is_none());
        assert!(mean_ci(&[1.0, f64::NAN]).is_none());
    }

    #[test]
    fn quantile_interpolates_between_order_statistics() {
        let v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile(&v, 0.5), Some(2.5));
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&v, 1.0), Some(4.0));
        // position 0.95 · 3 = 2.85 → 3 + 0.85 · (4 − 3).
        assert!(close(quantile(&v, 0.95).unwrap(), 3.85, 1e-12));
        assert_eq!(quantile(&[], 0.5), None);
        assert_eq!(quantile(&v, 1.5), None);
    }

    #[test]
    fn latency_stats_convert_seconds_to_milliseconds() {
        let s = LatencyStats::from_seconds(&[0.010, 0.020, 0.030]).unwrap();
        assert_eq!(s.count, 3);
        assert!(close(s.median_ms, 20.0, 1e-9) && close(s.mean_ms, 20.0, 1e-9));
        assert!(close(s.min_ms, 10.0, 1e-9) && close(s.p95_ms, 29.0, 1e-9));
    }
}
