//! Batch-1 latency of DP3's encoders with two observation steps (`[2, 512, C]`), and farthest
//! point sampling of a camera-sized cloud. Run: `cargo bench -p poco-pointcloud`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use poco_pointcloud::{
    FpsStart, PointCloudEncoder, PointNetConfig, PointNetEncoder, farthest_point_indices,
};
use poco_tensor::{ParamStore, Rng, Tensor, no_grad};

fn encoders(c: &mut Criterion) {
    for (name, config) in [
        ("dp3_xyz_2x512", PointNetConfig::default()),
        ("dp3_xyzrgb_2x512", PointNetConfig::xyzrgb()),
    ] {
        let store = ParamStore::new(0);
        let channels = config.in_channels;
        let enc = PointNetEncoder::new(&store.root(), config).expect("valid config");
        let x = Tensor::randn(&[2, 512, channels], &mut Rng::new(1)).expect("shape");
        c.bench_function(name, |b| {
            b.iter(|| no_grad(|| black_box(enc.encode(black_box(&x)).expect("encodes"))))
        });
    }
}

fn fps(c: &mut Criterion) {
    let mut rng = Rng::new(2);
    let points: Vec<[f32; 3]> = (0..8192)
        .map(|_| {
            [
                rng.uniform_range(-0.5, 0.5),
                rng.uniform_range(-0.5, 0.5),
                rng.uniform_range(0.0, 0.3),
            ]
        })
        .collect();
    c.bench_function("fps_8192_to_512", |b| {
        b.iter(|| farthest_point_indices(black_box(&points), 512, FpsStart::First).expect("fits"))
    });
}

criterion_group!(benches, encoders, fps);
criterion_main!(benches);
