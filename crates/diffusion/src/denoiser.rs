//! The [`Denoiser`] trait: the network every action generator trains and samples with.

use poco_tensor::{Tensor, no_grad};

use crate::error::{DiffusionError, Result};

/// A network that maps noisy action chunks, a diffusion time per batch entry and an observation
/// condition to one output chunk: `([B, H, Da], [B], [B, C]) → [B, H, Dout]`.
///
/// What the output means (noise ε, clean chunk A_0, the reference-guided pair `[Â_ref, ε̂]`
/// with `Dout = 2·Da`, or a flow velocity) and what the time means (a training step `0 … T−1`,
/// a step `1 … T`, or a scaled continuous time) is up to the [`crate::ActionGenerator`] using it;
/// the denoiser only has to be consistent.
///
/// Gradients flow through [`Denoiser::forward`] to the denoiser's parameters and to the
/// condition (so observation encoders train end to end); [`Denoiser::predict`] is the
/// sampling-time entry point on plain buffers, which an inference-only implementation
/// ([`crate::unet::PackedUnet`]) serves without building tensors.
pub trait Denoiser: Send + Sync {
    /// Da, the size of one action in the noisy input.
    fn action_dim(&self) -> usize;

    /// Dout, the output channels per step.
    fn output_dim(&self) -> usize;

    /// C, the width of the observation condition.
    fn condition_dim(&self) -> usize;

    /// Fails if this denoiser cannot process chunks of `horizon` steps (the U-Net needs a
    /// horizon divisible by 2^(levels−1)). Default: any horizon.
    fn check_horizon(&self, horizon: usize) -> Result<()> {
        let _ = horizon;
        Ok(())
    }

    /// The differentiable forward pass: `noisy` `[B, H, Da]`, `times` (B values), `condition`
    /// `[B, C]` → `[B, H, Dout]`.
    fn forward(&self, noisy: &Tensor, times: &[f32], condition: &Tensor) -> Result<Tensor>;

    /// The forward pass without gradients on row-major buffers (`noisy` `[batch, horizon, Da]`,
    /// `condition` `[batch, C]`), returning `[batch, horizon, Dout]`. The default wraps the
    /// buffers in tensors and calls [`Denoiser::forward`] under `no_grad`.
    fn predict(
        &self,
        noisy: &[f32],
        batch: usize,
        horizon: usize,
        times: &[f32],
        condition: &[f32],
    ) -> Result<Vec<f32>> {
        no_grad(|| {
            let x = Tensor::from_slice(noisy, &[batch, horizon, self.action_dim()])?;
            let c = Tensor::from_slice(condition, &[batch, self.condition_dim()])?;
            Ok(self.forward(&x, times, &c)?.to_vec())
        })
    }
}

/// Checks the inputs of a denoiser call against the denoiser's sizes; returns `(B, H)`.
pub(crate) fn check_denoiser_inputs(
    op: &'static str,
    denoiser: &dyn Denoiser,
    noisy: &Tensor,
    times: &[f32],
    condition: &Tensor,
) -> Result<(usize, usize)> {
    let dims = noisy.dims();
    if dims.len() != 3 || dims[2] != denoiser.action_dim() {
        return Err(DiffusionError::Shape {
            op,
            expected: format!("noisy actions [B, H, {}]", denoiser.action_dim()),
            got: format!("{dims:?}"),
        });
    }
    let (batch, horizon) = (dims[0], dims[1]);
    if condition.dims() != [batch, denoiser.condition_dim()] {
        return Err(DiffusionError::Shape {
            op,
            expected: format!("condition [{batch}, {}]", denoiser.condition_dim()),
            got: format!("{:?}", condition.dims()),
        });
    }
    if times.len() != batch {
        return Err(DiffusionError::Shape {
            op,
            expected: format!("{batch} times (one per batch entry)"),
            got: format!("{} times", times.len()),
        });
    }
    crate::error::check_finite("denoiser times", times)?;
    denoiser.check_horizon(horizon)?;
    Ok((batch, horizon))
}

/// Two denoisers run side by side, their outputs concatenated along the last axis — the
/// reference-guided method as the paper names it, with a reference network `A_ref^θ` (first)
/// and a noise network `ε_θ` (second), behind the single-denoiser interface.
///
/// Both must take the same action and condition sizes.
pub struct DenoiserPair<A, B> {
    first: A,
    second: B,
}

impl<A: Denoiser, B: Denoiser> DenoiserPair<A, B> {
    /// Pairs `first` (its outputs come first) with `second`.
    pub fn new(first: A, second: B) -> Result<Self> {
        if first.action_dim() != second.action_dim()
            || first.condition_dim() != second.condition_dim()
        {
            return Err(DiffusionError::InvalidConfig {
                what: "DenoiserPair",
                reason: format!(
                    "both denoisers must take the same inputs: action_dim {} vs {}, \
                     condition_dim {} vs {}",
                    first.action_dim(),
                    second.action_dim(),
                    first.condition_dim(),
                    second.condition_dim()
                ),
            });
        }
        Ok(Self { first, second })
    }

    /// The first denoiser.
    pub fn first(&self) -> &A {
        &self.first
    }

    /// The second denoiser.
    pub fn second(&self) -> &B {
        &self.second
    }
}

impl<A: Denoiser, B: Denoiser> Denoiser for DenoiserPair<A, B> {
    fn action_dim(&self) -> usize {
        self.first.action_dim()
    }

    fn output_dim(&self) -> usize {
        self.first.output_dim() + self.second.output_dim()
    }

    fn condition_dim(&self) -> usize {
        self.first.condition_dim()
    }

    fn check_horizon(&self, horizon: usize) -> Result<()> {
        self.first.check_horizon(horizon)?;
        self.second.check_horizon(horizon)
    }

    fn forward(&self, noisy: &Tensor, times: &[f32], condition: &Tensor) -> Result<Tensor> {
        let a = self.first.forward(noisy, times, condition)?;
        let b = self.second.forward(noisy, times, condition)?;
        Ok(Tensor::concat(&[&a, &b], 2)?)
    }

    fn predict(
        &self,
        noisy: &[f32],
        batch: usize,
        horizon: usize,
        times: &[f32],
        condition: &[f32],
    ) -> Result<Vec<f32>> {
        let a = self
            .first
            .predict(noisy, batch, horizon, times, condition)?;
        let b = self
            .second
            .predict(noisy, batch, horizon, times, condition)?;
        let (da, db) = (self.first.output_dim(), self.second.output_dim());
        let mut out = Vec::with_capacity(a.len() + b.len());
        for (ra, rb) in a.chunks(da.max(1)).zip(b.chunks(db.max(1))) {
            out.extend_from_slice(ra);
            out.extend_from_slice(rb);
        }
        Ok(out)
    }
}
