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
            .map(|(i, v)| v.clamp(lb[i], ub[i])),
    );
    if x.iter().any(|v| !v.is_finite()) {
        return Err("solution is not finite".to_string());
    }
    Ok(x)
}
