//! The synthetic U-Net weights and inputs the `unet` bench and the `unet_latency` example time
//! the packed forward pass with (included by both with `#[path]`).

use std::collections::BTreeMap;

use poco_diffusion::unet::{NamedWeights, UnetConfig};

/// The H the timings use.
pub const HORIZON: usize = 16;

/// Weights from a fixed xorshift integer hash, so every run times the same numbers: GroupNorm
/// affine 1/0, everything else uniform in ±1/√fan_in (PyTorch's default scale) with `fan_in`
/// computed from a parameter's shape.
pub fn synthetic_weights(config: &UnetConfig, fan_in: impl Fn(&[usize]) -> usize) -> NamedWeights {
    let mut map = BTreeMap::new();
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    for spec in config.parameter_specs() {
        let n: usize = spec.shape.iter().product();
        let values: Vec<f32> = if spec.name.contains(".block.1.") {
            vec![
                if spec.name.ends_with("weight") {
                    1.0
                } else {
                    0.0
                };
                n
            ]
        } else {
            let bound = 1.0 / (fan_in(&spec.shape) as f32).sqrt();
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

/// The configuration `bench/torch_unet.py time` builds: Da = 10, condition 256, the given
/// `down_dims`, the rest default (kernel 5, step embedding 128).
pub fn timing_config(down_dims: Vec<usize>) -> UnetConfig {
    UnetConfig {
        action_dim: 10,
        global_cond_dim: 256,
        down_dims,
        ..UnetConfig::default()
    }
}

/// The inputs of one timed call for `batch` chunks of [`HORIZON`] steps: the state
/// `[batch, H, 10]`, the times (all 50) and the condition `[batch, 256]`.
pub fn timing_inputs(batch: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let sample: Vec<f32> = (0..batch * HORIZON * 10)
        .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
        .collect();
    let times = vec![50.0f32; batch];
    let cond: Vec<f32> = (0..batch * 256)
        .map(|i| ((i * 13 % 29) as f32 / 14.0) - 1.0)
        .collect();
    (sample, times, cond)
}
