//! Quasi-Newton SQP (damped BFGS, Powell) for `min f(x)` subject to nonlinear
//! `c_eq(x) = 0`, `c_in(x) ≤ 0`, linear `A x ≤ b` (kept exact) and bounds.
//! Gradients and Jacobians are central finite differences with every perturbed
//! point of every seed in ONE batch call; the line-search trials of all seeds
//! are a second batch call. QP sub-problems (elastic, with a trust region) go to
//! Clarabel. Several seeds run side by side in the same batches.
//!
//! One iteration of every live seed: `gradients` (one batch), `bfgs_update`,
//! `qp_step` and the stopping tests (`step`), `line_search` (one or two
//! batches: the trials and the second-order corrections).

use super::qp::{self, QpError};
use super::{Eval, Problem};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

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
    /// Default true. Measured (2-core EPYC, `--backend cpu`): the paper's
    /// Table 2 SQP 1 456 → 498 evaluations (cubic) at the same energy; a
    /// chained 500 rpm map row 34 501 → 14 526 evaluations, every point at
    /// its old energy or up to 0.013 % below. From the identity the model
    /// needs about n iterations to learn the curvature: the seeds crawled
    /// (0.5 % above their optimum for 25 iterations) whatever their start.
    pub hessian_guess: bool,
}

impl Default for SqpSettings {
    fn default() -> Self {
        SqpSettings { max_iter: 40, infeasible_iter: 0, fd_step: 1e-4, trust0: 0.05, xtol: 1e-6, ctol: 1e-6, ftol: 1e-7, hessian_guess: true }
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
    /// Stopped at a (locally) optimal, feasible point.
    pub fn converged(&self) -> bool {
        self.status.converged()
    }
}

struct Seed {
    x: DVector<f64>,
    ev: Eval,
    b: DMatrix<f64>,
    trust: f64,
    mu: f64,
    /// Lagrangian gradient at x with the last multipliers (for BFGS).
    grad_l: Option<(DVector<f64>, DVector<f64>)>,
    /// The problem's Hessian guess at the start: the first model, and the
    /// model again after a rejected step.
    b0: Option<DMatrix<f64>>,
    lam: DVector<f64>,
    done: Option<SqpStatus>,
    iterations: usize,
    evaluations: usize,
    // The step of this iteration, the gradient and the Jacobian at x.
    d: DVector<f64>,
    g: DVector<f64>,
    jac: DMatrix<f64>,
    /// `g` and `jac` are those at the current x (a rejected step left x there).
    current: bool,
}

/// Constraint violation of the nonlinear constraints.
pub fn violation(p: &dyn Problem, c: &[f64]) -> f64 {
    let ne = p.n_eq();
    c.iter().enumerate().map(|(i, v)| if i < ne { v.abs() } else { v.max(0.0) }).sum()
}

fn eval_or_inf(e: Result<Eval, String>, m: usize) -> Eval {
    e.unwrap_or(Eval { f: f64::INFINITY, c: vec![f64::INFINITY; m] })
}

/// The problem's fixed data, gathered once.
struct Sqp<'a> {
    p: &'a dyn Problem,
    s: &'a SqpSettings,
    n: usize,
    m: usize,
    lo: Vec<f64>,
    hi: Vec<f64>,
    a_lin: DMatrix<f64>,
    b_lin: DVector<f64>,
}

/// Refine several starting points side by side.
pub fn sqp(p: &dyn Problem, x0s: &[Vec<f64>], settings: &SqpSettings) -> Vec<SqpResult> {
    let (lo, hi) = p.bounds();
    let (a_lin, b_lin) = p.linear();
    let q = Sqp { p, s: settings, n: p.dim(), m: p.n_eq() + p.n_ineq(), lo, hi, a_lin, b_lin };
    let mut seeds = q.start(x0s);
    for round in 0..settings.max_iter + settings.infeasible_iter {
        if round >= settings.max_iter {
            for s in seeds.iter_mut().filter(|s| s.done.is_none() && violation(p, &s.ev.c) <= settings.ctol) {
                s.done = Some(SqpStatus::IterationLimit);
            }
        }
        let active: Vec<usize> = (0..seeds.len()).filter(|&i| seeds[i].done.is_none()).collect();
        if active.is_empty() {
            break;
        }
        q.gradients(&mut seeds, &active);
        let stepping: Vec<usize> = active.into_iter().filter(|&i| seeds[i].done.is_none() && q.step(&mut seeds[i])).collect();
        if !stepping.is_empty() {
            q.line_search(&mut seeds, &stepping);
        }
    }
    seeds
        .into_iter()
        .map(|s| {
            let viol = violation(p, &s.ev.c);
            SqpResult {
                x: s.x.as_slice().to_vec(),
                f: s.ev.f,
                c: s.ev.c,
                violation: viol,
                iterations: s.iterations,
                evaluations: s.evaluations,
                status: s.done.unwrap_or(SqpStatus::IterationLimit),
            }
        })
        .collect()
}

impl Sqp<'_> {
    /// The seeds clamped into the bounds and evaluated (one batch).
    fn start(&self, x0s: &[Vec<f64>]) -> Vec<Seed> {
        let (n, m) = (self.n, self.m);
        let starts: Vec<DVector<f64>> = x0s.iter().map(|x| DVector::from_iterator(n, (0..n).map(|i| x[i].clamp(self.lo[i], self.hi[i])))).collect();
        let first = self.p.eval(&starts);
        starts
            .into_iter()
            .zip(first)
            .map(|(x, e)| {
                let b0 = if self.s.hessian_guess { self.p.hessian_guess(&x) } else { None };
                let ev = eval_or_inf(e, m);
                let done = (!ev.f.is_finite()).then_some(SqpStatus::StartNotEvaluable);
                Seed {
                    x,
                    ev,
                    b: DMatrix::identity(n, n),
                    trust: self.s.trust0,
                    mu: 1.0,
                    grad_l: None,
                    b0,
                    lam: DVector::zeros(m),
                    done,
                    iterations: 0,
                    evaluations: 1,
                    d: DVector::zeros(n),
                    g: DVector::zeros(n),
                    jac: DMatrix::zeros(m, n),
                    current: false,
                }
            })
            .collect()
    }

    /// Central differences of every active seed in one batch, then each seed's
    /// BFGS update.
    fn gradients(&self, seeds: &mut [Seed], active: &[usize]) {
        let (n, m, h) = (self.n, self.m, self.s.fd_step);
        // After a rejected step x has not moved: the differences there would
        // come out the same bits (a candidate does not depend on its batch), so
        // they are reused; the BFGS model restarts as it always did there.
        let (again, active): (Vec<usize>, Vec<usize>) = active.iter().partition(|&&i| seeds[i].current);
        for i in again {
            let s = &mut seeds[i];
            let (g, jac) = (s.g.clone(), s.jac.clone());
            bfgs_update(s, &g, &jac);
        }
        let active = &active[..];
        let mut pts = Vec::with_capacity(active.len() * 2 * n);
        for &si in active {
            for j in 0..n {
                for sgn in [1.0, -1.0] {
                    let mut y = seeds[si].x.clone();
                    y[j] += sgn * h;
                    pts.push(y);
                }
            }
        }
        let mut it = self.p.eval(&pts).into_iter();
        for &si in active {
            let s = &mut seeds[si];
            let mut g = DVector::zeros(n);
            let mut jac = DMatrix::zeros(m, n);
            let mut bad = false;
            for j in 0..n {
                let ep = eval_or_inf(it.next().unwrap(), m);
                let em = eval_or_inf(it.next().unwrap(), m);
                g[j] = (ep.f - em.f) / (2.0 * h);
                for k in 0..m {
                    jac[(k, j)] = (ep.c[k] - em.c[k]) / (2.0 * h);
                }
                bad |= !g[j].is_finite();
            }
            s.evaluations += 2 * n;
            if bad {
                s.done = Some(SqpStatus::NeighbourNotEvaluable);
                continue;
            }
            bfgs_update(s, &g, &jac);
            s.g = g;
            s.jac = jac;
            s.current = true;
        }
    }

    /// The QP step of one seed and the stopping tests; true when the seed goes
    /// on to the line search.
    fn step(&self, s: &mut Seed) -> bool {
        match qp_step(self.p, s, &self.a_lin, &self.b_lin, &self.lo, &self.hi) {
            Err(e) => {
                s.done = Some(e);
                return false;
            }
            Ok((d, lam)) => {
                s.lam = lam;
                // No memory: multipliers of early elastic steps can be as large as the
                // elastic penalty, and a penalty kept that high rejects good steps later.
                s.mu = 1.5 * s.lam.amax() + 1e-3;
                s.d = d;
            }
        }
        s.iterations += 1;
        let viol = violation(self.p, &s.ev.c);
        if s.d.amax() <= self.s.xtol * (1.0 + s.x.amax()) && viol <= self.s.ctol {
            s.done = Some(SqpStatus::SmallStep);
            return false;
        }
        let model = -(s.g.dot(&s.d) + 0.5 * s.d.dot(&(&s.b * &s.d)));
        if self.s.ftol > 0.0 && model <= self.s.ftol * (1.0 + s.ev.f.abs()) && viol <= self.s.ctol {
            s.done = Some(SqpStatus::Stationary);
            return false;
        }
        true
    }

    /// Backtracking on the L1 merit function: the trials of every seed in one
    /// batch, second-order corrections (against the Maratos effect) for the
    /// seeds whose full step failed in a second; then the trust-region update.
    fn line_search(&self, seeds: &mut [Seed], stepping: &[usize]) {
        let p = self.p;
        let m = self.m;
        let alphas = [1.0, 0.5, 0.25, 0.1];
        let mut trial_owner = vec![];
        let mut trials = vec![];
        for &si in stepping {
            for a in alphas {
                trial_owner.push((si, a));
                trials.push(&seeds[si].x + a * &seeds[si].d);
            }
        }
        let tev = p.eval(&trials);
        let mut by_seed: BTreeMap<usize, Vec<(f64, DVector<f64>, Eval)>> = Default::default();
        for (((si, a), x), e) in trial_owner.into_iter().zip(trials).zip(tev) {
            by_seed.entry(si).or_default().push((a, x, eval_or_inf(e, m)));
        }
        let mut soc_pts = vec![];
        let mut soc_owner = vec![];
        for (si, tr) in &by_seed {
            let s = &seeds[*si];
            let m0 = s.ev.f + s.mu * violation(p, &s.ev.c);
            let (_, _, e1) = &tr[0];
            let m1 = e1.f + s.mu * violation(p, &e1.c);
            if m > 0 && !(m1 <= m0) && e1.f.is_finite() {
                if let Some(x) = soc_point(p, s, e1, &self.a_lin, &self.b_lin, &self.lo, &self.hi) {
                    soc_owner.push(*si);
                    soc_pts.push(x);
                }
            }
        }
        let mut soc: BTreeMap<usize, (DVector<f64>, Eval)> = Default::default();
        if !soc_pts.is_empty() {
            for ((si, x), e) in soc_owner.into_iter().zip(soc_pts.clone()).zip(p.eval(&soc_pts)) {
                seeds[si].evaluations += 1;
                soc.insert(si, (x, eval_or_inf(e, m)));
            }
        }
        for (si, mut tr) in by_seed {
            let s = &mut seeds[si];
            s.evaluations += tr.len();
            if let Some((x, e)) = soc.remove(&si) {
                tr.insert(0, (1.0, x, e));
            }
            let merit = |e: &Eval| e.f + s.mu * violation(p, &e.c);
            let m0 = merit(&s.ev);
            // Predicted decrease of the merit function for the full step.
            let pred = -(s.g.dot(&s.d)) + s.mu * violation(p, &s.ev.c) - 0.0;
            let mut accepted = None;
            for (a, x, e) in tr {
                let m1 = merit(&e);
                if m1.is_finite() && m1 <= m0 - 1e-4 * a * pred.max(0.0) && m1 < m0 + 1e-12 * m0.abs().max(1.0) {
                    accepted = Some((a, x, e));
                    break;
                }
            }
            match accepted {
                Some((a, x, e)) => {
                    let gl = &s.g + s.jac.transpose() * &s.lam;
                    s.grad_l = Some((s.x.clone(), gl));
                    if a == 1.0 && s.d.amax() >= 0.99 * s.trust {
                        s.trust *= 2.0;
                    } else if a < 0.5 {
                        s.trust = (s.trust * 0.5).max(1e-12);
                    }
                    s.x = x;
                    s.ev = e;
                    s.current = false;
                }
                None => {
                    s.trust *= 0.25;
                    // Keep the Lagrangian-gradient memory: no step, no BFGS update.
                    if s.trust < self.s.xtol {
                        let viol = violation(p, &s.ev.c);
                        s.done = Some(SqpStatus::TrustRegionCollapsed { feasible: viol <= self.s.ctol.max(1e-6) });
                    }
                }
            }
        }
    }
}

/// Damped BFGS update (Powell) of the seed's Hessian model with the step just
/// taken. At the first iteration (and after a rejected step) B is the
/// problem's Hessian guess, or else an identity scaled so that the
/// unconstrained step has the trust radius.
fn bfgs_update(s: &mut Seed, g: &DVector<f64>, jac: &DMatrix<f64>) {
    let n = g.len();
    if let Some((x_old, gl_old)) = s.grad_l.take() {
        let gl = g + jac.transpose() * &s.lam;
        let sv = &s.x - x_old;
        let mut y = gl - gl_old;
        let bs = &s.b * &sv;
        let sbs = sv.dot(&bs);
        let sy = sv.dot(&y);
        if sbs > 1e-300 {
            if sy < 0.2 * sbs {
                let th = 0.8 * sbs / (sbs - sy);
                y = th * y + (1.0 - th) * &bs;
            }
            let sy = sv.dot(&y);
            if sy > 1e-300 {
                s.b += &y * y.transpose() / sy - &bs * bs.transpose() / sbs;
            }
        }
    } else if let Some(b0) = &s.b0 {
        s.b = b0.clone();
    } else {
        let gn = g.amax().max(1e-12);
        s.b = DMatrix::identity(n, n) * (gn / s.trust);
    }
}

/// `x + d + d_soc` with `d_soc = −Jᵀ(J Jᵀ)⁻¹ r`, `r` the constraints' curvature
/// residual at the full step, over the equalities and the inequalities that
/// the QP step made active. `None` if it leaves the bounds or linear constraints.
fn soc_point(p: &dyn Problem, s: &Seed, e1: &Eval, a_lin: &DMatrix<f64>, b_lin: &DVector<f64>, lo: &[f64], hi: &[f64]) -> Option<DVector<f64>> {
    let n = p.dim();
    let ne = p.n_eq();
    let lin = &s.jac * &s.d;
    let act: Vec<usize> = (0..s.ev.c.len()).filter(|&k| k < ne || s.ev.c[k] + lin[k] > -1e-8 * (1.0 + s.ev.c[k].abs())).collect();
    if act.is_empty() {
        return None;
    }
    let ja = DMatrix::from_fn(act.len(), n, |r, j| s.jac[(act[r], j)]);
    let r = DVector::from_iterator(act.len(), act.iter().map(|&k| e1.c[k] - (s.ev.c[k] + lin[k])));
    let jjt = &ja * ja.transpose();
    let y = jjt.lu().solve(&r)?;
    let x = &s.x + &s.d - ja.transpose() * y;
    let inside = (0..n).all(|j| x[j] >= lo[j] && x[j] <= hi[j]) && (a_lin * &x - b_lin).iter().all(|v| *v <= 1e-12);
    inside.then_some(x)
}

/// The elastic QP: min ½dᵀBd + gᵀd + ρΣt s.t. |c_e + J_e d| ≤ t_e,
/// c_i + J_i d ≤ t_i, t ≥ 0, A(x + d) ≤ b, bounds and trust region on d.
fn qp_step(p: &dyn Problem, s: &Seed, a_lin: &DMatrix<f64>, b_lin: &DVector<f64>, lo: &[f64], hi: &[f64]) -> Result<(DVector<f64>, DVector<f64>), SqpStatus> {
    let n = p.dim();
    let ne = p.n_eq();
    let m = ne + p.n_ineq();
    let nv = n + m;
    // The elastic penalty exceeds the multipliers, but an elastic step's
    // multipliers sit at the last penalty: uncapped, the penalty grew 10× per
    // iteration from an infeasible start and the QP failed ("DualInfeasible")
    // after 5 iterations (measured on chained torque-limited points).
    let scale = 1.0 + s.g.amax();
    let rho = (1e3 * scale).max((10.0 * s.lam.amax()).min(1e6 * scale));
    let mut pm = DMatrix::zeros(nv, nv);
    pm.view_mut((0, 0), (n, n)).copy_from(&(0.5 * (&s.b + s.b.transpose())));
    let mut q = DVector::zeros(nv);
    q.rows_mut(0, n).copy_from(&s.g);
    for k in 0..m {
        q[n + k] = rho;
    }
    let rows = ne + m + m + a_lin.nrows() + 2 * n;
    let mut a = DMatrix::zeros(rows, nv);
    let mut b = DVector::zeros(rows);
    let mut r = 0;
    let mut nl_row = vec![0usize; m];
    for k in 0..m {
        // c + J d − t ≤ 0
        for j in 0..n {
            a[(r, j)] = s.jac[(k, j)];
        }
        a[(r, n + k)] = -1.0;
        b[r] = -s.ev.c[k];
        nl_row[k] = r;
        r += 1;
        if k < ne {
            // −(c + J d) − t ≤ 0
            for j in 0..n {
                a[(r, j)] = -s.jac[(k, j)];
            }
            a[(r, n + k)] = -1.0;
            b[r] = s.ev.c[k];
            r += 1;
        }
        // −t ≤ 0
        a[(r, n + k)] = -1.0;
        r += 1;
    }
    let ax = a_lin * &s.x;
    for i in 0..a_lin.nrows() {
        for j in 0..n {
            a[(r, j)] = a_lin[(i, j)];
        }
        b[r] = b_lin[i] - ax[i];
        r += 1;
    }
    for j in 0..n {
        a[(r, j)] = 1.0;
        b[r] = (hi[j] - s.x[j]).min(s.trust);
        r += 1;
        a[(r, j)] = -1.0;
        b[r] = (s.x[j] - lo[j]).min(s.trust);
        r += 1;
    }
    let a = a.rows(0, r).into_owned();
    let b = b.rows(0, r).into_owned();
    let sol = qp::solve(&pm, &q, &DMatrix::zeros(0, nv), &DVector::zeros(0), &a, &b).map_err(|e| match e {
        QpError::Infeasible => SqpStatus::QpInfeasible,
        QpError::Failed(m) => SqpStatus::QpFailed(m),
    })?;
    let d = sol.x.rows(0, n).into_owned();
    let mut lam = DVector::zeros(m);
    for k in 0..m {
        lam[k] = sol.y_in[nl_row[k]];
        if k < ne {
            lam[k] -= sol.y_in[nl_row[k] + 1];
        }
    }
    Ok((d, lam))
}
