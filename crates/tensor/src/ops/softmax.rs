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

impl Tensor {
    /// Softmax along `axis`: exp(xᵢ − max) / Σⱼ exp(xⱼ − max).
    pub fn softmax(&self, axis: usize) -> Result<Tensor> {
        check_axis("softmax", &self.shape, axis)?;
        let dims = self.shape.split_at_axis(axis);
        let y = for_each_line(self.data(), dims, softmax_line);
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(y, self.shape));
        }
        let saved = Arc::new(y.clone());
        Ok(Tensor::from_op(
            y,
            self.shape,
            "softmax",
            vec![self.clone()],
            Box::new(move |g, _, _| {
                // dx = y ⊙ (g − Σ g⊙y) per line.
                let (outer, n, inner) = dims;
                let mut gx = vec![0.0f32; g.len()];
                for o in 0..outer {
                    for i in 0..inner {
                        let idx = |j: usize| (o * n + j) * inner + i;
                        let dot: f64 = (0..n).map(|j| (g[idx(j)] * saved[idx(j)]) as f64).sum();
                        let dot = dot as f32;
                        for j in 0..n {
                            gx[idx(j)] = saved[idx(j)] * (g[idx(j)] - dot);
                        }
                    }
                }
                Ok(vec![Some(gx)])
            }),
        ))
    }

    /// Log-softmax along `axis`: xᵢ − log Σⱼ exp(xⱼ), computed stably.
    pub fn log_softmax(&self, axis: usize) -> Result<Tensor> {
        check_axis("log_softmax", &self.shape, axis)?;
        let dims = self.shape.split_at_axis(axis);
        let y = for_each_line(self.data(), dims, log_softmax_line);
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(y, self.shape));
        }
        let saved = Arc::new(y.clone());
        Ok(Tensor::from_op(
            y,
            self.shape,
            "log_softmax",
            vec![self.clone()],
            Box::new(move |g, _, _| {
                // dx = g − softmax ⊙ Σ g per line.
                let (outer, n, inner) = dims;
                let mut gx = vec![0.0f32; g.len()];
                for o in 0..outer {
                    for i in 0..inner {
                        let idx = |j: usize| (o * n + j) * inner + i;
                        let s: f64 = (0..n).map(|j| g[idx(j)] as f64).sum();
                        let s = s as f32;
                        for j in 0..n {
                            gx[idx(j)] = g[idx(j)] - saved[idx(j)].exp() * s;
                        }
                    }
                }
                Ok(vec![Some(gx)])
            }),
        ))
    }
}
