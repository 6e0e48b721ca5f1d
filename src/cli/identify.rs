//! `ecocam identify`: traces in, a fitted machine file out (docs/identify.md).

use super::args::IdentifyArgs;
use super::out::{diag, outln};
use ecocam::identify::fitted::REFERENCE_MACHINE_TOML;
use ecocam::identify::{identify, replay, Parts, Settings};
use ecocam::law::Profile;
use ecocam::machine::Machine;
use ecocam::report::identify::{inertia_figure, torque_figure, IdentifyReport, TraceReport};
use ecocam::trace::{Role, Trace, TwinCat};
use ecocam::{files, report, Error, Result};
use std::path::{Path, PathBuf};

/// `--column ROLE=NAME[:UNIT]` as (role, name, unit).
fn column(s: &str) -> Result<(Role, String, Option<String>)> {
    let (role, rest) = s.split_once('=').ok_or_else(|| Error::input(format!("--column {s}: give ROLE=NAME[:UNIT]")))?;
    let role = match role.trim() {
        "position" => Role::Position,
        "velocity" => Role::Velocity,
        "torque" => Role::Torque,
        "iq" => Role::Iq,
        "current" => Role::CurrentRms,
        "id" => Role::Id,
        "vd" => Role::Vd,
        "vq" => Role::Vq,
        other => {
            return Err(Error::input(format!(
                "--column {s}: `{other}` is not a role; use position, velocity, torque, iq, current, id, vd or vq"
            )))
        }
    };
    // A unit only where the part after the last ':' is one (else the colon is the name's).
    let (name, unit) = match rest.rsplit_once(':') {
        Some((n, u)) if ecocam::trace::unit_of(u).is_some() => (n.to_string(), Some(u.to_string())),
        _ => (rest.to_string(), None),
    };
    if name.trim().is_empty() {
        return Err(Error::input(format!("--column {s}: no channel name after `=`")));
    }
    Ok((role, name, unit))
}

/// Read one trace file: a TwinCAT export by its first row, else the generic CSV.
fn read_trace(path: &Path, picks: &[(Role, String, Option<String>)]) -> Result<Trace> {
    let text = ecocam::config::read(path)?;
    let file = path.display().to_string();
    if !TwinCat::is_one(&text) {
        if let Some(p) = picks.first() {
            return Err(Error::input(format!(
                "--column {:?}={}: {file} is a generic CSV, whose columns are named by their units (time_s, position_rad, …); --column picks TwinCAT Scope channels",
                p.0, p.1
            )));
        }
        return Trace::from_csv(&file, &text);
    }
    let h = TwinCat::header(&file, &text)?;
    let mut picks = picks.to_vec();
    for role in [Role::Position, Role::Torque] {
        let given = picks.iter().any(|p| p.0 == role || (role == Role::Torque && matches!(p.0, Role::Iq | Role::CurrentRms)));
        if !given {
            match h.by_unit(role) {
                Some(name) => picks.push((role, name, None)),
                None => {
                    return Err(Error::input(format!(
                        "{file}: which channel is the {}? Pick it with --column {}=NAME (its channels: {})",
                        if role == Role::Position { "position" } else { "torque (or current)" },
                        if role == Role::Position { "position" } else { "torque" },
                        h.names.join(", ")
                    )))
                }
            }
        }
    }
    Trace::from_twincat(&file, &text, &picks)
}

pub fn run(a: &IdentifyArgs) -> Result<()> {
    let settings = Settings {
        load_side: a.load_side,
        fit: a.fit.as_deref().map(Parts::parse).transpose()?,
        window_s: match a.window_ms {
            Some(w) if !(w > 0.0 && w.is_finite()) => {
                return Err(Error::input(format!("--window-ms {w}: must be a positive number of ms")))
            }
            w => w.map(|w| w * 1e-3),
        },
        terms: a.terms,
    };
    let picks: Vec<_> = a.columns.iter().map(|c| column(c)).collect::<Result<_>>()?;
    // Where the results go, checked before anything is computed.
    let stem = a.out.file_stem().map_or("fitted".into(), |s| s.to_string_lossy().into_owned());
    let table_name = format!("{stem}-mechanism.csv");
    let table_path: PathBuf = a.out.with_file_name(&table_name);
    files::ensure_writable_file(&a.out)?;
    files::ensure_writable_file(&table_path)?;
    if let Some(d) = &a.plots {
        files::ensure_writable_folder(d)?;
    }
    let (nominal, nominal_text, nominal_name) = match &a.machine {
        Some(p) => {
            // Read once: the text is both the machine and the fitted file's start.
            let text = ecocam::config::read(p)?;
            let name = p.display().to_string();
            if ecocam::multi::is_multi_axis(&text) {
                return Err(Error::input(format!(
                    "--machine {name}: a machine of several axes; identify one axis at a time with its own machine file"
                )));
            }
            let m = Machine::from_toml(ecocam::config::Source { file: &name, text: &text }, p.parent())?;
            (m, text, name)
        }
        None => (Machine::reference(), REFERENCE_MACHINE_TOML.to_string(), "reference".to_string()),
    };
    let profile = a.profile.as_ref().map(|p| Profile::from_file(p)).transpose()?;
    let traces: Vec<Trace> = a.traces.iter().map(|p| read_trace(p, &picks)).collect::<Result<_>>()?;
    let fit = identify(&nominal, &traces, &settings)?;
    // Written, then read back as every command reads it.
    let table = fit.table_csv()?;
    let toml = fit.machine_toml(&nominal_text, &nominal_name, &table_name)?;
    report::write_file(&table_path, &table)?;
    report::write_file(&a.out, &toml)?;
    let fitted = Machine::from_file(&a.out)?;
    let mut reports = vec![];
    for (tr, tf) in traces.iter().zip(&fit.traces) {
        let rep = match (&profile, tf.period_s) {
            (Some(p), Some(period)) => Some(replay::replay(&nominal, &fitted, tr, p, period, a.load_side)?),
            (Some(_), None) => {
                diag!("ecocam: {}: under 1.5 cycles, so no master speed is found and the law is not replayed on it", tr.file);
                None
            }
            _ => None,
        };
        reports.push(TraceReport { fit: tf, replay: rep });
    }
    let [lo, hi] = fit.range_rad;
    let out_name = a.out.display().to_string();
    let table_shown = table_path.display().to_string();
    let rep = IdentifyReport {
        nominal: &nominal_name,
        fitted: &out_name,
        table: &table_shown,
        fit: fit.parts,
        parameters: &fit.parameters,
        residual_rms_nm: fit.residual_rms_nm,
        r2: fit.r2,
        identified_range_deg: [lo.to_degrees(), hi.to_degrees()],
        traces: reports,
        blind: &fit.blind,
        notes: &fit.notes,
    };
    if let Some(d) = &a.plots {
        report::write_file(&d.join("torque_fit.svg"), &torque_figure(&fit).render())?;
        report::write_file(&d.join("inertia.svg"), &inertia_figure(&fit).render())?;
    }
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&rep).expect("json"));
    } else {
        super::out::out!("{}", rep.text());
        outln!("wrote {} and {}", a.out.display(), table_path.display());
        if let Some(d) = &a.plots {
            outln!("wrote {} and {}", d.join("torque_fit.svg").display(), d.join("inertia.svg").display());
        }
    }
    for b in &fit.blind {
        diag!("ecocam: not determined: {}", b.words);
    }
    Ok(())
}
