//! The in-hand pose estimator learns a synthetic task: each finger sees an elongated blob whose
//! position is the object's translation and whose orientation is its rotation about the gel
//! normal. Also: checkpoints round-trip, and inside the dual-branch encoder the estimator is
//! frozen.

use poco_tactile::{
    BackboneNorm, ContactGate, DualBranchEncoder, FingerGate, GATE_FILE, PoseBatch, PoseEstimator,
    PoseEstimatorConfig, PoseFrontEnd, PoseTrainer, TactileEncoder, TactileImage,
    TactileImageEncoderConfig, TactileInput, evaluate_pose, save_gate,
};
use poco_tensor::nn::Mode;
use poco_tensor::optim::AdamWConfig;
use poco_tensor::testing::{
    assert_every_gradient_nonzero, assert_matches_fixture, check_gradients_away_from_kinks,
    sum_of_squares_gradients, tensor,
};
use poco_tensor::{ParamStore, Rng, Tensor};

const SIZE: usize = 32;
/// Translation range ±10 mm (x and z), rotation about y ±0.6 rad.
const T_MAX: f32 = 0.01;
const PHI_MAX: f32 = 0.6;

/// An elongated Gaussian blob (σ 4 px along its axis, 1.5 px across) at `(u, v)` turned by
/// `phi`, on a grey background, slightly different per channel.
fn render(u: f32, v: f32, phi: f32, out: &mut Vec<f32>) {
    let (c, s) = (phi.cos(), phi.sin());
    for (ch, gain) in [0.6f32, 0.5, 0.7].into_iter().enumerate() {
        let _ = ch;
        for y in 0..SIZE {
            for x in 0..SIZE {
                let (dx, dy) = (x as f32 - u, y as f32 - v);
                let (a, b) = (c * dx + s * dy, -s * dx + c * dy);
                let e = (-(a * a) / (2.0 * 16.0) - (b * b) / (2.0 * 2.25)).exp();
                out.push(0.3 + gain * e);
            }
        }
    }
}

/// A batch of `n` samples: both fingers' images, the 6-D pose `[t; log q]`, all in contact.
fn batch(n: usize, rng: &mut Rng) -> PoseBatch {
    let (mut left, mut right, mut target) = (Vec::new(), Vec::new(), Vec::new());
    let centre = (SIZE as f32 - 1.0) / 2.0;
    let px_per_t = 10.0 / T_MAX;
    for _ in 0..n {
        let tx = rng.uniform_range(-T_MAX, T_MAX);
        let tz = rng.uniform_range(-T_MAX, T_MAX);
        let phi = rng.uniform_range(-PHI_MAX, PHI_MAX);
        // The right finger faces the left one: mirrored along u, rotation reversed.
        render(
            centre + px_per_t * tx,
            centre + px_per_t * tz,
            phi,
            &mut left,
        );
        render(
            centre - px_per_t * tx,
            centre + px_per_t * tz,
            -phi,
            &mut right,
        );
        // Rotation by phi about y: log map (0, phi/2, 0).
        target.extend_from_slice(&[tx, 0.0, tz, 0.0, phi / 2.0, 0.0]);
    }
    PoseBatch {
        left: Tensor::from_vec(left, &[n, 3, SIZE, SIZE]).unwrap(),
        right: Tensor::from_vec(right, &[n, 3, SIZE, SIZE]).unwrap(),
        target: Tensor::from_vec(target, &[n, 6]).unwrap(),
        mask: Tensor::ones(&[n, 1]).unwrap(),
    }
}

/// An estimator for `SIZE`×`SIZE` images with a one-head attention pool.
fn config(
    base_width: usize,
    norm: BackboneNorm,
    feature_dim: usize,
    head_hidden: usize,
) -> PoseEstimatorConfig {
    PoseEstimatorConfig {
        image: TactileImageEncoderConfig {
            image_size: [SIZE, SIZE],
            base_width,
            norm,
            heads: Some(1),
            feature_dim,
        },
        head_hidden,
        ..PoseEstimatorConfig::default()
    }
}

fn tiny_config() -> PoseEstimatorConfig {
    config(8, BackboneNorm::BatchNorm, 32, 32)
}

#[test]
fn pose_estimator_learns_blob_position_and_orientation() {
    let store = ParamStore::new(1);
    let estimator = PoseEstimator::new(&store.root(), tiny_config()).unwrap();
    let mut trainer = PoseTrainer::new(
        &estimator,
        AdamWConfig {
            lr: 3e-3,
            weight_decay: 0.0,
            ..AdamWConfig::default()
        },
        Some(5.0),
    )
    .unwrap();
    let mut rng = Rng::new(2);
    let test: Vec<PoseBatch> = (0..4).map(|_| batch(32, &mut rng)).collect();
    let before = evaluate_pose(&estimator, &test).unwrap();
    let steps = 200;
    let mut losses = Vec::new();
    for _ in 0..steps {
        losses.push(trainer.step(&estimator, &batch(16, &mut rng)).unwrap());
    }
    let after = evaluate_pose(&estimator, &test).unwrap();
    println!(
        "before {before:?}\nafter {after:?}\nloss {} → {}",
        losses[0],
        losses[steps - 1]
    );
    // Predicting the mean pose (zero) gives 7.6 mm and 17.1° on this test set (`before`,
    // measured); after 200 steps of batch 16 the estimator reached 1.29 mm and 1.88°
    // (measured 2026-12-13).
    assert!(before.translation_mm_mean > 6.0 && before.rotation_deg_mean > 14.0);
    assert!(after.translation_mm_mean < 2.0, "{after:?}");
    assert!(after.rotation_deg_mean < 5.0, "{after:?}");
}

fn micro_config(norm: BackboneNorm) -> PoseEstimatorConfig {
    config(2, norm, 4, 5)
}

#[test]
fn pose_estimator_gradients_reach_every_parameter_and_match_finite_differences() {
    let store = ParamStore::new(3);
    let estimator =
        PoseEstimator::new(&store.root(), micro_config(BackboneNorm::BatchNorm)).unwrap();
    let b = batch(1, &mut Rng::new(4));
    let params = estimator.trainable();
    let grads = estimator.loss(&b, Mode::Train).unwrap().backward().unwrap();
    assert_every_gradient_nonzero(&grads, &params);
    // Finite differences on the small tensors (every norm, bias, the gate, the head, the
    // pooling's projections and the stem), in evaluation mode so BatchNorm is a fixed affine
    // map; kinks handled as for the PointNets.
    let small: Vec<_> = params
        .iter()
        .filter(|p| p.numel() <= 300)
        .cloned()
        .collect();
    assert!(small.len() > 40, "{}", small.len());
    check_gradients_away_from_kinks(
        || {
            estimator
                .forward_scaled(&b.left, &b.right, Mode::Eval)
                .expect("runs")
        },
        &small,
        3e-4,
        2e-4,
        2e-3,
    );
}

#[test]
fn pose_loss_ignores_masked_samples_and_rejects_empty_batches() {
    let store = ParamStore::new(5);
    let estimator = PoseEstimator::new(
        &store.root(),
        micro_config(BackboneNorm::GroupNorm {
            channels_per_group: 2,
        }),
    )
    .unwrap();
    let mut rng = Rng::new(6);
    let mut b = batch(3, &mut rng);
    b.mask = Tensor::from_vec(vec![1.0, 0.0, 1.0], &[3, 1]).unwrap();
    let l1 = estimator.loss(&b, Mode::Eval).unwrap().item().unwrap();
    // Changing the masked sample's target changes nothing.
    let mut t = b.target.to_vec();
    t[6..12].copy_from_slice(&[1.0; 6]);
    b.target = Tensor::from_vec(t, &[3, 6]).unwrap();
    let l2 = estimator.loss(&b, Mode::Eval).unwrap().item().unwrap();
    assert_eq!(l1, l2);
    b.mask = Tensor::zeros(&[3, 1]).unwrap();
    assert!(estimator.loss(&b, Mode::Eval).is_err());
}

#[test]
fn pose_checkpoint_round_trips_and_loads_frozen_into_the_dual_branch_encoder() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("pose");
    let store = ParamStore::new(7);
    let estimator = PoseEstimator::new(
        &store.root().pp("pose"),
        micro_config(BackboneNorm::BatchNorm),
    )
    .unwrap();
    let mut rng = Rng::new(8);
    let b = batch(2, &mut rng);
    // One training step so BatchNorm's running statistics differ from their initial values.
    let mut trainer = PoseTrainer::new(&estimator, AdamWConfig::default(), None).unwrap();
    trainer.step(&estimator, &b).unwrap();
    let before = estimator.predict(&b.left, &b.right).unwrap();
    estimator.save(&dir).unwrap();

    let fresh = ParamStore::new(99);
    let loaded = PoseEstimator::load(&dir, &fresh.root()).unwrap();
    assert_eq!(loaded.config(), estimator.config());
    assert!(loaded.predict(&b.left, &b.right).unwrap().bit_eq(&before));

    // The front end: the saved estimator, frozen, and a contact gate saved beside it. Left
    // frames equal to the gate's reference are not in contact; the blob frames are.
    let reference = TactileImage::filled(SIZE, SIZE, 0.3);
    let gate = ContactGate {
        left: FingerGate::new(&reference, 0.9).unwrap(),
        right: FingerGate::new(&reference, 0.9).unwrap(),
    };
    save_gate(&dir.join(GATE_FILE), &gate).unwrap();
    let front = PoseFrontEnd::load(&dir).unwrap();
    assert!(
        front
            .estimator()
            .parameters()
            .iter()
            .filter(|p| p.kind() == poco_tensor::ParamKind::Trainable)
            .all(|p| p.is_frozen())
    );
    let per = 3 * SIZE * SIZE;
    let mut frames = Vec::new();
    frames.extend_from_slice(&b.left.data()[..per]);
    frames.extend_from_slice(&b.right.data()[..per]);
    frames.extend(std::iter::repeat_n(0.3, 2 * per));
    let inputs = front.pose_inputs(&frames, 2).unwrap();
    let scaled = estimator
        .forward_scaled(
            &b.left.narrow(0, 0, 1).unwrap(),
            &b.right.narrow(0, 0, 1).unwrap(),
            Mode::Eval,
        )
        .unwrap();
    assert_eq!(&inputs[..6], scaled.data(), "T̂ in label units");
    assert_eq!((inputs[6], inputs[13]), (1.0, 0.0), "c per frame");
    // Stored 8-bit images give the numbers of their decoded values.
    let bytes: Vec<u8> = frames
        .iter()
        .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    let decoded: Vec<f32> = bytes.iter().map(|&q| f32::from(q) / 255.0).collect();
    assert_eq!(
        front.pose_inputs_u8(&bytes, 2).unwrap(),
        front.pose_inputs(&decoded, 2).unwrap()
    );

    // Inside the policy the encoder reads `[T̂; c]`; gradients reach both branches, and the
    // frozen estimator is not part of it.
    let policy = ParamStore::new(10);
    let enc = DualBranchEncoder::new(&policy.root().pp("tactile"), 8, None).unwrap();
    let markers = Tensor::rand_uniform(&[2, 5, 4], -1.0, 1.0, &mut rng).unwrap();
    let mut t_hat = inputs[..6].to_vec();
    t_hat.extend_from_slice(&inputs[7..13]);
    let t_hat = Tensor::from_vec(t_hat, &[2, 6]).unwrap();
    let contact = Tensor::from_vec(vec![inputs[6], inputs[13]], &[2, 1]).unwrap();
    let input = TactileInput {
        markers: Some((&markers, &markers)),
        images: None,
        pose: Some((&t_hat, &contact)),
    };
    let out = enc.encode(&input, Mode::Train).unwrap();
    let features = out.f_pose.unwrap().add(&out.f_contact.unwrap()).unwrap();
    let grads = sum_of_squares_gradients(&features);
    for p in policy.all() {
        assert!(!p.name().contains("pose_estimator"), "{}", p.name());
        if p.kind() == poco_tensor::ParamKind::Trainable {
            assert!(grads.get(&p).is_some(), "{} received no gradient", p.name());
        }
    }
    // Missing inputs are named.
    let e = enc
        .encode(
            &TactileInput {
                markers: Some((&markers, &markers)),
                ..TactileInput::default()
            },
            Mode::Eval,
        )
        .expect_err("no pose inputs");
    assert!(e.to_string().contains("pose inputs"), "{e}");
    // Frozen means unchanged by a policy step as well as by evaluation.
    assert!(
        front
            .estimator()
            .predict(&b.left, &b.right)
            .unwrap()
            .bit_eq(&before)
    );
}

#[test]
fn pose_checkpoint_errors_name_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("missing");
    let store = ParamStore::new(0);
    let err = PoseEstimator::load(&dir, &store.root())
        .err()
        .expect("missing checkpoint");
    assert!(err.to_string().contains("pose_estimator.json"), "{err}");
}

#[test]
fn without_pose_estimator_and_contact_only_encoders_train_end_to_end() {
    use poco_tactile::{ContactOnlyEncoder, ImageFeatureEncoder, TactileConfig};
    let store = ParamStore::new(11);
    let image = micro_config(BackboneNorm::GroupNorm {
        channels_per_group: 2,
    })
    .image;
    let enc = ImageFeatureEncoder::new(&store.root().pp("wo"), 4, None, image).unwrap();
    let only = ContactOnlyEncoder::new(&store.root().pp("co"), 4, None).unwrap();
    let mut rng = Rng::new(12);
    let b = batch(2, &mut rng);
    let markers = Tensor::rand_uniform(&[2, 5, 4], -1.0, 1.0, &mut rng).unwrap();
    let input = TactileInput {
        markers: Some((&markers, &markers)),
        images: Some((&b.left, &b.right)),
        pose: None,
    };
    let out = enc.encode(&input, Mode::Train).unwrap();
    let f_image = out.f_pose.unwrap();
    assert_eq!(f_image.dims(), &[2, 4]);
    // No contact gate: the image feature is not zeroed when c = 0.
    assert!(f_image.data().iter().any(|v| *v != 0.0));
    let grads = sum_of_squares_gradients(&f_image);
    for p in store.under("wo.image") {
        if p.kind() == poco_tensor::ParamKind::Trainable {
            assert!(grads.get(&p).is_some(), "{} received no gradient", p.name());
        }
    }
    let co = only.encode(&input, Mode::Train).unwrap();
    assert!(co.f_pose.is_none() && co.f_contact.is_some());
    // The config section builds each encoder by name, with what it reads as capabilities.
    let cfg: TactileConfig = serde_json::from_str("{\"encoder\": \"contact_only\"}").unwrap();
    let built = cfg.build(&store.root().pp("x")).unwrap();
    assert_eq!(built.name(), "contact_only");
    assert_eq!(built.capabilities(), cfg.capabilities().unwrap());
    assert!(built.capabilities().markers && !built.capabilities().reads_images());
    for name in ["dual_branch", "wo_pose_est", "contact_only", "none"] {
        let c = TactileConfig::of_encoder(name);
        let built = c.build(&ParamStore::new(1).root()).unwrap();
        assert_eq!(built.name(), name);
        assert_eq!(built.capabilities(), c.capabilities().unwrap(), "{name}");
    }
    let e = serde_json::from_str::<TactileConfig>("{\"encoder\": \"resnet\"}")
        .unwrap()
        .validate()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("tactile.encoder") && e.contains("wo_pose_est"),
        "{e}"
    );
}

#[test]
fn pose_estimator_and_its_gradients_match_pytorch_in_evaluation_mode() {
    // bench/torch_encoders.py: torchvision ResNet-18 layout at width 8, CLIP's
    // AttentionPool2d with 2 heads, gated fusion, head 16→12→6; BatchNorm running statistics
    // and affine parameters perturbed.
    let store = ParamStore::new(0);
    let config = PoseEstimatorConfig {
        image: TactileImageEncoderConfig {
            image_size: [32, 32],
            base_width: 8,
            norm: BackboneNorm::BatchNorm,
            heads: Some(2),
            feature_dim: 16,
        },
        head_hidden: 12,
        ..PoseEstimatorConfig::default()
    };
    let estimator = PoseEstimator::new(&store.root(), config).unwrap();
    let fixture = include_bytes!("fixtures/pose_estimator_tiny.safetensors");
    assert_matches_fixture(&store, fixture, 2e-5, "pose estimator", |fx| {
        let (left, right) = (tensor(fx, "fixture.input0"), tensor(fx, "fixture.input1"));
        estimator.forward_scaled(&left, &right, Mode::Eval).unwrap()
    });
}
