//! Times one training pass (forward, sum-of-products loss, backward) of the ResNet-18 trunk
//! that PoCoDP3 (w/o PoseEst) trains on its tactile images: `cargo run --release -p poco-tensor
//! --example resnet_probe -- [BATCH] [SIZE] [WIDTH] [REPS]` (defaults 256 images of 64 px,
//! width 16, BatchNorm: batch 64 × 2 observation steps × 2 fingers). Prints the best and the
//! median pass; with `POCO_PROFILE_OPS=1` also the per-op table of all passes.
//! `bench/torch_resnet_probe.py` times the same trunk in PyTorch.
use poco_tensor::nn::{Mode, ResNet18, ResNetConfig, ResNetNorm};
use poco_tensor::{ParamStore, Rng, Tensor};
use std::time::Instant;

fn main() {
    poco_tensor::profile::tune_allocator_for_training();
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| {
            a.parse()
                .expect("arguments: BATCH SIZE WIDTH REPS (integers)")
        })
        .collect();
    let arg = |i: usize, d: usize| args.get(i).copied().unwrap_or(d);
    let (b, size, width, reps) = (arg(0, 256), arg(1, 64), arg(2, 16), arg(3, 10));
    let store = ParamStore::new(0);
    let cfg = ResNetConfig {
        base_width: width,
        norm: ResNetNorm::BatchNorm,
        ..Default::default()
    };
    let net = ResNet18::new(&store.root(), cfg).expect("ResNet-18");
    let x = Tensor::randn(&[b, 3, size, size], &mut Rng::new(1)).unwrap();
    let f = net.features(&x, Mode::Train).unwrap();
    let r = Tensor::randn(f.dims(), &mut Rng::new(2)).unwrap();
    let mut fwd = Vec::new();
    let mut all = Vec::new();
    poco_tensor::profile::reset();
    for _ in 0..reps {
        let t = Instant::now();
        let f = net.features(&x, Mode::Train).unwrap();
        let loss = f.mul(&r).unwrap().sum_all().unwrap();
        fwd.push(t.elapsed().as_secs_f64());
        let g = loss.backward().unwrap();
        std::hint::black_box(g);
        all.push(t.elapsed().as_secs_f64());
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[0], v[v.len() / 2])
    };
    let (fb, fm) = med(&mut fwd);
    let (ab, am) = med(&mut all);
    println!(
        "ResNet-18 w{width} {size}px batch {b} ({} threads): forward best {:.1} ms median {:.1} ms; forward + backward best {:.1} ms median {:.1} ms",
        rayon::current_num_threads(),
        fb * 1e3,
        fm * 1e3,
        ab * 1e3,
        am * 1e3
    );
    if poco_tensor::profile::enabled() {
        println!("{}", poco_tensor::profile::report_table());
    }
    layers(b, size, width, reps);
}

/// The trunk's distinct convolution shapes `(c, o, k, stride, input size, count)`.
pub fn shapes(size: usize, w: usize) -> Vec<(usize, usize, usize, usize, usize, usize)> {
    let half = |n: usize| n.div_ceil(2);
    let s1 = half(half(size));
    let (s2, s3, s4) = (half(s1), half(half(s1)), half(half(half(s1))));
    vec![
        (3, w, 7, 2, size, 1),
        (w, w, 3, 1, s1, 4),
        (w, 2 * w, 3, 2, s1, 1),
        (w, 2 * w, 1, 2, s1, 1),
        (2 * w, 2 * w, 3, 1, s2, 3),
        (2 * w, 4 * w, 3, 2, s2, 1),
        (2 * w, 4 * w, 1, 2, s2, 1),
        (4 * w, 4 * w, 3, 1, s3, 3),
        (4 * w, 8 * w, 3, 2, s3, 1),
        (4 * w, 8 * w, 1, 2, s3, 1),
        (8 * w, 8 * w, 3, 1, s4, 3),
    ]
}

/// Forward and forward + backward of each conv shape alone (best of `reps`), and the sum
/// weighted by how often the trunk uses it.
fn layers(b: usize, size: usize, width: usize, reps: usize) {
    let (mut tf, mut ta) = (0.0, 0.0);
    for (c, o, k, s, hw, n) in shapes(size, width) {
        let p = k / 2;
        // The stem's input is the images: no input gradient there, as in the trunk.
        let x = Tensor::randn(&[b, c, hw, hw], &mut Rng::new(1)).unwrap();
        let x = if c == 3 { x } else { x.with_grad() };
        let w = Tensor::randn(&[o, c, k, k], &mut Rng::new(2))
            .unwrap()
            .with_grad();
        let y = x.conv2d(&w, None, s, p).unwrap();
        let r = Tensor::randn(y.dims(), &mut Rng::new(3)).unwrap();
        // Each rep times the layer with and without the Winograd kernels, alternately (the
        // machine's speed drifts; `POCO_CONV2D_WINOGRAD=0` measures without them throughout).
        let winograd = poco_tensor::conv2d_winograd();
        let (mut fwd, mut all) = ([f64::MAX; 2], [f64::MAX; 2]);
        for _ in 0..reps {
            for (i, on) in [winograd, false].into_iter().enumerate() {
                poco_tensor::set_conv2d_winograd(on);
                let t = Instant::now();
                let y = x.conv2d(&w, None, s, p).unwrap();
                let f = t.elapsed().as_secs_f64();
                let loss = y.mul(&r).unwrap().sum_all().unwrap();
                let t2 = Instant::now();
                std::hint::black_box(loss.backward().unwrap());
                fwd[i] = fwd[i].min(f);
                all[i] = all[i].min(f + t2.elapsed().as_secs_f64());
            }
        }
        poco_tensor::set_conv2d_winograd(winograd);
        let (fwd, all, fwd_off, all_off) = (fwd[0], all[0], fwd[1], all[1]);
        tf += fwd * n as f64;
        ta += all * n as f64;
        println!(
            "conv {c:>4}→{o:<4} k{k} s{s} {hw:>3}² ×{n}: forward {:8.3} ms, forward + backward {:8.3} ms (without Winograd {:.3} / {:.3} ms)",
            fwd * 1e3,
            all * 1e3,
            fwd_off * 1e3,
            all_off * 1e3
        );
    }
    println!(
        "sum over the trunk: forward {:.1} ms, forward + backward {:.1} ms",
        tf * 1e3,
        ta * 1e3
    );
}
