//! Closed-loop rollouts in poco-sim with a receding horizon: an [`Agent`] plans a short list of
//! actions from the last observations, the environment executes them, the agent plans again —
//! until the task succeeds or its step limit ends the episode.
//!
//! Two agents implement the trait: [`PolicyAgent`] (a trained [`Policy`]: one sampled chunk of
//! H actions per plan, of which the Ta at indices To−1 … To+Ta−2 are executed — Diffusion
//! Policy's receding horizon, H = 16 and Ta = 8 by default) and [`ExpertAgent`] (the scripted
//! demonstrator, one action per plan), so the loop itself is tested without a trained network.
//!
//! A policy's gripper command is saturated to the actuator's range [0, 1] before it is sent;
//! positions and rotations go to the simulator as predicted (it rate-limits the motion).
//!
//! [`run_rollouts`] runs a list of seeds on worker threads. Every episode owns its randomness —
//! the environment is reset from the episode's seed and a policy's sampling noise comes from
//! `Rng::with_stream(seed, ROLLOUT_NOISE_STREAM)` — so the results do not depend on which
//! worker runs which episode, or in what order: they are identical to a sequential run.
//!
//! ```
//! use poco_eval::rollout::{ExpertAgent, run_episode};
//! use poco_sim::{EnvConfig, InHandKnowledge, SimEnv};
//!
//! let mut env = SimEnv::new("plug-insert", EnvConfig { max_steps: Some(3), ..EnvConfig::default() })?;
//! let mut expert = ExpertAgent::new(InHandKnowledge::Measured);
//! let outcome = run_episode(&mut env, &mut expert, 7)?;
//! assert_eq!((outcome.seed, outcome.steps, outcome.success), (7, 3, false)); // cut at 3 steps
//! # Ok::<(), poco_eval::EvalError>(())
//! ```

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use poco_data::{Action, Observation};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv, StepInfo};
use poco_tensor::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::policy::{ObservationHistory, Policy, PredictionTiming};

/// Salt of a rollout's policy-noise generator: episode `seed` samples from
/// `Rng::with_stream(seed, ROLLOUT_NOISE_STREAM)`.
pub const ROLLOUT_NOISE_STREAM: u64 = 0x0072_6f6c_6c6f_7574; // "rollout"

/// What an agent decided from one observation history.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Actions to execute in order (at least one).
    pub actions: Vec<Action>,
    /// Time the plan took (policies; `None` for the expert).
    pub timing: Option<PredictionTiming>,
    /// Contact-attention weights `[α_pc, α_pose]` of the newest observation step.
    pub attention: Option<[f32; 2]>,
    /// The whole predicted chunk the actions come from (policies; `None` for the expert), for
    /// pictures of what the policy intended.
    pub chunk: Option<Vec<Action>>,
}

/// Something that acts in a rollout: plans actions from the last observations.
pub trait Agent {
    /// Observations it reads per plan (To); the rollout keeps that many.
    fn obs_steps(&self) -> usize;
    /// Called after `env.reset(seed)`, before the first plan of an episode.
    fn begin_episode(&mut self, env: &SimEnv, seed: u64) -> Result<()>;
    /// The next actions for the observations (oldest first, at most [`Agent::obs_steps`]; fewer
    /// at the start of an episode).
    fn plan(&mut self, history: &[Observation]) -> Result<Plan>;
}

/// A trained policy as an agent: samples a chunk per plan and executes its Ta actions, or,
/// with [`PolicyAgent::with_temporal_ensemble`], samples a chunk every step and executes the
/// weighted mean of every stored chunk's prediction for that step.
pub struct PolicyAgent {
    policy: Policy,
    steps: Option<usize>,
    rng: Rng,
    ensemble: Option<TemporalEnsemble>,
}

/// Temporal ensembling of overlapping action chunks (ACT, Zhao et al. 2023, Sec. III-B):
/// a chunk is sampled at every control step; the action executed at step `t` is
/// `Σᵢ wᵢ aᵢ(t) / Σᵢ wᵢ` over every stored chunk `i` that predicts step `t` (its future part,
/// chunk indices `To − 1 … H − 1`), oldest first, with `wᵢ = exp(−m·i)` — `m = 0` is the plain
/// mean, a larger `m` trusts older chunks more (ACT uses 0.01). Averaging predictions made from
/// different observations smooths the jumps between successive chunks that a receding horizon
/// executes one after another.
#[derive(Clone, Debug)]
pub struct TemporalEnsemble {
    /// The weight decay `m` (≥ 0).
    pub decay: f32,
    step: usize,
    /// `(first step it predicts, its actions)`, oldest first.
    chunks: Vec<(usize, Vec<Action>)>,
}

impl TemporalEnsemble {
    /// An empty ensemble with weight decay `decay`.
    pub fn new(decay: f32) -> Result<Self> {
        if !decay.is_finite() || decay < 0.0 {
            return Err(EvalError::Input {
                what: "--temporal-ensemble",
                message: format!("the weight decay must be finite and ≥ 0, not {decay}"),
            });
        }
        Ok(Self {
            decay,
            step: 0,
            chunks: Vec::new(),
        })
    }

    /// Forgets every stored chunk (a new episode).
    pub fn reset(&mut self) {
        self.step = 0;
        self.chunks.clear();
    }

    /// Stores `future` (the chunk's predictions for this step and the ones after it) and
    /// returns the action to execute now; advances to the next step.
    pub fn push(&mut self, future: Vec<Action>) -> Result<Action> {
        if future.is_empty() {
            return Err(EvalError::Input {
                what: "temporal ensemble",
                message: "a chunk with no action for the current step".into(),
            });
        }
        let t = self.step;
        self.chunks.push((t, future));
        self.chunks.retain(|(start, a)| start + a.len() > t);
        let mut sum = [0.0f64; poco_data::ACTION_DIM];
        let mut total = 0.0f64;
        for (i, (start, actions)) in self.chunks.iter().enumerate() {
            let w = (-f64::from(self.decay) * i as f64).exp();
            for (s, v) in sum.iter_mut().zip(actions[t - start].to_vector()) {
                *s += w * f64::from(v);
            }
            total += w;
        }
        let mut mean = [0.0f32; poco_data::ACTION_DIM];
        for (m, s) in mean.iter_mut().zip(sum) {
            *m = (s / total) as f32;
        }
        self.step += 1;
        Ok(Action::from_vector(&mean))
    }
}

impl PolicyAgent {
    /// Wraps `policy`; `steps` overrides the config's sampling steps (paper Fig. 7a). Chunks are
    /// executed as the config says: Ta actions each, or temporally ensembled when
    /// `horizon.temporal_ensemble` is set.
    pub fn new(policy: Policy, steps: Option<usize>) -> Self {
        // The config is validated (finite, ≥ 0), so `new` accepts its decay.
        let ensemble = policy
            .config()
            .horizon
            .temporal_ensemble
            .and_then(|decay| TemporalEnsemble::new(decay).ok());
        Self {
            policy,
            steps,
            rng: Rng::new(0),
            ensemble,
        }
    }

    /// Executes one action per plan, the temporal ensemble (weight decay `decay`, see
    /// [`TemporalEnsemble`]) of every chunk sampled so far that predicts it.
    pub fn with_temporal_ensemble(mut self, decay: f32) -> Result<Self> {
        self.ensemble = Some(TemporalEnsemble::new(decay)?);
        Ok(self)
    }

    /// The policy.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }
}

impl Agent for PolicyAgent {
    fn obs_steps(&self) -> usize {
        self.policy.config().horizon.obs_steps
    }

    fn begin_episode(&mut self, _env: &SimEnv, seed: u64) -> Result<()> {
        self.rng = Rng::with_stream(seed, ROLLOUT_NOISE_STREAM);
        if let Some(e) = self.ensemble.as_mut() {
            e.reset();
        }
        Ok(())
    }

    fn plan(&mut self, history: &[Observation]) -> Result<Plan> {
        let prediction = self.policy.predict(history, self.steps, &mut self.rng)?;
        let mut actions = match self.ensemble.as_mut() {
            Some(e) => {
                let to = self.policy.config().horizon.obs_steps;
                vec![e.push(prediction.chunk[to - 1..].to_vec())?]
            }
            None => prediction.executed,
        };
        for a in &mut actions {
            // The gripper command saturates at its actuator range, as a real controller would;
            // the unnormalised prediction may overshoot the demonstrations' [0, 1] slightly.
            if a.gripper.is_finite() {
                a.gripper = a.gripper.clamp(0.0, 1.0);
            }
        }
        Ok(Plan {
            actions,
            timing: Some(prediction.timing),
            attention: prediction.attention.and_then(|a| a.last().copied()),
            chunk: Some(prediction.chunk),
        })
    }
}

/// The scripted demonstrator as an agent (privileged state; one action per plan).
pub struct ExpertAgent {
    knowledge: InHandKnowledge,
    expert: Option<ScriptedExpert>,
}

impl ExpertAgent {
    /// An expert that measures the in-hand pose (`Measured`, the demonstrator) or assumes the
    /// nominal grasp (`Nominal`).
    pub fn new(knowledge: InHandKnowledge) -> Self {
        Self {
            knowledge,
            expert: None,
        }
    }
}

impl Agent for ExpertAgent {
    fn obs_steps(&self) -> usize {
        1
    }

    fn begin_episode(&mut self, env: &SimEnv, _seed: u64) -> Result<()> {
        self.expert = Some(crate::collect::scripted_expert(env, self.knowledge)?);
        Ok(())
    }

    fn plan(&mut self, history: &[Observation]) -> Result<Plan> {
        let (Some(expert), Some(obs)) = (self.expert.as_mut(), history.last()) else {
            return Err(EvalError::Input {
                what: "expert agent",
                message: "plan before begin_episode or without an observation".into(),
            });
        };
        Ok(Plan {
            actions: vec![expert.act(obs)],
            timing: None,
            attention: None,
            chunk: None,
        })
    }
}

/// What happened in one episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeOutcome {
    /// The environment seed.
    pub seed: u64,
    /// Whether the task's success check held when the episode ended.
    pub success: bool,
    /// Control steps executed.
    pub steps: usize,
    /// Plans made (action chunks for a policy).
    pub plans: usize,
    /// Per plan: seconds in the encoders (observation extraction, frozen pose estimator,
    /// encoders and fusion).
    pub encode_s: Vec<f64>,
    /// Per plan: seconds in the sampler's denoiser calls.
    pub denoise_s: Vec<f64>,
    /// Mean contact-attention weight on the pose token (`α_pose`) over the plans, for policies
    /// with contact attention.
    pub mean_attention_pose: Option<f64>,
    /// Wall time of the episode (simulation and planning), seconds.
    pub wall_s: f64,
    /// Why the episode ended early as a failure, when a fault ended it: an action the policy
    /// planned that the simulator refuses (not finite, a 6-D rotation whose columns are
    /// parallel, a gripper command outside [0, 1]), a target the arm cannot track, or a physics
    /// blow-up ([`is_episode_fault`]). `None` for episodes that ran to success or the limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
}

/// Whether `e`, raised by the simulator while stepping, is a fault of this episode — an
/// invalid action, an arm that cannot track the target, diverged physics — which ends the
/// episode as a failure (recorded in [`EpisodeOutcome::fault`]) without touching the other
/// episodes; any other error (a bug, I/O) stops the evaluation.
pub fn is_episode_fault(e: &poco_sim::SimError) -> bool {
    matches!(
        e,
        poco_sim::SimError::InvalidAction(_)
            | poco_sim::SimError::Diverged(_)
            | poco_sim::SimError::Arm(_)
    )
}

/// Runs one episode from `seed` with `agent` until success or the step limit. A fault
/// ([`is_episode_fault`]) ends it as a failure with the reason in [`EpisodeOutcome::fault`].
pub fn run_episode(env: &mut SimEnv, agent: &mut dyn Agent, seed: u64) -> Result<EpisodeOutcome> {
    run_episode_observed(env, agent, seed, &mut |_| Ok(()))
}

/// What [`run_episode_observed`] shows its observer after the reset and after every control
/// step.
pub struct EpisodeView<'a> {
    /// The environment (after the step).
    pub env: &'a SimEnv,
    /// The newest observation.
    pub observation: &'a Observation,
    /// The step's report (`None` right after the reset).
    pub info: Option<&'a StepInfo>,
    /// The plan the executed action came from (`None` right after the reset).
    pub plan: Option<&'a Plan>,
}

/// [`run_episode`], calling `observe` with the state after the reset and after every control
/// step (for pictures and traces; it changes nothing of the episode). An error from `observe`
/// ends the episode with that error.
pub fn run_episode_observed(
    env: &mut SimEnv,
    agent: &mut dyn Agent,
    seed: u64,
    observe: &mut dyn FnMut(EpisodeView<'_>) -> Result<()>,
) -> Result<EpisodeOutcome> {
    let started = Instant::now();
    let first = env.reset(seed)?;
    agent.begin_episode(env, seed)?;
    observe(EpisodeView {
        env,
        observation: &first,
        info: None,
        plan: None,
    })?;
    let mut history = ObservationHistory::new(agent.obs_steps());
    history.push(first);
    let mut outcome = EpisodeOutcome {
        seed,
        success: false,
        steps: 0,
        plans: 0,
        encode_s: Vec::new(),
        denoise_s: Vec::new(),
        mean_attention_pose: None,
        wall_s: 0.0,
        fault: None,
    };
    let (mut attention_sum, mut attention_count) = (0.0f64, 0usize);
    'episode: loop {
        let plan = agent.plan(history.as_slice())?;
        outcome.plans += 1;
        if let Some(t) = plan.timing {
            outcome.encode_s.push(t.encode_s);
            outcome.denoise_s.push(t.denoise_s);
        }
        if let Some([_, pose]) = plan.attention {
            attention_sum += f64::from(pose);
            attention_count += 1;
        }
        if plan.actions.is_empty() {
            return Err(EvalError::Input {
                what: "agent",
                message: format!("planned no action (seed {seed}, step {})", outcome.steps),
            });
        }
        for action in &plan.actions {
            let (observation, info) = match env.step(action) {
                Ok(step) => step,
                Err(e) if is_episode_fault(&e) => {
                    outcome.fault = Some(format!("step {}: {e}", outcome.steps));
                    break 'episode;
                }
                Err(e) => return Err(e.into()),
            };
            outcome.steps += 1;
            observe(EpisodeView {
                env,
                observation: &observation,
                info: Some(&info),
                plan: Some(&plan),
            })?;
            history.push(observation);
            if info.done {
                outcome.success = info.success;
                break 'episode;
            }
        }
    }
    if attention_count > 0 {
        outcome.mean_attention_pose = Some(attention_sum / attention_count as f64);
    }
    outcome.wall_s = started.elapsed().as_secs_f64();
    Ok(outcome)
}

/// Makes one agent per worker thread (each worker owns its agent and its environment).
pub type AgentFactory<'a> = dyn Fn() -> Result<Box<dyn Agent>> + Sync + 'a;

/// Runs one episode per seed of `seeds` on `task` with up to `workers` threads; returns the
/// outcomes in the order of `seeds`. `on_done(finished, outcome)` is called on the calling
/// thread as each episode ends (progress). The results are the same for any `workers` (see the
/// module docs). The first error stops the other workers after their current episode.
pub fn run_rollouts(
    task: &str,
    env_config: &EnvConfig,
    seeds: &[u64],
    workers: usize,
    make_agent: &AgentFactory<'_>,
    on_done: &mut dyn FnMut(usize, &EpisodeOutcome),
) -> Result<Vec<EpisodeOutcome>> {
    // Fail on a bad task or config before starting threads.
    let env = SimEnv::new(task, env_config.clone())?;
    let workers = workers.clamp(1, seeds.len().max(1));
    if workers == 1 {
        let mut env = env;
        let mut agent = make_agent()?;
        let mut out = Vec::with_capacity(seeds.len());
        for (k, &seed) in seeds.iter().enumerate() {
            let outcome = run_episode(&mut env, agent.as_mut(), seed)?;
            on_done(k + 1, &outcome);
            out.push(outcome);
        }
        return Ok(out);
    }
    drop(env);
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let first_error: Mutex<Option<(usize, EvalError)>> = Mutex::new(None);
    let (sender, receiver) = std::sync::mpsc::channel::<(usize, EpisodeOutcome)>();
    let mut results: Vec<Option<EpisodeOutcome>> = vec![None; seeds.len()];
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let sender = sender.clone();
            let (next, stop, first_error) = (&next, &stop, &first_error);
            scope.spawn(move || {
                let fail = |index: usize, e: EvalError| {
                    stop.store(true, Ordering::SeqCst);
                    if let Ok(mut slot) = first_error.lock() {
                        // Keep the error of the earliest episode, as a sequential run would.
                        if slot.as_ref().is_none_or(|(i, _)| index < *i) {
                            *slot = Some((index, e));
                        }
                    }
                };
                let setup = SimEnv::new(task, env_config.clone())
                    .map_err(EvalError::from)
                    .and_then(|env| Ok((env, make_agent()?)));
                let (mut env, mut agent) = match setup {
                    Ok(pair) => pair,
                    Err(e) => return fail(0, e),
                };
                while !stop.load(Ordering::SeqCst) {
                    let index = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&seed) = seeds.get(index) else { break };
                    match run_episode(&mut env, agent.as_mut(), seed) {
                        Ok(outcome) => {
                            if sender.send((index, outcome)).is_err() {
                                break;
                            }
                        }
                        Err(e) => return fail(index, e),
                    }
                }
            });
        }
        drop(sender);
        let mut finished = 0usize;
        for (index, outcome) in receiver {
            finished += 1;
            on_done(finished, &outcome);
            results[index] = Some(outcome);
        }
    });
    if let Some((_, e)) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    results
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            r.ok_or_else(|| EvalError::Input {
                what: "rollouts",
                message: format!("episode {i} (seed {}) produced no result", seeds[i]),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f32) -> Action {
        let mut a = Action::default();
        a.ee_position[0] = x;
        a.gripper = x / 10.0;
        a
    }

    #[test]
    fn temporal_ensemble_averages_every_chunk_that_predicts_the_step() {
        // m = 0: the plain mean. Chunk A (from step 0) predicts steps 0, 1, 2; chunk B
        // (from step 1) predicts 1, 2, 3; chunk C (from step 2) predicts 2, 3, 4.
        let mut e = TemporalEnsemble::new(0.0).unwrap();
        let a = e.push(vec![at(1.0), at(2.0), at(3.0)]).unwrap();
        assert_eq!(a.ee_position[0], 1.0);
        let b = e.push(vec![at(10.0), at(20.0), at(30.0)]).unwrap();
        assert!((b.ee_position[0] - 6.0).abs() < 1e-6); // (2 + 10) / 2
        assert!((b.gripper - 0.6).abs() < 1e-6);
        let c = e.push(vec![at(100.0), at(200.0), at(300.0)]).unwrap();
        assert!((c.ee_position[0] - 41.0).abs() < 1e-5); // (3 + 20 + 100) / 3
        // Step 3: chunk A has expired; B, C and the new D: (30 + 200 + 0) / 3.
        let d = e.push(vec![at(0.0)]).unwrap();
        assert!((d.ee_position[0] - (30.0 + 200.0 + 0.0) / 3.0).abs() < 1e-4);
        // m = ln 2: weights 1, 1/2 from the oldest: (2·1 + 10·0.5) / 1.5.
        let mut e = TemporalEnsemble::new(std::f32::consts::LN_2).unwrap();
        e.push(vec![at(1.0), at(2.0)]).unwrap();
        let b = e.push(vec![at(10.0), at(20.0)]).unwrap();
        assert!((b.ee_position[0] - 7.0 / 1.5).abs() < 1e-5);
        // A reset starts a new episode.
        e.reset();
        assert_eq!(e.push(vec![at(5.0)]).unwrap().ee_position[0], 5.0);
        assert!(e.push(Vec::new()).is_err());
        assert!(TemporalEnsemble::new(-0.1).is_err());
        assert!(TemporalEnsemble::new(f32::NAN).is_err());
    }

    fn short_env(max_steps: usize) -> EnvConfig {
        EnvConfig {
            max_steps: Some(max_steps),
            ..EnvConfig::default()
        }
    }

    #[test]
    fn expert_rollout_reaches_the_step_limit_when_cut_short() {
        let mut env = SimEnv::new("plug-insert", short_env(4)).unwrap();
        let mut agent = ExpertAgent::new(InHandKnowledge::Measured);
        let outcome = run_episode(&mut env, &mut agent, 3).unwrap();
        assert_eq!(outcome.steps, 4);
        assert_eq!(outcome.plans, 4, "the expert plans one action at a time");
        assert!(!outcome.success);
        assert!(outcome.encode_s.is_empty() && outcome.mean_attention_pose.is_none());
    }

    /// The expert, except that at step 2 of seeds 5 (not finite), 8 (a 6-D rotation whose
    /// columns are parallel) and 9 (a gripper command of 3) it plans an action the simulator
    /// refuses.
    struct FaultyAgent {
        inner: ExpertAgent,
        seed: u64,
        step: usize,
    }

    impl Agent for FaultyAgent {
        fn obs_steps(&self) -> usize {
            1
        }
        fn begin_episode(&mut self, env: &SimEnv, seed: u64) -> Result<()> {
            (self.seed, self.step) = (seed, 0);
            self.inner.begin_episode(env, seed)
        }
        fn plan(&mut self, history: &[Observation]) -> Result<Plan> {
            let mut plan = self.inner.plan(history)?;
            if self.step == 2 {
                let a = &mut plan.actions[0];
                match self.seed {
                    5 => a.ee_position[1] = f32::NAN,
                    8 => a.ee_rotation_6d = [1.0, 0.0, 0.0, 2.0, 0.0, 0.0],
                    9 => a.gripper = 3.0,
                    _ => {}
                }
            }
            self.step += 1;
            Ok(plan)
        }
    }

    #[test]
    fn faulty_actions_end_their_episode_as_a_failure_and_spare_the_others() {
        let seeds = [11, 5, 8, 9];
        let config = short_env(4);
        let faulty = || -> Result<Box<dyn Agent>> {
            Ok(Box::new(FaultyAgent {
                inner: ExpertAgent::new(InHandKnowledge::Nominal),
                seed: 0,
                step: 0,
            }))
        };
        let expert = || -> Result<Box<dyn Agent>> {
            Ok(Box::new(ExpertAgent::new(InHandKnowledge::Nominal)))
        };
        for workers in [1, 2] {
            let out = run_rollouts(
                "plug-insert",
                &config,
                &seeds,
                workers,
                &faulty,
                &mut |_, _| {},
            )
            .unwrap();
            let clean =
                run_rollouts("plug-insert", &config, &[11], 1, &expert, &mut |_, _| {}).unwrap();
            // Seed 11 is untouched: the same episode as the plain expert's.
            assert_eq!(out[0].fault, None);
            assert_eq!(
                (out[0].steps, out[0].success),
                (clean[0].steps, clean[0].success)
            );
            for (o, what) in out[1..].iter().zip(["not finite", "parallel", "gripper"]) {
                let fault = o.fault.as_deref().unwrap_or_default();
                assert!(!o.success && o.steps == 2, "{o:?}");
                assert!(
                    fault.starts_with("step 2: invalid action") && fault.contains(what),
                    "{fault}"
                );
            }
        }
    }

    #[test]
    fn parallel_rollouts_equal_sequential_rollouts_in_seed_order() {
        let seeds = [11, 5, 8];
        let config = short_env(3);
        let factory = || -> Result<Box<dyn Agent>> {
            Ok(Box::new(ExpertAgent::new(InHandKnowledge::Nominal)))
        };
        let strip = |mut v: Vec<EpisodeOutcome>| {
            for o in &mut v {
                o.wall_s = 0.0;
            }
            v
        };
        let mut calls = 0;
        let one = run_rollouts("plug-insert", &config, &seeds, 1, &factory, &mut |_, _| {
            calls += 1
        })
        .unwrap();
        assert_eq!(calls, 3);
        let two =
            run_rollouts("plug-insert", &config, &seeds, 2, &factory, &mut |_, _| {}).unwrap();
        let seeds_out: Vec<u64> = two.iter().map(|o| o.seed).collect();
        assert_eq!(seeds_out, seeds);
        assert_eq!(strip(one), strip(two));
    }

    #[test]
    fn unknown_task_fails_before_any_rollout() {
        let factory = || -> Result<Box<dyn Agent>> {
            Ok(Box::new(ExpertAgent::new(InHandKnowledge::Measured)))
        };
        let err = run_rollouts(
            "no-such-task",
            &short_env(2),
            &[0],
            2,
            &factory,
            &mut |_, _| {},
        )
        .unwrap_err();
        assert!(err.to_string().contains("no-such-task"), "{err}");
    }
}
