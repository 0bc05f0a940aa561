//! The generators through their public trait: oracle denoisers make every sampler land exactly
//! on the target (which checks each generator's time convention end to end), losses weigh what
//! they should, seeds reproduce bit for bit, and bad inputs are errors.

use poco_diffusion::{
    ActionGenerator, ChunkShape, Ddim, DdimConfig, Ddpm, DdpmConfig, Denoiser, DenoiserPair,
    DiffusionConfig, FlowMatching, FlowMatchingConfig, GeneratorConfig, MlpDenoiser,
    MlpDenoiserConfig, NoiseSchedule, Prediction, ReferenceGuided, ReferenceGuidedConfig,
    ReferenceSchedule, SamplingTrace, TimestepSpacing,
};
use poco_tensor::{ParamStore, Rng, Tensor};

const H: usize = 2;
const DA: usize = 3;

fn chunk() -> ChunkShape {
    ChunkShape::new(H, DA).unwrap()
}

/// The chunk every oracle steers to, one per batch entry (values inside [−1, 1] so clipping
/// never changes them).
fn target(batch: usize) -> Vec<f32> {
    (0..batch * H * DA)
        .map(|i| ((i * 37 % 19) as f32 / 9.5) - 0.95)
        .collect()
}

/// What an oracle denoiser knows: the clean chunk, and how the generator it serves labels time.
enum Oracle {
    /// ε (or A_0) for DDPM/DDIM: time t is a training step of `schedule`.
    Diffusion(NoiseSchedule, Prediction),
    /// [A_ref, ε] for reference-guided diffusion: time t ∈ 1 … T of `schedule`.
    Reference(ReferenceSchedule),
    /// The velocity for flow matching: time = τ · scale.
    Flow(f32),
}

struct OracleDenoiser {
    oracle: Oracle,
    outputs: usize,
}

impl Denoiser for OracleDenoiser {
    fn action_dim(&self) -> usize {
        DA
    }
    fn output_dim(&self) -> usize {
        self.outputs
    }
    fn condition_dim(&self) -> usize {
        1
    }
    fn forward(
        &self,
        noisy: &Tensor,
        times: &[f32],
        _condition: &Tensor,
    ) -> poco_diffusion::Result<Tensor> {
        let batch = noisy.dims()[0];
        let clean = target(batch);
        let n = H * DA;
        let mut out = Vec::new();
        for b in 0..batch {
            let x = &noisy.data()[b * n..(b + 1) * n];
            let x0 = &clean[b * n..(b + 1) * n];
            let t = times[b];
            match &self.oracle {
                Oracle::Diffusion(schedule, prediction) => {
                    let a = schedule.alpha_cumprod(t as usize);
                    for (&xi, &ci) in x.iter().zip(x0) {
                        out.push(match prediction {
                            Prediction::Epsilon => {
                                ((xi as f64 - a.sqrt() * ci as f64) / (1.0 - a).sqrt()) as f32
                            }
                            Prediction::Sample => ci,
                        });
                    }
                }
                Oracle::Reference(schedule) => {
                    let (a, s) = (
                        schedule.alpha_bar(t as usize),
                        schedule.beta_bar(t as usize),
                    );
                    for row in 0..H {
                        let xr = &x[row * DA..(row + 1) * DA];
                        let cr = &x0[row * DA..(row + 1) * DA];
                        out.extend(cr.iter().map(|c| -c));
                        out.extend(
                            xr.iter().zip(cr).map(|(&xi, &ci)| {
                                ((xi as f64 - (a - 1.0) * -(ci as f64)) / s) as f32
                            }),
                        );
                    }
                }
                Oracle::Flow(scale) => {
                    let tau = t / scale;
                    out.extend(x.iter().zip(x0).map(|(&xi, &ci)| (ci - xi) / (1.0 - tau)));
                }
            }
        }
        Ok(Tensor::from_vec(out, &[batch, H, self.outputs])?)
    }
}

fn schedule_alpha(t: usize) -> f64 {
    DiffusionConfig::default()
        .schedule()
        .unwrap()
        .alpha_cumprod(t)
}

fn max_gap(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn every_generator_with_an_oracle_denoiser_lands_on_the_target_for_any_step_count() {
    let batch = 3;
    let condition = Tensor::zeros(&[batch, 1]).unwrap();
    let goal = target(batch);
    for prediction in [Prediction::Epsilon, Prediction::Sample] {
        let objective = DiffusionConfig {
            prediction,
            ..DiffusionConfig::default()
        };
        let schedule = objective.schedule().unwrap();
        let oracle = OracleDenoiser {
            oracle: Oracle::Diffusion(schedule, prediction),
            outputs: DA,
        };
        let ddpm = Ddpm::new(
            DdpmConfig {
                objective,
                ..DdpmConfig::default()
            },
            chunk(),
        )
        .unwrap();
        for eta in [0.0, 1.0] {
            for spacing in [TimestepSpacing::Leading, TimestepSpacing::Trailing] {
                let ddim = Ddim::new(
                    DdimConfig {
                        objective,
                        eta,
                        spacing,
                        ..DdimConfig::default()
                    },
                    chunk(),
                )
                .unwrap();
                for steps in [1usize, 2, 5, 15, 100] {
                    let out = ddim
                        .sample(&oracle, &condition, steps, &mut Rng::new(1))
                        .unwrap();
                    // The last step forms Â_0 at its grid point; recovering A_0 from an
                    // ε-prediction divides f32 rounding by √ᾱ_t (5e-4 at t = 99, where the
                    // one-step trailing grid starts).
                    let grid = poco_diffusion::ddim_timesteps(100, steps, spacing).unwrap();
                    let last = *grid.last().unwrap();
                    let amplification = match prediction {
                        Prediction::Epsilon => 1.0 / schedule_alpha(last).sqrt() as f32,
                        Prediction::Sample => 1.0,
                    };
                    let tol = 1e-5 + 8.0 * f32::EPSILON * amplification;
                    assert!(
                        max_gap(out.data(), &goal) < tol,
                        "ddim {prediction:?} η={eta} {spacing:?} {steps}"
                    );
                }
            }
        }
        for steps in [100usize, 5] {
            let out = ddpm
                .sample(&oracle, &condition, steps, &mut Rng::new(2))
                .unwrap();
            assert!(
                max_gap(out.data(), &goal) < 1e-5,
                "ddpm {prediction:?} {steps}"
            );
        }
    }
    for eta in [0.0, 0.5] {
        let generator = ReferenceGuided::new(
            ReferenceGuidedConfig {
                eta,
                ..ReferenceGuidedConfig::default()
            },
            chunk(),
        )
        .unwrap();
        let oracle = OracleDenoiser {
            oracle: Oracle::Reference(generator.schedule().clone()),
            outputs: 2 * DA,
        };
        for steps in [1usize, 2, 5, 100] {
            let mut trace = SamplingTrace::default();
            let out = generator
                .sample_traced(
                    &oracle,
                    &condition,
                    steps,
                    &mut Rng::new(3),
                    Some(&mut trace),
                )
                .unwrap();
            assert!(
                max_gap(out.data(), &goal) < 1e-5,
                "reference η={eta} {steps}"
            );
            // The heads agree exactly, so the recorded disagreement is zero at every step.
            assert_eq!(trace.disagreements.len(), steps);
            assert!(trace.disagreement_norms().iter().all(|&d| d < 1e-5));
        }
    }
    let flow = FlowMatching::new(FlowMatchingConfig::default(), chunk()).unwrap();
    let oracle = OracleDenoiser {
        oracle: Oracle::Flow(FlowMatchingConfig::default().time_scale),
        outputs: DA,
    };
    for steps in [1usize, 2, 5, 100] {
        let out = flow
            .sample(&oracle, &condition, steps, &mut Rng::new(4))
            .unwrap();
        assert!(max_gap(out.data(), &goal) < 1e-5, "flow {steps}");
    }
}

#[test]
fn traces_record_every_state_from_noise_to_the_returned_chunk() {
    let batch = 2;
    let condition = Tensor::zeros(&[batch, 1]).unwrap();
    let generator = ReferenceGuided::new(ReferenceGuidedConfig::default(), chunk()).unwrap();
    let oracle = OracleDenoiser {
        oracle: Oracle::Reference(generator.schedule().clone()),
        outputs: 2 * DA,
    };
    let mut trace = SamplingTrace::default();
    let out = generator
        .sample_traced(&oracle, &condition, 5, &mut Rng::new(5), Some(&mut trace))
        .unwrap();
    assert_eq!(trace.times, vec![100.0, 80.0, 60.0, 40.0, 20.0, 0.0]);
    assert_eq!(trace.states.len(), 6);
    assert_eq!(trace.clean_estimates.len(), 5);
    assert_eq!(trace.states.last().unwrap(), &out.to_vec());
    let distances = trace.distances_to(&target(batch)).unwrap();
    assert!(distances[0] > 0.5 && distances[5] < 1e-5);
    // With exact heads the update from t to s is −(ᾱ_t − ᾱ_s)A_ref − (β̄_t − β̄_s)ε and the
    // direction to the target is −ᾱ_t A_ref − β̄_t ε, with ε the starting noise (β̄_T = 1).
    let cosines = trace.update_cosines(&target(batch)).unwrap();
    let schedule = generator.schedule();
    let noise = &trace.states[0];
    let reference: Vec<f32> = target(batch).iter().map(|a| -a).collect();
    let n = H * DA;
    for (k, pair) in [100usize, 80, 60, 40, 20, 0].windows(2).enumerate() {
        let (t, s) = (pair[0], pair[1]);
        let da = schedule.alpha_bar(t) - schedule.alpha_bar(s);
        let db = schedule.beta_bar(t) - schedule.beta_bar(s);
        let (at, bt) = (schedule.alpha_bar(t), schedule.beta_bar(t));
        let mut mean = 0.0;
        for b in 0..batch {
            let (mut dot, mut uu, mut gg) = (0.0f64, 0.0f64, 0.0f64);
            for i in b * n..(b + 1) * n {
                let u = -da * reference[i] as f64 - db * noise[i] as f64;
                let g = -at * reference[i] as f64 - bt * noise[i] as f64;
                dot += u * g;
                uu += u * u;
                gg += g * g;
            }
            mean += dot / (uu.sqrt() * gg.sqrt()) / batch as f64;
        }
        assert!(
            (cosines[k] as f64 - mean).abs() < 1e-4,
            "step {k}: {} vs {mean}",
            cosines[k]
        );
    }
    // The last update (to the clean step) goes straight to the target.
    assert!((cosines[4] - 1.0).abs() < 1e-5);
}

/// A denoiser whose output is a trainable constant: enough to check losses and gradients.
fn mlp(store: &ParamStore, outputs: usize) -> MlpDenoiser {
    MlpDenoiser::new(
        &store.root().pp("denoiser"),
        MlpDenoiserConfig {
            horizon: H,
            action_dim: DA,
            output_dim: outputs,
            condition_dim: 1,
            hidden: vec![16],
            time_embed_dim: 8,
        },
    )
    .unwrap()
}

struct Zeros(usize);

impl Denoiser for Zeros {
    fn action_dim(&self) -> usize {
        DA
    }
    fn output_dim(&self) -> usize {
        self.0
    }
    fn condition_dim(&self) -> usize {
        1
    }
    fn forward(
        &self,
        noisy: &Tensor,
        _times: &[f32],
        _c: &Tensor,
    ) -> poco_diffusion::Result<Tensor> {
        Ok(Tensor::zeros(&[noisy.dims()[0], H, self.0])?)
    }
}

#[test]
fn reference_loss_weighs_each_head_by_its_lambda() {
    let batch = 4;
    let actions = Tensor::from_vec(target(batch), &[batch, H, DA]).unwrap();
    let condition = Tensor::zeros(&[batch, 1]).unwrap();
    let mean_sq_actions: f32 =
        target(batch).iter().map(|a| a * a).sum::<f32>() / (batch * H * DA) as f32;
    // With a zero output, λ_ref = 1, λ_ε = 0 leaves exactly MSE(A_ref, 0) = mean(A_0²).
    let only_ref = ReferenceGuided::new(
        ReferenceGuidedConfig {
            lambda_ref: 1.0,
            lambda_eps: 0.0,
            ..ReferenceGuidedConfig::default()
        },
        chunk(),
    )
    .unwrap();
    let loss = only_ref
        .training_loss(&Zeros(2 * DA), &actions, &condition, &mut Rng::new(7))
        .unwrap();
    assert!((loss.item().unwrap() - mean_sq_actions).abs() < 1e-6);
    // λ_ref = 0, λ_ε = 2 leaves 2·mean(ε²) for the noise the loss drew: replay the draws
    // (per entry: the step, then H·Da normals).
    let only_eps = ReferenceGuided::new(
        ReferenceGuidedConfig {
            lambda_ref: 0.0,
            lambda_eps: 2.0,
            ..ReferenceGuidedConfig::default()
        },
        chunk(),
    )
    .unwrap();
    let loss = only_eps
        .training_loss(&Zeros(2 * DA), &actions, &condition, &mut Rng::new(8))
        .unwrap();
    let mut replay = Rng::new(8);
    let mut sum = 0.0f32;
    for _ in 0..batch {
        replay.below(100);
        for _ in 0..H * DA {
            sum += replay.normal().powi(2);
        }
    }
    assert!((loss.item().unwrap() - 2.0 * sum / (batch * H * DA) as f32).abs() < 1e-5);
}

#[test]
fn the_same_seed_reproduces_losses_and_samples_bit_for_bit() {
    let batch = 5;
    let actions = Tensor::from_vec(target(batch), &[batch, H, DA]).unwrap();
    let condition = Tensor::ones(&[batch, 1]).unwrap();
    let generators: Vec<Box<dyn ActionGenerator>> = vec![
        Box::new(Ddpm::new(DdpmConfig::default(), chunk()).unwrap()),
        Box::new(
            Ddim::new(
                DdimConfig {
                    eta: 0.5,
                    ..DdimConfig::default()
                },
                chunk(),
            )
            .unwrap(),
        ),
        Box::new(
            ReferenceGuided::new(
                ReferenceGuidedConfig {
                    eta: 0.3,
                    ..ReferenceGuidedConfig::default()
                },
                chunk(),
            )
            .unwrap(),
        ),
        Box::new(FlowMatching::new(FlowMatchingConfig::default(), chunk()).unwrap()),
    ];
    for generator in &generators {
        let store = ParamStore::new(9);
        let model = mlp(&store, generator.denoiser_output_dim());
        let run = |seed: u64| {
            let loss = generator
                .training_loss(&model, &actions, &condition, &mut Rng::new(seed))
                .unwrap();
            let sample = generator
                .sample(&model, &condition, 7, &mut Rng::new(seed))
                .unwrap();
            (loss, sample)
        };
        let (l1, s1) = run(11);
        let (l2, s2) = run(11);
        let (l3, _) = run(12);
        assert!(l1.bit_eq(&l2) && s1.bit_eq(&s2), "{}", generator.name());
        assert!(!l1.bit_eq(&l3), "{}", generator.name());
    }
}

#[test]
fn gradients_reach_the_denoiser_and_the_condition() {
    let batch = 3;
    let actions = Tensor::from_vec(target(batch), &[batch, H, DA]).unwrap();
    let generator = ReferenceGuided::new(ReferenceGuidedConfig::default(), chunk()).unwrap();
    let store = ParamStore::new(10);
    let model = mlp(&store, 2 * DA);
    let condition = Tensor::ones(&[batch, 1]).unwrap().with_grad();
    let loss = generator
        .training_loss(&model, &actions, &condition, &mut Rng::new(1))
        .unwrap();
    let grads = loss.backward().unwrap();
    assert!(
        grads
            .wrt(&condition)
            .is_some_and(|g| g.data().iter().any(|&v| v != 0.0))
    );
    for param in store.trainable() {
        assert!(grads.get(&param).is_some(), "{}", param.name());
    }
}

#[test]
fn a_pair_of_denoisers_serves_the_two_heads() {
    let batch = 2;
    let store = ParamStore::new(12);
    let pair = DenoiserPair::new(mlp(&store, DA), {
        let other = ParamStore::new(13);
        mlp(&other, DA)
    })
    .unwrap();
    assert_eq!(pair.output_dim(), 2 * DA);
    let noisy = Tensor::from_vec(target(batch), &[batch, H, DA]).unwrap();
    let condition = Tensor::zeros(&[batch, 1]).unwrap();
    let times = [30.0, 70.0];
    let both = pair.forward(&noisy, &times, &condition).unwrap();
    let first = pair.first().forward(&noisy, &times, &condition).unwrap();
    let fast = pair
        .predict(noisy.data(), batch, H, &times, condition.data())
        .unwrap();
    assert_eq!(both.dims(), &[batch, H, 2 * DA]);
    assert_eq!(both.to_vec(), fast);
    for row in 0..batch * H {
        assert_eq!(
            &both.data()[row * 2 * DA..row * 2 * DA + DA],
            &first.data()[row * DA..(row + 1) * DA]
        );
    }
    let generator = ReferenceGuided::new(ReferenceGuidedConfig::default(), chunk()).unwrap();
    let actions = Tensor::from_vec(target(batch), &[batch, H, DA]).unwrap();
    let loss = generator
        .training_loss(&pair, &actions, &condition, &mut Rng::new(0))
        .unwrap();
    assert!(loss.item().unwrap().is_finite());
    let third = ParamStore::new(14);
    let mismatched = DenoiserPair::new(
        mlp(&third, DA),
        MlpDenoiser::new(
            &third.root().pp("other"),
            MlpDenoiserConfig {
                horizon: H,
                action_dim: DA,
                output_dim: DA,
                condition_dim: 2,
                hidden: vec![4],
                time_embed_dim: 4,
            },
        )
        .unwrap(),
    );
    assert!(mismatched.is_err());
}

#[test]
fn mismatched_denoisers_shapes_and_non_finite_inputs_are_errors() {
    let batch = 2;
    let condition = Tensor::zeros(&[batch, 1]).unwrap();
    let actions = Tensor::from_vec(target(batch), &[batch, H, DA]).unwrap();
    let reference = ReferenceGuided::new(ReferenceGuidedConfig::default(), chunk()).unwrap();
    let err = reference
        .sample(&Zeros(DA), &condition, 5, &mut Rng::new(0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("6 outputs per step"), "{err}");
    let ddpm = Ddpm::new(DdpmConfig::default(), chunk()).unwrap();
    let wrong_actions = Tensor::zeros(&[batch, H + 1, DA]).unwrap();
    let err = ddpm
        .training_loss(&Zeros(DA), &wrong_actions, &condition, &mut Rng::new(0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("actions"), "{err}");
    let nan = Tensor::from_vec(vec![f32::NAN, 0.0], &[batch, 1]).unwrap();
    assert!(
        ddpm.training_loss(&Zeros(DA), &actions, &nan, &mut Rng::new(0))
            .is_err()
    );
    assert!(ddpm.sample(&Zeros(DA), &nan, 5, &mut Rng::new(0)).is_err());
    let wide = Tensor::zeros(&[batch, 2]).unwrap();
    assert!(ddpm.sample(&Zeros(DA), &wide, 5, &mut Rng::new(0)).is_err());
    for steps in [0usize, 101] {
        let err = ddpm
            .sample(&Zeros(DA), &condition, steps, &mut Rng::new(0))
            .unwrap_err()
            .to_string();
        assert!(err.contains("steps"), "{err}");
    }
    let flow = FlowMatching::new(FlowMatchingConfig::default(), chunk()).unwrap();
    assert!(
        flow.sample(&Zeros(DA), &condition, 0, &mut Rng::new(0))
            .is_err()
    );
}

#[test]
fn generator_configs_build_each_generator_by_name_from_toml() {
    let cases = [
        ("kind = \"ddpm\"", "ddpm", 100),
        (
            "kind = \"ddim\"\neta = 0.0\nspacing = \"trailing\"",
            "ddim",
            15,
        ),
        (
            "kind = \"reference_guided\"\nlambda_eps = 0.5\n[schedule]\nbeta_squared = { kind = \"increasing\", power = 3.0 }",
            "reference_guided",
            5,
        ),
        (
            "kind = \"flow_matching\"\ntime_scale = 1000.0",
            "flow_matching",
            5,
        ),
    ];
    for (text, name, steps) in cases {
        let config: GeneratorConfig =
            toml::from_str(text).unwrap_or_else(|e| panic!("{text}: {e}"));
        let generator = config.build(chunk()).unwrap();
        assert_eq!((generator.name(), generator.default_steps()), (name, steps));
    }
    let err = toml::from_str::<GeneratorConfig>("kind = \"ddim\"\netaa = 0.1")
        .unwrap_err()
        .to_string();
    assert!(err.contains("etaa"), "{err}");
    assert!(toml::from_str::<GeneratorConfig>("kind = \"consistency\"").is_err());
    let bad: GeneratorConfig = toml::from_str("kind = \"ddim\"\neta = 3.0").unwrap();
    assert!(bad.build(chunk()).is_err());
}
