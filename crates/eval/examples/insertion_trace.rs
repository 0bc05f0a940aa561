//! Where an insertion goes wrong: runs a trained policy (or the expert, `RUN_DIR = expert`) on
//! one seed and prints, every `EVERY` steps, the held object's position relative to its goal
//! fixture (lateral distance from the hole axis and height, mm), its tilt from vertical, the
//! in-hand label and the commanded TCP — the quantities the success test reads.
//!
//! With `--summary N` it runs seeds `SEED … SEED+N−1` and prints one line each instead: the
//! in-hand label when the object first rises 20 mm (how good the grasp was), and the final
//! lateral offset, height and tilt — which phase failed.
//!
//! ```sh
//! cargo run --release -p poco-eval --example insertion_trace -- RUN_DIR|expert [SEED] [EVERY]
//! cargo run --release -p poco-eval --example insertion_trace -- RUN_DIR|expert SEED --summary N
//! ```
//!
//! A trailing `--te M` runs the policy with temporal ensembling of weight decay `M`
//! (`poco eval --temporal-ensemble M`).

use poco_data::{Action, Observation};
use poco_eval::Result;
use poco_eval::policy::Policy;
use poco_eval::rollout::{Agent, ExpertAgent, PolicyAgent};
use poco_sim::math::{Pose, Quat, Vec3};
use poco_sim::{Env, EnvConfig, InHandKnowledge, SimEnv, StepInfo};

fn pose_of(p: &poco_data::ObjectPose) -> Pose {
    let [x, y, z, w] = p.orientation;
    Pose::from_parts(
        Vec3::from(p.position),
        Quat::from_xyzw(x, y, z, w).normalize(),
    )
}

/// Lateral distance from the fixture's axis, height above it and tilt from vertical (m, m, °).
fn relative(obs: &Observation) -> (f32, f32, f32) {
    let poses = &obs.privileged.object_poses;
    let (object, fixture) = (pose_of(&poses[0]), pose_of(&poses[1]));
    let rel = fixture.inverse() * object;
    let up = object.rotation * Vec3::Z;
    (
        (rel.translation.x.powi(2) + rel.translation.y.powi(2)).sqrt(),
        rel.translation.z,
        up.z.clamp(-1.0, 1.0).acos().to_degrees(),
    )
}

/// Runs one episode of `agent` from `seed`, calling `each(step, first action of its chunk,
/// action, observation, info)` after every step; returns the last observation.
fn rollout(
    env: &mut SimEnv,
    agent: &mut dyn Agent,
    seed: u64,
    mut each: impl FnMut(usize, bool, &Action, &Observation, &StepInfo),
) -> Result<Observation> {
    let first = env.reset(seed)?;
    agent.begin_episode(env, seed)?;
    let mut history = vec![first];
    let mut step = 0;
    loop {
        let keep = history.len().saturating_sub(agent.obs_steps());
        let plan = agent.plan(&history[keep..])?;
        for (k, action) in plan.actions.iter().enumerate() {
            let (obs, info) = env.step(action)?;
            step += 1;
            each(step, k == 0, action, &obs, &info);
            if info.done {
                return Ok(obs);
            }
            history.push(obs);
        }
    }
}

fn summary(env: &mut SimEnv, agent: &mut dyn Agent, seed: u64) -> Result<()> {
    let mut grasp: Option<[f32; 6]> = None;
    let mut success = false;
    let last = rollout(env, agent, seed, |_, _, _, obs, info| {
        if grasp.is_none() && relative(obs).1 > 0.02 {
            grasp = Some(obs.privileged.in_hand_pose);
        }
        success |= info.success;
    })?;
    let last = relative(&last);
    let g = grasp.unwrap_or_default();
    println!(
        "{seed} | {:5.1} {:5.1} {:5.1} {:5.1} {:5.1} {:5.1} | {:6.1} {:6.1} {:5.1} | {}",
        g[0] * 1e3,
        g[1] * 1e3,
        g[2] * 1e3,
        g[3].to_degrees(),
        g[4].to_degrees(),
        g[5].to_degrees(),
        last.0 * 1e3,
        last.1 * 1e3,
        last.2,
        if success { "ok" } else { "FAIL" }
    );
    Ok(())
}

fn main() -> Result<()> {
    let mut args: Vec<String> = std::env::args().collect();
    let ensemble: Option<f32> = args.iter().position(|a| a == "--te").map(|i| {
        let m = args.get(i + 1).expect("--te M").parse().expect("M");
        args.drain(i..i + 2);
        m
    });
    let run = args
        .get(1)
        .expect("usage: insertion_trace RUN_DIR|expert [SEED] [EVERY]");
    let seed: u64 = args.get(2).map_or(100_000, |s| s.parse().expect("seed"));
    let every: usize = args
        .get(3)
        .filter(|s| *s != "--summary")
        .map_or(2, |s| s.parse().expect("every"));
    let (mut env, mut agent): (SimEnv, Box<dyn Agent>) = if run == "expert" {
        (
            SimEnv::new("plug-insert", EnvConfig::default())?,
            Box::new(ExpertAgent::new(InHandKnowledge::Measured)),
        )
    } else {
        let policy = Policy::load(run)?;
        let task = policy.config().task.clone();
        (
            SimEnv::new(&task, policy.env_config())?,
            match ensemble {
                Some(m) => Box::new(PolicyAgent::new(policy, None).with_temporal_ensemble(m)?),
                None => Box::new(PolicyAgent::new(policy, None)),
            },
        )
    };
    if args.get(3).map(String::as_str) == Some("--summary") {
        let n: u64 = args.get(4).map_or(20, |s| s.parse().expect("count"));
        println!("seed | grasp label t (mm) r (°) | final lateral height tilt | ok");
        for seed in seed..seed + n {
            summary(&mut env, agent.as_mut(), seed)?;
        }
        return Ok(());
    }
    println!(
        "step | lateral  height (mm) tilt(°) | in-hand t (mm)  r (°)        | cmd tcp (mm)          grip | cmd yaw tilt (°) | contact"
    );
    rollout(
        &mut env,
        agent.as_mut(),
        seed,
        |step, first, action, obs, info| {
            if step % every != 0 && !info.done {
                return;
            }
            let (lateral, height, tilt) = relative(obs);
            let l = obs.privileged.in_hand_pose;
            let a = action.ee_position;
            let r = poco_sim::math::rotation_from_6d(&action.ee_rotation_6d).unwrap_or_default();
            let (x, z) = (r * Vec3::X, r * Vec3::Z);
            let cmd_yaw = x.y.atan2(x.x).to_degrees();
            let cmd_tilt = (-z.z).clamp(-1.0, 1.0).acos().to_degrees();
            println!(
                "{step:4}{} | {:6.2} {:7.2} {:6.2} | {:5.1} {:5.1} {:5.1} {:5.1} {:5.1} {:5.1} | {:6.1} {:6.1} {:6.1} {:4.2} | {:6.1} {:5.1} | {:?}{}",
                if first { "*" } else { " " },
                lateral * 1e3,
                height * 1e3,
                tilt,
                l[0] * 1e3,
                l[1] * 1e3,
                l[2] * 1e3,
                l[3].to_degrees(),
                l[4].to_degrees(),
                l[5].to_degrees(),
                a[0] * 1e3,
                a[1] * 1e3,
                a[2] * 1e3,
                action.gripper,
                cmd_yaw,
                cmd_tilt,
                obs.privileged.finger_contact,
                if info.success { "  SUCCESS" } else { "" }
            );
        },
    )?;
    Ok(())
}
