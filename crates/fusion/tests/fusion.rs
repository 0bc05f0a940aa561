//! Contact attention (eqs. 5–8) against PyTorch, its weights and gradients, and the
//! concatenation fusions.

use poco_fusion::{
    ConcatFusion, ContactAttention, FeatureKind, Features, Fusion, FusionConfig, FusionError,
};
use poco_tensor::gradcheck::{GradCheck, check_param_gradients};
use poco_tensor::testing::{
    assert_every_gradient_nonzero, assert_gradients_match, load_into, read_fixture,
    sum_of_squares_gradients, tensor,
};
use poco_tensor::{ParamStore, Rng, Tensor};

/// All three features present.
fn all_three<'a>(f_pc: &'a Tensor, f_pose: &'a Tensor, f_contact: &'a Tensor) -> Features<'a> {
    Features {
        f_pc,
        f_pose: Some(f_pose),
        f_contact: Some(f_contact),
    }
}

/// Three standard-normal tensors of shape `dims`, drawn in turn from `rng`.
fn three_randn(dims: &[usize], rng: &mut Rng) -> (Tensor, Tensor, Tensor) {
    let mut draw = || Tensor::randn(dims, rng).unwrap();
    (draw(), draw(), draw())
}

#[test]
fn contact_attention_and_its_gradients_match_pytorch() {
    let fx = read_fixture(include_bytes!("fixtures/contact_attention.safetensors"));
    let store = ParamStore::new(0);
    let fusion = ContactAttention::new(&store.root(), 64).unwrap();
    load_into(&store, &fx);
    let (f_pc, f_pose, f_contact) = (
        tensor(&fx, "fixture.input0"),
        tensor(&fx, "fixture.input1"),
        tensor(&fx, "fixture.input2"),
    );
    let out = fusion.fuse(&all_three(&f_pc, &f_pose, &f_contact)).unwrap();
    let d = out
        .fused
        .max_abs_diff(&tensor(&fx, "fixture.output"))
        .unwrap();
    assert!(d < 1e-5, "F_fus differs from PyTorch by {d}");
    let alpha = out.attention.expect("attention weights");
    let da = alpha
        .max_abs_diff(&tensor(&fx, "fixture.attention"))
        .unwrap();
    assert!(da < 1e-6, "α differs from PyTorch by {da}");
    assert_gradients_match(&store, &fx, &out.fused);
}

#[test]
fn attention_weights_lie_in_unit_interval_and_sum_to_one() {
    let store = ParamStore::new(1);
    let fusion = ContactAttention::new(&store.root(), 64).unwrap();
    let mut rng = Rng::new(2);
    for scale in [0.1f32, 1.0, 30.0] {
        let f = |rng: &mut Rng| {
            Tensor::randn(&[5, 64], rng)
                .unwrap()
                .mul_scalar(scale)
                .unwrap()
        };
        let (a, b, c) = (f(&mut rng), f(&mut rng), f(&mut rng));
        let out = fusion.fuse(&all_three(&a, &b, &c)).unwrap();
        let alpha = out.attention.unwrap();
        assert_eq!(alpha.dims(), &[5, 2]);
        for row in alpha.data().chunks(2) {
            assert!(row.iter().all(|v| (0.0..=1.0).contains(v)), "{row:?}");
            assert!((row[0] + row[1] - 1.0).abs() < 1e-6, "{row:?}");
        }
    }
}

#[test]
fn attention_output_is_the_alpha_weighted_sum_of_values() {
    // With W_K = 0 the two scores tie, so α = (½, ½); with W_V = I the values are the
    // normalised tokens themselves, so F_fus = ½ F̂_pc + ½ F̂_pose (eq. 8), checked by hand.
    let store = ParamStore::new(3);
    let fusion = ContactAttention::new(&store.root(), 8).unwrap();
    let eye: Vec<f32> = (0..64)
        .map(|i| if i % 9 == 0 { 1.0 } else { 0.0 })
        .collect();
    store.get("w_v.weight").unwrap().set_data(eye).unwrap();
    store
        .get("w_k.weight")
        .unwrap()
        .set_data(vec![0.0; 64])
        .unwrap();
    let mut rng = Rng::new(4);
    let (a, b, c) = three_randn(&[3, 8], &mut rng);
    let out = fusion.fuse(&all_three(&a, &b, &c)).unwrap();
    for v in out.attention.unwrap().data() {
        assert!((v - 0.5).abs() < 1e-7);
    }
    // F_fus = ½ LN(F_pc + E_pc) + ½ LN(F_pose + E_pose), computed by hand here.
    let ln = |x: &[f32], e: &[f32]| -> Vec<f32> {
        let y: Vec<f32> = x.iter().zip(e).map(|(p, q)| p + q).collect();
        let m = y.iter().sum::<f32>() / 8.0;
        let v = y.iter().map(|t| (t - m) * (t - m)).sum::<f32>() / 8.0;
        y.iter().map(|t| (t - m) / (v + 1e-5).sqrt()).collect()
    };
    let e_pc = store.get("embed_pc").unwrap().value().to_vec();
    let e_pose = store.get("embed_pose").unwrap().value().to_vec();
    for s in 0..3 {
        let tp = ln(&a.data()[s * 8..(s + 1) * 8], &e_pc);
        let tq = ln(&b.data()[s * 8..(s + 1) * 8], &e_pose);
        for k in 0..8 {
            let expected = 0.5 * tp[k] + 0.5 * tq[k];
            assert!((out.fused.data()[s * 8 + k] - expected).abs() < 1e-5);
        }
    }
}

#[test]
fn attention_gradients_reach_every_parameter_and_match_finite_differences() {
    let store = ParamStore::new(5);
    let fusion = ContactAttention::new(&store.root(), 4).unwrap();
    let mut rng = Rng::new(6);
    let (a, b, c) = three_randn(&[3, 4], &mut rng);
    let run = || fusion.fuse(&all_three(&a, &b, &c)).expect("fuses").fused;
    let params = store.trainable();
    assert_eq!(params.len(), 9);
    let grads = sum_of_squares_gradients(&run());
    assert_every_gradient_nonzero(&grads, &params);
    check_param_gradients(|| Ok(run()), &params, GradCheck::default()).unwrap();
}

#[test]
fn concat_fusions_stack_the_listed_features() {
    let mut rng = Rng::new(7);
    let (a, b, c) = three_randn(&[2, 4], &mut rng);
    let features = all_three(&a, &b, &c);
    let wo_attn = ConcatFusion::without_attention(4).unwrap();
    let out = wo_attn.fuse(&features).unwrap();
    assert_eq!(out.fused.dims(), &[2, 8]);
    assert!(out.attention.is_none());
    assert_eq!(&out.fused.data()[0..4], &a.data()[0..4]);
    assert_eq!(&out.fused.data()[4..8], &b.data()[0..4]);
    let with_contact = ConcatFusion::with_contact(4).unwrap();
    assert_eq!(with_contact.out_dim(), 12);
    let out = with_contact.fuse(&features).unwrap();
    assert_eq!(&out.fused.data()[20..24], &c.data()[4..8]);
    // Contact-only tactile encoders: [F_pc; F_contact] works without F_pose.
    let pc_contact =
        ConcatFusion::new(vec![FeatureKind::PointCloud, FeatureKind::Contact], 4).unwrap();
    let out = pc_contact
        .fuse(&Features {
            f_pc: &a,
            f_pose: None,
            f_contact: Some(&c),
        })
        .unwrap();
    assert_eq!(out.fused.dims(), &[2, 8]);
}

#[test]
fn fusions_name_missing_and_misshapen_features() {
    let store = ParamStore::new(8);
    let attn = ContactAttention::new(&store.root(), 4).unwrap();
    let a = Tensor::zeros(&[2, 4]).unwrap();
    let err = attn
        .fuse(&Features {
            f_pc: &a,
            f_pose: Some(&a),
            f_contact: None,
        })
        .unwrap_err();
    assert!(
        matches!(
            err,
            FusionError::MissingFeature {
                feature: "F_contact",
                ..
            }
        ),
        "{err}"
    );
    let wrong = Tensor::zeros(&[3, 4]).unwrap();
    let err = attn.fuse(&all_three(&a, &wrong, &a)).unwrap_err();
    assert!(
        matches!(
            err,
            FusionError::FeatureShape {
                feature: "F_pose",
                ..
            }
        ),
        "{err}"
    );
    assert!(ConcatFusion::new(vec![FeatureKind::Pose, FeatureKind::Pose], 4).is_err());
    assert!(ConcatFusion::new(vec![], 4).is_err());
}

#[test]
fn fusion_config_picks_the_fusion_by_name_and_rejects_unknown_fields() {
    let store = ParamStore::new(9);
    let attn: FusionConfig = toml::from_str("kind = \"contact_attention\"").unwrap();
    assert_eq!(attn, FusionConfig::default());
    assert_eq!(
        attn.build(&store.root().pp("a")).unwrap().name(),
        "contact_attention"
    );
    let concat: FusionConfig =
        toml::from_str("kind = \"concat\"\nparts = [\"point_cloud\", \"pose\", \"contact\"]")
            .unwrap();
    let built = concat.build(&store.root().pp("c")).unwrap();
    assert_eq!(built.out_dim(), 192);
    assert!(toml::from_str::<FusionConfig>("kind = \"concat\"\nparst = []").is_err());
    assert!(toml::from_str::<FusionConfig>("kind = \"cross\"").is_err());
}
