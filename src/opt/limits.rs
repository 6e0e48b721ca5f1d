//! The limits a result must meet and the one verdict on it: used by
//! `optimize`'s f64 check, every sweep row and `simulate` alike.

use crate::law::MotionLaw;
use crate::machine::Motor;
use crate::sim::SimResult;

/// Limits of a result beyond the kinematic ones of the profile.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Limits {
    /// Per-interval peak |M_m| [N m] (default: the motor's M_max).
    pub torque_nm: f64,
    /// Per-interval max tracking error [rad] (default: none; the default
    /// tracking limit `DEFAULT_TRACKING_FRACTION` still applies to the cycle).
    pub tracking_rad: Option<f64>,
    /// RMS phase current [A] (default: none).
    pub rms_current_a: Option<f64>,
    /// RMS motor torque [N m] (default: the motor's rated torque, if given).
    pub rms_torque_nm: Option<f64>,
    /// Mechanism angles the law may reach [rad] (default: a fitted
    /// machine's identified range and its margin, `Machine::allowed_range`).
    pub range_rad: Option<[f64; 2]>,
}

/// The default tracking limit as a fraction of the smallest stroke: the
/// reference 3-4-5 law lags by 6 % of its stroke and the optimised laws by 5 %;
/// a result beyond 25 % is a law the drive does not follow (one reported
/// "feasible" before lagged by 4.4 rad on a 2.5 rad stroke).
pub const DEFAULT_TRACKING_FRACTION: f64 = 0.25;

/// A limit counts as met up to this relative excess (f64 rounding of a
/// result driven onto its limit).
pub const LIMIT_REL_TOL: f64 = 1e-6;

/// `DEFAULT_TRACKING_FRACTION` of the smallest stroke of `law`'s moves [rad].
pub fn default_tracking_rad(law: &MotionLaw) -> f64 {
    let s = law.segments.iter().filter(|s| s.is_move()).map(|s| (s.theta1 - s.theta0).abs()).fold(f64::INFINITY, f64::min);
    DEFAULT_TRACKING_FRACTION * s
}

/// Whether a result meets its limits, and which it breaks.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// Every limit holds and the machine follows the law.
    pub feasible: bool,
    /// Every broken limit, the most exceeded first; a law the machine does
    /// not follow (the tracking check) after them.
    pub violations: Vec<String>,
}

impl Verdict {
    /// The first violation, if any (what a sweep row and `optimize` report).
    pub fn violated(&self) -> Option<String> {
        self.violations.first().cloned()
    }
}

impl Limits {
    /// The default limits of a motor: its torque limit `M_max`, its rated
    /// torque if given, nothing else.
    pub fn of_motor(motor: &Motor) -> Limits {
        Limits { torque_nm: motor.m_max, tracking_rad: None, rms_current_a: None, rms_torque_nm: motor.rated_torque, range_rad: None }
    }

    /// The default limits of a machine: its motor's, and the angles a
    /// fitted machine was identified over.
    pub fn of_machine(m: &crate::machine::Machine) -> Limits {
        Limits { range_rad: m.allowed_range(), ..Limits::of_motor(&m.motor) }
    }

    /// Where `law` leaves `range_rad`, if it does: its lowest and highest angle
    /// (sampled on 4 000 points a cycle and at every segment's ends).
    pub fn out_of_range(&self, law: &MotionLaw) -> Option<String> {
        let [lo, hi] = self.range_rad?;
        let mut ts: Vec<f64> = (0..4000).map(|k| law.period * k as f64 / 4000.0).collect();
        let mut t = 0.0;
        for sg in &law.segments {
            ts.push(t);
            t += sg.dt;
            ts.push(t.min(law.period));
        }
        let (a, b) = ts.iter().map(|&t| law.eval(t).pos).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        let m = crate::machine::RANGE_MARGIN_DEG;
        (a < lo - 1e-9 || b > hi + 1e-9).then(|| {
            format!(
                "the law reaches {:.2}° … {:.2}°, beyond the range the machine was identified over, {:.2}° … {:.2}° (±{m}°): the model there is the nominal machine's, not measured",
                a.to_degrees(),
                b.to_degrees(),
                (lo + m.to_radians()).to_degrees(),
                (hi - m.to_radians()).to_degrees()
            )
        })
    }

    /// The tracking error a result may show: the limit given, else
    /// `DEFAULT_TRACKING_FRACTION` of the smallest stroke of `law`'s moves.
    pub fn tracking_check_rad(&self, law: &MotionLaw) -> f64 {
        self.tracking_rad.unwrap_or_else(|| default_tracking_rad(law))
    }

    /// Why `r` cannot count as a result the machine follows, if it cannot:
    /// its max tracking error beyond `tracking_check_rad`.
    pub fn untracked(&self, law: &MotionLaw, r: &SimResult) -> Option<String> {
        let lim = self.tracking_check_rad(law);
        (r.max_tracking_error_rad > lim).then(|| {
            let whose =
                if self.tracking_rad.is_some() { "the tracking limit" } else { "the default tracking limit (25 % of the smallest stroke)" };
            format!("tracking error {:.4} rad exceeds {whose} {lim:.4} rad: the machine does not follow this law", r.max_tracking_error_rad)
        })
    }

    /// How many values `values` gives for a law of `n_intervals` intervals.
    pub fn count(&self, n_intervals: usize) -> usize {
        n_intervals * (1 + self.tracking_rad.is_some() as usize)
            + self.rms_current_a.is_some() as usize
            + self.rms_torque_nm.is_some() as usize
    }

    /// The limits' values at a result, each relative to its limit (≤ 0 where
    /// it holds): peak torque per interval, then tracking error per interval
    /// and the RMS current and torque where limited.
    pub fn values(&self, r: &SimResult) -> Vec<f64> {
        let mut c: Vec<f64> = r.intervals.iter().map(|i| i.peak_torque_nm / self.torque_nm - 1.0).collect();
        if let Some(t) = self.tracking_rad {
            c.extend(r.intervals.iter().map(|i| i.max_tracking_error_rad / t - 1.0));
        }
        if let Some(i) = self.rms_current_a {
            c.push(r.rms_current_a / i - 1.0);
        }
        if let Some(t) = self.rms_torque_nm {
            c.push(r.rms_torque_nm / t - 1.0);
        }
        c
    }

    /// The name of `values()[i]` for a law of `n_intervals` intervals.
    pub fn name(&self, i: usize, n_intervals: usize) -> String {
        let k = n_intervals;
        let tracked = self.tracking_rad.is_some() as usize;
        if i < k {
            format!("peak torque of interval {} <= {} N m", i + 1, self.torque_nm)
        } else if tracked == 1 && i < 2 * k {
            format!("tracking error of interval {} <= {} rad", i - k + 1, self.tracking_rad.unwrap_or(0.0))
        } else if self.rms_current_a.is_some() && i == k * (1 + tracked) {
            format!("RMS current <= {} A", self.rms_current_a.unwrap_or(0.0))
        } else {
            format!("RMS torque <= rated torque {} N m", self.rms_torque_nm.unwrap_or(0.0))
        }
    }

    /// The verdict on `r`, a simulation of `law`: every limit, then whether
    /// the machine follows the law at all.
    pub fn verdict(&self, law: &MotionLaw, r: &SimResult) -> Verdict {
        self.verdict_with(law, r, 0.0)
    }

    /// The verdict with the profile's kinematic limits and position bounds
    /// too, violated by `lin` (the linear constraints' summed excess of a
    /// spline law's via-points), named after the limits and before tracking.
    pub fn verdict_with(&self, law: &MotionLaw, r: &SimResult, lin: f64) -> Verdict {
        let n = r.intervals.len();
        let mut broken: Vec<(f64, String)> = self
            .values(r)
            .into_iter()
            .enumerate()
            .filter(|(_, v)| *v > LIMIT_REL_TOL)
            .map(|(i, v)| (v, format!("{} (exceeded by {:.3} %)", self.name(i, n), 100.0 * v)))
            .collect();
        broken.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut violations: Vec<String> = broken.into_iter().map(|b| b.1).collect();
        if lin > 1e-9 {
            violations.push(format!("the profile's kinematic limits or position bounds (violated by {lin:.3e})"));
        }
        violations.extend(self.out_of_range(law));
        violations.extend(self.untracked(law, r));
        Verdict { feasible: violations.is_empty(), violations }
    }
}

/// The verdict on a machine of several axes (model §8): each axis's own
/// (its limits on its drive's result, which runs as alone; `lin[a]` the
/// kinematic excess of its via-points, 0 for a profile's law), written into
/// `r.axes[a].feasible`/`violations`, and the machine's: every axis's
/// violations named by axis, then the peak mains power against `grid_limit_w`.
pub fn judge_multi(
    limits: &[Limits],
    laws: &[MotionLaw],
    lin: &[f64],
    grid_limit_w: Option<f64>,
    r: &mut crate::sim::multi::MultiResult,
) -> Verdict {
    let mut violations = vec![];
    for (a, ax) in r.axes.iter_mut().enumerate() {
        let v = limits[a].verdict_with(&laws[a], &ax.alone, lin.get(a).copied().unwrap_or(0.0));
        violations.extend(v.violations.iter().map(|s| format!("axis `{}`: {s}", ax.name)));
        ax.feasible = Some(v.feasible);
        ax.violations = Some(v.violations);
    }
    if let Some(lim) = grid_limit_w {
        if r.peak_grid_power_w > lim * (1.0 + LIMIT_REL_TOL) {
            violations.push(format!("peak mains power {:.1} W exceeds the limit {:.1} W", r.peak_grid_power_w, lim));
        }
    }
    Verdict { feasible: violations.is_empty(), violations }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::Machine;
    use crate::sim::{simulate, SimOptions};

    /// One verdict for every caller: the reference 3-4-5 law holds its
    /// motor's limits; a torque limit below its peak and a rated torque below
    /// its RMS are both named, the more exceeded first, each with its excess;
    /// the kinematic excess of a spline law comes after the limits.
    #[test]
    fn the_verdict_names_every_broken_limit_the_worst_first() {
        let m = Machine::reference();
        let law = crate::law::Profile::reference().build().unwrap();
        let r = simulate(&m, &law, &SimOptions::default()).unwrap();
        let lim = Limits::of_motor(&m.motor);
        assert_eq!(lim.verdict(&law, &r), Verdict { feasible: true, violations: vec![] });
        // Peak 53.19 N m against 50 (6.4 % over); RMS 29.91 N m against 29 (3.1 % over).
        let tight = Limits { torque_nm: 50.0, rms_torque_nm: Some(29.0), ..lim };
        let v = tight.verdict(&law, &r);
        assert!(!v.feasible);
        assert!(v.violations[0].starts_with("peak torque of interval") && v.violations[0].contains("<= 50 N m (exceeded by 6."), "{v:?}");
        assert!(v.violations.last().unwrap().starts_with("RMS torque <= rated torque 29 N m (exceeded by 3."), "{v:?}");
        let k = lim.verdict_with(&law, &r, 1e-3);
        assert!(!k.feasible && k.violations == ["the profile's kinematic limits or position bounds (violated by 1.000e-3)"], "{k:?}");
        // A tracking limit below the 0.107 rad lag: every interval over it is named.
        let tracked = Limits { tracking_rad: Some(0.05), ..lim };
        assert!(tracked.verdict(&law, &r).violations.iter().any(|s| s.starts_with("tracking error of interval")));
    }
}
