//! Times `Tensor::matmul` forward on the product shapes of a training step:
//! `cargo run --release -p poco-tensor --example gemm_probe [REPS]` (faer underneath);
//! `RAYON_NUM_THREADS=1` for one thread.
use poco_tensor::{Rng, Tensor, no_grad};
use std::time::Instant;

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let mut total = 0.0;
    for (m, k, n) in [
        (1024usize, 320usize, 64usize),
        (512, 640, 128),
        (256, 1280, 256),
        (256, 2560, 128),
        (64, 1024, 320),
        (256, 512, 1280),
        (32768, 64, 128),
        (32768, 128, 64),
        (512, 512, 512),
        (1024, 1024, 1024),
        (2048, 2048, 2048),
    ] {
        let a = Tensor::randn(&[m, k], &mut Rng::new(1)).unwrap();
        let b = Tensor::randn(&[k, n], &mut Rng::new(2)).unwrap();
        let mut best = f64::MAX;
        let r = if m * n * k > 1 << 30 { 3 } else { reps };
        for _ in 0..r {
            let t = Instant::now();
            let y = no_grad(|| a.matmul(&b)).unwrap();
            best = best.min(t.elapsed().as_secs_f64());
            std::hint::black_box(y);
        }
        total += best;
        println!(
            "{m} × {k} · {k} × {n}: {:.3} ms ({:.0} GFLOP/s)",
            best * 1e3,
            2.0 * (m * n * k) as f64 / best / 1e9
        );
    }
    println!("total {:.3} ms", total * 1e3);
}
