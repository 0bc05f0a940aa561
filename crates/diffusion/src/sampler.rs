//! One sampling loop for every generator: a [`Scheduler`] says what one step does (the time
//! grid for a step count, the starting state, how a denoiser prediction at one grid point turns
//! into the state at the next), and [`sample_with`] runs it — the checks, the noise draws, the
//! denoiser calls and the [`SamplingTrace`] recording — as diffusers' schedulers are driven by
//! one pipeline loop.
//!
//! The four generators implement [`Scheduler`] with their step functions
//! ([`crate::ddpm::ddpm_step`], [`crate::ddim::ddim_step`],
//! [`crate::reference_guided::reference_step`], [`crate::flow_matching::euler_step`]) and
//! sample through [`sample_with`].

use poco_tensor::{Rng, Tensor};

use crate::chunk::StepOutput;
use crate::denoiser::Denoiser;
use crate::error::{DiffusionError, Result};
use crate::generator::{ActionGenerator, check_sampling_inputs, normal_noise};
use crate::reference_guided::ReferenceStepOutput;
use crate::trace::SamplingTrace;

/// What one [`Scheduler::step`] produced: the next state, the clean chunk it implies at this
/// step, and — for samplers with two heads — the heads' disagreement, all flat `[B, H, Da]`.
/// [`sample_with`] records the last two into the [`SamplingTrace`].
#[derive(Clone, Debug, PartialEq)]
pub struct SchedulerStep {
    /// The state at the next grid point.
    pub next: Vec<f32>,
    /// The clean estimate Â_0 at this step ([`SamplingTrace::clean_estimates`]).
    pub clean_estimate: Vec<f32>,
    /// The reference-guided heads' disagreement δ ([`SamplingTrace::disagreements`]); `None`
    /// for samplers without one.
    pub disagreement: Option<Vec<f32>>,
}

impl From<StepOutput> for SchedulerStep {
    fn from(step: StepOutput) -> Self {
        Self {
            next: step.next,
            clean_estimate: step.clean_estimate,
            disagreement: None,
        }
    }
}

impl From<ReferenceStepOutput> for SchedulerStep {
    fn from(step: ReferenceStepOutput) -> Self {
        Self {
            next: step.next,
            clean_estimate: step.clean_estimate,
            disagreement: Some(step.disagreement),
        }
    }
}

/// A sampler as a step object: what [`sample_with`] needs to turn a denoiser into action chunks
/// with a given number of steps. The generator itself implements it (its
/// [`ActionGenerator`] methods give the chunk shape, the denoiser's output width and the name
/// that errors carry).
///
/// A run with `S` steps visits the `S + 1` points of [`Scheduler::timesteps`]`(S)`, noisiest
/// first: it starts from [`Scheduler::initial_state`] of standard-normal noise at the first
/// point, and step `k` calls the denoiser at point `k` with [`Scheduler::model_time`] and hands
/// its output to [`Scheduler::step`] from point `k` to point `k + 1`, with fresh standard-normal
/// noise when [`Scheduler::step_noise`] asks for it.
///
/// The built-in generators implement it with their step functions ([`crate::ddpm::ddpm_step`],
/// [`crate::ddim::ddim_step`], [`crate::reference_guided::reference_step`],
/// [`crate::flow_matching::euler_step`]); a generator defined outside this crate does the same:
///
/// ```
/// use poco_diffusion::{
///     ActionGenerator, ChunkShape, Denoiser, MlpDenoiser, MlpDenoiserConfig, Result,
///     Sampler, SamplingTrace, Scheduler, SchedulerStep,
/// };
/// use poco_tensor::{ParamStore, Rng, Tensor};
///
/// /// Takes the denoiser's output as the clean chunk after a single step (no training here).
/// struct OneShot(ChunkShape);
///
/// impl Scheduler for OneShot {
///     type Time = f32;
///     fn timesteps(&self, steps: usize) -> Result<Vec<f32>> {
///         Ok((0..=steps).map(|k| k as f32).collect())
///     }
///     fn trace_time(&self, time: f32) -> f32 {
///         time
///     }
///     fn step(&self, _from: f32, _to: f32, _sample: &[f32], output: &[f32],
///             _noise: Option<&[f32]>) -> Result<SchedulerStep> {
///         Ok(SchedulerStep { next: output.to_vec(), clean_estimate: output.to_vec(),
///                            disagreement: None })
///     }
/// }
///
/// impl ActionGenerator for OneShot {
///     fn name(&self) -> &'static str { "one_shot" }
///     fn chunk(&self) -> ChunkShape { self.0 }
///     fn default_steps(&self) -> usize { 1 }
///     fn training_loss(&self, _: &dyn Denoiser, actions: &Tensor, _: &Tensor, _: &mut Rng)
///         -> Result<Tensor> { Ok(actions.sum_all()?) }
///     // Sampled by the one loop, `sample_with`, through the blanket `Sampler` impl.
///     fn sampler(&self) -> &dyn Sampler { self }
/// }
///
/// let generator = OneShot(ChunkShape::new(4, 2)?);
/// let store = ParamStore::new(0);
/// let denoiser = MlpDenoiser::new(&store.root().pp("denoiser"), MlpDenoiserConfig {
///     horizon: 4, action_dim: 2, output_dim: 2, condition_dim: 3,
///     hidden: vec![8], time_embed_dim: 4,
/// })?;
/// let mut trace = SamplingTrace::default();
/// let condition = Tensor::zeros(&[5, 3])?;
/// let chunks = generator.sample_traced(&denoiser, &condition, 3, &mut Rng::new(0), Some(&mut trace))?;
/// assert_eq!(chunks.dims(), &[5, 4, 2]);
/// assert_eq!((trace.steps(), trace.times.clone()), (3, vec![0.0, 1.0, 2.0, 3.0]));
/// # Ok::<(), poco_diffusion::DiffusionError>(())
/// ```
pub trait Scheduler: ActionGenerator {
    /// A point of the time grid: a training step (`Option<usize>` for DDPM/DDIM, where `None`
    /// is the clean sample with ᾱ = 1; `usize` for the reference-guided `t ∈ 0 … T`), or a
    /// continuous time (`f32` τ ∈ [0, 1] for flow matching).
    type Time: Copy;

    /// The grid for `steps` steps: `steps + 1` points, from the one the starting noise lives at
    /// to the clean end. Fails for step counts the sampler cannot serve (0, or more than the
    /// training steps).
    fn timesteps(&self, steps: usize) -> Result<Vec<Self::Time>>;

    /// The label of a grid point in [`SamplingTrace::times`] (the generator's own time).
    fn trace_time(&self, time: Self::Time) -> f32;

    /// The time input the denoiser gets at a grid point. Default: [`Scheduler::trace_time`].
    fn model_time(&self, time: Self::Time) -> f32 {
        self.trace_time(time)
    }

    /// The starting state made from standard-normal `noise` (flat `[B, H, Da]`). Default: the
    /// noise itself, `A ~ N(0, I)`.
    fn initial_state(&self, noise: Vec<f32>) -> Vec<f32> {
        noise
    }

    /// Whether the step from `from` to `to` adds fresh noise; when it does, [`sample_with`]
    /// draws one standard normal per state entry after the denoiser call and passes them to
    /// [`Scheduler::step`]. Default: never (a deterministic sampler).
    fn step_noise(&self, from: Self::Time, to: Self::Time) -> bool {
        let _ = (from, to);
        false
    }

    /// One step from grid point `from` to the next one `to`: `sample` is the state at `from`,
    /// `model_output` the denoiser's output there (flat `[B, H, Dout]`), `noise` the fresh
    /// noise [`Scheduler::step_noise`] asked for.
    fn step(
        &self,
        from: Self::Time,
        to: Self::Time,
        sample: &[f32],
        model_output: &[f32],
        noise: Option<&[f32]>,
    ) -> Result<SchedulerStep>;
}

/// A generator's sampler, object-safe: what [`ActionGenerator::sampler`] returns and
/// [`ActionGenerator::sample_traced`] calls. Every [`Scheduler`] is one (through
/// [`sample_with`]), so a generator that steps with a scheduler returns `self`; a sampler that
/// does not fit the one-call-per-step loop implements this trait itself.
pub trait Sampler: Send + Sync {
    /// Samples one chunk per row of `condition` with `steps` denoiser calls (see
    /// [`ActionGenerator::sample_traced`]).
    fn draw(
        &self,
        denoiser: &dyn Denoiser,
        condition: &Tensor,
        steps: usize,
        rng: &mut Rng,
        trace: Option<&mut SamplingTrace>,
    ) -> Result<Tensor>;
}

impl<S: Scheduler> Sampler for S {
    fn draw(
        &self,
        denoiser: &dyn Denoiser,
        condition: &Tensor,
        steps: usize,
        rng: &mut Rng,
        trace: Option<&mut SamplingTrace>,
    ) -> Result<Tensor> {
        sample_with(self, denoiser, condition, steps, rng, trace)
    }
}

/// Samples one chunk per row of `condition` (`[B, C]`) with `steps` denoiser calls, stepping
/// with `scheduler`; every visited state, clean estimate and disagreement goes into `trace`
/// when given (replacing what it held). Returns `[B, H, Da]` (no gradients).
///
/// In order: the denoiser must fit the generator and the condition the denoiser; the grid is
/// [`Scheduler::timesteps`]`(steps)` (which must hold `steps + 1` points); `B·H·Da` standard
/// normals from `rng` make the starting state; then per step one denoiser call, the step's
/// noise (if any) from `rng`, and the step. Nothing is drawn from `rng` when a check fails.
pub fn sample_with<S: Scheduler>(
    scheduler: &S,
    denoiser: &dyn Denoiser,
    condition: &Tensor,
    steps: usize,
    rng: &mut Rng,
    trace: Option<&mut SamplingTrace>,
) -> Result<Tensor> {
    let batch = check_sampling_inputs(scheduler, denoiser, condition)?;
    let grid = scheduler.timesteps(steps)?;
    if grid.len() != steps + 1 {
        return Err(DiffusionError::InvalidSampling {
            what: scheduler.name(),
            reason: format!(
                "the scheduler's grid for {steps} steps has {} points, not steps + 1",
                grid.len()
            ),
        });
    }
    let chunk = scheduler.chunk();
    let dims = chunk.dims(batch);
    let n = batch * chunk.len();
    let mut state = scheduler.initial_state(normal_noise(rng, n));
    let mut recorder = Recorder(trace);
    recorder.start(dims);
    recorder.state(scheduler.trace_time(grid[0]), &state);
    for pair in grid.windows(2) {
        let (from, to) = (pair[0], pair[1]);
        let times = vec![scheduler.model_time(from); batch];
        let output = denoiser.predict(&state, batch, chunk.horizon, &times, condition.data())?;
        let noise = scheduler.step_noise(from, to).then(|| normal_noise(rng, n));
        let step = scheduler.step(from, to, &state, &output, noise.as_deref())?;
        recorder.step(&step.clean_estimate, step.disagreement.as_deref());
        state = step.next;
        recorder.state(scheduler.trace_time(to), &state);
    }
    Ok(Tensor::from_vec(state, &dims)?)
}

/// Records states into an optional trace.
struct Recorder<'a>(Option<&'a mut SamplingTrace>);

impl Recorder<'_> {
    fn start(&mut self, shape: [usize; 3]) {
        if let Some(trace) = self.0.as_deref_mut() {
            *trace = SamplingTrace::new(shape);
        }
    }

    fn state(&mut self, time: f32, state: &[f32]) {
        if let Some(trace) = self.0.as_deref_mut() {
            trace.times.push(time);
            trace.states.push(state.to_vec());
        }
    }

    fn step(&mut self, clean_estimate: &[f32], disagreement: Option<&[f32]>) {
        if let Some(trace) = self.0.as_deref_mut() {
            trace.clean_estimates.push(clean_estimate.to_vec());
            if let Some(d) = disagreement {
                trace.disagreements.push(d.to_vec());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chunk::ChunkShape;

    /// Halves the distance to the denoiser's output each step, adding `0.5·z` of noise on every
    /// step but the last; labels point k as `10 − k`.
    struct Halving {
        chunk: ChunkShape,
        grid_points: Option<usize>,
    }

    impl Scheduler for Halving {
        type Time = usize;
        fn timesteps(&self, steps: usize) -> Result<Vec<usize>> {
            Ok((0..self.grid_points.unwrap_or(steps + 1)).collect())
        }
        fn trace_time(&self, k: usize) -> f32 {
            10.0 - k as f32
        }
        fn model_time(&self, k: usize) -> f32 {
            100.0 * k as f32
        }
        fn initial_state(&self, noise: Vec<f32>) -> Vec<f32> {
            noise.iter().map(|e| 2.0 * e).collect()
        }
        fn step_noise(&self, _from: usize, to: usize) -> bool {
            to < self.grid_points.unwrap_or(usize::MAX) - 1 && to != 3
        }
        fn step(
            &self,
            _from: usize,
            _to: usize,
            sample: &[f32],
            output: &[f32],
            noise: Option<&[f32]>,
        ) -> Result<SchedulerStep> {
            let next = sample
                .iter()
                .zip(output)
                .enumerate()
                .map(|(i, (&a, &o))| 0.5 * (a + o) + noise.map_or(0.0, |z| 0.5 * z[i]))
                .collect();
            Ok(SchedulerStep {
                next,
                clean_estimate: output.to_vec(),
                disagreement: None,
            })
        }
    }

    impl ActionGenerator for Halving {
        fn name(&self) -> &'static str {
            "halving"
        }
        fn chunk(&self) -> ChunkShape {
            self.chunk
        }
        fn default_steps(&self) -> usize {
            3
        }
        fn training_loss(
            &self,
            _denoiser: &dyn Denoiser,
            actions: &Tensor,
            _condition: &Tensor,
            _rng: &mut Rng,
        ) -> Result<Tensor> {
            Ok(actions.sum_all()?)
        }
        fn sampler(&self) -> &dyn Sampler {
            self
        }
    }

    /// Outputs the constant 1 and remembers nothing; checks the times it is called with.
    struct Ones;

    impl Denoiser for Ones {
        fn action_dim(&self) -> usize {
            2
        }
        fn output_dim(&self) -> usize {
            2
        }
        fn condition_dim(&self) -> usize {
            1
        }
        fn forward(&self, noisy: &Tensor, times: &[f32], _condition: &Tensor) -> Result<Tensor> {
            assert!(times.iter().all(|t| t % 100.0 == 0.0), "{times:?}");
            Ok(Tensor::ones(noisy.dims())?)
        }
    }

    fn halving(grid_points: Option<usize>) -> Halving {
        Halving {
            chunk: ChunkShape::new(3, 2).unwrap(),
            grid_points,
        }
    }

    #[test]
    fn a_scheduler_from_outside_the_generators_drives_the_loop_and_fills_the_trace() {
        let generator = halving(None);
        let condition = Tensor::zeros(&[2, 1]).unwrap();
        let steps = 5;
        let mut rng = Rng::new(4);
        let mut trace = SamplingTrace::default();
        let out = generator
            .sample_traced(&Ones, &condition, steps, &mut rng, Some(&mut trace))
            .unwrap();
        assert_eq!(out.dims(), &[2, 3, 2]);
        assert_eq!(trace.shape, [2, 3, 2]);
        assert_eq!(trace.states.len(), steps + 1);
        assert_eq!(trace.steps(), steps);
        assert_eq!(trace.times, vec![10.0, 9.0, 8.0, 7.0, 6.0, 5.0]);
        assert_eq!(trace.clean_estimates, vec![vec![1.0; 12]; steps]);
        assert!(trace.disagreements.is_empty());
        assert_eq!(trace.states[steps], out.to_vec());

        // The same draws by hand: the starting noise (doubled), then one draw per noisy step
        // (every step but the one to point 3), in that order.
        let mut rng = Rng::new(4);
        let mut state: Vec<f32> = (0..12).map(|_| 2.0 * rng.normal()).collect();
        assert_eq!(trace.states[0], state);
        for to in 1..=steps {
            let z: Option<Vec<f32>> = (to != 3).then(|| (0..12).map(|_| rng.normal()).collect());
            for (i, a) in state.iter_mut().enumerate() {
                *a = 0.5 * (*a + 1.0) + z.as_ref().map_or(0.0, |z| 0.5 * z[i]);
            }
            assert_eq!(trace.states[to], state, "step to {to}");
        }
        // Without a trace: the same chunk and the same stream position.
        let mut again = Rng::new(4);
        let plain = generator
            .sample(&Ones, &condition, steps, &mut again)
            .unwrap();
        assert_eq!(plain.to_vec(), out.to_vec());
        assert_eq!(again.state(), rng.state());
    }

    #[test]
    fn a_grid_without_steps_plus_one_points_and_bad_conditions_are_refused_before_any_draw() {
        let condition = Tensor::zeros(&[2, 1]).unwrap();
        let mut rng = Rng::new(4);
        let err = halving(Some(3))
            .sample(&Ones, &condition, 5, &mut rng)
            .unwrap_err()
            .to_string();
        assert!(err.contains("halving") && err.contains("3 points"), "{err}");
        let err = halving(None)
            .sample(&Ones, &Tensor::zeros(&[2, 4]).unwrap(), 5, &mut rng)
            .unwrap_err()
            .to_string();
        assert!(err.contains("condition"), "{err}");
        assert_eq!(rng.state(), Rng::new(4).state());
    }
}
