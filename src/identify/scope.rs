//! What a drive's scope records of a machine running a law: the f64
//! reference's cycle, repeated, sampled as a scope samples it. The test
//! cases, the example of `sweeps/identify/` and the benchmark of
//! identification are made this way, from a machine the fit does not see.

use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::Machine;
use crate::rng::Rng;
use crate::sim::{simulate, SimOptions, TraceRow};
use crate::trace::{Channel, Role, Trace};

/// How the scope samples (the defaults: issue 33's cases).
#[derive(Clone, Debug, PartialEq)]
pub struct Scope {
    /// Position sample period [s] (point samples of the motor encoder).
    pub position_period_s: f64,
    /// Current, torque and voltage sample period [s].
    pub current_period_s: f64,
    /// Each current and voltage sample is the mean over this window before
    /// its time stamp [s] (a scope channel of the drive's filtered value;
    /// the reference drive's position-loop period 250 µs), 0 for a point sample.
    pub mean_over_s: f64,
    /// Encoder resolution [bits per motor turn].
    pub encoder_bits: u32,
    /// Torque noise (one sigma) [N m], and the same in q current through `K_t`.
    pub torque_noise_nm: f64,
    /// Torque quantisation step [N m].
    pub torque_step_nm: f64,
    /// Voltage noise (one sigma) [V].
    pub voltage_noise_v: f64,
    /// Cycles recorded.
    pub cycles: usize,
    /// Where in the cycle the recording starts [s].
    pub start_s: f64,
    /// Channels recorded beside position: any of Torque, Iq, CurrentRms, Id, Vd, Vq.
    pub channels: Vec<Role>,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for Scope {
    fn default() -> Scope {
        Scope {
            position_period_s: 1e-3,
            current_period_s: 0.25e-3,
            mean_over_s: 0.25e-3,
            encoder_bits: 20,
            torque_noise_nm: 0.25,
            torque_step_nm: 0.01,
            voltage_noise_v: 0.4,
            cycles: 5,
            start_s: 0.0,
            channels: vec![Role::Torque],
            seed: 1,
        }
    }
}

/// Record `law` running on `m` (the f64 reference's measured cycle, in its
/// periodic steady state) as `scope` samples it; `file` names the trace.
pub fn record(m: &Machine, law: &MotionLaw, scope: &Scope, file: &str) -> Result<Trace> {
    let r = simulate(m, law, &SimOptions { trace: true })?;
    let rows = r.trace.as_ref().expect("a trace was asked for");
    let t_i = m.drive.t_i;
    let every = |period: f64, what: &str| -> Result<usize> {
        let k = (period / t_i).round();
        if !(k >= 1.0) || (k * t_i - period).abs() > 1e-9 * period {
            return Err(Error::input(format!("scope {what} = {period} s must be a whole number of current periods ({t_i} s)")));
        }
        Ok(k as usize)
    };
    let (pos_every, cur_every) = (every(scope.position_period_s, "position_period_s")?, every(scope.current_period_s, "current_period_s")?);
    let mean_ticks = if scope.mean_over_s > 0.0 { every(scope.mean_over_s, "mean_over_s")? } else { 1 };
    let n = rows.len();
    let start = (scope.start_s / t_i).round() as usize;
    let ticks = scope.cycles * n;
    let i = m.gear.ratio;
    // Motor angle of tick k of the recording: the cycle's row plus the law's advance per cycle.
    let row = |k: usize| -> (&TraceRow, f64) {
        let g = start + k;
        (&rows[g % n], (g / n) as f64)
    };
    let theta_m = |k: usize| {
        let (r, c) = row(k);
        i * (r.theta_rad + c * law.advance)
    };
    let q = std::f64::consts::TAU / f64::powi(2.0, scope.encoder_bits as i32);
    let mut rng = Rng::new(scope.seed);
    let mut pos = Channel { role: Role::Position, name: "position_rad".into(), t_s: vec![], v: vec![] };
    for k in (0..ticks).step_by(pos_every) {
        pos.t_s.push(k as f64 * t_i);
        pos.v.push((theta_m(k) / q).round() * q);
    }
    let mut channels = vec![pos];
    let kt_per_iq = m.motor.torque_per_iq();
    for role in &scope.channels {
        let (value, noise, step): (fn(&TraceRow) -> f64, f64, f64) = match role {
            Role::Torque => (|r| r.torque_nm, scope.torque_noise_nm, scope.torque_step_nm),
            Role::Iq => (|r| r.iq_a, scope.torque_noise_nm / kt_per_iq, scope.torque_step_nm / kt_per_iq),
            Role::CurrentRms => {
                (|r| r.iq_a / std::f64::consts::SQRT_2, scope.torque_noise_nm / m.motor.kt, scope.torque_step_nm / m.motor.kt)
            }
            Role::Id => (|r| r.id_a, scope.torque_noise_nm / kt_per_iq, scope.torque_step_nm / kt_per_iq),
            Role::Vd => (|r| r.vd_v, scope.voltage_noise_v, 0.0),
            Role::Vq => (|r| r.vq_v, scope.voltage_noise_v, 0.0),
            Role::Time | Role::Position | Role::Velocity => {
                return Err(Error::input(format!("scope channel {role:?}: record one of Torque, Iq, CurrentRms, Id, Vd, Vq")))
            }
        };
        let mut c = Channel { role: *role, name: role.si_column().into(), t_s: vec![], v: vec![] };
        let first = if scope.mean_over_s > 0.0 { mean_ticks } else { 0 };
        for k in (first..ticks).step_by(cur_every) {
            // The mean over the window before the stamp (ticks k − w … k − 1
            // hold over [t_{k−w}, t_k)): a filtered scope channel; else a point sample.
            let mean = if scope.mean_over_s > 0.0 {
                (k - mean_ticks..k).map(|j| value(row(j).0)).sum::<f64>() / mean_ticks as f64
            } else {
                value(row(k).0)
            };
            let x = mean + noise * rng.normal();
            c.t_s.push(k as f64 * t_i);
            c.v.push(if step > 0.0 { (x / step).round() * step } else { x });
        }
        channels.push(c);
    }
    Ok(Trace { file: file.to_string(), channels })
}
