//! Diversity of N sampled chunks for one condition (the paper's Fig. 8) and mode coverage of a
//! known mixture.
//!
//! ```
//! use poco_diffusion::{DiversityStats, ModeCoverage};
//! // Four 1-step, 2-D "chunks": two near (1, 0), two near (−1, 0).
//! let samples = [1.0, 0.0, 1.1, 0.0, -1.0, 0.0, -0.9, 0.0];
//! let stats = DiversityStats::from_samples(&samples, 2)?;
//! assert_eq!(stats.count, 4);
//! assert!(stats.mean_pairwise_distance > 1.0);
//! let coverage = ModeCoverage::assign(&samples, 2, &[vec![1.0, 0.0], vec![-1.0, 0.0]], 0.5)?;
//! assert_eq!(coverage.counts, vec![2, 2]);
//! # Ok::<(), poco_diffusion::DiffusionError>(())
//! ```

use crate::error::{DiffusionError, Result, check_finite};

/// Summary statistics of N samples of the same size.
#[derive(Clone, Debug, PartialEq)]
pub struct DiversityStats {
    /// N, the number of samples.
    pub count: usize,
    /// The element-wise mean sample.
    pub mean: Vec<f32>,
    /// The element-wise standard deviation (population, divisor N).
    pub std: Vec<f32>,
    /// The element-wise standard deviation averaged over the elements.
    pub mean_std: f32,
    /// The mean Euclidean distance over all pairs of distinct samples (0 for one sample).
    pub mean_pairwise_distance: f32,
    /// The mean Euclidean distance of a sample to the mean sample.
    pub mean_distance_to_mean: f32,
}

fn split_samples(what: &'static str, samples: &[f32], sample_len: usize) -> Result<usize> {
    if sample_len == 0 || samples.is_empty() || !samples.len().is_multiple_of(sample_len) {
        return Err(DiffusionError::Shape {
            op: what,
            expected: format!("a non-empty multiple of the sample length {sample_len}"),
            got: format!("{} values", samples.len()),
        });
    }
    check_finite(what, samples)?;
    Ok(samples.len() / sample_len)
}

fn distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| ((x - y) as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

impl DiversityStats {
    /// Statistics of the samples laid out one after another, each `sample_len` values (for a
    /// `[N, H, Da]` batch, `sample_len = H·Da`).
    pub fn from_samples(samples: &[f32], sample_len: usize) -> Result<Self> {
        let count = split_samples("DiversityStats::from_samples", samples, sample_len)?;
        let mut mean = vec![0.0f64; sample_len];
        for sample in samples.chunks(sample_len) {
            for (m, &x) in mean.iter_mut().zip(sample) {
                *m += x as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= count as f64);
        let mut variance = vec![0.0f64; sample_len];
        for sample in samples.chunks(sample_len) {
            for ((v, &x), &m) in variance.iter_mut().zip(sample).zip(&mean) {
                *v += (x as f64 - m).powi(2);
            }
        }
        let std: Vec<f32> = variance
            .iter()
            .map(|v| (v / count as f64).sqrt() as f32)
            .collect();
        let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
        let mean_std = std.iter().map(|&s| s as f64).sum::<f64>() / sample_len as f64;
        let mut pair_total = 0.0;
        let chunks: Vec<&[f32]> = samples.chunks(sample_len).collect();
        for i in 0..count {
            for j in i + 1..count {
                pair_total += distance(chunks[i], chunks[j]);
            }
        }
        let pairs = count * (count - 1) / 2;
        let mean_pairwise_distance = if pairs == 0 {
            0.0
        } else {
            pair_total / pairs as f64
        };
        let to_mean: f64 = chunks.iter().map(|c| distance(c, &mean)).sum::<f64>() / count as f64;
        Ok(Self {
            count,
            mean,
            std,
            mean_std: mean_std as f32,
            mean_pairwise_distance: mean_pairwise_distance as f32,
            mean_distance_to_mean: to_mean as f32,
        })
    }
}

/// How samples fall among the known modes of a mixture: each sample is assigned to its nearest
/// mode centre, and counted for it only if it lies within `radius` of that centre.
#[derive(Clone, Debug, PartialEq)]
pub struct ModeCoverage {
    /// Samples assigned to each mode.
    pub counts: Vec<usize>,
    /// Samples farther than `radius` from every centre.
    pub outside: usize,
    /// The total number of samples.
    pub total: usize,
}

impl ModeCoverage {
    /// Assigns `samples` (each `sample_len` values) to the nearest of `centres` (each
    /// `sample_len` values) within `radius`.
    pub fn assign(
        samples: &[f32],
        sample_len: usize,
        centres: &[Vec<f32>],
        radius: f32,
    ) -> Result<Self> {
        let total = split_samples("ModeCoverage::assign", samples, sample_len)?;
        if centres.is_empty() || centres.iter().any(|c| c.len() != sample_len) {
            return Err(DiffusionError::Shape {
                op: "ModeCoverage::assign",
                expected: format!("at least one centre of {sample_len} values"),
                got: format!("{} centres", centres.len()),
            });
        }
        let mut counts = vec![0usize; centres.len()];
        let mut outside = 0;
        for sample in samples.chunks(sample_len) {
            let (nearest, d) = centres
                .iter()
                .enumerate()
                .map(|(k, c)| (k, distance(sample, c)))
                .fold(
                    (0, f64::INFINITY),
                    |best, cur| if cur.1 < best.1 { cur } else { best },
                );
            if d <= radius as f64 {
                counts[nearest] += 1;
            } else {
                outside += 1;
            }
        }
        Ok(Self {
            counts,
            outside,
            total,
        })
    }

    /// The fraction of samples assigned to each mode.
    pub fn fractions(&self) -> Vec<f32> {
        self.counts
            .iter()
            .map(|&c| c as f32 / self.total.max(1) as f32)
            .collect()
    }

    /// True when every mode holds at least `min_fraction` of the samples.
    pub fn covers_all(&self, min_fraction: f32) -> bool {
        self.fractions().iter().all(|&f| f >= min_fraction)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_match_hand_computed_values() {
        // Samples (0,0), (2,0), (0,2): mean (2/3, 2/3).
        let samples = [0.0, 0.0, 2.0, 0.0, 0.0, 2.0];
        let s = DiversityStats::from_samples(&samples, 2).unwrap();
        assert!((s.mean[0] - 2.0 / 3.0).abs() < 1e-6 && (s.mean[1] - 2.0 / 3.0).abs() < 1e-6);
        // Population std of (0, 2, 0) = √(8/9).
        assert!((s.std[0] - (8.0f32 / 9.0).sqrt()).abs() < 1e-6);
        // Pairs: 2, 2, 2√2.
        let pairwise = (4.0 + 2.0 * 2.0f32.sqrt()) / 3.0;
        assert!((s.mean_pairwise_distance - pairwise).abs() < 1e-6);
        let to_mean = (8.0f32 / 9.0).sqrt() + 2.0 * (20.0f32 / 9.0).sqrt();
        assert!((s.mean_distance_to_mean - to_mean / 3.0).abs() < 1e-6);
    }

    #[test]
    fn one_sample_has_no_spread() {
        let s = DiversityStats::from_samples(&[1.0, 2.0], 2).unwrap();
        assert_eq!((s.mean_std, s.mean_pairwise_distance), (0.0, 0.0));
    }

    #[test]
    fn bad_layouts_and_non_finite_samples_are_errors() {
        assert!(DiversityStats::from_samples(&[1.0, 2.0, 3.0], 2).is_err());
        assert!(DiversityStats::from_samples(&[], 2).is_err());
        assert!(DiversityStats::from_samples(&[f32::NAN, 0.0], 2).is_err());
        assert!(ModeCoverage::assign(&[0.0, 0.0], 2, &[vec![0.0]], 1.0).is_err());
    }

    #[test]
    fn coverage_counts_nearest_modes_within_the_radius() {
        let samples = [0.9, 0.0, -1.1, 0.0, 5.0, 5.0, 1.0, 0.1];
        let cov =
            ModeCoverage::assign(&samples, 2, &[vec![1.0, 0.0], vec![-1.0, 0.0]], 0.5).unwrap();
        assert_eq!(cov.counts, vec![2, 1]);
        assert_eq!((cov.outside, cov.total), (1, 4));
        assert!(cov.covers_all(0.25));
        assert!(!cov.covers_all(0.3));
    }
}
