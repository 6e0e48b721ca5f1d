//! Simulation of one machine cycle (spec virtual-prototype.md): the f64
//! reference (the truth the batch backends are checked against).

pub mod backend;
pub mod batch;
pub mod gpu;
pub mod lanes;
pub mod reference;
pub mod spirv;

pub use backend::{Backend, Evaluator};
pub use reference::simulate;

use serde::Serialize;

/// Where the energy drawn from the mains went over the measured cycle [J].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Ledger {
    pub copper_j: f64,
    pub friction_j: f64,
    pub brake_j: f64,
    /// Changes over the cycle (end − start).
    pub kinetic_j: f64,
    pub potential_j: f64,
    pub magnetic_j: f64,
    pub capacitor_j: f64,
}

impl Ledger {
    pub fn total(&self) -> f64 {
        self.copper_j + self.friction_j + self.brake_j + self.kinetic_j + self.potential_j + self.magnetic_j + self.capacitor_j
    }
}

/// Maxima over one interval of the law (spec §7).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct IntervalMax {
    pub segment: usize,
    pub index: usize,
    pub t_start_s: f64,
    pub t_end_s: f64,
    pub peak_torque_nm: f64,
    /// 0 where no position tick falls in the interval (`tracking_samples` = 0).
    pub max_tracking_error_rad: f64,
    pub tracking_samples: usize,
}

/// One current tick of the measured cycle, for plots and CSV.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TraceRow {
    pub t_s: f64,
    pub master_deg: f64,
    pub theta_ref_rad: f64,
    pub omega_ref_rad_s: f64,
    pub theta_rad: f64,
    pub omega_rad_s: f64,
    pub id_a: f64,
    pub iq_a: f64,
    pub vd_v: f64,
    pub vq_v: f64,
    pub torque_nm: f64,
    /// Mean power into the inverter over the tick.
    pub p_inverter_w: f64,
    /// Mean power drawn from the mains over the tick.
    pub p_mains_w: f64,
    pub v_bus_v: f64,
}

impl TraceRow {
    pub const HEADER: &'static str =
        "t_s,master_deg,theta_ref_rad,omega_ref_rad_s,theta_rad,omega_rad_s,id_a,iq_a,vd_v,vq_v,torque_nm,p_inverter_w,p_mains_w,v_bus_v";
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
    pub peak_torque_nm: f64,
    pub max_tracking_error_rad: f64,
    /// RMS phase current [A]: `sqrt(mean(i_d² + i_q²) / 2)` (amplitude-invariant d-q).
    pub rms_current_a: f64,
    pub ledger: Ledger,
    /// `E_grid − Σ ledger` [J]: closes to rounding for a correct run.
    pub ledger_residual_j: f64,
    pub ticks_per_cycle: usize,
    pub period_s: f64,
    pub intervals: Vec<IntervalMax>,
    #[serde(skip)]
    pub trace: Option<Vec<TraceRow>>,
}

/// Options of one simulation.
#[derive(Clone, Copy, Debug, Default)]
pub struct SimOptions {
    /// Keep a row per tick of the measured cycle.
    pub trace: bool,
}
