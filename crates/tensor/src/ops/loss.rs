//! Losses (MSE, L1, mean reduction) and dropout.

use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::rng::Rng;
use crate::shape::Shape;
use crate::tensor::Tensor;

fn check_same(op: &'static str, a: &Tensor, b: &Tensor) -> Result<()> {
    if a.shape != b.shape {
        return shape_err(
            op,
            format!(
                "prediction {} and target {} must have the same shape",
                a.shape, b.shape
            ),
        );
    }
    if a.numel() == 0 {
        return arg_err(op, "the inputs are empty");
    }
    Ok(())
}

/// `mean(term(p − t))` over matching elements of `pred` and `target`, the op `op`; its gradient
/// with respect to the prediction is `grad(scale·g/n, p − t)` per element, and the negation of
/// that with respect to the target.
fn mean_loss(
    pred: &Tensor,
    target: &Tensor,
    op: &'static str,
    term: fn(f32) -> f64,
    scale: f32,
    grad: fn(f32, f32) -> f32,
) -> Result<Tensor> {
    check_same(op, pred, target)?;
    let n = pred.numel();
    let acc: f64 = pred
        .data()
        .iter()
        .zip(target.data())
        .map(|(&p, &t)| term(p - t))
        .sum();
    let v = (acc / n as f64) as f32;
    if !tracking(&[pred, target]) {
        return Ok(Tensor::scalar(v));
    }
    Ok(Tensor::from_op(
        vec![v],
        Shape::scalar(),
        op,
        vec![pred.clone(), target.clone()],
        Box::new(move |g, ins, needs| {
            let s = scale * g[0] / n as f32;
            let d: Vec<f32> = ins[0]
                .data()
                .iter()
                .zip(ins[1].data())
                .map(|(&p, &t)| grad(s, p - t))
                .collect();
            let gt = needs[1].then(|| d.iter().map(|v| -v).collect());
            Ok(vec![needs[0].then_some(d), gt])
        }),
    ))
}

impl Tensor {
    /// Mean squared error `mean((self − target)²)` (PyTorch `mse_loss`, reduction "mean").
    /// Shapes must match exactly (no silent broadcasting).
    pub fn mse_loss(&self, target: &Tensor) -> Result<Tensor> {
        let square = |e: f32| {
            let d = e as f64;
            d * d
        };
        mean_loss(self, target, "mse_loss", square, 2.0, |s, e| s * e)
    }

    /// Mean absolute error `mean(|self − target|)` (PyTorch `l1_loss`); the gradient at a
    /// zero difference is 0.
    pub fn l1_loss(&self, target: &Tensor) -> Result<Tensor> {
        let sign = |s: f32, e: f32| {
            if e > 0.0 {
                s
            } else if e < 0.0 {
                -s
            } else {
                0.0
            }
        };
        mean_loss(self, target, "l1_loss", |e| e.abs() as f64, 1.0, sign)
    }

    /// Inverted dropout: zeroes each element with probability `p` and scales the rest by
    /// 1/(1 − p), drawing the mask from `rng`. `p = 0` returns the input unchanged; `p = 1`
    /// returns zeros (as PyTorch).
    pub fn dropout(&self, p: f32, rng: &mut Rng) -> Result<Tensor> {
        if !(0.0..=1.0).contains(&p) {
            return arg_err("dropout", format!("p must be in [0, 1], got {p}"));
        }
        if p == 0.0 {
            return Ok(self.clone());
        }
        let scale = if p < 1.0 { 1.0 / (1.0 - p) } else { 0.0 };
        let mask: Vec<f32> = (0..self.numel())
            .map(|_| if rng.uniform() < p { 0.0 } else { scale })
            .collect();
        let data: Vec<f32> = self.data().iter().zip(&mask).map(|(x, m)| x * m).collect();
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(data, self.shape));
        }
        Ok(Tensor::from_op(
            data,
            self.shape,
            "dropout",
            vec![self.clone()],
            Box::new(move |g, _, _| {
                Ok(vec![Some(
                    g.iter().zip(&mask).map(|(g, m)| g * m).collect(),
                )])
            }),
        ))
    }
}
