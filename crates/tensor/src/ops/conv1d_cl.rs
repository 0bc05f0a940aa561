//! conv1d for training batches: one GEMM over every output position of the batch.
//!
//! A 1-D convolution over `[B, C, L]` with kernel `K` is one product
//! `Z[o, (b, t)] = Σ_(j, c) W[o, c, j] · col[(b, t), (j, c)]`, where row `(b, t)` of the column
//! matrix holds the `K` input columns `x[b, :, t·s + j − p]` side by side (gathered from the
//! sample's `C × L` plane, which sits in L1). The diffusion U-Net's convolutions at training
//! batch sizes (`B·L` = 256–1024 output positions, `C·K` up to 2560, a 16-step horizon) then run
//! as one well-shaped product that faer spreads over the threads, where the per-sample path
//! needs one small product per group of samples. `Z` is `[O, B·lo]`, so the output
//! `y[b, o, :] = Z[o, b·lo..]` is made of contiguous runs (no element transpose), and the
//! output gradient is laid out the same way for the backward pass: weight gradient
//! `G·col`, input gradient `col2im(Gᵀ·W)`, with `G[o, (b, t)] = gy[b, o, t]`. The column
//! matrix is kept from the forward pass.
//!
//! Used by [`Tensor::conv1d`](crate::Tensor::conv1d) when the batch has at least two samples and
//! [`MIN_ROWS`] output positions; single-sample inference keeps the channels-first path (its
//! products are matrix–vector shaped and already stream the weight once). The two paths sum
//! each output over `(c, j)` in different orders, so they agree to rounding, not bit for bit;
//! each is deterministic and independent of the thread count.

use crate::gemm::{Operand, gemm};
use rayon::prelude::*;

/// Output positions (`B·L_out`) from which a multi-sample conv1d runs channels-last.
pub(crate) const MIN_ROWS: usize = 128;

/// Whether `conv1d` on `b` samples with `lo` output positions takes this path.
pub(crate) fn applies(b: usize, lo: usize) -> bool {
    b >= 2 && b * lo >= MIN_ROWS
}

/// The sizes of one conv1d.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Conv1dGeom {
    pub b: usize,
    pub c: usize,
    pub l: usize,
    pub o: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
    pub lo: usize,
}

impl Conv1dGeom {
    fn rows(&self) -> usize {
        self.b * self.lo
    }
    fn kc(&self) -> usize {
        self.k * self.c
    }
    /// The input position of output `t`, tap `j`, if inside `0..l`.
    fn src(&self, t: usize, j: usize) -> Option<usize> {
        let pos = (t * self.stride + j) as isize - self.pad as isize;
        (pos >= 0 && (pos as usize) < self.l).then_some(pos as usize)
    }
}

/// `[A, B, run] → [B, A, run]`: swaps the two leading axes, moving contiguous runs.
fn swap_leading(x: &[f32], a: usize, b: usize, run: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len());
    for j in 0..b {
        for i in 0..a {
            let at = (i * b + j) * run;
            out.extend_from_slice(&x[at..at + run]);
        }
    }
    out
}

/// `W [O, C, K] → Wr [O, K·C]` with `Wr[o, j·C + c] = W[o, c, j]`.
fn weight_to_kc(w: &[f32], g: &Conv1dGeom) -> Vec<f32> {
    let mut out = vec![0.0f32; w.len()];
    for o in 0..g.o {
        for c in 0..g.c {
            for j in 0..g.k {
                out[o * g.kc() + j * g.c + c] = w[(o * g.c + c) * g.k + j];
            }
        }
    }
    out
}

/// The inverse of [`weight_to_kc`].
fn weight_from_kc(wr: &[f32], g: &Conv1dGeom) -> Vec<f32> {
    let mut out = vec![0.0f32; wr.len()];
    for o in 0..g.o {
        for c in 0..g.c {
            for j in 0..g.k {
                out[(o * g.c + c) * g.k + j] = wr[o * g.kc() + j * g.c + c];
            }
        }
    }
    out
}

/// The column matrix `[B·lo, K·C]` of a channels-first input `x [B, C, L]`: row `(b, t)`
/// holds, for each tap `j`, the `C` values `x[b, :, t·s + j − p]` (zeros outside `0..L`),
/// gathered from the sample's `C × L` plane (a few KiB, in L1) at stride `L`.
fn im2col(x: &[f32], g: &Conv1dGeom) -> Vec<f32> {
    let (c, l) = (g.c, g.l);
    let mut col = Vec::with_capacity(g.rows() * g.kc());
    for b in 0..g.b {
        let plane = &x[b * c * l..(b + 1) * c * l];
        for t in 0..g.lo {
            for j in 0..g.k {
                match g.src(t, j) {
                    Some(pos) => col.extend((0..c).map(|ci| plane[ci * l + pos])),
                    None => col.extend(std::iter::repeat_n(0.0f32, c)),
                }
            }
        }
    }
    col
}

/// Forward: returns `y [B, O, lo]`, the column matrix and the re-laid weight `[O, K·C]` (both
/// for the backward pass).
///
/// The product is `Z = Wr · colᵀ` (`[O, B·lo]`), so that `y[b, o, :]` is the contiguous run
/// `Z[o, b·lo..(b + 1)·lo]`: the output needs only runs of `lo` values moved, not a transpose.
pub(crate) fn forward(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    g: &Conv1dGeom,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let col = im2col(x, g);
    let wr = weight_to_kc(w, g);
    let rows = g.rows();
    let mut z = match bias {
        Some(bs) => bs
            .iter()
            .flat_map(|&v| std::iter::repeat_n(v, rows))
            .collect(),
        None => vec![0.0f32; g.o * rows],
    };
    gemm(
        &mut z,
        rows,
        Operand::new(&wr, g.o, g.kc()),
        Operand::new(&col, rows, g.kc()).t(),
        bias.is_some(),
        None,
    );
    (swap_leading(&z, g.o, g.b, g.lo), col, wr)
}

/// Backward: the input gradient `[B, C, L]` (if `need_x`) and the weight gradient `[O, C, K]`
/// (if `need_w`) from `gy [B, O, lo]` and the forward's column matrix and re-laid weight.
pub(crate) fn backward(
    gy: &[f32],
    wr: &[f32],
    col: &[f32],
    g: &Conv1dGeom,
    need_x: bool,
    need_w: bool,
) -> (Option<Vec<f32>>, Option<Vec<f32>>) {
    // G [O, B·lo] with G[o, b·lo + t] = gy[b, o, t].
    let gz = swap_leading(gy, g.b, g.o, g.lo);
    let rows = g.rows();
    let gw = need_w.then(|| {
        let mut gwr = vec![0.0f32; g.o * g.kc()];
        gemm(
            &mut gwr,
            g.kc(),
            Operand::new(&gz, g.o, rows),
            Operand::new(col, rows, g.kc()),
            false,
            None,
        );
        weight_from_kc(&gwr, g)
    });
    let gx = need_x.then(|| {
        let mut dcol = vec![0.0f32; rows * g.kc()];
        gemm(
            &mut dcol,
            g.kc(),
            Operand::new(&gz, g.o, rows).t(),
            Operand::new(wr, g.o, g.kc()),
            false,
            None,
        );
        // col2im straight into the channels-first gradient: each tap's C values go back to
        // the input column they came from, in (t, j) order.
        let (c, l) = (g.c, g.l);
        let mut gx = vec![0.0f32; g.b * c * l];
        let per_sample = |(b, plane): (usize, &mut [f32])| {
            for t in 0..g.lo {
                let row = &dcol[(b * g.lo + t) * g.kc()..(b * g.lo + t + 1) * g.kc()];
                for j in 0..g.k {
                    if let Some(pos) = g.src(t, j) {
                        for (ci, &v) in row[j * c..(j + 1) * c].iter().enumerate() {
                            plane[ci * l + pos] += v;
                        }
                    }
                }
            }
        };
        if dcol.len() >= 1 << 16 && rayon::current_num_threads() > 1 {
            gx.par_chunks_mut((c * l).max(1))
                .enumerate()
                .for_each(per_sample);
        } else {
            gx.chunks_mut((c * l).max(1))
                .enumerate()
                .for_each(per_sample);
        }
        gx
    });
    (gx, gw)
}
