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

impl Tensor {
    /// Mean squared error `mean((self − target)²)` (PyTorch `mse_loss`, reduction "mean").
    /// Shapes must match exactly (no silent broadcasting).
    pub fn mse_loss(&self, target: &Tensor) -> Result<Tensor> {
        check_same("mse_loss", self, target)?;
        let n = self.numel();
        let acc: f64 = self
            .data()
            .iter()
            .zip(target.data())
            .map(|(&p, &t)| {
                let d = (p - t) as f64;
                d * d
            })
            .sum();
        let v = (acc / n as f64) as f32;
        if !tracking(&[self, target]) {
            return Ok(Tensor::scalar(v));
        }
        Ok(Tensor::from_op(
            vec![v],
            Shape::scalar(),
            "mse_loss",
            vec![self.clone(), target.clone()],
            Box::new(move |g, ins, needs| {
                let s = 2.0 * g[0] / n as f32;
                let d: Vec<f32> = ins[0]
                    .data()
                    .iter()
                    .zip(ins[1].data())
                    .map(|(&p, &t)| s * (p - t))
                    .collect();
                let gt = needs[1].then(|| d.iter().map(|v| -v).collect());
                Ok(vec![needs[0].then_some(d), gt])
            }),
        ))
    }

    /// Mean absolute error `mean(|self − target|)` (PyTorch `l1_loss`); the gradient at a
    /// zero difference is 0.
    pub fn l1_loss(&self, target: &Tensor) -> Result<Tensor> {
        check_same("l1_loss", self, target)?;
        let n = self.numel();
        let acc: f64 = self
            .data()
            .iter()
            .zip(target.data())
            .map(|(&p, &t)| (p - t).abs() as f64)
            .sum();
        let v = (acc / n as f64) as f32;
        if !tracking(&[self, target]) {
            return Ok(Tensor::scalar(v));
        }
        Ok(Tensor::from_op(
            vec![v],
            Shape::scalar(),
            "l1_loss",
            vec![self.clone(), target.clone()],
            Box::new(move |g, ins, needs| {
                let s = g[0] / n as f32;
                let d: Vec<f32> = ins[0]
                    .data()
                    .iter()
                    .zip(ins[1].data())
                    .map(|(&p, &t)| {
                        let e = p - t;
                        if e > 0.0 {
                            s
                        } else if e < 0.0 {
                            -s
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let gt = needs[1].then(|| d.iter().map(|v| -v).collect());
                Ok(vec![needs[0].then_some(d), gt])
            }),
        ))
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
