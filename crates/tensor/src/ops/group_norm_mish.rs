//! Fused `mish(group_norm(x))`, optionally followed by FiLM (`·scale + shift` per sample and
//! channel): the diffusion U-Net's conv block after its Conv1d (GroupNorm → Mish, and in the
//! residual block's first conv block the FiLM conditioning), forward and backward, in one pass
//! per group.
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
//! - FiLM: `y = m·scale[b, c] + shift[b, c]` on the Mish output `m` of each channel.
//! - backward: `h = x·a_c + d_c` is recomputed (nothing but the per-group mean and 1/σ is
//!   kept; with FiLM, `m = mish(h)` too, for `d scale = Σ g·m` and `d shift = Σ g`),
//!   `ĝ = g·scale·mish'(h)`, and the GroupNorm adjoint
//!   `dx = (ĝγ_c − Σĝγ/n − x̂·Σ(ĝγx̂)/n)/σ`, `dγ_c = Σ ĝx̂`, `dβ_c = Σ ĝ` (f64 sums).
//!
//! The result equals `x.group_norm(G, γ, β, ε)?.mish()?` to rounding, not bit for bit (the
//! statistics are summed in another order and the exponential differs from `expf` by a few
//! ulp). Groups are independent and the per-channel parameter gradients are added in sample
//! order, so results do not depend on the thread count.

use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::simd::{LANES, madd, mish_grad_one, mish_one, mish_with_grad_one, reduce_lanes};
use crate::tensor::Tensor;
use rayon::prelude::*;
use std::sync::Arc;

/// Elements from which groups are spread over threads.
const PAR_ELEMS: usize = 1 << 15;

/// The FiLM epilogue of one group: per-channel values of its sample.
#[derive(Clone, Copy)]
enum Film<'a> {
    None,
    Shift(&'a [f32]),
    ScaleShift(&'a [f32], &'a [f32]),
}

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
    reduce_lanes(&acc)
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
    film: Film<'_>,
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
    match film {
        Film::None => {}
        Film::Shift(shift) => {
            for (ys, &b) in y.chunks_mut(s).zip(shift) {
                for v in ys {
                    *v += b;
                }
            }
        }
        Film::ScaleShift(scale, shift) => {
            for ((ys, &a), &b) in y.chunks_mut(s).zip(scale).zip(shift) {
                for v in ys {
                    *v = madd::<FMA>(*v, a, b);
                }
            }
        }
    }
}

crate::simd_dispatch!(fn forward_group_dispatch(
    x: &[f32],
    y: &mut [f32],
    s: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    film: Film<'_>,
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
    film: Film<'_>,
    sums: &mut [(f64, f64)],
    film_sums: &mut [(f64, f64)],
    scratch: &mut Vec<f32>,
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
    match film {
        Film::None | Film::Shift(_) => {
            if let Film::Shift(_) = film {
                for (gs, fs) in g.chunks(s).zip(film_sums.iter_mut()) {
                    fs.1 = gs.iter().map(|&v| v as f64).sum();
                }
            }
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
        Film::ScaleShift(scale, _) => {
            // m = mish(h) into `scratch` and mish'(h) into gx (one exponential for both),
            // then per channel d scale = Σ g·m and ĝ = g·scale·mish'(h).
            scratch.clear();
            scratch.resize(gx.len(), 0.0);
            {
                let (hc, ht) = gx.as_chunks_mut::<LANES>();
                let (mc, mt) = scratch.as_chunks_mut::<LANES>();
                for (h, m) in hc.iter_mut().zip(mc) {
                    for (h, m) in h.iter_mut().zip(m) {
                        (*m, *h) = mish_with_grad_one::<FMA>(*h);
                    }
                }
                for (h, m) in ht.iter_mut().zip(mt) {
                    (*m, *h) = mish_with_grad_one::<FMA>(*h);
                }
            }
            for (c, ((gs, ms), out)) in g
                .chunks(s)
                .zip(scratch.chunks(s))
                .zip(gx.chunks_mut(s))
                .enumerate()
            {
                let a = scale[c];
                let (mut ds, mut dsh) = (0.0f64, 0.0f64);
                for ((o, &gv), &mv) in out.iter_mut().zip(gs).zip(ms) {
                    ds += (gv * mv) as f64;
                    dsh += gv as f64;
                    *o *= gv * a;
                }
                film_sums[c] = (ds, dsh);
            }
        }
    }
    // Per channel Σ ĝ·x̂ and Σ ĝ; per group Σ ĝγ and Σ ĝγx̂.
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    for (c, (xs, gh)) in x.chunks(s).zip(gx.chunks(s)).enumerate() {
        let (sgx, sg) = if s < LANES {
            // Short planes (the U-Net's deepest levels): one accumulator each.
            gh.iter()
                .zip(xs)
                .fold((0.0f64, 0.0f64), |(a, b), (&gv, &xv)| {
                    (a + (gv * ((xv - m) * r)) as f64, b + gv as f64)
                })
        } else {
            let (mut sgx, mut sg) = ([0.0f64; LANES], [0.0f64; LANES]);
            for (i, (&gv, &xv)) in gh.iter().zip(xs).enumerate() {
                sgx[i % LANES] += (gv * ((xv - m) * r)) as f64;
                sg[i % LANES] += gv as f64;
            }
            (reduce_lanes(&sgx), reduce_lanes(&sg))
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
    film: Film<'_>,
    sums: &mut [(f64, f64)],
    film_sums: &mut [(f64, f64)],
    scratch: &mut Vec<f32>,
) => backward_group);

/// One group's slices of the backward pass: its index, its part of the input gradient, and its
/// channels' (Σ ĝ·x̂, Σ ĝ) and FiLM (d scale, d shift) sums.
type GroupGrads<'a> = (
    usize,
    (&'a mut [f32], (&'a mut [(f64, f64)], &'a mut [(f64, f64)])),
);

/// The FiLM values of group `gi` of a `[B, C, *]` input in `groups` groups: the `C/G`
/// channels of sample `gi / groups` that the group holds.
fn group_film<'a>(
    scale: Option<&'a [f32]>,
    shift: Option<&'a [f32]>,
    gi: usize,
    groups: usize,
    c: usize,
) -> Film<'a> {
    let cpg = c / groups;
    let at = (gi / groups) * c + (gi % groups) * cpg;
    match (scale, shift) {
        (Some(a), Some(b)) => Film::ScaleShift(&a[at..at + cpg], &b[at..at + cpg]),
        (None, Some(b)) => Film::Shift(&b[at..at + cpg]),
        _ => Film::None,
    }
}

/// Checks a FiLM operand: `[B, C]` or `[B, C, 1]`.
fn check_film(op: &'static str, what: &str, t: &Tensor, b: usize, c: usize) -> Result<()> {
    let d = t.dims();
    if d == [b, c] || d == [b, c, 1] {
        return Ok(());
    }
    shape_err(
        op,
        format!(
            "{what} {} does not fit; expects [{b}, {c}] or [{b}, {c}, 1]",
            t.shape()
        ),
    )
}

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
        self.gn_mish(groups, weight, bias, eps, None, None)
    }

    /// [`Tensor::group_norm_mish`] followed by FiLM (feature-wise modulation, the U-Net's
    /// conditioning): `y[b, c, :] = mish(group_norm(x))[b, c, :]·scale[b, c] + shift[b, c]`,
    /// with `scale` (optional: shift only) and `shift` each `[B, C]` or `[B, C, 1]`. Equal to
    /// the chain `…group_norm_mish(…)?.mul(scale)?.add(shift)?` to rounding, in one pass.
    #[allow(clippy::too_many_arguments)]
    pub fn group_norm_mish_film(
        &self,
        groups: usize,
        weight: &Tensor,
        bias: &Tensor,
        eps: f32,
        scale: Option<&Tensor>,
        shift: &Tensor,
    ) -> Result<Tensor> {
        self.gn_mish(groups, weight, bias, eps, scale, Some(shift))
    }

    #[allow(clippy::too_many_arguments)]
    fn gn_mish(
        &self,
        groups: usize,
        weight: &Tensor,
        bias: &Tensor,
        eps: f32,
        scale: Option<&Tensor>,
        shift: Option<&Tensor>,
    ) -> Result<Tensor> {
        let op = if shift.is_some() {
            "group_norm_mish_film"
        } else {
            "group_norm_mish"
        };
        if eps.is_nan() || eps < 0.0 || eps.is_infinite() {
            return arg_err(op, format!("eps must be finite and ≥ 0, got {eps}"));
        }
        if self.rank() < 2 {
            return shape_err(op, format!("expects [B, C, *], got {}", self.shape()));
        }
        let (nb, c) = (self.dims()[0], self.dims()[1]);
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
        if let Some(t) = scale {
            check_film(op, "scale", t, nb, c)?;
        }
        if let Some(t) = shift {
            check_film(op, "shift", t, nb, c)?;
        }
        let s: usize = self.dims()[2..].iter().product();
        let cpg = c / groups;
        let block = cpg * s;
        let xd = self.data();
        let (w, b) = (weight.data(), bias.data());
        let (sc, sh) = (scale.map(|t| t.data()), shift.map(|t| t.data()));
        let film_of = |gi: usize| group_film(sc, sh, gi, groups, c);
        let ng = nb * groups;
        let par = xd.len() >= PAR_ELEMS && block > 0;
        let mut y = vec![0.0f32; xd.len()];
        let mut stats = vec![(0.0f32, 0.0f32); ng];
        let fwd = |(gi, (ys, st)): (usize, (&mut [f32], &mut (f32, f32)))| {
            let cs = (gi % groups) * cpg..(gi % groups + 1) * cpg;
            let xs = &xd[gi * block..(gi + 1) * block];
            forward_group_dispatch(xs, ys, s, &w[cs.clone()], &b[cs], eps, film_of(gi), st);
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
        let mut inputs = vec![self, weight, bias];
        inputs.extend(scale);
        inputs.extend(shift);
        if !tracking(&inputs) {
            return Ok(Tensor::from_parts(y, self.shape));
        }
        let stats = Arc::new(stats);
        let (has_scale, has_shift) = (scale.is_some(), shift.is_some());
        Ok(Tensor::from_op(
            y,
            self.shape,
            op,
            inputs.into_iter().cloned().collect(),
            Box::new(move |g, ins, needs| {
                let (xd, w, b) = (ins[0].data(), ins[1].data(), ins[2].data());
                let sc = has_scale.then(|| ins[3].data());
                let sh = has_shift.then(|| ins[if has_scale { 4 } else { 3 }].data());
                let film_of = |gi: usize| group_film(sc, sh, gi, groups, c);
                let mut gx = vec![0.0f32; xd.len()];
                let mut sums = vec![(0.0f64, 0.0f64); ng * cpg];
                let mut film_sums = vec![(0.0f64, 0.0f64); ng * cpg];
                let bwd = |scratch: &mut Vec<f32>, (gi, (out, (sm, fs))): GroupGrads<'_>| {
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
                        film_of(gi),
                        sm,
                        fs,
                        scratch,
                    );
                };
                if block > 0 {
                    if par {
                        gx.par_chunks_mut(block)
                            .zip(sums.par_chunks_mut(cpg).zip(film_sums.par_chunks_mut(cpg)))
                            .enumerate()
                            .for_each_init(Vec::new, bwd);
                    } else {
                        let mut scratch = Vec::new();
                        gx.chunks_mut(block)
                            .zip(sums.chunks_mut(cpg).zip(film_sums.chunks_mut(cpg)))
                            .enumerate()
                            .for_each(|item| bwd(&mut scratch, item));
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
                let per_sample = |pick: fn(&(f64, f64)) -> f64| -> Vec<f32> {
                    film_sums.iter().map(|v| pick(v) as f32).collect()
                };
                let mut grads = vec![
                    needs[0].then_some(gx),
                    needs[1].then(|| per_channel(|v| v.0)),
                    needs[2].then(|| per_channel(|v| v.1)),
                ];
                if has_scale {
                    grads.push(needs[3].then(|| per_sample(|v| v.0)));
                }
                if has_shift {
                    grads.push(needs[grads.len()].then(|| per_sample(|v| v.1)));
                }
                Ok(grads)
            }),
        ))
    }
}
