//! U-Net forward latency (batch 1) and throughput (batch 64) of the packed inference path, for
//! down_dims [128, 256, 512] and [512, 1024, 2048] (kernel 5, step embedding 128, condition 256,
//! Da = 10, H = 16 — the same configuration `bench/torch_unet.py time` builds in PyTorch).
//!
//! ```sh
//! CARGO_TARGET_DIR=/work/targets/diffusion cargo bench -p poco-diffusion --bench unet
//! CARGO_TARGET_DIR=/work/targets/diffusion cargo bench -p poco-diffusion --bench unet -- small
//! RAYON_NUM_THREADS=1 cargo bench -p poco-diffusion --bench unet -- batch1
//! ```

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use poco_diffusion::unet::PackedUnet;

#[path = "support/unet_inputs.rs"]
mod unet_inputs;

use unet_inputs::{HORIZON, synthetic_weights, timing_config, timing_inputs};

/// PyTorch's fan-in: the product of all but the first dimension (the length of a 1-D one).
fn fan_in(shape: &[usize]) -> usize {
    if shape.len() > 1 {
        shape[1..].iter().product::<usize>()
    } else {
        shape[0]
    }
}

fn bench_unet(c: &mut Criterion) {
    for (label, dims) in [
        ("small", vec![128, 256, 512]),
        ("large", vec![512, 1024, 2048]),
    ] {
        let config = timing_config(dims);
        let mut group = c.benchmark_group(format!("unet_forward_{label}"));
        group.sample_size(10);
        group.warm_up_time(Duration::from_secs(2));
        group.measurement_time(Duration::from_secs(if label == "large" { 20 } else { 8 }));
        let mut unet = None;
        for batch in [1usize, 64] {
            group.bench_function(format!("batch{batch}"), |b| {
                let unet = unet.get_or_insert_with(|| {
                    PackedUnet::new(&config, &synthetic_weights(&config, fan_in))
                        .expect("valid weights")
                });
                let (sample, times, cond) = timing_inputs(batch);
                b.iter(|| {
                    black_box(
                        unet.forward(black_box(&sample), batch, HORIZON, &times, &cond)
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
