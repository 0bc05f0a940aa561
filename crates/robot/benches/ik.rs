//! Kinematics and IK timings.
//!
//! Run: `CARGO_TARGET_DIR=target cargo bench -p poco-robot --bench ik`
//! (add `-- --quick` for a shorter run). Before the criterion groups it prints the distribution
//! report of docs/benchmarks.md: per-solve time (median, p95, max) and iterations over the
//! 1000-pose IK round-trip set of the tests, with the active-set shortcut (default) and with clarabel solving every step.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group};
use poco_robot::nalgebra::Isometry3;
use poco_robot::{IkSolver, QpIk, QpIkSettings, RateLimitedIk, Robot, UR5_HOME};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

/// Times every solve of the round-trip set individually (best of `repeats` per target).
fn distribution_report() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").expect("tool0");
    let targets = common::round_trip_targets(&robot, tool, 1000, 7);
    let repeats = 3;
    for (label, shortcut) in [
        ("QpIk default (shortcut on)", true),
        ("QpIk clarabel every step", false),
    ] {
        let ik = QpIk::new(QpIkSettings {
            active_set_shortcut: shortcut,
            ..QpIkSettings::default()
        })
        .expect("settings");
        let mut times_us = Vec::new();
        let mut iterations = Vec::new();
        let mut qp_solves = 0usize;
        let mut active_set_solves = 0usize;
        let mut attempts = 0usize;
        let mut solved = 0usize;
        for (_, target) in &targets {
            let mut best = f64::INFINITY;
            let mut last = None;
            for _ in 0..repeats {
                let start = Instant::now();
                let out = ik.solve_with_stats(&robot, tool, black_box(target), &UR5_HOME);
                best = best.min(start.elapsed().as_secs_f64() * 1e6);
                last = Some(out);
            }
            let (result, stats) = last.expect("ran");
            times_us.push(best);
            iterations.push(stats.iterations as f64);
            qp_solves += stats.qp_solves;
            active_set_solves += stats.active_set_solves;
            attempts += stats.attempts;
            solved += usize::from(result.is_ok());
        }
        times_us.sort_by(f64::total_cmp);
        iterations.sort_by(f64::total_cmp);
        let total_iterations: f64 = iterations.iter().sum();
        println!(
            "{label}: solved {solved}/1000; time per solve median {:.1} µs, p95 {:.1} µs, max {:.1} µs; \
             iterations median {}, p95 {}, max {}; attempts {attempts}; \
             steps with an active bound: {:.1} % by the active-set method, {:.1} % by clarabel",
            percentile(&times_us, 0.5),
            percentile(&times_us, 0.95),
            times_us[times_us.len() - 1],
            percentile(&iterations, 0.5),
            percentile(&iterations, 0.95),
            iterations[iterations.len() - 1],
            100.0 * active_set_solves as f64 / total_iterations,
            100.0 * qp_solves as f64 / total_iterations,
        );
    }
}

fn kinematics(c: &mut Criterion) {
    let robot = Robot::ur5_with_gripper();
    let tcp = robot.link_id("tcp").expect("tcp");
    let mut q = robot.zero_configuration();
    q[..6].copy_from_slice(&[0.3, -1.1, 1.2, -0.4, 0.7, -0.2]);
    c.bench_function("fk_all_links_ur5_gripper", |b| {
        b.iter(|| robot.forward_kinematics(black_box(&q)))
    });
    c.bench_function("link_pose_tcp", |b| {
        b.iter(|| robot.link_pose(black_box(&q), tcp))
    });
    c.bench_function("jacobian_tcp", |b| {
        b.iter(|| robot.jacobian(black_box(&q), tcp))
    });
}

fn ik(c: &mut Criterion) {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").expect("tool0");
    let targets: Vec<Isometry3<f64>> = common::round_trip_targets(&robot, tool, 100, 7)
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    let ik = QpIk::default();
    c.bench_function("qp_ik_round_trip_100_targets", |b| {
        b.iter(|| {
            for t in &targets {
                let _ = black_box(ik.solve(&robot, tool, t, &UR5_HOME));
            }
        })
    });
    // A nearby target (5 cm, 0.1 rad away from home): the common case in teleoperation.
    let near = robot
        .link_pose(&[0.05, -1.5, 1.5, -1.6, -1.5, 0.05], tool)
        .expect("pose");
    c.bench_function("qp_ik_nearby_target", |b| {
        b.iter(|| ik.solve(&robot, tool, black_box(&near), &UR5_HOME))
    });
}

fn rate_limited(c: &mut Criterion) {
    let robot = Robot::ur5_with_gripper();
    let tcp = robot.link_id("tcp").expect("tcp");
    let tracker = RateLimitedIk::default();
    let mut q = robot.zero_configuration();
    q[..6].copy_from_slice(&UR5_HOME);
    let mut near_q = q.clone();
    near_q[0] += 0.002;
    near_q[2] -= 0.002;
    let near = robot.link_pose(&near_q, tcp).expect("pose");
    let mut far_q = q.clone();
    far_q[..6].copy_from_slice(&[0.6, -1.2, 1.3, -1.7, -1.3, 0.8]);
    let far = robot.link_pose(&far_q, tcp).expect("pose");
    // 100 Hz ticks: a small correction (no limit active) and a far target (velocity-limited,
    // so clarabel solves the step).
    c.bench_function("rate_limited_step_tracking", |b| {
        b.iter(|| tracker.step(&robot, tcp, black_box(&near), &q, 0.01))
    });
    c.bench_function("rate_limited_step_saturated", |b| {
        b.iter(|| tracker.step(&robot, tcp, black_box(&far), &q, 0.01))
    });
}

criterion_group!(benches, kinematics, ik, rate_limited);

fn main() {
    distribution_report();
    benches();
    Criterion::default().configure_from_args().final_summary();
}
