//! One SQP iteration's model and sub-problems: the damped BFGS update, the
//! QP step (Clarabel) and the second-order correction.

use super::{Seed, SqpStatus};
use crate::opt::qp::{self, QpError};
use crate::opt::{Eval, Problem};
use nalgebra::{DMatrix, DVector};

/// Damped BFGS update (Powell) of the seed's Hessian model with the step just
/// taken. At the first iteration (and after a rejected step) B is the
/// problem's Hessian guess, or else an identity scaled so that the
/// unconstrained step has the trust radius.
pub(super) fn bfgs_update(s: &mut Seed, g: &DVector<f64>, jac: &DMatrix<f64>, blocks: Option<&[std::ops::Range<usize>]>) {
    let n = g.len();
    if let Some((x_old, gl_old)) = s.grad_l.take() {
        let gl = g + jac.transpose() * &s.lam;
        let sv = &s.x - x_old;
        let y = gl - gl_old;
        match blocks {
            None => damped_bfgs(&mut s.b, &sv, y, 0..n),
            // Block by block: the model stays block-diagonal.
            Some(bs) => {
                for r in bs {
                    damped_bfgs(&mut s.b, &sv, y.clone(), r.clone());
                }
            }
        }
    } else if let Some(b0) = &s.b0 {
        s.b = b0.clone();
    } else {
        let gn = g.amax().max(1e-12);
        s.b = DMatrix::identity(n, n) * (gn / s.trust);
    }
}

/// Powell's damped BFGS update of the block `r` of `b` with the step `sv`
/// and the gradient change `y` (both restricted to the block).
fn damped_bfgs(b: &mut DMatrix<f64>, sv: &DVector<f64>, y: DVector<f64>, r: std::ops::Range<usize>) {
    let (o, k) = (r.start, r.len());
    let sv = sv.rows(o, k).into_owned();
    let mut y = y.rows(o, k).into_owned();
    let bb = b.view((o, o), (k, k)).into_owned();
    let bs = &bb * &sv;
    let sbs = sv.dot(&bs);
    let sy = sv.dot(&y);
    if sbs > 1e-300 {
        if sy < 0.2 * sbs {
            let th = 0.8 * sbs / (sbs - sy);
            y = th * y + (1.0 - th) * &bs;
        }
        let sy = sv.dot(&y);
        if sy > 1e-300 {
            let upd = &y * y.transpose() / sy - &bs * bs.transpose() / sbs;
            let mut v = b.view_mut((o, o), (k, k));
            v += upd;
        }
    }
}

/// `x + d + d_soc` with `d_soc = −Jᵀ(J Jᵀ)⁻¹ r`, `r` the constraints' curvature
/// residual at the full step, over the equalities and the inequalities that
/// the QP step made active. `None` if it leaves the bounds or linear constraints.
pub(super) fn soc_point(
    p: &dyn Problem,
    s: &Seed,
    e1: &Eval,
    a_lin: &DMatrix<f64>,
    b_lin: &DVector<f64>,
    lo: &[f64],
    hi: &[f64],
) -> Option<DVector<f64>> {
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
pub(super) fn qp_step(
    p: &dyn Problem,
    s: &Seed,
    a_lin: &DMatrix<f64>,
    b_lin: &DVector<f64>,
    lo: &[f64],
    hi: &[f64],
) -> Result<(DVector<f64>, DVector<f64>), SqpStatus> {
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
