//! U-Net forward latency (batch 1) and throughput (batch 64) of the packed inference path, for
//! down_dims [128, 256, 512] and [512, 1024, 2048] (kernel 5, step embedding 128, condition 256,
//! Da = 10, H = 16 — the same configuration `bench/torch_unet.py time` builds in PyTorch).
//!
//! ```sh
//! CARGO_TARGET_DIR=/work/targets/diffusion cargo bench -p poco-diffusion --bench unet
//! CARGO_TARGET_DIR=/work/targets/diffusion cargo bench -p poco-diffusion --bench unet -- small
//! RAYON_NUM_THREADS=1 cargo bench -p poco-diffusion --bench unet -- batch1
//! ```

use std::collections::BTreeMap;
use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use poco_diffusion::unet::{NamedWeights, PackedUnet, UnetConfig};

/// Weights uniform in ±1/√fan_in (PyTorch's default scale), GroupNorm affine 1/0, from a fixed
/// integer hash so every run benchmarks the same numbers.
fn random_weights(config: &UnetConfig) -> NamedWeights {
    let mut map = BTreeMap::new();
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    for spec in config.parameter_specs() {
        let n: usize = spec.shape.iter().product();
        let is_norm = spec.name.contains(".block.1.");
        let values: Vec<f32> = if is_norm {
            vec![
                if spec.name.ends_with("weight") {
                    1.0
                } else {
                    0.0
                };
                n
            ]
        } else {
            let fan_in = if spec.shape.len() > 1 {
                spec.shape[1..].iter().product::<usize>()
            } else {
                spec.shape[0]
            };
            let bound = 1.0 / (fan_in as f32).sqrt();
            (0..n)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    ((state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * bound
                })
                .collect()
        };
        map.insert(spec.name, (spec.shape, values));
    }
    NamedWeights(map)
}

fn bench_unet(c: &mut Criterion) {
    let horizon = 16;
    for (label, dims) in [
        ("small", vec![128, 256, 512]),
        ("large", vec![512, 1024, 2048]),
    ] {
        let config = UnetConfig {
            action_dim: 10,
            global_cond_dim: 256,
            down_dims: dims,
            ..UnetConfig::default()
        };
        let mut group = c.benchmark_group(format!("unet_forward_{label}"));
        group.sample_size(10);
        group.warm_up_time(Duration::from_secs(2));
        group.measurement_time(Duration::from_secs(if label == "large" { 20 } else { 8 }));
        let mut unet = None;
        for batch in [1usize, 64] {
            group.bench_function(format!("batch{batch}"), |b| {
                let unet = unet.get_or_insert_with(|| {
                    PackedUnet::new(&config, &random_weights(&config)).expect("valid weights")
                });
                let sample: Vec<f32> = (0..batch * horizon * 10)
                    .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
                    .collect();
                let times = vec![50.0f32; batch];
                let cond: Vec<f32> = (0..batch * 256)
                    .map(|i| ((i * 13 % 29) as f32 / 14.0) - 1.0)
                    .collect();
                b.iter(|| {
                    black_box(
                        unet.forward(black_box(&sample), batch, horizon, &times, &cond)
                            .expect("forward"),
                    )
                })
            });
        }
        group.finish();
    }
}

criterion_group!(benches, bench_unet);
criterion_main!(benches);
