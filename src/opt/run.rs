//! The optimisation pipeline: CMA-ES on the batched evaluator, the best
//! distinct points refined side by side by SQP, the winner checked on the f64
//! reference.

use super::cam::{CamProblem, CamSpec};
use super::cmaes::{Cmaes, CmaesSettings, RankKey};
use super::sqp::{sqp, violation, SqpSettings};
use super::Problem;
use crate::error::Result;
use crate::law::{MotionLaw, Profile, SplineDegree};
use crate::machine::Machine;
use crate::sim::backend::in_order;
use crate::sim::batch::ArithMode;
use crate::sim::{simulate, Backend, Evaluator, SimOptions, SimResult};
use nalgebra::DVector;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Settings of the pipeline's solvers. Every default is written once, in
/// `CmaesSettings`, `SqpSettings` and here.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct OptSettings {
    /// The population stage.
    pub cmaes: CmaesSettings,
    /// The refinement.
    pub sqp: SqpSettings,
    /// Distinct points of the population stage handed to SQP (beside the
    /// start). Default 3: on the reference case the winner came from the best
    /// or second-best point; more seeds cost one batch share each.
    pub seeds: usize,
    /// Seed of the population stage's random stream: same seed, same bits. Default 1.
    pub seed: u64,
    /// Population-stage evaluations at every level after the first, around the
    /// prolonged coarser optimum. Default `REFINE_BUDGET`.
    pub refine_budget: usize,
    /// SQP iterations per seed at every level after the first. Default
    /// `REFINE_ITERATIONS`.
    pub refine_iterations: usize,
    /// With a start (`OptOptions::start` or a coarser optimum), also refine
    /// from the 3-4-5 law (z = 0), as a cold run does. Default false. Measured
    /// on map.toml (README's chained-map table): it brings chained points back
    /// to the cold run's basin where the chain followed a worse branch, for
    /// about twice the refinement's evaluations.
    pub refine_345: bool,
}

/// Default `refine_budget`: 0, the SQP alone from the prolonged optimum (one
/// generation still evaluates the start). Measured on the reference case,
/// cubic 12, 24, 48: see the README's resolution table.
pub const REFINE_BUDGET: usize = 0;

/// Default `refine_iterations`: 200. Measured on the reference case, cubic
/// 12, 24, 48: 40 iterations (the first level's) stopped at 27.99 J at n = 48,
/// 1.2 % above the 27.66 J that 200 reach; the SQP then stops by itself (153).
pub const REFINE_ITERATIONS: usize = 200;

impl Default for OptSettings {
    fn default() -> Self {
        OptSettings { cmaes: CmaesSettings::default(), sqp: SqpSettings::default(), seeds: 3, seed: 1, refine_budget: REFINE_BUDGET, refine_iterations: REFINE_ITERATIONS, refine_345: false }
    }
}

/// Where the evaluations run.
#[derive(Clone, Debug, PartialEq)]
pub struct Execution {
    /// Backend of the batch evaluations. Default `auto`.
    pub backend: Backend,
    /// Arithmetic of the CPU batch. Default `None`: canonical (fused), or the
    /// GPU's when one runs.
    pub arith: Option<ArithMode>,
}

impl Default for Execution {
    fn default() -> Self {
        Execution { backend: Backend::Auto, arith: None }
    }
}

/// One optimisation: the problem, the solver settings, the execution.
#[derive(Clone, Debug, PartialEq)]
pub struct OptOptions {
    /// What is optimised (`problem.intervals`: the finest level, or the first for `Levels::Auto`).
    pub problem: CamSpec,
    /// The resolution schedule.
    pub levels: Levels,
    /// How.
    pub settings: OptSettings,
    /// Where.
    pub exec: Execution,
    /// Variables to start from (`OptResult::z` of a neighbouring point: z is
    /// stroke-relative, so it carries over to another stroke, speed or
    /// machine). Default `None`: the 3-4-5 law. With a start only the finest
    /// level runs (the start is already a finest-level optimum), and the start
    /// competes on the f64 check, so the result is never worse than it.
    pub start: Option<Vec<f64>>,
}

impl OptOptions {
    /// The defaults for moves of the given spline degree.
    pub fn new(degree: SplineDegree) -> OptOptions {
        OptOptions { problem: CamSpec::new(degree), levels: Levels::Halving, settings: OptSettings::default(), exec: Execution::default(), start: None }
    }
}

/// Where a level's search starts.
#[derive(Clone, Debug)]
enum Start {
    /// The 3-4-5 samples, `z = 0`.
    Law345,
    /// A coarser level's optimum, prolonged exactly.
    Prolonged(Profile),
    /// Given variables.
    Variables(Vec<f64>),
}

/// Iterations, evaluations and time of one stage.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Stage {
    /// `cma-es`, `sqp` or `f64 check`.
    pub name: String,
    /// Generations or iterations.
    pub iterations: usize,
    /// Points evaluated.
    pub evaluations: usize,
    /// Wall time [s].
    pub seconds: f64,
}

/// The optimal law of one spline degree and what it measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct OptResult {
    /// `cubic` or `quintic`.
    pub spline: String,
    /// Intervals per move.
    pub intervals: usize,
    /// Mains energy of the optimum on the f64 reference [J].
    pub energy_j: f64,
    /// The same on the backend that optimised (f32).
    pub energy_batch_j: f64,
    /// Peak |M_m| on the f64 reference [N m].
    pub peak_torque_nm: f64,
    /// Max tracking error on the f64 reference [rad].
    pub max_tracking_error_rad: f64,
    /// RMS phase current on the f64 reference [A].
    pub rms_current_a: f64,
    /// RMS motor torque on the f64 reference [N m].
    pub rms_torque_nm: f64,
    /// Every limit holds on the f64 reference.
    pub feasible: bool,
    /// The most violated constraint, when infeasible.
    pub violated: Option<String>,
    /// Points evaluated in all.
    pub evaluations: usize,
    /// Wall time [s].
    pub seconds: f64,
    /// Knots q_0 … q_n of each move [deg].
    pub points: Vec<Vec<f64>>,
    /// The optimum's variables (free via-points as `(q − q_345)/stroke`): a
    /// start for a neighbouring point (`OptOptions::start`).
    #[serde(skip)]
    pub z: Vec<f64>,
    /// The stages in order.
    pub stages: Vec<Stage>,
    /// The optimal law as a profile.
    #[serde(skip)]
    pub profile: Profile,
    /// Every resolution level, coarse to fine (the last is this result).
    pub levels: Vec<Level>,
}

/// One resolution level of a nested optimisation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Level {
    /// Intervals per move.
    pub intervals: usize,
    /// Mains energy of the level's optimum on the f64 reference [J].
    pub energy_j: f64,
    /// Saving against the profile's own law [%] (absent if it does not simulate).
    pub saving_pct: Option<f64>,
    /// Every limit holds.
    pub feasible: bool,
    /// Points evaluated at this level.
    pub evaluations: usize,
    /// Wall time of this level [s].
    pub seconds: f64,
}

impl Level {
    fn of(r: &OptResult, baseline_j: Option<f64>) -> Level {
        Level {
            intervals: r.intervals,
            energy_j: r.energy_j,
            saving_pct: baseline_j.map(|b| super::saving_pct(r.energy_j, b)),
            feasible: r.feasible,
            evaluations: r.evaluations,
            seconds: r.seconds,
        }
    }
}

/// The resolution schedule: which intervals per move, coarse to fine. Each
/// level starts from the previous optimum prolonged exactly, so it can only
/// improve on it; a level must therefore be a multiple of the one before.
#[derive(Clone, Debug, PartialEq)]
pub enum Levels {
    /// Halve `problem.intervals` while it stays even and at least 12, then run
    /// up from there (24 → 12, 24; 48 → 12, 24, 48; 12 → 12; 20 → 20). The default:
    /// a law finer than the paper's is never optimised from scratch.
    Halving,
    /// Exactly these, coarse to fine.
    List(Vec<usize>),
    /// From `problem.intervals`, doubling while a level improves the saving by
    /// at least `min_gain_pct` points, up to `cap` intervals.
    Auto {
        /// Most intervals per move.
        cap: usize,
        /// Least improvement of the saving that earns another doubling [% points].
        min_gain_pct: f64,
    },
}

impl Levels {
    /// `auto`'s defaults: a 0.1-point improvement buys a doubling, up to 96 intervals.
    pub const AUTO: Levels = Levels::Auto { cap: 96, min_gain_pct: 0.1 };

    /// Parse `--intervals`: `N`, `N1,N2,…` or `auto`.
    pub fn parse(s: &str) -> Result<(usize, Levels)> {
        let max = crate::law::spline::MAX_INTERVALS;
        let bad = |why: &str| crate::Error::input(format!("--intervals {s}: {why}"));
        if s.trim() == "auto" {
            return Ok((12, Levels::AUTO));
        }
        let list: Vec<usize> = s.split(',').map(|x| x.trim().parse::<usize>()).collect::<std::result::Result<_, _>>().map_err(|_| bad("expected N, a list N1,N2,… or auto"))?;
        for (i, &n) in list.iter().enumerate() {
            if n <= 3 || n > max {
                return Err(bad(&format!("{n} intervals: needs 3 < n <= {max}")));
            }
            if i > 0 && (n <= list[i - 1] || n % list[i - 1] != 0) {
                return Err(bad(&format!("{n} follows {}: each level must be a larger multiple of the one before (the coarser optimum is prolonged exactly)", list[i - 1])));
            }
        }
        match list.as_slice() {
            [] => Err(bad("no intervals")),
            [n] => Ok((*n, Levels::Halving)),
            _ => Ok((*list.last().expect("nonempty"), Levels::List(list))),
        }
    }

    /// The intervals of level `level` (0 first), or `None` when the schedule
    /// is done; `done` holds the levels run so far, `saving` maps an energy to
    /// its saving [%].
    pub fn intervals(&self, level: usize, n: usize, done: Option<&[Level]>, saving: &dyn Fn(f64) -> Option<f64>) -> Option<usize> {
        match self {
            Levels::Halving => {
                let mut chain = vec![n];
                while chain[0] % 2 == 0 && chain[0] / 2 >= 12 {
                    chain.insert(0, chain[0] / 2);
                }
                chain.get(level).copied()
            }
            Levels::List(l) => l.get(level).copied(),
            Levels::Auto { cap, min_gain_pct } => {
                if level == 0 {
                    return Some(n);
                }
                let d = done?;
                let last = d.last()?;
                if 2 * last.intervals > *cap {
                    return None;
                }
                if d.len() >= 2 {
                    let prev = &d[d.len() - 2];
                    let gain = saving(last.energy_j)? - saving(prev.energy_j)?;
                    if gain < *min_gain_pct {
                        return None;
                    }
                }
                Some(2 * last.intervals)
            }
        }
    }
}

/// Optimise every move of `profile` as a spline of the given degree.
pub fn optimize(machine: &Machine, profile: &Profile, o: &OptOptions, progress: &mut dyn FnMut(&str, f64)) -> Result<OptResult> {
    optimize_many(machine, &[(profile.clone(), o.clone())], progress)?.pop().expect("one job")
}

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
}

/// Optimise many design points of one machine. Their population stages run in
/// lockstep: each generation of every point goes into ONE batch call, so a GPU
/// is kept full; each point's result depends only on its own inputs and seed.
/// All jobs use the first job's backend and arithmetic.
pub fn optimize_many(machine: &Machine, jobs: &[(Profile, OptOptions)], progress: &mut dyn FnMut(&str, f64)) -> Result<Vec<Result<OptResult>>> {
    let with: Vec<(&Machine, Profile, OptOptions)> = jobs.iter().map(|(p, o)| (machine, p.clone(), o.clone())).collect();
    optimize_designs(&with, progress)
}

/// Optimise design points that may each have their own machine (a design
/// sweep): as `optimize_many`, their population stages share batch calls,
/// candidates of different machines side by side (`Header::machine`).
pub fn optimize_designs(jobs: &[(&Machine, Profile, OptOptions)], progress: &mut dyn FnMut(&str, f64)) -> Result<Vec<Result<OptResult>>> {
    // Each point's own f64 baseline (for the levels' savings), side by side.
    let baselines: Vec<Option<f64>> = {
        use rayon::prelude::*;
        jobs.par_iter().map(|(m, p, _)| p.build().and_then(|l| simulate(m, &l, &SimOptions::default())).ok().map(|r| r.energy_j)).collect()
    };
    optimize_designs_from(jobs, &baselines, progress)
}

/// `optimize_designs` for a caller that has simulated each job's profile on
/// the f64 reference already (`baselines[k]`: its energy, `None` if it
/// failed): a sweep's rows need the whole baseline result anyway.
pub fn optimize_designs_from(jobs: &[(&Machine, Profile, OptOptions)], baselines: &[Option<f64>], progress: &mut dyn FnMut(&str, f64)) -> Result<Vec<Result<OptResult>>> {
    assert_eq!(baselines.len(), jobs.len(), "one baseline per job");
    let mut best: Vec<Option<Result<OptResult>>> = (0..jobs.len()).map(|_| None).collect();
    for level in 0.. {
        // The jobs with a level `level`, at their intervals, started from their last optimum.
        let mut run: Vec<(usize, &Machine, Profile, OptOptions, Start)> = vec![];
        for (k, (machine, profile, o)) in jobs.iter().enumerate() {
            let prev = match &best[k] {
                None => None,
                Some(Ok(r)) => Some(r),
                Some(Err(_)) => continue,
            };
            let saving = |e: f64| baselines[k].map(|b| super::saving_pct(e, b));
            if let Some(z) = &o.start {
                // A given start is a finest-level optimum: that level alone.
                if level == 0 {
                    if matches!(o.levels, Levels::Auto { .. }) {
                        best[k] = Some(Err(crate::Error::input("a start point needs a fixed resolution (--intervals N or a list), not `auto`")));
                        continue;
                    }
                    run.push((k, machine, profile.clone(), o.clone(), Start::Variables(z.clone())));
                }
                continue;
            }
            if let Some(n) = o.levels.intervals(level, o.problem.intervals, prev.map(|r| &r.levels[..]), &saving) {
                let mut oo = o.clone();
                oo.problem.intervals = n;
                if level > 0 {
                    oo.settings.cmaes.budget = o.settings.refine_budget;
                    oo.settings.sqp.max_iter = o.settings.refine_iterations;
                }
                run.push((k, machine, profile.clone(), oo, prev.map_or(Start::Law345, |r| Start::Prolonged(r.profile.clone()))));
            }
        }
        if run.is_empty() {
            break;
        }
        let res = optimize_level(&run, progress)?;
        for ((k, ..), r) in run.iter().zip(res) {
            let k = *k;
            best[k] = Some(match (best[k].take(), r) {
                (_, Err(e)) => Err(e),
                (None, Ok(mut r)) => {
                    r.levels = vec![Level::of(&r, baselines[k])];
                    Ok(r)
                }
                (Some(prev), Ok(mut r)) => {
                    let prev = prev.expect("only jobs without errors go on");
                    let mut levels = prev.levels.clone();
                    levels.push(Level::of(&r, baselines[k]));
                    r.evaluations += prev.evaluations;
                    r.seconds += prev.seconds;
                    let mut stages = prev.stages.clone();
                    stages.append(&mut r.stages);
                    r.stages = stages;
                    r.levels = levels;
                    Ok(r)
                }
            });
        }
    }
    Ok(best.into_iter().map(|r| r.expect("every job has a result")).collect())
}

/// One resolution level of many design points: each job at its intervals,
/// started from the 3-4-5 samples or from a coarser optimum (a profile whose
/// spline moves are prolonged exactly to the job's intervals).
fn optimize_level(jobs: &[(usize, &Machine, Profile, OptOptions, Start)], progress: &mut dyn FnMut(&str, f64)) -> Result<Vec<Result<OptResult>>> {
    let Some((_, _, _, o0, _)) = jobs.first() else { return Ok(vec![]) };
    let mut ev = Evaluator::new(o0.exec.backend)?;
    if let Some(a) = o0.exec.arith {
        ev.cpu_mode = a;
    }
    let ev = Arc::new(Mutex::new(ev));
    let mut out: Vec<Option<Result<OptResult>>> = (0..jobs.len()).map(|_| None).collect();
    let mut js: Vec<(usize, Job)> = vec![];
    // The distinct machines of the jobs: candidates of one machine share lanes.
    let mut machines: Vec<&Machine> = vec![];
    for (_, m, ..) in jobs {
        if !machines.iter().any(|x| *x == *m) {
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
                Start::Variables(z) if z.len() != p.dim() => return Err(crate::Error::input(format!("the start point has {} variables, this problem {}", z.len(), p.dim()))),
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
                js.push((k, Job { start, p, mi, o: o.clone(), es, archive: vec![], used: 0, budget: o.settings.cmaes.budget, t0: Instant::now(), cma_seconds: 0.0, active: true }));
            }
        }
    }
    // Population stages, all points per batch call.
    let budget = |j: &Job| j.budget.max(j.es.lambda);
    loop {
        for (_, j) in js.iter_mut() {
            j.active &= j.used + j.es.lambda <= budget(j) && j.es.spread() > 1e-6;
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
        let laws: Vec<Result<(usize, MotionLaw)>> =
            live.iter().zip(&asks).flat_map(|(&i, a)| a.iter().map(move |z| (i, z))).map(|(i, z)| js[i].1.p.law_at(z.as_slice()).map(|l| (js[i].1.mi, l))).collect();
        // One batch preparation per machine (the first job's of that machine).
        let prepared: Vec<(&Machine, Option<&crate::sim::batch::BatchMachine>)> =
            machines.iter().enumerate().map(|(k, m)| (*m, js.iter().find(|(_, j)| j.mi == k).map(|(_, j)| j.p.batch_machine()))).collect();
        let mut results = in_order(laws, |ok| {
            let on: Vec<(usize, &MotionLaw)> = ok.iter().map(|(k, l)| (*k, l)).collect();
            ev.lock().expect("evaluator").evaluate_on(&prepared, &on)
        })
        .into_iter();
        let per: Vec<Vec<Result<SimResult>>> = asks.iter().map(|a| a.iter().map(|_| results.next().expect("one result per point")).collect()).collect();
        let dt = t.elapsed().as_secs_f64() / live.len() as f64;
        for (li, &i) in live.iter().enumerate() {
            let j = &mut js[i].1;
            j.p.evaluations.fetch_add(asks[li].len(), Ordering::Relaxed);
            let keys: Vec<RankKey> = asks[li]
                .iter()
                .zip(&per[li])
                .map(|(z, r)| match r {
                    Ok(r) if r.energy_j.is_finite() => RankKey::new(r.energy_j, violation(&j.p, &j.p.search_constraints_of(r)) + j.p.lin_violation(z)),
                    _ => RankKey::FAILED,
                })
                .collect();
            for (z, k) in asks[li].iter().zip(&keys) {
                j.archive.push((*k, z.clone()));
            }
            j.archive.sort_by(|x, y| x.0.cmp(&y.0));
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
        let total_budget: usize = js.iter().map(|(_, j)| budget(j)).sum::<usize>().max(1);
        progress("population (CMA-ES)", done as f64 / total_budget as f64);
    }
    // Refinement and the f64 check: points side by side on rayon (on a GPU
    // their batch calls take turns). Each result depends on its point only.
    progress("refinement (SQP)", 0.0);
    let gpu = ev.lock().expect("evaluator").cpu_only().is_none();
    // (On the CPU the lockstep changed nothing: map.toml chained, 25 iterations, 150.1 s with
    // it, 150.2 s without, same bits; rayon keeps both cores busy already.)
    let done: Vec<(usize, Result<OptResult>)> = if gpu && js.len() > 1 {
        // On a GPU the points' SQP iterations run in lockstep: every live
        // point's finite differences in one batch call (one thread each).
        let ls = super::lockstep::Lockstep::new(js.len(), ev.clone());
        for (_, j) in js.iter_mut() {
            j.p.lockstep = Some(ls.clone());
        }
        std::thread::scope(|s| {
            let handles: Vec<_> = js
                .into_iter()
                .map(|(k, j)| {
                    let part = super::lockstep::Participant(ls.clone());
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
    Ok(out.into_iter().map(|r| r.expect("every job has a result")).collect())
}

fn finish(j: Job) -> Result<OptResult> {
    let Job { start, p, o, es, archive, used, t0, cma_seconds, .. } = j;
    let machine = &p.machine;
    let n = p.dim();
    let z0: Vec<f64> = start.as_ref().map_or_else(|| vec![0.0; n], |s| s.as_slice().to_vec());
    let mut stages = vec![Stage { name: "cma-es".into(), iterations: es.generation, evaluations: used, seconds: cma_seconds }];
    // Best distinct points (∞-distance above 1 % of a stroke) go on to SQP.
    let distinct = |seeds: &[Vec<f64>], z: &[f64]| seeds.iter().all(|s| s.iter().zip(z).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) > 0.01);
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
    stages.push(Stage {
        name: "sqp".into(),
        iterations: refined.iter().map(|r| r.iterations).max().unwrap_or(0),
        evaluations: p.evaluations.load(Ordering::Relaxed) - before,
        seconds: t.elapsed().as_secs_f64(),
    });
    // Winner: feasible first, then energy (the CMA-ES best competes too).
    let mut cands: Vec<(RankKey, Vec<f64>)> = refined.iter().map(|r| (RankKey::new(r.f, r.violation.max(0.0) - 1e-6), r.x.clone())).collect();
    if let Some((k, z)) = archive.first() {
        cands.push((*k, z.as_slice().to_vec()));
    }
    cands.sort_by(|x, y| x.0.cmp(&y.0));
    // The f64 check runs the law as its profile file will give it back. A
    // coarser optimum, prolonged exactly, is checked too: the finer level then
    // never ends worse on the f64 reference (f32 ranking can err by ~1e-5).
    let t = Instant::now();
    let mut checked = checked_in_rank_order(&cands, |z| f64_check(machine, &p, z), |c| c.feasible)?;
    if start.is_some() && checked.iter().all(|c| c.z != z0) {
        checked.push(f64_check(machine, &p, &z0)?);
    }
    stages.push(Stage { name: "f64 check".into(), iterations: 1, evaluations: checked.len(), seconds: t.elapsed().as_secs_f64() });
    checked.sort_by(|a, b| RankKey::new(a.r.energy_j, (!a.feasible) as u8 as f64).cmp(&RankKey::new(b.r.energy_j, (!b.feasible) as u8 as f64)));
    let F64Check { z, prof, r, feasible, violated } = checked.swap_remove(0);
    let zv = DVector::from_column_slice(&z);
    let batch = p.simulate(std::slice::from_ref(&zv)).pop().expect("one")?;
    let points = p.points_deg(&z)?;
    if let Some(n) = p.notice() {
        eprintln!("{n}");
    }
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
        violated,
        evaluations: p.evaluations.load(Ordering::Relaxed),
        seconds: t0.elapsed().as_secs_f64(),
        points,
        z,
        stages,
        profile: prof,
        levels: vec![],
    })
}

/// The winner `cands[0]` checked on f64 and, where it fails there, the
/// f32-feasible runners-up in rank order up to the first that holds. The f32
/// peak torque can sit ~1e-3 below the f64 one where the current saturates:
/// a winner over the limit on f64 by 0.12 % was seen (1000 rpm / 66.7° of the
/// map) beside feasible runners-up.
fn checked_in_rank_order<T>(cands: &[(RankKey, Vec<f64>)], mut check: impl FnMut(&[f64]) -> Result<T>, holds: impl Fn(&T) -> bool) -> Result<Vec<T>> {
    let mut out: Vec<T> = vec![];
    for (i, (k, z)) in cands.iter().enumerate() {
        if i > 0 && k.infeasible {
            continue;
        }
        out.push(check(z)?);
        if holds(out.last().expect("pushed")) {
            break;
        }
    }
    Ok(out)
}

/// A point simulated on the f64 reference as its profile file gives it back.
struct F64Check {
    z: Vec<f64>,
    prof: Profile,
    r: SimResult,
    feasible: bool,
    violated: Option<String>,
}

fn f64_check(machine: &Machine, p: &CamProblem, z: &[f64]) -> Result<F64Check> {
    let prof = p.profile_at(z);
    let law = prof.build()?;
    let r = simulate(machine, &law, &SimOptions::default())?;
    let c = p.constraints_of(&r);
    let worst = c.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, v)| (i, *v));
    let lin = p.lin_violation(&DVector::from_column_slice(z));
    let mut feasible = worst.is_none_or(|(_, v)| v <= 1e-6) && lin <= 1e-9;
    let mut violated = if feasible {
        None
    } else {
        Some(match worst {
            Some((i, v)) if v > 1e-6 => format!("{} (exceeded by {:.3} %)", p.constraint_name(i), 100.0 * v),
            _ => format!("the profile's kinematic limits or position bounds (violated by {lin:.3e})"),
        })
    };
    // A law the machine does not follow is no result, whatever its energy.
    if let Some(why) = p.limits.untracked(&law, &r) {
        feasible = false;
        violated.get_or_insert(why);
    }
    Ok(F64Check { z: z.to_vec(), prof, r, feasible, violated })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only the winner is checked when it holds; otherwise the f32-feasible
    /// runners-up in rank order, up to the first that holds.
    #[test]
    fn runners_up_are_checked_on_f64_only_when_the_winner_fails_there() {
        let key = |infeasible: bool, v: f64| RankKey { infeasible, value: v };
        let cands: Vec<(RankKey, Vec<f64>)> = vec![(key(false, 1.0), vec![0.0]), (key(false, 2.0), vec![1.0]), (key(true, 0.5), vec![2.0]), (key(false, 3.0), vec![3.0]), (key(false, 4.0), vec![4.0])];
        let run = |holds_on_f64: &[f64]| {
            let mut seen = vec![];
            let out = checked_in_rank_order(
                &cands,
                |z| {
                    seen.push(z[0]);
                    Ok((z[0], holds_on_f64.contains(&z[0])))
                },
                |c| c.1,
            )
            .unwrap();
            assert_eq!(out.iter().map(|c| c.0).collect::<Vec<_>>(), seen);
            seen
        };
        assert_eq!(run(&[0.0, 1.0, 3.0]), vec![0.0], "a winner that holds is checked alone");
        assert_eq!(run(&[1.0, 3.0]), vec![0.0, 1.0], "the first runner-up that holds ends the checks");
        assert_eq!(run(&[2.0, 3.0]), vec![0.0, 1.0, 3.0], "an f32-infeasible runner-up is skipped");
        assert_eq!(run(&[]), vec![0.0, 1.0, 3.0, 4.0], "none holds: every f32-feasible one is checked");
    }
}
