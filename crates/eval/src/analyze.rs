//! `poco analyze`: the paper's analyses of how a trained policy's sampler denoises (PoCoDP3
//! Sec. IV-D, Figs. 7b, 7c and 8), on observations of a data file, for one or more runs.
//!
//! For every run the same observations are used — picked by a seeded draw of (episode, newest
//! step) from the data file, so runs with other observation horizons see the same moment:
//!
//! - **Directionality (Fig. 7b).** Each observation's chunk is sampled once with the run's own
//!   step count, every intermediate state recorded ([`SamplingTrace`]). Per state `k`: the
//!   distance `‖A_k − A_final‖` to the returned chunk and `‖A_k − A_demo‖` to the demonstrated
//!   chunk (the data file's actions over the chunk's steps, normalised as the policy normalises
//!   its targets), and per step the cosine between the update `A_{k+1} − A_k` and the direction
//!   to the returned chunk `A_final − A_k` — averaged over the observations. All in the policy's
//!   normalised action space (the space the sampler works in).
//! - **Few-step paths (Fig. 7c).** For the focus observation — of those drawn, the one whose
//!   next 16 demonstrated actions move the TCP the farthest, so the paths show motion — the
//!   chunk sampled with each of the
//!   step counts asked for (default 1, 2 and 5; capped at what the generator allows), as the
//!   end-effector's top-view (x, y) path in metres, beside the demonstrated path.
//! - **Diversity (Fig. 8).** For the focus observation, `samples` chunks drawn in one batch
//!   with the run's step count: the mean pairwise distance of the chunks (normalised space) and
//!   of their end points (the last step's TCP position, metres), and the end points themselves.
//!
//! Output, in one folder: `analysis.json`, `analysis.md` (tables), `directionality.png`,
//! `cosines.png`, `few_step_paths.png`, `diversity.png`.

use std::path::{Path, PathBuf};

use poco_data::{ACTION_DIM, Episode, EpisodeReader, Observation};
use poco_diffusion::{DiversityStats, SamplingTrace};
use poco_tensor::nn::Mode;
use poco_tensor::{Rng, Tensor, no_grad};
use serde::Serialize;

use crate::charts::{PointSeries, lines_png};
use crate::error::{EvalError, Result};
use crate::policy::write_atomic;
use crate::progress::{Progress, ProgressMode};
use crate::{Policy, inputs};

/// What `poco analyze` runs.
#[derive(Clone, Debug)]
pub struct AnalyzeOptions {
    /// Run directories (or shipped models) to analyse, each with its own generator.
    pub runs: Vec<PathBuf>,
    /// Episodes to take the observations and demonstrated chunks from (held-out ones).
    pub data: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Observations for the directionality curves.
    pub observations: usize,
    /// Chunks drawn for the diversity analysis.
    pub samples: usize,
    /// Step counts of the few-step paths.
    pub few_steps: Vec<usize>,
    /// Seed of the observation draw and of the samplers' noise.
    pub seed: u64,
    /// Progress output.
    pub progress: ProgressMode,
}

/// One state index of the directionality curves (averaged over the observations).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct DirectionStep {
    /// The state's index: 0 is the starting noise, `steps` the returned chunk.
    pub state: usize,
    /// Mean `‖A_k − A_final‖`.
    pub distance_to_final: f32,
    /// Mean `‖A_k − A_demo‖`.
    pub distance_to_demo: f32,
    /// Mean cosine between the update leaving this state and the direction to the final chunk
    /// (`None` for the last state, which no update leaves).
    pub cosine_to_final: Option<f32>,
}

/// A top-view end-effector path of one sampled chunk.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Path2 {
    /// Sampling steps it was drawn with.
    pub steps: usize,
    /// `(x, y)` of the TCP target at each step of the chunk, metres (base frame).
    pub xy: Vec<[f32; 2]>,
}

/// The spread of many chunks drawn for one observation.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Diversity {
    /// Chunks drawn.
    pub samples: usize,
    /// Mean pairwise Euclidean distance of the chunks (normalised action space).
    pub mean_pairwise_chunk_distance: f32,
    /// Mean pairwise distance of the chunks' end points (last TCP target), metres.
    pub mean_pairwise_end_distance_m: f32,
    /// `(x, y)` of every chunk's end point, metres.
    pub end_points: Vec<[f32; 2]>,
}

/// Everything measured for one run.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RunAnalysis {
    /// The run directory.
    pub run: PathBuf,
    /// The config's name.
    pub name: String,
    /// The generator (`reference_guided`, `ddim`, …).
    pub generator: String,
    /// Its sampling steps (the config's).
    pub steps: usize,
    /// Fig. 7b, one entry per state.
    pub directionality: Vec<DirectionStep>,
    /// Fig. 7c, one path per step count.
    pub few_step_paths: Vec<Path2>,
    /// The demonstrated path for the focus observation (same chunk length).
    pub demo_path: Vec<[f32; 2]>,
    /// Fig. 8.
    pub diversity: Diversity,
}

/// The report `poco analyze` writes as `analysis.json`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct AnalyzeReport {
    /// The data file.
    pub data: PathBuf,
    /// The observations used: (episode index, newest step).
    pub observations: Vec<(usize, usize)>,
    /// Index into `observations` of the one the few-step paths and the diversity use.
    pub focus: usize,
    /// The seed.
    pub seed: u64,
    /// One entry per run, in the order given.
    pub runs: Vec<RunAnalysis>,
}

/// Runs the analyses and writes the folder (see the module docs).
pub fn analyze(options: &AnalyzeOptions) -> Result<AnalyzeReport> {
    if options.runs.is_empty() {
        return Err(input("runs", "name at least one run (--run DIR)"));
    }
    if options.observations == 0 || options.samples < 2 {
        return Err(input(
            "analysis sizes",
            "needs at least one observation and two samples",
        ));
    }
    if options.few_steps.contains(&0) {
        return Err(input(
            "few-step counts",
            "every step count must be at least 1",
        ));
    }
    let episodes = read_episodes(&options.data)?;
    let picks = pick_observations(&episodes, options.observations, options.seed);
    let focus = most_moving(&episodes, &picks);
    std::fs::create_dir_all(&options.out)
        .map_err(|e| EvalError::io(&options.out, "create the output folder", e))?;
    let mut progress = Progress::new(options.progress, "analyze", options.runs.len() as u64);
    let mut runs = Vec::new();
    for (i, run) in options.runs.iter().enumerate() {
        progress.set(i as u64, &run.display().to_string());
        let mut policy = Policy::load(run)?;
        runs.push(analyze_run(
            &mut policy,
            run,
            &episodes,
            &picks,
            focus,
            options,
        )?);
    }
    progress.finish(&format!("{} run(s) analysed", runs.len()));
    let report = AnalyzeReport {
        data: options.data.clone(),
        observations: picks,
        focus,
        seed: options.seed,
        runs,
    };
    write_outputs(&report, &options.out)?;
    Ok(report)
}

fn input(what: &'static str, message: &str) -> EvalError {
    EvalError::Input {
        what,
        message: message.into(),
    }
}

fn read_episodes(path: &Path) -> Result<Vec<Episode>> {
    let episodes = EpisodeReader::open(path)?.collect::<std::result::Result<Vec<_>, _>>()?;
    if episodes.iter().all(|e| e.steps.is_empty()) {
        return Err(EvalError::Input {
            what: "analysis data",
            message: format!("{} holds no steps", path.display()),
        });
    }
    Ok(episodes)
}

/// `n` seeded (episode, newest step) draws over the non-empty episodes.
pub fn pick_observations(episodes: &[Episode], n: usize, seed: u64) -> Vec<(usize, usize)> {
    let usable: Vec<usize> = (0..episodes.len())
        .filter(|&e| !episodes[e].steps.is_empty())
        .collect();
    let mut rng = Rng::with_stream(seed, 0xa11a);
    (0..n)
        .map(|_| {
            let e = usable[(rng.next_u64() % usable.len() as u64) as usize];
            let t = (rng.next_u64() % episodes[e].steps.len() as u64) as usize;
            (e, t)
        })
        .collect()
}

/// Of `picks`, the index of the one whose next 16 actions move the TCP target the farthest
/// (summed step lengths; the first on ties).
pub fn most_moving(episodes: &[Episode], picks: &[(usize, usize)]) -> usize {
    let motion = |&(e, t): &(usize, usize)| -> f64 {
        let steps = &episodes[e].steps;
        let end = (t + 16).min(steps.len());
        steps[t..end]
            .windows(2)
            .map(|w| distance(&w[0].action.ee_position, &w[1].action.ee_position))
            .sum()
    };
    let mut best = 0;
    for (i, p) in picks.iter().enumerate() {
        if motion(p) > motion(&picks[best]) {
            best = i;
        }
    }
    best
}

/// The observation history ending at `t` (the first step repeated before the episode start)
/// and the demonstrated absolute actions of the chunk that starts with it (the last step
/// repeated past the end) — the windows training uses.
fn window(
    episode: &Episode,
    t: usize,
    obs_steps: usize,
    horizon: usize,
) -> (Vec<Observation>, Vec<f32>) {
    let w = inputs::Window {
        episode: 0,
        start: t as isize - (obs_steps as isize - 1),
    };
    let len = episode.steps.len();
    let history = (0..obs_steps)
        .map(|k| episode.steps[w.step(k, len)].observation.clone())
        .collect();
    let demo = (0..horizon)
        .flat_map(|k| episode.steps[w.step(k, len)].action.to_vector())
        .collect();
    (history, demo)
}

/// A chunk of the policy's sampler space as absolute actions.
fn to_absolute(policy: &Policy, normalized: &[f32], newest: &Observation) -> Result<Vec<f32>> {
    let mut values = normalized.to_vec();
    policy.chunk_to_absolute(&mut values, newest)?;
    Ok(values)
}

/// Absolute actions in the policy's sampler space (as training normalises its targets).
fn to_normalized(policy: &Policy, absolute: &[f32], newest: &Observation) -> Result<Vec<f32>> {
    let mut values = absolute.to_vec();
    if policy.config().action.is_relative() {
        inputs::relative::to_relative(&mut values, &newest.state.to_vector())?;
    }
    policy.normalizer().action.normalize_in_place(&mut values);
    Ok(values)
}

fn xy_path(absolute: &[f32]) -> Vec<[f32; 2]> {
    absolute
        .chunks_exact(ACTION_DIM)
        .map(|a| [a[0], a[1]])
        .collect()
}

fn distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn analyze_run(
    policy: &mut Policy,
    run: &Path,
    episodes: &[Episode],
    picks: &[(usize, usize)],
    focus: usize,
    options: &AnalyzeOptions,
) -> Result<RunAnalysis> {
    let h = policy.config().horizon.clone();
    let steps = policy.config().sampling_steps();
    let chunk_len = h.prediction * ACTION_DIM;
    let mut rng = Rng::with_stream(options.seed, 0x5a3b);
    let condition_of = |policy: &Policy, history: &[Observation]| -> Result<Tensor> {
        let obs = policy.observation_batch(history)?;
        Ok(no_grad(|| policy.encoder().encode(&obs, Mode::Eval))?.condition)
    };
    // Fig. 7b over all observations.
    let states = steps + 1;
    let (mut to_final, mut to_demo) = (vec![0.0f64; states], vec![0.0f64; states]);
    let (mut cos_sum, mut cos_count) = (vec![0.0f64; steps], vec![0usize; steps]);
    for &(e, t) in picks {
        let (history, demo) = window(&episodes[e], t, h.obs_steps, h.prediction);
        let newest = history.last().expect("obs_steps ≥ 1");
        let condition = condition_of(policy, &history)?;
        let mut trace = SamplingTrace::new([1, h.prediction, ACTION_DIM]);
        no_grad(|| {
            policy.generator().sample_traced(
                policy.denoiser(),
                &condition,
                steps,
                &mut rng,
                Some(&mut trace),
            )
        })?;
        let last = trace.states.last().cloned().unwrap_or_default();
        let demo = to_normalized(policy, &demo, newest)?;
        for (k, d) in trace.distances_to(&last)?.iter().enumerate().take(states) {
            to_final[k] += f64::from(*d);
        }
        for (k, d) in trace.distances_to(&demo)?.iter().enumerate().take(states) {
            to_demo[k] += f64::from(*d);
        }
        for (k, c) in trace.update_cosines(&last)?.iter().enumerate().take(steps) {
            if c.is_finite() {
                cos_sum[k] += f64::from(*c);
                cos_count[k] += 1;
            }
        }
    }
    let n = picks.len() as f64;
    let directionality = (0..states)
        .map(|k| DirectionStep {
            state: k,
            distance_to_final: (to_final[k] / n) as f32,
            distance_to_demo: (to_demo[k] / n) as f32,
            cosine_to_final: (k < steps && cos_count[k] > 0)
                .then(|| (cos_sum[k] / cos_count[k] as f64) as f32),
        })
        .collect();
    // Figs. 7c and 8 on the focus observation.
    let (e, t) = picks[focus];
    let (history, demo) = window(&episodes[e], t, h.obs_steps, h.prediction);
    let newest = history.last().expect("obs_steps ≥ 1").clone();
    let condition = condition_of(policy, &history)?;
    let max_steps = policy.generator().max_steps();
    let mut few_step_paths = Vec::new();
    for &s in &options.few_steps {
        let s = max_steps.map_or(s, |m| s.min(m));
        let chunk = no_grad(|| {
            policy
                .generator()
                .sample(policy.denoiser(), &condition, s, &mut rng)
        })?;
        let absolute = to_absolute(policy, chunk.data(), &newest)?;
        few_step_paths.push(Path2 {
            steps: s,
            xy: xy_path(&absolute),
        });
    }
    let repeated = Tensor::concat(&vec![&condition; options.samples], 0)?;
    let drawn = no_grad(|| {
        policy
            .generator()
            .sample(policy.denoiser(), &repeated, steps, &mut rng)
    })?;
    let mut ends = Vec::with_capacity(3 * options.samples);
    for c in drawn.data().chunks_exact(chunk_len) {
        let absolute = to_absolute(policy, c, &newest)?;
        ends.extend_from_slice(&absolute[chunk_len - ACTION_DIM..chunk_len - ACTION_DIM + 3]);
    }
    let spread = DiversityStats::from_samples(drawn.data(), chunk_len)?;
    let diversity = Diversity {
        samples: spread.count,
        mean_pairwise_chunk_distance: spread.mean_pairwise_distance,
        mean_pairwise_end_distance_m: DiversityStats::from_samples(&ends, 3)?
            .mean_pairwise_distance,
        end_points: ends.chunks_exact(3).map(|p| [p[0], p[1]]).collect(),
    };
    Ok(RunAnalysis {
        run: run.to_path_buf(),
        name: policy.config().name.clone(),
        generator: policy.generator().name().to_string(),
        steps,
        directionality,
        few_step_paths,
        demo_path: xy_path(&demo),
        diversity,
    })
}

fn write_outputs(report: &AnalyzeReport, out: &Path) -> Result<()> {
    let json =
        serde_json::to_vec_pretty(report).map_err(|e| input("analysis.json", &e.to_string()))?;
    write_atomic(&out.join("analysis.json"), &json)?;
    write_atomic(&out.join("analysis.md"), markdown(report).as_bytes())?;
    let label = |r: &RunAnalysis| format!("{} ({}, {} steps)", r.name, r.generator, r.steps);
    let labels: Vec<String> = report.runs.iter().map(label).collect();
    // Fig. 7b: the x axis is the fraction of the sampling done, so runs with other step counts
    // share it.
    let frac = |k: usize, steps: usize| k as f64 / steps.max(1) as f64;
    let per_run = |joined: bool, points: &dyn Fn(&RunAnalysis) -> Vec<(f64, f64)>| {
        report
            .runs
            .iter()
            .zip(&labels)
            .map(|(r, l)| PointSeries {
                label: l,
                points: points(r),
                joined,
            })
            .collect::<Vec<_>>()
    };
    lines_png(
        &out.join("directionality.png"),
        "distance of each intermediate chunk to the final one",
        "fraction of the sampling steps",
        "‖A_k − A_final‖ (normalised)",
        &per_run(true, &|r| {
            r.directionality
                .iter()
                .map(|d| (frac(d.state, r.steps), f64::from(d.distance_to_final)))
                .collect()
        }),
    )?;
    lines_png(
        &out.join("cosines.png"),
        "cosine between each update and the direction to the final chunk",
        "fraction of the sampling steps (step start)",
        "cosine",
        &per_run(true, &|r| {
            r.directionality
                .iter()
                .filter_map(|d| {
                    d.cosine_to_final
                        .map(|c| (frac(d.state, r.steps), f64::from(c)))
                })
                .collect()
        }),
    )?;
    let path_labels: Vec<String> = report
        .runs
        .iter()
        .flat_map(|r| {
            r.few_step_paths
                .iter()
                .map(move |p| format!("{} {} step(s)", r.generator, p.steps))
        })
        .collect();
    let mut series: Vec<PointSeries<'_>> = Vec::new();
    let demo_label = "demonstration".to_string();
    if let Some(first) = report.runs.first() {
        series.push(PointSeries {
            label: &demo_label,
            points: xy_points(&first.demo_path),
            joined: true,
        });
    }
    let mut li = 0;
    for r in &report.runs {
        for p in &r.few_step_paths {
            series.push(PointSeries {
                label: &path_labels[li],
                points: xy_points(&p.xy),
                joined: true,
            });
            li += 1;
        }
    }
    lines_png(
        &out.join("few_step_paths.png"),
        "sampled end-effector paths (top view)",
        "x (m)",
        "y (m)",
        &series,
    )?;
    lines_png(
        &out.join("diversity.png"),
        "end points of chunks drawn for one observation",
        "x (m)",
        "y (m)",
        &per_run(false, &|r| xy_points(&r.diversity.end_points)),
    )
}

fn xy_points(xy: &[[f32; 2]]) -> Vec<(f64, f64)> {
    xy.iter()
        .map(|p| (f64::from(p[0]), f64::from(p[1])))
        .collect()
}

/// The Markdown summary: one table per analysis.
pub fn markdown(report: &AnalyzeReport) -> String {
    let mut md = format!(
        "# Denoising analysis\n\nData: `{}`, {} observation(s), seed {}; focus observation: \
         episode {}, step {}.\n\n\
         ## Directionality (Fig. 7b)\n\nPer state: mean distance to the final chunk, to the \
         demonstrated chunk (normalised action space), and the mean cosine between the update \
         leaving the state and the direction to the final chunk.\n",
        report.data.display(),
        report.observations.len(),
        report.seed,
        report.observations[report.focus].0,
        report.observations[report.focus].1
    );
    for r in &report.runs {
        md.push_str(&format!(
            "\n### {} ({}, {} steps)\n\n| state | to final | to demo | cosine |\n| --- | --- | --- | --- |\n",
            r.name, r.generator, r.steps
        ));
        for d in &r.directionality {
            md.push_str(&format!(
                "| {} | {:.3} | {:.3} | {} |\n",
                d.state,
                d.distance_to_final,
                d.distance_to_demo,
                d.cosine_to_final.map_or("—".into(), |c| format!("{c:.3}"))
            ));
        }
    }
    md.push_str(
        "\n## Few-step paths (Fig. 7c)\n\nEnd point of the sampled chunk's TCP path against the \
         demonstrated one (the focus observation), metres.\n\n| run | steps | end (x, y) | \
         demonstrated end (x, y) | distance |\n| --- | --- | --- | --- | --- |\n",
    );
    for r in &report.runs {
        let demo_end = r.demo_path.last().copied().unwrap_or_default();
        for p in &r.few_step_paths {
            let end = p.xy.last().copied().unwrap_or_default();
            md.push_str(&format!(
                "| {} | {} | ({:.3}, {:.3}) | ({:.3}, {:.3}) | {:.4} |\n",
                r.name,
                p.steps,
                end[0],
                end[1],
                demo_end[0],
                demo_end[1],
                distance(&end, &demo_end)
            ));
        }
    }
    md.push_str(
        "\n## Diversity (Fig. 8)\n\n| run | samples | mean pairwise chunk distance | mean \
         pairwise end-point distance (m) |\n| --- | --- | --- | --- |\n",
    );
    for r in &report.runs {
        md.push_str(&format!(
            "| {} ({}) | {} | {:.4} | {:.4} |\n",
            r.name,
            r.generator,
            r.diversity.samples,
            r.diversity.mean_pairwise_chunk_distance,
            r.diversity.mean_pairwise_end_distance_m
        ));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_pairwise_distance_of_a_hand_worked_set() {
        // The corners (0,0), (3,0), (0,4): distances 3, 4, 5 → mean 4 (the end-point spread).
        let corners = [0.0f32, 0.0, 3.0, 0.0, 0.0, 4.0];
        let stats = DiversityStats::from_samples(&corners, 2).unwrap();
        assert!((stats.mean_pairwise_distance - 4.0).abs() < 1e-6);
        let one = DiversityStats::from_samples(&corners[..2], 2).unwrap();
        assert_eq!(one.mean_pairwise_distance, 0.0);
    }

    #[test]
    fn windows_repeat_the_edge_steps_as_training_does() {
        let episode = poco_data::testing::synthetic_episode(3, 5);
        let action = |k: usize| episode.steps[k].action.to_vector().to_vec();
        // Newest step 0 with To = 2: the first observation twice; the chunk starts at step −1.
        let (history, demo) = window(&episode, 0, 2, 4);
        assert_eq!(history, vec![episode.steps[0].observation.clone(); 2]);
        let expected: Vec<f32> = [0, 0, 1, 2].iter().flat_map(|&k| action(k)).collect();
        assert_eq!(demo, expected);
        // Newest step 4 of 5: the chunk runs past the end, the last action repeated.
        let (history, demo) = window(&episode, 4, 2, 4);
        assert_eq!(history[1], episode.steps[4].observation);
        let expected: Vec<f32> = [3, 4, 4, 4].iter().flat_map(|&k| action(k)).collect();
        assert_eq!(demo, expected);
    }

    #[test]
    fn observation_draws_are_seeded_and_in_range() {
        let episodes = vec![
            poco_data::testing::synthetic_episode(1, 3),
            poco_data::testing::synthetic_episode(2, 7),
        ];
        let a = pick_observations(&episodes, 20, 9);
        assert_eq!(a, pick_observations(&episodes, 20, 9));
        assert_ne!(a, pick_observations(&episodes, 20, 10));
        assert!(a.iter().all(|&(e, t)| t < episodes[e].steps.len()));
    }
}
