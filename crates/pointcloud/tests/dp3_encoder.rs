//! The DP3 encoders against PyTorch (fixtures from `bench/torch_encoders.py fixture`), order
//! invariance, and finite-difference gradients on tiny sizes.

use poco_pointcloud::{PointCloudEncoder, PointNetConfig, PointNetEncoder, StateMlp};
use poco_tensor::gradcheck::{GradCheck, check_param_gradients};
use poco_tensor::testing::{
    assert_close, assert_every_gradient_nonzero, assert_matches_fixture,
    check_gradients_away_from_kinks, sum_of_squares_gradients, tensor,
};
use poco_tensor::{ParamStore, Rng, Tensor};

#[test]
fn dp3_xyz_encoder_and_its_gradients_match_pytorch_with_dp3_parameter_names() {
    let store = ParamStore::new(0);
    let enc = PointNetEncoder::new(&store.root(), PointNetConfig::default()).unwrap();
    assert_eq!(store.num_parameters(), 59_072); // DP3's layers' count (docs/design.md §3)
    let fixture = include_bytes!("fixtures/dp3_xyz.safetensors");
    assert_matches_fixture(&store, fixture, 2e-5, "dp3_xyz", |fx| {
        enc.encode(&tensor(fx, "fixture.input0")).unwrap()
    });
}

#[test]
fn dp3_xyzrgb_encoder_and_its_gradients_match_pytorch() {
    let store = ParamStore::new(0);
    let enc = PointNetEncoder::new(&store.root(), PointNetConfig::xyzrgb()).unwrap();
    let fixture = include_bytes!("fixtures/dp3_xyzrgb.safetensors");
    assert_matches_fixture(&store, fixture, 2e-5, "dp3_xyzrgb", |fx| {
        enc.encode(&tensor(fx, "fixture.input0")).unwrap()
    });
}

#[test]
fn state_mlp_and_its_gradients_match_pytorch() {
    let store = ParamStore::new(0);
    let mlp = StateMlp::new(&store.root().pp("state_mlp"), 9, 64, 64).unwrap();
    assert_eq!(store.num_parameters(), 4_800);
    let fixture = include_bytes!("fixtures/state_mlp.safetensors");
    assert_matches_fixture(&store, fixture, 1e-5, "state_mlp", |fx| {
        mlp.forward(&tensor(fx, "fixture.input0")).unwrap()
    });
}

#[test]
fn pointnet_is_invariant_to_point_order() {
    let store = ParamStore::new(3);
    let enc = PointNetEncoder::new(&store.root(), PointNetConfig::default()).unwrap();
    let mut rng = Rng::new(4);
    let (b, n) = (2, 50);
    let x = Tensor::randn(&[b, n, 3], &mut rng).unwrap();
    let perm = rng.permutation(n);
    let xd = x.to_vec();
    let mut yd = Vec::with_capacity(xd.len());
    for s in 0..b {
        for &j in &perm {
            yd.extend_from_slice(&xd[(s * n + j) * 3..(s * n + j + 1) * 3]);
        }
    }
    let y = Tensor::from_vec(yd, &[b, n, 3]).unwrap();
    let (fx, fy) = (enc.encode(&x).unwrap(), enc.encode(&y).unwrap());
    assert_close(&fx, &fy, 1e-6, "permuted points");
}

#[test]
fn pointnet_rejects_wrong_input_shapes() {
    let store = ParamStore::new(0);
    let enc = PointNetEncoder::new(&store.root(), PointNetConfig::default()).unwrap();
    assert!(enc.encode(&Tensor::zeros(&[2, 10, 6]).unwrap()).is_err());
    assert!(enc.encode(&Tensor::zeros(&[10, 3]).unwrap()).is_err());
    let bad = PointNetConfig {
        widths: Some(vec![]),
        ..PointNetConfig::default()
    };
    assert!(PointNetEncoder::new(&store.root().pp("x"), bad).is_err());
}

fn tiny(variant_rgb: bool) -> PointNetConfig {
    let mut c = if variant_rgb {
        PointNetConfig::xyzrgb()
    } else {
        PointNetConfig::default()
    };
    c.widths = Some(if variant_rgb {
        vec![4, 5, 6]
    } else {
        vec![4, 5]
    });
    c.out_dim = 3;
    c
}

#[test]
fn pointnet_gradients_reach_every_parameter_and_match_finite_differences() {
    for rgb in [false, true] {
        let store = ParamStore::new(11);
        let cfg = tiny(rgb);
        let c = cfg.in_channels;
        let enc = PointNetEncoder::new(&store.root(), cfg).unwrap();
        let x = Tensor::randn(&[2, 5, c], &mut Rng::new(12)).unwrap();
        let params = store.trainable();
        let grads = sum_of_squares_gradients(&enc.encode(&x).unwrap());
        assert_every_gradient_nonzero(&grads, &params);
        // ReLU and the max-pool are piecewise linear: where a kink lies within ±h the
        // one-sided difference from the kink-free side is used (see the helper). The PyTorch
        // fixtures check all gradients at full size.
        check_gradients_away_from_kinks(
            || enc.encode(&x).expect("encodes"),
            &params,
            3e-3,
            2e-4,
            2e-3,
        );
    }
}

#[test]
fn state_mlp_gradients_match_finite_differences() {
    let store = ParamStore::new(5);
    let mlp = StateMlp::new(&store.root(), 4, 6, 3).unwrap();
    let s = Tensor::randn(&[3, 4], &mut Rng::new(6)).unwrap();
    check_param_gradients(
        || Ok(mlp.forward(&s).expect("runs")),
        &store.trainable(),
        GradCheck::default(),
    )
    .unwrap();
}
