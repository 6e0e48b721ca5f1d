//! Commands on a machine of several axes on one bus (a machine file with
//! `[[axis]]` tables): `simulate`, `optimize`, `bound`.

use super::args::*;
use super::out::{diag, out, outln};
use ecocam::multi::MultiAxis;
use ecocam::report;
use ecocam::sim::multi::simulate_machine;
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
    MultiAxis::from_file(p).map(Some)
}

/// The case flags a machine of several axes takes: `--rpm` (one master);
/// `--profile` and `--stroke-deg` belong to one axis.
pub fn machine_case(m: MultiAxis, c: &CaseArgs) -> Result<MultiAxis> {
    if c.profile.is_some() {
        return Err(Error::input("--profile: a machine of several axes names each axis's profile in its [[axis]] tables"));
    }
    if c.stroke_deg.is_some() {
        return Err(Error::input("--stroke-deg: applies to a one-axis machine; a machine of several axes takes each axis's strokes from its profile"));
    }
    match c.rpm {
        Some(r) => m.with_rpm(r),
        None => Ok(m),
    }
}

pub fn run_simulate(a: &SimulateArgs, exec: &Execution, m: MultiAxis) -> Result<()> {
    let m = machine_case(m, &a.case)?;
    if a.law.is_some() || a.intervals.is_some() {
        return Err(Error::input("--law, --intervals: a machine of several axes runs each axis's profile as its file says"));
    }
    let label = format!("machine {} ({} axes)", a.case.machine.as_ref().map_or(String::new(), |p| p.display().to_string()), m.axes.len());
    let (r, backend) = if a.backend == Backend::Reference {
        (simulate_machine(&m, &SimOptions { trace: a.out.is_some() })?, "reference".to_string())
    } else {
        let mut ev = Evaluator::open(&Execution { backend: a.backend, ..exec.clone() })?;
        let r = ev.evaluate_machine(&m);
        for n in ev.take_notices() {
            diag!("ecocam: {n}");
        }
        let mut r = r?;
        if a.out.is_some() {
            // The batch kernels keep no trace: the plots and CSV come from the f64 reference.
            let t = simulate_machine(&m, &SimOptions { trace: true })?;
            r.trace = t.trace;
            for (x, y) in r.axes.iter_mut().zip(t.axes) {
                x.alone.trace = y.alone.trace;
            }
        }
        (r, ev.active().to_string())
    };
    let rep = report::machine::MachineReport::new(&m, &r, &backend, &label);
    let json = serde_json::to_string_pretty(&rep).expect("json");
    if a.json {
        outln!("{json}");
    } else {
        out!("{}", report::machine::summary(&format!("ecocam simulate: {label} [backend {backend}]"), &m, &r));
    }
    if let Some(dir) = &a.out {
        let files = report::machine::write_simulation(dir, &m, &r, &json)?;
        if !a.json {
            for f in files {
                outln!("wrote {}", f.display());
            }
        }
    }
    Ok(())
}
