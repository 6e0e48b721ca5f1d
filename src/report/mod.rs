//! Output: readable summaries, CSV traces, SVG plots of laws and power.

pub mod identify;
pub mod json;
pub mod multi;

pub mod svg;

use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::Machine;
use crate::sim::{SimResult, TraceRow};
use std::path::Path;
use svg::{Figure, Panel, Series, COLORS};

const DEG: f64 = 180.0 / std::f64::consts::PI;

/// Create a folder and its parents; where that fails because a part of the
/// path is a file or a dangling or looping link, the error says which part
/// and what it is (`files::nearest_existing`, the preflight's own walk).
pub fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| crate::files::nearest_existing(dir, dir).err().unwrap_or_else(|| Error::io(dir, e)))
}

/// Write a file, creating its folder; atomic (temporary file + rename), so an
/// interrupted run never leaves a half-written output.
pub fn write_file(path: &Path, contents: &str) -> Result<()> {
    // What may be replaced: a regular file (through a link to one), or nothing.
    let path = &crate::files::destination(path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        create_dir(dir)?;
    }
    // A temporary name of this process and call: concurrent writers (shards
    // of a sweep in one folder) never rename each other's files.
    static SEQ: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = path.file_name().map_or("out".into(), |f| f.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.{}.{n}.tmp", std::process::id()));
    std::fs::write(&tmp, contents).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// A duration for an estimate: `42 s`, `12 min`, `3.5 h`, `9.0 days`, `2.1 years`.
pub fn duration(secs: f64) -> String {
    match secs {
        s if s < 120.0 => format!("{s:.0} s"),
        s if s < 7200.0 => format!("{:.0} min", s / 60.0),
        s if s < 172_800.0 => format!("{:.1} h", s / 3600.0),
        s if s < 2.0 * 31_557_600.0 => format!("{:.1} days", s / 86_400.0),
        s => format!("{:.1} years", s / 31_557_600.0),
    }
}

/// `x` with `decimals` decimals, or in exponent form where that would show
/// fewer than two significant digits (a Δ magnetic of 3e-6 J is not "0.0000").
pub fn fixed(x: f64, decimals: usize) -> String {
    if x != 0.0 && x.abs() < 10f64.powi(1 - decimals as i32) {
        format!("{x:.2e}")
    } else {
        format!("{x:.decimals$}")
    }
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
        s += &format!("  {name:<22} {:>10} J\n", fixed(v, 4));
    }
    s += &format!("  {:<22} {:>10.2e} J\n", "ledger residual", r.ledger_residual_j);
    s += &format!("peak torque              {:>10.3} N m   (limit {:.1} N m)\n", r.peak_torque_nm, m.motor.m_max);
    s += &format!("max tracking error       {:>10.5} rad ({:.3}°)\n", r.max_tracking_error_rad, r.max_tracking_error_rad * DEG);
    s += &format!("RMS phase current        {:>10.3} A\n", r.rms_current_a);
    match m.motor.rated_torque {
        Some(rt) => {
            s += &format!(
                "RMS motor torque         {:>10.3} N m   (rated {rt:.1} N m{})\n",
                r.rms_torque_nm,
                if r.rms_torque_nm > rt { ": ABOVE the rating" } else { "" }
            )
        }
        None => s += &format!("RMS motor torque         {:>10.3} N m\n", r.rms_torque_nm),
    }
    if m.gear != crate::machine::Gear::direct() {
        s += &format!("gearbox                  ratio {} (motor turns per mechanism turn); tracking error mechanism-side\n", m.gear.ratio);
    }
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

/// A verdict as the text reports say it: every limit holds, or which break.
pub fn verdict_text(v: &crate::opt::limits::Verdict) -> String {
    verdict_words(v, "hold", "this law")
}

/// A verdict in words: the limits `hold` (where) or, NOT FEASIBLE, each
/// broken one on its own line (`with` says with what).
pub(crate) fn verdict_words(v: &crate::opt::limits::Verdict, hold: &str, with: &str) -> String {
    if v.feasible {
        return format!("limits                   {hold} (peak torque, RMS torque against the rating, tracking)\n");
    }
    let mut s = format!("NOT FEASIBLE: the machine breaks its limits with {with}:\n");
    for x in &v.violations {
        s += &format!("  - {x}\n");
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
    let mut panels: Vec<Panel> =
        ["θ [deg]", "ω [rad/s]", "α [rad/s²]", "jerk [rad/s³]"].iter().map(|l| Panel { y_label: l.to_string(), series: vec![] }).collect();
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

/// The paper's Table 2, side by side with this run.
pub fn optimize_table(label: &str, reference_case: bool, base: &SimResult, results: &[crate::opt::run::OptResult]) -> String {
    let mut s = format!("ecocam optimize: {label}\n");
    let paper = |spline: &str| match spline {
        "cubic" => "32.4 J (-30.0 %)",
        "quintic" => "33.2 J (-28.3 %)",
        _ => "",
    };
    s += "law                      energy      saving   peak torque  max track   feasible  evals   time";
    s += if reference_case { "    paper (simulated)\n" } else { "\n" };
    s += &format!(
        "3-4-5 polynomial       {:>8.3} J         -   {:>8.2} N m  {:>7.4} rad   {:>5}        1  {:>5}    {}\n",
        base.energy_j,
        base.peak_torque_nm,
        base.max_tracking_error_rad,
        "-",
        "-",
        if reference_case { "46.3 J" } else { "" }
    );
    for r in results {
        s += &format!(
            "optimal {:<8} n={:<3} {:>8.3} J  {:>7.2} %   {:>8.2} N m  {:>7.4} rad   {:>5}  {:>6}  {:>4.1} s   {}\n",
            r.spline,
            r.intervals,
            r.energy_j,
            crate::opt::saving_pct(r.energy_j, base.energy_j),
            r.peak_torque_nm,
            r.max_tracking_error_rad,
            if r.feasible { "yes" } else { "NO" },
            r.evaluations,
            r.seconds,
            if reference_case && r.intervals == 12 { paper(&r.spline) } else { "" }
        );
        for v in &r.violations {
            s += &format!("  NOT FEASIBLE: {v}\n");
        }
        if r.levels.len() > 1 {
            for l in &r.levels {
                s += &format!(
                    "  level n={:<3} {:>8.3} J  {:>7} %   {:>5}  {:>6} evaluations {:>6.2} s\n",
                    l.intervals,
                    l.energy_j,
                    l.saving_pct.map_or("-".into(), |v| format!("{v:.2}")),
                    if l.feasible { "yes" } else { "NO" },
                    l.evaluations,
                    l.seconds
                );
            }
        }
        if let Some(why) = &r.levels_stop {
            s += &format!("  levels: {why}\n");
        }
        for st in &r.stages {
            s += &format!(
                "  {:<10} {:>4} iterations {:>6} evaluations {:>6.2} s{}\n",
                st.name,
                st.iterations,
                st.evaluations,
                st.seconds,
                st.stop.as_ref().map_or(String::new(), |w| format!("  (stopped: {w})"))
            );
        }
    }
    if reference_case {
        s += "Energies are the f64 reference's. The paper's mechanism is not published: this machine is a reconstruction\n(docs/model.md, \"The reference case\"), so compare savings, not joules.\n";
    }
    s
}

/// A profile as TOML that `ecocam simulate --profile` reads back.
pub fn profile_toml(p: &crate::law::Profile, title: &str) -> String {
    use crate::law::{LawSpec, SegmentSpec};
    let mut s = format!("# {title}\nname = \"{title}\"\nmaster_rpm = {:?}\nstart_deg = {:?}\n", p.master_rpm, p.start_deg);
    let l = &p.limits;
    if !l.is_empty() {
        s += "\n[limits]\n";
        if let Some(v) = l.vel_max {
            s += &format!("velocity_max_rad_s = {v:?}\n");
        }
        if let Some(v) = l.acc_max {
            s += &format!("acceleration_max_rad_s2 = {v:?}\n");
        }
        if let Some(v) = l.jerk_max {
            s += &format!("jerk_max_rad_s3 = {v:?}\n");
        }
        if let Some(v) = l.pos_min {
            s += &format!("position_min_deg = {:?}\n", v.to_degrees());
        }
        if let Some(v) = l.pos_max {
            s += &format!("position_max_deg = {:?}\n", v.to_degrees());
        }
    }
    for seg in &p.segments {
        s += &format!("\n[[segment]]\nmaster_deg = {:?}\n", seg.master_deg);
        match &seg.spec {
            SegmentSpec::Dwell => s += "type = \"dwell\"\n",
            SegmentSpec::Move { to_deg, law } => {
                s += &format!("type = \"move\"\nto_deg = {to_deg:?}\n");
                match law {
                    LawSpec::Classic(c) => s += &format!("law = \"{}\"\n", c.name()),
                    LawSpec::Spline { degree, intervals, free_deg } => {
                        s += &format!("law = \"{}-spline\"\nintervals = {intervals}\n", degree.name());
                        if let Some(f) = free_deg {
                            let v: Vec<String> = f.iter().map(|x| format!("{x:?}")).collect();
                            s += &format!("free_points_deg = [{}]\n", v.join(", "));
                        }
                    }
                }
            }
        }
    }
    s
}

/// `--out DIR` of `optimize`: per optimum a profile and a cam table; plots
/// comparing the laws and their mains power; the results as JSON.
pub fn write_optimization(
    dir: &Path,
    m: &Machine,
    base_law: &MotionLaw,
    base: &SimResult,
    results: &[crate::opt::run::OptResult],
    cam_step: f64,
) -> Result<Vec<std::path::PathBuf>> {
    let mut out = vec![];
    let mut laws: Vec<(String, MotionLaw)> = vec![("3-4-5".into(), base_law.clone())];
    let mut traces: Vec<(String, Vec<TraceRow>)> = vec![("3-4-5".into(), base.trace.clone().unwrap_or_default())];
    for r in results {
        let law = r.profile.build()?;
        // A law that breaks a limit is not an optimum: its files say so.
        let name = format!("{}-{}", if r.feasible { "optimal" } else { "infeasible" }, r.spline);
        let files = [
            (
                format!("{name}.toml"),
                profile_toml(&r.profile, &format!("{name} spline, n = {}, {:.3} J per cycle", r.intervals, r.energy_j)),
            ),
            (
                if r.feasible { format!("cam-{}.csv", r.spline) } else { format!("cam-infeasible-{}.csv", r.spline) },
                crate::export::write::points_csv(
                    &crate::export::table::Table::sample(
                        &law,
                        crate::export::table::intervals_of_step(&law, cam_step, "setting `cam_step_deg`")?,
                        0.0,
                    ),
                    &crate::export::table::Frame::degrees(),
                    true,
                )?,
            ),
        ];
        for (f, text) in files {
            let p = dir.join(f);
            write_file(&p, &text)?;
            out.push(p);
        }
        let tr = crate::sim::simulate(m, &law, &crate::sim::SimOptions { trace: true })?.trace.unwrap_or_default();
        traces.push((name.clone(), tr));
        laws.push((name, law));
    }
    let lr: Vec<(&str, &MotionLaw)> = laws.iter().map(|(n, l)| (n.as_str(), l)).collect();
    let tr: Vec<(&str, &[TraceRow])> = traces.iter().map(|(n, t)| (n.as_str(), t.as_slice())).collect();
    for (f, text) in [
        ("laws.svg".to_string(), law_figure("motion laws (cf. the paper's Fig. 6)", &lr).render()),
        (
            "power.svg".to_string(),
            power_figure("mains and inverter power (cf. the paper's Fig. 7)", &tr, m.drive.pos_every as usize).render(),
        ),
        ("results.json".to_string(), serde_json::to_string_pretty(results).expect("json")),
    ] {
        let p = dir.join(f);
        write_file(&p, &text)?;
        out.push(p);
    }
    Ok(out)
}

#[cfg(test)]
mod fixed_tests {
    use super::{duration, fixed};

    #[test]
    fn small_values_keep_two_significant_digits() {
        assert_eq!(fixed(1.39e-7, 4), "1.39e-7");
        assert_eq!(fixed(-6.33e-4, 4), "-6.33e-4");
        assert_eq!(fixed(0.0123, 4), "0.0123");
        assert_eq!(fixed(46.457135, 4), "46.4571");
        assert_eq!(fixed(0.0, 4), "0.0000");
        assert_eq!(fixed(0.05, 3), "0.050");
        assert_eq!(fixed(0.004, 3), "4.00e-3");
    }

    #[test]
    fn durations_pick_their_unit() {
        assert_eq!(duration(42.0), "42 s");
        assert_eq!(duration(20_408.0), "5.7 h");
        assert_eq!(duration(86_400.0 * 9.0), "9.0 days");
        assert_eq!(duration(31_557_600.0 * 3.0), "3.0 years");
    }
}
