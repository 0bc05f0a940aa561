//! How precise a plug-insert policy must be, measured on the scripted expert (measured in-hand
//! pose, seeds 0…SEEDS−1): its grasp target shifted by `d` mm along the closing axis (TCP y) or
//! the TCP z axis (success and the mean in-hand label after the lift); its carry and insertion
//! commands shifted sideways by `d` mm (success); and its commands during the close wiggled by
//! ±`a` mm every tick along either axis.
//!
//! ```sh
//! cargo run --release -p poco-sim --example grasp_tolerance -- [SEEDS]
//! ```

use poco_sim::math::{Pose, Vec3};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seeds: u64 = std::env::args().nth(1).map_or(Ok(20), |s| s.parse())?;
    let mut env = SimEnv::new("plug-insert", EnvConfig::default())?;
    println!("axis | shift (mm) | success | mean |label t| (mm) | mean |label r| (°)");
    for (axis, dir) in [("closing (TCP y)", Vec3::Y), ("height (TCP z)", Vec3::Z)] {
        for d in [-4.0f32, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0] {
            let (mut ok, mut t_sum, mut r_sum) = (0, 0.0, 0.0);
            for seed in 0..seeds {
                let mut obs = env.reset(seed)?;
                let mut plan = env.layout().ok_or("no layout")?.plan.clone();
                let shift = Pose::from_parts(dir * (d * 1e-3), Default::default());
                plan.grasp_tcp *= shift;
                let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
                let mut label = None;
                loop {
                    let action = expert.act(&obs);
                    let (o, info) = env.step(&action)?;
                    if label.is_none() && expert.phase_name() == "carry" {
                        label = Some(o.privileged.in_hand_pose);
                    }
                    obs = o;
                    if info.done {
                        ok += usize::from(info.success);
                        break;
                    }
                }
                let l = label.unwrap_or_default();
                t_sum += (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt() * 1e3;
                r_sum += (l[3] * l[3] + l[4] * l[4] + l[5] * l[5])
                    .sqrt()
                    .to_degrees();
            }
            let n = seeds as f32;
            println!(
                "{axis} | {d:+.0} | {ok}/{seeds} | {:.1} | {:.1}",
                t_sum / n,
                r_sum / n
            );
        }
    }
    println!("insertion target off the axis | shift (mm) | success");
    for d in [0.5f32, 1.0, 1.5, 2.0, 2.5, 3.0] {
        let mut ok = 0;
        for seed in 0..seeds {
            let mut obs = env.reset(seed)?;
            let plan = env.layout().ok_or("no layout")?.plan.clone();
            let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
            let angle = seed as f32 * 2.4;
            loop {
                let mut action = expert.act(&obs);
                if expert.phase_name() == "insert" || expert.phase_name() == "carry" {
                    action.ee_position[0] += d * 1e-3 * angle.cos();
                    action.ee_position[1] += d * 1e-3 * angle.sin();
                }
                let (o, info) = env.step(&action)?;
                obs = o;
                if info.done {
                    ok += usize::from(info.success);
                    break;
                }
            }
        }
        println!("lateral | {d:.1} | {ok}/{seeds}");
    }
    println!(
        "wiggle during close | amplitude (mm) | success | mean |label t| (mm) | mean |label r| (°)"
    );
    for (axis, dir) in [("closing (TCP y)", Vec3::Y), ("height (TCP z)", Vec3::Z)] {
        for a in [0.5f32, 1.0, 1.5, 2.0, 3.0] {
            let (mut ok, mut t_sum, mut r_sum) = (0, 0.0, 0.0);
            for seed in 0..seeds {
                let mut obs = env.reset(seed)?;
                let plan = env.layout().ok_or("no layout")?.plan.clone();
                let grasp = plan.grasp_tcp;
                let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
                let mut label = None;
                let mut k = 0usize;
                loop {
                    let mut action = expert.act(&obs);
                    if expert.phase_name() == "close" {
                        k += 1;
                        let sign = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
                        let w = grasp.rotation * (dir * (sign * a * 1e-3));
                        action.ee_position[0] += w.x;
                        action.ee_position[1] += w.y;
                        action.ee_position[2] += w.z;
                    }
                    let (o, info) = env.step(&action)?;
                    if label.is_none() && expert.phase_name() == "carry" {
                        label = Some(o.privileged.in_hand_pose);
                    }
                    obs = o;
                    if info.done {
                        ok += usize::from(info.success);
                        break;
                    }
                }
                let l = label.unwrap_or_default();
                t_sum += (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt() * 1e3;
                r_sum += (l[3] * l[3] + l[4] * l[4] + l[5] * l[5])
                    .sqrt()
                    .to_degrees();
            }
            let n = seeds as f32;
            println!(
                "{axis} | {a:.1} | {ok}/{seeds} | {:.1} | {:.1}",
                t_sum / n,
                r_sum / n
            );
        }
    }
    Ok(())
}
