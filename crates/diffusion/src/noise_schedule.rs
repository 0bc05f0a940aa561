//! DDPM noise schedules: the per-step variances β_t and the cumulative products ᾱ_t.
//!
//! Indices follow diffusers (the library Diffusion Policy and DP3 pin, 0.11.1): training steps are
//! `t = 0 … T−1`, and `alphas_cumprod[t] = ∏_{i ≤ t} (1 − β_i)` already includes step `t`, so the
//! noised sample at step `t` is `x_t = √ᾱ_t · x_0 + √(1 − ᾱ_t) · ε` (DDPM, Ho et al. 2020, eq. 4).
//!
//! ```
//! use poco_diffusion::{BetaSchedule, NoiseSchedule};
//! let schedule = NoiseSchedule::new(BetaSchedule::SquaredCosCapV2, 100)?;
//! assert_eq!(schedule.num_train_steps(), 100);
//! // Noise grows with t: ᾱ falls from almost 1 to almost 0.
//! assert!(schedule.alpha_cumprod(0) > 0.999 && schedule.alpha_cumprod(99) < 1e-4);
//! # Ok::<(), poco_diffusion::DiffusionError>(())
//! ```

use crate::error::{DiffusionError, Result};

/// The largest β the squared-cosine schedule allows (diffusers' `max_beta`); without the cap the
/// last step would have β = 1 and destroy the signal completely.
pub const SQUAREDCOS_MAX_BETA: f64 = 0.999;

/// How the per-step variances β_t are laid out over the training steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BetaSchedule {
    /// Nichol & Dhariwal's cosine schedule as diffusers names it (`squaredcos_cap_v2`):
    /// `f(τ) = cos²((τ + 0.008)/1.008 · π/2)`, `β_t = min(1 − f((t+1)/T)/f(t/T), 0.999)`.
    /// Diffusion Policy and DP3 use it.
    SquaredCosCapV2,
    /// β_t evenly spaced from `beta_start` (t = 0) to `beta_end` (t = T−1), as in Ho et al.
    /// (1e-4 to 0.02 there).
    Linear {
        /// β at the first training step.
        beta_start: f64,
        /// β at the last training step.
        beta_end: f64,
    },
}

/// The cosine schedule's signal level `f(τ)` at normalised time `τ ∈ [0, 1]`.
fn squared_cosine_alpha_bar(tau: f64) -> f64 {
    let angle = (tau + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2;
    angle.cos().powi(2)
}

/// β_t, α_t = 1 − β_t and ᾱ_t for `T` training steps, kept in f64 so that long products and
/// small differences (1 − ᾱ near t = 0) stay accurate; samples themselves are f32.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseSchedule {
    kind: BetaSchedule,
    betas: Vec<f64>,
    alphas_cumprod: Vec<f64>,
}

impl NoiseSchedule {
    /// Builds the schedule for `num_train_steps` training steps (T; Diffusion Policy uses 100).
    ///
    /// Fails when T = 0, or for a linear schedule whose β are not finite values in (0, 1).
    pub fn new(kind: BetaSchedule, num_train_steps: usize) -> Result<Self> {
        if num_train_steps == 0 {
            return Err(DiffusionError::InvalidConfig {
                what: "NoiseSchedule.num_train_steps",
                reason: "must be at least 1".into(),
            });
        }
        let t_total = num_train_steps as f64;
        let betas: Vec<f64> = match kind {
            BetaSchedule::SquaredCosCapV2 => (0..num_train_steps)
                .map(|i| {
                    let f1 = squared_cosine_alpha_bar(i as f64 / t_total);
                    let f2 = squared_cosine_alpha_bar((i + 1) as f64 / t_total);
                    (1.0 - f2 / f1).min(SQUAREDCOS_MAX_BETA)
                })
                .collect(),
            BetaSchedule::Linear {
                beta_start,
                beta_end,
            } => {
                for (name, beta) in [("beta_start", beta_start), ("beta_end", beta_end)] {
                    if !(beta.is_finite() && beta > 0.0 && beta < 1.0) {
                        return Err(DiffusionError::InvalidConfig {
                            what: "BetaSchedule::Linear",
                            reason: format!("{name} = {beta} must lie in (0, 1)"),
                        });
                    }
                }
                if num_train_steps == 1 {
                    vec![beta_start]
                } else {
                    (0..num_train_steps)
                        .map(|i| {
                            beta_start
                                + (beta_end - beta_start) * i as f64 / (num_train_steps - 1) as f64
                        })
                        .collect()
                }
            }
        };
        let mut alphas_cumprod = Vec::with_capacity(num_train_steps);
        let mut product = 1.0;
        for beta in &betas {
            product *= 1.0 - beta;
            alphas_cumprod.push(product);
        }
        Ok(Self {
            kind,
            betas,
            alphas_cumprod,
        })
    }

    /// The β layout this schedule was built from.
    pub fn kind(&self) -> BetaSchedule {
        self.kind
    }

    /// T, the number of training steps.
    pub fn num_train_steps(&self) -> usize {
        self.betas.len()
    }

    /// All β_t, `t = 0 … T−1`.
    pub fn betas(&self) -> &[f64] {
        &self.betas
    }

    /// All ᾱ_t, `t = 0 … T−1`.
    pub fn alphas_cumprod(&self) -> &[f64] {
        &self.alphas_cumprod
    }

    /// β_t. Panics if `t ≥ T` (callers index with grids built from this schedule).
    pub fn beta(&self, t: usize) -> f64 {
        self.betas[t]
    }

    /// ᾱ_t for `t ∈ 0 … T−1`; `alpha_cumprod_or_one(None)` is the "before the first step" value 1
    /// that diffusers' `set_alpha_to_one` uses for the final DDIM step.
    pub fn alpha_cumprod(&self, t: usize) -> f64 {
        self.alphas_cumprod[t]
    }

    /// ᾱ at an optional step: `None` (before step 0, the clean sample) gives 1.
    pub fn alpha_cumprod_or_one(&self, t: Option<usize>) -> f64 {
        t.map_or(1.0, |t| self.alphas_cumprod[t])
    }

    /// Checks that `t` is a training step of this schedule.
    pub fn check_step(&self, what: &'static str, t: usize) -> Result<()> {
        if t < self.num_train_steps() {
            Ok(())
        } else {
            Err(DiffusionError::InvalidSampling {
                what,
                reason: format!(
                    "step {t} is outside the schedule's steps 0..{}",
                    self.num_train_steps()
                ),
            })
        }
    }

    /// The forward process at step `t` (DDPM eq. 4): `out = √ᾱ_t · clean + √(1 − ᾱ_t) · noise`.
    pub fn add_noise(&self, clean: &[f32], noise: &[f32], t: usize, out: &mut [f32]) -> Result<()> {
        self.check_step("NoiseSchedule::add_noise", t)?;
        check_same_len("NoiseSchedule::add_noise", clean.len(), noise.len())?;
        check_same_len("NoiseSchedule::add_noise", clean.len(), out.len())?;
        let signal = self.alphas_cumprod[t].sqrt() as f32;
        let spread = (1.0 - self.alphas_cumprod[t]).sqrt() as f32;
        for ((o, &x), &e) in out.iter_mut().zip(clean).zip(noise) {
            *o = signal * x + spread * e;
        }
        Ok(())
    }
}

/// Fails unless two buffers that must pair element by element have the same length.
pub(crate) fn check_same_len(op: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(DiffusionError::Shape {
            op,
            expected: format!("{expected} values"),
            got: format!("{got} values"),
        })
    }
}

/// Adds `scale · z` to every entry of `state`: the `σ z` term of a stochastic reverse step
/// (DDPM's posterior noise, DDIM's eq. 12, the reference-guided step's η variant). Fails unless
/// `noise` holds one standard normal per entry.
pub(crate) fn add_scaled_noise(
    op: &'static str,
    state: &mut [f32],
    scale: f32,
    noise: &[f32],
) -> Result<()> {
    check_same_len(op, state.len(), noise.len())?;
    for (n, &z) in state.iter_mut().zip(noise) {
        *n += scale * z;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cosine(tau: f64) -> f64 {
        ((tau + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
            .cos()
            .powi(2)
    }

    #[test]
    fn squaredcos_alphas_cumprod_match_closed_form_at_first_middle_and_last_step() {
        let s = NoiseSchedule::new(BetaSchedule::SquaredCosCapV2, 100).unwrap();
        // Uncapped steps telescope: ᾱ_t = f((t+1)/T) / f(0).
        for t in [0usize, 1, 49, 50, 97, 98] {
            let expected = cosine((t + 1) as f64 / 100.0) / cosine(0.0);
            assert!(
                (s.alpha_cumprod(t) - expected).abs() < 1e-12,
                "t = {t}: {} vs {expected}",
                s.alpha_cumprod(t)
            );
        }
        // Hand-worked: β_0 = 1 − cos²(0.018/1.008·π/2)/cos²(0.008/1.008·π/2).
        let beta0 = 1.0 - cosine(0.01) / cosine(0.0);
        assert!((s.beta(0) - beta0).abs() < 1e-15);
        // Independently evaluated in Python: 6.312816e-4.
        assert!(
            (s.beta(0) - 6.312816e-4).abs() < 1e-9,
            "β_0 = {}",
            s.beta(0)
        );
        // The last step would be β = 1 (f(1) = 0): capped at 0.999.
        assert_eq!(s.beta(99), SQUAREDCOS_MAX_BETA);
        let expected_last = s.alpha_cumprod(98) * (1.0 - SQUAREDCOS_MAX_BETA);
        assert!((s.alpha_cumprod(99) - expected_last).abs() < 1e-18);
    }

    #[test]
    fn squaredcos_betas_increase_and_alphas_cumprod_decrease() {
        let s = NoiseSchedule::new(BetaSchedule::SquaredCosCapV2, 100).unwrap();
        assert!(s.betas().windows(2).all(|w| w[1] > w[0]));
        assert!(s.alphas_cumprod().windows(2).all(|w| w[1] < w[0]));
        assert!(
            s.betas()
                .iter()
                .all(|&b| b > 0.0 && b <= SQUAREDCOS_MAX_BETA)
        );
    }

    #[test]
    fn linear_betas_match_closed_form_at_first_middle_and_last_step() {
        let kind = BetaSchedule::Linear {
            beta_start: 1e-4,
            beta_end: 0.02,
        };
        let s = NoiseSchedule::new(kind, 100).unwrap();
        assert!((s.beta(0) - 1e-4).abs() < 1e-15);
        assert!((s.beta(99) - 0.02).abs() < 1e-15);
        let mid = 1e-4 + (0.02 - 1e-4) * 50.0 / 99.0;
        assert!((s.beta(50) - mid).abs() < 1e-15);
        // ᾱ_1 = (1 − β_0)(1 − β_1), hand-worked.
        let b1 = 1e-4 + (0.02 - 1e-4) / 99.0;
        assert!((s.alpha_cumprod(1) - (1.0 - 1e-4) * (1.0 - b1)).abs() < 1e-15);
        assert!(s.betas().windows(2).all(|w| w[1] > w[0]));
        assert!(s.alphas_cumprod().windows(2).all(|w| w[1] < w[0]));
    }

    #[test]
    fn invalid_schedules_are_rejected_with_the_field_named() {
        let err = NoiseSchedule::new(BetaSchedule::SquaredCosCapV2, 0).unwrap_err();
        assert!(err.to_string().contains("num_train_steps"));
        let bad = BetaSchedule::Linear {
            beta_start: f64::NAN,
            beta_end: 0.02,
        };
        let err = NoiseSchedule::new(bad, 10).unwrap_err();
        assert!(err.to_string().contains("beta_start"));
        let bad = BetaSchedule::Linear {
            beta_start: 1e-4,
            beta_end: 1.0,
        };
        assert!(NoiseSchedule::new(bad, 10).is_err());
    }

    #[test]
    fn add_noise_is_the_closed_form_marginal() {
        let s = NoiseSchedule::new(BetaSchedule::SquaredCosCapV2, 100).unwrap();
        let clean = [0.5f32, -0.25];
        let noise = [1.0f32, 2.0];
        let mut out = [0.0f32; 2];
        s.add_noise(&clean, &noise, 50, &mut out).unwrap();
        let a = s.alpha_cumprod(50);
        for i in 0..2 {
            let expected = a.sqrt() * clean[i] as f64 + (1.0 - a).sqrt() * noise[i] as f64;
            assert!((out[i] as f64 - expected).abs() < 1e-6);
        }
        assert!(s.add_noise(&clean, &noise, 100, &mut out).is_err());
        assert!(s.add_noise(&clean, &noise[..1], 5, &mut out).is_err());
    }
}
