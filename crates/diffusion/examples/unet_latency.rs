//! U-Net forward time of the packed inference path, as wall time (median and minimum over the
//! repeats) and as CPU time per call (all threads; robust to a busy machine descheduling the
//! process, unlike wall time). The same configuration as `bench/torch_unet.py time`.
//!
//! ```sh
//! cargo run -p poco-diffusion --release --example unet_latency -- \
//!     --down-dims 128,256,512 --batch 1 --repeat 40 --threads 2 [--weights bf16]
//! ```
//!
//! `--weights bf16` times [`PackedUnet::with_bf16_weights`] and also prints the largest
//! difference of its output from the f32 weights' on the same inputs.

use std::time::Instant;

use poco_diffusion::unet::PackedUnet;

#[path = "../benches/support/unet_inputs.rs"]
mod unet_inputs;

use unet_inputs::{HORIZON, synthetic_weights, timing_config, timing_inputs};

fn arg(name: &str, default: &str) -> String {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
        .unwrap_or_else(|| default.to_string())
}

/// CPU seconds used by this process so far (user + system, all threads), from /proc.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or_default()
        .split_whitespace()
        .collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (ticks(11) + ticks(12)) / 100.0
}

/// The product of all but the first dimension, at least 1 (1 for a 1-D parameter).
fn fan_in(shape: &[usize]) -> usize {
    shape.iter().skip(1).product::<usize>().max(1)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dims: Vec<usize> = arg("--down-dims", "128,256,512")
        .split(',')
        .map(|d| d.parse())
        .collect::<Result<_, _>>()?;
    let batch: usize = arg("--batch", "1").parse()?;
    let repeat: usize = arg("--repeat", "20").parse()?;
    let threads: usize = arg("--threads", "2").parse()?;
    let weights = arg("--weights", "f32");
    let config = timing_config(dims.clone());
    let unet = PackedUnet::new(&config, &synthetic_weights(&config, fan_in))?;
    let (sample, times, cond) = timing_inputs(batch);
    let unet = match weights.as_str() {
        "f32" => unet,
        "bf16" => {
            let exact = unet.forward(&sample, batch, HORIZON, &times, &cond)?;
            let unet = unet.with_bf16_weights();
            let got = unet.forward(&sample, batch, HORIZON, &times, &cond)?;
            let scale = exact.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let worst = got
                .iter()
                .zip(&exact)
                .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            let rms = (exact.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>()
                / exact.len() as f64)
                .sqrt();
            println!(
                "bf16 weights vs f32: max |Δ| {worst:.3e} (outputs up to {scale:.3}, RMS {rms:.3})"
            );
            unet
        }
        other => return Err(format!("--weights must be f32 or bf16, got {other:?}").into()),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let (wall, cpu) = pool.install(
        || -> Result<(Vec<f64>, f64), poco_diffusion::DiffusionError> {
            for _ in 0..3 {
                unet.forward(&sample, batch, HORIZON, &times, &cond)?;
            }
            let mut wall = Vec::with_capacity(repeat);
            let cpu_start = cpu_seconds();
            for _ in 0..repeat {
                let start = Instant::now();
                std::hint::black_box(unet.forward(&sample, batch, HORIZON, &times, &cond)?);
                wall.push(start.elapsed().as_secs_f64());
            }
            Ok((wall, (cpu_seconds() - cpu_start) / repeat as f64))
        },
    )?;
    let mut sorted = wall.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let median = sorted[sorted.len() / 2];
    println!(
        "poco packed U-Net down_dims {dims:?} batch {batch} threads {threads} weights {weights}: median {:.2} ms, min {:.2} ms, CPU {:.2} ms/call, {:.1} samples/s ({repeat} runs)",
        median * 1e3,
        sorted[0] * 1e3,
        cpu * 1e3,
        batch as f64 / median
    );
    Ok(())
}
