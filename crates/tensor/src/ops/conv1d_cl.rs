//! conv1d for training batches, channels-last: one GEMM over every output position of the
//! batch.
//!
//! A 1-D convolution over `[B, C, L]` with kernel `K` is, with the input moved to `[B, L, C]`,
//! one product `y[(b, t), o] = Σ_(j, c) col[(b, t), (j, c)] · W[o, c, j]`, where row `(b, t)` of
//! the column matrix is the `K` input rows `x[b, t·s + j − p, :]` side by side: `K` contiguous
//! copies of `C` values, not `C·K` gathers of `L` values as in the channels-first im2col. The
//! diffusion U-Net's convolutions at training batch sizes (`B·L` = 256–1024 output rows, `C·K` up
//! to 2560, a 16-step horizon) then run as one well-shaped product that faer spreads over the
//! threads, where the channels-first path needs one product per group of images and transposes
//! around each. The column matrix is kept for the backward pass (weight gradient `gyᵀ·col`,
//! input gradient `col2im(gy·W)`).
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

/// `[B, R, S] → [B, S, R]` per sample.
fn transpose_batched(x: &[f32], r: usize, s: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; x.len()];
    let plane = r * s;
    let one = |(src, dst): (&[f32], &mut [f32])| {
        for i in 0..r {
            for (j, &v) in src[i * s..(i + 1) * s].iter().enumerate() {
                dst[j * r + i] = v;
            }
        }
    };
    if x.len() >= 1 << 16 && rayon::current_num_threads() > 1 {
        x.par_chunks(plane.max(1))
            .zip(out.par_chunks_mut(plane.max(1)))
            .for_each(one);
    } else {
        x.chunks(plane.max(1))
            .zip(out.chunks_mut(plane.max(1)))
            .for_each(one);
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

/// The column matrix `[B·lo, K·C]` of a channels-last input `xt [B, L, C]`.
fn im2col_cl(xt: &[f32], g: &Conv1dGeom) -> Vec<f32> {
    let (c, kc) = (g.c, g.kc());
    let mut col = vec![0.0f32; g.rows() * kc];
    for (r, row) in col.chunks_exact_mut(kc.max(1)).enumerate() {
        let (b, t) = (r / g.lo, r % g.lo);
        for j in 0..g.k {
            if let Some(pos) = g.src(t, j) {
                let at = (b * g.l + pos) * c;
                row[j * c..(j + 1) * c].copy_from_slice(&xt[at..at + c]);
            }
        }
    }
    col
}

/// Forward: returns `y [B, O, lo]`, the column matrix and the re-laid weight `[O, K·C]` (both
/// for the backward pass).
pub(crate) fn forward(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    g: &Conv1dGeom,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let xt = transpose_batched(x, g.c, g.l);
    let col = im2col_cl(&xt, g);
    drop(xt);
    let wr = weight_to_kc(w, g);
    let mut yt = vec![0.0f32; g.rows() * g.o];
    if let Some(bs) = bias {
        for row in yt.chunks_exact_mut(g.o.max(1)) {
            row.copy_from_slice(bs);
        }
    }
    gemm(
        &mut yt,
        g.o,
        Operand::new(&col, g.rows(), g.kc()),
        Operand::new(&wr, g.o, g.kc()).t(),
        bias.is_some(),
        None,
    );
    (transpose_batched(&yt, g.lo, g.o), col, wr)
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
    let gyt = transpose_batched(gy, g.o, g.lo);
    let gw = need_w.then(|| {
        let mut gwr = vec![0.0f32; g.o * g.kc()];
        gemm(
            &mut gwr,
            g.kc(),
            Operand::new(&gyt, g.rows(), g.o).t(),
            Operand::new(col, g.rows(), g.kc()),
            false,
            None,
        );
        weight_from_kc(&gwr, g)
    });
    let gx = need_x.then(|| {
        let mut dcol = vec![0.0f32; g.rows() * g.kc()];
        gemm(
            &mut dcol,
            g.kc(),
            Operand::new(&gyt, g.rows(), g.o),
            Operand::new(wr, g.o, g.kc()),
            false,
            None,
        );
        // col2im: each tap's C values go back to the input row they came from, in (t, j) order.
        let c = g.c;
        let mut gxt = vec![0.0f32; g.b * g.l * c];
        let per_sample = |(b, dst): (usize, &mut [f32])| {
            for t in 0..g.lo {
                let row = &dcol[(b * g.lo + t) * g.kc()..(b * g.lo + t + 1) * g.kc()];
                for j in 0..g.k {
                    if let Some(pos) = g.src(t, j) {
                        for (d, &s) in dst[pos * c..(pos + 1) * c]
                            .iter_mut()
                            .zip(&row[j * c..(j + 1) * c])
                        {
                            *d += s;
                        }
                    }
                }
            }
        };
        if dcol.len() >= 1 << 16 && rayon::current_num_threads() > 1 {
            gxt.par_chunks_mut((g.l * c).max(1))
                .enumerate()
                .for_each(per_sample);
        } else {
            gxt.chunks_mut((g.l * c).max(1))
                .enumerate()
                .for_each(per_sample);
        }
        transpose_batched(&gxt, g.l, c)
    });
    (gx, gw)
}
