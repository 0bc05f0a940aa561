//! Normalisation: layer norm, group norm and batch norm, each one fused op with an analytic
//! backward.
//!
//! With x̂ = (x − μ)/√(σ² + ε) over a group of n elements and ĝ = g·γ (the output gradient
//! times the scale), the input gradient is
//! `dx = (ĝ − Σĝ/n − x̂·Σ(ĝ·x̂)/n) / √(σ² + ε)`; dγ = Σ g·x̂ and dβ = Σ g over every element
//! that shares the channel. Statistics accumulate in f64.
//!
//! GroupNorm and BatchNorm work in place on the `[B, C, S]` layout: a group is a set of
//! (sample, channel) planes (consecutive channels of one sample for GroupNorm, one channel of
//! every sample for BatchNorm). Statistics are computed per group, outputs and input
//! gradients per plane, both spread over threads; the per-channel sums for dγ and dβ are
//! added in plane order, so results do not depend on scheduling.

use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::tensor::Tensor;
use rayon::prelude::*;
use std::sync::Arc;

/// Which (sample, channel) planes of a `[B, C, S]` tensor form one normalisation group.
#[derive(Clone, Copy)]
enum Grouping {
    /// GroupNorm / LayerNorm-as-one-group: group `b·G + g` is the `C/G` consecutive planes
    /// `b·C + g·C/G …` (contiguous memory).
    Consecutive { groups: usize },
    /// BatchNorm: group `c` is the planes `b·C + c` for every b (strided).
    PerChannel,
}

/// The layout of a channel normalisation over `[b, c, s]`.
#[derive(Clone, Copy)]
struct Planes {
    b: usize,
    c: usize,
    s: usize,
    grouping: Grouping,
}

impl Planes {
    fn group_count(&self) -> usize {
        match self.grouping {
            Grouping::Consecutive { groups } => self.b * groups,
            Grouping::PerChannel => self.c,
        }
    }
    fn planes_per_group(&self) -> usize {
        match self.grouping {
            Grouping::Consecutive { groups } => self.c / groups,
            Grouping::PerChannel => self.b,
        }
    }
    /// The t-th plane of group gi.
    fn plane(&self, gi: usize, t: usize) -> usize {
        match self.grouping {
            Grouping::Consecutive { groups } => {
                let cpg = self.c / groups;
                (gi / groups) * self.c + (gi % groups) * cpg + t
            }
            Grouping::PerChannel => t * self.c + gi,
        }
    }
    /// The group of plane p.
    fn group_of(&self, p: usize) -> usize {
        match self.grouping {
            Grouping::Consecutive { groups } => {
                let cpg = self.c / groups;
                (p / self.c) * groups + (p % self.c) / cpg
            }
            Grouping::PerChannel => p % self.c,
        }
    }
    fn elems_per_group(&self) -> usize {
        self.planes_per_group() * self.s
    }
}

/// Runs `f(index, item)` over a mutable slice, on threads when `par`.
fn for_each_mut<T: Send>(items: &mut [T], par: bool, f: impl Fn(usize, &mut T) + Sync + Send) {
    if par {
        items.par_iter_mut().enumerate().for_each(|(i, t)| f(i, t));
    } else {
        items.iter_mut().enumerate().for_each(|(i, t)| f(i, t));
    }
}

/// Runs `f(index, chunk)` over `len`-sized chunks, on threads when `par`.
fn for_each_chunk(
    data: &mut [f32],
    len: usize,
    par: bool,
    f: impl Fn(usize, &mut [f32]) + Sync + Send,
) {
    if len == 0 {
        return;
    }
    if par {
        data.par_chunks_mut(len)
            .enumerate()
            .for_each(|(i, c)| f(i, c));
    } else {
        data.chunks_mut(len).enumerate().for_each(|(i, c)| f(i, c));
    }
}

/// Channel normalisation (GroupNorm, BatchNorm): statistics per group of planes, affine per
/// channel. Returns the op output and, per group, (mean, 1/√(var + ε), biased var).
fn plane_norm(
    x: &Tensor,
    weight: Option<&Tensor>,
    bias: Option<&Tensor>,
    eps: f32,
    lay: Planes,
    name: &'static str,
    relu: bool,
) -> (Tensor, Vec<(f64, f64, f64)>) {
    let xd = x.data();
    let (s, ng, ppg) = (lay.s, lay.group_count(), lay.planes_per_group());
    let par = xd.len() >= 1 << 15;
    let mut stats = vec![(0.0f64, 0.0f64, 0.0f64); ng];
    for_each_mut(&mut stats, par, |gi, st| {
        let n = (ppg * s).max(1) as f64;
        // Per plane in LANES interleaved f64 accumulators (a single running sum ran one
        // addition at a time), planes added in order.
        let mut sum = 0.0f64;
        for t in 0..ppg {
            let p = lay.plane(gi, t);
            sum += lane_sum(&xd[p * s..(p + 1) * s], |v| v as f64);
        }
        let mean = sum / n;
        let mut sq = 0.0f64;
        for t in 0..ppg {
            let p = lay.plane(gi, t);
            sq += lane_sum(&xd[p * s..(p + 1) * s], |v| (v as f64 - mean).powi(2));
        }
        let var = sq / n;
        *st = (mean, 1.0 / (var + eps as f64).sqrt(), var);
    });
    let (w, b) = (weight.map(|t| t.data()), bias.map(|t| t.data()));
    // y = x·a + d per plane with a = γ·rstd, d = β − mean·a (then max(·, 0) when fused with a
    // ReLU); the backward pass recomputes the same a, d and x·a + d for the ReLU's mask.
    let affine =
        move |stats: &[(f64, f64, f64)], w: Option<&[f32]>, b: Option<&[f32]>, p: usize| {
            let (mean, rstd, _) = stats[lay.group_of(p)];
            let c = p % lay.c;
            let a = (rstd * w.map_or(1.0, |w| w[c] as f64)) as f32;
            let d = (b.map_or(0.0, |b| b[c] as f64) - mean * a as f64) as f32;
            (a, d)
        };
    let mut y = vec![0.0f32; xd.len()];
    for_each_chunk(&mut y, s, par, |p, out| {
        let (a, d) = affine(&stats, w, b, p);
        let src = &xd[p * s..(p + 1) * s];
        if relu {
            for (o, &v) in out.iter_mut().zip(src) {
                let z = v * a + d;
                *o = if z > 0.0 { z } else { 0.0 };
            }
        } else {
            for (o, &v) in out.iter_mut().zip(src) {
                *o = v * a + d;
            }
        }
    });
    let mut inputs = vec![x];
    inputs.extend(weight);
    inputs.extend(bias);
    if !tracking(&inputs) {
        return (Tensor::from_parts(y, x.shape), stats);
    }
    let (has_w, has_b) = (weight.is_some(), bias.is_some());
    let saved = Arc::new(
        stats
            .iter()
            .map(|&(m, r, _)| (m as f32, r as f32))
            .collect::<Vec<_>>(),
    );
    let full_stats = relu.then(|| stats.clone());
    let out = Tensor::from_op(
        y,
        x.shape,
        name,
        inputs.into_iter().cloned().collect(),
        Box::new(move |g, ins, needs| {
            let xd = ins[0].data();
            let w = has_w.then(|| ins[1].data());
            let planes = lay.b * lay.c;
            // With a fused ReLU, g passes where the pre-activation x·a + d is positive: masked
            // once here, then the normalisation's backward as without it.
            let b_in = has_b.then(|| ins[if has_w { 2 } else { 1 }].data());
            let g_masked = full_stats.as_deref().map(|st| {
                let mut gm = vec![0.0f32; g.len()];
                for_each_chunk(&mut gm, s, par, |p, out| {
                    let (a, d) = affine(st, w, b_in, p);
                    let (gp, xp) = (&g[p * s..(p + 1) * s], &xd[p * s..(p + 1) * s]);
                    for ((o, &gv), &xv) in out.iter_mut().zip(gp).zip(xp) {
                        *o = if xv * a + d > 0.0 { gv } else { 0.0 };
                    }
                });
                gm
            });
            let g = g_masked.as_deref().unwrap_or(g);
            // Per plane: Σ g·x̂ and Σ g (for dγ, dβ), and Σ ĝ, Σ ĝ·x̂ with ĝ = g·γ.
            let mut sums = vec![[0.0f64; 4]; planes];
            for_each_mut(&mut sums, par, |p, acc| {
                let (m, r) = saved[lay.group_of(p)];
                let wc = w.map_or(1.0, |w| w[p % lay.c]);
                let (sgx, sg) = lane_sum2(&g[p * s..(p + 1) * s], &xd[p * s..(p + 1) * s], m, r);
                *acc = [sgx, sg, sg * wc as f64, sgx * wc as f64];
            });
            let gx = needs[0].then(|| {
                // Group sums of ĝ and ĝ·x̂, added over the group's planes in order.
                let n = lay.elems_per_group() as f64;
                let coef: Vec<(f32, f32)> = (0..lay.group_count())
                    .map(|gi| {
                        let (mut s1, mut s2) = (0.0f64, 0.0f64);
                        for t in 0..lay.planes_per_group() {
                            let a = sums[lay.plane(gi, t)];
                            s1 += a[2];
                            s2 += a[3];
                        }
                        ((s1 / n) as f32, (s2 / n) as f32)
                    })
                    .collect();
                let mut gx = vec![0.0f32; xd.len()];
                for_each_chunk(&mut gx, s, par, |p, out| {
                    let gi = lay.group_of(p);
                    let (m, r) = saved[gi];
                    let (c1, c2) = coef[gi];
                    let wc = w.map_or(1.0, |w| w[p % lay.c]);
                    let (gp, xp) = (&g[p * s..(p + 1) * s], &xd[p * s..(p + 1) * s]);
                    for ((o, &gv), &xv) in out.iter_mut().zip(gp).zip(xp) {
                        let xh = (xv - m) * r;
                        *o = r * (gv * wc - c1 - xh * c2);
                    }
                });
                gx
            });
            let per_channel = |k: usize| -> Vec<f32> {
                let mut acc = vec![0.0f64; lay.c];
                for (p, a) in sums.iter().enumerate() {
                    acc[p % lay.c] += a[k];
                }
                acc.into_iter().map(|v| v as f32).collect()
            };
            let mut grads = vec![gx];
            if has_w {
                grads.push(needs[1].then(|| per_channel(0)));
            }
            if has_b {
                grads.push(needs[if has_w { 2 } else { 1 }].then(|| per_channel(1)));
            }
            Ok(grads)
        }),
    );
    (out, stats)
}

/// Layer normalisation over rows of `d` contiguous elements, affine per position.
/// Lanes of the f64 row sums below: independent accumulators that vectorise (a single running
/// f64 sum cannot be reordered, so it ran one addition at a time).
pub(crate) const LANES: usize = 8;

/// `Σ f(row[j])` in f64 over [`LANES`] interleaved accumulators, folded in a fixed order.
#[inline]
pub(crate) fn lane_sum(row: &[f32], f: impl Fn(f32) -> f64) -> f64 {
    let mut acc = [0.0f64; LANES];
    let chunks = row.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f(v);
        }
    }
    for (a, &v) in acc.iter_mut().zip(rest) {
        *a += f(v);
    }
    fold_lanes(&acc)
}

/// `(Σ g·x̂, Σ g)` in f64 with x̂ = (x − m)·r (products in f32), each over [`LANES`]
/// interleaved accumulators folded as in [`lane_sum`].
#[inline]
fn lane_sum2(g: &[f32], x: &[f32], m: f32, r: f32) -> (f64, f64) {
    let (mut a, mut b) = ([0.0f64; LANES], [0.0f64; LANES]);
    let (gc, xc) = (g.chunks_exact(LANES), x.chunks_exact(LANES));
    let (gr, xr) = (gc.remainder(), xc.remainder());
    for (gs, xs) in gc.zip(xc) {
        for l in 0..LANES {
            a[l] += (gs[l] * ((xs[l] - m) * r)) as f64;
            b[l] += gs[l] as f64;
        }
    }
    for (l, (&gv, &xv)) in gr.iter().zip(xr).enumerate() {
        a[l] += (gv * ((xv - m) * r)) as f64;
        b[l] += gv as f64;
    }
    (fold_lanes(&a), fold_lanes(&b))
}

/// The accumulators pairwise, in a fixed order.
#[inline]
pub(crate) fn fold_lanes(acc: &[f64; LANES]) -> f64 {
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]))
}

fn row_norm(
    x: &Tensor,
    weight: Option<&Tensor>,
    bias: Option<&Tensor>,
    eps: f32,
    d: usize,
) -> Tensor {
    let xd = x.data();
    let rows = xd.len() / d.max(1);
    let par = xd.len() >= 1 << 15;
    let mut stats = vec![(0.0f32, 0.0f32); rows];
    for_each_mut(&mut stats, par, |r, st| {
        let row = &xd[r * d..(r + 1) * d];
        let n = d.max(1) as f64;
        let mean = lane_sum(row, |v| v as f64) / n;
        let var = lane_sum(row, |v| (v as f64 - mean).powi(2)) / n;
        *st = (mean as f32, (1.0 / (var + eps as f64).sqrt()) as f32);
    });
    let (w, b) = (weight.map(|t| t.data()), bias.map(|t| t.data()));
    let mut y = vec![0.0f32; xd.len()];
    for_each_chunk(&mut y, d, par, |r, out| {
        let (m, rs) = stats[r];
        let row = &xd[r * d..(r + 1) * d];
        // One loop per affine case, so that each is a plain vectorisable loop.
        match (w, b) {
            (Some(w), Some(b)) => {
                for (((o, &v), &w), &b) in out.iter_mut().zip(row).zip(w).zip(b) {
                    *o = (v - m) * rs * w + b;
                }
            }
            (Some(w), None) => {
                for ((o, &v), &w) in out.iter_mut().zip(row).zip(w) {
                    *o = (v - m) * rs * w;
                }
            }
            (None, Some(b)) => {
                for ((o, &v), &b) in out.iter_mut().zip(row).zip(b) {
                    *o = (v - m) * rs + b;
                }
            }
            (None, None) => {
                for (o, &v) in out.iter_mut().zip(row) {
                    *o = (v - m) * rs;
                }
            }
        }
    });
    let mut inputs = vec![x];
    inputs.extend(weight);
    inputs.extend(bias);
    if !tracking(&inputs) {
        return Tensor::from_parts(y, x.shape);
    }
    let (has_w, has_b) = (weight.is_some(), bias.is_some());
    let stats = Arc::new(stats);
    Tensor::from_op(
        y,
        x.shape,
        "layer_norm",
        inputs.into_iter().cloned().collect(),
        Box::new(move |g, ins, needs| {
            let xd = ins[0].data();
            let w = has_w.then(|| ins[1].data());
            let gx = needs[0].then(|| {
                let mut gx = vec![0.0f32; xd.len()];
                for_each_chunk(&mut gx, d, par, |r, out| {
                    let (m, rs) = stats[r];
                    let (gr, xr) = (&g[r * d..(r + 1) * d], &xd[r * d..(r + 1) * d]);
                    // ĝ = g·w into `out` first (one vectorisable pass), then the two row sums
                    // over LANES interleaved accumulators (element j into lane j mod LANES, in
                    // order: the sums of the plain per-element loop, bit for bit).
                    match w {
                        Some(w) => {
                            for ((o, &gv), &wv) in out.iter_mut().zip(gr).zip(w) {
                                *o = gv * wv;
                            }
                        }
                        None => out.copy_from_slice(gr),
                    }
                    let (mut s1l, mut s2l) = ([0.0f64; LANES], [0.0f64; LANES]);
                    let mut lane_pass = |gh: &[f32], xs: &[f32]| {
                        for (i, (&gv, &xv)) in gh.iter().zip(xs).enumerate() {
                            s1l[i] += gv as f64;
                            s2l[i] += (gv * ((xv - m) * rs)) as f64;
                        }
                    };
                    let mut gc = out.chunks_exact(LANES);
                    let mut xc = xr.chunks_exact(LANES);
                    for (gh, xs) in (&mut gc).zip(&mut xc) {
                        lane_pass(gh, xs);
                    }
                    lane_pass(gc.remainder(), xc.remainder());
                    let (s1, s2) = (fold_lanes(&s1l), fold_lanes(&s2l));
                    let (c1, c2) = ((s1 / d as f64) as f32, (s2 / d as f64) as f32);
                    for (o, &xv) in out.iter_mut().zip(xr) {
                        *o = rs * (*o - c1 - (xv - m) * rs * c2);
                    }
                });
                gx
            });
            let need_w = has_w && needs[1];
            let need_b = has_b && needs[if has_w { 2 } else { 1 }];
            let (mut gw, mut gb) = (vec![0.0f64; d], vec![0.0f64; d]);
            if need_w || need_b {
                for (r, &(m, rs)) in stats.iter().enumerate() {
                    let (gr, xr) = (&g[r * d..(r + 1) * d], &xd[r * d..(r + 1) * d]);
                    for (((a, c), &gv), &xv) in gw.iter_mut().zip(gb.iter_mut()).zip(gr).zip(xr) {
                        *a += (gv * ((xv - m) * rs)) as f64;
                        *c += gv as f64;
                    }
                }
            }
            let to32 = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
            let mut grads = vec![gx];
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
        Ok(row_norm(self, weight, bias, eps, len))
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
        let lay = Planes {
            b: self.shape[0],
            c,
            s: spatial,
            grouping: Grouping::Consecutive { groups },
        };
        Ok(plane_norm(self, weight, bias, eps, lay, op, false).0)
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
        self.batch_norm_train_impl(weight, bias, eps, false)
    }

    /// [`batch_norm_train`](Tensor::batch_norm_train) followed by ReLU, as one op (one pass
    /// less over the activation each way; ResNet's norm → ReLU): the same output, statistics
    /// and gradients as `batch_norm_train(..)?.output.relu()`, bit for bit except that a zero
    /// gradient may differ in sign.
    pub fn batch_norm_train_relu(
        &self,
        weight: Option<&Tensor>,
        bias: Option<&Tensor>,
        eps: f32,
    ) -> Result<BatchNormOutput> {
        self.batch_norm_train_impl(weight, bias, eps, true)
    }

    fn batch_norm_train_impl(
        &self,
        weight: Option<&Tensor>,
        bias: Option<&Tensor>,
        eps: f32,
        relu: bool,
    ) -> Result<BatchNormOutput> {
        let op = if relu {
            "batch_norm_relu"
        } else {
            "batch_norm"
        };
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
        let lay = Planes {
            b,
            c,
            s,
            grouping: Grouping::PerChannel,
        };
        let (output, stats) = plane_norm(self, weight, bias, eps, lay, op, relu);
        let mean = stats.iter().map(|st| st.0 as f32).collect();
        let var_unbiased = stats
            .iter()
            .map(|st| (st.2 * n as f64 / (n - 1) as f64) as f32)
            .collect();
        Ok(BatchNormOutput {
            output,
            mean,
            var_unbiased,
        })
    }

    /// Batch normalisation with given statistics (evaluation mode) over `[B, C, *]`:
    /// y = (x − mean)/√(var + ε)·γ + β per channel. Differentiable in x, γ and β (the
    /// statistics are treated as constants).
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
        // y = x·a[c] + d[c] with a = γ/√(var + ε), d = β − mean·a, in one pass per plane.
        let (b, s) = (self.shape[0], self.dims()[2..].iter().product::<usize>());
        let rstd: Vec<f32> = var.data().iter().map(|&v| 1.0 / (v + eps).sqrt()).collect();
        let md = mean.data().to_vec();
        let a: Vec<f32> = (0..c)
            .map(|ci| rstd[ci] * weight.map_or(1.0, |w| w.data()[ci]))
            .collect();
        let d: Vec<f32> = (0..c)
            .map(|ci| bias.map_or(0.0, |b| b.data()[ci]) - md[ci] * a[ci])
            .collect();
        let xd = self.data();
        let par = xd.len() >= 1 << 15;
        let mut y = vec![0.0f32; xd.len()];
        for_each_chunk(&mut y, s, par, |p, out| {
            let ci = p % c;
            for (o, &v) in out.iter_mut().zip(&xd[p * s..(p + 1) * s]) {
                *o = v * a[ci] + d[ci];
            }
        });
        let mut inputs = vec![self];
        inputs.extend(weight);
        inputs.extend(bias);
        if !tracking(&inputs) {
            return Ok(Tensor::from_parts(y, self.shape));
        }
        let (has_w, has_b) = (weight.is_some(), bias.is_some());
        Ok(Tensor::from_op(
            y,
            self.shape,
            op,
            inputs.into_iter().cloned().collect(),
            Box::new(move |g, ins, needs| {
                let xd = ins[0].data();
                let gx = needs[0].then(|| {
                    let mut gx = vec![0.0f32; g.len()];
                    for_each_chunk(&mut gx, s, par, |p, out| {
                        let ai = a[p % c];
                        for (o, &gv) in out.iter_mut().zip(&g[p * s..(p + 1) * s]) {
                            *o = gv * ai;
                        }
                    });
                    gx
                });
                // dγ = Σ g·(x − mean)·rstd, dβ = Σ g, per channel over every sample.
                let (mut gw, mut gb) = (vec![0.0f64; c], vec![0.0f64; c]);
                for p in 0..b * c {
                    let ci = p % c;
                    for (&gv, &xv) in g[p * s..(p + 1) * s].iter().zip(&xd[p * s..(p + 1) * s]) {
                        gw[ci] += (gv * ((xv - md[ci]) * rstd[ci])) as f64;
                        gb[ci] += gv as f64;
                    }
                }
                let to32 = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
                let mut grads = vec![gx];
                if has_w {
                    grads.push(needs[1].then(|| to32(gw)));
                }
                if has_b {
                    grads.push(needs[if has_w { 2 } else { 1 }].then(|| to32(gb)));
                }
                Ok(grads)
            }),
        ))
    }
}
