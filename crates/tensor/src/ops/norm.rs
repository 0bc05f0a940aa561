//! Normalisation: layer norm, group norm and batch norm, each one fused op with an analytic
//! backward.
//!
//! With x̂ = (x − μ)/√(σ² + ε) over a group of n elements and ĝ = g·γ (the output gradient
//! times the scale), the input gradient is
//! `dx = (n·ĝ − Σĝ − x̂·Σ(ĝ·x̂)) / (n·√(σ² + ε))`; dγ = Σ g·x̂ and dβ = Σ g over every element
//! that shares the channel. Statistics accumulate in f64.

use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::tensor::Tensor;
use rayon::prelude::*;
use std::sync::Arc;

/// Groups of `len` contiguous elements; element j of group gi uses affine channel
/// `(gi % groups_per_sample)·channels_per_group + j / spatial`.
#[derive(Clone, Copy)]
struct Layout {
    groups: usize,
    len: usize,
    groups_per_sample: usize,
    channels_per_group: usize,
    spatial: usize,
}

impl Layout {
    #[inline]
    fn channel(&self, gi: usize, j: usize) -> usize {
        (gi % self.groups_per_sample) * self.channels_per_group + j / self.spatial
    }
}

/// Mean and 1/√(var + ε) of a slice (biased variance), in f64.
fn stats(x: &[f32], eps: f64) -> (f64, f64, f64) {
    let n = x.len().max(1) as f64;
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    (mean, 1.0 / (var + eps).sqrt(), var)
}

fn contiguous_norm(
    x: &Tensor,
    weight: Option<&Tensor>,
    bias: Option<&Tensor>,
    eps: f32,
    lay: Layout,
    name: &'static str,
) -> Tensor {
    let xd = x.data();
    let len = lay.len;
    let mut y = vec![0.0f32; xd.len()];
    let mut mean_rstd = vec![(0.0f64, 0.0f64); lay.groups];
    let w = weight.map(|t| t.data());
    let b = bias.map(|t| t.data());
    let run = |gi: usize, out: &mut [f32], mr: &mut (f64, f64)| {
        let src = &xd[gi * len..(gi + 1) * len];
        let (mean, rstd, _) = stats(src, eps as f64);
        *mr = (mean, rstd);
        let (m, r) = (mean as f32, rstd as f32);
        for (j, (o, &v)) in out.iter_mut().zip(src).enumerate() {
            let c = lay.channel(gi, j);
            let mut h = (v - m) * r;
            if let Some(w) = w {
                h *= w[c];
            }
            if let Some(b) = b {
                h += b[c];
            }
            *o = h;
        }
    };
    if xd.len() >= 1 << 15 && len > 0 {
        y.par_chunks_mut(len)
            .zip(mean_rstd.par_iter_mut())
            .enumerate()
            .for_each(|(gi, (o, mr))| run(gi, o, mr));
    } else if len > 0 {
        y.chunks_mut(len)
            .zip(mean_rstd.iter_mut())
            .enumerate()
            .for_each(|(gi, (o, mr))| run(gi, o, mr));
    }
    let mut inputs = vec![x];
    inputs.extend(weight);
    inputs.extend(bias);
    if !tracking(&inputs) {
        return Tensor::from_parts(y, x.shape);
    }
    let (has_w, has_b) = (weight.is_some(), bias.is_some());
    let channels = weight.or(bias).map(|t| t.numel()).unwrap_or(0);
    let stats = Arc::new(mean_rstd);
    Tensor::from_op(
        y,
        x.shape,
        name,
        inputs.into_iter().cloned().collect(),
        Box::new(move |g, ins, needs| {
            let xd = ins[0].data();
            let w = has_w.then(|| ins[1].data());
            let xhat = |gi: usize, j: usize| {
                let (m, r) = stats[gi];
                ((xd[gi * len + j] as f64 - m) * r) as f32
            };
            let gx = needs[0].then(|| {
                let mut gx = vec![0.0f32; xd.len()];
                let run = |gi: usize, out: &mut [f32]| {
                    let n = len as f64;
                    let (mut s1, mut s2) = (0.0f64, 0.0f64);
                    for j in 0..len {
                        let gh = g[gi * len + j] * w.map_or(1.0, |w| w[lay.channel(gi, j)]);
                        s1 += gh as f64;
                        s2 += gh as f64 * xhat(gi, j) as f64;
                    }
                    let r = stats[gi].1;
                    for (j, o) in out.iter_mut().enumerate() {
                        let gh = g[gi * len + j] * w.map_or(1.0, |w| w[lay.channel(gi, j)]);
                        *o = ((n * gh as f64 - s1 - xhat(gi, j) as f64 * s2) * r / n) as f32;
                    }
                };
                if xd.len() >= 1 << 15 && len > 0 {
                    gx.par_chunks_mut(len)
                        .enumerate()
                        .for_each(|(gi, o)| run(gi, o));
                } else if len > 0 {
                    gx.chunks_mut(len)
                        .enumerate()
                        .for_each(|(gi, o)| run(gi, o));
                }
                gx
            });
            let mut grads = vec![gx];
            let need_w = has_w && needs[1];
            let need_b = has_b && needs[if has_w { 2 } else { 1 }];
            let (mut gw, mut gb) = (vec![0.0f64; channels], vec![0.0f64; channels]);
            if need_w || need_b {
                for gi in 0..lay.groups {
                    for j in 0..len {
                        let c = lay.channel(gi, j);
                        let gv = g[gi * len + j] as f64;
                        if need_w {
                            gw[c] += gv * xhat(gi, j) as f64;
                        }
                        gb[c] += gv;
                    }
                }
            }
            let to32 = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
            if has_w {
                grads.push(need_w.then(|| to32(gw)));
            }
            if has_b {
                grads.push(need_b.then(|| to32(gb)));
            }
            Ok(grads)
        }),
    )
}

fn check_affine(op: &'static str, t: Option<&Tensor>, what: &str, dims: &[usize]) -> Result<()> {
    if let Some(t) = t
        && t.dims() != dims
    {
        return shape_err(
            op,
            format!("{what} {} does not fit; expects {dims:?}", t.shape()),
        );
    }
    Ok(())
}

fn check_eps(op: &'static str, eps: f32) -> Result<()> {
    if eps.is_nan() || eps < 0.0 || eps.is_infinite() {
        return arg_err(op, format!("eps must be finite and ≥ 0, got {eps}"));
    }
    Ok(())
}

/// The result of a batch-norm forward in training mode.
#[derive(Debug, Clone)]
pub struct BatchNormOutput {
    /// The normalised (and affine-transformed) output.
    pub output: Tensor,
    /// The per-channel batch mean.
    pub mean: Vec<f32>,
    /// The per-channel unbiased batch variance (Σ(x − μ)²/(n − 1)), what PyTorch folds into
    /// `running_var`.
    pub var_unbiased: Vec<f32>,
}

impl Tensor {
    /// Layer normalisation over the trailing dims `normalized_shape` (PyTorch `layer_norm`):
    /// y = (x − μ)/√(σ² + ε)·γ + β with biased variance; `weight` γ and `bias` β have shape
    /// `normalized_shape`.
    pub fn layer_norm(
        &self,
        normalized_shape: &[usize],
        weight: Option<&Tensor>,
        bias: Option<&Tensor>,
        eps: f32,
    ) -> Result<Tensor> {
        let op = "layer_norm";
        check_eps(op, eps)?;
        let r = normalized_shape.len();
        if r == 0 || r > self.rank() || &self.dims()[self.rank() - r..] != normalized_shape {
            return shape_err(
                op,
                format!(
                    "normalized shape {normalized_shape:?} is not a suffix of input {}",
                    self.shape
                ),
            );
        }
        check_affine(op, weight, "weight", normalized_shape)?;
        check_affine(op, bias, "bias", normalized_shape)?;
        let len: usize = normalized_shape.iter().product();
        let lay = Layout {
            groups: self.numel() / len.max(1),
            len,
            groups_per_sample: 1,
            channels_per_group: 0,
            spatial: 1,
        };
        Ok(contiguous_norm(self, weight, bias, eps, lay, op))
    }

    /// Group normalisation (PyTorch `group_norm`): input `[B, C, *]`, the C channels split into
    /// `groups` groups normalised separately over their channels and positions; per-channel
    /// `weight` and `bias` `[C]`.
    pub fn group_norm(
        &self,
        groups: usize,
        weight: Option<&Tensor>,
        bias: Option<&Tensor>,
        eps: f32,
    ) -> Result<Tensor> {
        let op = "group_norm";
        check_eps(op, eps)?;
        if self.rank() < 2 {
            return shape_err(op, format!("expects [B, C, *], got {}", self.shape));
        }
        let c = self.shape[1];
        if groups == 0 || !c.is_multiple_of(groups) {
            return arg_err(
                op,
                format!("{c} channels do not split into {groups} groups"),
            );
        }
        check_affine(op, weight, "weight", &[c])?;
        check_affine(op, bias, "bias", &[c])?;
        let spatial: usize = self.dims()[2..].iter().product();
        let cpg = c / groups;
        let lay = Layout {
            groups: self.shape[0] * groups,
            len: cpg * spatial,
            groups_per_sample: groups,
            channels_per_group: cpg,
            spatial: spatial.max(1),
        };
        Ok(contiguous_norm(self, weight, bias, eps, lay, op))
    }

    /// Batch normalisation with batch statistics (training mode) over `[B, C, *]`: per
    /// channel, y = (x − μ_B)/√(σ²_B + ε)·γ + β with the biased batch variance. Returns the
    /// output together with the batch mean and unbiased variance for the running statistics
    /// (see [`BatchNorm2d`](crate::nn::BatchNorm2d)). Needs more than one value per channel.
    pub fn batch_norm_train(
        &self,
        weight: Option<&Tensor>,
        bias: Option<&Tensor>,
        eps: f32,
    ) -> Result<BatchNormOutput> {
        let op = "batch_norm";
        check_eps(op, eps)?;
        if self.rank() < 2 {
            return shape_err(op, format!("expects [B, C, *], got {}", self.shape));
        }
        let (b, c) = (self.shape[0], self.shape[1]);
        check_affine(op, weight, "weight", &[c])?;
        check_affine(op, bias, "bias", &[c])?;
        let s: usize = self.dims()[2..].iter().product();
        let n = b * s;
        if n < 2 {
            return arg_err(
                op,
                format!(
                    "expected more than 1 value per channel when training, got input {}",
                    self.shape
                ),
            );
        }
        // Gather each channel contiguously ([C, B·S]) and reuse the contiguous kernel.
        let xt = crate::ops::conv::to_channel_major(self.data(), b, c, s);
        let mut mean = vec![0.0f32; c];
        let mut var_u = vec![0.0f32; c];
        for ci in 0..c {
            let (m, _, v) = stats(&xt[ci * n..(ci + 1) * n], eps as f64);
            mean[ci] = m as f32;
            var_u[ci] = (v * n as f64 / (n - 1) as f64) as f32;
        }
        let xt = Tensor::from_parts(xt, crate::shape::Shape::from_known(&[1, c, n]));
        let xt = if self.tracks_grad() && crate::is_grad_enabled() {
            self.permute_channels_first_tracked(&xt)?
        } else {
            xt
        };
        let lay = Layout {
            groups: c,
            len: n,
            groups_per_sample: c,
            channels_per_group: 1,
            spatial: n,
        };
        let yt = contiguous_norm(&xt, weight, bias, eps, lay, op);
        let output = yt.channels_first_back(b, c, s, self.shape)?;
        Ok(BatchNormOutput {
            output,
            mean,
            var_unbiased: var_u,
        })
    }

    /// Batch normalisation with given statistics (evaluation mode) over `[B, C, *]`:
    /// y = (x − mean)/√(var + ε)·γ + β per channel.
    pub fn batch_norm_eval(
        &self,
        mean: &Tensor,
        var: &Tensor,
        weight: Option<&Tensor>,
        bias: Option<&Tensor>,
        eps: f32,
    ) -> Result<Tensor> {
        let op = "batch_norm";
        check_eps(op, eps)?;
        if self.rank() < 2 {
            return shape_err(op, format!("expects [B, C, *], got {}", self.shape));
        }
        let c = self.shape[1];
        for (what, t) in [
            ("running_mean", Some(mean)),
            ("running_var", Some(var)),
            ("weight", weight),
            ("bias", bias),
        ] {
            check_affine(op, t, what, &[c])?;
        }
        // y = x·scale + shift with scale = γ/√(var + ε), shift = β − mean·scale: two broadcast
        // ops keep the gradient with respect to x, γ and β exact and simple.
        let mut shape = vec![1usize; self.rank()];
        shape[1] = c;
        let inv: Vec<f32> = var.data().iter().map(|&v| 1.0 / (v + eps).sqrt()).collect();
        let inv = Tensor::from_vec(inv, &[c])?;
        let scale = match weight {
            Some(w) => w.mul(&inv)?,
            None => inv,
        };
        let shift = mean.detach().mul(&scale)?.neg()?;
        let shift = match bias {
            Some(b) => shift.add(b)?,
            None => shift,
        };
        self.mul(&scale.reshape(&shape)?)?
            .add(&shift.reshape(&shape)?)
    }

    /// `[B, C, *]` viewed as `[1, C, B·S]` with a gradient path back to `self` (internal).
    fn permute_channels_first_tracked(&self, plain: &Tensor) -> Result<Tensor> {
        let (b, c) = (self.shape[0], self.shape[1]);
        let s = self.numel() / (b * c).max(1);
        Ok(Tensor::from_op_shared(
            plain.data.clone(),
            plain.shape,
            "channels_first",
            vec![self.clone()],
            Box::new(move |g, _, _| {
                // g is [C, B·S]; back to [B, C, S].
                let mut out = vec![0.0f32; g.len()];
                for bi in 0..b {
                    for ci in 0..c {
                        out[(bi * c + ci) * s..(bi * c + ci + 1) * s]
                            .copy_from_slice(&g[(ci * b + bi) * s..(ci * b + bi) * s + s]);
                    }
                }
                Ok(vec![Some(out)])
            }),
        ))
    }

    /// `[1, C, B·S]` back to `[B, C, *]` (internal; the inverse of the above).
    fn channels_first_back(
        &self,
        b: usize,
        c: usize,
        s: usize,
        shape: crate::shape::Shape,
    ) -> Result<Tensor> {
        let g = self.data();
        let mut out = vec![0.0f32; g.len()];
        for bi in 0..b {
            for ci in 0..c {
                out[(bi * c + ci) * s..(bi * c + ci + 1) * s]
                    .copy_from_slice(&g[(ci * b + bi) * s..(ci * b + bi) * s + s]);
            }
        }
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(out, shape));
        }
        Ok(Tensor::from_op(
            out,
            shape,
            "channels_last_back",
            vec![self.clone()],
            Box::new(move |gy, _, _| {
                Ok(vec![Some(crate::ops::conv::to_channel_major(gy, b, c, s))])
            }),
        ))
    }
}
