//! The law that ran, re-simulated on the nominal and the fitted machine and
//! laid over its trace: energies, torque and tracking beside the measured.

use crate::error::Result;
use crate::law::Profile;
use crate::machine::Machine;
use crate::sim::{simulate, SimOptions, TraceRow};
use crate::trace::{Role, Trace};

/// One trace replayed.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Replay {
    /// Master speed of the trace, from its period and the profile's cycle [rpm].
    pub master_rpm: f64,
    /// The law's mains energy per cycle on the nominal machine [J].
    pub energy_nominal_j: f64,
    /// … and on the fitted machine [J].
    pub energy_fitted_j: f64,
    /// Where in its cycle the trace starts [s] (the best overlay of positions).
    pub phase_s: f64,
    /// RMS of measured − simulated motor torque over the trace, nominal machine [N m].
    pub torque_rms_difference_nominal_nm: f64,
    /// … fitted machine [N m].
    pub torque_rms_difference_fitted_nm: f64,
    /// Largest |θ* − θ| of the trace (mechanism side) against the law at that phase [rad].
    pub max_tracking_error_measured_rad: f64,
    /// The same of the fitted machine's simulation [rad].
    pub max_tracking_error_simulated_rad: f64,
}

/// Replay `profile` at the speed of a trace of period `period_s` on both machines.
pub fn replay(nominal: &Machine, fitted: &Machine, trace: &Trace, profile: &Profile, period_s: f64, load_side: bool) -> Result<Replay> {
    let law0 = profile.build()?;
    let rpm = profile.master_rpm * law0.period / period_s;
    let prof = profile.clone().with_rpm(rpm)?;
    let law = prof.build()?;
    let opt = SimOptions { trace: true };
    let rn = simulate(nominal, &law, &opt)?;
    let rf = simulate(fitted, &law, &opt)?;
    let (tn, tf) = (rn.trace.as_ref().expect("trace"), rf.trace.as_ref().expect("trace"));
    let ratio = if load_side { 1.0 } else { fitted.gear.ratio };
    let pos = trace.channel(Role::Position).expect("identify checked it");
    let t_i = fitted.drive.t_i;
    let n = tf.len();
    // The simulated row at time t of the trace for a trace starting at tick `k0`.
    let row = |rows: &[TraceRow], k0: usize, t: f64| -> TraceRow { rows[(k0 + (t / t_i).round() as usize) % rows.len()] };
    let wrap = |x: f64| (x + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    let t0 = pos.t_s[0];
    let stride = (pos.t_s.len() / 200).max(1);
    let cost = |k0: usize| -> f64 {
        (0..pos.t_s.len()).step_by(stride).map(|k| wrap(pos.v[k] / ratio - row(tf, k0, pos.t_s[k] - t0).theta_rad).powi(2)).sum()
    };
    let k0 = (0..n).step_by(4).min_by(|a, b| cost(*a).total_cmp(&cost(*b))).unwrap_or(0);
    let k0 = (k0.saturating_sub(4)..k0 + 4).min_by(|a, b| cost(*a).total_cmp(&cost(*b))).unwrap_or(k0);
    let torque = [Role::Torque, Role::Iq, Role::CurrentRms].iter().find_map(|r| trace.channel(*r));
    let rms_diff = |rows: &[TraceRow], m: &Machine| -> f64 {
        let Some(c) = torque else { return f64::NAN };
        let f = match c.role {
            Role::Torque => 1.0,
            Role::Iq => m.motor.torque_per_iq(),
            _ => m.motor.kt,
        };
        let s: f64 = c.t_s.iter().zip(&c.v).map(|(t, v)| (v * f - row(rows, k0, t - t0).torque_nm).powi(2)).sum();
        (s / c.v.len() as f64).sqrt()
    };
    let measured_track =
        pos.t_s.iter().zip(&pos.v).map(|(t, v)| wrap(row(tf, k0, t - t0).theta_ref_rad - v / ratio).abs()).fold(0.0, f64::max);
    Ok(Replay {
        master_rpm: rpm,
        energy_nominal_j: rn.energy_j,
        energy_fitted_j: rf.energy_j,
        phase_s: k0 as f64 * t_i,
        torque_rms_difference_nominal_nm: rms_diff(tn, nominal),
        torque_rms_difference_fitted_nm: rms_diff(tf, fitted),
        max_tracking_error_measured_rad: measured_track,
        max_tracking_error_simulated_rad: rf.max_tracking_error_rad,
    })
}
