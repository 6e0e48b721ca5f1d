//! The fitted machine: the mechanism as a table over the whole turn (the
//! fit inside the identified range, the nominal machine joined smoothly
//! outside it), the fitted friction and motor, and the machine file that
//! every command reads.

use super::Fit;
use crate::error::{Error, Result};
use crate::machine::Machine;
use crate::machine::{Friction, MechTable, Mechanism};
use std::f64::consts::{PI, TAU};

/// Rows of the fitted mechanism table over one turn (0.5°).
pub const TABLE_ROWS: usize = 720;
/// The correction fades out over this angle beyond the range [deg], or a third of the gap if that is less.
pub const TAPER_DEG: f64 = 15.0;

/// The embedded default machine as a file (`identify` without `--machine`).
pub const REFERENCE_MACHINE_TOML: &str = include_str!("../../sweeps/reference/machine.toml");

/// `½ (1 + cos πu)` on `[0, 1]` and its derivative.
fn fade(u: f64) -> (f64, f64) {
    if u >= 1.0 {
        (0.0, 0.0)
    } else {
        (0.5 * (1.0 + (PI * u).cos()), -0.5 * PI * (PI * u).sin())
    }
}

impl Fit {
    /// The mechanism table of the fitted machine, mechanism side, on
    /// `TABLE_ROWS` nodes over one turn: `(J, J', W')` per node.
    pub fn table_columns(&self) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
        let [lo, hi] = self.range_rad;
        let centre = 0.5 * (lo + hi);
        let gap = TAU - (hi - lo);
        let tau = TAPER_DEG.to_radians().min(gap / 3.0);
        let n = TABLE_ROWS;
        let h = TAU / n as f64;
        let (mut j, mut dj, mut dw) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let (lo_c, hi_c) = (self.correction_with_slope(lo), self.correction_with_slope(hi));
        let mut bump = vec![0.0; n];
        for k in 0..n {
            let a = k as f64 * h;
            // The angle of this node nearest the range.
            let th = a - TAU * ((a - centre) / TAU).round();
            let q = self.nominal.mechanism.eval(th);
            let (cj, cjp, cw) = if th < lo || th > hi {
                let (edge, (ej, ejp, ew, ewp), side) = if th < lo { (lo, lo_c, -1.0) } else { (hi, hi_c, 1.0) };
                let d = (th - edge).abs();
                let (f, fp) = fade(d / tau);
                let lin_j = ej + ejp * (th - edge);
                let lin_w = ew + ewp * (th - edge);
                if d > tau {
                    // Beyond the fade: the bump that closes the potential.
                    let g = gap - 2.0 * tau;
                    let u = (th - (hi + tau)).rem_euclid(TAU) / g;
                    if (0.0..=1.0).contains(&u) {
                        bump[k] = (PI * u).sin().powi(2);
                    }
                }
                (lin_j * f, ejp * f + lin_j * fp * side / tau, lin_w * f)
            } else {
                let (a, b, c) = self.correction(th);
                (a, b, c)
            };
            j[k] = q.j + cj;
            dj[k] = q.dj + cjp;
            dw[k] = q.dw + cw;
        }
        // A potential comes back to its value over a turn: the fit's W' moved
        // its integral, the bump outside the range puts it back.
        let drift: f64 = dw.iter().sum::<f64>() * h;
        let area: f64 = bump.iter().sum::<f64>() * h;
        if area > 0.0 {
            for k in 0..n {
                dw[k] -= drift / area * bump[k];
            }
        }
        if let Some(k) = (0..n).find(|&k| !(j[k] > 0.0)) {
            return Err(Error::Undetermined(format!(
                "the fitted mechanism's inertia is {:.4e} kg m² at {:.1}° (outside the traced range, where the fit fades into the nominal machine): not a mechanism. Nothing written",
                j[k],
                k as f64 * 360.0 / n as f64
            )));
        }
        Ok((j, dj, dw))
    }

    /// Corrections of `J`, `J'`, `W'` and the slope of `W'` at `th`.
    fn correction_with_slope(&self, th: f64) -> (f64, f64, f64, f64) {
        let (_, bd) = self.basis.eval(th);
        let k = self.basis.terms;
        let (a, b, c) = self.correction(th);
        let cwp: f64 = (0..k).map(|i| self.p[k + i] * bd[i]).sum();
        (a, b, c, cwp)
    }

    /// The fitted machine itself (what the written file reads back to).
    pub fn machine(&self) -> Result<Machine> {
        let (j, dj, dw) = self.table_columns()?;
        let mut m = self.nominal.clone();
        m.mechanism = Mechanism::Table(MechTable::new(j, dj, dw));
        let (b, mc) = self.friction();
        // The values as the file writes them, so that the file reads back to this machine.
        m.friction = Friction { b: round6(b.max(0.0)), mc: round6(mc.max(0.0)), w_eps: m.friction.w_eps };
        m.motor.rs = round6(self.rs);
        m.motor.kt = round6(self.kt());
        m.identified_range = Some(self.range_rad);
        m.tune();
        Ok(m)
    }

    /// The mechanism table as CSV (docs/files.md, "Mechanism table").
    pub fn table_csv(&self) -> Result<String> {
        let (j, dj, dw) = self.table_columns()?;
        let mut s = format!(
            "# mechanism fitted by ecocam identify over {:.3}° … {:.3}° (mechanism side); outside it the nominal machine, joined smoothly\ntheta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n",
            self.range_rad[0].to_degrees(),
            self.range_rad[1].to_degrees()
        );
        for k in 0..j.len() {
            s += &format!("{},{:.12e},{:.12e},{:.12e}\n", k as f64 * 360.0 / j.len() as f64, j[k], dj[k], dw[k]);
        }
        Ok(s)
    }

    /// The fitted machine file: the nominal file's text with `[mechanism]`
    /// a table (`table_file`, relative to the machine file) and its
    /// identified range, the fitted friction and motor, and a header saying
    /// what was fitted from which trace.
    pub fn machine_toml(&self, nominal_text: &str, nominal_name: &str, table_file: &str) -> Result<String> {
        let mut doc: toml::Table = nominal_text.parse().map_err(|e| Error::input(format!("{nominal_name}: {e}")))?;
        let mut mech = toml::Table::new();
        mech.insert("type".into(), "table".into());
        mech.insert("file".into(), table_file.into());
        let [lo, hi] = self.range_rad;
        mech.insert(
            "identified_range_deg".into(),
            toml::Value::Array(vec![round6(lo.to_degrees()).into(), round6(hi.to_degrees()).into()]),
        );
        doc.insert("mechanism".into(), toml::Value::Table(mech));
        let (b, mc) = self.friction();
        if self.parts.friction {
            let fr = doc.entry("friction").or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if let Some(t) = fr.as_table_mut() {
                t.insert("viscous_nms_per_rad".into(), round6(b.max(0.0)).into());
                t.insert("coulomb_nm".into(), round6(mc.max(0.0)).into());
            }
        }
        if self.parts.motor {
            if let Some(t) = doc.get_mut("motor").and_then(|v| v.as_table_mut()) {
                t.insert("resistance_ohm".into(), round6(self.rs).into());
                t.insert("kt_nm_per_a".into(), round6(self.kt()).into());
            }
        }
        let name = doc.get("name").and_then(|v| v.as_str()).unwrap_or("machine").to_string();
        doc.insert("name".into(), format!("{name}, identified").into());
        doc.insert(
            "notes".into(),
            format!(
                "fitted by ecocam identify from {} on {}",
                self.traces.iter().map(|t| t.file.as_str()).collect::<Vec<_>>().join(", "),
                nominal_name
            )
            .into(),
        );
        let mut head = format!("# Fitted by `ecocam identify` from the nominal machine {nominal_name}.\n");
        for t in &self.traces {
            head += &format!(
                "# trace {}: {} position and {} torque samples ({}), {:.3} s{}, {:.2}° … {:.2}°\n",
                t.file,
                t.position_samples,
                t.torque_samples,
                t.torque_from,
                t.duration_s,
                t.cycles.map_or(String::new(), |c| format!(", {c:.2} cycles")),
                t.range_deg[0],
                t.range_deg[1]
            );
        }
        head += &format!(
            "# fitted: {}; residual {:.4} N m RMS, R² = {:.5}\n",
            [
                (self.parts.mechanism, "mechanism J(θ), W'(θ) (the table)"),
                (self.parts.friction, "friction b, M_c"),
                (self.parts.motor, "motor R_s, K_t")
            ]
            .iter()
            .filter(|p| p.0)
            .map(|p| p.1)
            .collect::<Vec<_>>()
            .join(", "),
            self.residual_rms_nm,
            self.r2
        );
        for b in &self.blind {
            head += &format!("# not determined: {}\n", b.words);
        }
        head += &format!(
            "# A law that leaves identified_range_deg by more than {}° is a violation: the model there is the nominal machine's.\n\n",
            crate::machine::RANGE_MARGIN_DEG
        );
        let body = toml::to_string(&doc).map_err(|e| Error::input(format!("writing the fitted machine: {e}")))?;
        Ok(head + &body)
    }
}

/// Six significant digits past the point where a value is written for a person to read.
fn round6(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let e = 10f64.powi(5 - x.abs().log10().floor() as i32);
    (x * e).round() / e
}
