use super::*;
use crate::nn::*;
use crate::{Init, ParamKind, ParamStore, no_grad};

/// A biased convolution with `stride` and `padding`.
fn strided(stride: usize, padding: usize) -> ConvConfig {
    ConvConfig {
        stride,
        padding,
        bias: true,
    }
}

#[test]
fn layer_parameter_names_follow_pytorch_state_dicts() {
    let store = ParamStore::new(0);
    let vb = store.root();
    Conv1d::new(&vb.pp("c1"), 2, 3, 5, ConvConfig::default()).unwrap();
    ConvTranspose1d::new(&vb.pp("up"), 3, 2, 4, strided(2, 1), 0).unwrap();
    LayerNorm::new(&vb.pp("ln"), 4).unwrap();
    GroupNorm::new(&vb.pp("gn"), 2, 4).unwrap();
    BatchNorm2d::new(&vb.pp("bn"), 4).unwrap();
    assert_eq!(
        store.names(),
        [
            "c1.weight",
            "c1.bias",
            "up.weight",
            "up.bias",
            "ln.weight",
            "ln.bias",
            "gn.weight",
            "gn.bias",
            "bn.weight",
            "bn.bias",
            "bn.running_mean",
            "bn.running_var",
            "bn.num_batches_tracked"
        ]
    );
    assert_eq!(store.get("up.weight").unwrap().shape(), &[3, 2, 4]);
    assert_eq!(
        store.get("bn.running_var").unwrap().kind(),
        ParamKind::Buffer
    );
    assert!(store.get("bn.num_batches_tracked").unwrap().is_integer());
}

#[test]
fn default_initialisation_bounds_match_pytorch() {
    let store = ParamStore::new(1);
    let vb = store.root();
    let fc = Linear::new(&vb.pp("fc"), 64, 300).unwrap();
    let conv = Conv1d::new(&vb.pp("conv"), 8, 300, 5, ConvConfig::default()).unwrap();
    let up = ConvTranspose1d::new(&vb.pp("up"), 16, 300, 4, strided(2, 1), 0).unwrap();
    // Linear/Conv: U(±1/√fan_in) for weight and bias; ConvTranspose: fan_in = Cout·K = 1200.
    for (p, fan_in) in [
        (fc.weight(), 64.0f32),
        (fc.bias().unwrap(), 64.0),
        (conv.weight(), 40.0),
        (conv.bias().unwrap(), 40.0),
        (up.weight(), 1200.0),
        (up.bias().unwrap(), 1200.0),
    ] {
        let bound = 1.0 / fan_in.sqrt();
        let v = p.detached();
        let max = v.data().iter().fold(0.0f32, |m, x| m.max(x.abs()));
        assert!(max <= bound, "{}: {max} > {bound}", p.name());
        // With ≥ 300 samples the largest |x| of a uniform comes within 5% of the bound.
        assert!(max > 0.95 * bound, "{}: {max} ≪ {bound}", p.name());
        // Variance of U(±b) is b²/3.
        let n = v.numel() as f64;
        let var = v.data().iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / n;
        let want = (bound as f64).powi(2) / 3.0;
        assert!(
            (var - want).abs() < 0.25 * want,
            "{}: var {var} vs {want}",
            p.name()
        );
    }
    // Kaiming-normal (fan-out) of a ResNet conv: std √(2/fan_out).
    let k = vb
        .param(
            "k",
            &[64, 32, 3, 3],
            Init::KaimingNormalRelu { fan: 64 * 9 },
        )
        .unwrap()
        .detached();
    let var = k.data().iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / k.numel() as f64;
    assert!((var - 2.0 / 576.0).abs() < 0.1 * 2.0 / 576.0, "{var}");
}

#[test]
fn batch_norm_running_statistics_follow_pytorch_momentum_rule() {
    let store = ParamStore::new(0);
    let bn = BatchNorm2d::new(&store.root().pp("bn"), 2).unwrap();
    let x1 = randn(&[3, 2, 2, 2], 1, 1.0).add_scalar(2.0).unwrap();
    let x2 = randn(&[3, 2, 2, 2], 2, 3.0).add_scalar(-1.0).unwrap();
    let (mut rm, mut rv) = (vec![0.0f64; 2], vec![1.0f64; 2]);
    for x in [&x1, &x2] {
        no_grad(|| bn.forward_t(x, Mode::Train)).unwrap();
        // By hand per channel: mean and unbiased variance over the 12 values.
        for c in 0..2 {
            let vals: Vec<f64> = (0..3)
                .flat_map(|b| (0..4).map(move |i| (b, i)))
                .map(|(b, i)| x.data()[(b * 2 + c) * 4 + i] as f64)
                .collect();
            let m = vals.iter().sum::<f64>() / 12.0;
            let v = vals.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 11.0;
            rm[c] = 0.9 * rm[c] + 0.1 * m;
            rv[c] = 0.9 * rv[c] + 0.1 * v;
        }
    }
    let got_m: Vec<f32> = bn.running_mean().detached().to_vec();
    let got_v: Vec<f32> = bn.running_var().detached().to_vec();
    assert_close(
        &got_m,
        &rm.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        1e-6,
    );
    assert_close(
        &got_v,
        &rv.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        1e-6,
    );
    assert_eq!(bn.num_batches_tracked().detached().item().unwrap(), 2.0);
    // Eval uses the running statistics and changes nothing.
    let y = bn.forward_t(&x1, Mode::Eval).unwrap();
    let want: Vec<f32> = (0..24)
        .map(|i| {
            let c = (i / 4) % 2;
            ((x1.data()[i] as f64 - rm[c]) / (rv[c] + 1e-5).sqrt()) as f32
        })
        .collect();
    assert_close(y.data(), &want, 1e-5);
    assert_eq!(bn.num_batches_tracked().detached().item().unwrap(), 2.0);
}

#[test]
fn batch_norm_layer_gradients_match_finite_differences_in_both_modes() {
    let store = ParamStore::new(3);
    let bn = BatchNorm2d::new(&store.root().pp("bn"), 3).unwrap();
    store
        .get("bn.weight")
        .unwrap()
        .set(&randn(&[3], 4, 1.0))
        .unwrap();
    store
        .get("bn.running_var")
        .unwrap()
        .set(&t(&[0.5, 2.0, 1.5], &[3]))
        .unwrap();
    let x = randn(&[2, 3, 3, 2], 5, 1.0);
    for mode in [Mode::Train, Mode::Eval] {
        let stats = (bn.running_mean().detached(), bn.running_var().detached());
        crate::gradcheck::check_param_gradients(
            || {
                let y = bn.forward_t(&x, mode);
                // Keep the running statistics fixed across the finite-difference evaluations.
                bn.running_mean().set(&stats.0)?;
                bn.running_var().set(&stats.1)?;
                y
            },
            &store.trainable(),
            GradCheck::default(),
        )
        .unwrap();
        gc(
            |v| {
                let y = bn.forward_t(&v[0], mode);
                bn.running_mean().set(&stats.0)?;
                bn.running_var().set(&stats.1)?;
                y
            },
            &[x.clone()],
        );
    }
}

#[test]
fn conv_layers_gradients_match_finite_differences() {
    let store = ParamStore::new(6);
    let vb = store.root();
    let c1 = Conv1d::new(&vb.pp("c1"), 3, 4, 3, strided(1, 1)).unwrap();
    let up = ConvTranspose1d::new(&vb.pp("up"), 4, 2, 4, strided(2, 1), 0).unwrap();
    let c2 = Conv2d::new(&vb.pp("c2"), 2, 3, 3, strided(2, 1)).unwrap();
    let gn = GroupNorm::new(&vb.pp("gn"), 2, 4).unwrap();
    let ln = LayerNorm::new(&vb.pp("ln"), 4).unwrap();
    store
        .get("gn.weight")
        .unwrap()
        .set(&randn(&[4], 7, 1.0))
        .unwrap();
    store
        .get("ln.bias")
        .unwrap()
        .set(&randn(&[4], 8, 1.0))
        .unwrap();
    let x = randn(&[2, 3, 5], 9, 1.0);
    crate::gradcheck::check_param_gradients(
        || {
            let h = gn.forward(&c1.forward(&x)?)?.mish()?; // [2, 4, 5]
            let h = ln.forward(&h.transpose(1, 2)?)?.transpose(1, 2)?;
            let u = up.forward(&h)?; // [2, 2, 10]
            c2.forward(&u.reshape(&[2, 2, 2, 5])?)
        },
        &store.trainable(),
        GradCheck::default(),
    )
    .unwrap();
}

#[test]
fn resnet18_names_match_torchvision_and_shapes_follow_input_size() {
    let store = ParamStore::new(0);
    let cfg = ResNetConfig {
        base_width: 64,
        num_classes: Some(10),
        ..Default::default()
    };
    let net = ResNet18::new(&store.root(), cfg).unwrap();
    let names = store.names();
    // torchvision.models.resnet18().state_dict() has 122 entries (62 parameters, 60 buffers
    // over 20 BatchNorms) and 11 689 512 parameters for 1000 classes; with 10 classes the
    // fc has 5 130 instead of 513 000.
    assert_eq!(names.len(), 122);
    assert_eq!(store.num_parameters(), 11_689_512 - 513_000 + 5_130);
    for n in [
        "conv1.weight",
        "bn1.running_var",
        "layer1.0.conv1.weight",
        "layer1.1.bn2.bias",
        "layer2.0.downsample.0.weight",
        "layer2.0.downsample.1.num_batches_tracked",
        "layer3.1.conv2.weight",
        "layer4.1.bn2.weight",
        "fc.weight",
        "fc.bias",
    ] {
        assert!(names.iter().any(|x| x == n), "missing {n}");
    }
    assert!(!names.iter().any(|x| x.starts_with("layer1.0.downsample")));
    assert_eq!(
        store.get("layer3.0.conv1.weight").unwrap().shape(),
        &[256, 128, 3, 3]
    );
    assert_eq!(ResNet18::feature_map_size(224, 224), (7, 7));
    drop(net);
    // GroupNorm variant at a small width: names keep `bn*` (as Diffusion Policy's in-place
    // replacement), no running statistics.
    let s2 = ParamStore::new(0);
    let gn = ResNet18::new(
        &s2.root().pp("enc"),
        ResNetConfig {
            base_width: 16,
            norm: ResNetNorm::GroupNorm {
                channels_per_group: 16,
            },
            ..Default::default()
        },
    )
    .unwrap();
    assert!(s2.get("enc.layer2.0.bn1.weight").is_some());
    assert!(s2.get("enc.bn1.running_mean").is_none());
    let x = randn(&[2, 3, 40, 56], 1, 1.0);
    let f = gn.features(&x, Mode::Train).unwrap();
    assert_eq!(f.dims(), &[2, 128, 2, 2]);
    assert_eq!(ResNet18::feature_map_size(40, 56), (2, 2));
    assert_eq!(gn.forward_t(&x, Mode::Eval).unwrap().dims(), &[2, 128]);
    assert!(
        ResNet18::new(
            &ParamStore::new(0).root(),
            ResNetConfig {
                base_width: 8,
                norm: ResNetNorm::GroupNorm {
                    channels_per_group: 16
                },
                ..Default::default()
            }
        )
        .is_err()
    );
}

#[test]
fn sampled_gradient_check_covers_a_unet_style_stack() {
    // Conv1d → GroupNorm → Mish twice: smooth, so the default step is accurate; the sampled
    // check is the one other crates use on networks too large to perturb every weight.
    let store = ParamStore::new(12);
    let vb = store.root();
    let c1 = Conv1d::new(
        &vb.pp("c1"),
        4,
        8,
        5,
        ConvConfig {
            padding: 2,
            ..Default::default()
        },
    )
    .unwrap();
    let g1 = GroupNorm::new(&vb.pp("g1"), 4, 8).unwrap();
    let c2 = Conv1d::new(
        &vb.pp("c2"),
        8,
        8,
        3,
        ConvConfig {
            padding: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let g2 = GroupNorm::new(&vb.pp("g2"), 2, 8).unwrap();
    let x = randn(&[3, 4, 9], 13, 1.0);
    crate::gradcheck::check_param_gradients_sampled(
        || {
            g2.forward(&c2.forward(&g1.forward(&c1.forward(&x)?)?.mish()?)?)?
                .mish()
        },
        &store.trainable(),
        GradCheck::default(),
        5,
    )
    .unwrap();
}

#[test]
fn resnet18_gradients_reach_every_parameter() {
    let store = ParamStore::new(2);
    let net = ResNet18::new(
        &store.root(),
        ResNetConfig {
            base_width: 4,
            norm: ResNetNorm::BatchNorm,
            num_classes: Some(3),
            ..Default::default()
        },
    )
    .unwrap();
    let x = randn(&[2, 3, 32, 32], 3, 1.0);
    let loss = mean_square(&net.forward_t(&x, Mode::Train).unwrap());
    let g = loss.backward().unwrap();
    for p in store.trainable() {
        let gp = g
            .get(&p)
            .unwrap_or_else(|| panic!("no gradient for {}", p.name()));
        assert!(gp.all_finite());
    }
    assert_eq!(g.len(), store.trainable().len());
}

#[test]
fn spatial_softmax_finds_the_peak_and_has_correct_gradients() {
    let store = ParamStore::new(0);
    let ss = SpatialSoftmax::new(&store.root().pp("pool"), 1, 3, 5, 1, 0.01, true).unwrap();
    // Identity 1×1 conv so the keypoint map is the input.
    store
        .get("pool.nets.weight")
        .unwrap()
        .set_data(vec![1.0])
        .unwrap();
    store
        .get("pool.nets.bias")
        .unwrap()
        .set_data(vec![0.0])
        .unwrap();
    let mut v = vec![0.0f32; 15];
    v[5 + 4] = 1.0; // row 1 (y = 0), column 4 (x = +1)
    let kp = ss
        .forward(&Tensor::from_vec(v, &[1, 1, 3, 5]).unwrap())
        .unwrap();
    assert_close(&kp.to_vec(), &[1.0, 0.0], 1e-3);
    assert_eq!(
        store.get("pool.pos_x").unwrap().detached().to_vec()[..5],
        [-1.0, -0.5, 0.0, 0.5, 1.0]
    );
    let s2 = ParamStore::new(1);
    let ss2 = SpatialSoftmax::new(&s2.root(), 3, 2, 3, 4, 1.5, true).unwrap();
    let x = randn(&[2, 3, 2, 3], 4, 1.0);
    crate::gradcheck::check_param_gradients(
        || ss2.forward(&x),
        &s2.trainable(),
        GradCheck::default(),
    )
    .unwrap();
    gc(|v| ss2.forward(&v[0]), &[x]);
}

#[test]
fn attention_pool_of_a_constant_map_is_its_value_projection_and_gradients_match() {
    let store = ParamStore::new(0);
    let pool = AttentionPool2d::new(&store.root(), 4, 2, 2, 2, 3).unwrap();
    // With zero positional embedding and every position equal, all tokens are the same, so
    // the output is c_proj(v_proj(token)) whatever the attention weights.
    store
        .get("positional_embedding")
        .unwrap()
        .set(&Tensor::zeros(&[5, 4]).unwrap())
        .unwrap();
    let token = t(&[0.5, -1.0, 2.0, 0.25], &[1, 4]);
    let x = token
        .reshape(&[1, 4, 1, 1])
        .unwrap()
        .broadcast_to(&[1, 4, 2, 2])
        .unwrap();
    let (y, a) = pool.forward_with_weights(&x).unwrap();
    let v = Linear::forward(&linear_of(&store, "v_proj"), &token).unwrap();
    let want = Linear::forward(&linear_of(&store, "c_proj"), &v).unwrap();
    assert_close(y.data(), want.data(), 1e-5);
    assert_close(a.data(), &[0.2; 10], 1e-6);
    let s2 = ParamStore::new(5);
    let p2 = AttentionPool2d::new(&s2.root(), 4, 2, 3, 2, 3).unwrap();
    let x2 = randn(&[2, 4, 2, 3], 6, 1.0);
    crate::gradcheck::check_param_gradients(
        || p2.forward(&x2),
        &s2.trainable(),
        GradCheck::default(),
    )
    .unwrap();
    gc(|v| p2.forward(&v[0]), &[x2]);
}

/// A Linear view of the parameters `name.weight`/`name.bias` of a store (test helper).
fn linear_of(store: &ParamStore, name: &str) -> Linear {
    let s = ParamStore::new(0);
    let w = store.get(&format!("{name}.weight")).unwrap();
    let l = Linear::new(&s.root(), w.shape()[1], w.shape()[0]).unwrap();
    l.weight().set(&w.detached()).unwrap();
    l.bias()
        .unwrap()
        .set(&store.get(&format!("{name}.bias")).unwrap().detached())
        .unwrap();
    l
}

#[test]
fn dropout_layer_is_identity_in_eval_and_reproducible_in_train() {
    let d = Dropout::new(0.5, Rng::new(1)).unwrap();
    let x = Tensor::ones(&[100]).unwrap();
    assert!(d.forward_t(&x, Mode::Eval).unwrap().bit_eq(&x));
    let a = d.forward_t(&x, Mode::Train).unwrap();
    let d2 = Dropout::new(0.5, Rng::new(1)).unwrap();
    assert!(a.bit_eq(&d2.forward_t(&x, Mode::Train).unwrap()));
    assert!(!a.bit_eq(&d.forward_t(&x, Mode::Train).unwrap()));
    assert!(Dropout::new(1.5, Rng::new(1)).is_err());
}

#[test]
fn sequential_composes_mode_dependent_layers() {
    let store = ParamStore::new(0);
    let vb = store.root();
    let net = Sequential::new()
        .add(
            Conv2d::new(
                &vb.pp(0),
                1,
                2,
                3,
                ConvConfig {
                    padding: 1,
                    ..Default::default()
                },
            )
            .unwrap(),
        )
        .add(BatchNorm2d::new(&vb.pp(1), 2).unwrap())
        .add(Activation::Relu)
        .add_fn(|x| x.global_avg_pool2d());
    let y = net
        .forward_t(&randn(&[3, 1, 4, 4], 1, 1.0), Mode::Train)
        .unwrap();
    assert_eq!(y.dims(), &[3, 2]);
    assert_eq!(
        store
            .get("1.num_batches_tracked")
            .unwrap()
            .detached()
            .item()
            .unwrap(),
        1.0
    );
}

#[test]
fn without_running_stats_normalises_alike_but_leaves_the_buffers() {
    let store = ParamStore::new(0);
    let bn = BatchNorm2d::new(&store.root().pp("bn"), 2).unwrap();
    let x = randn(&[3, 2, 2, 2], 5, 2.0).add_scalar(1.0).unwrap();
    assert!(running_stats_enabled());
    let frozen = without_running_stats(|| {
        assert!(!running_stats_enabled());
        // Nesting keeps it off and restores the outer setting.
        without_running_stats(|| assert!(!running_stats_enabled()));
        assert!(!running_stats_enabled());
        no_grad(|| bn.forward_t(&x, Mode::Train)).unwrap()
    });
    assert!(running_stats_enabled());
    assert_eq!(bn.running_mean().detached().to_vec(), vec![0.0, 0.0]);
    assert_eq!(bn.running_var().detached().to_vec(), vec![1.0, 1.0]);
    assert_eq!(bn.num_batches_tracked().detached().item().unwrap(), 0.0);
    // The same batch statistics normalise the output either way; only the buffers differ.
    let updated = no_grad(|| bn.forward_t(&x, Mode::Train)).unwrap();
    assert!(frozen.bit_eq(&updated));
    assert_eq!(bn.num_batches_tracked().detached().item().unwrap(), 1.0);
    assert_ne!(bn.running_mean().detached().to_vec(), vec![0.0, 0.0]);
}
