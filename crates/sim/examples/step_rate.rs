//! Control steps per second on one core with all sensors on: the default (CPU) configuration
//! (32 × 32 tactile, 64 × 64 depth → 512 points, no RGB), the paper's resolution (84 × 84 tactile
//! and front + wrist RGB, 128 × 128 depth → 512 points) and the paper's PoCoDP3 inputs (no RGB).
//! Three expert episodes per task and configuration, including resets. Besides wall-clock
//! time it reports the process's CPU time (user + system, from `/proc/self/stat` on Linux),
//! which is what "per core" means on a machine shared with other work; rapier and the sensors
//! run on the calling thread, so CPU time equals one core's busy time.
//!
//! ```sh
//! RAYON_NUM_THREADS=1 cargo run --release -p poco-sim --example step_rate
//! ```

use std::time::Instant;

use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};

fn rate(name: &str, config: EnvConfig, task: &str) -> Result<(), Box<dyn std::error::Error>> {
    let mut env = SimEnv::new(task, config)?;
    let mut steps = 0usize;
    let start = Instant::now();
    let cpu_start = cpu_seconds();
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
    let cpu = match (cpu_start, cpu_seconds()) {
        (Some(a), Some(b)) if b > a => format!(
            "{:7.2} s CPU = {:6.1} steps per CPU-second",
            b - a,
            steps as f64 / (b - a)
        ),
        _ => "CPU time unavailable".to_string(),
    };
    println!(
        "{task:12} {name:40} {steps:4} steps: {s:6.2} s wall = {:6.1} steps/s; {cpu}",
        steps as f64 / s
    );
    Ok(())
}

/// User + system CPU time of this process, seconds (Linux `/proc/self/stat`, fields 14 and 15
/// in clock ticks of 1/100 s, the kernel's USER_HZ on every mainstream Linux).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: split after it.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for task in poco_sim::TASK_NAMES {
        rate(
            "default (32 tactile, 64 depth, no RGB)",
            EnvConfig::default(),
            task,
        )?;
        rate(
            "paper (84 tactile + RGB, 128 depth)",
            EnvConfig::paper(),
            task,
        )?;
        let no_rgb = EnvConfig {
            rgb_front: None,
            rgb_wrist: None,
            ..EnvConfig::paper()
        };
        rate("paper, no RGB (PoCoDP3 inputs)", no_rgb, task)?;
    }
    Ok(())
}
