//! Pooling: max-pool2d and global average pooling.

use crate::error::{Result, arg_err, shape_err};
use crate::shape::Shape;
use crate::tensor::Tensor;
use rayon::prelude::*;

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
        let pool_plane = |p: usize, v: &mut [f32], ix: &mut [u32]| {
            let src = &x[p * pin..(p + 1) * pin];
            for oh in 0..ho {
                for ow in 0..wo {
                    let mut best = f32::NEG_INFINITY;
                    let mut bi = u32::MAX;
                    for i in 0..kernel {
                        let y = (oh * stride + i) as isize - padding as isize;
                        if y < 0 || y >= h as isize {
                            continue;
                        }
                        for j in 0..kernel {
                            let xx = (ow * stride + j) as isize - padding as isize;
                            if xx < 0 || xx >= w as isize {
                                continue;
                            }
                            let off = y as usize * w + xx as usize;
                            let e = src[off];
                            if bi == u32::MAX || e > best || (e.is_nan() && !best.is_nan()) {
                                best = e;
                                bi = off as u32;
                            }
                        }
                    }
                    v[oh * wo + ow] = best;
                    ix[oh * wo + ow] = bi;
                }
            }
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
            (0..b * c)
                .flat_map(|p| (0..pout).map(move |q| (p, q)))
                .map(|(p, q)| p * pin + idx[p * pout + q] as usize)
                .collect()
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
