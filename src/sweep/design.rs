//! Design axes of a sweep: any numeric key of the machine file by its dotted
//! path (`gear.ratio`, `bus.capacitance_uf`, …), and motors from a catalogue.
//! A design is one value of every design axis; its machine is the sweep's
//! machine file with those values written in and read again by the machine
//! loader, so a design obeys exactly the rules a machine file does. On a
//! machine of several axes the paths reach its own keys (`bus.capacitance_uf`,
//! `axis.<name>.phase_deg`) and each axis's machine file
//! (`axis.<name>.gear.ratio`, `axis.<name>.motor`).

use crate::config::{read, Source};
use crate::error::{Error, Result};
use crate::machine::file::MotorFile;
use crate::machine::Machine;
use crate::multi::MultiAxis;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One design: axis → value (numbers, or a motor's name), in axis order.
pub type Design = serde_json::Map<String, serde_json::Value>;

/// The name of the motor axis.
pub const MOTOR_AXIS: &str = "motor";

/// The machine file of the embedded reference machine (the default of a
/// design sweep without `machine`).
pub const REFERENCE_MACHINE_TOML: &str = include_str!("../../sweeps/reference/machine.toml");

/// One design axis.
#[derive(Clone, Debug, PartialEq)]
pub enum DesignAxis {
    /// A numeric machine-file key by its dotted path, and its values.
    Key {
        /// `section.key` of the machine file.
        path: String,
        /// Values, in the file's units of that key.
        values: Vec<f64>,
    },
    /// Motors of a catalogue, by name.
    Motor {
        /// `motor`, or `axis.<name>.motor` on a machine of several axes.
        key: String,
        /// The names, in catalogue order or the file's.
        names: Vec<String>,
    },
}

impl DesignAxis {
    /// The axis name (`gear.ratio`, `motor`).
    pub fn name(&self) -> &str {
        match self {
            DesignAxis::Key { path, .. } => path,
            DesignAxis::Motor { key, .. } => key,
        }
    }
    fn len(&self) -> usize {
        match self {
            DesignAxis::Key { values, .. } => values.len(),
            DesignAxis::Motor { names, .. } => names.len(),
        }
    }
    fn value(&self, k: usize) -> serde_json::Value {
        match self {
            DesignAxis::Key { values, .. } => serde_json::json!(values[k]),
            DesignAxis::Motor { names, .. } => serde_json::json!(names[k]),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CatalogueFile {
    #[allow(dead_code)]
    notes: Option<String>,
    motor: Vec<MotorFile>,
}

/// A motor catalogue: `[[motor]]` entries, each a `name` and the `[motor]` keys
/// of a machine file.
#[derive(Clone, Debug, PartialEq)]
pub struct Catalogue {
    /// The file, for messages.
    pub file: String,
    /// Entry names, in file order.
    pub names: Vec<String>,
    /// Each entry's keys (without `name`), as they replace a machine's `[motor]`.
    pub tables: Vec<toml::Table>,
}

impl Catalogue {
    /// Load a catalogue; every entry must be a valid `[motor]` with a unique name.
    pub fn from_file(path: &Path) -> Result<Catalogue> {
        let text = read(path)?;
        let file = path.display().to_string();
        Catalogue::from_toml(Source { file: &file, text: &text })
    }

    /// Parse a catalogue's text.
    pub fn from_toml(src: Source) -> Result<Catalogue> {
        let f: CatalogueFile = src.parse()?;
        let doc: toml::Table = src.text.parse().map_err(|e: toml::de::Error| Error::input(format!("{}: {e}", src.file)))?;
        let raw = doc.get("motor").and_then(|v| v.as_array()).cloned().unwrap_or_default();
        if f.motor.is_empty() {
            return Err(src.err("motor", "a catalogue needs at least one [[motor]] entry"));
        }
        let mut names: Vec<String> = vec![];
        let mut tables = vec![];
        for (k, (m, t)) in f.motor.iter().zip(raw).enumerate() {
            let section = format!("motor[{}]", k + 1);
            let name = match &m.name {
                Some(n) if !n.trim().is_empty() => n.trim().to_string(),
                _ => return Err(src.err(&section, "missing field `name` (every catalogue motor needs one)")),
            };
            if names.contains(&name) {
                return Err(src.err(&section, format!("the name `{name}` is used twice: catalogue names must be unique")));
            }
            // The same rules as a machine file's [motor].
            crate::machine::file::motor_of(&src, &format!("{section} (`{name}`)"), m)?;
            let mut t = t.as_table().cloned().unwrap_or_default();
            t.remove("name");
            names.push(name);
            tables.push(t);
        }
        Ok(Catalogue { file: src.file.to_string(), names, tables })
    }
}

/// One machine file the designs rewrite: its table, its name for messages,
/// and the folder its relative paths start from.
#[derive(Clone, Debug, PartialEq)]
struct Base {
    doc: toml::Table,
    file: String,
    dir: Option<PathBuf>,
}

impl Base {
    fn new(file: &str, text: &str, dir: Option<&Path>) -> Result<Base> {
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::input(format!("{file}: {e}")))?;
        Ok(Base { doc, file: file.to_string(), dir: dir.map(Path::to_path_buf) })
    }

    fn parse(&self, doc: &toml::Table, label: &str) -> Result<Machine> {
        let text = toml::to_string(doc).map_err(|e| Error::input(format!("{label}: {e}")))?;
        // Positions in the rewritten text would mislead: keep the key and rule.
        Machine::from_toml(Source { file: label, text: &text }, self.dir.as_deref()).map_err(|e| match e {
            Error::Input(m) => Error::Input(strip_position(&m, label)),
            e => e,
        })
    }
}

/// What the design axes rewrite.
#[derive(Clone, Debug, PartialEq)]
enum Target {
    /// A one-axis machine file.
    Machine(Base),
    /// A machine of several axes: its file, and each axis's name and machine file.
    Multi(Base, Vec<(String, Base)>),
}

/// The design axes of a sweep and how to build each design's machine.
#[derive(Clone, Debug, PartialEq)]
pub struct Designs {
    /// The axes, outermost first.
    pub axes: Vec<DesignAxis>,
    /// The catalogue of each motor axis, by its key.
    pub catalogues: Vec<(String, Catalogue)>,
    target: Target,
}

impl Designs {
    /// Design axes over the machine file `base_text` (named `base_file`, its
    /// table mechanism relative to `base_dir`).
    pub fn new(
        axes: Vec<DesignAxis>,
        catalogues: Vec<(String, Catalogue)>,
        base_file: &str,
        base_text: &str,
        base_dir: Option<&Path>,
    ) -> Result<Designs> {
        Ok(Designs { axes, catalogues, target: Target::Machine(Base::new(base_file, base_text, base_dir)?) })
    }

    /// Design axes over the machine of several axes `m`, read from the file
    /// `base_file` (text `base_text`): its own keys and its axes' machine files.
    pub fn new_multi(
        axes: Vec<DesignAxis>,
        catalogues: Vec<(String, Catalogue)>,
        base_file: &str,
        base_text: &str,
        base_dir: Option<&Path>,
        m: &MultiAxis,
    ) -> Result<Designs> {
        let mut ax = vec![];
        for a in &m.axes {
            let (mf, _) = a.files.as_ref().ok_or_else(|| Error::input(format!("axis `{}`: its machine file is not known", a.name)))?;
            let text = read(mf)?;
            ax.push((a.name.clone(), Base::new(&mf.display().to_string(), &text, mf.parent())?));
        }
        Ok(Designs { axes, catalogues, target: Target::Multi(Base::new(base_file, base_text, base_dir)?, ax) })
    }

    /// Whether the designs are machines of several axes.
    pub fn is_multi(&self) -> bool {
        matches!(self.target, Target::Multi(..))
    }

    /// Every design, the last axis fastest.
    pub fn all(&self) -> Vec<Design> {
        let mut out = vec![Design::new()];
        for a in &self.axes {
            out = out
                .into_iter()
                .flat_map(|d| {
                    (0..a.len()).map(move |k| {
                        let mut d = d.clone();
                        d.insert(a.name().to_string(), a.value(k));
                        d
                    })
                })
                .collect();
        }
        out
    }

    /// Number of designs.
    pub fn count(&self) -> usize {
        self.axes.iter().fold(1usize, |n, a| n.saturating_mul(a.len()))
    }

    /// The catalogue entry `d` names for the motor axis `key`, if any.
    fn motor_entry(&self, d: &Design, key: &str) -> Result<Option<toml::Table>> {
        let (Some(serde_json::Value::String(name)), Some((_, cat))) = (d.get(key), self.catalogues.iter().find(|(k, _)| k == key)) else {
            return Ok(None);
        };
        let k = cat.names.iter().position(|n| n == name).ok_or_else(|| Error::input(format!("{}: no motor named `{name}`", cat.file)))?;
        Ok(Some(cat.tables[k].clone()))
    }

    /// The machine of a design (a one-axis machine file): the motor entry
    /// replaces `[motor]`, then each key axis writes its value; the machine
    /// loader checks the result.
    pub fn machine(&self, d: &Design) -> Result<Machine> {
        let Target::Machine(base) = &self.target else { return Err(Error::input("the design is a machine of several axes")) };
        let mut doc = base.doc.clone();
        if let Some(t) = self.motor_entry(d, MOTOR_AXIS)? {
            doc.insert("motor".into(), toml::Value::Table(t));
        }
        for (axis, v) in d {
            if axis != MOTOR_AXIS {
                set_path(&mut doc, axis, value_of(axis, v))?;
            }
        }
        base.parse(&doc, &format!("{} with {}", base.file, describe(d)))
    }

    /// The machine of several axes of a design: `bus.*` and
    /// `axis.<name>.phase_deg` rewrite the machine's own file, `axis.<name>.*`
    /// the axis's machine file (`axis.<name>.motor` its `[motor]`); every
    /// file's loader checks the result.
    pub fn multi(&self, d: &Design) -> Result<MultiAxis> {
        let Target::Multi(base, axes) = &self.target else { return Err(Error::input("the design is a one-axis machine")) };
        let mut doc = base.doc.clone();
        let mut machines = vec![];
        for (name, ab) in axes {
            let prefix = format!("axis.{name}.");
            let mut adoc = ab.doc.clone();
            if let Some(t) = self.motor_entry(d, &format!("{prefix}motor"))? {
                adoc.insert("motor".into(), toml::Value::Table(t));
            }
            let own: Vec<(String, &serde_json::Value)> = d
                .iter()
                .filter_map(|(k, v)| k.strip_prefix(&prefix).map(|rest| (rest.to_string(), v)))
                .filter(|(k, _)| k != "motor" && k != "phase_deg")
                .collect();
            for (k, v) in &own {
                set_path(&mut adoc, k, value_of(k, v))?;
            }
            machines.push(ab.parse(&adoc, &format!("axis `{name}` ({}) with {}", ab.file, describe(d)))?);
        }
        for (k, v) in d {
            if let Some(key) = k.strip_prefix("bus.") {
                let t = doc.entry("bus").or_insert_with(|| toml::Value::Table(toml::Table::new()));
                t.as_table_mut()
                    .ok_or_else(|| Error::input("`bus` is not a section"))?
                    .insert(key.to_string(), toml::Value::Float(v.as_f64().unwrap_or(f64::NAN)));
            } else if let Some(rest) = k.strip_prefix("axis.") {
                let (name, key) = rest.split_once('.').unwrap_or((rest, ""));
                if !axes.iter().any(|(n, _)| n == name) {
                    return Err(Error::input(format!(
                        "design key `{k}`: the machine has no axis `{name}` (axes: {})",
                        axes.iter().map(|a| a.0.as_str()).collect::<Vec<_>>().join(", ")
                    )));
                }
                if key == "phase_deg" {
                    let list = doc
                        .get_mut("axis")
                        .and_then(|a| a.as_array_mut())
                        .ok_or_else(|| Error::input("the machine file has no [[axis]] tables"))?;
                    let entry = list
                        .iter_mut()
                        .filter_map(|t| t.as_table_mut())
                        .find(|t| t.get("name").and_then(|n| n.as_str()).map(str::trim) == Some(name))
                        .expect("named axis");
                    entry.insert("phase_deg".into(), toml::Value::Float(v.as_f64().unwrap_or(f64::NAN)));
                } else if key.is_empty() {
                    return Err(Error::input(format!(
                        "design key `{k}`: name a key of the axis (`axis.{name}.phase_deg`, `axis.{name}.gear.ratio`, `axis.{name}.motor`)"
                    )));
                }
            } else if k != MOTOR_AXIS {
                return Err(Error::input(format!("design key `{k}`: on a machine of several axes a design axis is `bus.<key>`, `axis.<name>.phase_deg`, `axis.<name>.<section>.<key>` or `axis.<name>.motor`")));
            }
        }
        let label = format!("{} with {}", base.file, describe(d));
        let text = toml::to_string(&doc).map_err(|e| Error::input(format!("{label}: {e}")))?;
        MultiAxis::from_toml_with(Source { file: &label, text: &text }, base.dir.as_deref(), Some(&machines)).map_err(|e| match e {
            Error::Input(m) => Error::Input(strip_position(&m, &label)),
            e => e,
        })
    }

    /// Check one axis on its own: its path exists in the machine file's
    /// schema and every value is one the file would accept.
    pub fn validate_axis(&self, a: &DesignAxis) -> Result<()> {
        let n = a.len();
        for k in 0..n {
            let mut d = Design::new();
            d.insert(a.name().to_string(), a.value(k));
            let r = if self.is_multi() { self.multi(&d).map(|_| ()) } else { self.machine(&d).map(|_| ()) };
            r.map_err(|e| Error::input(format!("axes.{}: value {}: {}", a.name(), a.value(k), e.message())))?;
        }
        Ok(())
    }
}

/// A design value as the machine file spells it: an integer key
/// (pole_pairs, n_sub, warmup_cycles) takes an integral value as an integer.
fn value_of(path: &str, v: &serde_json::Value) -> toml::Value {
    let x = v.as_f64().unwrap_or(f64::NAN);
    if is_integer_key(path) && x.fract() == 0.0 && x.abs() < 1e15 {
        toml::Value::Integer(x as i64)
    } else {
        toml::Value::Float(x)
    }
}

fn is_integer_key(path: &str) -> bool {
    matches!(path, "motor.pole_pairs" | "drive.n_sub" | "simulation.warmup_cycles")
}

/// `gear.ratio = 3, motor = M2` for messages and labels.
pub fn describe(d: &Design) -> String {
    d.iter().map(|(k, v)| format!("{k} = {}", v.as_str().map_or_else(|| v.to_string(), str::to_string))).collect::<Vec<_>>().join(", ")
}

fn strip_position(m: &str, label: &str) -> String {
    // `label:12:3: field: msg` → `label: field: msg`
    if let Some(rest) = m.strip_prefix(label) {
        let rest = rest.trim_start_matches(|c: char| c == ':' || c.is_ascii_digit());
        return format!("{label}: {}", rest.trim_start());
    }
    m.to_string()
}

/// Write `value` at `section.key`; the section is created if the file has none.
fn set_path(doc: &mut toml::Table, path: &str, value: toml::Value) -> Result<()> {
    let Some((sec, key)) = path.split_once('.').filter(|(s, k)| !s.is_empty() && !k.is_empty() && !k.contains('.')) else {
        if path.starts_with("axis.") {
            return Err(Error::input(format!(
                "machine key `{path}`: `axis.<name>.…` keys belong to a machine of several axes (a machine file with [[axis]] tables); this sweep's machine has one axis: name its key as `section.key` (e.g. `gear.ratio`)"
            )));
        }
        return Err(Error::input(format!(
            "machine key `{path}`: a design axis names a machine-file key as `section.key` (e.g. `gear.ratio`)"
        )));
    };
    if !KNOWN_SECTIONS.contains(&sec) {
        return Err(Error::input(format!(
            "machine key `{path}`: the machine file has no section [{sec}] (sections: {})",
            KNOWN_SECTIONS.join(", ")
        )));
    }
    let t = doc.entry(sec.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    match t.as_table_mut() {
        Some(t) => {
            t.insert(key.to_string(), value);
            Ok(())
        }
        None => Err(Error::input(format!("machine key `{path}`: `{sec}` is not a section"))),
    }
}

/// The sections of a machine file.
pub const KNOWN_SECTIONS: [&str; 7] = ["mechanism", "friction", "motor", "drive", "bus", "gear", "simulation"];
