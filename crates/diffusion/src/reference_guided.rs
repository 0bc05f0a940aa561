//! Reference-guided diffusion (PoCoDP3 paper, Sec. III-C, eqs. 9–14; after RDDM).
//!
//! The target chunk is `A_0`; the reference is its offset from the zero action,
//! `A_ref = −A_0` (the paper's definition). The forward process (eq. 10) adds the reference shift
//! and noise separately, `A_t = A_0 + ᾱ_t A_ref + β̄_t ε = (ᾱ_t − 1) A_ref + β̄_t ε` (eq. 14), with
//! the cumulative schedules of [`ReferenceSchedule`]. One denoiser call predicts both `Â_ref`
//! and `ε̂` (two heads: the first `Da` output channels are `Â_ref`, the next `Da` are `ε̂`); two
//! separate networks, as the paper names them, are the same thing behind
//! [`crate::DenoiserPair`].
//!
//! * Training loss (eq. 13): `λ_ref ‖A_ref − Â_ref‖² + λ_ε ‖ε − ε̂‖²` (means over elements).
//! * Deterministic step from `t` to `s < t` (eq. 12 on any sub-grid):
//!   `A_s = A_t − (ᾱ_t − ᾱ_s) Â_ref − (β̄_t − β̄_s) ε̂`. With `s = 0` (ᾱ_0 = β̄_0 = 0) this is the
//!   explicit clean step of eq. 11, `Â_0 = A_t − ᾱ_t Â_ref − β̄_t ε̂`.
//! * Stochastic variant (RDDM's η): `σ² = η (β̄_t² − β̄_s²) β̄_s²/β̄_t²` and
//!   `A_s = A_t − (ᾱ_t − ᾱ_s) Â_ref − (β̄_t − √(β̄_s² − σ²)) ε̂ + σ z`.
//! * The heads' disagreement `δ = A_t − (ᾱ_t − 1) Â_ref − β̄_t ε̂`: the gap between the clean
//!   estimate of eq. 11 and the reference head's own estimate `−Â_ref`. Zero when the heads
//!   agree; it carries straight into the sampled chunk, so the analysis hooks record it.

use poco_tensor::{Rng, Tensor};
use serde::{Deserialize, Serialize};

use crate::chunk::ChunkShape;
use crate::denoiser::Denoiser;
use crate::error::{DiffusionError, Result};
use crate::generator::{
    ActionGenerator, check_training_inputs, normal_noise, weighted_channel_mse,
};
use crate::noise_schedule::{add_scaled_noise, check_same_len};
use crate::reference_schedule::{ReferenceSchedule, ReferenceScheduleConfig};
use crate::sampler::{Sampler, Scheduler, SchedulerStep};
use crate::timesteps::reference_timesteps;

/// What the reference-guided denoiser predicts (RDDM's `objective`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceObjective {
    /// Both heads, `[Â_ref, ε̂]` (`2·Da` outputs), trained with eq. 13 (RDDM's
    /// `pred_res_noise`, the paper's two networks; default).
    #[default]
    ReferenceAndNoise,
    /// The reference head alone (`Da` outputs), trained with `λ_ref ‖A_ref − Â_ref‖²`; the
    /// sampler derives the noise the state implies, `ε̂ = (A_t − (ᾱ_t − 1) Â_ref) / β̄_t`
    /// (RDDM's `pred_res`), so the heads cannot disagree and the clean step returns `−Â_ref`
    /// exactly. The same choice DP3 makes for DDIM (sample prediction): with a few steps and a
    /// small, briefly trained network, an imperfect `ε̂` carries `β̄_t (ε − ε̂)` into every
    /// sampled action (docs/reproducing.md measures the difference on plug-insert).
    Reference,
}

impl ReferenceObjective {
    fn is_default(&self) -> bool {
        *self == Self::ReferenceAndNoise
    }
}

/// Configuration of the reference-guided generator. Defaults (docs/methods.md §2): T = 100, α
/// decreasing and β² increasing linearly, λ_ref = λ_ε = 1, `Â_ref` clipped to [−1, 1],
/// deterministic sampling (η = 0), both heads predicted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReferenceGuidedConfig {
    /// T, the number of training steps (default 100).
    pub num_train_steps: usize,
    /// The α / β² schedules.
    pub schedule: ReferenceScheduleConfig,
    /// λ_ref, the weight of the reference head's loss (eq. 13; default 1).
    pub lambda_ref: f32,
    /// λ_ε, the weight of the noise head's loss (eq. 13; default 1).
    pub lambda_eps: f32,
    /// Clip `Â_ref` to [−1, 1] while sampling (default true; actions live in [−1, 1]).
    pub clip_reference: bool,
    /// η ∈ [0, 1] of the stochastic variant (default 0: deterministic).
    pub eta: f64,
    /// Which heads the denoiser predicts (default both; left out of saved configs when so).
    #[serde(skip_serializing_if = "ReferenceObjective::is_default")]
    pub objective: ReferenceObjective,
}

impl Default for ReferenceGuidedConfig {
    fn default() -> Self {
        Self {
            num_train_steps: 100,
            schedule: ReferenceScheduleConfig::default(),
            lambda_ref: 1.0,
            lambda_eps: 1.0,
            clip_reference: true,
            eta: 0.0,
            objective: ReferenceObjective::ReferenceAndNoise,
        }
    }
}

impl ReferenceGuidedConfig {
    /// Validates the weights and η and builds the schedule.
    pub fn build_schedule(&self) -> Result<ReferenceSchedule> {
        for (name, lambda) in [
            ("lambda_ref", self.lambda_ref),
            ("lambda_eps", self.lambda_eps),
        ] {
            if !(lambda.is_finite() && lambda >= 0.0) {
                return Err(DiffusionError::InvalidConfig {
                    what: "ReferenceGuidedConfig",
                    reason: format!("{name} = {lambda} must be a finite number ≥ 0"),
                });
            }
        }
        if self.objective == ReferenceObjective::Reference && self.lambda_ref == 0.0 {
            return Err(DiffusionError::InvalidConfig {
                what: "ReferenceGuidedConfig",
                reason: "objective \"reference\" trains the reference head only: lambda_ref \
                         must be positive"
                    .into(),
            });
        }
        if self.lambda_ref == 0.0 && self.lambda_eps == 0.0 {
            return Err(DiffusionError::InvalidConfig {
                what: "ReferenceGuidedConfig",
                reason: "lambda_ref and lambda_eps are both 0: nothing would be trained".into(),
            });
        }
        if !(self.eta.is_finite() && (0.0..=1.0).contains(&self.eta)) {
            return Err(DiffusionError::InvalidConfig {
                what: "ReferenceGuidedConfig.eta",
                reason: format!("{} must lie in [0, 1]", self.eta),
            });
        }
        ReferenceSchedule::new(&self.schedule, self.num_train_steps)
    }
}

/// What one reference-guided step produced.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceStepOutput {
    /// A_s, the state at the next grid point.
    pub next: Vec<f32>,
    /// The clean estimate of eq. 11, `A_t − ᾱ_t Â_ref − β̄_t ε̂`.
    pub clean_estimate: Vec<f32>,
    /// The heads' disagreement `δ = A_t − (ᾱ_t − 1) Â_ref − β̄_t ε̂`.
    pub disagreement: Vec<f32>,
}

/// One reverse step from `t` to `s < t` (`s = 0` is the clean step) given the two heads'
/// predictions at `t`. `noise` (standard normal) is used only when σ > 0.
#[allow(clippy::too_many_arguments)]
pub fn reference_step(
    schedule: &ReferenceSchedule,
    config: &ReferenceGuidedConfig,
    t: usize,
    s: usize,
    sample: &[f32],
    reference_hat: &[f32],
    noise_hat: &[f32],
    noise: Option<&[f32]>,
) -> Result<ReferenceStepOutput> {
    schedule.check_step("reference_step", t, false)?;
    schedule.check_step("reference_step", s, true)?;
    if s >= t {
        return Err(DiffusionError::InvalidSampling {
            what: "reference_step",
            reason: format!("the next step s = {s} must be below t = {t}"),
        });
    }
    check_same_len("reference_step", sample.len(), reference_hat.len())?;
    check_same_len("reference_step", sample.len(), noise_hat.len())?;
    let reference_hat: Vec<f32> = if config.clip_reference {
        reference_hat.iter().map(|r| r.clamp(-1.0, 1.0)).collect()
    } else {
        reference_hat.to_vec()
    };
    let (alpha_t, alpha_s) = (schedule.alpha_bar(t), schedule.alpha_bar(s));
    let (beta_t, beta_s) = (schedule.beta_bar(t), schedule.beta_bar(s));
    let sigma_squared =
        config.eta * (beta_t * beta_t - beta_s * beta_s) * beta_s * beta_s / (beta_t * beta_t);
    let sigma = sigma_squared.max(0.0).sqrt();
    let reference_coef = (alpha_t - alpha_s) as f32;
    let noise_coef = (beta_t - (beta_s * beta_s - sigma_squared).max(0.0).sqrt()) as f32;
    let mut next = Vec::with_capacity(sample.len());
    let mut clean_estimate = Vec::with_capacity(sample.len());
    let mut disagreement = Vec::with_capacity(sample.len());
    for ((&a, &r), &e) in sample.iter().zip(&reference_hat).zip(noise_hat) {
        next.push(a - reference_coef * r - noise_coef * e);
        let clean = a - alpha_t as f32 * r - beta_t as f32 * e;
        clean_estimate.push(clean);
        disagreement.push(clean + r);
    }
    if sigma > 0.0
        && let Some(z) = noise
    {
        add_scaled_noise("reference_step", &mut next, sigma as f32, z)?;
    }
    Ok(ReferenceStepOutput {
        next,
        clean_estimate,
        disagreement,
    })
}

/// The reference-guided generator (eqs. 9–14). The denoiser outputs `2·Da` channels per
/// step, `[Â_ref, ε̂]`; its time input is the step `t ∈ 1 … T`.
#[derive(Clone, Debug)]
pub struct ReferenceGuided {
    config: ReferenceGuidedConfig,
    chunk: ChunkShape,
    schedule: ReferenceSchedule,
}

impl ReferenceGuided {
    /// The step count the paper samples reference-guided diffusion with (Sec. IV-B).
    pub const DEFAULT_STEPS: usize = 5;

    /// The generator for chunks of shape `chunk`.
    pub fn new(config: ReferenceGuidedConfig, chunk: ChunkShape) -> Result<Self> {
        chunk.validate()?;
        Ok(Self {
            schedule: config.build_schedule()?,
            config,
            chunk,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ReferenceGuidedConfig {
        &self.config
    }

    /// The α / β schedules.
    pub fn schedule(&self) -> &ReferenceSchedule {
        &self.schedule
    }

    /// The noise the state `A_t` implies for a reference estimate, `ε̂ = (A_t − (ᾱ_t − 1) Â_ref)
    /// / β̄_t` (with `Â_ref` clipped as the step clips it): the noise head of
    /// [`ReferenceObjective::Reference`].
    pub fn implied_noise(&self, t: usize, state: &[f32], reference_hat: &[f32]) -> Vec<f32> {
        let (a, b) = (self.schedule.alpha_bar(t), self.schedule.beta_bar(t));
        state
            .iter()
            .zip(reference_hat)
            .map(|(&x, &r)| {
                let r = if self.config.clip_reference {
                    r.clamp(-1.0, 1.0)
                } else {
                    r
                };
                ((f64::from(x) - (a - 1.0) * f64::from(r)) / b) as f32
            })
            .collect()
    }

    /// Splits a `[B, H, 2·Da]` output into the two heads `Â_ref` and `ε̂` (each `[B, H, Da]`).
    pub fn split_heads(&self, output: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let da = self.chunk.action_dim;
        let mut reference = Vec::with_capacity(output.len() / 2);
        let mut noise = Vec::with_capacity(output.len() / 2);
        for row in output.chunks_exact(2 * da) {
            reference.extend_from_slice(&row[..da]);
            noise.extend_from_slice(&row[da..]);
        }
        (reference, noise)
    }
}

impl ActionGenerator for ReferenceGuided {
    fn name(&self) -> &'static str {
        "reference_guided"
    }

    fn chunk(&self) -> ChunkShape {
        self.chunk
    }

    fn denoiser_output_dim(&self) -> usize {
        match self.config.objective {
            ReferenceObjective::ReferenceAndNoise => 2 * self.chunk.action_dim,
            ReferenceObjective::Reference => self.chunk.action_dim,
        }
    }

    fn default_steps(&self) -> usize {
        Self::DEFAULT_STEPS
    }

    fn max_steps(&self) -> Option<usize> {
        Some(self.schedule.num_train_steps())
    }

    /// Eq. 13 with the input of eq. 14: per batch entry `t ~ U{1 … T}` and `ε ~ N(0, I)` (in
    /// that order from `rng`), `A_ref = −A_0`, `A_t = (ᾱ_t − 1) A_ref + β̄_t ε`, and
    /// `λ_ref · MSE(Â_ref, A_ref) + λ_ε · MSE(ε̂, ε)`.
    fn training_loss(
        &self,
        denoiser: &dyn Denoiser,
        actions: &Tensor,
        condition: &Tensor,
        rng: &mut Rng,
    ) -> Result<Tensor> {
        let batch = check_training_inputs(self, denoiser, actions, condition)?;
        let n = self.chunk.len();
        let da = self.chunk.action_dim;
        let mut noisy = vec![0.0f32; batch * n];
        let mut target = Vec::with_capacity(2 * batch * n);
        let mut times = Vec::with_capacity(batch);
        for (b, clean) in actions.data().chunks_exact(n).enumerate() {
            let t = 1 + rng.below(self.schedule.num_train_steps() as u64) as usize;
            let noise = normal_noise(rng, n);
            let reference: Vec<f32> = clean.iter().map(|a| -a).collect();
            self.schedule
                .add_noise(&reference, &noise, t, &mut noisy[b * n..(b + 1) * n])?;
            match self.config.objective {
                ReferenceObjective::ReferenceAndNoise => {
                    for (r, e) in reference.chunks_exact(da).zip(noise.chunks_exact(da)) {
                        target.extend_from_slice(r);
                        target.extend_from_slice(e);
                    }
                }
                ReferenceObjective::Reference => target.extend_from_slice(&reference),
            }
            times.push(t as f32);
        }
        let output = denoiser.forward(
            &Tensor::from_vec(noisy, &self.chunk.dims(batch))?,
            &times,
            condition,
        )?;
        if self.config.objective == ReferenceObjective::Reference {
            let weights = vec![self.config.lambda_ref / da as f32; da];
            return weighted_channel_mse(&output, &target, &weights);
        }
        let weights: Vec<f32> = (0..2 * da)
            .map(|j| {
                let lambda = if j < da {
                    self.config.lambda_ref
                } else {
                    self.config.lambda_eps
                };
                lambda / da as f32
            })
            .collect();
        weighted_channel_mse(&output, &target, &weights)
    }

    /// Starts from `A_T = β̄_T ε` and applies [`reference_step`] on
    /// [`reference_timesteps`]`(T, steps)`, ending with the clean step to t = 0 (see the
    /// [`Scheduler`] impl). The trace records the heads' disagreement δ at every step.
    fn sampler(&self) -> &dyn Sampler {
        self
    }
}

/// The exact few-step sampler: from `A_T = β̄_T ε` (eq. 14 at t = T with A_0 unknown) over
/// [`reference_timesteps`]`(T, steps)` with [`reference_step`] (eq. 12, the last step eq. 11's
/// clean step), fresh noise on every step above t = 0 when η > 0. The denoiser's output is split
/// into `[Â_ref, ε̂]` ([`ReferenceGuided::split_heads`]), or with
/// [`ReferenceObjective::Reference`] completed by [`ReferenceGuided::implied_noise`]. Grid
/// points are the steps `t ∈ 0 … T`.
impl Scheduler for ReferenceGuided {
    type Time = usize;

    fn timesteps(&self, steps: usize) -> Result<Vec<usize>> {
        reference_timesteps(self.schedule.num_train_steps(), steps)
    }

    fn trace_time(&self, t: usize) -> f32 {
        t as f32
    }

    fn initial_state(&self, noise: Vec<f32>) -> Vec<f32> {
        let start_scale = self.schedule.beta_bar(self.schedule.num_train_steps()) as f32;
        noise.iter().map(|e| start_scale * e).collect()
    }

    fn step_noise(&self, _t: usize, s: usize) -> bool {
        self.config.eta > 0.0 && s > 0
    }

    fn step(
        &self,
        t: usize,
        s: usize,
        sample: &[f32],
        model_output: &[f32],
        noise: Option<&[f32]>,
    ) -> Result<SchedulerStep> {
        let (reference, noise_hat) = match self.config.objective {
            ReferenceObjective::ReferenceAndNoise => self.split_heads(model_output),
            ReferenceObjective::Reference => (
                model_output.to_vec(),
                self.implied_noise(t, sample, model_output),
            ),
        };
        reference_step(
            &self.schedule,
            &self.config,
            t,
            s,
            sample,
            &reference,
            &noise_hat,
            noise,
        )
        .map(SchedulerStep::from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{max_abs_diff, standard_normal};
    use crate::timesteps::reference_timesteps;

    /// The heads an oracle that knows A_0 would output at `state`: `A_ref = −A_0` and the noise
    /// that explains the state, `ε = (A_t − (ᾱ_t − 1) A_ref)/β̄_t`.
    fn oracle_heads(
        schedule: &ReferenceSchedule,
        t: usize,
        state: &[f32],
        clean: &[f32],
    ) -> (Vec<f32>, Vec<f32>) {
        let reference: Vec<f32> = clean.iter().map(|x| -x).collect();
        let (a, b) = (schedule.alpha_bar(t), schedule.beta_bar(t));
        let noise = state
            .iter()
            .zip(&reference)
            .map(|(&x, &r)| ((x as f64 - (a - 1.0) * r as f64) / b) as f32)
            .collect();
        (reference, noise)
    }

    #[test]
    fn one_step_with_true_heads_lands_on_the_forward_marginal_and_a0_estimate() {
        let config = ReferenceGuidedConfig::default();
        let schedule = config.build_schedule().unwrap();
        let clean = [0.25f32, -0.5, 0.75];
        let reference: Vec<f32> = clean.iter().map(|x| -x).collect();
        let mut seed = 5;
        let eps = standard_normal(&mut seed, 3);
        let mut at_t = vec![0.0; 3];
        schedule.add_noise(&reference, &eps, 80, &mut at_t).unwrap();
        let out =
            reference_step(&schedule, &config, 80, 60, &at_t, &reference, &eps, None).unwrap();
        let mut at_s = vec![0.0; 3];
        schedule.add_noise(&reference, &eps, 60, &mut at_s).unwrap();
        assert!(max_abs_diff(&out.next, &at_s) < 1e-6);
        assert!(max_abs_diff(&out.clean_estimate, &clean) < 1e-6);
        assert!(out.disagreement.iter().all(|d| d.abs() < 1e-6));
    }

    #[test]
    fn chain_with_true_heads_returns_a0_on_full_5_step_and_2_step_grids() {
        let clean = [0.7f32, -0.2, 0.05, -0.95, 0.5, 0.0];
        for steps in [100usize, 5, 2, 1] {
            for eta in [0.0, 0.5, 1.0] {
                let config = ReferenceGuidedConfig {
                    eta,
                    ..ReferenceGuidedConfig::default()
                };
                let schedule = config.build_schedule().unwrap();
                let grid = reference_timesteps(100, steps).unwrap();
                let mut seed = 9;
                // A_T = β̄_T ε: pure noise.
                let mut state = standard_normal(&mut seed, clean.len());
                for pair in grid.windows(2) {
                    let (reference, noise) = oracle_heads(&schedule, pair[0], &state, &clean);
                    let z = standard_normal(&mut seed, clean.len());
                    let out = reference_step(
                        &schedule,
                        &config,
                        pair[0],
                        pair[1],
                        &state,
                        &reference,
                        &noise,
                        Some(&z),
                    )
                    .unwrap();
                    assert!(max_abs_diff(&out.clean_estimate, &clean) < 2e-6);
                    state = out.next;
                }
                assert!(
                    max_abs_diff(&state, &clean) < 2e-6,
                    "{steps} steps η={eta}: {state:?}"
                );
            }
        }
    }

    #[test]
    fn reference_objective_derives_the_noise_and_ends_on_minus_the_reference() {
        let config = ReferenceGuidedConfig {
            objective: ReferenceObjective::Reference,
            ..ReferenceGuidedConfig::default()
        };
        let chunk = ChunkShape {
            horizon: 2,
            action_dim: 3,
        };
        let generator = ReferenceGuided::new(config, chunk).unwrap();
        assert_eq!(generator.denoiser_output_dim(), 3);
        let schedule = generator.schedule().clone();
        let clean = [0.7f32, -0.2, 0.05, -0.95, 0.5, 0.0];
        // With the true reference the implied noise is the oracle's, on every grid.
        for steps in [100usize, 5, 2, 1] {
            let grid = reference_timesteps(100, steps).unwrap();
            let mut seed = 3;
            let mut state = standard_normal(&mut seed, clean.len());
            for pair in grid.windows(2) {
                let (reference, noise) = oracle_heads(&schedule, pair[0], &state, &clean);
                let implied = generator.implied_noise(pair[0], &state, &reference);
                assert!(max_abs_diff(&implied, &noise) < 1e-5);
                let out = reference_step(
                    &schedule, &config, pair[0], pair[1], &state, &reference, &implied, None,
                )
                .unwrap();
                // The heads cannot disagree.
                assert!(out.disagreement.iter().all(|d| d.abs() < 1e-5));
                state = out.next;
            }
            assert!(
                max_abs_diff(&state, &clean) < 1e-5,
                "{steps} steps: {state:?}"
            );
        }
        // Any reference estimate: the clean step returns −clip(Â_ref) exactly (hand-worked:
        // ε̂ = (A_t − (ᾱ_t − 1)Â_ref)/β̄_t turns A_t − ᾱ_t Â_ref − β̄_t ε̂ into −Â_ref).
        let state = [0.3f32, -1.2, 0.8, 0.1, 0.0, -0.4];
        let guess = [0.5f32, 0.2, -2.0, 0.0, -0.3, 0.9];
        let implied = generator.implied_noise(20, &state, &guess);
        let out =
            reference_step(&schedule, &config, 20, 0, &state, &guess, &implied, None).unwrap();
        let expected = [-0.5f32, -0.2, 1.0, 0.0, 0.3, -0.9];
        assert!(max_abs_diff(&out.next, &expected) < 1e-5, "{:?}", out.next);
        // λ_ref = 0 leaves nothing to train.
        let none = ReferenceGuidedConfig {
            objective: ReferenceObjective::Reference,
            lambda_ref: 0.0,
            ..ReferenceGuidedConfig::default()
        };
        assert!(none.build_schedule().is_err());
    }

    #[test]
    fn disagreement_measures_the_gap_between_the_two_clean_estimates() {
        let config = ReferenceGuidedConfig::default();
        let schedule = config.build_schedule().unwrap();
        let state = [0.4f32];
        let (reference, noise) = ([-0.3f32], [0.2f32]);
        let out =
            reference_step(&schedule, &config, 50, 0, &state, &reference, &noise, None).unwrap();
        let (a, b) = (schedule.alpha_bar(50) as f32, schedule.beta_bar(50) as f32);
        let expected = 0.4 - (a - 1.0) * -0.3 - b * 0.2;
        assert!((out.disagreement[0] - expected).abs() < 1e-6);
        // The clean step (s = 0) returns eq. 11's estimate.
        assert_eq!(out.next, out.clean_estimate);
    }

    #[test]
    fn stochastic_step_noise_has_the_rddm_standard_deviation() {
        let config = ReferenceGuidedConfig {
            eta: 1.0,
            ..ReferenceGuidedConfig::default()
        };
        let schedule = config.build_schedule().unwrap();
        let args = (&[0.1f32][..], &[0.2f32][..], &[0.3f32][..]);
        let mean =
            reference_step(&schedule, &config, 60, 40, args.0, args.1, args.2, None).unwrap();
        let noisy = reference_step(
            &schedule,
            &config,
            60,
            40,
            args.0,
            args.1,
            args.2,
            Some(&[1.0]),
        )
        .unwrap();
        let (bt, bs) = (schedule.beta_bar(60), schedule.beta_bar(40));
        // η = 1: σ = β·β̄_s/β̄_t with β² = β̄_t² − β̄_s²; the ε̂ coefficient becomes β²/β̄_t.
        let beta = (bt * bt - bs * bs).sqrt();
        assert!(((noisy.next[0] - mean.next[0]) as f64 - beta * bs / bt).abs() < 1e-6);
        let deterministic_part =
            0.1 - (schedule.alpha_bar(60) - schedule.alpha_bar(40)) * 0.2 - beta * beta / bt * 0.3;
        assert!((mean.next[0] as f64 - deterministic_part).abs() < 1e-6);
    }

    #[test]
    fn clipping_bounds_the_reference_head() {
        let config = ReferenceGuidedConfig::default();
        let schedule = config.build_schedule().unwrap();
        let out = reference_step(&schedule, &config, 10, 0, &[0.0], &[-3.0], &[0.0], None).unwrap();
        let expected = -(schedule.alpha_bar(10) as f32) * -1.0;
        assert!((out.next[0] - expected).abs() < 1e-7);
    }

    #[test]
    fn invalid_steps_and_configs_are_errors() {
        let config = ReferenceGuidedConfig::default();
        let schedule = config.build_schedule().unwrap();
        let one = [0.0f32];
        assert!(reference_step(&schedule, &config, 0, 0, &one, &one, &one, None).is_err());
        assert!(reference_step(&schedule, &config, 50, 50, &one, &one, &one, None).is_err());
        assert!(reference_step(&schedule, &config, 101, 0, &one, &one, &one, None).is_err());
        assert!(reference_step(&schedule, &config, 5, 0, &one, &[0.0, 0.0], &one, None).is_err());
        let zero_weights = ReferenceGuidedConfig {
            lambda_ref: 0.0,
            lambda_eps: 0.0,
            ..ReferenceGuidedConfig::default()
        };
        assert!(zero_weights.build_schedule().is_err());
        let bad_eta = ReferenceGuidedConfig {
            eta: 2.0,
            ..ReferenceGuidedConfig::default()
        };
        assert!(
            bad_eta
                .build_schedule()
                .unwrap_err()
                .to_string()
                .contains("eta")
        );
    }
}
