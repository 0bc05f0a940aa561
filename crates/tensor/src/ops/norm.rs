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
    /// BatchNorm: group `c` is the planes `b·C + c` for every b (strided). Training-mode
    /// BatchNorm runs [`batch_norm_channels`] (the same arithmetic, looped by channel and by
    /// sample); the tests keep this path as its reference.
    #[cfg_attr(not(test), allow(dead_code))]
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
            Ok(with_affine_grads(gx, needs, has_w, has_b, per_channel))
        }),
    );
    (out, stats)
}

/// The input gradient followed by those of the present affine parameters (`per_channel(0)`
/// for γ, `per_channel(1)` for β, each only when asked for): a normalisation's backward result.
fn with_affine_grads(
    gx: Option<Vec<f32>>,
    needs: &[bool],
    has_w: bool,
    has_b: bool,
    per_channel: impl Fn(usize) -> Vec<f32>,
) -> Vec<Option<Vec<f32>>> {
    let mut grads = vec![gx];
    if has_w {
        grads.push(needs[1].then(|| per_channel(0)));
    }
    if has_b {
        grads.push(needs[if has_w { 2 } else { 1 }].then(|| per_channel(1)));
    }
    grads
}

/// Training-mode BatchNorm over `[b, c, s]` (`lay` with [`Grouping::PerChannel`]): the
/// arithmetic of [`plane_norm`] in the same order, so the same bits, but statistics and
/// per-channel sums looped channel by channel and the elementwise passes sample by sample
/// (`c·s` contiguous values each) with per-channel coefficients computed once, all of it
/// dispatched to the CPU's vector width. (Per plane, a `[128, 128, 2, 2]` activation is 16 384
/// planes of four values, and the per-plane bookkeeping cost more than the arithmetic.)
fn batch_norm_channels(
    x: &Tensor,
    weight: Option<&Tensor>,
    bias: Option<&Tensor>,
    eps: f32,
    lay: Planes,
    name: &'static str,
    relu: bool,
) -> (Tensor, Vec<(f64, f64, f64)>) {
    let xd = x.data();
    let (b, c, s) = (lay.b, lay.c, lay.s);
    let row = c * s;
    let par = xd.len() >= 1 << 15 && rayon::current_num_threads() > 1;
    let mut stats = vec![(0.0f64, 0.0f64, 0.0f64); c];
    for_each_mut(&mut stats, par, |ci, st| {
        bn_channel_stats(xd, b, c, s, ci, eps, st)
    });
    let (w, bs) = (weight.map(|t| t.data()), bias.map(|t| t.data()));
    // a = γ·rstd, d = β − mean·a per channel, as plane_norm's `affine`.
    let (a, d): (Vec<f32>, Vec<f32>) = stats
        .iter()
        .enumerate()
        .map(|(ci, &(mean, rstd, _))| {
            let a = (rstd * w.map_or(1.0, |w| w[ci] as f64)) as f32;
            (
                a,
                (bs.map_or(0.0, |b| b[ci] as f64) - mean * a as f64) as f32,
            )
        })
        .unzip();
    let mut y = vec![0.0f32; xd.len()];
    for_each_chunk(&mut y, row, par, |t, out| {
        bn_affine_rows(&xd[t * row..(t + 1) * row], s, &a, &d, relu, out)
    });
    let mut inputs = vec![x];
    inputs.extend(weight);
    inputs.extend(bias);
    if !tracking(&inputs) {
        return (Tensor::from_parts(y, x.shape), stats);
    }
    let (has_w, has_b) = (weight.is_some(), bias.is_some());
    let saved: Vec<(f32, f32)> = stats
        .iter()
        .map(|&(m, r, _)| (m as f32, r as f32))
        .collect();
    let out = Tensor::from_op(
        y,
        x.shape,
        name,
        inputs.into_iter().cloned().collect(),
        Box::new(move |g, ins, needs| {
            let xd = ins[0].data();
            let wc: Vec<f32> = match has_w {
                true => ins[1].data().to_vec(),
                false => vec![1.0; c],
            };
            // With a fused ReLU, g passes where the pre-activation x·a + d is positive.
            let g_masked = relu.then(|| {
                let mut gm = vec![0.0f32; g.len()];
                for_each_chunk(&mut gm, row, par, |t, out| {
                    let r = t * row..(t + 1) * row;
                    bn_mask_rows(&g[r.clone()], &xd[r], s, &a, &d, out)
                });
                gm
            });
            let g = g_masked.as_deref().unwrap_or(g);
            // Per channel over its planes in sample order: Σ g·x̂, Σ g, Σ ĝ, Σ ĝ·x̂ (ĝ = g·γ).
            let mut sums = vec![[0.0f64; 4]; c];
            for_each_mut(&mut sums, par, |ci, acc| {
                let (m, r) = saved[ci];
                bn_channel_sums(g, xd, [b, c, s, ci], m, r, wc[ci], acc)
            });
            let gx = needs[0].then(|| {
                let n = (b * s) as f64;
                let coef: Vec<[f32; 5]> = (0..c)
                    .map(|ci| {
                        let (m, r) = saved[ci];
                        let (c1, c2) = ((sums[ci][2] / n) as f32, (sums[ci][3] / n) as f32);
                        [m, r, c1, c2, wc[ci]]
                    })
                    .collect();
                let mut gx = vec![0.0f32; xd.len()];
                for_each_chunk(&mut gx, row, par, |t, out| {
                    let r = t * row..(t + 1) * row;
                    bn_input_grad_rows(&g[r.clone()], &xd[r], s, &coef, out)
                });
                gx
            });
            let per_channel = |k: usize| sums.iter().map(|a| a[k] as f32).collect::<Vec<f32>>();
            Ok(with_affine_grads(gx, needs, has_w, has_b, per_channel))
        }),
    );
    (out, stats)
}

/// Mean, 1/√(var + ε) and the biased variance of channel `ci` of `[b, c, s]`: per plane in
/// [`LANES`] f64 accumulators, planes added in sample order (two passes).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bn_channel_stats_kernel<const FMA: bool>(
    xd: &[f32],
    b: usize,
    c: usize,
    s: usize,
    ci: usize,
    eps: f32,
    out: &mut (f64, f64, f64),
) {
    let plane = |t: usize| &xd[(t * c + ci) * s..(t * c + ci + 1) * s];
    let n = (b * s).max(1) as f64;
    let mut sum = 0.0f64;
    for t in 0..b {
        sum += lane_sum_moment(plane(t), None);
    }
    let mean = sum / n;
    let mut sq = 0.0f64;
    for t in 0..b {
        sq += lane_sum_moment(plane(t), Some(mean));
    }
    let var = sq / n;
    *out = (mean, 1.0 / (var + eps as f64).sqrt(), var);
}

crate::simd_dispatch!(fn bn_channel_stats(xd: &[f32], b: usize, c: usize, s: usize, ci: usize, eps: f32, out: &mut (f64, f64, f64)) => bn_channel_stats_kernel);

/// Channel `ci`'s `[Σ g·x̂, Σ g, Σ g·γ, Σ g·x̂·γ]` (`x̂ = (x − m)·r`) over its planes in sample
/// order, each plane in [`LANES`] f64 accumulators ([`lane_sum2`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bn_channel_sums_kernel<const FMA: bool>(
    g: &[f32],
    xd: &[f32],
    dims: [usize; 4],
    m: f32,
    r: f32,
    wc: f32,
    acc: &mut [f64; 4],
) {
    let [b, c, s, ci] = dims;
    let wv = wc as f64;
    for t in 0..b {
        let p = (t * c + ci) * s..(t * c + ci + 1) * s;
        let (sgx, sg) = lane_sum2(&g[p.clone()], &xd[p], m, r);
        acc[0] += sgx;
        acc[1] += sg;
        acc[2] += sg * wv;
        acc[3] += sgx * wv;
    }
}

crate::simd_dispatch!(fn bn_channel_sums(g: &[f32], xd: &[f32], dims: [usize; 4], m: f32, r: f32, wc: f32, acc: &mut [f64; 4]) => bn_channel_sums_kernel);

/// One sample's `c·s` outputs `x·a[c] + d[c]` (then max(·, 0) when `relu`).
#[inline(always)]
fn bn_affine_rows_kernel<const FMA: bool>(
    src: &[f32],
    s: usize,
    a: &[f32],
    d: &[f32],
    relu: bool,
    out: &mut [f32],
) {
    for (ci, (o, x)) in out.chunks_mut(s).zip(src.chunks(s)).enumerate() {
        let (a, d) = (a[ci], d[ci]);
        if relu {
            for (o, &v) in o.iter_mut().zip(x) {
                let z = v * a + d;
                *o = if z > 0.0 { z } else { 0.0 };
            }
        } else {
            for (o, &v) in o.iter_mut().zip(x) {
                *o = v * a + d;
            }
        }
    }
}

crate::simd_dispatch!(fn bn_affine_rows(src: &[f32], s: usize, a: &[f32], d: &[f32], relu: bool, out: &mut [f32]) => bn_affine_rows_kernel);

/// One sample's output gradient where its pre-activation `x·a[c] + d[c]` is positive, else 0.
#[inline(always)]
fn bn_mask_rows_kernel<const FMA: bool>(
    g: &[f32],
    x: &[f32],
    s: usize,
    a: &[f32],
    d: &[f32],
    out: &mut [f32],
) {
    for (ci, ((o, gp), xp)) in out
        .chunks_mut(s)
        .zip(g.chunks(s))
        .zip(x.chunks(s))
        .enumerate()
    {
        let (a, d) = (a[ci], d[ci]);
        for ((o, &gv), &xv) in o.iter_mut().zip(gp).zip(xp) {
            *o = if xv * a + d > 0.0 { gv } else { 0.0 };
        }
    }
}

crate::simd_dispatch!(fn bn_mask_rows(g: &[f32], x: &[f32], s: usize, a: &[f32], d: &[f32], out: &mut [f32]) => bn_mask_rows_kernel);

/// One sample's input gradient `r·(g·γ − c₁ − x̂·c₂)`, `x̂ = (x − m)·r`, with `coef[c] = [m, r,
/// c₁, c₂, γ]`.
#[inline(always)]
fn bn_input_grad_rows_kernel<const FMA: bool>(
    g: &[f32],
    x: &[f32],
    s: usize,
    coef: &[[f32; 5]],
    out: &mut [f32],
) {
    for (ci, ((o, gp), xp)) in out
        .chunks_mut(s)
        .zip(g.chunks(s))
        .zip(x.chunks(s))
        .enumerate()
    {
        let [m, r, c1, c2, wc] = coef[ci];
        for ((o, &gv), &xv) in o.iter_mut().zip(gp).zip(xp) {
            let xh = (xv - m) * r;
            *o = r * (gv * wc - c1 - xh * c2);
        }
    }
}

crate::simd_dispatch!(fn bn_input_grad_rows(g: &[f32], x: &[f32], s: usize, coef: &[[f32; 5]], out: &mut [f32]) => bn_input_grad_rows_kernel);

/// Layer normalisation over rows of `d` contiguous elements, affine per position.
/// Lanes of the f64 row sums below: independent accumulators that vectorise (a single running
/// f64 sum cannot be reordered, so it ran one addition at a time).
pub(crate) const LANES: usize = 8;

/// `Σ f(row[j])` in f64 over [`LANES`] interleaved accumulators, folded in a fixed order.
#[inline(always)]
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
#[inline(always)]
fn lane_sum2(g: &[f32], x: &[f32], m: f32, r: f32) -> (f64, f64) {
    let (mut a, mut b) = ([0.0f64; LANES], [0.0f64; LANES]);
    let n = g.len().min(x.len());
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if crate::simd::simd_level() == crate::simd::SimdLevel::Avx512 {
        // SAFETY: AVX-512F detected at run time; `n` bounds both slices.
        done = unsafe { lanes2_avx512(&g[..n], &x[..n], m, r, &mut a, &mut b) };
    }
    let (gc, xc) = (
        g[done..n].chunks_exact(LANES),
        x[done..n].chunks_exact(LANES),
    );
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

/// The whole chunks of [`lane_sum2`] in AVX-512 registers: per chunk of [`LANES`] values the
/// f32 products `g·((x − m)·r)` eight at a time, widened to f64 and added to lane `l`, exactly
/// the portable loop's operations (LLVM compiled that loop to scalar code). Adds into `a`, `b`
/// and returns how many values it took (a multiple of [`LANES`]).
///
/// # Safety
/// AVX-512F must be available; `g` and `x` of equal length.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn lanes2_avx512(
    g: &[f32],
    x: &[f32],
    m: f32,
    r: f32,
    a: &mut [f64; LANES],
    b: &mut [f64; LANES],
) -> usize {
    use std::arch::x86_64::*;
    const _: () = assert!(LANES == 8);
    let full = g.len() / LANES * LANES;
    // SAFETY: `a`, `b` hold eight f64 each.
    let (mut va, mut vb) = unsafe { (_mm512_loadu_pd(a.as_ptr()), _mm512_loadu_pd(b.as_ptr())) };
    let (mv, rv) = (_mm256_set1_ps(m), _mm256_set1_ps(r));
    for i in (0..full).step_by(LANES) {
        // SAFETY: i + 8 ≤ full ≤ len of both slices.
        let (gv, xv) = unsafe {
            (
                _mm256_loadu_ps(g.as_ptr().add(i)),
                _mm256_loadu_ps(x.as_ptr().add(i)),
            )
        };
        let p = _mm256_mul_ps(gv, _mm256_mul_ps(_mm256_sub_ps(xv, mv), rv));
        va = _mm512_add_pd(va, _mm512_cvtps_pd(p));
        vb = _mm512_add_pd(vb, _mm512_cvtps_pd(gv));
    }
    // SAFETY: as above.
    unsafe {
        _mm512_storeu_pd(a.as_mut_ptr(), va);
        _mm512_storeu_pd(b.as_mut_ptr(), vb);
    }
    full
}

/// `Σ x` in f64 over [`LANES`] lanes folded as [`lane_sum`] does (`lane_sum(row, |v| v as
/// f64)`), and with `Some(mean)` `Σ (x − mean)²` (`lane_sum(row, |v| (v as f64 − mean)²)`):
/// the same bits, whole chunks in AVX-512 registers where the CPU has them.
#[inline(always)]
fn lane_sum_moment(row: &[f32], mean: Option<f64>) -> f64 {
    let mut acc = [0.0f64; LANES];
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if crate::simd::simd_level() == crate::simd::SimdLevel::Avx512 {
        // SAFETY: AVX-512F detected at run time.
        done = unsafe { moment_avx512(row, mean, &mut acc) };
    }
    let rest = &row[done..];
    let chunks = rest.chunks_exact(LANES);
    let tail = chunks.remainder();
    let f = |v: f32| match mean {
        Some(mu) => (v as f64 - mu).powi(2),
        None => v as f64,
    };
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f(v);
        }
    }
    for (a, &v) in acc.iter_mut().zip(tail) {
        *a += f(v);
    }
    fold_lanes(&acc)
}

/// The whole chunks of [`lane_sum_moment`]; returns how many values it took.
///
/// # Safety
/// AVX-512F must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn moment_avx512(row: &[f32], mean: Option<f64>, acc: &mut [f64; LANES]) -> usize {
    use std::arch::x86_64::*;
    let full = row.len() / LANES * LANES;
    let mut va = _mm512_setzero_pd();
    let mu = _mm512_set1_pd(mean.unwrap_or(0.0));
    for i in (0..full).step_by(LANES) {
        // SAFETY: i + 8 ≤ full ≤ row.len().
        let v = _mm512_cvtps_pd(unsafe { _mm256_loadu_ps(row.as_ptr().add(i)) });
        va = if mean.is_some() {
            let d = _mm512_sub_pd(v, mu);
            _mm512_add_pd(va, _mm512_mul_pd(d, d))
        } else {
            _mm512_add_pd(va, v)
        };
    }
    // SAFETY: `acc` holds eight f64.
    unsafe { _mm512_storeu_pd(acc.as_mut_ptr(), va) };
    full
}

/// The accumulators pairwise, in a fixed order.
#[inline(always)]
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
        let (output, stats) = batch_norm_channels(self, weight, bias, eps, lay, op, relu);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX-512 lane sums give the portable loops' bits (lengths with and without a
    /// remainder; the portable reference is `lane_sum` with the same closures).
    #[test]
    fn vector_lane_sums_give_the_portable_bits() {
        for n in [0usize, 3, 8, 13, 64, 1027] {
            let x = crate::tests::randn(&[n.max(1)], 500 + n as u64, 2.0).to_vec();
            let g = crate::tests::randn(&[n.max(1)], 600 + n as u64, 1.0).to_vec();
            let (x, g) = (&x[..n], &g[..n]);
            let mean = 0.37;
            assert_eq!(
                lane_sum_moment(x, None).to_bits(),
                lane_sum(x, |v| v as f64).to_bits()
            );
            assert_eq!(
                lane_sum_moment(x, Some(mean)).to_bits(),
                lane_sum(x, |v| (v as f64 - mean).powi(2)).to_bits()
            );
            let (m, r) = (0.25f32, 1.7f32);
            let (mut a, mut b) = ([0.0f64; LANES], [0.0f64; LANES]);
            for (l, (&gv, &xv)) in g.iter().zip(x).enumerate() {
                a[l % LANES] += (gv * ((xv - m) * r)) as f64;
                b[l % LANES] += gv as f64;
            }
            let (sa, sb) = lane_sum2(g, x, m, r);
            assert_eq!(
                (sa.to_bits(), sb.to_bits()),
                (fold_lanes(&a).to_bits(), fold_lanes(&b).to_bits()),
                "n {n}"
            );
        }
    }

    /// The training-mode BatchNorm (channel/sample loops, dispatched) gives the bits of the
    /// generic per-plane path it replaced, forward and backward, with and without the fused
    /// ReLU and the affine parameters, on planes of 4 (lane remainder only), 15 and 1024 values
    /// and on one and two threads.
    #[test]
    fn batch_norm_channels_gives_the_bits_of_the_per_plane_path() {
        use crate::tests::with_threads;
        let bits = |t: &Tensor| t.to_vec().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        for (k, dims) in [[40usize, 128, 2, 2], [3, 4, 5, 3], [16, 16, 32, 32]]
            .into_iter()
            .enumerate()
        {
            let (b, c) = (dims[0], dims[1]);
            let lay = Planes {
                b,
                c,
                s: dims[2] * dims[3],
                grouping: Grouping::PerChannel,
            };
            let x = crate::tests::randn(&dims, 300 + k as u64, 1.5).with_grad();
            let w = crate::tests::randn(&[c], 310 + k as u64, 1.0).with_grad();
            let bias = crate::tests::randn(&[c], 320 + k as u64, 0.5).with_grad();
            let r = crate::tests::randn(&dims, 330 + k as u64, 1.0);
            for relu in [false, true] {
                for affine in [false, true] {
                    let (wo, bo) = if affine {
                        (Some(&w), Some(&bias))
                    } else {
                        (None, None)
                    };
                    let run = |new: bool| {
                        let (y, st) = if new {
                            batch_norm_channels(&x, wo, bo, 1e-5, lay, "batch_norm", relu)
                        } else {
                            plane_norm(&x, wo, bo, 1e-5, lay, "batch_norm", relu)
                        };
                        let grads = y.mul(&r).unwrap().sum_all().unwrap().backward().unwrap();
                        let mut out = vec![bits(&y), bits(grads.wrt(&x).unwrap())];
                        if affine {
                            out.push(bits(grads.wrt(&w).unwrap()));
                            out.push(bits(grads.wrt(&bias).unwrap()));
                        }
                        let st: Vec<u64> = st
                            .iter()
                            .flat_map(|&(m, rs, v)| [m.to_bits(), rs.to_bits(), v.to_bits()])
                            .collect();
                        (out, st)
                    };
                    let reference = with_threads(1, || run(false));
                    for threads in [1, 2] {
                        let new = with_threads(threads, || run(true));
                        assert_eq!(new.1, reference.1, "{dims:?} relu {relu}: statistics");
                        for (i, (a, b)) in new.0.iter().zip(&reference.0).enumerate() {
                            assert_eq!(a, b, "{dims:?} relu {relu} affine {affine}: output {i}");
                        }
                    }
                }
            }
        }
    }
}
