//! `ecocam bound`: the least mains energy that any law with the profile's
//! boundary positions, at rest at the ends of each move, reaches on the
//! ideal-tracking model (`sim::ideal`), subject to `|M| ≤ M_max`.
//!
//! Discretisation: every move becomes a clamped cubic spline (zero velocity at
//! both ends, acceleration free) on N equal intervals, its N − 1 inner knots the
//! variables. The space holds every cubic law of ecocam's splines on n
//! intervals when n divides N (a C2 cubic spline on coarse knots is one on the
//! finer knots), so the bound at N = 24, 48, 96, 192 is below those laws by
//! construction; it is refined until the energy changes by less than `rel_tol`.
//! Each move is independent (dwells are fixed), and its energy is nearly a
//! quadratic in the knots: Gauss-Newton with exact gradients (the inverse
//! dynamics differentiated in closed form, `J''` and `W''` by central
//! differences of the f64 mechanism) converges in a few steps. The torque limit
//! enters as a quadratic penalty, raised until it holds.

use crate::error::{Error, Result};
use crate::law::{Motion, MotionLaw, PiecewisePoly, Profile};
use crate::machine::Machine;
use crate::sim::ideal::{ideal_energy, quadrature, IdealResult};
use nalgebra::{DMatrix, DVector};

/// Settings of the bound.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BoundSettings {
    /// Intervals per move, coarse to fine. Default 24, 48, 96, 192: multiples of
    /// the paper's 12 (and of 24, 48), so those laws lie inside each space.
    pub levels: Vec<usize>,
    /// Stop refining when the energy changes by less than this, relative. Default 1e-4.
    pub rel_tol: f64,
    /// Gauss-Newton iterations per move and level. Default 60.
    pub max_iter: usize,
}

impl Default for BoundSettings {
    fn default() -> Self {
        BoundSettings { levels: vec![24, 48, 96, 192], rel_tol: 1e-4, max_iter: 60 }
    }
}

/// One discretisation level.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BoundLevel {
    /// Intervals per move.
    pub intervals: usize,
    /// The level's least ideal energy [J].
    pub energy_j: f64,
    /// Gauss-Newton iterations (all moves).
    pub iterations: usize,
}

/// The ideal-tracking bound.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Bound {
    /// The least ideal energy of the finest level [J].
    pub ideal_bound_j: f64,
    /// The energy at every level.
    pub discretisation: Vec<BoundLevel>,
    /// The change between the last two levels, relative.
    pub converged_rel_change: f64,
    /// The discretisation met `rel_tol` and Gauss-Newton stopped by its own
    /// tests on every move of the last level (not at its iteration cap).
    pub converged: bool,
    /// The bounding law meets the torque limit (to 1e-6 relative).
    pub feasible: bool,
    /// Why the bound is not one, when `converged` or `feasible` is false.
    pub reason: Option<String>,
    /// The optimal law's ideal result (peak torque, and the brake it would need).
    pub ideal: IdealResult,
    /// The optimal law.
    #[serde(skip)]
    pub law: MotionLaw,
}

/// One move's clamped cubic spline: slope map and quadrature rows.
struct MoveSpline {
    seg: usize,
    n: usize,
    h: f64,
    th0: f64,
    th1: f64,
    /// Slopes of the knots from the knot values: `m = S θ` [1/s].
    slopes: DMatrix<f64>,
}

impl MoveSpline {
    fn new(seg: usize, n: usize, dt: f64, th0: f64, th1: f64) -> Result<MoveSpline> {
        let h = dt / n as f64;
        // m_{i−1} + 4 m_i + m_{i+1} = 3 (θ_{i+1} − θ_{i−1}) / h, m_0 = m_n = 0.
        let k = n - 1;
        let t = DMatrix::from_fn(k, k, |r, c| {
            if r == c {
                4.0
            } else if r.abs_diff(c) == 1 {
                1.0
            } else {
                0.0
            }
        });
        let r = DMatrix::from_fn(k, n + 1, |r, c| {
            if c == r + 2 {
                3.0 / h
            } else if c == r {
                -3.0 / h
            } else {
                0.0
            }
        });
        let inner = t.lu().solve(&r).ok_or_else(|| Error::input("clamped spline system is singular"))?;
        let mut slopes = DMatrix::zeros(n + 1, n + 1);
        slopes.view_mut((1, 0), (k, n + 1)).copy_from(&inner);
        Ok(MoveSpline { seg, n, h, th0, th1, slopes })
    }

    fn knots(&self, x: &[f64]) -> DVector<f64> {
        let mut q = DVector::zeros(self.n + 1);
        q[0] = self.th0;
        q[self.n] = self.th1;
        q.rows_mut(1, self.n - 1).copy_from_slice(x);
        q
    }

    /// Piece coefficients in `u` of the spline through `x`.
    fn coeffs(&self, x: &[f64]) -> Vec<[f64; 6]> {
        let q = self.knots(x);
        let m = &self.slopes * &q;
        let h = self.h;
        (0..self.n)
            .map(|i| {
                let (a, b, ma, mb) = (q[i], q[i + 1], h * m[i], h * m[i + 1]);
                [a, ma, 3.0 * (b - a) - 2.0 * ma - mb, 2.0 * (a - b) + ma + mb, 0.0, 0.0]
            })
            .collect()
    }

    /// Rows mapping the knots to (θ, ω, α) at local `u` of interval `i`.
    fn rows(&self, i: usize, u: f64) -> [DVector<f64>; 3] {
        let h = self.h;
        let (u2, u3) = (u * u, u * u * u);
        let b = [
            [2.0 * u3 - 3.0 * u2 + 1.0, u3 - 2.0 * u2 + u, -2.0 * u3 + 3.0 * u2, u3 - u2],
            [6.0 * u2 - 6.0 * u, 3.0 * u2 - 4.0 * u + 1.0, -6.0 * u2 + 6.0 * u, 3.0 * u2 - 2.0 * u],
            [12.0 * u - 6.0, 6.0 * u - 4.0, -12.0 * u + 6.0, 6.0 * u - 2.0],
        ];
        std::array::from_fn(|d| {
            let s = [1.0, 1.0 / h, 1.0 / (h * h)][d];
            let mut r: DVector<f64> =
                (self.slopes.row(i).transpose() * (h * b[d][1]) + self.slopes.row(i + 1).transpose() * (h * b[d][3])) * s;
            r[i] += s * b[d][0];
            r[i + 1] += s * b[d][2];
            r
        })
    }
}

/// The law of `template` with every move replaced by its spline.
fn law_of(template: &MotionLaw, moves: &[MoveSpline], xs: &[Vec<f64>]) -> MotionLaw {
    let mut law = template.clone();
    for (mv, x) in moves.iter().zip(xs) {
        let s = &mut law.segments[mv.seg];
        s.motion = Motion::Poly(PiecewisePoly { coeffs: mv.coeffs(x) });
        s.intervals = mv.n;
    }
    law
}

/// Most intervals per move of the bound's discretisation: its dense matrices
/// grow as the square (1 024 intervals: 8 MB each), checked before any work.
pub const MAX_BOUND_INTERVALS: usize = 1024;

impl BoundSettings {
    /// Levels that refine: at least 2 intervals, ascending, at most
    /// `MAX_BOUND_INTERVALS`; a positive finite tolerance.
    pub fn validate(&self) -> Result<()> {
        if self.levels.is_empty() {
            return Err(Error::input("setting `discretisation`: give at least one level (intervals per move)"));
        }
        for (k, &n) in self.levels.iter().enumerate() {
            if !(2..=MAX_BOUND_INTERVALS).contains(&n) {
                return Err(Error::input(format!("setting `discretisation` = {n}: intervals per move must lie in [2, {MAX_BOUND_INTERVALS}] (the bound's matrices grow as the square)")));
            }
            if k > 0 && n <= self.levels[k - 1] {
                return Err(Error::input(format!(
                    "setting `discretisation` = {}: levels refine, coarse to fine: {n} after {} is not finer",
                    self.levels.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(","),
                    self.levels[k - 1]
                )));
            }
        }
        if !(self.rel_tol.is_finite() && self.rel_tol >= 0.0) || self.max_iter == 0 {
            return Err(Error::input(format!(
                "bound settings: rel_tol {} must be >= 0 (0: run every level) and max_iter {} at least 1",
                self.rel_tol, self.max_iter
            )));
        }
        Ok(())
    }
}

/// The least ideal energy of `profile`'s moves under `torque_limit_nm`.
pub fn ideal_bound(m: &Machine, profile: &Profile, torque_limit_nm: f64, settings: &BoundSettings) -> Result<Bound> {
    settings.validate()?;
    let template = profile.build()?;
    let move_segs: Vec<usize> = (0..template.segments.len()).filter(|&i| template.segments[i].is_move()).collect();
    if move_segs.is_empty() {
        return Err(Error::input("the profile has no move: nothing to bound"));
    }
    let mut levels = vec![];
    let mut prev: Option<MotionLaw> = None;
    let mut best = None;
    let mut gn_stopped = false;
    let mut met_tol = false;
    for &n in &settings.levels {
        let moves: Vec<MoveSpline> = move_segs
            .iter()
            .map(|&i| {
                let s = &template.segments[i];
                MoveSpline::new(i, n, s.dt, s.theta0, s.theta1)
            })
            .collect::<Result<_>>()?;
        // Start: the previous level's law (or the profile's own) at the new knots.
        let start = prev.as_ref().unwrap_or(&template);
        let mut xs: Vec<Vec<f64>> = moves
            .iter()
            .map(|mv| {
                let s = &start.segments[mv.seg];
                (1..n).map(|j| s.eval(s.t0 + j as f64 * s.dt / n as f64).pos).collect()
            })
            .collect();
        let mut iterations = 0;
        let mut stopped = true;
        for (mv, x) in moves.iter().zip(xs.iter_mut()) {
            let (it, own) = minimise_move(m, &template, mv, x, torque_limit_nm, settings.max_iter);
            iterations += it;
            stopped &= own;
        }
        gn_stopped = stopped;
        let law = law_of(&template, &moves, &xs);
        let r = ideal_energy(m, &law);
        if !(r.energy_j.is_finite() && r.peak_torque_nm.is_finite()) {
            return Err(Error::Diverged(format!("the ideal-tracking bound at {n} intervals per move is not finite (energy {}): the machine's inverse dynamics break down on this profile", r.energy_j)));
        }
        levels.push(BoundLevel { intervals: n, energy_j: r.energy_j, iterations });
        best = Some((r, law.clone()));
        prev = Some(law);
        if levels.len() >= 2 {
            let (a, b) = (levels[levels.len() - 2].energy_j, levels[levels.len() - 1].energy_j);
            if (a - b).abs() <= settings.rel_tol * b.abs() {
                met_tol = true;
                break;
            }
        }
    }
    let (ideal, law) = best.expect("at least one level");
    let k = levels.len();
    let change =
        if k >= 2 { (levels[k - 2].energy_j - levels[k - 1].energy_j).abs() / levels[k - 1].energy_j.abs().max(1e-300) } else { f64::NAN };
    let feasible = ideal.peak_torque_nm <= torque_limit_nm * (1.0 + 1e-6);
    let converged = met_tol && gn_stopped;
    let reason = if !feasible {
        Some(format!(
            "no law found meets the torque limit {torque_limit_nm} N m on the ideal model: the least-energy law found peaks at {:.4} N m (the limit is below what the moves need)",
            ideal.peak_torque_nm
        ))
    } else if !gn_stopped {
        Some(format!(
            "Gauss-Newton stopped at its cap of {} iterations on a move of the finest level ({} intervals): the minimum was not reached",
            settings.max_iter,
            levels.last().map_or(0, |l| l.intervals)
        ))
    } else if levels.len() < 2 {
        Some("one discretisation level cannot show convergence: give at least two (setting `discretisation` 24,48)".into())
    } else if !met_tol {
        Some(format!(
            "the discretisation did not converge: the last refinement changed the energy by {change:.2e} relative, above the tolerance {:.0e} (add a finer level to setting `discretisation`)",
            settings.rel_tol
        ))
    } else {
        None
    };
    Ok(Bound {
        ideal_bound_j: ideal.energy_j,
        discretisation: levels,
        converged_rel_change: change,
        converged,
        feasible,
        reason,
        ideal,
        law,
    })
}

/// Gauss-Newton on one move's inner knots `x`; returns the iterations and
/// whether the last penalty stage stopped by its own tests (a decrease below
/// rounding or no step that decreases), not at `max_iter`.
fn minimise_move(
    m: &Machine,
    template: &MotionLaw,
    mv: &MoveSpline,
    x: &mut Vec<f64>,
    torque_limit: f64,
    max_iter: usize,
) -> (usize, bool) {
    let seg = &template.segments[mv.seg];
    let kt = m.motor.torque_per_iq();
    let c = 1.5 * m.motor.rs / (kt * kt);
    // The quadrature of `sim::ideal` on this segment: the same points and weights.
    let mut one = template.clone();
    one.segments = vec![crate::law::Segment { intervals: mv.n, motion: Motion::Dwell, ..seg.clone() }];
    let pts: Vec<(usize, f64, f64)> = quadrature(&one)
        .into_iter()
        .map(|(t, w)| {
            let xg = (t - seg.t0) / mv.h;
            let i = (xg.floor() as usize).min(mv.n - 1);
            (i, xg - i as f64, w)
        })
        .collect();
    let rows: Vec<[DVector<f64>; 3]> = pts.iter().map(|&(i, u, _)| mv.rows(i, u)).collect();
    let nv = mv.n - 1;
    let ratio = m.ratio();
    // (f, gradient, Gauss-Newton Hessian) at x with penalty weight rho.
    let eval = |x: &[f64], rho: f64, want: bool| -> (f64, DVector<f64>, DMatrix<f64>) {
        let q = mv.knots(x);
        let mut f = 0.0;
        let mut g = DVector::zeros(if want { nv } else { 0 });
        let mut hm = DMatrix::zeros(if want { nv } else { 0 }, if want { nv } else { 0 });
        for ((_, _, w), r) in pts.iter().zip(&rows) {
            let (th, om, al) = (r[0].dot(&q), r[1].dot(&q), r[2].dot(&q));
            // The drive train referred to the mechanism; the motor torque is the load torque over i (model §1a).
            let mp = m.load_point(th);
            let tq = (mp.j * al + 0.5 * mp.dj * om * om + mp.dw + m.load_friction(om)) / ratio;
            let over = (tq.abs() - torque_limit).max(0.0);
            f += w * (c * tq * tq + m.load_friction(om) * om + rho * c * over * over);
            if want {
                let d = 1e-6;
                let (mp_p, mp_m) = (m.load_point(th + d), m.load_point(th - d));
                let (ddj, ddw) = ((mp_p.dj - mp_m.dj) / (2.0 * d), (mp_p.dw - mp_m.dw) / (2.0 * d));
                let dfr = m.load_friction_slope(om);
                let (m_th, m_om, m_al) = ((mp.dj * al + 0.5 * ddj * om * om + ddw) / ratio, (mp.dj * om + dfr) / ratio, mp.j / ratio);
                let gm: DVector<f64> = (&r[0] * m_th + &r[1] * m_om + &r[2] * m_al).rows(1, nv).into_owned();
                let gw: DVector<f64> = r[1].rows(1, nv).into_owned();
                let k = 2.0 * c * (tq + rho * over * tq.signum());
                g += &gm * (w * k) + &gw * (w * (dfr * om + m.load_friction(om)));
                let kh = 2.0 * c * (1.0 + if over > 0.0 { rho } else { 0.0 });
                hm.ger(w * kh, &gm, &gm, 1.0);
                hm.ger(w * 2.0 * m.load_viscous(), &gw, &gw, 1.0);
            }
        }
        (f, g, hm)
    };
    let mut it = 0;
    let mut own = false;
    for rho in [0.0, 1e2, 1e4, 1e6, 1e8] {
        own = false;
        for _ in 0..max_iter {
            let (f, g, mut hm) = eval(x, rho, true);
            let scale = (0..nv).map(|i| hm[(i, i)]).fold(0.0, f64::max).max(1e-300);
            for i in 0..nv {
                hm[(i, i)] += 1e-12 * scale;
            }
            let Some(ch) = hm.cholesky() else { break };
            let d = ch.solve(&(-&g));
            let dec = -g.dot(&d);
            it += 1;
            if !(dec > 1e-15 * f.abs().max(1e-300)) {
                own = true;
                break;
            }
            let mut a = 1.0;
            let mut moved = false;
            while a > 1e-6 {
                let y: Vec<f64> = x.iter().zip(d.iter()).map(|(xi, di)| xi + a * di).collect();
                let (fy, _, _) = eval(&y, rho, false);
                if fy <= f - 1e-4 * a * dec {
                    *x = y;
                    moved = true;
                    break;
                }
                a *= 0.5;
            }
            if !moved {
                own = true;
                break;
            }
        }
        // Done when the limit holds (to 1e-6 relative) on the quadrature points.
        let q = mv.knots(x);
        let peak = rows
            .iter()
            .map(|r| {
                let (th, om, al) = (r[0].dot(&q), r[1].dot(&q), r[2].dot(&q));
                let mp = m.load_point(th);
                ((mp.j * al + 0.5 * mp.dj * om * om + mp.dw + m.load_friction(om)) / ratio).abs()
            })
            .fold(0.0, f64::max);
        if peak <= torque_limit * (1.0 + 1e-6) {
            break;
        }
    }
    (it, own)
}
