use super::*;

fn parse(text: &str) -> Result<PolicyConfig> {
    PolicyConfig::from_toml_str(text)
}

fn error_of(text: &str) -> String {
    match parse(text) {
        Ok(c) => panic!("expected an error for {text:?}, got {c:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn empty_file_gives_the_documented_defaults() {
    let c = parse("").unwrap();
    assert_eq!(c, PolicyConfig::default());
    assert_eq!(c.horizon.obs_steps, 2);
    assert_eq!(c.horizon.prediction, 16);
    assert_eq!(c.horizon.action_steps, 8);
    assert_eq!(c.training.lr, 1e-4);
    assert_eq!(c.training.betas, [0.95, 0.999]);
    assert_eq!(c.training.weight_decay, 1e-6);
    assert_eq!(c.training.eps, 1e-8);
    assert_eq!(c.training.warmup_steps, 500);
    assert_eq!(c.training.ema_power, 0.75);
    assert_eq!(c.training.ema_max_decay, 0.9999);
    assert_eq!(c.denoiser.down_dims, vec![512, 1024, 2048]);
    assert_eq!(c.sampling_steps(), 5);
}

#[test]
fn unknown_key_at_every_level_is_named_with_its_path() {
    let cases = [
        ("bogus = 1\n", "bogus"),
        ("[horizon]\nbogus = 1\n", "horizon.bogus"),
        ("[point_cloud]\nbogus = 1\n", "point_cloud.bogus"),
        ("[tactile]\nbogus = 1\n", "tactile.bogus"),
        ("[image]\nbogus = 1\n", "image.bogus"),
        ("[state]\nbogus = 1\n", "state.bogus"),
        ("[fusion]\nbogus = 1\n", "fusion.bogus"),
        ("[denoiser]\nbogus = 1\n", "denoiser.bogus"),
        ("[sampling]\nbogus = 1\n", "sampling.bogus"),
        ("[training]\nbogus = 1\n", "training.bogus"),
        ("[pose_training]\nbogus = 1\n", "pose_training.bogus"),
    ];
    for (text, path) in cases {
        let message = error_of(text);
        assert!(
            message.contains(&format!("`{path}`")),
            "{text:?} should name `{path}`: {message}"
        );
        assert!(message.contains("unknown field"), "{message}");
    }
}

#[test]
fn unknown_key_inside_the_generator_names_the_section_and_the_field() {
    let message = error_of("[generator]\nkind = \"ddim\"\nbogus = 1\n");
    assert!(message.contains("`generator`"), "{message}");
    assert!(message.contains("bogus"), "{message}");
    let message = error_of("[generator]\nkind = \"ddim\"\n[generator.objective]\nbogus = 1\n");
    assert!(message.contains("bogus"), "{message}");
}

#[test]
fn bad_enum_value_lists_the_allowed_values() {
    let message = error_of("[fusion]\nkind = \"attention\"\n");
    assert!(message.contains("`fusion.kind`"), "{message}");
    for allowed in ["contact_attention", "concat", "concat_contact", "none"] {
        assert!(message.contains(allowed), "{message}");
    }
    let message = error_of("[tactile]\nencoder = \"resnet\"\n");
    assert!(message.contains("`tactile.encoder`"), "{message}");
    assert!(message.contains("wo_pose_est"), "{message}");
    let message = error_of("[generator]\nkind = \"ddim2\"\n");
    assert!(message.contains("reference_guided"), "{message}");
}

#[test]
fn wrong_type_names_the_key() {
    let message = error_of("[training]\nepochs = \"many\"\n");
    assert!(message.contains("`training.epochs`"), "{message}");
}

#[test]
fn syntax_error_is_reported_not_panicked() {
    let message = error_of("[training\nepochs = 3\n");
    assert!(message.contains("config"), "{message}");
}

#[test]
fn horizon_not_divisible_by_the_unet_levels_is_rejected() {
    // Three levels need H divisible by 4.
    let message = error_of("[horizon]\nprediction = 18\naction_steps = 8\n");
    assert!(message.contains("`horizon.prediction`"), "{message}");
    assert!(
        message.contains("divisible by 2^(levels − 1) = 4"),
        "{message}"
    );
    // Two levels need only 2.
    parse("[horizon]\nprediction = 18\n[denoiser]\ndown_dims = [64, 128]\n").unwrap();
}

#[test]
fn executed_steps_must_fit_in_the_chunk() {
    // Ta ≤ H − To + 1 = 15.
    parse("[horizon]\naction_steps = 15\n").unwrap();
    let message = error_of("[horizon]\naction_steps = 16\n");
    assert!(message.contains("`horizon.action_steps`"), "{message}");
    assert!(message.contains("15"), "{message}");
}

#[test]
fn fusion_needs_the_features_it_combines() {
    let message = error_of("[tactile]\nencoder = \"none\"\n");
    assert!(message.contains("`fusion.kind`"), "{message}");
    assert!(message.contains("F_pose"), "{message}");
    let message = error_of("[tactile]\nencoder = \"contact_only\"\n");
    assert!(message.contains("F_pose"), "{message}");
    parse("[tactile]\nencoder = \"contact_only\"\n[fusion]\nkind = \"concat_contact\"\n").unwrap();
    let message = error_of("[fusion]\nkind = \"none\"\n");
    assert!(message.contains("dual_branch"), "{message}");
    // DP3: points and state, no touch, no fusion.
    parse("[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n").unwrap();
}

#[test]
fn image_baseline_excludes_points_and_touch() {
    let message = error_of("[image]\nencoder = \"resnet18\"\n");
    assert!(message.contains("`image.encoder`"), "{message}");
    parse(
        "[point_cloud]\nencoder = \"none\"\n[tactile]\nencoder = \"none\"\n\
         [image]\nencoder = \"resnet18\"\n[state]\nencoder = \"identity\"\n\
         [fusion]\nkind = \"none\"\n",
    )
    .unwrap();
    let message = error_of(
        "[point_cloud]\nencoder = \"none\"\n[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n",
    );
    assert!(message.contains("vision input"), "{message}");
}

#[test]
fn feature_sizes_must_agree_for_fusion() {
    let message = error_of("[tactile]\nfeature_dim = 32\n");
    assert!(message.contains("`tactile.feature_dim`"), "{message}");
}

#[test]
fn bad_numbers_name_the_key_and_the_range() {
    for (text, key) in [
        ("[training]\nlr = -1.0\n", "training.lr"),
        ("[training]\nlr = nan\n", "training.lr"),
        ("[training]\nbetas = [0.9, 1.0]\n", "training.betas"),
        ("[training]\nval_fraction = 1.0\n", "training.val_fraction"),
        ("[training]\nbatch_size = 0\n", "training.batch_size"),
        ("[training]\ngrad_clip = 0.0\n", "training.grad_clip"),
        (
            "[training]\nema_max_decay = 1.5\n",
            "training.ema_max_decay",
        ),
        ("[sampling]\nsteps = 0\n", "sampling.steps"),
        ("[tactile]\nresnet_width = 0\n", "tactile.resnet_width"),
        (
            "[tactile]\nresnet_norm = \"group_norm\"\ngroup_channels = 5\n",
            "tactile.group_channels",
        ),
        (
            "[tactile]\nattention_heads = 3\n",
            "tactile.attention_heads",
        ),
        ("task = \"nowhere\"\n", "task"),
    ] {
        let message = error_of(text);
        assert!(message.contains(&format!("`{key}`")), "{text:?}: {message}");
    }
    let message = error_of("task = \"nowhere\"\n");
    assert!(message.contains("plug-insert"), "{message}");
}

#[test]
fn sampling_steps_beyond_the_training_steps_are_rejected() {
    let message = error_of("[generator]\nkind = \"ddim\"\n[sampling]\nsteps = 101\n");
    assert!(message.contains("`sampling.steps`"), "{message}");
    parse("[generator]\nkind = \"ddim\"\n[sampling]\nsteps = 100\n").unwrap();
}

#[test]
fn unet_rules_are_checked_before_any_work() {
    let message = error_of("[denoiser]\nkernel_size = 4\n");
    assert!(message.contains("`denoiser`"), "{message}");
    assert!(message.contains("odd"), "{message}");
    let message = error_of("[denoiser]\ndown_dims = [60, 128]\n");
    assert!(message.contains("n_groups"), "{message}");
    let message = error_of("[generator]\nkind = \"ddim\"\n[denoiser]\nnetworks = \"two\"\n");
    assert!(message.contains("`denoiser.networks`"), "{message}");
}

#[test]
fn config_round_trips_through_toml() {
    let c =
        parse("[denoiser]\ndown_dims = [64, 128, 256]\n[generator]\nkind = \"ddim\"\n").unwrap();
    let text = c.to_toml_string().unwrap();
    assert_eq!(parse(&text).unwrap(), c);
}

#[test]
fn fingerprint_follows_the_architecture_not_the_training() {
    let a = PolicyConfig::default();
    let mut b = a.clone();
    b.training.epochs = 7;
    b.seed = 99;
    b.sampling.steps = Some(2);
    b.horizon.action_steps = 15;
    b.horizon.temporal_ensemble = Some(0.01);
    assert_eq!(a.architecture_fingerprint(), b.architecture_fingerprint());
    let mut c = a.clone();
    c.horizon.prediction = 32;
    assert_ne!(a.architecture_fingerprint(), c.architecture_fingerprint());
    // Runs written before Ta left the fingerprint recorded it with Ta; loading accepts that.
    assert_ne!(
        a.legacy_architecture_fingerprint(),
        b.legacy_architecture_fingerprint()
    );
    assert_ne!(
        a.legacy_architecture_fingerprint(),
        a.architecture_fingerprint()
    );
    b.denoiser.down_dims = vec![64, 128, 256];
    assert_ne!(a.architecture_fingerprint(), b.architecture_fingerprint());
}

#[test]
fn fnv1a_matches_the_reference_values() {
    // Published FNV-1a 64-bit test vectors.
    assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
    assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
}

#[test]
fn every_file_in_configs_parses() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut found = 0;
    for path in crate::testing::config_files(&root) {
        PolicyConfig::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        found += 1;
    }
    assert!(
        found >= 16,
        "expected the 8 configs in cpu/ and paper/, found {found}"
    );
}

#[test]
fn temporal_ensemble_parses_and_rejects_negative_or_non_finite_decays() {
    let c = parse("[horizon]\ntemporal_ensemble = 0.01\n").unwrap();
    assert_eq!(c.horizon.temporal_ensemble, Some(0.01));
    assert_eq!(PolicyConfig::default().horizon.temporal_ensemble, None);
    for bad in ["-0.5", "nan", "inf"] {
        let message = error_of(&format!("[horizon]\ntemporal_ensemble = {bad}\n"));
        assert!(
            message.contains("`horizon.temporal_ensemble`"),
            "{bad}: {message}"
        );
    }
}

#[test]
fn a_point_count_the_simulator_cannot_render_is_refused_with_the_limit() {
    let e = PolicyConfig::from_toml_str("[point_cloud]\npoints = 1000000000000\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("point_cloud.points") && e.contains("100000"),
        "{e}"
    );
    assert!(PolicyConfig::from_toml_str("[point_cloud]\npoints = 100000\n").is_ok());
}
