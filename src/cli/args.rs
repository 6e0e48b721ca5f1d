//! The command line's flags (clap). Names, flags and JSON keys here are an
//! interface: scripts of users rely on them.

use clap::{Parser, Subcommand};
use ecocam::sim::Backend;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "ecocam", version, about = "Energy-optimal motion laws for servo-driven mechanisms (electronic cams)")]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
    /// Lane width of the CPU batch kernel: 1, 8 or 16 (default: 8; with
    /// AVX-512F the faster of 16 and 8, calibrated at start). Every width
    /// gives the same bits.
    #[arg(long, global = true, value_name = "1|8|16")]
    pub lanes: Option<usize>,
}

#[derive(Subcommand)]
pub enum Cmd {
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
    /// Write a law as a drive takes it (cam table, polynomial segments, vendor
    /// files) and check, on the f64 reference, that the law the drive rebuilds keeps the saving.
    Export(ExportArgs),
    /// Fit the machine to its drive's traces (inertia and gravity torque over the angle,
    /// friction, motor constants) and write the fitted machine file.
    Identify(IdentifyArgs),
}

#[derive(clap::Args)]
pub struct IdentifyArgs {
    /// The nominal machine file (its motor, drive, bus and gear start the fit; its mechanism and friction are the prior); default: the embedded reference machine.
    #[arg(long, value_name = "F")]
    pub machine: Option<PathBuf>,
    /// A trace: generic CSV (columns named with units) or a TwinCAT Scope CSV export. Repeat for several (two master speeds, two laws).
    #[arg(long = "trace", value_name = "FILE", required = true)]
    pub traces: Vec<PathBuf>,
    /// Where to write the fitted machine file (its mechanism table goes beside it as <name>-mechanism.csv).
    #[arg(long, value_name = "FITTED.toml")]
    pub out: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write torque_fit.svg and inertia.svg into this folder.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Pick a TwinCAT channel: ROLE=NAME[:UNIT], ROLE one of position, velocity, torque, iq, current, id, vd, vq;
    /// NAME the channel's Name or SymbolName; UNIT one of rad deg rev rad/s rpm deg/s Nm A V. Repeatable.
    #[arg(long = "column", value_name = "ROLE=NAME[:UNIT]")]
    pub columns: Vec<String>,
    /// Positions are the mechanism's (load side), not the motor encoder's.
    #[arg(long = "load-side")]
    pub load_side: bool,
    /// What to fit: mechanism,friction,motor (default: all that the channels determine).
    #[arg(long, value_name = "PARTS")]
    pub fit: Option<String>,
    /// The law that ran (profile TOML): re-simulated at each trace's master speed on the nominal and the fitted machine.
    #[arg(long, value_name = "P")]
    pub profile: Option<PathBuf>,
    /// Width of one fit window [ms] (default: 8 ms or 8 position samples, whichever is longer).
    #[arg(long = "window-ms", value_name = "W")]
    pub window_ms: Option<f64>,
    /// Legendre terms of each of J(θ) and dW/dθ over the traced range.
    #[arg(long, default_value_t = ecocam::identify::Settings::default().terms)]
    pub terms: usize,
}

#[derive(clap::Args)]
pub struct ExportArgs {
    #[command(flatten)]
    pub case: CaseArgs,
    /// File format: points, segments, iec-st, kas, rockwell.
    #[arg(long, value_name = "F")]
    pub format: Option<String>,
    /// Table intervals over the cycle, uniform in master angle (N + 1 rows, the last closing the cycle).
    #[arg(long, value_name = "N", conflicts_with = "step_deg")]
    pub points: Option<usize>,
    /// Master step of the table [deg]; must divide the cycle.
    #[arg(long = "step-deg", value_name = "D")]
    pub step_deg: Option<f64>,
    /// Where to write the file (written atomically).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Re-simulate the law as the drive rebuilds it: linear, cubic, hermite5, segments
    /// (default with --format: the format's own; without --points: search the coarsest table).
    #[arg(long = "check-interp", value_name = "I")]
    pub check_interp: Option<String>,
    /// Tolerance of the coarsest-table search: the rebuilt energy within ±P % of the designed one.
    #[arg(long = "max-energy-loss-pct", value_name = "P")]
    pub max_energy_loss_pct: Option<f64>,
    /// points: add the slave's velocity and acceleration (per master unit and per second).
    #[arg(long)]
    pub derivatives: bool,
    /// Master units per cycle (default: master degrees).
    #[arg(long = "master-units", value_name = "U")]
    pub master_units: Option<f64>,
    /// Slave units per slave degree (default: degrees).
    #[arg(long = "slave-scale", value_name = "S")]
    pub slave_scale: Option<f64>,
    /// Which shaft the drive's slave is: load (the mechanism's input, as designed) or motor (times the gear ratio).
    #[arg(long = "slave-side", value_name = "load|motor", default_value = "load")]
    pub slave_side: String,
    /// Phase [master deg]: the table's slave at master φ is the law at φ − phase (default: 0, or the axis's phase_deg).
    #[arg(long = "phase-deg", value_name = "P", allow_hyphen_values = true)]
    pub phase_deg: Option<f64>,
    /// The axis of a machine of several axes (--machine with [[axis]] tables) to export.
    #[arg(long, value_name = "NAME")]
    pub axis: Option<String>,
    /// iec-st: name of the array.
    #[arg(long, value_name = "IDENT", default_value = "ecocam_cam")]
    pub name: String,
    /// Write without re-simulating.
    #[arg(long = "no-check")]
    pub no_check: bool,
    #[command(flatten)]
    pub limits: LimitArgs,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct BoundArgs {
    #[command(flatten)]
    pub case: CaseArgs,
    /// Peak torque limit [N m] (default: the motor's M_max).
    #[arg(long = "torque-limit-nm")]
    pub torque_limit: Option<f64>,
    /// A profile (e.g. optimal-cubic.toml from optimize --out) to evaluate on the same ideal model.
    #[arg(long, value_name = "F")]
    pub law: Option<PathBuf>,
    /// Intervals per move of the discretisation, coarse to fine (refined until converged).
    #[arg(long, value_delimiter = ',', default_values_t = ecocam::opt::bound::BoundSettings::default().levels)]
    pub discretisation: Vec<usize>,
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct SweepArgs {
    /// The sweep file (TOML).
    pub file: PathBuf,
    /// Output folder (default: out/<sweep name>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Continue a run: skip the points already written.
    #[arg(long)]
    pub resume: bool,
    /// Take only points with index % N == K − 1 (in a chained sweep: whole chains, numbered in order of their first points; with a spine, the spine points before them are computed too, not written).
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Override the sweep file's backend.
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Points whose population stages share batch calls (larger keeps a GPU fuller); in a chained sweep, chains stepping side by side.
    #[arg(long, default_value_t = 16)]
    pub group: usize,
    /// With --resume: recompute points whose files belong to another run or were altered, instead of refusing.
    #[arg(long, requires = "resume")]
    pub recompute: bool,
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// The sweep file the shards ran.
    #[arg(long)]
    pub sweep: PathBuf,
    /// Output folders of the shards.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where to write the merged results (default: the first folder).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplineArg {
    Cubic,
    Quintic,
    Both,
}

#[derive(clap::Args)]
pub struct OptimizeArgs {
    #[command(flatten)]
    pub case: CaseArgs,
    /// Spline degree of the optimised moves (default both; on a machine of
    /// several axes: every move of every axis, and without it the profiles'
    /// spline moves are free as they are).
    #[arg(long, value_enum)]
    pub spline: Option<SplineArg>,
    /// Limit on the peak mains power of a machine of several axes [kW].
    #[arg(long = "grid-power-limit-kw", value_name = "P")]
    pub grid_power_limit_kw: Option<f64>,
    /// Equal intervals per move (n; n − 3 free via-points each): N, a list of
    /// levels N1,N2,… (each a multiple of the one before), or auto. Each level
    /// starts from the previous optimum; a single N above 12 runs the halved
    /// levels first (24: 12, 24).
    #[arg(long, default_value = "12", value_name = "N|LIST|auto")]
    pub intervals: String,
    /// Population-stage evaluations at every level after the first.
    #[arg(long = "refine-budget", default_value_t = ecocam::opt::run::REFINE_BUDGET)]
    pub refine_budget: usize,
    /// SQP iterations per seed at the first level.
    #[arg(long = "sqp-iterations", default_value_t = ecocam::opt::sqp::SqpSettings::default().max_iter)]
    pub sqp_iterations: usize,
    /// SQP iterations per seed at every level after the first.
    #[arg(long = "refine-iterations", default_value_t = ecocam::opt::run::REFINE_ITERATIONS)]
    pub refine_iterations: usize,
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
    /// Seed of the population stage: same seed, same bits.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Evaluations of the population stage (CMA-ES) per spline [default: 20000]; on a machine of
    /// several axes, per distinct axis optimised alone [default: 2000; identical axes are
    /// optimised once, and the joint search does the rest].
    #[arg(long)]
    pub budget: Option<usize>,
    #[command(flatten)]
    pub limits: LimitArgs,
    /// Master resolution of the cam tables written by --out [deg].
    #[arg(long = "cam-step-deg", default_value_t = 0.1)]
    pub cam_step: f64,
    #[arg(long)]
    pub json: bool,
    /// Write each optimal law (profile TOML, cam table CSV) and comparison plots here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// The limits a result is judged by, beyond the motor's defaults.
#[derive(clap::Args)]
pub struct LimitArgs {
    /// Per-interval peak torque limit [N m] (default: the motor's M_max).
    #[arg(long = "torque-limit-nm")]
    pub torque_limit: Option<f64>,
    /// Per-interval tracking error limit [rad].
    #[arg(long = "tracking-limit-rad")]
    pub tracking_limit: Option<f64>,
    /// RMS phase current limit [A] (thermal).
    #[arg(long = "rms-limit-a")]
    pub rms_limit: Option<f64>,
    /// Limit on the RMS motor torque over the cycle [N m] (thermal check;
    /// default: the motor's `rated_torque_nm`, if the machine file gives it)
    #[arg(long = "rms-torque-limit-nm")]
    pub rms_torque_limit: Option<f64>,
}

#[derive(clap::Args)]
pub struct DoctorArgs {
    /// Random candidates to run on every backend.
    #[arg(long, default_value_t = 1024)]
    pub candidates: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct CaseArgs {
    /// Machine file (TOML); default: the embedded reference machine.
    #[arg(long, value_name = "F")]
    pub machine: Option<PathBuf>,
    /// Profile file (TOML); default: the embedded reference cycle.
    #[arg(long, value_name = "F")]
    pub profile: Option<PathBuf>,
    /// Override the master speed [rpm].
    #[arg(long, value_name = "R")]
    pub rpm: Option<f64>,
    /// Scale the moves so that the largest stroke is S degrees.
    #[arg(long = "stroke-deg", value_name = "S")]
    pub stroke_deg: Option<f64>,
}

#[derive(clap::Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub case: CaseArgs,
    /// Replace the law of every move: 345, cycloidal, modified-trapezoid, modified-sine,
    /// cubic-spline, quintic-spline (splines start from the 3-4-5 law's knot samples).
    #[arg(long, value_name = "L")]
    pub law: Option<String>,
    /// Intervals per move of a spline given by --law (default 12).
    #[arg(long, value_name = "N")]
    pub intervals: Option<usize>,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Write the trace (CSV), plots (SVG) and result (JSON) into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Which simulator: the f64 reference (default), or the f32 batch kernel on
    /// the CPU, the GPU, or auto (a hardware GPU if any, else the CPU).
    #[arg(long, value_enum, default_value_t = Backend::Reference)]
    pub backend: Backend,
    #[command(flatten)]
    pub limits: LimitArgs,
}
