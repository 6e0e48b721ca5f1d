//! The law's own polynomial pieces in the drive's frame: each piece's master
//! range and coefficients `slave = Σ c_k u^k`, `u = (master − start)/(end −
//! start) ∈ [0, 1]`. A piece the phase carries across the cycle's end is
//! split there into two, each re-expanded in its own `u`; the pieces after
//! the wrap lie a cycle back (their slave lowered by the cycle's advance).

use super::rebuild::one_segment;
use super::table::Frame;
use crate::error::{Error, Result};
use crate::law::{Motion, MotionLaw};

/// One polynomial piece in the exported units.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SegmentPiece {
    /// Master at the start of the piece.
    pub master_start: f64,
    /// Master at its end.
    pub master_end: f64,
    /// `c_0 … c_5` [slave units] of `Σ c_k u^k`.
    pub c: [f64; 6],
}

/// `c(u0 + s v)` as coefficients in `v`.
fn reexpand(c: &[f64; 6], u0: f64, s: f64) -> [f64; 6] {
    let binom = |k: usize, j: usize| -> f64 { (0..j).fold(1.0, |acc, m| acc * (k - m) as f64 / (m + 1) as f64) };
    let mut out = [0.0; 6];
    for (j, o) in out.iter_mut().enumerate() {
        let mut sum = 0.0;
        for (k, ck) in c.iter().enumerate().skip(j) {
            sum += ck * binom(k, j) * u0.powi((k - j) as i32);
        }
        *o = sum * s.powi(j as i32);
    }
    out
}

/// The law's pieces in `f`'s frame (phase, side, scale), in master order.
pub fn pieces(law: &MotionLaw, f: &Frame) -> Result<Vec<SegmentPiece>> {
    let raw = law.pieces().map_err(|si| {
        Error::input(format!(
            "setting `format` = segments: segment {} is a classic law that is not a polynomial (cycloidal, modified trapezoid or modified sine); export it as a table (setting `format` points, iec-st, kas or rockwell)",
            si + 1
        ))
    })?;
    let cyc = law.cycle_deg;
    let p = crate::multi::wrap_phase(f.phase_deg, cyc);
    let (ms, ss) = (f.master_per_deg(law), f.slave_per_rad());
    let to_deg = cyc / law.period;
    let mut out = vec![];
    let mut wrapped = vec![];
    // A piece edge this close to the cycle's end is on it (rounding of the phase).
    let eps = 1e-12 * cyc;
    for (_, t0, h, c) in raw {
        // Piece edges on the 1e-9° grid of phases (`wrap_phase`): a law's
        // edges are whole master angles that time's rounding moves by ~1e-13°.
        let grid = |x: f64| (x * 1e9).round() / 1e9;
        let (a, b) = (grid(t0 * to_deg) + p, grid((t0 + h) * to_deg) + p);
        let scaled = |c: [f64; 6], shift: f64| {
            let mut s = c;
            s[0] -= shift;
            s.map(|v| v * ss)
        };
        if b <= cyc + eps {
            out.push(SegmentPiece { master_start: a * ms, master_end: b.min(cyc) * ms, c: scaled(c, 0.0) });
        } else if a >= cyc - eps {
            wrapped.push(SegmentPiece { master_start: (a - cyc).max(0.0) * ms, master_end: (b - cyc) * ms, c: scaled(c, law.advance) });
        } else {
            let us = (cyc - a) / (b - a);
            out.push(SegmentPiece { master_start: a * ms, master_end: cyc * ms, c: scaled(reexpand(&c, 0.0, us), 0.0) });
            wrapped.push(SegmentPiece {
                master_start: 0.0,
                master_end: (b - cyc) * ms,
                c: scaled(reexpand(&c, us, 1.0 - us), law.advance),
            });
        }
    }
    wrapped.extend(out);
    // One master grid: each piece starts where the one before ends (the
    // phase's shift rounds piece edges apart by ~1e-13°).
    for k in 1..wrapped.len() {
        wrapped[k].master_start = wrapped[k - 1].master_end;
    }
    if let Some(l) = wrapped.last_mut() {
        l.master_end = cyc * ms;
    }
    Ok(wrapped)
}

/// The law a drive runs from `pieces` (as `pieces` wrote them for `law`'s
/// cycle in frame `f`), in the machine's master frame.
pub fn rebuild(pieces: &[SegmentPiece], law: &MotionLaw, f: &Frame) -> Result<MotionLaw> {
    let (ms, ss) = (f.master_per_deg(law), f.slave_per_rad());
    let to_t = law.period / law.cycle_deg / ms;
    let mut ps = Vec::with_capacity(pieces.len());
    for (i, p) in pieces.iter().enumerate() {
        let (t0, t1) = (p.master_start * to_t, p.master_end * to_t);
        if !(t1 > t0) || p.c.iter().any(|v| !v.is_finite()) {
            return Err(Error::input(format!(
                "segment piece {}: master {} to {} with coefficients {:?} is not a piece of positive length with finite coefficients",
                i + 1,
                p.master_start,
                p.master_end,
                p.c
            )));
        }
        ps.push((t0, t1 - t0, p.c.map(|v| v / ss)));
    }
    let n = ps.len();
    let theta0 = ps.first().map_or(0.0, |p| p.2[0]);
    Ok(one_segment(law.period, law.cycle_deg, law.advance, theta0, Motion::Pieces(ps), n))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A re-expanded piece is the same polynomial: `c(u0 + s v)` at a few `v`.
    #[test]
    fn a_reexpanded_piece_is_the_same_polynomial() {
        let c = [0.3, -1.2, 2.5, 0.7, -3.1, 1.9];
        let ev = |c: &[f64; 6], u: f64| c.iter().rev().fold(0.0, |acc, k| acc * u + k);
        let (u0, s) = (0.37, 0.63);
        let d = reexpand(&c, u0, s);
        for v in [0.0, 0.2, 0.5, 0.9, 1.0] {
            assert!((ev(&d, v) - ev(&c, u0 + s * v)).abs() < 1e-14, "v = {v}");
        }
    }
}
