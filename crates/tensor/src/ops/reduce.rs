//! Reductions: sum, mean, max and argmax over axes (with `keepdim`), and over everything.
//!
//! Sums accumulate in f64 in a fixed order, so they are reproducible and accurate.

use crate::autograd::tracking;
use crate::error::{Result, arg_err};
use crate::ops::binary::Plan;
use crate::ops::{PAR_CHUNK, PAR_ELEMS};
use crate::shape::{Shape, check_axis};
use crate::tensor::Tensor;
use rayon::prelude::*;

/// Σ over the middle axis of a [outer, n, inner] layout → [outer, inner].
fn sum_middle(x: &[f32], outer: usize, n: usize, inner: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; outer * inner];
    let mut acc = vec![0.0f64; inner];
    for o in 0..outer {
        acc.fill(0.0);
        let base = o * n * inner;
        for j in 0..n {
            let row = &x[base + j * inner..base + (j + 1) * inner];
            for (a, &v) in acc.iter_mut().zip(row) {
                *a += v as f64;
            }
        }
        for (d, a) in out[o * inner..(o + 1) * inner].iter_mut().zip(&acc) {
            *d = *a as f32;
        }
    }
    out
}

/// Σ of all elements in f64, over fixed-size chunks combined in order.
pub(crate) fn sum_f64(x: &[f32]) -> f64 {
    if x.len() >= PAR_ELEMS {
        let parts: Vec<f64> = x
            .par_chunks(PAR_CHUNK)
            .map(|c| c.iter().map(|&v| v as f64).sum::<f64>())
            .collect();
        parts.iter().sum()
    } else {
        x.iter().map(|&v| v as f64).sum()
    }
}

/// Sorted, de-duplicated, range-checked axes.
fn normalise_axes(op: &'static str, shape: &Shape, axes: &[usize]) -> Result<Vec<usize>> {
    let mut v = axes.to_vec();
    for &a in &v {
        check_axis(op, shape, a)?;
    }
    v.sort_unstable();
    v.dedup();
    Ok(v)
}

/// The gradient of a sum: broadcast `g` (shape `kept`, i.e. keepdim) back to `input`, times
/// `scale`.
fn expand_grad(g: &[f32], kept: &Shape, input: &Shape, scale: f32) -> Vec<f32> {
    let mut out = vec![0.0f32; input.numel()];
    Plan::new(input, input, kept).for_each_run(|oo, _, ob, n, _, ib| {
        for i in 0..n {
            out[oo + i] = g[ob + i * ib] * scale;
        }
    });
    out
}

impl Tensor {
    fn sum_impl(&self, axes: &[usize], keepdim: bool, mean: bool) -> Result<Tensor> {
        let op = if mean { "mean" } else { "sum" };
        let axes = normalise_axes(op, &self.shape, axes)?;
        let mut kept = self.shape;
        let mut data = self.data.clone();
        let mut count = 1usize;
        for &a in axes.iter().rev() {
            let (outer, n, inner) = kept.split_at_axis(a);
            data = std::sync::Arc::new(sum_middle(&data, outer, n, inner));
            kept = kept.with_dim(a, 1);
            count *= n;
        }
        let scale = if mean {
            if count == 0 {
                return arg_err(
                    "mean",
                    format!("reduces {} empty axes of {}", axes.len(), self.shape),
                );
            }
            1.0 / count as f32
        } else {
            1.0
        };
        let mut vals = std::sync::Arc::try_unwrap(data).unwrap_or_else(|a| a.as_ref().clone());
        if mean {
            for v in &mut vals {
                *v *= scale;
            }
        }
        let out_shape = if keepdim {
            kept
        } else {
            let d: Vec<usize> = (0..self.rank())
                .filter(|i| !axes.contains(i))
                .map(|i| self.shape[i])
                .collect();
            Shape::from_known(&d)
        };
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(vals, out_shape));
        }
        let input = self.shape;
        Ok(Tensor::from_op(
            vals,
            out_shape,
            op,
            vec![self.clone()],
            Box::new(move |g, _, _| Ok(vec![Some(expand_grad(g, &kept, &input, scale))])),
        ))
    }

    /// Σ over `axes`; `keepdim` keeps them as size-1 dims.
    pub fn sum(&self, axes: &[usize], keepdim: bool) -> Result<Tensor> {
        self.sum_impl(axes, keepdim, false)
    }

    /// Mean over `axes`; `keepdim` keeps them as size-1 dims.
    pub fn mean(&self, axes: &[usize], keepdim: bool) -> Result<Tensor> {
        self.sum_impl(axes, keepdim, true)
    }

    /// Σ of all elements, as a scalar.
    pub fn sum_all(&self) -> Result<Tensor> {
        let s = sum_f64(self.data()) as f32;
        if !tracking(&[self]) {
            return Ok(Tensor::scalar(s));
        }
        let n = self.numel();
        Ok(Tensor::from_op(
            vec![s],
            Shape::scalar(),
            "sum_all",
            vec![self.clone()],
            Box::new(move |g, _, _| Ok(vec![Some(vec![g[0]; n])])),
        ))
    }

    /// Mean of all elements, as a scalar (fails on an empty tensor).
    pub fn mean_all(&self) -> Result<Tensor> {
        let n = self.numel();
        if n == 0 {
            return arg_err("mean_all", "the tensor is empty");
        }
        let s = (sum_f64(self.data()) / n as f64) as f32;
        if !tracking(&[self]) {
            return Ok(Tensor::scalar(s));
        }
        let inv = 1.0 / n as f32;
        Ok(Tensor::from_op(
            vec![s],
            Shape::scalar(),
            "mean_all",
            vec![self.clone()],
            Box::new(move |g, _, _| Ok(vec![Some(vec![g[0] * inv; n])])),
        ))
    }

    /// For each position of the other axes, the index of the largest value along `axis`
    /// (the first on ties; NaN counts as largest). Row-major over the remaining axes.
    pub fn argmax(&self, axis: usize) -> Result<Vec<usize>> {
        check_axis("argmax", &self.shape, axis)?;
        let (outer, n, inner) = self.shape.split_at_axis(axis);
        if n == 0 {
            return arg_err("argmax", format!("axis {axis} of {} is empty", self.shape));
        }
        if u32::try_from(n).is_err() {
            return arg_err(
                "argmax",
                format!("axis {axis} of {} is longer than 2³²", self.shape),
            );
        }
        let x = self.data();
        let mut idx = vec![0usize; outer * inner];
        // Walk the reduced axis outermost so that every pass reads `inner` contiguous values
        // (the per-position scan in axis order was a strided walk: 15 % of a PointNet forward),
        // with branch-free updates on u32 positions so the compiler vectorises them; the
        // `outer` blocks are independent and run on threads when large.
        let one = |(block, bi): (&[f32], &mut [usize])| {
            let mut best = block[..inner].to_vec();
            let mut at = vec![0u32; inner];
            for j in 1..n {
                let row = &block[j * inner..(j + 1) * inner];
                let ju = j as u32;
                for ((b, i), &v) in best.iter_mut().zip(at.iter_mut()).zip(row) {
                    let take = !b.is_nan() & ((v > *b) | v.is_nan());
                    *b = if take { v } else { *b };
                    *i = if take { ju } else { *i };
                }
            }
            for (d, &a) in bi.iter_mut().zip(&at) {
                *d = a as usize;
            }
        };
        if inner > 0 {
            if x.len() >= 1 << 18 && outer > 1 && rayon::current_num_threads() > 1 {
                use rayon::prelude::*;
                x.par_chunks(n * inner)
                    .zip(idx.par_chunks_mut(inner))
                    .for_each(one);
            } else {
                x.chunks(n * inner).zip(idx.chunks_mut(inner)).for_each(one);
            }
        }
        Ok(idx)
    }

    /// The largest value along `axis` (as `torch.max(x, dim)`: the gradient goes to the
    /// first maximal element only).
    pub fn max(&self, axis: usize, keepdim: bool) -> Result<Tensor> {
        let idx = self.argmax(axis)?;
        let (outer, n, inner) = self.shape.split_at_axis(axis);
        let x = self.data();
        let mut vals = vec![0.0f32; outer * inner];
        for o in 0..outer {
            for i in 0..inner {
                vals[o * inner + i] = x[(o * n + idx[o * inner + i]) * inner + i];
            }
        }
        let out_shape = if keepdim {
            self.shape.with_dim(axis, 1)
        } else {
            self.shape.without(axis)
        };
        Ok(self.picked("max", vals, out_shape, || {
            let mut sources = Vec::with_capacity(outer * inner);
            for o in 0..outer {
                let row = &idx[o * inner..(o + 1) * inner];
                sources.extend(
                    row.iter()
                        .enumerate()
                        .map(|(i, &k)| (o * n + k) * inner + i),
                );
            }
            sources
        }))
    }

    /// The result of an op `name` that picks its output `vals` (shape `shape`) from `self`'s
    /// elements (a max, a max pool): when gradients are tracked, `sources()` gives the flat
    /// index in `self` of every output element, and each output gradient is added back there,
    /// in output order.
    pub(crate) fn picked(
        &self,
        name: &'static str,
        vals: Vec<f32>,
        shape: Shape,
        sources: impl FnOnce() -> Vec<usize>,
    ) -> Tensor {
        if !tracking(&[self]) {
            return Tensor::from_parts(vals, shape);
        }
        let numel = self.numel();
        let sources = sources();
        Tensor::from_op(
            vals,
            shape,
            name,
            vec![self.clone()],
            Box::new(move |g, _, _| {
                let mut gx = vec![0.0f32; numel];
                for (&src, &gv) in sources.iter().zip(g) {
                    gx[src] += gv;
                }
                Ok(vec![Some(gx)])
            }),
        )
    }

    /// The smallest value along `axis` (gradient to the first minimal element).
    pub fn min(&self, axis: usize, keepdim: bool) -> Result<Tensor> {
        self.neg()?.max(axis, keepdim)?.neg()
    }
}
