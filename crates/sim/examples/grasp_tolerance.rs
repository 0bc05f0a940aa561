//! How precise a plug-insert policy must be, measured on the scripted expert (measured in-hand
//! pose, seeds 0…SEEDS−1): its grasp target shifted by `d` mm along the pads (TCP x), the
//! closing axis (TCP y) or the TCP z axis (success and the mean in-hand label after the lift); its carry and insertion
//! commands shifted sideways by `d` mm (success); and its commands during the close wiggled by
//! ±`a` mm every tick along either axis.
//!
//! ```sh
//! cargo run --release -p poco-sim --example grasp_tolerance -- [SEEDS]
//! ```

use poco_sim::math::{Pose, Vec3};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};
use poco_types::Action;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// Over seeds `0..seeds`: the measured expert with its grasp target moved by `grasp_shift` (TCP
/// frame) and every executed command passed through `perturb(seed, phase, tick in the phase,
/// grasp pose, action)`. Returns the successes and the mean |translation| (mm) and |rotation| (°)
/// of the in-hand label when the carry begins.
fn trial(
    env: &mut SimEnv,
    seeds: u64,
    grasp_shift: Vec3,
    mut perturb: impl FnMut(u64, &str, usize, &Pose, &mut Action),
) -> Res<(u64, f32, f32)> {
    let (mut ok, mut t_sum, mut r_sum) = (0, 0.0, 0.0);
    for seed in 0..seeds {
        let mut obs = env.reset(seed)?;
        let mut plan = env.layout().ok_or("no layout")?.plan.clone();
        plan.grasp_tcp *= Pose::from_parts(grasp_shift, Default::default());
        let grasp = plan.grasp_tcp;
        let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
        let (mut label, mut phase, mut tick) = (None, "", 0usize);
        loop {
            let mut action = expert.act(&obs);
            tick = if expert.phase_name() == phase {
                tick + 1
            } else {
                1
            };
            phase = expert.phase_name();
            perturb(seed, phase, tick, &grasp, &mut action);
            let (o, info) = env.step(&action)?;
            if label.is_none() && expert.phase_name() == "carry" {
                label = Some(o.privileged.in_hand_pose);
            }
            obs = o;
            if info.done {
                ok += u64::from(info.success);
                break;
            }
        }
        let l: [f32; 6] = label.unwrap_or_default();
        t_sum += (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt() * 1e3;
        r_sum += (l[3] * l[3] + l[4] * l[4] + l[5] * l[5])
            .sqrt()
            .to_degrees();
    }
    let n = seeds as f32;
    Ok((ok, t_sum / n, r_sum / n))
}

fn main() -> Res<()> {
    let seeds: u64 = std::env::args().nth(1).map_or(Ok(20), |s| s.parse())?;
    let mut env = SimEnv::new("plug-insert", EnvConfig::default())?;
    let axes = [
        ("along the pads (TCP x)", Vec3::X),
        ("closing (TCP y)", Vec3::Y),
        ("height (TCP z)", Vec3::Z),
    ];
    println!("axis | shift (mm) | success | mean |label t| (mm) | mean |label r| (°)");
    for (axis, dir) in axes {
        for d in [-4.0f32, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0] {
            let (ok, t, r) = trial(&mut env, seeds, dir * (d * 1e-3), |_, _, _, _, _| {})?;
            println!("{axis} | {d:+.0} | {ok}/{seeds} | {t:.1} | {r:.1}");
        }
    }
    println!("insertion target off the axis | shift (mm) | success");
    for d in [0.5f32, 1.0, 1.5, 2.0, 2.5, 3.0] {
        let (ok, _, _) = trial(&mut env, seeds, Vec3::ZERO, |seed, phase, _, _, action| {
            if phase == "insert" || phase == "carry" {
                let angle = seed as f32 * 2.4;
                action.ee_position[0] += d * 1e-3 * angle.cos();
                action.ee_position[1] += d * 1e-3 * angle.sin();
            }
        })?;
        println!("lateral | {d:.1} | {ok}/{seeds}");
    }
    println!(
        "wiggle during close | amplitude (mm) | success | mean |label t| (mm) | mean |label r| (°)"
    );
    for (axis, dir) in axes {
        for a in [0.5f32, 1.0, 1.5, 2.0, 3.0] {
            let (ok, t, r) = trial(
                &mut env,
                seeds,
                Vec3::ZERO,
                |_, phase, tick, grasp, action| {
                    if phase == "close" {
                        let sign = if tick.is_multiple_of(2) { 1.0 } else { -1.0 };
                        let w = grasp.rotation * (dir * (sign * a * 1e-3));
                        action.ee_position[0] += w.x;
                        action.ee_position[1] += w.y;
                        action.ee_position[2] += w.z;
                    }
                },
            )?;
            println!("{axis} | {a:.1} | {ok}/{seeds} | {t:.1} | {r:.1}");
        }
    }
    Ok(())
}
