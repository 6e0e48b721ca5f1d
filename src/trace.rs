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
        // Each column's (row, value): an empty cell is a channel not sampled
        // at that time stamp (channels of other sample times in one file).
        let mut data: Vec<Vec<(usize, f64)>> = vec![vec![]; cols.len()];
        let mut rows = 0;
        for (ln, line) in lines {
            let cells: Vec<&str> = line.split(sep).collect();
            if cells.len() != cols.len() {
                return Err(Error::input(format!("{file}:{ln}: {} values, the header names {} columns", cells.len(), cols.len())));
            }
            for (j, c) in cells.iter().enumerate() {
                let s = c.trim();
                if s.is_empty() && j != ti {
                    continue;
                }
                let s = if sep == ';' { s.replace(',', ".") } else { s.to_string() };
                let v: f64 = s.parse().ok().filter(|v: &f64| v.is_finite()).ok_or_else(|| {
                    Error::input(format!("{file}:{ln}: column {} `{}` = {:?}: not a finite number", j + 1, cols[j].2, c.trim()))
                })?;
                data[j].push((rows, v * cols[j].1));
            }
            rows += 1;
        }
        let t: Vec<f64> = data[ti].iter().map(|x| x.1).collect();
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
        let mut channels = vec![];
        for (j, (role, _, name)) in cols.iter().enumerate().filter(|(j, _)| *j != ti) {
            if data[j].len() < 2 {
                return Err(Error::input(format!(
                    "{file}: column {} `{name}` has {} values: a channel needs at least two samples",
                    j + 1,
                    data[j].len()
                )));
            }
            channels.push(Channel {
                role: *role,
                name: name.clone(),
                t_s: data[j].iter().map(|(r, _)| t[*r]).collect(),
                v: data[j].iter().map(|(_, v)| *v).collect(),
            });
        }
        Ok(Trace { file: file.to_string(), channels })
    }
}

impl Role {
    /// The generic CSV's column name of this role in SI (`COLUMNS`).
    pub fn si_column(self) -> &'static str {
        COLUMNS.iter().find(|(_, r, f)| *r == self && *f == 1.0).map(|c| c.0).unwrap_or("time_s")
    }
}

impl Trace {
    /// The trace as the generic CSV that `from_csv` reads: one `time_s`
    /// column over the union of the channels' time stamps, each channel in
    /// SI, an empty cell where a channel has no sample at that stamp.
    pub fn to_csv(&self) -> String {
        let mut stamps: Vec<f64> = self.channels.iter().flat_map(|c| c.t_s.iter().copied()).collect();
        stamps.sort_by(f64::total_cmp);
        stamps.dedup();
        let mut s = String::from("time_s");
        for c in &self.channels {
            s += ",";
            s += c.role.si_column();
        }
        s += "\n";
        let mut next = vec![0usize; self.channels.len()];
        for t in stamps {
            s += &format!("{t:.9}");
            for (c, k) in self.channels.iter().zip(next.iter_mut()) {
                s += ",";
                if *k < c.t_s.len() && c.t_s[*k] == t {
                    s += &format!("{:.9e}", c.v[*k]);
                    *k += 1;
                }
            }
            s += "\n";
        }
        s
    }
}

/// A TwinCAT Scope unit (the `Unit` row: `° (Degree)`, `Nm (Newton meter)`,
/// …, or a `:UNIT` given by the user) as the role it measures and its factor to SI.
pub fn unit_of(unit: &str) -> Option<(Role, f64)> {
    let u = unit.split(" (").next().unwrap_or(unit).trim();
    let d = std::f64::consts::PI / 180.0;
    Some(match u {
        "rad" => (Role::Position, 1.0),
        "°" | "deg" | "Degree" => (Role::Position, d),
        "rev" => (Role::Position, 2.0 * std::f64::consts::PI),
        "rad/s" => (Role::Velocity, 1.0),
        "rpm" | "1/min" => (Role::Velocity, 2.0 * std::f64::consts::PI / 60.0),
        "°/s" | "deg/s" => (Role::Velocity, d),
        "Nm" | "N m" => (Role::Torque, 1.0),
        "A" => (Role::Iq, 1.0),
        "V" => (Role::Vq, 1.0),
        _ => return None,
    })
}

/// The header of a TwinCAT Scope export: its separator, lines, where the
/// channel block ends, and each channel's `Name`, `SymbolName` and `Unit`.
pub struct TwinCat<'a> {
    /// The separator (the character after the first `Name`).
    pub sep: char,
    /// The file's lines.
    pub lines: Vec<&'a str>,
    /// The blank line after the channel block.
    pub end: usize,
    /// Each channel's `Name`.
    pub names: Vec<String>,
    /// Each channel's `SymbolName` (empty where the export has none).
    pub symbols: Vec<String>,
    /// Each channel's `Unit` (empty where the export has none).
    pub units: Vec<String>,
    /// Each channel's (time column, value column) in the data rows.
    pub columns: Vec<(usize, usize)>,
}

impl<'a> TwinCat<'a> {
    /// Whether `text` is a TwinCAT Scope export (its first row is `Name` and a separator).
    pub fn is_one(text: &str) -> bool {
        let t = text.strip_prefix('\u{feff}').unwrap_or(text);
        t.strip_prefix("Name").and_then(|r| r.chars().next()).is_some_and(|c| matches!(c, '\t' | ' ' | ':' | ';' | ','))
    }

    /// Read the header of a TwinCAT Scope export.
    pub fn header(file: &str, text: &'a str) -> Result<TwinCat<'a>> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let lines: Vec<&str> = text.lines().map(|l| l.trim_end_matches('\r')).collect();
        let sep = lines.first().and_then(|l| l.strip_prefix("Name")).and_then(|r| r.chars().next()).ok_or_else(|| {
            Error::input(format!("{file}: not a TwinCAT Scope export: its first row is not `Name` and the export's name"))
        })?;
        // The channel block: the rows from the second `Name` row to the next blank line.
        let start = lines
            .iter()
            .enumerate()
            .skip(1)
            .find(|(_, l)| l.starts_with(&format!("Name{sep}")))
            .map(|(i, _)| i)
            .ok_or_else(|| Error::input(format!("{file}: no channel block (a `Name` row after the export's header)")))?;
        let end = (start..lines.len())
            .find(|&i| lines[i].trim().is_empty())
            .ok_or_else(|| Error::input(format!("{file}: no data after the channel block")))?;
        // The `Name` row lays out the columns: each `Name` cell starts a group
        // of channels sharing one time column ("exclude double timestamp"; a
        // group of one otherwise), and every key row repeats that layout.
        let cells = |key: &str| -> Option<Vec<String>> {
            let l = lines[start..end].iter().find(|l| l.starts_with(&format!("{key}{sep}")))?;
            let mut c: Vec<String> = l.split(sep).map(|x| x.trim().to_string()).collect();
            if sep == ' ' && key == "Unit" {
                // "° (Degree)" is one unit: join a "(…)" to the unit before it.
                let mut joined: Vec<String> = vec![];
                for x in c {
                    match joined.last_mut() {
                        Some(p) if p.matches('(').count() > p.matches(')').count() => *p = format!("{p} {x}"),
                        Some(p) if x.starts_with('(') && p != "Unit" && !p.ends_with(')') => *p = format!("{p} {x}"),
                        _ => joined.push(x),
                    }
                }
                c = joined;
            }
            Some(c)
        };
        let name_row = cells("Name").unwrap_or_default();
        let (mut names, mut columns) = (vec![], vec![]);
        let mut time_col = 0;
        for (i, c) in name_row.iter().enumerate() {
            if c == "Name" {
                time_col = i;
            } else if !c.is_empty() {
                names.push(c.clone());
                columns.push((time_col, i));
            }
        }
        let pick = |row: Option<Vec<String>>| -> Vec<String> {
            columns.iter().map(|(_, i)| row.as_ref().and_then(|r| r.get(*i).cloned()).unwrap_or_default()).collect()
        };
        let symbols = pick(cells("SymbolName"));
        let units = pick(cells("Unit"));
        Ok(TwinCat { sep, lines, end, names, symbols, units, columns })
    }

    /// The one channel whose unit is of `role`, where exactly one is.
    pub fn by_unit(&self, role: Role) -> Option<String> {
        let hits: Vec<usize> = (0..self.names.len()).filter(|&k| unit_of(&self.units[k]).is_some_and(|(r, _)| r == role)).collect();
        match hits.as_slice() {
            [k] => Some(self.names[*k].clone()),
            _ => None,
        }
    }
}

impl Trace {
    /// Read a TwinCAT Scope View CSV export: key/value header rows, a block
    /// of channel rows (`Name`, `SymbolName`, `SampleTime[ms]`, `Unit`, … one
    /// key and value per channel), then data rows of (time [ms], value)
    /// pairs, one pair per channel, each channel on its own time stamps and
    /// ending at its own row. The separator is the one after the first
    /// `Name`; a decimal comma is read where the separator is not a comma.
    /// `picks`: each role and the channel's `Name` or `SymbolName`, with an
    /// optional unit overriding the `Unit` row. Values are taken as the
    /// Scope exports them (its scale factors already applied).
    pub fn from_twincat(file: &str, text: &str, picks: &[(Role, String, Option<String>)]) -> Result<Trace> {
        let h = TwinCat::header(file, text)?;
        let (sep, lines, end) = (h.sep, &h.lines, h.end);
        let num = |c: &str| -> Option<f64> {
            let c = c.trim();
            let c = if sep != ',' { c.replace(',', ".") } else { c.to_string() };
            c.parse::<f64>().ok().filter(|v| v.is_finite())
        };
        let (names, symbols, units) = (&h.names, &h.symbols, &h.units);
        let n = names.len();
        let mut channels = vec![];
        for (role, want, unit) in picks {
            let hits: Vec<usize> = (0..n).filter(|&k| &names[k] == want || symbols.get(k).is_some_and(|s| s == want)).collect();
            let k = match hits.as_slice() {
                [k] => *k,
                [] => return Err(Error::input(format!("{file}: no channel named `{want}` (its channels: {})", names.join(", ")))),
                many => {
                    return Err(Error::input(format!(
                        "{file}: `{want}` names {} channels ({}): pick one by a name no other channel has",
                        many.len(),
                        many.iter()
                            .map(|k| format!("column {} `{}`, SymbolName `{}`", h.columns[*k].1 + 1, names[*k], symbols[*k]))
                            .collect::<Vec<_>>()
                            .join("; ")
                    )))
                }
            };
            let u = unit.clone().unwrap_or_else(|| units.get(k).cloned().unwrap_or_default());
            let factor = match unit_of(&u) {
                Some((r, f)) if r == *role || matches!((r, role), (Role::Iq, Role::CurrentRms | Role::Id) | (Role::Vq, Role::Vd)) => f,
                Some((r, _)) => return Err(Error::input(format!("{file}: channel `{want}` is in {u}, a unit of {r:?}, not of {role:?}"))),
                None => {
                    return Err(Error::input(format!(
                    "{file}: channel `{want}`: unit {u:?} is not one of rad, deg, rev, rad/s, rpm, deg/s, Nm, A, V; give it as `NAME:UNIT`"
                )))
                }
            };
            let (mut t_s, mut v) = (vec![], vec![]);
            for (ln, l) in lines.iter().enumerate().skip(end + 1) {
                if l.trim().is_empty() || l.trim() == "EOF" {
                    continue;
                }
                let cells: Vec<&str> = l.split(sep).collect();
                let (ct, cv) = h.columns[k];
                let (tc, vc) = (cells.get(ct).copied().unwrap_or(""), cells.get(cv).copied().unwrap_or(""));
                if tc.trim().is_empty() && vc.trim().is_empty() {
                    continue; // this channel has ended
                }
                let (Some(t), Some(x)) = (num(tc), num(vc)) else {
                    return Err(Error::input(format!("{file}:{}: channel `{want}`: ({tc:?}, {vc:?}) is not a time and a value", ln + 1)));
                };
                if t_s.last().is_some_and(|p| t * 1e-3 <= *p) {
                    return Err(Error::input(format!("{file}:{}: channel `{want}`: time {t} ms does not increase", ln + 1)));
                }
                t_s.push(t * 1e-3);
                v.push(x * factor);
            }
            if t_s.len() < 2 {
                return Err(Error::input(format!("{file}: channel `{want}` has {} samples: at least two are needed", t_s.len())));
            }
            channels.push(Channel { role: *role, name: want.clone(), t_s, v });
        }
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

    /// A TwinCAT Scope export of the shape Scope View writes (tab separated,
    /// decimal comma, CRLF, a 1 ms and a 0.2 ms channel ending at different
    /// rows): each channel on its own time stamps, in SI by its `Unit` row.
    #[test]
    fn a_twincat_scope_export_gives_each_channel_its_own_time_stamps() {
        let text = "Name\tpress\r\nFile\tC:\\scope.csv\r\nStarttime of export\t1\tMontag\t15:56:24.376\r\n\r\n\r\n\
Name\tAxis position\tName\tMotor torque\r\nSymbolComment\t\tSymbolComment\t\r\nData-Type\tREAL64\tData-Type\tREAL32\r\n\
SampleTime[ms]\t1\tSampleTime[ms]\t0,2\r\nSymbolName\tMAIN.fPos\tSymbolName\tMAIN.fTorque\r\nUnit\t° (Degree)\tUnit\tNm (Newton meter)\r\n\
ScaleFactor\t1\tScaleFactor\t1\r\n\r\n0\t0\t0\t1,5\r\n1\t0,5\t0,2\t1,6\r\n2\t1\t0,4\t1,7\r\n\t\t0,6\t1,8\r\n";
        let picks = vec![(Role::Position, "MAIN.fPos".to_string(), None), (Role::Torque, "Motor torque".to_string(), None)];
        let t = Trace::from_twincat("scope.csv", text, &picks).unwrap();
        let p = t.channel(Role::Position).unwrap();
        assert_eq!(p.t_s, vec![0.0, 1e-3, 2e-3]);
        assert!((p.v[2] - 1f64.to_radians()).abs() < 1e-15);
        let m = t.channel(Role::Torque).unwrap();
        assert_eq!(m.v, vec![1.5, 1.6, 1.7, 1.8]);
        assert!((m.t_s[3] - 0.6e-3).abs() < 1e-15, "the 0.2 ms channel runs on past the 1 ms one");
        // Joined on time stamps: the torque at the position's sample times.
        assert!((m.at(p.t_s[0]).unwrap() - 1.5).abs() < 1e-12);
        let e = Trace::from_twincat("scope.csv", text, &[(Role::Torque, "MAIN.fPos".into(), None)]).unwrap_err().to_string();
        assert!(e.contains("a unit of Position, not of Torque"), "{e}");
        let e = Trace::from_twincat("scope.csv", text, &[(Role::Torque, "speed".into(), None)]).unwrap_err().to_string();
        assert!(e.contains("no channel named `speed`"), "{e}");
    }

    /// The layouts of TwinCAT Scope exports: channels sharing one time
    /// column ("exclude double timestamp"), each separator Scope offers (a
    /// comma separator meets the decimal comma of `SampleTime[ms]` and the
    /// comma of the export's date; a space separator splits `° (Degree)`),
    /// sorted channels, the `EOF` tag: each channel read by its own time column.
    #[test]
    fn every_twincat_layout_and_separator_reads_each_channel_on_its_own_time_column() {
        // Group 1: position and torque on one 1 ms time column; group 2: a 0.5 ms current.
        let grouped = |sep: &str| {
            let r = |cells: &[&str]| cells.join(sep) + "\r\n";
            let mut s = r(&["Name", "scope", ""]);
            s += &r(&["Starttime of export", "1329", "Montag, 2. Mai 2022", "15:56:24.376"]);
            s += "\r\n";
            s += &r(&["Name", "pos", "tq", "Name", "cur"]);
            s += &r(&["SampleTime[ms]", "1", "1", "SampleTime[ms]", "0,5"]);
            s += &r(&["SymbolName", "MAIN.fPos", "MAIN.fTq", "SymbolName", "MAIN.fCur"]);
            s += &r(&["Unit", "° (Degree)", "Nm (Newton meter)", "Unit", "A (Ampere)"]);
            s += &r(&["Unit ScaleFactor", "1", "1", "Unit ScaleFactor", "1"]);
            s += "\r\n";
            let dec = |x: &str| if sep == "," { x.to_string() } else { x.replace('.', ",") };
            s += &r(&["0", "0", "1.5", "0", "2"].map(dec).iter().map(String::as_str).collect::<Vec<_>>());
            s += &r(&["1", "0.5", "1.6", "0.5", "2.5"].map(dec).iter().map(String::as_str).collect::<Vec<_>>());
            s += &r(&["", "", "", "1", "3"]);
            s += "EOF\r\n";
            s
        };
        let picks = vec![
            (Role::Position, "MAIN.fPos".to_string(), None),
            (Role::Torque, "tq".to_string(), None),
            (Role::Iq, "MAIN.fCur".to_string(), None),
        ];
        for sep in ["\t", ",", ";", ":", " "] {
            let text = grouped(sep);
            let t = Trace::from_twincat("s.csv", &text, &picks).unwrap_or_else(|e| panic!("separator {sep:?}: {e}"));
            let p = t.channel(Role::Position).unwrap();
            assert_eq!(p.t_s, vec![0.0, 1e-3], "separator {sep:?}");
            assert!((p.v[1] - 0.5f64.to_radians()).abs() < 1e-15, "separator {sep:?}: the ° unit");
            assert_eq!(t.channel(Role::Torque).unwrap().v, vec![1.5, 1.6], "separator {sep:?}");
            let c = t.channel(Role::Iq).unwrap();
            assert_eq!((c.t_s.clone(), c.v.clone()), (vec![0.0, 0.5e-3, 1e-3], vec![2.0, 2.5, 3.0]), "separator {sep:?}");
            let h = TwinCat::header("s.csv", &text).unwrap();
            assert_eq!(h.by_unit(Role::Position).as_deref(), Some("pos"), "separator {sep:?}");
        }
        // A name two channels share is refused, naming both.
        let text = grouped("\t").replace("MAIN.fTq", "MAIN.fPos");
        let e = Trace::from_twincat("s.csv", &text, &[(Role::Position, "MAIN.fPos".into(), None)]).unwrap_err().to_string();
        assert!(e.contains("names 2 channels") && e.contains("`pos`") && e.contains("`tq`"), "{e}");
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
