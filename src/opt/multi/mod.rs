//! Optimising a machine of several axes on one bus (model §8): every axis's
//! law and every free phase together, against the one rectifier, capacitor
//! and brake they share.
//!
//! The pipeline, each stage a start of the next and a candidate of the last:
//! 1. the profiles' own laws at the file's phases (the baseline, f64);
//! 2. each axis optimised alone on its own bus (the one-axis pipeline, the
//!    axes' population stages sharing batch calls);
//! 3. the best phases of the baseline laws and of the alone optima
//!    (coordinate scans over each free phase, on the incremental evaluator);
//! 4. the joint SQP over every via-point and free phase, from both;
//! 5. every candidate on the f64 reference, the best that meets every limit
//!    wins: the result is never worse than the baseline, the alone optima or
//!    the baseline at its best phases.

mod problem;

pub use problem::{MultiProblem, PhaseVar};

use crate::error::{Error, Result};
use crate::law::{MotionLaw, Profile, SplineDegree};
use crate::multi::MultiAxis;
use crate::observe::Observer;
use crate::opt::cam::{CamSpec, FreeMoves, Limits};
use crate::opt::cmaes::RankKey;
use crate::opt::run::{optimize_designs, Levels, OptOptions, OptResult, OptSettings, Stage, StageKind};
use crate::opt::sqp::{sqp, violation, SqpSettings};
use crate::opt::Problem;
use crate::sim::multi::{simulate_laws, MultiResult};
use crate::sim::{Evaluator, Execution, SimOptions};
use nalgebra::DVector;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// How a machine is optimised. Every default is written here once.
#[derive(Clone, Debug)]
pub struct MultiOptions {
    /// Every move of every axis becomes a spline of this degree; `None`: the
    /// profiles' spline moves are free as they are, their other moves fixed.
    pub spline: Option<SplineDegree>,
    /// Intervals per move with `spline` (the finest level). Default 12.
    pub intervals: usize,
    /// The resolution levels of each axis's optimisation alone (`--intervals`).
    pub levels: Levels,
    /// Each axis's limits, in axis order. Default: each motor's (`Limits::of_motor`).
    pub limits: Vec<Limits>,
    /// Limit on the peak mains power [W] (`--grid-power-limit-kw`). Default none.
    pub grid_limit_w: Option<f64>,
    /// The solvers of each axis alone (its seed is `seed + axis`; its
    /// population budget `alone_budget`).
    pub settings: OptSettings,
    /// Population evaluations of each distinct axis alone (then its SQP).
    /// Default `ALONE_BUDGET`.
    pub alone_budget: usize,
    /// The joint SQP. Default: `SqpSettings::default` with 100 iterations (the
    /// joint problem starts near the alone optima, but has many variables).
    pub joint: SqpSettings,
    /// Phases per free range in the phase scans (then a finer scan around the
    /// best). Default 72: 10.4° steps over the reference cycle.
    pub phase_grid: usize,
    /// Rounds of the joint SQP, each after a phase scan with the last
    /// round's laws, while a round gains `ROUND_GAIN`. Default `ROUNDS`.
    pub rounds: usize,
    /// Where the evaluations run.
    pub exec: Execution,
    /// The joint variables of a neighbour's optimum (a chained sweep point):
    /// checked on this machine and a seed of the joint SQP. Default none.
    pub warm: Option<Vec<f64>>,
}

impl MultiOptions {
    /// The defaults for `m`.
    pub fn new(m: &MultiAxis) -> MultiOptions {
        MultiOptions {
            spline: None,
            intervals: 12,
            levels: Levels::Halving,
            limits: m.axes.iter().map(|a| Limits::of_machine(&a.machine)).collect(),
            grid_limit_w: None,
            settings: OptSettings::default(),
            alone_budget: ALONE_BUDGET,
            joint: SqpSettings { max_iter: 100, ..SqpSettings::default() },
            phase_grid: 72,
            rounds: ROUNDS,
            exec: Execution::default(),
            warm: None,
        }
    }
}

/// Default `alone_budget`: 2 000 population evaluations per distinct axis,
/// then its SQP (about 0.8 s an axis of `sweeps/line/`). Measured on the
/// line of three and of ten axes: the SQP alone from the 3-4-5 law gave
/// joint optima of 249.8 J and 494.0 J, a population of 2 000 243.7 J and
/// 475.8 J, of 20 000 (4-5 s an axis) no better; the joint search moves
/// every law anyway, but where it starts decides its basin.
pub const ALONE_BUDGET: usize = 2000;

/// The joint SQP starts from `START_VARIABLES / variables` phase starts, at
/// most `MAX_STARTS` (three for the ten-axis line, one for thirty axes).
pub const START_VARIABLES: usize = 600;
/// Most starts of the joint SQP.
pub const MAX_STARTS: usize = 3;

/// Default `rounds` of the joint SQP: 4.
pub const ROUNDS: usize = 4;
/// A round of the joint SQP that gains less than this (relative) is the last.
pub const ROUND_GAIN: f64 = 1e-3;

/// One candidate of the machine as the f64 reference measured it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MultiPick {
    /// Where it comes from: `baseline`, `baseline at best phases`, `alone`, `chained` (a sweep neighbour's optimum),
    /// `alone at best phases`, `joint`.
    pub label: String,
    /// The machine's cycle.
    #[serde(flatten)]
    pub result: MultiResult,
    /// Every limit holds (each axis's, the peak mains power's).
    pub feasible: bool,
    /// The broken limits, the worst first.
    pub violated: Vec<String>,
    /// Each axis's knots `q_0 … q_n` of every move [deg] (spline laws).
    #[serde(skip)]
    pub points: Vec<Vec<Vec<f64>>>,
    /// Each axis's law as a profile.
    #[serde(skip)]
    pub profiles: Vec<Profile>,
    /// The joint variables (where the candidate has them: its laws are the problem's splines).
    #[serde(skip)]
    pub x: Option<Vec<f64>>,
}

/// The result of `optimize_multi`.
#[derive(Clone, Debug)]
pub struct MultiOpt {
    /// The optimum: the best feasible candidate on the f64 reference.
    pub best: MultiPick,
    /// (a) The profiles' own laws at the file's phases.
    pub baseline: MultiPick,
    /// The baseline laws at their best phases (when a phase is free).
    pub baseline_best_phase: Option<MultiPick>,
    /// (b) Each axis optimised alone on its own bus, those laws on the
    /// common bus at the file's phases.
    pub alone: MultiPick,
    /// Each axis alone on its own bus (`None`: no free move).
    pub alone_results: Vec<Option<OptResult>>,
    /// Every candidate checked, best first.
    pub candidates: Vec<MultiPick>,
    /// The stages: name, iterations, evaluations (machine points), seconds.
    pub stages: Vec<Stage>,
    /// Axes simulated by the joint stages (the rest came from stored traces).
    pub axis_runs: usize,
    /// Wall time [s].
    pub seconds: f64,
}

/// Optimise the machine: every axis's law and every free phase together.
pub fn optimize_multi(m: &MultiAxis, o: &MultiOptions, obs: &mut dyn Observer) -> Result<MultiOpt> {
    let t0 = Instant::now();
    o.settings.validate()?;
    o.joint.validate()?;
    if o.limits.len() != m.axes.len() {
        return Err(Error::input(format!("{} limits for {} axes", o.limits.len(), m.axes.len())));
    }
    let free = if o.spline.is_some() { FreeMoves::All } else { FreeMoves::ProfileSplines };
    let specs: Vec<CamSpec> = (0..m.axes.len())
        .map(|a| CamSpec { degree: o.spline.unwrap_or(SplineDegree::Cubic), intervals: o.intervals, limits: Some(o.limits[a]), free })
        .collect();
    let mut stages = vec![];
    let ev = Arc::new(Mutex::new(Evaluator::open(&o.exec)?));
    let p = MultiProblem::new(m, &specs, true, o.grid_limit_w, ev.clone())?;
    let file_phases: Vec<f64> = m.axes.iter().map(|a| a.phase_deg).collect();

    // (a) the baseline.
    obs.progress("baseline (f64)", 0.0);
    let base_laws = m.laws()?;
    let base_profiles: Vec<Profile> = m.axes.iter().map(|a| a.profile.clone()).collect();
    let baseline = verify(&p, o, "baseline", &base_laws, &file_phases, None, &base_profiles)?;
    // The baseline's variables: the 3-4-5 samples (every move a spline), or
    // the profiles' own spline points.
    let z_base: Vec<Vec<f64>> = p
        .axes
        .iter()
        .enumerate()
        .map(|(a, c)| if free == FreeMoves::All { Ok(vec![0.0; c.dim()]) } else { c.z_prolonged(&m.axes[a].profile) })
        .collect::<Result<_>>()?;

    // (b) each axis alone on its own bus.
    obs.progress("each axis alone", 0.0);
    let t = Instant::now();
    // Identical axes (the same machine, profile, limits and start) are
    // optimised once: the first of them stands for the others.
    let same = |b: usize, a: usize| {
        m.axes[b].machine == m.axes[a].machine && m.axes[b].profile == m.axes[a].profile && specs[b] == specs[a] && z_base[b] == z_base[a]
    };
    let stands_for: Vec<usize> = (0..m.axes.len()).map(|a| (0..a).find(|&b| same(b, a)).unwrap_or(a)).collect();
    let jobs: Vec<(usize, OptOptions)> = (0..m.axes.len())
        .filter(|&a| p.axes[a].dim() > 0 && stands_for[a] == a)
        .map(|a| {
            let mut oo = OptOptions::new(specs[a].degree);
            oo.problem = specs[a].clone();
            oo.levels = if free == FreeMoves::All { o.levels.clone() } else { Levels::List(vec![p.axes[a].intervals]) };
            let mut settings = OptSettings { seed: o.settings.seed.wrapping_add(a as u64), ..o.settings.clone() };
            settings.cmaes.budget = o.alone_budget;
            oo.settings = settings;
            oo.exec = o.exec.clone();
            if free == FreeMoves::ProfileSplines && z_base[a].iter().any(|z| *z != 0.0) {
                oo.start = Some(z_base[a].clone());
            }
            (a, oo)
        })
        .collect();
    let design_jobs: Vec<(&crate::machine::Machine, Profile, OptOptions)> =
        jobs.iter().map(|(a, oo)| (&m.axes[*a].machine, m.axes[*a].profile.clone(), oo.clone())).collect();
    let done = optimize_designs(&design_jobs, obs)?;
    let mut alone_results: Vec<Option<OptResult>> = vec![None; m.axes.len()];
    for ((a, _), r) in jobs.iter().zip(done) {
        alone_results[*a] = Some(r.map_err(|e| Error::input(format!("axis `{}` alone: {}", m.axes[*a].name, e.message())))?);
    }
    for a in 0..m.axes.len() {
        if stands_for[a] != a {
            alone_results[a] = alone_results[stands_for[a]].clone();
        }
    }
    let evals: usize = jobs.iter().filter_map(|(a, _)| alone_results[*a].as_ref()).map(|r| r.evaluations).sum();
    stages.push(Stage::timed(StageKind::EachAxisAlone, jobs.len(), evals, t));
    let z_alone: Vec<Vec<f64>> =
        (0..m.axes.len()).map(|a| alone_results[a].as_ref().map_or_else(|| z_base[a].clone(), |r| r.z.clone())).collect();
    // The f64 check runs each law as its profile file will give it back.
    let alone_profiles: Vec<Profile> = (0..m.axes.len()).map(|a| p.axes[a].profile_at(&z_alone[a])).collect();
    let alone_laws = built(m, &alone_profiles)?;
    let alone = verify(&p, o, "alone", &alone_laws, &file_phases, Some(&z_alone), &alone_profiles)?;
    let mut candidates = vec![baseline.clone(), alone.clone()];

    // The best phases of both.
    let mut baseline_best_phase = None;
    let mut ph_alone = file_phases.clone();
    if !p.phases.is_empty() {
        obs.progress("phase scans", 0.0);
        let t = Instant::now();
        let before = p.evaluations.load(Ordering::Relaxed);
        let ph_base = best_phases(&p, &z_base, &file_phases, o.phase_grid)?;
        ph_alone = best_phases(&p, &z_alone, &file_phases, o.phase_grid)?;
        stages.push(Stage::timed(StageKind::PhaseScans, 2, p.evaluations.load(Ordering::Relaxed) - before, t));
        let b = verify(&p, o, "baseline at best phases", &base_laws, &ph_base, None, &base_profiles)?;
        baseline_best_phase = Some(b.clone());
        candidates.push(b);
        candidates.push(verify(&p, o, "alone at best phases", &alone_laws, &ph_alone, Some(&z_alone), &alone_profiles)?);
    }

    // The joint SQP from the alone optima and from the baseline, each at its
    // best phases; then rounds of phase scans with the joint laws and the SQP
    // again from there, while a round gains `ROUND_GAIN` (a phase moved by a
    // scan lands in another basin the SQP alone does not reach).
    if p.dim() > 0 {
        obs.progress("joint refinement (SQP)", 0.0);
        // From the alone optima at their best phases (the baseline at its
        // best phases stays a candidate: a second seed doubled the stage's
        // cost and never won on sweeps/line/).
        let mut seeds = vec![p.x_of(&z_alone, &ph_alone)];
        // A chained point: its neighbour's optimum, checked here, and a seed.
        if let Some(w) = o.warm.as_ref().filter(|w| w.len() == p.dim()) {
            candidates.push(verify_x(&p, o, "chained", w)?);
            seeds.insert(0, w.clone());
        }
        // More starts where the problem is small enough that they cost little:
        // the phase scan begun elsewhere in the cycle ends in another basin.
        let starts = (START_VARIABLES / p.dim().max(1)).clamp(1, MAX_STARTS);
        for k in 1..starts {
            let cycle = m.cycle_deg();
            let shifted: Vec<f64> = file_phases
                .iter()
                .enumerate()
                .map(|(a, f)| if p.phases.iter().any(|v| v.axis == a) { f + cycle * k as f64 / starts as f64 } else { *f })
                .collect();
            let ph = best_phases(&p, &z_alone, &shifted, o.phase_grid)?;
            seeds.push(p.x_of(&z_alone, &ph));
        }
        let mut best: Option<(RankKey, Vec<f64>)> = None;
        for round in 0..o.rounds.max(1) {
            let t = Instant::now();
            let before = p.evaluations.load(Ordering::Relaxed);
            let refined = sqp(&p, &seeds, &o.joint);
            stages.push(Stage::of_sqp(
                StageKind::JointSqp,
                &refined,
                p.evaluations.load(Ordering::Relaxed) - before,
                t.elapsed().as_secs_f64(),
            ));
            let mut ranked: Vec<(RankKey, Vec<f64>)> = refined.iter().map(|r| (r.rank_key(), r.x.clone())).collect();
            ranked.sort_by(|a, b| a.0.rank_cmp(&b.0));
            for (_, x) in &ranked {
                candidates.push(verify_x(&p, o, "joint", x)?);
            }
            let Some(top) = ranked.into_iter().next() else { break };
            let gained = match &best {
                None => true,
                Some((k, _)) => {
                    top.0.rank_cmp(k) == std::cmp::Ordering::Less && (k.infeasible || top.0.value < k.value * (1.0 - ROUND_GAIN))
                }
            };
            if !gained {
                break;
            }
            best = Some(top.clone());
            if round + 1 == o.rounds.max(1) || p.phases.is_empty() {
                break;
            }
            // The phases again, for the joint laws.
            let t = Instant::now();
            let before = p.evaluations.load(Ordering::Relaxed);
            let zs: Vec<Vec<f64>> = (0..m.axes.len()).map(|a| p.z_of(&top.1, a).to_vec()).collect();
            let here = p.phases_at(&top.1);
            let ph = best_phases(&p, &zs, &here, o.phase_grid)?;
            stages.push(Stage::timed(StageKind::PhaseScans, 1, p.evaluations.load(Ordering::Relaxed) - before, t));
            if ph == here {
                break;
            }
            seeds = vec![p.x_of(&zs, &ph)];
        }
    }
    for n in ev.lock().expect("evaluator").take_notices() {
        obs.notice(&n);
    }
    candidates.sort_by(|a, b| {
        RankKey::feasible_first(a.result.energy_j, a.feasible).rank_cmp(&RankKey::feasible_first(b.result.energy_j, b.feasible))
    });
    let best = candidates[0].clone();
    Ok(MultiOpt {
        best,
        baseline,
        baseline_best_phase,
        alone,
        alone_results,
        candidates,
        stages,
        axis_runs: p.axis_runs.load(Ordering::Relaxed),
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Each axis's profile built (named by its axis when it fails).
fn built(m: &MultiAxis, profiles: &[Profile]) -> Result<Vec<MotionLaw>> {
    profiles.iter().zip(&m.axes).map(|(p, a)| p.build().map_err(|e| Error::input(format!("axis `{}`: {}", a.name, e.message())))).collect()
}

/// The candidate of the joint variables `x` on the f64 reference (`verify`).
fn verify_x(p: &MultiProblem, o: &MultiOptions, label: &str, x: &[f64]) -> Result<MultiPick> {
    let n = p.axes.len();
    let zs: Vec<Vec<f64>> = (0..n).map(|a| p.z_of(x, a).to_vec()).collect();
    let profiles: Vec<Profile> = (0..n).map(|a| p.axes[a].profile_at(&zs[a])).collect();
    let laws = built(&p.m, &profiles)?;
    verify(p, o, label, &laws, &p.phases_at(x), Some(&zs), &profiles)
}

/// A candidate on the f64 reference, with the verdict on every limit: each
/// axis's (its kinematic rows too where its variables are known) and the
/// peak mains power's.
fn verify(
    p: &MultiProblem,
    o: &MultiOptions,
    label: &str,
    laws: &[MotionLaw],
    phases: &[f64],
    zs: Option<&[Vec<f64>]>,
    profiles: &[Profile],
) -> Result<MultiPick> {
    let mut r = simulate_laws(&p.m, laws, phases, &SimOptions::default())?;
    let lin: Vec<f64> = (0..laws.len()).map(|a| zs.map_or(0.0, |z| p.axes[a].lin_violation(&DVector::from_column_slice(&z[a])))).collect();
    let violated = crate::opt::limits::judge_multi(&o.limits, laws, &lin, o.grid_limit_w, &mut r).violations;
    let points = match zs {
        Some(z) => (0..laws.len()).map(|a| p.axes[a].points_deg(&z[a])).collect::<Result<_>>()?,
        None => vec![vec![]; laws.len()],
    };
    let x = zs.map(|z| p.x_of(z, phases));
    Ok(MultiPick { label: label.into(), feasible: violated.is_empty(), violated, result: r, points, profiles: profiles.to_vec(), x })
}

/// The phases of the free axes that draw the least mains energy with the
/// axes' laws at `zs`, every limit held: per free phase in turn, a scan of
/// `grid` phases over its range, then a finer one around the best; twice
/// over all free phases (they interact through the bus). On the incremental
/// evaluator: a scan point re-simulates only its axis.
pub fn best_phases(p: &MultiProblem, zs: &[Vec<f64>], start: &[f64], grid: usize) -> Result<Vec<f64>> {
    let grid = grid.max(2);
    let mut phases = start.to_vec();
    let key = |r: &Result<MultiResult>| match r {
        Ok(r) => RankKey::new(r.energy_j, violation(p, &p.constraints_of(r))),
        Err(_) => RankKey::FAILED,
    };
    let mut best = key(&p.simulate(&[DVector::from_vec(p.x_of(zs, &phases))]).pop().expect("one"));
    for _pass in 0..2 {
        for v in &p.phases {
            let scan = |lo: f64, hi: f64, n: usize, phases: &mut Vec<f64>, best: &mut RankKey| {
                let cands: Vec<f64> = (0..=n).map(|k| lo + (hi - lo) * k as f64 / n as f64).collect();
                let xs: Vec<DVector<f64>> = cands
                    .iter()
                    .map(|c| {
                        let mut ph = phases.clone();
                        ph[v.axis] = *c;
                        DVector::from_vec(p.x_of(zs, &ph))
                    })
                    .collect();
                for (c, r) in cands.iter().zip(p.simulate(&xs)) {
                    let k = key(&r);
                    if k.rank_cmp(best) == std::cmp::Ordering::Less {
                        *best = k;
                        phases[v.axis] = crate::multi::wrap_phase(*c, p.m.cycle_deg());
                    }
                }
            };
            scan(v.lo_deg, v.hi_deg, grid, &mut phases, &mut best);
            let step = (v.hi_deg - v.lo_deg) / grid as f64;
            let at = phases[v.axis] + p.m.cycle_deg() * ((0.5 * (v.lo_deg + v.hi_deg) - phases[v.axis]) / p.m.cycle_deg()).round();
            scan((at - step).max(v.lo_deg), (at + step).min(v.hi_deg), 16, &mut phases, &mut best);
        }
    }
    Ok(phases)
}

/// The ideal-tracking bound of a machine (model §8): the sum of its axes'
/// bounds, each under its torque limit on a bus that never clamps — a lower
/// bound on that model whatever the phases and the bus: a brake only adds
/// to what the rectifier must deliver, and sharing only saves what one burns.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MultiBound {
    /// The sum of the axes' bounds [J].
    pub ideal_bound_j: f64,
    /// The sum of the profiles' own laws on the ideal model [J].
    pub ideal_baseline_j: f64,
    /// Every axis's bound converged.
    pub converged: bool,
    /// Every axis's bound meets its torque limit.
    pub feasible: bool,
    /// Why not, naming the axis.
    pub reason: Option<String>,
    /// Each axis: `name`, `ideal_bound_j`, `ideal_baseline_j`, `converged`, `feasible`.
    pub axes: Vec<AxisBound>,
}

/// One axis's part of `MultiBound`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AxisBound {
    /// The axis.
    pub name: String,
    /// Its bound [J].
    pub ideal_bound_j: f64,
    /// Its profile's own law on the ideal model [J].
    pub ideal_baseline_j: f64,
    /// Its bound converged.
    pub converged: bool,
    /// Its bound meets the torque limit.
    pub feasible: bool,
    /// Why not.
    pub reason: Option<String>,
}

/// The bound of `m` with each axis's torque limit `limits[a]` [N m].
pub fn multi_bound(m: &MultiAxis, limits: &[f64], settings: &crate::opt::bound::BoundSettings) -> Result<MultiBound> {
    use rayon::prelude::*;
    let axes: Vec<AxisBound> = m
        .axes
        .par_iter()
        .zip(limits)
        .map(|(a, &lim)| {
            let named = |e: Error| Error::input(format!("axis `{}`: {}", a.name, e.message()));
            // A capacitor of 1 F holds ~1e5 J above the rectifier level at
            // 565/820 V: no cycle of these machines comes near.
            let never_clamps =
                crate::machine::Machine { bus: crate::machine::Bus { c: 1.0, ..a.machine.bus.clone() }, ..a.machine.clone() };
            let b = crate::opt::bound::ideal_bound(&never_clamps, &a.profile, lim, settings).map_err(named)?;
            let base = crate::sim::ideal::ideal_energy(&never_clamps, &a.profile.build().map_err(named)?);
            Ok(AxisBound {
                name: a.name.clone(),
                ideal_bound_j: b.ideal_bound_j,
                ideal_baseline_j: base.energy_j,
                converged: b.converged,
                feasible: b.feasible,
                reason: b.reason,
            })
        })
        .collect::<Result<_>>()?;
    let reason = axes.iter().find_map(|a| a.reason.as_ref().map(|r| format!("axis `{}`: {r}", a.name)));
    Ok(MultiBound {
        ideal_bound_j: axes.iter().map(|a| a.ideal_bound_j).sum(),
        ideal_baseline_j: axes.iter().map(|a| a.ideal_baseline_j).sum(),
        converged: axes.iter().all(|a| a.converged),
        feasible: axes.iter().all(|a| a.feasible),
        reason,
        axes,
    })
}
