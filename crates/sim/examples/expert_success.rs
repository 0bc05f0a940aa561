//! Success rate of the scripted experts over many seeds, with and without knowledge of the
//! in-hand pose.
//!
//! ```sh
//! cargo run --release -p poco-sim --example expert_success -- --task plug-insert --seeds 100
//! ```

use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let mut task = "plug-insert".to_string();
    let mut seeds = 100u64;
    let mut first = 0u64;
    let mut knowledge = vec![InHandKnowledge::Measured, InHandKnowledge::Nominal];
    let mut verbose = false;
    let mut i = 1;
    while i < args.len() {
        match args[i].as_str() {
            "--task" => {
                task = args.get(i + 1).cloned().ok_or("--task needs a value")?;
                i += 1;
            }
            "--seeds" => {
                seeds = args.get(i + 1).ok_or("--seeds needs a value")?.parse()?;
                i += 1;
            }
            "--first-seed" => {
                first = args
                    .get(i + 1)
                    .ok_or("--first-seed needs a value")?
                    .parse()?;
                i += 1;
            }
            "--measured-only" => knowledge = vec![InHandKnowledge::Measured],
            "--nominal-only" => knowledge = vec![InHandKnowledge::Nominal],
            "--verbose" => verbose = true,
            other => return Err(format!("unknown argument `{other}`").into()),
        }
        i += 1;
    }
    let config = EnvConfig::default();
    let mut env = SimEnv::new(&task, config)?;
    for k in knowledge {
        let mut ok = 0;
        let mut steps_total = 0;
        for seed in first..first + seeds {
            let mut obs = env.reset(seed)?;
            let plan = env.layout().ok_or("no layout")?.plan.clone();
            let offset = env.layout().ok_or("no layout")?.offset;
            let mut expert = ScriptedExpert::new(plan, k);
            let success;
            let steps;
            loop {
                let action = expert.act(&obs);
                let (o, info) = env.step(&action)?;
                obs = o;
                if info.done {
                    success = info.success;
                    steps = info.step;
                    break;
                }
            }
            if success {
                ok += 1;
            }
            steps_total += steps;
            if verbose {
                let layout = env.layout().ok_or("no layout")?;
                let scene = env.scene().ok_or("no scene")?;
                let obj = scene
                    .world
                    .bodies
                    .get(layout.target)
                    .map(|b| *b.position())
                    .ok_or("no object")?;
                let rel = layout.plan.goal.inverse() * obj;
                println!(
                    "   object vs goal: {:?} mm, tilt {:.1}°",
                    rel.translation * 1000.0,
                    poco_sim::math::rotation_angle(rel.rotation).to_degrees()
                );
                println!(
                    "{task} {k:?} seed {seed}: {} in {steps} steps (offset along {:.1} mm, depth {:.1} mm, tilt {:.1}°), phase {}",
                    if success { "success" } else { "FAIL" },
                    offset.along * 1e3,
                    offset.depth * 1e3,
                    offset.tilt.to_degrees(),
                    expert.phase_name()
                );
            }
        }
        println!(
            "{task}: expert with {k:?} in-hand pose: {ok}/{seeds} = {:.1} % (mean {:.1} steps)",
            100.0 * ok as f64 / seeds as f64,
            steps_total as f64 / seeds as f64
        );
    }
    Ok(())
}
