//! Simulation of one machine cycle (`docs/model.md`): the f64
//! reference (the truth the batch backends are checked against).

pub mod backend;
pub mod batch;
pub mod gpu;
pub mod ideal;
pub mod multi;
pub mod reference;
mod spirv;

pub use backend::{Backend, Evaluator, Execution};
pub use reference::{simulate, simulate_phased};

use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::Machine;

/// Fewest position ticks (`T_p`) a move may span: with fewer the sampled
/// position loop sees the law at a handful of instants and cannot follow it,
/// so the result would mean nothing (at 500 rpm a reference move spans 192).
pub const MIN_POSITION_TICKS_PER_MOVE: f64 = 10.0;

/// Most current ticks one simulation may run, warm-up included: 1e8 ticks are
/// about 2 hours of machine time at the reference `T_i` and 2 minutes of f64
/// simulation; a larger request is an input error, named before any work.
pub const MAX_TICKS: f64 = 1e8;

/// The f64 ledger must close to `LEDGER_REL_TOL · Σ|entries| + 1e-9 J`
/// (measured on the reference case: 8e-11 J on 46 J, i.e. 2e-12).
pub const LEDGER_REL_TOL: f64 = 1e-6;

/// An f32 batch result's ledger must close to `F32_LEDGER_REL_TOL ·
/// Σ|entries| + 1e-6 J`, or the candidate is reported as not resolved, not as
/// a result. Measured with the compensated kernel: 4 096 random candidates
/// (100-1000 rpm) at most 2.4e-6 (median 1.4e-7), the reference law at 1-1000
/// rpm at most 2e-6; plain f32 sums reached 7e-4 at 10 rpm.
pub const F32_LEDGER_REL_TOL: f64 = 1e-4;

/// Refuse a law the machine cannot meaningfully run: a move shorter than
/// `MIN_POSITION_TICKS_PER_MOVE` position ticks, or a cycle of more than
/// `MAX_TICKS` ticks.
pub fn validate_resolution(m: &Machine, law: &MotionLaw) -> Result<()> {
    let t_p = m.drive.t_p();
    for (i, s) in law.segments.iter().enumerate() {
        if s.is_move() && s.dt / t_p < MIN_POSITION_TICKS_PER_MOVE {
            return Err(Error::input(format!(
                "segment {}: the move lasts {:.3e} s = {:.2} position ticks of T_p = {:.3e} s; at least {MIN_POSITION_TICKS_PER_MOVE} are needed for the drive to follow it (lower the master speed)",
                i + 1,
                s.dt,
                s.dt / t_p,
                t_p
            )));
        }
    }
    let ticks = (law.period / m.drive.t_i).round() * (m.warmup_cycles as f64 + 1.0);
    if !(ticks <= MAX_TICKS) {
        return Err(Error::input(format!(
            "the cycle of {:.3e} s needs {ticks:.3e} current ticks with its warm-up, above the cap of {MAX_TICKS:.0e} (raise the master speed)",
            law.period
        )));
    }
    Ok(())
}

use serde::Serialize;

/// Where the energy drawn from the mains went over the measured cycle [J].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Ledger {
    /// Copper losses `∫ 3/2 R_s (i_d² + i_q²) dt`.
    pub copper_j: f64,
    /// Friction losses `∫ M_r ω dt`.
    pub friction_j: f64,
    /// Energy burnt by the brake chopper.
    pub brake_j: f64,
    /// Change of kinetic energy `½ J ω²` over the cycle (end − start).
    pub kinetic_j: f64,
    /// Change of potential energy `W`.
    pub potential_j: f64,
    /// Change of magnetic energy `¾ (L_d i_d² + L_q i_q²)`.
    pub magnetic_j: f64,
    /// Change of capacitor energy `e`.
    pub capacitor_j: f64,
}

impl Ledger {
    /// The sum of the entries: equals the mains energy when the ledger closes.
    pub fn total(&self) -> f64 {
        self.copper_j + self.friction_j + self.brake_j + self.kinetic_j + self.potential_j + self.magnetic_j + self.capacitor_j
    }
    /// Σ of the entries' magnitudes and the mains energy's: the scale a
    /// residual is judged against.
    pub fn magnitude(&self, mains_j: f64) -> f64 {
        [self.copper_j, self.friction_j, self.brake_j, self.kinetic_j, self.potential_j, self.magnetic_j, self.capacitor_j, mains_j]
            .iter()
            .map(|v| v.abs())
            .sum()
    }
}

/// Maxima over one interval of the law (model §7).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct IntervalMax {
    /// Segment of the law.
    pub segment: usize,
    /// Interval within the segment.
    pub index: usize,
    /// Start of the interval within the period [s].
    pub t_start_s: f64,
    /// End of the interval [s].
    pub t_end_s: f64,
    /// Peak |M_m| over the interval [N m].
    pub peak_torque_nm: f64,
    /// Max tracking error over the interval [rad]; 0 where no position tick
    /// falls in it (`tracking_samples` = 0).
    pub max_tracking_error_rad: f64,
    /// Position ticks in the interval (0 from the batch backends).
    pub tracking_samples: usize,
}

/// One current tick of the measured cycle, for plots and CSV.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TraceRow {
    /// Time within the cycle [s].
    pub t_s: f64,
    /// Master angle [deg].
    pub master_deg: f64,
    /// θ* [rad].
    pub theta_ref_rad: f64,
    /// ω* [rad/s].
    pub omega_ref_rad_s: f64,
    /// θ [rad].
    pub theta_rad: f64,
    /// ω [rad/s].
    pub omega_rad_s: f64,
    /// i_d [A].
    pub id_a: f64,
    /// i_q [A].
    pub iq_a: f64,
    /// v_d [V].
    pub vd_v: f64,
    /// v_q [V].
    pub vq_v: f64,
    /// M_m [N m].
    pub torque_nm: f64,
    /// Mean power into the inverter over the tick.
    pub p_inverter_w: f64,
    /// Mean power drawn from the mains over the tick.
    pub p_mains_w: f64,
    /// DC bus voltage [V].
    pub v_bus_v: f64,
}

impl TraceRow {
    /// The CSV header of `csv`.
    pub const HEADER: &'static str =
        "t_s,master_deg,theta_ref_rad,omega_ref_rad_s,theta_rad,omega_rad_s,id_a,iq_a,vd_v,vq_v,torque_nm,p_inverter_w,p_mains_w,v_bus_v";
    /// The row as CSV (9 significant digits).
    pub fn csv(&self) -> String {
        let v = [
            self.t_s,
            self.master_deg,
            self.theta_ref_rad,
            self.omega_ref_rad_s,
            self.theta_rad,
            self.omega_rad_s,
            self.id_a,
            self.iq_a,
            self.vd_v,
            self.vq_v,
            self.torque_nm,
            self.p_inverter_w,
            self.p_mains_w,
            self.v_bus_v,
        ];
        v.iter().map(|x| format!("{x:.9e}")).collect::<Vec<_>>().join(",")
    }
}

/// What one simulated cycle measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SimResult {
    /// Mains energy of the measured cycle `E_grid` [J]: the cost.
    pub energy_j: f64,
    /// Peak |M_m| over the measured cycle [N m].
    pub peak_torque_nm: f64,
    /// Max |θ* − θ| at the position ticks of the measured cycle [rad].
    pub max_tracking_error_rad: f64,
    /// RMS phase current [A]: `sqrt(mean(i_d² + i_q²) / 2)` (amplitude-invariant d-q).
    pub rms_current_a: f64,
    /// RMS motor torque over the measured cycle [N m], `sqrt(mean(M_m²))` at
    /// the ticks: the thermal load, against the rated torque.
    pub rms_torque_nm: f64,
    /// Where the energy went.
    pub ledger: Ledger,
    /// `E_grid − Σ ledger` [J]: closes to rounding for a correct run.
    pub ledger_residual_j: f64,
    /// Energy into the inverter over the measured cycle `Σ E_in` [J]
    /// (model §4): copper + friction + Δkinetic + Δpotential + Δmagnetic.
    #[serde(skip)]
    pub inverter_energy_j: f64,
    /// Current ticks per cycle `N`.
    pub ticks_per_cycle: usize,
    /// Period of the law `T` [s].
    pub period_s: f64,
    /// Maxima per interval of the law.
    pub intervals: Vec<IntervalMax>,
    /// One row per tick of the measured cycle, when asked for.
    #[serde(skip)]
    pub trace: Option<Vec<TraceRow>>,
}

/// Options of one simulation.
#[derive(Clone, Copy, Debug, Default)]
pub struct SimOptions {
    /// Keep a row per tick of the measured cycle.
    pub trace: bool,
}
