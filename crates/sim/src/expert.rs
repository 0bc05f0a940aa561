//! Scripted experts that solve the tasks from privileged state, for demonstrations.
//!
//! One state machine serves every task (its [`ExpertPlan`] says where to grasp and where the
//! object must go): reach above the grasp, descend, close, lift, carry the object above its goal,
//! lower it into the contact phase at the plan's speed (pushing `overshoot` past the goal), then
//! release and retract when the task asks for it. While carrying and inserting, the TCP target is
//! the goal composed with the inverse of the **in-hand pose** — measured every step from the
//! privileged state, or, for [`InHandKnowledge::Nominal`], the in-hand pose a grasp without offset
//! would give. The second variant is the baseline that shows touch matters: it must fail where
//! the offset matters.
//!
//! The expert is a **state-feedback** controller, so that a policy can imitate it from what it
//! observes: every command is one bounded step from the *measured* TCP pose toward the phase's
//! goal (not from an internal integrated target), the close ends when both pads touch and the
//! fingers have stopped (not after a fixed count of ticks), and the insertion's depth target is
//! one step below the object's *measured* height (not a clock). With an internal trajectory
//! clock the same observation could be followed by different actions, and a state oracle
//! trained on such demonstrations failed most episodes at the re-plans (docs/tasks.md).
use poco_data::{Action, Observation};

use crate::Expert;
use crate::math::{Pose, Vec3, pose_from_vector, rotation_angle, rotation_from_6d, rotation_to_6d};
use crate::tasks::ExpertPlan;

/// What the expert knows about the in-hand pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InHandKnowledge {
    /// Measured every step (privileged): the demonstrator.
    Measured,
    /// Assumed to be the nominal grasp's (ignores the random offset).
    Nominal,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Reach,
    Descend,
    Close,
    Lift,
    Carry,
    Insert,
    Release,
    Retract,
    Hold,
}

/// The scripted expert.
pub struct ScriptedExpert {
    plan: ExpertPlan,
    knowledge: InHandKnowledge,
    phase: Phase,
    ticks_in_phase: usize,
    target: Option<Pose>,
    in_hand: Option<Pose>,
    last_opening: Option<f32>,
    /// Speed of free motions, m/s.
    pub speed: f32,
}

impl ScriptedExpert {
    /// An expert for one episode's plan.
    pub fn new(plan: ExpertPlan, knowledge: InHandKnowledge) -> Self {
        Self {
            plan,
            knowledge,
            phase: Phase::Reach,
            ticks_in_phase: 0,
            target: None,
            in_hand: None,
            last_opening: None,
            speed: 0.15,
        }
    }

    /// The current phase's name (for logs and renders).
    pub fn phase_name(&self) -> &'static str {
        match self.phase {
            Phase::Reach => "reach",
            Phase::Descend => "descend",
            Phase::Close => "close",
            Phase::Lift => "lift",
            Phase::Carry => "carry",
            Phase::Insert => "insert",
            Phase::Release => "release",
            Phase::Retract => "retract",
            Phase::Hold => "hold",
        }
    }

    fn next(&mut self, phase: Phase) {
        self.phase = phase;
        self.ticks_in_phase = 0;
    }

    fn up(p: &Pose, h: f32) -> Pose {
        Pose::from_parts(p.translation + Vec3::new(0.0, 0.0, h), p.rotation)
    }

    /// One command from the measured pose `current` toward `goal`: at most `speed · 0.1 s` of
    /// translation and 0.06 rad of rotation. `true` once the TCP is within 3 mm and 0.03 rad.
    fn approach(&mut self, current: &Pose, goal: &Pose, speed: f32) -> (Pose, bool) {
        let from = *current;
        let d = goal.translation - from.translation;
        let step = speed * 0.1;
        let t = if d.length() > step {
            from.translation + d * (step / d.length())
        } else {
            goal.translation
        };
        let ang = rotation_angle((goal.rotation * from.rotation.inverse()).normalize());
        let max_a = 0.6 * 0.1;
        let r = if ang > max_a {
            from.rotation.slerp(goal.rotation, max_a / ang)
        } else {
            goal.rotation
        };
        let cmd = Pose::from_parts(t, r.normalize());
        self.target = Some(cmd);
        let err = (current.translation - goal.translation).length();
        let aerr = rotation_angle((current.rotation * goal.rotation.inverse()).normalize());
        (cmd, err < 0.003 && aerr < 0.03)
    }

    /// Height of the held object above the plan's goal, from the privileged state.
    fn object_height_above_goal(&self, obs: &Observation) -> Option<f32> {
        let p = obs.privileged.object_poses.first()?;
        Some(p.position[2] - self.plan.goal.translation.z)
    }

    fn in_hand_pose(&mut self, obs: &Observation) -> Pose {
        match self.knowledge {
            InHandKnowledge::Nominal => self.plan.nominal_in_hand,
            InHandKnowledge::Measured => {
                let v = obs.privileged.in_hand_pose;
                if obs.privileged.finger_contact.iter().all(|c| *c) && v.iter().any(|x| *x != 0.0) {
                    let p = crate::env::in_hand_from_label(&pose_from_vector(&v), &self.plan);
                    self.in_hand = Some(p);
                    p
                } else {
                    self.in_hand.unwrap_or(self.plan.nominal_in_hand)
                }
            }
        }
    }

    fn tcp_for_object(&mut self, obs: &Observation, object: &Pose) -> Pose {
        let in_hand = self.in_hand_pose(obs);
        *object * in_hand.inverse()
    }
}

impl Expert for ScriptedExpert {
    fn act(&mut self, obs: &Observation) -> Action {
        let s = &obs.state;
        let rot = rotation_from_6d(&s.ee_rotation_6d).unwrap_or_default();
        let current = Pose::from_parts(Vec3::from(s.ee_position), rot);
        self.ticks_in_phase += 1;
        let plan = self.plan.clone();
        let pre_grasp = Self::up(&plan.grasp_tcp, 0.06);
        let (cmd, grip) = match self.phase {
            Phase::Reach => {
                let (cmd, done) = self.approach(&current, &pre_grasp, self.speed);
                if done || self.ticks_in_phase > 60 {
                    self.next(Phase::Descend);
                }
                (cmd, 0.0)
            }
            Phase::Descend => {
                let (cmd, done) = self.approach(&current, &plan.grasp_tcp, 0.06);
                if done || self.ticks_in_phase > 40 {
                    self.next(Phase::Close);
                }
                (cmd, 0.0)
            }
            Phase::Close => {
                let (cmd, _) = self.approach(&current, &plan.grasp_tcp, 0.06);
                // Closed once both pads touch and the fingers have stopped (observable: the
                // contact and the opening's change over the last step), or after 15 ticks.
                let opening = s.gripper_opening;
                let still = self
                    .last_opening
                    .is_some_and(|o| (o - opening).abs() < 2e-4);
                self.last_opening = Some(opening);
                let touching = obs.privileged.finger_contact.iter().all(|c| *c);
                if (touching && still && self.ticks_in_phase >= 3) || self.ticks_in_phase >= 15 {
                    self.next(Phase::Lift);
                }
                (cmd, 1.0)
            }
            Phase::Lift => {
                let goal = Self::up(&plan.grasp_tcp, plan.lift_height);
                let (cmd, done) = self.approach(&current, &goal, 0.10);
                if done || self.ticks_in_phase > 50 {
                    self.next(Phase::Carry);
                }
                (cmd, 1.0)
            }
            Phase::Carry => {
                let pre_goal = Self::up(&plan.goal, plan.approach_height);
                let goal = self.tcp_for_object(obs, &pre_goal);
                let (cmd, done) = self.approach(&current, &goal, self.speed);
                if done || self.ticks_in_phase > 80 {
                    self.next(Phase::Insert);
                }
                (cmd, 1.0)
            }
            Phase::Insert => {
                // One step below where the object is now, down to `overshoot` past the goal: a
                // blocked object is pushed gently, a free one descends at the plan's speed.
                let height = self
                    .object_height_above_goal(obs)
                    .unwrap_or(plan.approach_height);
                let depth = (height - plan.insert_speed * 0.1).max(-plan.overshoot);
                let object_goal = Self::up(&plan.goal, depth);
                let goal = self.tcp_for_object(obs, &object_goal);
                let (cmd, _) = self.approach(&current, &goal, 0.2);
                let at_bottom = height <= plan.insert_speed * 0.1;
                if at_bottom && self.ticks_in_phase > 5 {
                    if plan.release {
                        self.next(Phase::Release);
                    } else if self.ticks_in_phase > 40 {
                        self.next(Phase::Hold);
                    }
                }
                (cmd, 1.0)
            }
            Phase::Release => {
                let cmd = self.target.unwrap_or(current);
                if self.ticks_in_phase >= 6 {
                    self.next(Phase::Retract);
                }
                (cmd, 0.0)
            }
            Phase::Retract => {
                let from = self.target.unwrap_or(current);
                let goal = Self::up(&from, 0.0);
                let goal = Pose::from_parts(
                    Vec3::new(
                        goal.translation.x,
                        goal.translation.y,
                        (plan.goal.translation.z + 0.12).max(goal.translation.z),
                    ),
                    goal.rotation,
                );
                let (cmd, done) = self.approach(&current, &goal, 0.08);
                if done {
                    self.next(Phase::Hold);
                }
                (cmd, 0.0)
            }
            Phase::Hold => {
                let cmd = self.target.unwrap_or(current);
                (cmd, if plan.release { 0.0 } else { 1.0 })
            }
        };
        Action {
            ee_position: [cmd.translation.x, cmd.translation.y, cmd.translation.z],
            ee_rotation_6d: rotation_to_6d(cmd.rotation),
            gripper: grip,
        }
    }
}
