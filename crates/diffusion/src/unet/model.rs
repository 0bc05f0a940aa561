//! [`ConditionalUnet1D`]: the trainable U-Net, on poco-tensor's autodiff ops.

use poco_tensor::nn::{Conv1d, ConvConfig, ConvTranspose1d, GroupNorm, Linear, Module};
use poco_tensor::{Param, ParamStore, Tensor, VarBuilder};

use crate::denoiser::{Denoiser, check_denoiser_inputs};
use crate::error::{DiffusionError, Result};
use crate::unet::config::{FilmMode, UnetConfig, UnetSummary};
use crate::unet::kernels::sinusoidal_embedding;
use crate::unet::packed::{PackedUnet, WeightSource};

/// Conv1dBlock: Conv1d(k, padding k/2) → GroupNorm → Mish (`block.0`, `block.1`).
#[derive(Clone, Debug)]
struct ConvBlock {
    conv: Conv1d,
    norm: GroupNorm,
}

impl ConvBlock {
    fn new(
        vb: &VarBuilder,
        inputs: usize,
        outputs: usize,
        kernel: usize,
        groups: usize,
    ) -> Result<Self> {
        let block = vb.pp("block");
        Ok(Self {
            conv: Conv1d::new(
                &block.pp(0),
                inputs,
                outputs,
                kernel,
                ConvConfig {
                    padding: kernel / 2,
                    ..ConvConfig::default()
                },
            )?,
            norm: GroupNorm::new(&block.pp(1), groups, outputs)?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        // GroupNorm → Mish fused (equal to the two ops to rounding; one pass per group).
        Ok(self.norm.forward_mish(&self.conv.forward(x)?)?)
    }

    /// The block followed by FiLM (`·scale + shift` per sample and channel, `[B, C]`), fused
    /// into the GroupNorm → Mish pass.
    fn forward_film(&self, x: &Tensor, scale: Option<&Tensor>, shift: &Tensor) -> Result<Tensor> {
        Ok(self
            .norm
            .forward_mish_film(&self.conv.forward(x)?, scale, shift)?)
    }
}

/// ConditionalResidualBlock1D: ConvBlock → FiLM → ConvBlock → + residual.
#[derive(Clone, Debug)]
struct ResidualBlock {
    blocks: [ConvBlock; 2],
    cond_encoder: Linear,
    residual: Option<Conv1d>,
    out_channels: usize,
    film: FilmMode,
}

impl ResidualBlock {
    fn new(vb: &VarBuilder, config: &UnetConfig, inputs: usize, outputs: usize) -> Result<Self> {
        let (k, g) = (config.kernel_size, config.n_groups);
        let blocks = vb.pp("blocks");
        Ok(Self {
            blocks: [
                ConvBlock::new(&blocks.pp(0), inputs, outputs, k, g)?,
                ConvBlock::new(&blocks.pp(1), outputs, outputs, k, g)?,
            ],
            cond_encoder: Linear::new(
                &vb.pp("cond_encoder").pp(1),
                config.cond_dim(),
                config.film_width(outputs),
            )?,
            residual: if inputs != outputs {
                Some(Conv1d::new(
                    &vb.pp("residual_conv"),
                    inputs,
                    outputs,
                    1,
                    ConvConfig::default(),
                )?)
            } else {
                None
            },
            out_channels: outputs,
            film: config.film,
        })
    }

    /// `x` `[B, C_in, L]`, `mish_cond` = Mish of the block condition `[B, cond_dim]`.
    fn forward(&self, x: &Tensor, mish_cond: &Tensor) -> Result<Tensor> {
        let embed = self.cond_encoder.forward(mish_cond)?;
        let c = self.out_channels;
        // FiLM on the first conv block's output, fused into its GroupNorm → Mish pass.
        let h = match self.film {
            FilmMode::ScaleBias => {
                let scale = embed.narrow(1, 0, c)?;
                let bias = embed.narrow(1, c, c)?;
                self.blocks[0].forward_film(x, Some(&scale), &bias)?
            }
            FilmMode::Bias => self.blocks[0].forward_film(x, None, &embed)?,
        };
        let h = self.blocks[1].forward(&h)?;
        let residual = match &self.residual {
            Some(conv) => conv.forward(x)?,
            None => x.clone(),
        };
        Ok(h.add(&residual)?)
    }
}

/// The conditional 1-D U-Net of Diffusion Policy and DP3 (docs/methods.md §1), trainable through
/// poco-tensor, with Diffusion Policy's parameter names under the builder's prefix.
///
/// Input `[B, H, Da]` (noisy actions), one diffusion time per batch entry and the observation
/// condition `[B, global_cond_dim]`; output `[B, H, Da · output_multiplier]`. For sampling,
/// [`ConditionalUnet1D::pack`] gives the same function as a [`PackedUnet`] (several times
/// faster at batch 1, no gradients).
///
/// ```
/// use poco_diffusion::unet::{ConditionalUnet1D, UnetConfig};
/// use poco_diffusion::Denoiser;
/// use poco_tensor::{ParamStore, Tensor};
/// let config = UnetConfig {
///     action_dim: 2, global_cond_dim: 3, down_dims: vec![8, 16], kernel_size: 3,
///     step_embed_dim: 8, ..UnetConfig::default()
/// };
/// let store = ParamStore::new(0);
/// let unet = ConditionalUnet1D::new(&store.root(), config)?;
/// let out = unet.forward(&Tensor::zeros(&[1, 4, 2])?, &[10.0], &Tensor::zeros(&[1, 3])?)?;
/// assert_eq!(out.dims(), &[1, 4, 2]);
/// let packed = unet.pack()?;
/// let fast = packed.forward(&[0.0; 8], 1, 4, &[10.0], &[0.0; 3])?;
/// assert!(out.data().iter().zip(&fast).all(|(a, b)| (a - b).abs() < 1e-5));
/// # Ok::<(), poco_diffusion::DiffusionError>(())
/// ```
#[derive(Clone, Debug)]
pub struct ConditionalUnet1D {
    config: UnetConfig,
    store: ParamStore,
    prefix: String,
    step_hidden: Linear,
    step_out: Linear,
    /// Per down level: two blocks and the downsample (none on the last level).
    downs: Vec<([ResidualBlock; 2], Option<Conv1d>)>,
    mids: [ResidualBlock; 2],
    ups: Vec<([ResidualBlock; 2], ConvTranspose1d)>,
    final_block: ConvBlock,
    final_conv: Conv1d,
}

impl ConditionalUnet1D {
    /// Builds the U-Net's parameters under `vb` (PyTorch's default initialisation).
    pub fn new(vb: &VarBuilder, config: UnetConfig) -> Result<Self> {
        config.validate()?;
        let d = config.step_embed_dim;
        let step = vb.pp("diffusion_step_encoder");
        let step_hidden = Linear::new(&step.pp(1), d, 4 * d)?;
        let step_out = Linear::new(&step.pp(3), 4 * d, d)?;
        let dims = config.level_dims();
        let levels = config.levels();
        let down_vb = vb.pp("down_modules");
        let mut downs = Vec::with_capacity(levels);
        for (i, &(dim_in, dim_out)) in dims.iter().enumerate() {
            let level = down_vb.pp(i);
            let blocks = [
                ResidualBlock::new(&level.pp(0), &config, dim_in, dim_out)?,
                ResidualBlock::new(&level.pp(1), &config, dim_out, dim_out)?,
            ];
            let down = if i + 1 < levels {
                Some(Conv1d::new(
                    &level.pp(2).pp("conv"),
                    dim_out,
                    dim_out,
                    3,
                    ConvConfig {
                        stride: 2,
                        padding: 1,
                        bias: true,
                    },
                )?)
            } else {
                None
            };
            downs.push((blocks, down));
        }
        let mid = config.down_dims[levels - 1];
        let mid_vb = vb.pp("mid_modules");
        let mids = [
            ResidualBlock::new(&mid_vb.pp(0), &config, mid, mid)?,
            ResidualBlock::new(&mid_vb.pp(1), &config, mid, mid)?,
        ];
        let up_vb = vb.pp("up_modules");
        let mut ups = Vec::with_capacity(levels - 1);
        for (i, &(dim_in, dim_out)) in dims[1..].iter().rev().enumerate() {
            let level = up_vb.pp(i);
            let blocks = [
                ResidualBlock::new(&level.pp(0), &config, 2 * dim_out, dim_in)?,
                ResidualBlock::new(&level.pp(1), &config, dim_in, dim_in)?,
            ];
            let up = ConvTranspose1d::new(
                &level.pp(2).pp("conv"),
                dim_in,
                dim_in,
                4,
                ConvConfig {
                    stride: 2,
                    padding: 1,
                    bias: true,
                },
                0,
            )?;
            ups.push((blocks, up));
        }
        let c0 = config.down_dims[0];
        let final_vb = vb.pp("final_conv");
        let final_block =
            ConvBlock::new(&final_vb.pp(0), c0, c0, config.kernel_size, config.n_groups)?;
        let final_conv = Conv1d::new(
            &final_vb.pp(1),
            c0,
            config.output_dim(),
            1,
            ConvConfig::default(),
        )?;
        Ok(Self {
            store: vb.store().clone(),
            prefix: vb.prefix().to_string(),
            config,
            step_hidden,
            step_out,
            downs,
            mids,
            ups,
            final_block,
            final_conv,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &UnetConfig {
        &self.config
    }

    /// The model summary (parameters per part and in total).
    pub fn summary(&self) -> UnetSummary {
        self.config.summary()
    }

    /// The parameter with Diffusion Policy name `name` (e.g. `final_conv.1.bias`).
    pub fn param(&self, name: &str) -> Option<Param> {
        let full = if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        };
        self.store.get(&full)
    }

    /// Sets every parameter from `source` (e.g. a Diffusion Policy or DP3 checkpoint's U-Net
    /// weights as [`crate::unet::NamedWeights`]), checking names and shapes first.
    pub fn load_weights(&self, source: &dyn WeightSource) -> Result<()> {
        let mut values = Vec::new();
        for spec in self.config.parameter_specs() {
            let param = self.param(&spec.name).ok_or_else(|| {
                DiffusionError::Weights(format!("the U-Net has no parameter `{}`", spec.name))
            })?;
            values.push((param, source.fetch(&spec.name, &spec.shape)?));
        }
        for (param, data) in values {
            param.set_data(data)?;
        }
        Ok(())
    }

    /// The same network packed for inference (a snapshot of the current weights).
    pub fn pack(&self) -> Result<PackedUnet> {
        PackedUnet::new(&self.config, self)
    }
}

impl WeightSource for ConditionalUnet1D {
    fn fetch(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let param = self
            .param(name)
            .ok_or_else(|| DiffusionError::Weights(format!("parameter `{name}` is missing")))?;
        if param.shape().dims() != shape {
            return Err(DiffusionError::Weights(format!(
                "parameter `{name}` has shape {:?}, the U-Net needs {shape:?}",
                param.shape().dims()
            )));
        }
        Ok(param.detached().to_vec())
    }
}

impl Denoiser for ConditionalUnet1D {
    fn action_dim(&self) -> usize {
        self.config.action_dim
    }

    fn output_dim(&self) -> usize {
        self.config.output_dim()
    }

    fn condition_dim(&self) -> usize {
        self.config.global_cond_dim
    }

    fn check_horizon(&self, horizon: usize) -> Result<()> {
        self.config.check_horizon(horizon)
    }

    fn forward(&self, noisy: &Tensor, times: &[f32], condition: &Tensor) -> Result<Tensor> {
        let (batch, _) =
            check_denoiser_inputs("ConditionalUnet1D::forward", self, noisy, times, condition)?;
        let d = self.config.step_embed_dim;
        let embedding = Tensor::from_vec(sinusoidal_embedding(times, d), &[batch, d])?;
        let step = self
            .step_out
            .forward(&self.step_hidden.forward(&embedding)?.mish()?)?;
        // Every block's condition encoder starts with Mish of the same [emb; obs] vector.
        let mish_cond = Tensor::concat(&[&step, condition], 1)?.mish()?;
        let mut x = noisy.permute(&[0, 2, 1])?;
        let mut skips = Vec::with_capacity(self.downs.len());
        for (blocks, down) in &self.downs {
            x = blocks[0].forward(&x, &mish_cond)?;
            x = blocks[1].forward(&x, &mish_cond)?;
            skips.push(x.clone());
            if let Some(down) = down {
                x = down.forward(&x)?;
            }
        }
        for block in &self.mids {
            x = block.forward(&x, &mish_cond)?;
        }
        for (blocks, up) in &self.ups {
            let skip = skips.pop().ok_or_else(|| {
                DiffusionError::Weights("U-Net skip connections out of step".into())
            })?;
            x = Tensor::concat(&[&x, &skip], 1)?;
            x = blocks[0].forward(&x, &mish_cond)?;
            x = blocks[1].forward(&x, &mish_cond)?;
            x = up.forward(&x)?;
        }
        let x = self.final_conv.forward(&self.final_block.forward(&x)?)?;
        Ok(x.permute(&[0, 2, 1])?)
    }
}

impl Denoiser for PackedUnet {
    fn action_dim(&self) -> usize {
        self.config().action_dim
    }

    fn output_dim(&self) -> usize {
        self.config().output_dim()
    }

    fn condition_dim(&self) -> usize {
        self.config().global_cond_dim
    }

    fn check_horizon(&self, horizon: usize) -> Result<()> {
        self.config().check_horizon(horizon)
    }

    /// Inference only: the result carries no gradients.
    fn forward(&self, noisy: &Tensor, times: &[f32], condition: &Tensor) -> Result<Tensor> {
        let (batch, horizon) =
            check_denoiser_inputs("PackedUnet::forward", self, noisy, times, condition)?;
        let out = PackedUnet::forward(self, noisy.data(), batch, horizon, times, condition.data())?;
        Ok(Tensor::from_vec(
            out,
            &[batch, horizon, self.config().output_dim()],
        )?)
    }

    fn predict(
        &self,
        noisy: &[f32],
        batch: usize,
        horizon: usize,
        times: &[f32],
        condition: &[f32],
    ) -> Result<Vec<f32>> {
        PackedUnet::forward(self, noisy, batch, horizon, times, condition)
    }
}
