//! The paper's problem (eqs. 15-20): the free via-points of every spline move
//! of the cycle, optimised jointly for the mains energy per cycle, subject to
//! the kinematic limits and position bounds (linear, exact), the per-interval
//! peak torque (and optionally tracking error and RMS current).
//!
//! Variables are scaled: `z = (q − q_345) / stroke`, so the 3-4-5 start is
//! `z = 0` and one unit is one stroke of the move.

use super::{Eval, Problem};
use crate::error::{Error, Result};
use crate::law::limits::spline_limits;
use crate::law::{LawSpec, MotionLaw, Profile, SegmentSpec, SplineBasis, SplineDegree};
use crate::machine::Machine;
use crate::sim::{Evaluator, SimResult};
use nalgebra::{DMatrix, DVector};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// One movable segment and its slice of the variable vector.
#[derive(Clone, Debug)]
pub struct MoveVar {
    pub segment: usize,
    pub from_deg: f64,
    pub to_deg: f64,
    pub base_deg: Vec<f64>,
    pub offset: usize,
}

/// Limits of the optimisation beyond the kinematic ones of the profile.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Limits {
    /// Per-interval peak |M_m| [N m] (default: the motor's M_max).
    pub torque_nm: f64,
    pub tracking_rad: Option<f64>,
    pub rms_current_a: Option<f64>,
}

pub struct CamProblem {
    pub machine: Machine,
    pub profile: Profile,
    pub degree: SplineDegree,
    pub intervals: usize,
    pub moves: Vec<MoveVar>,
    pub limits: Limits,
    n_intervals: usize,
    a: DMatrix<f64>,
    b: DVector<f64>,
    /// The law at the 3-4-5 start and the spline map: `law_at` only swaps coefficients.
    template: MotionLaw,
    basis: SplineBasis,
    /// The machine prepared once for the batch kernels.
    bm: crate::sim::batch::BatchMachine,
    evaluator: Arc<Mutex<Evaluator>>,
    pub evaluations: AtomicUsize,
}

impl CamProblem {
    /// Every move of `profile` becomes a spline of `degree` with `intervals`
    /// pieces, started from the 3-4-5 law's knot samples.
    pub fn new(machine: &Machine, profile: &Profile, degree: SplineDegree, intervals: usize, limits: Limits, evaluator: Arc<Mutex<Evaluator>>) -> Result<CamProblem> {
        let basis = SplineBasis::new(degree, intervals)?;
        let mut profile = profile.clone();
        let mut moves = vec![];
        let mut at = profile.start_deg;
        let mut offset = 0;
        for (si, s) in profile.segments.iter_mut().enumerate() {
            if let SegmentSpec::Move { to_deg, law } = &mut s.spec {
                let base = basis.from_345(at, *to_deg);
                *law = LawSpec::Spline { degree, intervals, free_deg: Some(base.clone()) };
                moves.push(MoveVar { segment: si, from_deg: at, to_deg: *to_deg, base_deg: base, offset });
                offset += basis.free_count();
                at = *to_deg;
            }
        }
        if moves.is_empty() {
            return Err(Error::input("the profile has no move to optimise"));
        }
        // Kinematic limits: A q ≤ b per move (radians), in z: A·stroke·z ≤ b − A q_345.
        let nz = offset;
        let law = profile.build()?;
        let mut rows: Vec<(Vec<f64>, f64)> = vec![];
        for mv in &moves {
            let seg = &law.segments[mv.segment];
            let lim = spline_limits(&basis, seg.theta0, seg.theta1, seg.dt, &profile.limits, 16);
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
            basis,
            bm: crate::sim::batch::BatchMachine::new(machine),
            evaluator,
            evaluations: AtomicUsize::new(0),
        })
    }

    /// A CMA-ES step (in strokes) whose typical torque change is a fraction of
    /// the torque limit: a via-point moved by σ·stroke over knots h apart changes
    /// the acceleration by about 2σ·stroke/h², the torque by J times that.
    pub fn suggested_sigma(&self) -> f64 {
        let tab = self.machine.mechanism.tabulate(64);
        let j = tab.j.iter().sum::<f64>() / tab.j.len() as f64;
        self.moves
            .iter()
            .map(|mv| {
                let seg = &self.template.segments[mv.segment];
                let h = seg.dt / self.intervals as f64;
                let stroke = (seg.theta1 - seg.theta0).abs();
                0.15 * self.limits.torque_nm * h * h / (2.0 * j * stroke)
            })
            .fold(0.02, f64::min)
    }

    /// The profile whose free points are `z`.
    pub fn profile_at(&self, z: &[f64]) -> Profile {
        let mut p = self.profile.clone();
        for mv in &self.moves {
            let stroke = (mv.to_deg - mv.from_deg).abs();
            let pts: Vec<f64> = mv.base_deg.iter().enumerate().map(|(j, q)| q + stroke * z[mv.offset + j]).collect();
            if let SegmentSpec::Move { law: LawSpec::Spline { free_deg, .. }, .. } = &mut p.segments[mv.segment].spec {
                *free_deg = Some(pts);
            }
        }
        p
    }

    pub fn law_at(&self, z: &[f64]) -> Result<MotionLaw> {
        let mut law = self.template.clone();
        for mv in &self.moves {
            let seg = &mut law.segments[mv.segment];
            let stroke = (seg.theta1 - seg.theta0).abs();
            let free: Vec<f64> = mv.base_deg.iter().enumerate().map(|(j, q)| q.to_radians() + stroke * z[mv.offset + j]).collect();
            if free.iter().any(|v| !v.is_finite()) {
                return Err(Error::input("non-finite via-point"));
            }
            seg.motion = crate::law::Motion::Poly(crate::law::PiecewisePoly { coeffs: self.basis.coeffs(seg.theta0, seg.theta1, &free) });
        }
        Ok(law)
    }

    /// Simulate many points (one batch call on the chosen backend).
    pub fn simulate(&self, zs: &[DVector<f64>]) -> Vec<Result<SimResult>> {
        self.evaluations.fetch_add(zs.len(), Ordering::Relaxed);
        let laws: Vec<Result<MotionLaw>> = zs.iter().map(|z| self.law_at(z.as_slice())).collect();
        let ok: Vec<MotionLaw> = laws.iter().filter_map(|l| l.as_ref().ok().cloned()).collect();
        // Without a GPU, problems evaluate concurrently; a GPU takes turns.
        let cpu = self.evaluator.lock().expect("evaluator").cpu_only();
        let res = match cpu {
            Some(cpu) => cpu.evaluate(&self.machine, &self.bm, &ok),
            None => self.evaluator.lock().expect("evaluator").evaluate_prepared(&self.machine, Some(&self.bm), &ok),
        };
        let mut res = res.into_iter();
        laws.into_iter().map(|l| l.and_then(|_| res.next().expect("one result per law"))).collect()
    }

    /// Violation of the linear (kinematic) constraints at `z`.
    pub fn lin_violation(&self, z: &DVector<f64>) -> f64 {
        (&self.a * z - &self.b).iter().map(|v| v.max(0.0)).sum()
    }

    pub fn batch_machine(&self) -> &crate::sim::batch::BatchMachine {
        &self.bm
    }

    pub fn notice(&self) -> Option<String> {
        self.evaluator.lock().ok().and_then(|e| e.notice.clone())
    }
}

impl Problem for CamProblem {
    fn dim(&self) -> usize {
        self.a.ncols()
    }
    fn n_ineq(&self) -> usize {
        self.n_intervals * (1 + self.limits.tracking_rad.is_some() as usize) + self.limits.rms_current_a.is_some() as usize
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-1.0; self.dim()], vec![1.0; self.dim()])
    }
    fn linear(&self) -> (DMatrix<f64>, DVector<f64>) {
        (self.a.clone(), self.b.clone())
    }
    fn eval(&self, xs: &[DVector<f64>]) -> Vec<std::result::Result<Eval, String>> {
        self.simulate(xs)
            .into_iter()
            .map(|r| match r {
                Ok(r) if r.energy_j.is_finite() => Ok(Eval { f: r.energy_j, c: self.constraints_of(&r) }),
                Ok(_) => Err("non-finite energy".into()),
                Err(e) => Err(e.to_string()),
            })
            .collect()
    }
    fn constraint_name(&self, i: usize) -> String {
        let k = self.n_intervals;
        if i < k {
            format!("peak torque of interval {} <= {} N m", i + 1, self.limits.torque_nm)
        } else if self.limits.tracking_rad.is_some() && i < 2 * k {
            format!("tracking error of interval {} <= {} rad", i - k + 1, self.limits.tracking_rad.unwrap())
        } else {
            format!("RMS current <= {} A", self.limits.rms_current_a.unwrap_or(0.0))
        }
    }
}
