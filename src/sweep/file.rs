//! Sweep files (TOML): what to vary and what to do at each point.

use super::Point;
use crate::config::{read, Source};
use crate::error::{Error, Result};
use crate::law::{Profile, SplineDegree};
use crate::machine::Machine;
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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AxesFile {
    rpm: Option<AxisFile>,
    stroke_deg: Option<AxisFile>,
    dwell_deg: Option<AxisFile>,
    spline: Option<Vec<String>>,
    intervals: Option<Vec<i64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitsFile {
    torque_nm: Option<f64>,
    tracking_rad: Option<f64>,
    rms_current_a: Option<f64>,
    rms_torque_nm: Option<f64>,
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
    axes: AxesFile,
    limits: Option<LimitsFile>,
}

/// Default cap on the points of one sweep: a million points is about a year
/// of optimisations at the shipped map's pace on 2 cores; `ECOCAM_MAX_POINTS`
/// raises it.
pub const MAX_POINTS: usize = 1_000_000;

/// The cap in force: `ECOCAM_MAX_POINTS` if set to a number, else `MAX_POINTS`.
pub fn max_points() -> usize {
    std::env::var("ECOCAM_MAX_POINTS").ok().and_then(|v| v.trim().parse().ok()).unwrap_or(MAX_POINTS)
}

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
    /// Limits (default: the motor's torque limit).
    pub limits: Option<Limits>,
    /// The file's text (kept with the results).
    pub text: String,
}

impl Sweep {
    /// Load a sweep file; its machine and profile paths are relative to it.
    pub fn from_file(path: &Path) -> Result<Sweep> {
        let text = read(path)?;
        let name = path.display().to_string();
        Sweep::from_toml(Source { file: &name, text: &text }, path.parent())
    }

    /// Parse a sweep from TOML; relative paths from `dir`.
    pub fn from_toml(src: Source, dir: Option<&Path>) -> Result<Sweep> {
        let f: SweepFile = src.parse()?;
        super::integrity::check_name(src.file, &f.name)?;
        let rel = |p: &str| dir.map_or_else(|| Path::new(p).to_path_buf(), |d| d.join(p));
        let machine = match &f.machine {
            Some(p) => Machine::from_file(&rel(p))?,
            None => Machine::reference(),
        };
        let profile = match &f.profile {
            Some(p) => Profile::from_file(&rel(p))?,
            None => Profile::reference(),
        };
        let axis = |name: &str, a: &Option<AxisFile>, positive: bool| -> Result<Option<Vec<f64>>> {
            let v = match a {
                None => return Ok(None),
                Some(AxisFile::List(v)) => v.clone(),
                Some(AxisFile::Range { from, to, steps }) => {
                    if *steps < 1 {
                        return Err(src.err(&format!("axes.{name}"), "steps must be >= 1"));
                    }
                    if *steps > max_points() {
                        return Err(src.err(&format!("axes.{name}"), format!("steps = {steps} is above the cap of {} points per sweep (ECOCAM_MAX_POINTS raises it)", max_points())));
                    }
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
            Ok(Some(v))
        };
        let rpm = axis("rpm", &f.axes.rpm, true)?.unwrap_or(vec![profile.master_rpm]);
        let stroke_deg = axis("stroke_deg", &f.axes.stroke_deg, true)?.map_or(vec![None], |v| v.into_iter().map(Some).collect());
        let dwell_deg = axis("dwell_deg", &f.axes.dwell_deg, true)?.map_or(vec![None], |v| v.into_iter().map(Some).collect());
        let spline = match &f.axes.spline {
            None => vec![SplineDegree::Cubic],
            Some(v) if v.is_empty() => return Err(src.err("axes.spline", "an axis needs at least one value")),
            Some(v) => v
                .iter()
                .map(|s| SplineDegree::parse(s).ok_or_else(|| src.err("axes.spline", format!("unknown spline `{s}`: use cubic or quintic"))))
                .collect::<Result<_>>()?,
        };
        let intervals = match &f.axes.intervals {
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
        let count = [rpm.len(), stroke_deg.len(), dwell_deg.len(), spline.len(), intervals.len()].iter().fold(1usize, |a, b| a.saturating_mul(*b));
        if count > max_points() {
            return Err(src.err("axes", format!("the axes make {count} points, above the cap of {} per sweep (ECOCAM_MAX_POINTS raises it)", max_points())));
        }
        let backend = match f.backend.as_deref() {
            None | Some("auto") => Backend::Auto,
            Some("cpu") => Backend::Cpu,
            Some("gpu") => Backend::Gpu,
            Some("reference") => Backend::Reference,
            Some(o) => return Err(src.err("backend", format!("unknown backend `{o}`: use auto, gpu, cpu or reference"))),
        };
        let budget = match f.budget {
            None => 20_000,
            Some(b) if b >= 0 => b as usize,
            Some(b) => return Err(src.err("budget", format!("value {b} must be >= 0"))),
        };
        let limits = match &f.limits {
            None => None,
            Some(l) => {
                let pos = |k: &str, v: Option<f64>| -> Result<Option<f64>> {
                    match v {
                        Some(x) if !(x.is_finite() && x > 0.0) => Err(src.err(&format!("limits.{k}"), format!("value {x} must be a finite number > 0"))),
                        _ => Ok(v),
                    }
                };
                Some(Limits {
                    torque_nm: pos("torque_nm", l.torque_nm)?.unwrap_or(machine.motor.m_max),
                    tracking_rad: pos("tracking_rad", l.tracking_rad)?,
                    rms_current_a: pos("rms_current_a", l.rms_current_a)?,
                    rms_torque_nm: pos("rms_torque_nm", l.rms_torque_nm)?.or(machine.motor.rated_torque),
                })
            }
        };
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
            text: src.text.to_string(),
        };
        // Every point's profile must build: check now, not hours into the run.
        for p in sw.points() {
            super::point_profile(&sw.profile, &p).and_then(|pr| pr.build()).map_err(|e| Error::input(format!("{}: point {} ({}): {e}", src.file, p.index, p.key())))?;
        }
        Ok(sw)
    }

    /// All points, in a fixed order: rpm outermost, then stroke, dwell, spline, intervals.
    pub fn points(&self) -> Vec<Point> {
        let mut v = vec![];
        for &rpm in &self.rpm {
            for &stroke_deg in &self.stroke_deg {
                for &dwell_deg in &self.dwell_deg {
                    for &spline in &self.spline {
                        for &intervals in &self.intervals {
                            v.push(Point { index: v.len(), rpm, stroke_deg, dwell_deg, spline, intervals });
                        }
                    }
                }
            }
        }
        v
    }
}
