//! Matrix products through faer, on raw row-major slices.
//!
//! faer's `Par::rayon` has no small-size fallback of its own worth relying on (a 32³ product
//! is ~10× slower under rayon than sequentially), so products below [`PAR_MIN_FLOPS`]
//! multiply-adds run with `Par::Seq`. faer's x86 kernels (private-gemm-x86 0.1.22) split
//! the work over tiles of the output and sum each tile's inner dimension in one order, so
//! results are identical between runs at the same thread count (tested).

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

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
/// column-major views of row-major data: measured on AVX-512, faer is about twice as fast when
/// its right operand is column-major, which here means A untransposed. A transposed A is
/// therefore copied into row-major order first (m·k values against m·n·k multiply-adds).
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
    let a_copy;
    let a = if a.transposed && n > 1 {
        a_copy = materialize(&a);
        Operand::new(&a_copy, m, k)
    } else {
        a
    };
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
}

/// The logical matrix of `op` copied into a dense row-major buffer.
fn materialize(op: &Operand<'_>) -> Vec<f32> {
    let (r, c) = op.logical();
    let mut out = vec![0.0f32; r * c];
    if op.transposed {
        // Stored S [c, r] (row stride op.row_stride); logical = Sᵀ. Blocked transpose.
        const BS: usize = 32;
        for i0 in (0..c).step_by(BS) {
            for j0 in (0..r).step_by(BS) {
                for i in i0..(i0 + BS).min(c) {
                    let src = &op.data[i * op.row_stride..];
                    for j in j0..(j0 + BS).min(r) {
                        out[j * c + i] = src[j];
                    }
                }
            }
        }
    } else {
        for i in 0..r {
            out[i * c..(i + 1) * c]
                .copy_from_slice(&op.data[i * op.row_stride..i * op.row_stride + c]);
        }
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
    use rayon::prelude::*;
    let row = |p: usize, out: &mut [f32]| {
        dot_rows(&big[p * k..(p + 1) * k], small, nq, k, out);
    };
    let mut vals = vec![0.0f32; np * nq];
    if may_par && np >= 64 && np * nq * k >= 1 << 20 && rayon::current_num_threads() > 1 {
        let per = np.div_ceil(2 * rayon::current_num_threads()).max(16);
        vals.par_chunks_mut(per * nq)
            .enumerate()
            .for_each(|(c, chunk)| {
                for (i, out) in chunk.chunks_mut(nq).enumerate() {
                    row(c * per + i, out);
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
fn dot_rows(x: &[f32], small: &[f32], nq: usize, k: usize, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above).
            unsafe { dot_rows_avx512(x, small, nq, k, out) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            unsafe { dot_rows_avx2(x, small, nq, k, out) };
            return;
        }
    }
    dot_rows_generic(x, small, nq, k, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dot_rows_avx512(x: &[f32], small: &[f32], nq: usize, k: usize, out: &mut [f32]) {
    dot_rows_generic(x, small, nq, k, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_rows_avx2(x: &[f32], small: &[f32], nq: usize, k: usize, out: &mut [f32]) {
    dot_rows_generic(x, small, nq, k, out)
}

/// Sixteen lanes of fused multiply-adds per row of `small`, four rows at a time (so each
/// chunk of `x` is loaded once per four dot products), then a fixed pairwise lane reduction.
#[inline(always)]
fn dot_rows_generic(x: &[f32], small: &[f32], nq: usize, k: usize, out: &mut [f32]) {
    const L: usize = 16;
    let full = k / L * L;
    let mut q = 0;
    while q < nq {
        let nb = (nq - q).min(4);
        let mut acc = [[0.0f32; L]; 4];
        let mut c = 0;
        while c < full {
            let xv: &[f32; L] = x[c..c + L].try_into().unwrap_or(&[0.0; L]);
            for (r, a) in acc.iter_mut().enumerate().take(nb) {
                let s: &[f32; L] = small[(q + r) * k + c..(q + r) * k + c + L]
                    .try_into()
                    .unwrap_or(&[0.0; L]);
                for l in 0..L {
                    a[l] = xv[l].mul_add(s[l], a[l]);
                }
            }
            c += L;
        }
        for (r, a) in acc.iter().enumerate().take(nb) {
            let srow = &small[(q + r) * k..(q + r + 1) * k];
            let mut tail = 0.0f32;
            for i in full..k {
                tail = x[i].mul_add(srow[i], tail);
            }
            let mut v = *a;
            let mut w = L / 2;
            while w > 0 {
                for l in 0..w {
                    v[l] += v[l + w];
                }
                w /= 2;
            }
            out[q + r] = v[0] + tail;
        }
        q += nb;
    }
}
