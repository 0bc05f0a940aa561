//! The fused per-point layer against the unfused chain it replaces, finite differences, and
//! thread-count independence.

use super::{assert_close, gc, randn};
use crate::{Tensor, no_grad};

struct Layer {
    w: Tensor,
    b: Tensor,
    g: Tensor,
    beta: Tensor,
}

fn layer(nin: usize, nout: usize, seed: u64) -> Layer {
    Layer {
        w: randn(&[nout, nin], seed, 0.5),
        b: randn(&[nout], seed + 1, 0.2),
        g: randn(&[nout], seed + 2, 0.5).add_scalar(1.0).unwrap(),
        beta: randn(&[nout], seed + 3, 0.2),
    }
}

fn unfused(x: &Tensor, l: &Layer) -> Tensor {
    let nout = l.w.dims()[0];
    x.linear(&l.w, Some(&l.b))
        .unwrap()
        .layer_norm(&[nout], Some(&l.g), Some(&l.beta), 1e-5)
        .unwrap()
        .relu()
        .unwrap()
}

fn fused(x: &Tensor, l: &Layer) -> Tensor {
    x.linear_layer_norm_relu(&l.w, &l.b, &l.g, &l.beta, 1e-5)
        .unwrap()
}

/// Gradients of Σ r ⊙ f(x) with respect to x and the four parameters.
fn grads(f: impl Fn(&Tensor, &Layer) -> Tensor, x: &Tensor, l: &Layer) -> Vec<Vec<f32>> {
    let (x, l) = (
        x.with_grad(),
        Layer {
            w: l.w.with_grad(),
            b: l.b.with_grad(),
            g: l.g.with_grad(),
            beta: l.beta.with_grad(),
        },
    );
    let y = f(&x, &l);
    let r = randn(y.dims(), 99, 1.0);
    let gr = y.mul(&r).unwrap().sum_all().unwrap().backward().unwrap();
    [&x, &l.w, &l.b, &l.g, &l.beta]
        .iter()
        .map(|t| gr.wrt(t).unwrap().to_vec())
        .collect()
}

#[test]
fn fused_layer_matches_the_unfused_chain_forward_and_backward() {
    // 5000 rows: several tiles and blocks, a remainder tile, and the parallel path; 520 rows:
    // a remainder of 8 rows (folded into the last tile).
    for (rows, nin, nout) in [(5000, 5, 12), (37, 3, 32), (300, 64, 128), (520, 4, 8)] {
        let x = randn(&[rows, 1, nin], rows as u64, 1.0);
        let l = layer(nin, nout, 7);
        let (a, b) = no_grad(|| (fused(&x, &l), unfused(&x, &l)));
        assert_eq!(a.dims(), b.dims());
        assert_close(&a.to_vec(), &b.to_vec(), 1e-6);
        let bits = |t: &Tensor| t.to_vec().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&a),
            bits(&b),
            "forward of [{rows}, {nin}] → {nout} not bit-identical"
        );
        let (ga, gb) = (grads(fused, &x, &l), grads(unfused, &x, &l));
        for (k, (p, q)) in ga.iter().zip(&gb).enumerate() {
            let scale = q.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let d = p
                .iter()
                .zip(q)
                .fold(0.0f32, |m, (u, v)| m.max((u - v).abs()));
            assert!(
                d <= 1e-5 * (1.0 + scale),
                "input {k} of [{rows}, {nin}] → {nout}: max difference {d} (scale {scale})"
            );
        }
    }
}

#[test]
fn fused_layer_gradients_match_finite_differences() {
    // A seed whose pre-activations all stay ≥ 0.05 from the ReLU's kink, so the finite
    // differences (step 1e-3) never cross it.
    let (nin, nout) = (3, 5);
    let seed = (0..200u64)
        .find(|&s| {
            let x = randn(&[2, 4, nin], s, 1.0);
            let l = layer(nin, nout, s + 10);
            let pre = no_grad(|| {
                x.linear(&l.w, Some(&l.b))
                    .unwrap()
                    .layer_norm(&[nout], Some(&l.g), Some(&l.beta), 1e-5)
                    .unwrap()
            });
            pre.to_vec().iter().all(|v| v.abs() > 0.05)
        })
        .expect("a seed away from the kink");
    let x = randn(&[2, 4, nin], seed, 1.0);
    let l = layer(nin, nout, seed + 10);
    gc(
        |v| v[0].linear_layer_norm_relu(&v[1], &v[2], &v[3], &v[4], 1e-5),
        &[x, l.w, l.b, l.g, l.beta],
    );
}

#[test]
fn fused_layer_is_identical_on_one_and_two_threads() {
    let x = randn(&[40, 128, 6], 3, 1.0);
    let l = layer(6, 32, 5);
    let run = |threads: usize| {
        super::with_threads(threads, || {
            let mut out = vec![no_grad(|| fused(&x, &l)).to_vec()];
            out.extend(grads(fused, &x, &l));
            out
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn fused_layer_refuses_mismatched_shapes() {
    let x = randn(&[4, 3], 0, 1.0);
    let l = layer(3, 5, 0);
    let e = x
        .linear_layer_norm_relu(&l.w, &l.b, &l.g, &randn(&[4], 0, 1.0), 1e-5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("norm bias") && e.contains("[5]"), "{e}");
    let e = randn(&[4, 2], 0, 1.0)
        .linear_layer_norm_relu(&l.w, &l.b, &l.g, &l.beta, 1e-5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not fit weight"), "{e}");
    assert!(
        x.linear_layer_norm_relu(&l.w, &l.b, &l.g, &l.beta, f32::NAN)
            .is_err()
    );
}

#[test]
fn fused_forward_is_bit_identical_to_a_parallel_unfused_chain() {
    // 2048 × 64 → 128: the unfused Linear is large enough to run faer on two threads, the fused
    // op's tiles run sequentially on each thread.
    let x = randn(&[16, 128, 64], 11, 1.0);
    let l = layer(64, 128, 12);
    let (a, b) = super::with_threads(2, || no_grad(|| (fused(&x, &l), unfused(&x, &l))));
    let bits = |t: &Tensor| t.to_vec().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
}
