//! Every generator, with the MLP denoiser, learns the conditional 2-D mixture
//! (`poco_diffusion::toy::ConditionalMixture`: condition 0 → 2 modes, condition 1 → 4 modes,
//! σ = 0.08, modes ≥ 1 apart).
//!
//! Pass criteria, per condition, over 1000 samples:
//! - coverage: a sample belongs to the nearest mode centre if it lies within 4σ of it; every
//!   mode must hold at least half of its share (≥ 0.5/K of the samples) and at most 10 % of the
//!   samples may lie outside every mode;
//! - moments: the sample mean within 0.1 of the mixture mean in each coordinate, the sample
//!   standard deviation within 25 % of the mixture's in each coordinate.
//!
//! Training: an MLP of 3 × 64 SiLU units, 1500 AdamW steps of 256 rows, cosine learning rate
//! peaking at 1e-2, one thread (products this small are faster sequential). Sampling: the full
//! grid of 100 steps, where each sampler should be accurate; how the error grows with fewer
//! steps is measured by `examples/steps_sweep.rs` (docs/benchmarks.md), not asserted.

use poco_diffusion::toy::ConditionalMixture;
use poco_diffusion::{
    ActionGenerator, ChunkShape, Ddim, DdimConfig, Ddpm, DdpmConfig, FlowMatching,
    FlowMatchingConfig, MlpDenoiser, MlpDenoiserConfig, ReferenceGuided, ReferenceGuidedConfig,
};
use poco_tensor::{ParamStore, Rng};

const TRAIN_STEPS: usize = 1500;
const SAMPLES: usize = 1000;

fn mixture() -> ConditionalMixture {
    ConditionalMixture {
        sigma: 0.08,
        ..ConditionalMixture::standard()
    }
}

fn one_thread<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread pool")
        .install(f)
}

/// Trains a fresh MLP with `trainer`'s objective and returns it.
fn trained(trainer: &dyn ActionGenerator, seed: u64) -> MlpDenoiser {
    let store = ParamStore::new(seed);
    let model = MlpDenoiser::new(
        &store.root().pp("denoiser"),
        MlpDenoiserConfig {
            horizon: 1,
            action_dim: 2,
            output_dim: trainer.denoiser_output_dim(),
            condition_dim: 2,
            hidden: vec![64, 64, 64],
            time_embed_dim: 32,
        },
    )
    .expect("valid MLP");
    let losses = mixture()
        .train(
            trainer,
            &model,
            &store,
            TRAIN_STEPS,
            256,
            1e-2,
            &mut Rng::new(seed + 1),
        )
        .expect("training runs");
    let head: f32 = losses[..50].iter().sum::<f32>() / 50.0;
    let tail: f32 = losses[losses.len() - 50..].iter().sum::<f32>() / 50.0;
    assert!(tail < head, "{}: loss {head} → {tail}", trainer.name());
    model
}

fn check_samples(sampler: &dyn ActionGenerator, model: &MlpDenoiser, steps: usize) {
    let mixture = mixture();
    for c in 0..mixture.conditions() {
        let condition = mixture.condition_rows(c, SAMPLES).unwrap();
        let samples = sampler
            .sample(model, &condition, steps, &mut Rng::new(100 + c as u64))
            .unwrap();
        let report = mixture.report(c, samples.data()).unwrap();
        let k = mixture.modes[c].len() as f32;
        let label = format!("{} with {steps} steps, condition {c}", sampler.name());
        eprintln!("{label}: {report:?}");
        assert!(
            report.coverage.covers_all(0.5 / k),
            "{label}: a mode is missing: {:?}",
            report.coverage
        );
        assert!(
            report.coverage.outside as f32 <= 0.10 * SAMPLES as f32,
            "{label}: {} of {SAMPLES} samples lie outside every mode",
            report.coverage.outside
        );
        assert!(
            report.mean_error <= 0.1,
            "{label}: mean off by {}",
            report.mean_error
        );
        assert!(
            report.std_ratio_error <= 0.25,
            "{label}: spread off by {:.0} %",
            100.0 * report.std_ratio_error
        );
    }
}

fn chunk() -> ChunkShape {
    ChunkShape::new(1, 2).unwrap()
}

#[test]
fn ddpm_and_ddim_learn_the_conditional_mixture() {
    one_thread(|| {
        let ddpm = Ddpm::new(DdpmConfig::default(), chunk()).unwrap();
        let ddim = Ddim::new(DdimConfig::default(), chunk()).unwrap();
        let model = trained(&ddpm, 1);
        check_samples(&ddpm, &model, 100);
        check_samples(&ddim, &model, 100);
    });
}

#[test]
fn reference_guided_diffusion_learns_the_conditional_mixture() {
    one_thread(|| {
        let generator = ReferenceGuided::new(ReferenceGuidedConfig::default(), chunk()).unwrap();
        let model = trained(&generator, 2);
        check_samples(&generator, &model, 100);
    });
}

#[test]
fn flow_matching_learns_the_conditional_mixture() {
    one_thread(|| {
        let generator = FlowMatching::new(FlowMatchingConfig::default(), chunk()).unwrap();
        let model = trained(&generator, 3);
        check_samples(&generator, &model, 100);
    });
}
