//! Quasi-Newton SQP (damped BFGS, Powell) for `min f(x)` subject to nonlinear
//! `c_eq(x) = 0`, `c_in(x) ≤ 0`, linear `A x ≤ b` (kept exact) and bounds.
//! Gradients and Jacobians are central finite differences with every perturbed
//! point of every seed in ONE batch call; the line-search trials of all seeds
//! are a second batch call. QP sub-problems (elastic, with a trust region) go to
//! Clarabel. Several seeds run side by side in the same batches.

use super::qp::{self, QpError};
use super::{Eval, Problem};
use nalgebra::{DMatrix, DVector};

#[derive(Clone, Debug)]
pub struct SqpOptions {
    pub max_iter: usize,
    /// Central-difference step per variable.
    pub fd_step: f64,
    /// Initial trust radius (∞-norm) of the step: the first quasi-Newton steps are bounded.
    pub trust0: f64,
    /// Stop when the step is below this (∞-norm) and the constraints hold to `ctol`.
    pub xtol: f64,
    pub ctol: f64,
    /// Also stop (KKT) when the QP model predicts a decrease below `ftol (1 + |f|)`
    /// with the constraints satisfied: first-order stationarity to that tolerance.
    pub ftol: f64,
}

impl Default for SqpOptions {
    fn default() -> Self {
        SqpOptions { max_iter: 100, fd_step: 1e-6, trust0: 0.5, xtol: 1e-9, ctol: 1e-9, ftol: 0.0 }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct SqpResult {
    pub x: Vec<f64>,
    pub f: f64,
    pub c: Vec<f64>,
    pub violation: f64,
    pub iterations: usize,
    pub evaluations: usize,
    pub converged: bool,
    /// Why it stopped, in words.
    pub status: String,
}

struct Seed {
    x: DVector<f64>,
    ev: Eval,
    b: DMatrix<f64>,
    trust: f64,
    mu: f64,
    /// Lagrangian gradient at x with the last multipliers (for BFGS).
    grad_l: Option<(DVector<f64>, DVector<f64>)>,
    lam: DVector<f64>,
    done: Option<(bool, String)>,
    iterations: usize,
    evaluations: usize,
    // The step of this iteration and the QP's model decrease.
    d: DVector<f64>,
    g: DVector<f64>,
    jac: DMatrix<f64>,
}

/// Constraint violation of the nonlinear constraints.
pub fn violation(p: &dyn Problem, c: &[f64]) -> f64 {
    let ne = p.n_eq();
    c.iter().enumerate().map(|(i, v)| if i < ne { v.abs() } else { v.max(0.0) }).sum()
}

fn eval_or_inf(e: Result<Eval, String>, m: usize) -> Eval {
    e.unwrap_or(Eval { f: f64::INFINITY, c: vec![f64::INFINITY; m] })
}

/// Refine several starting points side by side.
pub fn sqp(p: &dyn Problem, x0s: &[Vec<f64>], opt: &SqpOptions) -> Vec<SqpResult> {
    let n = p.dim();
    let m = p.n_eq() + p.n_ineq();
    let (lo, hi) = p.bounds();
    let (a_lin, b_lin) = p.linear();
    let clamp = |x: &DVector<f64>| DVector::from_iterator(n, (0..n).map(|i| x[i].clamp(lo[i], hi[i])));
    let starts: Vec<DVector<f64>> = x0s.iter().map(|x| clamp(&DVector::from_column_slice(x))).collect();
    let first = p.eval(&starts);
    let mut seeds: Vec<Seed> = starts
        .into_iter()
        .zip(first)
        .map(|(x, e)| Seed {
            x,
            ev: eval_or_inf(e, m),
            b: DMatrix::identity(n, n),
            trust: opt.trust0,
            mu: 1.0,
            grad_l: None,
            lam: DVector::zeros(m),
            done: None,
            iterations: 0,
            evaluations: 1,
            d: DVector::zeros(n),
            g: DVector::zeros(n),
            jac: DMatrix::zeros(m, n),
        })
        .collect();
    for s in &mut seeds {
        if !s.ev.f.is_finite() {
            s.done = Some((false, "the starting point does not evaluate".into()));
        }
    }
    let h = opt.fd_step;
    for _ in 0..opt.max_iter {
        let active: Vec<usize> = (0..seeds.len()).filter(|&i| seeds[i].done.is_none()).collect();
        if active.is_empty() {
            break;
        }
        // 1. Central differences of every active seed in one batch.
        let mut pts = Vec::with_capacity(active.len() * 2 * n);
        for &si in &active {
            for j in 0..n {
                for sgn in [1.0, -1.0] {
                    let mut y = seeds[si].x.clone();
                    y[j] += sgn * h;
                    pts.push(y);
                }
            }
        }
        let evs = p.eval(&pts);
        let mut it = evs.into_iter();
        for &si in &active {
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
                s.done = Some((false, "a finite-difference neighbour did not evaluate".into()));
                continue;
            }
            // Damped BFGS update with the step just taken.
            if let Some((x_old, gl_old)) = s.grad_l.take() {
                let gl = &g + jac.transpose() * &s.lam;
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
            } else {
                // First iteration: scale B so the unconstrained step has the trust radius.
                let gn = g.amax().max(1e-12);
                s.b = DMatrix::identity(n, n) * (gn / s.trust);
            }
            s.g = g;
            s.jac = jac;
        }
        // 2. QP sub-problem per seed; line-search trials batched.
        let alphas = [1.0, 0.5, 0.25, 0.1];
        let mut trial_owner = vec![];
        let mut trials = vec![];
        for &si in &active {
            let s = &mut seeds[si];
            if s.done.is_some() {
                continue;
            }
            match qp_step(p, s, &a_lin, &b_lin, &lo, &hi) {
                Err(msg) => {
                    s.done = Some((false, msg));
                    continue;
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
            let viol = violation(p, &s.ev.c);
            if s.d.amax() <= opt.xtol * (1.0 + s.x.amax()) && viol <= opt.ctol {
                s.done = Some((true, "step below xtol with the constraints satisfied".into()));
                continue;
            }
            let model = -(s.g.dot(&s.d) + 0.5 * s.d.dot(&(&s.b * &s.d)));
            if opt.ftol > 0.0 && model <= opt.ftol * (1.0 + s.ev.f.abs()) && viol <= opt.ctol {
                s.done = Some((true, "KKT: predicted decrease below ftol with the constraints satisfied".into()));
                continue;
            }
            for a in alphas {
                trial_owner.push((si, a));
                trials.push(&s.x + a * &s.d);
            }
        }
        if trials.is_empty() {
            continue;
        }
        let tev = p.eval(&trials);
        let mut by_seed: std::collections::BTreeMap<usize, Vec<(f64, DVector<f64>, Eval)>> = Default::default();
        for (((si, a), x), e) in trial_owner.into_iter().zip(trials).zip(tev) {
            by_seed.entry(si).or_default().push((a, x, eval_or_inf(e, m)));
        }
        // Second-order corrections for seeds whose full step failed (the
        // Maratos effect): one more batch.
        let mut soc_pts = vec![];
        let mut soc_owner = vec![];
        for (si, tr) in &by_seed {
            let s = &seeds[*si];
            let m0 = s.ev.f + s.mu * violation(p, &s.ev.c);
            let (_, _, e1) = &tr[0];
            let m1 = e1.f + s.mu * violation(p, &e1.c);
            if m > 0 && !(m1 <= m0) && e1.f.is_finite() {
                if let Some(x) = soc_point(p, s, e1, &a_lin, &b_lin, &lo, &hi) {
                    soc_owner.push(*si);
                    soc_pts.push(x);
                }
            }
        }
        let mut soc: std::collections::BTreeMap<usize, (DVector<f64>, Eval)> = Default::default();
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
                }
                None => {
                    s.trust *= 0.25;
                    // Keep the Lagrangian-gradient memory: no step, no BFGS update.
                    if s.trust < opt.xtol {
                        let viol = violation(p, &s.ev.c);
                        s.done = Some((viol <= opt.ctol.max(1e-6), "no descent: trust region collapsed".into()));
                    }
                }
            }
        }
    }
    seeds
        .into_iter()
        .map(|s| {
            let viol = violation(p, &s.ev.c);
            let (converged, status) = s.done.unwrap_or((false, format!("iteration limit {}", opt.max_iter)));
            SqpResult { x: s.x.as_slice().to_vec(), f: s.ev.f, c: s.ev.c, violation: viol, iterations: s.iterations, evaluations: s.evaluations, converged, status }
        })
        .collect()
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
fn qp_step(p: &dyn Problem, s: &Seed, a_lin: &DMatrix<f64>, b_lin: &DVector<f64>, lo: &[f64], hi: &[f64]) -> Result<(DVector<f64>, DVector<f64>), String> {
    let n = p.dim();
    let ne = p.n_eq();
    let m = ne + p.n_ineq();
    let nv = n + m;
    let rho = 1e3 * (1.0 + s.g.amax()).max(10.0 * s.lam.amax());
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
        QpError::Infeasible => "the linear constraints and bounds admit no point near the iterate (infeasible)".to_string(),
        QpError::Failed(m) => format!("QP solver failed: {m}"),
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
