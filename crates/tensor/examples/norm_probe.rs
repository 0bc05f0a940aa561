//! Times the ResNet-18 trunk's non-convolution ops (BatchNorm + ReLU, BatchNorm, max-pool,
//! add + ReLU) forward and backward at the shapes of PoCoDP3 (w/o PoseEst)'s tactile trunk:
//! `cargo run --release -p poco-tensor --example norm_probe -- [BATCH] [REPS]` (default 128
//! images, one training shard). `bench/torch_norm_probe.py` times the same ops in PyTorch.
use poco_tensor::{Rng, Tensor};
use std::time::Instant;

fn best<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    let mut v = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        f();
        v.push(t.elapsed().as_secs_f64());
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2] * 1e3
}

fn main() {
    poco_tensor::profile::tune_allocator_for_training();
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("arguments: BATCH REPS (integers)"))
        .collect();
    let b = args.first().copied().unwrap_or(128);
    let reps = args.get(1).copied().unwrap_or(20);
    let mut rng = Rng::new(0);
    let (mut tf, mut tb) = (0.0, 0.0);
    for (c, s) in [(16, 32), (16, 16), (32, 8), (64, 4), (128, 2)] {
        let x = Tensor::randn(&[b, c, s, s], &mut rng).unwrap().with_grad();
        let w = Tensor::randn(&[c], &mut rng).unwrap().with_grad();
        let bias = Tensor::randn(&[c], &mut rng).unwrap().with_grad();
        let r = Tensor::randn(&[b, c, s, s], &mut rng).unwrap();
        for relu in [true, false] {
            let f = || {
                let o = if relu {
                    x.batch_norm_train_relu(Some(&w), Some(&bias), 1e-5)
                } else {
                    x.batch_norm_train(Some(&w), Some(&bias), 1e-5)
                };
                o.unwrap().output
            };
            let fwd = best(reps, || {
                std::hint::black_box(f());
            });
            let all = best(reps, || {
                let l = f().mul(&r).unwrap().sum_all().unwrap();
                std::hint::black_box(l.backward().unwrap());
            });
            let name = if relu { "bn+relu" } else { "bn" };
            println!(
                "{name:8} [{b}, {c}, {s}, {s}]: forward {fwd:.3} ms, forward + backward {all:.3} ms"
            );
            tf += fwd;
            tb += all;
        }
        let y = Tensor::randn(&[b, c, s, s], &mut rng).unwrap().with_grad();
        let fwd = best(reps, || {
            std::hint::black_box(x.add_relu(&y).unwrap());
        });
        let all = best(reps, || {
            let l = x.add_relu(&y).unwrap().mul(&r).unwrap().sum_all().unwrap();
            std::hint::black_box(l.backward().unwrap());
        });
        println!(
            "add_relu [{b}, {c}, {s}, {s}]: forward {fwd:.3} ms, forward + backward {all:.3} ms"
        );
    }
    let x = Tensor::randn(&[b, 16, 32, 32], &mut rng)
        .unwrap()
        .with_grad();
    let r = Tensor::randn(&[b, 16, 16, 16], &mut rng).unwrap();
    let fwd = best(reps, || {
        std::hint::black_box(x.max_pool2d(3, 2, 1).unwrap());
    });
    let all = best(reps, || {
        let l = x
            .max_pool2d(3, 2, 1)
            .unwrap()
            .mul(&r)
            .unwrap()
            .sum_all()
            .unwrap();
        std::hint::black_box(l.backward().unwrap());
    });
    println!("maxpool  [{b}, 16, 32, 32]: forward {fwd:.3} ms, forward + backward {all:.3} ms");
    println!("bn shapes total: forward {tf:.3} ms, forward + backward {tb:.3} ms");
}
