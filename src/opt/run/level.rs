//! One resolution level of many design points: their population stages in
//! shared batch calls, then each point's SQP refinement and f64 check.

use super::verify::{f64_verify, verified_in_rank_order, F64Verdict};
use super::{OptOptions, OptResult, Stage, StageKind, StageStop, Start};
use crate::error::Result;
use crate::law::{MotionLaw, Profile};
use crate::machine::Machine;
use crate::observe::Observer;
use crate::opt::cam::CamProblem;
use crate::opt::cmaes::{Cmaes, CmaesStop, RankKey};
use crate::opt::sqp::{sqp, violation};
use crate::opt::Problem;
use crate::sim::backend::in_order;
use crate::sim::{Evaluator, SimResult};
use nalgebra::DVector;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// One design point of `optimize_many` while it runs.
struct Job {
    /// Where the search starts: the 3-4-5 samples (`z = 0`), a coarser optimum prolonged or given variables.
    start: Option<DVector<f64>>,
    p: CamProblem,
    /// Index of the job's machine among the level's distinct machines.
    mi: usize,
    o: OptOptions,
    es: Cmaes,
    archive: Vec<(RankKey, DVector<f64>)>,
    used: usize,
    /// Population evaluations this job may use: `cmaes.budget`, or
    /// `cmaes.broken_start_budget` once its start proved to break a limit.
    budget: usize,
    t0: Instant,
    cma_seconds: f64,
    active: bool,
    /// The best key so far and the generation that found it (stagnation).
    best: (RankKey, usize),
    /// Why the stage stopped before its budget.
    stop: Option<CmaesStop>,
}

/// Generations without a real improvement after which a population stage
/// stops before its budget (a budget near `usize::MAX` must end): 200
/// generations (12 800 evaluations at λ = 64). The default budget, 20 000, is
/// 312 generations; measured, no default run stalls that long.
pub const STAGNATION_GENERATIONS: usize = 200;

/// A refinement estimated to take longer than this [s] is announced with
/// its estimate before it starts.
const REFINE_NOTICE_S: f64 = 10.0;

/// An improvement of the best feasible cost below this, relative, is f32
/// noise, not progress (the kernel's energy is good to ~1e-5 of the f64
/// reference, and neighbouring candidates differ by its rounding).
pub const STAGNATION_REL: f64 = 1e-6;

/// One resolution level of many design points: each job at its intervals,
/// started from the 3-4-5 samples or from a coarser optimum (a profile whose
/// spline moves are prolonged exactly to the job's intervals).
pub(super) fn optimize_level(
    jobs: &[(usize, &Machine, Profile, OptOptions, Start)],
    obs: &mut dyn Observer,
) -> Result<Vec<Result<OptResult>>> {
    let Some((_, _, _, o0, _)) = jobs.first() else { return Ok(vec![]) };
    let ev = Evaluator::open(&o0.exec)?;
    let ev = Arc::new(Mutex::new(ev));
    let mut out: Vec<Option<Result<OptResult>>> = (0..jobs.len()).map(|_| None).collect();
    let mut js: Vec<(usize, Job)> = vec![];
    // The distinct machines of the jobs: candidates of one machine share lanes.
    let mut machines: Vec<&Machine> = vec![];
    for (_, m, ..) in jobs {
        if !machines.contains(m) {
            machines.push(m);
        }
    }
    for (k, (_, machine, profile, o, coarse)) in jobs.iter().enumerate() {
        let mi = machines.iter().position(|x| *x == *machine).expect("listed");
        let made = CamProblem::new(machine, profile, &o.problem, ev.clone()).and_then(|p| {
            let start = match coarse {
                Start::Law345 => None,
                Start::Prolonged(c) => Some(p.z_prolonged(c)?),
                Start::Variables(z) if z.len() == p.dim() && z.iter().all(|x| x.is_finite()) => Some(z.clone()),
                Start::Variables(z) if z.len() != p.dim() => {
                    return Err(crate::Error::input(format!("the start point has {} variables, this problem {}", z.len(), p.dim())))
                }
                Start::Variables(_) => return Err(crate::Error::input("the start point has a non-finite variable")),
            };
            Ok((p, start.map(DVector::from_vec)))
        });
        match made {
            Err(e) => out[k] = Some(Err(e)),
            Ok((p, start)) => {
                let n = p.dim();
                let cs = &o.settings.cmaes;
                let sigma = cs.sigma0.filter(|s| *s > 0.0).unwrap_or_else(|| p.suggested_sigma());
                let x0 = start.clone().unwrap_or_else(|| DVector::zeros(n));
                let es = Cmaes::new(x0.as_slice(), sigma, p.bounds(), cs, o.settings.seed);
                js.push((
                    k,
                    Job {
                        start,
                        p,
                        mi,
                        o: o.clone(),
                        es,
                        archive: vec![],
                        used: 0,
                        budget: o.settings.cmaes.budget,
                        t0: Instant::now(),
                        cma_seconds: 0.0,
                        active: true,
                        best: (RankKey::FAILED, 0),
                        stop: None,
                    },
                ));
            }
        }
    }
    // Population stages, all points per batch call.
    let budget = |j: &Job| j.budget.max(j.es.lambda);
    loop {
        for (_, j) in js.iter_mut() {
            j.active &= j.used.saturating_add(j.es.lambda) <= budget(j) && j.es.spread() > 1e-6;
            if j.active && j.es.generation >= j.best.1 + STAGNATION_GENERATIONS {
                j.active = false;
                j.stop = Some(CmaesStop::Stagnation {
                    generations: STAGNATION_GENERATIONS,
                    rel: STAGNATION_REL,
                    used: j.used,
                    budget: j.budget,
                });
            }
        }
        let live: Vec<usize> = (0..js.len()).filter(|&i| js[i].1.active).collect();
        if live.is_empty() {
            break;
        }
        let t = Instant::now();
        // The first generation also evaluates the start (the 3-4-5 samples or
        // the coarser optimum): it joins the archive, so no point ends worse
        // than a feasible start.
        let asks: Vec<Vec<DVector<f64>>> = live
            .iter()
            .map(|&i| {
                let j = &mut js[i].1;
                let mut a = j.es.ask();
                if j.es.generation == 0 {
                    a.push(j.start.clone().unwrap_or_else(|| DVector::zeros(j.p.dim())));
                }
                a
            })
            .collect();
        let laws: Vec<Result<(usize, MotionLaw)>> = live
            .iter()
            .zip(&asks)
            .flat_map(|(&i, a)| a.iter().map(move |z| (i, z)))
            .map(|(i, z)| js[i].1.p.law_at(z.as_slice()).map(|l| (js[i].1.mi, l)))
            .collect();
        // One batch preparation per machine (the first job's of that machine).
        let prepared: Vec<(&Machine, Option<&crate::sim::batch::BatchMachine>)> =
            machines.iter().enumerate().map(|(k, m)| (*m, js.iter().find(|(_, j)| j.mi == k).map(|(_, j)| j.p.batch_machine()))).collect();
        let mut results = in_order(laws, |ok| {
            let on: Vec<(usize, &MotionLaw)> = ok.iter().map(|(k, l)| (*k, l)).collect();
            ev.lock().expect("evaluator").evaluate_on(&prepared, &on)
        })
        .into_iter();
        let per: Vec<Vec<Result<SimResult>>> =
            asks.iter().map(|a| a.iter().map(|_| results.next().expect("one result per point")).collect()).collect();
        let dt = t.elapsed().as_secs_f64() / live.len() as f64;
        for (li, &i) in live.iter().enumerate() {
            let j = &mut js[i].1;
            j.p.evaluations.fetch_add(asks[li].len(), Ordering::Relaxed);
            let keys: Vec<RankKey> = asks[li]
                .iter()
                .zip(&per[li])
                .map(|(z, r)| match r {
                    Ok(r) if r.energy_j.is_finite() => {
                        RankKey::new(r.energy_j, violation(&j.p, &j.p.search_constraints_of(r)) + j.p.lin_violation(z))
                    }
                    _ => RankKey::FAILED,
                })
                .collect();
            for (z, k) in asks[li].iter().zip(&keys) {
                j.archive.push((*k, z.clone()));
            }
            j.archive.sort_by(|x, y| x.0.rank_cmp(&y.0));
            if let Some(&(k, _)) = j.archive.first() {
                let (b, _) = j.best;
                let better = (b.infeasible && !k.infeasible)
                    || (b.infeasible == k.infeasible && k.value < b.value - STAGNATION_REL * b.value.abs().max(1e-300));
                if better || !b.value.is_finite() {
                    j.best = (k, j.es.generation + 1);
                }
            }
            j.archive.truncate(64 * j.o.settings.seeds.max(1));
            let lam = j.es.lambda;
            // The start (evaluated last in the first generation) breaks a limit here.
            if j.es.generation == 0 && j.start.is_some() && keys.last().is_some_and(|k| k.infeasible) {
                if let Some(b) = j.o.settings.cmaes.broken_start_budget {
                    j.budget = b;
                }
            }
            j.es.tell(&asks[li][..lam], &keys[..lam]);
            j.used += asks[li].len();
            j.cma_seconds += dt;
        }
        let done: usize = js.iter().map(|(_, j)| j.used).sum();
        let total_budget: usize = js.iter().map(|(_, j)| budget(j)).fold(0usize, usize::saturating_add).max(1);
        obs.progress("population (CMA-ES)", done as f64 / total_budget as f64);
    }
    // Refinement and the f64 check: points side by side on rayon (on a GPU
    // their batch calls take turns). Each result depends on its point only.
    // The refinement's cost, said before it starts: central differences
    // cost 2n evaluations an iteration and seed, at the population stage's
    // measured time per evaluation (a 1 024-interval level once sat 30 s
    // here with no word).
    for (_, j) in js.iter() {
        let n = j.p.dim();
        let iters = j.o.settings.sqp.max_iter + j.o.settings.sqp.infeasible_iter;
        let seeds = j.o.settings.seeds + 2;
        let per_eval = if j.used > 0 { j.cma_seconds / j.used as f64 } else { 0.0 };
        let evals = iters * seeds * (2 * n + 2);
        let secs = evals as f64 * per_eval;
        if secs > REFINE_NOTICE_S {
            obs.notice(&format!(
                "the refinement of {n} variables may take up to about {} ({iters} iterations × up to {seeds} seeds × {} evaluations, {:.2} ms each as measured in its population stage); fewer intervals (setting `intervals`) or iterations (setting `sqp_iterations`) answer sooner",
                crate::report::duration(secs),
                2 * n + 2,
                per_eval * 1e3
            ));
        }
    }
    obs.progress("refinement (SQP)", 0.0);
    let gpu = ev.lock().expect("evaluator").cpu_only().is_none();
    // (On the CPU the lockstep changed nothing: map.toml chained, 25 iterations, 150.1 s with
    // it, 150.2 s without, same bits; rayon keeps both cores busy already.)
    let done: Vec<(usize, Result<OptResult>)> = if gpu && js.len() > 1 {
        // On a GPU the points' SQP iterations run in lockstep: every live
        // point's finite differences in one batch call (one thread each).
        let ls = crate::opt::lockstep::Lockstep::new(js.len(), ev.clone());
        for (_, j) in js.iter_mut() {
            j.p.lockstep = Some(ls.clone());
        }
        std::thread::scope(|s| {
            let handles: Vec<_> = js
                .into_iter()
                .map(|(k, j)| {
                    let part = crate::opt::lockstep::Participant(ls.clone());
                    s.spawn(move || {
                        let _leaves_when_done = part;
                        (k, finish(j))
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("refinement thread")).collect()
        })
    } else {
        use rayon::prelude::*;
        js.into_par_iter().map(|(k, j)| (k, finish(j))).collect()
    };
    for (k, r) in done {
        out[k] = Some(r);
    }
    for n in ev.lock().expect("evaluator").take_notices() {
        obs.notice(&n);
    }
    Ok(out.into_iter().map(|r| r.expect("every job has a result")).collect())
}

fn finish(j: Job) -> Result<OptResult> {
    let Job { start, p, o, es, archive, used, t0, cma_seconds, stop, .. } = j;
    let machine = &p.machine;
    let n = p.dim();
    let z0: Vec<f64> = start.as_ref().map_or_else(|| vec![0.0; n], |s| s.as_slice().to_vec());
    let mut stages = vec![Stage {
        name: StageKind::Cmaes,
        iterations: es.generation,
        evaluations: used,
        seconds: cma_seconds,
        stop: stop.map(StageStop::Cmaes),
    }];
    // Best distinct points (∞-distance above 1 % of a stroke) go on to SQP.
    let distinct =
        |seeds: &[Vec<f64>], z: &[f64]| seeds.iter().all(|s| s.iter().zip(z).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) > 0.01);
    let mut seeds: Vec<Vec<f64>> = vec![];
    for (_, z) in &archive {
        if seeds.len() >= o.settings.seeds {
            break;
        }
        if distinct(&seeds, z.as_slice()) {
            seeds.push(z.as_slice().to_vec());
        }
    }
    // The start is refined too: a local optimum from the 3-4-5 law (or the
    // coarser optimum), side by side; with `refine_345` the 3-4-5 law as well.
    if distinct(&seeds, &z0) {
        seeds.push(z0.clone());
    }
    let zero = vec![0.0; n];
    if start.is_some() && o.settings.refine_345 && distinct(&seeds, &zero) {
        seeds.push(zero);
    }
    let t = Instant::now();
    let before = p.evaluations.load(Ordering::Relaxed);
    let refined = sqp(&p, &seeds, &o.settings.sqp);
    stages.push(Stage::of_sqp(StageKind::Sqp, &refined, p.evaluations.load(Ordering::Relaxed) - before, t.elapsed().as_secs_f64()));
    // Winner: feasible first, then energy (the CMA-ES best competes too).
    let mut cands: Vec<(RankKey, Vec<f64>)> = refined.iter().map(|r| (r.rank_key(), r.x.clone())).collect();
    if let Some((k, z)) = archive.first() {
        cands.push((*k, z.as_slice().to_vec()));
    }
    cands.sort_by(|x, y| x.0.rank_cmp(&y.0));
    // The f64 check runs the law as its profile file will give it back. A
    // coarser optimum, prolonged exactly, is checked too: the finer level then
    // never ends worse on the f64 reference (f32 ranking can err by ~1e-5).
    let t = Instant::now();
    let mut checked = verified_in_rank_order(&cands, |z| f64_verify(machine, &p, z), |c| c.feasible)?;
    if start.is_some() && checked.iter().all(|c| c.z != z0) {
        checked.push(f64_verify(machine, &p, &z0)?);
    }
    stages.push(Stage::timed(StageKind::F64Verify, 1, checked.len(), t));
    checked.sort_by(|a, b| RankKey::feasible_first(a.r.energy_j, a.feasible).rank_cmp(&RankKey::feasible_first(b.r.energy_j, b.feasible)));
    let F64Verdict { z, prof, r, feasible, violations } = checked.swap_remove(0);
    let zv = DVector::from_column_slice(&z);
    let batch = p.simulate(std::slice::from_ref(&zv)).pop().expect("one")?;
    let points = p.points_deg(&z)?;
    Ok(OptResult {
        spline: o.problem.degree.name().into(),
        intervals: o.problem.intervals,
        energy_j: r.energy_j,
        energy_batch_j: batch.energy_j,
        peak_torque_nm: r.peak_torque_nm,
        max_tracking_error_rad: r.max_tracking_error_rad,
        rms_current_a: r.rms_current_a,
        rms_torque_nm: r.rms_torque_nm,
        feasible,
        violated: violations.first().cloned(),
        violations,
        evaluations: p.evaluations.load(Ordering::Relaxed),
        seconds: t0.elapsed().as_secs_f64(),
        points,
        z,
        stages,
        profile: prof,
        levels: vec![],
        levels_stop: None,
    })
}
