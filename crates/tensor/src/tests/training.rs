//! End-to-end: small models learn toy problems through the whole chain (ops, autodiff,
//! layers, AdamW).

use super::*;
use crate::ParamStore;
use crate::nn::*;
use crate::optim::{AdamW, AdamWConfig};

#[test]
fn tiny_mlp_learns_xor_like_regression_loss_falls_100x() {
    let store = ParamStore::new(7);
    let vb = store.root();
    let mlp = Sequential::new()
        .add(Linear::new(&vb.pp(0), 2, 32).unwrap())
        .add(Activation::Mish)
        .add(Linear::new(&vb.pp(2), 32, 1).unwrap());
    let mut rng = Rng::new(3);
    let x = Tensor::rand_uniform(&[128, 2], -1.0, 1.0, &mut rng).unwrap();
    // Target x₀·x₁ (an XOR-like saddle), not linearly solvable.
    let y: Vec<f32> = x.data().chunks(2).map(|p| p[0] * p[1]).collect();
    let y = Tensor::from_vec(y, &[128, 1]).unwrap();
    let mut opt = AdamW::new(
        store.trainable(),
        AdamWConfig {
            lr: 1e-2,
            weight_decay: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    let mut first = 0.0;
    let mut last = 0.0;
    for step in 0..400 {
        let loss = mlp
            .forward_t(&x, Mode::Train)
            .unwrap()
            .mse_loss(&y)
            .unwrap();
        if step == 0 {
            first = loss.item().unwrap();
        }
        last = loss.item().unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
    }
    assert!(last < first / 100.0, "loss {first} → {last}");
}

#[test]
fn tiny_cnn_learns_to_classify_bar_orientation_loss_falls_20x() {
    // 8×8 images with a horizontal or a vertical bar at a random place, plus noise.
    let mut rng = Rng::new(11);
    let n = 64;
    let mut imgs = vec![0.0f32; n * 64];
    let mut labels = vec![0.0f32; n * 2];
    for i in 0..n {
        let vertical = i % 2 == 0;
        let pos = rng.int_range(1, 7);
        for k in 0..8 {
            let (r, c) = if vertical { (k, pos) } else { (pos, k) };
            imgs[i * 64 + r * 8 + c] = 1.0;
        }
        for v in &mut imgs[i * 64..(i + 1) * 64] {
            *v += 0.1 * rng.normal();
        }
        labels[i * 2 + usize::from(vertical)] = 1.0;
    }
    let x = Tensor::from_vec(imgs, &[n, 1, 8, 8]).unwrap();
    let target = Tensor::from_vec(labels, &[n, 2]).unwrap();
    let store = ParamStore::new(5);
    let vb = store.root();
    let conv1 = Conv2d::new(
        &vb.pp("conv1"),
        1,
        8,
        3,
        ConvConfig {
            padding: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let bn = BatchNorm2d::new(&vb.pp("bn"), 8).unwrap();
    let conv2 = Conv2d::new(
        &vb.pp("conv2"),
        8,
        8,
        3,
        ConvConfig {
            stride: 2,
            padding: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let fc = Linear::new(&vb.pp("fc"), 8, 2).unwrap();
    let forward = |mode: Mode| -> crate::Result<Tensor> {
        let h = bn
            .forward_t(&conv1.forward(&x)?, mode)?
            .relu()?
            .max_pool2d(2, 2, 0)?;
        let h = conv2.forward(&h)?.relu()?.global_avg_pool2d()?;
        fc.forward(&h)?.log_softmax(1)
    };
    let nll = |logp: &Tensor| logp.mul(&target)?.sum_all()?.mul_scalar(-1.0 / n as f32);
    let mut opt = AdamW::new(
        store.trainable(),
        AdamWConfig {
            lr: 2e-2,
            weight_decay: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    let first = nll(&forward(Mode::Train).unwrap()).unwrap().item().unwrap();
    for _ in 0..150 {
        let loss = nll(&forward(Mode::Train).unwrap()).unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
    }
    let last = nll(&forward(Mode::Eval).unwrap()).unwrap().item().unwrap();
    assert!(last < first / 20.0, "loss {first} → {last}");
    let pred = forward(Mode::Eval).unwrap().argmax(1).unwrap();
    let correct = pred
        .iter()
        .enumerate()
        .filter(|(i, p)| **p == usize::from(i % 2 == 0))
        .count();
    assert_eq!(correct, n);
}

#[test]
fn training_is_bit_identical_for_the_same_seed() {
    let run = || {
        let store = ParamStore::new(21);
        let vb = store.root();
        let c = Conv1d::new(
            &vb.pp("c"),
            2,
            4,
            3,
            ConvConfig {
                padding: 1,
                ..Default::default()
            },
        )
        .unwrap();
        let g = GroupNorm::new(&vb.pp("g"), 2, 4).unwrap();
        let x = Tensor::randn(&[3, 2, 6], &mut Rng::new(1)).unwrap();
        let mut opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
        for _ in 0..5 {
            let h = g.forward(&c.forward(&x).unwrap()).unwrap();
            let loss = mean_square(&h.mish().unwrap());
            opt.step(&loss.backward().unwrap()).unwrap();
        }
        store
            .all()
            .into_iter()
            .map(|p| p.detached())
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(), run());
    for (x, y) in a.iter().zip(&b) {
        assert!(x.bit_eq(y));
    }
}
