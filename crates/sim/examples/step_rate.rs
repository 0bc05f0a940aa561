//! Control steps per second on one core with all sensors on, at the paper's resolution
//! (84×84 tactile and RGB, 128×128 depth, Np = 512) and a smaller CPU configuration.
//!
//! ```sh
//! RAYON_NUM_THREADS=1 cargo run --release -p poco-sim --example step_rate
//! ```

use std::time::Instant;

use poco_sim::camera::CameraConfig;
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};

fn rate(name: &str, config: EnvConfig, task: &str) -> Result<(), Box<dyn std::error::Error>> {
    let mut env = SimEnv::new(task, config)?;
    let mut steps = 0usize;
    let start = Instant::now();
    for seed in 0..3 {
        let mut obs = env.reset(seed)?;
        let plan = env.layout().ok_or("no layout")?.plan.clone();
        let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
        loop {
            let (o, info) = env.step(&expert.act(&obs))?;
            obs = o;
            steps += 1;
            if info.done {
                break;
            }
        }
    }
    let s = start.elapsed().as_secs_f64();
    println!(
        "{task:12} {name:34} {steps:4} steps in {s:6.2} s = {:6.1} control steps/s",
        steps as f64 / s
    );
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for task in poco_sim::TASK_NAMES {
        rate(
            "paper (84 px tactile+RGB, 128 depth)",
            EnvConfig::default(),
            task,
        )?;
        let small = EnvConfig {
            tactile: poco_sim::tactile::TactileConfig::default().with_resolution(32),
            rgb_front: Some(CameraConfig::front(64, 64)),
            rgb_wrist: Some(CameraConfig::wrist(64, 64)),
            depth_camera: CameraConfig::front(112, 112),
            ..EnvConfig::default()
        };
        rate("small (32 tactile, 64 RGB, 112 depth)", small, task)?;
        let no_rgb = EnvConfig {
            rgb_front: None,
            rgb_wrist: None,
            ..EnvConfig::default()
        };
        rate("paper, no RGB (PoCoDP3 inputs)", no_rgb, task)?;
    }
    Ok(())
}
