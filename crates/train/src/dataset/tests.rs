use super::*;
use crate::testing::{TempDir, sane_episode};
use poco_data::{EpisodeWriter, STATE_DIM};

/// DP3-shaped config reading 8-point clouds and the state only.
fn points_only_config(val_fraction: f64) -> PolicyConfig {
    let mut c = PolicyConfig::from_toml_str(
        "[point_cloud]\npoints = 8\n[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n\
         [denoiser]\ndown_dims = [16, 32, 64]\n",
    )
    .unwrap();
    c.training.val_fraction = val_fraction;
    c
}

fn write(dir: &TempDir, lengths: &[usize]) -> std::path::PathBuf {
    let path = dir.path().join("demo.mcap");
    let mut writer = EpisodeWriter::create(&path).unwrap();
    for (i, &len) in lengths.iter().enumerate() {
        writer
            .write_episode(&sane_episode(i as u64, len, 8))
            .unwrap();
    }
    writer.finish().unwrap();
    path
}

#[test]
fn windows_repeat_the_edge_steps_hand_worked() {
    let dir = TempDir::new("dataset-windows");
    let path = write(&dir, &[12, 20]);
    let ds = Dataset::load(&path, &points_only_config(0.0), None, &mut |_, _| {}).unwrap();
    // Episode of 12: starts −1 … 12 − 16 + 7 = 3 (5 windows); of 20: −1 … 11 (13).
    assert_eq!(ds.train_windows().len(), 18);
    assert!(ds.val_windows().is_empty());
    let first = ds.train_windows()[0];
    assert_eq!(
        first,
        Window {
            episode: 0,
            start: -1
        }
    );
    let batch = ds.batch(&[first], ds.normalizer()).unwrap();
    assert_eq!(batch.actions.dims(), &[1, 16, ACTION_DIM]);
    let mut actions = batch.actions.to_vec();
    ds.normalizer().action.unnormalize_in_place(&mut actions);
    // `sane_episode` puts the step index in action[0].
    let steps: Vec<f32> = actions.chunks(ACTION_DIM).map(|a| a[0].round()).collect();
    let expected: Vec<f32> = [0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 11, 11, 11]
        .iter()
        .map(|&s| s as f32)
        .collect();
    assert_eq!(steps, expected);
    // The two observations are steps 0 and 0 (state[0] holds the step index too).
    assert_eq!(batch.obs.steps, 2);
    let mut state = batch.obs.state.to_vec();
    ds.normalizer().state.unnormalize_in_place(&mut state);
    assert_eq!(state[0].round(), 0.0);
    assert_eq!(state[STATE_DIM].round(), 0.0);
    // Window starting at 3 in episode 0: observations 3, 4.
    let last = ds.train_windows()[4];
    let batch = ds.batch(&[last], ds.normalizer()).unwrap();
    let mut state = batch.obs.state.to_vec();
    ds.normalizer().state.unnormalize_in_place(&mut state);
    assert_eq!((state[0].round(), state[STATE_DIM].round()), (3.0, 4.0));
    let points = batch.obs.points.expect("points");
    assert_eq!(points.dims(), &[2, 8, 3]);
}

#[test]
fn normaliser_is_fitted_on_the_training_episodes_only() {
    let dir = TempDir::new("dataset-normaliser");
    let path = write(&dir, &[10, 30]);
    let ds = Dataset::load(&path, &points_only_config(0.5), None, &mut |_, _| {}).unwrap();
    assert_eq!(ds.train_episodes().len(), 1);
    assert_eq!(ds.val_episodes().len(), 1);
    let train = ds.train_episodes()[0];
    let len = ds.episodes()[train].len;
    // action[0] runs 0 … len − 1 in every episode.
    assert_eq!(ds.normalizer().action.min[0], 0.0);
    assert_eq!(ds.normalizer().action.max[0], (len - 1) as f32);
    // Normalised training actions lie in [−1, 1], up to the rounding of `scale · x + offset`
    // in f32 (a few ulps of 1).
    let batch = ds.batch(ds.train_windows(), ds.normalizer()).unwrap();
    let worst = batch
        .actions
        .to_vec()
        .iter()
        .fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(
        worst <= 1.0 + 4.0 * f32::EPSILON,
        "largest |normalised action| {worst}"
    );
    assert!(
        worst >= 1.0 - 4.0 * f32::EPSILON,
        "the extremes map to ±1: {worst}"
    );
}

#[test]
fn only_the_streams_the_config_reads_are_kept() {
    let dir = TempDir::new("dataset-memory");
    let path = write(&dir, &[10, 10]);
    let ds = Dataset::load(&path, &points_only_config(0.0), None, &mut |_, _| {}).unwrap();
    assert_eq!(ds.observations(), 20);
    // Per observation: 8 × 3 points, 10 state, 10 action values, all f32.
    assert_eq!(ds.memory_bytes(), 20 * 4 * (24 + 10 + 10));
}

#[test]
fn sizes_that_disagree_with_the_config_name_the_fix() {
    let dir = TempDir::new("dataset-sizes");
    let path = write(&dir, &[10]);
    let mut config = points_only_config(0.0);
    config.point_cloud.points = 16;
    let e = Dataset::load(&path, &config, None, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("--points 16"), "{e}");
    assert!(e.contains("demo.mcap"), "{e}");
}

#[test]
fn dual_branch_without_a_pose_estimator_is_refused() {
    let dir = TempDir::new("dataset-pose");
    let path = write(&dir, &[10]);
    let config = PolicyConfig::default();
    let e = Dataset::load(&path, &config, None, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("--pose"), "{e}");
}

#[test]
fn episodes_too_short_for_any_window_are_reported() {
    let dir = TempDir::new("dataset-short");
    let path = write(&dir, &[5, 6]);
    let e = Dataset::load(&path, &points_only_config(0.0), None, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("no training window"), "{e}");
}

#[test]
fn relative_chunks_are_against_the_newest_observation_and_normalised_per_index() {
    let dir = TempDir::new("dataset-relative");
    // `sane_episode`'s state rotation columns are parallel at step 0, which relative actions
    // refuse (the TCP rotation must be a rotation): give every step a proper one.
    let episode = |seed: u64, len: usize| {
        let mut e = sane_episode(seed, len, 8);
        for (t, step) in e.steps.iter_mut().enumerate() {
            let q = poco_sim::math::Quat::from_rotation_z(0.1 * t as f32 + seed as f32)
                * poco_sim::math::Quat::from_rotation_x(3.0);
            step.observation.state.ee_rotation_6d = poco_sim::math::rotation_to_6d(q);
        }
        e
    };
    let path = dir.path().join("demo.mcap");
    let mut writer = EpisodeWriter::create(&path).unwrap();
    for (seed, len) in [(1, 12), (2, 20)] {
        writer.write_episode(&episode(seed, len)).unwrap();
    }
    writer.finish().unwrap();
    let absolute = points_only_config(0.0);
    let mut config = absolute.clone();
    config.action.representation = crate::config::ActionRepresentation::Relative;
    let abs = Dataset::load(&path, &absolute, None, &mut |_, _| {}).unwrap();
    let rel = Dataset::load(&path, &config, None, &mut |_, _| {}).unwrap();
    assert!(rel.relative_actions() && !abs.relative_actions());
    // One min–max map per chunk index and dimension.
    assert_eq!(rel.normalizer().action.dim(), 16 * ACTION_DIM);
    assert_eq!(abs.normalizer().action.dim(), ACTION_DIM);
    let w = rel.train_windows()[6]; // episode 1, start 0: newest observation is step 1
    assert_eq!((w.episode, w.start), (1, 0));
    let mut want = abs.chunk(&w).unwrap();
    let state = episode(2, 20).steps[1].observation.state.to_vector();
    relative::to_relative(&mut want, &state).unwrap();
    let got = rel.chunk(&w).unwrap();
    assert_eq!(got, want);
    // The batch holds the same chunk, normalised into [−1, 1] by the per-index map.
    let batch = rel.batch(&[w], rel.normalizer()).unwrap();
    let mut actions = batch.actions.to_vec();
    assert!(
        actions
            .iter()
            .all(|v| (-1.0 - 1e-5..=1.0 + 1e-5).contains(v))
    );
    rel.normalizer().action.unnormalize_in_place(&mut actions);
    for (a, b) in actions.iter().zip(&want) {
        assert!((a - b).abs() < 1e-5);
    }
}

#[test]
fn rotation_floor_limits_the_scale_of_near_constant_rotation_entries_hand_worked() {
    // Two rows of actions and states: position x spans [0.4, 0.6] (range 0.2), the first 6-D
    // rotation entry wobbles over [−0.002, 0.002], the third spans [−0.17, 0.17], the rest
    // stay put; the gripper spans [0, 1].
    let row = |x: f32, wobble: f32, tilt: f32, g: f32| -> Vec<f32> {
        vec![x, 0.0, 0.1, wobble, 1.0, tilt, 0.0, 1.0, 0.0, g]
    };
    let rows = [row(0.4, -0.002, -0.17, 0.0), row(0.6, 0.002, 0.17, 1.0)].concat();
    let columns = Columns {
        state: rows.clone(),
        actions: rows,
        ..Columns::default()
    };
    let episodes = [EpisodeInfo {
        first: 0,
        len: 2,
        seed: 0,
        success: true,
    }];
    let config = points_only_config(0.0);
    let sensor = poco_tactile::SensorSpec {
        gel_width_mm: 20.0,
        gel_height_mm: 20.0,
        image_width: 32,
        image_height: 32,
        marker_rows: 7,
        marker_cols: 9,
    };
    let mut spec = InputSpec::new(&config, &sensor);
    spec.points = None;
    // Plain limits (floor 0): the wobble is scaled by 2 / 0.004 = 500.
    let plain = fit_normalizer(&spec, &columns, &episodes, &[0], 0.0).unwrap();
    // Floor 0.1: the wobble's range is widened to 0.1 around 0 (scale 20, offset 0); the tilt
    // (range 0.34 > 0.1) keeps its limits (scale 2 / 0.34); position and gripper are untouched.
    let floored = fit_normalizer(&spec, &columns, &episodes, &[0], 0.1).unwrap();
    for (plain, floored) in [
        (&plain.action, &floored.action),
        (&plain.state, &floored.state),
    ] {
        assert!((plain.scale[3] - 500.0).abs() < 1e-2, "{:?}", plain.scale);
        assert!(
            (floored.scale[3] - 20.0).abs() < 1e-4,
            "{:?}",
            floored.scale
        );
        assert!(floored.offset[3].abs() < 1e-6, "{:?}", floored.offset);
        assert!((floored.scale[5] - 2.0 / 0.34).abs() < 1e-3);
        assert_eq!(floored.scale[5], plain.scale[5]);
        assert!((floored.scale[0] - 10.0).abs() < 1e-4);
        assert_eq!(
            (floored.scale[0], floored.scale[9]),
            (plain.scale[0], plain.scale[9])
        );
        // Constant entries are centred either way, at scale 1 without the floor (below
        // RANGE_EPS) and at 20 with it.
        assert_eq!(plain.scale[4], 1.0);
        assert!((floored.scale[4] - 20.0).abs() < 1e-4);
        // The data's own limits are reported.
        assert_eq!(floored.min[3], -0.002);
    }
    assert_eq!(rotation_floor(0.1)[2..10].len(), 8);
    assert_eq!(
        rotation_floor(0.1),
        [0.0, 0.0, 0.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.0]
    );
}

#[test]
fn rotation_floor_of_the_config_reaches_the_dataset_and_bad_values_are_refused() {
    let dir = TempDir::new("dataset-rotation-floor");
    let path = write(&dir, &[12, 20]);
    let mut config = points_only_config(0.0);
    let plain = Dataset::load(&path, &config, None, &mut |_, _| {}).unwrap();
    // `sane_episode`'s entries are sines and cosines (range ≤ 2): a floor of 3 widens every
    // rotation entry to scale 2 / 3 and leaves positions and the gripper alone.
    config.training.rotation_min_range = 3.0;
    let ds = Dataset::load(&path, &config, None, &mut |_, _| {}).unwrap();
    for (n, p) in [
        (&ds.normalizer().action, &plain.normalizer().action),
        (&ds.normalizer().state, &plain.normalizer().state),
    ] {
        for j in 0..ACTION_DIM {
            if (3..9).contains(&j) {
                assert!((n.scale[j] - 2.0 / 3.0).abs() < 1e-6, "{j}: {:?}", n.scale);
            } else {
                assert_eq!((n.scale[j], n.offset[j]), (p.scale[j], p.offset[j]));
            }
        }
    }
    for bad in [-0.1, f32::NAN, f32::INFINITY] {
        config.training.rotation_min_range = bad;
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("training.rotation_min_range"), "{err}");
    }
}

#[test]
fn absurd_finite_values_are_refused_by_episode_step_and_field() {
    let dir = TempDir::new("dataset-absurd");
    let config = points_only_config(0.0);
    type Corruption = fn(&mut poco_data::Step);
    let cases: [(&str, Corruption); 4] = [
        (
            "action value 0 (position) is 300000000000000000000000000000000000000",
            |s| s.action.ee_position[0] = 3e38,
        ),
        ("robot state value 5 (6-D rotation) is 2", |s| {
            s.observation.state.ee_rotation_6d[2] = 2.0
        }),
        ("action value 9 (gripper) is 7", |s| s.action.gripper = 7.0),
        ("point value 4 is 1000", |s| {
            s.observation.point_cloud.points[1][1] = 1000.0
        }),
    ];
    for (i, (expected, corrupt)) in cases.into_iter().enumerate() {
        let path = dir.path().join(format!("bad-{i}.mcap"));
        let mut writer = EpisodeWriter::create(&path).unwrap();
        writer.write_episode(&sane_episode(0, 12, 8)).unwrap();
        let mut e = sane_episode(1, 12, 8);
        corrupt(&mut e.steps[5]);
        writer.write_episode(&e).unwrap();
        writer.finish().unwrap();
        let err = Dataset::load(&path, &config, None, &mut |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("episode 1 step 5") && err.contains(expected) && err.contains("bad-"),
            "{err}"
        );
    }
    assert_eq!(
        out_of_bounds(&[0.5, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0]),
        None
    );
}
