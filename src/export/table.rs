//! The uniform table a cam engine takes: `N` equal intervals of the machine's
//! master over one cycle, `N + 1` rows (the last closes the cycle), and the
//! frame that turns the law (SI, mechanism side) into the drive's units.

use super::DEG;
use crate::error::{Error, Result};
use crate::law::MotionLaw;

/// Most rows of a cam table: 10 million rows (0.000036° over a turn) are about
/// 1 GB of CSV, beyond what a drive takes; `cam_step_deg` finer than that is refused.
pub const MAX_CAM_ROWS: usize = 10_000_000;

/// Which shaft the exported slave is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The mechanism's input shaft: the law as designed (profiles are
    /// mechanism-side angles).
    Load,
    /// The motor shaft: the law times the gear ratio `i` (model §1a), for a
    /// drive whose slave axis is the motor's encoder.
    Motor,
}

/// How the exported values relate to the law.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Frame {
    /// Master units per cycle (`--master-units`); `None`: master degrees.
    pub master_per_cycle: Option<f64>,
    /// Slave units per slave degree (`--slave-scale`); `None`: degrees.
    pub slave_scale: Option<f64>,
    /// Load or motor side.
    pub side: Side,
    /// Gear ratio `i` (motor angle = `i` × mechanism angle).
    pub ratio: f64,
    /// Phase [master deg]: the slave at the machine's master angle `φ` is the
    /// law at `φ − phase` (as `phase_deg` of an axis, model §8).
    pub phase_deg: f64,
}

impl Frame {
    /// Degrees both sides, the mechanism's shaft, no phase.
    pub fn degrees() -> Frame {
        Frame { master_per_cycle: None, slave_scale: None, side: Side::Load, ratio: 1.0, phase_deg: 0.0 }
    }

    /// Exported slave units per radian of the law.
    pub fn slave_per_rad(&self) -> f64 {
        let side = if self.side == Side::Motor { self.ratio } else { 1.0 };
        DEG * side * self.slave_scale.unwrap_or(1.0)
    }

    /// Exported master units per master degree of `law`'s cycle.
    pub fn master_per_deg(&self, law: &MotionLaw) -> f64 {
        self.master_per_cycle.map_or(1.0, |u| u / law.cycle_deg)
    }

    /// Column names of master and slave: `master_deg` or `master` (user
    /// units), `slave_deg`/`motor_deg` or `slave`/`motor`.
    pub fn names(&self) -> (String, String) {
        let slave = if self.side == Side::Motor { "motor" } else { "slave" };
        let m = if self.master_per_cycle.is_some() { "master".to_string() } else { "master_deg".to_string() };
        let s = if self.slave_scale.is_some() { slave.to_string() } else { format!("{slave}_deg") };
        (m, s)
    }

    /// The units' short names: (master, slave), `deg` or `unit`.
    pub fn units(&self) -> (&'static str, &'static str) {
        (if self.master_per_cycle.is_some() { "unit" } else { "deg" }, if self.slave_scale.is_some() { "unit" } else { "deg" })
    }

    /// The phase's delay in time for `law` [s].
    pub fn tau_s(&self, law: &MotionLaw) -> f64 {
        self.phase_deg / law.cycle_deg * law.period
    }

    /// Values a user gives are finite, scales positive.
    pub fn validate(&self) -> Result<()> {
        if let Some(u) = self.master_per_cycle {
            if !(u.is_finite() && u > 0.0) {
                return Err(Error::input(format!("setting `master_units` = {u}: master units per cycle must be a finite number > 0")));
            }
        }
        if let Some(s) = self.slave_scale {
            if !(s.is_finite() && s != 0.0) {
                return Err(Error::input(format!(
                    "setting `slave_scale` = {s}: slave units per degree must be a finite number other than 0"
                )));
            }
        }
        if !self.phase_deg.is_finite() {
            return Err(Error::input(format!("setting `phase_deg` = {}: must be a finite number of master degrees", self.phase_deg)));
        }
        if !(self.ratio.is_finite() && self.ratio > 0.0) {
            return Err(Error::input(format!("gear ratio {}: must be a finite number > 0", self.ratio)));
        }
        Ok(())
    }
}

/// The fewest table intervals `law` takes: its own intervals (a dwell and a
/// classic move count one, a spline its `n`); a coarser table cannot carry
/// the law's shape.
pub fn min_intervals(law: &MotionLaw) -> usize {
    law.segments.iter().map(|s| s.intervals).sum()
}

/// Refuse a table size `law` cannot take: below its own intervals, or above
/// `MAX_CAM_ROWS`.
pub fn validate_intervals(law: &MotionLaw, n: usize, flag: &str) -> Result<()> {
    let min = min_intervals(law);
    if n < min {
        return Err(Error::input(format!(
            "{flag}: {n} table intervals is below the law's own {min} intervals (each dwell and classic move counts one, a spline move its n): a coarser table cannot carry the law's shape"
        )));
    }
    if n >= MAX_CAM_ROWS {
        return Err(Error::input(format!("{flag}: {n} table intervals are {} rows, above the cap of {MAX_CAM_ROWS} rows", n + 1)));
    }
    Ok(())
}

/// Table intervals of a master step [deg]: the step must divide the cycle.
pub fn intervals_of_step(law: &MotionLaw, step_deg: f64, flag: &str) -> Result<usize> {
    if !(step_deg.is_finite() && step_deg > 0.0) {
        return Err(Error::input(format!("{flag} {step_deg}: the master step must be a finite number > 0")));
    }
    let n = law.cycle_deg / step_deg;
    if n + 1.0 > MAX_CAM_ROWS as f64 {
        return Err(Error::input(format!("{flag} {step_deg:e}: {n:.3e} table intervals, above the cap of {MAX_CAM_ROWS} rows")));
    }
    let k = n.round();
    if k < 1.0 || (n - k).abs() > 1e-9 * n {
        return Err(Error::input(format!(
            "{flag} {step_deg}: the step does not divide the cycle of {}° master ({n:.6} steps); a cam table repeats every cycle, so use a divisor, e.g. {:?}° ({} intervals)",
            law.cycle_deg,
            law.cycle_deg / k.max(1.0),
            k.max(1.0)
        )));
    }
    Ok(k as usize)
}

/// A law sampled on `N` equal intervals of the machine's master, `N + 1`
/// rows, the last one the first advanced by the law's whole turns.
/// Values are the law's (SI, mechanism side) at `φ_i − phase`.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// Cycle period `T` [s].
    pub period_s: f64,
    /// Master degrees per cycle.
    pub cycle_deg: f64,
    /// Net displacement per cycle [rad].
    pub advance_rad: f64,
    /// θ at each row [rad].
    pub pos_rad: Vec<f64>,
    /// dθ/dt at each row [rad/s].
    pub vel_rad_s: Vec<f64>,
    /// d²θ/dt² at each row [rad/s²].
    pub acc_rad_s2: Vec<f64>,
}

impl Table {
    /// Sample `law` on `n` intervals, delayed by `phase_deg` master degrees.
    pub fn sample(law: &MotionLaw, n: usize, phase_deg: f64) -> Table {
        let tau = phase_deg / law.cycle_deg * law.period;
        let (mut pos, mut vel, mut acc) = (Vec::with_capacity(n + 1), Vec::with_capacity(n + 1), Vec::with_capacity(n + 1));
        for i in 0..n {
            let k = law.eval_periodic(law.period * (i as f64 / n as f64) - tau);
            pos.push(k.pos);
            vel.push(k.vel);
            acc.push(k.acc);
        }
        // The closing row is the first, a cycle on: exactly periodic.
        pos.push(pos[0] + law.advance);
        vel.push(vel[0]);
        acc.push(acc[0]);
        Table { period_s: law.period, cycle_deg: law.cycle_deg, advance_rad: law.advance, pos_rad: pos, vel_rad_s: vel, acc_rad_s2: acc }
    }

    /// Table intervals `N`.
    pub fn intervals(&self) -> usize {
        self.pos_rad.len() - 1
    }

    /// Master step [deg].
    pub fn step_deg(&self) -> f64 {
        self.cycle_deg / self.intervals() as f64
    }

    /// Row `i` in the frame's units: master, slave, d slave/d master,
    /// d² slave/d master², d slave/dt [per s], d² slave/dt² [per s²].
    pub fn row(&self, i: usize, f: &Frame) -> [f64; 6] {
        let s = f.slave_per_rad();
        let m_per_deg = f.master_per_cycle.map_or(1.0, |u| u / self.cycle_deg);
        // d master/dt in exported master units per second.
        let rate = self.cycle_deg / self.period_s * m_per_deg;
        let master = self.cycle_deg * (i as f64 / self.intervals() as f64) * m_per_deg;
        let (v, a) = (self.vel_rad_s[i] * s, self.acc_rad_s2[i] * s);
        [master, self.pos_rad[i] * s, v / rate, a / (rate * rate), v, a]
    }
}
