//! [`QpIk`]: iterate the step QP from a seed until the pose error is within tolerance.

use nalgebra::{DMatrix, DVector, Isometry3, Vector6};

use super::step::{StepMethod, StepWeights, solve_step, weighted_error};
use super::{IkChain, IkSolution, check_seed, check_shared_settings, check_target, pose_error};
use crate::IkSolver;
use crate::error::IkError;
use crate::model::LinkId;
use crate::robot::Robot;

/// Settings of [`QpIk`]. Build with [`QpIkSettings::builder`] (validated) or start from
/// [`QpIkSettings::default`].
#[derive(Clone, Debug, PartialEq)]
pub struct QpIkSettings {
    /// Converged when the position error is at most this, m. Default `1e-4`.
    pub position_tolerance: f64,
    /// ... and the rotation error at most this, rad. Default `1e-3`.
    pub rotation_tolerance: f64,
    /// Iterations per attempt. Default `40`.
    pub max_iterations: usize,
    /// Further attempts after the one from the seed has stalled or run out of iterations. Attempt
    /// `k` starts from a deterministic point of a Halton sequence within ±π of the seed (clipped
    /// to the limits), so results depend only on the inputs. Default `16`; 0 uses the seed only.
    pub restarts: usize,
    /// An attempt is abandoned when the weighted error has not fallen by 1 % over this many
    /// iterations. Default `6`.
    pub stall_iterations: usize,
    /// `w_p`, weight of the squared position error (per m²). Default `1.0`.
    pub position_weight: f64,
    /// `w_r`, weight of the squared rotation error (per rad²). Default `0.01`, i.e. 1 rad weighs
    /// like 0.1 m.
    pub rotation_weight: f64,
    /// `λ₀`, constant damping. Default `1e-6`.
    pub damping: f64,
    /// `λ_e`, damping per unit of weighted error `½ eᵀWe` (Sugihara's error-dependent
    /// Levenberg–Marquardt term). Default `0.1`.
    pub error_damping: f64,
    /// Largest change of any IK joint per iteration (rad for revolute, m for prismatic joints).
    /// Default `1.0`.
    pub max_step: f64,
    /// Largest position error one iteration aims to remove, m: a longer position error is
    /// shortened to this length (same direction) before the step QP, so far targets are
    /// approached along a straighter path. Default `0.1`.
    pub error_clamp_position: f64,
    /// Largest rotation error one iteration aims to remove, rad (as above). Default `0.3`.
    pub error_clamp_rotation: f64,
    /// Solve each step QP exactly by the KKT-verified fast path first (the unconstrained minimiser,
    /// else a few primal–dual active-set iterations; see the [module docs](crate::ik)), calling
    /// clarabel only when that does not verify. `false` sends every step to clarabel. Default
    /// `true`.
    pub active_set_shortcut: bool,
}

impl Default for QpIkSettings {
    fn default() -> Self {
        QpIkSettings {
            position_tolerance: 1e-4,
            rotation_tolerance: 1e-3,
            max_iterations: 40,
            restarts: 16,
            stall_iterations: 6,
            position_weight: 1.0,
            rotation_weight: 0.01,
            damping: 1e-6,
            error_damping: 0.1,
            max_step: 1.0,
            error_clamp_position: 0.1,
            error_clamp_rotation: 0.3,
            active_set_shortcut: true,
        }
    }
}

impl QpIkSettings {
    /// A builder starting from the defaults.
    pub fn builder() -> QpIkSettingsBuilder {
        QpIkSettingsBuilder {
            settings: QpIkSettings::default(),
        }
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), IkError> {
        let positive = [
            ("position_tolerance", self.position_tolerance),
            ("rotation_tolerance", self.rotation_tolerance),
            ("position_weight", self.position_weight),
            ("rotation_weight", self.rotation_weight),
            ("max_step", self.max_step),
            ("damping", self.damping),
        ];
        check_shared_settings(
            &positive,
            self.error_clamp_position,
            self.error_clamp_rotation,
            self.error_damping,
        )?;
        for (field, value) in [
            ("max_iterations", self.max_iterations),
            ("stall_iterations", self.stall_iterations),
        ] {
            if value == 0 {
                return Err(IkError::InvalidSettings {
                    field,
                    value: 0.0,
                    reason: "must be at least 1",
                });
            }
        }
        Ok(())
    }

    pub(crate) fn weights(&self) -> StepWeights {
        StepWeights {
            position_weight: self.position_weight,
            rotation_weight: self.rotation_weight,
            damping: self.damping,
            error_damping: self.error_damping,
        }
    }
}

/// Builder for [`QpIkSettings`]; [`QpIkSettingsBuilder::build`] validates.
#[derive(Clone, Debug)]
pub struct QpIkSettingsBuilder {
    settings: QpIkSettings,
}

macro_rules! setter {
    ($(#[$doc:meta] $name:ident: $ty:ty),* $(,)?) => {
        $(
            #[$doc]
            pub fn $name(mut self, value: $ty) -> Self {
                self.settings.$name = value;
                self
            }
        )*
    };
}

impl QpIkSettingsBuilder {
    setter! {
        /// Sets [`QpIkSettings::position_tolerance`].
        position_tolerance: f64,
        /// Sets [`QpIkSettings::rotation_tolerance`].
        rotation_tolerance: f64,
        /// Sets [`QpIkSettings::max_iterations`].
        max_iterations: usize,
        /// Sets [`QpIkSettings::restarts`].
        restarts: usize,
        /// Sets [`QpIkSettings::stall_iterations`].
        stall_iterations: usize,
        /// Sets [`QpIkSettings::position_weight`].
        position_weight: f64,
        /// Sets [`QpIkSettings::rotation_weight`].
        rotation_weight: f64,
        /// Sets [`QpIkSettings::damping`].
        damping: f64,
        /// Sets [`QpIkSettings::error_damping`].
        error_damping: f64,
        /// Sets [`QpIkSettings::max_step`].
        max_step: f64,
        /// Sets [`QpIkSettings::error_clamp_position`].
        error_clamp_position: f64,
        /// Sets [`QpIkSettings::error_clamp_rotation`].
        error_clamp_rotation: f64,
        /// Sets [`QpIkSettings::active_set_shortcut`].
        active_set_shortcut: bool,
    }

    /// The settings, if every field is in range.
    pub fn build(self) -> Result<QpIkSettings, IkError> {
        self.settings.validate()?;
        Ok(self.settings)
    }
}

/// Counters from one solve (for benchmarks and diagnostics).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolveStats {
    /// Iterations over all attempts.
    pub iterations: usize,
    /// Attempts started (1 + restarts used).
    pub attempts: usize,
    /// Iterations whose step had an active bound and was solved by the active-set method.
    pub active_set_solves: usize,
    /// Iterations whose step was solved by clarabel.
    pub qp_solves: usize,
}

/// Inverse kinematics by iterated damped least-squares QPs (clarabel). See the
/// [module docs](crate::ik) for the problem solved at each iteration.
///
/// ```
/// use poco_robot::{IkSolver, QpIk, Robot};
/// let robot = Robot::ur5();
/// let tool = robot.link_id("tool0")?;
/// let goal = robot.link_pose(&[0.3, -1.2, 1.4, -1.8, -1.5, 0.2], tool)?;
/// let ik = QpIk::default();
/// let solution = ik.solve(&robot, tool, &goal, &poco_robot::UR5_HOME)?;
/// assert!(solution.position_error <= 1e-4 && solution.rotation_error <= 1e-3);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, Default)]
pub struct QpIk {
    settings: QpIkSettings,
}

/// The end state of one attempt.
struct Attempt {
    q: Vec<f64>,
    position_error: f64,
    rotation_error: f64,
    weighted: f64,
    unconstrained: Option<DVector<f64>>,
}

impl QpIk {
    /// A solver with these settings (validated).
    pub fn new(settings: QpIkSettings) -> Result<QpIk, IkError> {
        settings.validate()?;
        Ok(QpIk { settings })
    }

    /// The settings in use.
    pub fn settings(&self) -> &QpIkSettings {
        &self.settings
    }

    /// Like [`IkSolver::solve`], also returning the solve's counters (also on failure).
    pub fn solve_with_stats(
        &self,
        robot: &Robot,
        link: LinkId,
        target: &Isometry3<f64>,
        seed: &[f64],
    ) -> (Result<IkSolution, IkError>, SolveStats) {
        let mut stats = SolveStats::default();
        let result = self.solve_inner(robot, link, target, seed, &mut stats);
        (result, stats)
    }

    fn solve_inner(
        &self,
        robot: &Robot,
        link: LinkId,
        target: &Isometry3<f64>,
        seed: &[f64],
        stats: &mut SolveStats,
    ) -> Result<IkSolution, IkError> {
        check_target(target)?;
        let chain = IkChain::new(robot, link)?;
        check_seed(robot, &chain, seed)?;
        if let Some(bound) = robot.reach_bound(link)? {
            let distance = (target.translation.vector - bound.anchor.coords).norm();
            if distance > bound.radius + self.settings.position_tolerance {
                return Err(IkError::Unreachable {
                    link: robot.link(link)?.name.clone(),
                    distance,
                    reach: bound.radius,
                });
            }
        }

        let mut best: Option<Attempt> = None;
        for attempt in 0..=self.settings.restarts {
            let start = restart_seed(robot, &chain, seed, attempt);
            stats.attempts += 1;
            match self.attempt(robot, &chain, target, start, stats)? {
                Ok(solution) => return Ok(solution),
                Err(end) => {
                    if best.as_ref().is_none_or(|b| end.weighted < b.weighted) {
                        best = Some(end);
                    }
                }
            }
        }
        let Some(best) = best else {
            return Err(IkError::NotConverged {
                iterations: stats.iterations,
                position_error: f64::INFINITY,
                rotation_error: f64::INFINITY,
                q: seed.to_vec(),
            });
        };
        let blocked = blocked_joints(robot, &chain, &best);
        if !blocked.is_empty() {
            return Err(IkError::JointLimits {
                joints: blocked,
                position_error: best.position_error,
                rotation_error: best.rotation_error,
                q: best.q,
            });
        }
        Err(IkError::NotConverged {
            iterations: stats.iterations,
            position_error: best.position_error,
            rotation_error: best.rotation_error,
            q: best.q,
        })
    }

    /// Iterates from `q`; `Ok(Ok)` on convergence, `Ok(Err)` with the end state otherwise.
    fn attempt(
        &self,
        robot: &Robot,
        chain: &IkChain,
        target: &Isometry3<f64>,
        mut q: Vec<f64>,
        stats: &mut SolveStats,
    ) -> Result<Result<IkSolution, Attempt>, IkError> {
        let s = &self.settings;
        let weights = s.weights();
        let m = chain.active.len();
        let mut jac = DMatrix::<f64>::zeros(6, m);
        let mut lb = DVector::<f64>::zeros(m);
        let mut ub = DVector::<f64>::zeros(m);
        let mut best_weighted = f64::INFINITY;
        let mut since_progress = 0;
        let mut last_unconstrained = None;
        // `max_iterations` steps, each after a convergence check, and a last check after them.
        for iteration in 0..=s.max_iterations {
            let pose = chain.evaluate(robot, &q, &mut jac);
            let e = pose_error(&pose, target);
            let (position_error, rotation_error) =
                (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
            if position_error <= s.position_tolerance && rotation_error <= s.rotation_tolerance {
                return Ok(Ok(IkSolution {
                    q,
                    position_error,
                    rotation_error,
                    iterations: stats.iterations,
                }));
            }
            let weighted = weighted_error(&weights, &e);
            if iteration == s.max_iterations {
                return Ok(Err(Attempt {
                    q,
                    position_error,
                    rotation_error,
                    weighted,
                    unconstrained: last_unconstrained,
                }));
            }
            if weighted < 0.99 * best_weighted {
                best_weighted = weighted;
                since_progress = 0;
            } else {
                since_progress += 1;
                if since_progress >= s.stall_iterations {
                    return Ok(Err(Attempt {
                        q,
                        position_error,
                        rotation_error,
                        weighted,
                        unconstrained: last_unconstrained,
                    }));
                }
            }
            for (k, (&i, j)) in chain.active.iter().zip(&chain.active_joints).enumerate() {
                let limits = robot.joints[j.0].limits;
                lb[k] = (limits.lower - q[i]).max(-s.max_step);
                ub[k] = (limits.upper - q[i]).min(s.max_step);
            }
            stats.iterations += 1;
            let clamped = clamp_error(&e, s.error_clamp_position, s.error_clamp_rotation);
            let step = solve_step(&jac, &clamped, &weights, &lb, &ub, s.active_set_shortcut)
                .map_err(|status| IkError::QpFailed {
                    iteration: stats.iterations,
                    status,
                })?;
            match step.method {
                StepMethod::Qp => stats.qp_solves += 1,
                StepMethod::ActiveSet => stats.active_set_solves += 1,
                StepMethod::Unconstrained => {}
            }
            for (k, (&i, j)) in chain.active.iter().zip(&chain.active_joints).enumerate() {
                let limits = robot.joints[j.0].limits;
                q[i] = (q[i] + step.dq[k]).clamp(limits.lower, limits.upper);
            }
            last_unconstrained = Some(step.unconstrained);
        }
        unreachable!("the loop returns at its last iteration")
    }
}

impl IkSolver for QpIk {
    fn solve(
        &self,
        robot: &Robot,
        link: LinkId,
        target: &Isometry3<f64>,
        seed: &[f64],
    ) -> Result<IkSolution, IkError> {
        self.solve_with_stats(robot, link, target, seed).0
    }
}

/// Shortens the position and rotation parts of `e` to at most the given lengths.
pub(crate) fn clamp_error(e: &Vector6<f64>, max_position: f64, max_rotation: f64) -> Vector6<f64> {
    let mut out = *e;
    let p = e.fixed_rows::<3>(0).norm();
    if p > max_position {
        out.fixed_rows_mut::<3>(0).scale_mut(max_position / p);
    }
    let r = e.fixed_rows::<3>(3).norm();
    if r > max_rotation {
        out.fixed_rows_mut::<3>(3).scale_mut(max_rotation / r);
    }
    out
}

/// The `k`-th element (k ≥ 1) of the van der Corput sequence in base `base`, in [0, 1).
fn radical_inverse(mut k: usize, base: usize) -> f64 {
    let mut inverse = 0.0;
    let mut scale = 1.0 / base as f64;
    while k > 0 {
        inverse += (k % base) as f64 * scale;
        k /= base;
        scale /= base as f64;
    }
    inverse
}

/// The start of attempt `attempt`: the seed itself, then Halton points within ±π of the seed.
fn restart_seed(robot: &Robot, chain: &IkChain, seed: &[f64], attempt: usize) -> Vec<f64> {
    const PRIMES: [usize; 12] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];
    let mut q = seed.to_vec();
    if attempt == 0 {
        return q;
    }
    for (k, (&i, j)) in chain.active.iter().zip(&chain.active_joints).enumerate() {
        let limits = robot.joints[j.0].limits;
        let span = if robot.joints[j.0].kind.is_rotational() {
            std::f64::consts::PI
        } else {
            0.5 * (limits.upper - limits.lower).min(1.0)
        };
        let lo = (seed[i] - span).max(limits.lower);
        let hi = (seed[i] + span).min(limits.upper);
        let u = radical_inverse(attempt, PRIMES[k % PRIMES.len()]);
        q[i] = lo + u * (hi - lo);
    }
    q
}

/// Joints resting on a limit that the last unconstrained step wanted to pass.
fn blocked_joints(robot: &Robot, chain: &IkChain, end: &Attempt) -> Vec<String> {
    let Some(direction) = &end.unconstrained else {
        return Vec::new();
    };
    let mut blocked = Vec::new();
    for (k, (&i, j)) in chain.active.iter().zip(&chain.active_joints).enumerate() {
        let joint = &robot.joints[j.0];
        let (lower, upper) = (joint.limits.lower, joint.limits.upper);
        let at_lower = end.q[i] <= lower + 1e-7 && direction[k] < -1e-9;
        let at_upper = end.q[i] >= upper - 1e-7 && direction[k] > 1e-9;
        if at_lower || at_upper {
            blocked.push(joint.name.clone());
        }
    }
    blocked
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn radical_inverse_gives_the_van_der_corput_sequence() {
        let base2: Vec<f64> = (1..=4).map(|k| radical_inverse(k, 2)).collect();
        assert_eq!(base2, [0.5, 0.25, 0.75, 0.125]);
        assert!((radical_inverse(1, 3) - 1.0 / 3.0).abs() < 1e-15);
        assert!((radical_inverse(4, 3) - (1.0 / 3.0 + 1.0 / 9.0)).abs() < 1e-15);
    }

    #[test]
    fn error_clamping_shortens_each_part_to_its_limit_keeping_direction() {
        let e = Vector6::new(3.0, 4.0, 0.0, 0.0, 0.0, 0.2);
        let c = clamp_error(&e, 0.5, 0.3);
        assert!((c.fixed_rows::<3>(0) - Vector3::new(0.3, 0.4, 0.0)).norm() < 1e-15);
        assert_eq!(c[5], 0.2, "short parts are kept");
    }
}
