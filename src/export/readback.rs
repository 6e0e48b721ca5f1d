//! The file written, read back as the drive reads it: the check of an export
//! re-simulates this, so that the writer's rounding (the digits it prints,
//! the f32 of a REAL) and its range are inside the check. Every value read
//! must be finite, the master column must be the table's grid, and a
//! non-zero value of the law must not read back as zero.

use super::segments::SegmentPiece;
use super::table::{Frame, Table};
use super::write::Format;
use crate::error::{Error, Result};

/// The numbers of one row of `text` after its `skip` header lines.
fn rows(text: &str, skip: usize, sep: char, cols: usize, what: &str) -> Result<Vec<Vec<f64>>> {
    let mut out = vec![];
    for (k, line) in text.lines().enumerate().skip(skip) {
        let cells: Vec<&str> = line.split(sep).collect();
        if cells.len() < cols {
            continue;
        }
        let mut r = Vec::with_capacity(cols);
        for c in &cells[..cols] {
            let v: f64 =
                c.trim().parse().map_err(|_| Error::input(format!("{what}: line {} reads back as {line:?}: not numbers", k + 1)))?;
            if !v.is_finite() {
                return Err(Error::input(format!("{what}: line {} reads back as {line:?}: a value is not finite", k + 1)));
            }
            r.push(v);
        }
        out.push(r);
    }
    Ok(out)
}

/// Master, slave, and the derivatives per master unit where the file has them.
type Columns = (Vec<f64>, Vec<f64>, Option<Vec<f64>>, Option<Vec<f64>>);

/// The value after `key := ` in an IEC structured-text element.
fn st_field(line: &str, key: &str) -> Option<f64> {
    let at = line.find(&format!("{key} := "))? + key.len() + 4;
    let rest = &line[at..];
    let end = rest.find([',', ')']).unwrap_or(rest.len());
    rest[..end].trim().parse().ok()
}

/// The table `t` as written in `format` with frame `f`, read back from
/// `text` and turned back into the law's SI values: positions from the file;
/// velocities and accelerations from the file where it carries them, else
/// `t`'s (a drive that rebuilds with them takes them from elsewhere).
pub fn table(format: Format, text: &str, t: &Table, f: &Frame) -> Result<Table> {
    let what = format!("the {} file written", format.name());
    let (master, slave, vel, acc): Columns = match format {
        Format::Points => {
            let ncols = text.lines().next().map_or(0, |h| h.split(',').count());
            let r = rows(text, 1, ',', ncols.max(2), &what)?;
            let col = |j: usize| r.iter().map(|x| x[j]).collect::<Vec<f64>>();
            if ncols >= 4 {
                (col(0), col(1), Some(col(2)), Some(col(3)))
            } else {
                (col(0), col(1), None, None)
            }
        }
        Format::Kas => {
            let body: String = text.lines().filter(|l| l.ends_with(";SPLINE")).map(|l| format!("{l}\n")).collect();
            let r = rows(&body, 0, ';', 2, &what)?;
            (r.iter().map(|x| x[0]).collect(), r.iter().map(|x| x[1]).collect(), None, None)
        }
        Format::Rockwell => {
            let r = rows(text, 1, ',', 2, &what)?;
            (r.iter().map(|x| x[0]).collect(), r.iter().map(|x| x[1]).collect(), None, None)
        }
        Format::IecSt => {
            let mut m = vec![];
            let mut s = vec![];
            let mut v = vec![];
            let mut a = vec![];
            for line in text.lines().filter(|l| l.contains("PointIndex := ")) {
                let get = |k: &str| {
                    st_field(line, k).ok_or_else(|| Error::input(format!("{what}: {k} of {line:?} does not read back as a number")))
                };
                let row = [get("MasterPos")?, get("SlavePos")?, get("SlaveVelo")?, get("SlaveAcc")?];
                if row.iter().any(|x| !x.is_finite()) {
                    return Err(Error::input(format!("{what}: {line:?}: a value is not finite")));
                }
                m.push(row[0]);
                s.push(row[1]);
                v.push(row[2]);
                a.push(row[3]);
            }
            (m, s, Some(v), Some(a))
        }
        Format::Segments => return Err(Error::input("segments read back as pieces, not as a table")),
    };
    let n = t.intervals();
    if master.len() != n + 1 {
        return Err(Error::input(format!("{what}: {} rows read back, {} written", master.len(), n + 1)));
    }
    let sp = f.slave_per_rad();
    let m_per_deg = f.master_per_cycle.map_or(1.0, |u| u / t.cycle_deg);
    let rate = t.cycle_deg / t.period_s * m_per_deg;
    let step = t.cycle_deg * m_per_deg / n as f64;
    for (i, m) in master.iter().enumerate() {
        let want = t.cycle_deg * m_per_deg * (i as f64 / n as f64);
        if (m - want).abs() > 0.25 * step {
            return Err(Error::input(format!(
                "{what}: master value {m} of row {} reads back off the table's grid ({want}): the master's units or their printed precision cannot carry {n} intervals (setting `master_units`)",
                i + 1
            )));
        }
    }
    let pos: Vec<f64> = slave.iter().map(|y| y / sp).collect();
    let zeroed = (0..=n).find(|&i| pos[i] == 0.0 && t.pos_rad[i].abs() > 1e-3 * t.pos_rad.iter().fold(0.0, |a: f64, x| a.max(x.abs())));
    if let Some(i) = zeroed {
        return Err(Error::input(format!(
            "{what}: row {} reads back as slave 0 where the law is {:e} rad: the slave's units are too small for the format's precision (setting `slave_scale`)",
            i + 1,
            t.pos_rad[i]
        )));
    }
    let vel_rad_s = vel.map_or_else(|| t.vel_rad_s.clone(), |v| v.iter().map(|x| x * rate / sp).collect());
    let acc_rad_s2 = acc.map_or_else(|| t.acc_rad_s2.clone(), |a| a.iter().map(|x| x * rate * rate / sp).collect());
    Ok(Table { period_s: t.period_s, cycle_deg: t.cycle_deg, advance_rad: t.advance_rad, pos_rad: pos, vel_rad_s, acc_rad_s2 })
}

/// The pieces of a `segments` file read back.
pub fn pieces(text: &str, written: &[SegmentPiece]) -> Result<Vec<SegmentPiece>> {
    let what = "the segments file written";
    let r = rows(text, 1, ',', 9, what)?;
    if r.len() != written.len() {
        return Err(Error::input(format!("{what}: {} pieces read back, {} written", r.len(), written.len())));
    }
    Ok(r.iter().map(|x| SegmentPiece { master_start: x[1], master_end: x[2], c: [x[3], x[4], x[5], x[6], x[7], x[8]] }).collect())
}
