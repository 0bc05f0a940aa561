//! poco-tensor benchmarks: GEMM, ResNet-18 convolutions at 84×84 / batch 32, U-Net conv1d
//! shapes, batch-1 Linear latency. The same shapes in PyTorch: `bench/torch_tensor.py`.
//!
//! Run: `cargo bench -p poco-tensor` (all), or a group: `cargo bench -p poco-tensor -- gemm`.
//! Throughput is reported in "elements/s" = FLOP/s (2 per multiply-add).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use poco_tensor::nn::{Mode, ResNet18, ResNetConfig};
use poco_tensor::{ParamStore, Rng, Tensor, no_grad};
use std::time::Duration;

fn randn(shape: &[usize], seed: u64, scale: f32) -> Tensor {
    Tensor::randn(shape, &mut Rng::new(seed))
        .unwrap()
        .mul_scalar(scale)
        .unwrap()
}

fn gemm(c: &mut Criterion) {
    let mut g = c.benchmark_group("gemm");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for n in [256usize, 512, 1024, 2048] {
        let a = randn(&[n, n], 1, 1.0);
        let b = randn(&[n, n], 2, 1.0);
        g.throughput(Throughput::Elements((2 * n * n * n) as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |bch, _| {
            bch.iter(|| a.matmul(&b).unwrap())
        });
    }
    g.finish();
}

/// ResNet-18 convolutions for 84×84 inputs: (name, cin, cout, k, stride, pad, in_hw).
const RESNET_CONVS: [(&str, usize, usize, usize, usize, usize, usize); 9] = [
    ("conv1_3-64_k7s2_84", 3, 64, 7, 2, 3, 84),
    ("layer1_64-64_k3s1_21", 64, 64, 3, 1, 1, 21),
    ("layer2.0_64-128_k3s2_21", 64, 128, 3, 2, 1, 21),
    ("layer2_128-128_k3s1_11", 128, 128, 3, 1, 1, 11),
    ("layer2.ds_64-128_k1s2_21", 64, 128, 1, 2, 0, 21),
    ("layer3.0_128-256_k3s2_11", 128, 256, 3, 2, 1, 11),
    ("layer3_256-256_k3s1_6", 256, 256, 3, 1, 1, 6),
    ("layer4.0_256-512_k3s2_6", 256, 512, 3, 2, 1, 6),
    ("layer4_512-512_k3s1_3", 512, 512, 3, 1, 1, 3),
];

fn conv2d(c: &mut Criterion) {
    let batch = 32;
    let mut g = c.benchmark_group("conv2d_resnet18_84_b32");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for (name, cin, cout, k, s, p, hw) in RESNET_CONVS {
        let x = randn(&[batch, cin, hw, hw], 1, 1.0);
        let w = randn(&[cout, cin, k, k], 2, 0.05);
        let ho = (hw + 2 * p - k) / s + 1;
        let flops = 2 * batch * cout * ho * ho * cin * k * k;
        g.throughput(Throughput::Elements(flops as u64));
        g.bench_function(format!("fwd/{name}"), |b| {
            b.iter(|| x.conv2d(&w, None, s, p).unwrap())
        });
        // Weight gradient always; input gradient except for the stem (its input is data).
        let stem = name.starts_with("conv1");
        let xg = if stem { x.clone() } else { x.with_grad() };
        let wg = w.with_grad();
        let gy = randn(&[batch, cout, ho, ho], 3, 1.0);
        g.throughput(Throughput::Elements(
            (if stem { 2 } else { 3 } * flops) as u64,
        ));
        g.bench_function(format!("fwd+bwd/{name}"), |b| {
            b.iter(|| {
                xg.conv2d(&wg, None, s, p)
                    .unwrap()
                    .backward_with(&gy)
                    .unwrap()
            })
        });
    }
    g.finish();
}

fn resnet_trunk(c: &mut Criterion) {
    let mut g = c.benchmark_group("resnet18_trunk_84_b32");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(4));
    let store = ParamStore::new(0);
    let net = ResNet18::new(&store.root(), ResNetConfig::default()).unwrap();
    let x = randn(&[32, 3, 84, 84], 1, 1.0);
    g.bench_function("fwd_eval", |b| {
        b.iter(|| no_grad(|| net.features(&x, Mode::Eval)).unwrap())
    });
    g.bench_function("fwd+bwd_train", |b| {
        b.iter(|| {
            net.features(&x, Mode::Train)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap()
        })
    });
    g.finish();
}

/// Distinct conv1d shapes of the U-Net (cin, cout, length), kernel 5, padding 2.
const UNET_CONV1D: [(usize, usize, usize); 4] = [
    (256, 256, 16),
    (512, 512, 8),
    (1024, 1024, 4),
    (512, 1024, 8),
];

fn conv1d(c: &mut Criterion) {
    let mut g = c.benchmark_group("conv1d_unet_k5");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for (cin, cout, l) in UNET_CONV1D {
        let w = randn(&[cout, cin, 5], 1, 0.02);
        let bias = randn(&[cout], 2, 1.0);
        for batch in [1usize, 64] {
            let x = randn(&[batch, cin, l], 3, 1.0);
            g.throughput(Throughput::Elements(
                (2 * batch * cout * l * cin * 5) as u64,
            ));
            g.bench_function(format!("fwd/b{batch}_{cin}-{cout}_L{l}"), |b| {
                b.iter(|| x.conv1d(&w, Some(&bias), 1, 2).unwrap())
            });
        }
        let x = randn(&[64, cin, l], 3, 1.0).with_grad();
        let (wg, bg) = (w.with_grad(), bias.with_grad());
        let gy = randn(&[64, cout, l], 4, 1.0);
        g.throughput(Throughput::Elements(
            (3 * 2 * 64 * cout * l * cin * 5) as u64,
        ));
        g.bench_function(format!("fwd+bwd/b64_{cin}-{cout}_L{l}"), |b| {
            b.iter(|| {
                x.conv1d(&wg, Some(&bg), 1, 2)
                    .unwrap()
                    .backward_with(&gy)
                    .unwrap()
            })
        });
    }
    g.finish();
}

const LINEARS: [(usize, usize); 4] = [(256, 256), (512, 512), (1024, 1024), (2048, 512)];

fn linear(c: &mut Criterion) {
    let mut g = c.benchmark_group("linear_b1");
    g.sample_size(50)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    for (fin, fout) in LINEARS {
        let w = randn(&[fout, fin], 1, 0.05);
        let b = randn(&[fout], 2, 1.0);
        let x = randn(&[1, fin], 3, 1.0);
        g.throughput(Throughput::Elements((2 * fin * fout) as u64));
        g.bench_function(format!("{fin}-{fout}"), |bch| {
            bch.iter(|| x.linear(&w, Some(&b)).unwrap())
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default();
    targets = gemm, conv2d, resnet_trunk, conv1d, linear
}
criterion_main!(benches);
