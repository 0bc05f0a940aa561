//! Unit tests over the public API: forward values against hand-worked examples, gradients
//! against finite differences, optimiser and schedule arithmetic.

// `&[x.clone()]` reads better than `std::slice::from_ref(&x)` in the gradient checks.
#![allow(clippy::cloned_ref_to_slice_refs)]

mod autograd;
mod basic_ops;
mod checkpoint;
mod conv_norm;
mod fixtures;
mod fused;
mod layers;
mod optim;
mod training;

use crate::gradcheck::{GradCheck, check_gradients};
use crate::{Rng, Tensor};

/// A tensor from literal data.
pub(crate) fn t(data: &[f32], shape: &[usize]) -> Tensor {
    Tensor::from_slice(data, shape).unwrap()
}

/// Random normal values scaled by `s`.
pub(crate) fn randn(shape: &[usize], seed: u64, s: f32) -> Tensor {
    Tensor::randn(shape, &mut Rng::new(seed))
        .unwrap()
        .mul_scalar(s)
        .unwrap()
}

/// The mean of the squares of `x`'s elements: the loss the training tests minimise.
pub(crate) fn mean_square(x: &Tensor) -> Tensor {
    x.square().unwrap().mean_all().unwrap()
}

/// Random values with |x| ≥ 0.1, so that finite differences with step ≤ 0.01 never cross a
/// kink at 0 (relu, abs, …).
pub(crate) fn away_from_zero(shape: &[usize], seed: u64) -> Tensor {
    let mut rng = Rng::new(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| {
            let x = rng.uniform_range(0.1, 1.5);
            if rng.bernoulli(0.5) { x } else { -x }
        })
        .collect();
    Tensor::from_vec(v, shape).unwrap()
}

/// `|a − b| ≤ rel · max(1, max |b|)` element-wise: agreement relative to the reference's
/// largest magnitude (for sums of many terms, where small elements carry absolute error).
pub(crate) fn assert_close_to_scale(a: &[f32], b: &[f32], rel: f32, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= rel * scale,
            "{what}[{i}]: {x} vs {y} (scale {scale})"
        );
    }
}

pub(crate) fn assert_close(a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len(), "lengths differ");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "element {i}: {x} vs {y} (tol {tol})\n{a:?}\n{b:?}"
        );
    }
}

/// Runs `f` on a fresh rayon pool of `threads` threads (for thread-count independence tests).
pub(crate) fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

pub(crate) fn gc(f: impl Fn(&[Tensor]) -> crate::Result<Tensor>, inputs: &[Tensor]) {
    check_gradients(f, inputs, GradCheck::default()).unwrap();
}
