use poco_tensor::{Rng, Tensor};
use std::time::Instant;
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(256);
    let w = Tensor::randn(&[n, n], &mut Rng::new(1)).unwrap();
    let b = Tensor::randn(&[n], &mut Rng::new(2)).unwrap();
    let x = Tensor::randn(&[1, n], &mut Rng::new(3)).unwrap();
    let iters = 200_000;
    let t = Instant::now();
    let mut s = 0.0;
    for _ in 0..iters {
        s += x.linear(&w, Some(&b)).unwrap().data()[0];
    }
    println!(
        "{n}: {:.2} us/iter ({s})",
        t.elapsed().as_secs_f64() / iters as f64 * 1e6
    );
}
