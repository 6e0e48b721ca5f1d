//! Profile files: a cycle of segments in master degrees at a master speed in rpm.
//! The user-facing form (degrees); `Profile::build` turns it into a `MotionLaw` (SI).

use super::spline::MAX_INTERVALS;
use super::*;
use crate::config::{read, Int, Num, Rule, Source};
use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::Path;

/// The law of one move.
#[derive(Clone, Debug, PartialEq)]
pub enum LawSpec {
    /// A classic law.
    Classic(ClassicLaw),
    /// A spline through `intervals + 1` knots; `free_deg` are `q_2 … q_{n−2}`
    /// (absolute motor angles, degrees), or `None` for the 3-4-5 law's samples.
    Spline {
        /// Cubic or quintic.
        degree: SplineDegree,
        /// Equal intervals `n`.
        intervals: usize,
        /// The free via-points [deg], or `None`.
        free_deg: Option<Vec<f64>>,
    },
}

/// Intervals of a spline when none are given (the paper's n = 12).
pub const DEFAULT_INTERVALS: usize = 12;

impl LawSpec {
    /// The names `parse` takes.
    pub const NAMES: &'static str = "345, cycloidal, modified-trapezoid, modified-sine, cubic-spline, quintic-spline";

    /// A law by name; splines get `DEFAULT_INTERVALS` and the 3-4-5 start.
    pub fn parse(s: &str) -> Option<LawSpec> {
        if let Some(c) = ClassicLaw::parse(s) {
            return Some(LawSpec::Classic(c));
        }
        match s {
            "cubic-spline" | "quintic-spline" => {
                Some(LawSpec::Spline { degree: SplineDegree::parse(s)?, intervals: DEFAULT_INTERVALS, free_deg: None })
            }
            _ => None,
        }
    }

    /// The law's name, as a profile file writes it.
    pub fn name(&self) -> String {
        match self {
            LawSpec::Classic(c) => c.name().to_string(),
            LawSpec::Spline { degree, intervals, .. } => format!("{}-spline(n={intervals})", degree.name()),
        }
    }
}

/// One segment of a profile.
#[derive(Clone, Debug, PartialEq)]
pub enum SegmentSpec {
    /// Hold the angle reached.
    Dwell,
    /// A move to an absolute motor angle [deg].
    Move {
        /// End angle [deg].
        to_deg: f64,
        /// The law of the move.
        law: LawSpec,
    },
}

/// A segment and its length.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileSegment {
    /// Length of the segment in master degrees.
    pub master_deg: f64,
    /// Dwell or move.
    pub spec: SegmentSpec,
}

/// A duty cycle as the user writes it.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// Master speed [rpm].
    pub master_rpm: f64,
    /// Motor angle at master 0° [deg].
    pub start_deg: f64,
    /// The segments.
    pub segments: Vec<ProfileSegment>,
    /// Kinematic limits of every move (for the optimiser), SI.
    pub limits: KinLimits,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitsFile {
    velocity_max_rad_s: Num,
    velocity_max_rpm: Num,
    acceleration_max_rad_s2: Num,
    jerk_max_rad_s3: Num,
    position_min_deg: Num,
    position_max_deg: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    #[allow(dead_code)]
    name: Option<String>,
    #[allow(dead_code)]
    notes: Option<String>,
    master_rpm: Num,
    start_deg: Num,
    /// Default law of every move that names none.
    law: Option<toml::Spanned<String>>,
    /// Default spline intervals of every spline move that names none.
    intervals: Int,
    limits: Option<LimitsFile>,
    #[serde(default)]
    segment: Vec<SegmentFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentFile {
    #[serde(rename = "type")]
    kind: toml::Spanned<String>,
    master_deg: Num,
    to_deg: Num,
    law: Option<toml::Spanned<String>>,
    intervals: Int,
    free_points_deg: Option<toml::Spanned<Vec<f64>>>,
}

impl Profile {
    /// The reference cycle: rise 0→100° over 360° of master, dwell 30°,
    /// return over 360°, 3-4-5 laws, master at 500 rpm.
    pub fn reference() -> Profile {
        let law = LawSpec::Classic(ClassicLaw::Poly345);
        Profile {
            master_rpm: 500.0,
            start_deg: 0.0,
            segments: vec![
                ProfileSegment { master_deg: 360.0, spec: SegmentSpec::Move { to_deg: 100.0, law: law.clone() } },
                ProfileSegment { master_deg: 30.0, spec: SegmentSpec::Dwell },
                ProfileSegment { master_deg: 360.0, spec: SegmentSpec::Move { to_deg: 0.0, law } },
            ],
            limits: KinLimits::default(),
        }
    }

    /// Load a profile file.
    pub fn from_file(path: &Path) -> Result<Profile> {
        let text = read(path)?;
        let name = path.display().to_string();
        Profile::from_toml(Source { file: &name, text: &text })
    }

    /// Parse a profile from TOML.
    pub fn from_toml(src: Source) -> Result<Profile> {
        let f: ProfileFile = src.parse()?;
        let law_of = |s: &toml::Spanned<String>, field: &str| -> Result<LawSpec> {
            LawSpec::parse(s.get_ref())
                .ok_or_else(|| src.err_at(s.span(), field, format!("unknown law `{}`: use one of {}", s.get_ref(), LawSpec::NAMES)))
        };
        let default_law = f.law.as_ref().map(|l| law_of(l, "law")).transpose()?;
        let n_max = MAX_INTERVALS as i64;
        let default_n = src.int("profile", "intervals", &f.intervals, 4, n_max, Some(DEFAULT_INTERVALS as i64))? as usize;
        let deg = std::f64::consts::PI / 180.0;
        let limits = match &f.limits {
            None => KinLimits::default(),
            Some(l) => {
                let opt = |key: &str, v: &Num, factor: f64, rule: Rule| -> Result<Option<f64>> {
                    Ok(match v {
                        None => None,
                        Some(_) => Some(src.quantity("limits", &[(key, v, factor)], rule, None)?),
                    })
                };
                if l.velocity_max_rad_s.is_some() && l.velocity_max_rpm.is_some() {
                    return Err(
                        src.err("limits", "the same quantity is given twice (`velocity_max_rad_s` and `velocity_max_rpm`): keep one")
                    );
                }
                let lim = KinLimits {
                    vel_max: opt("velocity_max_rad_s", &l.velocity_max_rad_s, 1.0, Rule::Positive)?.or(opt(
                        "velocity_max_rpm",
                        &l.velocity_max_rpm,
                        std::f64::consts::TAU / 60.0,
                        Rule::Positive,
                    )?),
                    acc_max: opt("acceleration_max_rad_s2", &l.acceleration_max_rad_s2, 1.0, Rule::Positive)?,
                    jerk_max: opt("jerk_max_rad_s3", &l.jerk_max_rad_s3, 1.0, Rule::Positive)?,
                    pos_min: opt("position_min_deg", &l.position_min_deg, deg, Rule::Finite)?,
                    pos_max: opt("position_max_deg", &l.position_max_deg, deg, Rule::Finite)?,
                };
                if let (Some(a), Some(b)) = (lim.pos_min, lim.pos_max) {
                    if a >= b {
                        return Err(src.err("limits", format!("position_min_deg {} must be below position_max_deg {}", a / deg, b / deg)));
                    }
                }
                lim
            }
        };
        let master_rpm = src.num("profile", "master_rpm", &f.master_rpm, Rule::Positive, None)?;
        if master_rpm > 1e6 {
            return Err(src.err("profile.master_rpm", format!("value {} must be at most 1e6 rpm", crate::config::short_num(master_rpm))));
        }
        let start_deg = src.num("profile", "start_deg", &f.start_deg, Rule::Range(-MAX_ANGLE_DEG, MAX_ANGLE_DEG), Some(0.0))?;
        if f.segment.is_empty() {
            return Err(src.err("segment", "a profile needs at least one [[segment]]"));
        }
        let mut segments = vec![];
        for (i, s) in f.segment.iter().enumerate() {
            let sec = format!("segment[{}]", i + 1);
            let master_deg = src.num(&sec, "master_deg", &s.master_deg, Rule::Positive, None)?;
            if master_deg > MAX_ANGLE_DEG {
                return Err(src.err(
                    &format!("{sec}.master_deg"),
                    format!("value {} must be at most {MAX_ANGLE_DEG}°", crate::config::short_num(master_deg)),
                ));
            }
            let spec = match s.kind.get_ref().as_str() {
                "dwell" => {
                    if let Some(t) = &s.to_deg {
                        return Err(src.err_at(
                            t.span(),
                            &format!("{sec}.to_deg"),
                            "a dwell has no target angle: it holds the angle reached so far",
                        ));
                    }
                    if let Some(l) = &s.law {
                        return Err(src.err_at(l.span(), &format!("{sec}.law"), "a dwell has no law"));
                    }
                    SegmentSpec::Dwell
                }
                "move" => {
                    let to_deg = src.num(&sec, "to_deg", &s.to_deg, Rule::Range(-MAX_ANGLE_DEG, MAX_ANGLE_DEG), None)?;
                    let mut law = match (&s.law, &default_law) {
                        (Some(l), _) => law_of(l, &format!("{sec}.law"))?,
                        (None, Some(d)) => d.clone(),
                        (None, None) => return Err(src.err(&sec, "missing field `law` (and no profile-wide `law`)")),
                    };
                    match &mut law {
                        LawSpec::Spline { intervals, free_deg, degree } => {
                            *intervals = src.int(&sec, "intervals", &s.intervals, 4, n_max, Some(default_n as i64))? as usize;
                            if let Some(pts) = &s.free_points_deg {
                                let field = format!("{sec}.free_points_deg");
                                let need = *intervals - 3;
                                if pts.get_ref().len() != need {
                                    return Err(src.err_at(
                                        pts.span(),
                                        &field,
                                        format!(
                                            "{} points given; a {} spline with intervals = {} has {need} free points (q_2 … q_{{n-2}})",
                                            pts.get_ref().len(),
                                            degree.name(),
                                            intervals
                                        ),
                                    ));
                                }
                                if let Some((k, v)) = pts.get_ref().iter().enumerate().find(|(_, v)| !v.is_finite()) {
                                    return Err(src.err_at(pts.span(), &field, format!("point {} = {v} must be a finite number", k + 1)));
                                }
                                *free_deg = Some(pts.get_ref().clone());
                            }
                        }
                        LawSpec::Classic(_) => {
                            if let Some(v) = &s.intervals {
                                return Err(src.err_at(v.span(), &format!("{sec}.intervals"), "only a spline law has intervals"));
                            }
                            if let Some(v) = &s.free_points_deg {
                                return Err(src.err_at(v.span(), &format!("{sec}.free_points_deg"), "only a spline law has free points"));
                            }
                        }
                    }
                    SegmentSpec::Move { to_deg, law }
                }
                other => {
                    return Err(src.err_at(
                        s.kind.span(),
                        &format!("{sec}.type"),
                        format!("unknown segment type `{other}`: use `move` or `dwell`"),
                    ))
                }
            };
            segments.push(ProfileSegment { master_deg, spec });
        }
        let p = Profile { master_rpm, start_deg, segments, limits };
        p.validate().map_err(|m| src.err("profile", m))?;
        Ok(p)
    }

    /// Rules a profile must satisfy, as a message.
    fn validate(&self) -> std::result::Result<(), String> {
        let mut at = self.start_deg;
        for (i, s) in self.segments.iter().enumerate() {
            if let SegmentSpec::Move { to_deg, .. } = s.spec {
                if (to_deg - at).abs() < MIN_STROKE_DEG {
                    return Err(format!(
                        "segment[{}] moves from {at}° to {to_deg}°: a move shorter than {MIN_STROKE_DEG}° (use a dwell)",
                        i + 1
                    ));
                }
                at = to_deg;
            }
        }
        let net = at - self.start_deg;
        let turns = (net / 360.0).round();
        if (net - 360.0 * turns).abs() > 1e-9 * net.abs().max(1.0) {
            return Err(format!(
                "the cycle ends at {at}° but starts at {}°: a periodic cycle must return to its start (or advance by whole turns)",
                self.start_deg
            ));
        }
        Ok(())
    }

    /// Override the master speed.
    pub fn with_rpm(mut self, rpm: f64) -> Result<Profile> {
        if rpm.is_finite() && rpm > 1e6 {
            return Err(Error::input(format!("setting `rpm` = {rpm:e}: above 1e6 rpm no drive samples a cam")));
        }
        if !(rpm.is_finite() && rpm > 0.0) {
            return Err(Error::input(format!("setting `rpm` = {rpm}: the master speed must be a finite number > 0")));
        }
        self.master_rpm = rpm;
        Ok(self)
    }

    /// Scale every move so that the largest stroke becomes `stroke_deg`
    /// (within [`MIN_STROKE_DEG`, `MAX_STROKE_DEG`])
    /// (all strokes by the same factor, which keeps the cycle periodic).
    pub fn with_stroke(mut self, stroke_deg: f64) -> Result<Profile> {
        if !(stroke_deg.is_finite() && stroke_deg > 0.0) {
            return Err(Error::input(format!("setting `stroke_deg` = {stroke_deg:e}: the stroke must be a finite number > 0")));
        }
        if !(MIN_STROKE_DEG..=MAX_STROKE_DEG).contains(&stroke_deg) {
            return Err(Error::input(format!(
                "setting `stroke_deg` = {stroke_deg:e}: the stroke must lie in [{MIN_STROKE_DEG:e}, {MAX_STROKE_DEG:e}] degrees (an encoder's resolution to 100 turns)"
            )));
        }
        let mut at = self.start_deg;
        let mut max: f64 = 0.0;
        for s in &self.segments {
            if let SegmentSpec::Move { to_deg, .. } = s.spec {
                max = max.max((to_deg - at).abs());
                at = to_deg;
            }
        }
        if max == 0.0 {
            return Err(Error::input("setting `stroke_deg`: the profile has no move to scale"));
        }
        if at != self.start_deg {
            return Err(Error::input(
                "setting `stroke_deg`: the profile advances by whole turns per cycle; scaling its strokes would break that",
            ));
        }
        let f = stroke_deg / max;
        let start = self.start_deg;
        for s in &mut self.segments {
            if let SegmentSpec::Move { to_deg, law } = &mut s.spec {
                *to_deg = start + (*to_deg - start) * f;
                if let LawSpec::Spline { free_deg: Some(pts), .. } = law {
                    pts.iter_mut().for_each(|q| *q = start + (*q - start) * f);
                }
            }
        }
        Ok(self)
    }

    /// Replace the law of every move.
    pub fn with_law(mut self, law: &LawSpec) -> Profile {
        for s in &mut self.segments {
            if let SegmentSpec::Move { law: l, .. } = &mut s.spec {
                *l = law.clone();
            }
        }
        self
    }

    /// The motion law in SI.
    pub fn build(&self) -> Result<MotionLaw> {
        self.validate().map_err(Error::input)?;
        let deg = std::f64::consts::PI / 180.0;
        let sec_per_master_deg = 1.0 / (6.0 * self.master_rpm);
        let cycle_deg: f64 = self.segments.iter().map(|s| s.master_deg).sum();
        let period = cycle_deg * sec_per_master_deg;
        let mut t = 0.0;
        let mut master = 0.0;
        let mut at = self.start_deg;
        let mut segments = vec![];
        for s in &self.segments {
            let t0 = t;
            master += s.master_deg;
            t = master * sec_per_master_deg;
            let (theta1, motion, intervals) = match &s.spec {
                SegmentSpec::Dwell => (at, Motion::Dwell, 1),
                SegmentSpec::Move { to_deg, law } => match law {
                    LawSpec::Classic(c) => (*to_deg, Motion::Classic(c.shape()), 1),
                    LawSpec::Spline { degree, intervals, free_deg } => {
                        let basis = SplineBasis::new(*degree, *intervals)?;
                        let (q0, qn) = (at * deg, to_deg * deg);
                        let free = match free_deg {
                            Some(p) => {
                                if p.len() != basis.free_count() || p.iter().any(|v| !v.is_finite()) {
                                    return Err(Error::input(format!(
                                        "{}: needs {} finite free points, got {:?}",
                                        law.name(),
                                        basis.free_count(),
                                        p
                                    )));
                                }
                                p.iter().map(|v| v * deg).collect()
                            }
                            None => basis.from_345(q0, qn),
                        };
                        (*to_deg, Motion::Poly(PiecewisePoly { coeffs: basis.coeffs(q0, qn, &free) }), *intervals)
                    }
                },
            };
            segments.push(Segment { t0, dt: t - t0, theta0: at * deg, theta1: theta1 * deg, motion, intervals });
            at = theta1;
        }
        let advance = (at - self.start_deg) * deg;
        Ok(MotionLaw { period, cycle_deg, advance, segments })
    }
}

/// Smallest stroke `--stroke-deg` takes [deg]: about an encoder's resolution.
pub const MIN_STROKE_DEG: f64 = 1e-3;
/// Largest stroke `--stroke-deg` takes [deg]: 100 turns.
pub const MAX_STROKE_DEG: f64 = 36_000.0;
/// Largest angle a profile file takes [deg] (start, targets, segment lengths): 1000 turns.
pub const MAX_ANGLE_DEG: f64 = 360_000.0;
