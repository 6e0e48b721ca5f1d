//! A machine of several axes on one DC bus (`docs/model.md` §8): each axis a
//! one-axis machine (its own mechanism, gearbox, motor and drive) with its
//! own profile and phase, all from one master, sharing one rectifier,
//! capacitor and brake. The multi-axis machine file (`[[axis]]` tables,
//! `docs/files.md`) names each axis's machine and profile files.

use crate::config::{read, Num, Rule, Source};
use crate::error::{Error, Result};
use crate::law::{MotionLaw, Profile};
use crate::machine::file::{bus_of, BusFile};
use crate::machine::{Bus, Machine};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One axis of a machine.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Its name (unique in the machine).
    pub name: String,
    /// Its machine; its `bus` is the separate-bus comparison's.
    pub machine: Machine,
    /// Its duty cycle, at the machine's master speed.
    pub profile: Profile,
    /// How many master degrees late its law runs, in `[0, cycle)`.
    pub phase_deg: f64,
    /// Where the optimiser may move the phase [master deg], `lo ≤ phase ≤ hi`;
    /// `None`: fixed by the process.
    pub phase_free_deg: Option<(f64, f64)>,
    /// The machine and profile files it was read from (for `--out`).
    pub files: Option<(PathBuf, PathBuf)>,
}

/// Several axes from one master on one DC bus.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiAxis {
    /// Its name.
    pub name: String,
    /// Master speed [rpm]: every axis's profile runs at it.
    pub master_rpm: f64,
    /// The common bus (model §5, §8).
    pub bus: Bus,
    /// The axes, in the order their inverter energies are summed.
    pub axes: Vec<Axis>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MultiFile {
    name: Option<String>,
    #[allow(dead_code)]
    notes: Option<String>,
    master_rpm: Num,
    bus: BusFile,
    // Absent: no axes, said as such below rather than as a missing field.
    #[serde(default)]
    axis: Vec<AxisFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisFile {
    name: toml::Spanned<String>,
    machine: toml::Spanned<String>,
    profile: toml::Spanned<String>,
    phase_deg: Num,
    phase_free_deg: Option<toml::Spanned<Vec<f64>>>,
}

/// Whether machine-file text describes several axes (it has `[[axis]]` tables).
pub fn is_multi_axis(text: &str) -> bool {
    // `master_rpm` belongs to a machine of several axes alone: a file with it
    // and no `[[axis]]` is one whose axes are missing (said as such).
    toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("axis") || t.contains_key("master_rpm"))
}

/// Most axes on one bus: a machine of a thousand servo axes is beyond any
/// common bus, and the optimiser's variables grow with them.
pub const MAX_AXES: usize = 256;

impl MultiAxis {
    /// Load a multi-axis machine file; its axes' files are read relative to it.
    pub fn from_file(path: &Path) -> Result<MultiAxis> {
        let text = read(path)?;
        let name = path.display().to_string();
        MultiAxis::from_toml(Source { file: &name, text: &text }, path.parent())
    }

    /// Parse multi-axis machine text; `dir` resolves the axes' files.
    pub fn from_toml(src: Source, dir: Option<&Path>) -> Result<MultiAxis> {
        Self::from_toml_with(src, dir, None)
    }

    /// The same with the axes' machines given (a design sweep's, rewritten
    /// from their files) instead of read from their files.
    pub fn from_toml_with(src: Source, dir: Option<&Path>, machines: Option<&[Machine]>) -> Result<MultiAxis> {
        let f: MultiFile = src.parse()?;
        let master_rpm = src.num("machine", "master_rpm", &f.master_rpm, Rule::Positive, None)?;
        if master_rpm > 1e6 {
            return Err(src.err("master_rpm", format!("value {} must be at most 1e6 rpm", crate::config::short_num(master_rpm))));
        }
        let bus = bus_of(&src, "bus", &f.bus)?;
        if f.axis.is_empty() {
            return Err(src.err(
                "axis",
                "no axes: the file has master_rpm (a machine of several axes) but no [[axis]] table; add one [[axis]] per axis (name, machine, profile), or drop master_rpm and [bus]'s sharing for a one-axis machine file",
            ));
        }
        if f.axis.len() > MAX_AXES {
            return Err(src.err("axis", format!("{} axes: at most {MAX_AXES} on one bus", f.axis.len())));
        }
        let rel = |p: &str| dir.map_or_else(|| Path::new(p).to_path_buf(), |d| d.join(p));
        let mut axes: Vec<Axis> = vec![];
        for (i, a) in f.axis.iter().enumerate() {
            let sec = format!("axis[{}]", i + 1);
            let name = a.name.get_ref().trim().to_string();
            if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
                return Err(src.err_at(
                    a.name.span(),
                    &format!("{sec}.name"),
                    format!("`{}`: an axis name is letters, digits, `-` and `_` (it names files and sweep keys)", a.name.get_ref()),
                ));
            }
            if let Some(o) = axes.iter().position(|x| x.name == name) {
                return Err(src.err_at(
                    a.name.span(),
                    &format!("{sec}.name"),
                    format!("`{name}` is also the name of axis[{}]: names must be unique", o + 1),
                ));
            }
            let (mf, pf) = (rel(a.machine.get_ref()), rel(a.profile.get_ref()));
            let machine = match machines.and_then(|ms| ms.get(i)) {
                Some(m) => m.clone(),
                None => {
                    let text = read(&mf)?;
                    if is_multi_axis(&text) {
                        return Err(src.err_at(
                            a.machine.span(),
                            &format!("{sec}.machine"),
                            format!("{} is itself a machine of several axes: an axis names a one-axis machine file", mf.display()),
                        ));
                    }
                    Machine::from_toml(Source { file: &mf.display().to_string(), text: &text }, mf.parent())?
                }
            };
            let profile = Profile::from_file(&pf)?;
            let phase = src.num(
                &sec,
                "phase_deg",
                &a.phase_deg,
                Rule::Range(-crate::law::profile::MAX_ANGLE_DEG, crate::law::profile::MAX_ANGLE_DEG),
                Some(0.0),
            )?;
            let free = match &a.phase_free_deg {
                None => None,
                Some(v) => {
                    let field = format!("{sec}.phase_free_deg");
                    match v.get_ref().as_slice() {
                        [lo, hi] if lo.is_finite() && hi.is_finite() && lo <= hi => Some((*lo, *hi)),
                        [lo, hi] if lo.is_finite() && hi.is_finite() => {
                            return Err(src.err_at(v.span(), &field, format!("[{lo}, {hi}]: the range must run from low to high")))
                        }
                        [_, _] => return Err(src.err_at(v.span(), &field, "both ends must be finite numbers")),
                        other => {
                            return Err(src.err_at(v.span(), &field, format!("{} values: give [low, high] in master degrees", other.len())))
                        }
                    }
                }
            };
            axes.push(Axis { name, machine, profile, phase_deg: phase, phase_free_deg: free, files: Some((mf, pf)) });
        }
        let m = MultiAxis { name: f.name.unwrap_or_else(|| "machine".into()), master_rpm, bus, axes };
        m.validated().map_err(|e| Error::input(format!("{}: {}", src.file, e.message())))
    }

    /// The machine with its rules checked: one master cycle and current
    /// period for every axis, phases normalised into one cycle, each axis's
    /// free range within one cycle and holding its phase.
    pub fn validated(mut self) -> Result<MultiAxis> {
        let rpm = self.master_rpm;
        let mut cycle: Option<(f64, String)> = None;
        for (i, a) in self.axes.iter_mut().enumerate() {
            let sec = format!("axis[{}] `{}`", i + 1, a.name);
            a.profile = a.profile.clone().with_rpm(rpm).map_err(|e| Error::input(format!("{sec}: {}", e.message())))?;
            let c: f64 = a.profile.segments.iter().map(|s| s.master_deg).sum();
            match &cycle {
                None => cycle = Some((c, a.name.clone())),
                Some((c0, n0)) if (c - c0).abs() > 1e-9 * c0.abs() => {
                    return Err(Error::input(format!("{sec}: its profile spans {c}° of master, the profile of axis `{n0}` {c0}°: every axis's profile spans the same master cycle (model §8)")))
                }
                _ => {}
            }
            if let Some((lo, hi)) = a.phase_free_deg {
                if hi - lo > c {
                    return Err(Error::input(format!(
                        "{sec}: phase_free_deg = [{lo}, {hi}] spans {}°, more than the cycle of {c}° (a phase is within one cycle)",
                        hi - lo
                    )));
                }
                // Phases are compared modulo the cycle: 745° is -5° of a 750° cycle.
                let k = ((a.phase_deg - lo) / c).floor();
                let wrapped = a.phase_deg - k * c;
                if wrapped > hi {
                    return Err(Error::input(format!(
                        "{sec}: phase_deg = {} lies outside phase_free_deg = [{lo}, {hi}]: the given phase is the optimiser's start",
                        a.phase_deg
                    )));
                }
            }
        }
        // One bus, one voltage: each axis's drive limits its voltage by its
        // own file's bus, so that bus must be the common one's.
        for (i, a) in self.axes.iter().enumerate() {
            for (key, own, common) in [("vdc_v", a.machine.bus.vdc, self.bus.vdc), ("vbrake_v", a.machine.bus.vbrake, self.bus.vbrake)] {
                if (own - common).abs() > 1e-9 * common.abs().max(1.0) {
                    return Err(Error::input(format!(
                        "axis[{}] `{}`: its machine file's bus.{key} = {own} V, the common bus's {common} V: each axis's drive limits its voltage by its own bus, so a common bus must have the axes' voltages (set bus.{key} alike in both files)",
                        i + 1,
                        a.name
                    )));
                }
            }
        }
        let a0 = &self.axes[0];
        for (i, a) in self.axes.iter().enumerate().skip(1) {
            if (a.machine.drive.t_i - a0.machine.drive.t_i).abs() > 1e-12 * a0.machine.drive.t_i {
                return Err(Error::input(format!(
                    "axis[{}] `{}`: current period T_i = {} s, axis `{}` {} s: the axes of one bus share one current period (model §8)",
                    i + 1,
                    a.name,
                    a.machine.drive.t_i,
                    a0.name,
                    a0.machine.drive.t_i
                )));
            }
            if a.machine.warmup_cycles != a0.machine.warmup_cycles {
                return Err(Error::input(format!(
                    "axis[{}] `{}`: {} warm-up cycles, axis `{}` {}: all axes run the same warm-up cycles (model §8)",
                    i + 1,
                    a.name,
                    a.machine.warmup_cycles,
                    a0.name,
                    a0.machine.warmup_cycles
                )));
            }
        }
        let c = self.cycle_deg();
        for a in &mut self.axes {
            a.phase_deg = wrap_phase(a.phase_deg, c);
        }
        Ok(self)
    }

    /// The master cycle [master deg].
    pub fn cycle_deg(&self) -> f64 {
        self.axes[0].profile.segments.iter().map(|s| s.master_deg).sum()
    }

    /// The master period `T` [s].
    pub fn period_s(&self) -> f64 {
        self.cycle_deg() / (6.0 * self.master_rpm)
    }

    /// Another master speed for every axis (`--rpm`).
    pub fn with_rpm(mut self, rpm: f64) -> Result<MultiAxis> {
        Profile::reference().with_rpm(rpm)?;
        self.master_rpm = rpm;
        self.validated()
    }

    /// The delay `τ = φ/(6 n_master)` [s] of a phase `phase_deg` [master deg].
    pub fn tau_s(&self, phase_deg: f64) -> f64 {
        phase_deg / (6.0 * self.master_rpm)
    }

    /// Every axis's law, in axis order.
    pub fn laws(&self) -> Result<Vec<MotionLaw>> {
        self.axes.iter().map(|a| a.profile.build().map_err(|e| Error::input(format!("axis `{}`: {}", a.name, e.message())))).collect()
    }

    /// Axis `a`'s machine on the common bus instead of its own.
    pub fn on_common_bus(&self, a: usize) -> Machine {
        Machine { bus: self.bus.clone(), ..self.axes[a].machine.clone() }
    }

    /// The machine with axis `a`'s phase set (normalised into one cycle).
    pub fn with_phase(mut self, a: usize, phase_deg: f64) -> MultiAxis {
        let c = self.cycle_deg();
        self.axes[a].phase_deg = wrap_phase(phase_deg, c);
        self
    }

    /// The machine file of this machine, naming `files[a]` (machine, profile)
    /// for axis `a`, relative to the file's folder.
    pub fn to_toml(&self, title: &str, files: &[(String, String)]) -> String {
        let mut s = format!(
            "# {title}\nname = {:?}\nmaster_rpm = {:?}\n\n[bus]\ncapacitance_f = {:?}\nvdc_v = {:?}\nvbrake_v = {:?}\n",
            self.name, self.master_rpm, self.bus.c, self.bus.vdc, self.bus.vbrake
        );
        for (a, (mf, pf)) in self.axes.iter().zip(files) {
            s += &format!("\n[[axis]]\nname = {:?}\nmachine = {mf:?}\nprofile = {pf:?}\nphase_deg = {:?}\n", a.name, a.phase_deg);
            if let Some((lo, hi)) = a.phase_free_deg {
                s += &format!("phase_free_deg = [{lo:?}, {hi:?}]\n");
            }
        }
        s
    }
}

/// `phase` modulo `cycle` into `[0, cycle)` on a grid of 1e-9 master degrees:
/// a phase one cycle away is the same phase to the bit (`850.3 mod 750` is
/// 100.29999999999995 in f64, on the grid 100.3), and the grid is far below
/// any tick (1e-9° is 3e-13 s at 500 rpm).
pub fn wrap_phase(phase: f64, cycle: f64) -> f64 {
    let p = (phase.rem_euclid(cycle) * 1e9).round() / 1e9;
    if p >= cycle {
        0.0
    } else {
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_wrap_into_one_cycle() {
        assert_eq!(wrap_phase(0.0, 750.0), 0.0);
        assert_eq!(wrap_phase(750.0, 750.0), 0.0);
        assert_eq!(wrap_phase(-375.0, 750.0), 375.0);
        assert_eq!(wrap_phase(1125.0, 750.0), 375.0);
        assert_eq!(wrap_phase(850.3, 750.0).to_bits(), wrap_phase(100.3, 750.0).to_bits());
        assert_eq!(wrap_phase(100.3 - 1500.0, 750.0).to_bits(), 100.3f64.to_bits());
        assert_eq!(wrap_phase(-1e-300, 750.0).to_bits(), wrap_phase(-1e-300, 750.0).to_bits());
        assert!(wrap_phase(-1e-300, 750.0) < 750.0);
    }
}
