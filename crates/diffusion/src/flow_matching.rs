//! Flow matching on the straight path between noise and data (Lipman et al. 2023 with
//! σ_min = 0; rectified flow), the paper's "PoCoDP3 (FM)" variant.
//!
//! Time `τ ∈ [0, 1]` runs from noise to data: `A_τ = (1 − τ) ε + τ A_0`, whose velocity is the
//! constant `v = A_0 − ε`. The denoiser learns `v̂(A_τ, τ)` by mean squared error with τ drawn
//! uniformly; sampling integrates `dA/dτ = v̂` with Euler steps on the even grid `τ_k = k/S`:
//! `A_{τ+h} = A_τ + h v̂`. The denoiser sees the time as `τ · time_scale` so that the sinusoidal
//! step embedding gets the same range as the discrete-step generators' `0 … T`.

use poco_tensor::{Rng, Tensor};
use serde::{Deserialize, Serialize};

use crate::chunk::{ChunkShape, StepOutput};
use crate::denoiser::Denoiser;
use crate::error::{DiffusionError, Result};
use crate::generator::{ActionGenerator, check_training_inputs, normal_noise};
use crate::noise_schedule::check_same_len;
use crate::sampler::{Sampler, Scheduler, SchedulerStep};

/// Configuration of the flow-matching generator.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlowMatchingConfig {
    /// The factor between τ ∈ [0, 1] and the time the denoiser sees (default 100, the other
    /// generators' T).
    pub time_scale: f32,
}

impl Default for FlowMatchingConfig {
    fn default() -> Self {
        Self { time_scale: 100.0 }
    }
}

impl FlowMatchingConfig {
    /// Fails unless `time_scale` is a finite number > 0.
    pub fn validate(&self) -> Result<()> {
        if !(self.time_scale.is_finite() && self.time_scale > 0.0) {
            return Err(DiffusionError::InvalidConfig {
                what: "FlowMatchingConfig.time_scale",
                reason: format!("{} must be a finite number > 0", self.time_scale),
            });
        }
        Ok(())
    }
}

/// The Euler grid `τ_k = k/steps`, `k = 0 … steps`, from noise (0) to data (1).
pub fn flow_times(steps: usize) -> Result<Vec<f32>> {
    if steps == 0 {
        return Err(DiffusionError::InvalidSampling {
            what: "flow_times",
            reason: "steps must be at least 1".into(),
        });
    }
    Ok((0..=steps)
        .map(|k| (k as f64 / steps as f64) as f32)
        .collect())
}

/// A point on the straight path, `A_τ = (1 − τ) ε + τ A_0`, and the velocity target `A_0 − ε`.
pub fn flow_training_pair(clean: &[f32], noise: &[f32], tau: f32) -> Result<(Vec<f32>, Vec<f32>)> {
    check_same_len("flow_training_pair", clean.len(), noise.len())?;
    let point = clean
        .iter()
        .zip(noise)
        .map(|(&x, &e)| (1.0 - tau) * e + tau * x)
        .collect();
    let velocity = clean.iter().zip(noise).map(|(&x, &e)| x - e).collect();
    Ok((point, velocity))
}

/// One Euler step from `tau` to `tau_next` with the predicted velocity; the clean estimate is
/// where the current velocity would arrive at τ = 1, `A_τ + (1 − τ) v̂`.
pub fn euler_step(tau: f32, tau_next: f32, sample: &[f32], velocity: &[f32]) -> Result<StepOutput> {
    check_same_len("euler_step", sample.len(), velocity.len())?;
    if !(0.0..=1.0).contains(&tau) || !(tau..=1.0).contains(&tau_next) {
        return Err(DiffusionError::InvalidSampling {
            what: "euler_step",
            reason: format!("need 0 ≤ τ = {tau} ≤ τ_next = {tau_next} ≤ 1"),
        });
    }
    let h = tau_next - tau;
    let remaining = 1.0 - tau;
    let next = sample
        .iter()
        .zip(velocity)
        .map(|(&a, &v)| a + h * v)
        .collect();
    let clean_estimate = sample
        .iter()
        .zip(velocity)
        .map(|(&a, &v)| a + remaining * v)
        .collect();
    Ok(StepOutput {
        next,
        clean_estimate,
    })
}

/// The flow-matching generator: velocity regression on the straight path, Euler sampling
/// from `A_0 ~ N(0, I)` at τ = 0 to τ = 1.
#[derive(Clone, Debug)]
pub struct FlowMatching {
    config: FlowMatchingConfig,
    chunk: ChunkShape,
}

impl FlowMatching {
    /// The step count of the paper's flow-matching variant (Sec. IV-B).
    pub const DEFAULT_STEPS: usize = 5;

    /// The generator for chunks of shape `chunk`.
    pub fn new(config: FlowMatchingConfig, chunk: ChunkShape) -> Result<Self> {
        chunk.validate()?;
        config.validate()?;
        Ok(Self { config, chunk })
    }

    /// The configuration.
    pub fn config(&self) -> &FlowMatchingConfig {
        &self.config
    }
}

impl ActionGenerator for FlowMatching {
    fn name(&self) -> &'static str {
        "flow_matching"
    }

    fn chunk(&self) -> ChunkShape {
        self.chunk
    }

    fn default_steps(&self) -> usize {
        Self::DEFAULT_STEPS
    }

    /// Per batch entry `τ ~ U[0, 1)` and `ε ~ N(0, I)` (in that order from `rng`),
    /// `A_τ = (1 − τ) ε + τ A_0`, and the MSE of the predicted velocity against `A_0 − ε`.
    fn training_loss(
        &self,
        denoiser: &dyn Denoiser,
        actions: &Tensor,
        condition: &Tensor,
        rng: &mut Rng,
    ) -> Result<Tensor> {
        let batch = check_training_inputs(self, denoiser, actions, condition)?;
        let n = self.chunk.len();
        let mut points = Vec::with_capacity(batch * n);
        let mut velocities = Vec::with_capacity(batch * n);
        let mut times = Vec::with_capacity(batch);
        for clean in actions.data().chunks_exact(n) {
            let tau = rng.uniform();
            let noise = normal_noise(rng, n);
            let (point, velocity) = flow_training_pair(clean, &noise, tau)?;
            points.extend(point);
            velocities.extend(velocity);
            times.push(tau * self.config.time_scale);
        }
        let dims = self.chunk.dims(batch);
        let output = denoiser.forward(&Tensor::from_vec(points, &dims)?, &times, condition)?;
        Ok(output.mse_loss(&Tensor::from_vec(velocities, &dims)?)?)
    }

    fn sampler(&self) -> &dyn Sampler {
        self
    }
}

/// Euler integration of `dA/dτ = v̂` from `A_0 ~ N(0, I)` at τ = 0 to τ = 1 on [`flow_times`]
/// with [`euler_step`]; deterministic. The denoiser sees `τ · time_scale`, the trace τ.
impl Scheduler for FlowMatching {
    type Time = f32;

    fn timesteps(&self, steps: usize) -> Result<Vec<f32>> {
        flow_times(steps)
    }

    fn trace_time(&self, tau: f32) -> f32 {
        tau
    }

    fn model_time(&self, tau: f32) -> f32 {
        tau * self.config.time_scale
    }

    fn step(
        &self,
        from: f32,
        to: f32,
        sample: &[f32],
        model_output: &[f32],
        _noise: Option<&[f32]>,
    ) -> Result<SchedulerStep> {
        euler_step(from, to, sample, model_output).map(SchedulerStep::from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{max_abs_diff, standard_normal};

    #[test]
    fn euler_with_the_true_velocity_returns_a0_from_any_step_count() {
        let clean = [0.7f32, -0.2, 0.05, -0.95];
        for steps in [1usize, 2, 5, 100] {
            let mut seed = 4;
            let noise = standard_normal(&mut seed, clean.len());
            let times = flow_times(steps).unwrap();
            let mut state = noise.clone();
            for pair in times.windows(2) {
                // The true velocity at a point of the straight path is the constant A_0 − ε; an
                // oracle that knows A_0 recovers it from the state as (A_0 − A_τ)/(1 − τ).
                let velocity: Vec<f32> = state
                    .iter()
                    .zip(&clean)
                    .map(|(&a, &x)| (x - a) / (1.0 - pair[0]))
                    .collect();
                let out = euler_step(pair[0], pair[1], &state, &velocity).unwrap();
                assert!(max_abs_diff(&out.clean_estimate, &clean) < 1e-6);
                state = out.next;
            }
            assert!(max_abs_diff(&state, &clean) < 1e-6, "{steps}: {state:?}");
        }
    }

    #[test]
    fn straight_path_interpolates_noise_and_data_with_constant_velocity() {
        let clean = [1.0f32, -0.5];
        let noise = [0.2f32, 0.4];
        let (start, v) = flow_training_pair(&clean, &noise, 0.0).unwrap();
        assert_eq!(start, noise);
        let (end, _) = flow_training_pair(&clean, &noise, 1.0).unwrap();
        assert_eq!(end, clean);
        let (mid, _) = flow_training_pair(&clean, &noise, 0.5).unwrap();
        assert!(max_abs_diff(&mid, &[0.6, -0.05]) < 1e-7);
        assert!(max_abs_diff(&v, &[0.8, -0.9]) < 1e-7);
    }

    #[test]
    fn flow_grid_is_even_and_invalid_requests_are_errors() {
        assert_eq!(flow_times(4).unwrap(), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert!(flow_times(0).is_err());
        assert!(euler_step(0.5, 0.25, &[0.0], &[0.0]).is_err());
        assert!(euler_step(0.0, 0.5, &[0.0], &[0.0, 1.0]).is_err());
        let bad = FlowMatchingConfig { time_scale: 0.0 };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("time_scale")
        );
    }
}
