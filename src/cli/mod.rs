//! The `ecocam` command line: flags (`args`), output (`out`, `progress`) and
//! the commands, each a thin layer over the library. The execution settings
//! are set here once, from the flags and, as fallbacks, the environment.

pub mod args;
mod export;
mod identify;
mod multi;
pub mod out;
mod progress;
mod single;

use args::{Cli, Cmd};
use ecocam::sim::gpu::{GpuSettings, DEFAULT_CHUNK};
use ecocam::sim::Execution;
use ecocam::sweep::file::MAX_POINTS;
use ecocam::{Error, Result};

/// A positive whole number from an environment variable, or its default;
/// anything else set there is an input error naming the variable.
fn env_count(name: &str, default: usize) -> Result<usize> {
    match std::env::var(name) {
        Err(std::env::VarError::NotPresent) => Ok(default),
        Err(std::env::VarError::NotUnicode(v)) => {
            Err(Error::input(format!("{name} = {v:?}: not text; set a positive whole number or unset it")))
        }
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(n) if n > 0 => Ok(n),
            Err(e) if *e.kind() == std::num::IntErrorKind::PosOverflow => Err(Error::input(format!(
                "{name} = {v:?}: above the largest count this machine holds ({}); set a smaller whole number",
                usize::MAX
            ))),
            _ => Err(Error::input(format!(
                "{name} = {v:?}: must be a positive whole number (digits only), or unset for the default {default}"
            ))),
        },
    }
}

/// The execution settings of this run: `--lanes`, and the GPU's from
/// `ECOCAM_ADAPTER`, `ECOCAM_NO_PASSTHROUGH` and `ECOCAM_GPU_CHUNK`.
fn execution(cli: &Cli) -> Result<Execution> {
    if let Some(w) = cli.lanes {
        ecocam::sim::batch::validate_lanes(w)?;
    }
    let gpu = GpuSettings {
        adapter: std::env::var("ECOCAM_ADAPTER").ok(),
        passthrough: std::env::var_os("ECOCAM_NO_PASSTHROUGH").is_none(),
        chunk: env_count("ECOCAM_GPU_CHUNK", DEFAULT_CHUNK)?,
    };
    Ok(Execution { lanes: cli.lanes, gpu, ..Execution::default() })
}

/// Run the parsed command line.
pub fn run(cli: &Cli) -> Result<()> {
    let exec = execution(cli)?;
    let max_points = || env_count("ECOCAM_MAX_POINTS", MAX_POINTS);
    match &cli.cmd {
        Cmd::Simulate(a) => single::run_simulate(a, &exec),
        Cmd::Doctor(a) => single::run_doctor(a, &exec),
        Cmd::Optimize(a) => single::run_optimize(a, &exec),
        Cmd::Sweep(a) => single::run_sweep(a, &exec, max_points()?),
        Cmd::Merge(a) => single::run_merge(a, max_points()?),
        Cmd::Bound(a) => single::run_bound(a),
        Cmd::Export(a) => export::run(a),
        Cmd::Identify(a) => identify::run(a),
    }
}
