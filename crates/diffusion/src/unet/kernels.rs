//! Inference kernels of the packed U-Net, on channels-last activations (`[B·L, C]`, one row per
//! batch entry and position).
//!
//! A batch-1 U-Net step is weight-bound: every weight is read once and used for only `L ≤ 16`
//! positions. [`linear_rows`] therefore has two paths: for few rows a "skinny" kernel that
//! streams each weight row once and forms up to four dot products per pass (explicit 16-lane
//! accumulators, compiled for AVX-512 or AVX2+FMA when the CPU has them, parallel over output
//! channels); for many rows faer's GEMM. Both sum in a fixed order, so results do not depend on
//! the thread count.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Rows (batch·positions) up to which the skinny kernel beats GEMM.
pub(crate) const SKINNY_MAX_ROWS: usize = 16;

/// Output channels per parallel task of the skinny kernel.
const SKINNY_ROWS_PER_TASK: usize = 32;

/// Lanes per accumulator: one AVX-512 register, two AVX2 registers.
const LANES: usize = 16;

/// Products with fewer multiply-adds than this run on one thread in faer.
const PAR_MIN_FLOPS: usize = 128 * 128 * 128;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum SimdLevel {
    Avx512,
    Avx2Fma,
    Portable,
}

fn simd_level() -> SimdLevel {
    static LEVEL: std::sync::OnceLock<SimdLevel> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return SimdLevel::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return SimdLevel::Avx2Fma;
            }
        }
        SimdLevel::Portable
    })
}

#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Sums 16 lanes in a fixed pairwise order.
#[inline(always)]
fn reduce(lanes: &[f32; LANES]) -> f32 {
    let mut v = *lanes;
    let mut width = LANES / 2;
    while width > 0 {
        for i in 0..width {
            v[i] += v[i + width];
        }
        width /= 2;
    }
    v[0]
}

/// Dot products of one weight row with `COLS` input rows, 16 lanes at a time.
#[inline(always)]
fn dots_block<const FMA: bool, const COLS: usize>(w: &[f32], x: [&[f32]; COLS]) -> [f32; COLS] {
    let mut acc = [[0.0f32; LANES]; COLS];
    let whole = w.len() / LANES * LANES;
    let (w_body, w_tail) = w.split_at(whole);
    for (chunk, wv) in w_body.chunks_exact(LANES).enumerate() {
        let start = chunk * LANES;
        for c in 0..COLS {
            let xv = &x[c][start..start + LANES];
            for l in 0..LANES {
                acc[c][l] = madd::<FMA>(wv[l], xv[l], acc[c][l]);
            }
        }
    }
    let mut out = [0.0f32; COLS];
    for c in 0..COLS {
        let mut tail = 0.0f32;
        for (i, &wt) in w_tail.iter().enumerate() {
            tail = madd::<FMA>(wt, x[c][whole + i], tail);
        }
        out[c] = reduce(&acc[c]) + tail;
    }
    out
}

/// `out[j] = w · x_j` for the `rows` input rows of `x` (`[rows, k]`).
#[inline(always)]
fn dots_row<const FMA: bool>(w: &[f32], x: &[f32], k: usize, out: &mut [f32]) {
    let rows = out.len();
    let mut j = 0;
    while j + 4 <= rows {
        let r = dots_block::<FMA, 4>(
            w,
            [
                &x[j * k..(j + 1) * k],
                &x[(j + 1) * k..(j + 2) * k],
                &x[(j + 2) * k..(j + 3) * k],
                &x[(j + 3) * k..(j + 4) * k],
            ],
        );
        out[j..j + 4].copy_from_slice(&r);
        j += 4;
    }
    while j < rows {
        out[j] = dots_block::<FMA, 1>(w, [&x[j * k..(j + 1) * k]])[0];
        j += 1;
    }
}

/// The skinny kernel over a block of weight rows: `out_t[r][j] = w_r · x_j`.
#[inline(always)]
fn skinny_block<const FMA: bool>(w: &[f32], x: &[f32], k: usize, rows: usize, out_t: &mut [f32]) {
    for (w_row, out_row) in w.chunks_exact(k).zip(out_t.chunks_exact_mut(rows)) {
        dots_row::<FMA>(w_row, x, k, out_row);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn skinny_block_avx512(w: &[f32], x: &[f32], k: usize, rows: usize, out_t: &mut [f32]) {
    skinny_block::<true>(w, x, k, rows, out_t)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn skinny_block_avx2(w: &[f32], x: &[f32], k: usize, rows: usize, out_t: &mut [f32]) {
    skinny_block::<true>(w, x, k, rows, out_t)
}

fn skinny_block_dispatch(w: &[f32], x: &[f32], k: usize, rows: usize, out_t: &mut [f32]) {
    match simd_level() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `simd_level` detected AVX-512F, AVX2 and FMA on this CPU at run time.
        SimdLevel::Avx512 => unsafe { skinny_block_avx512(w, x, k, rows, out_t) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `simd_level` detected AVX2 and FMA on this CPU at run time.
        SimdLevel::Avx2Fma => unsafe { skinny_block_avx2(w, x, k, rows, out_t) },
        _ => skinny_block::<false>(w, x, k, rows, out_t),
    }
}

/// `out[r·ldo + o] = Σ_i x[r·k + i] · w[o·k + i] + bias[o]` for `r < rows`, `o < m`: a Linear
/// layer (or an im2col convolution) on `rows` input rows of width `k`, weights `[m, k]`
/// row-major, written with output row stride `ldo ≥ m`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_rows(
    x: &[f32],
    rows: usize,
    k: usize,
    w: &[f32],
    m: usize,
    bias: Option<&[f32]>,
    out: &mut [f32],
    ldo: usize,
) {
    debug_assert!(x.len() >= rows * k && w.len() >= m * k && ldo >= m);
    debug_assert!(rows == 0 || out.len() >= (rows - 1) * ldo + m);
    if rows == 0 || m == 0 {
        return;
    }
    if rows <= SKINNY_MAX_ROWS {
        let mut out_t = vec![0.0f32; m * rows];
        let x = &x[..rows * k];
        let w = &w[..m * k];
        if m * k * rows >= PAR_MIN_FLOPS / 8 && rayon::current_num_threads() > 1 {
            out_t
                .par_chunks_mut(SKINNY_ROWS_PER_TASK * rows)
                .zip(w.par_chunks(SKINNY_ROWS_PER_TASK * k))
                .for_each(|(o, wb)| skinny_block_dispatch(wb, x, k, rows, o));
        } else {
            skinny_block_dispatch(w, x, k, rows, &mut out_t);
        }
        for r in 0..rows {
            let dst = &mut out[r * ldo..r * ldo + m];
            for (o, d) in dst.iter_mut().enumerate() {
                *d = out_t[o * rows + r];
            }
        }
    } else {
        let par = if rows * m * k < PAR_MIN_FLOPS || rayon::current_num_threads() < 2 {
            Par::Seq
        } else {
            Par::rayon(0)
        };
        let lhs = MatRef::from_row_major_slice(&x[..rows * k], rows, k);
        let rhs = MatRef::from_row_major_slice(&w[..m * k], m, k).transpose();
        let len = (rows - 1) * ldo + m;
        // faer 0.24.4's `MatMut::from_row_major_slice_with_stride_mut` builds a column-major
        // view (strides 1 and row_stride swapped); the transposed column-major view is right.
        let dst = MatMut::from_column_major_slice_with_stride_mut(&mut out[..len], m, rows, ldo)
            .transpose_mut();
        matmul(dst, Accum::Replace, lhs, rhs, 1.0f32, par);
    }
    if let Some(bias) = bias {
        for r in 0..rows {
            for (d, &b) in out[r * ldo..r * ldo + m].iter_mut().zip(bias) {
                *d += b;
            }
        }
    }
}

/// Mish, `x · tanh(softplus(x))`, with PyTorch's softplus threshold (x > 20 passes through).
/// Uses `tanh(ln(1 + eˣ)) = n/(n + 2)` with `n = eˣ(eˣ + 2)`.
#[inline(always)]
pub(crate) fn mish(x: f32) -> f32 {
    if x > 20.0 {
        return x;
    }
    let e = x.exp();
    let n = e * (e + 2.0);
    x * n / (n + 2.0)
}

/// im2col for a 1-D convolution on channels-last input `[batch, len, c]`: one output row per
/// (batch entry, output position), holding the `k` input rows of its window side by side
/// (zeros outside the sequence). Returns the output length.
#[allow(clippy::too_many_arguments)]
pub(crate) fn im2col(
    x: &[f32],
    batch: usize,
    len: usize,
    c: usize,
    k: usize,
    stride: usize,
    pad: usize,
    out: &mut Vec<f32>,
) -> usize {
    let out_len = (len + 2 * pad - k) / stride + 1;
    out.clear();
    out.resize(batch * out_len * k * c, 0.0);
    for b in 0..batch {
        for p in 0..out_len {
            let row = &mut out[(b * out_len + p) * k * c..(b * out_len + p + 1) * k * c];
            for j in 0..k {
                let src = (p * stride + j) as isize - pad as isize;
                if (0..len as isize).contains(&src) {
                    let s = (b * len + src as usize) * c;
                    row[j * c..(j + 1) * c].copy_from_slice(&x[s..s + c]);
                }
            }
        }
    }
    out_len
}

/// In place on `[batch, len, c]`: GroupNorm (biased variance, ε = 1e-5, affine γ/β), then Mish,
/// then (when given) FiLM with per-(batch entry, channel) `scale` and `shift` read from
/// `film[b·film_stride + scale_offset + ch]` / `[… + shift_offset + ch]`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn group_norm_mish_film(
    x: &mut [f32],
    batch: usize,
    len: usize,
    c: usize,
    groups: usize,
    gamma: &[f32],
    beta: &[f32],
    film: Option<FilmView<'_>>,
) {
    let per_group = c / groups;
    let count = (per_group * len) as f64;
    let mut coef_mul = vec![0.0f32; c];
    let mut coef_add = vec![0.0f32; c];
    let mut film_scale = vec![1.0f32; c];
    let mut film_shift = vec![0.0f32; c];
    let mut sums = vec![0.0f64; groups];
    for b in 0..batch {
        let sample = &mut x[b * len * c..(b + 1) * len * c];
        sums.fill(0.0);
        for row in sample.chunks_exact(c) {
            for (sum, part) in sums.iter_mut().zip(row.chunks_exact(per_group)) {
                *sum += part.iter().map(|&v| v as f64).sum::<f64>();
            }
        }
        let means: Vec<f64> = sums.iter().map(|s| s / count).collect();
        sums.fill(0.0);
        for row in sample.chunks_exact(c) {
            for ((sum, part), &mean) in sums.iter_mut().zip(row.chunks_exact(per_group)).zip(&means)
            {
                *sum += part.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>();
            }
        }
        // y = (x − μ)/σ·γ + β = x·a + d per channel, with a = γ/σ and d = β − μγ/σ.
        for ch in 0..c {
            let g = ch / per_group;
            let inv_std = 1.0 / (sums[g] / count + 1e-5).sqrt();
            coef_mul[ch] = (gamma[ch] as f64 * inv_std) as f32;
            coef_add[ch] = (beta[ch] as f64 - means[g] * gamma[ch] as f64 * inv_std) as f32;
            if let Some(f) = &film {
                (film_scale[ch], film_shift[ch]) = f.at(b, ch);
            }
        }
        for row in sample.chunks_exact_mut(c) {
            for ch in 0..c {
                let v = mish(row[ch] * coef_mul[ch] + coef_add[ch]);
                row[ch] = if film.is_some() {
                    v * film_scale[ch] + film_shift[ch]
                } else {
                    v
                };
            }
        }
    }
}

/// Where a block's FiLM scale and shift sit in the batch's projected condition.
#[derive(Clone, Copy)]
pub(crate) struct FilmView<'a> {
    /// `[batch, stride]`: every block's FiLM outputs for each batch entry.
    pub data: &'a [f32],
    pub stride: usize,
    /// Offset of this block's scales (`None`: bias-only FiLM, scale 1).
    pub scale_offset: Option<usize>,
    /// Offset of this block's shifts.
    pub shift_offset: usize,
}

impl FilmView<'_> {
    #[inline(always)]
    fn at(&self, b: usize, ch: usize) -> (f32, f32) {
        let row = &self.data[b * self.stride..(b + 1) * self.stride];
        let scale = self.scale_offset.map_or(1.0, |o| row[o + ch]);
        (scale, row[self.shift_offset + ch])
    }
}

/// Diffusion Policy's sinusoidal step embedding, computed the way PyTorch does in f32:
/// `f_i = exp(i · −ln(10⁴)/(d/2 − 1))`, `emb = [sin(t f_i), cos(t f_i)]`.
pub(crate) fn sinusoidal_embedding(times: &[f32], dim: usize) -> Vec<f32> {
    let half = dim / 2;
    let scale = -((10000.0f64).ln() / (half - 1) as f64) as f32;
    let freqs: Vec<f32> = (0..half).map(|i| (i as f32 * scale).exp()).collect();
    let mut out = vec![0.0f32; times.len() * dim];
    for (row, &t) in out.chunks_exact_mut(dim).zip(times) {
        for (i, &f) in freqs.iter().enumerate() {
            let angle = t * f;
            row[i] = angle.sin();
            row[half + i] = angle.cos();
        }
    }
    out
}

#[cfg(test)]
mod tests {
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

    fn values(n: usize, seed: u32) -> Vec<f32> {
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
            linear_rows(&x, rows, k, &w, m, Some(&bias), &mut out, m);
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
    fn strided_output_leaves_the_gaps_alone_on_both_paths() {
        for rows in [3, 40] {
            let (k, m) = (8, 4);
            let x = values(rows * k, 4);
            let w = values(m * k, 5);
            let mut out = vec![7.0; rows * 2 * m];
            linear_rows(&x, rows, k, &w, m, None, &mut out, 2 * m);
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

    #[test]
    fn mish_matches_its_definition_including_the_softplus_threshold() {
        for &x in &[-30.0f32, -5.0, -0.5, 0.0, 0.3, 2.0, 19.0, 25.0] {
            let xd = x as f64;
            let softplus = if xd > 20.0 { xd } else { xd.exp().ln_1p() };
            let expected = xd * softplus.tanh();
            assert!(
                (mish(x) as f64 - expected).abs() < 1e-6 * expected.abs().max(1.0),
                "{x}"
            );
        }
    }

    #[test]
    fn im2col_gathers_padded_windows() {
        // batch 1, len 3, 1 channel, k 3, pad 1: rows [0,1,2], [1,2,3], [2,3,0] of x = 1,2,3.
        let mut out = Vec::new();
        let len = im2col(&[1.0, 2.0, 3.0], 1, 3, 1, 3, 1, 1, &mut out);
        assert_eq!(len, 3);
        assert_eq!(out, vec![0.0, 1.0, 2.0, 1.0, 2.0, 3.0, 2.0, 3.0, 0.0]);
        // stride 2, k 3, pad 1 on len 4: windows at −1..1 and 1..3.
        let len = im2col(&[1.0, 2.0, 3.0, 4.0], 1, 4, 1, 3, 2, 1, &mut out);
        assert_eq!(len, 2);
        assert_eq!(out, vec![0.0, 1.0, 2.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn group_norm_normalises_each_group_of_each_sample() {
        // batch 2, len 2, 4 channels, 2 groups, identity affine; Mish applied after.
        let mut x: Vec<f32> = (0..16).map(|i| (i * i) as f32 * 0.1).collect();
        let orig = x.clone();
        let ones = [1.0; 4];
        let zeros = [0.0; 4];
        group_norm_mish_film(&mut x, 2, 2, 4, 2, &ones, &zeros, None);
        for b in 0..2 {
            for g in 0..2 {
                let idx: Vec<usize> = (0..2)
                    .flat_map(|l| (0..2).map(move |c| b * 8 + l * 4 + g * 2 + c))
                    .collect();
                let mean = idx.iter().map(|&i| orig[i] as f64).sum::<f64>() / 4.0;
                let var = idx
                    .iter()
                    .map(|&i| (orig[i] as f64 - mean).powi(2))
                    .sum::<f64>()
                    / 4.0;
                for &i in &idx {
                    let n = ((orig[i] as f64 - mean) / (var + 1e-5).sqrt()) as f32;
                    assert!((x[i] - mish(n)).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn sinusoidal_embedding_matches_the_formula() {
        let emb = sinusoidal_embedding(&[0.0, 10.0], 8);
        assert_eq!(&emb[..8], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        for i in 0..4 {
            let f = (-(10000.0f64).ln() * i as f64 / 3.0).exp();
            assert!((emb[8 + i] as f64 - (10.0 * f).sin()).abs() < 2e-6);
            assert!((emb[12 + i] as f64 - (10.0 * f).cos()).abs() < 2e-6);
        }
    }
}
