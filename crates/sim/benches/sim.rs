//! Where a control step's time goes, at the default (CPU) configuration and the paper's
//! resolution: one whole control step (25 physics steps + all sensors) with the plug held,
//! the observation alone, and farthest point sampling of the cropped depth cloud (poco-sim's
//! layout against poco-pointcloud's loop, which return the same indices).
//!
//! ```sh
//! RAYON_NUM_THREADS=1 CARGO_TARGET_DIR=... cargo bench -p poco-sim --bench sim
//! ```

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use poco_sim::camera::{pinhole, render_depth};
use poco_sim::math::rotation_to_6d;
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};
use poco_types::Action;
use poco_types::{FpsStart, crop, farthest_point_indices};

/// An environment with the plug grasped and lifted (the expert run to its carry phase), and
/// the action that holds the TCP where it is.
fn holding(config: EnvConfig) -> (SimEnv, Action) {
    let config = EnvConfig {
        max_steps: Some(usize::MAX),
        ..config
    };
    let mut env = SimEnv::new("plug-insert", config).expect("env");
    let mut obs = env.reset(0).expect("reset");
    let plan = env.layout().expect("layout").plan.clone();
    let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
    while expert.phase_name() != "carry" {
        let action = expert.act(&obs);
        obs = env.step(&action).expect("step").0;
    }
    let tcp = env
        .gripper()
        .expect("gripper")
        .tcp_pose(env.scene().expect("scene"));
    let hold = Action {
        ee_position: [tcp.translation.x, tcp.translation.y, tcp.translation.z],
        ee_rotation_6d: rotation_to_6d(tcp.rotation),
        gripper: 1.0,
    };
    (env, hold)
}

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("sim");
    group.sample_size(20);
    for (name, config) in [
        ("default", EnvConfig::default()),
        ("paper", EnvConfig::paper()),
    ] {
        let (mut env, hold) = holding(config);
        group.bench_function(format!("control_step/{name}"), |b| {
            b.iter(|| black_box(env.step(&hold).expect("step")))
        });
        group.bench_function(format!("observe/{name}"), |b| {
            b.iter(|| black_box(env.observe().expect("observe")))
        });
    }
    group.finish();
}

fn bench_fps(c: &mut Criterion) {
    let mut group = c.benchmark_group("fps");
    group.sample_size(20);
    for size in [64usize, 128] {
        let config = EnvConfig {
            depth_camera: poco_sim::camera::CameraConfig::front(size, size),
            ..EnvConfig::default()
        };
        let mut env = SimEnv::new("plug-insert", config).expect("env");
        env.reset(0).expect("reset");
        let scene = env.scene().expect("scene");
        let cam = &env.config().depth_camera;
        let pose = cam.local_pose();
        let depth = render_depth(scene, cam, &pose, 4.0).expect("depth");
        let cloud = pinhole(cam, &pose)
            .expect("camera")
            .backproject(&depth)
            .expect("backproject");
        let inside = crop(&cloud, env.workspace()).expect("crop");
        eprintln!(
            "fps/{size}: {} of {} depth pixels lie in the crop box",
            inside.len(),
            size * size
        );
        let points = inside.points.clone();
        let n = 512.min(points.len());
        group.bench_function(format!("{size}x{size}/poco_sim"), |b| {
            b.iter(|| {
                black_box(
                    poco_types::farthest_point_indices(
                        &points,
                        n.min(points.len()),
                        poco_types::FpsStart::First,
                    )
                    .unwrap(),
                )
            })
        });
        group.bench_function(format!("{size}x{size}/poco_pointcloud"), |b| {
            b.iter(|| black_box(farthest_point_indices(&points, n, FpsStart::First)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_step, bench_fps);
criterion_main!(benches);
