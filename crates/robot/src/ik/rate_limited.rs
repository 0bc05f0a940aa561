//! [`RateLimitedIk`]: one QP step per control tick, within the joints' velocity limits.

use nalgebra::{DMatrix, DVector, Isometry3};

use super::qp_ik::clamp_error;
use super::step::{StepWeights, solve_step};
use super::{IkChain, check_seed, check_shared_settings, check_target, pose_error};
use crate::error::IkError;
use crate::model::LinkId;
use crate::robot::Robot;

/// Settings of [`RateLimitedIk`].
#[derive(Clone, Debug, PartialEq)]
pub struct RateLimitedIkSettings {
    /// `w_p`, weight of the squared position error (per m²). Default `1.0`.
    pub position_weight: f64,
    /// `w_r`, weight of the squared rotation error (per rad²). Default `0.01`.
    pub rotation_weight: f64,
    /// `λ₀`, constant damping. Default `1e-6`.
    pub damping: f64,
    /// `λ_e`, damping per unit of weighted error. Default `0.1`.
    pub error_damping: f64,
    /// Fraction of each joint's URDF velocity limit the tracker may use, in (0, 1]. Default `1.0`.
    pub velocity_scale: f64,
    /// Speed used for joints whose URDF gives no velocity limit (rad/s or m/s). Default `π`.
    pub default_velocity: f64,
    /// Largest position error one tick aims to remove, m (a longer error is shortened, same
    /// direction). Default `0.1`.
    pub error_clamp_position: f64,
    /// Largest rotation error one tick aims to remove, rad. Default `0.3`.
    pub error_clamp_rotation: f64,
    /// Solve the step QP by the KKT-verified fast path first, clarabel only when it does not
    /// verify (as [`QpIkSettings::active_set_shortcut`](crate::QpIkSettings::active_set_shortcut)).
    /// Default `true`.
    pub active_set_shortcut: bool,
}

impl Default for RateLimitedIkSettings {
    fn default() -> Self {
        RateLimitedIkSettings {
            position_weight: 1.0,
            rotation_weight: 0.01,
            damping: 1e-6,
            error_damping: 0.1,
            velocity_scale: 1.0,
            default_velocity: std::f64::consts::PI,
            error_clamp_position: 0.1,
            error_clamp_rotation: 0.3,
            active_set_shortcut: true,
        }
    }
}

impl RateLimitedIkSettings {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), IkError> {
        let positive = [
            ("position_weight", self.position_weight),
            ("rotation_weight", self.rotation_weight),
            ("damping", self.damping),
            ("default_velocity", self.default_velocity),
        ];
        check_shared_settings(
            &positive,
            self.error_clamp_position,
            self.error_clamp_rotation,
            self.error_damping,
        )?;
        if !(self.velocity_scale > 0.0 && self.velocity_scale <= 1.0) {
            return Err(IkError::InvalidSettings {
                field: "velocity_scale",
                value: self.velocity_scale,
                reason: "must be in (0, 1]",
            });
        }
        Ok(())
    }
}

/// The outcome of one control tick.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlStep {
    /// The configuration to command for the end of this tick (all movable joints; joints IK does
    /// not move keep their current values).
    pub q: Vec<f64>,
    /// Position error remaining after the step, m (from forward kinematics at `q`).
    pub position_error: f64,
    /// Rotation error remaining after the step, rad.
    pub rotation_error: f64,
    /// Whether a velocity or position limit was active (the unconstrained step would have
    /// broken one, so clarabel solved the bounded QP).
    pub limited: bool,
}

/// Tracks end-effector targets at control rate: each call takes one damped least-squares QP step
/// from the current configuration with `|Δq_i| ≤ velocity_scale · v_i · dt` and the position
/// limits (see the [module docs](crate::ik)). A target out of reach is approached as far as the
/// limits allow; the remaining error is reported, not raised.
///
/// ```
/// use poco_robot::{RateLimitedIk, Robot, UR5_HOME};
/// let robot = Robot::ur5();
/// let tool = robot.link_id("tool0")?;
/// let mut target = robot.link_pose(&UR5_HOME, tool)?;
/// target.translation.vector.z -= 0.05; // 5 cm down
/// let tracker = RateLimitedIk::default();
/// let mut q = UR5_HOME.to_vec();
/// for _ in 0..20 {
///     q = tracker.step(&robot, tool, &target, &q, 0.01)?.q; // 100 Hz
/// }
/// let reached = robot.link_pose(&q, tool)?;
/// assert!((reached.translation.vector - target.translation.vector).norm() < 1e-4);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, Default)]
pub struct RateLimitedIk {
    settings: RateLimitedIkSettings,
}

impl RateLimitedIk {
    /// A tracker with these settings (validated).
    pub fn new(settings: RateLimitedIkSettings) -> Result<RateLimitedIk, IkError> {
        settings.validate()?;
        Ok(RateLimitedIk { settings })
    }

    /// The settings in use.
    pub fn settings(&self) -> &RateLimitedIkSettings {
        &self.settings
    }

    /// One control tick of length `dt` seconds from configuration `q` towards `target` (the pose
    /// of `link` in the base frame).
    pub fn step(
        &self,
        robot: &Robot,
        link: LinkId,
        target: &Isometry3<f64>,
        q: &[f64],
        dt: f64,
    ) -> Result<ControlStep, IkError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(IkError::InvalidTimeStep(dt));
        }
        check_target(target)?;
        let chain = IkChain::new(robot, link)?;
        check_seed(robot, &chain, q)?;
        let s = &self.settings;
        let weights = StepWeights {
            position_weight: s.position_weight,
            rotation_weight: s.rotation_weight,
            damping: s.damping,
            error_damping: s.error_damping,
        };
        let m = chain.active.len();
        let mut jac = DMatrix::<f64>::zeros(6, m);
        let pose = chain.evaluate(robot, q, &mut jac);
        let e = pose_error(&pose, target);
        let mut lb = DVector::<f64>::zeros(m);
        let mut ub = DVector::<f64>::zeros(m);
        for (k, (&i, j)) in chain.active.iter().zip(&chain.active_joints).enumerate() {
            let limits = robot.joints[j.0].limits;
            let speed = if limits.velocity.is_finite() {
                limits.velocity
            } else {
                s.default_velocity
            };
            let reach = s.velocity_scale * speed * dt;
            lb[k] = (limits.lower - q[i]).max(-reach);
            ub[k] = (limits.upper - q[i]).min(reach);
        }
        let clamped = clamp_error(&e, s.error_clamp_position, s.error_clamp_rotation);
        let step = solve_step(&jac, &clamped, &weights, &lb, &ub, s.active_set_shortcut).map_err(
            |status| IkError::QpFailed {
                iteration: 0,
                status,
            },
        )?;
        let limited =
            (0..m).any(|k| step.unconstrained[k] < lb[k] || step.unconstrained[k] > ub[k]);
        let mut next = q.to_vec();
        for (k, (&i, j)) in chain.active.iter().zip(&chain.active_joints).enumerate() {
            let limits = robot.joints[j.0].limits;
            next[i] = (q[i] + step.dq[k]).clamp(limits.lower, limits.upper);
        }
        let reached = crate::kinematics::chain_pose(robot, &chain.chain, &next);
        let after = pose_error(&reached, target);
        Ok(ControlStep {
            q: next,
            position_error: after.fixed_rows::<3>(0).norm(),
            rotation_error: after.fixed_rows::<3>(3).norm(),
            limited,
        })
    }
}
