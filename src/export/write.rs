//! Writers of the exported law, one per format (`docs/export.md` names the
//! public document each follows and what is assumed): `points` and
//! `segments` (ecocam's CSV), `iec-st` (an IEC 61131-3 array of Beckhoff's
//! `MC_MotionFunctionPoint`), `kas` (a Kollmorgen KAS cam CSV), `rockwell`
//! (the rows of a Logix `CAM` array).

use super::rebuild::Interp;
use super::segments::SegmentPiece;
use super::table::{Frame, Table};
use crate::error::{Error, Result};

/// A file format of the export.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// Master/slave CSV, optionally with derivatives.
    Points,
    /// The law's own polynomial pieces (CSV).
    Segments,
    /// IEC 61131-3 structured text: an `ARRAY OF MC_MotionFunctionPoint`.
    IecSt,
    /// Kollmorgen KAS cam CSV (`CYCLIC;YES;`, `TABLE_BEGIN`, `X;Y;SPLINE`).
    Kas,
    /// Rockwell Logix `CAM` rows (MASTER, SLAVE, SegmentType).
    Rockwell,
}

impl Format {
    /// The names `parse` takes.
    pub const NAMES: &'static str = "points, segments, iec-st, kas, rockwell";

    /// The format of a name.
    pub fn parse(s: &str) -> Option<Format> {
        Some(match s {
            "points" => Format::Points,
            "segments" => Format::Segments,
            "iec-st" => Format::IecSt,
            "kas" => Format::Kas,
            "rockwell" => Format::Rockwell,
            _ => return None,
        })
    }

    /// The name `parse` takes.
    pub fn name(self) -> &'static str {
        match self {
            Format::Points => "points",
            Format::Segments => "segments",
            Format::IecSt => "iec-st",
            Format::Kas => "kas",
            Format::Rockwell => "rockwell",
        }
    }

    /// The interpolation the drive applies to this format when none is named
    /// (`None` for `points`: a plain table says nothing of it).
    pub fn interp(self) -> Option<Interp> {
        match self {
            Format::Points => None,
            Format::Segments => Some(Interp::Segments),
            Format::IecSt => Some(Interp::Hermite5),
            Format::Kas | Format::Rockwell => Some(Interp::Cubic),
        }
    }

    /// The interpolations the format can carry.
    pub fn takes(self) -> &'static [Interp] {
        match self {
            Format::Points => &Interp::TABLES,
            Format::Segments => &[Interp::Segments],
            Format::IecSt => &[Interp::Linear, Interp::Hermite5],
            Format::Kas => &[Interp::Cubic],
            Format::Rockwell => &[Interp::Linear, Interp::Cubic],
        }
    }

    /// Refuse an interpolation the format cannot carry.
    pub fn validate_interp(self, i: Interp) -> Result<()> {
        if self.takes().contains(&i) {
            return Ok(());
        }
        let names: Vec<&str> = self.takes().iter().map(|i| i.name()).collect();
        Err(Error::input(format!(
            "setting `check_interp` = {}: a {} file carries {} interpolation only",
            i.name(),
            self.name(),
            names.join(" or ")
        )))
    }
}

/// The number type a format's values are read into by the drive.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Num {
    /// f64 (`LREAL`, ecocam's CSV).
    F64,
    /// f32 (`REAL`).
    F32,
}

/// Every value of `rows` (columns `cols`) is finite and, when non-zero, a
/// normal number of `num` (no denormal, no value that rounds to 0 or ∞), or
/// the error names the row, the value and the scales that set it.
fn representable(rows: &[[f64; 6]], cols: usize, num: Num, format: Format) -> Result<()> {
    let (min, max) = match num {
        Num::F64 => (f64::MIN_POSITIVE, f64::MAX),
        Num::F32 => (f32::MIN_POSITIVE as f64, f32::MAX as f64),
    };
    let ty = if num == Num::F32 { "a 32-bit REAL" } else { "a double" };
    for (i, r) in rows.iter().enumerate() {
        for (j, v) in r[..cols].iter().enumerate() {
            let col = ["master", "slave", "slave velocity", "slave acceleration", "slave velocity per s", "slave acceleration per s²"][j];
            let bad = if !v.is_finite() || v.abs() > max {
                Some("is not finite in")
            } else if *v != 0.0 && v.abs() < min {
                Some("is below the smallest normal number of")
            } else {
                None
            };
            if let Some(why) = bad {
                return Err(Error::input(format!(
                    "setting `format` = {}: row {} {col} = {v:e} {why} {ty}: the export's scales (setting `master_units`, setting `slave_scale`) put the values out of the format's range",
                    format.name(),
                    i + 1
                )));
            }
        }
    }
    Ok(())
}

/// A number as CSV writes it: shortest form that reads back to the same
/// f64, exponent form for very small and very large values.
fn num(x: f64) -> String {
    format!("{x:?}")
}

/// `points`: one row per table point, `N + 1` rows (the last closes the
/// cycle); with `derivatives` the slave's velocity and acceleration per
/// master unit and per second.
pub fn points_csv(t: &Table, f: &Frame, derivatives: bool) -> Result<String> {
    let (m, s) = f.names();
    let (mu, su) = f.units();
    let mut out = format!("{m},{s}");
    if derivatives {
        out += &format!(",{s}_velocity_{su}_per_master_{mu},{s}_acceleration_{su}_per_master_{mu}2,{s}_velocity_{su}_per_s,{s}_acceleration_{su}_per_s2");
    }
    out.push('\n');
    let n = if derivatives { 6 } else { 2 };
    let rows: Vec<[f64; 6]> = (0..=t.intervals()).map(|i| t.row(i, f)).collect();
    representable(&rows, n, Num::F64, Format::Points)?;
    for r in &rows {
        out += &r[..n].iter().map(|v| num(*v)).collect::<Vec<_>>().join(",");
        out.push('\n');
    }
    Ok(out)
}

/// `segments`: one row per piece, `slave = Σ c_k u^k` over the piece with
/// `u = (master − master_start)/(master_end − master_start)`.
pub fn segments_csv(pieces: &[SegmentPiece], f: &Frame) -> Result<String> {
    let rows: Vec<[f64; 6]> = pieces.iter().flat_map(|p| [[p.master_start, p.master_end, 0.0, 0.0, 0.0, 0.0], p.c]).collect();
    representable(&rows, 6, Num::F64, Format::Segments)?;
    let s = f.names().1;
    let msuf = if f.master_per_cycle.is_some() { "" } else { "_deg" };
    let mut out = format!("piece,master_start{msuf},master_end{msuf},c0_{s},c1_{s},c2_{s},c3_{s},c4_{s},c5_{s}\n");
    for (i, p) in pieces.iter().enumerate() {
        out += &format!("{},{},{}", i + 1, num(p.master_start), num(p.master_end));
        for c in p.c {
            out += &format!(",{}", num(c));
        }
        out.push('\n');
    }
    Ok(out)
}

/// An IEC 61131-3 `LREAL` literal: digits with a decimal point, exponent
/// where the value needs one (`1.0E-20`).
fn st_real(x: f64) -> String {
    let s = format!("{x:?}");
    match s.split_once('e') {
        Some((m, e)) if !m.contains('.') => format!("{m}.0E{e}"),
        Some((m, e)) => format!("{m}E{e}"),
        None => s,
    }
}

/// A structured-text identifier: a letter or `_`, then letters, digits, `_`.
pub fn validate_identifier(name: &str) -> Result<()> {
    let ok = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !name.contains("__");
    if ok {
        Ok(())
    } else {
        Err(Error::input(format!(
            "setting `name` = {name:?}: an IEC 61131-3 identifier is a letter or `_` followed by letters, digits and single `_`"
        )))
    }
}

/// `iec-st`: a global array of `MC_MotionFunctionPoint` (TwinCAT NC
/// camming), one element per row; `FunctionType` from the interpolation
/// (`POLYNOM1` for linear, `POLYNOM5_MM` for the quintic between points with
/// velocity and acceleration), `PointType` from the row's velocity and
/// acceleration (rest, velocity, turn or motion point); velocities and
/// accelerations per master unit.
pub fn iec_st(t: &Table, f: &Frame, interp: Interp, name: &str, title: &str) -> Result<String> {
    Format::IecSt.validate_interp(interp)?;
    validate_identifier(name)?;
    let func = if interp == Interp::Linear { "MOTIONFUNCTYPE_POLYNOM1" } else { "MOTIONFUNCTYPE_POLYNOM5_MM" };
    let rows: Vec<[f64; 6]> = (0..=t.intervals()).map(|i| t.row(i, f)).collect();
    representable(&rows, 4, Num::F64, Format::IecSt)?;
    // A derivative within 1e-12 of the table's largest counts as zero.
    let vmax = rows.iter().map(|r| r[2].abs()).fold(0.0, f64::max);
    let amax = rows.iter().map(|r| r[3].abs()).fold(0.0, f64::max);
    let (mu, su) = f.units();
    let n = rows.len();
    let mut s = format!(
        "(* {title} *)\n(* {n} points, {} intervals of the master cycle; SlaveVelo in {su} per master {mu}, SlaveAcc in {su} per master {mu}^2 *)\n(* Written by ecocam export --format iec-st for MC_CamTableSelect (Tc2_MC2_Camming, Tc2_MC2): see docs/export.md *)\nVAR_GLOBAL\n    {name} : ARRAY[1..{n}] OF MC_MotionFunctionPoint := [\n",
        t.intervals()
    );
    for (i, r) in rows.iter().enumerate() {
        let v0 = r[2].abs() <= 1e-12 * vmax;
        let a0 = r[3].abs() <= 1e-12 * amax;
        let point = match (v0, a0) {
            (true, true) => "MOTIONPOINTTYPE_REST",
            (false, true) => "MOTIONPOINTTYPE_VELOCITY",
            (true, false) => "MOTIONPOINTTYPE_TURN",
            (false, false) => "MOTIONPOINTTYPE_MOTION",
        };
        s += &format!(
            "        (PointIndex := {}, FunctionType := {func}, PointType := {point}, RelIndexNextPoint := 1, MasterPos := {}, SlavePos := {}, SlaveVelo := {}, SlaveAcc := {}, SlaveJerk := 0.0){}\n",
            i + 1,
            st_real(r[0]),
            st_real(r[1]),
            st_real(r[2]),
            st_real(r[3]),
            if i + 1 < n { "," } else { "" }
        );
    }
    s += "    ];\nEND_VAR\n";
    Ok(s)
}

/// `kas`: the cam CSV KAS IDE imports (cyclic, spline points). KAS
/// normalises X and Y by their largest values and rescales them by the
/// profile's master and slave scale, so the largest slave value must be > 0.
pub fn kas_csv(t: &Table, f: &Frame) -> Result<String> {
    let n = t.intervals();
    if n < 4 {
        return Err(Error::input(format!("setting `format` = kas: KAS takes at least 4 spline segments, got {n} table intervals")));
    }
    let rows: Vec<[f64; 6]> = (0..=n).map(|i| t.row(i, f)).collect();
    representable(&rows, 2, Num::F64, Format::Kas)?;
    // The guard on the value as printed (12 decimals), which is what KAS divides by.
    let ymax = rows.iter().map(|r| format!("{:.12}", r[1]).parse::<f64>().unwrap_or(f64::NAN)).fold(f64::NEG_INFINITY, f64::max);
    if !(ymax > 0.0) {
        return Err(Error::input(format!(
            "setting `format` = kas: the largest slave value is {ymax}; KAS divides every value by the largest, so it must be > 0 (shift the profile's start_deg, or flip the sign with setting `slave_scale` -1)"
        )));
    }
    let mut s = String::from("CYCLIC;YES;\nTABLE_BEGIN;;\n");
    for r in &rows {
        s += &format!("{:.12};{:.12};SPLINE\n", r[0], r[1]);
    }
    s += "TABLE_END;;\n";
    Ok(s)
}

/// `rockwell`: the elements of a Logix `CAM` array, `MASTER` and `SLAVE` as
/// `REAL` (32 bits: the values are rounded to the nearest f32),
/// `SegmentType` 0 = linear, 1 = cubic.
pub fn rockwell_csv(t: &Table, f: &Frame, interp: Interp) -> Result<String> {
    Format::Rockwell.validate_interp(interp)?;
    let ty = if interp == Interp::Linear { 0 } else { 1 };
    let rows: Vec<[f64; 6]> = (0..=t.intervals()).map(|i| t.row(i, f)).collect();
    representable(&rows, 2, Num::F32, Format::Rockwell)?;
    let mut s = String::from("MASTER,SLAVE,SegmentType\n");
    for r in &rows {
        s += &format!("{},{},{ty}\n", r[0] as f32, r[1] as f32);
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Structured-text reals carry a decimal point, even in exponent form.
    #[test]
    fn st_reals_have_a_decimal_point() {
        assert_eq!(st_real(1e-20), "1.0E-20");
        assert_eq!(st_real(2.5e-7), "2.5E-7");
        assert_eq!(st_real(100.0), "100.0");
        assert_eq!(st_real(-0.25), "-0.25");
        assert!(validate_identifier("cam_1").is_ok() && validate_identifier("1cam").is_err() && validate_identifier("a__b").is_err());
    }
}
