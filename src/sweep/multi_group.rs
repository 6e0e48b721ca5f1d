//! The points of a sweep over a machine of several axes on one bus (model
//! §8): each point's baseline (the profiles' laws at the file's phases) on
//! the f64 reference and, for `optimize`, the joint optimum of every axis's
//! law and free phase (`opt::multi`). Points run one after another, each
//! with both cores.

use super::chain::Chained;
use super::{integrity, Action, AxisLaw, Point, Row, RowWithLaws, Sweep};
use crate::error::Result;
use crate::observe::Observer;
use crate::opt::multi::{optimize_multi, MultiOptions, MultiPick};
use crate::sim::multi::{simulate_multi, MultiResult};
use crate::sim::{Execution, SimOptions};

/// The row's figures of a machine result: the largest of the axes' peak
/// torque, tracking error and RMS torque.
fn worst(r: &MultiResult) -> (f64, f64, f64) {
    r.axes
        .iter()
        .fold((0.0f64, 0.0f64, 0.0f64), |(t, e, q), a| (t.max(a.peak_torque_nm), e.max(a.max_tracking_error_rad), q.max(a.rms_torque_nm)))
}

/// The group's rows, each with its law files (name, text).
/// A chained point (`starts`) starts its joint search from its neighbour's
/// optimum too, and checks that optimum on its own machine.
pub(super) fn run_group(
    sw: &Sweep,
    group: &[Point],
    starts: &[Option<Chained>],
    exec: &Execution,
    obs: &mut dyn Observer,
) -> Result<Vec<RowWithLaws>> {
    let mut out = vec![];
    for (k, p) in group.iter().enumerate() {
        let t0 = std::time::Instant::now();
        let mut row = Row::blank(p);
        let mut files = vec![];
        let m = sw.multi_of(p).expect("a machine sweep").clone().with_rpm(p.rpm);
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                row.reason = Some(format!("baseline: {e}"));
                out.push((row, files));
                continue;
            }
        };
        let limits: Vec<_> = m.axes.iter().map(|a| sw.limits.on(&a.machine)).collect();
        let grid_limit_w = sw.limits.grid_power_kw.map(|k| k * 1e3);
        match simulate_multi(&m, &SimOptions::default()) {
            Err(e) => row.reason = Some(format!("baseline: {e}")),
            Ok(b) => {
                let laws = m.laws()?;
                let mut why: Vec<String> = vec![];
                for (a, ax) in b.axes.iter().enumerate() {
                    why.extend(limits[a].verdict(&laws[a], &ax.alone).violations.into_iter().map(|v| format!("axis `{}`: {v}", ax.name)));
                }
                if let Some(l) = grid_limit_w.filter(|l| b.peak_grid_power_w > *l * (1.0 + crate::opt::limits::LIMIT_REL_TOL)) {
                    why.push(format!("peak mains power {:.1} W exceeds the limit {l:.1} W", b.peak_grid_power_w));
                }
                let (pt, tr, rms) = worst(&b);
                row.baseline_energy_j = Some(b.energy_j);
                row.baseline_peak_torque_nm = Some(pt);
                row.baseline_feasible = Some(why.is_empty());
                row.baseline_peak_grid_power_w = Some(b.peak_grid_power_w);
                row.feasible = why.is_empty();
                row.reason = why.first().map(|w| format!("baseline: {w}"));
                row.max_tracking_error_rad = Some(tr);
                row.rms_torque_nm = Some(rms);
                row.peak_grid_power_w = Some(b.peak_grid_power_w);
                row.brake_j = Some(b.brake_j);
                row.separate_bus_energy_j = Some(b.separate_bus_energy_j);
            }
        }
        if sw.action == Action::Optimize && row.baseline_energy_j.is_some() {
            obs.progress("optimize", 0.0);
            let mut o = MultiOptions::new(&m);
            o.spline = Some(p.spline);
            let (intervals, levels) = crate::opt::run::Levels::parse(&p.intervals.to_string())?;
            o.intervals = intervals;
            o.levels = levels;
            o.limits = limits;
            o.grid_limit_w = grid_limit_w;
            o.alone_budget = sw.budget;
            if let Some(c) = starts.get(k).and_then(Option::as_ref) {
                o.warm = Some(c.z.clone());
                row.chained_from = Some(c.from);
            }
            // Each point its own stream: results do not depend on grouping or shards.
            o.settings.seed = sw.seed.wrapping_mul(1_000_003).wrapping_add(p.index as u64);
            o.exec = exec.clone();
            match optimize_multi(&m, &o, obs) {
                Err(e) => {
                    row.feasible = false;
                    row.reason = Some(format!("optimisation failed: {e}"));
                }
                Ok(r) => {
                    files = laws_of(sw, &m, &r.best, &mut row);
                    let b = &r.best.result;
                    let (pt, tr, rms) = worst(b);
                    row.energy_j = Some(b.energy_j);
                    row.saving_pct = row.baseline_energy_j.map(|x| crate::opt::saving_pct(b.energy_j, x));
                    row.peak_torque_nm = Some(pt);
                    row.max_tracking_error_rad = Some(tr);
                    row.rms_torque_nm = Some(rms);
                    row.peak_grid_power_w = Some(b.peak_grid_power_w);
                    row.brake_j = Some(b.brake_j);
                    row.separate_bus_energy_j = Some(b.separate_bus_energy_j);
                    row.feasible = r.best.feasible;
                    row.reason = r.best.violated.first().cloned();
                    row.evaluations = r.stages.iter().map(|s| s.evaluations).sum();
                    // The next point of a chain starts from these variables.
                    row.variables = r.best.x.clone();
                    // A neighbour's optimum that breaks a limit here does not bind this point.
                    if let (Some(c), Some(ch)) =
                        (starts.get(k).and_then(Option::as_ref), r.candidates.iter().find(|c| c.label == "chained"))
                    {
                        if !ch.feasible {
                            row.chain_note = Some(format!(
                                "the optimum of point {} breaks a limit on this machine ({}): this point may cost more",
                                c.from,
                                ch.violated.first().cloned().unwrap_or_default()
                            ));
                        }
                    }
                }
            }
        }
        row.seconds = t0.elapsed().as_secs_f64();
        out.push((row, files));
    }
    Ok(out)
}

/// The optimum's files: each axis's law `laws/NNNNNN-<axis>.toml` and the
/// machine file `laws/NNNNNN-machine.toml` naming them (the axes' machine
/// files by absolute path), each checksummed in the row.
fn laws_of(sw: &Sweep, m: &crate::multi::MultiAxis, best: &MultiPick, row: &mut Row) -> Vec<(String, String)> {
    let mut files = vec![];
    let mut names = vec![];
    let mut opt = m.clone();
    for (a, (ax, prof)) in m.axes.iter().zip(&best.profiles).enumerate() {
        let rel = format!("{:06}-{}.toml", row.index, ax.name);
        let text = crate::report::profile_toml(prof, &format!("sweep {} point {}: axis {}", sw.name, row.index, ax.name));
        let phase = best.result.axes[a].phase_deg;
        row.axis_laws.push(AxisLaw {
            axis: ax.name.clone(),
            phase_deg: phase,
            file: format!("laws/{rel}"),
            checksum: integrity::sha256(&text),
        });
        files.push((format!("laws/{rel}"), text));
        let mf = ax.files.as_ref().map(|f| f.0.canonicalize().unwrap_or_else(|_| f.0.clone()).display().to_string()).unwrap_or_default();
        names.push((mf, rel));
        opt.axes[a].phase_deg = phase;
    }
    let name = format!("laws/{:06}-machine.toml", row.index);
    let text = opt.to_toml(&format!("sweep {} point {}: {}", sw.name, row.index, row.key), &names);
    row.law_checksum = Some(integrity::sha256(&text));
    row.law_file = Some(name.clone());
    files.push((name, text));
    files
}
