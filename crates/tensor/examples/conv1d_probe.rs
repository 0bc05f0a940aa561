//! Times conv1d forward + backward on the diffusion U-Net's training shapes (batch 64,
//! horizon 16, kernel 5): `cargo run --release -p poco-tensor --example conv1d_probe`.
use poco_tensor::{Rng, Tensor};
use std::time::Instant;

fn main() {
    poco_tensor::profile::tune_allocator_for_training();
    let reps = 20;
    let mut total = 0.0;
    for (c, o, l) in [
        (64usize, 64usize, 16usize),
        (128, 128, 8),
        (256, 256, 4),
        (512, 128, 4),
        (256, 64, 8),
    ] {
        let x = Tensor::randn(&[64, c, l], &mut Rng::new(1))
            .unwrap()
            .with_grad();
        let w = Tensor::randn(&[o, c, 5], &mut Rng::new(2))
            .unwrap()
            .with_grad();
        let b = Tensor::randn(&[o], &mut Rng::new(3)).unwrap().with_grad();
        let r = Tensor::randn(&[64, o, l], &mut Rng::new(4)).unwrap();
        let (mut fwd, mut all) = (f64::MAX, f64::MAX);
        for _ in 0..reps {
            let t = Instant::now();
            let y = x.conv1d(&w, Some(&b), 1, 2).unwrap();
            fwd = fwd.min(t.elapsed().as_secs_f64());
            let f = fwd.min(t.elapsed().as_secs_f64());
            let loss = y.mul(&r).unwrap().sum_all().unwrap();
            let t = Instant::now();
            let g = loss.backward().unwrap();
            std::hint::black_box(g);
            all = all.min(f + t.elapsed().as_secs_f64());
        }
        total += all;
        let flop = 2.0 * 64.0 * (l * c * o * 5) as f64;
        println!(
            "[64, {c}, {l}] → {o}: forward {:.3} ms ({:.0} GFLOP/s), forward + backward {:.3} ms ({:.0} GFLOP/s)",
            fwd * 1e3,
            flop / fwd / 1e9,
            all * 1e3,
            3.0 * flop / all / 1e9
        );
    }
    println!("total {:.3} ms", total * 1e3);
}
