//! The denoising objective DDPM and DDIM share: one training procedure, two samplers.
//!
//! Training (Ho et al. 2020, Algorithm 1): draw `t` uniformly from `0 … T−1` and `ε ~ N(0, I)`,
//! noise the clean chunk `A_0` to `A_t = √ᾱ_t A_0 + √(1 − ᾱ_t) ε`, and regress the denoiser's output
//! on `ε` ([`Prediction::Epsilon`], Diffusion Policy) or on `A_0` ([`Prediction::Sample`], DP3)
//! with a mean squared error.

use poco_tensor::{Rng, Tensor};
use serde::{Deserialize, Serialize};

use crate::denoiser::Denoiser;
use crate::error::Result;
use crate::generator::{ActionGenerator, check_training_inputs, normal_noise};
use crate::noise_schedule::{BetaSchedule, NoiseSchedule, check_same_len};

/// What the denoiser is trained to output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The noise ε that was added (Diffusion Policy's choice).
    #[default]
    Epsilon,
    /// The clean chunk A_0 itself (DP3's choice).
    Sample,
}

/// The β layout as it appears in a config file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum BetaScheduleConfig {
    /// diffusers' `squaredcos_cap_v2` (Diffusion Policy, DP3).
    #[default]
    SquaredCosCapV2,
    /// Evenly spaced β.
    Linear {
        /// β at t = 0 (Ho et al.: 1e-4).
        beta_start: f64,
        /// β at t = T−1 (Ho et al.: 0.02).
        beta_end: f64,
    },
}

impl From<BetaScheduleConfig> for BetaSchedule {
    fn from(config: BetaScheduleConfig) -> Self {
        match config {
            BetaScheduleConfig::SquaredCosCapV2 => BetaSchedule::SquaredCosCapV2,
            BetaScheduleConfig::Linear {
                beta_start,
                beta_end,
            } => BetaSchedule::Linear {
                beta_start,
                beta_end,
            },
        }
    }
}

/// The training objective shared by [`crate::Ddpm`] and [`crate::Ddim`]. Defaults are Diffusion
/// Policy's: T = 100, squared-cosine β, ε-prediction, clean estimates clipped to [−1, 1].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiffusionConfig {
    /// T, the number of training steps (default 100).
    pub num_train_steps: usize,
    /// The β schedule (default squared cosine).
    pub beta_schedule: BetaScheduleConfig,
    /// What the denoiser predicts (default ε).
    pub prediction: Prediction,
    /// Clip the clean estimate Â_0 to [−1, 1] while sampling (default true; actions are
    /// normalised to [−1, 1]).
    pub clip_sample: bool,
}

impl Default for DiffusionConfig {
    fn default() -> Self {
        Self {
            num_train_steps: 100,
            beta_schedule: BetaScheduleConfig::SquaredCosCapV2,
            prediction: Prediction::Epsilon,
            clip_sample: true,
        }
    }
}

impl DiffusionConfig {
    /// Builds the noise schedule this config describes.
    pub fn schedule(&self) -> Result<NoiseSchedule> {
        NoiseSchedule::new(self.beta_schedule.into(), self.num_train_steps)
    }
}

/// The denoiser's output at step `t` turned into the clean estimate Â_0 (unclipped) and the
/// noise estimate ε̂ that together explain `sample`:
/// `sample = √ᾱ_t Â_0 + √(1 − ᾱ_t) ε̂` (DDIM, Song et al. 2021, eq. 9).
pub(crate) fn clean_and_noise(
    schedule: &NoiseSchedule,
    prediction: Prediction,
    t: usize,
    sample: &[f32],
    model_output: &[f32],
) -> Result<(Vec<f32>, Vec<f32>)> {
    schedule.check_step("clean_and_noise", t)?;
    check_same_len("clean_and_noise", sample.len(), model_output.len())?;
    let alpha_bar = schedule.alpha_cumprod(t);
    let signal = alpha_bar.sqrt() as f32;
    let spread = (1.0 - alpha_bar).sqrt() as f32;
    Ok(match prediction {
        Prediction::Epsilon => {
            let clean = sample
                .iter()
                .zip(model_output)
                .map(|(&x, &e)| (x - spread * e) / signal)
                .collect();
            (clean, model_output.to_vec())
        }
        Prediction::Sample => {
            let noise = sample
                .iter()
                .zip(model_output)
                .map(|(&x, &x0)| (x - signal * x0) / spread)
                .collect();
            (model_output.to_vec(), noise)
        }
    })
}

/// Clips every value to [−1, 1] (diffusers' `clip_sample`).
pub(crate) fn clip_unit(values: &mut [f32]) {
    for v in values {
        *v = v.clamp(-1.0, 1.0);
    }
}

/// One training example's noised input and regression target: `A_t` for `A_0` = `clean`, noise
/// `noise` and step `t`, and the target (ε or A_0) for `prediction`.
pub fn training_pair(
    schedule: &NoiseSchedule,
    prediction: Prediction,
    clean: &[f32],
    noise: &[f32],
    t: usize,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let mut noisy = vec![0.0; clean.len()];
    schedule.add_noise(clean, noise, t, &mut noisy)?;
    let target = match prediction {
        Prediction::Epsilon => noise.to_vec(),
        Prediction::Sample => clean.to_vec(),
    };
    Ok((noisy, target))
}

/// The DDPM/DDIM training loss (Ho et al. Algorithm 1): per batch entry `t ~ U{0 … T−1}` and
/// `ε ~ N(0, I)` (drawn in that order from `rng`), `A_t = √ᾱ_t A_0 + √(1 − ᾱ_t) ε`, and the mean
/// squared error of the denoiser's output against ε or A_0.
pub(crate) fn diffusion_training_loss(
    generator: &dyn ActionGenerator,
    schedule: &NoiseSchedule,
    prediction: Prediction,
    denoiser: &dyn Denoiser,
    actions: &Tensor,
    condition: &Tensor,
    rng: &mut Rng,
) -> Result<Tensor> {
    let batch = check_training_inputs(generator, denoiser, actions, condition)?;
    let chunk = generator.chunk();
    let n = chunk.len();
    let mut noisy = vec![0.0f32; batch * n];
    let mut target = Vec::with_capacity(batch * n);
    let mut times = Vec::with_capacity(batch);
    for (b, clean) in actions.data().chunks_exact(n).enumerate() {
        let t = rng.below(schedule.num_train_steps() as u64) as usize;
        let noise = normal_noise(rng, n);
        schedule.add_noise(clean, &noise, t, &mut noisy[b * n..(b + 1) * n])?;
        target.extend_from_slice(match prediction {
            Prediction::Epsilon => &noise,
            Prediction::Sample => clean,
        });
        times.push(t as f32);
    }
    let dims = chunk.dims(batch);
    let output = denoiser.forward(&Tensor::from_vec(noisy, &dims)?, &times, condition)?;
    Ok(output.mse_loss(&Tensor::from_vec(target, &dims)?)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_and_noise_invert_the_forward_process_for_both_predictions() {
        let schedule = DiffusionConfig::default().schedule().unwrap();
        let clean = [0.4f32, -0.9, 0.1];
        let noise = [1.3f32, 0.2, -0.7];
        for t in [0usize, 37, 99] {
            for prediction in [Prediction::Epsilon, Prediction::Sample] {
                let (noisy, target) =
                    training_pair(&schedule, prediction, &clean, &noise, t).unwrap();
                let (c, n) = clean_and_noise(&schedule, prediction, t, &noisy, &target).unwrap();
                // Dividing by √ᾱ_t (ε-prediction) or √(1 − ᾱ_t) (sample prediction) amplifies
                // the f32 rounding of A_t (a few ulp of values ≤ 2) by that factor.
                let a = schedule.alpha_cumprod(t);
                let amplification = 1.0 + 1.0 / a.sqrt() + 1.0 / (1.0 - a).sqrt();
                let tol = (8.0 * f32::EPSILON as f64 * amplification) as f32;
                for i in 0..3 {
                    assert!((c[i] - clean[i]).abs() <= tol, "{prediction:?} t={t} clean");
                    assert!((n[i] - noise[i]).abs() <= tol, "{prediction:?} t={t} noise");
                }
            }
        }
    }

    #[test]
    fn diffusion_config_parses_from_toml_with_defaults_and_rejects_unknown_fields() {
        let config: DiffusionConfig =
            toml::from_str("prediction = \"sample\"\nbeta_schedule = { kind = \"linear\", beta_start = 1e-4, beta_end = 0.02 }").unwrap();
        assert_eq!(config.prediction, Prediction::Sample);
        assert_eq!(config.num_train_steps, 100);
        assert!(matches!(
            config.beta_schedule,
            BetaScheduleConfig::Linear { .. }
        ));
        let err = toml::from_str::<DiffusionConfig>("num_train_step = 10").unwrap_err();
        assert!(err.to_string().contains("num_train_step"));
    }
}
