use super::*;
use crate::optim::{AdamW, AdamWConfig, Ema, EmaConfig, LrSchedule};
use crate::{Init, ParamStore};

/// Textbook AdamW (decoupled decay, bias-corrected moments) in f64.
fn adamw_reference(theta0: f64, grads: &[f64], c: AdamWConfig) -> Vec<f64> {
    let (mut th, mut m, mut v) = (theta0, 0.0, 0.0);
    let mut out = Vec::new();
    for (i, &g) in grads.iter().enumerate() {
        let t = (i + 1) as i32;
        th *= 1.0 - c.lr * c.weight_decay;
        m = c.beta1 * m + (1.0 - c.beta1) * g;
        v = c.beta2 * v + (1.0 - c.beta2) * g * g;
        let mh = m / (1.0 - c.beta1.powi(t));
        let vh = v / (1.0 - c.beta2.powi(t));
        th -= c.lr * mh / (vh.sqrt() + c.eps);
        out.push(th);
    }
    out
}

#[test]
fn adamw_updates_in_place_without_changing_tensors_taken_before() {
    // The step writes the parameter's buffer in place; a tensor taken from the parameter
    // before the step shares that buffer and must keep the old values (copy on write).
    let store = ParamStore::new(0);
    let p = store
        .root()
        .param("w", &[1000], Init::Constant(0.5))
        .unwrap();
    let mut opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    let before = p.detached();
    let loss = p.value().mul_scalar(2.0).unwrap().sum_all().unwrap();
    opt.step(&loss.backward().unwrap()).unwrap();
    assert!(before.to_vec().iter().all(|&v| v == 0.5));
    let after = p.detached().to_vec();
    assert!(
        after.iter().all(|&v| v < 0.5 && v == after[0]),
        "{:?}",
        &after[..3]
    );
    // With nothing else holding it, the next step reuses the buffer.
    drop(before);
    let ptr = p.detached().data().as_ptr();
    let loss = p.value().mul_scalar(2.0).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    drop(loss);
    opt.step(&grads).unwrap();
    assert_eq!(p.detached().data().as_ptr(), ptr);
}

#[test]
fn adamw_steps_match_hand_computation() {
    let c = AdamWConfig {
        lr: 0.1,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.01,
    };
    // By hand: step 1: θ = 0.999 − 0.1·(0.05/0.1)/(√(0.00025/0.001)) = 0.999 − 0.1 = 0.899;
    // step 2: m = 0.02, v = 0.00031225, θ = 0.899·0.999 − 0.1/0.19·0.02/(√(0.00031225/0.001999))
    //       = 0.898101 − 0.0266336 = 0.8714674.
    let reference = adamw_reference(1.0, &[0.5, -0.25, 0.125, 2.0], c);
    assert!((reference[0] - 0.899).abs() < 1e-6);
    assert!((reference[1] - 0.871_467_4).abs() < 1e-6);
    let store = ParamStore::new(0);
    let p = store.root().param("w", &[1], Init::Constant(1.0)).unwrap();
    let mut opt = AdamW::new(store.trainable(), c).unwrap();
    for (i, g) in [0.5f32, -0.25, 0.125, 2.0].into_iter().enumerate() {
        // loss = g·w  →  gradient g.
        let loss = p.value().mul_scalar(g).unwrap().sum_all().unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
        let got = p.detached().item().unwrap() as f64;
        assert!(
            (got - reference[i]).abs() < 2e-6,
            "step {i}: {got} vs {}",
            reference[i]
        );
    }
    assert_eq!(opt.steps(), 4);
}

#[test]
fn adamw_state_round_trip_resumes_identically() {
    let c = AdamWConfig {
        lr: 0.05,
        ..Default::default()
    };
    let run = |split: bool| {
        let store = ParamStore::new(0);
        let p = store.root().param("w", &[3], Init::Constant(0.5)).unwrap();
        let mut opt = AdamW::new(store.trainable(), c).unwrap();
        let step = |opt: &mut AdamW, k: usize| {
            let loss = p
                .value()
                .mul(&t(&[1.0, -2.0, k as f32], &[3]))
                .unwrap()
                .square()
                .unwrap()
                .sum_all()
                .unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        };
        for k in 0..3 {
            step(&mut opt, k);
        }
        if split {
            let saved = opt.state_tensors();
            let mut fresh = AdamW::new(store.trainable(), c).unwrap();
            fresh.load_state_tensors(&saved).unwrap();
            opt = fresh;
        }
        for k in 3..6 {
            step(&mut opt, k);
        }
        p.detached()
    };
    assert!(run(false).bit_eq(&run(true)));
}

#[test]
fn adamw_rejects_bad_config_and_foreign_state() {
    assert!(
        AdamW::new(
            vec![],
            AdamWConfig {
                beta1: 1.0,
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        AdamW::new(
            vec![],
            AdamWConfig {
                lr: f64::NAN,
                ..Default::default()
            }
        )
        .is_err()
    );
    let store = ParamStore::new(0);
    store.root().param("w", &[2], Init::Zeros).unwrap();
    let mut opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    let bad = vec![
        ("w.exp_avg".to_string(), Tensor::zeros(&[3]).unwrap()),
        ("w.exp_avg_sq".to_string(), Tensor::zeros(&[3]).unwrap()),
        ("w.step".to_string(), t(&[0.0, 1.0], &[2])),
        ("__steps__".to_string(), t(&[0.0, 1.0], &[2])),
    ];
    let e = opt.load_state_tensors(&bad).unwrap_err().to_string();
    assert!(e.contains("w.exp_avg") && e.contains("[3]"), "{e}");
}

#[test]
fn cosine_schedule_matches_diffusers_formula_at_known_steps() {
    let s = LrSchedule::cosine_with_warmup(1e-4, 500, 10_500).unwrap();
    assert_eq!(s.lr(0), 0.0);
    assert!((s.lr(100) - 1e-4 * 0.2).abs() < 1e-15);
    assert!((s.lr(500) - 1e-4).abs() < 1e-15);
    // Halfway through the decay: ½(1 + cos(π/2)) = ½.
    assert!((s.lr(5_500) - 0.5e-4).abs() < 1e-15);
    // A quarter: ½(1 + cos(π/4)) = 0.8535534.
    assert!((s.factor(3_000) - 0.853_553_390_593_273_8).abs() < 1e-12);
    assert!(s.lr(10_500).abs() < 1e-15);
    assert!(s.lr(20_000) >= 0.0);
    let c = LrSchedule::ConstantWithWarmup { lr: 2.0, warmup: 4 };
    assert_eq!([c.lr(0), c.lr(1), c.lr(4), c.lr(9)], [0.0, 0.5, 2.0, 2.0]);
    assert_eq!(LrSchedule::Constant { lr: 3.0 }.lr(123), 3.0);
    assert!(LrSchedule::cosine_with_warmup(1.0, 10, 5).is_err());
}

#[test]
fn ema_decay_and_updates_match_diffusion_policy_step_by_step() {
    let store = ParamStore::new(0);
    let w = store.root().param("w", &[1], Init::Constant(0.0)).unwrap();
    let mut ema = Ema::new(&store, EmaConfig::default()).unwrap();
    // Decay per EMAModel.get_decay: 0, 0, 1 − 2^−0.75, 1 − 3^−0.75, …, capped at 0.9999.
    assert_eq!(ema.decay_at(0), 0.0);
    assert_eq!(ema.decay_at(1), 0.0);
    assert!((ema.decay_at(2) - 0.405_396_442_498_639_1).abs() < 1e-12);
    assert!((ema.decay_at(3) - (1.0 - 3f64.powf(-0.75))).abs() < 1e-12);
    assert_eq!(ema.decay_at(10_000_000), 0.9999);
    let mut shadow = 0.0f64;
    for (k, v) in [1.0f32, 2.0, 4.0, 8.0].into_iter().enumerate() {
        w.set_data(vec![v]).unwrap();
        ema.step().unwrap();
        let d = ema.decay_at(k as u64);
        shadow = shadow * d + v as f64 * (1.0 - d);
        let got = ema.shadow("w").unwrap().item().unwrap() as f64;
        assert!((got - shadow).abs() < 1e-6, "step {k}: {got} vs {shadow}");
    }
    // Step 2 by hand: 2·d + 4·(1 − d) with d = 0.4053964 → 3.1892071.
    let eval = ParamStore::new(1);
    eval.root().param("w", &[1], Init::Zeros).unwrap();
    ema.copy_into(&eval).unwrap();
    assert!((eval.get("w").unwrap().detached().item().unwrap() as f64 - shadow).abs() < 1e-6);
}

#[test]
fn ema_copies_frozen_parameters_and_buffers() {
    let store = ParamStore::new(0);
    let vb = store.root();
    let f = vb.param("frozen", &[1], Init::Zeros).unwrap();
    let b = vb.buffer("buf", &[1], Init::Zeros).unwrap();
    store.freeze("frozen").unwrap();
    let mut ema = Ema::new(&store, EmaConfig::default()).unwrap();
    for _ in 0..5 {
        ema.step().unwrap();
    }
    f.set_data(vec![3.0]).unwrap();
    b.set_data(vec![5.0]).unwrap();
    ema.step().unwrap();
    assert!(ema.decay() > 0.5);
    assert_eq!(ema.shadow("frozen").unwrap().to_vec(), vec![3.0]);
    assert_eq!(ema.shadow("buf").unwrap().to_vec(), vec![5.0]);
    let saved = ema.state_tensors();
    let mut other = Ema::new(&store, EmaConfig::default()).unwrap();
    other.load_state_tensors(&saved).unwrap();
    assert_eq!(other.steps(), 6);
}

#[test]
fn adamw_is_identical_on_one_and_two_threads() {
    // Enough parameters (2 × 70 000 values) for the updates to run on threads.
    let run = |threads: usize| {
        super::with_threads(threads, || {
            let store = ParamStore::new(3);
            let a = store
                .root()
                .param(
                    "a",
                    &[70_000],
                    Init::Normal {
                        mean: 0.0,
                        std: 1.0,
                    },
                )
                .unwrap();
            let b = store
                .root()
                .param(
                    "b",
                    &[350, 200],
                    Init::Normal {
                        mean: 0.0,
                        std: 1.0,
                    },
                )
                .unwrap();
            let mut opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
            for _ in 0..3 {
                let loss = a
                    .value()
                    .square()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .add(&b.value().tanh().unwrap().sum_all().unwrap())
                    .unwrap();
                opt.step(&loss.backward().unwrap()).unwrap();
            }
            let bits = |t: Tensor| t.to_vec().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            (bits(a.detached()), bits(b.detached()))
        })
    };
    assert_eq!(run(1), run(2));
}
