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

mod settings;
mod subproblem;

pub use settings::*;

use super::{Eval, EvalError, Problem};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;
use subproblem::{bfgs_update, qp_step, soc_point};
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

fn eval_or_inf(e: Result<Eval, EvalError>, m: usize) -> Eval {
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
        let starts: Vec<DVector<f64>> =
            x0s.iter().map(|x| DVector::from_iterator(n, (0..n).map(|i| x[i].clamp(self.lo[i], self.hi[i])))).collect();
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
        let blocks = self.p.hessian_blocks();
        // After a rejected step x has not moved: the differences there would
        // come out the same bits (a candidate does not depend on its batch), so
        // they are reused; the BFGS model restarts as it always did there.
        let (again, active): (Vec<usize>, Vec<usize>) = active.iter().partition(|&&i| seeds[i].current);
        for i in again {
            let s = &mut seeds[i];
            let (g, jac) = (s.g.clone(), s.jac.clone());
            bfgs_update(s, &g, &jac, blocks.as_deref());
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
            bfgs_update(s, &g, &jac, blocks.as_deref());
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
