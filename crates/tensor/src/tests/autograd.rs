use super::*;
use crate::nn::{Linear, Module};
use crate::{Gradients, Init, ParamStore, no_grad};

#[test]
fn no_bookkeeping_without_tracked_inputs_or_under_no_grad() {
    let x = randn(&[3, 4], 1, 1.0);
    assert!(!x.relu().unwrap().tracks_grad());
    let store = ParamStore::new(0);
    let fc = Linear::new(&store.root().pp("fc"), 4, 2).unwrap();
    assert!(fc.forward(&x).unwrap().tracks_grad());
    let y = no_grad(|| fc.forward(&x)).unwrap();
    assert!(!y.tracks_grad());
    // The guard restores grad mode afterwards, also when nested.
    no_grad(|| no_grad(|| ()));
    assert!(crate::is_grad_enabled());
}

#[test]
fn gradient_accumulates_over_repeated_use_of_one_input() {
    // f(x) = x·x + 3x  →  f'(x) = 2x + 3.
    let x = t(&[2.0, -1.0], &[2]).with_grad();
    let y = x
        .mul(&x)
        .unwrap()
        .add(&x.mul_scalar(3.0).unwrap())
        .unwrap()
        .sum_all()
        .unwrap();
    let g = y.backward().unwrap();
    assert_eq!(g.wrt(&x).unwrap().to_vec(), vec![7.0, 1.0]);
}

#[test]
fn diamond_graph_visits_shared_node_once() {
    // a = x², b = a·3, c = a·4, y = Σ(b + c) = 7Σx²  →  dy/dx = 14x.
    let x = t(&[1.0, 2.0, 3.0], &[3]).with_grad();
    let a = x.square().unwrap();
    let y = a
        .mul_scalar(3.0)
        .unwrap()
        .add(&a.mul_scalar(4.0).unwrap())
        .unwrap()
        .sum_all()
        .unwrap();
    assert_eq!(
        y.backward().unwrap().wrt(&x).unwrap().to_vec(),
        vec![14.0, 28.0, 42.0]
    );
}

#[test]
fn frozen_parameters_get_no_gradient_and_trainable_ones_do() {
    let store = ParamStore::new(0);
    let vb = store.root();
    let a = Linear::new(&vb.pp("pose"), 3, 3).unwrap();
    let b = Linear::new(&vb.pp("head"), 3, 1).unwrap();
    store.freeze("pose").unwrap();
    let x = randn(&[5, 3], 2, 1.0);
    let loss = b
        .forward(&a.forward(&x).unwrap())
        .unwrap()
        .mean_all()
        .unwrap();
    let g = loss.backward().unwrap();
    assert!(g.get(a.weight()).is_none());
    assert!(g.get(b.weight()).is_some());
    assert_eq!(g.len(), 2);
    store.freeze("head").unwrap();
    let loss = b
        .forward(&a.forward(&x).unwrap())
        .unwrap()
        .mean_all()
        .unwrap();
    let e = loss.backward().unwrap_err().to_string();
    assert!(
        e.contains("does not depend on any tensor that tracks gradients"),
        "{e}"
    );
}

#[test]
fn backward_rejects_non_scalar_loss() {
    let x = randn(&[3], 1, 1.0).with_grad();
    let e = x.relu().unwrap().backward().unwrap_err().to_string();
    assert!(e.contains("one element"), "{e}");
    // backward_with seeds a non-scalar output explicitly.
    let y = x.mul_scalar(2.0).unwrap();
    let g = y.backward_with(&Tensor::ones(&[3]).unwrap()).unwrap();
    assert_eq!(g.wrt(&x).unwrap().to_vec(), vec![2.0; 3]);
}

#[test]
fn long_chains_backward_and_drop_without_stack_overflow() {
    let x = t(&[1.0], &[1]).with_grad();
    let mut h = x.clone();
    for _ in 0..100_000 {
        h = h.affine(1.0, 1e-6).unwrap();
    }
    let g = h.sum_all().unwrap().backward().unwrap();
    assert_eq!(g.wrt(&x).unwrap().to_vec(), vec![1.0]);
    drop(h);
}

#[test]
fn clip_global_norm_scales_like_pytorch() {
    let store = ParamStore::new(0);
    let p = store.root().param("w", &[2], Init::Constant(0.0)).unwrap();
    let q = store.root().param("v", &[1], Init::Constant(0.0)).unwrap();
    // loss = 3·w0 + 4·w1 + 12·v  →  gradient (3, 4, 12), global norm 13.
    let w = t(&[3.0, 4.0], &[2]);
    let loss = p
        .value()
        .mul(&w)
        .unwrap()
        .sum_all()
        .unwrap()
        .add(&q.value().mul_scalar(12.0).unwrap().sum_all().unwrap())
        .unwrap();
    let mut g = loss.backward().unwrap();
    assert!((g.global_norm() - 13.0).abs() < 1e-6);
    let n = g.clip_global_norm(1.0).unwrap();
    assert!((n - 13.0).abs() < 1e-6);
    let c = 1.0 / (13.0 + 1e-6);
    assert_close(&g.get(&p).unwrap().to_vec(), &[3.0 * c, 4.0 * c], 1e-6);
    assert_close(&g.get(&q).unwrap().to_vec(), &[12.0 * c], 1e-6);
    // Below the threshold nothing changes.
    let before = g.get(&p).unwrap().clone();
    g.clip_global_norm(10.0).unwrap();
    assert!(g.get(&p).unwrap().bit_eq(&before));
    assert!(g.clip_global_norm(-1.0).is_err());
}

#[test]
fn param_gradient_check_covers_linear_layer() {
    let store = ParamStore::new(3);
    let fc = Linear::new(&store.root().pp("fc"), 5, 4).unwrap();
    let x = randn(&[3, 5], 4, 1.0);
    crate::gradcheck::check_param_gradients(
        || fc.forward(&x)?.tanh(),
        &store.trainable(),
        GradCheck::default(),
    )
    .unwrap();
}

#[test]
fn gradient_check_detects_a_wrong_gradient() {
    // A deliberately wrong backward (gradient of relu applied to tanh) must be caught: the
    // check compares against tanh', so feeding relu's output with tanh's forward fails.
    let x = randn(&[6], 5, 1.0);
    let r = check_gradients(
        |v| {
            // Forward: tanh(x); gradient seen by autodiff: that of x·1 (identity) — wrong.
            let fwd = v[0].detach().tanh()?;
            let id = v[0].sub(&v[0].detach())?; // zero value, identity gradient
            fwd.add(&id)
        },
        &[x],
        GradCheck::default(),
    );
    assert!(r.is_err());
}

#[test]
fn scale_in_place_gives_the_bits_of_accumulating_into_an_empty_set() {
    let store = ParamStore::new(5);
    let lin = Linear::new(&store.root().pp("l"), 37, 5).unwrap();
    let x = randn(&[9, 37], 11, 1.0);
    let y = lin.forward(&x).unwrap();
    let grads = y.mul(&y).unwrap().mean_all().unwrap().backward().unwrap();
    let w = 7.0 / 13.0;
    let mut want = Gradients::new();
    want.accumulate(&grads, w).unwrap();
    // `kept` shares the buffers of `scaled`: scaling must not change it (copy on write).
    let kept = grads.clone();
    let mut scaled = grads;
    scaled.scale(w).unwrap();
    for p in [lin.weight(), lin.bias().unwrap()] {
        assert!(scaled.get(p).unwrap().bit_eq(want.get(p).unwrap()));
        assert!(!kept.get(p).unwrap().bit_eq(scaled.get(p).unwrap()));
    }
    let before = scaled.get(lin.weight()).unwrap().clone();
    assert!(scaled.scale(f32::INFINITY).is_err());
    assert!(scaled.get(lin.weight()).unwrap().bit_eq(&before));
}

#[test]
fn scale_then_accumulate_gives_the_bits_of_scale_and_accumulate_in_order() {
    // Three "shards" of a Linear large enough (600 × 700 weights) for the chunked, threaded
    // path, and a leaf that only the later shards have (inserted as `accumulate` does).
    let store = ParamStore::new(9);
    let lin = Linear::new(&store.root().pp("l"), 700, 600).unwrap();
    let extra = store
        .root()
        .param("extra", &[3], Init::Constant(0.5))
        .unwrap();
    let shard = |seed: u64, with_extra: bool| {
        let x = randn(&[5, 700], seed, 1.0);
        let mut y = lin.forward(&x).unwrap().mean_all().unwrap();
        if with_extra {
            y = y.add(&extra.value().sum_all().unwrap()).unwrap();
        }
        y.mul(&y).unwrap().backward().unwrap()
    };
    let (g0, g1, g2) = (shard(1, false), shard(2, true), shard(3, true));
    let ws = [0.25f32, 0.5, 0.25];
    for threads in [1, 2] {
        let (want, got) = super::with_threads(threads, || {
            let mut want = g0.clone();
            want.scale(ws[0]).unwrap();
            want.accumulate(&g1, ws[1]).unwrap();
            want.accumulate(&g2, ws[2]).unwrap();
            let mut got = g0.clone();
            got.scale_then_accumulate(ws[0], &[(&g1, ws[1]), (&g2, ws[2])])
                .unwrap();
            (want, got)
        });
        assert_eq!(got.len(), 3);
        for p in [lin.weight(), lin.bias().unwrap(), &extra] {
            assert!(
                got.get(p).unwrap().bit_eq(want.get(p).unwrap()),
                "{threads} threads"
            );
        }
    }
    // The inputs are untouched (copy on write), and bad weights change nothing.
    let mut again = g0.clone();
    assert!(
        again
            .scale_then_accumulate(1.0, &[(&g1, f32::NAN)])
            .is_err()
    );
    assert!(
        again
            .get(lin.weight())
            .unwrap()
            .bit_eq(g0.get(lin.weight()).unwrap())
    );
}

#[test]
fn accumulated_shard_gradients_equal_the_full_batch_gradient() {
    // A mean loss over 6 samples, split 4 + 2: Σₛ (nₛ/n)·∇lossₛ is the full-batch gradient.
    let store = ParamStore::new(3);
    let lin = Linear::new(&store.root().pp("l"), 3, 2).unwrap();
    let x = randn(&[6, 3], 7, 1.0);
    let loss_of = |rows: std::ops::Range<usize>| {
        let xs = Tensor::from_vec(
            x.data()[rows.start * 3..rows.end * 3].to_vec(),
            &[rows.len(), 3],
        )
        .unwrap();
        let y = lin.forward(&xs).unwrap();
        y.mul(&y).unwrap().mean_all().unwrap()
    };
    let full = loss_of(0..6).backward().unwrap();
    let mut summed = Gradients::new();
    summed
        .accumulate(&loss_of(0..4).backward().unwrap(), 4.0 / 6.0)
        .unwrap();
    summed
        .accumulate(&loss_of(4..6).backward().unwrap(), 2.0 / 6.0)
        .unwrap();
    assert_eq!(summed.len(), full.len());
    for p in [lin.weight(), lin.bias().unwrap()] {
        assert_close(
            &summed.get(p).unwrap().to_vec(),
            &full.get(p).unwrap().to_vec(),
            1e-6,
        );
    }
    // A weight of zero leaves the sum as it is; bad weights and shapes are refused unchanged.
    let before = summed.get(lin.weight()).unwrap().clone();
    summed.accumulate(&full, 0.0).unwrap();
    assert!(summed.get(lin.weight()).unwrap().bit_eq(&before));
    assert!(summed.accumulate(&full, f32::NAN).is_err());
    let mut wrong = Gradients::new();
    wrong
        .set(lin.weight(), Tensor::zeros(&[2, 3]).unwrap())
        .unwrap();
    let mut mismatched = full.clone();
    // Same leaf, different shape (the public API cannot build this; the crate can).
    mismatched
        .map
        .insert(lin.weight().id(), Tensor::zeros(&[5]).unwrap());
    let err = wrong.accumulate(&mismatched, 1.0).unwrap_err().to_string();
    assert!(err.contains("shape"), "{err}");
    assert!(
        wrong
            .get(lin.weight())
            .unwrap()
            .to_vec()
            .iter()
            .all(|&v| v == 0.0)
    );
    assert_eq!(wrong.len(), 1);
}
