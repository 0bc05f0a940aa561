//! Finite-difference gradient checks, for this crate's tests and for every crate that builds
//! layers on it.
//!
//! A function's (possibly non-scalar) output y is projected onto a fixed random direction r,
//! L = Σ yᵢrᵢ (accumulated in f64), so every output element's gradient is exercised. Each
//! input element is perturbed by ±h and ±h/2 and the central differences are combined by
//! Richardson extrapolation, (4·D(h/2) − D(h))/3, which removes the O(h²) truncation error;
//! what is left is f32 rounding in the forward pass, of order 1e-7·|L|/h. An element passes
//! when |analytic − numeric| ≤ atol + rtol·|numeric|.

use crate::autograd::{Gradients, no_grad};
use crate::error::{Result, TensorError};
use crate::param::Param;
use crate::rng::Rng;
use crate::tensor::Tensor;

/// Step and tolerances of a gradient check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GradCheck {
    /// The larger finite-difference step h (h/2 is also used).
    pub step: f32,
    /// Absolute tolerance.
    pub atol: f64,
    /// Relative tolerance.
    pub rtol: f64,
    /// Seed of the projection direction.
    pub seed: u64,
}

impl Default for GradCheck {
    fn default() -> GradCheck {
        GradCheck {
            step: 1e-2,
            atol: 2e-4,
            rtol: 2e-3,
            seed: 12345,
        }
    }
}

pub(crate) fn projection(y: &Tensor, r: &[f32]) -> f64 {
    y.data()
        .iter()
        .zip(r)
        .map(|(&a, &b)| a as f64 * b as f64)
        .sum()
}

/// The random projection direction `r` for `y` and the gradients of `L = Σ y·r`.
pub(crate) fn projected_backward(y: &Tensor, seed: u64) -> Result<(Vec<f32>, Gradients)> {
    let mut rng = Rng::new(seed);
    let r: Vec<f32> = (0..y.numel())
        .map(|_| rng.uniform_range(-1.0, 1.0))
        .collect();
    let rt = Tensor::from_vec(r.clone(), y.dims())?;
    let grads = y.mul(&rt)?.sum_all()?.backward()?;
    Ok((r, grads))
}

fn fail(what: String) -> TensorError {
    TensorError::Autograd(format!("gradient check failed: {what}"))
}

/// Checks the gradients of `f` with respect to every input tensor by finite differences.
///
/// ```
/// use poco_tensor::{Tensor, gradcheck::{GradCheck, check_gradients}};
/// let x = Tensor::from_vec(vec![0.3, -1.2, 2.0], &[3]).unwrap();
/// check_gradients(|v| v[0].tanh()?.mul(&v[0]), &[x], GradCheck::default()).unwrap();
/// ```
pub fn check_gradients(
    f: impl Fn(&[Tensor]) -> Result<Tensor>,
    inputs: &[Tensor],
    cfg: GradCheck,
) -> Result<()> {
    let leaves: Vec<Tensor> = inputs.iter().map(|t| t.with_grad()).collect();
    let (r, grads) = projected_backward(&f(&leaves)?, cfg.seed)?;
    for (k, leaf) in leaves.iter().enumerate() {
        let analytic = grads
            .wrt(leaf)
            .map(|g| g.to_vec())
            .unwrap_or_else(|| vec![0.0; leaf.numel()]);
        let base = inputs[k].to_vec();
        for i in 0..base.len() {
            let eval = |value: f32| -> Result<f64> {
                let mut v = base.clone();
                v[i] = value;
                let mut xs: Vec<Tensor> = inputs.to_vec();
                xs[k] = Tensor::from_vec(v, inputs[k].dims())?;
                no_grad(|| f(&xs)).map(|y| projection(&y, &r))
            };
            let numeric = numeric_derivative(eval, base[i], cfg.step)?;
            compare(
                &format!("input {k} element {i}"),
                analytic[i] as f64,
                numeric,
                &cfg,
            )?;
        }
    }
    Ok(())
}

/// Checks the gradients of a loss-producing closure with respect to parameters (which it
/// must read through [`Param::value`]); values are perturbed in place and restored.
pub fn check_param_gradients(
    f: impl Fn() -> Result<Tensor>,
    params: &[Param],
    cfg: GradCheck,
) -> Result<()> {
    check_param_gradients_sampled(f, params, cfg, usize::MAX)
}

/// Like [`check_param_gradients`], but checks only `per_param` elements of each parameter,
/// spread evenly over it (always including the first and the last): for networks too large
/// to perturb every weight, such as a ResNet.
pub fn check_param_gradients_sampled(
    f: impl Fn() -> Result<Tensor>,
    params: &[Param],
    cfg: GradCheck,
    per_param: usize,
) -> Result<()> {
    let (r, grads) = projected_backward(&f()?, cfg.seed)?;
    for p in params {
        let analytic = grads
            .get(p)
            .map(|g| g.to_vec())
            .unwrap_or_else(|| vec![0.0; p.numel()]);
        let base = p.detached();
        let bv = base.to_vec();
        let n = bv.len();
        let picks: Vec<usize> = if n <= per_param {
            (0..n).collect()
        } else if per_param <= 1 {
            vec![0]
        } else {
            (0..per_param)
                .map(|i| i * (n - 1) / (per_param - 1))
                .collect()
        };
        for i in picks {
            let eval = |value: f32| -> Result<f64> {
                let mut v = bv.clone();
                v[i] = value;
                p.set_data(v)?;
                let out = no_grad(&f).map(|y| projection(&y, &r));
                p.set(&base)?;
                out
            };
            let numeric = numeric_derivative(eval, bv[i], cfg.step)?;
            compare(
                &format!("{} element {i}", p.name()),
                analytic[i] as f64,
                numeric,
                &cfg,
            )?;
        }
    }
    Ok(())
}

fn numeric_derivative(eval: impl Fn(f32) -> Result<f64>, x: f32, h: f32) -> Result<f64> {
    // Divide by the perturbation actually representable in f32, not the nominal one.
    let d = |h: f32| -> Result<f64> {
        let (xp, xm) = (x + h, x - h);
        Ok((eval(xp)? - eval(xm)?) / (xp as f64 - xm as f64))
    };
    let d1 = d(h)?;
    let d2 = d(h / 2.0)?;
    Ok((4.0 * d2 - d1) / 3.0)
}

fn compare(what: &str, analytic: f64, numeric: f64, cfg: &GradCheck) -> Result<()> {
    let err = (analytic - numeric).abs();
    if err.is_nan() || err > cfg.atol + cfg.rtol * numeric.abs() {
        return Err(fail(format!(
            "{what}: analytic {analytic:.6e}, numeric {numeric:.6e} (|diff| {err:.2e})"
        )));
    }
    Ok(())
}
