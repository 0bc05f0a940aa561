//! A conditional 2-D Gaussian mixture: the toy problem every generator must reproduce (tests,
//! the steps sweep in `examples/steps_sweep.rs`, demos).
//!
//! Each condition (one-hot) selects its own set of modes; a sample is one chunk of one 2-D
//! action (`H = 1`, `Da = 2`), drawn from one of the condition's modes with equal weights and
//! isotropic spread σ.
//!
//! ```
//! use poco_diffusion::toy::ConditionalMixture;
//! use poco_tensor::Rng;
//! let mixture = ConditionalMixture::standard();
//! let (actions, condition, conditions) = mixture.batch(8, &mut Rng::new(0))?;
//! assert_eq!(actions.dims(), &[8, 1, 2]);
//! assert_eq!(condition.dims(), &[8, 2]);
//! assert!(conditions.iter().all(|&c| c < 2));
//! # Ok::<(), poco_diffusion::DiffusionError>(())
//! ```

use poco_tensor::optim::{AdamW, AdamWConfig, LrSchedule};
use poco_tensor::{ParamStore, Rng, Tensor};

use crate::denoiser::Denoiser;
use crate::diversity::{DiversityStats, ModeCoverage};
use crate::error::{DiffusionError, Result};
use crate::generator::ActionGenerator;

/// Modes per condition and their common spread.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionalMixture {
    /// `modes[c]`: the 2-D centres for condition `c`.
    pub modes: Vec<Vec<[f32; 2]>>,
    /// σ of every mode.
    pub sigma: f32,
}

/// How well samples for one condition reproduce that condition's mixture.
#[derive(Clone, Debug, PartialEq)]
pub struct MixtureReport {
    /// Samples per mode (nearest centre within 4σ) and outside every mode.
    pub coverage: ModeCoverage,
    /// Largest |sample mean − mixture mean| over the two coordinates.
    pub mean_error: f32,
    /// Largest |sample std / mixture std − 1| over the two coordinates.
    pub std_ratio_error: f32,
    /// Mean distance of each sample to its nearest centre (the mixture itself gives
    /// σ·√(π/2) ≈ 1.2533 σ).
    pub nearest_mode_distance: f32,
    /// Largest |fraction of samples in a mode − 1/K| over the K modes.
    pub weight_error: f32,
}

impl ConditionalMixture {
    /// Two conditions: 2 modes at (−0.6, −0.2), (0.4, 0.5); 4 modes on the corners of a square
    /// of side 1 centred at (0.1, −0.1); σ = 0.05.
    pub fn standard() -> Self {
        Self {
            modes: vec![
                vec![[-0.6, -0.2], [0.4, 0.5]],
                vec![[0.6, 0.4], [-0.4, 0.4], [-0.4, -0.6], [0.6, -0.6]],
            ],
            sigma: 0.05,
        }
    }

    /// The number of conditions.
    pub fn conditions(&self) -> usize {
        self.modes.len()
    }

    /// The one-hot condition rows `[n, conditions]` for condition `c`.
    pub fn condition_rows(&self, c: usize, n: usize) -> Result<Tensor> {
        if c >= self.conditions() {
            return Err(DiffusionError::InvalidConfig {
                what: "ConditionalMixture",
                reason: format!("condition {c} out of {}", self.conditions()),
            });
        }
        let k = self.conditions();
        let data = (0..n)
            .flat_map(|_| (0..k).map(move |j| if j == c { 1.0 } else { 0.0 }))
            .collect();
        Ok(Tensor::from_vec(data, &[n, k])?)
    }

    /// A training batch: actions `[batch, 1, 2]`, one-hot conditions `[batch, conditions]`
    /// and each row's condition index. Draws, per row, the condition, the mode and two normals.
    pub fn batch(&self, batch: usize, rng: &mut Rng) -> Result<(Tensor, Tensor, Vec<usize>)> {
        let k = self.conditions();
        let mut actions = Vec::with_capacity(2 * batch);
        let mut condition = Vec::with_capacity(k * batch);
        let mut labels = Vec::with_capacity(batch);
        for _ in 0..batch {
            let c = rng.below(k as u64) as usize;
            let modes = &self.modes[c];
            let centre = modes[rng.below(modes.len() as u64) as usize];
            actions.push(centre[0] + self.sigma * rng.normal());
            actions.push(centre[1] + self.sigma * rng.normal());
            condition.extend((0..k).map(|j| if j == c { 1.0 } else { 0.0 }));
            labels.push(c);
        }
        Ok((
            Tensor::from_vec(actions, &[batch, 1, 2])?,
            Tensor::from_vec(condition, &[batch, k])?,
            labels,
        ))
    }

    /// The mixture mean and per-coordinate standard deviation for condition `c`.
    pub fn moments(&self, c: usize) -> ([f32; 2], [f32; 2]) {
        let modes = &self.modes[c];
        let k = modes.len() as f32;
        let mut mean = [0.0f32; 2];
        for m in modes {
            mean[0] += m[0] / k;
            mean[1] += m[1] / k;
        }
        let mut std = [0.0f32; 2];
        for (d, s) in std.iter_mut().enumerate() {
            let spread: f32 = modes.iter().map(|m| (m[d] - mean[d]).powi(2)).sum::<f32>() / k;
            *s = (spread + self.sigma * self.sigma).sqrt();
        }
        (mean, std)
    }

    /// Compares `samples` (flat `[N, 1, 2]`) generated for condition `c` with the mixture.
    pub fn report(&self, c: usize, samples: &[f32]) -> Result<MixtureReport> {
        let centres: Vec<Vec<f32>> = self.modes[c].iter().map(|m| m.to_vec()).collect();
        let coverage = ModeCoverage::assign(samples, 2, &centres, 4.0 * self.sigma)?;
        let stats = DiversityStats::from_samples(samples, 2)?;
        let (mean, std) = self.moments(c);
        let mean_error = (0..2)
            .map(|d| (stats.mean[d] - mean[d]).abs())
            .fold(0.0, f32::max);
        let std_ratio_error = (0..2)
            .map(|d| (stats.std[d] / std[d] - 1.0).abs())
            .fold(0.0, f32::max);
        let nearest: f32 = samples
            .chunks_exact(2)
            .map(|s| {
                centres
                    .iter()
                    .map(|m| ((s[0] - m[0]).powi(2) + (s[1] - m[1]).powi(2)).sqrt())
                    .fold(f32::INFINITY, f32::min)
            })
            .sum::<f32>()
            / (samples.len() / 2) as f32;
        let k = centres.len() as f32;
        let weight_error = coverage
            .fractions()
            .iter()
            .map(|f| (f - 1.0 / k).abs())
            .fold(0.0, f32::max);
        Ok(MixtureReport {
            coverage,
            mean_error,
            std_ratio_error,
            nearest_mode_distance: nearest,
            weight_error,
        })
    }

    /// Trains `denoiser` (whose parameters live in `store`) with `generator`'s objective on
    /// batches from this mixture: AdamW (no weight decay) with a cosine learning-rate schedule
    /// peaking at `lr` after 50 warm-up steps, `steps` steps of `batch` rows. Returns the loss
    /// of every step.
    #[allow(clippy::too_many_arguments)]
    pub fn train(
        &self,
        generator: &dyn ActionGenerator,
        denoiser: &dyn Denoiser,
        store: &ParamStore,
        steps: usize,
        batch: usize,
        lr: f64,
        rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        let mut optimiser = AdamW::new(
            store.trainable(),
            AdamWConfig {
                lr,
                weight_decay: 0.0,
                ..AdamWConfig::default()
            },
        )?;
        let schedule = LrSchedule::cosine_with_warmup(lr, 50.min(steps as u64 / 10), steps as u64)?;
        let mut losses = Vec::with_capacity(steps);
        for step in 0..steps {
            optimiser.set_lr(schedule.lr(step as u64))?;
            let (actions, condition, _) = self.batch(batch, rng)?;
            let loss = generator.training_loss(denoiser, &actions, &condition, rng)?;
            losses.push(loss.item()?);
            let grads = loss.backward()?;
            // The backward pass ends in faer products: clean the vector state before the
            // optimiser's scalar loops (see `clear_upper_simd_state`).
            crate::unet::clear_upper_simd_state();
            optimiser.step(&grads)?;
        }
        Ok(losses)
    }
}
