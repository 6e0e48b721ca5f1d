//! Drive traces read from files (the input of identification, issue 33):
//! the generic CSV a drive's scope writes, every column named with its unit,
//! read into SI channels on one time base. Channels of different sample
//! times are joined on their time stamps (`Channel::at`), never by row.

use crate::error::{Error, Result};
use std::path::Path;

/// What a column measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Time [s].
    Time,
    /// Position of the motor encoder (or the mechanism's, `--load-side`) [rad].
    Position,
    /// Its velocity [rad/s].
    Velocity,
    /// The motor's torque as the drive reports it [N m].
    Torque,
    /// The model's q current [A].
    Iq,
    /// RMS phase current [A] (torque = K_t × current).
    CurrentRms,
    /// The d current [A].
    Id,
    /// The inverter's d voltage [V].
    Vd,
    /// The inverter's q voltage [V].
    Vq,
}

/// The generic CSV's column names, each with its role and its factor to SI.
pub const COLUMNS: [(&str, Role, f64); 14] = [
    ("time_s", Role::Time, 1.0),
    ("time_ms", Role::Time, 1e-3),
    ("position_rad", Role::Position, 1.0),
    ("position_deg", Role::Position, std::f64::consts::PI / 180.0),
    ("position_rev", Role::Position, 2.0 * std::f64::consts::PI),
    ("velocity_rad_s", Role::Velocity, 1.0),
    ("velocity_rpm", Role::Velocity, 2.0 * std::f64::consts::PI / 60.0),
    ("velocity_deg_s", Role::Velocity, std::f64::consts::PI / 180.0),
    ("torque_nm", Role::Torque, 1.0),
    ("iq_a", Role::Iq, 1.0),
    ("current_arms", Role::CurrentRms, 1.0),
    ("id_a", Role::Id, 1.0),
    ("vd_v", Role::Vd, 1.0),
    ("vq_v", Role::Vq, 1.0),
];

/// One measured quantity over time, in SI.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// What it measures.
    pub role: Role,
    /// The column it came from.
    pub name: String,
    /// Sample times [s], strictly increasing.
    pub t_s: Vec<f64>,
    /// Values [SI].
    pub v: Vec<f64>,
}

impl Channel {
    /// The value at `t` [s], linear between the samples around it: how
    /// channels of other sample times meet on one time base. `None` outside
    /// the channel's samples (no extrapolation).
    pub fn at(&self, t: f64) -> Option<f64> {
        let (first, last) = (*self.t_s.first()?, *self.t_s.last()?);
        if !(t >= first && t <= last) {
            return None;
        }
        let k = self.t_s.partition_point(|x| *x <= t);
        if k == 0 || k >= self.t_s.len() {
            return Some(self.v[self.t_s.len() - 1]);
        }
        let (t0, t1) = (self.t_s[k - 1], self.t_s[k]);
        let u = (t - t0) / (t1 - t0);
        Some(self.v[k - 1] + u * (self.v[k] - self.v[k - 1]))
    }
}

/// A trace file: its channels, each on its own time stamps.
#[derive(Clone, Debug, PartialEq)]
pub struct Trace {
    /// The file it came from.
    pub file: String,
    /// Every channel but time, in column order.
    pub channels: Vec<Channel>,
}

impl Trace {
    /// The channel of `role`, if the trace has one.
    pub fn channel(&self, role: Role) -> Option<&Channel> {
        self.channels.iter().find(|c| c.role == role)
    }

    /// Read a generic CSV trace file (`config::read`: UTF-8, BOM dropped, an input of the run).
    pub fn from_file(path: &Path) -> Result<Trace> {
        let text = crate::config::read(path)?;
        Trace::from_csv(&path.display().to_string(), &text)
    }

    /// Parse a generic CSV trace: a header row of the names in `COLUMNS`
    /// (units in the names), separator `,` or `;` (with `;` a decimal comma
    /// is allowed), `#` comment lines and blank lines skipped, CRLF line ends.
    pub fn from_csv(file: &str, text: &str) -> Result<Trace> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end_matches('\r'))).filter(|(_, l)| {
            let t = l.trim();
            !t.is_empty() && !t.starts_with('#')
        });
        let Some((hline, header)) = lines.next() else {
            return Err(Error::input(format!("{file}: no header row: name the columns (time_s or time_ms, position_rad|deg|rev, …)")));
        };
        let sep = if header.contains(';') { ';' } else { ',' };
        let names: Vec<&str> = header.split(sep).map(str::trim).collect();
        let mut cols: Vec<(Role, f64, String)> = vec![];
        for (j, n) in names.iter().enumerate() {
            let Some((_, role, f)) = COLUMNS.iter().find(|(c, ..)| c.eq_ignore_ascii_case(n)) else {
                let known: Vec<&str> = COLUMNS.iter().map(|c| c.0).collect();
                return Err(Error::input(format!(
                    "{file}:{hline}: column {} `{n}`: not a trace column; name each with its unit, one of {}",
                    j + 1,
                    known.join(", ")
                )));
            };
            if let Some(o) = cols.iter().position(|(r, ..)| r == role) {
                return Err(Error::input(format!(
                    "{file}:{hline}: columns {} `{}` and {} `{n}` both give {role:?}: keep one",
                    o + 1,
                    names[o],
                    j + 1
                )));
            }
            cols.push((*role, *f, n.to_string()));
        }
        let Some(ti) = cols.iter().position(|c| c.0 == Role::Time) else {
            return Err(Error::input(format!(
                "{file}:{hline}: no time column: give time_s or time_ms (time stamps, not rows, align channels)"
            )));
        };
        if !cols.iter().any(|c| c.0 == Role::Position) {
            return Err(Error::input(format!("{file}:{hline}: no position column: give position_rad, position_deg or position_rev")));
        }
        let mut data: Vec<Vec<f64>> = vec![vec![]; cols.len()];
        for (ln, line) in lines {
            let cells: Vec<&str> = line.split(sep).collect();
            if cells.len() != cols.len() {
                return Err(Error::input(format!("{file}:{ln}: {} values, the header names {} columns", cells.len(), cols.len())));
            }
            for (j, c) in cells.iter().enumerate() {
                let s = c.trim();
                let s = if sep == ';' { s.replace(',', ".") } else { s.to_string() };
                let v: f64 = s.parse().ok().filter(|v: &f64| v.is_finite()).ok_or_else(|| {
                    Error::input(format!("{file}:{ln}: column {} `{}` = {:?}: not a finite number", j + 1, cols[j].2, c.trim()))
                })?;
                data[j].push(v * cols[j].1);
            }
        }
        let t = &data[ti];
        if t.len() < 2 {
            return Err(Error::input(format!("{file}: {} data rows: a trace needs at least two samples", t.len())));
        }
        if let Some(k) = t.windows(2).position(|w| !(w[1] > w[0])) {
            return Err(Error::input(format!(
                "{file}: time goes from {} s to {} s at data row {}: time stamps must increase",
                t[k],
                t[k + 1],
                k + 2
            )));
        }
        let channels = cols
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != ti)
            .map(|(j, (role, _, name))| Channel { role: *role, name: name.clone(), t_s: t.clone(), v: data[j].clone() })
            .collect();
        Ok(Trace { file: file.to_string(), channels })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const COMMA: &str = "time_ms,position_deg,velocity_rpm,torque_nm\n0,0,0,1.5\n1,0.36,60,2.5\n2,1.44,120,-0.5\n";

    /// Units convert to SI, and the `;` form with decimal commas, a BOM,
    /// CRLF ends and comments reads to the same bits.
    #[test]
    fn a_csv_trace_reads_to_si_whatever_its_separator_and_line_ends() {
        let a = Trace::from_csv("a.csv", COMMA).unwrap();
        let semi = "\u{feff}# scope export\r\ntime_ms;position_deg;velocity_rpm;torque_nm\r\n0;0;0;1,5\r\n1;0,36;60;2,5\r\n\r\n2;1,44;120;-0,5\r\n";
        let b = Trace::from_csv("a.csv", semi).unwrap();
        assert_eq!(a, b);
        let p = a.channel(Role::Position).unwrap();
        assert_eq!(p.t_s, vec![0.0, 1e-3, 2e-3]);
        assert!((p.v[2] - 1.44f64.to_radians()).abs() < 1e-15);
        assert!((a.channel(Role::Velocity).unwrap().v[1] - 2.0 * std::f64::consts::PI).abs() < 1e-12, "60 rpm = 2π rad/s");
        assert_eq!(a.channel(Role::Torque).unwrap().v, vec![1.5, 2.5, -0.5]);
    }

    /// Channels meet on time stamps: linear between samples, nothing outside.
    #[test]
    fn channels_are_joined_on_their_time_stamps_not_their_rows() {
        let a = Trace::from_csv("a.csv", COMMA).unwrap();
        let tq = a.channel(Role::Torque).unwrap();
        assert_eq!(tq.at(0.5e-3), Some(2.0));
        assert_eq!(tq.at(2e-3), Some(-0.5));
        assert_eq!(tq.at(2.5e-3), None);
        assert_eq!(tq.at(-1e-9), None);
    }

    /// Bad input names the file, line, column, value and rule.
    #[test]
    fn bad_traces_name_the_line_column_and_rule() {
        let e = |t: &str| Trace::from_csv("t.csv", t).unwrap_err().to_string();
        assert!(e("time_ms,angle\n0,1\n").contains("t.csv:1: column 2 `angle`: not a trace column"));
        assert!(e("position_deg,torque_nm\n0,1\n1,2\n").contains("no time column"));
        assert!(e("time_s,torque_nm\n0,1\n1,2\n").contains("no position column"));
        assert!(e(&COMMA.replace("1,0.36", "1,abc")).contains("t.csv:3: column 2 `position_deg` = \"abc\": not a finite number"));
        assert!(e(&COMMA.replace("\n2,", "\n0.5,")).contains("time stamps must increase"));
        assert!(e("time_s,time_ms,position_rad\n0,0,0\n").contains("both give Time"));
        assert!(e("time_s,position_rad\n0,0\n").contains("at least two samples"));
        assert!(e("# only a comment\n").contains("no header row"));
    }
}
