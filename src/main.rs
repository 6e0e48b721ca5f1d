//! The `ecocam` command line: a thin layer over the library.

use clap::{Parser, Subcommand};
use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::report;
use ecocam::sim::{simulate, Backend, Evaluator, SimOptions};
use ecocam::{Error, Result};
use std::path::PathBuf;

/// Standard output, written fallibly: a full disk or a closed stream is an
/// error (exit 1 with a message), not a panic; a closed pipe (`| head`) ends
/// the process quietly, as Unix tools do (SIGPIPE restored in `main`).
fn write_stdout(text: &str) -> Result<()> {
    use std::io::Write;
    let mut o = std::io::stdout().lock();
    o.write_all(text.as_bytes()).and_then(|_| o.flush()).map_err(|e| Error::Io(format!("writing to standard output: {e}")))
}

macro_rules! out {
    ($($t:tt)*) => { write_stdout(&format!($($t)*))? };
}
macro_rules! outln {
    ($($t:tt)*) => { write_stdout(&(format!($($t)*) + "\n"))? };
}

#[derive(Parser)]
#[command(name = "ecocam", version, about = "Energy-optimal motion laws for servo-driven mechanisms (electronic cams)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// Lane width of the CPU batch kernel: 1, 8 or 16 (default: 8; with
    /// AVX-512F the faster of 16 and 8, calibrated at start). Every width
    /// gives the same bits.
    #[arg(long, global = true, value_name = "1|8|16")]
    lanes: Option<usize>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Simulate one machine cycle on the virtual prototype (default: the paper's reference case).
    Simulate(SimulateArgs),
    /// List GPU adapters, check CPU-GPU bit equality, f32 accuracy and throughput.
    Doctor(DoctorArgs),
    /// Find the motion law of least mains energy (CMA-ES, then SQP); default: the paper's Table 2.
    Optimize(OptimizeArgs),
    /// Run a design-space sweep (resumable, shardable).
    Sweep(SweepArgs),
    /// Merge the results of sweep shards, checking for missing and duplicate points.
    Merge(MergeArgs),
    /// The least energy any law could reach on the ideal-tracking model, beside the 3-4-5 law and a given law.
    Bound(BoundArgs),
}

#[derive(clap::Args)]
struct BoundArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// Peak torque limit [N m] (default: the motor's M_max).
    #[arg(long = "torque-limit-nm")]
    torque_limit: Option<f64>,
    /// A profile (e.g. optimal-cubic.toml from optimize --out) to evaluate on the same ideal model.
    #[arg(long, value_name = "F")]
    law: Option<PathBuf>,
    /// Intervals per move of the discretisation, coarse to fine (refined until converged).
    #[arg(long, value_delimiter = ',', default_values_t = ecocam::opt::bound::BoundSettings::default().levels)]
    discretisation: Vec<usize>,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct SweepArgs {
    /// The sweep file (TOML).
    file: PathBuf,
    /// Output folder (default: out/<sweep name>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Continue a run: skip the points already written.
    #[arg(long)]
    resume: bool,
    /// Take only points with index % N == K − 1 (in a chained sweep: whole chains, numbered in order of their first points; with a spine, the spine points before them are computed too, not written).
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Override the sweep file's backend.
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    /// Points whose population stages share batch calls (larger keeps a GPU fuller); in a chained sweep, chains stepping side by side.
    #[arg(long, default_value_t = 16)]
    group: usize,
    /// With --resume: recompute points whose files belong to another run or were altered, instead of refusing.
    #[arg(long, requires = "resume")]
    recompute: bool,
}

#[derive(clap::Args)]
struct MergeArgs {
    /// The sweep file the shards ran.
    #[arg(long)]
    sweep: PathBuf,
    /// Output folders of the shards.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Where to write the merged results (default: the first folder).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SplineArg {
    Cubic,
    Quintic,
    Both,
}

#[derive(clap::Args)]
struct OptimizeArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// Spline degree of the optimised moves.
    #[arg(long, value_enum, default_value_t = SplineArg::Both)]
    spline: SplineArg,
    /// Equal intervals per move (n; n − 3 free via-points each): N, a list of
    /// levels N1,N2,… (each a multiple of the one before), or auto. Each level
    /// starts from the previous optimum; a single N above 12 runs the halved
    /// levels first (24: 12, 24).
    #[arg(long, default_value = "12", value_name = "N|LIST|auto")]
    intervals: String,
    /// Population-stage evaluations at every level after the first.
    #[arg(long = "refine-budget", default_value_t = ecocam::opt::run::REFINE_BUDGET)]
    refine_budget: usize,
    /// SQP iterations per seed at the first level.
    #[arg(long = "sqp-iterations", default_value_t = ecocam::opt::sqp::SqpSettings::default().max_iter)]
    sqp_iterations: usize,
    /// SQP iterations per seed at every level after the first.
    #[arg(long = "refine-iterations", default_value_t = ecocam::opt::run::REFINE_ITERATIONS)]
    refine_iterations: usize,
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
    /// Seed of the population stage: same seed, same bits.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Evaluations of the population stage (CMA-ES) per spline.
    #[arg(long, default_value_t = 20_000)]
    budget: usize,
    /// Per-interval peak torque limit [N m] (default: the motor's M_max).
    #[arg(long = "torque-limit-nm")]
    torque_limit: Option<f64>,
    /// Per-interval tracking error limit [rad].
    #[arg(long = "tracking-limit-rad")]
    tracking_limit: Option<f64>,
    /// RMS phase current limit [A] (thermal).
    #[arg(long = "rms-limit-a")]
    rms_limit: Option<f64>,
    /// Limit on the RMS motor torque over the cycle [N m] (thermal check;
    /// default: the motor's `rated_torque_nm`, if the machine file gives it)
    #[arg(long = "rms-torque-limit-nm")]
    rms_torque_limit: Option<f64>,
    /// Master resolution of the cam tables written by --out [deg].
    #[arg(long = "cam-step-deg", default_value_t = 0.1)]
    cam_step: f64,
    #[arg(long)]
    json: bool,
    /// Write each optimal law (profile TOML, cam table CSV) and comparison plots here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct DoctorArgs {
    /// Random candidates to run on every backend.
    #[arg(long, default_value_t = 1024)]
    candidates: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct CaseArgs {
    /// Machine file (TOML); default: the embedded reference machine.
    #[arg(long, value_name = "F")]
    machine: Option<PathBuf>,
    /// Profile file (TOML); default: the embedded reference cycle.
    #[arg(long, value_name = "F")]
    profile: Option<PathBuf>,
    /// Override the master speed [rpm].
    #[arg(long, value_name = "R")]
    rpm: Option<f64>,
    /// Scale the moves so that the largest stroke is S degrees.
    #[arg(long = "stroke-deg", value_name = "S")]
    stroke_deg: Option<f64>,
}

#[derive(clap::Args)]
struct SimulateArgs {
    #[command(flatten)]
    case: CaseArgs,
    /// Replace the law of every move: 345, cycloidal, modified-trapezoid, modified-sine,
    /// cubic-spline, quintic-spline (splines start from the 3-4-5 law's knot samples).
    #[arg(long, value_name = "L")]
    law: Option<String>,
    /// Intervals per move of a spline given by --law (default 12).
    #[arg(long, value_name = "N")]
    intervals: Option<usize>,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    json: bool,
    /// Write the trace (CSV), plots (SVG) and result (JSON) into this folder.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Which simulator: the f64 reference (default), or the f32 batch kernel on
    /// the CPU, the GPU, or auto (a hardware GPU if any, else the CPU).
    #[arg(long, value_enum, default_value_t = Backend::Reference)]
    backend: Backend,
}

struct Case {
    machine: Machine,
    profile: Profile,
    label: String,
}

fn load_case(a: &CaseArgs) -> Result<Case> {
    let machine = match &a.machine {
        Some(p) => Machine::from_file(p)?,
        None => Machine::reference(),
    };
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

fn run_simulate(a: &SimulateArgs) -> Result<()> {
    let mut case = load_case(&a.case)?;
    if let Some(l) = &a.law {
        let mut spec = LawSpec::parse(l).ok_or_else(|| Error::input(format!("--law {l}: unknown law; use one of {}", LawSpec::NAMES)))?;
        if let LawSpec::Spline { intervals, .. } = &mut spec {
            *intervals = a.intervals.unwrap_or(ecocam::law::profile::DEFAULT_INTERVALS);
        } else if let Some(n) = a.intervals {
            return Err(Error::input(format!("--intervals {n}: applies to the splines of --law cubic-spline or quintic-spline, not to --law {l}")));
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
    let (r, backend, adapter) = if a.backend == Backend::Reference {
        (simulate(&case.machine, &law, &SimOptions { trace: a.out.is_some() })?, "reference", None)
    } else {
        let mut ev = Evaluator::new(a.backend)?;
        let mut r = ev.evaluate(&case.machine, std::slice::from_ref(&law)).pop().expect("one result")?;
        if a.out.is_some() {
            // The batch kernels keep no trace: the plots and CSV come from the f64 reference.
            r.trace = simulate(&case.machine, &law, &SimOptions { trace: true })?.trace;
        }
        (r, ev.active(), ev.gpu_name().map(str::to_string))
    };
    let rep = report::json::SimulateReport { result: &r, backend, adapter, case: report::json::CaseInfo::new(&case.label, &case.profile, &law) };
    let json = serde_json::to_string_pretty(&rep).expect("json");
    if a.json {
        outln!("{json}");
    } else {
        out!("{}", report::summary(&format!("ecocam simulate: {} [backend {backend}]", case.label), &case.machine, &law, &r));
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

fn run_doctor(a: &DoctorArgs) -> Result<()> {
    if a.candidates == 0 {
        return Err(Error::input("--candidates 0: run at least one candidate"));
    }
    let quiet = a.json;
    let rep = ecocam::doctor::run(a.candidates, &mut |stage| {
        if !quiet {
            eprintln!("doctor: {stage} ...");
        }
    });
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&rep).expect("json"));
    } else {
        out!("{}", rep.text());
    }
    if rep.bit_mismatches.is_some_and(|k| k > 0) || rep.cpu.widths.iter().any(|w| w.bit_mismatches > 0) || rep.cpu.avx512.is_some_and(|c| !c.same_bits) {
        std::process::exit(5);
    }
    Ok(())
}

fn positive(flag: &str, v: Option<f64>) -> Result<Option<f64>> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err(Error::input(format!("{flag} {x}: must be a finite number > 0"))),
        _ => Ok(v),
    }
}

fn run_optimize(a: &OptimizeArgs) -> Result<()> {
    use ecocam::opt::run::{optimize, OptOptions};
    let case = load_case(&a.case)?;
    let (intervals, levels) = ecocam::opt::run::Levels::parse(&a.intervals)?;
    if !(a.cam_step.is_finite() && a.cam_step > 0.0) {
        return Err(Error::input(format!("--cam-step-deg {}: must be > 0", a.cam_step)));
    }
    let rows = case.profile.build()?.cycle_deg / a.cam_step;
    if a.out.is_some() && rows > ecocam::report::MAX_CAM_ROWS as f64 {
        return Err(Error::input(format!("--cam-step-deg {}: the cam table would have {rows:.3e} rows, above the cap of {} (use a coarser step)", a.cam_step, ecocam::report::MAX_CAM_ROWS)));
    }
    let mut limits = ecocam::opt::cam::Limits::of_motor(&case.machine.motor);
    if let Some(t) = positive("--torque-limit-nm", a.torque_limit)? {
        limits.torque_nm = t;
    }
    limits.tracking_rad = positive("--tracking-limit-rad", a.tracking_limit)?;
    limits.rms_current_a = positive("--rms-limit-a", a.rms_limit)?;
    if let Some(t) = positive("--rms-torque-limit-nm", a.rms_torque_limit)? {
        limits.rms_torque_nm = Some(t);
    }
    let baseline_law = case.profile.build()?;
    let baseline = simulate(&case.machine, &baseline_law, &SimOptions { trace: a.out.is_some() })?;
    if let Some(u) = limits.untracked(&baseline_law, &baseline) {
        eprintln!("ecocam: the baseline law already breaks a limit: {u}");
    }
    // The limit beside the result: the least ideal-tracking energy of any law.
    // A bound that cannot be computed costs the comparison, never the optimisation.
    let bound = match ecocam::opt::bound::ideal_bound(&case.machine, &case.profile, limits.torque_nm, &ecocam::opt::bound::BoundSettings::default()) {
        Ok(b) => Some(b),
        Err(e) => {
            eprintln!("ecocam: no ideal-tracking bound for this case ({e}); optimising without it");
            None
        }
    };
    let ideal_base = ecocam::sim::ideal::ideal_energy(&case.machine, &baseline_law);
    let degrees = match a.spline {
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
        o.settings.cmaes.budget = a.budget;
        o.exec.backend = a.backend;
        let bar = ecocam::report::progress::Bar::new(&format!("{} spline", d.name()), a.json);
        let r = optimize(&case.machine, &case.profile, &o, &mut |stage, frac| bar.set(stage, frac))?;
        bar.finish();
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
        out!("{}", report::optimize_table(&case.label, a.case.machine.is_none() && a.case.profile.is_none(), &baseline, &results));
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
    Ok(())
}

fn run_bound(a: &BoundArgs) -> Result<()> {
    use ecocam::opt::bound::{ideal_bound, BoundSettings};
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
    Ok(())
}

fn run_sweep(a: &SweepArgs) -> Result<()> {
    use ecocam::sweep::{self, RunOptions, Shard, Sweep};
    let sw = Sweep::from_file(&a.file)?;
    let shard = a.shard.as_deref().map(Shard::parse).transpose()?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("out").join(&sw.name));
    let o = RunOptions { out: out.clone(), resume: a.resume, shard, quiet: a.quiet, backend: a.backend, group: a.group, recompute: a.recompute };
    let bar = report::progress::Bar::new(&format!("sweep {}", sw.name), a.quiet);
    let rows = sweep::run(&sw, &o, &mut |stage, done, total| bar.set(&format!("{stage} ({done}/{total} points)"), done as f64 / total.max(1) as f64))?;
    bar.finish();
    let files = sweep::result_files(&sw).into_iter().map(|f| out.join(f));
    if !a.quiet {
        let infeasible = rows.iter().filter(|r| !r.feasible).count();
        eprintln!("sweep {}: {} points ({infeasible} infeasible) in {}", sw.name, rows.len(), out.display());
        for f in files {
            eprintln!("wrote {}", f.display());
        }
    }
    Ok(())
}

fn run_merge(a: &MergeArgs) -> Result<()> {
    use ecocam::sweep::{self, Sweep};
    let sw = Sweep::from_file(&a.sweep)?;
    let out = a.out.clone().unwrap_or_else(|| a.dirs[0].clone());
    let (rows, notes) = sweep::merge_into(&sw, &a.dirs, &out)?;
    for n in &notes {
        eprintln!("ecocam merge: {n}");
    }
    eprintln!("ecocam merge: {} points, none missing, into {}", rows.len(), out.display());
    Ok(())
}

fn main() {
    // Die of SIGPIPE like other Unix tools instead of failing a write.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let res = ecocam::sim::batch::set_lanes(cli.lanes).and_then(|_| match &cli.cmd {
        Cmd::Simulate(a) => run_simulate(a),
        Cmd::Doctor(a) => run_doctor(a),
        Cmd::Optimize(a) => run_optimize(a),
        Cmd::Sweep(a) => run_sweep(a),
        Cmd::Merge(a) => run_merge(a),
        Cmd::Bound(a) => run_bound(a),
    });
    if let Err(e) = res {
        eprintln!("ecocam: {e}");
        std::process::exit(e.exit_code());
    }
}
