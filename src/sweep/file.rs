//! Sweep files (TOML): what to vary and what to do at each point.

use super::Point;
use crate::config::{read, Source};
use crate::error::{Error, Result};
use crate::law::{Profile, SplineDegree};
use crate::machine::Machine;
use crate::multi::MultiAxis;
use crate::opt::cam::Limits;
use crate::sim::Backend;
use serde::Deserialize;
use std::path::Path;

/// What a sweep does at each point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// The 3-4-5 baseline only.
    Simulate,
    /// Baseline and optimal law.
    Optimize,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum AxisFile {
    List(Vec<f64>),
    Range { from: f64, to: f64, steps: usize },
}

/// The duty-cycle axes; every other key of `[axes]` is a design axis.
pub(super) const DUTY_AXES: [&str; 5] = ["rpm", "stroke_deg", "dwell_deg", "spline", "intervals"];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitsFile {
    torque_nm: Option<f64>,
    tracking_rad: Option<f64>,
    rms_current_a: Option<f64>,
    rms_torque_nm: Option<f64>,
    grid_power_kw: Option<f64>,
}

/// The `[limits]` of a sweep file; what is not given comes from each design's motor.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LimitSpec {
    /// Per-interval peak torque [N m] (default: the motor's `torque_max_nm`).
    pub torque_nm: Option<f64>,
    /// Per-interval tracking error [rad] (default: 25 % of the smallest stroke, checked on results).
    pub tracking_rad: Option<f64>,
    /// RMS phase current [A] (default: none).
    pub rms_current_a: Option<f64>,
    /// RMS motor torque [N m] (default: the motor's `rated_torque_nm`, if given).
    pub rms_torque_nm: Option<f64>,
    /// Peak mains power of a machine of several axes [kW] (default: none).
    pub grid_power_kw: Option<f64>,
}

impl LimitSpec {
    /// The limits on machine `m`.
    pub fn on(&self, m: &Machine) -> Limits {
        let d = Limits::of_machine(m);
        Limits {
            range_rad: d.range_rad,
            torque_nm: self.torque_nm.unwrap_or(d.torque_nm),
            tracking_rad: self.tracking_rad,
            rms_current_a: self.rms_current_a,
            rms_torque_nm: self.rms_torque_nm.or(d.rms_torque_nm),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: String,
    #[allow(dead_code)]
    notes: Option<String>,
    machine: Option<String>,
    profile: Option<String>,
    action: Action,
    seed: Option<u64>,
    backend: Option<String>,
    budget: Option<i64>,
    /// Motor catalogue of the `motor` axis (also `motor = { catalogue = … }`).
    catalogue: Option<String>,
    axes: toml::Table,
    limits: Option<LimitsFile>,
    chain: Option<super::chain::ChainFile>,
}

/// Default cap on the points of one sweep: a million points is about a year
/// of optimisations at the shipped map's pace on 2 cores (the command line's
/// `ECOCAM_MAX_POINTS` raises it: `Sweep::from_file_capped`).
pub const MAX_POINTS: usize = 1_000_000;

/// A loaded sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// Name: the default output folder `out/<name>`.
    pub name: String,
    /// The base machine.
    pub machine: Machine,
    /// The base profile.
    pub profile: Profile,
    /// Baseline only, or baseline and optimum.
    pub action: Action,
    /// Seed; each point draws its own stream from (seed, index).
    pub seed: u64,
    /// Backend (the command line's `--backend` overrides).
    pub backend: Backend,
    /// CMA-ES evaluations per point.
    pub budget: usize,
    /// Master speeds [rpm].
    pub rpm: Vec<f64>,
    /// Largest strokes [deg] (`None`: the profile's).
    pub stroke_deg: Vec<Option<f64>>,
    /// Dwell lengths [master deg] (`None`: the profile's).
    pub dwell_deg: Vec<Option<f64>>,
    /// Spline degrees.
    pub spline: Vec<SplineDegree>,
    /// Intervals per move.
    pub intervals: Vec<usize>,
    /// Limits given by the file (the rest from each design's motor).
    pub limits: LimitSpec,
    /// Design axes (machine keys, motors); `None` for a duty-cycle sweep.
    pub designs: Option<super::design::Designs>,
    /// The machine of every design, in `Designs::all` order (empty without
    /// designs or on a machine of several axes).
    pub design_machines: Vec<Machine>,
    /// Every design, in `Designs::all` order (one empty design without
    /// design axes): a point is decoded from its index without the others.
    pub design_list: Vec<super::design::Design>,
    /// The machine of several axes of the sweep (`machine` names a file with
    /// `[[axis]]` tables); `None`: one axis.
    pub multi: Option<MultiAxis>,
    /// The machine of several axes of every design, in `Designs::all` order.
    pub design_multis: Vec<MultiAxis>,
    /// Points chained along one axis (`[chain]`); `None`: every point starts cold.
    pub chain: Option<super::chain::ChainSpec>,
    /// The file's text (kept with the results).
    pub text: String,
}

impl Sweep {
    /// Load a sweep file of at most `MAX_POINTS` points; its machine and
    /// profile paths are relative to it.
    pub fn from_file(path: &Path) -> Result<Sweep> {
        Self::from_file_capped(path, MAX_POINTS)
    }

    /// Load a sweep file of at most `max_points` points.
    pub fn from_file_capped(path: &Path, max_points: usize) -> Result<Sweep> {
        let text = read(path)?;
        let name = path.display().to_string();
        Sweep::from_toml_capped(Source { file: &name, text: &text }, path.parent(), max_points)
    }

    /// Parse a sweep of at most `MAX_POINTS` points from TOML; relative paths from `dir`.
    pub fn from_toml(src: Source, dir: Option<&Path>) -> Result<Sweep> {
        Self::from_toml_capped(src, dir, MAX_POINTS)
    }

    /// Parse a sweep of at most `max_points` points from TOML.
    pub fn from_toml_capped(src: Source, dir: Option<&Path>, max_points: usize) -> Result<Sweep> {
        let f: SweepFile = src.parse()?;
        super::integrity::validate_name(src.file, &f.name)?;
        let rel = |p: &str| dir.map_or_else(|| Path::new(p).to_path_buf(), |d| d.join(p));
        // The machine file's text too: design axes rewrite its keys. A
        // machine of several axes (`[[axis]]`) brings each axis's profile.
        let (machine, multi, machine_text, machine_file, machine_dir) = match &f.machine {
            Some(p) => {
                let path = rel(p);
                let text = read(&path)?;
                let name = path.display().to_string();
                if crate::multi::is_multi_axis(&text) {
                    let m = MultiAxis::from_toml(Source { file: &name, text: &text }, path.parent())?;
                    (m.axes[0].machine.clone(), Some(m), text, name, path.parent().map(Path::to_path_buf))
                } else {
                    (
                        Machine::from_toml(Source { file: &name, text: &text }, path.parent())?,
                        None,
                        text,
                        name,
                        path.parent().map(Path::to_path_buf),
                    )
                }
            }
            None => {
                (Machine::reference(), None, super::design::REFERENCE_MACHINE_TOML.to_string(), "the reference machine".to_string(), None)
            }
        };
        if let Some(m) = &multi {
            if f.profile.is_some() {
                return Err(src.err("profile", "a machine of several axes names each axis's profile in its [[axis]] tables"));
            }
            for k in ["stroke_deg", "dwell_deg"] {
                if f.axes.contains_key(k) {
                    return Err(src.err(&format!("axes.{k}"), format!("belongs to one axis's profile; on a machine of several axes vary `axis.<name>...` keys or the master `rpm` (axes: {})", m.axes.iter().map(|a| a.name.as_str()).collect::<Vec<_>>().join(", "))));
                }
            }
        }
        let axes = &f.axes;
        let typed = |name: &str| axes.get(name).cloned();
        let as_axis = |name: &str| -> Result<Option<AxisFile>> {
            typed(name)
                .map(|v| {
                    let steps = v.get("steps").cloned();
                    v.try_into::<AxisFile>().map_err(|_| match steps {
                        // A range whose count is not a count: say so, with the value.
                        Some(st) if st.as_integer().is_none_or(|n| n < 1) => src.err(
                            &format!("axes.{name}.steps"),
                            format!("steps = {st}: the number of points of the range, a whole number >= 1"),
                        ),
                        _ => src.err(&format!("axes.{name}"), "expected a list of numbers or { from, to, steps }"),
                    })
                })
                .transpose()
        };
        let profile = match (&f.profile, &multi) {
            (Some(p), _) => Profile::from_file(&rel(p))?,
            (None, Some(m)) => m.axes[0].profile.clone(),
            (None, None) => Profile::reference(),
        };
        let axis = |name: &str, a: &Option<AxisFile>, positive: bool| -> Result<Option<Vec<f64>>> {
            let v = match a {
                None => return Ok(None),
                Some(AxisFile::List(v)) => v.clone(),
                Some(AxisFile::Range { from, to, steps }) => {
                    if *steps < 1 {
                        return Err(src.err(&format!("axes.{name}"), "steps must be >= 1"));
                    }
                    if *steps > max_points {
                        return Err(src.err(
                            &format!("axes.{name}"),
                            format!("steps = {steps} is above the cap of {} points per sweep (ECOCAM_MAX_POINTS raises it)", max_points),
                        ));
                    }
                    super::points::points_fit(&src, &format!("axes.{name}"), *steps)?;
                    if *steps == 1 {
                        vec![*from]
                    } else {
                        (0..*steps).map(|i| from + (to - from) * i as f64 / (*steps - 1) as f64).collect()
                    }
                }
            };
            if v.is_empty() {
                return Err(src.err(&format!("axes.{name}"), "an axis needs at least one value"));
            }
            if let Some(x) = v.iter().find(|x| !x.is_finite() || (positive && **x <= 0.0)) {
                return Err(src.err(&format!("axes.{name}"), format!("value {x} must be a finite number > 0")));
            }
            no_repeats(&src, &format!("axes.{name}"), &v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>())?;
            Ok(Some(v))
        };
        let rpm = axis("rpm", &as_axis("rpm")?, true)?.unwrap_or(vec![profile.master_rpm]);
        let stroke_deg = axis("stroke_deg", &as_axis("stroke_deg")?, true)?.map_or(vec![None], |v| v.into_iter().map(Some).collect());
        let dwell_deg = axis("dwell_deg", &as_axis("dwell_deg")?, true)?.map_or(vec![None], |v| v.into_iter().map(Some).collect());
        let spline_v: Option<Vec<String>> = typed("spline")
            .map(|v| v.try_into().map_err(|_| src.err("axes.spline", "expected a list of names (cubic, quintic)")))
            .transpose()?;
        let intervals_v: Option<Vec<i64>> =
            typed("intervals").map(|v| v.try_into().map_err(|_| src.err("axes.intervals", "expected a list of integers"))).transpose()?;
        let spline = match &spline_v {
            None => vec![SplineDegree::Cubic],
            Some(v) if v.is_empty() => return Err(src.err("axes.spline", "an axis needs at least one value")),
            Some(v) => v
                .iter()
                .map(|s| {
                    SplineDegree::parse(s).ok_or_else(|| src.err("axes.spline", format!("unknown spline `{s}`: use cubic or quintic")))
                })
                .collect::<Result<_>>()?,
        };
        no_repeats(&src, "axes.spline", &spline.iter().map(|d| d.name().to_string()).collect::<Vec<_>>())?;
        if let Some(v) = &intervals_v {
            no_repeats(&src, "axes.intervals", &v.iter().map(|n| n.to_string()).collect::<Vec<_>>())?;
        }
        let intervals = match &intervals_v {
            None => vec![12],
            Some(v) if v.is_empty() => return Err(src.err("axes.intervals", "an axis needs at least one value")),
            Some(v) => v
                .iter()
                .map(|&n| {
                    if n > 3 && n <= crate::law::spline::MAX_INTERVALS as i64 {
                        Ok(n as usize)
                    } else {
                        Err(src.err("axes.intervals", format!("value {n}: needs 3 < n <= {}", crate::law::spline::MAX_INTERVALS)))
                    }
                })
                .collect::<Result<_>>()?,
        };
        // Design axes: every other key of [axes], a dotted machine key or a
        // motor axis (`motor`, or `axis.<name>.motor` on a machine of several axes).
        let mut design_axes = vec![];
        // Each motor axis's catalogue file and names (empty: every entry).
        let mut motors: Vec<(String, Option<String>, Vec<String>)> = vec![];
        let mut pending: Vec<(String, toml::Value)> =
            axes.iter().filter(|(k, _)| !DUTY_AXES.contains(&k.as_str())).map(|(k, v)| (k.clone(), v.clone())).collect();
        let is_motor = |k: &str| k == super::design::MOTOR_AXIS || k.ends_with(".motor");
        while let Some((key, v)) = pending.first().cloned() {
            pending.remove(0);
            let field = format!("axes.{key}");
            if is_motor(&key) {
                let (cat, names) = match v {
                    toml::Value::Array(a) => {
                        let names: Option<Vec<String>> = a.iter().map(|x| x.as_str().map(str::to_string)).collect();
                        (
                            None,
                            names.filter(|n| !n.is_empty()).ok_or_else(|| {
                                src.err(&field, "expected a list of motor names, or { catalogue = \"motors.toml\", names = [...] }")
                            })?,
                        )
                    }
                    toml::Value::Table(t) if t.contains_key("catalogue") || t.contains_key("names") => {
                        for k in t.keys() {
                            if k != "catalogue" && k != "names" {
                                return Err(
                                    src.err(&field, format!("unknown key `{k}`: the motor axis takes `catalogue` and optionally `names`"))
                                );
                            }
                        }
                        let cat = match t.get("catalogue") {
                            Some(c) => Some(c.as_str().ok_or_else(|| src.err(&field, "`catalogue` must be a file name"))?.to_string()),
                            None => None,
                        };
                        let names = match t.get("names") {
                            Some(n) => {
                                let names: Option<Vec<String>> =
                                    n.as_array().and_then(|a| a.iter().map(|x| x.as_str().map(str::to_string)).collect());
                                names
                                    .filter(|n| !n.is_empty())
                                    .ok_or_else(|| src.err(&field, "`names` must be a non-empty list of motor names"))?
                            }
                            None => vec![],
                        };
                        (cat, names)
                    }
                    toml::Value::Table(t) => {
                        let keys: Vec<_> = t.into_iter().map(|(k, v)| (format!("{key}.{k}"), v)).collect();
                        pending.splice(0..0, keys);
                        continue;
                    }
                    _ => return Err(src.err(&field, "expected a list of motor names, or { catalogue = \"motors.toml\" }")),
                };
                if let Some((c0, c)) = f.catalogue.as_ref().zip(cat.as_ref()).filter(|(a, b)| a != b) {
                    return Err(src.err(&field, format!("two catalogues given (`{c0}` and `{c}`): keep one")));
                }
                motors.push((key.clone(), cat.or_else(|| f.catalogue.clone()), names));
                design_axes.push(super::design::DesignAxis::Motor { key, names: vec![] });
                continue;
            }
            match &v {
                // `gear.ratio = [...]` under [axes] is the table {gear = {ratio = [...]}}.
                toml::Value::Table(t) if !(t.contains_key("from") || t.contains_key("to") || t.contains_key("steps")) => {
                    let keys: Vec<_> = t.iter().map(|(k, x)| (format!("{key}.{k}"), x.clone())).collect();
                    pending.splice(0..0, keys);
                }
                _ if !key.contains('.') => {
                    let hint = if multi.is_some() {
                        "`bus.<key>`, `axis.<name>.phase_deg`, `axis.<name>.<section>.<key>` or `axis.<name>.motor`"
                    } else {
                        "`motor` or a machine-file key as `section.key` (e.g. `gear.ratio`)"
                    };
                    return Err(src.err(
                        &field,
                        format!("unknown field `{key}`: the duty-cycle axes are {}; a design axis is {hint}", DUTY_AXES.join(", ")),
                    ));
                }
                _ => {
                    let a: AxisFile =
                        v.clone().try_into().map_err(|_| src.err(&field, "expected a list of numbers or { from, to, steps }"))?;
                    let values = axis(&key, &Some(a), false)?.expect("given");
                    design_axes.push(super::design::DesignAxis::Key { path: key, values });
                }
            }
        }
        let mut catalogues = vec![];
        for a in &mut design_axes {
            if let super::design::DesignAxis::Motor { key, names } = a {
                let (_, cat, want) = motors.iter().find(|m| m.0 == *key).expect("listed");
                let field = format!("axes.{key}");
                let c = cat.as_ref().ok_or_else(|| src.err(&field, format!("a motor axis needs a catalogue: `catalogue = \"motors.toml\"` at the top level or `{key} = {{ catalogue = \"motors.toml\" }}`")))?;
                let cat = super::design::Catalogue::from_file(&rel(c))?;
                *names = if want.is_empty() { cat.names.clone() } else { want.clone() };
                no_repeats(&src, &field, names)?;
                if let Some(n) = names.iter().find(|n| !cat.names.contains(n)) {
                    return Err(src.err(&field, format!("no motor named `{n}` in {} (it has: {})", cat.file, cat.names.join(", "))));
                }
                catalogues.push((key.clone(), cat));
            }
        }
        if f.catalogue.is_some() && catalogues.is_empty() {
            return Err(
                src.err("catalogue", "a catalogue is given but no `motor` axis uses it (add `motor = { catalogue = ... }` under [axes])")
            );
        }
        let designs = if design_axes.is_empty() {
            None
        } else {
            let d = match &multi {
                None => super::design::Designs::new(design_axes, catalogues, &machine_file, &machine_text, machine_dir.as_deref())?,
                Some(m) => {
                    super::design::Designs::new_multi(design_axes, catalogues, &machine_file, &machine_text, machine_dir.as_deref(), m)?
                }
            };
            for a in &d.axes {
                d.validate_axis(a).map_err(|e| Error::input(format!("{}: {}", src.file, e.message())))?;
            }
            Some(d)
        };
        let n_designs = designs.as_ref().map_or(1, |d| d.count());
        let count = [rpm.len(), stroke_deg.len(), dwell_deg.len(), spline.len(), intervals.len(), n_designs]
            .iter()
            .fold(1usize, |a, b| a.saturating_mul(*b));
        if count > max_points {
            return Err(src.err(
                "axes",
                format!("the axes make {count} points, above the cap of {} per sweep (ECOCAM_MAX_POINTS raises it)", max_points),
            ));
        }
        super::points::points_fit(&src, "axes", count)?;
        let backend = match f.backend.as_deref() {
            None | Some("auto") => Backend::Auto,
            Some("cpu") => Backend::Cpu,
            Some("gpu") => Backend::Gpu,
            Some("reference") => Backend::Reference,
            Some(o) => return Err(src.err("backend", format!("unknown backend `{o}`: use auto, gpu, cpu or reference"))),
        };
        let budget = match f.budget {
            // A machine's budget is each distinct axis's alone, as `optimize --machine`'s.
            None if multi.is_some() => crate::opt::multi::ALONE_BUDGET,
            None => 20_000,
            Some(b) if b >= 0 => b as usize,
            Some(b) => return Err(src.err("budget", format!("value {b} must be >= 0"))),
        };
        let limits = match &f.limits {
            None => LimitSpec::default(),
            Some(l) => {
                let pos = |k: &str, v: Option<f64>| -> Result<Option<f64>> {
                    match v {
                        Some(x) if !(x.is_finite() && x > 0.0) => {
                            Err(src.err(&format!("limits.{k}"), format!("value {x} must be a finite number > 0")))
                        }
                        _ => Ok(v),
                    }
                };
                LimitSpec {
                    torque_nm: pos("torque_nm", l.torque_nm)?,
                    tracking_rad: pos("tracking_rad", l.tracking_rad)?,
                    rms_current_a: pos("rms_current_a", l.rms_current_a)?,
                    rms_torque_nm: pos("rms_torque_nm", l.rms_torque_nm)?,
                    grid_power_kw: pos("grid_power_kw", l.grid_power_kw)?,
                }
            }
        };
        if limits.grid_power_kw.is_some() && multi.is_none() {
            return Err(src.err(
                "limits.grid_power_kw",
                "limits the peak mains power of a machine of several axes (a machine file with [[axis]] tables)",
            ));
        }
        let chain = f.chain.as_ref().map(|c| super::chain::parse(&src, c, f.action, axes, designs.as_ref())).transpose()?;
        // Every design's machine, built once (an invalid combination is an input error now).
        let named = |x: &super::design::Design, e: Error| {
            Error::input(format!("{}: design {}: {}", src.file, super::design::describe(x), e.message()))
        };
        let (design_machines, design_multis) = match &designs {
            None => (vec![], vec![]),
            Some(d) if d.is_multi() => (vec![], d.all().iter().map(|x| d.multi(x).map_err(|e| named(x, e))).collect::<Result<_>>()?),
            Some(d) => (d.all().iter().map(|x| d.machine(x).map_err(|e| named(x, e))).collect::<Result<_>>()?, vec![]),
        };
        let design_list = designs.as_ref().map_or_else(|| vec![super::design::Design::new()], |d| d.all());
        let sw = Sweep {
            name: f.name,
            machine,
            profile,
            action: f.action,
            seed: f.seed.unwrap_or(1),
            backend,
            budget,
            rpm,
            stroke_deg,
            dwell_deg,
            spline,
            intervals,
            limits,
            designs,
            design_machines,
            design_list,
            multi,
            design_multis,
            chain,
            text: src.text.to_string(),
        };
        // Every point's profile (or machine) must build: check now, not hours into the run.
        for p in sw.iter_points() {
            let checked = match sw.multi_of(&p) {
                Some(m) => m.clone().with_rpm(p.rpm).and_then(|m| m.laws()).map(|_| ()),
                None => super::point_profile(&sw.profile, &p).and_then(|pr| pr.build()).map(|_| ()),
            };
            checked.map_err(|e| Error::input(format!("{}: point {} ({}): {e}", src.file, p.index, p.key())))?;
        }
        Ok(sw)
    }

    /// The machine of several axes of a point: its design's, or the sweep's
    /// (`None` for a one-axis sweep).
    pub fn multi_of(&self, p: &Point) -> Option<&MultiAxis> {
        self.multi.as_ref().map(|m| self.design_multis.get(p.design_index).unwrap_or(m))
    }

    /// The machine of a point: its design's, or the sweep's.
    pub fn machine_of(&self, p: &Point) -> &Machine {
        self.design_machines.get(p.design_index).unwrap_or(&self.machine)
    }

    /// The limits of a point, on its machine.
    pub fn limits_of(&self, p: &Point) -> Limits {
        self.limits.on(self.machine_of(p))
    }
}

/// Refuse an axis that lists a value twice: its points would be computed
/// twice under one key.
fn no_repeats(src: &Source, field: &str, values: &[String]) -> Result<()> {
    for (i, v) in values.iter().enumerate() {
        if values[..i].contains(v) {
            return Err(src.err(
                field,
                format!("the value {v} is given twice: each point would be computed twice under one key; list each value once"),
            ));
        }
    }
    Ok(())
}
