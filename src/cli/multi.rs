//! Commands on a machine of several axes on one bus (a machine file with
//! `[[axis]]` tables): `simulate`, `optimize`, `bound`.

use super::args::*;
use super::out::{diag, out, outln};
use ecocam::multi::MultiAxis;
use ecocam::report;
use ecocam::sim::multi::simulate_multi;
use ecocam::sim::{Backend, Evaluator, Execution, SimOptions};
use ecocam::{Error, Result};
use std::path::Path;

/// The machine file `path` if it describes several axes.
pub fn multi_axis(path: Option<&Path>) -> Result<Option<MultiAxis>> {
    let Some(p) = path else { return Ok(None) };
    let text = ecocam::config::read(p)?;
    if !ecocam::multi::is_multi_axis(&text) {
        return Ok(None);
    }
    let m = MultiAxis::from_file(p)?;
    // A note once per machine: the axes that share it named together.
    let mut seen: Vec<usize> = vec![];
    for (i, a) in m.axes.iter().enumerate() {
        if seen.contains(&i) {
            continue;
        }
        let same: Vec<usize> = (i..m.axes.len()).filter(|&j| m.axes[j].machine == a.machine).collect();
        let names: Vec<String> = same.iter().map(|&j| format!("`{}`", m.axes[j].name)).collect();
        let who = if names.len() == 1 { format!("axis {}", names[0]) } else { format!("axes {}", names.join(", ")) };
        for n in a.machine.tuning_notes() {
            diag!("ecocam: {who}: {n}");
        }
        seen.extend(same);
    }
    Ok(Some(m))
}

/// The case flags a machine of several axes takes: `--rpm` (one master);
/// `--profile` and `--stroke-deg` belong to one axis.
pub fn multi_case(m: MultiAxis, c: &CaseArgs) -> Result<MultiAxis> {
    if c.profile.is_some() {
        return Err(Error::input("--profile: a machine of several axes names each axis's profile in its [[axis]] tables"));
    }
    if c.stroke_deg.is_some() {
        return Err(Error::input(
            "--stroke-deg: applies to a one-axis machine; a machine of several axes takes each axis's strokes from its profile",
        ));
    }
    match c.rpm {
        Some(r) => m.with_rpm(r),
        None => Ok(m),
    }
}

pub fn run_simulate(a: &SimulateArgs, exec: &Execution, m: MultiAxis) -> Result<()> {
    let m = multi_case(m, &a.case)?;
    if a.law.is_some() || a.intervals.is_some() {
        return Err(Error::input("--law, --intervals: a machine of several axes runs each axis's profile as its file says"));
    }
    let label = format!("machine {} ({} axes)", a.case.machine.as_ref().map_or(String::new(), |p| p.display().to_string()), m.axes.len());
    if let Some(dir) = &a.out {
        ecocam::files::ensure_writable_folder(dir)?;
    }
    // Each axis's limits: its motor's, with the limit flags over them.
    let mut limits: Vec<ecocam::opt::limits::Limits> =
        m.axes.iter().map(|ax| ecocam::opt::limits::Limits::of_machine(&ax.machine)).collect();
    for l in &mut limits {
        a.limits.apply(l)?;
    }
    let laws = m.laws()?;
    let (mut r, backend) = if a.backend == Backend::Reference {
        (simulate_multi(&m, &SimOptions { trace: a.out.is_some() })?, "reference".to_string())
    } else {
        let mut ev = Evaluator::open(&Execution { backend: a.backend, ..exec.clone() })?;
        let r = ev.evaluate_multi(&m);
        for n in ev.take_notices() {
            diag!("ecocam: {n}");
        }
        let mut r = r?;
        if a.out.is_some() {
            // The batch kernels keep no trace: the plots and CSV come from the f64 reference.
            let t = simulate_multi(&m, &SimOptions { trace: true })?;
            r.trace = t.trace;
            for (x, y) in r.axes.iter_mut().zip(t.axes) {
                x.alone.trace = y.alone.trace;
            }
        }
        (r, ev.active().to_string())
    };
    let verdict = ecocam::opt::limits::judge_multi(&limits, &laws, &[], None, &mut r);
    let rep = report::multi::MultiReport::new(&m, &r, &backend, &label, &verdict);
    let json = serde_json::to_string_pretty(&rep).expect("json");
    if a.json {
        outln!("{json}");
    } else {
        out!("{}", report::multi::summary(&format!("ecocam simulate: {label} [backend {backend}]"), &m, &r));
        out!("{}", report::multi::verdict_text(&verdict));
    }
    if let Some(dir) = &a.out {
        let files = report::multi::write_simulation(dir, &m, &r, &json)?;
        if !a.json {
            for f in files {
                outln!("wrote {}", f.display());
            }
        }
    }
    Ok(())
}

pub fn run_optimize(a: &OptimizeArgs, exec: &Execution, m: MultiAxis) -> Result<()> {
    use super::single::positive;
    use ecocam::opt::multi::{optimize_multi, MultiOptions};
    let m = multi_case(m, &a.case)?;
    if let Some(dir) = &a.out {
        ecocam::files::ensure_writable_folder(dir)?;
    }
    let mut o = MultiOptions::new(&m);
    o.spline = match a.spline {
        None => None,
        Some(SplineArg::Cubic) => Some(ecocam::law::SplineDegree::Cubic),
        Some(SplineArg::Quintic) => Some(ecocam::law::SplineDegree::Quintic),
        Some(SplineArg::Both) => return Err(Error::input("--spline both: a machine of several axes is optimised with one degree for every move (cubic or quintic), or without --spline as its profiles say")),
    };
    let (intervals, levels) = ecocam::opt::run::Levels::parse(&a.intervals)?;
    if o.spline.is_none() && a.intervals != "12" {
        return Err(Error::input(format!(
            "--intervals {}: applies with --spline; without it each spline move keeps its profile's intervals",
            a.intervals
        )));
    }
    o.intervals = intervals;
    o.levels = levels;
    for l in &mut o.limits {
        a.limits.apply(l)?;
    }
    o.grid_limit_w = positive("--grid-power-limit-kw", a.grid_power_limit_kw)?.map(|k| k * 1e3);
    o.settings.seed = a.seed;
    o.alone_budget = a.budget.unwrap_or(o.alone_budget);
    o.settings.sqp.max_iter = a.sqp_iterations;
    o.settings.refine_budget = a.refine_budget;
    o.settings.refine_iterations = a.refine_iterations;
    o.exec = Execution { backend: a.backend, ..exec.clone() };
    let label = format!("machine {} ({} axes)", a.case.machine.as_ref().map_or(String::new(), |p| p.display().to_string()), m.axes.len());
    let mut term = super::out::Term::new("machine", a.json);
    let r = optimize_multi(&m, &o, &mut term)?;
    term.finish();
    let mut rep = report::multi::OptimizeReport::new(&label, &r, o.grid_limit_w);
    // The bound beside the result; one that cannot be computed costs the comparison only.
    let limits: Vec<f64> = o.limits.iter().map(|l| l.torque_nm).collect();
    match ecocam::opt::multi::multi_bound(&m, &limits, &ecocam::opt::bound::BoundSettings::default()) {
        Ok(b) if b.reason.is_none() => rep = rep.with_bound(b.ideal_bound_j),
        Ok(b) => diag!("ecocam: no ideal-tracking bound for this machine ({})", b.reason.unwrap_or_default()),
        Err(e) => diag!("ecocam: no ideal-tracking bound for this machine ({e})"),
    }
    let json = serde_json::to_string_pretty(&rep).expect("json");
    if a.json {
        outln!("{json}");
    } else {
        out!("{}", report::multi::optimize_table(&format!("ecocam optimize: {label}"), &r));
        if let Some(line) = rep.bound_text() {
            outln!("{line}");
        }
    }
    if let Some(dir) = &a.out {
        let files = report::multi::write_optimization(dir, &m, &r, &json)?;
        if !a.json {
            for f in files {
                outln!("wrote {}", f.display());
            }
        }
    }
    // No candidate holds every limit: the best of them is reported, never as a success.
    if !r.best.feasible {
        return Err(Error::Infeasible(format!(
            "NOT FEASIBLE: no candidate of the machine holds every limit; the best ({}) breaks {}",
            r.best.label,
            r.best.violated.join("; ")
        )));
    }
    Ok(())
}

pub fn run_bound(a: &BoundArgs, m: MultiAxis) -> Result<()> {
    use ecocam::opt::bound::BoundSettings;
    let m = multi_case(m, &a.case)?;
    if a.law.is_some() {
        return Err(Error::input("--law: a machine of several axes is bounded on its axes' own profiles"));
    }
    let limit = super::single::positive("--torque-limit-nm", a.torque_limit)?;
    let limits: Vec<f64> = m.axes.iter().map(|x| limit.unwrap_or(x.machine.motor.m_max)).collect();
    let settings = BoundSettings { levels: a.discretisation.clone(), ..BoundSettings::default() };
    let b = ecocam::opt::multi::multi_bound(&m, &limits, &settings)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&b).expect("json"));
    } else {
        outln!("ecocam bound: machine {} ({} axes), ideal-tracking model (each law followed exactly)", m.name, m.axes.len());
        for x in &b.axes {
            outln!("  {:<12} bound {:>10.4} J   its profile's law {:>10.4} J", x.name, x.ideal_bound_j, x.ideal_baseline_j);
        }
        outln!("machine: any laws and phases >= {:.4} J on that model (the sum of the axes' bounds: the shared bus only saves what a brake would burn); the profiles' laws {:.4} J", b.ideal_bound_j, b.ideal_baseline_j);
        if let Some(r) = &b.reason {
            outln!("NOT A BOUND: {r}");
        }
    }
    match b.reason {
        Some(r) => Err(Error::Infeasible(format!("the ideal-tracking bound is not a bound: {r}"))),
        None => Ok(()),
    }
}
