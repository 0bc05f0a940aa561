//! Element-wise arithmetic with NumPy broadcasting: add, sub, mul, div, and scalar forms.

use crate::autograd::tracking;
use crate::error::{Result, shape_err};
use crate::ops::{map1, map2};
use crate::shape::{Shape, broadcast_shapes, broadcast_strides};
use crate::tensor::Tensor;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
}

impl BinOp {
    fn name(self) -> &'static str {
        match self {
            BinOp::Add => "add",
            BinOp::Sub => "sub",
            BinOp::Mul => "mul",
            BinOp::Div => "div",
        }
    }

    #[inline(always)]
    fn apply(self, x: f32, y: f32) -> f32 {
        match self {
            BinOp::Add => x + y,
            BinOp::Sub => x - y,
            BinOp::Mul => x * y,
            BinOp::Div => x / y,
        }
    }
}

/// A broadcast iteration plan: the output's dims with size-1 dims dropped and mergeable
/// neighbours merged, and each input's strides over them (0 where broadcast).
pub(crate) struct Plan {
    dims: Vec<usize>,
    sa: Vec<usize>,
    sb: Vec<usize>,
}

impl Plan {
    pub(crate) fn new(out: &Shape, a: &Shape, b: &Shape) -> Plan {
        let sa_full = broadcast_strides(a, out);
        let sb_full = broadcast_strides(b, out);
        let mut dims: Vec<usize> = Vec::new();
        let mut sa: Vec<usize> = Vec::new();
        let mut sb: Vec<usize> = Vec::new();
        for i in 0..out.rank() {
            let d = out[i];
            if d == 1 {
                continue;
            }
            if let (Some(&ld), Some(&la), Some(&lb)) = (dims.last(), sa.last(), sb.last()) {
                // Merge with the previous dim when both inputs walk both dims contiguously
                // (or both broadcast).
                if la == sa_full[i] * d && lb == sb_full[i] * d {
                    let n = dims.len();
                    dims[n - 1] = ld * d;
                    sa[n - 1] = sa_full[i];
                    sb[n - 1] = sb_full[i];
                    continue;
                }
            }
            dims.push(d);
            sa.push(sa_full[i]);
            sb.push(sb_full[i]);
        }
        Plan { dims, sa, sb }
    }

    /// Calls `f(out_offset, a_offset, b_offset, run_length, a_inner_stride, b_inner_stride)`
    /// once per innermost run, in row-major output order.
    pub(crate) fn for_each_run(&self, mut f: impl FnMut(usize, usize, usize, usize, usize, usize)) {
        let r = self.dims.len();
        if r == 0 {
            f(0, 0, 0, 1, 0, 0);
            return;
        }
        let inner = self.dims[r - 1];
        let (ia, ib) = (self.sa[r - 1], self.sb[r - 1]);
        let outer: usize = self.dims[..r - 1].iter().product();
        let mut idx = vec![0usize; r - 1];
        let (mut oa, mut ob, mut oo) = (0usize, 0usize, 0usize);
        for _ in 0..outer {
            f(oo, oa, ob, inner, ia, ib);
            oo += inner;
            for d in (0..r - 1).rev() {
                idx[d] += 1;
                oa += self.sa[d];
                ob += self.sb[d];
                if idx[d] < self.dims[d] {
                    break;
                }
                oa -= self.sa[d] * self.dims[d];
                ob -= self.sb[d] * self.dims[d];
                idx[d] = 0;
            }
        }
    }
}

fn forward(op: BinOp, a: &Tensor, b: &Tensor, out: &Shape) -> Vec<f32> {
    let (x, y) = (a.data(), b.data());
    if a.shape == b.shape {
        return map2(x, y, move |p, q| op.apply(p, q));
    }
    if b.numel() == 1 {
        let q = y[0];
        return map1(x, move |p| op.apply(p, q));
    }
    if a.numel() == 1 {
        let p = x[0];
        return map1(y, move |q| op.apply(p, q));
    }
    let mut o = vec![0.0f32; out.numel()];
    Plan::new(out, &a.shape, &b.shape).for_each_run(|oo, oa, ob, n, ia, ib| {
        let dst = &mut o[oo..oo + n];
        match (ia, ib) {
            (1, 1) => {
                for ((d, &p), &q) in dst.iter_mut().zip(&x[oa..oa + n]).zip(&y[ob..ob + n]) {
                    *d = op.apply(p, q);
                }
            }
            (1, 0) => {
                let q = y[ob];
                for (d, &p) in dst.iter_mut().zip(&x[oa..oa + n]) {
                    *d = op.apply(p, q);
                }
            }
            (0, 1) => {
                let p = x[oa];
                for (d, &q) in dst.iter_mut().zip(&y[ob..ob + n]) {
                    *d = op.apply(p, q);
                }
            }
            _ => {
                for (i, d) in dst.iter_mut().enumerate() {
                    *d = op.apply(x[oa + i * ia], y[ob + i * ib]);
                }
            }
        }
    });
    o
}

/// Gradient for one input of a broadcast op: Σ over broadcast positions of
/// `h(g, a, b)`, accumulated into the input's layout (sequentially, so deterministic).
fn grad_into(
    target_is_a: bool,
    g: &[f32],
    a: &Tensor,
    b: &Tensor,
    out: &Shape,
    h: impl Fn(f32, f32, f32) -> f32,
) -> Vec<f32> {
    let (x, y) = (a.data(), b.data());
    let target = if target_is_a { a } else { b };
    if target.shape == *out && a.shape == b.shape {
        let mut r = vec![0.0f32; g.len()];
        for i in 0..g.len() {
            r[i] = h(g[i], x[i], y[i]);
        }
        return r;
    }
    let mut r = vec![0.0f32; target.numel()];
    Plan::new(out, &a.shape, &b.shape).for_each_run(|oo, oa, ob, n, ia, ib| {
        for i in 0..n {
            let (pa, pb) = (oa + i * ia, ob + i * ib);
            let v = h(g[oo + i], x[pa], y[pb]);
            if target_is_a {
                r[pa] += v;
            } else {
                r[pb] += v;
            }
        }
    });
    r
}

fn binary(op: BinOp, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let out = broadcast_shapes(op.name(), &a.shape, &b.shape)?;
    let data = forward(op, a, b, &out);
    if !tracking(&[a, b]) {
        return Ok(Tensor::from_parts(data, out));
    }
    Ok(Tensor::from_op(
        data,
        out,
        op.name(),
        vec![a.clone(), b.clone()],
        Box::new(move |g, ins, needs| {
            let (a, b) = (&ins[0], &ins[1]);
            let ga = needs[0].then(|| match op {
                BinOp::Add | BinOp::Sub => grad_into(true, g, a, b, &out, |g, _, _| g),
                BinOp::Mul => grad_into(true, g, a, b, &out, |g, _, y| g * y),
                BinOp::Div => grad_into(true, g, a, b, &out, |g, _, y| g / y),
            });
            let gb = needs[1].then(|| match op {
                BinOp::Add => grad_into(false, g, a, b, &out, |g, _, _| g),
                BinOp::Sub => grad_into(false, g, a, b, &out, |g, _, _| -g),
                BinOp::Mul => grad_into(false, g, a, b, &out, |g, x, _| g * x),
                BinOp::Div => grad_into(false, g, a, b, &out, |g, x, y| -g * x / (y * y)),
            });
            Ok(vec![ga, gb])
        }),
    ))
}

/// `g` where `a + b > 0`, else 0: the gradient through [`Tensor::add_relu`] to either input.
fn add_relu_grad(g: &[f32], a: &[f32], b: &[f32]) -> Vec<f32> {
    use rayon::prelude::*;
    let mut out = vec![0.0f32; g.len()];
    let run = |o: &mut [f32], g: &[f32], a: &[f32], b: &[f32]| {
        for (((o, &gv), &x), &y) in o.iter_mut().zip(g).zip(a).zip(b) {
            *o = if x + y > 0.0 { gv } else { 0.0 };
        }
    };
    let n = super::PAR_CHUNK;
    if g.len() >= super::PAR_ELEMS {
        out.par_chunks_mut(n).enumerate().for_each(|(i, o)| {
            let r = i * n..i * n + o.len();
            run(o, &g[r.clone()], &a[r.clone()], &b[r]);
        });
    } else {
        run(&mut out, g, a, b);
    }
    out
}

impl Tensor {
    /// `relu(self + other)` for two tensors of the same shape, as one op (ResNet's residual
    /// join): the same values as `self.add(other)?.relu()` bit for bit, and the same gradients
    /// except that a zero may differ in sign; one pass less over the activation each way. No
    /// broadcasting: different shapes are an error.
    pub fn add_relu(&self, other: &Tensor) -> Result<Tensor> {
        if self.shape != other.shape {
            return shape_err(
                "add_relu",
                format!(
                    "{} and {} differ (add_relu does not broadcast)",
                    self.shape, other.shape
                ),
            );
        }
        let data = map2(self.data(), other.data(), |x, y| {
            let z = x + y;
            if z > 0.0 { z } else { 0.0 }
        });
        if !tracking(&[self, other]) {
            return Ok(Tensor::from_parts(data, self.shape));
        }
        Ok(Tensor::from_op(
            data,
            self.shape,
            "add_relu",
            vec![self.clone(), other.clone()],
            Box::new(move |g, ins, needs| {
                let gm = add_relu_grad(g, ins[0].data(), ins[1].data());
                Ok(match (needs[0], needs[1]) {
                    (true, true) => vec![Some(gm.clone()), Some(gm)],
                    (true, false) => vec![Some(gm), None],
                    (false, true) => vec![None, Some(gm)],
                    (false, false) => vec![None, None],
                })
            }),
        ))
    }

    /// `self + other`, element-wise with NumPy broadcasting.
    pub fn add(&self, other: &Tensor) -> Result<Tensor> {
        binary(BinOp::Add, self, other)
    }

    /// `self − other`, element-wise with broadcasting.
    pub fn sub(&self, other: &Tensor) -> Result<Tensor> {
        binary(BinOp::Sub, self, other)
    }

    /// `self · other`, element-wise with broadcasting.
    pub fn mul(&self, other: &Tensor) -> Result<Tensor> {
        binary(BinOp::Mul, self, other)
    }

    /// `self / other`, element-wise with broadcasting.
    pub fn div(&self, other: &Tensor) -> Result<Tensor> {
        binary(BinOp::Div, self, other)
    }

    /// `a·self + b` for scalars a and b (one op: scaling, shifting, negation).
    pub fn affine(&self, a: f32, b: f32) -> Result<Tensor> {
        let data = map1(self.data(), move |x| a * x + b);
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(data, self.shape));
        }
        Ok(Tensor::from_op(
            data,
            self.shape,
            "affine",
            vec![self.clone()],
            Box::new(move |g, _, _| Ok(vec![Some(map1(g, move |g| g * a))])),
        ))
    }

    /// `self · s` for a scalar s.
    pub fn mul_scalar(&self, s: f32) -> Result<Tensor> {
        self.affine(s, 0.0)
    }

    /// `self + s` for a scalar s.
    pub fn add_scalar(&self, s: f32) -> Result<Tensor> {
        self.affine(1.0, s)
    }

    /// `−self`.
    pub fn neg(&self) -> Result<Tensor> {
        self.affine(-1.0, 0.0)
    }
}
