//! poco's packed U-Net against the PyTorch reference (bench/torch_unet.py): the same weights and
//! inputs give the same outputs.

use poco_diffusion::Denoiser;
use poco_diffusion::unet::{ConditionalUnet1D, FilmMode, NamedWeights, PackedUnet, UnetConfig};
use poco_tensor::testing::read_fixture;
use poco_tensor::{ParamStore, Tensor};

struct Fixture {
    config: UnetConfig,
    weights: NamedWeights,
    batch: usize,
    horizon: usize,
}

fn load(name: &str) -> Fixture {
    let path = format!(
        "{}/tests/fixtures/{name}.safetensors",
        env!("CARGO_MANIFEST_DIR")
    );
    let bytes = std::fs::read(&path).unwrap();
    let (_, metadata) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = metadata.metadata().clone().unwrap();
    let get = |key: &str| -> serde_json::Value { serde_json::from_str(&meta[key]).unwrap() };
    let config = UnetConfig {
        action_dim: get("input_dim").as_u64().unwrap() as usize,
        global_cond_dim: get("global_cond_dim").as_u64().unwrap() as usize,
        down_dims: get("down_dims")
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect(),
        kernel_size: get("kernel_size").as_u64().unwrap() as usize,
        step_embed_dim: get("dsed").as_u64().unwrap() as usize,
        n_groups: 8,
        film: if get("cond_predict_scale").as_bool().unwrap() {
            FilmMode::ScaleBias
        } else {
            FilmMode::Bias
        },
        output_multiplier: get("out_mult").as_u64().unwrap() as usize,
    };
    Fixture {
        config,
        weights: NamedWeights(read_fixture(&bytes)),
        batch: get("batch").as_u64().unwrap() as usize,
        horizon: get("horizon").as_u64().unwrap() as usize,
    }
}

fn tensor<'a>(f: &'a Fixture, name: &str) -> &'a [f32] {
    &f.weights.0[name].1
}

fn check_fixture(name: &str) {
    let f = load(name);
    let unet = PackedUnet::new(&f.config, &f.weights).unwrap();
    let out = unet
        .forward(
            tensor(&f, "fixture.sample"),
            f.batch,
            f.horizon,
            tensor(&f, "fixture.timestep"),
            tensor(&f, "fixture.global_cond"),
        )
        .unwrap();
    let expected = tensor(&f, "fixture.output");
    assert_eq!(out.len(), expected.len());
    let worst = out
        .iter()
        .zip(expected)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    let scale = expected.iter().map(|v| v.abs()).fold(0.0f32, f32::max);
    eprintln!("{name}: max |Δ| = {worst:e}, outputs up to {scale}");
    assert!(
        worst < 1e-5 * scale.max(1.0),
        "{name}: max |Δ| = {worst} (outputs up to {scale})"
    );
    // The fixture's parameters are exactly the configuration's, by name and count.
    let params: usize = f
        .weights
        .0
        .iter()
        .filter(|(n, _)| !n.starts_with("fixture."))
        .map(|(_, (s, _))| s.iter().product::<usize>())
        .sum();
    assert_eq!(params, f.config.parameter_count());
}

/// The trainable U-Net with the fixture's weights loaded by name gives PyTorch's outputs too.
fn check_autodiff_fixture(name: &str) {
    let f = load(name);
    let store = ParamStore::new(0);
    let unet =
        ConditionalUnet1D::new(&store.root().pp("policy").pp("unet"), f.config.clone()).unwrap();
    unet.load_weights(&f.weights).unwrap();
    let c = &f.config;
    let sample = Tensor::from_slice(
        tensor(&f, "fixture.sample"),
        &[f.batch, f.horizon, c.action_dim],
    )
    .unwrap();
    let cond = Tensor::from_slice(
        tensor(&f, "fixture.global_cond"),
        &[f.batch, c.global_cond_dim],
    )
    .unwrap();
    let out = unet
        .forward(&sample, tensor(&f, "fixture.timestep"), &cond)
        .unwrap();
    assert_eq!(out.dims(), &[f.batch, f.horizon, c.output_dim()]);
    let expected = tensor(&f, "fixture.output");
    let worst = out
        .data()
        .iter()
        .zip(expected)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!("{name} (autodiff): max |Δ| = {worst:e}");
    assert!(worst < 1e-5, "{name}: autodiff U-Net max |Δ| = {worst}");
    // Names carry the builder's prefix in the store; the U-Net resolves DP names under it.
    assert!(store.get("policy.unet.final_conv.1.bias").is_some());
    // Packing the trained model gives the packed path the same weights.
    let packed = unet.pack().unwrap();
    let fast = packed
        .forward(
            sample.data(),
            f.batch,
            f.horizon,
            tensor(&f, "fixture.timestep"),
            cond.data(),
        )
        .unwrap();
    let gap = fast
        .iter()
        .zip(out.data())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(gap < 1e-5, "{name}: packed vs autodiff max |Δ| = {gap}");
}

#[test]
fn autodiff_unet_matches_pytorch_and_the_packed_unet() {
    check_autodiff_fixture("unet_tiny_film");
    check_autodiff_fixture("unet_tiny_bias_two_heads");
}

#[test]
fn packed_unet_matches_pytorch_three_levels_film_scale_bias_kernel_5() {
    check_fixture("unet_tiny_film");
}

#[test]
fn packed_unet_matches_pytorch_two_levels_bias_only_two_heads_kernel_3() {
    check_fixture("unet_tiny_bias_two_heads");
}

/// `v` rounded to the nearest bfloat16, ties to the even pattern, as an f32: chosen between
/// the two neighbouring bfloat16 values by distance in f64 (independent of the bit trick the
/// library uses).
fn nearest_bf16(v: f32) -> f32 {
    let lo = f32::from_bits(v.to_bits() & 0xffff_0000);
    let hi = f32::from_bits((v.to_bits() & 0xffff_0000) + 0x1_0000);
    let (dl, dh) = ((v as f64 - lo as f64).abs(), (hi as f64 - v as f64).abs());
    if dl < dh || (dl == dh && (lo.to_bits() >> 16) & 1 == 0) {
        lo
    } else {
        hi
    }
}

#[test]
fn bf16_weights_give_the_f32_unet_of_bf16_rounded_weights_at_batch_1() {
    for name in ["unet_tiny_film", "unet_tiny_bias_two_heads"] {
        let f = load(name);
        let c = &f.config;
        // Batch 1: every product has at most 16 rows and takes the skinny path.
        let sample = &tensor(&f, "fixture.sample")[..f.horizon * c.action_dim];
        let time = &tensor(&f, "fixture.timestep")[..1];
        let cond = &tensor(&f, "fixture.global_cond")[..c.global_cond_dim];
        let exact = PackedUnet::new(c, &f.weights).unwrap();
        let bf16 = PackedUnet::new(c, &f.weights).unwrap().with_bf16_weights();
        assert!(bf16.bf16_weights() && !exact.bf16_weights());
        // The same U-Net with its Linear and convolution weights (not GroupNorm's scales, which
        // are `block.1.weight`) rounded to bfloat16 beforehand, run in f32.
        let mut rounded = f.weights.clone();
        for (n, (_, values)) in rounded.0.iter_mut() {
            if n.ends_with(".weight") && !n.ends_with("block.1.weight") {
                for v in values.iter_mut() {
                    *v = nearest_bf16(*v);
                }
            }
        }
        let reference = PackedUnet::new(c, &rounded).unwrap();
        let run = |u: &PackedUnet| u.forward(sample, 1, f.horizon, time, cond).unwrap();
        let (got, want, full) = (run(&bf16), run(&reference), run(&exact));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&got),
            bits(&want),
            "{name}: bf16 path vs rounded weights"
        );
        // Against the f32 weights: the rounding shows, and stays at the bfloat16 scale.
        let scale = full.iter().map(|v| v.abs()).fold(0.0f32, f32::max);
        let worst = got
            .iter()
            .zip(&full)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        eprintln!("{name}: bf16 vs f32 max |Δ| = {worst:e}, outputs up to {scale}");
        assert!(
            worst > 0.0 && worst < 2e-2 * scale,
            "{name}: {worst} vs {scale}"
        );
    }
}

#[test]
fn packed_unet_rejects_missing_weights_wrong_shapes_and_bad_horizons() {
    let f = load("unet_tiny_film");
    let mut missing = f.weights.clone();
    missing.0.remove("mid_modules.1.cond_encoder.1.bias");
    let err = PackedUnet::new(&f.config, &missing)
        .unwrap_err()
        .to_string();
    assert!(err.contains("mid_modules.1.cond_encoder.1.bias"), "{err}");
    let wider = UnetConfig {
        global_cond_dim: f.config.global_cond_dim + 1,
        ..f.config.clone()
    };
    let err = PackedUnet::new(&wider, &f.weights).unwrap_err().to_string();
    assert!(err.contains("shape"), "{err}");
    let unet = PackedUnet::new(&f.config, &f.weights).unwrap();
    let c = &f.config;
    let err = unet
        .forward(
            &vec![0.0; 6 * c.action_dim],
            1,
            6,
            &[1.0],
            &vec![0.0; c.global_cond_dim],
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("divisible"), "{err}");
    let err = unet
        .forward(
            &vec![0.0; 8 * c.action_dim],
            1,
            8,
            &[f32::NAN],
            &vec![0.0; c.global_cond_dim],
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("non-finite"), "{err}");
    assert!(unet.forward(&[0.0; 3], 1, 8, &[1.0], &[]).is_err());
}
