//! The assembled results of a sweep folder: `results.jsonl`, `results.csv`
//! (with the design columns of a design sweep), the plots and the designs'
//! ranking and Pareto front.

use super::{designs, plot, Row, Sweep};
use crate::error::Result;
use crate::report::write_file;
use std::path::{Path, PathBuf};

/// Header of `results.csv`.
pub const CSV_HEADER: &str = "index,rpm,stroke_deg,dwell_deg,spline,intervals,baseline_energy_j,baseline_peak_torque_nm,baseline_feasible,energy_j,saving_pct,peak_torque_nm,max_tracking_error_rad,feasible,reason,evaluations,seconds,law_file";

fn opt<T: std::fmt::Display>(v: &Option<T>) -> String {
    v.as_ref().map_or(String::new(), |x| x.to_string())
}

/// The rows as `results.csv`.
pub fn csv(rows: &[Row]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\",{},{:.3},{}\n",
            r.index,
            r.rpm,
            opt(&r.stroke_deg),
            opt(&r.dwell_deg),
            r.spline,
            r.intervals,
            opt(&r.baseline_energy_j),
            opt(&r.baseline_peak_torque_nm),
            opt(&r.baseline_feasible),
            opt(&r.energy_j),
            opt(&r.saving_pct),
            opt(&r.peak_torque_nm),
            opt(&r.max_tracking_error_rad),
            r.feasible,
            r.reason.as_deref().unwrap_or("").replace('"', "'"),
            r.evaluations,
            r.seconds,
            r.law_file.as_deref().unwrap_or("")
        );
    }
    s
}

/// The files `write_results` writes.
pub const RESULT_FILES: [&str; 4] = ["results.jsonl", "results.csv", "saving_map.svg", "energy_vs_speed.svg"];

/// The files `write_results` adds for a sweep with design axes.
pub const DESIGN_FILES: [&str; 3] = ["designs.csv", "pareto.csv", "pareto.svg"];

/// The files `write_results` adds for a design sweep over a machine of several axes.
pub const MACHINE_DESIGN_FILES: [&str; 2] = ["pareto_power.csv", "pareto_power.svg"];

/// The result files of this sweep: a plot over an axis needs two values on
/// it (`energy_vs_speed.svg` two speeds, `saving_map.svg` two speeds or two
/// strokes); a plot of one value would be an empty frame.
pub fn result_files(sw: &Sweep) -> Vec<&'static str> {
    let mut v: Vec<&str> = RESULT_FILES
        .iter()
        .copied()
        .filter(|f| match *f {
            "energy_vs_speed.svg" => sw.rpm.len() > 1,
            "saving_map.svg" => sw.rpm.len() > 1 || sw.stroke_deg.len() > 1,
            _ => true,
        })
        .collect();
    if sw.designs.is_some() {
        v.extend(DESIGN_FILES);
        if sw.multi.is_some() {
            v.extend(MACHINE_DESIGN_FILES);
        }
    }
    v
}

/// `results.csv` of a design sweep or a sweep over a machine of several
/// axes: the columns of `csv`, then the RMS torque, the machine's bus
/// figures (several axes) and one column per design axis.
pub fn design_csv(sw: &Sweep, rows: &[Row]) -> String {
    let axes: Vec<String> = sw.designs.as_ref().map_or(vec![], |d| d.axes.iter().map(|a| a.name().to_string()).collect());
    let multi = sw.multi.is_some();
    let base = csv(rows);
    let mut lines = base.lines();
    let bus = if multi { ",peak_grid_power_w,brake_j,separate_bus_energy_j,baseline_peak_grid_power_w" } else { "" };
    let mut s =
        format!("{},rms_torque_nm{bus}{}\n", lines.next().unwrap_or(CSV_HEADER), axes.iter().map(|a| format!(",{a}")).collect::<String>());
    for (line, r) in lines.zip(rows) {
        let cells: String = axes
            .iter()
            .map(|a| format!(",{}", r.design.get(a).map_or(String::new(), |v| v.as_str().map_or_else(|| v.to_string(), str::to_string))))
            .collect();
        let bus = if multi {
            format!(
                ",{},{},{},{}",
                opt(&r.peak_grid_power_w),
                opt(&r.brake_j),
                opt(&r.separate_bus_energy_j),
                opt(&r.baseline_peak_grid_power_w)
            )
        } else {
            String::new()
        };
        s += &format!("{line},{}{bus}{cells}\n", opt(&r.rms_torque_nm));
    }
    s
}

/// Write `results.jsonl`, `results.csv` and the plots for the rows at hand.
pub fn write_results(out: &Path, sw: &Sweep, rows: &[Row]) -> Result<Vec<PathBuf>> {
    let jsonl: String = rows.iter().map(|r| serde_json::to_string(r).expect("json") + "\n").collect();
    let mut files = vec![];
    let wanted = result_files(sw);
    for (name, text) in [
        ("results.jsonl", jsonl),
        ("results.csv", if sw.designs.is_some() || sw.multi.is_some() { design_csv(sw, rows) } else { csv(rows) }),
        ("saving_map.svg", plot::saving_map(&sw.name, rows)),
        ("energy_vs_speed.svg", plot::energy_vs_speed(&sw.name, rows)),
    ] {
        if !wanted.contains(&name) {
            continue;
        }
        let p = out.join(name);
        write_file(&p, &text)?;
        files.push(p);
    }
    if sw.designs.is_some() {
        use designs::Front;
        let mut written = vec![
            ("designs.csv", designs::designs_csv(sw, rows)),
            ("pareto.csv", designs::pareto_csv(sw, rows, Front::PeakTorque)),
            ("pareto.svg", designs::pareto_svg(sw, rows, Front::PeakTorque)),
        ];
        if sw.multi.is_some() {
            written.push(("pareto_power.csv", designs::pareto_csv(sw, rows, Front::PeakGridPower)));
            written.push(("pareto_power.svg", designs::pareto_svg(sw, rows, Front::PeakGridPower)));
        }
        for (name, text) in written {
            let p = out.join(name);
            write_file(&p, &text)?;
            files.push(p);
        }
    }
    Ok(files)
}
