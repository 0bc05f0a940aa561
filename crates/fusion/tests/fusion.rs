//! Contact attention (eqs. 5–8) against PyTorch, its weights and gradients, and the
//! concatenation fusions.

use poco_fusion::{
    ConcatFusion, ContactAttention, FeatureKind, Features, Fusion, FusionConfig, FusionError,
    FusionFactory, FusionInputs, fusions, register_fusion,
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

fn pocodp3_inputs() -> FusionInputs {
    FusionInputs {
        vision_dim: 64,
        point_cloud: true,
        tactile_dim: 64,
        pose: true,
        contact: true,
        tactile_encoder: "dual_branch".into(),
        pose_encoders: vec!["dual_branch".into(), "wo_pose_est".into()],
    }
}

#[test]
fn fusion_config_picks_the_fusion_by_name_and_rejects_unknown_fields() {
    let store = ParamStore::new(9);
    let inputs = pocodp3_inputs();
    let attn: FusionConfig = toml::from_str("kind = \"contact_attention\"").unwrap();
    assert_eq!(attn, FusionConfig::default());
    assert_eq!(
        attn.build(&inputs, &store.root().pp("a")).unwrap().name(),
        "contact_attention"
    );
    let concat: FusionConfig = toml::from_str("kind = \"concat_contact\"").unwrap();
    let built = concat.build(&inputs, &store.root().pp("c")).unwrap();
    assert_eq!(built.out_dim(), 192);
    let without_pose = FusionInputs {
        pose: false,
        tactile_encoder: "contact_only".into(),
        ..inputs.clone()
    };
    assert_eq!(
        concat
            .build(&without_pose, &store.root().pp("d"))
            .unwrap()
            .out_dim(),
        128
    );
    assert!(toml::from_str::<FusionConfig>("kind = \"concat\"\nparst = []").is_err());
    let unknown: FusionConfig = toml::from_str("kind = \"cross\"").unwrap();
    let e = unknown.check(&inputs).unwrap_err().to_string();
    assert!(
        e.contains("fusion.kind") && e.contains("concat_contact"),
        "{e}"
    );
    // Built-ins take no parameters; a saved section without them serialises as before.
    let with_params: FusionConfig = toml::from_str("kind = \"concat\"\n[params]\nx = 1").unwrap();
    assert!(
        with_params
            .check(&inputs)
            .unwrap_err()
            .to_string()
            .contains("fusion.params")
    );
    assert_eq!(
        toml::to_string(&attn).unwrap(),
        "kind = \"contact_attention\"\n"
    );
}

#[test]
fn fusions_check_the_features_they_combine() {
    let inputs = pocodp3_inputs();
    let no_pose = FusionInputs {
        pose: false,
        tactile_encoder: "contact_only".into(),
        ..inputs.clone()
    };
    let e = FusionConfig::of_kind("contact_attention")
        .check(&no_pose)
        .unwrap_err()
        .to_string();
    assert!(e.contains("F_pose") && e.contains("\"wo_pose_est\""), "{e}");
    let e = FusionConfig::of_kind("none")
        .check(&inputs)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("contact_attention, concat, concat_contact"),
        "{e}"
    );
    let small = FusionInputs {
        tactile_dim: 32,
        ..inputs.clone()
    };
    let e = FusionConfig::of_kind("concat")
        .check(&small)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("tactile.feature_dim"), "{e}");
    let dp3 = FusionInputs {
        pose: false,
        contact: false,
        tactile_encoder: "none".into(),
        ..inputs
    };
    let store = ParamStore::new(1);
    let none = FusionConfig::of_kind("none")
        .build(&dp3, &store.root())
        .unwrap();
    let f = Tensor::ones(&[3, 64]).unwrap();
    let out = none
        .fuse(&Features {
            f_pc: &f,
            f_pose: None,
            f_contact: None,
        })
        .unwrap();
    assert!(out.fused.bit_eq(&f) && out.attention.is_none() && none.out_dim() == 64);
}

#[test]
fn a_fusion_registered_outside_the_crate_is_built_by_name() {
    struct Sum;
    impl Fusion for Sum {
        fn fuse(&self, f: &Features<'_>) -> poco_fusion::Result<poco_fusion::FusionOutput> {
            let pose = f.f_pose.ok_or(FusionError::MissingFeature {
                fusion: "sum",
                feature: "F_pose",
            })?;
            Ok(poco_fusion::FusionOutput {
                fused: f.f_pc.add(pose)?,
                attention: None,
            })
        }
        fn out_dim(&self) -> usize {
            64
        }
        fn name(&self) -> &'static str {
            "sum"
        }
    }
    struct SumFactory;
    impl FusionFactory for SumFactory {
        fn check(&self, inputs: &FusionInputs, _: &toml::Table) -> poco_fusion::Result<()> {
            inputs.require_pose()
        }
        fn build(
            &self,
            _: &FusionInputs,
            _: &toml::Table,
            _: &poco_tensor::VarBuilder,
        ) -> poco_fusion::Result<Box<dyn Fusion>> {
            Ok(Box::new(Sum))
        }
    }
    register_fusion("test_sum", std::sync::Arc::new(SumFactory)).unwrap();
    assert!(register_fusion("test_sum", std::sync::Arc::new(SumFactory)).is_err());
    assert!(fusions().names().contains(&"test_sum".to_string()));
    let config: FusionConfig = toml::from_str("kind = \"test_sum\"").unwrap();
    let store = ParamStore::new(2);
    let fusion = config.build(&pocodp3_inputs(), &store.root()).unwrap();
    let f = Tensor::ones(&[1, 64]).unwrap();
    let out = fusion
        .fuse(&Features {
            f_pc: &f,
            f_pose: Some(&f),
            f_contact: None,
        })
        .unwrap();
    assert!(out.fused.data().iter().all(|&v| v == 2.0));
}
