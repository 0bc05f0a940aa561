//! Element-wise functions and activations: exp, log, sqrt, pow, abs, clamp, sin, cos, recip,
//! relu, mish, sigmoid, tanh, silu, softplus, square.

use crate::autograd::tracking;
use crate::error::{Result, arg_err};
use crate::ops::{map1, map2};
use crate::tensor::Tensor;
use std::sync::Arc;

/// Which values the backward of a unary op needs. Generic (not `fn` pointers) so that the
/// element loops inline the function: an indirect call per element cost ≈ 1.5 ns.
enum Saved<D> {
    /// d/dx expressed through the input x.
    Input(D),
    /// d/dx expressed through the output y.
    Output(D),
}

fn unary<F, D>(x: &Tensor, name: &'static str, f: F, saved: Saved<D>) -> Tensor
where
    F: Fn(f32) -> f32 + Sync + Send,
    D: Fn(f32) -> f32 + Copy + Sync + Send + 'static,
{
    let data = map1(x.data(), f);
    if !tracking(&[x]) {
        return Tensor::from_parts(data, x.shape);
    }
    match saved {
        Saved::Input(df) => Tensor::from_op(
            data,
            x.shape,
            name,
            vec![x.clone()],
            Box::new(move |g, ins, _| {
                Ok(vec![Some(map2(g, ins[0].data(), move |g, x| g * df(x)))])
            }),
        ),
        Saved::Output(df) => {
            let out = Arc::new(data.clone());
            Tensor::from_op(
                data,
                x.shape,
                name,
                vec![x.clone()],
                Box::new(move |g, _, _| Ok(vec![Some(map2(g, &out, move |g, y| g * df(y)))])),
            )
        }
    }
}

/// Numerically stable softplus ln(1 + eˣ), as PyTorch (linear above 20).
#[inline]
pub(crate) fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.max(0.0) + (-x.abs()).exp().ln_1p()
    }
}

#[inline]
pub(crate) fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// Mish (Misra 2019): x·tanh(softplus(x)).
#[inline]
pub(crate) fn mish(x: f32) -> f32 {
    // tanh(ln(1 + eˣ)) = n / (n + 2) with n = eˣ(eˣ + 2): one exponential instead of exp,
    // log1p and tanh. Above 20 softplus is the identity (PyTorch's threshold) and tanh = 1
    // in f32.
    if x > 20.0 {
        return x;
    }
    let e = x.exp();
    let n = e * (e + 2.0);
    x * n / (n + 2.0)
}

/// d mish / dx = t + x·dt/dx with t = n/(n + 2), n = eˣ(eˣ + 2), dt/dx = 4eˣ(eˣ + 1)/(n + 2)²
/// (equal to tanh(sp) + x·(1 − tanh²(sp))·σ(x), sp = softplus(x)).
#[inline]
pub(crate) fn mish_grad(x: f32) -> f32 {
    if x > 20.0 {
        return 1.0;
    }
    let e = x.exp();
    let n = e * (e + 2.0);
    let d = n + 2.0;
    n / d + x * (4.0 * e * (e + 1.0)) / (d * d)
}

impl Tensor {
    /// eˣ element-wise.
    pub fn exp(&self) -> Result<Tensor> {
        Ok(unary(self, "exp", f32::exp, Saved::Output(|y| y)))
    }

    /// Natural logarithm element-wise (NaN below 0, −∞ at 0, as IEEE).
    pub fn log(&self) -> Result<Tensor> {
        Ok(unary(self, "log", f32::ln, Saved::Input(|x| 1.0 / x)))
    }

    /// √x element-wise.
    pub fn sqrt(&self) -> Result<Tensor> {
        Ok(unary(self, "sqrt", f32::sqrt, Saved::Output(|y| 0.5 / y)))
    }

    /// sin x element-wise.
    pub fn sin(&self) -> Result<Tensor> {
        Ok(unary(self, "sin", f32::sin, Saved::Input(f32::cos)))
    }

    /// cos x element-wise.
    pub fn cos(&self) -> Result<Tensor> {
        Ok(unary(
            self,
            "cos",
            f32::cos,
            Saved::Input(|x: f32| -x.sin()),
        ))
    }

    /// 1/x element-wise.
    pub fn recip(&self) -> Result<Tensor> {
        Ok(unary(
            self,
            "recip",
            |x| 1.0 / x,
            Saved::Output(|y: f32| -y * y),
        ))
    }

    /// x² element-wise.
    pub fn square(&self) -> Result<Tensor> {
        Ok(unary(self, "square", |x| x * x, Saved::Input(|x| 2.0 * x)))
    }

    /// |x| element-wise; the gradient at 0 is 0 (as PyTorch's sign).
    pub fn abs(&self) -> Result<Tensor> {
        Ok(unary(
            self,
            "abs",
            f32::abs,
            Saved::Input(|x| {
                if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }),
        ))
    }

    /// max(x, 0) element-wise; the gradient at 0 is 0.
    pub fn relu(&self) -> Result<Tensor> {
        Ok(unary(
            self,
            "relu",
            |x| if x > 0.0 { x } else { 0.0 },
            // Through the input (y > 0 exactly where x > 0): no saved copy of the output.
            Saved::Input(|x| if x > 0.0 { 1.0 } else { 0.0 }),
        ))
    }

    /// The logistic sigmoid 1/(1 + e⁻ˣ).
    pub fn sigmoid(&self) -> Result<Tensor> {
        Ok(unary(
            self,
            "sigmoid",
            sigmoid,
            Saved::Output(|y| y * (1.0 - y)),
        ))
    }

    /// tanh element-wise.
    pub fn tanh(&self) -> Result<Tensor> {
        Ok(unary(
            self,
            "tanh",
            f32::tanh,
            Saved::Output(|y| 1.0 - y * y),
        ))
    }

    /// SiLU / swish: x·σ(x).
    pub fn silu(&self) -> Result<Tensor> {
        Ok(unary(
            self,
            "silu",
            |x| x * sigmoid(x),
            Saved::Input(|x| {
                let s = sigmoid(x);
                s * (1.0 + x * (1.0 - s))
            }),
        ))
    }

    /// Mish: x·tanh(ln(1 + eˣ)) (the U-Net's activation).
    pub fn mish(&self) -> Result<Tensor> {
        Ok(unary(self, "mish", mish, Saved::Input(mish_grad)))
    }

    /// Softplus ln(1 + eˣ) (linear above 20, as PyTorch's default threshold).
    pub fn softplus(&self) -> Result<Tensor> {
        Ok(unary(
            self,
            "softplus",
            softplus,
            Saved::Input(|x| if x > 20.0 { 1.0 } else { sigmoid(x) }),
        ))
    }

    /// xᵖ element-wise for a scalar exponent p (d/dx = p·xᵖ⁻¹).
    pub fn pow(&self, p: f32) -> Result<Tensor> {
        if !p.is_finite() {
            return arg_err("pow", format!("the exponent must be finite, got {p}"));
        }
        let data = map1(self.data(), move |x| x.powf(p));
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(data, self.shape));
        }
        Ok(Tensor::from_op(
            data,
            self.shape,
            "pow",
            vec![self.clone()],
            Box::new(move |g, ins, _| {
                Ok(vec![Some(map2(g, ins[0].data(), move |g, x| {
                    if p == 0.0 {
                        0.0
                    } else {
                        g * p * x.powf(p - 1.0)
                    }
                }))])
            }),
        ))
    }

    /// Clamps to [lo, hi] element-wise; the gradient passes where lo ≤ x ≤ hi (as PyTorch).
    pub fn clamp(&self, lo: f32, hi: f32) -> Result<Tensor> {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return arg_err("clamp", format!("needs lo ≤ hi, got [{lo}, {hi}]"));
        }
        let data = map1(self.data(), move |x| x.max(lo).min(hi));
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(data, self.shape));
        }
        Ok(Tensor::from_op(
            data,
            self.shape,
            "clamp",
            vec![self.clone()],
            Box::new(move |g, ins, _| {
                Ok(vec![Some(map2(g, ins[0].data(), move |g, x| {
                    if x >= lo && x <= hi { g } else { 0.0 }
                }))])
            }),
        ))
    }
}

#[cfg(test)]
mod mish_tests {
    use super::{mish, mish_grad, softplus};

    /// The one-exponential forms against the textbook definitions, evaluated in f64.
    #[test]
    fn one_exponential_mish_matches_the_definition() {
        let mut x = -30.0f32;
        while x <= 30.0 {
            let xd = x as f64;
            let sp = if xd > 20.0 { xd } else { xd.exp().ln_1p() };
            let t = sp.tanh();
            let sig = 1.0 / (1.0 + (-xd).exp());
            let want = xd * t;
            let want_grad = t + xd * (1.0 - t * t) * sig;
            let got = mish(x) as f64;
            let got_grad = mish_grad(x) as f64;
            assert!(
                (got - want).abs() <= 4e-7 * want.abs().max(1e-3),
                "mish({x}) = {got}, want {want}"
            );
            assert!(
                (got_grad - want_grad).abs() <= 1e-6 * want_grad.abs().max(1.0),
                "mish'({x}) = {got_grad}, want {want_grad}"
            );
            x += 0.0137;
        }
        assert_eq!(softplus(25.0), 25.0);
    }
}
