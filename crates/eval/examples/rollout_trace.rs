//! A trained policy next to the scripted expert on the same seed: the TCP position and gripper
//! command, step by step, and the policy's first action chunk against the expert's first
//! actions. A diagnostic for "why does it fail": where the two trajectories part.
//!
//! ```sh
//! cargo run --release -p poco-eval --example rollout_trace -- RUN_DIR [SEED] [STEPS]
//! ```

use poco_eval::Result;
use poco_eval::policy::Policy;
use poco_eval::rollout::{Agent, ExpertAgent, PolicyAgent};
use poco_sim::{Env, InHandKnowledge, SimEnv};

fn trace(
    env: &mut SimEnv,
    agent: &mut dyn Agent,
    seed: u64,
    steps: usize,
) -> Result<Vec<[f32; 5]>> {
    let mut rows = Vec::new();
    let first = env.reset(seed)?;
    agent.begin_episode(env, seed)?;
    let mut history = vec![first];
    'run: while rows.len() < steps {
        let keep = history.len().saturating_sub(agent.obs_steps());
        let plan = agent.plan(&history[keep..])?;
        for action in &plan.actions {
            let (obs, info) = env.step(action)?;
            let p = obs.state.ee_position;
            rows.push([p[0], p[1], p[2], action.gripper, obs.state.gripper_opening]);
            history.push(obs);
            if info.done || rows.len() >= steps {
                break 'run;
            }
        }
    }
    Ok(rows)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let run = args
        .get(1)
        .expect("usage: rollout_trace RUN_DIR [SEED] [STEPS]");
    let seed: u64 = args.get(2).map_or(0, |s| s.parse().expect("seed"));
    let steps: usize = args.get(3).map_or(120, |s| s.parse().expect("steps"));
    let policy = Policy::load(run)?;
    let task = policy.config().task.clone();
    let mut env = SimEnv::new(&task, policy.env_config())?;
    let mut expert = ExpertAgent::new(InHandKnowledge::Measured);
    let mut agent = PolicyAgent::new(policy, None);
    let e = trace(&mut env, &mut expert, seed, steps)?;
    let p = trace(&mut env, &mut agent, seed, steps)?;
    println!(
        "step | expert tcp (mm) grip cmd/open | policy tcp (mm) grip cmd/open | distance (mm)"
    );
    for k in (0..e.len().max(p.len())).step_by(5) {
        let fmt = |r: Option<&[f32; 5]>| {
            r.map_or("-".to_string(), |r| {
                format!(
                    "{:6.1} {:6.1} {:6.1}  {:.2}/{:.3}",
                    r[0] * 1e3,
                    r[1] * 1e3,
                    r[2] * 1e3,
                    r[3],
                    r[4]
                )
            })
        };
        let d = match (e.get(k), p.get(k)) {
            (Some(a), Some(b)) => format!(
                "{:.1}",
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                    * 1e3
            ),
            _ => "-".into(),
        };
        println!("{k:4} | {} | {} | {d}", fmt(e.get(k)), fmt(p.get(k)));
    }
    Ok(())
}
