//! Fused `mish(group_norm(x))`: the second half of the diffusion U-Net's conv block
//! (Conv1d → GroupNorm → Mish), forward and backward, in one pass per group.
//!
//! Run as two ops, GroupNorm writes its output, Mish reads it and writes its own, and both
//! backward passes go through memory again; GroupNorm's statistics run as one f64 addition at a
//! time, and Mish calls the C library's `expf` per element. Here each group (the `C/G`
//! consecutive channels of one sample, contiguous in memory) is handled while it is in cache:
//!
//! - forward: mean and variance as f64 sums over [`LANES`] interleaved accumulators (two passes,
//!   as [`Tensor::group_norm`]), then `y = mish(x·a_c + d_c)` with `a_c = γ_c/√(σ² + ε)` and
//!   `d_c = β_c − μ·a_c`, Mish from the branch-free polynomial exponential of
//!   [`crate::simd`] (the one poco-diffusion's packed inference U-Net uses), vectorised.
//! - backward: `h = x·a_c + d_c` is recomputed (nothing but the per-group mean and 1/σ is
//!   kept), `ĝ = g·mish'(h)`, and the GroupNorm adjoint
//!   `dx = (ĝγ_c − Σĝγ/n − x̂·Σ(ĝγx̂)/n)/σ`, `dγ_c = Σ ĝx̂`, `dβ_c = Σ ĝ` (f64 sums).
//!
//! The result equals `x.group_norm(G, γ, β, ε)?.mish()?` to rounding, not bit for bit (the
//! statistics are summed in another order and the exponential differs from `expf` by a few
//! ulp). Groups are independent and the per-channel parameter gradients are added in sample
//! order, so results do not depend on the thread count.

use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::simd::{LANES, madd, mish_grad_one, mish_one};
use crate::tensor::Tensor;
use rayon::prelude::*;
use std::sync::Arc;

/// Elements from which groups are spread over threads.
const PAR_ELEMS: usize = 1 << 15;

/// `Σ f(v)` in f64 over [`LANES`] interleaved accumulators, folded pairwise in a fixed order.
#[inline(always)]
fn laned_sum(values: &[f32], f: impl Fn(f32) -> f64) -> f64 {
    let mut acc = [0.0f64; LANES];
    let (chunks, tail) = values.as_chunks::<LANES>();
    for chunk in chunks {
        for (a, &v) in acc.iter_mut().zip(chunk) {
            *a += f(v);
        }
    }
    for (a, &v) in acc.iter_mut().zip(tail) {
        *a += f(v);
    }
    fold(acc)
}

#[inline(always)]
fn fold(mut acc: [f64; LANES]) -> f64 {
    let mut width = LANES / 2;
    while width > 0 {
        for i in 0..width {
            acc[i] += acc[i + width];
        }
        width /= 2;
    }
    acc[0]
}

/// The per-channel affine of one group: `h = x·a + d`.
fn affine(mean: f64, rstd: f64, gamma: f32, beta: f32) -> (f32, f32) {
    let a = (rstd * gamma as f64) as f32;
    let d = (beta as f64 - mean * a as f64) as f32;
    (a, d)
}

/// `v[i] = f(v[i])` over a contiguous slice, [`LANES`] at a time (so the exponential inside
/// `f` vectorises however short the channels are).
#[inline(always)]
fn map_in_place(values: &mut [f32], f: impl Fn(f32) -> f32) {
    let (chunks, tail) = values.as_chunks_mut::<LANES>();
    for chunk in chunks {
        for v in chunk.iter_mut() {
            *v = f(*v);
        }
    }
    for v in tail {
        *v = f(*v);
    }
}

/// One group forward: statistics into `stats` (mean, 1/σ), then `h = x·a_c + d_c` per channel
/// plane of `s` elements, then Mish over the whole group.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_group<const FMA: bool>(
    x: &[f32],
    y: &mut [f32],
    s: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    stats: &mut (f32, f32),
) {
    let n = x.len().max(1) as f64;
    let mean = laned_sum(x, |v| v as f64) / n;
    let var = laned_sum(x, |v| {
        let d = v as f64 - mean;
        d * d
    }) / n;
    let rstd = 1.0 / (var + eps as f64).sqrt();
    *stats = (mean as f32, rstd as f32);
    for (c, (xs, ys)) in x.chunks(s).zip(y.chunks_mut(s)).enumerate() {
        let (a, d) = affine(mean, rstd, gamma[c], beta[c]);
        for (o, &v) in ys.iter_mut().zip(xs) {
            *o = madd::<FMA>(v, a, d);
        }
    }
    map_in_place(y, mish_one::<FMA>);
}

crate::simd_dispatch!(fn forward_group_dispatch(
    x: &[f32],
    y: &mut [f32],
    s: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    stats: &mut (f32, f32),
) => forward_group);

/// One group backward: `gx` for the group and, per channel of the group, (Σ ĝ·x̂, Σ ĝ).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_group<const FMA: bool>(
    g: &[f32],
    x: &[f32],
    gx: &mut [f32],
    s: usize,
    gamma: &[f32],
    beta: &[f32],
    stats: (f32, f32),
    sums: &mut [(f64, f64)],
) {
    let (m, r) = stats;
    let (mean, rstd) = (m as f64, r as f64);
    let n = x.len().max(1) as f64;
    // h = x·a_c + d_c (as in the forward pass) into gx, then ĝ = g·mish'(h) over the group.
    for (c, (xs, out)) in x.chunks(s).zip(gx.chunks_mut(s)).enumerate() {
        let (a, d) = affine(mean, rstd, gamma[c], beta[c]);
        for (o, &v) in out.iter_mut().zip(xs) {
            *o = madd::<FMA>(v, a, d);
        }
    }
    {
        let (hc, ht) = gx.as_chunks_mut::<LANES>();
        let (gc, gt) = g.as_chunks::<LANES>();
        for (h, gv) in hc.iter_mut().zip(gc) {
            for (h, &gv) in h.iter_mut().zip(gv) {
                *h = gv * mish_grad_one::<FMA>(*h);
            }
        }
        for (h, &gv) in ht.iter_mut().zip(gt) {
            *h = gv * mish_grad_one::<FMA>(*h);
        }
    }
    // Per channel Σ ĝ·x̂ and Σ ĝ; per group Σ ĝγ and Σ ĝγx̂.
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    for (c, (xs, gh)) in x.chunks(s).zip(gx.chunks(s)).enumerate() {
        let (sgx, sg) = if s < LANES {
            // Short planes (the U-Net's deepest levels): one accumulator each.
            gh.iter().zip(xs).fold((0.0f64, 0.0f64), |(a, b), (&gv, &xv)| {
                (a + (gv * ((xv - m) * r)) as f64, b + gv as f64)
            })
        } else {
            let (mut sgx, mut sg) = ([0.0f64; LANES], [0.0f64; LANES]);
            for (i, (&gv, &xv)) in gh.iter().zip(xs).enumerate() {
                sgx[i % LANES] += (gv * ((xv - m) * r)) as f64;
                sg[i % LANES] += gv as f64;
            }
            (fold(sgx), fold(sg))
        };
        sums[c] = (sgx, sg);
        s1 += sg * gamma[c] as f64;
        s2 += sgx * gamma[c] as f64;
    }
    // The GroupNorm adjoint in place.
    let (c1, c2) = ((s1 / n) as f32, (s2 / n) as f32);
    for (c, (xs, out)) in x.chunks(s).zip(gx.chunks_mut(s)).enumerate() {
        let wc = gamma[c];
        for (o, &xv) in out.iter_mut().zip(xs) {
            *o = r * (*o * wc - c1 - (xv - m) * r * c2);
        }
    }
}

crate::simd_dispatch!(fn backward_group_dispatch(
    g: &[f32],
    x: &[f32],
    gx: &mut [f32],
    s: usize,
    gamma: &[f32],
    beta: &[f32],
    stats: (f32, f32),
    sums: &mut [(f64, f64)],
) => backward_group);

impl Tensor {
    /// `mish(group_norm(x))` as one op (the U-Net conv block's GroupNorm → Mish): input
    /// `[B, C, *]`, `C` split into `groups` groups of consecutive channels, per-channel
    /// `weight` (γ) and `bias` (β) `[C]`. Equal to
    /// `self.group_norm(groups, Some(γ), Some(β), eps)?.mish()?` to rounding (see the module
    /// docs of `ops/group_norm_mish.rs`: one pass per group, vectorised Mish).
    pub fn group_norm_mish(
        &self,
        groups: usize,
        weight: &Tensor,
        bias: &Tensor,
        eps: f32,
    ) -> Result<Tensor> {
        let op = "group_norm_mish";
        if eps.is_nan() || eps < 0.0 || eps.is_infinite() {
            return arg_err(op, format!("eps must be finite and ≥ 0, got {eps}"));
        }
        if self.rank() < 2 {
            return shape_err(op, format!("expects [B, C, *], got {}", self.shape()));
        }
        let c = self.dims()[1];
        if groups == 0 || !c.is_multiple_of(groups) {
            return arg_err(
                op,
                format!("{c} channels do not split into {groups} groups"),
            );
        }
        for (what, t) in [("weight", weight), ("bias", bias)] {
            if t.dims() != [c] {
                return shape_err(
                    op,
                    format!("{what} {} does not fit; expects [{c}]", t.shape()),
                );
            }
        }
        let s: usize = self.dims()[2..].iter().product();
        let cpg = c / groups;
        let block = cpg * s;
        let xd = self.data();
        let (w, b) = (weight.data(), bias.data());
        let ng = self.dims()[0] * groups;
        let par = xd.len() >= PAR_ELEMS && block > 0;
        let mut y = vec![0.0f32; xd.len()];
        let mut stats = vec![(0.0f32, 0.0f32); ng];
        let fwd = |(gi, (ys, st)): (usize, (&mut [f32], &mut (f32, f32)))| {
            let cs = (gi % groups) * cpg..(gi % groups + 1) * cpg;
            let xs = &xd[gi * block..(gi + 1) * block];
            forward_group_dispatch(xs, ys, s, &w[cs.clone()], &b[cs], eps, st);
        };
        if block > 0 {
            if par {
                y.par_chunks_mut(block)
                    .zip(stats.par_iter_mut())
                    .enumerate()
                    .for_each(fwd);
            } else {
                y.chunks_mut(block)
                    .zip(stats.iter_mut())
                    .enumerate()
                    .for_each(fwd);
            }
        }
        if !tracking(&[self, weight, bias]) {
            return Ok(Tensor::from_parts(y, self.shape));
        }
        let stats = Arc::new(stats);
        Ok(Tensor::from_op(
            y,
            self.shape,
            op,
            vec![self.clone(), weight.clone(), bias.clone()],
            Box::new(move |g, ins, needs| {
                let (xd, w, b) = (ins[0].data(), ins[1].data(), ins[2].data());
                let mut gx = vec![0.0f32; xd.len()];
                let mut sums = vec![(0.0f64, 0.0f64); ng * cpg];
                let bwd = |(gi, (out, sm)): (usize, (&mut [f32], &mut [(f64, f64)]))| {
                    let cs = (gi % groups) * cpg..(gi % groups + 1) * cpg;
                    let range = gi * block..(gi + 1) * block;
                    backward_group_dispatch(
                        &g[range.clone()],
                        &xd[range],
                        out,
                        s,
                        &w[cs.clone()],
                        &b[cs],
                        stats[gi],
                        sm,
                    );
                };
                if block > 0 {
                    if par {
                        gx.par_chunks_mut(block)
                            .zip(sums.par_chunks_mut(cpg))
                            .enumerate()
                            .for_each(bwd);
                    } else {
                        gx.chunks_mut(block)
                            .zip(sums.chunks_mut(cpg))
                            .enumerate()
                            .for_each(bwd);
                    }
                }
                // Per-channel sums over the samples, in sample order ((b, c) = index b·C + c).
                let per_channel = |pick: fn(&(f64, f64)) -> f64| -> Vec<f32> {
                    let mut acc = vec![0.0f64; c];
                    for (p, v) in sums.iter().enumerate() {
                        acc[p % c] += pick(v);
                    }
                    acc.into_iter().map(|v| v as f32).collect()
                };
                Ok(vec![
                    needs[0].then_some(gx),
                    needs[1].then(|| per_channel(|v| v.0)),
                    needs[2].then(|| per_channel(|v| v.1)),
                ])
            }),
        ))
    }
}
