//! A small MLP denoiser for tests and toy problems.

use poco_tensor::nn::{Linear, Module};
use poco_tensor::{Tensor, VarBuilder};

use crate::denoiser::{Denoiser, check_denoiser_inputs};
use crate::error::{DiffusionError, Result};
use crate::unet::{clear_upper_simd_state, sinusoidal_embedding};

/// Configuration of [`MlpDenoiser`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MlpDenoiserConfig {
    /// H, the fixed chunk length (the chunk is flattened into the input).
    pub horizon: usize,
    /// Da, the action size.
    pub action_dim: usize,
    /// Output channels per step (Da, or 2·Da for the reference-guided heads).
    pub output_dim: usize,
    /// C, the condition width (may be 0).
    pub condition_dim: usize,
    /// Widths of the hidden layers (each Linear → SiLU).
    pub hidden: Vec<usize>,
    /// Size of the sinusoidal time embedding (even, ≥ 4).
    pub time_embed_dim: usize,
}

/// `[flatten(A_t); emb(t); condition]` → (Linear → SiLU)* → Linear → `[B, H, Dout]`.
///
/// SiLU rather than the U-Net's Mish: one exponential per element instead of three
/// transcendental functions, which dominates the cost of training so small a network.
///
/// Parameters are `layers.{i}.weight` / `layers.{i}.bias` under the builder's prefix.
///
/// ```
/// use poco_diffusion::{Denoiser, MlpDenoiser, MlpDenoiserConfig};
/// use poco_tensor::{ParamStore, Tensor};
/// let store = ParamStore::new(0);
/// let config = MlpDenoiserConfig {
///     horizon: 1, action_dim: 2, output_dim: 2, condition_dim: 3,
///     hidden: vec![16, 16], time_embed_dim: 8,
/// };
/// let mlp = MlpDenoiser::new(&store.root().pp("denoiser"), config)?;
/// let out = mlp.forward(&Tensor::zeros(&[4, 1, 2])?, &[0.0, 1.0, 2.0, 3.0], &Tensor::zeros(&[4, 3])?)?;
/// assert_eq!(out.dims(), &[4, 1, 2]);
/// # Ok::<(), poco_diffusion::DiffusionError>(())
/// ```
#[derive(Clone, Debug)]
pub struct MlpDenoiser {
    config: MlpDenoiserConfig,
    layers: Vec<Linear>,
}

impl MlpDenoiser {
    /// Builds the layers under `vb`.
    pub fn new(vb: &VarBuilder, config: MlpDenoiserConfig) -> Result<Self> {
        if config.horizon == 0 || config.action_dim == 0 || config.output_dim == 0 {
            return Err(DiffusionError::InvalidConfig {
                what: "MlpDenoiserConfig",
                reason: "horizon, action_dim and output_dim must be at least 1".into(),
            });
        }
        if config.time_embed_dim < 4 || !config.time_embed_dim.is_multiple_of(2) {
            return Err(DiffusionError::InvalidConfig {
                what: "MlpDenoiserConfig.time_embed_dim",
                reason: format!("{} must be even and at least 4", config.time_embed_dim),
            });
        }
        let mut widths =
            vec![config.horizon * config.action_dim + config.time_embed_dim + config.condition_dim];
        widths.extend(&config.hidden);
        widths.push(config.horizon * config.output_dim);
        let layers_vb = vb.pp("layers");
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(i, w)| Linear::new(&layers_vb.pp(i), w[0], w[1]))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        Ok(Self { config, layers })
    }

    /// The configuration.
    pub fn config(&self) -> &MlpDenoiserConfig {
        &self.config
    }
}

impl Denoiser for MlpDenoiser {
    fn action_dim(&self) -> usize {
        self.config.action_dim
    }

    fn output_dim(&self) -> usize {
        self.config.output_dim
    }

    fn condition_dim(&self) -> usize {
        self.config.condition_dim
    }

    fn check_horizon(&self, horizon: usize) -> Result<()> {
        if horizon != self.config.horizon {
            return Err(DiffusionError::Shape {
                op: "MlpDenoiser",
                expected: format!("horizon {}", self.config.horizon),
                got: format!("horizon {horizon}"),
            });
        }
        Ok(())
    }

    fn forward(&self, noisy: &Tensor, times: &[f32], condition: &Tensor) -> Result<Tensor> {
        let (batch, horizon) =
            check_denoiser_inputs("MlpDenoiser::forward", self, noisy, times, condition)?;
        let c = &self.config;
        let flat = noisy.reshape(&[batch, horizon * c.action_dim])?;
        let embedding = Tensor::from_vec(
            sinusoidal_embedding(times, c.time_embed_dim),
            &[batch, c.time_embed_dim],
        )?;
        let mut h = Tensor::concat(&[&flat, &embedding, condition], 1)?;
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h)?;
            // poco-tensor's products run faer's AVX-512 kernels, which leave the vector
            // registers' upper halves dirty and slow the SiLU that follows ~50× (see
            // `clear_upper_simd_state`).
            clear_upper_simd_state();
            if i < last {
                h = h.silu()?;
            }
        }
        Ok(h.reshape(&[batch, horizon, c.output_dim])?)
    }
}
