//! The paper's problem (eqs. 15-20): the free via-points of every spline move
//! of the cycle, optimised jointly for the mains energy per cycle, subject to
//! the kinematic limits and position bounds (linear, exact), the per-interval
//! peak torque (and optionally tracking error and RMS current).
//!
//! Variables are scaled: `z = (q − q_345) / stroke`, so the 3-4-5 start is
//! `z = 0` and one unit is one stroke of the move.

pub use super::limits::{default_tracking_rad, Limits, DEFAULT_TRACKING_FRACTION};
use super::{evals_of, Eval, EvalError, Problem};
use crate::error::{Error, Result};
use crate::law::limits::spline_limits;
use crate::law::{LawSpec, MotionLaw, Profile, SegmentSpec, SplineBasis, SplineDegree};
use crate::machine::Machine;
use crate::sim::backend::in_order;
use crate::sim::batch::BatchMachine;
use crate::sim::{Evaluator, SimResult};
use nalgebra::{DMatrix, DVector};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// One movable segment and its slice of the variable vector.
#[derive(Clone, Debug)]
pub struct MoveVar {
    /// Index of the segment in the profile.
    pub segment: usize,
    /// Start angle of the move [deg].
    pub from_deg: f64,
    /// End angle of the move [deg].
    pub to_deg: f64,
    /// The free via-points of the 3-4-5 start, `z = 0` [deg].
    pub base_deg: Vec<f64>,
    /// Index of the move's first variable in `z`.
    pub offset: usize,
    /// The move's spline.
    pub basis: SplineBasis,
}

impl MoveVar {
    /// Stroke of the move [deg] (positive).
    pub fn stroke_deg(&self) -> f64 {
        (self.to_deg - self.from_deg).abs()
    }
    /// The free via-points at `z`, `q_345 + stroke·z` [deg]: what the profile
    /// file and the reported knots hold.
    pub fn free_deg(&self, z: &[f64]) -> Vec<f64> {
        let stroke = self.stroke_deg();
        self.base_deg.iter().enumerate().map(|(j, q)| q + stroke * z[self.offset + j]).collect()
    }
}

/// Relative back-off of the peak-torque constraints in the search (see
/// `CamProblem::search_constraints_of`): twice the largest f32-f64 peak-torque
/// difference of the documented tolerance (1e-4).
pub const TORQUE_BACKOFF: f64 = 2e-4;

/// Which moves of the profile are free.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FreeMoves {
    /// Every move, as a spline of `CamSpec::degree` and `intervals` (the
    /// paper's problem). The default.
    All,
    /// The profile's spline moves, each of its own degree and intervals; its
    /// other moves keep their laws (a machine of several axes without `--spline`).
    ProfileSplines,
}

/// What a cam problem is made of beyond the machine and the profile.
#[derive(Clone, Debug, PartialEq)]
pub struct CamSpec {
    /// Spline degree of every move (`FreeMoves::All`).
    pub degree: SplineDegree,
    /// Equal intervals per move (n; n − 3 free via-points each). Default 12, the paper's.
    pub intervals: usize,
    /// Limits of the nonlinear constraints. Default `None`: `Limits::of_motor`.
    pub limits: Option<Limits>,
    /// Which moves are free. Default `FreeMoves::All`.
    pub free: FreeMoves,
}

impl CamSpec {
    /// The defaults for moves of the given spline degree.
    pub fn new(degree: SplineDegree) -> CamSpec {
        CamSpec { degree, intervals: 12, limits: None, free: FreeMoves::All }
    }
}

/// The cam problem of one machine and profile: variables, linear constraints
/// and the evaluator that simulates its points.
pub struct CamProblem {
    /// The machine.
    pub machine: Machine,
    /// The profile, every move a spline of `degree` started at the 3-4-5 samples.
    pub profile: Profile,
    /// Spline degree of the moves.
    pub degree: SplineDegree,
    /// Equal intervals per move.
    pub intervals: usize,
    /// The moves and their variable slices.
    pub moves: Vec<MoveVar>,
    /// Limits of the nonlinear constraints.
    pub limits: Limits,
    n_intervals: usize,
    a: DMatrix<f64>,
    b: DVector<f64>,
    /// The law at the 3-4-5 start and the spline map: `law_at` only swaps coefficients.
    template: MotionLaw,
    /// The machine prepared once for the batch kernels.
    bm: Arc<BatchMachine>,
    /// The machine again, shared with a lockstep's batch calls.
    shared: Arc<Machine>,
    evaluator: Arc<Mutex<Evaluator>>,
    /// Batch calls shared with other problems refined side by side on a GPU.
    pub lockstep: Option<Arc<super::lockstep::Lockstep>>,
    /// Points simulated so far.
    pub evaluations: AtomicUsize,
}

impl CamProblem {
    /// Every move of `profile` becomes a spline of `degree` with `intervals`
    /// pieces (or, with `FreeMoves::ProfileSplines`, its spline moves are
    /// free as they are), started from the 3-4-5 law's knot samples.
    pub fn new(machine: &Machine, profile: &Profile, spec: &CamSpec, evaluator: Arc<Mutex<Evaluator>>) -> Result<CamProblem> {
        let limits = spec.limits.unwrap_or_else(|| Limits::of_machine(machine));
        let mut profile = profile.clone();
        let mut moves = vec![];
        let mut at = profile.start_deg;
        let mut offset = 0;
        for (si, s) in profile.segments.iter_mut().enumerate() {
            if let SegmentSpec::Move { to_deg, law } = &mut s.spec {
                let (degree, intervals) = match (spec.free, &*law) {
                    (FreeMoves::All, _) => (spec.degree, spec.intervals),
                    (FreeMoves::ProfileSplines, LawSpec::Spline { degree, intervals, .. }) => (*degree, *intervals),
                    (FreeMoves::ProfileSplines, LawSpec::Classic(_)) => {
                        at = *to_deg;
                        continue;
                    }
                };
                let basis = SplineBasis::new(degree, intervals)?;
                let base = basis.from_345(at, *to_deg);
                *law = LawSpec::Spline { degree, intervals, free_deg: Some(base.clone()) };
                let n = basis.free_count();
                moves.push(MoveVar { segment: si, from_deg: at, to_deg: *to_deg, base_deg: base, offset, basis });
                offset += n;
                at = *to_deg;
            }
        }
        // A profile without moves has nothing to optimise; without spline
        // moves (`ProfileSplines`) its laws are fixed: a problem of no variables.
        if moves.is_empty() && spec.free == FreeMoves::All {
            return Err(Error::input("the profile has no move to optimise"));
        }
        let (degree, intervals) = moves.first().map_or((spec.degree, spec.intervals), |m| (m.basis.degree, m.basis.n));
        // Kinematic limits: A q ≤ b per move (radians), in z: A·stroke·z ≤ b − A q_345.
        let nz = offset;
        let law = profile.build()?;
        let mut rows: Vec<(Vec<f64>, f64)> = vec![];
        for mv in &moves {
            let seg = &law.segments[mv.segment];
            let basis = &mv.basis;
            // A fitted machine keeps the law inside the angles it was identified over.
            let mut kin = profile.limits;
            if let Some([lo, hi]) = limits.range_rad {
                kin.pos_min = Some(kin.pos_min.map_or(lo, |p| p.max(lo)));
                kin.pos_max = Some(kin.pos_max.map_or(hi, |p| p.min(hi)));
            }
            let lim = spline_limits(basis, seg.theta0, seg.theta1, seg.dt, &kin, 16);
            let stroke = (mv.to_deg - mv.from_deg).to_radians().abs();
            let base: Vec<f64> = mv.base_deg.iter().map(|d| d.to_radians()).collect();
            for r in 0..lim.rows() {
                let mut row = vec![0.0; nz];
                let mut rhs = lim.b[r];
                for j in 0..basis.free_count() {
                    row[mv.offset + j] = lim.a[(r, j)] * stroke;
                    rhs -= lim.a[(r, j)] * base[j];
                }
                rows.push((row, rhs));
            }
        }
        let a = DMatrix::from_fn(rows.len(), nz, |r, c| rows[r].0[c]);
        let b = DVector::from_iterator(rows.len(), rows.iter().map(|r| r.1));
        let n_intervals = law.intervals().len();
        Ok(CamProblem {
            machine: machine.clone(),
            profile,
            degree,
            intervals,
            moves,
            limits,
            n_intervals,
            a,
            b,
            template: law,
            bm: Arc::new(BatchMachine::new(machine)),
            shared: Arc::new(machine.clone()),
            evaluator,
            lockstep: None,
            evaluations: AtomicUsize::new(0),
        })
    }

    /// A CMA-ES step (in strokes) whose typical torque change is a fraction of
    /// the torque limit: a via-point moved by σ·stroke over knots h apart changes
    /// the acceleration by about 2σ·stroke/h², the torque by J times that.
    pub fn suggested_sigma(&self) -> f64 {
        // Motor torque per mechanism acceleration: J_L + i²(J_rotor + J_g) over i (model §1a).
        let m = &self.machine;
        let j = (0..64).map(|k| m.load_point(k as f64 * std::f64::consts::TAU / 64.0).j).sum::<f64>() / 64.0 / m.ratio();
        self.moves
            .iter()
            .map(|mv| {
                let seg = &self.template.segments[mv.segment];
                let h = seg.dt / mv.basis.n as f64;
                let stroke = (seg.theta1 - seg.theta0).abs();
                0.15 * self.limits.torque_nm * h * h / (2.0 * j * stroke)
            })
            .fold(0.02, f64::min)
    }

    /// The profile whose free points are `z`.
    pub fn profile_at(&self, z: &[f64]) -> Profile {
        let mut p = self.profile.clone();
        for mv in &self.moves {
            let pts = mv.free_deg(z);
            if let SegmentSpec::Move { law: LawSpec::Spline { free_deg, .. }, .. } = &mut p.segments[mv.segment].spec {
                *free_deg = Some(pts);
            }
        }
        p
    }

    /// The law whose free points are `z`, for the batch kernels. The map runs in
    /// radians (`q_345` in rad + stroke in rad · z), not through `free_deg`: the
    /// rounding differs in the last bits, and the optimiser's trajectories (and
    /// the figures in docs/) are those of this map.
    pub fn law_at(&self, z: &[f64]) -> Result<MotionLaw> {
        let mut law = self.template.clone();
        for mv in &self.moves {
            let seg = &mut law.segments[mv.segment];
            let stroke = (seg.theta1 - seg.theta0).abs();
            let free: Vec<f64> = mv.base_deg.iter().enumerate().map(|(j, q)| q.to_radians() + stroke * z[mv.offset + j]).collect();
            if free.iter().any(|v| !v.is_finite()) {
                return Err(Error::input("non-finite via-point"));
            }
            seg.motion = crate::law::Motion::Poly(crate::law::PiecewisePoly { coeffs: mv.basis.coeffs(seg.theta0, seg.theta1, &free) });
        }
        Ok(law)
    }

    /// Simulate many points (one batch call on the chosen backend).
    pub fn simulate(&self, zs: &[DVector<f64>]) -> Vec<Result<SimResult>> {
        self.evaluations.fetch_add(zs.len(), Ordering::Relaxed);
        let laws: Vec<Result<MotionLaw>> = zs.iter().map(|z| self.law_at(z.as_slice())).collect();
        if let Some(ls) = &self.lockstep {
            return in_order(laws, |ok| ls.evaluate(&self.shared, &self.bm, ok));
        }
        // Without a GPU, problems evaluate concurrently; a GPU takes turns
        // (or shares calls in a lockstep).
        let cpu = self.evaluator.lock().expect("evaluator").cpu_only();
        in_order(laws, |ok| match cpu {
            Some(cpu) => cpu.evaluate(&self.machine, &self.bm, ok),
            None => self.evaluator.lock().expect("evaluator").evaluate_prepared(&self.machine, Some(&self.bm), ok),
        })
    }

    /// The variables whose law is `coarse`'s, exactly: every spline move of
    /// `coarse` (same degree, intervals dividing this problem's) prolonged to
    /// this problem's knots.
    pub fn z_prolonged(&self, coarse: &Profile) -> Result<Vec<f64>> {
        let mut z = vec![0.0; self.a.ncols()];
        for mv in &self.moves {
            let fine = &mv.basis;
            let Some(SegmentSpec::Move { law: LawSpec::Spline { degree, intervals, free_deg }, .. }) =
                coarse.segments.get(mv.segment).map(|s| &s.spec)
            else {
                return Err(Error::input(format!("segment {}: the coarser law is not a spline move", mv.segment + 1)));
            };
            let cb = SplineBasis::new(*degree, *intervals)?;
            let free = free_deg.clone().unwrap_or_else(|| cb.from_345(mv.from_deg, mv.to_deg));
            let fine_free = cb.prolong(mv.from_deg, mv.to_deg, &free, fine)?;
            let stroke = mv.stroke_deg();
            for (j, (q, b)) in fine_free.iter().zip(&mv.base_deg).enumerate() {
                z[mv.offset + j] = (q - b) / stroke;
            }
        }
        Ok(z)
    }

    /// The knots `q_0 … q_n` of every move at `z` [deg].
    pub fn points_deg(&self, z: &[f64]) -> Result<Vec<Vec<f64>>> {
        Ok(self.moves.iter().map(|mv| mv.basis.points(mv.from_deg, mv.to_deg, &mv.free_deg(z))).collect())
    }

    /// Constraint values of a simulation result (≤ 0 where satisfied):
    /// `Limits::values`.
    pub fn constraints_of(&self, r: &SimResult) -> Vec<f64> {
        self.limits.values(r)
    }

    /// The constraints the search works with (`constraints_of` otherwise):
    /// the peak-torque ones backed off by `TORQUE_BACKOFF` near the limit.
    /// The f32 batch's peak torque may sit up to ~1e-4 below the f64
    /// reference's, and the SQP drives it onto the limit: without the back-off
    /// a torque-limited optimum passed the f64 check by chance (measured:
    /// 900 rpm / 82.2°, over the limit by < 0.001 %). The back-off ramps in
    /// over the last 1 % below the limit, so a constraint that is not near
    /// its limit keeps its value bit for bit.
    pub fn search_constraints_of(&self, r: &SimResult) -> Vec<f64> {
        let mut c = self.constraints_of(r);
        for v in c.iter_mut().take(self.n_intervals) {
            let ramp = ((*v + 0.01) / 0.01).clamp(0.0, 1.0);
            if ramp > 0.0 {
                *v += TORQUE_BACKOFF * ramp * ramp * (3.0 - 2.0 * ramp);
            }
        }
        c
    }

    /// Gauss-Newton Hessian of the ideal-tracking copper energy (`sim::ideal`)
    /// at `z`: `2 Σ w c ∇M ∇Mᵀ` over Gauss points of the moves, `∇M` by
    /// forward differences of the inverse-dynamics torque (the law is linear
    /// in z), plus 1e-3 of its mean diagonal.
    pub fn copper_gauss_newton(&self, z: &[f64]) -> Option<DMatrix<f64>> {
        use crate::sim::ideal::{torque, GAUSS4};
        let n = self.dim();
        let m = &self.machine;
        let kt = m.motor.torque_per_iq();
        let c = 1.5 * m.motor.rs / (kt * kt);
        let d = 1e-6;
        let law0 = self.law_at(z).ok()?;
        let mut laws = vec![law0];
        for j in 0..n {
            let mut zj = z.to_vec();
            zj[j] += d;
            laws.push(self.law_at(&zj).ok()?);
        }
        let mut h = DMatrix::<f64>::zeros(n, n);
        let mut gr = DVector::<f64>::zeros(n);
        for mv in &self.moves {
            let seg = &self.template.segments[mv.segment];
            let sub = 8 * mv.basis.n;
            let dt = seg.dt / sub as f64;
            for i in 0..sub {
                for (u, w) in GAUSS4 {
                    let t = seg.t0 + (i as f64 + u) * dt;
                    let k0 = laws[0].eval(t);
                    let t0 = torque(m, k0.pos, k0.vel, k0.acc);
                    for j in 0..n {
                        let kj = laws[j + 1].eval(t);
                        gr[j] = (torque(m, kj.pos, kj.vel, kj.acc) - t0) / d;
                    }
                    h.ger(2.0 * c * w * dt, &gr, &gr, 1.0);
                }
            }
        }
        let mean = h.diagonal().mean();
        if !(mean.is_finite() && mean > 0.0) {
            return None;
        }
        for j in 0..n {
            h[(j, j)] += 1e-3 * mean;
        }
        Some(h)
    }

    /// Violation of the linear (kinematic) constraints at `z`.
    pub fn lin_violation(&self, z: &DVector<f64>) -> f64 {
        (&self.a * z - &self.b).iter().map(|v| v.max(0.0)).sum()
    }

    /// The machine as prepared for the batch kernels.
    pub fn batch_machine(&self) -> &BatchMachine {
        &self.bm
    }
}

impl Problem for CamProblem {
    fn dim(&self) -> usize {
        self.a.ncols()
    }
    fn n_ineq(&self) -> usize {
        self.limits.count(self.n_intervals)
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-1.0; self.dim()], vec![1.0; self.dim()])
    }
    fn linear(&self) -> (DMatrix<f64>, DVector<f64>) {
        (self.a.clone(), self.b.clone())
    }
    fn eval(&self, xs: &[DVector<f64>]) -> Vec<std::result::Result<Eval, EvalError>> {
        evals_of(self.simulate(xs), |r| r.energy_j, |r| self.search_constraints_of(r))
    }
    fn hessian_guess(&self, x: &DVector<f64>) -> Option<DMatrix<f64>> {
        self.copper_gauss_newton(x.as_slice())
    }
    fn constraint_name(&self, i: usize) -> String {
        self.limits.name(i, self.n_intervals)
    }
}
