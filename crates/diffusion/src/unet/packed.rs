//! [`PackedUnet`]: the U-Net's inference-only forward pass, with weights packed once.
//!
//! The training model ([`crate::unet::ConditionalUnet1D`]) computes through poco-tensor's
//! autodiff ops; this is the same function for sampling, where nothing needs gradients and a
//! batch-1 step is bound by reading the weights. What it does differently:
//!
//! - activations stay channels-last (`[B·L, C]`), so im2col is a row copy and the output of
//!   every convolution is already the next layer's input layout;
//! - convolution weights are reordered once to `[C_out, k·C_in]`, the transposed convolution is
//!   split once into its even and odd output phases (two dense 2-tap products);
//! - the condition path runs once per call: the step embedding, one Mish of the condition and
//!   one product for all blocks' FiLM projections together;
//! - GroupNorm, Mish and FiLM are one fused pass;
//! - products with few rows (batch 1) use a weight-streaming kernel ([`super::kernels`]).

use std::collections::BTreeMap;

use crate::error::{DiffusionError, Result, check_finite};
use crate::unet::config::{FilmMode, UnetConfig};
use crate::unet::kernels::{im2col, sinusoidal_embedding};
use crate::unet::linear::{SKINNY_MAX_ROWS, Weights, dense_rows, dense_windows, linear_rows};
use crate::unet::norm::{FilmView, group_norm_mish_film};
use crate::unet::simd::mish_in_place;

/// Where a U-Net's parameters come from, by Diffusion Policy state-dict name.
pub trait WeightSource {
    /// The row-major values of parameter `name` in PyTorch layout; fails when it is missing or
    /// its shape differs from `shape`.
    fn fetch(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>>;
}

/// Named weights held in memory: `name → (shape, values)`.
///
/// A Diffusion Policy or DP3 checkpoint's U-Net, exported to safetensors with its state-dict
/// names (strip the `model.` prefix the policy adds), becomes one with
/// `NamedWeights::from_tensors(poco_tensor::load_tensors(path)?)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NamedWeights(pub BTreeMap<String, (Vec<usize>, Vec<f32>)>);

impl NamedWeights {
    /// Collects named tensors (e.g. from `poco_tensor::load_tensors`).
    pub fn from_tensors(tensors: impl IntoIterator<Item = (String, poco_tensor::Tensor)>) -> Self {
        Self(
            tensors
                .into_iter()
                .map(|(name, t)| (name, (t.dims().to_vec(), t.to_vec())))
                .collect(),
        )
    }

    /// The same weights with `prefix.` removed from every name that has it (others dropped),
    /// e.g. `strip_prefix("model")` on a Diffusion Policy state dict.
    pub fn strip_prefix(&self, prefix: &str) -> Self {
        let lead = format!("{prefix}.");
        Self(
            self.0
                .iter()
                .filter_map(|(n, v)| n.strip_prefix(&lead).map(|s| (s.to_string(), v.clone())))
                .collect(),
        )
    }
}

impl WeightSource for NamedWeights {
    fn fetch(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let (stored_shape, values) = self
            .0
            .get(name)
            .ok_or_else(|| DiffusionError::Weights(format!("parameter `{name}` is missing")))?;
        if stored_shape != shape {
            return Err(DiffusionError::Weights(format!(
                "parameter `{name}` has shape {stored_shape:?}, the U-Net needs {shape:?}"
            )));
        }
        if values.len() != shape.iter().product::<usize>() {
            return Err(DiffusionError::Weights(format!(
                "parameter `{name}` holds {} values for shape {shape:?}",
                values.len()
            )));
        }
        Ok(values.clone())
    }
}

#[derive(Clone, Debug)]
struct Dense {
    inputs: usize,
    outputs: usize,
    weight: Weights,
    bias: Vec<f32>,
}

impl Dense {
    fn load(
        source: &dyn WeightSource,
        prefix: &str,
        inputs: usize,
        outputs: usize,
    ) -> Result<Self> {
        Ok(Self {
            inputs,
            outputs,
            weight: Weights::new(source.fetch(&format!("{prefix}.weight"), &[outputs, inputs])?),
            bias: source.fetch(&format!("{prefix}.bias"), &[outputs])?,
        })
    }

    fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        dense_rows(x, rows, self.inputs, &self.weight, self.outputs, &self.bias)
    }
}

/// A Conv1d with weights reordered from `[out, in, k]` to `[out, k·in]` (tap-major, matching
/// channels-last im2col rows).
#[derive(Clone, Debug)]
struct Conv {
    inputs: usize,
    outputs: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
    weight: Weights,
    bias: Vec<f32>,
}

impl Conv {
    #[allow(clippy::too_many_arguments)]
    fn load(
        source: &dyn WeightSource,
        prefix: &str,
        inputs: usize,
        outputs: usize,
        kernel: usize,
        stride: usize,
        pad: usize,
    ) -> Result<Self> {
        let torch = source.fetch(&format!("{prefix}.weight"), &[outputs, inputs, kernel])?;
        let mut weight = vec![0.0; torch.len()];
        for o in 0..outputs {
            for i in 0..inputs {
                for j in 0..kernel {
                    weight[o * kernel * inputs + j * inputs + i] =
                        torch[(o * inputs + i) * kernel + j];
                }
            }
        }
        Ok(Self {
            inputs,
            outputs,
            kernel,
            stride,
            pad,
            weight: Weights::new(weight),
            bias: source.fetch(&format!("{prefix}.bias"), &[outputs])?,
        })
    }

    /// Output `[batch, out_len, outputs]` and `out_len`.
    fn forward(
        &self,
        x: &[f32],
        batch: usize,
        len: usize,
        col: &mut Vec<f32>,
    ) -> (Vec<f32>, usize) {
        if self.kernel == 1 && self.stride == 1 {
            let out = dense_rows(
                x,
                batch * len,
                self.inputs,
                &self.weight,
                self.outputs,
                &self.bias,
            );
            return (out, len);
        }
        let padded = len + 2 * self.pad;
        if batch == 1 && self.stride == 1 && padded >= self.kernel {
            let out_len = padded - self.kernel + 1;
            if out_len <= SKINNY_MAX_ROWS {
                // One sample, stride 1: im2col's rows are overlapping windows of the padded
                // input, so the product reads them there (a copy of `len` rows instead of
                // `out_len · kernel`; the same products, bit for bit).
                let c = self.inputs;
                col.clear();
                col.resize(padded * c, 0.0);
                col[self.pad * c..(self.pad + len) * c].copy_from_slice(&x[..len * c]);
                let out = dense_windows(
                    col,
                    c,
                    out_len,
                    self.kernel * c,
                    &self.weight,
                    self.outputs,
                    &self.bias,
                );
                return (out, out_len);
            }
        }
        let out_len = im2col(
            x,
            batch,
            len,
            self.inputs,
            self.kernel,
            self.stride,
            self.pad,
            col,
        );
        let out = dense_rows(
            col,
            batch * out_len,
            self.kernel * self.inputs,
            &self.weight,
            self.outputs,
            &self.bias,
        );
        (out, out_len)
    }
}

/// Conv1dBlock: Conv1d(k, pad k/2) → GroupNorm → Mish (→ FiLM, fused, in the first block of a
/// residual block).
#[derive(Clone, Debug)]
struct ConvBlock {
    conv: Conv,
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl ConvBlock {
    fn load(
        source: &dyn WeightSource,
        prefix: &str,
        inputs: usize,
        outputs: usize,
        kernel: usize,
    ) -> Result<Self> {
        Ok(Self {
            conv: Conv::load(
                source,
                &format!("{prefix}.block.0"),
                inputs,
                outputs,
                kernel,
                1,
                kernel / 2,
            )?,
            gamma: source.fetch(&format!("{prefix}.block.1.weight"), &[outputs])?,
            beta: source.fetch(&format!("{prefix}.block.1.bias"), &[outputs])?,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn forward(
        &self,
        x: &[f32],
        batch: usize,
        len: usize,
        groups: usize,
        film: Option<FilmView<'_>>,
        col: &mut Vec<f32>,
    ) -> Vec<f32> {
        let (mut h, _) = self.conv.forward(x, batch, len, col);
        group_norm_mish_film(
            &mut h,
            batch,
            len,
            self.conv.outputs,
            groups,
            &self.gamma,
            &self.beta,
            film,
        );
        h
    }
}

/// ConditionalResidualBlock1D with its slice of the stacked FiLM projection.
#[derive(Clone, Debug)]
struct ResidualBlock {
    first: ConvBlock,
    second: ConvBlock,
    residual: Option<Conv>,
    film_scale: Option<usize>,
    film_shift: usize,
}

/// ConvTranspose1d(C, C, 4, stride 2, padding 1), split by output phase:
/// `y[2m] = W₁ᵀx[m] + W₃ᵀx[m−1]`, `y[2m+1] = W₀ᵀx[m+1] + W₂ᵀx[m]` (+ bias).
#[derive(Clone, Debug)]
struct Upsample {
    channels: usize,
    even: Weights,
    odd: Weights,
    bias: Vec<f32>,
}

impl Upsample {
    fn load(source: &dyn WeightSource, prefix: &str, channels: usize) -> Result<Self> {
        let c = channels;
        let torch = source.fetch(&format!("{prefix}.weight"), &[c, c, 4])?;
        let tap = |i: usize, o: usize, j: usize| torch[(i * c + o) * 4 + j];
        let mut even = vec![0.0; 2 * c * c];
        let mut odd = vec![0.0; 2 * c * c];
        for o in 0..c {
            for i in 0..c {
                even[o * 2 * c + i] = tap(i, o, 1);
                even[o * 2 * c + c + i] = tap(i, o, 3);
                odd[o * 2 * c + i] = tap(i, o, 0);
                odd[o * 2 * c + c + i] = tap(i, o, 2);
            }
        }
        Ok(Self {
            channels,
            even: Weights::new(even),
            odd: Weights::new(odd),
            bias: source.fetch(&format!("{prefix}.bias"), &[c])?,
        })
    }

    /// `[batch, len, C]` → `[batch, 2·len, C]`.
    fn forward(&self, x: &[f32], batch: usize, len: usize, col: &mut Vec<f32>) -> Vec<f32> {
        let c = self.channels;
        let rows = batch * len;
        let mut out = vec![0.0; 2 * rows * c];
        for (phase, weights) in [(0usize, &self.even), (1, &self.odd)] {
            col.clear();
            col.resize(rows * 2 * c, 0.0);
            for b in 0..batch {
                for m in 0..len {
                    let row = &mut col[(b * len + m) * 2 * c..(b * len + m + 1) * 2 * c];
                    // Even: [x[m], x[m−1]]; odd: [x[m+1], x[m]] (zeros outside the sequence).
                    let (first, second) = if phase == 0 {
                        (Some(m), m.checked_sub(1))
                    } else {
                        ((m + 1 < len).then_some(m + 1), Some(m))
                    };
                    for (slot, src) in [first, second].into_iter().enumerate() {
                        if let Some(s) = src {
                            let start = (b * len + s) * c;
                            row[slot * c..(slot + 1) * c].copy_from_slice(&x[start..start + c]);
                        }
                    }
                }
            }
            linear_rows(
                col,
                rows,
                2 * c,
                weights,
                c,
                Some(&self.bias),
                &mut out[phase * c..],
                2 * c,
            );
        }
        out
    }
}

/// The conditional 1-D U-Net of Diffusion Policy, packed for inference (no gradients).
///
/// Built from any [`WeightSource`] holding Diffusion Policy's state-dict names, e.g. a trained
/// [`crate::unet::ConditionalUnet1D`] or a DP/DP3 checkpoint exported to safetensors.
#[derive(Clone, Debug)]
pub struct PackedUnet {
    config: UnetConfig,
    step_hidden: Dense,
    step_out: Dense,
    film: Dense,
    blocks: Vec<ResidualBlock>,
    downsamples: Vec<Conv>,
    upsamples: Vec<Upsample>,
    final_block: ConvBlock,
    final_conv: Conv,
}

impl PackedUnet {
    /// Packs the weights of a U-Net with configuration `config` from `source`.
    pub fn new(config: &UnetConfig, source: &dyn WeightSource) -> Result<Self> {
        config.validate()?;
        let d = config.step_embed_dim;
        let k = config.kernel_size;
        let cond_dim = config.cond_dim();
        let step_hidden = Dense::load(source, "diffusion_step_encoder.1", d, 4 * d)?;
        let step_out = Dense::load(source, "diffusion_step_encoder.3", 4 * d, d)?;
        let mut blocks = Vec::new();
        let mut film_weight = Vec::new();
        let mut film_bias = Vec::new();
        let mut film_rows = 0;
        for spec in config.blocks() {
            let p = &spec.prefix;
            let (i, o) = (spec.in_channels, spec.out_channels);
            let width = config.film_width(o);
            let projection = Dense::load(source, &format!("{p}.cond_encoder.1"), cond_dim, width)?;
            film_weight.extend_from_slice(&projection.weight.f32);
            film_bias.extend_from_slice(&projection.bias);
            let (film_scale, film_shift) = match config.film {
                FilmMode::ScaleBias => (Some(film_rows), film_rows + o),
                FilmMode::Bias => (None, film_rows),
            };
            film_rows += width;
            blocks.push(ResidualBlock {
                first: ConvBlock::load(source, &format!("{p}.blocks.0"), i, o, k)?,
                second: ConvBlock::load(source, &format!("{p}.blocks.1"), o, o, k)?,
                residual: if i != o {
                    Some(Conv::load(
                        source,
                        &format!("{p}.residual_conv"),
                        i,
                        o,
                        1,
                        1,
                        0,
                    )?)
                } else {
                    None
                },
                film_scale,
                film_shift,
            });
        }
        let dims = config.level_dims();
        let mut downsamples = Vec::new();
        for (level, &(_, dim_out)) in dims.iter().enumerate().take(config.levels() - 1) {
            downsamples.push(Conv::load(
                source,
                &format!("down_modules.{level}.2.conv"),
                dim_out,
                dim_out,
                3,
                2,
                1,
            )?);
        }
        let mut upsamples = Vec::new();
        for (up, &(dim_in, _)) in dims[1..].iter().rev().enumerate() {
            upsamples.push(Upsample::load(
                source,
                &format!("up_modules.{up}.2.conv"),
                dim_in,
            )?);
        }
        let c0 = config.down_dims[0];
        Ok(Self {
            config: config.clone(),
            step_hidden,
            step_out,
            film: Dense {
                inputs: cond_dim,
                outputs: film_rows,
                weight: Weights::new(film_weight),
                bias: film_bias,
            },
            blocks,
            downsamples,
            upsamples,
            final_block: ConvBlock::load(source, "final_conv.0", c0, c0, k)?,
            final_conv: Conv::load(source, "final_conv.1", c0, config.output_dim(), 1, 1, 0)?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &UnetConfig {
        &self.config
    }

    /// The same U-Net streaming bfloat16 weights on its batch-1 (few-row) products: every
    /// weight matrix gets a copy rounded to the nearest bfloat16 (8 significant bits), which
    /// those products read instead of the f32 weights, widening each weight to f32 exactly
    /// before the same f32 multiply-adds. Half the bytes per step for a weight-bound batch-1
    /// U-Net; the outputs differ from the f32 path by the weights' rounding (relative error per
    /// weight ≤ 2⁻⁸; measured in docs/benchmarks.md). Biases, GroupNorm and activations stay
    /// f32, and products of more than 16 rows (batches) keep the f32 weights.
    pub fn with_bf16_weights(mut self) -> Self {
        for w in self.weights_mut() {
            w.add_bf16();
        }
        self
    }

    /// Whether [`with_bf16_weights`](Self::with_bf16_weights) was applied.
    pub fn bf16_weights(&self) -> bool {
        self.step_hidden.weight.has_bf16()
    }

    /// Every weight matrix, for [`with_bf16_weights`](Self::with_bf16_weights).
    fn weights_mut(&mut self) -> Vec<&mut Weights> {
        let mut out = vec![
            &mut self.step_hidden.weight,
            &mut self.step_out.weight,
            &mut self.film.weight,
            &mut self.final_block.conv.weight,
            &mut self.final_conv.weight,
        ];
        for b in &mut self.blocks {
            out.push(&mut b.first.conv.weight);
            out.push(&mut b.second.conv.weight);
            if let Some(r) = &mut b.residual {
                out.push(&mut r.weight);
            }
        }
        out.extend(self.downsamples.iter_mut().map(|d| &mut d.weight));
        for u in &mut self.upsamples {
            out.push(&mut u.even);
            out.push(&mut u.odd);
        }
        out
    }

    /// The noisy chunks `sample` (`[batch, horizon, Da]`, row-major), one diffusion time per
    /// batch entry and the observation condition (`[batch, global_cond_dim]`) →
    /// `[batch, horizon, Da · output_multiplier]`.
    pub fn forward(
        &self,
        sample: &[f32],
        batch: usize,
        horizon: usize,
        times: &[f32],
        condition: &[f32],
    ) -> Result<Vec<f32>> {
        let c = &self.config;
        c.check_horizon(horizon)?;
        let expect = |what: &'static str, got: usize, want: usize, dims: String| {
            if got == want {
                Ok(())
            } else {
                Err(DiffusionError::Shape {
                    op: "PackedUnet::forward",
                    expected: format!("{what} {dims} = {want} values"),
                    got: format!("{got} values"),
                })
            }
        };
        expect(
            "sample",
            sample.len(),
            batch * horizon * c.action_dim,
            format!("[{batch}, {horizon}, {}]", c.action_dim),
        )?;
        expect("times", times.len(), batch, format!("[{batch}]"))?;
        expect(
            "condition",
            condition.len(),
            batch * c.global_cond_dim,
            format!("[{batch}, {}]", c.global_cond_dim),
        )?;
        check_finite("PackedUnet sample", sample)?;
        check_finite("PackedUnet times", times)?;
        check_finite("PackedUnet condition", condition)?;
        if batch == 0 {
            return Ok(Vec::new());
        }

        // The condition path, once: [emb(t); obs] → Mish → every block's FiLM projection.
        let d = c.step_embed_dim;
        let embedding = sinusoidal_embedding(times, d);
        let mut hidden = self.step_hidden.forward(&embedding, batch);
        mish_in_place(&mut hidden);
        let step = self.step_out.forward(&hidden, batch);
        let cond_dim = c.cond_dim();
        let mut cond = Vec::with_capacity(batch * cond_dim);
        for b in 0..batch {
            cond.extend_from_slice(&step[b * d..(b + 1) * d]);
            cond.extend_from_slice(&condition[b * c.global_cond_dim..(b + 1) * c.global_cond_dim]);
        }
        mish_in_place(&mut cond);
        let film = self.film.forward(&cond, batch);

        let groups = c.n_groups;
        let mut col = Vec::new();
        let run_block = |block: &ResidualBlock, x: &[f32], len: usize, col: &mut Vec<f32>| {
            let view = FilmView {
                data: &film,
                stride: self.film.outputs,
                scale_offset: block.film_scale,
                shift_offset: block.film_shift,
            };
            let h = block.first.forward(x, batch, len, groups, Some(view), col);
            let mut h = block.second.forward(&h, batch, len, groups, None, col);
            match &block.residual {
                Some(conv) => {
                    let (r, _) = conv.forward(x, batch, len, col);
                    h.iter_mut().zip(&r).for_each(|(a, b)| *a += b);
                }
                None => h.iter_mut().zip(x).for_each(|(a, b)| *a += b),
            }
            h
        };

        let levels = c.levels();
        let mut x = sample.to_vec();
        let mut len = horizon;
        let mut skips = Vec::with_capacity(levels);
        for level in 0..levels {
            x = run_block(&self.blocks[2 * level], &x, len, &mut col);
            x = run_block(&self.blocks[2 * level + 1], &x, len, &mut col);
            skips.push(x.clone());
            if let Some(down) = self.downsamples.get(level) {
                (x, len) = down.forward(&x, batch, len, &mut col);
            }
        }
        x = run_block(&self.blocks[2 * levels], &x, len, &mut col);
        x = run_block(&self.blocks[2 * levels + 1], &x, len, &mut col);
        for (up, upsample) in self.upsamples.iter().enumerate() {
            let skip = skips.pop().unwrap_or_default();
            let (cx, cs) = (x.len() / (batch * len), skip.len() / (batch * len));
            let mut joined = Vec::with_capacity(x.len() + skip.len());
            for r in 0..batch * len {
                joined.extend_from_slice(&x[r * cx..(r + 1) * cx]);
                joined.extend_from_slice(&skip[r * cs..(r + 1) * cs]);
            }
            x = run_block(
                &self.blocks[2 * levels + 2 + 2 * up],
                &joined,
                len,
                &mut col,
            );
            x = run_block(&self.blocks[2 * levels + 3 + 2 * up], &x, len, &mut col);
            x = upsample.forward(&x, batch, len, &mut col);
            len *= 2;
        }
        let h = self
            .final_block
            .forward(&x, batch, len, groups, None, &mut col);
        let (out, _) = self.final_conv.forward(&h, batch, len, &mut col);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unet::linear::tests::values;

    #[test]
    fn batch_one_windows_give_the_im2col_bits() {
        // The U-Net's stride-1 convolutions at batch 1 (kernel 5, pad 2; kernel 3, pad 1) on
        // lengths 16, 8, 4 and odd ones, f32 and bf16 weights: the window path against im2col
        // followed by the same product.
        for &(c, o, len, kernel) in &[
            (10usize, 64usize, 16usize, 5usize),
            (64, 128, 8, 5),
            (256, 96, 4, 5),
            (7, 9, 3, 3),
            (33, 20, 16, 3),
        ] {
            let x = values(len * c, 1);
            let mut conv = Conv {
                inputs: c,
                outputs: o,
                kernel,
                stride: 1,
                pad: kernel / 2,
                weight: Weights::new(values(o * kernel * c, 2)),
                bias: values(o, 3),
            };
            for bf16 in [false, true] {
                if bf16 {
                    conv.weight.add_bf16();
                }
                let mut col = Vec::new();
                let (got, out_len) = conv.forward(&x, 1, len, &mut col);
                assert_eq!(out_len, len);
                let mut col = Vec::new();
                let n = im2col(&x, 1, len, c, kernel, 1, kernel / 2, &mut col);
                let want = dense_rows(&col, n, kernel * c, &conv.weight, o, &conv.bias);
                assert!(
                    got.iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "c {c} o {o} len {len} k {kernel} bf16 {bf16}"
                );
            }
        }
    }
}
