//! Softmax and log-softmax along an axis.

use crate::autograd::tracking;
use crate::error::Result;
use crate::shape::check_axis;
use crate::tensor::Tensor;
use std::sync::Arc;

/// Applies `f` to each line along the middle axis of a [outer, n, inner] layout, gathered into
/// a contiguous buffer and scattered back.
fn for_each_line(
    x: &[f32],
    (outer, n, inner): (usize, usize, usize),
    mut f: impl FnMut(&[f32], &mut [f32]),
) -> Vec<f32> {
    let mut out = vec![0.0f32; x.len()];
    let mut line = vec![0.0f32; n];
    let mut res = vec![0.0f32; n];
    for o in 0..outer {
        for i in 0..inner {
            if inner == 1 {
                let s = &x[o * n..(o + 1) * n];
                f(s, &mut out[o * n..(o + 1) * n]);
                continue;
            }
            for j in 0..n {
                line[j] = x[(o * n + j) * inner + i];
            }
            f(&line, &mut res);
            for j in 0..n {
                out[(o * n + j) * inner + i] = res[j];
            }
        }
    }
    out
}

fn softmax_line(x: &[f32], y: &mut [f32]) {
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut s = 0.0f64;
    for (o, &v) in y.iter_mut().zip(x) {
        *o = (v - m).exp();
        s += *o as f64;
    }
    let inv = (1.0 / s) as f32;
    for o in y.iter_mut() {
        *o *= inv;
    }
}

fn log_softmax_line(x: &[f32], y: &mut [f32]) {
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let s: f64 = x.iter().map(|&v| ((v - m) as f64).exp()).sum();
    let lse = m + s.ln() as f32;
    for (o, &v) in y.iter_mut().zip(x) {
        *o = v - lse;
    }
}

/// Where one line along the middle axis of an `[outer, n, inner]` buffer lies: element `j` of
/// the line is at `start + j · stride`.
#[derive(Clone, Copy)]
struct Line {
    start: usize,
    stride: usize,
    len: usize,
}

impl Line {
    /// The flat indices of the line's elements, in order.
    fn indices(self) -> impl Iterator<Item = usize> {
        (0..self.len).map(move |j| self.start + j * self.stride)
    }
}

impl Tensor {
    /// `line` applied to every line of `self` along `axis`, recorded as the op `name`. The
    /// gradient is computed line by line as well: `backward(g, y, gx, line)` writes the input
    /// gradient `gx` on `line` from the upstream gradient `g` and the saved output `y`.
    fn line_op(
        &self,
        name: &'static str,
        axis: usize,
        line: fn(&[f32], &mut [f32]),
        backward: fn(&[f32], &[f32], &mut [f32], Line),
    ) -> Result<Tensor> {
        check_axis(name, &self.shape, axis)?;
        let dims = self.shape.split_at_axis(axis);
        let y = for_each_line(self.data(), dims, line);
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(y, self.shape));
        }
        let saved = Arc::new(y.clone());
        Ok(Tensor::from_op(
            y,
            self.shape,
            name,
            vec![self.clone()],
            Box::new(move |g, _, _| {
                let (outer, n, inner) = dims;
                let mut gx = vec![0.0f32; g.len()];
                for o in 0..outer {
                    for i in 0..inner {
                        let line = Line {
                            start: o * n * inner + i,
                            stride: inner,
                            len: n,
                        };
                        backward(g, &saved, &mut gx, line);
                    }
                }
                Ok(vec![Some(gx)])
            }),
        ))
    }

    /// Softmax along `axis`: exp(xᵢ − max) / Σⱼ exp(xⱼ − max).
    pub fn softmax(&self, axis: usize) -> Result<Tensor> {
        self.line_op("softmax", axis, softmax_line, |g, y, gx, line| {
            // dx = y ⊙ (g − Σ g⊙y) per line.
            let dot: f64 = line.indices().map(|k| (g[k] * y[k]) as f64).sum();
            let dot = dot as f32;
            for k in line.indices() {
                gx[k] = y[k] * (g[k] - dot);
            }
        })
    }

    /// Log-softmax along `axis`: xᵢ − log Σⱼ exp(xⱼ), computed stably.
    pub fn log_softmax(&self, axis: usize) -> Result<Tensor> {
        self.line_op("log_softmax", axis, log_softmax_line, |g, y, gx, line| {
            // dx = g − softmax ⊙ Σ g per line.
            let s: f64 = line.indices().map(|k| g[k] as f64).sum();
            let s = s as f32;
            for k in line.indices() {
                gx[k] = g[k] - y[k].exp() * s;
            }
        })
    }
}
