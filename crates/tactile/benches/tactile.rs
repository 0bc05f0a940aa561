//! Batch-1 latency with two observation steps of the contact-aware branch (121 markers per
//! finger), the in-hand pose estimator (ResNet-18 at width 64, both fingers, 32 / 84 / 224 px)
//! and the SSIM contact gate at the simulated sensor's 84×84.
//! Run: `cargo bench -p poco-tactile`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use poco_tactile::{
    ContactBranch, FingerGate, PoseEstimator, PoseEstimatorConfig, TactileImage,
    TactileImageEncoderConfig,
};
use poco_tensor::{ParamStore, Rng, Tensor, no_grad};

fn contact_branch(c: &mut Criterion) {
    let store = ParamStore::new(0);
    let branch = ContactBranch::new(&store.root(), 64).expect("valid");
    let mut rng = Rng::new(1);
    let left = Tensor::rand_uniform(&[2, 121, 4], -1.0, 1.0, &mut rng).expect("shape");
    let right = Tensor::rand_uniform(&[2, 121, 4], -1.0, 1.0, &mut rng).expect("shape");
    c.bench_function("contact_branch_2x121", |b| {
        b.iter(|| no_grad(|| black_box(branch.forward(black_box(&left), &right).expect("runs"))))
    });
}

fn ssim_gate(c: &mut Criterion) {
    let mut rng = Rng::new(2);
    let mut reference = TactileImage::filled(84, 84, 0.5);
    rng.fill_uniform(&mut reference.data, 0.3, 0.7);
    let mut current = reference.clone();
    for v in &mut current.data {
        *v += 0.02 * rng.normal();
    }
    let gate = FingerGate::new(&reference, 0.9).expect("valid");
    c.bench_function("ssim_gate_84x84", |b| {
        b.iter(|| gate.test(black_box(&current)).expect("valid"))
    });
}

fn pose_estimator(c: &mut Criterion) {
    let mut group = c.benchmark_group("pose_estimator");
    group.sample_size(10);
    for size in [32usize, 84, 224] {
        let store = ParamStore::new(0);
        let config = PoseEstimatorConfig {
            image: TactileImageEncoderConfig {
                image_size: [size, size],
                ..TactileImageEncoderConfig::default()
            },
            ..PoseEstimatorConfig::default()
        };
        let estimator = PoseEstimator::new(&store.root(), config).expect("valid");
        let mut rng = Rng::new(3);
        let left = Tensor::rand_uniform(&[2, 3, size, size], 0.0, 1.0, &mut rng).expect("shape");
        let right = Tensor::rand_uniform(&[2, 3, size, size], 0.0, 1.0, &mut rng).expect("shape");
        group.bench_function(format!("2x{size}px"), |b| {
            b.iter(|| black_box(estimator.predict(black_box(&left), &right).expect("runs")))
        });
    }
    group.finish();
}

criterion_group!(benches, contact_branch, ssim_gate, pose_estimator);
criterion_main!(benches);
