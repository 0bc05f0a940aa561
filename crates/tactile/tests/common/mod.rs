#![allow(dead_code)] // each test binary uses a different subset of these helpers
//! Loads a PyTorch fixture written by `bench/torch_encoders.py` into a `ParamStore`.

use std::collections::BTreeMap;

use poco_tensor::{ParamStore, Tensor};

/// Every tensor of a safetensors file, by name: (shape, values).
pub fn read_fixture(bytes: &[u8]) -> BTreeMap<String, (Vec<usize>, Vec<f32>)> {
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
pub fn load_into(store: &ParamStore, fixture: &BTreeMap<String, (Vec<usize>, Vec<f32>)>) {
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

/// A fixture tensor as a `Tensor`.
pub fn tensor(fixture: &BTreeMap<String, (Vec<usize>, Vec<f32>)>, name: &str) -> Tensor {
    let (shape, values) = &fixture[name];
    Tensor::from_vec(values.clone(), shape).expect("consistent fixture")
}

/// Backpropagates `L = Σ output·direction` (the fixture's direction) and checks every
/// parameter's gradient against PyTorch's autograd (`fixture.grad.<name>`), relative to the
/// largest gradient of that parameter.
pub fn assert_gradients_match(
    store: &ParamStore,
    fixture: &BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    output: &Tensor,
) {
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

/// Finite-difference check of parameter gradients for networks with ReLU and max-pool kinks.
///
/// `L = Σ f()·r` for a fixed random `r`. Each parameter element is compared with three
/// Richardson-extrapolated differences built from `L` at `x`, `x ± h/2`, `x ± h`: the central
/// one, and the one-sided ones from the right and from the left. Where no kink lies within
/// ±h all three agree with the gradient; where one does, the central difference mixes the two
/// slopes but the one-sided difference from the kink-free side still equals the slope at `x`,
/// which is what backpropagation returns. An element passes when the analytic value is within
/// `atol + rtol·|numeric|` of the central value or, failing that, of a one-sided value.
/// Returns `(central, one_sided)`: how many elements passed each way (the caller bounds the
/// second); a wrong gradient matches none of the three and panics.
pub fn check_gradients_away_from_kinks(
    f: impl Fn() -> Tensor,
    params: &[poco_tensor::Param],
    h: f32,
    atol: f64,
    rtol: f64,
) -> (usize, usize) {
    let y = f();
    let mut rng = poco_tensor::Rng::new(99);
    let r: Vec<f32> = (0..y.numel())
        .map(|_| rng.uniform_range(-1.0, 1.0))
        .collect();
    let rt = Tensor::from_vec(r.clone(), y.dims()).expect("shape");
    let grads = y
        .mul(&rt)
        .and_then(|t| t.sum_all())
        .and_then(|l| l.backward())
        .expect("backward");
    let project = |y: &Tensor| -> f64 {
        y.data()
            .iter()
            .zip(&r)
            .map(|(&a, &b)| a as f64 * b as f64)
            .sum()
    };
    let l0 = poco_tensor::no_grad(|| project(&f()));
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
                let out = poco_tensor::no_grad(|| project(&f()));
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
    (central, one_sided)
}
