//! The [`ActionGenerator`] trait (objective + sampler) and what its implementations share.

use poco_tensor::{Rng, Tensor};

use crate::chunk::ChunkShape;
use crate::denoiser::Denoiser;
use crate::error::{DiffusionError, Result, check_finite};
use crate::trace::SamplingTrace;

/// An action generator: how a [`Denoiser`] is trained (the objective) and how it turns an
/// observation condition into action chunks (the sampler). The number of sampling steps is
/// chosen at sampling time, not at training time.
pub trait ActionGenerator: Send + Sync {
    /// A short name (`"ddpm"`, `"ddim"`, `"reference_guided"`, `"flow_matching"`).
    fn name(&self) -> &'static str;

    /// The shape of the chunks this generator produces.
    fn chunk(&self) -> ChunkShape;

    /// The output channels per step the denoiser must have (Da, or 2·Da for two heads).
    /// Default: the chunk's action dimension Da (one head).
    fn denoiser_output_dim(&self) -> usize {
        self.chunk().action_dim
    }

    /// The step count the paper uses with this generator (100 DDPM, 15 DDIM, 5 reference-guided,
    /// 5 flow matching).
    fn default_steps(&self) -> usize;

    /// The most sampling steps this generator can take — its training steps for the
    /// discrete-step generators — or `None` when any number of steps works (flow matching).
    /// Config validation checks `sampling.steps` against it. Default: `None`.
    fn max_steps(&self) -> Option<usize> {
        None
    }

    /// The training loss for clean chunks `actions` (`[B, H, Da]`) under `condition`
    /// (`[B, C]`): a scalar tensor whose gradients reach the denoiser's parameters and the
    /// condition. Noise levels and noise are drawn from `rng`.
    fn training_loss(
        &self,
        denoiser: &dyn Denoiser,
        actions: &Tensor,
        condition: &Tensor,
        rng: &mut Rng,
    ) -> Result<Tensor>;

    /// The sampler. A generator that steps with a [`crate::Scheduler`] (every built-in one)
    /// returns `self`: the blanket [`crate::Sampler`] impl runs it through the one sampling
    /// loop, [`crate::sample_with`].
    fn sampler(&self) -> &dyn crate::Sampler;

    /// Samples one chunk per row of `condition` (`[B, C]`) with `steps` denoiser calls,
    /// recording every intermediate state into `trace` when given. Returns `[B, H, Da]`
    /// (no gradients). Default: [`ActionGenerator::sampler`]'s [`crate::Sampler::draw`].
    fn sample_traced(
        &self,
        denoiser: &dyn Denoiser,
        condition: &Tensor,
        steps: usize,
        rng: &mut Rng,
        trace: Option<&mut SamplingTrace>,
    ) -> Result<Tensor> {
        self.sampler().draw(denoiser, condition, steps, rng, trace)
    }

    /// [`ActionGenerator::sample_traced`] without a trace.
    fn sample(
        &self,
        denoiser: &dyn Denoiser,
        condition: &Tensor,
        steps: usize,
        rng: &mut Rng,
    ) -> Result<Tensor> {
        self.sample_traced(denoiser, condition, steps, rng, None)
    }
}

/// Implements [`ActionGenerator`] for a generator trained with DDPM's objective
/// ([`crate::ddpm_objective::diffusion_training_loss`]) and sampled by its own
/// [`crate::Scheduler`] impl, as [`crate::Ddpm`] and [`crate::Ddim`] are: a struct with the
/// fields `chunk` ([`ChunkShape`]), `schedule` ([`crate::NoiseSchedule`]) and
/// `config.objective` ([`crate::DiffusionConfig`]). It takes the generator's name and its
/// default step count as a function of the generator; the generator samples with at most T
/// (the objective's training steps) steps, and its denoiser has Da outputs.
macro_rules! impl_diffusion_generator {
    ($generator:ty, $name:literal, $default_steps:expr) => {
        impl $crate::generator::ActionGenerator for $generator {
            fn name(&self) -> &'static str {
                $name
            }

            fn chunk(&self) -> $crate::chunk::ChunkShape {
                self.chunk
            }

            fn default_steps(&self) -> usize {
                ($default_steps)(self)
            }

            fn max_steps(&self) -> Option<usize> {
                Some(self.config.objective.num_train_steps)
            }

            fn training_loss(
                &self,
                denoiser: &dyn $crate::denoiser::Denoiser,
                actions: &::poco_tensor::Tensor,
                condition: &::poco_tensor::Tensor,
                rng: &mut ::poco_tensor::Rng,
            ) -> $crate::error::Result<::poco_tensor::Tensor> {
                $crate::ddpm_objective::diffusion_training_loss(
                    self,
                    &self.schedule,
                    self.config.objective.prediction,
                    denoiser,
                    actions,
                    condition,
                    rng,
                )
            }

            fn sampler(&self) -> &dyn $crate::sampler::Sampler {
                self
            }
        }
    };
}
pub(crate) use impl_diffusion_generator;

/// Fails unless `denoiser` takes and produces what `generator` needs.
fn check_denoiser_fits(generator: &dyn ActionGenerator, denoiser: &dyn Denoiser) -> Result<()> {
    let chunk = generator.chunk();
    if denoiser.action_dim() != chunk.action_dim
        || denoiser.output_dim() != generator.denoiser_output_dim()
    {
        return Err(DiffusionError::Shape {
            op: generator.name(),
            expected: format!(
                "a denoiser with {} action inputs and {} outputs per step",
                chunk.action_dim,
                generator.denoiser_output_dim()
            ),
            got: format!(
                "{} inputs and {} outputs",
                denoiser.action_dim(),
                denoiser.output_dim()
            ),
        });
    }
    denoiser.check_horizon(chunk.horizon)
}

/// Checks the inputs of a sampling run: `denoiser` must fit `generator`
/// ([`check_denoiser_fits`]) and `condition` must be a finite batch `[B ≥ 1, C]` for the
/// denoiser; returns B.
pub(crate) fn check_sampling_inputs(
    generator: &dyn ActionGenerator,
    denoiser: &dyn Denoiser,
    condition: &Tensor,
) -> Result<usize> {
    check_denoiser_fits(generator, denoiser)?;
    let dims = condition.dims();
    if dims.len() != 2 || dims[1] != denoiser.condition_dim() || dims[0] == 0 {
        return Err(DiffusionError::Shape {
            op: generator.name(),
            expected: format!("condition [B ≥ 1, {}]", denoiser.condition_dim()),
            got: format!("{dims:?}"),
        });
    }
    check_finite("condition", condition.data())?;
    Ok(dims[0])
}

/// Checks the inputs of [`ActionGenerator::training_loss`]: those of a sampling run
/// ([`check_sampling_inputs`]), then the clean chunks `actions`, which must be finite and
/// `[B, H, Da]` for the generator's chunk shape and the condition's batch; returns B.
pub(crate) fn check_training_inputs(
    generator: &dyn ActionGenerator,
    denoiser: &dyn Denoiser,
    actions: &Tensor,
    condition: &Tensor,
) -> Result<usize> {
    let batch = check_sampling_inputs(generator, denoiser, condition)?;
    let expected = generator.chunk().dims(batch);
    if actions.dims() != expected {
        return Err(DiffusionError::Shape {
            op: generator.name(),
            expected: format!("actions {expected:?}"),
            got: format!("{:?}", actions.dims()),
        });
    }
    check_finite("actions", actions.data())?;
    Ok(batch)
}

/// `n` standard-normal numbers.
pub(crate) fn normal_noise(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.normal()).collect()
}

/// The mean squared error between `prediction` and the constant `target`, weighted per output
/// channel: `Σ_j w_j · mean over (b, h) of (pred − target)²_j`, i.e. one MSE per head.
pub(crate) fn weighted_channel_mse(
    prediction: &Tensor,
    target: &[f32],
    channel_weights: &[f32],
) -> Result<Tensor> {
    let dims = prediction.dims().to_vec();
    let channels = *dims.last().unwrap_or(&1);
    let target = Tensor::from_vec(target.to_vec(), &dims)?;
    let per_element = prediction.sub(&target)?.square()?;
    // Each head's MSE averages over its own elements, so a weight w on `Da` of the `Dout`
    // channels contributes w·(Dout/Da)·mean over all elements of that head's squares.
    let rows = prediction.numel() / channels.max(1);
    let scale: Vec<f32> = (0..rows)
        .flat_map(|_| channel_weights.iter().copied())
        .collect();
    let weights = Tensor::from_vec(scale, &dims)?;
    Ok(per_element
        .mul(&weights)?
        .sum_all()?
        .mul_scalar(1.0 / rows as f32)?)
}
