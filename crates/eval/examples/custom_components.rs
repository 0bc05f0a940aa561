//! Adding a fusion and a sampler from outside poco, then training and evaluating a policy that
//! names them in its config — no edit of any poco crate.
//!
//! - `gated_sum` fusion: `F_fus = g ⊙ F_pc + (1 − g) ⊙ F_tac`, with the gate
//!   `g = σ(W F_contact + b)` computed from the contact feature and `F_tac` = `F_pose` when the
//!   tactile encoder gives one, `F_contact` otherwise (`[fusion.params] gate_bias` sets the
//!   initial `b`, so the policy starts out trusting vision);
//! - `flow_power` generator: poco's flow-matching objective, sampled with Euler steps on the
//!   grid `τ_k = (k/S)^power` (smaller steps near the noise end for `power > 1`), driven by
//!   poco-diffusion's one sampling loop ([`poco_diffusion::sample_with`]).
//!
//! ```sh
//! cargo run --release -p poco-eval --example custom_components -- [OUT_DIR]
//! ```
//! It collects 6 scripted plug-insert demonstrations at small sensor sizes, trains a tiny
//! policy for 3 epochs with both components, and evaluates 2 episodes (a smoke run: the
//! numbers mean nothing at this budget). `tests/custom_components.rs` runs the same
//! registration on synthetic data.

use std::path::PathBuf;
use std::sync::Arc;

use poco_diffusion::flow_matching::{euler_step, flow_times};
use poco_diffusion::{
    ActionGenerator, ChunkShape, Denoiser, FlowMatching, FlowMatchingConfig, Sampler, Scheduler,
    SchedulerStep, register_generator,
};
use poco_eval::collect::{CollectOptions, SensorSizes, collect};
use poco_eval::evaluate::{EvalOptions, evaluate};
use poco_eval::progress::ProgressMode;
use poco_eval::train::{TrainOptions, train};
use poco_eval::{PolicyConfig, Result};
use poco_fusion::{
    Features, Fusion, FusionError, FusionFactory, FusionInputs, FusionOutput, register_fusion,
};
use poco_tensor::nn::{Linear, Module};
use poco_tensor::{Rng, Tensor, VarBuilder};

/// The gated sum of the vision feature and a tactile feature, gated by contact.
struct GatedSum {
    gate: Linear,
    dim: usize,
}

impl Fusion for GatedSum {
    fn fuse(&self, f: &Features<'_>) -> poco_fusion::Result<FusionOutput> {
        let contact = f.f_contact.ok_or(FusionError::MissingFeature {
            fusion: "gated_sum",
            feature: "F_contact",
        })?;
        let touch = f.f_pose.unwrap_or(contact);
        let g = self.gate.forward(contact)?.sigmoid()?;
        // g ⊙ F_pc + (1 − g) ⊙ F_tac = F_tac + g ⊙ (F_pc − F_tac)
        let fused = touch.add(&g.mul(&f.f_pc.sub(touch)?)?)?;
        Ok(FusionOutput {
            fused,
            attention: None,
        })
    }

    fn out_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "gated_sum"
    }
}

struct GatedSumFactory;

impl GatedSumFactory {
    fn gate_bias(params: &toml::Table) -> poco_fusion::Result<f32> {
        for key in params.keys() {
            if key != "gate_bias" {
                return Err(FusionError::Unfit {
                    key: "fusion.params",
                    message: format!("gated_sum takes `gate_bias` only, not `{key}`"),
                });
            }
        }
        match params.get("gate_bias") {
            None => Ok(2.0),
            Some(v) => v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .map(|b| b as f32)
                .ok_or_else(|| FusionError::Unfit {
                    key: "fusion.params",
                    message: format!("gate_bias = {v}: must be a number"),
                }),
        }
    }
}

impl FusionFactory for GatedSumFactory {
    fn check(&self, inputs: &FusionInputs, params: &toml::Table) -> poco_fusion::Result<()> {
        Self::gate_bias(params)?;
        inputs.require_point_cloud()?;
        inputs.require_contact("gated_sum")?;
        inputs.require_equal_dims()
    }

    fn build(
        &self,
        inputs: &FusionInputs,
        params: &toml::Table,
        vb: &VarBuilder,
    ) -> poco_fusion::Result<Box<dyn Fusion>> {
        let dim = inputs.tactile_dim;
        let gate = Linear::new(&vb.pp("gate"), dim, dim)?;
        let bias = Self::gate_bias(params)?;
        if let Some(b) = gate.bias() {
            b.set_data(vec![bias; dim])?;
        }
        Ok(Box::new(GatedSum { gate, dim }))
    }
}

/// Flow matching sampled on a power grid.
struct FlowPower {
    flow: FlowMatching,
    power: f32,
}

impl Scheduler for FlowPower {
    type Time = f32;

    fn timesteps(&self, steps: usize) -> poco_diffusion::Result<Vec<f32>> {
        Ok(flow_times(steps)?
            .into_iter()
            .map(|t| t.powf(self.power))
            .collect())
    }

    fn trace_time(&self, tau: f32) -> f32 {
        tau
    }

    fn model_time(&self, tau: f32) -> f32 {
        tau * self.flow.config().time_scale
    }

    fn step(
        &self,
        from: f32,
        to: f32,
        sample: &[f32],
        velocity: &[f32],
        _noise: Option<&[f32]>,
    ) -> poco_diffusion::Result<SchedulerStep> {
        Ok(euler_step(from, to, sample, velocity)?.into())
    }
}

impl ActionGenerator for FlowPower {
    fn name(&self) -> &'static str {
        "flow_power"
    }

    fn chunk(&self) -> ChunkShape {
        self.flow.chunk()
    }

    fn default_steps(&self) -> usize {
        5
    }

    fn training_loss(
        &self,
        denoiser: &dyn Denoiser,
        actions: &Tensor,
        condition: &Tensor,
        rng: &mut Rng,
    ) -> poco_diffusion::Result<Tensor> {
        self.flow.training_loss(denoiser, actions, condition, rng)
    }

    fn sampler(&self) -> &dyn Sampler {
        self
    }
}

/// Registers both components (idempotent per process for the generator; the fusion registry
/// refuses a second registration, which is reported and ignored).
pub fn register() -> Result<()> {
    if let Err(e) = register_fusion("gated_sum", Arc::new(GatedSumFactory)) {
        eprintln!("gated_sum: {e}");
    }
    register_generator("flow_power", |params, chunk| {
        let power = match params.get("power") {
            None => 2.0,
            Some(v) => {
                v.as_float()
                    .ok_or_else(|| poco_diffusion::DiffusionError::InvalidConfig {
                        what: "flow_power",
                        reason: format!("power = {v}: must be a number"),
                    })? as f32
            }
        };
        if let Some(key) = params.keys().find(|k| *k != "power") {
            return Err(poco_diffusion::DiffusionError::InvalidConfig {
                what: "flow_power",
                reason: format!("unknown key `{key}` (takes `power`)"),
            });
        }
        if !(power.is_finite() && power > 0.0) {
            return Err(poco_diffusion::DiffusionError::InvalidConfig {
                what: "flow_power",
                reason: format!("power = {power}: must be a finite number > 0"),
            });
        }
        let flow = FlowMatching::new(FlowMatchingConfig::default(), chunk)?;
        Ok(Box::new(FlowPower { flow, power }) as Box<dyn ActionGenerator>)
    })?;
    Ok(())
}

/// The policy: DP3's point cloud, the contact branch, the two new components.
pub const CONFIG: &str = r#"
name = "gated-sum-flow-power"
task = "plug-insert"
[point_cloud]
points = 64
out_dim = 32
widths = [32, 64]
[tactile]
encoder = "contact_only"
feature_dim = 32
marker_widths = [16, 32]
[fusion]
kind = "gated_sum"
[fusion.params]
gate_bias = 2.0
[state]
hidden = 32
out_dim = 32
[denoiser]
down_dims = [32, 64]
kernel_size = 3
step_embed_dim = 16
[generator]
kind = "flow_power"
power = 2.0
[training]
batch_size = 16
epochs = 3
warmup_steps = 5
val_fraction = 0.0
"#;

fn main() -> Result<()> {
    register()?;
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "custom-components".into()),
    );
    std::fs::create_dir_all(&out).map_err(|e| poco_eval::EvalError::io(&out, "create", e))?;
    let config = PolicyConfig::from_toml_str(CONFIG)?;
    let data = out.join("demos.mcap");
    if !data.is_file() {
        collect(
            &CollectOptions {
                task: config.task.clone(),
                episodes: 6,
                seed: 0,
                expert: "scripted".into(),
                sizes: SensorSizes::for_config(&config),
                max_attempts: 18,
                out: data.clone(),
                action_noise: None,
            },
            ProgressMode::Auto,
        )?;
    }
    let run = out.join("run");
    let resume = run.join(poco_eval::policy::RUN_FILE).is_file();
    let summary = train(&TrainOptions {
        config: (!resume).then(|| config.clone()),
        data,
        pose: None,
        out: run.clone(),
        resume,
        epochs: None,
        stop_after: None,
        progress: ProgressMode::Auto,
        interrupt: None,
        shards: None,
        inject_nonfinite_loss: Vec::new(),
    })?;
    println!("trained: {summary:?}");
    let mut options = EvalOptions::new(&run, 2);
    options.max_steps = Some(40);
    let report = evaluate(&options)?;
    println!(
        "{}: {}/{} episodes succeeded (a smoke run; see docs/architecture.md)",
        config.name, report.successes, report.episodes
    );
    Ok(())
}
