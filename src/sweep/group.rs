//! The work of a group of sweep points: each point's baseline on the f64
//! reference and, for an `optimize` sweep, its optimum (the group's
//! population stages share batch calls).

use super::chain::Chained;
use super::integrity;
use super::{Action, Point, Row, RowWithLaws, Sweep};
use crate::error::{Error, Result};
use crate::law::{Profile, SegmentSpec};
use crate::observe::Observer;
use crate::opt::cam::Limits;
use crate::opt::run::{optimize_designs_from, OptOptions};
use crate::sim::{simulate, Backend, Execution, SimOptions};

/// The arithmetic the sweep's evaluations will run in, for the fingerprint.
pub fn arith_of(sw: &Sweep, exec: &Execution) -> Result<String> {
    if sw.action == Action::Simulate || exec.backend == Backend::Reference {
        return Ok("f64 reference".into());
    }
    let ev = crate::sim::Evaluator::open(exec)?;
    let m = ev.cpu_mode;
    Ok(format!(
        "f32 {}{}, kernel {}",
        if m.fused_fma { "fused" } else { "unfused" },
        if m.flush_denormals { "+ftz" } else { "" },
        crate::sim::batch::KERNEL_REVISION
    ))
}

/// The profile of a point: base profile at its speed, stroke and dwell.
pub fn point_profile(base: &Profile, p: &Point) -> Result<Profile> {
    let mut prof = base.clone().with_rpm(p.rpm)?;
    if let Some(s) = p.stroke_deg {
        prof = prof.with_stroke(s)?;
    }
    if let Some(d) = p.dwell_deg {
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::input(format!("dwell_deg {d}: must be > 0")));
        }
        for seg in &mut prof.segments {
            if let SegmentSpec::Dwell = seg.spec {
                seg.master_deg = d;
            }
        }
    }
    Ok(prof)
}

/// Baselines and optima of a group of points; each row with its law files
/// (name in the output folder, text).
pub(super) fn run_group(
    sw: &Sweep,
    group: &[Point],
    starts: &[Option<Chained>],
    exec: &Execution,
    obs: &mut dyn Observer,
) -> Result<Vec<RowWithLaws>> {
    if sw.multi.is_some() {
        return super::multi_group::run_group(sw, group, starts, exec, obs);
    }
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let machines: Vec<&crate::machine::Machine> = group.iter().map(|p| sw.machine_of(p)).collect();
    let limits: Vec<Limits> = group.iter().map(|p| sw.limits_of(p)).collect();
    let profiles: Vec<Result<Profile>> = group.iter().map(|p| point_profile(&sw.profile, p)).collect();
    // Baselines (the base profile's laws) on the f64 reference, each on its point's machine.
    let base: Vec<Result<crate::sim::SimResult>> = profiles
        .par_iter()
        .zip(&machines)
        .map(|(p, m)| p.as_ref().map_err(|e| e.clone()).and_then(|p| simulate(m, &p.build()?, &SimOptions::default())))
        .collect();
    let mut rows: Vec<Row> = group
        .iter()
        .zip(&base)
        .enumerate()
        .map(|(k, (p, b))| {
            let limit = &limits[k];
            let (be, bp, bf, reason) = match (b, &profiles[k]) {
                (Ok(b), Ok(prof)) => {
                    let v = prof.build().map(|l| limit.verdict(&l, b));
                    let why = match &v {
                        Ok(v) => v.violated().map(|u| format!("3-4-5 law: {u}")),
                        Err(e) => Some(format!("baseline: {e}")),
                    };
                    (Some(b.energy_j), Some(b.peak_torque_nm), Some(why.is_none()), why)
                }
                (Err(e), _) | (_, Err(e)) => (None, None, None, Some(format!("baseline: {e}"))),
            };
            Row {
                baseline_energy_j: be,
                baseline_peak_torque_nm: bp,
                baseline_feasible: bf,
                rms_torque_nm: b.as_ref().ok().map(|b| b.rms_torque_nm),
                feasible: bf.unwrap_or(false),
                reason,
                ..Row::blank(p)
            }
        })
        .collect();
    let mut laws: Vec<Vec<(String, String)>> = vec![vec![]; group.len()];
    if sw.action == Action::Optimize {
        obs.progress("optimize", 0.0);
        let mut jobs = vec![];
        let mut baselines = vec![];
        let mut which = vec![];
        for (k, (p, prof)) in group.iter().zip(&profiles).enumerate() {
            if let Ok(prof) = prof {
                let mut oo = OptOptions::new(p.spline);
                oo.problem.intervals = p.intervals;
                oo.problem.limits = Some(limits[k]);
                oo.exec = exec.clone();
                oo.settings.cmaes.budget = sw.budget;
                // Each point its own stream: results do not depend on grouping or shards.
                oo.settings.seed = sw.seed.wrapping_mul(1_000_003).wrapping_add(p.index as u64);
                if let (Some(c), Some(st)) = (&sw.chain, &starts[k]) {
                    oo.settings.cmaes.budget = c.budget;
                    oo.settings.sqp.max_iter = c.iterations;
                    oo.settings.sqp.infeasible_iter = c.infeasible_iterations;
                    oo.settings.seeds = c.seeds;
                    oo.settings.refine_345 = c.refine_345;
                    oo.settings.cmaes.broken_start_budget = c.broken_start_budget;
                    oo.start = Some(st.z.clone());
                    rows[k].chained_from = Some(st.from);
                }
                jobs.push((machines[k], prof.clone(), oo));
                baselines.push(rows[k].baseline_energy_j);
                which.push(k);
            }
        }
        let res = optimize_designs_from(&jobs, &baselines, obs)?;
        for (k, r) in which.into_iter().zip(res) {
            let row = &mut rows[k];
            row.evaluations = 0;
            match r {
                Err(e) => {
                    row.feasible = false;
                    row.reason = Some(format!("optimisation failed: {e}"));
                }
                Ok(r) => {
                    let name = format!("laws/{:06}-{}.toml", row.index, r.spline);
                    let law_text = crate::report::profile_toml(&r.profile, &format!("sweep point {}: {}", row.index, row.key));
                    row.law_checksum = Some(integrity::sha256(&law_text));
                    laws[k] = vec![(name.clone(), law_text)];
                    row.energy_j = Some(r.energy_j);
                    row.saving_pct = row.baseline_energy_j.map(|b| crate::opt::saving_pct(r.energy_j, b));
                    row.peak_torque_nm = Some(r.peak_torque_nm);
                    row.max_tracking_error_rad = Some(r.max_tracking_error_rad);
                    row.rms_torque_nm = Some(r.rms_torque_nm);
                    row.feasible = r.feasible;
                    row.reason = r.violated.clone();
                    row.evaluations = r.evaluations;
                    row.law_file = Some(name);
                    if sw.chain.is_some() {
                        row.variables = Some(r.z.clone());
                    }
                }
            }
        }
    }
    let dt = t0.elapsed().as_secs_f64() / group.len().max(1) as f64;
    rows.iter_mut().for_each(|r| r.seconds = dt);
    Ok(rows.into_iter().zip(laws).collect())
}
