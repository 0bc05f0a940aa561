//! DDIM: deterministic (η = 0) or partly stochastic sampling of a DDPM-trained denoiser on a
//! sub-grid of any size (Song et al. 2021). The baselines of the paper use 15 steps.
//!
//! One step from `t` to the next grid point `p` (ᾱ_p = 1 after the last one, diffusers'
//! `set_alpha_to_one`), with Â_0 clipped to [−1, 1] and ε̂ the noise estimate (DDIM eq. 12):
//!
//! `A_p = √ᾱ_p Â_0 + √(1 − ᾱ_p − σ²) ε̂ + σ z`,
//! `σ = η √((1 − ᾱ_p)/(1 − ᾱ_t)) √(1 − ᾱ_t/ᾱ_p)` (eq. 16).

use serde::{Deserialize, Serialize};

use crate::chunk::{ChunkShape, StepOutput};
use crate::ddpm::{step_origin, with_clean_end};
use crate::ddpm_objective::{DiffusionConfig, Prediction, clean_and_noise, clip_unit};
use crate::error::{DiffusionError, Result};
use crate::generator::impl_diffusion_generator;
use crate::noise_schedule::{NoiseSchedule, add_scaled_noise};
use crate::sampler::{Scheduler, SchedulerStep};
use crate::timesteps::{TimestepSpacing, ddim_timesteps};

/// Which noise estimate ε̂ the DDIM step uses with a sample-predicting (DP3-style) denoiser.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SampleDirection {
    /// ε̂ derived from the prediction: `(A_t − √ᾱ_t Â_0)/√(1 − ᾱ_t)` (correct DDIM; later diffusers).
    #[default]
    Derived,
    /// The raw model output, as diffusers' DDIM step of the 0.11 era does for
    /// `prediction_type = "sample"` (it uses `model_output` in the "direction pointing to x_t"
    /// whatever the prediction type). Offered only to reproduce DP3 as shipped; read from the code,
    /// not verified against a DP3 run.
    RawOutput,
}

/// Configuration of the DDIM generator. Defaults: Diffusion Policy's objective, η = 0, leading
/// grid (the pinned diffusers').
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdimConfig {
    /// The training objective (shared with DDPM).
    pub objective: DiffusionConfig,
    /// η ∈ [0, 1]: 0 is deterministic DDIM, 1 has DDPM's posterior variance (default 0).
    pub eta: f64,
    /// Grid spacing (default leading).
    pub spacing: TimestepSpacing,
    /// ε̂ for sample-predicting denoisers (default derived).
    pub sample_direction: SampleDirection,
}

impl Default for DdimConfig {
    fn default() -> Self {
        Self {
            objective: DiffusionConfig::default(),
            eta: 0.0,
            spacing: TimestepSpacing::Leading,
            sample_direction: SampleDirection::Derived,
        }
    }
}

impl DdimConfig {
    /// Fails unless η is a finite number in [0, 1].
    pub fn validate(&self) -> Result<()> {
        if !(self.eta.is_finite() && (0.0..=1.0).contains(&self.eta)) {
            return Err(DiffusionError::InvalidConfig {
                what: "DdimConfig.eta",
                reason: format!("{} must lie in [0, 1]", self.eta),
            });
        }
        Ok(())
    }
}

/// The DDIM grid for `steps` steps, noisiest first.
pub fn ddim_grid(config: &DdimConfig, steps: usize) -> Result<Vec<usize>> {
    ddim_timesteps(config.objective.num_train_steps, steps, config.spacing)
}

/// One DDIM step from `t` to `prev` (`None` = the clean sample). `noise` (standard normal) is
/// used only when σ > 0 (η > 0 and not the last step); `None` gives the η = 0 path.
pub fn ddim_step(
    schedule: &NoiseSchedule,
    config: &DdimConfig,
    t: usize,
    prev: Option<usize>,
    sample: &[f32],
    model_output: &[f32],
    noise: Option<&[f32]>,
) -> Result<StepOutput> {
    let objective = &config.objective;
    let (mut clean, mut epsilon) =
        clean_and_noise(schedule, objective.prediction, t, sample, model_output)?;
    if let Some(p) = prev {
        schedule.check_step("ddim_step", p)?;
    }
    if objective.prediction == Prediction::Sample
        && config.sample_direction == SampleDirection::RawOutput
    {
        epsilon = model_output.to_vec();
    }
    if objective.clip_sample {
        clip_unit(&mut clean);
    }
    let alpha_bar = schedule.alpha_cumprod(t);
    let alpha_bar_prev = schedule.alpha_cumprod_or_one(prev);
    let variance = (1.0 - alpha_bar_prev) / (1.0 - alpha_bar) * (1.0 - alpha_bar / alpha_bar_prev);
    let sigma = config.eta * variance.max(0.0).sqrt();
    let clean_coef = alpha_bar_prev.sqrt() as f32;
    let direction_coef = (1.0 - alpha_bar_prev - sigma * sigma).max(0.0).sqrt() as f32;
    let mut next: Vec<f32> = clean
        .iter()
        .zip(&epsilon)
        .map(|(&x0, &e)| clean_coef * x0 + direction_coef * e)
        .collect();
    if sigma > 0.0
        && let Some(z) = noise
    {
        add_scaled_noise("ddim_step", &mut next, sigma as f32, z)?;
    }
    Ok(StepOutput {
        next,
        clean_estimate: clean,
    })
}

/// The DDIM generator: DDPM's objective (a DDPM-trained denoiser samples with either), DDIM
/// sampling from `A ~ N(0, I)` on a sub-grid chosen at sampling time.
#[derive(Clone, Debug)]
pub struct Ddim {
    config: DdimConfig,
    chunk: ChunkShape,
    schedule: NoiseSchedule,
}

impl Ddim {
    /// The step count the paper's DDIM baselines sample with (Sec. IV-B).
    pub const DEFAULT_STEPS: usize = 15;

    /// The generator for chunks of shape `chunk`.
    pub fn new(config: DdimConfig, chunk: ChunkShape) -> Result<Self> {
        chunk.validate()?;
        config.validate()?;
        Ok(Self {
            schedule: config.objective.schedule()?,
            config,
            chunk,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DdimConfig {
        &self.config
    }

    /// The noise schedule.
    pub fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }
}

impl_diffusion_generator!(Ddim, "ddim", |_: &Ddim| Ddim::DEFAULT_STEPS);

/// DDIM sampling from `A ~ N(0, I)` on [`ddim_grid`] with [`ddim_step`] (eq. 12), fresh noise
/// on every step but the last when η > 0. Grid points are training steps, `None` the clean
/// sample after the last one (traced as −1).
impl Scheduler for Ddim {
    type Time = Option<usize>;

    fn timesteps(&self, steps: usize) -> Result<Vec<Option<usize>>> {
        Ok(with_clean_end(ddim_grid(&self.config, steps)?))
    }

    fn trace_time(&self, time: Option<usize>) -> f32 {
        time.map_or(-1.0, |t| t as f32)
    }

    fn step_noise(&self, _from: Option<usize>, to: Option<usize>) -> bool {
        self.config.eta > 0.0 && to.is_some()
    }

    fn step(
        &self,
        from: Option<usize>,
        to: Option<usize>,
        sample: &[f32],
        model_output: &[f32],
        noise: Option<&[f32]>,
    ) -> Result<SchedulerStep> {
        let t = step_origin("ddim", from)?;
        ddim_step(
            &self.schedule,
            &self.config,
            t,
            to,
            sample,
            model_output,
            noise,
        )
        .map(SchedulerStep::from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{max_abs_diff, oracle_output, standard_normal};

    fn config(prediction: Prediction, eta: f64, spacing: TimestepSpacing) -> DdimConfig {
        DdimConfig {
            objective: DiffusionConfig {
                prediction,
                ..DiffusionConfig::default()
            },
            eta,
            spacing,
            ..DdimConfig::default()
        }
    }

    #[test]
    fn one_deterministic_step_with_the_true_noise_lands_on_the_forward_marginal() {
        // With the true ε, η = 0 maps A_t = √ᾱ_t A_0 + √(1−ᾱ_t) ε to √ᾱ_p A_0 + √(1−ᾱ_p) ε.
        let c = config(Prediction::Epsilon, 0.0, TimestepSpacing::Leading);
        let schedule = c.objective.schedule().unwrap();
        let clean = [0.3f32, -0.6, 0.9];
        let mut seed = 11;
        let eps = standard_normal(&mut seed, 3);
        let mut at_t = vec![0.0; 3];
        schedule.add_noise(&clean, &eps, 60, &mut at_t).unwrap();
        let out = ddim_step(&schedule, &c, 60, Some(40), &at_t, &eps, None).unwrap();
        let mut at_p = vec![0.0; 3];
        schedule.add_noise(&clean, &eps, 40, &mut at_p).unwrap();
        assert!(max_abs_diff(&out.next, &at_p) < 1e-6);
        assert!(max_abs_diff(&out.clean_estimate, &clean) < 1e-6);
    }

    #[test]
    fn deterministic_chain_with_true_noise_returns_a0_on_full_and_5_step_grids() {
        let clean = [0.7f32, -0.2, 0.05, -0.95, 0.5, 0.0];
        for prediction in [Prediction::Epsilon, Prediction::Sample] {
            for spacing in [TimestepSpacing::Leading, TimestepSpacing::Trailing] {
                for steps in [100usize, 5] {
                    for eta in [0.0, 1.0] {
                        let c = config(prediction, eta, spacing);
                        let schedule = c.objective.schedule().unwrap();
                        let grid = ddim_grid(&c, steps).unwrap();
                        let mut seed = 3;
                        let eps = standard_normal(&mut seed, clean.len());
                        let mut state = vec![0.0; clean.len()];
                        schedule
                            .add_noise(&clean, &eps, grid[0], &mut state)
                            .unwrap();
                        for (k, &t) in grid.iter().enumerate() {
                            let output = oracle_output(&schedule, prediction, t, &state, &clean);
                            let z = standard_normal(&mut seed, clean.len());
                            let prev = grid.get(k + 1).copied();
                            state = ddim_step(&schedule, &c, t, prev, &state, &output, Some(&z))
                                .unwrap()
                                .next;
                        }
                        assert!(
                            max_abs_diff(&state, &clean) < 1e-6,
                            "{prediction:?} {spacing:?} {steps} η={eta}: {state:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn eta_one_noise_has_the_ddpm_posterior_variance_on_the_full_grid() {
        let c = config(Prediction::Epsilon, 1.0, TimestepSpacing::Leading);
        let schedule = c.objective.schedule().unwrap();
        let sample = [0.2f32];
        let output = [0.1f32];
        let mean = ddim_step(&schedule, &c, 30, Some(29), &sample, &output, None).unwrap();
        let noisy = ddim_step(&schedule, &c, 30, Some(29), &sample, &output, Some(&[1.0])).unwrap();
        let expected = ((1.0 - schedule.alpha_cumprod(29)) / (1.0 - schedule.alpha_cumprod(30))
            * schedule.beta(30))
        .sqrt();
        assert!(((noisy.next[0] - mean.next[0]) as f64 - expected).abs() < 1e-7);
    }

    #[test]
    fn raw_output_direction_reproduces_the_old_diffusers_sample_branch() {
        let mut c = config(Prediction::Sample, 0.0, TimestepSpacing::Leading);
        c.sample_direction = SampleDirection::RawOutput;
        let schedule = c.objective.schedule().unwrap();
        let out = ddim_step(&schedule, &c, 50, Some(25), &[0.4], &[0.3], None).unwrap();
        let ap = schedule.alpha_cumprod(25);
        // prev = √ᾱ_p x̂_0 + √(1 − ᾱ_p) · model_output, with model_output = x̂_0 = 0.3.
        let expected = ap.sqrt() * 0.3 + (1.0 - ap).sqrt() * 0.3;
        assert!((out.next[0] as f64 - expected).abs() < 1e-6);
    }

    #[test]
    fn eta_outside_unit_interval_is_rejected() {
        for eta in [-0.1, 1.5, f64::NAN] {
            let c = DdimConfig {
                eta,
                ..DdimConfig::default()
            };
            let err = c.validate().unwrap_err();
            assert!(err.to_string().contains("eta"));
        }
    }
}
