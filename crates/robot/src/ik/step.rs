//! One damped least-squares step as a box-constrained QP (see the [module docs](super)).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector, Vector6};

/// Weights and damping of the step problem.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StepWeights {
    pub(crate) position_weight: f64,
    pub(crate) rotation_weight: f64,
    pub(crate) damping: f64,
    pub(crate) error_damping: f64,
}

/// How a step was solved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum StepMethod {
    /// The unconstrained minimiser satisfied the bounds.
    Unconstrained,
    /// Primal–dual active-set iterations found a point satisfying the KKT conditions.
    ActiveSet,
    /// clarabel solved the bounded QP.
    Qp,
}

/// The step, how it was found, and the unconstrained direction (used to tell whether a joint
/// limit blocks progress).
pub(crate) struct Step {
    pub(crate) dq: DVector<f64>,
    pub(crate) method: StepMethod,
    pub(crate) unconstrained: DVector<f64>,
}

/// `½ eᵀWe`, the weighted squared error.
pub(crate) fn weighted_error(w: &StepWeights, e: &Vector6<f64>) -> f64 {
    let p = e.fixed_rows::<3>(0).norm_squared();
    let r = e.fixed_rows::<3>(3).norm_squared();
    0.5 * (w.position_weight * p + w.rotation_weight * r)
}

/// Solves `min ‖J Δq − e‖²_W + λ‖Δq‖²` subject to `lb ≤ Δq ≤ ub`.
///
/// Returns clarabel's status as text when it does not solve the QP.
pub(crate) fn solve_step(
    jac: &DMatrix<f64>,
    e: &Vector6<f64>,
    w: &StepWeights,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
    shortcut: bool,
) -> Result<Step, String> {
    let m = jac.ncols();
    let lambda = w.damping + w.error_damping * weighted_error(w, e);
    // Row weights applied to J and e.
    let mut wj = jac.clone();
    let mut we = DVector::<f64>::from_column_slice(e.as_slice());
    for r in 0..6 {
        let wr = if r < 3 {
            w.position_weight
        } else {
            w.rotation_weight
        };
        wj.row_mut(r).scale_mut(wr);
        we[r] *= wr;
    }
    // P = JᵀWJ + λI, gradient g = JᵀWe.
    let mut hessian = jac.transpose() * &wj;
    for i in 0..m {
        hessian[(i, i)] += lambda;
    }
    let gradient = jac.transpose() * we;
    let unconstrained = match hessian.clone().cholesky() {
        Some(ch) => ch.solve(&gradient),
        None => return Err("the step Hessian is not positive definite".to_string()),
    };
    if shortcut {
        let inside = (0..m).all(|i| unconstrained[i] >= lb[i] && unconstrained[i] <= ub[i]);
        if inside {
            return Ok(Step {
                dq: unconstrained.clone(),
                method: StepMethod::Unconstrained,
                unconstrained,
            });
        }
        if let Some(dq) = active_set_box_qp(&hessian, &gradient, lb, ub, &unconstrained) {
            return Ok(Step {
                dq,
                method: StepMethod::ActiveSet,
                unconstrained,
            });
        }
    }
    let dq = solve_box_qp(&hessian, &gradient, lb, ub)?;
    Ok(Step {
        dq,
        method: StepMethod::Qp,
        unconstrained,
    })
}

/// Where a coordinate sits in the primal–dual active-set method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Bound {
    Free,
    Lower,
    Upper,
}

/// `min ½ xᵀPx − gᵀx` subject to `lb ≤ x ≤ ub` by primal–dual active-set iterations (Hintermüller,
/// Ito and Kunisch 2002), started from the bounds the unconstrained minimiser breaks. Each
/// iteration fixes the active coordinates at their bounds and solves for the free ones; it stops
/// when the sets no longer change, at which point the KKT conditions hold — free coordinates within
/// their bounds with zero gradient, coordinates at a lower (upper) bound with non-negative
/// (non-positive) gradient — so, the problem being strictly convex, the point is *the* minimiser.
/// Returns `None` (the caller then asks clarabel) if that does not happen within 10 iterations.
fn active_set_box_qp(
    hessian: &DMatrix<f64>,
    gradient: &DVector<f64>,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
    unconstrained: &DVector<f64>,
) -> Option<DVector<f64>> {
    let m = hessian.ncols();
    let mut sets: Vec<Bound> = (0..m)
        .map(|i| {
            if unconstrained[i] < lb[i] {
                Bound::Lower
            } else if unconstrained[i] > ub[i] {
                Bound::Upper
            } else {
                Bound::Free
            }
        })
        .collect();
    let scale = gradient.amax().max(1e-300);
    for _ in 0..10 {
        let mut x = DVector::<f64>::zeros(m);
        let free: Vec<usize> = (0..m).filter(|&i| sets[i] == Bound::Free).collect();
        for i in 0..m {
            match sets[i] {
                Bound::Lower => x[i] = lb[i],
                Bound::Upper => x[i] = ub[i],
                Bound::Free => {}
            }
        }
        if !free.is_empty() {
            let k = free.len();
            let reduced = DMatrix::from_fn(k, k, |r, c| hessian[(free[r], free[c])]);
            let rhs = DVector::from_fn(k, |r, _| {
                let i = free[r];
                gradient[i]
                    - (0..m)
                        .filter(|&j| sets[j] != Bound::Free)
                        .map(|j| hessian[(i, j)] * x[j])
                        .sum::<f64>()
            });
            let solution = reduced.cholesky()?.solve(&rhs);
            for (r, &i) in free.iter().enumerate() {
                x[i] = solution[r];
            }
        }
        // Gradient of the objective, Px − g.
        let residual = hessian * &x - gradient;
        let tolerance = 1e-12 * scale;
        let mut changed = false;
        for i in 0..m {
            let next = match sets[i] {
                Bound::Free if x[i] < lb[i] => Bound::Lower,
                Bound::Free if x[i] > ub[i] => Bound::Upper,
                Bound::Lower if residual[i] < -tolerance => Bound::Free,
                Bound::Upper if residual[i] > tolerance => Bound::Free,
                current => current,
            };
            changed |= next != sets[i];
            sets[i] = next;
        }
        if !changed {
            return x.iter().all(|v| v.is_finite()).then_some(x);
        }
    }
    None
}

/// Within `SNAP` of a bound (at most 1 % of the box width), an interior-point solution is taken
/// to be on it: the solver stops a hair inside active bounds. This moves the step by less than
/// 1e-7 joint units and makes "at the limit" exact.
const SNAP: f64 = 1e-7;

fn snap_to_bounds(v: f64, lb: f64, ub: f64) -> f64 {
    let snap = SNAP.min(0.01 * (ub - lb));
    if v <= lb + snap {
        lb
    } else if v >= ub - snap {
        ub
    } else {
        v
    }
}

/// `min ½ xᵀPx − gᵀx` subject to `lb ≤ x ≤ ub`, with clarabel.
fn solve_box_qp(
    hessian: &DMatrix<f64>,
    gradient: &DVector<f64>,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
) -> Result<DVector<f64>, String> {
    let m = hessian.ncols();
    // Upper triangle of P in compressed-sparse-column form.
    let mut colptr = Vec::with_capacity(m + 1);
    let mut rowval = Vec::with_capacity(m * (m + 1) / 2);
    let mut nzval = Vec::with_capacity(m * (m + 1) / 2);
    colptr.push(0);
    for c in 0..m {
        for r in 0..=c {
            rowval.push(r);
            nzval.push(hessian[(r, c)]);
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(m, m, colptr, rowval, nzval);
    let q: Vec<f64> = gradient.iter().map(|g| -g).collect();
    // A = [I; −I], b = [ub; −lb]: x ≤ ub and −x ≤ −lb.
    let a = CscMatrix::new(
        2 * m,
        m,
        (0..=m).map(|c| 2 * c).collect(),
        (0..m).flat_map(|c| [c, m + c]).collect(),
        (0..m).flat_map(|_| [1.0, -1.0]).collect(),
    );
    let b: Vec<f64> = ub.iter().copied().chain(lb.iter().map(|v| -v)).collect();
    let cones = [SupportedConeT::NonnegativeConeT(2 * m)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(100)
        .build()
        .map_err(|e| format!("settings rejected: {e}"))?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|e| format!("setup failed: {e}"))?;
    solver.solve();
    let status = solver.solution.status;
    match status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        other => return Err(format!("{other:?}")),
    }
    let x = DVector::from_iterator(
        m,
        solver
            .solution
            .x
            .iter()
            .enumerate()
            .map(|(i, v)| snap_to_bounds(*v, lb[i], ub[i])),
    );
    if x.iter().any(|v| !v.is_finite()) {
        return Err("solution is not finite".to_string());
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic, well-conditioned SPD matrix and vectors for QP checks.
    fn problem(seed: u64, m: usize) -> (DMatrix<f64>, DVector<f64>) {
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let a = DMatrix::from_fn(m + 2, m, |_, _| next());
        let h = a.transpose() * &a + DMatrix::identity(m, m) * 0.1;
        let g = DVector::from_fn(m, |_, _| 3.0 * next());
        (h, g)
    }

    /// The exact minimiser of `½xᵀHx − gᵀx` on the box by enumerating every active set (each
    /// coordinate free, at its lower or at its upper bound): an independent reference solver.
    fn enumerate_active_sets(
        h: &DMatrix<f64>,
        g: &DVector<f64>,
        lb: &DVector<f64>,
        ub: &DVector<f64>,
    ) -> DVector<f64> {
        let m = h.ncols();
        let objective = |x: &DVector<f64>| 0.5 * x.dot(&(h * x)) - g.dot(x);
        let mut best: Option<(f64, DVector<f64>)> = None;
        for code in 0..3usize.pow(m as u32) {
            let mut x = DVector::zeros(m);
            let mut free = Vec::new();
            let mut c = code;
            for i in 0..m {
                match c % 3 {
                    0 => free.push(i),
                    1 => x[i] = lb[i],
                    _ => x[i] = ub[i],
                }
                c /= 3;
            }
            if !free.is_empty() {
                let hff = DMatrix::from_fn(free.len(), free.len(), |r, k| h[(free[r], free[k])]);
                let rhs = DVector::from_fn(free.len(), |r, _| {
                    let i = free[r];
                    g[i] - (0..m)
                        .filter(|k| !free.contains(k))
                        .map(|k| h[(i, k)] * x[k])
                        .sum::<f64>()
                });
                let xf = hff.cholesky().unwrap().solve(&rhs);
                for (r, &i) in free.iter().enumerate() {
                    x[i] = xf[r];
                }
            }
            if (0..m).all(|i| x[i] >= lb[i] - 1e-15 && x[i] <= ub[i] + 1e-15) {
                let f = objective(&x);
                if best.as_ref().is_none_or(|(bf, _)| f < *bf) {
                    best = Some((f, x));
                }
            }
        }
        best.unwrap().1
    }

    #[test]
    fn clarabel_box_qp_matches_exact_active_set_enumeration() {
        for seed in 0..20 {
            let m = 6;
            let (h, g) = problem(seed, m);
            let lb = DVector::from_element(m, -0.3);
            let ub = DVector::from_element(m, 0.2);
            let x = solve_box_qp(&h, &g, &lb, &ub).unwrap();
            let exact = enumerate_active_sets(&h, &g, &lb, &ub);
            let objective = |x: &DVector<f64>| 0.5 * x.dot(&(&h * x)) - g.dot(x);
            let gap = objective(&x) - objective(&exact);
            // clarabel's duality-gap tolerance is 1e-8 (absolute and relative).
            assert!(gap.abs() <= 1e-8, "seed {seed}: objective gap {gap:e}");
            assert!(
                (&x - &exact).amax() < 1e-5,
                "seed {seed}: {x:?} vs {exact:?}"
            );
            assert!(
                exact
                    .iter()
                    .zip(lb.iter().zip(ub.iter()))
                    .any(|(v, (l, u))| v == l || v == u)
            );
        }
    }

    #[test]
    fn active_set_solution_matches_exact_enumeration_and_clarabel() {
        let mut verified = 0;
        for seed in 0..200 {
            let m = 1 + (seed as usize % 6);
            let (h, g) = problem(seed + 1000, m);
            let width = 0.05 + 0.1 * (seed % 5) as f64;
            let lb = DVector::from_fn(m, |i, _| -width * (1.0 + 0.3 * i as f64));
            let ub = DVector::from_fn(m, |i, _| width * (0.5 + 0.2 * i as f64));
            let unconstrained = h.clone().cholesky().unwrap().solve(&g);
            let exact = enumerate_active_sets(&h, &g, &lb, &ub);
            if let Some(x) = active_set_box_qp(&h, &g, &lb, &ub, &unconstrained) {
                assert!(
                    (&x - &exact).amax() < 1e-12,
                    "seed {seed}: {x:?} vs {exact:?}"
                );
                // clarabel agrees to its duality-gap tolerance (1e-8) in the objective.
                let qp = solve_box_qp(&h, &g, &lb, &ub).unwrap();
                let objective = |v: &DVector<f64>| 0.5 * v.dot(&(&h * v)) - g.dot(v);
                let gap = objective(&qp) - objective(&x);
                assert!(
                    (-1e-12..=1e-8).contains(&gap),
                    "seed {seed}: clarabel objective gap {gap:e}"
                );
                verified += 1;
            }
        }
        // The method verifies nearly always on these problems; a miss falls back to clarabel.
        assert!(verified >= 190, "verified only {verified} of 200");
    }

    #[test]
    fn clarabel_matches_the_unconstrained_minimiser_when_no_bound_is_active() {
        let m = 5;
        let (h, g) = problem(3, m);
        let exact = h.clone().cholesky().unwrap().solve(&g);
        let wide = DVector::from_element(m, 1e3);
        let x = solve_box_qp(&h, &g, &(-&wide), &wide).unwrap();
        assert!((x - exact).amax() < 1e-6);
    }

    #[test]
    fn snapping_never_crosses_the_middle_of_a_tiny_box() {
        assert_eq!(snap_to_bounds(2e-8, -3e-8, 3e-8), 2e-8);
        assert_eq!(snap_to_bounds(0.19999999, -0.3, 0.2), 0.2);
        assert_eq!(snap_to_bounds(0.1, -0.3, 0.2), 0.1);
    }
}
