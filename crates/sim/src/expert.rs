//! Scripted experts that solve the tasks from privileged state, for demonstrations.
//!
//! One state machine serves every task (its [`ExpertPlan`] says where to grasp and where the
//! object must go): reach above the grasp, descend, close, lift, carry the object above its goal,
//! lower it into the contact phase at the plan's speed (pushing `overshoot` past the goal), then
//! release and retract when the task asks for it. The contact phase moves along the plan's
//! insertion axis (downwards for inserting, hanging and placing; horizontally for threading). While carrying and inserting, the TCP target is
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
use poco_types::{Action, Observation};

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

    /// Whether the current phase is a free motion (reach, descend, lift, carry, retract), as
    /// opposed to closing, inserting, releasing or holding: where [`ActionNoise`] perturbs the
    /// executed commands while recording.
    pub fn in_free_motion(&self) -> bool {
        matches!(
            self.phase,
            Phase::Reach | Phase::Descend | Phase::Lift | Phase::Carry | Phase::Retract
        )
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

    /// `p` moved `d` back from the goal's side along the insertion axis (`d` above it for a
    /// vertical insertion): `p − d·axis`. For the vertical axis `−Z` this is exactly
    /// `p + (0, 0, d)`: the zero components add signed zeros.
    fn before(p: &Pose, axis: Vec3, d: f32) -> Pose {
        Pose::from_parts(p.translation - axis * d, p.rotation)
    }

    /// How far the held object still is from the plan's goal along the insertion axis (its
    /// height above the goal for a vertical insertion), from the privileged state.
    fn object_height_above_goal(&self, obs: &Observation, goal: &Pose) -> Option<f32> {
        let p = obs.privileged.object_poses.get(self.plan.object)?;
        let d = Vec3::from(p.position) - goal.translation;
        Some(d.dot(-self.plan.insert_axis))
    }

    /// The plan's goal in the world: as planned, or on the body it is relative to, where that
    /// body is now (privileged).
    fn goal_now(&self, obs: &Observation) -> Pose {
        let Some(i) = self.plan.goal_on else {
            return self.plan.goal;
        };
        match obs.privileged.object_poses.get(i) {
            Some(b) => {
                let [x, y, z, w] = b.orientation;
                let body = Pose::from_parts(
                    Vec3::from(b.position),
                    crate::math::Quat::from_xyzw(x, y, z, w).normalize(),
                );
                body * self.plan.goal
            }
            None => self.plan.goal,
        }
    }

    /// Begins the next stage of the plan, if there is one; `false` if this was the last.
    fn next_stage(&mut self) -> bool {
        let Some(next) = self.plan.then.take() else {
            return false;
        };
        self.plan = *next;
        self.in_hand = None;
        self.last_opening = None;
        self.next(Phase::Reach);
        true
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
        let goal_now = self.goal_now(obs);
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
                let pre_goal = Self::before(&goal_now, plan.insert_axis, plan.approach_height);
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
                    .object_height_above_goal(obs, &goal_now)
                    .unwrap_or(plan.approach_height);
                let depth = (height - plan.insert_speed * 0.1).max(-plan.overshoot);
                let object_goal = Self::before(&goal_now, plan.insert_axis, depth);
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
                        (goal_now.translation.z + 0.12).max(goal.translation.z),
                    ),
                    goal.rotation,
                );
                let (cmd, done) = self.approach(&current, &goal, 0.08);
                if done && !self.next_stage() {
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

/// Perturbations of the executed command while recording demonstrations (DART-style, Laskey
/// et al. 2017): the environment executes the expert's command plus a temporally correlated
/// offset of the TCP target, and the data set records the expert's *clean* command as the
/// label. Because the expert is state-feedback (it commands from the measured pose), the
/// recorded episodes then visit states a little off the expert's own path together with the
/// commands that lead back — the corrections a cloned policy needs once its own errors move it
/// off that path. Recording perturbs only the free motions
/// ([`ScriptedExpert::in_free_motion`]): an offset of σ = 1.5 mm held through the insertion jams
/// the plug (the hole's budget is ≈ 1 mm, docs/tasks.md), and only 26 of 600 such episodes
/// succeeded; the insertion then starts from the perturbed approach and shows the correction.
///
/// The offset is an Ornstein–Uhlenbeck process per axis,
/// `n_{t+1} = a·n_t + √(1 − a²)·σ·ξ_t` with `a = exp(−1/τ)` (τ in control steps, ξ standard
/// normal), so its stationary standard deviation is σ and its correlation time τ steps. It is
/// drawn from its own seeded stream: the same seed and settings give the same episode.
#[derive(Clone, Debug)]
pub struct ActionNoise {
    /// Stationary standard deviation of the offset per axis, metres.
    pub position_std: f32,
    /// Correlation time, control steps (≥ 1).
    pub correlation_steps: f32,
    state: [f32; 3],
    rng: crate::rng::SimRng,
}

impl ActionNoise {
    /// A process with stationary deviation `position_std` (m) and correlation time
    /// `correlation_steps`, seeded by `seed`; it starts at a draw from its stationary law.
    pub fn new(position_std: f32, correlation_steps: f32, seed: u64) -> Self {
        let mut rng = crate::rng::SimRng::new(seed ^ 0xDA27_0000_0000_0001);
        let state = [
            position_std * rng.normal(),
            position_std * rng.normal(),
            position_std * rng.normal(),
        ];
        Self {
            position_std,
            correlation_steps: correlation_steps.max(1.0),
            state,
            rng,
        }
    }

    /// The current offset, metres.
    pub fn offset(&self) -> [f32; 3] {
        self.state
    }

    /// `action` with the current offset added to its TCP target; then advances the process.
    pub fn perturb(&mut self, action: &Action) -> Action {
        let mut out = *action;
        for (p, n) in out.ee_position.iter_mut().zip(self.state) {
            *p += n;
        }
        let a = (-1.0 / self.correlation_steps).exp();
        let b = (1.0 - a * a).sqrt() * self.position_std;
        for n in &mut self.state {
            *n = a * *n + b * self.rng.normal();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_noise_has_the_stated_deviation_and_correlation_and_is_seeded() {
        let mut noise = ActionNoise::new(0.002, 5.0, 7);
        let clean = Action::default();
        let mut xs = Vec::new();
        for _ in 0..40_000 {
            let p = noise.perturb(&clean);
            assert_eq!(p.gripper, clean.gripper);
            assert_eq!(p.ee_rotation_6d, clean.ee_rotation_6d);
            xs.push(f64::from(p.ee_position[0]));
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        // Stationary σ = 2 mm; lag-1 autocorrelation exp(−1/5) ≈ 0.819 (hand-worked).
        assert!((var.sqrt() - 0.002).abs() < 0.0002, "std {}", var.sqrt());
        let lag1 = xs
            .windows(2)
            .map(|w| (w[0] - mean) * (w[1] - mean))
            .sum::<f64>()
            / (n - 1.0)
            / var;
        assert!((lag1 - (-0.2f64).exp()).abs() < 0.03, "lag-1 {lag1}");
        let mut a = ActionNoise::new(0.002, 5.0, 3);
        let mut b = ActionNoise::new(0.002, 5.0, 3);
        let mut c = ActionNoise::new(0.002, 5.0, 4);
        let (pa, pb, pc) = (a.perturb(&clean), b.perturb(&clean), c.perturb(&clean));
        assert_eq!(pa, pb);
        assert_ne!(pa, pc);
    }
}
