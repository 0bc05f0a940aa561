//! The contact-aware branch, the pose-aware branch's MLP and the gated fusion of eq. 1:
//! against PyTorch (fixtures from `bench/torch_encoders.py fixture`), invariances, and
//! finite-difference gradients on tiny sizes.

use poco_tactile::{
    ContactBranch, GatedFusion, MarkerField, PoseBranch, SensorSpec, marker_features,
    markers_to_tensor,
};
use poco_tensor::gradcheck::{GradCheck, check_param_gradients};
use poco_tensor::testing::{
    assert_close, assert_every_gradient_nonzero, assert_matches_fixture,
    check_gradients_away_from_kinks, sum_of_squares_gradients, tensor,
};
use poco_tensor::{ParamStore, Rng, Tensor};

/// Reorders the markers (axis 1) of a `[B, M, 4]` tensor.
fn permute_markers(x: &Tensor, perm: &[usize]) -> Tensor {
    x.index_select(1, perm).expect("valid permutation")
}

#[test]
fn contact_branch_and_its_gradients_match_pytorch() {
    let store = ParamStore::new(0);
    let branch = ContactBranch::new(&store.root(), 64).unwrap();
    let fixture = include_bytes!("fixtures/contact_branch.safetensors");
    assert_matches_fixture(&store, fixture, 2e-5, "contact branch", |fx| {
        let (left, right) = (tensor(fx, "fixture.input0"), tensor(fx, "fixture.input1"));
        branch.forward(&left, &right).unwrap()
    });
}

#[test]
fn pose_branch_and_its_gradients_match_pytorch() {
    let store = ParamStore::new(0);
    let branch = PoseBranch::new(&store.root(), 64).unwrap();
    let fixture = include_bytes!("fixtures/pose_branch.safetensors");
    assert_matches_fixture(&store, fixture, 1e-5, "pose branch", |fx| {
        let (pose, contact) = (tensor(fx, "fixture.input0"), tensor(fx, "fixture.input1"));
        branch.forward(&pose, &contact).unwrap()
    });
}

#[test]
fn marker_encoder_is_invariant_to_marker_order() {
    let store = ParamStore::new(2);
    let branch = ContactBranch::new(&store.root(), 64).unwrap();
    let mut rng = Rng::new(3);
    let left = Tensor::rand_uniform(&[2, 121, 4], -1.0, 1.0, &mut rng).unwrap();
    let right = Tensor::rand_uniform(&[2, 121, 4], -1.0, 1.0, &mut rng).unwrap();
    let base = branch.forward(&left, &right).unwrap();
    // Each finger's markers reordered independently: F_contact must not change.
    let (pl, pr) = (rng.permutation(121), rng.permutation(121));
    let shuffled = branch
        .forward(&permute_markers(&left, &pl), &permute_markers(&right, &pr))
        .unwrap();
    assert_close(&base, &shuffled, 1e-6, "permuted markers");
    // But swapping the fingers is not a symmetry: left and right are told apart.
    let swapped = branch.forward(&right, &left).unwrap();
    assert!(base.max_abs_diff(&swapped).unwrap() > 1e-3);
}

#[test]
fn contact_branch_gradients_reach_every_parameter_and_match_finite_differences() {
    let store = ParamStore::new(7);
    let branch = ContactBranch::with_widths(&store.root(), 3, Some(vec![4, 5])).unwrap();
    let mut rng = Rng::new(8);
    let left = Tensor::rand_uniform(&[2, 6, 4], -1.0, 1.0, &mut rng).unwrap();
    let right = Tensor::rand_uniform(&[2, 6, 4], -1.0, 1.0, &mut rng).unwrap();
    let params = store.trainable();
    let grads = sum_of_squares_gradients(&branch.forward(&left, &right).unwrap());
    assert_every_gradient_nonzero(&grads, &params);
    // ReLU and the max-pool over markers are piecewise linear: where a kink lies within ±h
    // the one-sided difference from the kink-free side is used (see the helper); the PyTorch
    // fixture above checks all gradients at full size.
    check_gradients_away_from_kinks(
        || branch.forward(&left, &right).expect("runs"),
        &params,
        3e-3,
        2e-4,
        2e-3,
    );
}

#[test]
fn pose_branch_zeroes_the_pose_without_contact() {
    let store = ParamStore::new(1);
    let branch = PoseBranch::new(&store.root(), 64).unwrap();
    let mut rng = Rng::new(2);
    let p1 = Tensor::randn(&[2, 6], &mut rng).unwrap();
    let p2 = Tensor::randn(&[2, 6], &mut rng).unwrap();
    let none = Tensor::zeros(&[2, 1]).unwrap();
    let zero_pose = Tensor::zeros(&[2, 6]).unwrap();
    let a = branch.forward(&p1, &none).unwrap();
    let b = branch.forward(&p2, &none).unwrap();
    let z = branch.forward(&zero_pose, &none).unwrap();
    assert!(a.bit_eq(&b) && a.bit_eq(&z));
    let touching = Tensor::ones(&[2, 1]).unwrap();
    let c1 = branch.forward(&p1, &touching).unwrap();
    let c2 = branch.forward(&p2, &touching).unwrap();
    assert!(c1.max_abs_diff(&c2).unwrap() > 1e-4);
    assert!(
        branch
            .forward(&p1, &Tensor::zeros(&[3, 1]).unwrap())
            .is_err()
    );
}

#[test]
fn pose_branch_gradients_match_finite_differences() {
    let store = ParamStore::new(4);
    let branch = PoseBranch::new(&store.root(), 5).unwrap();
    let mut rng = Rng::new(5);
    let pose = Tensor::randn(&[3, 6], &mut rng).unwrap();
    let c = Tensor::from_vec(vec![1.0, 0.0, 1.0], &[3, 1]).unwrap();
    check_param_gradients(
        || Ok(branch.forward(&pose, &c).expect("runs")),
        &store.trainable(),
        GradCheck::default(),
    )
    .unwrap();
}

#[test]
fn gated_fusion_weights_lie_in_unit_interval_and_mix_the_fingers_convexly() {
    let store = ParamStore::new(9);
    let gate = GatedFusion::new(&store.root(), 16).unwrap();
    let mut rng = Rng::new(10);
    let l = Tensor::randn(&[4, 16], &mut rng)
        .unwrap()
        .mul_scalar(3.0)
        .unwrap();
    let r = Tensor::randn(&[4, 16], &mut rng)
        .unwrap()
        .mul_scalar(3.0)
        .unwrap();
    let (fused, g) = gate.forward(&l, &r).unwrap();
    for ((&gv, &f), (&lv, &rv)) in g
        .data()
        .iter()
        .zip(fused.data())
        .zip(l.data().iter().zip(r.data()))
    {
        // The left weight g and the right weight 1 − g are in [0, 1] and sum to 1, so each
        // fused value lies between the two fingers' values.
        assert!((0.0..=1.0).contains(&gv));
        assert!((gv + (1.0 - gv) - 1.0).abs() < 1e-7);
        assert!((f - (gv * lv + (1.0 - gv) * rv)).abs() < 1e-5);
        assert!(f >= lv.min(rv) - 1e-5 && f <= lv.max(rv) + 1e-5);
    }
    assert!(gate.forward(&l, &Tensor::zeros(&[4, 15]).unwrap()).is_err());
}

#[test]
fn gated_fusion_gradients_match_finite_differences() {
    let store = ParamStore::new(3);
    let gate = GatedFusion::new(&store.root(), 4).unwrap();
    let mut rng = Rng::new(4);
    let l = Tensor::randn(&[3, 4], &mut rng).unwrap();
    let r = Tensor::randn(&[3, 4], &mut rng).unwrap();
    check_param_gradients(
        || Ok(gate.forward(&l, &r).expect("runs").0),
        &store.trainable(),
        GradCheck::default(),
    )
    .unwrap();
}

#[test]
fn marker_features_are_normalised_by_the_gel_size() {
    let spec = SensorSpec {
        gel_width_mm: 20.0,
        gel_height_mm: 10.0,
        image_width: 84,
        image_height: 84,
        marker_rows: 1,
        marker_cols: 2,
    };
    let field = MarkerField {
        rows: 1,
        cols: 2,
        reference: vec![[0.0, 0.0], [10.0, 5.0]],
        current: vec![[20.0, 10.0], [11.0, 5.5]],
    };
    let f = marker_features(&field, &spec).unwrap();
    let expected = [-1.0, -1.0, 1.0, 1.0, 0.0, 0.0, 0.1, 0.1];
    for (a, b) in f.iter().zip(expected) {
        assert!((a - b).abs() < 1e-6, "{f:?}");
    }
    let t = markers_to_tensor(&[&field, &field], &spec).unwrap();
    assert_eq!(t.dims(), &[2, 2, 4]);
    let broken = MarkerField {
        current: vec![[0.0, 0.0]],
        ..field.clone()
    };
    assert!(marker_features(&broken, &spec).is_err());
    let nan = MarkerField {
        current: vec![[f32::NAN, 0.0], [0.0, 0.0]],
        ..field
    };
    assert!(marker_features(&nan, &spec).is_err());
}
