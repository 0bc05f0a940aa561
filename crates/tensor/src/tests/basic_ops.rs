use super::*;

#[test]
fn add_broadcasts_a_row_over_a_matrix() {
    let a = t(&[1., 2., 3., 4., 5., 6.], &[2, 3]);
    let b = t(&[10., 20., 30.], &[3]);
    assert_eq!(
        a.add(&b).unwrap().to_vec(),
        vec![11., 22., 33., 14., 25., 36.]
    );
    let c = t(&[100., 200.], &[2, 1]);
    assert_eq!(
        a.sub(&c).unwrap().to_vec(),
        vec![-99., -98., -97., -196., -195., -194.]
    );
}

#[test]
fn broadcast_mismatch_names_op_and_shapes() {
    let a = Tensor::zeros(&[2, 3]).unwrap();
    let b = Tensor::zeros(&[4]).unwrap();
    let e = a.mul(&b).unwrap_err().to_string();
    assert_eq!(
        e,
        "mul: [2, 3] and [4] do not broadcast: dimension 1 is 3 against 4"
    );
}

#[test]
fn mul_div_scalar_and_outer_broadcast_values() {
    let a = t(&[1., 2.], &[2, 1]);
    let b = t(&[3., 4., 5.], &[1, 3]);
    assert_eq!(a.mul(&b).unwrap().to_vec(), vec![3., 4., 5., 6., 8., 10.]);
    assert_eq!(b.div(&t(&[2.], &[])).unwrap().to_vec(), vec![1.5, 2., 2.5]);
    assert_eq!(a.affine(3.0, 1.0).unwrap().to_vec(), vec![4., 7.]);
}

#[test]
fn binary_op_gradients_match_finite_differences_with_broadcasting() {
    let shapes: [(&[usize], &[usize]); 5] = [
        (&[3, 5], &[3, 5]),
        (&[2, 3, 4], &[3, 1]),
        (&[5], &[2, 3, 5]),
        (&[4, 1, 3], &[1, 5, 1]),
        (&[2, 3], &[]),
    ];
    for (k, (sa, sb)) in shapes.iter().enumerate() {
        let a = randn(sa, 10 + k as u64, 1.0);
        let b = away_from_zero(sb, 20 + k as u64);
        gc(|v| v[0].add(&v[1]), &[a.clone(), b.clone()]);
        gc(|v| v[0].sub(&v[1]), &[a.clone(), b.clone()]);
        gc(|v| v[0].mul(&v[1]), &[a.clone(), b.clone()]);
        gc(|v| v[0].div(&v[1]), &[a.clone(), b.clone()]);
        gc(
            |v| v[1].div(&v[0].square()?.add_scalar(1.0)?),
            &[a.clone(), b.clone()],
        );
    }
}

#[test]
fn unary_values_match_hand_computation() {
    let x = t(&[-1.0, 0.0, 1.0], &[3]);
    // mish(1) = tanh(ln(1 + e)) = tanh(1.3132617) = 0.8650984; mish(−1) = −tanh(ln(1 + 1/e)) = −0.3034015.
    assert_close(
        &x.mish().unwrap().to_vec(),
        &[-0.303_401_5, 0.0, 0.865_098_4],
        1e-6,
    );
    // σ(1) = 0.7310586.
    assert_close(
        &x.sigmoid().unwrap().to_vec(),
        &[0.268_941_4, 0.5, 0.731_058_6],
        1e-6,
    );
    assert_close(
        &x.silu().unwrap().to_vec(),
        &[-0.268_941_4, 0.0, 0.731_058_6],
        1e-6,
    );
    assert_close(
        &x.tanh().unwrap().to_vec(),
        &[-0.761_594_2, 0.0, 0.761_594_2],
        1e-6,
    );
    assert_eq!(x.relu().unwrap().to_vec(), vec![0.0, 0.0, 1.0]);
    assert_eq!(x.abs().unwrap().to_vec(), vec![1.0, 0.0, 1.0]);
    assert_eq!(x.clamp(-0.5, 0.5).unwrap().to_vec(), vec![-0.5, 0.0, 0.5]);
    let half_pi = std::f32::consts::FRAC_PI_2;
    assert_close(
        &t(&[0.0, half_pi], &[2]).sin().unwrap().to_vec(),
        &[0.0, 1.0],
        1e-7,
    );
    assert_close(
        &t(&[0.0, half_pi], &[2]).cos().unwrap().to_vec(),
        &[1.0, 0.0],
        1e-7,
    );
    assert_eq!(
        t(&[2.0, -0.5], &[2]).recip().unwrap().to_vec(),
        vec![0.5, -2.0]
    );
    let p = t(&[1.0, 4.0, 9.0], &[3]);
    assert_eq!(p.sqrt().unwrap().to_vec(), vec![1.0, 2.0, 3.0]);
    assert_close(&p.pow(1.5).unwrap().to_vec(), &[1.0, 8.0, 27.0], 1e-6);
    assert_close(
        &p.log().unwrap().to_vec(),
        &[0.0, 1.386_294_4, 2.197_224_6],
        1e-6,
    );
    assert_close(
        &x.exp().unwrap().to_vec(),
        &[0.367_879_44, 1.0, std::f32::consts::E],
        1e-6,
    );
    // softplus(0) = ln 2.
    assert_close(
        &x.softplus().unwrap().to_vec(),
        &[0.313_261_7, std::f32::consts::LN_2, 1.313_261_7],
        1e-6,
    );
}

#[test]
fn unary_gradients_match_finite_differences() {
    let x = away_from_zero(&[3, 7], 1);
    let pos = x.abs().unwrap().add_scalar(0.2).unwrap();
    gc(|v| v[0].exp(), &[x.clone()]);
    gc(|v| v[0].log(), &[pos.clone()]);
    gc(|v| v[0].sqrt(), &[pos.clone()]);
    gc(|v| v[0].pow(2.5), &[pos.clone()]);
    gc(|v| v[0].pow(-1.0), &[pos.clone()]);
    gc(|v| v[0].square(), &[x.clone()]);
    gc(|v| v[0].sin(), &[x.clone()]);
    gc(|v| v[0].cos(), &[x.clone()]);
    gc(|v| v[0].recip(), &[pos.clone()]);
    gc(|v| v[0].abs(), &[x.clone()]);
    gc(|v| v[0].relu(), &[x.clone()]);
    gc(|v| v[0].sigmoid(), &[x.clone()]);
    gc(|v| v[0].tanh(), &[x.clone()]);
    gc(|v| v[0].silu(), &[x.clone()]);
    gc(|v| v[0].mish(), &[x.clone()]);
    gc(|v| v[0].softplus(), &[x.clone()]);
    // Clamp bounds chosen away from the values (|x| ≥ 0.1, bounds at ±0.05 offsets).
    gc(|v| v[0].clamp(-0.75, 0.65), &[x.clone()]);
    gc(|v| v[0].affine(-2.5, 0.3), &[x.clone()]);
}

#[test]
fn mish_gradient_matches_large_and_negative_inputs() {
    // Beyond softplus's linear threshold and deep in the negative tail.
    let x = t(&[-25.0, -8.0, 19.5, 21.0, 30.0], &[5]);
    gc(|v| v[0].mish(), &[x]);
}

#[test]
fn sums_and_means_over_axes_match_hand_values() {
    let x = t(&[1., 2., 3., 4., 5., 6.], &[2, 3]);
    assert_eq!(x.sum(&[0], false).unwrap().to_vec(), vec![5., 7., 9.]);
    assert_eq!(x.sum(&[1], true).unwrap().dims(), &[2, 1]);
    assert_eq!(x.sum(&[1], true).unwrap().to_vec(), vec![6., 15.]);
    assert_eq!(x.mean(&[0, 1], false).unwrap().to_vec(), vec![3.5]);
    assert_eq!(x.mean(&[0, 1], false).unwrap().dims(), &[] as &[usize]);
    assert_eq!(x.sum_all().unwrap().item().unwrap(), 21.0);
    assert_eq!(x.mean_all().unwrap().item().unwrap(), 3.5);
    assert_eq!(x.max(1, false).unwrap().to_vec(), vec![3., 6.]);
    assert_eq!(x.min(0, true).unwrap().to_vec(), vec![1., 2., 3.]);
    assert_eq!(x.argmax(0).unwrap(), vec![1, 1, 1]);
    assert_eq!(t(&[3., 1., 3.], &[3]).argmax(0).unwrap(), vec![0]);
    assert!(x.sum(&[2], false).is_err());
}

/// argmax over a middle axis against a per-position scan: the first maximum on ties, the first
/// NaN when there is one.
#[test]
fn argmax_over_any_axis_matches_a_per_position_scan() {
    let (outer, n, inner) = (3, 7, 5);
    let mut v: Vec<f32> = (0..outer * n * inner)
        .map(|k| ((k * 37 % 11) as f32) - 5.0)
        .collect();
    v[2 * n * inner + 3 * inner + 1] = f32::NAN;
    v[2 * n * inner + 5 * inner + 1] = f32::NAN;
    v[inner + 4] = 100.0;
    let x = t(&v, &[outer, n, inner]);
    let got = x.argmax(1).unwrap();
    for o in 0..outer {
        for i in 0..inner {
            let at = |j: usize| v[(o * n + j) * inner + i];
            let want = (0..n).position(|j| at(j).is_nan()).unwrap_or_else(|| {
                let m = (0..n).map(at).fold(f32::MIN, f32::max);
                (0..n).position(|j| at(j) == m).unwrap()
            });
            assert_eq!(got[o * inner + i], want, "o {o}, i {i}");
        }
    }
    assert_eq!(got[2 * inner + 1], 3, "the first NaN wins");
    assert_eq!(got[4], 1);
}

#[test]
fn reduction_gradients_match_finite_differences() {
    let x = randn(&[3, 4, 5], 3, 1.0);
    for axes in [&[0usize][..], &[1], &[2], &[0, 2], &[0, 1, 2]] {
        for keep in [false, true] {
            gc(|v| v[0].sum(axes, keep), &[x.clone()]);
            gc(|v| v[0].mean(axes, keep), &[x.clone()]);
        }
    }
    gc(|v| v[0].sum_all(), &[x.clone()]);
    gc(|v| v[0].mean_all(), &[x.clone()]);
    // Max: distinct values spaced ≥ 0.05 apart so h = 0.01 never changes the argmax.
    let vals: Vec<f32> = Rng::new(4)
        .permutation(60)
        .into_iter()
        .map(|i| i as f32 * 0.05)
        .collect();
    let y = Tensor::from_vec(vals, &[3, 4, 5]).unwrap();
    for axis in 0..3 {
        gc(|v| v[0].max(axis, false), &[y.clone()]);
        gc(|v| v[0].min(axis, true), &[y.clone()]);
    }
}

#[test]
fn matmul_values_and_batched_broadcast() {
    let a = t(&[1., 2., 3., 4., 5., 6.], &[2, 3]);
    let b = t(&[1., 0., 0., 1., 1., 1.], &[3, 2]);
    assert_eq!(a.matmul(&b).unwrap().to_vec(), vec![4., 5., 10., 11.]);
    // Batched A [2, 2, 3] against shared B [3, 2].
    let a2 = Tensor::concat(&[&a, &a.mul_scalar(2.0).unwrap()], 0)
        .unwrap()
        .reshape(&[2, 2, 3])
        .unwrap();
    assert_eq!(
        a2.matmul(&b).unwrap().to_vec(),
        vec![4., 5., 10., 11., 8., 10., 20., 22.]
    );
    // Shared A [2, 3] against batched B [2, 3, 2].
    let b2 = Tensor::stack(&[&b, &b.mul_scalar(-1.0).unwrap()], 0).unwrap();
    assert_eq!(
        a.matmul(&b2).unwrap().to_vec(),
        vec![4., 5., 10., 11., -4., -5., -10., -11.]
    );
    let e = a.matmul(&a).unwrap_err().to_string();
    assert_eq!(
        e,
        "matmul: [2, 3] × [2, 3]: inner dimensions 3 and 2 differ"
    );
}

#[test]
fn matmul_gradients_match_finite_differences_for_all_batch_layouts() {
    let cases: [(&[usize], &[usize]); 6] = [
        (&[3, 4], &[4, 5]),
        (&[2, 3, 4], &[4, 5]),
        (&[3, 4], &[2, 4, 5]),
        (&[2, 3, 4], &[2, 4, 5]),
        (&[2, 1, 3, 4], &[1, 3, 4, 2]),
        (&[1, 7], &[7, 1]),
    ];
    for (k, (sa, sb)) in cases.iter().enumerate() {
        let a = randn(sa, 30 + k as u64, 1.0);
        let b = randn(sb, 40 + k as u64, 1.0);
        gc(|v| v[0].matmul(&v[1]), &[a, b]);
    }
}

#[test]
fn large_matmul_matches_naive_product() {
    // 160³ is above the threshold where faer runs on both cores.
    let (m, k, n) = (160, 170, 150);
    let a = randn(&[m, k], 1, 1.0);
    let b = randn(&[k, n], 2, 1.0);
    let c = a.matmul(&b).unwrap();
    let (x, y) = (a.data(), b.data());
    let mut naive = vec![0.0f32; m * n];
    for i in 0..m {
        for j in 0..n {
            let mut s = 0.0f64;
            for p in 0..k {
                s += x[i * k + p] as f64 * y[p * n + j] as f64;
            }
            naive[i * n + j] = s as f32;
        }
    }
    assert_close(c.data(), &naive, 1e-4);
    // Same inputs, same thread count: bit-identical.
    assert!(a.matmul(&b).unwrap().bit_eq(&c));
}

#[test]
fn skinny_products_match_naive_sums_in_every_layout() {
    // Products with ≤ 16 rows or columns take the dot-product path; check it against f64 sums
    // for both orientations, transposed operands and odd inner sizes.
    let naive = |a: &Tensor, b: &Tensor| {
        let (m, k, n) = (a.dims()[0], a.dims()[1], b.dims()[1]);
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for p in 0..k {
                    s += a.data()[i * k + p] as f64 * b.data()[p * n + j] as f64;
                }
                c[i * n + j] = s as f32;
            }
        }
        c
    };
    for (m, k, n) in [
        (300usize, 701usize, 5usize),
        (3, 701, 300),
        (1, 1024, 1024),
        (16, 17, 16),
        (1, 3, 1),
    ] {
        let a = randn(&[m, k], 1, 1.0);
        let b = randn(&[k, n], 2, 1.0);
        assert_close(a.matmul(&b).unwrap().data(), &naive(&a, &b), 1e-4);
        // x·Wᵀ with W stored [n, k], as Linear does.
        let w = b.t().unwrap();
        assert_close(a.linear(&w, None).unwrap().data(), &naive(&a, &b), 1e-4);
    }
}

#[test]
fn linear_matches_matmul_plus_bias_and_its_gradients() {
    let x = randn(&[2, 3, 4], 5, 1.0);
    let w = randn(&[6, 4], 6, 1.0);
    let b = randn(&[6], 7, 1.0);
    let y = x.linear(&w, Some(&b)).unwrap();
    let r = x.matmul(&w.t().unwrap()).unwrap().add(&b).unwrap();
    assert_close(y.data(), r.data(), 1e-6);
    assert_eq!(y.dims(), &[2, 3, 6]);
    gc(
        |v| v[0].linear(&v[1], Some(&v[2])),
        &[x.clone(), w.clone(), b.clone()],
    );
    gc(|v| v[0].linear(&v[1], None), &[x.clone(), w.clone()]);
    let e = x.linear(&w.t().unwrap(), None).unwrap_err().to_string();
    assert!(
        e.starts_with("linear: input [2, 3, 4] does not fit weight [4, 6]"),
        "{e}"
    );
}

#[test]
fn layout_ops_move_values_as_expected() {
    let x = t(&[1., 2., 3., 4., 5., 6.], &[2, 3]);
    assert_eq!(x.t().unwrap().to_vec(), vec![1., 4., 2., 5., 3., 6.]);
    assert_eq!(x.reshape(&[3, 2]).unwrap().dims(), &[3, 2]);
    assert!(x.reshape(&[4, 2]).is_err());
    assert_eq!(x.narrow(1, 1, 2).unwrap().to_vec(), vec![2., 3., 5., 6.]);
    assert!(x.narrow(1, 2, 2).is_err());
    let parts = x.split(&[1, 2], 1).unwrap();
    assert_eq!(parts[0].to_vec(), vec![1., 4.]);
    assert_eq!(parts[1].to_vec(), vec![2., 3., 5., 6.]);
    assert_eq!(Tensor::concat(&[&x, &x], 0).unwrap().dims(), &[4, 3]);
    assert_eq!(
        Tensor::concat(&[&parts[1], &parts[0]], 1).unwrap().to_vec(),
        vec![2., 3., 1., 5., 6., 4.]
    );
    assert_eq!(Tensor::stack(&[&x, &x], 2).unwrap().dims(), &[2, 3, 2]);
    assert_eq!(
        x.index_select(1, &[2, 0, 2]).unwrap().to_vec(),
        vec![3., 1., 3., 6., 4., 6.]
    );
    assert_eq!(
        x.gather(1, &[2, 0, 1, 1], &[2, 2]).unwrap().to_vec(),
        vec![3., 1., 5., 5.]
    );
    let y = Tensor::arange(24).reshape(&[2, 3, 4]).unwrap();
    let p = y.permute(&[2, 0, 1]).unwrap();
    assert_eq!(p.dims(), &[4, 2, 3]);
    assert_eq!(&p.to_vec()[..6], &[0., 4., 8., 12., 16., 20.]);
    assert_eq!(
        t(&[1., 2.], &[2]).broadcast_to(&[3, 2]).unwrap().to_vec(),
        vec![1., 2., 1., 2., 1., 2.]
    );
    assert!(x.permute(&[0, 0]).is_err());
    assert!(x.index_select(0, &[2]).is_err());
}

#[test]
fn layout_gradients_match_finite_differences() {
    let x = randn(&[2, 3, 4], 8, 1.0);
    let z = randn(&[2, 2, 4], 9, 1.0);
    gc(|v| v[0].reshape(&[4, 6]), &[x.clone()]);
    gc(|v| v[0].permute(&[2, 0, 1]), &[x.clone()]);
    gc(|v| v[0].transpose(0, 2), &[x.clone()]);
    gc(
        |v| Tensor::concat(&[&v[0], &v[1]], 1),
        &[x.clone(), z.clone()],
    );
    gc(
        |v| Tensor::stack(&[&v[0], &v[0].mul_scalar(2.0)?], 1),
        &[x.clone()],
    );
    gc(|v| v[0].narrow(2, 1, 2), &[x.clone()]);
    gc(|v| Ok(v[0].split(&[1, 3], 2)?.remove(1)), &[x.clone()]);
    gc(|v| v[0].index_select(1, &[2, 0, 2, 1]), &[x.clone()]);
    let idx: Vec<usize> = (0..2 * 3 * 2).map(|i| (i * 7) % 4).collect();
    gc(|v| v[0].gather(2, &idx, &[2, 3, 2]), &[x.clone()]);
    gc(|v| v[0].broadcast_to(&[3, 2, 3, 4]), &[x.clone()]);
    gc(
        |v| v[0].unsqueeze(1)?.squeeze(1)?.flatten_from(1),
        &[x.clone()],
    );
}

#[test]
fn softmax_values_match_hand_computation_and_rows_sum_to_one() {
    let x = t(&[1., 2., 3.], &[1, 3]);
    // e^(x − 3) / Σ: [0.0900306, 0.2447285, 0.6652410].
    assert_close(
        &x.softmax(1).unwrap().to_vec(),
        &[0.090_030_6, 0.244_728_5, 0.665_241],
        1e-6,
    );
    assert_close(
        &x.log_softmax(1).unwrap().to_vec(),
        &[-2.407_606, -1.407_606, -0.407_606],
        1e-6,
    );
    let big = t(&[1000., 1001., -1000.], &[3]);
    let s = big.softmax(0).unwrap();
    assert!(s.all_finite());
    assert_close(&[s.sum_all().unwrap().item().unwrap()], &[1.0], 1e-6);
}

#[test]
fn softmax_gradients_match_finite_differences_on_every_axis() {
    let x = randn(&[2, 3, 4], 11, 1.5);
    for axis in 0..3 {
        gc(|v| v[0].softmax(axis), &[x.clone()]);
        gc(|v| v[0].log_softmax(axis), &[x.clone()]);
    }
}

#[test]
fn losses_match_hand_values_and_gradients() {
    let p = t(&[1., 2., 4.], &[3]);
    let q = t(&[0., 2., 1.], &[3]);
    // (1 + 0 + 9)/3 and (1 + 0 + 3)/3.
    assert_close(
        &[p.mse_loss(&q).unwrap().item().unwrap()],
        &[10.0 / 3.0],
        1e-6,
    );
    assert_close(
        &[p.l1_loss(&q).unwrap().item().unwrap()],
        &[4.0 / 3.0],
        1e-6,
    );
    assert!(p.mse_loss(&t(&[1.], &[1])).is_err());
    let a = randn(&[3, 5], 12, 1.0);
    let b = randn(&[3, 5], 13, 1.0);
    gc(|v| v[0].mse_loss(&v[1]), &[a.clone(), b.clone()]);
    gc(|v| v[0].l1_loss(&v[1]), &[a, b]);
}

#[test]
fn dropout_keeps_expectation_and_is_reproducible() {
    let x = Tensor::ones(&[10_000]).unwrap();
    let y = x.dropout(0.3, &mut Rng::new(5)).unwrap();
    let kept = y.data().iter().filter(|&&v| v != 0.0).count();
    // Binomial(10000, 0.7): mean 7000, sd ≈ 46.
    assert!((kept as i64 - 7000).abs() < 300, "{kept}");
    assert!(
        y.data()
            .iter()
            .all(|&v| v == 0.0 || (v - 1.0 / 0.7).abs() < 1e-6)
    );
    assert!(y.bit_eq(&x.dropout(0.3, &mut Rng::new(5)).unwrap()));
    assert!(x.dropout(1.5, &mut Rng::new(5)).is_err());
    let z = randn(&[4, 5], 14, 1.0);
    gc(|v| v[0].dropout(0.5, &mut Rng::new(6)), &[z]);
}
