//! Error vs sampling steps on the toy conditional mixture, for every generator (the shape of the
//! paper's Fig. 7a): trains each objective once with the MLP denoiser, then samples with 1, 2,
//! 5, 10, 15 and 100 steps.
//!
//! ```sh
//! CARGO_TARGET_DIR=/work/targets/diffusion cargo run -p poco-diffusion --release --example steps_sweep
//! # options: --train-steps N (default 3000)  --samples N (default 1000)  --seed N (default 0)
//! #          --width N (MLP hidden width, 128)  --lr-e4 N (peak lr in 1e-4, 30)
//! #          --sigma-e3 N (mode σ in 1e-3, 50)  --threads N (1)  --only eps|ref|flow
//! #          --ref-beta-power P (reference-guided β² ∝ (t/T)^P, 1)
//! ```
//!
//! Metrics per (generator, steps), averaged over the mixture's two conditions:
//! `near` — mean distance of a sample to its nearest mode centre (the data itself: 1.2533 σ =
//! 0.0627); `out` — fraction of samples farther than 4σ from every centre; `w_err` — largest
//! |mode frequency − 1/K|.

use std::time::Instant;

use poco_diffusion::toy::ConditionalMixture;
use poco_diffusion::{
    ActionGenerator, ChunkShape, Ddim, DdimConfig, Ddpm, DdpmConfig, FlowMatching,
    FlowMatchingConfig, MlpDenoiser, MlpDenoiserConfig, ReferenceGuided, ReferenceGuidedConfig,
};
use poco_tensor::{ParamStore, Rng};

/// A training objective (the generator whose loss trains the model) and the samplers that use
/// the trained model.
type Objective<'a> = (
    &'static str,
    &'a dyn ActionGenerator,
    Vec<(&'static str, &'a dyn ActionGenerator)>,
);

fn arg(name: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn denoiser(store: &ParamStore, output_dim: usize, width: usize) -> MlpDenoiser {
    MlpDenoiser::new(
        &store.root().pp("denoiser"),
        MlpDenoiserConfig {
            horizon: 1,
            action_dim: 2,
            output_dim,
            condition_dim: 2,
            hidden: vec![width; 3],
            time_embed_dim: 32,
        },
    )
    .expect("valid MLP config")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Small products run faster on one thread than split across two (and a busy machine makes
    // waiting threads spin): one thread unless asked otherwise.
    let threads = arg("--threads", 1);
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?
        .install(run)
        .map_err(|e| e as Box<dyn std::error::Error>)
}

fn run() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let train_steps = arg("--train-steps", 3000);
    let samples = arg("--samples", 1000);
    let seed = arg("--seed", 0) as u64;
    let width = arg("--width", 128);
    let lr = arg("--lr-e4", 30) as f64 * 1e-4;
    let mut mixture = ConditionalMixture::standard();
    mixture.sigma = arg("--sigma-e3", (mixture.sigma * 1000.0) as usize) as f32 / 1000.0;
    let chunk = ChunkShape::new(1, 2)?;
    let step_counts = [1usize, 2, 5, 10, 15, 100];

    let ddpm = Ddpm::new(DdpmConfig::default(), chunk)?;
    let ddim = Ddim::new(DdimConfig::default(), chunk)?;
    let ddim_trailing = Ddim::new(
        DdimConfig {
            spacing: poco_diffusion::TimestepSpacing::Trailing,
            ..DdimConfig::default()
        },
        chunk,
    )?;
    // --ref-beta-power p: β_t² ∝ (t/T)^p (default 1, linear); RDDM's alternative uses 3.
    let beta_power = arg("--ref-beta-power", 1) as f64;
    let reference = ReferenceGuided::new(
        ReferenceGuidedConfig {
            schedule: poco_diffusion::ReferenceScheduleConfig {
                beta_squared: poco_diffusion::CoefficientShape::Increasing { power: beta_power },
                ..Default::default()
            },
            ..ReferenceGuidedConfig::default()
        },
        chunk,
    )?;
    let flow = FlowMatching::new(FlowMatchingConfig::default(), chunk)?;

    // One model per objective: DDPM and DDIM share the ε-prediction model.
    let objectives: Vec<Objective> = vec![
        (
            "epsilon (DDPM objective)",
            &ddpm,
            vec![
                ("ddpm", &ddpm),
                ("ddim leading", &ddim),
                ("ddim trailing", &ddim_trailing),
            ],
        ),
        (
            "reference-guided",
            &reference,
            vec![("reference-guided", &reference)],
        ),
        ("flow matching", &flow, vec![("flow matching", &flow)]),
    ];
    println!(
        "train steps {train_steps}, batch 256, MLP 3×{width}, AdamW cosine lr {lr:e}, σ = {}; {samples} samples per condition; seed {seed}",
        mixture.sigma
    );
    println!("| sampler | steps | near | out | w_err |");
    println!("| --- | ---: | ---: | ---: | ---: |");
    let only = std::env::args()
        .skip_while(|a| a != "--only")
        .nth(1)
        .unwrap_or_default();
    let keys = ["eps", "ref", "flow"];
    for ((label, trainer, samplers), key) in objectives.into_iter().zip(keys) {
        if !only.is_empty() && only != key {
            continue;
        }
        let store = ParamStore::new(seed);
        let model = denoiser(&store, trainer.denoiser_output_dim(), width);
        let mut rng = Rng::new(seed + 1);
        let start = Instant::now();
        let losses = mixture.train(trainer, &model, &store, train_steps, 256, lr, &mut rng)?;
        let tail: f32 = losses[losses.len() - 100..].iter().sum::<f32>() / 100.0;
        eprintln!(
            "{label}: trained in {:.1} s, loss {:.4} → {:.4} (mean of last 100)",
            start.elapsed().as_secs_f32(),
            losses[0],
            tail
        );
        for (name, sampler) in samplers {
            for &steps in &step_counts {
                let mut near = 0.0;
                let mut out = 0.0;
                let mut w_err = 0.0f32;
                for c in 0..mixture.conditions() {
                    let condition = mixture.condition_rows(c, samples)?;
                    let mut rng = Rng::new(seed + 100 + c as u64);
                    let drawn = sampler.sample(&model, &condition, steps, &mut rng)?;
                    let report = mixture.report(c, drawn.data())?;
                    near += report.nearest_mode_distance / mixture.conditions() as f32;
                    out += report.coverage.outside as f32
                        / report.coverage.total as f32
                        / mixture.conditions() as f32;
                    w_err = w_err.max(report.weight_error);
                }
                println!("| {name} | {steps} | {near:.4} | {out:.3} | {w_err:.3} |");
            }
        }
    }
    Ok(())
}
