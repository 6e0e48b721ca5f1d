//! The optimisation pipeline: CMA-ES on the batched evaluator, the best
//! distinct points refined side by side by SQP, the winner checked on the f64
//! reference.

mod level;
mod levels;
mod options;
mod verify;

pub use levels::Levels;
pub use options::*;

use crate::error::Result;
use crate::law::Profile;
use crate::machine::Machine;
use crate::observe::Observer;
use crate::sim::{simulate, SimOptions};
use level::optimize_level;

/// Optimise every move of `profile` as a spline of the given degree.
pub fn optimize(machine: &Machine, profile: &Profile, o: &OptOptions, obs: &mut dyn Observer) -> Result<OptResult> {
    optimize_many(machine, &[(profile.clone(), o.clone())], obs)?.pop().expect("one job")
}

/// Optimise many design points of one machine. Their population stages run in
/// lockstep: each generation of every point goes into ONE batch call, so a GPU
/// is kept full; each point's result depends only on its own inputs and seed.
/// All jobs use the first job's backend and arithmetic.
pub fn optimize_many(machine: &Machine, jobs: &[(Profile, OptOptions)], obs: &mut dyn Observer) -> Result<Vec<Result<OptResult>>> {
    let with: Vec<(&Machine, Profile, OptOptions)> = jobs.iter().map(|(p, o)| (machine, p.clone(), o.clone())).collect();
    optimize_designs(&with, obs)
}

/// Optimise design points that may each have their own machine (a design
/// sweep): as `optimize_many`, their population stages share batch calls,
/// candidates of different machines side by side (`Header::machine`).
pub fn optimize_designs(jobs: &[(&Machine, Profile, OptOptions)], obs: &mut dyn Observer) -> Result<Vec<Result<OptResult>>> {
    // Each point's own f64 baseline (for the levels' savings), side by side.
    let baselines: Vec<Option<f64>> = {
        use rayon::prelude::*;
        jobs.par_iter().map(|(m, p, _)| p.build().and_then(|l| simulate(m, &l, &SimOptions::default())).ok().map(|r| r.energy_j)).collect()
    };
    optimize_designs_from(jobs, &baselines, obs)
}

/// `optimize_designs` for a caller that has simulated each job's profile on
/// the f64 reference already (`baselines[k]`: its energy, `None` if it
/// failed): a sweep's rows need the whole baseline result anyway.
pub fn optimize_designs_from(
    jobs: &[(&Machine, Profile, OptOptions)],
    baselines: &[Option<f64>],
    obs: &mut dyn Observer,
) -> Result<Vec<Result<OptResult>>> {
    assert_eq!(baselines.len(), jobs.len(), "one baseline per job");
    for (_, _, o) in jobs {
        o.settings.validate()?;
    }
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
            let saving = |e: f64| baselines[k].map(|b| crate::opt::saving_pct(e, b));
            if let Some(z) = &o.start {
                // A given start is a finest-level optimum: that level alone.
                if level == 0 {
                    if matches!(o.levels, Levels::Auto { .. }) {
                        best[k] = Some(Err(crate::Error::input(
                            "a start point needs a fixed resolution (setting `intervals` N or a list), not `auto`",
                        )));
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
        let res = optimize_level(&run, obs)?;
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
    for (k, r) in best.iter_mut().enumerate() {
        if let Some(Ok(r)) = r {
            let saving = |e: f64| baselines[k].map(|b| crate::opt::saving_pct(e, b));
            r.levels_stop = jobs[k].2.levels.stop_reason(&r.levels, &saving);
        }
    }
    Ok(best.into_iter().map(|r| r.expect("every job has a result")).collect())
}
