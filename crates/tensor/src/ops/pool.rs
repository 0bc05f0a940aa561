//! Pooling: max-pool2d and global average pooling.

use crate::error::{Result, arg_err, shape_err};
use crate::shape::Shape;
use crate::tensor::Tensor;
use rayon::prelude::*;

/// The geometry of a max-pool over one `h × w` plane.
#[derive(Clone, Copy, Debug)]
struct PoolGeom {
    h: usize,
    w: usize,
    kernel: usize,
    stride: usize,
    padding: usize,
    ho: usize,
    wo: usize,
}

/// Max-pools one plane into `v` (values) and `ix` (the source offset of each), with the
/// widest kernel this CPU runs; both kernels give the same results.
fn pool_plane(src: &[f32], g: &PoolGeom, v: &mut [f32], ix: &mut [u32]) {
    assert!(src.len() >= g.h * g.w && v.len() >= g.ho * g.wo && ix.len() >= g.ho * g.wo);
    #[cfg(target_arch = "x86_64")]
    if crate::simd::simd_level() == crate::simd::SimdLevel::Avx512 {
        // SAFETY: AVX-512F detected at run time; the lengths are asserted above.
        unsafe { pool_plane_avx512(src, g, v, ix) };
        return;
    }
    pool_plane_scalar(src, g, v, ix)
}

/// Each window clipped to the input once (the padding is −∞, so it never wins), then scanned
/// row by row; the first maximal element in scan order wins, a NaN wins over numbers (PyTorch
/// propagates NaN).
fn pool_plane_scalar(src: &[f32], g: &PoolGeom, v: &mut [f32], ix: &mut [u32]) {
    let clip = |o: usize, len: usize| {
        let lo = (o * g.stride).saturating_sub(g.padding);
        let hi = (o * g.stride + g.kernel - g.padding).min(len);
        (lo, hi)
    };
    for oh in 0..g.ho {
        let (ya, yb) = clip(oh, g.h);
        for ow in 0..g.wo {
            let (xa, xb) = clip(ow, g.w);
            let mut bi = ya * g.w + xa;
            let mut best = src[bi];
            for y in ya..yb {
                let row = &src[y * g.w + xa..y * g.w + xb];
                for (dx, &e) in row.iter().enumerate() {
                    if e > best || (e.is_nan() && !best.is_nan()) {
                        best = e;
                        bi = y * g.w + xa + dx;
                    }
                }
            }
            v[oh * g.wo + ow] = best;
            ix[oh * g.wo + ow] = bi as u32;
        }
    }
}

/// [`pool_plane_scalar`] on sixteen outputs of a row at once: each tap of the window, in scan
/// order, is gathered for all sixteen and taken where it is the first valid one, larger, or the
/// first NaN (masked selects instead of the scalar loop's data-dependent branches, which
/// mispredicted on about a third of the elements).
///
/// # Safety
/// AVX-512F must be available; `src` must hold `h·w` values and `v`, `ix` `ho·wo`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn pool_plane_avx512(src: &[f32], g: &PoolGeom, v: &mut [f32], ix: &mut [u32]) {
    use std::arch::x86_64::*;
    let lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let none = _mm512_set1_epi32(-1);
    let width = _mm512_set1_epi32(g.w as i32);
    let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    for oh in 0..g.ho {
        for ow0 in (0..g.wo).step_by(16) {
            let n = (g.wo - ow0).min(16);
            let live: __mmask16 = if n == 16 { 0xffff } else { (1u16 << n) - 1 };
            let ow = _mm512_add_epi32(_mm512_set1_epi32(ow0 as i32), lane);
            let ow_s = _mm512_mullo_epi32(ow, _mm512_set1_epi32(g.stride as i32));
            let mut best = _mm512_set1_ps(f32::NEG_INFINITY);
            let mut bidx = none;
            for i in 0..g.kernel {
                let y = (oh * g.stride + i) as isize - g.padding as isize;
                if y < 0 || y >= g.h as isize {
                    continue;
                }
                let row = _mm512_set1_epi32((y as usize * g.w) as i32);
                for j in 0..g.kernel {
                    let col =
                        _mm512_add_epi32(ow_s, _mm512_set1_epi32(j as i32 - g.padding as i32));
                    let inb = live
                        & _mm512_cmpge_epi32_mask(col, _mm512_setzero_si512())
                        & _mm512_cmplt_epi32_mask(col, width);
                    let off = _mm512_add_epi32(row, col);
                    let e = if g.stride <= 2 {
                        // Contiguous (stride 1) or every other element (stride 2): masked
                        // loads of the row and, for stride 2, the even elements of two
                        // vectors. A gather ran at ~140 cycles per vector on Zen 4.
                        let first_col = (ow0 * g.stride + j) as isize - g.padding as isize;
                        let base = src.as_ptr().wrapping_offset(y * g.w as isize + first_col);
                        let valid = |q0: isize| -> __mmask16 {
                            // Loaded elements q0 .. q0 + 16 of the row from first_col: those
                            // inside 0..w.
                            let lo = (-(first_col + q0)).clamp(0, 16) as u32;
                            let hi = (g.w as isize - first_col - q0).clamp(0, 16) as u32;
                            let ones = |n: u32| if n >= 16 { 0xffff } else { (1u32 << n) - 1 };
                            (ones(hi) & !ones(lo)) as __mmask16
                        };
                        // SAFETY: only lanes inside the row (columns 0..w of row y) are read.
                        let a = unsafe { _mm512_maskz_loadu_ps(valid(0), base) };
                        if g.stride == 1 {
                            a
                        } else {
                            // SAFETY: as above, for the next sixteen elements.
                            let b =
                                unsafe { _mm512_maskz_loadu_ps(valid(16), base.wrapping_add(16)) };
                            _mm512_permutex2var_ps(a, even, b)
                        }
                    } else {
                        // SAFETY: only lanes in `inb` are read, at offsets inside the plane.
                        unsafe { _mm512_mask_i32gather_ps::<4>(best, inb, off, src.as_ptr()) }
                    };
                    let first = _mm512_cmpeq_epi32_mask(bidx, none);
                    let gt = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(e, best);
                    let e_nan = _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(e, e);
                    let best_nan = _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(best, best);
                    let take = inb & (first | gt | (e_nan & !best_nan));
                    best = _mm512_mask_mov_ps(best, take, e);
                    bidx = _mm512_mask_mov_epi32(bidx, take, off);
                }
            }
            // SAFETY: `live` lanes are outputs ow0 .. ow0 + n of row oh, inside v and ix.
            unsafe {
                _mm512_mask_storeu_ps(v.as_mut_ptr().add(oh * g.wo + ow0), live, best);
                _mm512_mask_storeu_epi32(ix.as_mut_ptr().add(oh * g.wo + ow0).cast(), live, bidx);
            }
        }
    }
}

impl Tensor {
    /// 2-D max pooling (PyTorch `max_pool2d`, dilation 1, floor mode) over `[B, C, H, W]`
    /// with a square window `kernel`, `stride` and implicit −∞ `padding` (at most half the
    /// kernel, as PyTorch requires). The gradient goes to the first maximal element of each
    /// window.
    pub fn max_pool2d(&self, kernel: usize, stride: usize, padding: usize) -> Result<Tensor> {
        let op = "max_pool2d";
        if self.rank() != 4 {
            return shape_err(op, format!("expects [B, C, H, W], got {}", self.shape));
        }
        if kernel == 0 || stride == 0 {
            return arg_err(op, "kernel and stride must be at least 1");
        }
        if 2 * padding > kernel {
            return arg_err(
                op,
                format!("padding {padding} must be at most half the kernel {kernel}"),
            );
        }
        let (b, c, h, w) = (self.shape[0], self.shape[1], self.shape[2], self.shape[3]);
        if h + 2 * padding < kernel || w + 2 * padding < kernel {
            return shape_err(
                op,
                format!(
                    "kernel {kernel} is larger than the padded input {}",
                    self.shape
                ),
            );
        }
        let ho = (h + 2 * padding - kernel) / stride + 1;
        let wo = (w + 2 * padding - kernel) / stride + 1;
        let (pin, pout) = (h * w, ho * wo);
        let x = self.data();
        let mut vals = vec![0.0f32; b * c * pout];
        let mut idx = vec![0u32; b * c * pout];
        let geo = PoolGeom {
            h,
            w,
            kernel,
            stride,
            padding,
            ho,
            wo,
        };
        let pool_plane = |p: usize, v: &mut [f32], ix: &mut [u32]| {
            pool_plane(&x[p * pin..(p + 1) * pin], &geo, v, ix)
        };
        if vals.len() >= 1 << 14 && pout > 0 {
            vals.par_chunks_mut(pout)
                .zip(idx.par_chunks_mut(pout))
                .enumerate()
                .for_each(|(p, (v, ix))| pool_plane(p, v, ix));
        } else if pout > 0 {
            vals.chunks_mut(pout)
                .zip(idx.chunks_mut(pout))
                .enumerate()
                .for_each(|(p, (v, ix))| pool_plane(p, v, ix));
        }
        let out_shape = Shape::from_known(&[b, c, ho, wo]);
        Ok(self.picked(op, vals, out_shape, || {
            // Plane by plane with exact sizes (a flat_map over every output collected without
            // a size hint, growing the vector as it went).
            let mut sources = Vec::with_capacity(idx.len());
            for (p, plane) in idx.chunks(pout.max(1)).enumerate() {
                sources.extend(plane.iter().map(|&i| p * pin + i as usize));
            }
            sources
        }))
    }

    /// Global average pooling `[B, C, H, W] → [B, C]` (mean over H and W).
    pub fn global_avg_pool2d(&self) -> Result<Tensor> {
        if self.rank() != 4 {
            return shape_err(
                "global_avg_pool2d",
                format!("expects [B, C, H, W], got {}", self.shape),
            );
        }
        self.mean(&[2, 3], false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_and_scalar_max_pool_agree_on_ties_nans_and_infinities() {
        let mut rng = crate::Rng::new(7);
        for &(h, w, k, s, p) in &[
            (32usize, 32usize, 3usize, 2usize, 1usize),
            (17, 37, 3, 2, 1),
            (9, 20, 2, 2, 0),
            (8, 8, 3, 1, 1),
            (11, 5, 5, 3, 2),
            (32, 40, 3, 1, 1),
            (6, 3, 2, 1, 1),
            (7, 50, 3, 2, 0),
            (5, 33, 2, 2, 1),
        ] {
            // Small integers (many ties), −∞ and a few NaNs.
            let mut src: Vec<f32> = (0..h * w).map(|_| (rng.below(5) as f32) - 2.0).collect();
            for (n, e) in src.iter_mut().enumerate() {
                if n % 23 == 5 {
                    *e = f32::NAN;
                } else if n % 17 == 3 {
                    *e = f32::NEG_INFINITY;
                }
            }
            let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
            let g = PoolGeom {
                h,
                w,
                kernel: k,
                stride: s,
                padding: p,
                ho,
                wo,
            };
            let (mut v1, mut i1) = (vec![0.0f32; ho * wo], vec![0u32; ho * wo]);
            let (mut v2, mut i2) = (vec![0.0f32; ho * wo], vec![0u32; ho * wo]);
            pool_plane_scalar(&src, &g, &mut v1, &mut i1);
            pool_plane(&src, &g, &mut v2, &mut i2);
            assert_eq!(i1, i2, "{h}×{w} k{k} s{s} p{p}: indices");
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&v1), bits(&v2), "{h}×{w} k{k} s{s} p{p}: values");
            for (q, &i) in i1.iter().enumerate() {
                assert_eq!(
                    src[i as usize].to_bits(),
                    v1[q].to_bits(),
                    "value at its index"
                );
            }
        }
    }
}
