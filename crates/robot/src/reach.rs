//! A provable bound on how far a link can reach: [`ReachBound`].
//!
//! Pick a point `c_k` on the axis of each movable joint `k` of the chain (root side first) and let
//! `p` be the link's origin. A point on a revolute joint's axis is fixed in both the joint's parent
//! and child links, so the distances `‖c_{k+1} − c_k‖` and `‖p − c_n‖` never change with `q`; a
//! prismatic joint adds at most its largest travel `max(|lower|, |upper|)` to its term. By the
//! triangle inequality, for every configuration
//!
//! ```text
//! ‖p(q) − c_1‖ ≤ Σ_k ‖c_{k+1} − c_k‖ + ‖p − c_n‖ + Σ_prismatic travel = R,
//! ```
//!
//! and `c_1` is fixed in the root frame. Any choice of the points gives a valid bound; the
//! tightest one along the axes is a convex problem (a sum of Euclidean norms of affine functions of
//! the positions `t_k` along the axes), solved here by iteratively reweighted least squares. For
//! the UR5 the anchor `c_1` lands at the shoulder (where the pan and lift axes cross) and the bound
//! for `tool0` is a little under 1 m, instead of the 1.24 m a sum of joint-to-joint distances gives.

use nalgebra::{DMatrix, DVector, Point3, Vector3};

use crate::kinematics::chain_joint_frames;
use crate::model::JointKind;
use crate::robot::Robot;

/// A sphere containing every position a link's origin can take: `‖p(q) − anchor‖ ≤ radius` for
/// all `q` within the joint limits (and for revolute joints, any `q`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReachBound {
    /// Centre of the sphere, a point on the first movable joint's axis, base frame.
    pub anchor: Point3<f64>,
    /// Radius, metres.
    pub radius: f64,
}

/// Chains up to this many joints get the tightest bound along the axes; deeper links extend
/// their parent's bound ([`extend_bound`]), so loading stays linear in the number of links.
const TIGHT_CHAIN_JOINTS: usize = 64;

/// One reach bound per link (indexed by link id).
pub(crate) fn reach_bounds(robot: &Robot) -> Vec<Option<ReachBound>> {
    let zero = vec![0.0; robot.dof()];
    let mut depth = vec![0usize; robot.links.len()];
    let mut bounds: Vec<Option<ReachBound>> = Vec::with_capacity(robot.links.len());
    for l in 0..robot.links.len() {
        let parent_joint = robot.links[l].parent_joint;
        if let Some(j) = parent_joint {
            depth[l] = depth[robot.joints[j.0].parent.0] + 1;
        }
        let bound = match parent_joint {
            Some(j) if depth[l] > TIGHT_CHAIN_JOINTS => {
                let joint = &robot.joints[j.0];
                extend_bound(robot, bounds[joint.parent.0], joint, &zero)
            }
            _ => tight_bound(robot, crate::LinkId(l), &zero),
        };
        bounds.push(bound);
    }
    bounds
}

/// The bound of a link from its parent's (links are in topological order, so the parent's is
/// known). The joint's axis passes through the child's origin `p`, which sits at the constant
/// distance `‖origin‖` from the parent's origin (plus the travel of a prismatic joint), so
/// `‖p − anchor‖ ≤ R_parent + ‖origin‖ + travel`. Without a parent bound (every joint above is
/// fixed) the anchor is the joint's own, fixed origin.
fn extend_bound(
    robot: &Robot,
    parent: Option<ReachBound>,
    joint: &crate::model::Joint,
    zero: &[f64],
) -> Option<ReachBound> {
    let travel = match joint.kind {
        JointKind::Prismatic { .. } => joint.limits.lower.abs().max(joint.limits.upper.abs()),
        _ => 0.0,
    };
    if !travel.is_finite() {
        return None;
    }
    match parent {
        Some(b) => Some(ReachBound {
            anchor: b.anchor,
            radius: b.radius + joint.origin.translation.vector.norm() + travel,
        }),
        None if joint.kind.is_movable() => {
            let origin = robot.link_pose(zero, joint.child).ok()?.translation.vector;
            Some(ReachBound {
                anchor: Point3::from(origin),
                radius: travel,
            })
        }
        None => None,
    }
}

/// The tightest bound along the axes of the link's chain (the module docs).
fn tight_bound(robot: &Robot, link: crate::LinkId, zero: &[f64]) -> Option<ReachBound> {
    let chain = robot.chain(link).ok()?;
    let frames = chain_joint_frames(robot, &chain, zero);
    let mut origins = Vec::new();
    let mut axes = Vec::new();
    let mut travel = 0.0;
    for (j, frame) in chain.iter().zip(&frames.joint_frames) {
        let joint = &robot.joints[j.0];
        let Some(axis) = joint.kind.axis() else {
            continue;
        };
        if let JointKind::Prismatic { .. } = joint.kind {
            travel += joint.limits.lower.abs().max(joint.limits.upper.abs());
        }
        origins.push(frame.translation.vector);
        axes.push(frame.rotation * axis.into_inner());
    }
    if origins.is_empty() || !travel.is_finite() {
        return None;
    }
    let p = frames.end.translation.vector;
    let (t, length) = shortest_axis_chain(&origins, &axes, &p);
    Some(ReachBound {
        anchor: Point3::from(origins[0] + axes[0] * t[0]),
        radius: length + travel,
    })
}

/// Residual vectors of the chain `c_1 → c_2 → … → c_n → p` with `c_k = o_k + t_k a_k`.
fn segments(
    o: &[Vector3<f64>],
    a: &[Vector3<f64>],
    p: &Vector3<f64>,
    t: &[f64],
) -> Vec<Vector3<f64>> {
    let n = o.len();
    let c = |k: usize| o[k] + a[k] * t[k];
    let mut out: Vec<Vector3<f64>> = (0..n - 1).map(|k| c(k + 1) - c(k)).collect();
    out.push(p - c(n - 1));
    out
}

fn total_length(o: &[Vector3<f64>], a: &[Vector3<f64>], p: &Vector3<f64>, t: &[f64]) -> f64 {
    segments(o, a, p, t).iter().map(|s| s.norm()).sum()
}

/// Minimises the chain length over the positions along the axes; returns (t, length). The result
/// is the best length seen, so it is a valid bound even if the iteration stops early.
fn shortest_axis_chain(
    o: &[Vector3<f64>],
    a: &[Vector3<f64>],
    p: &Vector3<f64>,
) -> (Vec<f64>, f64) {
    let n = o.len();
    let mut t = vec![0.0; n];
    let mut best_t = t.clone();
    let mut best = total_length(o, a, p, &t);
    for _ in 0..200 {
        let segs = segments(o, a, p, &t);
        // Weighted least squares: Σ w_k ‖B_k t + d_k‖², w_k = 1 / ‖current residual‖.
        let mut normal = DMatrix::<f64>::identity(n, n) * 1e-12;
        let mut rhs = DVector::<f64>::zeros(n);
        for (k, s) in segs.iter().enumerate() {
            let w = 1.0 / s.norm().max(1e-9);
            if k + 1 < n {
                // residual = d_k + t_{k+1} a_{k+1} − t_k a_k, d_k = o_{k+1} − o_k.
                let d = o[k + 1] - o[k];
                normal[(k, k)] += w;
                normal[(k + 1, k + 1)] += w;
                let cross = -w * a[k].dot(&a[k + 1]);
                normal[(k, k + 1)] += cross;
                normal[(k + 1, k)] += cross;
                rhs[k] += w * a[k].dot(&d);
                rhs[k + 1] -= w * a[k + 1].dot(&d);
            } else {
                // residual = d_n − t_n a_n, d_n = p − o_n.
                let d = p - o[k];
                normal[(k, k)] += w;
                rhs[k] += w * a[k].dot(&d);
            }
        }
        let Some(next) = normal.cholesky().map(|c| c.solve(&rhs)) else {
            break;
        };
        if next.iter().any(|v| !v.is_finite()) {
            break;
        }
        t = next.iter().copied().collect();
        let length = total_length(o, a, p, &t);
        let improvement = best - length;
        if length < best {
            best = length;
            best_t.clone_from(&t);
        }
        if improvement.abs() < 1e-13 {
            break;
        }
    }
    (best_t, best)
}
