//! Bit-level fingerprints of every generator: FNV-1a hashes of `sample` outputs, of whole
//! `sample_traced` traces, of training losses, of the RNG state each leaves behind, and of the
//! error messages of bad requests. Shared by `tests/sampler_hashes.rs` (which pins them) and
//! `examples/sampler_hashes.rs` (which prints them, also for the MLP denoiser).

#![allow(dead_code)] // each includer uses part of it

use poco_diffusion::{
    ChunkShape, DdimConfig, DdpmConfig, Denoiser, DiffusionConfig, FlowMatchingConfig,
    GeneratorConfig, Prediction, ReferenceGuidedConfig, ReferenceObjective, SampleDirection,
    SamplingTrace, TimestepSpacing,
};
use poco_tensor::{Rng, Tensor};

/// H of the probe chunks.
pub const H: usize = 4;
/// Da of the probe chunks.
pub const DA: usize = 2;
/// C of the probe conditions.
pub const C: usize = 2;
/// Batch size of every probe call.
pub const BATCH: usize = 3;

/// 64-bit FNV-1a over bytes.
pub struct Fnv(u64);

impl Fnv {
    pub fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    pub fn bytes(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    pub fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    pub fn f32s(&mut self, values: &[f32]) {
        self.u64(values.len() as u64);
        for v in values {
            self.bytes(&v.to_bits().to_le_bytes());
        }
    }
    pub fn rng(&mut self, rng: &Rng) {
        let (s, spare) = rng.state();
        for v in s {
            self.u64(v);
        }
        self.u64(spare.map_or(u64::MAX, f64::to_bits));
    }
    pub fn trace(&mut self, trace: &SamplingTrace) {
        for d in trace.shape {
            self.u64(d as u64);
        }
        self.f32s(&trace.times);
        for list in [&trace.states, &trace.clean_estimates, &trace.disagreements] {
            self.u64(list.len() as u64);
            for v in list {
                self.f32s(v);
            }
        }
    }
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// A denoiser made of plain f32 arithmetic (no matrix products, no transcendental functions),
/// so its outputs are the same on every IEEE-754 machine: nonlinear in the state, and depending
/// on the time, the condition and neighbouring entries.
pub struct ProbeDenoiser {
    pub outputs: usize,
}

impl Denoiser for ProbeDenoiser {
    fn action_dim(&self) -> usize {
        DA
    }
    fn output_dim(&self) -> usize {
        self.outputs
    }
    fn condition_dim(&self) -> usize {
        C
    }
    fn forward(
        &self,
        noisy: &Tensor,
        times: &[f32],
        condition: &Tensor,
    ) -> poco_diffusion::Result<Tensor> {
        let dims = noisy.dims().to_vec();
        let (batch, horizon) = (dims[0], dims[1]);
        let x = noisy.data();
        let c = condition.data();
        let n = horizon * DA;
        let mut out = Vec::with_capacity(batch * horizon * self.outputs);
        for b in 0..batch {
            let t = times[b] / 100.0;
            let (c0, c1) = (c[b * C], c[b * C + 1]);
            for h in 0..horizon {
                for j in 0..self.outputs {
                    let i = h * DA + j % DA;
                    let xi = x[b * n + i];
                    let next = x[b * n + (i + 1) % n];
                    let head = if j < DA { 1.0 } else { -0.7 };
                    let v = head * (0.6 * xi - 0.25 * next)
                        + 0.3 * xi * xi / (1.0 + xi * xi)
                        + 0.2 * t * c0
                        - 0.15 * (1.0 - t) * c1
                        + 0.05 * (h as f32 - j as f32);
                    out.push(v);
                }
            }
        }
        Ok(Tensor::from_vec(out, &[batch, horizon, self.outputs])?)
    }
}

/// The generator variants the fingerprints cover: every sampler branch (ε and sample
/// prediction, both spacings, η = 0 and η > 0, DDIM's raw-output direction, both reference
/// objectives, clipping off, two flow time scales).
pub fn generators() -> Vec<(&'static str, GeneratorConfig)> {
    let sample_objective = DiffusionConfig {
        prediction: Prediction::Sample,
        ..DiffusionConfig::default()
    };
    vec![
        ("ddpm", GeneratorConfig::Ddpm(DdpmConfig::default())),
        (
            "ddpm_sample_trailing",
            GeneratorConfig::Ddpm(DdpmConfig {
                objective: sample_objective,
                spacing: TimestepSpacing::Trailing,
            }),
        ),
        ("ddim", GeneratorConfig::Ddim(DdimConfig::default())),
        (
            "ddim_eta_trailing",
            GeneratorConfig::Ddim(DdimConfig {
                eta: 0.5,
                spacing: TimestepSpacing::Trailing,
                ..DdimConfig::default()
            }),
        ),
        (
            "ddim_sample_raw_eta1",
            GeneratorConfig::Ddim(DdimConfig {
                objective: sample_objective,
                eta: 1.0,
                sample_direction: SampleDirection::RawOutput,
                ..DdimConfig::default()
            }),
        ),
        (
            "reference_guided",
            GeneratorConfig::ReferenceGuided(ReferenceGuidedConfig::default()),
        ),
        (
            "reference_guided_eta",
            GeneratorConfig::ReferenceGuided(ReferenceGuidedConfig {
                eta: 0.5,
                ..ReferenceGuidedConfig::default()
            }),
        ),
        (
            "reference_guided_ref_only_noclip_eta",
            GeneratorConfig::ReferenceGuided(ReferenceGuidedConfig {
                objective: ReferenceObjective::Reference,
                clip_reference: false,
                eta: 1.0,
                ..ReferenceGuidedConfig::default()
            }),
        ),
        (
            "flow_matching",
            GeneratorConfig::FlowMatching(FlowMatchingConfig::default()),
        ),
        (
            "flow_matching_scale",
            GeneratorConfig::FlowMatching(FlowMatchingConfig { time_scale: 7.5 }),
        ),
    ]
}

fn message<T>(r: poco_diffusion::Result<T>) -> String {
    match r {
        Ok(_) => "ok".into(),
        Err(e) => e.to_string(),
    }
}

/// Every fingerprint, labelled, for the denoisers `make(output_dim)` builds.
pub fn fingerprints(make: &dyn Fn(usize) -> Box<dyn Denoiser>) -> Vec<(String, u64)> {
    let chunk = ChunkShape::new(H, DA).unwrap();
    let mut out = Vec::new();
    for (name, config) in generators() {
        let generator = config.build(chunk).unwrap();
        let denoiser = make(generator.denoiser_output_dim());
        let mut rng = Rng::new(17);
        let condition = Tensor::rand_uniform(&[BATCH, C], -1.0, 1.0, &mut rng).unwrap();
        let mut steps = vec![1, 2, 7, 100, generator.default_steps()];
        steps.sort_unstable();
        steps.dedup();
        for s in steps {
            let mut rng = Rng::new(1000 + s as u64);
            let mut h = Fnv::new();
            let sample = generator
                .sample(denoiser.as_ref(), &condition, s, &mut rng)
                .unwrap();
            h.f32s(sample.data());
            h.rng(&rng);
            out.push((format!("{name}/steps={s}/sample"), h.finish()));

            let mut rng = Rng::new(1000 + s as u64);
            let mut trace = SamplingTrace::default();
            let sample = generator
                .sample_traced(denoiser.as_ref(), &condition, s, &mut rng, Some(&mut trace))
                .unwrap();
            let mut h = Fnv::new();
            h.f32s(sample.data());
            h.trace(&trace);
            h.rng(&rng);
            out.push((format!("{name}/steps={s}/trace"), h.finish()));
        }

        let mut h = Fnv::new();
        for seed in [5u64, 6, 7] {
            let mut rng = Rng::new(seed);
            let actions = Tensor::rand_uniform(&[BATCH, H, DA], -1.0, 1.0, &mut rng).unwrap();
            let loss = generator
                .training_loss(denoiser.as_ref(), &actions, &condition, &mut rng)
                .unwrap();
            h.f32s(loss.data());
            h.rng(&rng);
        }
        out.push((format!("{name}/training_loss"), h.finish()));

        // Bad requests: the messages, and that the RNG is untouched when they are refused.
        let mut h = Fnv::new();
        let wrong_width = Tensor::zeros(&[BATCH, C + 1]).unwrap();
        let empty = Tensor::zeros(&[0, C]).unwrap();
        let wrong_denoiser = make(generator.denoiser_output_dim() + 1);
        for (label, r) in [
            (
                "steps 0",
                generator.sample(denoiser.as_ref(), &condition, 0, &mut Rng::new(1)),
            ),
            (
                "steps 101",
                generator.sample(denoiser.as_ref(), &condition, 101, &mut Rng::new(1)),
            ),
            (
                "condition width",
                generator.sample(denoiser.as_ref(), &wrong_width, 3, &mut Rng::new(1)),
            ),
            (
                "empty batch",
                generator.sample(denoiser.as_ref(), &empty, 3, &mut Rng::new(1)),
            ),
            (
                "denoiser outputs",
                generator.sample(wrong_denoiser.as_ref(), &condition, 0, &mut Rng::new(1)),
            ),
        ] {
            let m = message(r.map(|t| t.to_vec()));
            h.bytes(label.as_bytes());
            h.bytes(m.as_bytes());
        }
        let mut traced = SamplingTrace::default();
        let mut rng = Rng::new(1);
        let r = generator.sample_traced(
            denoiser.as_ref(),
            &condition,
            0,
            &mut rng,
            Some(&mut traced),
        );
        h.bytes(message(r).as_bytes());
        h.trace(&traced);
        h.rng(&rng);
        out.push((format!("{name}/errors"), h.finish()));
    }
    out
}

/// One FNV-1a over all the labelled fingerprints.
pub fn digest(fingerprints: &[(String, u64)]) -> u64 {
    let mut h = Fnv::new();
    for (label, v) in fingerprints {
        h.bytes(label.as_bytes());
        h.u64(*v);
    }
    h.finish()
}
