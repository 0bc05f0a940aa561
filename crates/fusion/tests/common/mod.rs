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
