//! Pose-estimation data collection as in paper Sec. IV-A: randomised grasps with varying offsets
//! and forces, followed by random shaking, re-grasping every 10 s of simulated time; labels come
//! from the privileged state (the object's pose in the TCP frame as the 6-D vector of eq. 3).
//!
//! The MCAP writing and the `collect-pose` command are a later issue; this module yields the
//! sequences.

use poco_types::Action;

use crate::env::SimEnv;
use crate::error::Result;
use crate::math::{Pose, Quat, Vec3, rotation_to_6d};
use crate::rng::SimRng;
use crate::{Env, Expert, InHandKnowledge, ScriptedExpert};

/// One labelled sample: the type poco-data stores (the object pose in the TCP frame is zero
/// without a grasp).
pub use poco_types::PoseSample;

/// Settings of the collection.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseCollection {
    /// Seconds between re-grasps (paper: 10).
    pub regrasp_period_s: f32,
    /// Grip-force scale range per grasp (multiplies the configured grip force).
    pub force_scale: (f32, f32),
    /// Shaking amplitude: translation (m) and rotation (rad) of the random TCP targets.
    pub shake: (f32, f32),
}

impl Default for PoseCollection {
    fn default() -> Self {
        Self {
            regrasp_period_s: 10.0,
            force_scale: (0.6, 1.4),
            shake: (0.015, 0.15),
        }
    }
}

/// Collects one sequence per grasp: the scripted expert grasps the task's object at the
/// episode's random offset with a random grip force, lifts it, then shakes it with random TCP
/// targets until the re-grasp period ends. `grasps` sequences, seeds `seed, seed + 1, …`.
pub fn collect_pose_sequences(
    env: &mut SimEnv,
    seed: u64,
    grasps: usize,
    settings: &PoseCollection,
) -> Result<Vec<Vec<PoseSample>>> {
    let mut out = Vec::with_capacity(grasps);
    let hz = env.config().control_hz;
    for g in 0..grasps {
        let episode_seed = seed + g as u64;
        let mut rng = SimRng::new(episode_seed ^ 0x5EED_905E);
        let mut obs = env.reset(episode_seed)?;
        env.set_grip_force_scale(rng.range(settings.force_scale.0, settings.force_scale.1));
        let plan = env
            .layout()
            .map(|l| l.plan.clone())
            .ok_or_else(|| crate::SimError::NotRunning("no layout after reset".into()))?;
        let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
        let steps = (settings.regrasp_period_s * hz).round() as usize;
        let mut seq = Vec::with_capacity(steps);
        let mut shaking: Option<Pose> = None;
        for _ in 0..steps {
            let action = match shaking {
                None => {
                    let a = expert.act(&obs);
                    if expert.phase_name() == "carry" {
                        shaking = crate::math::rotation_from_6d(&obs.state.ee_rotation_6d)
                            .map(|r| Pose::from_parts(Vec3::from(obs.state.ee_position), r));
                    }
                    a
                }
                Some(centre) => {
                    let (dt, dr) = settings.shake;
                    let t = centre.translation
                        + Vec3::new(rng.symmetric(dt), rng.symmetric(dt), rng.symmetric(dt));
                    let r = Quat::from_rotation_z(rng.symmetric(dr))
                        * Quat::from_rotation_x(rng.symmetric(dr))
                        * centre.rotation;
                    Action {
                        ee_position: [t.x, t.y, t.z],
                        ee_rotation_6d: rotation_to_6d(r.normalize()),
                        gripper: 1.0,
                    }
                }
            };
            let (o, _) = env.step(&action)?;
            obs = o;
            seq.push(PoseSample {
                time_s: obs.time_s,
                tactile: obs.tactile.clone(),
                in_hand_pose: obs.privileged.in_hand_pose,
                finger_contact: obs.privileged.finger_contact,
            });
        }
        out.push(seq);
    }
    Ok(out)
}
