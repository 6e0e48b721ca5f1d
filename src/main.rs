//! The `ecocam` command line: a thin layer over the library.

use clap::{Parser, Subcommand};
use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::report;
use ecocam::sim::{simulate, Backend, Evaluator, SimOptions};
use ecocam::{Error, Result};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "ecocam", version, about = "Energy-optimal motion laws for servo-driven mechanisms (electronic cams)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Simulate one machine cycle on the virtual prototype (default: the paper's reference case).
    Simulate(SimulateArgs),
    /// List GPU adapters, check CPU-GPU bit equality, f32 accuracy and throughput.
    Doctor(DoctorArgs),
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
    /// Intervals per move of a spline given by --law.
    #[arg(long, value_name = "N", default_value_t = ecocam::law::profile::DEFAULT_INTERVALS)]
    intervals: usize,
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
            *intervals = a.intervals;
        }
        case.profile = case.profile.with_law(&spec);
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
    let mut v = serde_json::to_value(&r).expect("result serialises");
    v["backend"] = serde_json::json!(backend);
    v["adapter"] = serde_json::json!(adapter);
    v["case"] = serde_json::json!({
        "label": case.label,
        "master_rpm": case.profile.master_rpm,
        "cycle_master_deg": law.cycle_deg,
        "laws": case.profile.segments.iter().filter_map(|s| match &s.spec {
            ecocam::law::SegmentSpec::Move { law, .. } => Some(law.name()),
            _ => None,
        }).collect::<Vec<_>>(),
    });
    let json = serde_json::to_string_pretty(&v).expect("json");
    if a.json {
        println!("{json}");
    } else {
        print!("{}", report::summary(&format!("ecocam simulate: {} [backend {backend}]", case.label), &case.machine, &law, &r));
    }
    if let Some(dir) = &a.out {
        let files = report::write_simulation(dir, &case.machine, &law, &r, &json)?;
        if !a.json {
            for f in files {
                println!("wrote {}", f.display());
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
        println!("{}", serde_json::to_string_pretty(&rep).expect("json"));
    } else {
        print!("{}", rep.text());
    }
    if rep.bit_mismatches.is_some_and(|k| k > 0) {
        std::process::exit(5);
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    let res = match &cli.cmd {
        Cmd::Simulate(a) => run_simulate(a),
        Cmd::Doctor(a) => run_doctor(a),
    };
    if let Err(e) = res {
        eprintln!("ecocam: {e}");
        std::process::exit(e.exit_code());
    }
}
