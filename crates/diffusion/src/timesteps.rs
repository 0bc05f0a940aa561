//! Sampling grids: which training steps a sampler visits when it uses fewer steps than it was
//! trained with.
//!
//! ```
//! use poco_diffusion::{TimestepSpacing, ddim_timesteps, reference_timesteps};
//! // Diffusion Policy's pinned diffusers ("leading"): t_k = k·⌊T/S⌋, noisiest first.
//! assert_eq!(ddim_timesteps(100, 5, TimestepSpacing::Leading)?, vec![80, 60, 40, 20, 0]);
//! // Evenly spaced and including the noisiest training step T−1.
//! assert_eq!(ddim_timesteps(100, 5, TimestepSpacing::Trailing)?, vec![99, 79, 59, 39, 19]);
//! // The reference-guided sampler's grid over t = 1 … T, ending at the clean step 0.
//! assert_eq!(reference_timesteps(100, 5)?, vec![100, 80, 60, 40, 20, 0]);
//! # Ok::<(), poco_diffusion::DiffusionError>(())
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{DiffusionError, Result};

/// Spacing of a DDIM (or sub-grid DDPM) sampling grid over the training steps `0 … T−1`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimestepSpacing {
    /// `t_k = k·⌊T/S⌋` for `k = 0 … S−1`, visited from the largest: the grid of diffusers 0.11.1,
    /// which Diffusion Policy and DP3 pin (0, 6, …, 84 for S = 15 and T = 100). Its first step is
    /// not the noisiest training step whenever S does not divide T (and for S = 1 it is step 0);
    /// keep it to reproduce those baselines.
    #[default]
    Leading,
    /// `t_k = round(T − k·T/S) − 1` for `k = 0 … S−1` (ties to even, as numpy rounds): evenly
    /// spaced and always starting at the noisiest training step T−1 (diffusers' "trailing").
    Trailing,
}

fn check_steps(what: &'static str, num_train_steps: usize, steps: usize) -> Result<()> {
    if steps == 0 || steps > num_train_steps {
        return Err(DiffusionError::InvalidSampling {
            what,
            reason: format!(
                "steps = {steps} must lie in 1..={num_train_steps} (the training steps)"
            ),
        });
    }
    Ok(())
}

/// The `steps` training steps a DDIM/DDPM sampler visits, noisiest first, for a model trained
/// with `num_train_steps` steps. Each step moves to the next entry; the last one moves to the
/// clean sample (ᾱ = 1).
///
/// Fails unless `1 ≤ steps ≤ num_train_steps`.
pub fn ddim_timesteps(
    num_train_steps: usize,
    steps: usize,
    spacing: TimestepSpacing,
) -> Result<Vec<usize>> {
    check_steps("ddim_timesteps", num_train_steps, steps)?;
    Ok(match spacing {
        TimestepSpacing::Leading => {
            let ratio = num_train_steps / steps;
            (0..steps).rev().map(|k| k * ratio).collect()
        }
        TimestepSpacing::Trailing => {
            let ratio = num_train_steps as f64 / steps as f64;
            (0..steps)
                .map(|k| (num_train_steps as f64 - k as f64 * ratio).round_ties_even() as usize - 1)
                .collect()
        }
    })
}

/// The reference-guided sampler's grid (docs/methods.md §2): `steps + 1` points
/// `t_k = round(T − k·T/S)`, `k = 0 … S`, from T down to the clean step 0 (for 5 steps and
/// T = 100: 100, 80, 60, 40, 20, 0). Steps are numbered `1 … T` as in the paper's eq. 10, where
/// ᾱ_0 = β̄_0 = 0.
///
/// Fails unless `1 ≤ steps ≤ num_train_steps`.
pub fn reference_timesteps(num_train_steps: usize, steps: usize) -> Result<Vec<usize>> {
    check_steps("reference_timesteps", num_train_steps, steps)?;
    let ratio = num_train_steps as f64 / steps as f64;
    Ok((0..=steps)
        .map(|k| (num_train_steps as f64 - k as f64 * ratio).round_ties_even() as usize)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leading_grid_for_15_steps_is_diffusion_policys_0_to_84() {
        let grid = ddim_timesteps(100, 15, TimestepSpacing::Leading).unwrap();
        let expected: Vec<usize> = (0..15).rev().map(|k| 6 * k).collect();
        assert_eq!(grid, expected);
        assert_eq!(grid[0], 84);
        assert_eq!(
            ddim_timesteps(100, 10, TimestepSpacing::Leading).unwrap()[0],
            90
        );
        assert_eq!(
            ddim_timesteps(100, 1, TimestepSpacing::Leading).unwrap(),
            vec![0]
        );
        assert_eq!(
            ddim_timesteps(100, 100, TimestepSpacing::Leading).unwrap(),
            (0..100).rev().collect::<Vec<_>>()
        );
    }

    #[test]
    fn trailing_grid_includes_the_noisiest_step_and_rounds_ties_to_even() {
        let grid = ddim_timesteps(100, 8, TimestepSpacing::Trailing).unwrap();
        // 100, 87.5, 75, 62.5, 50, 37.5, 25, 12.5 → ties to even → minus one.
        assert_eq!(grid, vec![99, 87, 74, 61, 49, 37, 24, 11]);
        assert_eq!(
            ddim_timesteps(100, 1, TimestepSpacing::Trailing).unwrap(),
            vec![99]
        );
        let full = ddim_timesteps(100, 100, TimestepSpacing::Trailing).unwrap();
        assert_eq!(full, (0..100).rev().collect::<Vec<_>>());
    }

    #[test]
    fn grids_are_strictly_decreasing_for_every_step_count() {
        for steps in 1..=100 {
            for spacing in [TimestepSpacing::Leading, TimestepSpacing::Trailing] {
                let grid = ddim_timesteps(100, steps, spacing).unwrap();
                assert_eq!(grid.len(), steps);
                assert!(grid.windows(2).all(|w| w[0] > w[1]), "{spacing:?} {steps}");
                assert!(grid.iter().all(|&t| t < 100));
            }
            let grid = reference_timesteps(100, steps).unwrap();
            assert_eq!(grid.len(), steps + 1);
            assert_eq!((grid[0], grid[steps]), (100, 0));
            assert!(grid.windows(2).all(|w| w[0] > w[1]), "reference {steps}");
        }
    }

    #[test]
    fn reference_grid_for_3_steps_is_100_67_33_0() {
        assert_eq!(reference_timesteps(100, 3).unwrap(), vec![100, 67, 33, 0]);
        assert_eq!(reference_timesteps(100, 1).unwrap(), vec![100, 0]);
    }

    #[test]
    fn zero_or_too_many_steps_are_rejected() {
        assert!(ddim_timesteps(100, 0, TimestepSpacing::Leading).is_err());
        assert!(ddim_timesteps(100, 101, TimestepSpacing::Trailing).is_err());
        let err = reference_timesteps(100, 0).unwrap_err();
        assert!(err.to_string().contains("steps = 0"));
    }
}
