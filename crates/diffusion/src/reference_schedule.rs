//! The two coefficient schedules of reference-guided diffusion (PoCoDP3 paper, eqs. 9–10;
//! RDDM): α_t scales the reference shift `A_ref` added at step t, β_t² the noise variance.
//!
//! Steps are numbered `t = 1 … T` as in eq. 10, with the cumulative values
//! `ᾱ_t = Σ_{i ≤ t} α_i` and `β̄_t = √(Σ_{i ≤ t} β_i²)`, and `ᾱ_0 = β̄_0 = 0` (the clean action).
//! Each schedule is normalised so that `ᾱ_T = 1` — required, since sampling starts from pure
//! noise, `A_T = (ᾱ_T − 1)A_ref + β̄_T ε = β̄_T ε` — and `β̄_T² = noise_scale` (1 by default, a
//! scale choice).
//!
//! ```
//! use poco_diffusion::{ReferenceSchedule, ReferenceScheduleConfig};
//! let s = ReferenceSchedule::new(&ReferenceScheduleConfig::default(), 100)?;
//! assert_eq!((s.alpha_bar(100), s.beta_bar(100)), (1.0, 1.0));
//! assert_eq!((s.alpha_bar(0), s.beta_bar(0)), (0.0, 0.0));
//! # Ok::<(), poco_diffusion::DiffusionError>(())
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{DiffusionError, Result};
use crate::noise_schedule::check_same_len;

/// How one coefficient (α_t or β_t²) is distributed over the steps `t = 1 … T` before it is
/// normalised to sum 1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum CoefficientShape {
    /// Weight `((T + 1 − t)/T)^power`: large early (near the data), small late. With `power = 1`
    /// this is RDDM's "decreased" α: `α_t = (T + 1 − t) / (T(T+1)/2)`.
    Decreasing {
        /// The exponent (≥ 0; 0 gives a uniform schedule).
        power: f64,
    },
    /// Weight `(t/T)^power`: small early, large late. With `power = 1` this is RDDM's
    /// "increased" β²: `β_t² = t / (T(T+1)/2)`.
    Increasing {
        /// The exponent (≥ 0; 0 gives a uniform schedule).
        power: f64,
    },
    /// Weight 1 at every step (RDDM's "average").
    Uniform,
}

impl CoefficientShape {
    fn weight(self, t: usize, num_train_steps: usize) -> f64 {
        let total = num_train_steps as f64;
        match self {
            CoefficientShape::Decreasing { power } => {
                ((total + 1.0 - t as f64) / total).powf(power)
            }
            CoefficientShape::Increasing { power } => (t as f64 / total).powf(power),
            CoefficientShape::Uniform => 1.0,
        }
    }

    fn validate(self, what: &'static str) -> Result<()> {
        match self {
            CoefficientShape::Decreasing { power } | CoefficientShape::Increasing { power }
                if !(power.is_finite() && power >= 0.0) =>
            {
                Err(DiffusionError::InvalidConfig {
                    what,
                    reason: format!("power = {power} must be a finite number ≥ 0"),
                })
            }
            _ => Ok(()),
        }
    }
}

/// Configuration of a [`ReferenceSchedule`]. The default is the paper's reading (docs/methods.md §2)
/// and RDDM's default: α decreasing linearly, β² increasing linearly, β̄_T = 1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReferenceScheduleConfig {
    /// Shape of α_t (default `Decreasing { power: 1.0 }`).
    pub alpha: CoefficientShape,
    /// Shape of β_t² (default `Increasing { power: 1.0 }`).
    pub beta_squared: CoefficientShape,
    /// β̄_T², the total noise variance at the last step (default 1; RDDM's `sum_scale`).
    pub noise_scale: f64,
}

impl Default for ReferenceScheduleConfig {
    fn default() -> Self {
        Self {
            alpha: CoefficientShape::Decreasing { power: 1.0 },
            beta_squared: CoefficientShape::Increasing { power: 1.0 },
            noise_scale: 1.0,
        }
    }
}

/// The per-step and cumulative coefficients of reference-guided diffusion, indexed `0 … T`
/// (index 0 is the clean action: all zero).
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceSchedule {
    alphas: Vec<f64>,
    betas_squared: Vec<f64>,
    alpha_bars: Vec<f64>,
    beta_bars: Vec<f64>,
}

/// Per-step values `total · w_t / Σw` and their cumulative sums (index 0 = 0), both computed
/// from the raw weights so that the last cumulative value is exactly `total` and small per-step
/// values keep full relative precision.
fn normalised(weights: &[f64], total: f64) -> (Vec<f64>, Vec<f64>) {
    let sum: f64 = weights.iter().sum();
    let mut per_step = Vec::with_capacity(weights.len() + 1);
    let mut cumulative = Vec::with_capacity(weights.len() + 1);
    per_step.push(0.0);
    cumulative.push(0.0);
    let mut running = 0.0;
    for w in weights {
        running += w;
        per_step.push(w / sum * total);
        cumulative.push(running / sum * total);
    }
    (per_step, cumulative)
}

impl ReferenceSchedule {
    /// Builds the schedule for `num_train_steps` steps (T = 100 in poco's configs).
    ///
    /// Fails when T = 0, a power is negative or not finite, or `noise_scale` is not a finite
    /// positive number.
    pub fn new(config: &ReferenceScheduleConfig, num_train_steps: usize) -> Result<Self> {
        if num_train_steps == 0 {
            return Err(DiffusionError::InvalidConfig {
                what: "ReferenceSchedule.num_train_steps",
                reason: "must be at least 1".into(),
            });
        }
        config.alpha.validate("ReferenceScheduleConfig.alpha")?;
        config
            .beta_squared
            .validate("ReferenceScheduleConfig.beta_squared")?;
        if !(config.noise_scale.is_finite() && config.noise_scale > 0.0) {
            return Err(DiffusionError::InvalidConfig {
                what: "ReferenceScheduleConfig.noise_scale",
                reason: format!("{} must be a finite number > 0", config.noise_scale),
            });
        }
        let alpha_weights: Vec<f64> = (1..=num_train_steps)
            .map(|t| config.alpha.weight(t, num_train_steps))
            .collect();
        let beta_weights: Vec<f64> = (1..=num_train_steps)
            .map(|t| config.beta_squared.weight(t, num_train_steps))
            .collect();
        let (alphas, alpha_bars) = normalised(&alpha_weights, 1.0);
        let (betas_squared, beta_bars_squared) = normalised(&beta_weights, config.noise_scale);
        let beta_bars = beta_bars_squared.iter().map(|b| b.sqrt()).collect();
        Ok(Self {
            alphas,
            betas_squared,
            alpha_bars,
            beta_bars,
        })
    }

    /// T, the number of training steps.
    pub fn num_train_steps(&self) -> usize {
        self.alphas.len() - 1
    }

    /// α_t (index 0 is 0).
    pub fn alpha(&self, t: usize) -> f64 {
        self.alphas[t]
    }

    /// β_t² (index 0 is 0).
    pub fn beta_squared(&self, t: usize) -> f64 {
        self.betas_squared[t]
    }

    /// ᾱ_t = Σ_{i ≤ t} α_i, for `t = 0 … T`.
    pub fn alpha_bar(&self, t: usize) -> f64 {
        self.alpha_bars[t]
    }

    /// β̄_t = √(Σ_{i ≤ t} β_i²), for `t = 0 … T`.
    pub fn beta_bar(&self, t: usize) -> f64 {
        self.beta_bars[t]
    }

    /// Checks that `t` is a step `1 … T` (or `0 … T` when `allow_clean`).
    pub fn check_step(&self, what: &'static str, t: usize, allow_clean: bool) -> Result<()> {
        let low = usize::from(!allow_clean);
        if (low..=self.num_train_steps()).contains(&t) {
            Ok(())
        } else {
            Err(DiffusionError::InvalidSampling {
                what,
                reason: format!(
                    "step {t} is outside the schedule's steps {low}..={}",
                    self.num_train_steps()
                ),
            })
        }
    }

    /// The forward marginal, eq. 14: `A_t = (ᾱ_t − 1)·A_ref + β̄_t·ε`, written into `out`.
    pub fn add_noise(
        &self,
        reference: &[f32],
        noise: &[f32],
        t: usize,
        out: &mut [f32],
    ) -> Result<()> {
        self.check_step("ReferenceSchedule::add_noise", t, true)?;
        check_same_len("ReferenceSchedule::add_noise", reference.len(), noise.len())?;
        check_same_len("ReferenceSchedule::add_noise", reference.len(), out.len())?;
        let shift = (self.alpha_bars[t] - 1.0) as f32;
        let spread = self.beta_bars[t] as f32;
        for ((o, &r), &e) in out.iter_mut().zip(reference).zip(noise) {
            *o = shift * r + spread * e;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: usize = 100;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1.0)
    }

    #[test]
    fn linear_schedules_match_closed_forms_at_1_half_and_t() {
        let s = ReferenceSchedule::new(&ReferenceScheduleConfig::default(), T).unwrap();
        let tf = T as f64;
        // Closed forms of the linear defaults (docs/design.md §7):
        // ᾱ_t = t(2T+1−t)/(T(T+1)), β̄_t² = t(t+1)/(T(T+1)).
        for t in [1usize, T / 2, T] {
            let x = t as f64;
            assert!(close(
                s.alpha_bar(t),
                x * (2.0 * tf + 1.0 - x) / (tf * (tf + 1.0))
            ));
            assert!(close(
                s.beta_bar(t).powi(2),
                x * (x + 1.0) / (tf * (tf + 1.0))
            ));
        }
        // Hand-worked: ᾱ_1 = 2/(T+1), ᾱ_50 = 50·151/10100 = 0.747524…, β̄_50² = 2550/10100.
        assert!(close(s.alpha_bar(1), 2.0 / 101.0));
        assert!(close(s.alpha_bar(50), 7550.0 / 10100.0));
        assert!(close(s.beta_bar(50).powi(2), 2550.0 / 10100.0));
        assert!(close(s.alpha(1), 100.0 / 5050.0));
        assert!(close(s.alpha(T), 1.0 / 5050.0));
        assert!(close(s.beta_squared(T), 100.0 / 5050.0));
        assert_eq!((s.alpha_bar(T), s.beta_bar(T)), (1.0, 1.0));
        assert_eq!((s.alpha_bar(0), s.beta_bar(0)), (0.0, 0.0));
    }

    #[test]
    fn linear_alpha_decreases_beta_squared_increases_and_cumulatives_rise() {
        let s = ReferenceSchedule::new(&ReferenceScheduleConfig::default(), T).unwrap();
        for t in 1..T {
            assert!(s.alpha(t + 1) < s.alpha(t));
            assert!(s.beta_squared(t + 1) > s.beta_squared(t));
        }
        for t in 0..T {
            assert!(s.alpha_bar(t + 1) > s.alpha_bar(t));
            assert!(s.beta_bar(t + 1) > s.beta_bar(t));
        }
        let alpha_sum: f64 = (1..=T).map(|t| s.alpha(t)).sum();
        let beta_sum: f64 = (1..=T).map(|t| s.beta_squared(t)).sum();
        assert!(close(alpha_sum, 1.0) && close(beta_sum, 1.0));
    }

    #[test]
    fn power_law_and_uniform_schedules_match_closed_forms() {
        let config = ReferenceScheduleConfig {
            alpha: CoefficientShape::Uniform,
            beta_squared: CoefficientShape::Increasing { power: 2.0 },
            noise_scale: 1.0,
        };
        let s = ReferenceSchedule::new(&config, T).unwrap();
        let tf = T as f64;
        for t in [1usize, T / 2, T] {
            let x = t as f64;
            assert!(close(s.alpha_bar(t), x / tf));
            // Σ i² = t(t+1)(2t+1)/6.
            let expected = x * (x + 1.0) * (2.0 * x + 1.0) / (tf * (tf + 1.0) * (2.0 * tf + 1.0));
            assert!(close(s.beta_bar(t).powi(2), expected));
        }
        let decreasing = ReferenceScheduleConfig {
            alpha: CoefficientShape::Decreasing { power: 2.0 },
            ..ReferenceScheduleConfig::default()
        };
        let s = ReferenceSchedule::new(&decreasing, T).unwrap();
        // α_t ∝ (T+1−t)²: α_1/α_T = T².
        assert!(close(s.alpha(1) / s.alpha(T), tf * tf));
        assert_eq!(s.alpha_bar(T), 1.0);
    }

    #[test]
    fn noise_scale_sets_the_final_beta_bar() {
        let config = ReferenceScheduleConfig {
            noise_scale: 0.25,
            ..ReferenceScheduleConfig::default()
        };
        let s = ReferenceSchedule::new(&config, T).unwrap();
        assert!(close(s.beta_bar(T), 0.5));
        assert_eq!(s.alpha_bar(T), 1.0);
    }

    #[test]
    fn invalid_reference_configs_name_the_field() {
        let bad_power = ReferenceScheduleConfig {
            beta_squared: CoefficientShape::Increasing { power: -1.0 },
            ..ReferenceScheduleConfig::default()
        };
        let err = ReferenceSchedule::new(&bad_power, T).unwrap_err();
        assert!(err.to_string().contains("beta_squared"));
        let bad_scale = ReferenceScheduleConfig {
            noise_scale: f64::INFINITY,
            ..ReferenceScheduleConfig::default()
        };
        let err = ReferenceSchedule::new(&bad_scale, T).unwrap_err();
        assert!(err.to_string().contains("noise_scale"));
        assert!(ReferenceSchedule::new(&ReferenceScheduleConfig::default(), 0).is_err());
    }

    #[test]
    fn forward_marginal_at_t_is_pure_noise_and_at_0_is_the_action() {
        let s = ReferenceSchedule::new(&ReferenceScheduleConfig::default(), T).unwrap();
        let action = [0.3f32, -0.7];
        let reference = action.map(|a| -a);
        let noise = [0.9f32, -1.1];
        let mut out = [0.0f32; 2];
        s.add_noise(&reference, &noise, T, &mut out).unwrap();
        assert_eq!(out, noise);
        s.add_noise(&reference, &noise, 0, &mut out).unwrap();
        assert_eq!(out, action);
        assert!(s.add_noise(&reference, &noise, T + 1, &mut out).is_err());
    }
}
