//! The SQP's settings (every default written here once, beside its reason),
//! its typed termination and its result.

/// Settings of the SQP refinement. The defaults are those of the cam problem
/// on the f32 batch evaluator; every default is written here once.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SqpSettings {
    /// Iterations per seed. Default 40: the reference case converges in 12-25.
    pub max_iter: usize,
    /// More iterations for a seed still violating the constraints after
    /// `max_iter`. Default 0. Chained sweep points use it: started from a
    /// neighbour's optimum where a limit is just becoming active (900 rpm,
    /// 82.2°), 25 iterations ended over the torque limit, 25 more reached
    /// 121.6 J, feasible, within 0.2 % of a full-budget run (121.8 J).
    pub infeasible_iter: usize,
    /// Central-difference step per variable. Default 1e-4 (a stroke, on the cam
    /// problem): the f32 energy's noise (2.7e-5 J measured on the reference
    /// case) over the step is 0.27 J/stroke, against gradients up to ~100
    /// J/stroke (`tests/optimize.rs` measures both). Smooth f64 problems want ~1e-6.
    pub fd_step: f64,
    /// Initial trust radius (∞-norm) of the step. Default 0.05 (a stroke): a
    /// plain SLSQP from the 3-4-5 law diverges on its first step.
    pub trust0: f64,
    /// Stop when the step is below `xtol (1 + |x|∞)` and the constraints hold to
    /// `ctol`. Default 1e-6, below the f32 noise seen through `fd_step`.
    pub xtol: f64,
    /// Constraint tolerance of the stopping tests. Default 1e-6 (relative: the
    /// cam constraints are scaled to their limits).
    pub ctol: f64,
    /// Also stop (KKT) when the QP model predicts a decrease below
    /// `ftol (1 + |f|)` with the constraints satisfied: first-order
    /// stationarity to that tolerance. Default 1e-7 (≈ 5 µJ on 46 J); 0 turns it off.
    pub ftol: f64,
    /// Start the quasi-Newton model from the problem's Hessian guess
    /// (`Problem::hessian_guess`; the cam problem's: the Gauss-Newton Hessian
    /// of the ideal-tracking copper energy) instead of a scaled identity.
    /// Default true. Measured when it was introduced (2-core EPYC, `--backend
    /// cpu`): the paper's Table 2 SQP 1 456 → 498 evaluations (cubic) at the
    /// same energy (the main job's SQP takes 654 today, from other seeds); a
    /// chained 500 rpm map row 34 501 → 14 526 evaluations, every point at
    /// its old energy or up to 0.013 % below. From the identity the model
    /// needs about n iterations to learn the curvature: the seeds crawled
    /// (0.5 % above their optimum for 25 iterations) whatever their start.
    pub hessian_guess: bool,
}

impl SqpSettings {
    /// Every setting within its rule, or the first that is not, named by field.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |field: &str, v: f64, rule: &str| Err(crate::Error::input(format!("SqpSettings.{field} = {v}: {rule}")));
        for (field, v, pos) in [
            ("fd_step", self.fd_step, true),
            ("trust0", self.trust0, true),
            ("xtol", self.xtol, false),
            ("ctol", self.ctol, false),
            ("ftol", self.ftol, false),
        ] {
            if !v.is_finite() || v < 0.0 || (pos && v == 0.0) {
                return bad(field, v, if pos { "must be a finite number > 0" } else { "must be a finite number >= 0" });
            }
        }
        Ok(())
    }
}

impl Default for SqpSettings {
    fn default() -> Self {
        SqpSettings {
            max_iter: 40,
            infeasible_iter: 0,
            fd_step: 1e-4,
            trust0: 0.05,
            xtol: 1e-6,
            ctol: 1e-6,
            ftol: 1e-7,
            hessian_guess: true,
        }
    }
}

/// Why a seed's SQP stopped.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SqpStatus {
    /// The step fell below `xtol` with the constraints satisfied.
    SmallStep,
    /// KKT: the predicted decrease fell below `ftol` with the constraints satisfied.
    Stationary,
    /// No trial step decreased the merit function until the trust region
    /// collapsed; `feasible` says whether the point meets the constraints.
    TrustRegionCollapsed {
        /// The constraints hold to `max(ctol, 1e-6)` at the point reached.
        feasible: bool,
    },
    /// `max_iter` iterations without a stopping test met.
    IterationLimit,
    /// The starting point did not evaluate.
    StartNotEvaluable,
    /// A finite-difference neighbour did not evaluate.
    NeighbourNotEvaluable,
    /// The linear constraints and bounds admit no point near the iterate.
    QpInfeasible,
    /// The QP solver failed otherwise.
    QpFailed(String),
}

impl SqpStatus {
    /// Stopped at a (locally) optimal, feasible point.
    pub fn converged(&self) -> bool {
        matches!(self, SqpStatus::SmallStep | SqpStatus::Stationary | SqpStatus::TrustRegionCollapsed { feasible: true })
    }
}

impl std::fmt::Display for SqpStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SqpStatus::SmallStep => write!(f, "step below xtol with the constraints satisfied"),
            SqpStatus::Stationary => write!(f, "KKT: predicted decrease below ftol with the constraints satisfied"),
            SqpStatus::TrustRegionCollapsed { .. } => write!(f, "no descent: trust region collapsed"),
            SqpStatus::IterationLimit => write!(f, "iteration limit"),
            SqpStatus::StartNotEvaluable => write!(f, "the starting point does not evaluate"),
            SqpStatus::NeighbourNotEvaluable => write!(f, "a finite-difference neighbour did not evaluate"),
            SqpStatus::QpInfeasible => write!(f, "the linear constraints and bounds admit no point near the iterate (infeasible)"),
            SqpStatus::QpFailed(m) => write!(f, "QP solver failed: {m}"),
        }
    }
}

/// The point one seed reached.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SqpResult {
    /// The point.
    pub x: Vec<f64>,
    /// Its cost.
    pub f: f64,
    /// Its nonlinear constraint values.
    pub c: Vec<f64>,
    /// Their violation (`violation`).
    pub violation: f64,
    /// Iterations taken.
    pub iterations: usize,
    /// Evaluations spent on this seed.
    pub evaluations: usize,
    /// Why it stopped.
    pub status: SqpStatus,
}

impl SqpResult {
    /// Its key in a feasibility-first ranking: a violation within 1e-6 of the
    /// (scaled) limits counts as none.
    pub fn rank_key(&self) -> crate::opt::cmaes::RankKey {
        crate::opt::cmaes::RankKey::new(self.f, self.violation.max(0.0) - 1e-6)
    }
    /// Stopped at a (locally) optimal, feasible point.
    pub fn converged(&self) -> bool {
        self.status.converged()
    }
}
