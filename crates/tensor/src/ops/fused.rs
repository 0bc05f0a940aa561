//! Fused per-point layer: `relu(layer_norm(x·Wᵀ + b))` in one op, forward and backward.
//!
//! PointNet-style encoders (DP3's point encoder, the marker branch) run this chain over every
//! point of every observation: tens of thousands of rows at training batch sizes, with rows only
//! 32–256 wide. Run as three ops, each writes and re-reads a full `[rows, out]` array (and its
//! gradient) through memory. Here the rows are processed in tiles of [`TILE`] rows that stay in
//! cache: the affine product, the row statistics, the normalisation and the ReLU of a tile are
//! done before the next tile starts, and the backward pass does the same with the ReLU mask, the
//! LayerNorm adjoint and both products of the Linear layer. What is kept for the backward pass
//! is the output and the normalised pre-activation `x̂ = (z − μ)/σ` (with σ⁻¹ per row).
//!
//! The forward arithmetic per element is that of [`Tensor::linear`], [`Tensor::layer_norm`] and
//! [`Tensor::relu`] in sequence (the LayerNorm op's f64 lane sums for the row statistics, the
//! same `(z − μ)·σ⁻¹·γ + β`), so the forward output is bit-identical to the three ops.
//! The parameter gradients are summed over fixed blocks of [`PART`] rows (in parallel when large)
//! and the block sums added in block order, so results do not depend on the thread count; they
//! differ from the unfused chain's (which sums over all rows at once) by rounding only.

use super::norm::{LANES, fold_lanes, lane_sum};
use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::gemm::{Operand, gemm};
use crate::tensor::Tensor;
use faer::Par;
use rayon::prelude::*;

/// Rows per tile: the tile's `[TILE, out]` intermediates (≤ 256 KiB at out = 256) stay in L2.
const TILE: usize = 256;

/// Rows per block of the parameter-gradient sums (a fixed multiple of [`TILE`]).
const PART: usize = 8 * TILE;

/// Rows from which tiles are spread over threads.
const PAR_ROWS: usize = 2 * PART;

/// Parameter-gradient partial sums of one block of rows.
struct Partial {
    gw: Vec<f32>,
    gb: Vec<f64>,
    gg: Vec<f64>,
    gbeta: Vec<f64>,
}

/// Forward, per row of a tile: the LayerNorm statistics of `z` (f64 lane sums, as
/// [`Tensor::layer_norm`]), `x̂` into `ht`, `1/σ` into `st`, and `relu(x̂·γ + β)` over `z` in
/// `yt`. No fused multiply-adds, so every instruction set gives the unfused chain's bits; the
/// dispatch only lets the loops use wide registers.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn normalise_rows<const FMA: bool>(
    yt: &mut [f32],
    ht: &mut [f32],
    st: &mut [f32],
    nout: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
) {
    for ((zr, hr), s) in yt
        .chunks_exact_mut(nout)
        .zip(ht.chunks_exact_mut(nout))
        .zip(st)
    {
        let n = nout as f64;
        let mean = lane_sum(zr, |v| v as f64) / n;
        let var = lane_sum(zr, |v| (v as f64 - mean).powi(2)) / n;
        let (m, rs) = (mean as f32, (1.0 / (var + eps as f64).sqrt()) as f32);
        *s = rs;
        for (((z, h), &g), &bt) in zr.iter_mut().zip(hr.iter_mut()).zip(gamma).zip(beta) {
            let xh = (*z - m) * rs;
            *h = xh;
            let o = xh * g + bt;
            *z = if o > 0.0 { o } else { 0.0 };
        }
    }
}

crate::simd_dispatch!(fn normalise_rows_dispatch(
    yt: &mut [f32],
    ht: &mut [f32],
    st: &mut [f32],
    nout: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
) => normalise_rows);

/// Backward, per row of a tile: the ReLU mask, the LayerNorm affine's gradients (into `part`)
/// and the LayerNorm adjoint into `gzt` (the gradient of `z`); `g`, `y`, `xhat` and `rstd` are
/// the tile's rows. No fused multiply-adds (see [`normalise_rows`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_rows<const FMA: bool>(
    gzt: &mut [f32],
    g: &[f32],
    y: &[f32],
    xhat: &[f32],
    rstd: &[f32],
    gamma: &[f32],
    part: &mut Partial,
    nout: usize,
    need_params: bool,
) {
    for (i, gzr) in gzt.chunks_exact_mut(nout).enumerate() {
        let (gr, yr, hr) = (
            &g[i * nout..(i + 1) * nout],
            &y[i * nout..(i + 1) * nout],
            &xhat[i * nout..(i + 1) * nout],
        );
        // ReLU mask, then the LayerNorm affine's gradients and ĝ = g·γ.
        for (((((o, &gv), &yv), &hv), &gm), (a, c)) in gzr
            .iter_mut()
            .zip(gr)
            .zip(yr)
            .zip(hr)
            .zip(gamma)
            .zip(part.gg.iter_mut().zip(part.gbeta.iter_mut()))
        {
            let gl = if yv > 0.0 { gv } else { 0.0 };
            *a += (gl * hv) as f64;
            *c += gl as f64;
            *o = gl * gm;
        }
        let s1 = lane_sum(gzr, |v| v as f64);
        let mut s2l = [0.0f64; LANES];
        let mut lane_pass = |gh: &[f32], hs: &[f32]| {
            for (i, (&gv, &hv)) in gh.iter().zip(hs).enumerate() {
                s2l[i] += (gv * hv) as f64;
            }
        };
        let mut gc = gzr.chunks_exact(LANES);
        let mut hc = hr.chunks_exact(LANES);
        for (gh, hs) in (&mut gc).zip(&mut hc) {
            lane_pass(gh, hs);
        }
        lane_pass(gc.remainder(), hc.remainder());
        let s2 = fold_lanes(&s2l);
        let (c1, c2) = ((s1 / nout as f64) as f32, (s2 / nout as f64) as f32);
        let rs = rstd[i];
        for (o, &hv) in gzr.iter_mut().zip(hr) {
            *o = rs * (*o - c1 - hv * c2);
        }
        if need_params {
            for (a, &v) in part.gb.iter_mut().zip(gzr.iter()) {
                *a += v as f64;
            }
        }
    }
}

crate::simd_dispatch!(fn backward_rows_dispatch(
    gzt: &mut [f32],
    g: &[f32],
    y: &[f32],
    xhat: &[f32],
    rstd: &[f32],
    gamma: &[f32],
    part: &mut Partial,
    nout: usize,
    need_params: bool,
) => backward_rows);

impl Tensor {
    /// `relu(layer_norm(x·Wᵀ + b))` over the last dimension, as one op: `self` is `[…, in]`,
    /// `weight` `[out, in]`, `bias`, `norm_weight` (γ) and `norm_bias` (β) `[out]`; the result
    /// is `[…, out]`. The same values as
    /// `self.linear(w, Some(b))?.layer_norm(&[out], Some(γ), Some(β), eps)?.relu()?`, computed
    /// tile by tile in cache (see the module docs); the per-point layer of DP3's PointNet.
    pub fn linear_layer_norm_relu(
        &self,
        weight: &Tensor,
        bias: &Tensor,
        norm_weight: &Tensor,
        norm_bias: &Tensor,
        eps: f32,
    ) -> Result<Tensor> {
        let op = "linear_layer_norm_relu";
        if weight.rank() != 2
            || self.rank() == 0
            || self.dims()[self.rank() - 1] != weight.dims()[1]
        {
            return shape_err(
                op,
                format!(
                    "input {} does not fit weight {} (expects [out, in] with in = the input's last dim)",
                    self.shape(),
                    weight.shape()
                ),
            );
        }
        let (nout, nin) = (weight.dims()[0], weight.dims()[1]);
        for (what, t) in [
            ("bias", bias),
            ("norm weight", norm_weight),
            ("norm bias", norm_bias),
        ] {
            if t.dims() != [nout] {
                return shape_err(
                    op,
                    format!(
                        "{what} {} does not fit weight {} (expects [{nout}])",
                        t.shape(),
                        weight.shape()
                    ),
                );
            }
        }
        if eps.is_nan() || eps < 0.0 || eps.is_infinite() {
            return arg_err(op, format!("eps must be finite and ≥ 0, got {eps}"));
        }
        let rows = self.numel() / nin.max(1);
        let out_shape = self.shape().with_dim(self.rank() - 1, nout);
        if nout == 0 || rows == 0 {
            return Ok(Tensor::from_parts(vec![0.0; rows * nout], out_shape));
        }
        let (x, w, b) = (self.data(), weight.data(), bias.data());
        let (gamma, beta) = (norm_weight.data(), norm_bias.data());
        // z = x·Wᵀ + b: the output starts as the bias in every row (one pass, no zero fill),
        // the product is added tile by tile, then each row is normalised.
        let mut y = b.repeat(rows);
        let mut xhat = vec![0.0f32; rows * nout];
        let mut rstd = vec![0.0f32; rows];
        let tile = |r0: usize, yt: &mut [f32], ht: &mut [f32], st: &mut [f32]| {
            let nr = st.len();
            gemm(
                yt,
                nout,
                Operand::new(&x[r0 * nin..(r0 + nr) * nin], nr, nin),
                Operand::new(w, nout, nin).t(),
                true,
                Some(Par::Seq),
            );
            normalise_rows_dispatch(yt, ht, st, nout, gamma, beta, eps);
        };
        // Tiles of TILE rows, the last one taking the remainder (TILE to 2·TILE − 1 rows), so
        // that no tile is a product of ≤ 16 rows, which the GEMM would run on another path
        // with other rounding than the unfused Linear's.
        let ntiles = (rows / TILE).max(1);
        let mut tiles = Vec::with_capacity(ntiles);
        let (mut yr, mut hr, mut sr) = (&mut y[..], &mut xhat[..], &mut rstd[..]);
        for t in 0..ntiles {
            let nr = if t + 1 == ntiles {
                rows - t * TILE
            } else {
                TILE
            };
            let (ya, yb) = std::mem::take(&mut yr).split_at_mut(nr * nout);
            let (ha, hb) = std::mem::take(&mut hr).split_at_mut(nr * nout);
            let (sa, sb) = std::mem::take(&mut sr).split_at_mut(nr);
            tiles.push((t * TILE, ya, ha, sa));
            (yr, hr, sr) = (yb, hb, sb);
        }
        if rows >= PAR_ROWS && rayon::current_num_threads() > 1 {
            tiles
                .into_par_iter()
                .for_each(|(r0, yt, ht, st)| tile(r0, yt, ht, st));
        } else {
            tiles
                .into_iter()
                .for_each(|(r0, yt, ht, st)| tile(r0, yt, ht, st));
        }
        let inputs = [self, weight, bias, norm_weight, norm_bias];
        if !tracking(&inputs) {
            return Ok(Tensor::from_parts(y, out_shape));
        }
        let saved = std::sync::Arc::new((xhat, rstd));
        let out = std::sync::Arc::new(y);
        let out_for_grad = out.clone();
        Ok(Tensor::from_op_shared(
            out,
            out_shape,
            "linear_layer_norm_relu",
            inputs.into_iter().cloned().collect(),
            Box::new(move |g, ins, needs| {
                let (x, w, gamma) = (ins[0].data(), ins[1].data(), ins[3].data());
                let (xhat, rstd) = (&saved.0, &saved.1);
                let y = &out_for_grad;
                let need_params = needs[1..].iter().any(|&n| n);
                let mut gx = needs[0].then(|| vec![0.0f32; rows * nin]);
                // One block of PART rows: its parameter partial sums, and gx for its rows.
                let block = |p: usize, gxb: Option<&mut [f32]>| -> Partial {
                    let r0 = p * PART;
                    let r1 = (r0 + PART).min(rows);
                    let mut part = Partial {
                        gw: if need_params {
                            vec![0.0; nout * nin]
                        } else {
                            Vec::new()
                        },
                        gb: vec![0.0; nout],
                        gg: vec![0.0; nout],
                        gbeta: vec![0.0; nout],
                    };
                    let mut gz = vec![0.0f32; TILE * nout];
                    let mut gxb = gxb;
                    for (ti, t0) in (r0..r1).step_by(TILE).enumerate() {
                        let nr = TILE.min(r1 - t0);
                        let gzt = &mut gz[..nr * nout];
                        let span = t0 * nout..(t0 + nr) * nout;
                        backward_rows_dispatch(
                            gzt,
                            &g[span.clone()],
                            &y[span.clone()],
                            &xhat[span],
                            &rstd[t0..t0 + nr],
                            gamma,
                            &mut part,
                            nout,
                            need_params,
                        );
                        let xt = &x[t0 * nin..(t0 + nr) * nin];
                        if need_params {
                            // gW += gzᵀ·x over the tile.
                            gemm(
                                &mut part.gw,
                                nin,
                                Operand::new(gzt, nr, nout).t(),
                                Operand::new(xt, nr, nin),
                                ti > 0,
                                Some(Par::Seq),
                            );
                        }
                        if let Some(gxb) = gxb.as_deref_mut() {
                            let local = (t0 - r0) * nin;
                            gemm(
                                &mut gxb[local..local + nr * nin],
                                nin,
                                Operand::new(gzt, nr, nout),
                                Operand::new(w, nout, nin),
                                false,
                                Some(Par::Seq),
                            );
                        }
                    }
                    part
                };
                let blocks = rows.div_ceil(PART);
                let par = rows >= PAR_ROWS && rayon::current_num_threads() > 1;
                let partials: Vec<Partial> = match gx.as_mut() {
                    Some(gx) if par => gx
                        .par_chunks_mut(PART * nin)
                        .enumerate()
                        .map(|(p, c)| block(p, Some(c)))
                        .collect(),
                    Some(gx) => gx
                        .chunks_mut(PART * nin)
                        .enumerate()
                        .map(|(p, c)| block(p, Some(c)))
                        .collect(),
                    None if par => (0..blocks)
                        .into_par_iter()
                        .map(|p| block(p, None))
                        .collect(),
                    None => (0..blocks).map(|p| block(p, None)).collect(),
                };
                // Block sums in block order.
                let mut it = partials.into_iter();
                let mut total = it.next().expect("at least one block");
                for p in it {
                    for (a, b) in total.gw.iter_mut().zip(&p.gw) {
                        *a += b;
                    }
                    for (a, b) in total.gb.iter_mut().zip(&p.gb) {
                        *a += b;
                    }
                    for (a, b) in total.gg.iter_mut().zip(&p.gg) {
                        *a += b;
                    }
                    for (a, b) in total.gbeta.iter_mut().zip(&p.gbeta) {
                        *a += b;
                    }
                }
                let to32 = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
                Ok(vec![
                    gx,
                    needs[1].then_some(total.gw),
                    needs[2].then(|| to32(total.gb)),
                    needs[3].then(|| to32(total.gg)),
                    needs[4].then(|| to32(total.gbeta)),
                ])
            }),
        ))
    }
}
