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
    let inside = (0..m).all(|i| unconstrained[i] >= lb[i] && unconstrained[i] <= ub[i]);
    if shortcut && inside {
        return Ok(Step {
            dq: unconstrained.clone(),
            method: StepMethod::Unconstrained,
            unconstrained,
        });
    }
    let dq = solve_box_qp(&hessian, &gradient, lb, ub)?;
    Ok(Step {
        dq,
        method: StepMethod::Qp,
        unconstrained,
    })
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
