use super::*;

#[test]
fn conv1d_matches_hand_worked_example() {
    let x = t(&[1., 2., 3., 4.], &[1, 1, 4]);
    let w = t(&[1., 0., -1.], &[1, 1, 3]);
    // y[l] = x[l−1] − x[l+1] with zero padding.
    assert_eq!(
        x.conv1d(&w, None, 1, 1).unwrap().to_vec(),
        vec![-2., -2., -2., 3.]
    );
    assert_eq!(x.conv1d(&w, None, 2, 1).unwrap().to_vec(), vec![-2., -2.]);
    let b = t(&[10.], &[1]);
    assert_eq!(x.conv1d(&w, Some(&b), 1, 0).unwrap().to_vec(), vec![8., 8.]);
    let e = x
        .conv1d(&t(&[1.; 6], &[1, 2, 3]), None, 1, 0)
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("conv1d: input [1, 1, 4] and weight [1, 2, 3] do not fit"),
        "{e}"
    );
}

#[test]
fn conv_transpose1d_matches_hand_worked_example() {
    let x = t(&[1., 2.], &[1, 1, 2]);
    let w = t(&[1., 2., 3.], &[1, 1, 3]);
    // Each input scatters x·w at stride 2: [1,2,3,0,0] + [0,0,2,4,6].
    assert_eq!(
        x.conv_transpose1d(&w, None, 2, 0, 0).unwrap().to_vec(),
        vec![1., 2., 5., 4., 6.]
    );
    assert_eq!(
        x.conv_transpose1d(&w, None, 2, 1, 0).unwrap().to_vec(),
        vec![2., 5., 4.]
    );
    assert_eq!(
        x.conv_transpose1d(&w, None, 2, 1, 1).unwrap().to_vec(),
        vec![2., 5., 4., 6.]
    );
    // The U-Net upsampler (k 4, s 2, p 1) doubles the length.
    let y = Tensor::zeros(&[2, 3, 8]).unwrap();
    let wu = Tensor::zeros(&[3, 5, 4]).unwrap();
    assert_eq!(
        y.conv_transpose1d(&wu, None, 2, 1, 0).unwrap().dims(),
        &[2, 5, 16]
    );
}

#[test]
fn conv2d_matches_hand_worked_example() {
    let x = Tensor::arange(9).reshape(&[1, 1, 3, 3]).unwrap();
    let w = Tensor::ones(&[1, 1, 2, 2]).unwrap();
    assert_eq!(
        x.conv2d(&w, None, 1, 0).unwrap().to_vec(),
        vec![8., 12., 20., 24.]
    );
    // Padding 1, stride 2, kernel k = arange(9): windows centred at (0,0), (0,2), (2,0), (2,2).
    // At (0,0) only kernel rows/cols 1–2 see the image: 0·4 + 1·5 + 3·7 + 4·8 = 58; at (0,2):
    // 1·3 + 2·4 + 4·6 + 5·7 = 70; by symmetry 70 and 58 for the bottom row.
    let w3 = Tensor::arange(9).reshape(&[1, 1, 3, 3]).unwrap();
    assert_eq!(
        x.conv2d(&w3, None, 2, 1).unwrap().to_vec(),
        vec![58., 70., 70., 58.]
    );
    // Two output channels and a bias.
    let w2 = Tensor::concat(&[&w, &w.neg().unwrap()], 0).unwrap();
    let b = t(&[1., 2.], &[2]);
    assert_eq!(
        x.conv2d(&w2, Some(&b), 1, 0).unwrap().to_vec(),
        vec![9., 13., 21., 25., -6., -10., -18., -22.]
    );
}

#[test]
fn conv_gradients_match_finite_differences_for_odd_shapes() {
    for (k, (l, kk, s, p)) in [
        (9usize, 5usize, 1usize, 2usize),
        (7, 3, 2, 1),
        (6, 1, 1, 0),
        (5, 4, 3, 2),
    ]
    .into_iter()
    .enumerate()
    {
        let x = randn(&[2, 3, l], 50 + k as u64, 1.0);
        let w = randn(&[4, 3, kk], 60 + k as u64, 0.5);
        let b = randn(&[4], 70 + k as u64, 1.0);
        gc(
            |v| v[0].conv1d(&v[1], Some(&v[2]), s, p),
            &[x.clone(), w.clone(), b.clone()],
        );
    }
    for (k, (h, w_, kk, s, p)) in [
        (5usize, 6usize, 3usize, 1usize, 1usize),
        (7, 5, 3, 2, 1),
        (6, 6, 1, 2, 0),
        (4, 5, 2, 1, 0),
    ]
    .into_iter()
    .enumerate()
    {
        let x = randn(&[2, 3, h, w_], 80 + k as u64, 1.0);
        let w = randn(&[2, 3, kk, kk], 90 + k as u64, 0.5);
        let b = randn(&[2], 100 + k as u64, 1.0);
        gc(
            |v| v[0].conv2d(&v[1], Some(&v[2]), s, p),
            &[x.clone(), w.clone(), b.clone()],
        );
        gc(|v| v[0].conv2d(&v[1], None, s, p), &[x.clone(), w.clone()]);
    }
    for (k, (l, kk, s, p, op)) in [
        (5usize, 4usize, 2usize, 1usize, 0usize),
        (4, 3, 2, 0, 1),
        (3, 3, 1, 1, 0),
        (6, 5, 3, 2, 2),
    ]
    .into_iter()
    .enumerate()
    {
        let x = randn(&[2, 3, l], 110 + k as u64, 1.0);
        let w = randn(&[3, 4, kk], 120 + k as u64, 0.5);
        let b = randn(&[4], 130 + k as u64, 1.0);
        gc(
            |v| v[0].conv_transpose1d(&v[1], Some(&v[2]), s, p, op),
            &[x.clone(), w.clone(), b.clone()],
        );
    }
}

#[test]
fn conv_transpose1d_is_the_adjoint_of_conv1d() {
    // ⟨conv1d(x, w), y⟩ = ⟨x, conv_transpose1d(y, w)⟩ for the same weight (viewed [O, C, K] as
    // conv weight, [Cin = O, Cout = C, K] as transposed-conv weight).
    let x = randn(&[2, 3, 11], 1, 1.0);
    let w = randn(&[4, 3, 5], 2, 1.0);
    let cx = x.conv1d(&w, None, 2, 2).unwrap();
    let y = randn(cx.dims(), 3, 1.0);
    let lhs = cx.mul(&y).unwrap().sum_all().unwrap().item().unwrap();
    let ty = y.conv_transpose1d(&w, None, 2, 2, 0).unwrap();
    assert_eq!(ty.dims(), x.dims());
    let rhs = x.mul(&ty).unwrap().sum_all().unwrap().item().unwrap();
    assert!(
        (lhs - rhs).abs() < 1e-4 * (1.0 + lhs.abs()),
        "{lhs} vs {rhs}"
    );
}

#[test]
fn large_conv2d_matches_direct_summation_and_is_reproducible() {
    // Big enough to take the multi-threaded im2col/col2im and GEMM paths.
    let x = randn(&[4, 16, 21, 21], 4, 1.0);
    let w = randn(&[32, 16, 3, 3], 5, 0.2);
    let y = x.conv2d(&w, None, 2, 1).unwrap();
    let (xd, wd, yd) = (x.data(), w.data(), y.data());
    let (ho, wo) = (11usize, 11usize);
    for &(b, o, i, j) in &[
        (0usize, 0usize, 0usize, 0usize),
        (3, 31, 10, 10),
        (1, 7, 5, 3),
        (2, 12, 0, 10),
    ] {
        let mut s = 0.0f64;
        for c in 0..16 {
            for di in 0..3 {
                for dj in 0..3 {
                    let (yy, xx) = ((i * 2 + di) as isize - 1, (j * 2 + dj) as isize - 1);
                    if yy < 0 || xx < 0 || yy >= 21 || xx >= 21 {
                        continue;
                    }
                    s += xd[((b * 16 + c) * 21 + yy as usize) * 21 + xx as usize] as f64
                        * wd[((o * 16 + c) * 3 + di) * 3 + dj] as f64;
                }
            }
        }
        let got = yd[((b * 32 + o) * ho + i) * wo + j];
        assert!(
            (got as f64 - s).abs() < 1e-4,
            "({b},{o},{i},{j}): {got} vs {s}"
        );
    }
    let xg = x.with_grad();
    let wg = w.with_grad();
    let run = || {
        let g = crate::testing::sum_of_squares_gradients(&xg.conv2d(&wg, None, 2, 1).unwrap());
        (g.wrt(&xg).unwrap().clone(), g.wrt(&wg).unwrap().clone())
    };
    let (a1, b1) = run();
    let (a2, b2) = run();
    assert!(a1.bit_eq(&a2) && b1.bit_eq(&b2));
}

#[test]
fn pooling_matches_hand_values_and_gradients() {
    let x = Tensor::arange(16).reshape(&[1, 1, 4, 4]).unwrap();
    assert_eq!(
        x.max_pool2d(2, 2, 0).unwrap().to_vec(),
        vec![5., 7., 13., 15.]
    );
    // ResNet stem pool: 3×3, stride 2, padding 1 on 4×4 → 2×2.
    assert_eq!(
        x.max_pool2d(3, 2, 1).unwrap().to_vec(),
        vec![5., 7., 13., 15.]
    );
    assert_eq!(x.global_avg_pool2d().unwrap().to_vec(), vec![7.5]);
    assert!(x.max_pool2d(3, 2, 2).is_err());
    let vals: Vec<f32> = Rng::new(7)
        .permutation(2 * 3 * 5 * 6)
        .into_iter()
        .map(|i| i as f32 * 0.05)
        .collect();
    let y = Tensor::from_vec(vals, &[2, 3, 5, 6]).unwrap();
    gc(|v| v[0].max_pool2d(3, 2, 1), &[y.clone()]);
    gc(|v| v[0].max_pool2d(2, 1, 0), &[y.clone()]);
    gc(|v| v[0].global_avg_pool2d(), &[y.clone()]);
}

#[test]
fn norms_match_hand_worked_values() {
    let x = t(&[1., 2., 3., 4.], &[1, 2, 2]);
    // One group over all four values: mean 2.5, biased variance 1.25.
    let inv = 1.0 / (1.25f32 + 1e-5).sqrt();
    let want: Vec<f32> = [-1.5, -0.5, 0.5, 1.5].iter().map(|d| d * inv).collect();
    assert_close(
        &x.group_norm(1, None, None, 1e-5).unwrap().to_vec(),
        &want,
        1e-6,
    );
    // Two groups (one channel each): rows [1, 2] and [3, 4] → ±0.5/√(0.25 + ε).
    let i2 = 0.5 / (0.25f32 + 1e-5).sqrt();
    assert_close(
        &x.group_norm(2, None, None, 1e-5).unwrap().to_vec(),
        &[-i2, i2, -i2, i2],
        1e-6,
    );
    assert_close(
        &x.layer_norm(&[2], None, None, 1e-5).unwrap().to_vec(),
        &[-i2, i2, -i2, i2],
        1e-6,
    );
    assert_close(
        &x.layer_norm(&[2, 2], None, None, 1e-5).unwrap().to_vec(),
        &want,
        1e-6,
    );
    let w = t(&[2., 3.], &[2]);
    let b = t(&[1., -1.], &[2]);
    assert_close(
        &x.layer_norm(&[2], Some(&w), Some(&b), 1e-5)
            .unwrap()
            .to_vec(),
        &[1. - 2. * i2, -1. + 3. * i2, 1. - 2. * i2, -1. + 3. * i2],
        1e-6,
    );
    // Batch norm on [B=2, C=1, 2]: statistics over all four values; unbiased var = 5/3.
    let xb = t(&[1., 2., 3., 4.], &[2, 1, 2]);
    let out = xb.batch_norm_train(None, None, 1e-5).unwrap();
    assert_close(&out.output.to_vec(), &want, 1e-6);
    assert_close(&out.mean, &[2.5], 1e-7);
    assert_close(&out.var_unbiased, &[5.0 / 3.0], 1e-6);
    let ev = xb
        .batch_norm_eval(
            &t(&[1.], &[1]),
            &t(&[4.], &[1]),
            Some(&t(&[2.], &[1])),
            Some(&t(&[0.5], &[1])),
            0.0,
        )
        .unwrap();
    assert_close(&ev.to_vec(), &[0.5, 1.5, 2.5, 3.5], 1e-6);
    assert!(x.group_norm(3, None, None, 1e-5).is_err());
    assert!(
        t(&[1.], &[1, 1, 1])
            .batch_norm_train(None, None, 1e-5)
            .is_err()
    );
}

#[test]
fn norm_gradients_match_finite_differences() {
    let x = randn(&[3, 4, 5], 140, 1.0);
    let w5 = randn(&[5], 141, 1.0);
    let b5 = randn(&[5], 142, 1.0);
    gc(
        |v| v[0].layer_norm(&[5], Some(&v[1]), Some(&v[2]), 1e-5),
        &[x.clone(), w5.clone(), b5.clone()],
    );
    gc(|v| v[0].layer_norm(&[4, 5], None, None, 1e-5), &[x.clone()]);
    let w4 = randn(&[4], 143, 1.0);
    let b4 = randn(&[4], 144, 1.0);
    gc(
        |v| v[0].group_norm(2, Some(&v[1]), Some(&v[2]), 1e-5),
        &[x.clone(), w4.clone(), b4.clone()],
    );
    gc(
        |v| v[0].group_norm(4, None, Some(&v[1]), 1e-5),
        &[x.clone(), b4.clone()],
    );
    let x4 = randn(&[3, 4, 2, 3], 145, 1.0);
    gc(
        |v| {
            Ok(v[0]
                .batch_norm_train(Some(&v[1]), Some(&v[2]), 1e-5)?
                .output)
        },
        &[x4.clone(), w4.clone(), b4.clone()],
    );
    let m = randn(&[4], 146, 1.0);
    let var = randn(&[4], 147, 1.0)
        .abs()
        .unwrap()
        .add_scalar(0.5)
        .unwrap();
    gc(
        |v| v[0].batch_norm_eval(&m, &var, Some(&v[1]), Some(&v[2]), 1e-5),
        &[x4.clone(), w4.clone(), b4.clone()],
    );
}

/// Σ r ⊙ conv(x, w, b) and its gradients with respect to x, w and b.
fn conv1d_grads(
    f: impl Fn(&Tensor, &Tensor, &Tensor) -> Tensor,
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
) -> (Vec<f32>, Vec<Vec<f32>>) {
    let (x, w, b) = (x.with_grad(), w.with_grad(), b.with_grad());
    let y = f(&x, &w, &b);
    let r = randn(y.dims(), 77, 1.0);
    let g = y.mul(&r).unwrap().sum_all().unwrap().backward().unwrap();
    (
        y.to_vec(),
        [&x, &w, &b]
            .iter()
            .map(|t| g.wrt(t).unwrap().to_vec())
            .collect(),
    )
}

#[test]
fn conv1d_channels_last_matches_channels_first() {
    // The U-Net's shapes (kernel 5, padding 2; the stride-2 downsampling conv) and odd ones.
    for (b, c, l, o, k, s, p) in [
        (64, 10, 16, 32, 5, 1, 2),
        (32, 24, 8, 12, 3, 2, 1),
        (30, 5, 17, 7, 4, 3, 0),
        (2, 3, 70, 4, 5, 1, 4),
    ] {
        let x = randn(&[b, c, l], 1, 1.0);
        let w = randn(&[o, c, k], 2, 0.3);
        let bias = randn(&[o], 3, 0.3);
        let lo = (l + 2 * p - k) / s + 1;
        assert!(
            crate::ops::conv1d_cl::applies(b, lo),
            "{b}×{lo} must take the new path"
        );
        let (ya, ga) = conv1d_grads(
            |x, w, bb| x.conv1d(w, Some(bb), s, p).unwrap(),
            &x,
            &w,
            &bias,
        );
        let (yb, gb) = conv1d_grads(
            |x, w, bb| x.conv1d_channels_first(w, Some(bb), s, p),
            &x,
            &w,
            &bias,
        );
        assert_close(&ya, &yb, 1e-5);
        for (k, (u, v)) in ga.iter().zip(&gb).enumerate() {
            assert_close(u, v, 1e-4);
            assert!(u.iter().any(|&e| e != 0.0), "gradient {k} is all zero");
        }
    }
}

#[test]
fn conv1d_channels_last_gradients_match_finite_differences() {
    // b·lo = 2·64 = 128 output positions: the smallest batch on the channels-last path.
    let x = randn(&[2, 3, 64], 5, 1.0);
    let w = randn(&[4, 3, 5], 6, 0.3);
    let bias = randn(&[4], 7, 0.3);
    assert!(crate::ops::conv1d_cl::applies(2, 64));
    gc(|v| v[0].conv1d(&v[1], Some(&v[2]), 1, 2), &[x, w, bias]);
}

#[test]
fn conv1d_channels_last_is_identical_on_one_and_two_threads() {
    let x = randn(&[64, 64, 16], 8, 1.0);
    let w = randn(&[128, 64, 5], 9, 0.1);
    let bias = randn(&[128], 10, 0.1);
    let run = |threads: usize| {
        super::with_threads(threads, || {
            conv1d_grads(
                |x, w, bb| x.conv1d(w, Some(bb), 1, 2).unwrap(),
                &x,
                &w,
                &bias,
            )
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn im2col_conv2d_forward_and_input_gradient_do_not_depend_on_the_thread_count() {
    // 512 → 512 channels on 3×3 maps, 32 images (ResNet-18's last stage at 84 px): the
    // im2col + GEMM path (above the lane kernels' weight limit, below Winograd's map size).
    // One thread runs the batch as one chunk, two threads as one chunk of 16 images each:
    // the same per-output sums.
    let x = randn(&[32, 512, 3, 3], 150, 1.0).with_grad();
    let w = randn(&[512, 512, 3, 3], 151, 0.02).with_grad();
    let r = randn(&[32, 512, 3, 3], 152, 1.0);
    let g = crate::ops::conv2d_winograd::tests::geom_of(32, 512, 3, 3);
    assert!(!crate::ops::conv2d_lanes::applies(&g, 512));
    assert!(!crate::ops::conv2d_direct::applies(&g, 512));
    assert!(!crate::ops::conv2d_winograd::applies(&g, 512));
    let run = |threads: usize| {
        super::with_threads(threads, || {
            let y = x.conv2d(&w, None, 1, 1).unwrap();
            let g = y.mul(&r).unwrap().sum_all().unwrap().backward().unwrap();
            (y.to_vec(), g.wrt(&x).unwrap().to_vec())
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn direct_conv2d_path_gradients_match_finite_differences() {
    // 16 channels on an 8×8 map take the direct stride-1 kernels (ops/conv2d_direct.rs). The
    // op is linear, so the finite differences' error is f32 rounding of the projected output
    // (≈ 6e-8·|Σ r·y| / h): small weights keep that sum, and the error, well below atol.
    let x = randn(&[1, 16, 8, 8], 140, 0.5);
    let w = randn(&[16, 16, 3, 3], 141, 0.05);
    let b = randn(&[16], 142, 1.0);
    gc(
        |v| v[0].conv2d(&v[1], Some(&v[2]), 1, 1),
        &[x.clone(), w.clone(), b.clone()],
    );
}

#[test]
fn direct_conv2d_whole_vector_rows_and_polyphase_stem_match_finite_differences() {
    // A 16×16 map: the direct kernels write whole-vector output rows straight into the
    // layer's planes (no extended grid), forward, input gradient and weight gradient alike.
    // Both are linear in each input: no truncation error, and a larger step than the default
    // shrinks the forward pass's rounding over their 4 096 outputs (as in the Winograd test).
    let cfg = || crate::gradcheck::GradCheck {
        step: 0.25,
        ..Default::default()
    };
    let check = |f: fn(&[Tensor]) -> crate::Result<Tensor>, inputs: &[Tensor]| {
        crate::gradcheck::check_gradients(f, inputs, cfg()).unwrap()
    };
    let x = randn(&[1, 16, 16, 16], 143, 0.5);
    let w = randn(&[16, 16, 3, 3], 144, 0.05);
    let b = randn(&[16], 145, 1.0);
    check(|v| v[0].conv2d(&v[1], Some(&v[2]), 1, 1), &[x, w, b]);
    // The ResNet stem's shape (7×7, stride 2, padding 3, 3 channels) on 32 px: polyphase, only
    // the 147 taps that carry a weight, the forward pass's polyphase input kept for the weight
    // gradient.
    let x = randn(&[1, 3, 32, 32], 146, 0.5);
    let w = randn(&[16, 3, 7, 7], 147, 0.05);
    let b = randn(&[16], 148, 1.0);
    check(|v| v[0].conv2d(&v[1], Some(&v[2]), 2, 3), &[x, w, b]);
}

#[test]
fn batch_norm_relu_is_batch_norm_then_relu() {
    // Plane sizes that hit the lane sums' remainder (5·3 = 15) and a large parallel case.
    for (k, dims) in [vec![3usize, 4, 5, 3], vec![16, 16, 16, 16]]
        .into_iter()
        .enumerate()
    {
        let c = dims[1];
        let x = randn(&dims, 150 + k as u64, 1.0).with_grad();
        let w = randn(&[c], 160 + k as u64, 1.0).with_grad();
        let b = randn(&[c], 170 + k as u64, 0.5).with_grad();
        let fused = x.batch_norm_train_relu(Some(&w), Some(&b), 1e-5).unwrap();
        let plain = x.batch_norm_train(Some(&w), Some(&b), 1e-5).unwrap();
        let chain = plain.output.relu().unwrap();
        assert!(fused.output.bit_eq(&chain), "{dims:?}: forward");
        assert_eq!(fused.mean, plain.mean, "{dims:?}: batch mean");
        assert_eq!(
            fused.var_unbiased, plain.var_unbiased,
            "{dims:?}: batch variance"
        );
        // Some outputs are clipped (β is random), so the mask matters.
        assert!(chain.to_vec().contains(&0.0));
        let r = randn(&dims, 180 + k as u64, 1.0);
        let gf = fused
            .output
            .mul(&r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let gc_ = chain
            .mul(&r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        // Equal as numbers: every non-zero value bit for bit; a zero may differ in sign (the
        // unfused ReLU passes g·0, which is −0 for negative g, where the fused op passes 0).
        for (what, t) in [("x", &x), ("weight", &w), ("bias", &b)] {
            let (p, q) = (gf.wrt(t).unwrap(), gc_.wrt(t).unwrap());
            assert_eq!(p.to_vec(), q.to_vec(), "{dims:?}: gradient of {what}");
        }
    }
    let x4 = randn(&[3, 4, 2, 3], 190, 1.0);
    let w4 = randn(&[4], 191, 1.0);
    let b4 = randn(&[4], 192, 0.3);
    gc(
        |v| {
            Ok(v[0]
                .batch_norm_train_relu(Some(&v[1]), Some(&v[2]), 1e-5)?
                .output)
        },
        &[x4, w4, b4],
    );
}

#[test]
fn add_relu_is_add_then_relu() {
    for (k, dims) in [vec![3usize, 5], vec![4, 16, 32, 32]]
        .into_iter()
        .enumerate()
    {
        let a = randn(&dims, 200 + k as u64, 1.0).with_grad();
        let b = randn(&dims, 210 + k as u64, 1.0).with_grad();
        let fused = a.add_relu(&b).unwrap();
        let chain = a.add(&b).unwrap().relu().unwrap();
        assert!(fused.bit_eq(&chain), "{dims:?}: forward");
        let r = randn(&dims, 220 + k as u64, 1.0);
        let gf = fused
            .mul(&r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let gu = chain
            .mul(&r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        // Equal as numbers (a zero may differ in sign: the unfused ReLU passes g·0).
        for (what, t) in [("a", &a), ("b", &b)] {
            assert_eq!(
                gf.wrt(t).unwrap().to_vec(),
                gu.wrt(t).unwrap().to_vec(),
                "{dims:?}: gradient of {what}"
            );
        }
    }
    let (a, b) = (randn(&[2, 3], 230, 1.0), randn(&[2, 3], 231, 1.0));
    gc(|v| v[0].add_relu(&v[1]), &[a.clone(), b]);
    let e = a.add_relu(&randn(&[3], 232, 1.0)).unwrap_err().to_string();
    assert!(
        e.contains("add_relu") && e.contains("does not broadcast"),
        "{e}"
    );
}

#[test]
fn winograd_conv2d_gradients_match_finite_differences() {
    // A batch of sixteen 32-channel 4×4 maps, 3×3 / stride 1 / padding 1: the geometry the
    // Winograd F(2×2, 3×3) kernels take (ops/conv2d_winograd.rs), checked through the public
    // op for the input, weight and bias gradients.
    assert!(crate::conv2d_winograd(), "Winograd kernels on by default");
    let x = randn(&[16, 32, 4, 4], 401, 1.0);
    let w = randn(&[16, 32, 3, 3], 402, 0.2);
    let b = randn(&[16], 403, 0.5);
    // The op is linear in each input, so the differences have no truncation error and a
    // larger step only shrinks the forward pass's rounding (≈ 1e-7·|L|/h with |L| ≈ 10² over
    // 4 096 outputs: ≈ 1e-3 at the default h = 0.01, above the default tolerance).
    let cfg = crate::gradcheck::GradCheck {
        step: 0.25,
        ..Default::default()
    };
    crate::gradcheck::check_gradients(|v| v[0].conv2d(&v[1], Some(&v[2]), 1, 1), &[x, w, b], cfg)
        .unwrap();
}
