//! The law a drive's cam engine rebuilds from a table, as a `MotionLaw` the
//! f64 reference runs: between rows `i` and `i + 1` (`u ∈ [0, 1]`, step `h`)
//! - `linear`: the chord; ω* is its slope, constant over the interval;
//! - `cubic`: the periodic cubic spline through the rows (C2, the cycle's
//!   whole turns taken out so that what repeats is periodic);
//! - `hermite5`: the quintic matching position, velocity and acceleration at
//!   both rows (what a drive builds from points with derivatives);
//! - `segments`: the law's own polynomial pieces, read back (`segments`).

use super::table::Table;
use crate::error::{Error, Result};
use crate::law::{Motion, MotionLaw, PiecewisePoly, Segment};

/// How a drive rebuilds the law between table points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Interp {
    /// Straight lines between points.
    Linear,
    /// The periodic cubic spline through the points.
    Cubic,
    /// Quintic Hermite from position, velocity and acceleration at each point.
    Hermite5,
    /// The law's own polynomial segments.
    Segments,
}

impl Interp {
    /// The interpolations of a point table, in the order they are searched.
    pub const TABLES: [Interp; 3] = [Interp::Linear, Interp::Cubic, Interp::Hermite5];
    /// The names `parse` takes.
    pub const NAMES: &'static str = "linear, cubic, hermite5, segments";

    /// The interpolation of a name.
    pub fn parse(s: &str) -> Option<Interp> {
        Some(match s {
            "linear" => Interp::Linear,
            "cubic" => Interp::Cubic,
            "hermite5" => Interp::Hermite5,
            "segments" => Interp::Segments,
            _ => return None,
        })
    }

    /// The name `parse` takes.
    pub fn name(self) -> &'static str {
        match self {
            Interp::Linear => "linear",
            Interp::Cubic => "cubic",
            Interp::Hermite5 => "hermite5",
            Interp::Segments => "segments",
        }
    }
}

/// The law rebuilt from `t` by `interp` (a table interpolation), in the
/// machine's master frame: one segment over the cycle, one piece per table
/// interval (the table's intervals are the result's maxima intervals).
pub fn from_table(t: &Table, interp: Interp) -> Result<MotionLaw> {
    let n = t.intervals();
    let coeffs = match interp {
        Interp::Linear => (0..n).map(|i| [t.pos_rad[i], t.pos_rad[i + 1] - t.pos_rad[i], 0.0, 0.0, 0.0, 0.0]).collect(),
        Interp::Cubic => periodic_cubic(t)?,
        Interp::Hermite5 => {
            let h = t.period_s / n as f64;
            (0..n)
                .map(|i| {
                    let (p0, p1) = (t.pos_rad[i], t.pos_rad[i + 1]);
                    let (v0, v1) = (t.vel_rad_s[i] * h, t.vel_rad_s[i + 1] * h);
                    let (a0, a1) = (t.acc_rad_s2[i] * h * h, t.acc_rad_s2[i + 1] * h * h);
                    let d = p1 - p0;
                    [
                        p0,
                        v0,
                        0.5 * a0,
                        10.0 * d - 6.0 * v0 - 4.0 * v1 - 1.5 * a0 + 0.5 * a1,
                        -15.0 * d + 8.0 * v0 + 7.0 * v1 + 1.5 * a0 - a1,
                        6.0 * d - 3.0 * v0 - 3.0 * v1 - 0.5 * a0 + 0.5 * a1,
                    ]
                })
                .collect()
        }
        Interp::Segments => return Err(Error::input("segments are the law's own pieces, not a table interpolation")),
    };
    Ok(one_segment(t.period_s, t.cycle_deg, t.advance_rad, t.pos_rad[0], Motion::Poly(PiecewisePoly { coeffs }), n))
}

/// A law of one segment over the whole cycle.
pub(crate) fn one_segment(period: f64, cycle_deg: f64, advance: f64, theta0: f64, motion: Motion, intervals: usize) -> MotionLaw {
    MotionLaw {
        period,
        cycle_deg,
        advance,
        segments: vec![Segment { t0: 0.0, dt: period, theta0, theta1: theta0 + advance, motion, intervals }],
    }
}

/// The periodic cubic spline through the rows, per interval in `u`: the
/// second derivatives `M_i` solve `M_{i−1} + 4 M_i + M_{i+1} = 6 Δ²d_i`
/// cyclically (Sherman-Morrison on the tridiagonal part), where
/// `d_i = θ_i − advance · i/N` repeats every cycle.
fn periodic_cubic(t: &Table) -> Result<Vec<[f64; 6]>> {
    let n = t.intervals();
    if n < 3 {
        return Err(Error::input(format!(
            "a periodic cubic spline needs at least 3 table intervals, got {n}: give more points (setting `points` or a finer setting `step_deg`)"
        )));
    }
    let lin = |i: usize| t.advance_rad * (i as f64 / n as f64);
    let d: Vec<f64> = (0..=n).map(|i| t.pos_rad[i] - lin(i)).collect();
    let r: Vec<f64> = (0..n).map(|i| 6.0 * (d[i + 1] - 2.0 * d[i] + d[(i + n - 1) % n])).collect();
    let m = crate::numeric::cyclic_tridiagonal(1.0, 4.0, 1.0, &r);
    Ok((0..n)
        .map(|i| {
            let (m0, m1) = (m[i], m[(i + 1) % n]);
            let slope = d[i + 1] - d[i] - (2.0 * m0 + m1) / 6.0;
            [d[i] + lin(i), slope + t.advance_rad / n as f64, 0.5 * m0, (m1 - m0) / 6.0, 0.0, 0.0]
        })
        .collect())
}
