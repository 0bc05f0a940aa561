//! Convolutions: conv1d, conv-transpose1d and conv2d (stride, zero padding, dilation 1,
//! groups 1), all as im2col + one GEMM over the whole batch.
//!
//! The batch is folded into the GEMM's columns (`[O, K] × [K, B·Ho·Wo]`), so even the deep
//! layers of a ResNet at 84×84 (3×3 maps) run as one well-shaped product instead of B skinny
//! ones. im2col and col2im split over threads by rows of the column matrix (input channels),
//! each thread writing its own rows (im2col) or its own input channels (col2im), so results
//! do not depend on scheduling.

use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::gemm::{Operand, gemm};
use crate::shape::Shape;
use crate::tensor::Tensor;
use rayon::prelude::*;

/// Below this many column-matrix elements im2col/col2im run on one thread.
const PAR_COL: usize = 1 << 15;

/// The geometry of a 2-D convolution over a `[b, c, h, w]` input.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Geom {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub kh: usize,
    pub kw: usize,
    pub sh: usize,
    pub sw: usize,
    pub ph: usize,
    pub pw: usize,
    pub ho: usize,
    pub wo: usize,
}

impl Geom {
    /// Rows of the column matrix: c·kh·kw.
    fn k(&self) -> usize {
        self.c * self.kh * self.kw
    }
    /// Columns of the column matrix: b·ho·wo.
    fn n(&self) -> usize {
        self.b * self.ho * self.wo
    }
    /// Output positions per image.
    fn hw_out(&self) -> usize {
        self.ho * self.wo
    }

    /// The output columns `ow` whose input column `ow·s + j − p` lies in `0..w`.
    fn valid_cols(&self, j: usize) -> (usize, usize) {
        let lo = if self.pw > j {
            (self.pw - j).div_ceil(self.sw)
        } else {
            0
        };
        // Largest ow with ow·s + j − p ≤ w − 1.
        let hi = if self.w + self.pw > j {
            ((self.w + self.pw - j - 1) / self.sw + 1).min(self.wo)
        } else {
            0
        };
        (lo.min(hi), hi)
    }
}

/// `col[(c, i, j), (b, oh, ow)] = x[b, c, oh·sh + i − ph, ow·sw + j − pw]` (0 outside).
pub(crate) fn im2col(x: &[f32], g: &Geom) -> Vec<f32> {
    let n = g.n();
    let mut col = vec![0.0f32; g.k() * n];
    let fill_row = |r: usize, row: &mut [f32]| {
        let c = r / (g.kh * g.kw);
        let i = (r / g.kw) % g.kh;
        let j = r % g.kw;
        let (lo, hi) = g.valid_cols(j);
        for b in 0..g.b {
            let plane = &x[(b * g.c + c) * g.h * g.w..(b * g.c + c + 1) * g.h * g.w];
            for oh in 0..g.ho {
                let dst = &mut row[(b * g.ho + oh) * g.wo..(b * g.ho + oh + 1) * g.wo];
                let y = (oh * g.sh + i) as isize - g.ph as isize;
                if y < 0 || y >= g.h as isize || lo >= hi {
                    continue; // already zero
                }
                let src = &plane[y as usize * g.w..(y as usize + 1) * g.w];
                let x0 = lo * g.sw + j - g.pw;
                if g.sw == 1 {
                    dst[lo..hi].copy_from_slice(&src[x0..x0 + (hi - lo)]);
                } else {
                    for (k, d) in dst[lo..hi].iter_mut().enumerate() {
                        *d = src[x0 + k * g.sw];
                    }
                }
            }
        }
    };
    if col.len() >= PAR_COL && n > 0 {
        col.par_chunks_mut(n)
            .enumerate()
            .for_each(|(r, row)| fill_row(r, row));
    } else if n > 0 {
        col.chunks_mut(n)
            .enumerate()
            .for_each(|(r, row)| fill_row(r, row));
    }
    col
}

/// The adjoint of [`im2col`]: sums each column entry back into the input position it came
/// from. Threads own input channels, so every output value is summed in the same order.
pub(crate) fn col2im(col: &[f32], g: &Geom) -> Vec<f32> {
    let n = g.n();
    let plane = g.h * g.w;
    let mut x = vec![0.0f32; g.b * g.c * plane];
    let kk = g.kh * g.kw;
    // Lay x out as [c][b][h·w] while accumulating so each channel is one contiguous chunk.
    let mut by_c = vec![0.0f32; g.c * g.b * plane];
    let do_channel = |c: usize, dst: &mut [f32]| {
        for r in c * kk..(c + 1) * kk {
            let i = (r / g.kw) % g.kh;
            let j = r % g.kw;
            let (lo, hi) = g.valid_cols(j);
            if lo >= hi {
                continue;
            }
            let row = &col[r * n..(r + 1) * n];
            for b in 0..g.b {
                let img = &mut dst[b * plane..(b + 1) * plane];
                for oh in 0..g.ho {
                    let y = (oh * g.sh + i) as isize - g.ph as isize;
                    if y < 0 || y >= g.h as isize {
                        continue;
                    }
                    let src = &row[(b * g.ho + oh) * g.wo..(b * g.ho + oh + 1) * g.wo];
                    let line = &mut img[y as usize * g.w..(y as usize + 1) * g.w];
                    let x0 = lo * g.sw + j - g.pw;
                    if g.sw == 1 {
                        for (d, s) in line[x0..x0 + (hi - lo)].iter_mut().zip(&src[lo..hi]) {
                            *d += s;
                        }
                    } else {
                        for (k, s) in src[lo..hi].iter().enumerate() {
                            line[x0 + k * g.sw] += s;
                        }
                    }
                }
            }
        }
    };
    let chunk = (g.b * plane).max(1);
    if col.len() >= PAR_COL {
        by_c.par_chunks_mut(chunk)
            .enumerate()
            .for_each(|(c, d)| do_channel(c, d));
    } else {
        by_c.chunks_mut(chunk)
            .enumerate()
            .for_each(|(c, d)| do_channel(c, d));
    }
    for c in 0..g.c {
        for b in 0..g.b {
            x[(b * g.c + c) * plane..(b * g.c + c + 1) * plane]
                .copy_from_slice(&by_c[(c * g.b + b) * plane..(c * g.b + b + 1) * plane]);
        }
    }
    x
}

/// `[b, o, hw] → [o, b·hw]`.
pub(crate) fn to_channel_major(y: &[f32], b: usize, o: usize, hw: usize) -> Vec<f32> {
    let mut t = vec![0.0f32; y.len()];
    for bi in 0..b {
        for oi in 0..o {
            t[(oi * b + bi) * hw..(oi * b + bi + 1) * hw]
                .copy_from_slice(&y[(bi * o + oi) * hw..(bi * o + oi + 1) * hw]);
        }
    }
    t
}

/// `[o, b·hw] → [b, o, hw]`, adding `bias[o]`.
fn from_channel_major(t: &[f32], b: usize, o: usize, hw: usize, bias: Option<&[f32]>) -> Vec<f32> {
    let mut y = vec![0.0f32; t.len()];
    for bi in 0..b {
        for oi in 0..o {
            let dst = &mut y[(bi * o + oi) * hw..(bi * o + oi + 1) * hw];
            let src = &t[(oi * b + bi) * hw..(oi * b + bi + 1) * hw];
            match bias {
                Some(bs) => {
                    let v = bs[oi];
                    for (d, s) in dst.iter_mut().zip(src) {
                        *d = s + v;
                    }
                }
                None => dst.copy_from_slice(src),
            }
        }
    }
    y
}

/// Σ over b and positions of `gy [b, o, hw]` → `[o]`, in f64.
fn bias_grad(gy: &[f32], b: usize, o: usize, hw: usize) -> Vec<f32> {
    let mut acc = vec![0.0f64; o];
    for bi in 0..b {
        for (oi, a) in acc.iter_mut().enumerate() {
            let s: f64 = gy[(bi * o + oi) * hw..(bi * o + oi + 1) * hw]
                .iter()
                .map(|&v| v as f64)
                .sum();
            *a += s;
        }
    }
    acc.into_iter().map(|v| v as f32).collect()
}

/// A convolution given as the geometry of the input and a weight `[o, c·kh·kw]`.
fn conv_forward(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    g: Geom,
    o: usize,
    out_shape: Shape,
    name: &'static str,
) -> Tensor {
    let (k, n, hw) = (g.k(), g.n(), g.hw_out());
    let col = im2col(x.data(), &g);
    let mut t = vec![0.0f32; o * n];
    gemm(
        &mut t,
        n,
        Operand::new(weight.data(), o, k),
        Operand::new(&col, k, n),
        false,
        None,
    );
    drop(col);
    let y = from_channel_major(&t, g.b, o, hw, bias.map(|b| b.data()));
    let mut inputs = vec![x, weight];
    if let Some(b) = bias {
        inputs.push(b);
    }
    if !tracking(&inputs) {
        return Tensor::from_parts(y, out_shape);
    }
    Tensor::from_op(
        y,
        out_shape,
        name,
        inputs.into_iter().cloned().collect(),
        Box::new(move |gy, ins, needs| {
            let gt = to_channel_major(gy, g.b, o, hw);
            let gx = needs[0].then(|| {
                let mut dcol = vec![0.0f32; k * n];
                gemm(
                    &mut dcol,
                    n,
                    Operand::new(ins[1].data(), o, k).t(),
                    Operand::new(&gt, o, n),
                    false,
                    None,
                );
                col2im(&dcol, &g)
            });
            let gw = needs[1].then(|| {
                // Recomputing the columns costs one memory pass; keeping them from the forward
                // would hold c·kh·kw·b·ho·wo floats per layer until backward.
                let col = im2col(ins[0].data(), &g);
                let mut d = vec![0.0f32; o * k];
                gemm(
                    &mut d,
                    k,
                    Operand::new(&gt, o, n),
                    Operand::new(&col, k, n).t(),
                    false,
                    None,
                );
                d
            });
            let mut grads = vec![gx, gw];
            if ins.len() > 2 {
                grads.push(needs[2].then(|| bias_grad(gy, g.b, o, hw)));
            }
            Ok(grads)
        }),
    )
}

fn out_size(op: &'static str, len: usize, k: usize, s: usize, p: usize) -> Result<usize> {
    if s == 0 {
        return arg_err(op, "stride must be at least 1");
    }
    let padded = len + 2 * p;
    if padded < k {
        return shape_err(
            op,
            format!("kernel {k} is larger than the padded input {padded} ({len} + 2·{p})"),
        );
    }
    Ok((padded - k) / s + 1)
}

fn check_bias(op: &'static str, bias: Option<&Tensor>, o: usize) -> Result<()> {
    if let Some(b) = bias
        && b.shape != [o]
    {
        return shape_err(
            op,
            format!("bias {} does not fit {o} output channels", b.shape),
        );
    }
    Ok(())
}

impl Tensor {
    /// 1-D convolution (PyTorch `conv1d`, groups 1, dilation 1): input `[B, C, L]`, weight
    /// `[O, C, K]`, optional bias `[O]`; output `[B, O, (L + 2p − K)/s + 1]`.
    pub fn conv1d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Tensor> {
        let op = "conv1d";
        if self.rank() != 3 || weight.rank() != 3 || self.shape[1] != weight.shape[1] {
            return shape_err(
                op,
                format!(
                    "input {} and weight {} do not fit (expects [B, C, L] and [O, C, K])",
                    self.shape, weight.shape
                ),
            );
        }
        let (b, c, l) = (self.shape[0], self.shape[1], self.shape[2]);
        let (o, k) = (weight.shape[0], weight.shape[2]);
        check_bias(op, bias, o)?;
        let lo = out_size(op, l, k, stride, padding)?;
        let g = Geom {
            b,
            c,
            h: 1,
            w: l,
            kh: 1,
            kw: k,
            sh: 1,
            sw: stride,
            ph: 0,
            pw: padding,
            ho: 1,
            wo: lo,
        };
        Ok(conv_forward(
            self,
            weight,
            bias,
            g,
            o,
            Shape::from_known(&[b, o, lo]),
            op,
        ))
    }

    /// 2-D convolution (PyTorch `conv2d`, groups 1, dilation 1), the same stride and padding
    /// on both axes: input `[B, C, H, W]`, weight `[O, C, kh, kw]`, optional bias `[O]`.
    pub fn conv2d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Tensor> {
        let op = "conv2d";
        if self.rank() != 4 || weight.rank() != 4 || self.shape[1] != weight.shape[1] {
            return shape_err(
                op,
                format!(
                    "input {} and weight {} do not fit (expects [B, C, H, W] and [O, C, kh, kw])",
                    self.shape, weight.shape
                ),
            );
        }
        let (b, c, h, w) = (self.shape[0], self.shape[1], self.shape[2], self.shape[3]);
        let (o, kh, kw) = (weight.shape[0], weight.shape[2], weight.shape[3]);
        check_bias(op, bias, o)?;
        let ho = out_size(op, h, kh, stride, padding)?;
        let wo = out_size(op, w, kw, stride, padding)?;
        let g = Geom {
            b,
            c,
            h,
            w,
            kh,
            kw,
            sh: stride,
            sw: stride,
            ph: padding,
            pw: padding,
            ho,
            wo,
        };
        Ok(conv_forward(
            self,
            weight,
            bias,
            g,
            o,
            Shape::from_known(&[b, o, ho, wo]),
            op,
        ))
    }

    /// 1-D transposed convolution (PyTorch `conv_transpose1d`, groups 1, dilation 1): input
    /// `[B, Cin, L]`, weight `[Cin, Cout, K]`, optional bias `[Cout]`; output
    /// `[B, Cout, (L − 1)s − 2p + K + output_padding]`. It is the input-gradient of a conv1d
    /// with the same weight, computed as GEMM + col2im.
    pub fn conv_transpose1d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
        output_padding: usize,
    ) -> Result<Tensor> {
        let op = "conv_transpose1d";
        if self.rank() != 3 || weight.rank() != 3 || self.shape[1] != weight.shape[0] {
            return shape_err(
                op,
                format!(
                    "input {} and weight {} do not fit (expects [B, Cin, L] and [Cin, Cout, K])",
                    self.shape, weight.shape
                ),
            );
        }
        if stride == 0 {
            return arg_err(op, "stride must be at least 1");
        }
        if output_padding >= stride {
            return arg_err(
                op,
                format!("output_padding {output_padding} must be smaller than the stride {stride}"),
            );
        }
        let (b, cin, l) = (self.shape[0], self.shape[1], self.shape[2]);
        let (cout, k) = (weight.shape[1], weight.shape[2]);
        check_bias(op, bias, cout)?;
        let full = (l.max(1) - 1) * stride + k + output_padding;
        if l == 0 || full < 2 * padding + 1 {
            return shape_err(
                op,
                format!(
                    "input {} with kernel {k}, stride {stride}, padding {padding} gives no output",
                    self.shape
                ),
            );
        }
        let lout = full - 2 * padding;
        // The equivalent conv maps [B, Cout, lout] → [B, Cin, l] with the same weight.
        let g = Geom {
            b,
            c: cout,
            h: 1,
            w: lout,
            kh: 1,
            kw: k,
            sh: 1,
            sw: stride,
            ph: 0,
            pw: padding,
            ho: 1,
            wo: l,
        };
        let (kk, n) = (g.k(), g.n());
        let xt = to_channel_major(self.data(), b, cin, l);
        let mut dcol = vec![0.0f32; kk * n];
        gemm(
            &mut dcol,
            n,
            Operand::new(weight.data(), cin, kk).t(),
            Operand::new(&xt, cin, n),
            false,
            None,
        );
        let mut y = col2im(&dcol, &g);
        drop(dcol);
        if let Some(bs) = bias {
            for bi in 0..b {
                for (co, &v) in bs.data().iter().enumerate() {
                    for e in &mut y[(bi * cout + co) * lout..(bi * cout + co + 1) * lout] {
                        *e += v;
                    }
                }
            }
        }
        let out_shape = Shape::from_known(&[b, cout, lout]);
        let mut inputs = vec![self, weight];
        if let Some(bs) = bias {
            inputs.push(bs);
        }
        if !tracking(&inputs) {
            return Ok(Tensor::from_parts(y, out_shape));
        }
        Ok(Tensor::from_op(
            y,
            out_shape,
            op,
            inputs.into_iter().cloned().collect(),
            Box::new(move |gy, ins, needs| {
                let col = im2col(gy, &g);
                let gx = needs[0].then(|| {
                    let mut t = vec![0.0f32; cin * n];
                    gemm(
                        &mut t,
                        n,
                        Operand::new(ins[1].data(), cin, kk),
                        Operand::new(&col, kk, n),
                        false,
                        None,
                    );
                    from_channel_major(&t, b, cin, l, None)
                });
                let gw = needs[1].then(|| {
                    let xt = to_channel_major(ins[0].data(), b, cin, l);
                    let mut d = vec![0.0f32; cin * kk];
                    gemm(
                        &mut d,
                        kk,
                        Operand::new(&xt, cin, n),
                        Operand::new(&col, kk, n).t(),
                        false,
                        None,
                    );
                    d
                });
                let mut grads = vec![gx, gw];
                if ins.len() > 2 {
                    grads.push(needs[2].then(|| bias_grad(gy, b, cout, lout)));
                }
                Ok(grads)
            }),
        ))
    }
}
