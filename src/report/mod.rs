//! Output: readable summaries, CSV traces, SVG plots of laws and power.

pub mod svg;

use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::Machine;
use crate::sim::{SimResult, TraceRow};
use std::path::Path;
use svg::{Figure, Panel, Series, COLORS};

const DEG: f64 = 180.0 / std::f64::consts::PI;

/// Write a file, creating its folder; atomic (temporary file + rename), so an
/// interrupted run never leaves a half-written output.
pub fn write_file(path: &Path, contents: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let tmp = path.with_extension("tmp~");
    std::fs::write(&tmp, contents).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// The readable summary of one simulation.
pub fn summary(title: &str, m: &Machine, law: &MotionLaw, r: &SimResult) -> String {
    let l = &r.ledger;
    let mut s = String::new();
    s += &format!("{title}\n");
    s += &format!(
        "  cycle {:.1}° master = {:.4} s, {} current ticks of {:.1} µs, {} warm-up cycle(s)\n",
        law.cycle_deg,
        law.period,
        r.ticks_per_cycle,
        m.drive.t_i * 1e6,
        m.warmup_cycles
    );
    s += &format!("mains energy per cycle   {:>10.4} J\n", r.energy_j);
    for (name, v) in [
        ("copper", l.copper_j),
        ("friction", l.friction_j),
        ("brake", l.brake_j),
        ("Δ kinetic", l.kinetic_j),
        ("Δ potential", l.potential_j),
        ("Δ magnetic", l.magnetic_j),
        ("Δ capacitor", l.capacitor_j),
    ] {
        s += &format!("  {name:<22} {v:>10.4} J\n");
    }
    s += &format!("  {:<22} {:>10.2e} J\n", "ledger residual", r.ledger_residual_j);
    s += &format!("peak torque              {:>10.3} N m   (limit {:.1} N m)\n", r.peak_torque_nm, m.motor.m_max);
    s += &format!("max tracking error       {:>10.5} rad ({:.3}°)\n", r.max_tracking_error_rad, r.max_tracking_error_rad * DEG);
    s += &format!("RMS phase current        {:>10.3} A\n", r.rms_current_a);
    if r.intervals.len() <= 40 {
        s += "per interval:  segment interval  master° from → to   peak N m   track rad\n";
        for iv in &r.intervals {
            s += &format!(
                "               {:>7} {:>8}  {:>8.1} → {:<8.1} {:>8.3}   {:>9.5}\n",
                iv.segment + 1,
                iv.index + 1,
                law.master_deg(iv.t_start_s),
                law.master_deg(iv.t_end_s),
                iv.peak_torque_nm,
                iv.max_tracking_error_rad
            );
        }
    }
    s
}

/// Trace of the measured cycle as CSV.
pub fn trace_csv(rows: &[TraceRow]) -> String {
    let mut s = String::with_capacity(rows.len() * 200);
    s += TraceRow::HEADER;
    s.push('\n');
    for r in rows {
        s += &r.csv();
        s.push('\n');
    }
    s
}

/// θ, ω, α, jerk of one or more laws against master angle.
pub fn law_figure(title: &str, laws: &[(&str, &MotionLaw)]) -> Figure {
    let n = 1500;
    let mut panels: Vec<Panel> = ["θ [deg]", "ω [rad/s]", "α [rad/s²]", "jerk [rad/s³]"]
        .iter()
        .map(|l| Panel { y_label: l.to_string(), series: vec![] })
        .collect();
    for (li, (name, law)) in laws.iter().enumerate() {
        let mut cols = vec![vec![]; 4];
        for i in 0..=n {
            let t = (i as f64 / n as f64 * law.period).min(law.period * (1.0 - 1e-12));
            let k = law.eval(t);
            let x = law.master_deg(t);
            cols[0].push((x, k.pos * DEG));
            cols[1].push((x, k.vel));
            cols[2].push((x, k.acc));
            cols[3].push((x, k.jerk));
        }
        for (p, pts) in panels.iter_mut().zip(cols) {
            p.series.push(Series { name: name.to_string(), points: pts, color: COLORS[li % COLORS.len()] });
        }
    }
    Figure { title: title.to_string(), x_label: "master angle [deg]".into(), panels }
}

/// Mains and inverter power against time (the paper's Figs. 6-7).
pub fn power_figure(title: &str, traces: &[(&str, &[TraceRow])], block: usize) -> Figure {
    // Per-tick power carries the cascade's ripple at the position period; the
    // plot shows the mean over blocks of `block` ticks (the CSV has every tick).
    let mut mains = Panel { y_label: format!("mains power [W], mean of {block} ticks"), series: vec![] };
    let mut inv = Panel { y_label: format!("inverter power [W], mean of {block} ticks"), series: vec![] };
    let mean = |rows: &[TraceRow], f: fn(&TraceRow) -> f64| -> Vec<(f64, f64)> {
        rows.chunks(block.max(1)).map(|c| (c[0].t_s, c.iter().map(f).sum::<f64>() / c.len() as f64)).collect()
    };
    for (i, (name, rows)) in traces.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        mains.series.push(Series { name: name.to_string(), points: mean(rows, |r| r.p_mains_w), color: c });
        inv.series.push(Series { name: name.to_string(), points: mean(rows, |r| r.p_inverter_w), color: c });
    }
    Figure { title: title.to_string(), x_label: "time in cycle [s]".into(), panels: vec![mains, inv] }
}

/// `--out DIR` of `simulate`: trace CSV, law and power plots, summary JSON.
pub fn write_simulation(dir: &Path, m: &Machine, law: &MotionLaw, r: &SimResult, json: &str) -> Result<Vec<std::path::PathBuf>> {
    let rows = r.trace.as_deref().unwrap_or(&[]);
    let files = [
        ("trace.csv", trace_csv(rows)),
        ("law.svg", law_figure("motion law", &[("law", law)]).render()),
        ("power.svg", power_figure("power over the measured cycle", &[("law", rows)], m.drive.pos_every as usize).render()),
        ("result.json", json.to_string()),
    ];
    let mut out = vec![];
    for (name, text) in files {
        let p = dir.join(name);
        write_file(&p, &text)?;
        out.push(p);
    }
    Ok(out)
}
