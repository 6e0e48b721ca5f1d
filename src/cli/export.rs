//! `ecocam export`: a law as a drive takes it, and the check that the law the
//! drive rebuilds keeps the design (`ecocam::export`).

use super::args::ExportArgs;
use super::out::{out, outln};
use super::single::load_case;
use ecocam::export::check::MultiCheck;
use ecocam::export::{segments, table, write, Check, Coarsest, Figures, Format, Frame, Interp, Side, Table, Target};
use ecocam::law::{MotionLaw, Profile};
use ecocam::machine::Machine;
use ecocam::multi::MultiAxis;
use ecocam::opt::limits::Limits;
use ecocam::{Error, Result};
use serde::Serialize;

/// Energy tolerance of the coarsest-table search when none is given [%].
pub const DEFAULT_MAX_ENERGY_LOSS_PCT: f64 = 0.1;

/// What `export` reports as JSON.
#[derive(Serialize)]
struct Report<'a> {
    case: &'a str,
    /// The file written, its format and rows.
    file: Option<String>,
    format: Option<Format>,
    rows: Option<usize>,
    frame: Frame,
    /// A check at one size: `designed`, `rebuilt`, `energy_change_pct`, `points` at the top.
    #[serde(flatten)]
    check: Option<Check>,
    /// The designed law, when no single check is reported.
    #[serde(skip_serializing_if = "Option::is_none")]
    designed_law: Option<Figures>,
    /// The searches, one per interpolation.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    coarsest: Vec<Coarsest>,
}

struct Subject {
    machine: Machine,
    profile: Profile,
    label: String,
    multi: Option<(MultiAxis, usize)>,
    phase_deg: f64,
}

/// The axis to export: a one-axis case, or `--axis` of a machine of several.
fn subject(a: &ExportArgs) -> Result<Subject> {
    let Some(mut m) = super::multi::multi_axis(a.case.machine.as_deref())? else {
        if let Some(name) = &a.axis {
            return Err(Error::input(format!("--axis {name}: applies to a machine file of several axes ([[axis]] tables)")));
        }
        let c = load_case(&a.case)?;
        return Ok(Subject { machine: c.machine, profile: c.profile, label: c.label, multi: None, phase_deg: a.phase_deg.unwrap_or(0.0) });
    };
    let names: Vec<&str> = m.axes.iter().map(|x| x.name.as_str()).collect();
    let Some(name) = &a.axis else {
        return Err(Error::input(format!("--axis: the machine has several axes ({}); name the one to export", names.join(", "))));
    };
    let Some(i) = m.axes.iter().position(|x| &x.name == name) else {
        return Err(Error::input(format!("--axis {name}: no such axis; the machine's axes are {}", names.join(", "))));
    };
    if let Some(r) = a.case.rpm {
        m = m.with_rpm(r)?;
    }
    if let Some(p) = &a.case.profile {
        m.axes[i].profile = Profile::from_file(p)?.with_rpm(m.master_rpm)?;
    }
    if let Some(s) = a.case.stroke_deg {
        m.axes[i].profile = m.axes[i].profile.clone().with_stroke(s)?;
    }
    let ax = &m.axes[i];
    let label = format!("axis `{name}` of machine {}", a.case.machine.as_ref().map_or(String::new(), |p| p.display().to_string()));
    let (machine, profile, phase) = (ax.machine.clone(), ax.profile.clone(), a.phase_deg.unwrap_or(ax.phase_deg));
    Ok(Subject { machine, profile, label, multi: Some((m, i)), phase_deg: phase })
}

fn parse_interp(s: &str) -> Result<Interp> {
    Interp::parse(s).ok_or_else(|| Error::input(format!("--check-interp {s}: unknown interpolation; use one of {}", Interp::NAMES)))
}

pub fn run(a: &ExportArgs) -> Result<()> {
    let format = a
        .format
        .as_deref()
        .map(|f| Format::parse(f).ok_or_else(|| Error::input(format!("--format {f}: unknown format; use one of {}", Format::NAMES))))
        .transpose()?;
    let interp = a.check_interp.as_deref().map(parse_interp).transpose()?;
    if let (Some(f), Some(i)) = (format, interp) {
        f.validate_interp(i)?;
    }
    if a.no_check && (interp.is_some() || a.max_energy_loss_pct.is_some()) {
        return Err(Error::input("--no-check: writes without re-simulating; drop --check-interp and --max-energy-loss-pct, or --no-check"));
    }
    if a.no_check && format.is_none() {
        return Err(Error::input("--no-check: without --format there is nothing to do"));
    }
    match (format, &a.out) {
        (Some(f), None) => return Err(Error::input(format!("--format {}: name the file to write with --out FILE", f.name()))),
        (None, Some(o)) => {
            return Err(Error::input(format!("--out {}: name the file's format with --format ({})", o.display(), Format::NAMES)))
        }
        _ => {}
    }
    if a.derivatives && format != Some(Format::Points) {
        return Err(Error::input("--derivatives: adds columns to --format points"));
    }
    let side = match a.slave_side.as_str() {
        "load" => Side::Load,
        "motor" => Side::Motor,
        s => {
            return Err(Error::input(format!(
                "--slave-side {s}: use load (the mechanism's shaft, as designed) or motor (times the gear ratio)"
            )))
        }
    };
    let sub = subject(a)?;
    let law = sub.profile.build()?;
    // Inputs are read: an output that is one of them, or that cannot be written, is refused now.
    if let Some(path) = &a.out {
        ecocam::files::ensure_writable_file(path)?;
    }
    if let Some(p) = a.phase_deg {
        // The cap of the machine file's phases and the profiles' angles.
        let cap = ecocam::law::profile::MAX_ANGLE_DEG;
        if !(p.is_finite() && p.abs() <= cap) {
            return Err(Error::input(format!("--phase-deg {p}: must be a finite number of master degrees in [-{cap}, {cap}]")));
        }
    }
    let frame = Frame {
        master_per_cycle: a.master_units,
        slave_scale: a.slave_scale,
        side,
        ratio: sub.machine.ratio(),
        phase_deg: ecocam::multi::wrap_phase(sub.phase_deg, law.cycle_deg),
    };
    frame.validate()?;
    let size = match (a.points, a.step_deg) {
        (Some(n), _) => Some(n),
        (None, Some(d)) => Some(table::intervals_of_step(&law, d, "--step-deg")?),
        (None, None) => None,
    };
    let flag = if a.points.is_some() { "--points" } else { "--step-deg" };
    if let Some(n) = size {
        if format == Some(Format::Segments) || interp == Some(Interp::Segments) {
            return Err(Error::input(format!(
                "{flag}: segments are the law's own pieces ({}), not a table of a chosen size",
                table::min_intervals(&law)
            )));
        }
        table::validate_intervals(&law, n, flag)?;
    }
    let tol = match a.max_energy_loss_pct {
        Some(p) if !(p.is_finite() && p >= 0.0) => {
            return Err(Error::input(format!("--max-energy-loss-pct {p}: must be a finite number >= 0")))
        }
        Some(p) => p,
        None => DEFAULT_MAX_ENERGY_LOSS_PCT,
    };
    let mut limits = Limits::of_machine(&sub.machine);
    a.limits.apply(&mut limits)?;
    let target = Target { machine: &sub.machine, law: &law, limits, frame, multi: sub.multi.as_ref().map(|(m, i)| (m, *i)) };
    // The interpolation to check: the one named, else the format's own.
    let interp = if a.no_check { None } else { interp.or(format.and_then(Format::interp)) };
    if format.is_some() && size.is_none() && format != Some(Format::Segments) && interp.is_none() {
        return Err(Error::input("--format points: give the table's size (--points N or --step-deg D), or --check-interp I to write the coarsest table that interpolation keeps"));
    }
    let designed = if interp.is_some() || format.is_none() { Some(target.designed()?) } else { None };
    let mut rep = Report { case: &sub.label, file: None, format, rows: None, frame, check: None, designed_law: None, coarsest: vec![] };
    let mut failure: Option<String> = None;
    // The file's text at `n` table intervals (any for segments) and its rows.
    let render = |f: Format, n: usize| -> Result<(String, usize)> {
        if f == Format::Segments {
            let p = segments::pieces(&law, &frame)?;
            return Ok((write::segments_csv(&p, &frame)?, p.len()));
        }
        let t = Table::sample(&law, n, frame.phase_deg);
        let table_interp = interp.or(f.interp()).unwrap_or(Interp::Linear);
        let title = format!("ecocam export: {}, {n} intervals over {}° master at {} rpm", sub.label, law.cycle_deg, sub.profile.master_rpm);
        let text = match f {
            Format::Points => write::points_csv(&t, &frame, a.derivatives)?,
            Format::IecSt => write::iec_st(&t, &frame, table_interp, &a.name, &title)?,
            Format::Kas => write::kas_csv(&t, &frame)?,
            Format::Rockwell => write::rockwell_csv(&t, &frame, table_interp)?,
            Format::Segments => unreachable!(),
        };
        Ok((text, n + 1))
    };
    // The file to write, made before its check: the check reads it back.
    let writing = format.filter(|_| a.out.is_some());
    let mut written: Option<(String, usize)> = None;
    match (interp, size) {
        (Some(i), n) if i == Interp::Segments || n.is_some() => {
            let n = n.unwrap_or(0);
            let c = match writing {
                Some(f) => {
                    let (text, rows) = render(f, n)?;
                    let c = target.check_written(i, f, &text, n, designed.as_ref().expect("designed"))?;
                    written = Some((text, rows));
                    c
                }
                None => target.check(i, n, designed.as_ref().expect("designed"))?,
            };
            failure = verdict(&c, a.max_energy_loss_pct);
            rep.check = Some(c);
        }
        (Some(i), _) => {
            let c = target.coarsest(i, tol, designed.as_ref().expect("designed"))?;
            if c.points.is_none() {
                failure = Some(no_table(&c));
            }
            rep.check = c.check.clone();
            // The coarsest size found, checked again as the file written reads back.
            if let (Some(f), Some(n)) = (writing, c.points) {
                let (text, rows) = render(f, n)?;
                let back = target.check_written(i, f, &text, n, designed.as_ref().expect("designed"))?;
                failure = verdict(&back, Some(tol));
                rep.check = Some(back);
                written = Some((text, rows));
            }
            rep.coarsest.push(c);
        }
        (None, _) if format.is_none() => {
            let d = designed.clone().expect("designed");
            for i in Interp::TABLES {
                let c = target.coarsest(i, tol, &d)?;
                if c.points.is_none() {
                    failure.get_or_insert_with(|| no_table(&c));
                }
                rep.coarsest.push(c);
            }
            if law.pieces().is_ok() {
                rep.coarsest.push(target.coarsest(Interp::Segments, tol, &d)?);
            }
            rep.designed_law = Some(d);
        }
        (None, _) => {}
    }
    // The table written is the one checked: the size given, or the coarsest found.
    if let (Some(f), Some(path)) = (format, &a.out) {
        let (text, rows) = match written {
            Some(w) => w,
            None => match (f, size) {
                (Format::Segments, _) => render(f, 0)?,
                (_, Some(n)) => render(f, n)?,
                (_, None) => return Err(Error::Infeasible(failure.unwrap_or_else(|| "no table size to write".into()))),
            },
        };
        ecocam::report::write_file(path, &text)?;
        rep.file = Some(path.display().to_string());
        rep.rows = Some(rows);
    }
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&rep).expect("json"));
    } else {
        out!("{}", text(&rep, &law));
    }
    match failure {
        Some(why) => Err(Error::Infeasible(why)),
        None => Ok(()),
    }
}

/// Why a check at a given size is not a success, if it is not.
fn verdict(c: &Check, tol: Option<f64>) -> Option<String> {
    if !c.rebuilt.feasible {
        return Some(format!(
            "the law the drive rebuilds ({}, {} intervals) breaks {}",
            c.interp.name(),
            c.points,
            c.rebuilt.violations.join("; ")
        ));
    }
    match tol {
        Some(p) if c.energy_change_pct.abs() > p => Some(format!(
            "the law the drive rebuilds ({}, {} intervals) costs {:+.3} % of the designed energy, beyond --max-energy-loss-pct {p}",
            c.interp.name(),
            c.points,
            c.energy_change_pct
        )),
        _ => None,
    }
}

fn no_table(c: &Coarsest) -> String {
    format!(
        "no {} table up to {} intervals keeps the law within ±{} % of its energy and every limit",
        c.interp.name(),
        c.cap,
        c.max_energy_loss_pct
    )
}

/// A change in percent, signed, without a minus sign on a rounded zero.
fn pct(x: f64) -> String {
    let s = format!("{x:+.3} %");
    if s == "-0.000 %" {
        "+0.000 %".into()
    } else {
        s
    }
}

fn figures_rows(d: &Figures, r: &Figures) -> String {
    let ok = |f: &Figures| if f.feasible { "hold" } else { "BROKEN" };
    let mut s = String::new();
    s += &format!("  {:<20} {:>14} {:>14}\n", "", "designed", "rebuilt");
    s += &format!(
        "  {:<20} {:>12.4} J {:>12.4} J   ({})\n",
        "mains energy",
        d.energy_j,
        r.energy_j,
        pct(100.0 * (r.energy_j - d.energy_j) / d.energy_j)
    );
    s += &format!("  {:<20} {:>10.3} N m {:>10.3} N m\n", "peak torque", d.peak_torque_nm, r.peak_torque_nm);
    s += &format!("  {:<20} {:>10.5} rad {:>10.5} rad\n", "max tracking error", d.max_tracking_rad, r.max_tracking_rad);
    s += &format!("  {:<20} {:>10.3} N m {:>10.3} N m\n", "RMS torque", d.rms_torque_nm, r.rms_torque_nm);
    s += &format!("  {:<20} {:>14} {:>14}\n", "limits", ok(d), ok(r));
    for (who, f) in [("designed", d), ("rebuilt", r)] {
        for v in &f.violations {
            s += &format!("    {who} breaks: {v}\n");
        }
    }
    s
}

fn multi_rows(m: &MultiCheck) -> String {
    format!(
        "  machine, common bus: {:.4} J designed, {:.4} J rebuilt ({}); brake {} / {} J; peak mains power {:.0} / {:.0} W\n",
        m.designed_energy_j,
        m.rebuilt_energy_j,
        pct(m.energy_change_pct),
        ecocam::report::fixed(m.designed_brake_j, 3),
        ecocam::report::fixed(m.rebuilt_brake_j, 3),
        m.designed_peak_grid_power_w,
        m.rebuilt_peak_grid_power_w
    )
}

fn text(rep: &Report, law: &MotionLaw) -> String {
    let mut s = format!("ecocam export: {}\n", rep.case);
    if rep.frame.phase_deg != 0.0 || rep.frame.side == Side::Motor {
        s += &format!(
            "  phase {}° master, slave {}{}\n",
            rep.frame.phase_deg,
            if rep.frame.side == Side::Motor { "on the motor shaft (gear ratio " } else { "on the mechanism's shaft" },
            if rep.frame.side == Side::Motor { format!("{})", rep.frame.ratio) } else { String::new() }
        );
    }
    if let (Some(c), true) = (&rep.check, rep.coarsest.len() <= 1) {
        match c.step_deg {
            Some(step) => {
                s += &format!(
                    "  table of {} intervals ({} rows), step {step:.6}° master, rebuilt by {} interpolation\n",
                    c.points,
                    c.points + 1,
                    c.interp.name()
                )
            }
            None => s += &format!("  the law's own {} polynomial pieces\n", c.points),
        }
        s += &figures_rows(&c.designed, &c.rebuilt);
        if let Some(m) = &c.machine {
            s += &multi_rows(m);
        }
    }
    if !rep.coarsest.is_empty() {
        let d = rep.designed_law.as_ref().or(rep.check.as_ref().map(|c| &c.designed));
        let tol = rep.coarsest[0].max_energy_loss_pct;
        s += &format!(
            "coarsest table within ±{tol} % of the designed {} and every limit (16 sizes per octave from the law's {} intervals; a size counts when every size up to twice it holds too):\n",
            d.map_or(String::new(), |d| format!("{:.4} J", d.energy_j)),
            table::min_intervals(law)
        );
        s += &format!("  {:<14} {:>10} {:>12} {:>14} {:>10}\n", "interpolation", "intervals", "step [deg]", "energy", "change");
        for c in &rep.coarsest {
            match (&c.points, &c.check) {
                (Some(n), Some(k)) => {
                    let step = k.step_deg.map_or("(pieces)".to_string(), |d| format!("{d:.5}"));
                    s += &format!(
                        "  {:<14} {:>10} {:>12} {:>12.4} J {:>11}\n",
                        c.interp.name(),
                        n,
                        step,
                        k.rebuilt.energy_j,
                        pct(k.energy_change_pct)
                    )
                }
                _ => s += &format!("  {:<14} none up to {} intervals\n", c.interp.name(), c.cap),
            }
        }
    }
    if let Some(f) = &rep.file {
        s += &format!("wrote {f} ({}, {} rows)\n", rep.format.map_or("", Format::name), rep.rows.unwrap_or(0));
    }
    s
}
