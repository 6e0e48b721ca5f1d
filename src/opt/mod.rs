//! Optimisation: the problem of the paper (eqs. 15-20) and its solvers —
//! CMA-ES on the batched evaluator, then a quasi-Newton SQP.

pub mod bound;
pub mod cam;
pub mod cmaes;
pub mod limits;
pub mod lockstep;
pub mod multi;
pub mod qp;
pub mod run;
pub mod sqp;

use nalgebra::{DMatrix, DVector};

/// The optimiser's revision, in sweep fingerprints: bumped when the same
/// inputs and seed lead to other optima (resumed folders must not mix them).
pub const SOLVER: &str = "cma-es + sqp 3 (quasi-Newton model from the copper Gauss-Newton Hessian; population stages stop on stagnation)";

/// The saving of `energy_j` against `baseline_j` [%] (positive: less energy).
pub fn saving_pct(energy_j: f64, baseline_j: f64) -> f64 {
    100.0 * (1.0 - energy_j / baseline_j)
}

/// Cost and nonlinear constraints at one point: `c[..n_eq] = 0`, `c[n_eq..] ≤ 0`.
#[derive(Clone, Debug, PartialEq)]
pub struct Eval {
    /// Cost.
    pub f: f64,
    /// Nonlinear constraint values.
    pub c: Vec<f64>,
}

/// Why a point could not be evaluated.
#[derive(Clone, Debug, PartialEq)]
pub enum EvalError {
    /// Its simulation failed: diverged, not resolved, or bad input.
    Simulation(crate::Error),
    /// Its cost came out non-finite.
    NonFiniteCost,
}

impl std::fmt::Display for EvalError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EvalError::Simulation(e) => write!(f, "{e}"),
            EvalError::NonFiniteCost => write!(f, "non-finite energy"),
        }
    }
}

/// The evaluations of simulated points: cost `energy` and constraints
/// `constraints` of each result, or why it has none (the cam problem's and
/// the machine problem's `eval`).
pub fn evals_of<R>(
    results: Vec<crate::Result<R>>,
    energy: impl Fn(&R) -> f64,
    constraints: impl Fn(&R) -> Vec<f64>,
) -> Vec<Result<Eval, EvalError>> {
    results
        .into_iter()
        .map(|r| match r {
            Ok(r) if energy(&r).is_finite() => Ok(Eval { f: energy(&r), c: constraints(&r) }),
            Ok(_) => Err(EvalError::NonFiniteCost),
            Err(e) => Err(EvalError::Simulation(e)),
        })
        .collect()
}

/// A smooth constrained problem whose evaluations come in batches.
pub trait Problem: Sync {
    /// Number of variables.
    fn dim(&self) -> usize;
    /// Number of equality constraints (first in `Eval::c`).
    fn n_eq(&self) -> usize {
        0
    }
    /// Number of inequality constraints (after the equalities).
    fn n_ineq(&self) -> usize {
        0
    }
    /// Box bounds (may be infinite).
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![f64::NEG_INFINITY; self.dim()], vec![f64::INFINITY; self.dim()])
    }
    /// Linear inequalities `A x ≤ b`, kept exact by the SQP.
    fn linear(&self) -> (DMatrix<f64>, DVector<f64>) {
        (DMatrix::zeros(0, self.dim()), DVector::zeros(0))
    }
    /// Evaluate many points at once; an `Err` marks a point that could not be evaluated.
    fn eval(&self, xs: &[DVector<f64>]) -> Vec<Result<Eval, EvalError>>;
    /// A positive definite guess of the cost's Hessian at `x`, to start the
    /// SQP's quasi-Newton model from. Default `None`: a scaled identity.
    fn hessian_guess(&self, _x: &DVector<f64>) -> Option<DMatrix<f64>> {
        None
    }
    /// Blocks of variables whose curvature couples only within the block
    /// (a partially separable cost): the SQP's BFGS model is then updated
    /// block by block and stays block-diagonal, so its QP stays sparse.
    /// `None` (default): one dense model.
    fn hessian_blocks(&self) -> Option<Vec<std::ops::Range<usize>>> {
        None
    }
    /// Name of nonlinear constraint `i`, for reports.
    fn constraint_name(&self, i: usize) -> String {
        format!("constraint {i}")
    }
}
