//! The proof that a component plugs in without editing poco: the fusion and the sampler that
//! `crates/eval/examples/custom_components.rs` defines and registers train a policy named by
//! config alone, which then loads from its run directory and samples on its own time grid.

#[allow(dead_code)]
#[path = "../crates/eval/examples/custom_components.rs"]
mod custom_components;

use poco_data::EpisodeWriter;
use poco_eval::policy::Policy;
use poco_eval::progress::ProgressMode;
use poco_eval::testing::{TempDir, sane_episode, tiny_config};
use poco_eval::train::{TrainOptions, train};
use poco_tensor::Rng;

const EXTRA: &str = "\
[tactile]
encoder = \"contact_only\"
feature_dim = 16
marker_widths = [8, 16]
[fusion]
kind = \"gated_sum\"
[fusion.params]
gate_bias = 1.5
[generator]
kind = \"flow_power\"
power = 1.5
";

#[test]
fn a_fusion_and_a_sampler_registered_outside_poco_train_a_policy_named_by_config() {
    // Unregistered, the config is refused with the registered kinds listed.
    let unknown = poco_eval::PolicyConfig::from_toml_str("[fusion]\nkind = \"gated_sum\"\n")
        .map(|_| ())
        .err();
    custom_components::register().unwrap();
    if let Some(e) = unknown {
        assert!(e.to_string().contains("contact_attention"), "{e}");
    }
    // The example's own config parses once both are registered.
    let example = poco_eval::PolicyConfig::from_toml_str(custom_components::CONFIG).unwrap();
    assert_eq!(example.fusion.kind, "gated_sum");
    // Bad parameters of the registered fusion name the key.
    let bad = poco_eval::PolicyConfig::from_toml_str(
        "[tactile]\nencoder = \"contact_only\"\n[fusion]\nkind = \"gated_sum\"\n\
         [fusion.params]\ngate_bias = \"high\"\n",
    )
    .unwrap_err()
    .to_string();
    assert!(
        bad.contains("fusion.params") && bad.contains("gate_bias"),
        "{bad}"
    );

    let dir = TempDir::new("custom-components");
    let data = dir.path().join("demos.mcap");
    let mut writer = EpisodeWriter::create(&data).unwrap();
    for seed in 0..3 {
        writer.write_episode(&sane_episode(seed, 12, 8)).unwrap();
    }
    writer.finish().unwrap();
    let config = tiny_config(EXTRA);
    let run = dir.path().join("run");
    let summary = train(&TrainOptions {
        config: Some(config.clone()),
        data,
        pose: None,
        out: run.clone(),
        resume: false,
        epochs: None,
        stop_after: None,
        progress: ProgressMode::Silent,
        interrupt: None,
        shards: Some(1),
        inject_nonfinite_loss: Vec::new(),
    })
    .unwrap();
    assert!(
        summary.final_train_loss.is_some_and(f32::is_finite),
        "{summary:?}"
    );

    let mut policy = Policy::load(&run).unwrap();
    assert_eq!(
        policy.encoder().fusion().map(|f| f.name()),
        Some("gated_sum")
    );
    assert_eq!(policy.generator().name(), "flow_power");
    assert_eq!(policy.generator().default_steps(), 5);
    let episode = sane_episode(7, 4, 8);
    let history: Vec<_> = episode.steps[..2]
        .iter()
        .map(|s| s.observation.clone())
        .collect();
    let p = policy.predict(&history, Some(4), &mut Rng::new(3)).unwrap();
    assert_eq!((p.chunk.len(), p.steps), (16, 4));
    assert!(
        p.chunk
            .iter()
            .all(|a| a.to_vector().iter().all(|v| v.is_finite()))
    );
    // The sampler visits its own grid: τ_k = (k/4)^1.5.
    let mut trace = poco_diffusion::SamplingTrace::default();
    let obs = policy.observation_batch(&history).unwrap();
    let encoded =
        poco_tensor::no_grad(|| policy.encoder().encode(&obs, poco_tensor::nn::Mode::Eval))
            .unwrap();
    policy
        .generator()
        .sample_traced(
            policy.denoiser(),
            &encoded.condition,
            4,
            &mut Rng::new(3),
            Some(&mut trace),
        )
        .unwrap();
    let want: Vec<f32> = (0..=4).map(|k| (k as f32 / 4.0).powf(1.5)).collect();
    assert_eq!(trace.times, want);
}
