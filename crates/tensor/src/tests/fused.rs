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

/// A fused op's gradient against its unfused chain's: equal to rounding, relative to the
/// gradient's largest entry (1e-5 · (1 + max |q|)).
fn assert_grad_close(p: &[f32], q: &[f32], what: &str) {
    assert_eq!(p.len(), q.len(), "{what}: lengths differ");
    let scale = q.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let d = p
        .iter()
        .zip(q)
        .fold(0.0f32, |m, (u, v)| m.max((u - v).abs()));
    assert!(
        d <= 1e-5 * (1.0 + scale),
        "{what}: max difference {d} (scale {scale})"
    );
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
            assert_grad_close(p, q, &format!("input {k} of [{rows}, {nin}] → {nout}"));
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

// ---- mish(group_norm(x)) ----

fn gn_params(c: usize, seed: u64) -> (Tensor, Tensor) {
    (
        randn(&[c], seed, 0.5).add_scalar(1.0).unwrap(),
        randn(&[c], seed + 1, 0.3),
    )
}

/// Gradients of Σ r ⊙ f(x, γ, β) with respect to x, γ and β.
fn gn_grads(
    f: impl Fn(&Tensor, &Tensor, &Tensor) -> Tensor,
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
) -> Vec<Vec<f32>> {
    let (x, w, b) = (x.with_grad(), w.with_grad(), b.with_grad());
    let y = f(&x, &w, &b);
    let r = randn(y.dims(), 98, 1.0);
    let gr = y.mul(&r).unwrap().sum_all().unwrap().backward().unwrap();
    [&x, &w, &b]
        .iter()
        .map(|t| gr.wrt(t).unwrap().to_vec())
        .collect()
}

#[test]
fn group_norm_mish_matches_group_norm_then_mish() {
    // U-Net shapes (8 groups over 16/8/4 positions), one group per channel, a rank-4 input,
    // a plane length that is not a multiple of the 16 lanes, and one large enough for threads.
    for (dims, groups) in [
        (vec![3usize, 64, 16], 8usize),
        (vec![2, 256, 4], 8),
        (vec![4, 6, 7], 6),
        (vec![2, 8, 3, 5], 2),
        (vec![64, 128, 8], 8),
    ] {
        let c = dims[1];
        let x = randn(&dims, c as u64, 2.0).add_scalar(0.5).unwrap();
        let (w, b) = gn_params(c, 5);
        let fused =
            |x: &Tensor, w: &Tensor, b: &Tensor| x.group_norm_mish(groups, w, b, 1e-5).unwrap();
        let chain = |x: &Tensor, w: &Tensor, b: &Tensor| {
            x.group_norm(groups, Some(w), Some(b), 1e-5)
                .unwrap()
                .mish()
                .unwrap()
        };
        let (p, q) = no_grad(|| (fused(&x, &w, &b), chain(&x, &w, &b)));
        assert_eq!(p.dims(), q.dims());
        assert_close(&p.to_vec(), &q.to_vec(), 2e-6);
        for (k, (u, v)) in gn_grads(fused, &x, &w, &b)
            .iter()
            .zip(&gn_grads(chain, &x, &w, &b))
            .enumerate()
        {
            assert_grad_close(u, v, &format!("input {k} of {dims:?}/{groups}"));
        }
    }
}

#[test]
fn group_norm_mish_matches_a_float64_reference_and_the_softplus_threshold() {
    // Hand-checkable: one group of [1, 2, 2] = {−1, 1, 3, 5}: μ = 2, σ² = 5; γ = (1, 4) and
    // β = (0, 30) put channel 1 above Mish's threshold 20 (identity there).
    let x = Tensor::from_vec(vec![-1.0, 1.0, 3.0, 5.0], &[1, 2, 2]).unwrap();
    let w = Tensor::from_vec(vec![1.0, 4.0], &[2]).unwrap();
    let b = Tensor::from_vec(vec![0.0, 30.0], &[2]).unwrap();
    let y = x.group_norm_mish(1, &w, &b, 1e-5).unwrap().to_vec();
    let sd = (5.0f64 + 1e-5).sqrt();
    let mish = |h: f64| {
        if h > 20.0 {
            h
        } else {
            h * h.exp().ln_1p().tanh()
        }
    };
    let want = [
        mish(-3.0 / sd),
        mish(-1.0 / sd),
        mish(4.0 / sd + 30.0),
        mish(12.0 / sd + 30.0),
    ];
    for (g, w) in y.iter().zip(want) {
        assert!(
            (*g as f64 - w).abs() <= 1e-6 * (1.0 + w.abs()),
            "{y:?} vs {want:?}"
        );
    }
}

#[test]
fn group_norm_mish_gradients_match_finite_differences() {
    let x = randn(&[2, 4, 5], 21, 1.5);
    let (w, b) = gn_params(4, 22);
    gc(|v| v[0].group_norm_mish(2, &v[1], &v[2], 1e-5), &[x, w, b]);
}

#[test]
fn group_norm_mish_is_identical_on_one_and_two_threads() {
    // 64 × 128 × 8 = 65 536 elements: the groups run on threads.
    let x = randn(&[64, 128, 8], 31, 1.0);
    let (w, b) = gn_params(128, 32);
    let f = |x: &Tensor, w: &Tensor, b: &Tensor| x.group_norm_mish(8, w, b, 1e-5).unwrap();
    let run = |threads: usize| {
        super::with_threads(threads, || {
            let mut out = vec![no_grad(|| f(&x, &w, &b)).to_vec()];
            out.extend(gn_grads(f, &x, &w, &b));
            out
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn group_norm_mish_refuses_bad_groups_shapes_and_eps() {
    let x = randn(&[2, 6, 4], 0, 1.0);
    let (w, b) = gn_params(6, 0);
    let e = x.group_norm_mish(4, &w, &b, 1e-5).unwrap_err().to_string();
    assert!(e.contains("6 channels") && e.contains("4 groups"), "{e}");
    let e = x
        .group_norm_mish(2, &randn(&[5], 0, 1.0), &b, 1e-5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("weight") && e.contains("[6]"), "{e}");
    let e = randn(&[6], 0, 1.0)
        .group_norm_mish(2, &w, &b, 1e-5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("[B, C, *]"), "{e}");
    assert!(x.group_norm_mish(2, &w, &b, -1.0).is_err());
    assert!(x.group_norm_mish(0, &w, &b, 1e-5).is_err());
}

/// Gradients of Σ r ⊙ f(x, γ, β, scale, shift) with respect to all five.
fn film_grads(f: impl Fn(&[Tensor]) -> Tensor, inputs: &[Tensor]) -> Vec<Vec<f32>> {
    let leaves: Vec<Tensor> = inputs.iter().map(|t| t.with_grad()).collect();
    let y = f(&leaves);
    let r = randn(y.dims(), 97, 1.0);
    let gr = y.mul(&r).unwrap().sum_all().unwrap().backward().unwrap();
    // An input the op does not use (the scale of a shift-only FiLM) has no gradient: empty.
    leaves
        .iter()
        .map(|t| gr.wrt(t).map(|g| g.to_vec()).unwrap_or_default())
        .collect()
}

#[test]
fn group_norm_mish_film_matches_the_chain_with_mul_and_add() {
    for (dims, groups, with_scale) in [
        (vec![3usize, 64, 16], 8usize, true),
        (vec![2, 256, 4], 8, true),
        (vec![4, 6, 7], 3, false),
        (vec![64, 128, 8], 8, true),
    ] {
        let (b, c) = (dims[0], dims[1]);
        let x = randn(&dims, c as u64 + 1, 1.5);
        let (w, bb) = gn_params(c, 6);
        let scale = randn(&[b, c, 1], 40, 0.5).add_scalar(1.0).unwrap();
        let shift = randn(&[b, c, 1], 41, 0.5);
        let fused = |v: &[Tensor]| {
            let scale = with_scale.then_some(&v[3]);
            v[0].group_norm_mish_film(groups, &v[1], &v[2], 1e-5, scale, &v[4])
                .unwrap()
        };
        let chain = |v: &[Tensor]| {
            let m = v[0]
                .group_norm(groups, Some(&v[1]), Some(&v[2]), 1e-5)
                .unwrap()
                .mish()
                .unwrap();
            let m = if with_scale { m.mul(&v[3]).unwrap() } else { m };
            m.add(&v[4]).unwrap()
        };
        let inputs = [x, w, bb, scale, shift];
        let (p, q) = no_grad(|| (fused(&inputs), chain(&inputs)));
        assert_close(&p.to_vec(), &q.to_vec(), 2e-6);
        let (gp, gq) = (film_grads(fused, &inputs), film_grads(chain, &inputs));
        for (k, (u, v)) in gp.iter().zip(&gq).enumerate() {
            if k == 3 && !with_scale {
                continue; // the scale is not an input of the shift-only op
            }
            assert_grad_close(
                u,
                v,
                &format!("input {k} of {dims:?}/{groups} (scale {with_scale})"),
            );
        }
    }
}

#[test]
fn group_norm_mish_film_gradients_match_finite_differences() {
    let x = randn(&[2, 4, 5], 23, 1.5);
    let (w, b) = gn_params(4, 24);
    let scale = randn(&[2, 4], 25, 0.5).add_scalar(1.0).unwrap();
    let shift = randn(&[2, 4], 26, 0.5);
    gc(
        |v| v[0].group_norm_mish_film(2, &v[1], &v[2], 1e-5, Some(&v[3]), &v[4]),
        &[x.clone(), w.clone(), b.clone(), scale, shift.clone()],
    );
    gc(
        |v| v[0].group_norm_mish_film(2, &v[1], &v[2], 1e-5, None, &v[3]),
        &[x, w, b, shift],
    );
}

#[test]
fn group_norm_mish_film_is_identical_on_one_and_two_threads() {
    let x = randn(&[64, 128, 8], 33, 1.0);
    let (w, b) = gn_params(128, 34);
    let scale = randn(&[64, 128, 1], 35, 0.5);
    let shift = randn(&[64, 128, 1], 36, 0.5);
    let inputs = [x, w, b, scale, shift];
    let f = |v: &[Tensor]| {
        v[0].group_norm_mish_film(8, &v[1], &v[2], 1e-5, Some(&v[3]), &v[4])
            .unwrap()
    };
    let run = |threads: usize| {
        super::with_threads(threads, || {
            let mut out = vec![no_grad(|| f(&inputs)).to_vec()];
            out.extend(film_grads(f, &inputs));
            out
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn group_norm_mish_film_refuses_mismatched_film_shapes() {
    let x = randn(&[2, 6, 4], 0, 1.0);
    let (w, b) = gn_params(6, 0);
    let e = x
        .group_norm_mish_film(2, &w, &b, 1e-5, None, &randn(&[2, 5], 0, 1.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("shift") && e.contains("[2, 6]"), "{e}");
    let e = x
        .group_norm_mish_film(
            2,
            &w,
            &b,
            1e-5,
            Some(&randn(&[6], 0, 1.0)),
            &randn(&[2, 6], 0, 1.0),
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("scale"), "{e}");
}
