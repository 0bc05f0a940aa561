//! How many of the policy's points land on the grasped object and on the goal fixture, per
//! phase of the scripted expert's episode, with the table cropped out (default) or kept.
//!
//! ```sh
//! cargo run --release -p poco-sim --example cloud_census -- --task plug-insert --seeds 10 \
//!     [--points 256] [--depth 128] [--keep-table]
//! ```
//!
//! Prints a Markdown table (mean points per phase over the seeds) and writes the same numbers as
//! JSON to stdout's last line.

use std::collections::BTreeMap;

use poco_sim::camera::{CameraConfig, points_on_bodies};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let mut task = "plug-insert".to_string();
    let mut seeds = 10u64;
    let mut points = 256usize;
    let mut depth = poco_sim::env::DEFAULT_DEPTH_SIZE;
    let mut keep_table = false;
    let mut i = 1;
    let value = |i: usize| -> Result<String, Box<dyn std::error::Error>> {
        Ok(args
            .get(i + 1)
            .cloned()
            .ok_or_else(|| format!("{} needs a value", args[i]))?)
    };
    while i < args.len() {
        match args[i].as_str() {
            "--task" => task = value(i)?,
            "--seeds" => seeds = value(i)?.parse()?,
            "--points" => points = value(i)?.parse()?,
            "--depth" => depth = value(i)?.parse()?,
            "--keep-table" => {
                keep_table = true;
                i += 1;
                continue;
            }
            other => return Err(format!("unknown argument `{other}`").into()),
        }
        i += 2;
    }
    let config = EnvConfig {
        num_points: points,
        depth_camera: CameraConfig::front(depth, depth),
        crop_floor: keep_table.then_some(-0.005),
        ..EnvConfig::default()
    };
    let mut env = SimEnv::new(&task, config)?;
    // phase -> (sum target, sum fixture, observations)
    let mut per_phase: BTreeMap<String, (usize, usize, usize)> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    let mut names = (String::new(), String::new());
    for seed in 0..seeds {
        let mut obs = env.reset(seed)?;
        let layout = env.layout().ok_or("no layout")?.clone();
        let name_of = |body| {
            layout
                .bodies
                .iter()
                .find(|b| b.body == body)
                .map_or_else(|| "?".to_string(), |b| b.name.clone())
        };
        names = (name_of(layout.target), name_of(layout.fixture));
        let mut expert = ScriptedExpert::new(layout.plan.clone(), InHandKnowledge::Measured);
        let mut phase = "start".to_string();
        loop {
            let scene = env.scene().ok_or("no scene")?;
            let counts = points_on_bodies(
                scene,
                &obs.point_cloud.points,
                &[layout.target, layout.fixture],
                0.002,
            );
            if !order.contains(&phase) {
                order.push(phase.clone());
            }
            let e = per_phase.entry(phase.clone()).or_default();
            e.0 += counts[0];
            e.1 += counts[1];
            e.2 += 1;
            let action = expert.act(&obs);
            phase = expert.phase_name().to_string();
            let (o, info) = env.step(&action)?;
            obs = o;
            if info.done {
                break;
            }
        }
    }
    println!(
        "{task}: {points} points from a {depth}×{depth} depth image, table {}, {seeds} seeds",
        if keep_table { "kept" } else { "cropped" }
    );
    println!("| phase | points on {} | points on {} |", names.0, names.1);
    println!("| --- | --- | --- |");
    let mut json = Vec::new();
    for phase in &order {
        let (a, b, n) = per_phase[phase];
        let (a, b) = (a as f64 / n as f64, b as f64 / n as f64);
        println!("| {phase} | {a:.1} | {b:.1} |");
        json.push(format!(
            "{{\"phase\":\"{phase}\",\"target\":{a:.2},\"fixture\":{b:.2},\"observations\":{n}}}"
        ));
    }
    println!(
        "{{\"task\":\"{task}\",\"points\":{points},\"depth\":{depth},\"table_kept\":{keep_table},\"phases\":[{}]}}",
        json.join(",")
    );
    Ok(())
}
