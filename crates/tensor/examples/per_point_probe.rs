//! Times the fused per-point layer (`Tensor::linear_layer_norm_relu`) forward + backward on a
//! training shard's point-cloud encoder (16 384 points, widths 3 → 32 → 64 → 128, then the
//! max over points): `cargo run --release -p poco-tensor --example per_point_probe [REPS]
//! [CLOUDS]` (64 clouds: one of two shards of a batch of 64 windows × 2 observation steps;
//! 128: the whole batch). `bench/torch_per_point_probe.py` times the same layers in PyTorch.
use poco_tensor::{Rng, Tensor};
use std::time::Instant;

fn main() {
    poco_tensor::profile::tune_allocator_for_training();
    let arg = |i: usize, default: usize| -> usize {
        std::env::args()
            .nth(i)
            .map(|s| s.parse().expect("arguments: REPS CLOUDS (integers)"))
            .unwrap_or(default)
    };
    let (reps, clouds, points) = (arg(1, 20), arg(2, 64), 256usize);
    let widths = [3usize, 32, 64, 128];
    let mut rng = Rng::new(1);
    let layers: Vec<[Tensor; 4]> = widths
        .windows(2)
        .map(|w| {
            let scale = 1.0 / (w[0] as f32).sqrt();
            [
                Tensor::randn(&[w[1], w[0]], &mut rng)
                    .unwrap()
                    .mul_scalar(scale)
                    .unwrap()
                    .with_grad(),
                Tensor::randn(&[w[1]], &mut rng).unwrap().with_grad(),
                Tensor::ones(&[w[1]]).unwrap().with_grad(),
                Tensor::zeros(&[w[1]]).unwrap().with_grad(),
            ]
        })
        .collect();
    let x = Tensor::randn(&[clouds, points, 3], &mut rng).unwrap();
    let (mut fwd, mut all) = (f64::MAX, f64::MAX);
    for _ in 0..reps {
        let t = Instant::now();
        let mut h = x.clone();
        for [w, b, g, beta] in &layers {
            h = h.linear_layer_norm_relu(w, b, g, beta, 1e-5).unwrap();
        }
        let pooled = h.max(1, false).unwrap();
        let f = t.elapsed().as_secs_f64();
        let loss = pooled.sum_all().unwrap();
        let grads = loss.backward().unwrap();
        std::hint::black_box(grads);
        fwd = fwd.min(f);
        all = all.min(t.elapsed().as_secs_f64());
    }
    println!(
        "{clouds} clouds × {points} points, widths {widths:?}: forward {:.3} ms, forward + backward {:.3} ms",
        fwd * 1e3,
        all * 1e3
    );
}
