//! Generators from outside the crate: registered under a kind, named by a config, built, trained
//! and sampled through the generic loop; unknown kinds listed; the built-in kinds' serialised
//! form unchanged.

use poco_diffusion::{
    ActionGenerator, BUILT_IN_GENERATORS, ChunkShape, DdimConfig, DdpmConfig, Denoiser,
    DiffusionError, FlowMatchingConfig, GeneratorConfig, MlpDenoiser, MlpDenoiserConfig,
    ReferenceGuidedConfig, ReferenceObjective, Result, Sampler, SamplingTrace, Scheduler,
    SchedulerStep, register_generator, registered_generators,
};
use poco_tensor::{ParamStore, Rng, Tensor};

/// Moves `1 − factor` of the way to the denoiser's output at every step of `0, 1, …, steps`;
/// trained to output the clean chunk from pure noise.
struct Damped {
    chunk: ChunkShape,
    factor: f32,
    limit: Option<usize>,
}

impl Scheduler for Damped {
    type Time = usize;
    fn timesteps(&self, steps: usize) -> Result<Vec<usize>> {
        if steps == 0 || self.limit.is_some_and(|l| steps > l) {
            return Err(DiffusionError::InvalidSampling {
                what: "damped",
                reason: format!("steps = {steps}"),
            });
        }
        Ok((0..=steps).collect())
    }
    fn trace_time(&self, k: usize) -> f32 {
        k as f32
    }
    fn step(
        &self,
        _from: usize,
        _to: usize,
        sample: &[f32],
        output: &[f32],
        _noise: Option<&[f32]>,
    ) -> Result<SchedulerStep> {
        Ok(SchedulerStep {
            next: sample
                .iter()
                .zip(output)
                .map(|(&a, &o)| self.factor * a + (1.0 - self.factor) * o)
                .collect(),
            clean_estimate: output.to_vec(),
            disagreement: None,
        })
    }
}

impl ActionGenerator for Damped {
    fn name(&self) -> &'static str {
        "damped"
    }
    fn chunk(&self) -> ChunkShape {
        self.chunk
    }
    fn default_steps(&self) -> usize {
        4
    }
    fn max_steps(&self) -> Option<usize> {
        self.limit
    }
    fn training_loss(
        &self,
        denoiser: &dyn Denoiser,
        actions: &Tensor,
        condition: &Tensor,
        rng: &mut Rng,
    ) -> Result<Tensor> {
        let noise = Tensor::randn(actions.dims(), rng)?;
        let times = vec![0.0; actions.dims()[0]];
        Ok(denoiser
            .forward(&noise, &times, condition)?
            .mse_loss(actions)?)
    }
    fn sampler(&self) -> &dyn Sampler {
        self
    }
}

/// Registers [`Damped`] under `kind`: `factor` (default 0.5) and `max_steps` (default none),
/// nothing else.
fn register_damped(kind: &str) {
    register_generator(kind, |params, chunk| {
        let mut damped = Damped {
            chunk,
            factor: 0.5,
            limit: None,
        };
        for (key, value) in params {
            match (key.as_str(), value) {
                ("factor", toml::Value::Float(f)) => damped.factor = *f as f32,
                ("max_steps", toml::Value::Integer(n)) => damped.limit = Some(*n as usize),
                _ => {
                    return Err(DiffusionError::InvalidConfig {
                        what: "damped",
                        reason: format!("unknown or ill-typed parameter `{key}`"),
                    });
                }
            }
        }
        Ok(Box::new(damped) as Box<dyn ActionGenerator>)
    })
    .unwrap();
}

fn build_error(config: &GeneratorConfig) -> String {
    match config.build(ChunkShape::new(4, 2).unwrap()) {
        Ok(g) => panic!("built {}", g.name()),
        Err(e) => e.to_string(),
    }
}

fn mlp(outputs: usize) -> MlpDenoiser {
    let store = ParamStore::new(2);
    MlpDenoiser::new(
        &store.root().pp("denoiser"),
        MlpDenoiserConfig {
            horizon: 4,
            action_dim: 2,
            output_dim: outputs,
            condition_dim: 3,
            hidden: vec![16],
            time_embed_dim: 4,
        },
    )
    .unwrap()
}

#[test]
fn a_registered_generator_parses_builds_trains_and_samples_from_a_config() {
    register_damped("test_damped");
    assert!(registered_generators().contains(&"test_damped".to_string()));
    let text = "kind = \"test_damped\"\nfactor = 0.25\nmax_steps = 8\n";
    let config: GeneratorConfig = toml::from_str(text).unwrap();
    let mut params = toml::Table::new();
    params.insert("factor".into(), toml::Value::Float(0.25));
    params.insert("max_steps".into(), toml::Value::Integer(8));
    assert_eq!(
        config,
        GeneratorConfig::Registered {
            kind: "test_damped".into(),
            params
        }
    );
    assert_eq!(config.kind(), "test_damped");
    assert_eq!(config.default_steps().unwrap(), 4);
    assert_eq!(config.max_steps().unwrap(), Some(8));

    let generator = config.build(ChunkShape::new(4, 2).unwrap()).unwrap();
    let denoiser = mlp(generator.denoiser_output_dim());
    let mut rng = Rng::new(3);
    let condition = Tensor::randn(&[5, 3], &mut rng).unwrap();
    let actions = Tensor::rand_uniform(&[5, 4, 2], -1.0, 1.0, &mut rng).unwrap();
    let loss = generator
        .training_loss(&denoiser, &actions, &condition, &mut rng)
        .unwrap();
    assert!(!loss.backward().unwrap().is_empty());

    let mut trace = SamplingTrace::default();
    let steps = generator.default_steps();
    let chunks = generator
        .sample_traced(&denoiser, &condition, steps, &mut rng, Some(&mut trace))
        .unwrap();
    assert_eq!(chunks.dims(), &[5, 4, 2]);
    assert_eq!(trace.states.len(), steps + 1);
    assert_eq!(trace.clean_estimates.len(), steps);
    assert_eq!(trace.times, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
    assert_eq!(trace.states[steps], chunks.to_vec());
    assert!(
        generator
            .sample(&denoiser, &condition, 9, &mut rng)
            .is_err()
    );

    // Written back: `kind` first, then the parameters flat; and read again.
    assert_eq!(toml::to_string(&config).unwrap(), text);
    let json = serde_json::to_string(&config).unwrap();
    assert_eq!(
        json,
        r#"{"kind":"test_damped","factor":0.25,"max_steps":8}"#
    );
    assert_eq!(
        serde_json::from_str::<GeneratorConfig>(&json).unwrap(),
        config
    );
}

#[test]
fn a_registered_generators_bad_parameters_fail_at_build_not_at_parse() {
    register_damped("test_damped_params");
    let config: GeneratorConfig =
        toml::from_str("kind = \"test_damped_params\"\nfactorr = 0.25").unwrap();
    let err = build_error(&config);
    assert!(err.contains("factorr"), "{err}");
    assert!(config.default_steps().is_err());
    assert!(config.max_steps().is_err());
}

#[test]
fn unknown_kinds_are_refused_naming_them_and_listing_every_allowed_kind() {
    register_damped("test_damped_listed");
    for err in [
        toml::from_str::<GeneratorConfig>("kind = \"consistency\"")
            .unwrap_err()
            .to_string(),
        serde_json::from_str::<GeneratorConfig>(r#"{"kind": "consistency"}"#)
            .unwrap_err()
            .to_string(),
    ] {
        assert!(err.contains("`consistency`"), "{err}");
        for kind in BUILT_IN_GENERATORS.iter().chain(&["test_damped_listed"]) {
            assert!(err.contains(&format!("`{kind}`")), "{kind}: {err}");
        }
    }
    assert!(GeneratorConfig::allowed_kinds().starts_with(&BUILT_IN_GENERATORS.map(String::from)));
    let err = toml::from_str::<GeneratorConfig>("eta = 0.1")
        .unwrap_err()
        .to_string();
    assert!(err.contains("missing field `kind`"), "{err}");

    // A hand-made config of a kind nobody registered parses nowhere and builds nothing.
    let orphan = GeneratorConfig::Registered {
        kind: "test_never_registered".into(),
        params: toml::Table::new(),
    };
    let err = build_error(&orphan);
    assert!(err.contains("`test_never_registered`"), "{err}");
    assert!(err.contains("reference_guided"), "{err}");
}

#[test]
fn built_in_kinds_cannot_be_registered_over() {
    for kind in BUILT_IN_GENERATORS.iter().chain(&[""]) {
        let err = register_generator(kind, |_, _| unreachable!()).unwrap_err();
        assert!(err.to_string().contains("built-in"), "{err}");
    }
    let config: GeneratorConfig = toml::from_str("kind = \"ddim\"").unwrap();
    assert_eq!(config, GeneratorConfig::Ddim(DdimConfig::default()));
}

#[test]
fn built_in_fields_are_still_checked_by_name() {
    for (text, field) in [
        ("kind = \"ddim\"\nbogus = 1", "bogus"),
        ("kind = \"ddpm\"\n[objective]\nbogus = 1", "bogus"),
        ("kind = \"flow_matching\"\ntime_scale = \"x\"", "f32"),
        (
            "kind = \"reference_guided\"\nobjective = \"nope\"",
            "reference_and_noise",
        ),
    ] {
        let err = toml::from_str::<GeneratorConfig>(text)
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "{text}: {err}");
    }
    let err = serde_json::from_str::<GeneratorConfig>(r#"{"kind":"ddim","bogus":1}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown field `bogus`"), "{err}");
}

/// The built-in configs' TOML and JSON, byte for byte as the derived `#[serde(tag = "kind")]`
/// enum wrote them before the registry (measured on commit 8342f5d): run directories and config
/// fingerprints depend on them.
#[test]
fn built_in_kinds_serialise_exactly_as_before_and_round_trip() {
    let objective_json = r#""objective":{"num_train_steps":100,"beta_schedule":{"kind":"squared_cos_cap_v2"},"prediction":"epsilon","clip_sample":true}"#;
    let objective_toml = "[objective]\nnum_train_steps = 100\nprediction = \"epsilon\"\nclip_sample = true\n\n[objective.beta_schedule]\nkind = \"squared_cos_cap_v2\"\n";
    let schedule_json = r#""schedule":{"alpha":{"kind":"decreasing","power":1.0},"beta_squared":{"kind":"increasing","power":1.0},"noise_scale":1.0}"#;
    let schedule_toml = "[schedule]\nnoise_scale = 1.0\n\n[schedule.alpha]\nkind = \"decreasing\"\npower = 1.0\n\n[schedule.beta_squared]\nkind = \"increasing\"\npower = 1.0\n";
    let cases = [
        (
            GeneratorConfig::Ddpm(DdpmConfig::default()),
            format!(r#"{{"kind":"ddpm",{objective_json},"spacing":"leading"}}"#),
            format!("kind = \"ddpm\"\nspacing = \"leading\"\n\n{objective_toml}"),
        ),
        (
            GeneratorConfig::Ddim(DdimConfig {
                eta: 0.25,
                ..DdimConfig::default()
            }),
            format!(
                r#"{{"kind":"ddim",{objective_json},"eta":0.25,"spacing":"leading","sample_direction":"derived"}}"#
            ),
            format!(
                "kind = \"ddim\"\neta = 0.25\nspacing = \"leading\"\nsample_direction = \"derived\"\n\n{objective_toml}"
            ),
        ),
        (
            GeneratorConfig::ReferenceGuided(ReferenceGuidedConfig::default()),
            format!(
                r#"{{"kind":"reference_guided","num_train_steps":100,{schedule_json},"lambda_ref":1.0,"lambda_eps":1.0,"clip_reference":true,"eta":0.0}}"#
            ),
            format!(
                "kind = \"reference_guided\"\nnum_train_steps = 100\nlambda_ref = 1.0\nlambda_eps = 1.0\nclip_reference = true\neta = 0.0\n\n{schedule_toml}"
            ),
        ),
        (
            GeneratorConfig::ReferenceGuided(ReferenceGuidedConfig {
                objective: ReferenceObjective::Reference,
                ..ReferenceGuidedConfig::default()
            }),
            format!(
                r#"{{"kind":"reference_guided","num_train_steps":100,{schedule_json},"lambda_ref":1.0,"lambda_eps":1.0,"clip_reference":true,"eta":0.0,"objective":"reference"}}"#
            ),
            format!(
                "kind = \"reference_guided\"\nnum_train_steps = 100\nlambda_ref = 1.0\nlambda_eps = 1.0\nclip_reference = true\neta = 0.0\nobjective = \"reference\"\n\n{schedule_toml}"
            ),
        ),
        (
            GeneratorConfig::FlowMatching(FlowMatchingConfig::default()),
            r#"{"kind":"flow_matching","time_scale":100.0}"#.to_string(),
            "kind = \"flow_matching\"\ntime_scale = 100.0\n".to_string(),
        ),
    ];
    for (config, json, toml_text) in cases {
        assert_eq!(serde_json::to_string(&config).unwrap(), json);
        assert_eq!(toml::to_string(&config).unwrap(), toml_text);
        assert_eq!(
            serde_json::from_str::<GeneratorConfig>(&json).unwrap(),
            config
        );
        assert_eq!(
            toml::from_str::<GeneratorConfig>(&toml_text).unwrap(),
            config
        );
    }
}

#[test]
fn step_counts_come_from_the_generators() {
    let chunk = ChunkShape::new(4, 2).unwrap();
    for (config, default, max) in [
        (GeneratorConfig::Ddpm(DdpmConfig::default()), 100, Some(100)),
        (GeneratorConfig::Ddim(DdimConfig::default()), 15, Some(100)),
        (
            GeneratorConfig::ReferenceGuided(ReferenceGuidedConfig {
                num_train_steps: 50,
                ..ReferenceGuidedConfig::default()
            }),
            5,
            Some(50),
        ),
        (
            GeneratorConfig::FlowMatching(FlowMatchingConfig::default()),
            5,
            None,
        ),
    ] {
        assert_eq!(config.default_steps().unwrap(), default, "{config:?}");
        assert_eq!(config.max_steps().unwrap(), max, "{config:?}");
        let generator = config.build(chunk).unwrap();
        assert_eq!(generator.default_steps(), default);
        assert_eq!(generator.max_steps(), max);
    }
}
