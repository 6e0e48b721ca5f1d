//! The `ecocam` command line: a thin layer over the library.

use clap::{Parser, Subcommand};
use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::report;
use ecocam::sim::{simulate, SimOptions};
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
    let r = simulate(&case.machine, &law, &SimOptions { trace: a.out.is_some() })?;
    let mut v = serde_json::to_value(&r).expect("result serialises");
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
        print!("{}", report::summary(&format!("ecocam simulate: {}", case.label), &case.machine, &law, &r));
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

fn main() {
    let cli = Cli::parse();
    let res = match &cli.cmd {
        Cmd::Simulate(a) => run_simulate(a),
    };
    if let Err(e) = res {
        eprintln!("ecocam: {e}");
        std::process::exit(e.exit_code());
    }
}
