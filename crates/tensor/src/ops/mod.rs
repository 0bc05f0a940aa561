//! The differentiable ops, as methods on [`Tensor`](crate::Tensor).
//!
//! Each op checks its inputs, computes its output, and, only when some input tracks
//! gradients and grad mode is on, records a backward closure.

pub(crate) mod binary;
pub(crate) mod conv;
pub(crate) mod conv1d_cl;
pub(crate) mod conv2d_direct;
pub(crate) mod conv2d_lanes;
pub(crate) mod conv2d_winograd;
pub(crate) mod fused;
pub(crate) mod group_norm_mish;
pub(crate) mod layout;
pub(crate) mod loss;
pub(crate) mod matmul;
pub(crate) mod norm;
pub(crate) mod pool;
pub(crate) mod reduce;
pub(crate) mod softmax;
pub(crate) mod unary;

use rayon::prelude::*;

/// Element counts from which element-wise loops are split over threads. Below this the
/// rayon hand-off costs more than it saves.
pub(crate) const PAR_ELEMS: usize = 1 << 16;

/// Chunk length for parallel element-wise loops (fixed, so work splits the same way on every
/// run).
pub(crate) const PAR_CHUNK: usize = 1 << 14;

/// `out[i] = f(a[i])`, split over threads for large inputs.
pub(crate) fn map1(a: &[f32], f: impl Fn(f32) -> f32 + Sync + Send) -> Vec<f32> {
    let mut out = vec![0.0f32; a.len()];
    if a.len() >= PAR_ELEMS {
        out.par_chunks_mut(PAR_CHUNK)
            .zip(a.par_chunks(PAR_CHUNK))
            .for_each(|(o, a)| {
                for (o, &x) in o.iter_mut().zip(a) {
                    *o = f(x);
                }
            });
    } else {
        for (o, &x) in out.iter_mut().zip(a) {
            *o = f(x);
        }
    }
    out
}

/// `out[i] = f(a[i], b[i])` for equal-length slices, split over threads for large inputs.
pub(crate) fn map2(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32 + Sync + Send) -> Vec<f32> {
    debug_assert_eq!(a.len(), b.len());
    let mut out = vec![0.0f32; a.len()];
    if a.len() >= PAR_ELEMS {
        out.par_chunks_mut(PAR_CHUNK)
            .zip(a.par_chunks(PAR_CHUNK).zip(b.par_chunks(PAR_CHUNK)))
            .for_each(|(o, (a, b))| {
                for ((o, &x), &y) in o.iter_mut().zip(a).zip(b) {
                    *o = f(x, y);
                }
            });
    } else {
        for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
            *o = f(x, y);
        }
    }
    out
}
