//! Reports of a machine of several axes on one bus (model §8): the text
//! summary, the JSON of `simulate --machine` (its keys are an interface), and
//! the `--out` files (per-axis traces, the bus's trace, power plots).

use super::svg::{Figure, Panel, Series, COLORS};
use super::{trace_csv, write_file};
use crate::error::Result;
use crate::multi::MultiAxis;
use crate::sim::multi::{BusRow, MultiResult};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// `ecocam simulate --machine <several axes> --json`: the machine's figures,
/// its axes, the backend and the case.
#[derive(Clone, Debug, Serialize)]
pub struct MultiReport<'a> {
    /// The result (`energy_j`, `brake_j`, `peak_grid_power_w`, …, `axes[]`).
    #[serde(flatten)]
    pub result: &'a MultiResult,
    /// What sharing the bus saves against buses of their own [J].
    pub sharing_saves_j: f64,
    /// The backend that ran.
    pub backend: &'a str,
    /// The machine, in words.
    pub case: String,
    /// Master speed [rpm].
    pub master_rpm: f64,
    /// Master angle of one cycle [deg].
    pub cycle_master_deg: f64,
    /// The common bus: capacitance [F], rectified level and brake clamp [V].
    pub bus: BusInfo,
    /// Every axis's limits hold (each axis's own verdict is in `axes[]`).
    pub feasible: bool,
    /// The limits broken, each named by its axis.
    pub violations: Vec<String>,
}

/// The common bus of a report.
#[derive(Clone, Debug, Serialize)]
pub struct BusInfo {
    /// `C` [F].
    pub capacitance_f: f64,
    /// `v̄_dc` [V].
    pub vdc_v: f64,
    /// `v_brake` [V].
    pub vbrake_v: f64,
}

impl<'a> MultiReport<'a> {
    /// The report of `r`, a cycle of `m`.
    pub fn new(m: &MultiAxis, r: &'a MultiResult, backend: &'a str, case: &str, verdict: &crate::opt::limits::Verdict) -> MultiReport<'a> {
        MultiReport {
            feasible: verdict.feasible,
            violations: verdict.violations.clone(),
            result: r,
            sharing_saves_j: r.separate_bus_energy_j - r.energy_j,
            backend,
            case: case.to_string(),
            master_rpm: m.master_rpm,
            cycle_master_deg: m.cycle_deg(),
            bus: BusInfo { capacitance_f: m.bus.c, vdc_v: m.bus.vdc, vbrake_v: m.bus.vbrake },
        }
    }
}

/// The machine's verdict in words: every axis's limits hold, or each broken
/// limit named by its axis.
pub fn verdict_text(v: &crate::opt::limits::Verdict) -> String {
    super::verdict_words(v, "hold on every axis", "these laws")
}

/// The readable summary of one cycle of a machine.
pub fn summary(title: &str, m: &MultiAxis, r: &MultiResult) -> String {
    let mut s = format!("{title}\n");
    s += &format!(
        "  {} axes from one master at {} rpm: cycle {:.1}° = {:.4} s, {} current ticks; common bus {:.0} µF, {} V, brake at {} V\n",
        m.axes.len(),
        m.master_rpm,
        m.cycle_deg(),
        r.period_s,
        r.ticks_per_cycle,
        m.bus.c * 1e6,
        m.bus.vdc,
        m.bus.vbrake
    );
    s += &format!(
        "mains energy per cycle   {:>10.4} J   (separate buses: {:.4} J, sharing saves {:.4} J)\n",
        r.energy_j,
        r.separate_bus_energy_j,
        r.separate_bus_energy_j - r.energy_j
    );
    s += &format!(
        "  brake                  {:>10} J   (separate buses: {} J)\n",
        super::fixed(r.brake_j, 4),
        super::fixed(r.separate_bus_brake_j, 4)
    );
    s += &format!("  Δ capacitor            {:>10} J\n", super::fixed(r.capacitor_j, 4));
    s += &format!("  ledger residual        {:>10.2e} J\n", r.ledger_residual_j);
    s += &format!(
        "peak mains power         {:>10.1} W{}\n",
        r.peak_grid_power_w,
        r.separate_bus_peak_grid_power_w.map_or(String::new(), |p| format!("   (separate buses: {p:.1} W)"))
    );
    s += &format!("mean mains power         {:>10.1} W\n", r.mean_grid_power_w);
    s += &format!("bus voltage              {:>10.1} … {:.1} V (swing {:.1} V)\n", r.bus_voltage_min_v, r.bus_voltage_max_v, r.bus_swing_v);
    s += "axis          phase°   inverter J   copper J  friction J   peak N m   RMS N m   track rad   alone on its bus J\n";
    for a in &r.axes {
        s += &format!(
            "{:<12} {:>7.2} {:>12.4} {:>10.4} {:>11.4} {:>10.3} {:>9.3} {:>11.5} {:>12.4}\n",
            a.name,
            a.phase_deg,
            a.inverter_energy_j,
            a.copper_j,
            a.friction_j,
            a.peak_torque_nm,
            a.rms_torque_nm,
            a.max_tracking_error_rad,
            a.separate_bus_energy_j
        );
    }
    s
}

/// The bus's trace of the measured cycle as CSV.
pub fn bus_csv(rows: &[BusRow]) -> String {
    let mut s = format!("{}\n", BusRow::HEADER);
    for r in rows {
        s += &r.csv();
        s.push('\n');
    }
    s
}

/// Mains, brake and every axis's inverter power against the master angle,
/// as means over blocks of `block` ticks.
pub fn power_figure(title: &str, m: &MultiAxis, r: &MultiResult, block: usize) -> Figure {
    let block = block.max(1);
    let cycle = m.cycle_deg();
    let mut bus = Panel { y_label: format!("bus power [W], mean of {block} ticks"), series: vec![] };
    let mut axes = Panel { y_label: format!("inverter power per axis [W], mean of {block} ticks"), series: vec![] };
    if let Some(rows) = &r.trace {
        let mean = |f: fn(&BusRow) -> f64| -> Vec<(f64, f64)> {
            rows.chunks(block).map(|c| (c[0].master_deg, c.iter().map(f).sum::<f64>() / c.len() as f64)).collect()
        };
        bus.series.push(Series { name: "mains".into(), points: mean(|b| b.p_mains_w), color: COLORS[0] });
        bus.series.push(Series { name: "brake".into(), points: mean(|b| b.p_brake_w), color: COLORS[1 % COLORS.len()] });
        bus.series.push(Series { name: "all inverters".into(), points: mean(|b| b.p_inverters_w), color: COLORS[2 % COLORS.len()] });
    }
    for (i, a) in r.axes.iter().enumerate() {
        if let Some(rows) = &a.alone.trace {
            let pts = rows
                .chunks(block)
                .map(|c| (c[0].t_s / r.period_s * cycle, c.iter().map(|x| x.p_inverter_w).sum::<f64>() / c.len() as f64))
                .collect();
            axes.series.push(Series { name: a.name.clone(), points: pts, color: COLORS[i % COLORS.len()] });
        }
    }
    Figure { title: title.to_string(), x_label: "master angle [deg]".into(), panels: vec![bus, axes] }
}

/// `--out DIR` of `simulate` for a machine: `trace-<axis>.csv` per axis
/// (its rows; mains power and bus voltage are the common bus's), `bus.csv`,
/// `power.svg` and `result.json`.
pub fn write_simulation(dir: &Path, m: &MultiAxis, r: &MultiResult, json: &str) -> Result<Vec<PathBuf>> {
    let mut files = vec![];
    for a in &r.axes {
        let p = dir.join(format!("trace-{}.csv", a.name));
        write_file(&p, &trace_csv(a.alone.trace.as_deref().unwrap_or(&[])))?;
        files.push(p);
    }
    let block = m.axes.iter().map(|a| a.machine.drive.pos_every as usize).max().unwrap_or(1);
    for (name, text) in [
        ("bus.csv", bus_csv(r.trace.as_deref().unwrap_or(&[]))),
        ("power.svg", power_figure(&format!("{}: power over the measured cycle", m.name), m, r, block).render()),
        ("result.json", json.to_string()),
    ] {
        let p = dir.join(name);
        write_file(&p, &text)?;
        files.push(p);
    }
    Ok(files)
}

/// One axis of a candidate in `optimize --json`.
#[derive(Clone, Debug, Serialize)]
pub struct AxisPick<'a> {
    /// The axis.
    pub name: &'a str,
    /// Its phase [master deg].
    pub phase_deg: f64,
    /// Its inverter energy [J].
    pub inverter_energy_j: f64,
    /// Its peak torque [N m].
    pub peak_torque_nm: f64,
    /// Its RMS torque [N m].
    pub rms_torque_nm: f64,
    /// Its max tracking error [rad].
    pub max_tracking_error_rad: f64,
    /// The knots `q_0 … q_n` of each of its moves [deg] (empty: a law not of via-points).
    pub points: &'a [Vec<f64>],
}

/// A candidate of `optimize --json` for a machine: the machine's keys.
#[derive(Clone, Debug, Serialize)]
pub struct PickReport<'a> {
    /// Where it comes from.
    pub label: &'a str,
    /// Mains energy per cycle [J].
    pub energy_j: f64,
    /// Brake energy [J].
    pub brake_j: f64,
    /// Peak mains power [W].
    pub peak_grid_power_w: f64,
    /// Mean mains power [W].
    pub mean_grid_power_w: f64,
    /// The same axes on buses of their own [J].
    pub separate_bus_energy_j: f64,
    /// Every limit holds.
    pub feasible: bool,
    /// The broken limits.
    pub violated: &'a [String],
    /// Every axis.
    pub axes: Vec<AxisPick<'a>>,
}

impl<'a> PickReport<'a> {
    /// The report of one candidate.
    pub fn new(p: &'a crate::opt::multi::MultiPick) -> PickReport<'a> {
        let r = &p.result;
        PickReport {
            label: &p.label,
            energy_j: r.energy_j,
            brake_j: r.brake_j,
            peak_grid_power_w: r.peak_grid_power_w,
            mean_grid_power_w: r.mean_grid_power_w,
            separate_bus_energy_j: r.separate_bus_energy_j,
            feasible: p.feasible,
            violated: &p.violated,
            axes: r
                .axes
                .iter()
                .zip(&p.points)
                .map(|(a, pts)| AxisPick {
                    name: &a.name,
                    phase_deg: a.phase_deg,
                    inverter_energy_j: a.inverter_energy_j,
                    peak_torque_nm: a.peak_torque_nm,
                    rms_torque_nm: a.rms_torque_nm,
                    max_tracking_error_rad: a.max_tracking_error_rad,
                    points: pts,
                })
                .collect(),
        }
    }
}

/// `ecocam optimize --machine <several axes> --json`.
#[derive(Clone, Debug, Serialize)]
pub struct OptimizeReport<'a> {
    /// The machine, in words.
    pub case: &'a str,
    /// The joint optimum (one entry; the list keeps the one-axis shape).
    pub results: Vec<PickReport<'a>>,
    /// (a) The profiles' own laws at the file's phases.
    pub baseline: PickReport<'a>,
    /// The baseline laws at their best phases (null without a free phase).
    pub baseline_best_phase: Option<PickReport<'a>>,
    /// (b) Each axis optimised alone on its own bus, on the common bus at the file's phases.
    pub alone: PickReport<'a>,
    /// Every candidate the f64 check ran, best first.
    pub candidates: Vec<PickReport<'a>>,
    /// Saving of the optimum against the baseline [%].
    pub saving_pct: f64,
    /// Saving against the alone optima [%].
    pub saving_vs_alone_pct: f64,
    /// The stages.
    pub stages: &'a [crate::opt::run::Stage],
    /// Axes simulated by the joint stages.
    pub axis_runs: usize,
    /// Wall time [s].
    pub seconds: f64,
    /// The peak mains power limit [W].
    pub grid_power_limit_w: Option<f64>,
    /// The machine's ideal-tracking bound, the sum of its axes' (`ecocam bound`) [J].
    pub ideal_bound_j: Option<f64>,
    /// What remains between the optimum and the bound [J] (`ideal_bound_j` given).
    pub gap_to_bound_j: Option<f64>,
    /// The same as a share of the optimum [%].
    pub gap_to_bound_pct: Option<f64>,
    /// Share of the saving the bound allows (baseline − bound) that the optimum reaches [%].
    pub share_of_reachable_saving_pct: Option<f64>,
}

impl<'a> OptimizeReport<'a> {
    /// The report of `o`.
    pub fn new(case: &'a str, o: &'a crate::opt::multi::MultiOpt, grid_power_limit_w: Option<f64>) -> OptimizeReport<'a> {
        OptimizeReport {
            case,
            results: vec![PickReport::new(&o.best)],
            baseline: PickReport::new(&o.baseline),
            baseline_best_phase: o.baseline_best_phase.as_ref().map(PickReport::new),
            alone: PickReport::new(&o.alone),
            candidates: o.candidates.iter().map(PickReport::new).collect(),
            saving_pct: crate::opt::saving_pct(o.best.result.energy_j, o.baseline.result.energy_j),
            saving_vs_alone_pct: crate::opt::saving_pct(o.best.result.energy_j, o.alone.result.energy_j),
            stages: &o.stages,
            axis_runs: o.axis_runs,
            seconds: o.seconds,
            grid_power_limit_w,
            ideal_bound_j: None,
            gap_to_bound_j: None,
            gap_to_bound_pct: None,
            share_of_reachable_saving_pct: None,
        }
    }

    /// With the machine's bound: the gap that remains and the share of the reachable saving.
    pub fn with_bound(mut self, bound_j: f64) -> Self {
        let (best, base) = (self.results[0].energy_j, self.baseline.energy_j);
        self.ideal_bound_j = Some(bound_j);
        self.gap_to_bound_j = Some(best - bound_j);
        self.gap_to_bound_pct = Some(100.0 * (best - bound_j) / best);
        self.share_of_reachable_saving_pct = (base > bound_j).then(|| 100.0 * (base - best) / (base - bound_j));
        self
    }

    /// The bound line of the text report.
    pub fn bound_text(&self) -> Option<String> {
        let b = self.ideal_bound_j?;
        Some(format!(
            "ideal-tracking bound (ecocam bound): any laws and phases >= {b:.4} J on that model, the sum of the axes' bounds; the optimum is {:.4} J ({:.1} %) above it{}",
            self.gap_to_bound_j.unwrap_or(0.0),
            self.gap_to_bound_pct.unwrap_or(0.0),
            self.share_of_reachable_saving_pct.map_or(String::new(), |s| format!(", {s:.1} % of the saving the bound allows reached"))
        ))
    }
}

/// The text report of `optimize` on a machine.
pub fn optimize_table(title: &str, o: &crate::opt::multi::MultiOpt) -> String {
    let mut s = format!("{title}\n");
    s += "candidate                      energy      brake   peak kW   separate buses   feasible\n";
    let row = |p: &crate::opt::multi::MultiPick| {
        format!(
            "{:<28} {:>9.4} J {:>8} J {:>8.3} {:>12.4} J   {}\n",
            p.label,
            p.result.energy_j,
            super::fixed(p.result.brake_j, 4),
            p.result.peak_grid_power_w / 1e3,
            p.result.separate_bus_energy_j,
            if p.feasible { "yes".to_string() } else { format!("NO: {}", p.violated.join("; ")) }
        )
    };
    for p in &o.candidates {
        s += &row(p);
    }
    let (b, a) = (&o.baseline.result, &o.alone.result);
    s += &format!(
        "{} ({}): {:.4} J, {:.2} % below the baseline ({:.4} J), {:.2} % below the axes optimised alone ({:.4} J)\n",
        if o.best.feasible { "optimum" } else { "NOT FEASIBLE: no candidate holds every limit; the least violating" },
        o.best.label,
        o.best.result.energy_j,
        crate::opt::saving_pct(o.best.result.energy_j, b.energy_j),
        b.energy_j,
        crate::opt::saving_pct(o.best.result.energy_j, a.energy_j),
        a.energy_j
    );
    s += "axis          phase°   inverter J   peak N m   RMS N m   track rad\n";
    for x in &o.best.result.axes {
        s += &format!(
            "{:<12} {:>7.2} {:>12.4} {:>10.3} {:>9.3} {:>11.5}\n",
            x.name, x.phase_deg, x.inverter_energy_j, x.peak_torque_nm, x.rms_torque_nm, x.max_tracking_error_rad
        );
    }
    for st in &o.stages {
        s += &format!(
            "  {:<18} {:>6} iterations {:>8} evaluations {:>8.2} s{}\n",
            st.name,
            st.iterations,
            st.evaluations,
            st.seconds,
            st.stop.as_ref().map_or(String::new(), |w| format!("  (stopped: {w})"))
        );
    }
    s += &format!("  {} axes simulated by the joint stages; {:.1} s in all\n", o.axis_runs, o.seconds);
    s
}

/// `--out DIR` of `optimize` on a machine: each axis's optimal law
/// (`<axis>-optimal.toml`), the machine file with those laws and the chosen
/// phases (`machine-optimal.toml`, which `simulate --machine` reads back to
/// the bit) and `results.json`.
pub fn write_optimization(dir: &Path, m: &MultiAxis, o: &crate::opt::multi::MultiOpt, json: &str) -> Result<Vec<PathBuf>> {
    let mut files = vec![];
    let mut names = vec![];
    let mut best = m.clone();
    // A best law that breaks a limit is not an optimum: its files say so.
    let kind = if o.best.feasible { "optimal" } else { "infeasible" };
    for (a, (ax, prof)) in m.axes.iter().zip(&o.best.profiles).enumerate() {
        let name = format!("{}-{kind}.toml", ax.name);
        let p = dir.join(&name);
        write_file(&p, &crate::report::profile_toml(prof, &format!("axis {} of {}: {}", ax.name, m.name, o.best.label)))?;
        files.push(p);
        // The axis's machine file relative to the folder written: the folder
        // and the files beside it move together.
        let mf = ax.files.as_ref().map(|f| relative_to(dir, &f.0).display().to_string()).unwrap_or_default();
        names.push((mf, name));
        best.axes[a].phase_deg = o.best.result.axes[a].phase_deg;
    }
    for (name, text) in [
        (
            if o.best.feasible { "machine-optimal.toml" } else { "machine-infeasible.toml" },
            best.to_toml(&format!("{}: {} (ecocam optimize)", m.name, o.best.label), &names),
        ),
        ("results.json", json.to_string()),
    ] {
        let p = dir.join(name);
        write_file(&p, &text)?;
        files.push(p);
    }
    Ok(files)
}

/// `target` as a path relative to the folder `dir` (both made absolute
/// first); `target` itself where they share no root.
pub fn relative_to(dir: &Path, target: &Path) -> PathBuf {
    let abs =
        |p: &Path| p.canonicalize().unwrap_or_else(|_| std::env::current_dir().map(|c| c.join(p)).unwrap_or_else(|_| p.to_path_buf()));
    let (d, t) = (abs(dir), abs(target));
    let (dc, tc): (Vec<_>, Vec<_>) = (d.components().collect(), t.components().collect());
    let common = dc.iter().zip(&tc).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return t;
    }
    let mut r = PathBuf::new();
    for _ in common..dc.len() {
        r.push("..");
    }
    for c in &tc[common..] {
        r.push(c.as_os_str());
    }
    r
}
