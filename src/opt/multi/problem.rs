//! The joint problem of a machine of several axes on one bus (model §8):
//! every axis's free via-points and every free phase, the energy drawn from
//! the mains by the common bus, each axis's limits and the peak mains power.
//!
//! The axes meet only in the bus, so an evaluation re-simulates only the
//! axes whose law or phase changed and re-runs the bus over the others'
//! stored per-tick inverter energies (`TraceCache`): the bits of simulating
//! every axis again (`tests/machine_opt.rs`), at a fraction of the work.

use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::multi::MultiAxis;
use crate::opt::cam::{CamProblem, CamSpec};
use crate::opt::{evals_of, Eval, EvalError, Problem};
use crate::sim::backend::Traced;
use crate::sim::batch::layout::BusHeader;
use crate::sim::batch::{bus_over, BatchMachine};
use crate::sim::multi::{assemble, simulate_laws, AxisResult, MultiResult};
use crate::sim::{Backend, Evaluator, SimOptions, F32_LEDGER_REL_TOL};
use nalgebra::{DMatrix, DVector};
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// A free phase: the axis, its range [master deg] and its variable.
#[derive(Clone, Debug)]
pub struct PhaseVar {
    /// The axis.
    pub axis: usize,
    /// Lowest phase [master deg].
    pub lo_deg: f64,
    /// Highest phase [master deg].
    pub hi_deg: f64,
    /// Its index in the variables.
    pub var: usize,
}

/// One axis's law and phase as the cache knows them: the bits of its
/// variables and of its phase.
type Key = (usize, Vec<u64>);

/// The axes' evaluations kept between calls: a point that changes one axis
/// finds the others here. Bounded: entries unused for a few calls go.
#[derive(Default)]
struct TraceCache {
    map: HashMap<Key, (Arc<Result<Traced>>, u64)>,
    call: u64,
}

/// Most traces kept (an SQP iteration of 200 variables makes 400).
const CACHE_ENTRIES: usize = 4096;

/// The joint problem. Variables: each axis's `z` (its `CamProblem`'s, in axis
/// order), then each free phase as a fraction of the master cycle.
pub struct MultiProblem {
    /// The machine.
    pub m: MultiAxis,
    /// Each axis's cam problem (its variables, limits, kinematic rows).
    pub axes: Vec<CamProblem>,
    /// Each axis's first variable.
    pub offsets: Vec<usize>,
    /// The free phases.
    pub phases: Vec<PhaseVar>,
    /// Peak mains power limit [W].
    pub grid_limit_w: Option<f64>,
    dim: usize,
    bms: Vec<Arc<BatchMachine>>,
    evaluator: Arc<Mutex<Evaluator>>,
    cache: Mutex<TraceCache>,
    /// Machine points evaluated.
    pub evaluations: AtomicUsize,
    /// Axes simulated for them (the rest came from the cache).
    pub axis_runs: AtomicUsize,
}

impl MultiProblem {
    /// The problem of `m` with one `CamSpec` per axis; `free_phases`: the
    /// optimiser may move the phases the file declares free.
    pub fn new(
        m: &MultiAxis,
        specs: &[CamSpec],
        free_phases: bool,
        grid_limit_w: Option<f64>,
        evaluator: Arc<Mutex<Evaluator>>,
    ) -> Result<MultiProblem> {
        let mut axes = vec![];
        let mut offsets = vec![];
        let mut dim = 0;
        for (a, (ax, spec)) in m.axes.iter().zip(specs).enumerate() {
            let p = match CamProblem::new(&ax.machine, &ax.profile, spec, evaluator.clone()) {
                Ok(p) => p,
                Err(e) => return Err(Error::input(format!("axis `{}`: {}", m.axes[a].name, e.message()))),
            };
            offsets.push(dim);
            dim += p.dim();
            axes.push(p);
        }
        let cycle = m.cycle_deg();
        let mut phases = vec![];
        if free_phases {
            for (a, ax) in m.axes.iter().enumerate() {
                if let Some((lo, hi)) = ax.phase_free_deg {
                    phases.push(PhaseVar { axis: a, lo_deg: lo, hi_deg: hi, var: dim });
                    dim += 1;
                }
            }
        }
        let _ = cycle;
        let bms = axes.iter().map(|p| Arc::new(p.batch_machine().clone())).collect();
        Ok(MultiProblem {
            m: m.clone(),
            axes,
            offsets,
            phases,
            grid_limit_w,
            dim,
            bms,
            evaluator,
            cache: Mutex::default(),
            evaluations: AtomicUsize::new(0),
            axis_runs: AtomicUsize::new(0),
        })
    }

    /// Axis `a`'s slice of `x`.
    pub fn z_of<'x>(&self, x: &'x [f64], a: usize) -> &'x [f64] {
        &x[self.offsets[a]..self.offsets[a] + self.axes[a].dim()]
    }

    /// Every axis's phase at `x` [master deg], normalised into the cycle.
    pub fn phases_at(&self, x: &[f64]) -> Vec<f64> {
        let cycle = self.m.cycle_deg();
        let mut p: Vec<f64> = self.m.axes.iter().map(|a| a.phase_deg).collect();
        for v in &self.phases {
            p[v.axis] = crate::multi::wrap_phase(x[v.var] * cycle, cycle);
        }
        p
    }

    /// The variables of the axes' `z` and the phases `phases_deg`.
    pub fn x_of(&self, zs: &[Vec<f64>], phases_deg: &[f64]) -> Vec<f64> {
        let mut x = vec![0.0; self.dim];
        for (a, z) in zs.iter().enumerate() {
            x[self.offsets[a]..self.offsets[a] + z.len()].copy_from_slice(z);
        }
        let cycle = self.m.cycle_deg();
        for v in &self.phases {
            // The phase nearest its range's middle of those a whole cycle apart.
            let mid = 0.5 * (v.lo_deg + v.hi_deg);
            let p = phases_deg[v.axis] + cycle * ((mid - phases_deg[v.axis]) / cycle).round();
            x[v.var] = p.clamp(v.lo_deg, v.hi_deg) / cycle;
        }
        x
    }

    /// Every axis's law at `x`.
    pub fn laws_at(&self, x: &[f64]) -> Result<Vec<MotionLaw>> {
        self.axes.iter().enumerate().map(|(a, p)| p.law_at(self.z_of(x, a))).collect()
    }

    /// The machine's cycle at each point on the evaluator's backend: the
    /// axes whose law and phase the cache holds are not simulated again.
    pub fn simulate(&self, xs: &[DVector<f64>]) -> Vec<Result<MultiResult>> {
        self.evaluations.fetch_add(xs.len(), Ordering::Relaxed);
        let reference = self.evaluator.lock().expect("evaluator").backend == Backend::Reference;
        if reference {
            use rayon::prelude::*;
            return xs
                .par_iter()
                .map(|x| {
                    self.laws_at(x.as_slice())
                        .and_then(|laws| simulate_laws(&self.m, &laws, &self.phases_at(x.as_slice()), &SimOptions::default()))
                })
                .collect();
        }
        let keys: Vec<Vec<Key>> = xs
            .iter()
            .map(|x| {
                let ph = self.phases_at(x.as_slice());
                (0..self.axes.len())
                    .map(|a| (a, self.z_of(x.as_slice(), a).iter().chain(std::iter::once(&ph[a])).map(|v| v.to_bits()).collect()))
                    .collect()
            })
            .collect();
        let mut cache = self.cache.lock().expect("cache");
        cache.call += 1;
        let call = cache.call;
        // The axes to simulate: each distinct missing key once.
        let mut todo: Vec<(Key, usize, MotionLaw, f64)> = vec![];
        for (x, ks) in xs.iter().zip(&keys) {
            let ph = self.phases_at(x.as_slice());
            for (a, k) in ks.iter().enumerate() {
                if cache.map.contains_key(k) || todo.iter().any(|t| &t.0 == k) {
                    continue;
                }
                match self.axes[a].law_at(self.z_of(x.as_slice(), a)) {
                    Ok(l) => todo.push((k.clone(), a, l, self.m.tau_s(ph[a]))),
                    Err(e) => {
                        cache.map.insert(k.clone(), (Arc::new(Err(e)), call));
                    }
                }
            }
        }
        if !todo.is_empty() {
            self.axis_runs.fetch_add(todo.len(), Ordering::Relaxed);
            let machines: Vec<&crate::machine::Machine> = self.axes.iter().map(|p| &p.machine).collect();
            let bms: Vec<&BatchMachine> = self.bms.iter().map(|b| b.as_ref()).collect();
            let items: Vec<(usize, &MotionLaw, f64)> = todo.iter().map(|(_, a, l, t)| (*a, l, *t)).collect();
            let res = self.evaluator.lock().expect("evaluator").evaluate_traced(&machines, &bms, &items);
            for ((k, ..), r) in todo.into_iter().zip(res) {
                cache.map.insert(k, (Arc::new(r), call));
            }
        }
        let got: Vec<Vec<Arc<Result<Traced>>>> = keys
            .iter()
            .map(|ks| {
                ks.iter()
                    .map(|k| {
                        let e = cache.map.get_mut(k).expect("cached");
                        e.1 = call;
                        e.0.clone()
                    })
                    .collect()
            })
            .collect();
        if cache.map.len() > CACHE_ENTRIES {
            cache.map.retain(|_, (_, used)| *used + 2 >= call);
        }
        drop(cache);
        use rayon::prelude::*;
        xs.par_iter().zip(got).map(|(x, axes)| self.bus_of(&self.phases_at(x.as_slice()), &axes)).collect()
    }

    /// The common bus over the axes' traces (model §8), and the machine's result.
    fn bus_of(&self, phases: &[f64], axes: &[Arc<Result<Traced>>]) -> Result<MultiResult> {
        let mut results = vec![];
        for (a, t) in axes.iter().enumerate() {
            match t.as_ref() {
                Ok(t) => results.push(t),
                Err(e) => return Err(Error::Diverged(format!("axis `{}`: {}", self.m.axes[a].name, e.message()))),
            }
        }
        let n = results[0].result.ticks_per_cycle as u32;
        let bh = BusHeader {
            first: 0,
            n_axes: results.len() as u32,
            n_ticks: n,
            warmup: self.m.axes[0].machine.warmup_cycles,
            e_max: self.m.bus.e_max() as f32,
            count: 1,
            slice: 0,
            pad1: 0,
        };
        let traces: Vec<&[f32]> = results.iter().map(|t| t.trace.as_slice()).collect();
        let b = bus_over(&bh, &traces);
        let ax: Vec<AxisResult> =
            results.iter().enumerate().map(|(a, t)| AxisResult::of(&self.m.axes[a].name, phases[a], t.result.clone())).collect();
        let r = assemble(
            &self.m,
            b.energy as f64,
            b.brake as f64,
            b.peak_grid as f64,
            b.capacitor as f64,
            (b.e_low as f64, b.e_high as f64),
            ax,
            n as usize,
            None,
        );
        r.require_closed_ledger(F32_LEDGER_REL_TOL, 1e-6)?;
        Ok(r)
    }

    /// The constraints of a result (≤ 0 where they hold): each axis's (its
    /// `CamProblem`'s, the search's torque back-off included), then the peak
    /// mains power against its limit.
    pub fn constraints_of(&self, r: &MultiResult) -> Vec<f64> {
        let mut c: Vec<f64> = self.axes.iter().zip(&r.axes).flat_map(|(p, a)| p.search_constraints_of(&a.alone)).collect();
        if let Some(lim) = self.grid_limit_w {
            c.push(r.peak_grid_power_w / lim - 1.0);
        }
        c
    }
}

impl Problem for MultiProblem {
    fn dim(&self) -> usize {
        self.dim
    }
    fn n_ineq(&self) -> usize {
        self.axes.iter().map(|p| p.n_ineq()).sum::<usize>() + self.grid_limit_w.is_some() as usize
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let (mut lo, mut hi) = (vec![], vec![]);
        for p in &self.axes {
            let (l, h) = p.bounds();
            lo.extend(l);
            hi.extend(h);
        }
        let cycle = self.m.cycle_deg();
        for v in &self.phases {
            lo.push(v.lo_deg / cycle);
            hi.push(v.hi_deg / cycle);
        }
        (lo, hi)
    }
    fn linear(&self) -> (DMatrix<f64>, DVector<f64>) {
        let blocks: Vec<(DMatrix<f64>, DVector<f64>)> = self.axes.iter().map(|p| p.linear()).collect();
        let rows: usize = blocks.iter().map(|b| b.0.nrows()).sum();
        let mut a = DMatrix::zeros(rows, self.dim);
        let mut b = DVector::zeros(rows);
        let mut r0 = 0;
        for ((ab, bb), off) in blocks.iter().zip(&self.offsets) {
            a.view_mut((r0, *off), (ab.nrows(), ab.ncols())).copy_from(ab);
            b.rows_mut(r0, bb.len()).copy_from(bb);
            r0 += ab.nrows();
        }
        (a, b)
    }
    fn eval(&self, xs: &[DVector<f64>]) -> Vec<std::result::Result<Eval, EvalError>> {
        evals_of(self.simulate(xs), |r| r.energy_j, |r| self.constraints_of(r))
    }
    fn hessian_guess(&self, x: &DVector<f64>) -> Option<DMatrix<f64>> {
        // Block-diagonal: each axis's copper Gauss-Newton guess; the phases
        // get the blocks' mean diagonal (BFGS learns their curvature).
        let mut h = DMatrix::zeros(self.dim, self.dim);
        let mut diag = vec![];
        for (a, p) in self.axes.iter().enumerate() {
            let ha = p.copper_gauss_newton(self.z_of(x.as_slice(), a))?;
            diag.extend(ha.diagonal().iter().copied());
            h.view_mut((self.offsets[a], self.offsets[a]), (ha.nrows(), ha.ncols())).copy_from(&ha);
        }
        let mean = if diag.is_empty() { 1.0 } else { diag.iter().sum::<f64>() / diag.len() as f64 };
        for v in &self.phases {
            h[(v.var, v.var)] = mean;
        }
        Some(h)
    }
    fn hessian_blocks(&self) -> Option<Vec<std::ops::Range<usize>>> {
        // The axes meet only in the bus: each axis's own curvature, and the phases'.
        let mut b: Vec<std::ops::Range<usize>> =
            (0..self.axes.len()).map(|a| self.offsets[a]..self.offsets[a] + self.axes[a].dim()).filter(|r| !r.is_empty()).collect();
        if let (Some(first), Some(last)) = (self.phases.first(), self.phases.last()) {
            b.push(first.var..last.var + 1);
        }
        Some(b)
    }
    fn constraint_name(&self, i: usize) -> String {
        let mut i = i;
        for (a, p) in self.axes.iter().enumerate() {
            if i < p.n_ineq() {
                return format!("axis `{}`: {}", self.m.axes[a].name, p.constraint_name(i));
            }
            i -= p.n_ineq();
        }
        format!("peak mains power <= {} kW", self.grid_limit_w.unwrap_or(0.0) / 1e3)
    }
}
