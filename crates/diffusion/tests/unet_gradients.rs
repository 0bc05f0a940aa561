//! Finite-difference checks of gradients through a tiny ConditionalUnet1D: with respect to the
//! noisy input and the condition (poco-tensor's gradcheck) and to parameters of every kind of
//! layer (step encoder, FiLM projection, convolution, GroupNorm, down/upsampling, final conv).

use poco_diffusion::Denoiser;
use poco_diffusion::unet::{ConditionalUnet1D, FilmMode, UnetConfig};
use poco_tensor::gradcheck::{GradCheck, check_gradients};
use poco_tensor::{ParamStore, Rng, Tensor, no_grad};

/// Two levels, 4 channels per GroupNorm group: with 1 channel per group and 4 positions the
/// normalisation is so curved that f32 central differences cannot resolve some derivatives.
fn tiny(film: FilmMode) -> UnetConfig {
    UnetConfig {
        action_dim: 2,
        global_cond_dim: 3,
        down_dims: vec![16, 32],
        kernel_size: 3,
        step_embed_dim: 8,
        n_groups: 4,
        film,
        output_multiplier: 2,
    }
}

fn inputs(rng: &mut Rng) -> (Tensor, Tensor) {
    (
        Tensor::randn(&[2, 8, 2], rng).unwrap(),
        Tensor::randn(&[2, 3], rng).unwrap(),
    )
}

#[test]
fn input_and_condition_gradients_match_finite_differences() {
    for film in [FilmMode::ScaleBias, FilmMode::Bias] {
        let store = ParamStore::new(3);
        let unet = ConditionalUnet1D::new(&store.root(), tiny(film)).unwrap();
        let mut rng = Rng::new(4);
        let (noisy, cond) = inputs(&mut rng);
        let times = [7.0, 63.0];
        check_gradients(
            |v| {
                unet.forward(&v[0], &times, &v[1])
                    .map_err(|e| poco_tensor::TensorError::Autograd(e.to_string()))
            },
            &[noisy, cond],
            // h = 2e-2 (and h/2): the projected output sums 64 values of order 1, so f32
            // rounding in a difference quotient is ~1e-7·|L|/h; at the default h = 1e-2 the
            // h/2 = 5e-3 quotient is already off by ~3e-4 for some elements, while
            // Richardson's O(h⁴) truncation error stays negligible at 2e-2.
            GradCheck {
                step: 2e-2,
                ..GradCheck::default()
            },
        )
        .unwrap();
    }
}

#[test]
fn parameter_gradients_match_finite_differences_in_every_layer_kind() {
    let store = ParamStore::new(5);
    let unet = ConditionalUnet1D::new(&store.root(), tiny(FilmMode::ScaleBias)).unwrap();
    let mut rng = Rng::new(6);
    let (noisy, cond) = inputs(&mut rng);
    let times = [12.0, 88.0];
    let out_len = 2 * 8 * 4;
    let direction: Vec<f32> = (0..out_len).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    let r = Tensor::from_vec(direction.clone(), &[2, 8, 4]).unwrap();
    let projected = |unet: &ConditionalUnet1D| -> f64 {
        no_grad(|| {
            let y = unet.forward(&noisy, &times, &cond).unwrap();
            y.data()
                .iter()
                .zip(&direction)
                .map(|(&a, &b)| a as f64 * b as f64)
                .sum()
        })
    };
    let loss = unet
        .forward(&noisy, &times, &cond)
        .unwrap()
        .mul(&r)
        .unwrap()
        .sum_all()
        .unwrap();
    let grads = loss.backward().unwrap();
    for name in [
        "diffusion_step_encoder.1.weight",
        "diffusion_step_encoder.3.bias",
        "down_modules.0.0.blocks.0.block.0.weight",
        "down_modules.0.0.blocks.0.block.1.weight",
        "down_modules.0.0.blocks.1.block.1.bias",
        "down_modules.0.0.cond_encoder.1.weight",
        "down_modules.0.0.residual_conv.weight",
        "down_modules.0.2.conv.weight",
        "mid_modules.1.cond_encoder.1.bias",
        "up_modules.0.0.residual_conv.bias",
        "up_modules.0.2.conv.weight",
        "final_conv.0.block.0.bias",
        "final_conv.1.weight",
    ] {
        let param = unet.param(name).unwrap_or_else(|| panic!("{name}"));
        let analytic = grads
            .get(&param)
            .unwrap_or_else(|| panic!("no gradient for {name}"))
            .to_vec();
        let base = param.detached().to_vec();
        let mut pick = Rng::new(name.len() as u64);
        for _ in 0..3 {
            let i = pick.below(base.len() as u64) as usize;
            let h = 1e-2f32;
            let at = |delta: f32| {
                let mut v = base.clone();
                v[i] += delta;
                param.set_data(v).unwrap();
                projected(&unet)
            };
            // Richardson-extrapolated central differences (error O(h⁴)).
            let d1 = (at(h) - at(-h)) / (2.0 * h as f64);
            let d2 = (at(h / 2.0) - at(-h / 2.0)) / h as f64;
            let numeric = (4.0 * d2 - d1) / 3.0;
            param.set_data(base.clone()).unwrap();
            let diff = (analytic[i] as f64 - numeric).abs();
            assert!(
                diff <= 2e-4 + 2e-3 * numeric.abs(),
                "{name}[{i}]: analytic {} vs numeric {numeric}",
                analytic[i]
            );
        }
    }
}
