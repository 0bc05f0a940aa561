//! Inverse kinematics: pose error, the per-iteration QP, the full solver [`QpIk`] and the
//! control-rate tracker [`RateLimitedIk`].
//!
//! Every iteration (and every control tick) solves the damped least-squares problem of
//! docs/methods.md §3 as a small box-constrained QP in the joint step `Δq` of the IK joints
//! ([`Robot::ik_joints`]):
//!
//! ```text
//! min_Δq  ‖J Δq − e‖²_W + λ ‖Δq‖²     s.t.  lower − q ≤ Δq ≤ upper − q,   |Δq_i| ≤ s_i
//! ```
//!
//! with `J` the geometric Jacobian of the target link (6 × m, linear rows first), `e` the pose
//! error ([`pose_error`]) with its position and rotation parts each shortened to at most a clamp
//! length (error clamping, so far targets are approached along a straighter path), `W = diag(w_p, w_p, w_p, w_r, w_r, w_r)`, `λ = λ₀ + λ_e · ½ eᵀWe`
//! (Levenberg–Marquardt damping that grows with the error, after Sugihara 2011), and `s_i` the
//! per-iteration step bound (full IK) or `velocity limit × dt` (control). In clarabel's standard
//! form this is `P = JᵀWJ + λI`, `q = −JᵀWe`, `A = [I; −I]`, `b = [ub; −lb]` with `2m`
//! non-negative-cone rows.
//!
//! The QP is strictly convex (`λ > 0`), so any point satisfying its KKT conditions is its unique
//! solution. Each step therefore first tries two exact, verified shortcuts: the unconstrained
//! minimiser `P⁻¹JᵀWe` (one Cholesky solve), taken when it satisfies the bounds; otherwise up to
//! ten primal–dual active-set iterations (Hintermüller, Ito and Kunisch 2002), taken when they
//! reach a point whose free coordinates lie within their bounds with zero gradient and whose
//! bounded coordinates have gradients of the right sign. Only when neither verifies is the QP
//! handed to clarabel (`verbose(false)`, status checked: anything but `Solved`/`AlmostSolved` is
//! [`IkError::QpFailed`]). clarabel is an interior-point method and
//! stops a hair inside active bounds; coordinates within 1e-7 of a bound are put on it.
//! [`QpIkSettings::active_set_shortcut`] = `false` sends every step to clarabel (the benchmark
//! reports both).

mod qp_ik;
mod rate_limited;
mod step;

pub use qp_ik::{QpIk, QpIkSettings, QpIkSettingsBuilder, SolveStats};
pub use rate_limited::{ControlStep, RateLimitedIk, RateLimitedIkSettings};

use nalgebra::{DMatrix, Isometry3, Vector6};

use crate::error::IkError;
use crate::kinematics::{chain_joint_frames, jacobian_column};
use crate::model::{JointId, LinkId};
use crate::robot::Robot;

/// A converged inverse-kinematics solution.
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// The full configuration (all movable joints, in [`Robot::movable_joints`] order); joints
    /// IK does not move keep their seed values.
    pub q: Vec<f64>,
    /// Distance between the achieved and the target position, m.
    pub position_error: f64,
    /// Angle of the rotation between the achieved and the target orientation, rad.
    pub rotation_error: f64,
    /// Iterations used (summed over restarts).
    pub iterations: usize,
}

/// The 6-D pose error of `current` towards `target`, both in the base frame: position error
/// `p_target − p_current` (m) in the first three entries, rotation error as the rotation vector
/// (axis × angle, rad, base frame) of `R_target · R_currentᵀ` in the last three.
pub fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// The kinematic chain IK works on: the joints from the root to the target link, and which
/// configuration entries (the IK joints) it may change.
pub(crate) struct IkChain {
    pub(crate) chain: Vec<JointId>,
    /// Configuration indices of the IK joints, root side first (Jacobian column order).
    pub(crate) active: Vec<usize>,
    /// The IK joints' ids, same order as `active`.
    pub(crate) active_joints: Vec<JointId>,
}

impl IkChain {
    pub(crate) fn new(robot: &Robot, link: LinkId) -> Result<IkChain, IkError> {
        let chain = robot.chain(link)?;
        let active_joints = robot.ik_joints(link)?;
        if active_joints.is_empty() {
            return Err(IkError::NoMovableJoints(robot.link(link)?.name.clone()));
        }
        let active = active_joints
            .iter()
            .filter_map(|j| robot.joints[j.0].dof_index)
            .collect();
        Ok(IkChain {
            chain,
            active,
            active_joints,
        })
    }

    /// The link's pose and its Jacobian restricted to the IK joints (6 × m, written into `jac`).
    pub(crate) fn evaluate(
        &self,
        robot: &Robot,
        q: &[f64],
        jac: &mut DMatrix<f64>,
    ) -> Isometry3<f64> {
        let frames = chain_joint_frames(robot, &self.chain, q);
        let p = frames.end.translation.vector;
        let mut col = 0;
        for (j, frame) in self.chain.iter().zip(&frames.joint_frames) {
            if col < self.active_joints.len() && self.active_joints[col] == *j {
                let (linear, angular) = jacobian_column(&robot.joints[j.0].kind, frame, &p);
                jac.fixed_view_mut::<3, 1>(0, col).copy_from(&linear);
                jac.fixed_view_mut::<3, 1>(3, col).copy_from(&angular);
                col += 1;
            }
        }
        frames.end
    }
}

/// The range checks both solvers' settings share, in this order: every `positive` value
/// positive and finite, the two error clamps (position, rotation) positive (infinity turns
/// clamping off), the error damping non-negative and finite.
pub(crate) fn check_shared_settings(
    positive: &[(&'static str, f64)],
    error_clamp_position: f64,
    error_clamp_rotation: f64,
    error_damping: f64,
) -> Result<(), IkError> {
    for &(field, value) in positive {
        if !(value.is_finite() && value > 0.0) {
            return Err(IkError::InvalidSettings {
                field,
                value,
                reason: "must be positive and finite",
            });
        }
    }
    for (field, value) in [
        ("error_clamp_position", error_clamp_position),
        ("error_clamp_rotation", error_clamp_rotation),
    ] {
        if value.is_nan() || value <= 0.0 {
            return Err(IkError::InvalidSettings {
                field,
                value,
                reason: "must be positive (infinity turns clamping off)",
            });
        }
    }
    if !(error_damping.is_finite() && error_damping >= 0.0) {
        return Err(IkError::InvalidSettings {
            field: "error_damping",
            value: error_damping,
            reason: "must be non-negative and finite",
        });
    }
    Ok(())
}

/// Checks that a pose contains only finite numbers.
pub(crate) fn check_target(target: &Isometry3<f64>) -> Result<(), IkError> {
    let finite = target.translation.vector.iter().all(|v| v.is_finite())
        && target.rotation.coords.iter().all(|v| v.is_finite());
    if finite {
        Ok(())
    } else {
        Err(IkError::NonFiniteTarget)
    }
}

/// Checks a seed (length, finiteness, limits of the IK joints).
pub(crate) fn check_seed(robot: &Robot, chain: &IkChain, seed: &[f64]) -> Result<(), IkError> {
    robot.check_configuration(seed)?;
    for (&i, j) in chain.active.iter().zip(&chain.active_joints) {
        let joint = &robot.joints[j.0];
        if !joint.limits.contains(seed[i]) {
            return Err(IkError::SeedOutsideLimits {
                joint: joint.name.clone(),
                value: seed[i],
                lower: joint.limits.lower,
                upper: joint.limits.upper,
            });
        }
    }
    Ok(())
}
