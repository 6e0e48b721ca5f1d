//! Machine files (TOML). Every quantity carries its unit in the key; human units
//! (mm, mH, µF as `uf`, µs as `us`, rpm) are accepted beside SI (`docs/files.md`).

use super::*;
use crate::config::{read, Int, Num, Rule, Source};
use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MachineFile {
    #[allow(dead_code)]
    name: Option<String>,
    #[allow(dead_code)]
    notes: Option<String>,
    mechanism: MechanismFile,
    friction: Option<FrictionFile>,
    motor: MotorFile,
    drive: DriveFile,
    bus: BusFile,
    gear: Option<GearFile>,
    simulation: Option<SimulationFile>,
}

/// Flat (not a tagged enum): serde's tagged enums lose the value positions.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MechanismFile {
    #[serde(rename = "type")]
    kind: toml::Spanned<String>,
    crank_radius_m: Num,
    crank_radius_mm: Num,
    rod_length_m: Num,
    rod_length_mm: Num,
    offset_m: Num,
    offset_mm: Num,
    slider_mass_kg: Num,
    rod_mass_kg: Num,
    rod_com_fraction: Num,
    rod_inertia_kgm2: Num,
    crank_inertia_kgm2: Num,
    slider_axis: Option<SliderAxis>,
    gravity_m_s2: Num,
    /// Table: CSV path, relative to the machine file.
    file: Option<String>,
    /// Where traces determined the mechanism (`ecocam identify`), degrees mechanism side.
    identified_range_deg: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrictionFile {
    viscous_nms_per_rad: Num,
    coulomb_nm: Num,
    coulomb_smoothing_rad_s: Num,
    coulomb_smoothing_rpm: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GearFile {
    ratio: Num,
    inertia_kgm2: Num,
    viscous_nms_per_rad: Num,
    coulomb_nm: Num,
    coulomb_smoothing_rad_s: Num,
    coulomb_smoothing_rpm: Num,
}

/// The `[motor]` keys (also the entries of a motor catalogue, beside `name`).
#[derive(Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct MotorFile {
    /// A name (required in a motor catalogue, optional in a machine file).
    pub(crate) name: Option<String>,
    pole_pairs: Int,
    resistance_ohm: Num,
    ld_h: Num,
    ld_mh: Num,
    lq_h: Num,
    lq_mh: Num,
    kt_nm_per_a: Num,
    torque_max_nm: Num,
    rotor_inertia_kgm2: Num,
    rated_torque_nm: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DriveFile {
    kp_pos_per_s: Num,
    kff_pos: Num,
    kp_vel_as_per_rad: Num,
    ki_vel_a_per_rad: Num,
    kp_cur_v_per_a: Num,
    ki_cur_v_per_as: Num,
    tp_s: Num,
    tp_us: Num,
    tv_s: Num,
    tv_us: Num,
    ti_s: Num,
    ti_us: Num,
    n_sub: Int,
    current_bandwidth_rad_s: Num,
    velocity_bandwidth_rad_s: Num,
    velocity_integral_ratio: Num,
    position_bandwidth_rad_s: Num,
}

/// The `[bus]` keys (also the common bus of a machine of several axes).
#[derive(Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct BusFile {
    capacitance_f: Num,
    capacitance_uf: Num,
    vdc_v: Num,
    vbrake_v: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SimulationFile {
    warmup_cycles: Int,
}

const RPM: f64 = std::f64::consts::TAU / 60.0;

impl Machine {
    /// Load a machine file; a table mechanism's CSV is read relative to it.
    pub fn from_file(path: &Path) -> Result<Machine> {
        let text = read(path)?;
        let name = path.display().to_string();
        Machine::from_toml(Source { file: &name, text: &text }, path.parent())
    }

    /// Parse machine TOML text; `dir` resolves a table mechanism's CSV.
    pub fn from_toml(src: Source, dir: Option<&Path>) -> Result<Machine> {
        let f: MachineFile = src.parse()?;
        let mech = &f.mechanism;
        let s = "mechanism";
        let mechanism = match mech.kind.get_ref().as_str() {
            "slider-crank" => {
                if mech.file.is_some() {
                    return Err(src.err(s, "`file` belongs to a `table` mechanism, not a slider-crank"));
                }
                let r = src.quantity(
                    s,
                    &[("crank_radius_m", &mech.crank_radius_m, 1.0), ("crank_radius_mm", &mech.crank_radius_mm, 1e-3)],
                    Rule::Positive,
                    None,
                )?;
                let l = src.quantity(
                    s,
                    &[("rod_length_m", &mech.rod_length_m, 1.0), ("rod_length_mm", &mech.rod_length_mm, 1e-3)],
                    Rule::Positive,
                    None,
                )?;
                let e =
                    src.quantity(s, &[("offset_m", &mech.offset_m, 1.0), ("offset_mm", &mech.offset_mm, 1e-3)], Rule::Finite, Some(0.0))?;
                if l <= r + e.abs() {
                    return Err(src.err(
                        s,
                        format!(
                            "rod_length {l} m <= crank_radius {r} m + |offset| {} m: the slider-crank locks (needs l > r + |e|)",
                            e.abs()
                        ),
                    ));
                }
                Mechanism::SliderCrank(SliderCrank {
                    r,
                    l,
                    e,
                    m_s: src.num(s, "slider_mass_kg", &mech.slider_mass_kg, Rule::Positive, None)?,
                    m_b: src.num(s, "rod_mass_kg", &mech.rod_mass_kg, Rule::Positive, None)?,
                    a: src.num(s, "rod_com_fraction", &mech.rod_com_fraction, Rule::Range(0.0, 1.0), Some(0.5))?,
                    j_b: src.num(s, "rod_inertia_kgm2", &mech.rod_inertia_kgm2, Rule::Positive, None)?,
                    j_c: src.num(s, "crank_inertia_kgm2", &mech.crank_inertia_kgm2, Rule::Positive, None)?,
                    axis: mech.slider_axis.unwrap_or(SliderAxis::Vertical),
                    g: src.num(s, "gravity_m_s2", &mech.gravity_m_s2, Rule::NonNegative, Some(9.81))?,
                })
            }
            "table" => {
                let geometry = [
                    &mech.crank_radius_m,
                    &mech.crank_radius_mm,
                    &mech.rod_length_m,
                    &mech.rod_length_mm,
                    &mech.slider_mass_kg,
                    &mech.rod_mass_kg,
                ];
                if geometry.iter().any(|v| v.is_some()) || mech.slider_axis.is_some() {
                    return Err(src.err(s, "a `table` mechanism takes only `file`: geometry and masses belong to a slider-crank"));
                }
                let file = mech.file.as_ref().ok_or_else(|| src.err(s, "missing field `file` (the CSV table of a `table` mechanism)"))?;
                let p = dir.map_or_else(|| Path::new(file).to_path_buf(), |d| d.join(file));
                Mechanism::Table(load_table(&p)?)
            }
            other => {
                return Err(src.err_at(
                    mech.kind.span(),
                    "mechanism.type",
                    format!("unknown mechanism type `{other}`: use `slider-crank` or `table`"),
                ))
            }
        };
        let friction = match &f.friction {
            None => Friction { b: 0.0, mc: 0.0, w_eps: 1.0 },
            Some(fr) => {
                let s = "friction";
                Friction {
                    b: src.num(s, "viscous_nms_per_rad", &fr.viscous_nms_per_rad, Rule::NonNegative, Some(0.0))?,
                    mc: src.num(s, "coulomb_nm", &fr.coulomb_nm, Rule::NonNegative, Some(0.0))?,
                    w_eps: src.quantity(
                        s,
                        &[
                            ("coulomb_smoothing_rad_s", &fr.coulomb_smoothing_rad_s, 1.0),
                            ("coulomb_smoothing_rpm", &fr.coulomb_smoothing_rpm, RPM),
                        ],
                        Rule::Positive,
                        Some(0.05),
                    )?,
                }
            }
        };
        let motor = motor_of(&src, "motor", &f.motor)?;
        let d = &f.drive;
        let s = "drive";
        let t_i = src.quantity(s, &[("ti_s", &d.ti_s, 1.0), ("ti_us", &d.ti_us, 1e-6)], Rule::Positive, None)?;
        let t_p = src.quantity(s, &[("tp_s", &d.tp_s, 1.0), ("tp_us", &d.tp_us, 1e-6)], Rule::Positive, None)?;
        let t_v = src.quantity(s, &[("tv_s", &d.tv_s, 1.0), ("tv_us", &d.tv_us, 1e-6)], Rule::Positive, None)?;
        let multiple = |name: &str, t: f64| -> Result<u32> {
            let k = (t / t_i).round();
            if k < 1.0 || ((t / t_i) - k).abs() > 1e-9 * k {
                return Err(src.err(s, format!("{name} = {t} s is not an integer multiple of the current period ti = {t_i} s")));
            }
            Ok(k as u32)
        };
        // Each loop by its gains or by its bandwidth (model §3a), not both.
        let one_of = |loop_: &str, gains: &[(&str, &Num)], bw: (&str, &Num)| -> Result<Option<f64>> {
            let given: Vec<&str> = gains.iter().filter(|g| g.1.is_some()).map(|g| g.0).collect();
            match (bw.1.is_some(), given.is_empty()) {
                (true, false) => Err(src.err(
                    s,
                    format!("the {loop_} loop is given twice: `{}` and `{}`; keep the gains or the bandwidth", bw.0, given.join("`, `")),
                )),
                (true, true) => Ok(Some(src.num(s, bw.0, bw.1, Rule::Positive, None)?)),
                (false, _) => Ok(None),
            }
        };
        let w_cur = one_of(
            "current",
            &[("kp_cur_v_per_a", &d.kp_cur_v_per_a), ("ki_cur_v_per_as", &d.ki_cur_v_per_as)],
            ("current_bandwidth_rad_s", &d.current_bandwidth_rad_s),
        )?;
        let w_vel = one_of(
            "velocity",
            &[("kp_vel_as_per_rad", &d.kp_vel_as_per_rad), ("ki_vel_a_per_rad", &d.ki_vel_a_per_rad)],
            ("velocity_bandwidth_rad_s", &d.velocity_bandwidth_rad_s),
        )?;
        let w_pos = one_of("position", &[("kp_pos_per_s", &d.kp_pos_per_s)], ("position_bandwidth_rad_s", &d.position_bandwidth_rad_s))?;
        // Every loop without gains or bandwidth, named at once (not one key at a time).
        let missing: Vec<&str> = [
            (w_pos.is_none() && d.kp_pos_per_s.is_none(), "position: `kp_pos_per_s` or `position_bandwidth_rad_s`"),
            (
                w_vel.is_none() && (d.kp_vel_as_per_rad.is_none() || d.ki_vel_a_per_rad.is_none()),
                "velocity: `kp_vel_as_per_rad` and `ki_vel_a_per_rad`, or `velocity_bandwidth_rad_s`",
            ),
            (
                w_cur.is_none() && (d.kp_cur_v_per_a.is_none() || d.ki_cur_v_per_as.is_none()),
                "current: `kp_cur_v_per_a` and `ki_cur_v_per_as`, or `current_bandwidth_rad_s`",
            ),
        ]
        .into_iter()
        .filter_map(|(m, w)| m.then_some(w))
        .collect();
        if missing.len() > 1 {
            return Err(src.err(s, format!("the loops need their gains or bandwidths (model §3, §3a); missing for {}", missing.join("; "))));
        }
        if w_vel.is_none() && d.velocity_integral_ratio.is_some() {
            return Err(src.err(s, "`velocity_integral_ratio` belongs to `velocity_bandwidth_rad_s` (model §3a)"));
        }
        let ratio = src.num(
            s,
            "velocity_integral_ratio",
            &d.velocity_integral_ratio,
            Rule::Positive,
            Some(crate::machine::VELOCITY_INTEGRAL_RATIO),
        )?;
        let gain = |key: &str, v: &Num, bw: Option<f64>| -> Result<f64> {
            if bw.is_some() {
                Ok(0.0)
            } else {
                src.num(s, key, v, Rule::NonNegative, None)
            }
        };
        let drive = Drive {
            kp_pos: gain("kp_pos_per_s", &d.kp_pos_per_s, w_pos)?,
            kff_pos: src.num(s, "kff_pos", &d.kff_pos, Rule::Finite, Some(1.0))?,
            kp_vel: gain("kp_vel_as_per_rad", &d.kp_vel_as_per_rad, w_vel)?,
            ki_vel: gain("ki_vel_a_per_rad", &d.ki_vel_a_per_rad, w_vel)?,
            kp_cur: gain("kp_cur_v_per_a", &d.kp_cur_v_per_a, w_cur)?,
            ki_cur: gain("ki_cur_v_per_as", &d.ki_cur_v_per_as, w_cur)?,
            t_i,
            pos_every: multiple("tp", t_p)?,
            vel_every: multiple("tv", t_v)?,
            n_sub: src.int(s, "n_sub", &d.n_sub, 1, 1024, Some(4))? as u32,
            bandwidths: (w_cur.is_some() || w_vel.is_some() || w_pos.is_some()).then_some(crate::machine::Bandwidths {
                current_rad_s: w_cur,
                velocity_rad_s: w_vel,
                velocity_integral_ratio: ratio,
                position_rad_s: w_pos,
            }),
        };
        // A bandwidth at or above the Nyquist rate of its loop cannot be sampled.
        for (key, w, t) in
            [("current_bandwidth_rad_s", w_cur, t_i), ("velocity_bandwidth_rad_s", w_vel, t_v), ("position_bandwidth_rad_s", w_pos, t_p)]
        {
            if let Some(w) = w {
                if w * t > std::f64::consts::PI {
                    return Err(src.err(s, format!("{key} = {w}: ω T = {:.3} with T = {t:e} s is beyond the loop's Nyquist limit π (lower the bandwidth or the period)", w * t)));
                }
            }
        }
        let bus = bus_of(&src, "bus", &f.bus)?;
        let gear = match &f.gear {
            None => Gear::direct(),
            Some(g) => {
                let s = "gear";
                Gear {
                    ratio: src.num(s, "ratio", &g.ratio, Rule::Range(1e-3, 1e4), None)?,
                    inertia: src.num(s, "inertia_kgm2", &g.inertia_kgm2, Rule::NonNegative, Some(0.0))?,
                    friction: Friction {
                        b: src.num(s, "viscous_nms_per_rad", &g.viscous_nms_per_rad, Rule::NonNegative, Some(0.0))?,
                        mc: src.num(s, "coulomb_nm", &g.coulomb_nm, Rule::NonNegative, Some(0.0))?,
                        // model §1a: ω_εg defaults to the mechanism's ω_ε.
                        w_eps: src.quantity(
                            s,
                            &[
                                ("coulomb_smoothing_rad_s", &g.coulomb_smoothing_rad_s, 1.0),
                                ("coulomb_smoothing_rpm", &g.coulomb_smoothing_rpm, RPM),
                            ],
                            Rule::Positive,
                            Some(friction.w_eps),
                        )?,
                    },
                }
            }
        };
        let warmup_cycles = match &f.simulation {
            None => 1,
            Some(sim) => src.int("simulation", "warmup_cycles", &sim.warmup_cycles, 0, 1000, Some(1))? as u32,
        };
        let identified_range = match &f.mechanism.identified_range_deg {
            None => None,
            Some(r) => match r.as_slice() {
                [lo, hi] if lo.is_finite() && hi.is_finite() && lo < hi && hi - lo < 360.0 => Some([lo.to_radians(), hi.to_radians()]),
                _ => {
                    return Err(src.err(
                        "mechanism",
                        format!("identified_range_deg = {r:?}: must be [lo, hi], two finite angles with lo < hi within one turn"),
                    ))
                }
            },
        };
        let mut m = Machine { mechanism, friction, motor, drive, bus, gear, warmup_cycles, identified_range };
        m.tune();
        // Gains given directly get the bandwidths' Nyquist rule too (model §3a).
        for (key, w, t) in m.loop_bandwidths() {
            if w * t > std::f64::consts::PI {
                return Err(src.err(
                    "drive",
                    format!("{key}: these gains make a loop of bandwidth {w:.4e} rad/s, ω T = {:.3} with T = {t:e} s, beyond the loop's Nyquist limit π (lower the gain or the period)", w * t),
                ));
            }
        }
        Ok(m)
    }
}

/// The `[bus]` keys of `section` as a `Bus`.
pub(crate) fn bus_of(src: &Source, s: &str, b: &BusFile) -> Result<Bus> {
    let bus = Bus {
        c: src.quantity(
            s,
            &[("capacitance_f", &b.capacitance_f, 1.0), ("capacitance_uf", &b.capacitance_uf, 1e-6)],
            Rule::Positive,
            None,
        )?,
        vdc: src.num(s, "vdc_v", &b.vdc_v, Rule::Positive, None)?,
        vbrake: src.num(s, "vbrake_v", &b.vbrake_v, Rule::Positive, None)?,
    };
    if bus.vbrake <= bus.vdc {
        return Err(src.err(s, format!("vbrake_v = {} V must be above vdc_v = {} V", bus.vbrake, bus.vdc)));
    }
    Ok(bus)
}

/// The `[motor]` keys of `section` as a `Motor`.
pub(crate) fn motor_of(src: &Source, s: &str, m: &MotorFile) -> Result<Motor> {
    let motor = Motor {
        pole_pairs: src.int(s, "pole_pairs", &m.pole_pairs, 1, 1000, None)? as u32,
        rs: src.num(s, "resistance_ohm", &m.resistance_ohm, Rule::Positive, None)?,
        ld: src.quantity(s, &[("ld_h", &m.ld_h, 1.0), ("ld_mh", &m.ld_mh, 1e-3)], Rule::Positive, None)?,
        lq: src.quantity(s, &[("lq_h", &m.lq_h, 1.0), ("lq_mh", &m.lq_mh, 1e-3)], Rule::Positive, None)?,
        kt: src.num(s, "kt_nm_per_a", &m.kt_nm_per_a, Rule::Positive, None)?,
        m_max: src.num(s, "torque_max_nm", &m.torque_max_nm, Rule::Positive, None)?,
        rotor_inertia: src.num(s, "rotor_inertia_kgm2", &m.rotor_inertia_kgm2, Rule::NonNegative, Some(0.0))?,
        rated_torque: m
            .rated_torque_nm
            .as_ref()
            .map(|_| src.num(s, "rated_torque_nm", &m.rated_torque_nm, Rule::Positive, None))
            .transpose()?,
    };
    if let Some(r) = motor.rated_torque {
        if r > motor.m_max {
            return Err(src.err(
                s,
                format!(
                    "rated_torque_nm = {r} N m is above torque_max_nm = {} N m: the continuous torque cannot exceed the peak",
                    motor.m_max
                ),
            ));
        }
    }
    Ok(motor)
}

/// Read a mechanism table: CSV with header `theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm`,
/// rows on a uniform grid `0, 360/n, …` over one turn (the last node is not repeated).
pub fn load_table(path: &Path) -> Result<MechTable> {
    let text = read(path)?;
    parse_table(&path.display().to_string(), &text)
}

/// How far a table's `dj` may lie from the slope of the periodic cubic
/// spline through its `j`, relative to the largest such slope.
pub const DJ_TOLERANCE: f64 = 0.25;

/// Parse a mechanism table CSV (`theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm`); `file` names it in messages.
pub fn parse_table(file: &str, text: &str) -> Result<MechTable> {
    const HEADER: [&str; 4] = ["theta_deg", "j_kgm2", "dj_kgm2_per_rad", "dw_nm"];
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let (hl, header) = lines.next().ok_or_else(|| Error::input(format!("{file}: empty mechanism table")))?;
    let cols: Vec<_> = header.split(',').map(str::trim).collect();
    if cols != HEADER {
        return Err(Error::input(format!("{file}:{}: header must be `{}`, found `{header}`", hl + 1, HEADER.join(","))));
    }
    let (mut th, mut j, mut dj, mut dw) = (vec![], vec![], vec![], vec![]);
    for (ln, line) in lines {
        let vals: Vec<_> = line.split(',').map(str::trim).collect();
        if vals.len() != 4 {
            return Err(Error::input(format!("{file}:{}: expected 4 columns, found {}", ln + 1, vals.len())));
        }
        let mut row = [0.0; 4];
        for (c, v) in vals.iter().enumerate() {
            row[c] = v
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| Error::input(format!("{file}:{}: {} = `{v}` is not a finite number", ln + 1, HEADER[c])))?;
        }
        if row[1] <= 0.0 {
            return Err(Error::input(format!("{file}:{}: j_kgm2 = {} must be > 0", ln + 1, row[1])));
        }
        th.push((ln, row[0]));
        j.push(row[1]);
        dj.push(row[2]);
        dw.push(row[3]);
    }
    let n = j.len();
    if n < 8 {
        return Err(Error::input(format!("{file}: a mechanism table needs at least 8 rows over one turn, found {n}")));
    }
    let step = 360.0 / n as f64;
    for (i, &(ln, t)) in th.iter().enumerate() {
        if (t - i as f64 * step).abs() > 1e-6 {
            return Err(Error::input(format!(
                "{file}:{}: theta_deg = {t}: rows must lie on the uniform grid i*360/{n} (expected {}), covering one turn without repeating 360",
                ln + 1,
                i as f64 * step
            )));
        }
    }
    // dj must be the derivative of j, at every table size: a column in other
    // units, negated, scaled, zeroed or of another quantity moves the energy
    // (5 % measured) long before it bends the inertia visibly. Compared with
    // the slopes of the periodic cubic spline through j (fourth order: on the
    // reference slider-crank at 8 rows within 15 % of its largest |dJ/dθ|,
    // at 12 within 2.5 %, at 16 within 0.7 %, at 64 within 2e-5; the
    // tolerance of 25 % lets 8 rows pass and still refuses a halved dj).
    let h = std::f64::consts::TAU / n as f64;
    let slopes = crate::numeric::periodic_spline_slopes(&j, h);
    let big = slopes.iter().map(|m| m.abs()).fold(0.0, f64::max).max(1e-6 * j.iter().sum::<f64>() / n as f64);
    let tol = DJ_TOLERANCE * big;
    let bad: Vec<usize> = (0..n).filter(|&i| (dj[i] - slopes[i]).abs() > tol).collect();
    if let Some(&i) = bad.first() {
        let rows: Vec<String> = bad.iter().take(8).map(|&k| (th[k].0 + 1).to_string()).collect();
        return Err(Error::input(format!(
            "{file}:{}: dj_kgm2_per_rad disagrees with j_kgm2 on {} of {n} rows (lines {}{}): dj = {:.6e} where the periodic spline through j has slope {:.6e} kg m²/rad (tolerance {:.0} % of its largest, {tol:.3e}); dj must be dJ/dθ in kg m² per radian",
            th[i].0 + 1,
            bad.len(),
            rows.join(", "),
            if bad.len() > 8 { ", …" } else { "" },
            dj[i],
            slopes[i],
            100.0 * DJ_TOLERANCE
        )));
    }
    let t = MechTable::new(j, dj, dw);
    let scale: f64 = t.dw.iter().map(|x| x.abs()).sum::<f64>() * std::f64::consts::TAU / n as f64;
    if t.potential_drift().abs() > 1e-6 * scale.max(1e-12) {
        return Err(Error::input(format!(
            "{file}: dw_nm integrates to {:.6e} J over one turn; a potential (gravity, springs) must come back to its start value",
            t.potential_drift()
        )));
    }
    Ok(t)
}
