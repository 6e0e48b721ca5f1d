//! What `ecocam identify` reports: text, JSON and the two plots.

use super::svg::{Figure, Panel, Series, COLORS};
use crate::identify::replay::Replay;
use crate::identify::{Blind, Fit, Parameter, Parts, TraceFit};

/// One trace in the report: what the fit took from it, and its replay.
#[derive(serde::Serialize)]
pub struct TraceReport<'a> {
    /// What the fit took from it.
    #[serde(flatten)]
    pub fit: &'a TraceFit,
    /// The law that ran (`--profile`), re-simulated at the trace's speed.
    pub replay: Option<Replay>,
}

/// The JSON of `identify --json` (docs/identify.md).
#[derive(serde::Serialize)]
pub struct IdentifyReport<'a> {
    /// The nominal machine (a file, or "reference").
    pub nominal: &'a str,
    /// The fitted machine file written.
    pub fitted: &'a str,
    /// Its mechanism table.
    pub table: &'a str,
    /// What was fitted.
    pub fit: Parts,
    /// Every fitted quantity.
    pub parameters: &'a [Parameter],
    /// RMS torque residual of the windows, motor side [N m].
    pub residual_rms_nm: f64,
    /// Share of the windows' torque explained.
    pub r2: f64,
    /// The traversed (identified) range, mechanism side [deg].
    pub identified_range_deg: [f64; 2],
    /// Per trace.
    pub traces: Vec<TraceReport<'a>>,
    /// What the traces do not determine.
    pub blind: &'a [Blind],
    /// Notes (kept parts, fall-backs).
    pub notes: &'a [String],
}

impl IdentifyReport<'_> {
    /// The text report.
    pub fn text(&self) -> String {
        let mut s = format!("ecocam identify: {} → {}\n", self.nominal, self.fitted);
        s += &format!(
            "identified range {:.2}° … {:.2}° (mechanism side); residual {:.4} N m RMS, R² = {:.6}\n",
            self.identified_range_deg[0], self.identified_range_deg[1], self.residual_rms_nm, self.r2
        );
        for t in &self.traces {
            let f = t.fit;
            s += &format!(
                "  trace {}: {:.3} s, {} position / {} torque samples ({}), {} windows, {}, torque channel {:+.4} ms late\n",
                f.file,
                f.duration_s,
                f.position_samples,
                f.torque_samples,
                f.torque_from,
                f.windows,
                match (f.period_s, f.cycles) {
                    (Some(p), Some(c)) => format!("period {p:.5} s ({c:.2} cycles)"),
                    _ => "period not found (under 1.5 cycles)".into(),
                },
                f.current_delay_s * 1e3
            );
            if let Some(r) = &t.replay {
                s += &format!(
                    "    law at {:.2} rpm: {:.3} J/cycle on the nominal machine, {:.3} J on the fitted; torque vs measured {:.3} N m RMS (nominal {:.3}); tracking {:.4} rad measured, {:.4} simulated\n",
                    r.master_rpm,
                    r.energy_nominal_j,
                    r.energy_fitted_j,
                    r.torque_rms_difference_fitted_nm,
                    r.torque_rms_difference_nominal_nm,
                    r.max_tracking_error_measured_rad,
                    r.max_tracking_error_simulated_rad
                );
            }
        }
        s += &format!("{:<18} {:>9} {:>14} {:>14} {:>12}  determined\n", "parameter", "at", "value", "nominal", "std error");
        for p in self.parameters {
            s += &format!(
                "{:<18} {:>9} {:>14.6e} {:>14.6e} {:>12.3e}  {}  [{}]\n",
                p.name,
                p.at_deg.map_or(String::new(), |a| format!("{a:.2}°")),
                p.value,
                p.nominal,
                p.std_error,
                if p.determined { "yes" } else { "no (leans on the nominal)" },
                p.unit
            );
        }
        for b in self.blind {
            s += &format!("NOT DETERMINED: {}\n", b.words);
        }
        for n in self.notes {
            s += &format!("note: {n}\n");
        }
        s
    }
}

/// `torque_fit.svg`: measured and fitted torque (window means) over time, a panel per trace.
pub fn torque_figure(fit: &Fit) -> Figure {
    let panels = fit
        .torque_windows
        .iter()
        .map(|(file, v)| Panel {
            y_label: format!("M_m [N m] {file}"),
            series: vec![
                Series { name: "measured".into(), points: v.iter().map(|p| (p.0, p.1)).collect(), color: COLORS[0] },
                Series { name: "fitted".into(), points: v.iter().map(|p| (p.0, p.2)).collect(), color: COLORS[1] },
            ],
        })
        .collect();
    Figure { title: "Motor torque: measured and fitted (window means)".into(), x_label: "t [s]".into(), panels }
}

/// `inertia.svg`: `J(θ)` and `W'(θ)` fitted with their 95 % band, beside the nominal.
pub fn inertia_figure(fit: &Fit) -> Figure {
    let [lo, hi] = fit.range_rad;
    let pts: Vec<f64> = (0..=200).map(|k| lo + (hi - lo) * k as f64 / 200.0).collect();
    let bands: Vec<_> = pts.iter().map(|&th| (th.to_degrees(), fit.band(th), fit.nominal.mechanism.eval(th))).collect();
    type Band = ([f64; 2], [f64; 2]);
    let panel = |label: &str, pick: fn(&Band) -> [f64; 2], nom: fn(&crate::machine::MechPoint) -> f64| Panel {
        y_label: label.into(),
        series: vec![
            Series { name: "fitted".into(), points: bands.iter().map(|(d, b, _)| (*d, pick(b)[0])).collect(), color: COLORS[1] },
            Series {
                name: "+95 %".into(),
                points: bands.iter().map(|(d, b, _)| (*d, pick(b)[0] + 1.96 * pick(b)[1])).collect(),
                color: COLORS[4],
            },
            Series {
                name: "−95 %".into(),
                points: bands.iter().map(|(d, b, _)| (*d, pick(b)[0] - 1.96 * pick(b)[1])).collect(),
                color: COLORS[4],
            },
            Series { name: "nominal".into(), points: bands.iter().map(|(d, _, q)| (*d, nom(q))).collect(), color: COLORS[0] },
        ],
    };
    Figure {
        title: "Mechanism as identified (mechanism side), 95 % band, beside the nominal".into(),
        x_label: "θ [deg]".into(),
        panels: vec![panel("J [kg m²]", |b| b.0, |q| q.j), panel("dW/dθ [N m]", |b| b.1, |q| q.dw)],
    }
}
