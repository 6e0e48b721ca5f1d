//! A machine of several axes on one DC bus (model §8) on the f64 reference:
//! every axis runs as alone (`AxisRun`), the common bus (`BusRun`) takes the
//! sum of their inverter energies tick by tick in axis order, and each axis's
//! own bus runs beside it for the separate-bus comparison.

use super::reference::{AxisRun, BusRun};
use super::{SimOptions, SimResult, LEDGER_REL_TOL};
use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::multi::MultiAxis;
use serde::Serialize;

/// One axis of a machine's result.
#[derive(Clone, Debug, Serialize)]
pub struct AxisResult {
    /// The axis's name.
    pub name: String,
    /// Its phase [master deg].
    pub phase_deg: f64,
    /// Energy into its inverter over the measured cycle `Σ E_in,a` [J].
    pub inverter_energy_j: f64,
    /// Its copper losses [J].
    pub copper_j: f64,
    /// Its friction losses (mechanism and gearbox) [J].
    pub friction_j: f64,
    /// Change of its kinetic energy over the cycle [J].
    pub kinetic_j: f64,
    /// Change of its potential energy [J].
    pub potential_j: f64,
    /// Change of its magnetic energy [J].
    pub magnetic_j: f64,
    /// Its peak |M_m| [N m].
    pub peak_torque_nm: f64,
    /// Its RMS motor torque [N m].
    pub rms_torque_nm: f64,
    /// Its RMS phase current [A].
    pub rms_current_a: f64,
    /// Its max tracking error [rad], mechanism-side.
    pub max_tracking_error_rad: f64,
    /// The axis alone on its own bus (its machine file's `[bus]`): mains energy [J].
    pub separate_bus_energy_j: f64,
    /// … and its brake energy [J].
    pub separate_bus_brake_j: f64,
    /// Every limit of this axis holds (`opt::limits::judge_multi`; absent
    /// where the result was not judged).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feasible: Option<bool>,
    /// The limits this axis breaks, the worst first.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub violations: Option<Vec<String>>,
    /// The whole one-axis result on its own bus (intervals, trace).
    #[serde(skip)]
    pub alone: SimResult,
}

impl AxisResult {
    /// The axis's entries of a machine result from its run alone.
    pub fn of(name: &str, phase_deg: f64, alone: SimResult) -> AxisResult {
        let l = &alone.ledger;
        AxisResult {
            name: name.to_string(),
            phase_deg,
            inverter_energy_j: alone.inverter_energy_j,
            copper_j: l.copper_j,
            friction_j: l.friction_j,
            kinetic_j: l.kinetic_j,
            potential_j: l.potential_j,
            magnetic_j: l.magnetic_j,
            peak_torque_nm: alone.peak_torque_nm,
            rms_torque_nm: alone.rms_torque_nm,
            rms_current_a: alone.rms_current_a,
            max_tracking_error_rad: alone.max_tracking_error_rad,
            separate_bus_energy_j: alone.energy_j,
            separate_bus_brake_j: l.brake_j,
            feasible: None,
            violations: None,
            alone,
        }
    }

    /// The axis's own ledger entries: what its inverter took.
    pub fn axis_ledger_j(&self) -> f64 {
        self.copper_j + self.friction_j + self.kinetic_j + self.potential_j + self.magnetic_j
    }
}

/// One tick of the common bus in a machine's trace.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct BusRow {
    /// Time within the master cycle [s].
    pub t_s: f64,
    /// Master angle [deg].
    pub master_deg: f64,
    /// Mean power into all inverters over the tick [W].
    pub p_inverters_w: f64,
    /// Mean power drawn from the mains [W].
    pub p_mains_w: f64,
    /// Mean power burnt by the brake [W].
    pub p_brake_w: f64,
    /// Bus voltage after the tick [V].
    pub v_bus_v: f64,
}

impl BusRow {
    /// The CSV header of `csv`.
    pub const HEADER: &'static str = "t_s,master_deg,p_inverters_w,p_mains_w,p_brake_w,v_bus_v";
    /// The row as CSV (9 significant digits).
    pub fn csv(&self) -> String {
        [self.t_s, self.master_deg, self.p_inverters_w, self.p_mains_w, self.p_brake_w, self.v_bus_v]
            .iter()
            .map(|x| format!("{x:.9e}"))
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// What one cycle of a machine of several axes measured (model §8).
#[derive(Clone, Debug, Serialize)]
pub struct MultiResult {
    /// Mains energy of the measured cycle `E_grid` [J]: the cost.
    pub energy_j: f64,
    /// Energy burnt by the common brake [J].
    pub brake_j: f64,
    /// Peak mains power `max_k ΔE_grid,k / T_i` [W]: what the supply must deliver.
    pub peak_grid_power_w: f64,
    /// Mean mains power `E_grid / T` [W].
    pub mean_grid_power_w: f64,
    /// Change of the capacitor energy over the cycle [J].
    pub capacitor_j: f64,
    /// Lowest bus voltage after a measured tick [V].
    pub bus_voltage_min_v: f64,
    /// Highest bus voltage after a measured tick [V].
    pub bus_voltage_max_v: f64,
    /// The bus voltage's swing over the cycle [V].
    pub bus_swing_v: f64,
    /// What the same axes at the same phases cost on buses of their own [J].
    pub separate_bus_energy_j: f64,
    /// … their brakes' energy [J].
    pub separate_bus_brake_j: f64,
    /// … and their summed peak mains power [W] (the f64 reference only).
    pub separate_bus_peak_grid_power_w: Option<f64>,
    /// `E_grid` − (the axes' entries + brake + Δcapacitor) [J].
    pub ledger_residual_j: f64,
    /// Current ticks per cycle.
    pub ticks_per_cycle: usize,
    /// The master period `T` [s].
    pub period_s: f64,
    /// Every axis, in axis order.
    pub axes: Vec<AxisResult>,
    /// One row per tick of the measured cycle, when asked for.
    #[serde(skip)]
    pub trace: Option<Vec<BusRow>>,
}

impl MultiResult {
    /// The machine's ledger must close (model §8), each axis's own too;
    /// `tol` is the relative tolerance of the arithmetic (f64 or f32).
    pub fn require_closed_ledger(&self, tol: f64, floor: f64) -> Result<()> {
        let terms: Vec<f64> = self
            .axes
            .iter()
            .flat_map(|a| [a.copper_j, a.friction_j, a.kinetic_j, a.potential_j, a.magnetic_j])
            .chain([self.brake_j, self.capacitor_j, self.energy_j])
            .collect();
        let scale: f64 = terms.iter().map(|v| v.abs()).sum();
        if !(self.ledger_residual_j.abs() <= tol * scale + floor) {
            return Err(Error::Diverged(format!(
                "the machine's energy ledger does not close: mains {:.6e} J − (axes {:.6e} + brake {:.6e} + Δcapacitor {:.6e}) = residual {:.3e} J, beyond {tol:e} of the terms",
                self.energy_j,
                self.axes.iter().map(AxisResult::axis_ledger_j).sum::<f64>(),
                self.brake_j,
                self.capacitor_j,
                self.ledger_residual_j
            )));
        }
        for a in &self.axes {
            let r = a.inverter_energy_j - a.axis_ledger_j();
            let s = a.copper_j.abs()
                + a.friction_j.abs()
                + a.kinetic_j.abs()
                + a.potential_j.abs()
                + a.magnetic_j.abs()
                + a.inverter_energy_j.abs();
            if !(r.abs() <= tol * s + floor) {
                return Err(Error::Diverged(format!(
                    "axis `{}`: its inverter energy {:.6e} J does not match its ledger {:.6e} J (residual {r:.3e} J)",
                    a.name,
                    a.inverter_energy_j,
                    a.axis_ledger_j()
                )));
            }
        }
        Ok(())
    }
}

/// The machine's result from its bus's figures and its axes (each run alone).
#[allow(clippy::too_many_arguments)]
pub(crate) fn assemble(
    m: &MultiAxis,
    e_grid: f64,
    brake: f64,
    peak_grid: f64,
    capacitor: f64,
    e_range: (f64, f64),
    axes: Vec<AxisResult>,
    ticks: usize,
    separate_peak: Option<f64>,
) -> MultiResult {
    let t_i = m.axes[0].machine.drive.t_i;
    let period = m.period_s();
    let (v_lo, v_hi) = (m.bus.voltage(e_range.0.max(0.0)), m.bus.voltage(e_range.1.max(0.0)));
    let stored: f64 = axes.iter().map(AxisResult::axis_ledger_j).sum();
    MultiResult {
        energy_j: e_grid,
        brake_j: brake,
        peak_grid_power_w: peak_grid / t_i,
        mean_grid_power_w: e_grid / period,
        capacitor_j: capacitor,
        bus_voltage_min_v: v_lo,
        bus_voltage_max_v: v_hi,
        bus_swing_v: v_hi - v_lo,
        separate_bus_energy_j: axes.iter().map(|a| a.separate_bus_energy_j).sum(),
        separate_bus_brake_j: axes.iter().map(|a| a.separate_bus_brake_j).sum(),
        separate_bus_peak_grid_power_w: separate_peak,
        ledger_residual_j: e_grid - (stored + brake + capacitor),
        ticks_per_cycle: ticks,
        period_s: period,
        axes,
        trace: None,
    }
}

/// Simulate the machine on the f64 reference: every axis's warm-up and
/// measured cycle at its phase, the common bus tick by tick (model §8).
pub fn simulate_multi(m: &MultiAxis, opt: &SimOptions) -> Result<MultiResult> {
    let laws: Vec<MotionLaw> = m.laws()?;
    let phases: Vec<f64> = m.axes.iter().map(|a| a.phase_deg).collect();
    simulate_laws(m, &laws, &phases, opt)
}

/// The same with the axes' laws and phases [master deg] given (the optimiser's points).
pub fn simulate_laws(m: &MultiAxis, laws: &[MotionLaw], phases_deg: &[f64], opt: &SimOptions) -> Result<MultiResult> {
    let named = |a: usize, e: Error| match e {
        Error::Input(s) => Error::Input(format!("axis `{}`: {s}", m.axes[a].name)),
        Error::Diverged(s) => Error::Diverged(format!("axis `{}`: {s}", m.axes[a].name)),
        e => e,
    };
    let mut runs: Vec<AxisRun> = vec![];
    for (a, ax) in m.axes.iter().enumerate() {
        runs.push(AxisRun::new(&ax.machine, &laws[a], m.tau_s(phases_deg[a]), opt.trace).map_err(|e| named(a, e))?);
    }
    let (total, first, n) = (runs[0].total, runs[0].first, runs[0].n);
    if let Some((a, r)) = runs.iter().enumerate().find(|(_, r)| r.total != total) {
        return Err(Error::input(format!(
            "axis `{}`: {} ticks with its warm-up, axis `{}` {}: the axes share one master cycle (model §8)",
            m.axes[a].name, r.total, m.axes[0].name, total
        )));
    }
    let t_i = m.axes[0].machine.drive.t_i;
    let mut common = BusRun::new(&m.bus, first, t_i);
    let mut own: Vec<BusRun> = m.axes.iter().map(|ax| BusRun::new(&ax.machine.bus, first, t_i)).collect();
    let mut e = vec![0.0; runs.len()];
    let mut separate_peak = 0.0f64;
    let mut trace = opt.trace.then(|| Vec::with_capacity(n));
    for k in 0..total {
        for (a, r) in runs.iter_mut().enumerate() {
            e[a] = r.tick(k).map_err(|err| named(a, err))?;
        }
        // model §8: the inverter energies summed in axis order, the bus once.
        let mut e_in = e[0];
        for v in &e[1..] {
            e_in += v;
        }
        let (grid, brake) = common.tick(k, e_in);
        let mut separate = 0.0;
        for (a, r) in runs.iter_mut().enumerate() {
            separate += own[a].tick(k, e[a]).0;
            r.record(k, e[a], grid, &common);
        }
        if k >= first {
            separate_peak = separate_peak.max(separate);
            if let Some(tr) = trace.as_mut() {
                let t = ((k - first) as f64 * t_i).min(m.period_s());
                tr.push(BusRow {
                    t_s: t,
                    master_deg: t / m.period_s() * m.cycle_deg(),
                    p_inverters_w: e_in / t_i,
                    p_mains_w: grid / t_i,
                    p_brake_w: brake / t_i,
                    v_bus_v: common.voltage(),
                });
            }
        }
    }
    let mut axes = vec![];
    for (a, (r, b)) in runs.into_iter().zip(&own).enumerate() {
        let alone = r.finish(b);
        alone.require_closed_ledger().map_err(|err| named(a, err))?;
        axes.push(AxisResult::of(&m.axes[a].name, phases_deg[a], alone));
    }
    let mut r = assemble(
        m,
        common.e_grid,
        common.brake,
        common.peak_grid,
        common.e_cap - common.start_cap,
        common.e_range,
        axes,
        n,
        Some(separate_peak / t_i),
    );
    r.trace = trace;
    r.require_closed_ledger(LEDGER_REL_TOL, 1e-9)?;
    Ok(r)
}
