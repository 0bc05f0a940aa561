//! Times `group_norm → mish` as two ops against the fused `group_norm_mish`, forward and
//! backward, on the diffusion U-Net's training shapes (batch 64):
//! `cargo run --release -p poco-tensor --example gn_mish_probe`.
use poco_tensor::{Rng, Tensor};
use std::time::Instant;

fn main() {
    let reps = 30;
    for (c, l) in [(64usize, 16usize), (128, 8), (256, 4), (128, 4), (64, 8)] {
        let x = Tensor::randn(&[64, c, l], &mut Rng::new(1))
            .unwrap()
            .with_grad();
        let w = Tensor::randn(&[c], &mut Rng::new(2)).unwrap().with_grad();
        let b = Tensor::randn(&[c], &mut Rng::new(3)).unwrap().with_grad();
        let r = Tensor::randn(&[64, c, l], &mut Rng::new(4)).unwrap();
        let time = |f: &dyn Fn() -> Tensor| {
            let mut best = f64::MAX;
            for _ in 0..reps {
                let t = Instant::now();
                let y = f();
                let g = y.mul(&r).unwrap().sum_all().unwrap().backward().unwrap();
                std::hint::black_box(g);
                best = best.min(t.elapsed().as_secs_f64());
            }
            best * 1e3
        };
        let chain = || {
            x.group_norm(8, Some(&w), Some(&b), 1e-5)
                .unwrap()
                .mish()
                .unwrap()
        };
        let fused = || x.group_norm_mish(8, &w, &b, 1e-5).unwrap();
        let (a, f) = (time(&chain), time(&fused));
        println!("[64, {c}, {l}]: chain {a:.3} ms, fused {f:.3} ms (fwd+bwd incl. mul/sum)");
    }
}
