//! What a design sweep writes beside its results: per duty-cycle point, the
//! ranking of the designs that meet every limit (`designs.csv`), and the
//! Pareto front of energy against peak motor torque (`pareto.csv`,
//! `pareto.svg`), infeasible designs shown apart with the limit that excludes them.

use super::{Row, Sweep};
use crate::report::svg::{self, esc};
use std::fmt::Write;

/// One design of one duty-cycle point, as ranked.
#[derive(Clone, Debug, PartialEq)]
pub struct Ranked<'a> {
    /// Index of the duty-cycle point (0, 1, … in sweep order).
    pub duty: usize,
    /// The point's row.
    pub row: &'a Row,
    /// Rank among the feasible designs of its duty point (1 = best); `None` if excluded.
    pub rank: Option<usize>,
    /// Energy of the point's result [J] (optimum, or the 3-4-5 law for `simulate`).
    pub energy_j: Option<f64>,
    /// Peak motor torque of that result [N m].
    pub peak_torque_nm: Option<f64>,
    /// Its torque limit [N m].
    pub torque_limit_nm: f64,
    /// Its rated (RMS) torque limit [N m], if the motor has one.
    pub rated_torque_nm: Option<f64>,
    /// On the energy / peak-torque Pareto front of its duty point.
    pub on_front: bool,
}

/// The second quantity of a Pareto front, beside the energy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Front {
    /// The peak motor torque (the largest of a machine's axes): the motor's size.
    PeakTorque,
    /// The peak mains power of a machine of several axes: the supply module's size.
    PeakGridPower,
}

impl Front {
    fn of(self, r: &Row, optimum: bool) -> Option<f64> {
        match (self, optimum) {
            (Front::PeakTorque, true) => r.peak_torque_nm,
            (Front::PeakTorque, false) => r.baseline_peak_torque_nm,
            (Front::PeakGridPower, true) => r.peak_grid_power_w.map(|w| w / 1e3),
            (Front::PeakGridPower, false) => r.baseline_peak_grid_power_w.map(|w| w / 1e3),
        }
    }
    fn label(self) -> &'static str {
        match self {
            Front::PeakTorque => "peak motor torque [N m]",
            Front::PeakGridPower => "peak mains power [kW]",
        }
    }
    fn column(self) -> &'static str {
        match self {
            Front::PeakTorque => "peak_torque_nm",
            Front::PeakGridPower => "peak_grid_power_kw",
        }
    }
}

/// Rank every row of a design sweep per duty-cycle point: feasible designs
/// by energy (ties by peak torque), best first, then the excluded ones.
pub fn rank<'a>(sw: &Sweep, rows: &'a [Row]) -> Vec<Ranked<'a>> {
    rank_by(sw, rows, Front::PeakTorque)
}

/// The same, the Pareto front (`Ranked::on_front`, `peak_torque_nm` holding
/// the second quantity) of energy against `front`.
pub fn rank_by<'a>(sw: &Sweep, rows: &'a [Row], front: Front) -> Vec<Ranked<'a>> {
    let points = sw.points();
    let mut duty_keys: Vec<String> = vec![];
    let mut out: Vec<Ranked> = vec![];
    for r in rows {
        let Some(p) = points.get(r.index) else { continue };
        let dk = p.duty_key();
        let duty = duty_keys.iter().position(|k| *k == dk).unwrap_or_else(|| {
            duty_keys.push(dk);
            duty_keys.len() - 1
        });
        let lim = sw.limits_of(p);
        let (energy_j, peak_torque_nm) =
            if r.energy_j.is_some() { (r.energy_j, front.of(r, true)) } else { (r.baseline_energy_j, front.of(r, false)) };
        out.push(Ranked {
            duty,
            row: r,
            rank: None,
            energy_j,
            peak_torque_nm,
            torque_limit_nm: lim.torque_nm,
            rated_torque_nm: lim.rms_torque_nm,
            on_front: false,
        });
    }
    let key = |x: &Ranked| (x.energy_j.unwrap_or(f64::INFINITY), x.peak_torque_nm.unwrap_or(f64::INFINITY), x.row.index);
    out.sort_by(|a, b| {
        let fa = a.row.feasible && a.energy_j.is_some();
        let fb = b.row.feasible && b.energy_j.is_some();
        a.duty.cmp(&b.duty).then(fb.cmp(&fa)).then_with(|| {
            let (ka, kb) = (key(a), key(b));
            ka.0.total_cmp(&kb.0).then(ka.1.total_cmp(&kb.1)).then(ka.2.cmp(&kb.2))
        })
    });
    let mut n = 0;
    let mut duty = usize::MAX;
    for x in out.iter_mut() {
        if x.duty != duty {
            duty = x.duty;
            n = 0;
        }
        if x.row.feasible && x.energy_j.is_some() {
            n += 1;
            x.rank = Some(n);
        }
    }
    // Pareto front of the feasible designs: no other is at least as good in
    // both energy and peak torque and better in one.
    let feasible: Vec<(usize, f64, f64)> =
        out.iter().filter(|x| x.rank.is_some()).map(|x| (x.duty, x.energy_j.unwrap(), x.peak_torque_nm.unwrap_or(f64::INFINITY))).collect();
    for x in out.iter_mut().filter(|x| x.rank.is_some()) {
        let (e, t) = (x.energy_j.unwrap(), x.peak_torque_nm.unwrap_or(f64::INFINITY));
        x.on_front = !feasible.iter().any(|&(d, e2, t2)| d == x.duty && e2 <= e && t2 <= t && (e2 < e || t2 < t));
    }
    out
}

fn num(v: Option<f64>) -> String {
    v.map_or(String::new(), |x| format!("{x}"))
}

fn axes_of(sw: &Sweep) -> Vec<String> {
    sw.designs.as_ref().map_or(vec![], |d| d.axes.iter().map(|a| a.name().to_string()).collect())
}

fn design_cells(r: &Row, axes: &[String]) -> String {
    axes.iter()
        .map(|a| r.design.get(a).map_or(String::new(), |v| v.as_str().map_or_else(|| v.to_string(), str::to_string)))
        .map(|c| format!(",{c}"))
        .collect()
}

/// `designs.csv`: per duty-cycle point the designs that meet every limit,
/// best first, then the excluded ones with the limit that excludes them.
pub fn designs_csv(sw: &Sweep, rows: &[Row]) -> String {
    let axes = axes_of(sw);
    let ranked = rank(sw, rows);
    let mut s = format!(
        "duty_point,rpm,stroke_deg,dwell_deg,spline,intervals,rank{},energy_j,energy_vs_best_pct,peak_torque_nm,torque_limit_nm,rms_torque_nm,rated_torque_nm,max_tracking_error_rad,feasible,excluded_by,index,law_file\n",
        axes.iter().map(|a| format!(",{a}")).collect::<String>()
    );
    let mut best: Vec<(usize, f64)> = vec![];
    for x in &ranked {
        if x.rank == Some(1) {
            best.push((x.duty, x.energy_j.unwrap()));
        }
    }
    for x in &ranked {
        let r = x.row;
        let b = best.iter().find(|(d, _)| *d == x.duty).map(|b| b.1);
        let vs = match (x.energy_j, b) {
            (Some(e), Some(b)) if x.rank.is_some() => format!("{:.4}", 100.0 * (e / b - 1.0)),
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}{},{},{},{},{},{},{},{},{},\"{}\",{},{}",
            x.duty,
            r.rpm,
            num(r.stroke_deg),
            num(r.dwell_deg),
            r.spline,
            r.intervals,
            x.rank.map_or("-".to_string(), |k| k.to_string()),
            design_cells(r, &axes),
            num(x.energy_j),
            vs,
            num(x.peak_torque_nm),
            x.torque_limit_nm,
            num(r.rms_torque_nm),
            num(x.rated_torque_nm),
            num(r.max_tracking_error_rad),
            r.feasible,
            r.reason.as_deref().unwrap_or("").replace('"', "'"),
            r.index,
            r.law_file.as_deref().unwrap_or("")
        );
    }
    s
}

/// `pareto.csv` (`pareto_power.csv`): every design with its energy, peak
/// torque (peak mains power) and whether it is on the front of its duty point.
pub fn pareto_csv(sw: &Sweep, rows: &[Row], front: Front) -> String {
    let axes = axes_of(sw);
    let mut s = format!(
        "duty_point{},energy_j,{},feasible,on_front,excluded_by,index\n",
        axes.iter().map(|a| format!(",{a}")).collect::<String>(),
        front.column()
    );
    for x in rank_by(sw, rows, front) {
        let _ = writeln!(
            s,
            "{}{},{},{},{},{},\"{}\",{}",
            x.duty,
            design_cells(x.row, &axes),
            num(x.energy_j),
            num(x.peak_torque_nm),
            x.rank.is_some(),
            x.on_front,
            x.row.reason.as_deref().unwrap_or("").replace('"', "'"),
            x.row.index
        );
    }
    s
}

/// The short name of the limit that excludes a design, from its reason.
fn excluded_by(reason: Option<&str>) -> &'static str {
    let r = reason.unwrap_or("").to_lowercase();
    if r.contains("rms torque") {
        "RMS torque"
    } else if r.contains("tracking") {
        "tracking"
    } else if r.contains("torque") {
        "peak torque"
    } else if r.contains("rms current") {
        "RMS current"
    } else if r.is_empty() {
        "no result"
    } else {
        "other"
    }
}

/// `pareto.svg`: energy against peak motor torque, one panel per duty point
/// (at most 12); the front joined, infeasible designs as grey crosses
/// labelled with the limit that excludes them.
pub fn pareto_svg(sw: &Sweep, rows: &[Row], front: Front) -> String {
    let ranked = rank_by(sw, rows, front);
    let unit = if front == Front::PeakGridPower { "kW" } else { "N m" };
    let n_duty = ranked.iter().map(|x| x.duty + 1).max().unwrap_or(0).min(12);
    let (pw, ph, left, top, gap) = (620.0, 300.0, 80.0, 40.0, 60.0);
    let (w, h) = (left + pw + 220.0, top + n_duty.max(1) as f64 * (ph + gap));
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11"><rect width="100%" height="100%" fill="white"/>"#
    );
    let _ = writeln!(
        s,
        r#"<text x="10" y="20" font-size="13">{}: designs, mains energy per cycle against {} (front: feasible, not dominated)</text>"#,
        esc(&sw.name),
        front.label()
    );
    for d in 0..n_duty {
        let pts: Vec<&Ranked> = ranked.iter().filter(|x| x.duty == d && x.energy_j.is_some() && x.peak_torque_nm.is_some()).collect();
        let py = top + d as f64 * (ph + gap);
        let rng = |v: Vec<f64>| {
            let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            if !lo.is_finite() {
                (0.0, 1.0)
            } else {
                let pad = 0.06 * (hi - lo).max(1e-9 * (1.0 + hi.abs()));
                (lo - pad, hi + pad)
            }
        };
        let (x0, x1) = rng(pts.iter().map(|x| x.peak_torque_nm.unwrap()).collect());
        let (y0, y1) = rng(pts.iter().map(|x| x.energy_j.unwrap()).collect());
        let sx = |x: f64| left + (x - x0) / (x1 - x0) * pw;
        let sy = |y: f64| py + ph - (y - y0) / (y1 - y0) * ph;
        let _ = writeln!(s, r##"<rect x="{left}" y="{py}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##);
        if let Some(r) = pts.first() {
            let _ = writeln!(
                s,
                r#"<text x="{left}" y="{:.1}">duty point {d}: {} rpm, stroke {}, {} n = {}</text>"#,
                py - 6.0,
                r.row.rpm,
                r.row.stroke_deg.map_or("of the profile".into(), |v| format!("{v}°")),
                r.row.spline,
                r.row.intervals
            );
        }
        for xv in svg::ticks(x0, x1, 6) {
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" y1="{py}" x2="{x:.1}" y2="{:.1}" stroke="#eee"/><text class="tick" x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                py + ph,
                py + ph + 14.0,
                svg::fmt_tick(xv),
                x = sx(xv)
            );
        }
        for yv in svg::ticks(y0, y1, 5) {
            let _ = writeln!(
                s,
                r##"<line x1="{left}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#eee"/><text class="tick" x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                left + pw,
                left - 4.0,
                sy(yv) + 4.0,
                svg::fmt_tick(yv),
                y = sy(yv)
            );
        }
        let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#, left + pw / 2.0, py + ph + 30.0, front.label());
        let _ = writeln!(
            s,
            r#"<text x="16" y="{:.1}" transform="rotate(-90 16 {:.1})" text-anchor="middle">energy [J]</text>"#,
            py + ph / 2.0,
            py + ph / 2.0
        );
        let mut front: Vec<(f64, f64)> =
            pts.iter().filter(|x| x.on_front).map(|x| (x.peak_torque_nm.unwrap(), x.energy_j.unwrap())).collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        let line: String = front.iter().map(|(x, y)| format!("{:.1},{:.1} ", sx(*x), sy(*y))).collect();
        let _ = writeln!(s, r##"<polyline fill="none" stroke="#d62728" stroke-width="1.5" points="{}"/>"##, line.trim_end());
        // Every point named: a tooltip always, a visible label (its design
        // values, e.g. `3.0 / R-1.0`) where it collides with no other label
        // or marker — the front first, then the feasible, then the excluded.
        let mut labels = svg::Labels::new([left, py, left + pw, py + ph]);
        let at = |x: &Ranked| (sx(x.peak_torque_nm.unwrap()), sy(x.energy_j.unwrap()));
        for x in &pts {
            let (cx, cy) = at(x);
            labels.reserve([cx - 4.5, cy - 4.5, cx + 4.5, cy + 4.5]);
        }
        let mut order: Vec<&&Ranked> = pts.iter().collect();
        order.sort_by_key(|x| (!x.on_front, x.rank.is_none(), x.rank));
        for x in order {
            let (cx, cy) = at(x);
            let label = super::design::describe(&x.row.design);
            let short = short_label(&x.row.design);
            if let Some(rank) = x.rank {
                let fill = if x.on_front { "#d62728" } else { "#1f77b4" };
                let _ = writeln!(
                    s,
                    r#"<circle cx="{cx:.1}" cy="{cy:.1}" r="4" fill="{fill}"><title>{} — {:.3} J, {:.2} {unit}, rank {}</title></circle>"#,
                    esc(&label),
                    x.energy_j.unwrap(),
                    x.peak_torque_nm.unwrap(),
                    rank
                );
                if let Some((lx, ly, anchor)) = labels.place(cx, cy, &short, 9.0) {
                    let _ = writeln!(
                        s,
                        r#"<text class="label" x="{lx:.1}" y="{ly:.1}" text-anchor="{anchor}" font-size="9">{}</text>"#,
                        esc(&short)
                    );
                }
            } else {
                let why = excluded_by(x.row.reason.as_deref());
                let _ = writeln!(
                    s,
                    r##"<path d="M{:.1},{:.1}l7,7m0,-7l-7,7" stroke="#999" stroke-width="1.5"><title>{} — {:.3} J, {:.2} {unit}, excluded by {why}: {}</title></path>"##,
                    cx - 3.5,
                    cy - 3.5,
                    esc(&label),
                    x.energy_j.unwrap(),
                    x.peak_torque_nm.unwrap(),
                    esc(x.row.reason.as_deref().unwrap_or(""))
                );
                let text = format!("{short}: {why}");
                if let Some((lx, ly, anchor)) = labels.place(cx, cy, &text, 9.0) {
                    let _ = writeln!(
                        s,
                        r##"<text class="label" x="{lx:.1}" y="{ly:.1}" text-anchor="{anchor}" fill="#999" font-size="9">{}</text>"##,
                        esc(&text)
                    );
                }
            }
        }
        let lx = left + pw + 12.0;
        let _ = writeln!(
            s,
            r##"<circle cx="{lx}" cy="{:.1}" r="4" fill="#d62728"/><text x="{:.1}" y="{:.1}">on the front</text>"##,
            py + 12.0,
            lx + 10.0,
            py + 16.0
        );
        let _ = writeln!(
            s,
            r##"<circle cx="{lx}" cy="{:.1}" r="4" fill="#1f77b4"/><text x="{:.1}" y="{:.1}">feasible, dominated</text>"##,
            py + 30.0,
            lx + 10.0,
            py + 34.0
        );
        let _ = writeln!(
            s,
            r##"<path d="M{:.1},{:.1}l7,7m0,-7l-7,7" stroke="#999" stroke-width="1.5"/><text x="{:.1}" y="{:.1}">excluded (the limit named)</text>"##,
            lx - 3.5,
            py + 44.5,
            lx + 10.0,
            py + 52.0
        );
        if let Some(r) = pts.first() {
            let axes: Vec<&str> = r.row.design.iter().map(|(k, _)| k.as_str()).collect();
            let _ = writeln!(s, r#"<text x="{lx}" y="{:.1}" font-size="10">labels: {}</text>"#, py + 70.0, esc(&axes.join(" / ")));
        }
        for (k, x) in pts.iter().filter(|x| x.on_front).enumerate().take(12) {
            let _ = writeln!(
                s,
                r#"<text x="{lx}" y="{:.1}" font-size="10">{}</text>"#,
                py + 86.0 + 14.0 * k as f64,
                esc(&super::design::describe(&x.row.design))
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

/// A design's values alone, `3.0 / R-1.0` (the axes are named in the legend).
fn short_label(d: &super::design::Design) -> String {
    d.iter().map(|(_, v)| v.as_str().map_or_else(|| v.to_string(), str::to_string)).collect::<Vec<_>>().join(" / ")
}
