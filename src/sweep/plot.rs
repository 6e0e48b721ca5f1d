//! Sweep plots: the saving map over master speed × stroke, and energy against
//! speed for the baseline and the optimal laws.

use super::Row;
use crate::report::svg::{self, Figure, Panel, Series, COLORS};
use std::fmt::Write;

/// The rows of the first spline, intervals, dwell and design of the sweep (one
/// map; a design sweep ranks its designs in `designs.csv`).
fn first_slice(rows: &[Row]) -> Vec<&Row> {
    let Some(r0) = rows.first() else { return vec![] };
    rows.iter()
        .filter(|r| r.spline == r0.spline && r.intervals == r0.intervals && r.dwell_deg == r0.dwell_deg && r.design == r0.design)
        .collect()
}

/// The saving over speed × stroke as an SVG map (infeasible cells marked, starred where the 3-4-5 law breaks the torque limit).
pub fn saving_map(name: &str, rows: &[Row]) -> String {
    let sel = first_slice(rows);
    let mut xs: Vec<f64> = sel.iter().map(|r| r.rpm).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut ys: Vec<f64> = sel.iter().map(|r| r.stroke_deg.unwrap_or(f64::NAN)).collect();
    ys.sort_by(f64::total_cmp);
    ys.dedup_by(|a, b| a == b || (a.is_nan() && b.is_nan()));
    let (cw, ch, left, top) = (70.0, 34.0, 90.0, 50.0);
    let (w, h) = (left + cw * xs.len() as f64 + 30.0, top + ch * ys.len() as f64 + 60.0);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11"><rect width="100%" height="100%" fill="white"/>"#
    );
    let title = sel.first().map_or(String::new(), |r| {
        format!("{name}: energy saving of the optimal {} spline (n = {}) against 3-4-5 [%]", r.spline, r.intervals)
    });
    let _ = writeln!(s, r#"<text x="10" y="20" font-size="13">{title}</text>"#);
    for (j, y) in ys.iter().enumerate() {
        let yy = top + ch * (ys.len() - 1 - j) as f64;
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#,
            left - 6.0,
            yy + ch / 2.0 + 4.0,
            if y.is_nan() { "profile".into() } else { format!("{y:.0}°") }
        );
        for (i, x) in xs.iter().enumerate() {
            let r = sel.iter().find(|r| r.rpm == *x && (r.stroke_deg.unwrap_or(f64::NAN) == *y || (y.is_nan() && r.stroke_deg.is_none())));
            let xx = left + cw * i as f64;
            let (fill, label) = match r {
                Some(r) if r.feasible => {
                    let v = r.saving_pct.unwrap_or(0.0);
                    let g = (v / 50.0).clamp(0.0, 1.0);
                    // * : the 3-4-5 law itself breaks the limits, so the optimum may cost more.
                    let star = if r.baseline_feasible == Some(false) { "*" } else { "" };
                    (
                        format!("rgb({},{},{})", (255.0 - 200.0 * g) as u8, (255.0 - 80.0 * g) as u8, (255.0 - 200.0 * g) as u8),
                        r.saving_pct.map_or("-".into(), |v| format!("{v:.1}{star}")),
                    )
                }
                Some(_) => ("#f4b6b6".to_string(), "infeasible".to_string()),
                None => ("#eeeeee".to_string(), "".to_string()),
            };
            let tip = match r {
                Some(r) => format!(
                    "{x} rpm, stroke {}: {}",
                    if y.is_nan() { "of the profile".into() } else { format!("{y}°") },
                    if r.feasible {
                        format!(
                            "{:.4} J, saving {:.2} % against the 3-4-5 law's {:.4} J",
                            r.energy_j.unwrap_or(f64::NAN),
                            r.saving_pct.unwrap_or(f64::NAN),
                            r.baseline_energy_j.unwrap_or(f64::NAN)
                        )
                    } else {
                        format!("infeasible: {}", r.reason.as_deref().unwrap_or("a limit breaks"))
                    }
                ),
                None => "no point".into(),
            };
            let _ = writeln!(
                s,
                r##"<rect x="{xx:.1}" y="{yy:.1}" width="{cw}" height="{ch}" fill="{fill}" stroke="#999"><title>{}</title></rect>"##,
                svg::esc(&tip)
            );
            let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{label}</text>"#, xx + cw / 2.0, yy + ch / 2.0 + 4.0);
        }
    }
    for (i, x) in xs.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{x:.0}</text>"#,
            left + cw * (i as f64 + 0.5),
            top + ch * ys.len() as f64 + 16.0
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">master speed [rpm]; rows: stroke</text>"#,
        left + cw * xs.len() as f64 / 2.0,
        h - 24.0
    );
    let _ = writeln!(
        s,
        r#"<text x="10" y="{:.1}">* the 3-4-5 law breaks the torque limit there: the feasible optimum may cost more</text>"#,
        h - 6.0
    );
    s.push_str("</svg>\n");
    s
}

/// Baseline and optimal energy against speed, as SVG.
pub fn energy_vs_speed(name: &str, rows: &[Row]) -> String {
    let Some(r0) = rows.first() else {
        return Figure { title: name.into(), x_label: "master speed [rpm]".into(), panels: vec![] }.render();
    };
    let same = |r: &&Row| r.stroke_deg == r0.stroke_deg && r.dwell_deg == r0.dwell_deg && r.design == r0.design;
    let mut series = vec![];
    let mut base: Vec<(f64, f64)> = rows
        .iter()
        .filter(same)
        .filter(|r| r.spline == r0.spline && r.intervals == r0.intervals)
        .filter_map(|r| r.baseline_energy_j.map(|e| (r.rpm, e)))
        .collect();
    base.sort_by(|a, b| a.0.total_cmp(&b.0));
    series.push(Series { name: "3-4-5".into(), points: base, color: COLORS[0] });
    let mut kinds: Vec<(String, usize)> = rows.iter().map(|r| (r.spline.clone(), r.intervals)).collect();
    kinds.sort();
    kinds.dedup();
    for (i, (sp, n)) in kinds.iter().enumerate() {
        let mut pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(same)
            .filter(|r| &r.spline == sp && r.intervals == *n && r.feasible)
            .filter_map(|r| r.energy_j.map(|e| (r.rpm, e)))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        if !pts.is_empty() {
            series.push(Series { name: format!("optimal {sp} n={n}"), points: pts, color: COLORS[(i + 1) % COLORS.len()] });
        }
    }
    let stroke = r0.stroke_deg.map_or("profile's".into(), |s| format!("{s:.0}°"));
    Figure {
        title: format!("{name}: mains energy per cycle, stroke {stroke}"),
        x_label: "master speed [rpm]".into(),
        panels: vec![Panel { y_label: "energy per cycle [J]".into(), series }],
    }
    .render()
}
