//! Kinematic limits of a move as linear inequalities `A x ≤ b` in its free
//! points: the spline is linear in `z`, so every sampled θ, ω, α, jerk is a
//! linear form in `x` once `q_0`, `q_n` are fixed.
//!
//! Sampling: every knot of every interval (`u = 0`, and `u = 1` of the last) plus
//! `dense` inner points per interval. Where a derivative is piecewise linear or
//! constant its extremum is at a knot or anywhere, so those rows are exact: α
//! and jerk of the cubic. The others (θ, ω of both degrees; α, jerk of the
//! quintic) are sampled, and may exceed a limit between samples by a relative
//! amount of order (1/dense)², shown by the tests.

use super::spline::SplineBasis;
use nalgebra::{DMatrix, DVector};

/// Optional limits of one move, SI (rad, rad/s, rad/s², rad/s³).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct KinLimits {
    /// `|ω| ≤ ω_max` [rad/s].
    pub vel_max: Option<f64>,
    /// `|α| ≤ α_max` [rad/s²].
    pub acc_max: Option<f64>,
    /// `|jerk| ≤ j_max` [rad/s³].
    pub jerk_max: Option<f64>,
    /// Lowest motor angle [rad].
    pub pos_min: Option<f64>,
    /// Highest motor angle [rad].
    pub pos_max: Option<f64>,
}

impl KinLimits {
    /// No limit set.
    pub fn is_empty(&self) -> bool {
        self.vel_max.is_none() && self.acc_max.is_none() && self.jerk_max.is_none() && self.pos_min.is_none() && self.pos_max.is_none()
    }
}

/// `A x ≤ b`, one label per row (`"ω at t = …"`) for reporting violations.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearIneq {
    /// Row coefficients.
    pub a: DMatrix<f64>,
    /// Right-hand sides.
    pub b: DVector<f64>,
    /// What each row limits, for messages.
    pub labels: Vec<String>,
}

impl LinearIneq {
    /// No rows, `cols` variables.
    pub fn empty(cols: usize) -> LinearIneq {
        LinearIneq { a: DMatrix::zeros(0, cols), b: DVector::zeros(0), labels: vec![] }
    }
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.b.len()
    }
    /// Largest `(A x − b)_r` and its row (≤ 0 where every row holds).
    pub fn worst(&self, x: &[f64]) -> Option<(f64, usize)> {
        let r = &self.a * DVector::from_column_slice(x) - &self.b;
        r.iter().enumerate().map(|(i, v)| (*v, i)).max_by(|a, b| a.0.total_cmp(&b.0))
    }
}

/// The limits of one spline move (`q_0 → q_n` over `dt` seconds) on its free points.
pub fn spline_limits(basis: &SplineBasis, q0: f64, qn: f64, dt: f64, lim: &KinLimits, dense: usize) -> LinearIneq {
    let nf = basis.free_count();
    let h = dt / basis.n as f64;
    let mut rows: Vec<(DVector<f64>, f64, String)> = vec![];
    let cubic = basis.degree.degree() == 3;
    // (derivative, bound below, bound above, name)
    let mut specs: Vec<(usize, Option<f64>, Option<f64>, &str)> = vec![];
    if lim.pos_min.is_some() || lim.pos_max.is_some() {
        specs.push((0, lim.pos_min, lim.pos_max, "θ"));
    }
    if let Some(v) = lim.vel_max {
        specs.push((1, Some(-v), Some(v), "ω"));
    }
    if let Some(v) = lim.acc_max {
        specs.push((2, Some(-v), Some(v), "α"));
    }
    if let Some(v) = lim.jerk_max {
        specs.push((3, Some(-v), Some(v), "jerk"));
    }
    for (d, lo, hi, name) in specs {
        let scale = h.powi(-(d as i32));
        // Exact rows need only the knots (α of the cubic) or one point (its jerk).
        let inner = match (cubic, d) {
            (true, 2) => 0,
            (true, 3) => 1,
            _ => dense,
        };
        for i in 0..basis.n {
            let mut us: Vec<f64> =
                if inner == 1 && d == 3 { vec![0.5] } else { (0..=inner).map(|k| k as f64 / (inner + 1) as f64).collect() };
            if i + 1 == basis.n && !(cubic && d == 3) {
                us.push(1.0);
            }
            for u in us {
                let w = basis.row(i, u, d) * scale;
                // Split the fixed part (q_0, q_n) off to the right-hand side.
                let fixed = w[0] * q0 + w[1] * qn;
                let wx = w.rows(2, nf).into_owned();
                let t = (i as f64 + u) * h;
                if let Some(hi) = hi {
                    rows.push((wx.clone(), hi - fixed, format!("{name} <= {hi:.6e} at t = {t:.6} s of the move")));
                }
                if let Some(lo) = lo {
                    rows.push((-wx, fixed - lo, format!("{name} >= {lo:.6e} at t = {t:.6} s of the move")));
                }
            }
        }
    }
    let mut a = DMatrix::zeros(rows.len(), nf);
    let mut b = DVector::zeros(rows.len());
    let mut labels = Vec::with_capacity(rows.len());
    for (r, (w, bound, label)) in rows.into_iter().enumerate() {
        a.set_row(r, &w.transpose());
        b[r] = bound;
        labels.push(label);
    }
    LinearIneq { a, b, labels }
}
