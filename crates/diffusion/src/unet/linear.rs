//! Dense products on rows: Linear layers and im2col convolutions of the packed U-Net.
//!
//! A batch-1 U-Net step is weight-bound: every weight is read once and used for only `L ≤ 16`
//! positions. [`linear_rows`] therefore has two paths: for few rows a "skinny" kernel that
//! streams each weight row once and forms four dot products per pass (16-lane accumulators,
//! parallel over output channels); for many rows faer's GEMM. Both sum in an order that does
//! not depend on the thread count.
//!
//! A weight matrix may also carry a bfloat16 copy ([`Weights::add_bf16`]): the skinny path
//! then streams half the bytes, widening each weight to f32 exactly (its 16 bits become the
//! upper half of an f32) before the same f32 multiply-adds; activations and sums stay f32.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use crate::unet::simd::{LANES, clear_upper_simd_state, dispatch, madd, reduce};

/// Rows (batch·positions) up to which the skinny kernel beats GEMM.
pub(crate) const SKINNY_MAX_ROWS: usize = 16;

/// Output channels per parallel task of the skinny kernel.
const SKINNY_ROWS_PER_TASK: usize = 32;

/// Products with fewer multiply-adds than this run on one thread.
const PAR_MIN_FLOPS: usize = 128 * 128 * 128;

/// A weight element as the skinny kernel reads it: an f32, or a bfloat16 held as its 16 bits.
pub(crate) trait Elem: Copy + Send + Sync {
    /// The value as an f32 (exact for both).
    fn get(self) -> f32;
}

impl Elem for f32 {
    #[inline(always)]
    fn get(self) -> f32 {
        self
    }
}

impl Elem for u16 {
    #[inline(always)]
    fn get(self) -> f32 {
        f32::from_bits(u32::from(self) << 16)
    }
}

/// `v` rounded to the nearest bfloat16 (ties to even; NaN stays NaN), as its 16 bits.
pub(crate) fn to_bf16(v: f32) -> u16 {
    let b = v.to_bits();
    if v.is_nan() {
        return ((b >> 16) | 0x0040) as u16;
    }
    let round = 0x7fff + ((b >> 16) & 1);
    (b.wrapping_add(round) >> 16) as u16
}

/// A weight matrix `[m, k]` (row-major) of the packed U-Net: f32, and optionally a bfloat16
/// copy that the skinny (few-row, batch-1) path streams instead. Products of many rows always
/// use the f32 weights.
#[derive(Clone, Debug)]
pub(crate) struct Weights {
    pub(crate) f32: Vec<f32>,
    bf16: Option<Vec<u16>>,
}

impl Weights {
    /// The weights, moved onto huge pages where the OS grants them
    /// ([`poco_tensor::huge_pages`]): a batch-1 step streams each of them once.
    pub(crate) fn new(f32: Vec<f32>) -> Weights {
        Weights {
            f32: poco_tensor::huge_pages::on_huge_pages(f32),
            bf16: None,
        }
    }

    /// Adds the bfloat16 copy (each weight rounded to nearest, ties to even), on huge pages
    /// where the OS grants them.
    pub(crate) fn add_bf16(&mut self) {
        let rounded: Vec<u16> = self.f32.iter().map(|&v| to_bf16(v)).collect();
        self.bf16 = Some(poco_tensor::huge_pages::on_huge_pages(rounded));
    }

    /// Whether the skinny path streams bfloat16 weights.
    pub(crate) fn has_bf16(&self) -> bool {
        self.bf16.is_some()
    }
}

/// Dot products of one weight row with four input rows, 16 lanes at a time (fixed-size chunks
/// so the lanes compile to vector registers).
#[inline(always)]
fn dots4<const FMA: bool, W: Elem>(
    w: &[W],
    x0: &[f32],
    x1: &[f32],
    x2: &[f32],
    x3: &[f32],
) -> [f32; 4] {
    let (wc, wt) = w.as_chunks::<LANES>();
    let (c0, t0) = x0.as_chunks::<LANES>();
    let (c1, t1) = x1.as_chunks::<LANES>();
    let (c2, t2) = x2.as_chunks::<LANES>();
    let (c3, t3) = x3.as_chunks::<LANES>();
    let mut a0 = [0.0f32; LANES];
    let mut a1 = [0.0f32; LANES];
    let mut a2 = [0.0f32; LANES];
    let mut a3 = [0.0f32; LANES];
    for ((((wv, v0), v1), v2), v3) in wc.iter().zip(c0).zip(c1).zip(c2).zip(c3) {
        for l in 0..LANES {
            let w = wv[l].get();
            a0[l] = madd::<FMA>(w, v0[l], a0[l]);
            a1[l] = madd::<FMA>(w, v1[l], a1[l]);
            a2[l] = madd::<FMA>(w, v2[l], a2[l]);
            a3[l] = madd::<FMA>(w, v3[l], a3[l]);
        }
    }
    let tail = |t: &[f32]| {
        wt.iter()
            .zip(t)
            .fold(0.0f32, |acc, (&a, &b)| madd::<FMA>(a.get(), b, acc))
    };
    [
        reduce(&a0) + tail(t0),
        reduce(&a1) + tail(t1),
        reduce(&a2) + tail(t2),
        reduce(&a3) + tail(t3),
    ]
}

/// The dot product of one weight row with one input row (same lane structure as [`dots4`], so
/// a row gets the same result whichever kernel computed it).
#[inline(always)]
fn dot1<const FMA: bool, W: Elem>(w: &[W], x: &[f32]) -> f32 {
    let (wc, wt) = w.as_chunks::<LANES>();
    let (xc, xt) = x.as_chunks::<LANES>();
    let mut a = [0.0f32; LANES];
    for (wv, v) in wc.iter().zip(xc) {
        for l in 0..LANES {
            a[l] = madd::<FMA>(wv[l].get(), v[l], a[l]);
        }
    }
    reduce(&a)
        + wt.iter()
            .zip(xt)
            .fold(0.0f32, |acc, (&p, &q)| madd::<FMA>(p.get(), q, acc))
}

/// `out[j] = w · x_j` for the `rows` input rows of `x`, row `j` being `x[j·ldx..j·ldx + k]`
/// (`ldx = k`: a dense `[rows, k]` matrix; `ldx < k`: overlapping windows).
#[inline(always)]
fn dots_row<const FMA: bool, W: Elem>(w: &[W], x: &[f32], ldx: usize, k: usize, out: &mut [f32]) {
    let rows = out.len();
    let row = |j: usize| &x[j * ldx..j * ldx + k];
    let mut j = 0;
    while j + 4 <= rows {
        let r = dots4::<FMA, W>(w, row(j), row(j + 1), row(j + 2), row(j + 3));
        out[j..j + 4].copy_from_slice(&r);
        j += 4;
    }
    while j < rows {
        out[j] = dot1::<FMA, W>(w, row(j));
        j += 1;
    }
}

/// How far ahead of the multiply-adds the skinny kernels prefetch their weight streams.
const PREFETCH_BYTES: usize = 4096;

/// Prefetches element `i` of `s` (past its end is harmless: a prefetch never faults).
#[inline(always)]
fn prefetch<W>(s: &[W], i: usize) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is only a hint; it reads nothing and cannot fault, whatever the
    // address (formed with wrapping arithmetic, so never out of bounds in Rust's sense).
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>(s.as_ptr().wrapping_add(i).cast::<i8>());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (s, i);
}

/// The results of `R` weight rows against four input rows: each output's 16 lanes reduced in
/// the fixed order, plus the scalar tail past the last whole chunk (`wt` and `xt`), as
/// [`dots4`] finishes a dot product.
#[inline(always)]
fn finish_rx4<const FMA: bool, const R: usize, W: Elem>(
    acc: &[[[f32; LANES]; 4]; R],
    wt: [&[W]; R],
    xt: [&[f32]; 4],
) -> [[f32; 4]; R] {
    let mut out = [[0.0f32; 4]; R];
    for (r, w_tail) in wt.into_iter().enumerate() {
        for c in 0..4 {
            let tail = w_tail
                .iter()
                .zip(xt[c])
                .fold(0.0f32, |a, (&p, &q)| madd::<FMA>(p.get(), q, a));
            out[r][c] = reduce(&acc[r][c]) + tail;
        }
    }
    out
}

/// Two weight rows against four input rows: eight dot products from two weight streams, each
/// accumulated exactly as [`dots4`] does (so every output is bit-identical to it). Two
/// streams keep more loads in flight, and each input chunk is used twice.
#[inline(always)]
fn dots2x4<const FMA: bool, W: Elem>(wa: &[W], wb: &[W], x: [&[f32]; 4]) -> [[f32; 4]; 2] {
    let (ca, ta) = wa.as_chunks::<LANES>();
    let (cb, tb) = wb.as_chunks::<LANES>();
    let (c0, t0) = x[0].as_chunks::<LANES>();
    let (c1, t1) = x[1].as_chunks::<LANES>();
    let (c2, t2) = x[2].as_chunks::<LANES>();
    let (c3, t3) = x[3].as_chunks::<LANES>();
    let mut acc = [[[0.0f32; LANES]; 4]; 2];
    let ahead = PREFETCH_BYTES / std::mem::size_of::<W>();
    for (i, (((((va, vb), v0), v1), v2), v3)) in ca
        .iter()
        .zip(cb)
        .zip(c0)
        .zip(c1)
        .zip(c2)
        .zip(c3)
        .enumerate()
    {
        prefetch(wa, i * LANES + ahead);
        prefetch(wb, i * LANES + ahead);
        for l in 0..LANES {
            let (a, b) = (va[l].get(), vb[l].get());
            acc[0][0][l] = madd::<FMA>(a, v0[l], acc[0][0][l]);
            acc[0][1][l] = madd::<FMA>(a, v1[l], acc[0][1][l]);
            acc[0][2][l] = madd::<FMA>(a, v2[l], acc[0][2][l]);
            acc[0][3][l] = madd::<FMA>(a, v3[l], acc[0][3][l]);
            acc[1][0][l] = madd::<FMA>(b, v0[l], acc[1][0][l]);
            acc[1][1][l] = madd::<FMA>(b, v1[l], acc[1][1][l]);
            acc[1][2][l] = madd::<FMA>(b, v2[l], acc[1][2][l]);
            acc[1][3][l] = madd::<FMA>(b, v3[l], acc[1][3][l]);
        }
    }
    finish_rx4::<FMA, 2, W>(&acc, [ta, tb], [t0, t1, t2, t3])
}

/// Four weight rows against four input rows: sixteen dot products from four weight streams,
/// each accumulated exactly as [`dots4`] does (so every output is bit-identical to it). Four
/// streams keep more loads in flight than two (one stream alone reaches well under half of a
/// core's memory bandwidth here), and each input chunk is used four times.
#[inline(always)]
fn dots4x4<const FMA: bool, W: Elem>(w: [&[W]; 4], x: [&[f32]; 4]) -> [[f32; 4]; 4] {
    let (ca, ta) = w[0].as_chunks::<LANES>();
    let (cb, tb) = w[1].as_chunks::<LANES>();
    let (cc, tc) = w[2].as_chunks::<LANES>();
    let (cd, td) = w[3].as_chunks::<LANES>();
    let (c0, t0) = x[0].as_chunks::<LANES>();
    let (c1, t1) = x[1].as_chunks::<LANES>();
    let (c2, t2) = x[2].as_chunks::<LANES>();
    let (c3, t3) = x[3].as_chunks::<LANES>();
    let ahead = PREFETCH_BYTES / std::mem::size_of::<W>();
    let mut acc = [[[0.0f32; LANES]; 4]; 4];
    for (i, (((((((va, vb), vc), vd), v0), v1), v2), v3)) in ca
        .iter()
        .zip(cb)
        .zip(cc)
        .zip(cd)
        .zip(c0)
        .zip(c1)
        .zip(c2)
        .zip(c3)
        .enumerate()
    {
        for wr in w {
            prefetch(wr, i * LANES + ahead);
        }
        for l in 0..LANES {
            let (w0, w1, w2, w3) = (va[l].get(), vb[l].get(), vc[l].get(), vd[l].get());
            acc[0][0][l] = madd::<FMA>(w0, v0[l], acc[0][0][l]);
            acc[0][1][l] = madd::<FMA>(w0, v1[l], acc[0][1][l]);
            acc[0][2][l] = madd::<FMA>(w0, v2[l], acc[0][2][l]);
            acc[0][3][l] = madd::<FMA>(w0, v3[l], acc[0][3][l]);
            acc[1][0][l] = madd::<FMA>(w1, v0[l], acc[1][0][l]);
            acc[1][1][l] = madd::<FMA>(w1, v1[l], acc[1][1][l]);
            acc[1][2][l] = madd::<FMA>(w1, v2[l], acc[1][2][l]);
            acc[1][3][l] = madd::<FMA>(w1, v3[l], acc[1][3][l]);
            acc[2][0][l] = madd::<FMA>(w2, v0[l], acc[2][0][l]);
            acc[2][1][l] = madd::<FMA>(w2, v1[l], acc[2][1][l]);
            acc[2][2][l] = madd::<FMA>(w2, v2[l], acc[2][2][l]);
            acc[2][3][l] = madd::<FMA>(w2, v3[l], acc[2][3][l]);
            acc[3][0][l] = madd::<FMA>(w3, v0[l], acc[3][0][l]);
            acc[3][1][l] = madd::<FMA>(w3, v1[l], acc[3][1][l]);
            acc[3][2][l] = madd::<FMA>(w3, v2[l], acc[3][2][l]);
            acc[3][3][l] = madd::<FMA>(w3, v3[l], acc[3][3][l]);
        }
    }
    finish_rx4::<FMA, 4, W>(&acc, [ta, tb, tc, td], [t0, t1, t2, t3])
}

/// Weight rows `R` at a time (`w` holds `R` rows of `k`) against all `rows` input rows:
/// `out[r·rows + j] = w_r · x_j`.
#[inline(always)]
fn skinny_group<const FMA: bool, const R: usize, W: Elem>(
    w: &[W],
    x: &[f32],
    ldx: usize,
    k: usize,
    rows: usize,
    out: &mut [f32],
) {
    let wr: [&[W]; R] = std::array::from_fn(|r| &w[r * k..(r + 1) * k]);
    let row = |j: usize| &x[j * ldx..j * ldx + k];
    let mut j = 0;
    while j + 4 <= rows {
        let cols: [&[f32]; 4] = std::array::from_fn(|c| row(j + c));
        if R == 4 {
            let res = dots4x4::<FMA, W>([wr[0], wr[1], wr[2], wr[3]], cols);
            for (r, v) in res.iter().enumerate() {
                out[r * rows + j..r * rows + j + 4].copy_from_slice(v);
            }
        } else {
            for r in (0..R).step_by(2) {
                let res = dots2x4::<FMA, W>(wr[r], wr[r + 1], cols);
                out[r * rows + j..r * rows + j + 4].copy_from_slice(&res[0]);
                out[(r + 1) * rows + j..(r + 1) * rows + j + 4].copy_from_slice(&res[1]);
            }
        }
        j += 4;
    }
    for jj in j..rows {
        for (r, w_row) in wr.iter().enumerate() {
            out[r * rows + jj] = dot1::<FMA, W>(w_row, row(jj));
        }
    }
}

/// The skinny kernel over a block of weight rows: `out_t[r][j] = w_r · x_j`, four weight rows
/// at a time, then a pair, then one.
#[inline(always)]
fn skinny_block<const FMA: bool, W: Elem>(
    w: &[W],
    x: &[f32],
    ldx: usize,
    k: usize,
    rows: usize,
    out_t: &mut [f32],
) {
    let mut w_quads = w.chunks_exact(4 * k);
    let mut out_quads = out_t.chunks_exact_mut(4 * rows);
    for (wq, oq) in (&mut w_quads).zip(&mut out_quads) {
        skinny_group::<FMA, 4, W>(wq, x, ldx, k, rows, oq);
    }
    let (w_rest, out_rest) = (w_quads.remainder(), out_quads.into_remainder());
    let mut w_pairs = w_rest.chunks_exact(2 * k);
    let mut out_pairs = out_rest.chunks_exact_mut(2 * rows);
    for (wp, op) in (&mut w_pairs).zip(&mut out_pairs) {
        skinny_group::<FMA, 2, W>(wp, x, ldx, k, rows, op);
    }
    for (w_row, out_row) in w_pairs
        .remainder()
        .chunks_exact(k)
        .zip(out_pairs.into_remainder().chunks_exact_mut(rows))
    {
        dots_row::<FMA, W>(w_row, x, ldx, k, out_row);
    }
}

#[inline(always)]
fn skinny_block_f32<const FMA: bool>(
    w: &[f32],
    x: &[f32],
    ldx: usize,
    k: usize,
    rows: usize,
    out: &mut [f32],
) {
    skinny_block::<FMA, f32>(w, x, ldx, k, rows, out)
}

#[inline(always)]
fn skinny_block_bf16<const FMA: bool>(
    w: &[u16],
    x: &[f32],
    ldx: usize,
    k: usize,
    rows: usize,
    out: &mut [f32],
) {
    skinny_block::<FMA, u16>(w, x, ldx, k, rows, out)
}

dispatch!(fn skinny_block_dispatch(w: &[f32], x: &[f32], ldx: usize, k: usize, rows: usize, out_t: &mut [f32]) => skinny_block_f32);
dispatch!(fn skinny_block_bf16_dispatch(w: &[u16], x: &[f32], ldx: usize, k: usize, rows: usize, out_t: &mut [f32]) => skinny_block_bf16);

/// The skinny kernel on weight rows `o0..o1` of `w` (bfloat16 where it has them).
#[allow(clippy::too_many_arguments)]
fn skinny_rows(
    w: &Weights,
    o0: usize,
    o1: usize,
    x: &[f32],
    ldx: usize,
    k: usize,
    rows: usize,
    out: &mut [f32],
) {
    match &w.bf16 {
        Some(w16) => skinny_block_bf16_dispatch(&w16[o0 * k..o1 * k], x, ldx, k, rows, out),
        None => skinny_block_dispatch(&w.f32[o0 * k..o1 * k], x, ldx, k, rows, out),
    }
}

/// The skinny path of [`linear_rows`] (`rows ≤` [`SKINNY_MAX_ROWS`]) on input rows
/// `x[r·ldx..r·ldx + k]`: `out[r·ldo + o] = x_r · w_o`, without bias.
#[allow(clippy::too_many_arguments)]
fn skinny_product(
    x: &[f32],
    ldx: usize,
    rows: usize,
    k: usize,
    w: &Weights,
    m: usize,
    out: &mut [f32],
    ldo: usize,
) {
    let mut out_t = vec![0.0f32; m * rows];
    let x = &x[..(rows - 1) * ldx + k];
    // Split from 64 K multiply-adds (≈ 1 µs of one core): on the spinning helpers a split
    // costs less than that. Measured (`poco bench`, configs/cpu, interleaved): splitting
    // only from 256 K made U-Net steps 0–18 % slower, only from 1 M another 20–30 %.
    if m * k * rows >= PAR_MIN_FLOPS / 32 && rayon::current_num_threads() > 1 {
        // On the spinning helpers (poco_tensor::spin): one task per block of output
        // channels, each writing only its own block.
        poco_tensor::spin::for_each_chunk_mut(&mut out_t, SKINNY_ROWS_PER_TASK * rows, &|t, o| {
            let o0 = t * SKINNY_ROWS_PER_TASK;
            let o1 = o0 + o.len() / rows;
            skinny_rows(w, o0, o1, x, ldx, k, rows, o);
        });
    } else {
        skinny_rows(w, 0, m, x, ldx, k, rows, &mut out_t);
    }
    for r in 0..rows {
        let dst = &mut out[r * ldo..r * ldo + m];
        for (o, d) in dst.iter_mut().enumerate() {
            *d = out_t[o * rows + r];
        }
    }
}

/// A stride-1 convolution's product on its windows, without im2col: `x` holds the padded
/// channels-last input `[len + 2·pad, c]` of one sample, and output row `r` is the window
/// `x[r·c..r·c + k]` (`k` = taps · `c` values, tap-major as im2col lays them out). The same
/// products as im2col followed by [`dense_rows`], bit for bit, for `rows ≤`
/// [`SKINNY_MAX_ROWS`] (the batch-1 U-Net's convolutions).
pub(crate) fn dense_windows(
    x: &[f32],
    c: usize,
    rows: usize,
    k: usize,
    w: &Weights,
    m: usize,
    bias: &[f32],
) -> Vec<f32> {
    assert!(
        (1..=SKINNY_MAX_ROWS).contains(&rows) && x.len() >= (rows - 1) * c + k,
        "dense_windows: {rows} windows of {k} over {} values",
        x.len()
    );
    let mut out = vec![0.0; rows * m];
    skinny_product(x, c, rows, k, w, m, &mut out, m);
    for row in out.chunks_exact_mut(m.max(1)) {
        for (d, &b) in row.iter_mut().zip(bias) {
            *d += b;
        }
    }
    out
}

/// [`linear_rows`] with a bias into a fresh, densely packed `[rows, m]` buffer.
pub(crate) fn dense_rows(
    x: &[f32],
    rows: usize,
    k: usize,
    w: &Weights,
    m: usize,
    bias: &[f32],
) -> Vec<f32> {
    let mut out = vec![0.0; rows * m];
    linear_rows(x, rows, k, w, m, Some(bias), &mut out, m);
    out
}

/// `out[r·ldo + o] = Σ_i x[r·k + i] · w[o·k + i] + bias[o]` for `r < rows`, `o < m`: a Linear
/// layer (or an im2col convolution) on `rows` input rows of width `k`, weights `[m, k]`
/// row-major (their bfloat16 copy on the skinny path, if they have one), written with output
/// row stride `ldo ≥ m`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_rows(
    x: &[f32],
    rows: usize,
    k: usize,
    w: &Weights,
    m: usize,
    bias: Option<&[f32]>,
    out: &mut [f32],
    ldo: usize,
) {
    debug_assert!(x.len() >= rows * k && w.f32.len() >= m * k && ldo >= m);
    debug_assert!(w.bf16.as_ref().is_none_or(|b| b.len() == w.f32.len()));
    debug_assert!(rows == 0 || out.len() >= (rows - 1) * ldo + m);
    if rows == 0 || m == 0 {
        return;
    }
    if rows <= SKINNY_MAX_ROWS {
        skinny_product(x, k, rows, k, w, m, out, ldo);
    } else {
        let par = if rows * m * k < PAR_MIN_FLOPS || rayon::current_num_threads() < 2 {
            Par::Seq
        } else {
            Par::rayon(0)
        };
        let lhs = MatRef::from_row_major_slice(&x[..rows * k], rows, k);
        let rhs = MatRef::from_row_major_slice(&w.f32[..m * k], m, k).transpose();
        let len = (rows - 1) * ldo + m;
        // faer 0.24.4's `MatMut::from_row_major_slice_with_stride_mut` builds a column-major
        // view (strides 1 and row_stride swapped); the transposed column-major view is right.
        let dst = MatMut::from_column_major_slice_with_stride_mut(&mut out[..len], m, rows, ldo)
            .transpose_mut();
        matmul(dst, Accum::Replace, lhs, rhs, 1.0f32, par);
        clear_upper_simd_state();
    }
    if let Some(bias) = bias {
        for r in 0..rows {
            for (d, &b) in out[r * ldo..r * ldo + m].iter_mut().zip(bias) {
                *d += b;
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn naive(x: &[f32], rows: usize, k: usize, w: &[f32], m: usize) -> Vec<f32> {
        let mut out = vec![0.0; rows * m];
        for r in 0..rows {
            for o in 0..m {
                out[r * m + o] = (0..k)
                    .map(|i| x[r * k + i] as f64 * w[o * k + i] as f64)
                    .sum::<f64>() as f32;
            }
        }
        out
    }

    /// Deterministic test values in [−0.5, 0.5).
    pub(crate) fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| {
                (((i as u32).wrapping_mul(2654435761).wrapping_add(seed) >> 8) as f32 / 16777216.0)
                    - 0.5
            })
            .collect()
    }

    #[test]
    fn skinny_and_gemm_paths_match_a_naive_product_for_odd_sizes() {
        for &(rows, k, m) in &[
            (1, 3, 5),
            (3, 37, 70),
            (5, 200, 33),
            (16, 65, 130),
            (17, 40, 9),
            (40, 300, 64),
        ] {
            let x = values(rows * k, 1);
            let w = values(m * k, 2);
            let bias = values(m, 3);
            let mut out = vec![0.0; rows * m];
            linear_rows(
                &x,
                rows,
                k,
                &Weights::new(w.clone()),
                m,
                Some(&bias),
                &mut out,
                m,
            );
            let mut expected = naive(&x, rows, k, &w, m);
            for r in 0..rows {
                for o in 0..m {
                    expected[r * m + o] += bias[o];
                }
            }
            for (a, b) in out.iter().zip(&expected) {
                assert!(
                    (a - b).abs() < 1e-5 * (k as f32).sqrt(),
                    "{rows}×{k}×{m}: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn skinny_path_on_the_spinning_helpers_gives_the_one_thread_bits() {
        // Large enough to be split into tasks (m·k·rows ≥ 128³ / 8): the split over the
        // helpers must not change a single output.
        for &(rows, k, m) in &[(4, 1280, 256), (16, 640, 128), (9, 1000, 70)] {
            let x = values(rows * k, 6);
            let w = Weights::new(values(m * k, 7));
            let bias = values(m, 8);
            let (split, one) = split_and_one_thread(&x, rows, k, &w, m, Some(&bias));
            assert!(same_bits(&split, &one), "{rows}×{k}×{m}");
        }
    }

    /// `linear_rows` on this pool (split over the helpers) and on a one-thread pool.
    fn split_and_one_thread(
        x: &[f32],
        rows: usize,
        k: usize,
        w: &Weights,
        m: usize,
        bias: Option<&[f32]>,
    ) -> (Vec<f32>, Vec<f32>) {
        let mut split = vec![0.0; rows * m];
        linear_rows(x, rows, k, w, m, bias, &mut split, m);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let mut one = vec![0.0; rows * m];
        pool.install(|| linear_rows(x, rows, k, w, m, bias, &mut one, m));
        (split, one)
    }

    fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits())
    }

    #[test]
    fn bf16_rounds_to_nearest_even_and_widens_exactly() {
        // 1 + 2⁻⁸ lies halfway between 1.0 (0x3F80) and 1 + 2⁻⁷ (0x3F81): even, 0x3F80;
        // 1 + 3·2⁻⁸ halfway between 0x3F81 and 0x3F82: even, 0x3F82; just above a half rounds up.
        for (v, bits) in [
            (1.0f32, 0x3f80u16),
            (1.0 + 1.0 / 256.0, 0x3f80),
            (1.0 + 3.0 / 256.0, 0x3f82),
            (f32::from_bits(0x3f80_8001), 0x3f81),
            (-2.0, 0xc000),
            (0.0, 0x0000),
            (f32::INFINITY, 0x7f80),
        ] {
            assert_eq!(to_bf16(v), bits, "{v}");
        }
        assert!(to_bf16(f32::NAN).get().is_nan());
        assert_eq!(0x3f82u16.get(), 1.015_625);
        // Every weight within 2⁻⁸ (relative: half an ulp of 8 significant bits) of its f32 value.
        for v in values(1000, 9) {
            let r = to_bf16(v).get();
            assert!((r - v).abs() <= v.abs() / 256.0, "{v} → {r}");
        }
    }

    #[test]
    fn bf16_skinny_path_splits_over_the_helpers_with_the_one_thread_bits() {
        let (rows, k, m) = (4, 1280, 256);
        let x = values(rows * k, 10);
        let mut w = Weights::new(values(m * k, 11));
        w.add_bf16();
        let (split, one) = split_and_one_thread(&x, rows, k, &w, m, None);
        assert!(same_bits(&split, &one));
        // And it is the product with the rounded weights.
        let rounded: Vec<f32> = w.f32.iter().map(|&v| to_bf16(v).get()).collect();
        let expected = naive(&x, rows, k, &rounded, m);
        for (a, b) in one.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-5 * (k as f32).sqrt(), "{a} vs {b}");
        }
    }

    /// Row by row with the one-row kernel: what every grouping of weight rows must reproduce.
    fn one_row_at_a_time<W: Elem>(w: &[W], x: &[f32], k: usize, rows: usize) -> Vec<f32> {
        let m = w.len() / k;
        let mut out = vec![0.0f32; m * rows];
        for (w_row, o) in w.chunks_exact(k).zip(out.chunks_exact_mut(rows)) {
            dots_row::<false, W>(w_row, x, k, k, o);
        }
        out
    }

    #[test]
    fn four_and_two_weight_row_groups_give_the_one_row_bits() {
        // m = 4·q + 2 + 1 exercises the quads, the pair and the single row; k with and without
        // a tail past the 16-lane chunks; rows with and without a remainder past groups of 4.
        for &(m, k, rows) in &[
            (7usize, 37usize, 5usize),
            (11, 64, 4),
            (4, 16, 8),
            (9, 100, 16),
            (3, 5, 3),
        ] {
            let x = values(rows * k, 3);
            let wf = values(m * k, 4);
            let w16: Vec<u16> = wf.iter().map(|&v| to_bf16(v)).collect();
            let mut got = vec![0.0f32; m * rows];
            skinny_block::<false, f32>(&wf, &x, k, k, rows, &mut got);
            assert_eq!(
                got,
                one_row_at_a_time(&wf, &x, k, rows),
                "f32 m {m} k {k} rows {rows}"
            );
            skinny_block::<false, u16>(&w16, &x, k, k, rows, &mut got);
            assert_eq!(
                got,
                one_row_at_a_time(&w16, &x, k, rows),
                "bf16 m {m} k {k} rows {rows}"
            );
            // The dispatched kernel (AVX-512 where the machine has it) against its own
            // one-row kernel: the same bits for every grouping.
            let mut want = vec![0.0f32; m * rows];
            for (o, w_row) in want.chunks_exact_mut(rows).zip(wf.chunks_exact(k)) {
                skinny_block_dispatch(w_row, &x, k, k, rows, o);
            }
            skinny_block_dispatch(&wf, &x, k, k, rows, &mut got);
            assert_eq!(got, want, "dispatched f32 m {m} k {k} rows {rows}");
        }
    }

    #[test]
    fn strided_output_leaves_the_gaps_alone_on_both_paths() {
        for rows in [3, 40] {
            let (k, m) = (8, 4);
            let x = values(rows * k, 4);
            let w = values(m * k, 5);
            let mut out = vec![7.0; rows * 2 * m];
            linear_rows(
                &x,
                rows,
                k,
                &Weights::new(w.clone()),
                m,
                None,
                &mut out,
                2 * m,
            );
            let expected = naive(&x, rows, k, &w, m);
            for r in 0..rows {
                for o in 0..m {
                    assert!(
                        (out[r * 2 * m + o] - expected[r * m + o]).abs() < 1e-5,
                        "{rows}"
                    );
                    assert_eq!(out[r * 2 * m + m + o], 7.0);
                }
            }
        }
    }
}
