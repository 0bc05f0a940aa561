//! Matrix products through faer, on raw row-major slices.
//!
//! faer's `Par::rayon` has no small-size fallback of its own worth relying on (a 32³ product
//! is ~10× slower under rayon than sequentially), so products below [`PAR_MIN_FLOPS`]
//! multiply-adds run with `Par::Seq`. faer's x86 kernels (private-gemm-x86 0.1.22) split
//! the work over tiles of the output and sum each tile's inner dimension in one order, so
//! results are identical between runs at the same thread count (tested).

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

pub(crate) use crate::simd::clear_upper_simd_state;

/// Products with fewer multiply-adds (m·n·k) than this run on one thread.
pub(crate) const PAR_MIN_FLOPS: usize = 128 * 128 * 128;

/// A matrix operand: a row-major slice with its logical size, optionally transposed.
#[derive(Clone, Copy)]
pub(crate) struct Operand<'a> {
    pub data: &'a [f32],
    /// Rows and columns of the stored (untransposed) matrix.
    pub rows: usize,
    pub cols: usize,
    /// Row stride of the stored matrix (≥ cols).
    pub row_stride: usize,
    pub transposed: bool,
}

impl<'a> Operand<'a> {
    /// A dense row-major `rows × cols` matrix.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Operand<'a> {
        Operand {
            data,
            rows,
            cols,
            row_stride: cols,
            transposed: false,
        }
    }

    /// The transpose of this operand (no copy).
    pub fn t(self) -> Operand<'a> {
        Operand {
            transposed: !self.transposed,
            ..self
        }
    }

    fn logical(&self) -> (usize, usize) {
        if self.transposed {
            (self.cols, self.rows)
        } else {
            (self.rows, self.cols)
        }
    }

    /// The transpose of the logical matrix, as a faer view (no copy): column-major when the
    /// operand is stored untransposed.
    fn transposed_view(&self) -> MatRef<'a, f32> {
        if self.transposed {
            // Logical = Sᵀ with S stored row-major [rows, cols]: the transpose is S itself.
            MatRef::from_row_major_slice_with_stride(
                self.data,
                self.rows,
                self.cols,
                self.row_stride,
            )
        } else {
            // Logical = S: Sᵀ [cols, rows] is S's memory read column-major.
            MatRef::from_column_major_slice_with_stride(
                self.data,
                self.cols,
                self.rows,
                self.row_stride,
            )
        }
    }
}

/// The parallelism for an m×n×k product.
pub(crate) fn par_for(m: usize, n: usize, k: usize) -> Par {
    if m.saturating_mul(n).saturating_mul(k) < PAR_MIN_FLOPS || rayon::current_num_threads() < 2 {
        Par::Seq
    } else {
        Par::rayon(0)
    }
}

/// `dst = a·b` (or `dst += a·b` when `accumulate`), dst row-major `m × n` with row stride
/// `dst_stride`. The caller guarantees the logical shapes agree (checked in debug builds).
///
/// faer is handed the column-major form of the problem, Cᵀ = Bᵀ·Aᵀ, whose three operands are
/// views of the row-major data, transposed or not, without copies. (Until 2026-12 a transposed
/// A was first copied into row-major order; measured with faer 0.24 on AVX-512 that copy made
/// the weight-gradient products of per-point layers — m, n ≤ 256, k = 32 768 — 3–4× slower and
/// square products 10–40 % slower, so it was removed.)
pub(crate) fn gemm(
    dst: &mut [f32],
    dst_stride: usize,
    a: Operand<'_>,
    b: Operand<'_>,
    accumulate: bool,
    par: Option<Par>,
) {
    let (m, k) = a.logical();
    let (k2, n) = b.logical();
    debug_assert_eq!(k, k2);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                dst[r * dst_stride..r * dst_stride + n].fill(0.0);
            }
        }
        return;
    }
    // Skinny products (batch-1 Linear, batch-1 conv1d): stream the large operand once and take
    // a few dot products per row of it.
    if n <= SKINNY && !a.transposed {
        let bt_copy;
        let bt: &[f32] = if b.transposed && b.row_stride == k {
            b.data
        } else {
            bt_copy = materialize(&b.t());
            &bt_copy
        };
        if a.row_stride == k {
            dots(
                a.data,
                m,
                bt,
                n,
                k,
                dst,
                dst_stride,
                1,
                accumulate,
                par.is_none(),
            );
            return;
        }
    }
    if m <= SKINNY && b.transposed && b.row_stride == k {
        let a_copy;
        let ad: &[f32] = if !a.transposed && a.row_stride == k {
            a.data
        } else {
            a_copy = materialize(&a);
            &a_copy
        };
        // C[i, j] = dot(S[j], A[i]) with S = the stored rows of B: S is the large operand.
        dots(
            b.data,
            n,
            ad,
            m,
            k,
            dst,
            1,
            dst_stride,
            accumulate,
            par.is_none(),
        );
        return;
    }
    let par = par.unwrap_or_else(|| par_for(m, n, k));
    // Not `MatMut::from_row_major_slice_with_stride_mut`: in faer 0.24.4 it builds the view
    // with row stride 1 and column stride `row_stride` (a column-major layout), so products
    // written through it land in the wrong places and past the end of the slice.
    let ct = MatMut::from_column_major_slice_with_stride_mut(dst, n, m, dst_stride);
    matmul(
        ct,
        if accumulate {
            Accum::Add
        } else {
            Accum::Replace
        },
        b.transposed_view(),
        a.transposed_view(),
        1.0f32,
        par,
    );
    // faer's AVX-512 kernels return with the upper vector state dirty, on this thread and on
    // every rayon worker that ran a piece of the product.
    clear_upper_simd_state();
    if par != Par::Seq {
        rayon::broadcast(|_| clear_upper_simd_state());
    }
}

/// The logical matrix of `op` copied into a dense row-major buffer.
fn materialize(op: &Operand<'_>) -> Vec<f32> {
    let (r, c) = op.logical();
    if op.transposed {
        // Stored S [c, r] (row stride op.row_stride); logical = Sᵀ.
        return crate::ops::layout::transpose_2d(op.data, c, r, op.row_stride);
    }
    let mut out = vec![0.0f32; r * c];
    for i in 0..r {
        out[i * c..(i + 1) * c].copy_from_slice(&op.data[i * op.row_stride..i * op.row_stride + c]);
    }
    out
}

/// Products with at most this many rows (or columns) use [`dots`] instead of faer.
const SKINNY: usize = 16;

/// `dst[p·sp + q·sq] (+)= Σ_k big[p, k]·small[q, k]` for `big` `[np, k]` and `small` `[nq, k]`
/// (both row-major, contiguous rows): each row of `big` is read once from memory and dotted
/// with all the (cached) rows of `small`. Rows of `big` are split over threads when the product
/// is large and `may_par`; every output is one dot product in a fixed order, with the same
/// sixteen-lane accumulation on every instruction set, so results do not depend on the
/// thread count or the CPU.
#[allow(clippy::too_many_arguments)]
fn dots(
    big: &[f32],
    np: usize,
    small: &[f32],
    nq: usize,
    k: usize,
    dst: &mut [f32],
    sp: usize,
    sq: usize,
    accumulate: bool,
    may_par: bool,
) {
    let row = |p: usize, out: &mut [f32]| {
        dot_rows(&big[p * k..(p + 1) * k], small, nq, k, out);
    };
    let mut vals = vec![0.0f32; np * nq];
    if may_par && np >= 64 && np * nq * k >= 1 << 20 && rayon::current_num_threads() > 1 {
        // Batch-1 products follow each other in quick succession: on the spinning helpers
        // (crate::spin), not rayon's sleeping workers. Chunk c holds rows c·per.. .
        let per = np.div_ceil(2 * rayon::current_num_threads()).max(16);
        crate::spin::for_each_chunk_mut(&mut vals, per * nq, &|c, chunk| {
            for (i, o) in chunk.chunks_mut(nq.max(1)).enumerate() {
                row(c * per + i, o);
            }
        });
    } else {
        for (p, out) in vals.chunks_mut(nq.max(1)).enumerate().take(np) {
            row(p, out);
        }
    }
    for p in 0..np {
        for q in 0..nq {
            let d = &mut dst[p * sp + q * sq];
            let v = vals[p * nq + q];
            *d = if accumulate { *d + v } else { v };
        }
    }
}

/// `out[q] = Σ_k x[k]·small[q, k]` for q < nq, dispatched to the widest vector unit.
///
/// Every path computes the same thing in the same order: four independent accumulators of
/// sixteen lanes per dot product over chunks of 64 (then 16) elements, fused multiply-adds,
/// a fixed reduction (accumulators pairwise, lanes pairwise), then the scalar tail. FMA is
/// correctly rounded, so the AVX-512, AVX2 and scalar paths give bit-identical results.
fn dot_rows(x: &[f32], small: &[f32], nq: usize, k: usize, out: &mut [f32]) {
    debug_assert!(x.len() >= k && small.len() >= nq * k && out.len() >= nq);
    if x.len() < k || small.len() < nq * k || out.len() < nq {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: AVX-512F is available (checked just above); bounds checked at entry.
            unsafe { dot_row_blocks(x, small, nq, k, out, &simd::AVX512_BLOCKS) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: AVX2 and FMA are available (checked just above); bounds as above.
            unsafe { dot_row_blocks(x, small, nq, k, out, &simd::AVX2_BLOCKS) };
            return;
        }
    }
    for q in 0..nq {
        out[q] = dot_scalar(x, &small[q * k..(q + 1) * k], k);
    }
}

/// One vector path's dot-product kernels for a block of one, two, three and four rows.
#[cfg(target_arch = "x86_64")]
type DotBlocks = [unsafe fn(&[f32], &[f32], usize, &mut [f32]); 4];

/// [`dot_rows`] on one vector path: blocks of four rows (the last one possibly shorter), each
/// with the kernel of `blocks` for its row count.
///
/// # Safety
/// The CPU must support the instructions `blocks` is built for; `x` must hold k values, `small`
/// nq·k and `out` nq.
#[cfg(target_arch = "x86_64")]
unsafe fn dot_row_blocks(
    x: &[f32],
    small: &[f32],
    nq: usize,
    k: usize,
    out: &mut [f32],
    blocks: &DotBlocks,
) {
    let mut q = 0;
    while q < nq {
        let rows = &small[q * k..];
        // SAFETY: the caller vouches for the CPU; the slices hold k values per row for
        // min(4, nq − q) rows.
        unsafe { blocks[(nq - q).min(4) - 1](x, rows, k, &mut out[q..]) };
        q += 4;
    }
}

/// Sixteen-lane reduction shared by every path: accumulators pairwise, lanes pairwise.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane indices mirror the vector code
fn reduce_lanes(a: &[[f32; 16]; 4]) -> f32 {
    let mut v = [0.0f32; 16];
    for l in 0..16 {
        v[l] = (a[0][l] + a[1][l]) + (a[2][l] + a[3][l]);
    }
    let mut w = 8;
    while w > 0 {
        for l in 0..w {
            v[l] += v[l + w];
        }
        w /= 2;
    }
    v[0]
}

/// The scalar reference of the vector paths (same lanes, same order, `mul_add` = FMA).
#[allow(clippy::needless_range_loop)] // lane indices mirror the vector code
fn dot_scalar(x: &[f32], y: &[f32], k: usize) -> f32 {
    let mut acc = [[0.0f32; 16]; 4];
    let wide = k / 64 * 64;
    let full = k / 16 * 16;
    let mut c = 0;
    while c < wide {
        for (u, a) in acc.iter_mut().enumerate() {
            for l in 0..16 {
                let i = c + u * 16 + l;
                a[l] = x[i].mul_add(y[i], a[l]);
            }
        }
        c += 64;
    }
    while c < full {
        for l in 0..16 {
            acc[0][l] = x[c + l].mul_add(y[c + l], acc[0][l]);
        }
        c += 16;
    }
    let mut tail = 0.0f32;
    for i in full..k {
        tail = x[i].mul_add(y[i], tail);
    }
    reduce_lanes(&acc) + tail
}

#[cfg(target_arch = "x86_64")]
#[allow(clippy::needless_range_loop)] // lane and row indices mirror the register layout
mod simd {
    //! The dot-product kernels of [`super::dot_rows`] with explicit AVX-512 / AVX2 intrinsics.
    use std::arch::x86_64::*;

    use super::DotBlocks;

    /// [`dot_block_avx512`] for one to four rows.
    pub(super) const AVX512_BLOCKS: DotBlocks = [
        dot_block_avx512::<1>,
        dot_block_avx512::<2>,
        dot_block_avx512::<3>,
        dot_block_avx512::<4>,
    ];

    /// [`dot_block_avx2`] for one to four rows.
    pub(super) const AVX2_BLOCKS: DotBlocks = [
        dot_block_avx2::<1>,
        dot_block_avx2::<2>,
        dot_block_avx2::<3>,
        dot_block_avx2::<4>,
    ];

    /// R dot products of `x[..k]` with rows `rows[r·k..(r + 1)·k]`.
    ///
    /// # Safety
    /// The CPU must support AVX-512F; `x` must hold k values and `rows` R·k values.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn dot_block_avx512<const R: usize>(
        x: &[f32],
        rows: &[f32],
        k: usize,
        out: &mut [f32],
    ) {
        let xp = x.as_ptr();
        let rp: [*const f32; R] = std::array::from_fn(|r| rows[r * k..].as_ptr());
        let mut acc = [[_mm512_setzero_ps(); 4]; R];
        let wide = k / 64 * 64;
        let full = k / 16 * 16;
        let mut c = 0;
        // SAFETY (loads): c + 64 ≤ wide ≤ k and c + 16 ≤ full ≤ k below.
        while c < wide {
            for u in 0..4 {
                let xv = unsafe { _mm512_loadu_ps(xp.add(c + 16 * u)) };
                for r in 0..R {
                    let yv = unsafe { _mm512_loadu_ps(rp[r].add(c + 16 * u)) };
                    acc[r][u] = _mm512_fmadd_ps(xv, yv, acc[r][u]);
                }
            }
            c += 64;
        }
        while c < full {
            let xv = unsafe { _mm512_loadu_ps(xp.add(c)) };
            for r in 0..R {
                let yv = unsafe { _mm512_loadu_ps(rp[r].add(c)) };
                acc[r][0] = _mm512_fmadd_ps(xv, yv, acc[r][0]);
            }
            c += 16;
        }
        for r in 0..R {
            // `reduce_lanes` in registers, same additions in the same order: accumulators
            // pairwise, then lanes l + 8, l + 4, l + 2, l + 1.
            let v16 = _mm512_add_ps(
                _mm512_add_ps(acc[r][0], acc[r][1]),
                _mm512_add_ps(acc[r][2], acc[r][3]),
            );
            let lo = _mm512_castps512_ps256(v16);
            let hi = _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(v16)));
            let y = &rows[r * k..(r + 1) * k];
            let mut tail = 0.0f32;
            for i in full..k {
                tail = x[i].mul_add(y[i], tail);
            }
            out[r] = reduce8(_mm256_add_ps(lo, hi)) + tail;
        }
    }

    /// Lanes l + 4, l + 2, l + 1 of eight, pairwise (the tail of `reduce_lanes`).
    #[target_feature(enable = "avx")]
    fn reduce8(v8: __m256) -> f32 {
        let v4 = _mm_add_ps(_mm256_castps256_ps128(v8), _mm256_extractf128_ps::<1>(v8));
        let v2 = _mm_add_ps(v4, _mm_movehl_ps(v4, v4));
        let v1 = _mm_add_ss(v2, _mm_shuffle_ps::<1>(v2, v2));
        _mm_cvtss_f32(v1)
    }

    /// As [`dot_block_avx512`], each sixteen-lane accumulator held as two eight-lane halves.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA; `x` must hold k values and `rows` R·k values.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot_block_avx2<const R: usize>(
        x: &[f32],
        rows: &[f32],
        k: usize,
        out: &mut [f32],
    ) {
        let xp = x.as_ptr();
        let rp: [*const f32; R] = std::array::from_fn(|r| rows[r * k..].as_ptr());
        let mut acc = [[[_mm256_setzero_ps(); 2]; 4]; R];
        let wide = k / 64 * 64;
        let full = k / 16 * 16;
        let mut c = 0;
        // SAFETY (loads): c + 64 ≤ wide ≤ k and c + 16 ≤ full ≤ k below.
        while c < wide {
            for u in 0..4 {
                for h in 0..2 {
                    let o = c + 16 * u + 8 * h;
                    let xv = unsafe { _mm256_loadu_ps(xp.add(o)) };
                    for r in 0..R {
                        let yv = unsafe { _mm256_loadu_ps(rp[r].add(o)) };
                        acc[r][u][h] = _mm256_fmadd_ps(xv, yv, acc[r][u][h]);
                    }
                }
            }
            c += 64;
        }
        while c < full {
            for h in 0..2 {
                let xv = unsafe { _mm256_loadu_ps(xp.add(c + 8 * h)) };
                for r in 0..R {
                    let yv = unsafe { _mm256_loadu_ps(rp[r].add(c + 8 * h)) };
                    acc[r][0][h] = _mm256_fmadd_ps(xv, yv, acc[r][0][h]);
                }
            }
            c += 16;
        }
        for r in 0..R {
            // As in the AVX-512 kernel: lanes 0–7 and 8–15 are the two halves.
            let half = |h: usize| {
                _mm256_add_ps(
                    _mm256_add_ps(acc[r][0][h], acc[r][1][h]),
                    _mm256_add_ps(acc[r][2][h], acc[r][3][h]),
                )
            };
            let y = &rows[r * k..(r + 1) * k];
            let mut tail = 0.0f32;
            for i in full..k {
                tail = x[i].mul_add(y[i], tail);
            }
            out[r] = reduce8(_mm256_add_ps(half(0), half(1))) + tail;
        }
    }
}

#[cfg(test)]
mod dot_tests {
    use super::{dot_rows, dot_scalar};

    fn values(n: usize, seed: u32) -> Vec<f32> {
        let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state as f32 / u32::MAX as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// Every vector path gives the scalar reference's bits (same lanes, same order, FMA), for
    /// lengths around the 16- and 64-element chunk edges and 1–5 rows at a time.
    #[test]
    fn vector_dot_kernels_are_bit_identical_to_the_scalar_reference() {
        for k in [1, 15, 16, 17, 63, 64, 65, 127, 200, 1000] {
            for nq in 1..=5 {
                let x = values(k, k as u32);
                let small = values(nq * k, 7 + nq as u32);
                let mut got = vec![0.0f32; nq];
                dot_rows(&x, &small, nq, k, &mut got);
                #[cfg(target_arch = "x86_64")]
                let avx2 = (std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma"))
                .then(|| {
                    let mut out = vec![0.0f32; nq];
                    let mut q = 0;
                    while q < nq {
                        let rows = &small[q * k..];
                        // SAFETY: AVX2 and FMA detected above; rows hold min(4, nq − q)·k values.
                        unsafe {
                            match nq - q {
                                1 => super::simd::dot_block_avx2::<1>(&x, rows, k, &mut out[q..]),
                                2 => super::simd::dot_block_avx2::<2>(&x, rows, k, &mut out[q..]),
                                3 => super::simd::dot_block_avx2::<3>(&x, rows, k, &mut out[q..]),
                                _ => super::simd::dot_block_avx2::<4>(&x, rows, k, &mut out[q..]),
                            }
                        }
                        q += 4;
                    }
                    out
                });
                for q in 0..nq {
                    let want = dot_scalar(&x, &small[q * k..(q + 1) * k], k);
                    assert_eq!(got[q].to_bits(), want.to_bits(), "k {k}, nq {nq}, row {q}");
                    #[cfg(target_arch = "x86_64")]
                    if let Some(a) = &avx2 {
                        assert_eq!(
                            a[q].to_bits(),
                            want.to_bits(),
                            "avx2: k {k}, nq {nq}, row {q}"
                        );
                    }
                    let exact: f64 = (0..k).map(|i| x[i] as f64 * small[q * k + i] as f64).sum();
                    assert!((want as f64 - exact).abs() <= 1e-5 * (k as f64).sqrt());
                }
            }
        }
    }
}
