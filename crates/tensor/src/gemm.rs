//! Matrix products through faer, on raw row-major slices.
//!
//! faer's `Par::rayon` has no small-size fallback of its own worth relying on (a 32³ product
//! is ~10× slower under rayon than sequentially), so products below [`PAR_MIN_FLOPS`]
//! multiply-adds run with `Par::Seq`. faer parallelises over blocks of the output, never
//! over the inner dimension, so results are identical between runs at the same thread count.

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

    fn view(&self) -> MatRef<'a, f32> {
        let m = MatRef::from_row_major_slice_with_stride(
            self.data,
            self.rows,
            self.cols,
            self.row_stride,
        );
        if self.transposed { m.transpose() } else { m }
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
    let par = par.unwrap_or_else(|| par_for(m, n, k));
    // Not `MatMut::from_row_major_slice_with_stride_mut`: in faer 0.24.4 it builds the view with
    // row stride 1 and column stride `row_stride` (a column-major layout), so products written
    // through it land in the wrong places and past the end of the slice. The transpose of a
    // column-major view is the correct row-major one.
    let c = MatMut::from_column_major_slice_with_stride_mut(dst, n, m, dst_stride).transpose_mut();
    matmul(
        c,
        if accumulate {
            Accum::Add
        } else {
            Accum::Replace
        },
        a.view(),
        b.view(),
        1.0f32,
        par,
    );
}
