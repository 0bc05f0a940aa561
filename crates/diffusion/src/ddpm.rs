//! DDPM: ancestral sampling with the posterior variance (Ho et al. 2020), as Diffusion Policy
//! samples with all T = 100 steps.
//!
//! One reverse step from `t` to the previous grid point `p` (`p = t − 1` on the full grid; the
//! clean sample, ᾱ_p = 1, after step 0) draws from the Gaussian posterior
//! `q(A_p | A_t, Â_0)` with the effective per-interval `β = 1 − ᾱ_t/ᾱ_p`:
//!
//! `μ = √ᾱ_p β/(1 − ᾱ_t) · Â_0 + √(ᾱ_t/ᾱ_p) (1 − ᾱ_p)/(1 − ᾱ_t) · A_t`,
//! `σ² = (1 − ᾱ_p)/(1 − ᾱ_t) · β` (diffusers' `fixed_small`), and no noise on the last step.
//!
//! On the full grid this is DDPM's Algorithm 2 exactly; on a sub-grid (diffusers 0.11.1 skips
//! steps the same way) it is the posterior of the sub-sampled chain.

use serde::{Deserialize, Serialize};

use crate::chunk::{ChunkShape, StepOutput};
use crate::ddpm_objective::{DiffusionConfig, clean_and_noise, clip_unit};
use crate::error::{DiffusionError, Result};
use crate::generator::impl_diffusion_generator;
use crate::noise_schedule::{NoiseSchedule, add_scaled_noise};
use crate::sampler::{Scheduler, SchedulerStep};
use crate::timesteps::{TimestepSpacing, ddim_timesteps};

/// Configuration of the DDPM generator. Defaults: Diffusion Policy's objective; a sub-grid, if
/// fewer than T steps are asked for, spaced as diffusers 0.11.1 spaces it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdpmConfig {
    /// The training objective (schedule, prediction, clipping).
    pub objective: DiffusionConfig,
    /// Grid spacing when sampling with fewer than T steps (default leading).
    pub spacing: TimestepSpacing,
}

/// One DDPM reverse step from `t` to `prev` (`None` = the clean sample) given the denoiser's
/// output at `t`. `noise` (standard normal, same length) is scaled by the posterior standard
/// deviation; `None` returns the posterior mean. The last step (`prev = None`) adds no noise.
pub fn ddpm_step(
    schedule: &NoiseSchedule,
    objective: &DiffusionConfig,
    t: usize,
    prev: Option<usize>,
    sample: &[f32],
    model_output: &[f32],
    noise: Option<&[f32]>,
) -> Result<StepOutput> {
    let (mut clean, _) = clean_and_noise(schedule, objective.prediction, t, sample, model_output)?;
    if let Some(p) = prev {
        schedule.check_step("ddpm_step", p)?;
    }
    if objective.clip_sample {
        clip_unit(&mut clean);
    }
    let alpha_bar = schedule.alpha_cumprod(t);
    let alpha_bar_prev = schedule.alpha_cumprod_or_one(prev);
    let beta = 1.0 - alpha_bar / alpha_bar_prev;
    let clean_coef = (alpha_bar_prev.sqrt() * beta / (1.0 - alpha_bar)) as f32;
    let sample_coef =
        ((alpha_bar / alpha_bar_prev).sqrt() * (1.0 - alpha_bar_prev) / (1.0 - alpha_bar)) as f32;
    let mut next: Vec<f32> = clean
        .iter()
        .zip(sample)
        .map(|(&x0, &x)| clean_coef * x0 + sample_coef * x)
        .collect();
    if let (Some(_), Some(z)) = (prev, noise) {
        let variance = ((1.0 - alpha_bar_prev) / (1.0 - alpha_bar) * beta).max(1e-20);
        add_scaled_noise("ddpm_step", &mut next, variance.sqrt() as f32, z)?;
    }
    Ok(StepOutput {
        next,
        clean_estimate: clean,
    })
}

/// The grid DDPM visits with `steps` steps (`steps = T` is the full chain `T−1, …, 0`).
pub fn ddpm_timesteps(config: &DdpmConfig, steps: usize) -> Result<Vec<usize>> {
    ddim_timesteps(config.objective.num_train_steps, steps, config.spacing)
}

/// The DDPM generator: [`DiffusionConfig`]'s objective, ancestral sampling from `A ~ N(0, I)`
/// with the posterior variance over the grid (all T steps by default).
#[derive(Clone, Debug)]
pub struct Ddpm {
    config: DdpmConfig,
    chunk: ChunkShape,
    schedule: NoiseSchedule,
}

impl Ddpm {
    /// The generator for chunks of shape `chunk`.
    pub fn new(config: DdpmConfig, chunk: ChunkShape) -> Result<Self> {
        chunk.validate()?;
        Ok(Self {
            schedule: config.objective.schedule()?,
            config,
            chunk,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DdpmConfig {
        &self.config
    }

    /// The noise schedule.
    pub fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }
}

impl_diffusion_generator!(Ddpm, "ddpm", |ddpm: &Ddpm| {
    ddpm.config.objective.num_train_steps
});

/// Ancestral sampling from `A ~ N(0, I)` on [`ddpm_timesteps`] with [`ddpm_step`], fresh noise
/// on every step but the last. Grid points are training steps, `None` the clean sample after
/// step 0 (traced as −1).
impl Scheduler for Ddpm {
    type Time = Option<usize>;

    fn timesteps(&self, steps: usize) -> Result<Vec<Option<usize>>> {
        Ok(with_clean_end(ddpm_timesteps(&self.config, steps)?))
    }

    fn trace_time(&self, time: Option<usize>) -> f32 {
        time.map_or(-1.0, |t| t as f32)
    }

    fn step_noise(&self, _from: Option<usize>, to: Option<usize>) -> bool {
        to.is_some()
    }

    fn step(
        &self,
        from: Option<usize>,
        to: Option<usize>,
        sample: &[f32],
        model_output: &[f32],
        noise: Option<&[f32]>,
    ) -> Result<SchedulerStep> {
        let t = step_origin("ddpm", from)?;
        ddpm_step(
            &self.schedule,
            &self.config.objective,
            t,
            to,
            sample,
            model_output,
            noise,
        )
        .map(SchedulerStep::from)
    }
}

/// A DDPM/DDIM grid of training steps followed by the clean end (`None`, ᾱ = 1).
pub(crate) fn with_clean_end(grid: Vec<usize>) -> Vec<Option<usize>> {
    grid.into_iter().map(Some).chain([None]).collect()
}

/// The training step a DDPM/DDIM step starts from (never the clean end).
pub(crate) fn step_origin(what: &'static str, from: Option<usize>) -> Result<usize> {
    from.ok_or_else(|| DiffusionError::InvalidSampling {
        what,
        reason: "no step starts from the clean sample".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddpm_objective::{Prediction, training_pair};
    use crate::test_support::{max_abs_diff, oracle_output, standard_normal};

    #[test]
    fn posterior_mean_matches_the_closed_form_on_the_full_grid() {
        let objective = DiffusionConfig::default();
        let schedule = objective.schedule().unwrap();
        let clean = [0.5f32, -0.3];
        let noise = [0.8f32, 1.1];
        let t = 40;
        let (noisy, eps) =
            training_pair(&schedule, Prediction::Epsilon, &clean, &noise, t).unwrap();
        let out = ddpm_step(&schedule, &objective, t, Some(t - 1), &noisy, &eps, None).unwrap();
        // Ho et al. eq. 7: μ̃ = √ᾱ_{t−1} β_t/(1−ᾱ_t) x_0 + √α_t (1−ᾱ_{t−1})/(1−ᾱ_t) x_t.
        let (a, ap, b) = (
            schedule.alpha_cumprod(t),
            schedule.alpha_cumprod(t - 1),
            schedule.beta(t),
        );
        for i in 0..2 {
            let mu = ap.sqrt() * b / (1.0 - a) * clean[i] as f64
                + (1.0 - b).sqrt() * (1.0 - ap) / (1.0 - a) * noisy[i] as f64;
            assert!(
                (out.next[i] as f64 - mu).abs() < 1e-5,
                "{} vs {mu}",
                out.next[i]
            );
        }
        assert!(max_abs_diff(&out.clean_estimate, &clean) < 1e-5);
    }

    #[test]
    fn posterior_noise_has_the_fixed_small_variance() {
        let objective = DiffusionConfig::default();
        let schedule = objective.schedule().unwrap();
        let sample = [0.1f32];
        let output = [0.2f32];
        let mean = ddpm_step(&schedule, &objective, 10, Some(9), &sample, &output, None).unwrap();
        let noisy = ddpm_step(
            &schedule,
            &objective,
            10,
            Some(9),
            &sample,
            &output,
            Some(&[1.0]),
        )
        .unwrap();
        let expected = ((1.0 - schedule.alpha_cumprod(9)) / (1.0 - schedule.alpha_cumprod(10))
            * schedule.beta(10))
        .sqrt();
        assert!(((noisy.next[0] - mean.next[0]) as f64 - expected).abs() < 1e-6);
        // The last step never adds noise.
        let last = ddpm_step(
            &schedule,
            &objective,
            0,
            None,
            &sample,
            &output,
            Some(&[1.0]),
        )
        .unwrap();
        let last_mean = ddpm_step(&schedule, &objective, 0, None, &sample, &output, None).unwrap();
        assert_eq!(last.next, last_mean.next);
    }

    #[test]
    fn full_chain_with_the_true_noise_returns_a0_for_both_predictions() {
        // With an oracle that knows A_0, every step's clean estimate is A_0 and the last step
        // (t = 0 → clean) lands on it exactly, whatever noise the earlier steps added.
        let clean = [0.7f32, -0.2, 0.05, -0.95];
        for prediction in [Prediction::Epsilon, Prediction::Sample] {
            for steps in [100usize, 5] {
                let config = DdpmConfig {
                    objective: DiffusionConfig {
                        prediction,
                        ..DiffusionConfig::default()
                    },
                    ..DdpmConfig::default()
                };
                let schedule = config.objective.schedule().unwrap();
                let grid = ddpm_timesteps(&config, steps).unwrap();
                let mut seed = 7u64;
                let mut state = standard_normal(&mut seed, clean.len());
                let mut noisy = vec![0.0; clean.len()];
                schedule
                    .add_noise(&clean, &state, grid[0], &mut noisy)
                    .unwrap();
                state = noisy;
                for (k, &t) in grid.iter().enumerate() {
                    let prev = grid.get(k + 1).copied();
                    let output = oracle_output(&schedule, prediction, t, &state, &clean);
                    let z = standard_normal(&mut seed, clean.len());
                    let out = ddpm_step(
                        &schedule,
                        &config.objective,
                        t,
                        prev,
                        &state,
                        &output,
                        Some(&z),
                    )
                    .unwrap();
                    // √ᾱ_t is as small as 5e-4 at t = 99: the ε-oracle's A_0 loses ~3 digits.
                    let tol = 4.0 * f32::EPSILON / schedule.alpha_cumprod(t).sqrt() as f32 + 1e-6;
                    assert!(
                        max_abs_diff(&out.clean_estimate, &clean) <= tol,
                        "{prediction:?} {steps} t={t}"
                    );
                    state = out.next;
                }
                assert!(
                    max_abs_diff(&state, &clean) < 1e-6,
                    "{prediction:?} {steps}: {state:?}"
                );
            }
        }
    }

    #[test]
    fn out_of_range_steps_and_mismatched_buffers_are_errors() {
        let objective = DiffusionConfig::default();
        let schedule = objective.schedule().unwrap();
        assert!(ddpm_step(&schedule, &objective, 100, None, &[0.0], &[0.0], None).is_err());
        assert!(ddpm_step(&schedule, &objective, 5, Some(100), &[0.0], &[0.0], None).is_err());
        assert!(ddpm_step(&schedule, &objective, 5, None, &[0.0, 1.0], &[0.0], None).is_err());
        assert!(ddpm_step(&schedule, &objective, 5, Some(4), &[0.0], &[0.0], Some(&[])).is_err());
    }
}
