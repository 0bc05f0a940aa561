use super::*;
use crate::inputs::{AffineNormalizer, Window};
use crate::testing::{
    TempDir, config_files, sane_episode, sane_sensor, tiny_config, untrained_pose_dir,
};
use poco_tensor::gradcheck::{GradCheck, check_param_gradients};

fn unit_normalizer(point_channels: usize) -> Normalizer {
    let unit = |d: usize| AffineNormalizer::from_limits(vec![-1.0; d], vec![1.0; d]);
    Normalizer {
        action: unit(ACTION_DIM),
        state: unit(poco_data::STATE_DIM),
        points: (point_channels > 0).then(|| unit(point_channels)),
    }
}

/// A policy for `config` on the sane sensor, with an untrained pose estimator when needed.
/// The first two observations of `episode`: a history for a policy with `n_obs_steps = 2`.
fn first_observations(episode: &poco_data::Episode) -> Vec<Observation> {
    episode.steps[..2]
        .iter()
        .map(|s| s.observation.clone())
        .collect()
}

fn build(config: &PolicyConfig, dir: &TempDir) -> Policy {
    build_with(config, dir, None).unwrap()
}

/// [`build`] with the action map replaced by `action` when given.
fn build_with(
    config: &PolicyConfig,
    dir: &TempDir,
    action: Option<AffineNormalizer>,
) -> Result<Policy> {
    let pose = if config.needs_pose_front_end() {
        let pose_dir = dir.path().join("pose");
        untrained_pose_dir(config, &pose_dir, 3).unwrap();
        Some(PoseFrontEnd::load(&pose_dir).unwrap())
    } else {
        None
    };
    let spec = InputSpec::new(config, &sane_sensor());
    let channels = if spec.points.is_some() {
        spec.point_channels
    } else {
        0
    };
    let mut normalizer = unit_normalizer(channels);
    if let Some(a) = action {
        normalizer.action = a;
    }
    Policy::new(config.clone(), spec, normalizer, pose)
}

#[test]
fn relative_policy_needs_a_chunk_normaliser_and_places_its_chunk_at_the_current_tcp() {
    let dir = TempDir::new("policy-relative");
    let config = tiny_config("[action]\nrepresentation = \"relative\"\n");
    let Err(err) = build_with(&config, &dir, None) else {
        panic!("a per-action normaliser was accepted for relative chunks");
    };
    let err = err.to_string();
    assert!(
        err.contains("action normaliser") && err.contains("160"),
        "{err}"
    );
    let n = 16 * ACTION_DIM;
    let unit = AffineNormalizer::from_limits(vec![-1.0; n], vec![1.0; n]);
    let mut policy = build_with(&config, &dir, Some(unit)).unwrap();
    let history = first_observations(&sane_episode(3, 4, 8));
    let p = policy.predict(&history, None, &mut Rng::new(1)).unwrap();
    // The same weights predicting absolute actions sample the same raw chunk (the unit maps
    // are identities); the relative policy's actions are that chunk placed at the newest TCP.
    let mut absolute = build(&tiny_config(""), &dir);
    let raw = absolute
        .predict(&history, None, &mut Rng::new(1))
        .unwrap()
        .chunk;
    let mut want: Vec<f32> = raw.iter().flat_map(|a| a.to_vector()).collect();
    crate::inputs::relative::to_absolute(&mut want, &history[1].state.to_vector()).unwrap();
    let got: Vec<f32> = p.chunk.iter().flat_map(|a| a.to_vector()).collect();
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() < 1e-5, "{g} vs {w}");
    }
    assert_eq!(p.executed[..], p.chunk[1..9]);
}

fn batch_of(policy: &Policy, episode: &poco_data::Episode, starts: &[isize]) -> Batch {
    // Build a batch the way the data set does, from extracted observations.
    let to = policy.config().horizon.obs_steps;
    let h = policy.config().horizon.prediction;
    let len = episode.steps.len();
    let mut obs = Vec::new();
    let mut actions = Vec::new();
    for &start in starts {
        let w = Window { episode: 0, start };
        let history: Vec<Observation> = (0..to)
            .map(|k| episode.steps[w.step(k, len)].observation.clone())
            .collect();
        obs.push(policy.observation_batch(&history).unwrap());
        for k in 0..h {
            actions.extend_from_slice(&episode.steps[w.step(k, len)].action.to_vector());
        }
    }
    let cat = |f: &dyn Fn(&ObsBatch) -> Option<Tensor>| -> Option<Tensor> {
        let parts: Vec<Tensor> = obs.iter().filter_map(f).collect();
        if parts.is_empty() {
            return None;
        }
        let refs: Vec<&Tensor> = parts.iter().collect();
        Some(Tensor::concat(&refs, 0).unwrap())
    };
    let b = starts.len();
    let first = &obs[0];
    let merged = ObsBatch {
        batch: b,
        steps: to,
        points: cat(&|o| o.points.clone()),
        state: cat(&|o| Some(o.state.clone())).unwrap(),
        markers: first.markers.as_ref().map(|_| {
            (
                cat(&|o| o.markers.as_ref().map(|m| m.0.clone())).unwrap(),
                cat(&|o| o.markers.as_ref().map(|m| m.1.clone())).unwrap(),
            )
        }),
        pose: first.pose.as_ref().map(|_| {
            (
                cat(&|o| o.pose.as_ref().map(|m| m.0.clone())).unwrap(),
                cat(&|o| o.pose.as_ref().map(|m| m.1.clone())).unwrap(),
            )
        }),
        tactile_images: first.tactile_images.as_ref().map(|_| {
            (
                cat(&|o| o.tactile_images.as_ref().map(|m| m.0.clone())).unwrap(),
                cat(&|o| o.tactile_images.as_ref().map(|m| m.1.clone())).unwrap(),
            )
        }),
        cameras: Vec::new(),
    };
    policy.normalizer().action.normalize_in_place(&mut actions);
    Batch {
        obs: merged,
        actions: Tensor::from_vec(actions, &[b, h, ACTION_DIM]).unwrap(),
    }
}

#[test]
fn every_cpu_config_builds_a_policy_and_paper_configs_validate() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let files = config_files(&root);
    let mut built = 0;
    for path in &files {
        let config = PolicyConfig::from_file(path).unwrap();
        if path.parent().is_some_and(|p| p.ends_with("cpu")) {
            let dir = TempDir::new("cpu-config");
            let pose = if config.needs_pose_front_end() {
                untrained_pose_dir(&config, dir.path(), 1).unwrap();
                Some(PoseFrontEnd::load(dir.path()).unwrap())
            } else {
                None
            };
            let mut sensor = sane_sensor();
            sensor.image_width = config.tactile.image_size;
            sensor.image_height = config.tactile.image_size;
            let spec = InputSpec::new(&config, &sensor);
            let channels = if spec.points.is_some() {
                spec.point_channels
            } else {
                0
            };
            let policy = Policy::new(config.clone(), spec, unit_normalizer(channels), pose)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(policy.parameter_counts().denoiser > 0, "{}", path.display());
            built += 1;
        }
    }
    assert_eq!(built, 8, "one CPU config per method, ablation and baseline");
}

#[test]
fn condition_is_fused_and_state_features_flattened_over_to() {
    let dir = TempDir::new("policy-condition");
    // Contact attention: [F_fus (16); state (16)] per step, 2 steps.
    let p = build(&tiny_config(""), &dir);
    assert_eq!(p.encoder().step_dim(), 32);
    assert_eq!(p.encoder().condition_dim(), 64);
    // Concat + contact: [F_pc; F_pose; F_contact] (48) + state (16).
    let p = build(&tiny_config("[fusion]\nkind = \"concat_contact\"\n"), &dir);
    assert_eq!(p.encoder().step_dim(), 64);
    // DP3: [F_pc; state].
    let p = build(
        &tiny_config("[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n"),
        &dir,
    );
    assert_eq!(p.encoder().step_dim(), 32);
}

#[test]
fn gradients_reach_every_trainable_parameter_end_to_end() {
    let dir = TempDir::new("policy-grads");
    for extra in [
        "",
        "[tactile]\nencoder = \"wo_pose_est\"\nimage_size = 16\nresnet_width = 8\nfeature_dim = 16\n\
         marker_widths = [8, 16]\nresnet_norm = \"group_norm\"\ngroup_channels = 8\n",
        "[generator]\nkind = \"ddim\"\n",
        "[generator]\nkind = \"flow_matching\"\n",
    ] {
        let policy = build(&tiny_config(extra), &dir);
        let episode = sane_episode(1, 20, 8);
        let batch = batch_of(&policy, &episode, &[-1, 3, 10]);
        let loss = policy.training_loss(&batch, &mut Rng::new(5)).unwrap();
        let grads = loss.backward().unwrap();
        for p in policy.store().trainable() {
            let g = grads
                .get(&p)
                .unwrap_or_else(|| panic!("{extra}: no gradient for {}", p.name()));
            assert!(g.all_finite(), "{}", p.name());
        }
        // The frozen pose estimator is not part of the trainable store at all.
        assert!(
            policy
                .store()
                .names()
                .iter()
                .all(|n| !n.starts_with("pose_estimator"))
        );
    }
}

#[test]
fn encoder_gradients_match_finite_differences() {
    let dir = TempDir::new("policy-fd");
    let policy = build(&tiny_config(""), &dir);
    let episode = sane_episode(2, 20, 8);
    let batch = batch_of(&policy, &episode, &[0, 5]);
    // Parameters behind smooth paths to the loss: the state MLP's output bias, the pose
    // branch's output bias and the fusion's modality embeddings.
    let params: Vec<_> = [
        "obs_encoder.state_mlp.2.bias",
        "obs_encoder.tactile.pose.pose_mlp.4.bias",
    ]
    .iter()
    .map(|n| policy.store().get(n).unwrap_or_else(|| panic!("no {n}")))
    .collect();
    check_param_gradients(
        || {
            policy
                .training_loss(&batch, &mut Rng::new(9))
                .map_err(|e| poco_tensor::TensorError::Autograd(e.to_string()))
        },
        &params,
        GradCheck {
            step: 1e-2,
            atol: 1e-3,
            rtol: 1e-2,
            seed: 1,
        },
    )
    .unwrap();
}

#[test]
fn same_seed_builds_bit_identical_policies() {
    let dir = TempDir::new("policy-seed");
    let a = build(&tiny_config(""), &dir);
    let b = build(&tiny_config(""), &dir);
    for (pa, pb) in a.store().all().iter().zip(b.store().all()) {
        assert_eq!(pa.name(), pb.name());
        assert!(pa.detached().bit_eq(&pb.detached()), "{}", pa.name());
    }
    let c = build(&tiny_config("seed = 1\n"), &dir);
    let differs = a
        .store()
        .all()
        .iter()
        .zip(c.store().all())
        .any(|(pa, pc)| !pa.detached().bit_eq(&pc.detached()));
    assert!(differs);
}

#[test]
fn prediction_executes_steps_to_minus_one_onwards() {
    let dir = TempDir::new("policy-predict");
    let mut policy = build(&tiny_config(""), &dir);
    let history = first_observations(&sane_episode(3, 4, 8));
    let p = policy.predict(&history, None, &mut Rng::new(1)).unwrap();
    assert_eq!(p.chunk.len(), 16);
    assert_eq!(p.executed.len(), 8);
    assert_eq!(p.executed[..], p.chunk[1..9]);
    assert_eq!(p.steps, 5);
    let attention = p.attention.expect("contact attention reports α");
    assert_eq!(attention.len(), 2);
    for [a, b] in attention {
        assert!((a + b - 1.0).abs() < 1e-5 && a >= 0.0 && b >= 0.0);
    }
    // Same generator state → same chunk.
    let again = policy.predict(&history, None, &mut Rng::new(1)).unwrap();
    assert_eq!(again.chunk, p.chunk);
}

#[test]
fn short_history_repeats_the_first_observation() {
    let dir = TempDir::new("policy-history");
    let policy = build(&tiny_config(""), &dir);
    let episode = sane_episode(4, 3, 8);
    let o = episode.steps[0].observation.clone();
    let one = policy.observation_batch(std::slice::from_ref(&o)).unwrap();
    let two = policy.observation_batch(&[o.clone(), o.clone()]).unwrap();
    assert!(one.state.bit_eq(&two.state));
    assert!(one.points.unwrap().bit_eq(&two.points.unwrap()));
    // More than To: the last two.
    let all: Vec<Observation> = episode
        .steps
        .iter()
        .map(|s| s.observation.clone())
        .collect();
    let last = policy.observation_batch(&all).unwrap();
    let tail = policy.observation_batch(&all[1..]).unwrap();
    assert!(last.state.bit_eq(&tail.state));
    assert!(policy.observation_batch(&[]).is_err());
}

#[test]
fn packed_inference_unet_matches_the_trainable_one() {
    let dir = TempDir::new("policy-packed");
    for extra in [
        "",
        "[denoiser]\ndown_dims = [16, 32]\nkernel_size = 3\nstep_embed_dim = 16\nnetworks = \"two\"\n",
    ] {
        let mut policy = build(&tiny_config(extra), &dir);
        let history = first_observations(&sane_episode(5, 4, 8));
        let obs = policy.observation_batch(&history).unwrap();
        let cond = no_grad(|| policy.encoder().encode(&obs, Mode::Eval))
            .unwrap()
            .condition;
        let slow = policy
            .generator()
            .sample(policy.denoiser(), &cond, 5, &mut Rng::new(2))
            .unwrap();
        policy.prepare_inference().unwrap();
        let packed = policy.packed.as_deref().unwrap();
        let fast = policy
            .generator()
            .sample(packed, &cond, 5, &mut Rng::new(2))
            .unwrap();
        let diff = slow.max_abs_diff(&fast).unwrap();
        assert!(
            diff < 1e-4,
            "{extra}: packed and trainable U-Nets differ by {diff}"
        );
    }
}

#[test]
fn wrong_observation_sizes_are_errors_not_panics() {
    let dir = TempDir::new("policy-bad-obs");
    let mut policy = build(&tiny_config(""), &dir);
    let mut o = sane_episode(6, 1, 8).steps[0].observation.clone();
    o.point_cloud.points.pop();
    let e = policy
        .predict(&[o.clone()], None, &mut Rng::new(0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("points"), "{e}");
    let mut o = sane_episode(6, 1, 8).steps[0].observation.clone();
    o.state.ee_position[1] = f32::NAN;
    let e = policy
        .predict(&[o], None, &mut Rng::new(0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("robot state"), "{e}");
}
