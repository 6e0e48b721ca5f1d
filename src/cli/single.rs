//! One-axis commands: `simulate`, `optimize`, `bound`, `doctor`, `sweep`
//! and `merge` as thin layers over the library.

use super::args::*;
use super::out::{diag, out, outln, Term};
use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::report;
use ecocam::sim::{simulate, Backend, Evaluator, Execution, SimOptions};
use ecocam::{Error, Result};
use std::path::PathBuf;

pub struct Case {
    pub machine: Machine,
    pub profile: Profile,
    pub label: String,
}

pub fn load_case(a: &CaseArgs) -> Result<Case> {
    let machine = match &a.machine {
        Some(p) => Machine::from_file(p)?,
        None => Machine::reference(),
    };
    for n in machine.tuning_notes() {
        diag!("ecocam: {n}");
    }
    let mut profile = match &a.profile {
        Some(p) => Profile::from_file(p)?,
        None => Profile::reference(),
    };
    if let Some(r) = a.rpm {
        profile = profile.with_rpm(r)?;
    }
    if let Some(s) = a.stroke_deg {
        profile = profile.with_stroke(s)?;
    }
    let label = match (&a.machine, &a.profile) {
        (None, None) => "reference case (embedded default; the mechanism is a reconstruction)".to_string(),
        (m, p) => format!(
            "machine {}, profile {}",
            m.as_ref().map_or("reference".into(), |p| p.display().to_string()),
            p.as_ref().map_or("reference".into(), |p| p.display().to_string())
        ),
    };
    Ok(Case { machine, profile, label })
}

pub fn run_simulate(a: &SimulateArgs, exec: &Execution) -> Result<()> {
    if let Some(m) = super::multi::multi_axis(a.case.machine.as_deref())? {
        return super::multi::run_simulate(a, exec, m);
    }
    let mut case = load_case(&a.case)?;
    if let Some(l) = &a.law {
        let mut spec = LawSpec::parse(l).ok_or_else(|| Error::input(format!("--law {l}: unknown law; use one of {}", LawSpec::NAMES)))?;
        if let LawSpec::Spline { intervals, .. } = &mut spec {
            *intervals = a.intervals.unwrap_or(ecocam::law::profile::DEFAULT_INTERVALS);
        } else if let Some(n) = a.intervals {
            return Err(Error::input(format!(
                "--intervals {n}: applies to the splines of --law cubic-spline or quintic-spline, not to --law {l}"
            )));
        }
        case.profile = case.profile.with_law(&spec);
    }
    if a.law.is_none() {
        if let Some(n) = a.intervals {
            return Err(Error::input(format!(
                "--intervals {n}: without --law the profile's own laws run (their intervals are set in the profile); pass --law cubic-spline or quintic-spline with it"
            )));
        }
    }
    let law = case.profile.build()?;
    if let Some(dir) = &a.out {
        ecocam::files::ensure_writable_folder(dir)?;
    }
    let (r, backend, adapter) = if a.backend == Backend::Reference {
        (simulate(&case.machine, &law, &SimOptions { trace: a.out.is_some() })?, "reference", None)
    } else {
        let mut ev = Evaluator::open(&Execution { backend: a.backend, ..exec.clone() })?;
        let mut r = ev.evaluate(&case.machine, std::slice::from_ref(&law)).pop().expect("one result")?;
        if a.out.is_some() {
            // The batch kernels keep no trace: the plots and CSV come from the f64 reference.
            r.trace = simulate(&case.machine, &law, &SimOptions { trace: true })?.trace;
        }
        for n in ev.take_notices() {
            diag!("ecocam: {n}");
        }
        (r, ev.active(), ev.gpu_name().map(str::to_string))
    };
    // The limits optimize holds a law to: the motor's, the default tracking limit, and the flags'.
    let mut limits = ecocam::opt::limits::Limits::of_machine(&case.machine);
    a.limits.apply(&mut limits)?;
    let verdict = limits.verdict(&law, &r);
    let text = report::verdict_text(&verdict);
    let rep = report::json::SimulateReport {
        result: &r,
        verdict,
        backend,
        adapter,
        case: report::json::CaseInfo::new(&case.label, &case.profile, &law),
    };
    let json = serde_json::to_string_pretty(&rep).expect("json");
    if a.json {
        outln!("{json}");
    } else {
        out!("{}", report::summary(&format!("ecocam simulate: {} [backend {backend}]", case.label), &case.machine, &law, &r));
        out!("{text}");
    }
    if let Some(dir) = &a.out {
        let files = report::write_simulation(dir, &case.machine, &law, &r, &json)?;
        if !a.json {
            for f in files {
                outln!("wrote {}", f.display());
            }
        }
    }
    Ok(())
}

pub fn run_doctor(a: &DoctorArgs, exec: &Execution) -> Result<()> {
    ecocam::doctor::validate_size(a.candidates)?;
    let mut term = Term::new("doctor", a.json);
    let rep = ecocam::doctor::run(a.candidates, exec, &mut term);
    term.finish();
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&rep).expect("json"));
    } else {
        out!("{}", rep.text());
    }
    match rep.disagreement() {
        Some(why) => Err(Error::Mismatch(why)),
        None => Ok(()),
    }
}

pub fn positive(flag: &str, v: Option<f64>) -> Result<Option<f64>> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err(Error::input(format!("{flag} {x}: must be a finite number > 0"))),
        _ => Ok(v),
    }
}

impl LimitArgs {
    /// Set the limits given on the command line over `l`'s.
    pub fn apply(&self, l: &mut ecocam::opt::limits::Limits) -> Result<()> {
        if let Some(t) = positive("--torque-limit-nm", self.torque_limit)? {
            l.torque_nm = t;
        }
        l.tracking_rad = positive("--tracking-limit-rad", self.tracking_limit)?.or(l.tracking_rad);
        l.rms_current_a = positive("--rms-limit-a", self.rms_limit)?.or(l.rms_current_a);
        if let Some(t) = positive("--rms-torque-limit-nm", self.rms_torque_limit)? {
            l.rms_torque_nm = Some(t);
        }
        Ok(())
    }
}

pub fn run_optimize(a: &OptimizeArgs, exec: &Execution) -> Result<()> {
    if let Some(m) = super::multi::multi_axis(a.case.machine.as_deref())? {
        return super::multi::run_optimize(a, exec, m);
    }
    if a.grid_power_limit_kw.is_some() {
        return Err(Error::input(
            "--grid-power-limit-kw: limits the peak mains power of a machine of several axes (a machine file with [[axis]] tables)",
        ));
    }
    use ecocam::opt::run::{optimize, OptOptions};
    let case = load_case(&a.case)?;
    let (intervals, levels) = ecocam::opt::run::Levels::parse(&a.intervals)?;
    // The cam table repeats every cycle: its step divides the cycle.
    ecocam::export::table::intervals_of_step(&case.profile.build()?, a.cam_step, "--cam-step-deg")?;
    let mut limits = ecocam::opt::cam::Limits::of_machine(&case.machine);
    a.limits.apply(&mut limits)?;
    let baseline_law = case.profile.build()?;
    if let Some(dir) = &a.out {
        ecocam::files::ensure_writable_folder(dir)?;
    }
    let baseline = simulate(&case.machine, &baseline_law, &SimOptions { trace: a.out.is_some() })?;
    let v = limits.verdict(&baseline_law, &baseline);
    if !v.feasible {
        diag!("ecocam: the baseline law already breaks a limit: {}", v.violations.join("; "));
    }
    // The limit beside the result: the least ideal-tracking energy of any law.
    // A bound that cannot be computed costs the comparison, never the optimisation.
    let bound = match ecocam::opt::bound::ideal_bound(
        &case.machine,
        &case.profile,
        limits.torque_nm,
        &ecocam::opt::bound::BoundSettings::default(),
    ) {
        Ok(b) if b.reason.is_none() => Some(b),
        Ok(b) => {
            diag!("ecocam: no ideal-tracking bound for this case ({}); optimising without it", b.reason.unwrap_or_default());
            None
        }
        Err(e) => {
            diag!("ecocam: no ideal-tracking bound for this case ({e}); optimising without it");
            None
        }
    };
    let ideal_base = ecocam::sim::ideal::ideal_energy(&case.machine, &baseline_law);
    let degrees = match a.spline.unwrap_or(SplineArg::Both) {
        SplineArg::Cubic => vec![ecocam::law::SplineDegree::Cubic],
        SplineArg::Quintic => vec![ecocam::law::SplineDegree::Quintic],
        SplineArg::Both => vec![ecocam::law::SplineDegree::Cubic, ecocam::law::SplineDegree::Quintic],
    };
    let mut results = vec![];
    for d in degrees {
        let mut o = OptOptions::new(d);
        o.problem.intervals = intervals;
        o.levels = levels.clone();
        o.settings.refine_budget = a.refine_budget;
        o.settings.sqp.max_iter = a.sqp_iterations;
        o.settings.refine_iterations = a.refine_iterations;
        o.problem.limits = Some(limits);
        o.settings.seed = a.seed;
        o.settings.cmaes.budget = a.budget.unwrap_or(ecocam::opt::cmaes::CmaesSettings::default().budget);
        o.exec = Execution { backend: a.backend, ..exec.clone() };
        let mut term = Term::new(&format!("{} spline", d.name()), a.json);
        let r = optimize(&case.machine, &case.profile, &o, &mut term)?;
        term.finish();
        results.push(r);
    }
    let ideal = bound.as_ref().map(|b| report::json::IdealSummary::new(b, &ideal_base, &results, &case.machine)).transpose()?;
    if a.json {
        let mut v = report::json::OptimizeReport::new(&case.label, &baseline, &results, limits, a.backend, a.seed);
        if let Some(i) = &ideal {
            v = v.with_ideal(i);
        }
        outln!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else {
        // The paper's columns belong to the paper's case alone: its machine, cycle and speed.
        let papers_case = a.case.machine.is_none()
            && a.case.profile.is_none()
            && a.case.rpm.is_none_or(|r| r == 500.0)
            && a.case.stroke_deg.is_none_or(|s| s == 100.0);
        out!("{}", report::optimize_table(&case.label, papers_case, &baseline, &results));
        if let Some(t) = limits.rms_torque_nm {
            let each: Vec<String> = results.iter().map(|r| format!("{} {:.3} N m", r.spline, r.rms_torque_nm)).collect();
            outln!("RMS motor torque (limit {t} N m, the rated torque): 3-4-5 {:.3} N m, {}", baseline.rms_torque_nm, each.join(", "));
        }
        if let Some(i) = &ideal {
            out!("{}", i.text());
        }
    }
    if let Some(dir) = &a.out {
        let files = report::write_optimization(dir, &case.machine, &baseline_law, &baseline, &results, a.cam_step)?;
        if !a.json {
            for f in files {
                outln!("wrote {}", f.display());
            }
        }
    }
    // A best law that breaks a limit is reported, never as a success.
    let broken: Vec<String> =
        results.iter().filter(|r| !r.feasible).map(|r| format!("the best {} law breaks {}", r.spline, r.violations.join("; "))).collect();
    if !broken.is_empty() {
        return Err(Error::Infeasible(format!("NOT FEASIBLE: {}", broken.join("; and "))));
    }
    Ok(())
}

pub fn run_bound(a: &BoundArgs) -> Result<()> {
    use ecocam::opt::bound::{ideal_bound, BoundSettings};
    if let Some(m) = super::multi::multi_axis(a.case.machine.as_deref())? {
        return super::multi::run_bound(a, m);
    }
    let case = load_case(&a.case)?;
    let limit = positive("--torque-limit-nm", a.torque_limit)?.unwrap_or(case.machine.motor.m_max);
    let settings = BoundSettings { levels: a.discretisation.clone(), ..BoundSettings::default() };
    let b = ideal_bound(&case.machine, &case.profile, limit, &settings)?;
    let base = ecocam::sim::ideal::ideal_energy(&case.machine, &case.profile.build()?);
    let law = match &a.law {
        Some(f) => Some(ecocam::sim::ideal::ideal_energy(&case.machine, &Profile::from_file(f)?.build()?)),
        None => None,
    };
    let rep = report::json::BoundReport::new(&case.label, &b, &base, law.as_ref(), limit);
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&rep).expect("json"));
    } else {
        out!("{}", rep.text());
    }
    // A bound that did not converge or breaks its limit is not a bound: exit 3.
    match b.reason {
        Some(r) => Err(Error::Infeasible(format!("the ideal-tracking bound is not a bound: {r}"))),
        None => Ok(()),
    }
}

pub fn run_sweep(a: &SweepArgs, exec: &Execution, max_points: usize) -> Result<()> {
    use ecocam::sweep::{self, RunOptions, Shard, Sweep};
    let sw = Sweep::from_file_capped(&a.file, max_points)?;
    let shard = a.shard.as_deref().map(Shard::parse).transpose()?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("out").join(&sw.name));
    ecocam::files::ensure_writable_folder(&out)?;
    let o = RunOptions {
        out: out.clone(),
        resume: a.resume,
        shard,
        backend: a.backend,
        exec: exec.clone(),
        group: a.group,
        recompute: a.recompute,
    };
    if !a.quiet {
        // Drives given by bandwidths: the gains each design got (model §3a).
        let machines: Vec<(String, &Machine)> = if sw.design_machines.is_empty() {
            vec![(String::new(), &sw.machine)]
        } else {
            sw.design_machines.iter().zip(&sw.design_list).map(|(m, d)| (format!("design {}: ", sweep::design::describe(d)), m)).collect()
        };
        for (label, m) in machines {
            for n in m.tuning_notes() {
                diag!("sweep {}: {label}{n}", sw.name);
            }
        }
    }
    let mut term = Term::new(&format!("sweep {}", sw.name), a.quiet);
    let rows = sweep::run(&sw, &o, &mut term)?;
    term.finish();
    let files = sweep::result_files(&sw).into_iter().map(|f| out.join(f));
    if !a.quiet {
        let infeasible = rows.iter().filter(|r| !r.feasible).count();
        diag!("sweep {}: {} points ({infeasible} infeasible) in {}", sw.name, rows.len(), out.display());
        for f in files {
            diag!("wrote {}", f.display());
        }
    }
    Ok(())
}

pub fn run_merge(a: &MergeArgs, max_points: usize) -> Result<()> {
    use ecocam::sweep::{self, Sweep};
    let sw = Sweep::from_file_capped(&a.sweep, max_points)?;
    let out = a.out.clone().unwrap_or_else(|| a.dirs[0].clone());
    ecocam::files::ensure_writable_folder(&out)?;
    let (rows, notes) = sweep::merge_into(&sw, &a.dirs, &out)?;
    for n in &notes {
        diag!("ecocam merge: {n}");
    }
    diag!("ecocam merge: {} points, none missing, into {}", rows.len(), out.display());
    Ok(())
}
