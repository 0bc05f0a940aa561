//! Forward values and gradients against PyTorch (fixtures from `bench/torch_fixtures.py`).

use super::*;
use crate::nn::*;
use crate::optim::{AdamW, AdamWConfig};
use crate::{ParamStore, load_tensors};
use std::collections::HashMap;

fn fixtures(file: &str) -> HashMap<String, Tensor> {
    let path = format!("{}/tests/fixtures/{file}", env!("CARGO_MANIFEST_DIR"));
    load_tensors(&path).unwrap().into_iter().collect()
}

/// Max |a − b| ≤ tol·(1 + max|b|), reported with the case name.
fn close(what: &str, a: &Tensor, b: &Tensor, tol: f32) {
    assert_eq!(a.dims(), b.dims(), "{what}: shapes differ");
    let scale = b.data().iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let err = a.max_abs_diff(b).unwrap();
    assert!(
        err <= tol * (1.0 + scale),
        "{what}: max |diff| {err} (scale {scale})"
    );
}

/// Runs `f` on leaf copies of the fixture inputs, checks y and the input gradients of Σ y·gy.
fn check_case(
    fx: &HashMap<String, Tensor>,
    case: &str,
    names: &[&str],
    f: impl Fn(&[Tensor]) -> crate::Result<Tensor>,
) {
    let inputs: Vec<Tensor> = names
        .iter()
        .map(|n| fx[&format!("{case}.{n}")].with_grad())
        .collect();
    let y = f(&inputs).unwrap();
    close(&format!("{case}.y"), &y, &fx[&format!("{case}.y")], 1e-5);
    let g = y.backward_with(&fx[&format!("{case}.gy")]).unwrap();
    for (n, x) in names.iter().zip(&inputs) {
        close(
            &format!("{case}.d{n}"),
            g.wrt(x).unwrap(),
            &fx[&format!("{case}.d{n}")],
            1e-5,
        );
    }
}

#[test]
fn ops_match_pytorch_forward_and_backward() {
    let fx = fixtures("ops.safetensors");
    check_case(&fx, "conv2d", &["x", "w", "b"], |v| {
        v[0].conv2d(&v[1], Some(&v[2]), 2, 1)
    });
    check_case(&fx, "conv1d", &["x", "w", "b"], |v| {
        v[0].conv1d(&v[1], Some(&v[2]), 1, 2)
    });
    check_case(&fx, "conv1d_s2", &["x", "w"], |v| {
        v[0].conv1d(&v[1], None, 2, 1)
    });
    check_case(&fx, "conv_transpose1d", &["x", "w", "b"], |v| {
        v[0].conv_transpose1d(&v[1], Some(&v[2]), 2, 1, 0)
    });
    check_case(&fx, "max_pool2d", &["x"], |v| v[0].max_pool2d(3, 2, 1));
    check_case(&fx, "group_norm", &["x", "w", "b"], |v| {
        v[0].group_norm(4, Some(&v[1]), Some(&v[2]), 1e-5)
    });
    check_case(&fx, "layer_norm", &["x", "w", "b"], |v| {
        v[0].layer_norm(&[6], Some(&v[1]), Some(&v[2]), 1e-5)
    });
    check_case(&fx, "linear", &["x", "w", "b"], |v| {
        v[0].linear(&v[1], Some(&v[2]))
    });
    check_case(&fx, "mish", &["x"], |v| v[0].mish());
    check_case(&fx, "silu", &["x"], |v| v[0].silu());
    check_case(&fx, "softmax", &["x"], |v| v[0].softmax(1));
    check_case(&fx, "log_softmax", &["x"], |v| v[0].log_softmax(0));
    check_case(&fx, "matmul_batched", &["a", "b"], |v| v[0].matmul(&v[1]));
}

#[test]
fn batch_norm_layer_matches_pytorch_training_step_and_eval() {
    let fx = fixtures("ops.safetensors");
    let store = ParamStore::new(0);
    let bn = BatchNorm2d::new(&store.root(), 3).unwrap();
    bn.weight().set(&fx["batch_norm.w"]).unwrap();
    bn.bias().set(&fx["batch_norm.b"]).unwrap();
    let x = fx["batch_norm.x"].with_grad();
    let y = bn.forward_t(&x, Mode::Train).unwrap();
    close("bn train y", &y, &fx["batch_norm.y_train"], 1e-5);
    let g = y.backward_with(&fx["batch_norm.gy"]).unwrap();
    close("bn dx", g.wrt(&x).unwrap(), &fx["batch_norm.dx"], 1e-5);
    close(
        "bn dw",
        g.get(bn.weight()).unwrap(),
        &fx["batch_norm.dw"],
        1e-5,
    );
    close(
        "bn db",
        g.get(bn.bias()).unwrap(),
        &fx["batch_norm.db"],
        1e-5,
    );
    close(
        "bn running_mean",
        &bn.running_mean().detached(),
        &fx["batch_norm.running_mean"],
        1e-6,
    );
    close(
        "bn running_var",
        &bn.running_var().detached(),
        &fx["batch_norm.running_var"],
        1e-6,
    );
    close(
        "bn eval y",
        &bn.forward_t(&fx["batch_norm.x"], Mode::Eval).unwrap(),
        &fx["batch_norm.y_eval"],
        1e-5,
    );
}

#[test]
fn adamw_matches_pytorch_three_steps() {
    let fx = fixtures("ops.safetensors");
    let store = ParamStore::new(0);
    let p = store.root().param("p", &[6], crate::Init::Zeros).unwrap();
    p.set(&fx["adamw.p0"]).unwrap();
    let cfg = AdamWConfig {
        lr: 1e-2,
        beta1: 0.95,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 1e-2,
    };
    let mut opt = AdamW::new(store.trainable(), cfg).unwrap();
    for k in 0..3 {
        // loss = Σ p·g  →  gradient g.
        let loss = p
            .value()
            .mul(&fx[&format!("adamw.g{k}")])
            .unwrap()
            .sum_all()
            .unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
        // The same f32 arithmetic as PyTorch's single-tensor AdamW: equal up to rounding.
        close(
            &format!("adamw step {k}"),
            &p.detached(),
            &fx[&format!("adamw.p{}", k + 1)],
            1e-7,
        );
    }
}

/// The fixture script's `formula_fill`: value[j] = scale·sin(0.7·j + phase(name)).
fn formula(name: &str, shape: &[usize], scale: f64) -> Tensor {
    let phase = name
        .bytes()
        .enumerate()
        .map(|(i, c)| (i + 1) * c as usize)
        .sum::<usize>()
        % 1000;
    let phase = phase as f64 * 0.01;
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|j| (scale * (0.7 * j as f64 + phase).sin()) as f32)
        .collect();
    Tensor::from_vec(v, shape).unwrap()
}

fn fill_model(store: &ParamStore) {
    for p in store.all() {
        let n = p.name();
        if n.ends_with("num_batches_tracked") {
            continue;
        }
        let mut f = formula(n, p.shape(), 0.1);
        if n.ends_with("running_var") {
            f = f
                .abs()
                .unwrap()
                .mul_scalar(5.0)
                .unwrap()
                .add_scalar(1.0)
                .unwrap();
        } else if n.ends_with("weight") && p.shape().rank() == 1 {
            f = f.add_scalar(1.0).unwrap();
        }
        p.set(&f).unwrap();
    }
}

/// The two ResNet-18 variants of the fixtures, by tag.
const RESNET_NORMS: [(&str, ResNetNorm); 2] = [
    ("bn", ResNetNorm::BatchNorm),
    (
        "gn",
        ResNetNorm::GroupNorm {
            channels_per_group: 4,
        },
    ),
];

/// The fixtures' ResNet-18 (width 8, five classes) with `norm`, filled by [`fill_model`].
fn filled_resnet18(norm: ResNetNorm) -> (ParamStore, ResNet18) {
    let store = ParamStore::new(0);
    let cfg = ResNetConfig {
        base_width: 8,
        norm,
        num_classes: Some(5),
        ..Default::default()
    };
    let net = ResNet18::new(&store.root(), cfg).unwrap();
    fill_model(&store);
    (store, net)
}

#[test]
fn resnet18_matches_pytorch_with_batch_norm_and_group_norm() {
    let fx = fixtures("models.safetensors");
    let x = formula("input", &[2, 3, 32, 32], 1.0);
    for (tag, norm) in RESNET_NORMS {
        let (store, net) = filled_resnet18(norm);
        close(
            &format!("resnet18 {tag} eval"),
            &net.forward_t(&x, Mode::Eval).unwrap(),
            &fx[&format!("resnet18_{tag}.logits")],
            1e-4,
        );
        if tag == "bn" {
            let y = net.forward_t(&x, Mode::Train).unwrap();
            // Batch statistics over two values per channel in layer4 make this output
            // ill-conditioned; hold poco to PyTorch's own f32 accuracy against the f64 result.
            let exact = &fx["resnet18_bn.logits_train_f64"];
            let ours = y.max_abs_diff(exact).unwrap();
            let torch = fx["resnet18_bn.logits_train"].max_abs_diff(exact).unwrap();
            assert!(
                ours <= 2.0 * torch + 1e-5,
                "train-mode error {ours} vs PyTorch f32's {torch}"
            );
            close(
                "resnet18 running mean",
                &store.get("layer1.0.bn1.running_mean").unwrap().detached(),
                &fx["resnet18_bn.layer1.0.bn1.running_mean"],
                1e-5,
            );
        }
    }
}

#[test]
fn resnet18_training_gradients_match_pytorch() {
    let fx = fixtures("models.safetensors");
    let x = formula("grad_input", &[2, 3, 64, 64], 1.0);
    let r = formula("grad_r", &[2, 5], 1.0);
    for (tag, norm) in RESNET_NORMS {
        let (store, net) = filled_resnet18(norm);
        let g = net
            .forward_t(&x, Mode::Train)
            .unwrap()
            .mul(&r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for n in [
            "conv1.weight",
            "bn1.weight",
            "bn1.bias",
            "layer1.0.conv1.weight",
            "layer2.0.downsample.0.weight",
            "layer3.0.downsample.1.weight",
            "layer4.1.bn2.weight",
            "fc.weight",
            "fc.bias",
        ] {
            let ours = g.get(&store.get(n).unwrap()).unwrap();
            let exact = &fx[&format!("resnet18_{tag}.grad_f64.{n}")];
            let torch = &fx[&format!("resnet18_{tag}.grad.{n}")];
            // Relative to the gradient's scale; PyTorch's own f32 error calibrates the bound
            // (batch statistics make the deep layers' gradients sensitive to rounding).
            let scale = exact.data().iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let e_ours = ours.max_abs_diff(exact).unwrap();
            let e_torch = torch.max_abs_diff(exact).unwrap();
            assert!(
                e_ours <= 2.0 * e_torch + 1e-5 * scale,
                "{tag} {n}: error {e_ours} vs PyTorch f32's {e_torch} (scale {scale})"
            );
        }
    }
}

#[test]
fn spatial_softmax_matches_robomimic() {
    let fx = fixtures("models.safetensors");
    let feat = formula("feat", &[2, 4, 3, 5], 1.0);
    close("formula", &feat, &fx["spatial_softmax.feat"], 0.0);
    let store = ParamStore::new(0);
    let ss = SpatialSoftmax::new(&store.root(), 4, 3, 5, 6, 0.7, false).unwrap();
    store
        .get("nets.weight")
        .unwrap()
        .set(&formula("nets.weight", &[6, 4, 1, 1], 1.0))
        .unwrap();
    store
        .get("nets.bias")
        .unwrap()
        .set(&formula("nets.bias", &[6], 1.0))
        .unwrap();
    close(
        "spatial softmax",
        &ss.forward(&feat).unwrap(),
        &fx["spatial_softmax.keypoints"],
        1e-5,
    );
}

#[test]
fn attention_pool_matches_pytorch_multi_head_attention() {
    let fx = fixtures("models.safetensors");
    let x = formula("pool_in", &[2, 8, 3, 3], 1.0);
    close("formula", &x, &fx["attention_pool.x"], 0.0);
    let store = ParamStore::new(0);
    let pool = AttentionPool2d::new(&store.root(), 8, 3, 3, 2, 5).unwrap();
    store
        .get("positional_embedding")
        .unwrap()
        .set(&formula("positional_embedding", &[10, 8], 0.5))
        .unwrap();
    for n in ["q_proj", "k_proj", "v_proj", "c_proj"] {
        let w = store.get(&format!("{n}.weight")).unwrap();
        w.set(&formula(&format!("{n}.weight"), w.shape(), 0.4))
            .unwrap();
        let b = store.get(&format!("{n}.bias")).unwrap();
        b.set(&formula(&format!("{n}.bias"), b.shape(), 0.2))
            .unwrap();
    }
    close(
        "attention pool",
        &pool.forward(&x).unwrap(),
        &fx["attention_pool.y"],
        1e-5,
    );
}
