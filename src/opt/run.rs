//! The optimisation pipeline: CMA-ES on the batched evaluator, the best
//! distinct points refined side by side by SQP, the winner checked on the f64
//! reference.

use super::cam::{CamProblem, Limits};
use super::cmaes::{rank_key, Cmaes};
use super::sqp::{sqp, violation, SqpOptions};
use super::Problem;
use crate::error::Result;
use crate::law::{Profile, SplineDegree};
use crate::machine::Machine;
use crate::sim::{simulate, Backend, Evaluator, SimOptions};
use nalgebra::DVector;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct OptOptions {
    pub degree: SplineDegree,
    pub intervals: usize,
    pub seed: u64,
    pub backend: Backend,
    /// Evaluations of the population stage.
    pub cma_budget: usize,
    pub population: usize,
    /// Initial step of CMA-ES, in strokes; 0: from the torque limit (`CamProblem::suggested_sigma`).
    pub sigma0: f64,
    /// Distinct seeds handed to SQP.
    pub seeds: usize,
    pub sqp: SqpOptions,
    pub limits: Option<Limits>,
    /// Arithmetic of the CPU batch (default: canonical, or the GPU's).
    pub arith: Option<crate::sim::batch::ArithMode>,
}

impl OptOptions {
    pub fn new(degree: SplineDegree) -> OptOptions {
        OptOptions {
            degree,
            intervals: 12,
            seed: 1,
            backend: Backend::Auto,
            cma_budget: 20_000,
            population: 64,
            sigma0: 0.0,
            seeds: 3,
            // FD step 1e-4 stroke: the f32 energy's noise (2.7e-5 J measured on
            // the reference case) over the step is 0.27 J/stroke, against
            // gradients up to ~100 J/stroke (tests/optimize.rs measures both).
            sqp: SqpOptions { max_iter: 40, fd_step: 1e-4, trust0: 0.05, xtol: 1e-6, ctol: 1e-6, ftol: 1e-7 },
            limits: None,
            arith: None,
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Stage {
    pub name: String,
    pub iterations: usize,
    pub evaluations: usize,
    pub seconds: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct OptResult {
    pub spline: String,
    pub intervals: usize,
    /// Mains energy of the optimum on the f64 reference [J].
    pub energy_j: f64,
    /// The same on the backend that optimised (f32).
    pub energy_batch_j: f64,
    pub peak_torque_nm: f64,
    pub max_tracking_error_rad: f64,
    pub rms_current_a: f64,
    pub feasible: bool,
    /// The most violated constraint, when infeasible.
    pub violated: Option<String>,
    pub evaluations: usize,
    pub seconds: f64,
    /// Knots q_0 … q_n of each move [deg].
    pub points: Vec<Vec<f64>>,
    pub stages: Vec<Stage>,
    #[serde(skip)]
    pub profile: Profile,
}

/// Optimise every move of `profile` as a spline of the given degree.
pub fn optimize(machine: &Machine, profile: &Profile, o: &OptOptions, progress: &mut dyn FnMut(&str, f64)) -> Result<OptResult> {
    optimize_many(machine, &[(profile.clone(), o.clone())], progress)?.pop().expect("one job")
}

/// One design point of `optimize_many` while it runs.
struct Job {
    p: CamProblem,
    o: OptOptions,
    es: Cmaes,
    archive: Vec<((bool, f64), DVector<f64>)>,
    used: usize,
    t0: Instant,
    cma_seconds: f64,
    active: bool,
}

/// Optimise many design points of one machine. Their population stages run in
/// lockstep: each generation of every point goes into ONE batch call, so a GPU
/// is kept full; each point's result depends only on its own inputs and seed.
/// All jobs use the first job's backend and arithmetic.
pub fn optimize_many(machine: &Machine, jobs: &[(Profile, OptOptions)], progress: &mut dyn FnMut(&str, f64)) -> Result<Vec<Result<OptResult>>> {
    let Some((_, o0)) = jobs.first() else { return Ok(vec![]) };
    let mut ev = Evaluator::new(o0.backend)?;
    if let Some(a) = o0.arith {
        ev.cpu_mode = a;
    }
    let ev = Arc::new(Mutex::new(ev));
    let mut out: Vec<Option<Result<OptResult>>> = (0..jobs.len()).map(|_| None).collect();
    let mut js: Vec<(usize, Job)> = vec![];
    for (k, (profile, o)) in jobs.iter().enumerate() {
        let limits = o.limits.unwrap_or(Limits { torque_nm: machine.motor.m_max, tracking_rad: None, rms_current_a: None });
        match CamProblem::new(machine, profile, o.degree, o.intervals, limits, ev.clone()) {
            Err(e) => out[k] = Some(Err(e)),
            Ok(p) => {
                let n = p.dim();
                let (lo, hi) = p.bounds();
                let sigma = if o.sigma0 > 0.0 { o.sigma0 } else { p.suggested_sigma() };
                let es = Cmaes::new(&vec![0.0; n], sigma, lo, hi, o.population, o.seed);
                js.push((k, Job { p, o: o.clone(), es, archive: vec![], used: 0, t0: Instant::now(), cma_seconds: 0.0, active: true }));
            }
        }
    }
    // Population stages, all points per batch call.
    let total_budget: usize = js.iter().map(|(_, j)| j.o.cma_budget.max(j.es.lambda)).sum::<usize>().max(1);
    loop {
        for (_, j) in js.iter_mut() {
            j.active &= j.used + j.es.lambda <= j.o.cma_budget.max(j.es.lambda) && j.es.spread() > 1e-6;
        }
        let live: Vec<usize> = (0..js.len()).filter(|&i| js[i].1.active).collect();
        if live.is_empty() {
            break;
        }
        let t = Instant::now();
        // The first generation also evaluates the start (the 3-4-5 samples): it
        // joins the archive, so no point ends worse than a feasible start.
        let asks: Vec<Vec<DVector<f64>>> = live
            .iter()
            .map(|&i| {
                let j = &mut js[i].1;
                let mut a = j.es.ask();
                if j.es.generation == 0 {
                    a.push(DVector::zeros(j.p.dim()));
                }
                a
            })
            .collect();
        let mut laws = vec![];
        let mut owner = vec![];
        for (li, &i) in live.iter().enumerate() {
            for z in &asks[li] {
                owner.push((li, js[i].1.p.law_at(z.as_slice())));
            }
        }
        for (_, l) in &owner {
            if let Ok(l) = l {
                laws.push(l.clone());
            }
        }
        let bm = js[live[0]].1.p.batch_machine();
        let mut results = ev.lock().expect("evaluator").evaluate_prepared(machine, Some(bm), &laws).into_iter();
        let mut per: Vec<Vec<std::result::Result<crate::sim::SimResult, crate::Error>>> = vec![vec![]; live.len()];
        for (li, l) in owner {
            per[li].push(match l {
                Ok(_) => results.next().expect("one result per law"),
                Err(e) => Err(e),
            });
        }
        let dt = t.elapsed().as_secs_f64() / live.len() as f64;
        for (li, &i) in live.iter().enumerate() {
            let j = &mut js[i].1;
            j.p.evaluations.fetch_add(asks[li].len(), Ordering::Relaxed);
            let keys: Vec<(bool, f64)> = asks[li]
                .iter()
                .zip(&per[li])
                .map(|(z, r)| match r {
                    Ok(r) if r.energy_j.is_finite() => rank_key(r.energy_j, violation(&j.p, &j.p.constraints_of(r)) + j.p.lin_violation(z)),
                    _ => (true, f64::INFINITY),
                })
                .collect();
            for (z, k) in asks[li].iter().zip(&keys) {
                j.archive.push((*k, z.clone()));
            }
            j.archive.sort_by(|x, y| x.0 .0.cmp(&y.0 .0).then(x.0 .1.total_cmp(&y.0 .1)));
            j.archive.truncate(64 * j.o.seeds.max(1));
            let lam = j.es.lambda;
            j.es.tell(&asks[li][..lam], &keys[..lam]);
            j.used += asks[li].len();
            j.cma_seconds += dt;
        }
        let done: usize = js.iter().map(|(_, j)| j.used).sum();
        progress("population (CMA-ES)", done as f64 / total_budget as f64);
    }
    // Refinement and the f64 check: points side by side on rayon (on a GPU
    // their batch calls take turns). Each result depends on its point only.
    progress("refinement (SQP)", 0.0);
    let done: Vec<(usize, Result<OptResult>)> = {
        use rayon::prelude::*;
        js.into_par_iter().map(|(k, j)| (k, finish(machine, j))).collect()
    };
    for (k, r) in done {
        out[k] = Some(r);
    }
    Ok(out.into_iter().map(|r| r.expect("every job has a result")).collect())
}

fn finish(machine: &Machine, j: Job) -> Result<OptResult> {
    let Job { p, o, es, archive, used, t0, cma_seconds, .. } = j;
    let n = p.dim();
    let mut stages = vec![Stage { name: "cma-es".into(), iterations: es.generation, evaluations: used, seconds: cma_seconds }];
    // Best distinct points (∞-distance above 1 % of a stroke) go on to SQP.
    let mut seeds: Vec<Vec<f64>> = vec![];
    for (_, z) in &archive {
        if seeds.len() >= o.seeds {
            break;
        }
        if seeds.iter().all(|s| s.iter().zip(z.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) > 0.01) {
            seeds.push(z.as_slice().to_vec());
        }
    }
    // The start is refined too: a local optimum from the 3-4-5 law, side by side.
    if seeds.iter().all(|s| s.iter().map(|v| v.abs()).fold(0.0, f64::max) > 0.01) {
        seeds.push(vec![0.0; n]);
    }
    let t = Instant::now();
    let before = p.evaluations.load(Ordering::Relaxed);
    let refined = sqp(&p, &seeds, &o.sqp);
    stages.push(Stage {
        name: "sqp".into(),
        iterations: refined.iter().map(|r| r.iterations).max().unwrap_or(0),
        evaluations: p.evaluations.load(Ordering::Relaxed) - before,
        seconds: t.elapsed().as_secs_f64(),
    });
    // Winner: feasible first, then energy (the CMA-ES best competes too).
    let mut cands: Vec<((bool, f64), Vec<f64>)> = refined.iter().map(|r| (rank_key(r.f, r.violation.max(0.0) - 1e-6), r.x.clone())).collect();
    if let Some((k, z)) = archive.first() {
        cands.push((*k, z.as_slice().to_vec()));
    }
    cands.sort_by(|x, y| x.0 .0.cmp(&y.0 .0).then(x.0 .1.total_cmp(&y.0 .1)));
    let z = cands[0].1.clone();
    let zv = DVector::from_column_slice(&z);
    let batch = p.simulate(std::slice::from_ref(&zv)).pop().expect("one")?;
    // The f64 check runs the law as its profile file will give it back.
    let prof = p.profile_at(&z);
    let law = prof.build()?;
    let t = Instant::now();
    let r = simulate(machine, &law, &SimOptions::default())?;
    stages.push(Stage { name: "f64 check".into(), iterations: 1, evaluations: 1, seconds: t.elapsed().as_secs_f64() });
    let c = p.constraints_of(&r);
    let worst = c.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, v)| (i, *v));
    let feasible = worst.is_none_or(|(_, v)| v <= 1e-6) && p.lin_violation(&zv) <= 1e-9;
    let violated = if feasible { None } else { worst.map(|(i, v)| format!("{} (exceeded by {:.3} %)", p.constraint_name(i), 100.0 * v)) };
    let basis = crate::law::SplineBasis::new(o.degree, o.intervals)?;
    let points = p
        .moves
        .iter()
        .map(|mv| {
            let stroke = (mv.to_deg - mv.from_deg).abs();
            let free: Vec<f64> = mv.base_deg.iter().enumerate().map(|(j, q)| q + stroke * z[mv.offset + j]).collect();
            basis.points(mv.from_deg, mv.to_deg, &free)
        })
        .collect();
    if let Some(n) = p.notice() {
        eprintln!("{n}");
    }
    Ok(OptResult {
        spline: o.degree.name().into(),
        intervals: o.intervals,
        energy_j: r.energy_j,
        energy_batch_j: batch.energy_j,
        peak_torque_nm: r.peak_torque_nm,
        max_tracking_error_rad: r.max_tracking_error_rad,
        rms_current_a: r.rms_current_a,
        feasible,
        violated,
        evaluations: p.evaluations.load(Ordering::Relaxed),
        seconds: t0.elapsed().as_secs_f64(),
        points,
        stages,
        profile: prof,
    })
}

impl CamProblem {
    /// Constraint values of a simulation result (≤ 0 where satisfied).
    pub fn constraints_of(&self, r: &crate::sim::SimResult) -> Vec<f64> {
        let mut c: Vec<f64> = r.intervals.iter().map(|i| i.peak_torque_nm / self.limits.torque_nm - 1.0).collect();
        if let Some(t) = self.limits.tracking_rad {
            c.extend(r.intervals.iter().map(|i| i.max_tracking_error_rad / t - 1.0));
        }
        if let Some(i) = self.limits.rms_current_a {
            c.push(r.rms_current_a / i - 1.0);
        }
        c
    }
}
