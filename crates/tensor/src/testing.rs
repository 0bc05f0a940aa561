//! Test support shared by poco's crates, behind the `testing` feature: loading the PyTorch
//! fixtures (safetensors files written by the `bench/torch_*.py` scripts) into a
//! [`ParamStore`], comparing against them, and a finite-difference gradient check that copes
//! with the kinks of ReLU and max-pooling.
//!
//! Other crates' tests use it through a dev-dependency:
//!
//! ```toml
//! [dev-dependencies]
//! poco-tensor = { workspace = true, features = ["testing"] }
//! ```
//!
//! Every function here panics on a failed check, with a message naming what failed.

use std::collections::BTreeMap;

use crate::autograd::{Gradients, no_grad};
use crate::gradcheck::{projected_backward, projection};
use crate::param::{Param, ParamStore};
use crate::tensor::Tensor;

/// Every tensor of a fixture file, by name: (shape, values). Names starting with `fixture.`
/// are inputs, outputs and gradients; the others are the model's parameters.
pub type Fixture = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

/// Every tensor of a safetensors file, by name (each must be `f32`).
pub fn read_fixture(bytes: &[u8]) -> Fixture {
    let st = safetensors::SafeTensors::deserialize(bytes).expect("fixture is valid safetensors");
    st.tensors()
        .into_iter()
        .map(|(name, view)| {
            assert_eq!(view.dtype(), safetensors::Dtype::F32, "{name}");
            let values = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (name, (view.shape().to_vec(), values))
        })
        .collect()
}

/// Copies every fixture weight into the store's parameter of the same name, checking that
/// the two name sets are identical (so the Rust names are exactly PyTorch's) and shapes agree.
pub fn load_into(store: &ParamStore, fixture: &Fixture) {
    let weights: Vec<&String> = fixture
        .keys()
        .filter(|k| !k.starts_with("fixture."))
        .collect();
    let mut ours = store.names();
    ours.sort();
    let mut theirs: Vec<String> = weights.iter().map(|s| s.to_string()).collect();
    theirs.sort();
    assert_eq!(
        ours, theirs,
        "parameter names differ from the PyTorch state dict"
    );
    for name in weights {
        let (shape, values) = &fixture[name];
        let p = store.get(name).expect("present");
        assert_eq!(p.shape().dims(), shape.as_slice(), "{name}");
        p.set_data(values.clone()).expect("sizes agree");
    }
}

/// A fixture tensor as a [`Tensor`].
pub fn tensor(fixture: &Fixture, name: &str) -> Tensor {
    let (shape, values) = &fixture[name];
    Tensor::from_vec(values.clone(), shape).expect("consistent fixture")
}

/// Asserts that `a` and `b` have the same shape and differ by less than `tol` everywhere.
pub fn assert_close(a: &Tensor, b: &Tensor, tol: f32, what: &str) {
    assert_eq!(a.dims(), b.dims(), "{what}");
    let d = a.max_abs_diff(b).expect("same shape");
    assert!(d < tol, "{what}: max |diff| {d}");
}

/// Backpropagates `L = Σ output·direction` (the fixture's direction) and checks every
/// parameter's gradient against PyTorch's autograd (`fixture.grad.<name>`), relative to the
/// largest gradient of that parameter.
pub fn assert_gradients_match(store: &ParamStore, fixture: &Fixture, output: &Tensor) {
    let direction = tensor(fixture, "fixture.direction");
    let grads = output
        .mul(&direction)
        .and_then(|t| t.sum_all())
        .and_then(|l| l.backward())
        .expect("backward");
    for p in store.trainable() {
        let ours = grads
            .get(&p)
            .unwrap_or_else(|| panic!("no gradient for {}", p.name()));
        let theirs = tensor(fixture, &format!("fixture.grad.{}", p.name()));
        let scale = theirs.data().iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let diff = ours.max_abs_diff(&theirs).expect("same shape");
        assert!(
            diff <= 1e-4 * scale + 1e-6,
            "{}: max |diff| {diff} against PyTorch (max |grad| {scale})",
            p.name()
        );
    }
}

/// Loads the fixture `bytes` into `store` (which must hold exactly the fixture's parameters),
/// runs `forward` on it and checks the output against `fixture.output` (to `tol`, see
/// [`assert_close`]) and the gradients against PyTorch's (see [`assert_gradients_match`]).
pub fn assert_matches_fixture(
    store: &ParamStore,
    bytes: &[u8],
    tol: f32,
    what: &str,
    forward: impl FnOnce(&Fixture) -> Tensor,
) {
    let fixture = read_fixture(bytes);
    load_into(store, &fixture);
    let output = forward(&fixture);
    assert_close(&output, &tensor(&fixture, "fixture.output"), tol, what);
    assert_gradients_match(store, &fixture, &output);
}

/// The gradients of `L = Σ output²`, a loss that reaches every output element.
pub fn sum_of_squares_gradients(output: &Tensor) -> Gradients {
    output
        .square()
        .and_then(|t| t.sum_all())
        .and_then(|l| l.backward())
        .expect("backward")
}

/// Asserts that every parameter has a gradient in `grads` and that it is not all zeros.
pub fn assert_every_gradient_nonzero(grads: &Gradients, params: &[Param]) {
    for p in params {
        let g = grads
            .get(p)
            .unwrap_or_else(|| panic!("no gradient for {}", p.name()));
        assert!(
            g.data().iter().any(|v| *v != 0.0),
            "zero gradient for {}",
            p.name()
        );
    }
}

/// Finite-difference check of parameter gradients for networks with ReLU and max-pool kinks.
///
/// `L = Σ f()·r` for a fixed random `r`. Each parameter element is compared with three
/// Richardson-extrapolated differences built from `L` at `x`, `x ± h/2`, `x ± h`: the central
/// one, and the one-sided ones from the right and from the left. Where no kink lies within
/// ±h all three agree with the gradient; where one does, the central difference mixes the two
/// slopes but the one-sided difference from the kink-free side still equals the slope at `x`,
/// which is what backpropagation returns. An element passes when the analytic value is within
/// `atol + rtol·|numeric|` of the central value or, failing that, of a one-sided value; a wrong
/// gradient matches none of the three and panics. So that the kinks cannot excuse much, it
/// also panics unless more than twice as many elements passed by the central difference as by
/// a one-sided one. Returns `(central, one_sided)`: how many elements passed each way.
pub fn check_gradients_away_from_kinks(
    f: impl Fn() -> Tensor,
    params: &[Param],
    h: f32,
    atol: f64,
    rtol: f64,
) -> (usize, usize) {
    let (r, grads) = projected_backward(&f(), 99).expect("backward");
    let project = |y: &Tensor| projection(y, &r);
    let l0 = no_grad(|| project(&f()));
    let (mut central, mut one_sided) = (0, 0);
    for p in params {
        let analytic = grads
            .get(p)
            .unwrap_or_else(|| panic!("no gradient for {}", p.name()))
            .to_vec();
        let base = p.detached();
        let bv = base.to_vec();
        for i in 0..bv.len() {
            let x = bv[i];
            // L at x + step, with the step actually representable in f32.
            let eval = |step: f32| -> (f64, f64) {
                let mut v = bv.clone();
                v[i] = x + step;
                let real = (v[i] as f64) - (x as f64);
                p.set_data(v).expect("size");
                let out = no_grad(|| project(&f()));
                p.set(&base).expect("restore");
                (out, real)
            };
            let (lp1, sp1) = eval(h);
            let (lm1, sm1) = eval(-h);
            let (lp2, sp2) = eval(h / 2.0);
            let (lm2, sm2) = eval(-h / 2.0);
            let c1 = (lp1 - lm1) / (sp1 - sm1);
            let c2 = (lp2 - lm2) / (sp2 - sm2);
            let centre = (4.0 * c2 - c1) / 3.0;
            let right = 2.0 * (lp2 - l0) / sp2 - (lp1 - l0) / sp1;
            let left = 2.0 * (l0 - lm2) / -sm2 - (l0 - lm1) / -sm1;
            let a = analytic[i] as f64;
            let ok = |n: f64| (a - n).abs() <= atol + rtol * n.abs();
            if ok(centre) {
                central += 1;
            } else if ok(right) || ok(left) {
                one_sided += 1;
            } else {
                panic!(
                    "{} element {i}: analytic {a}, numeric {centre} (right {right}, left {left})",
                    p.name()
                );
            }
        }
    }
    // Most elements must be checked by the central difference, away from any kink.
    assert!(
        one_sided * 2 < central,
        "{one_sided} one-sided vs {central} central"
    );
    (central, one_sided)
}
