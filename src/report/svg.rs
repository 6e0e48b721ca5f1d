//! Minimal SVG charts: stacked panels sharing an x axis, ticks on 1-2-5
//! steps, a marker with a tooltip (`<title>`) on every point, and labels
//! placed where they collide with nothing (`Labels`). Written by hand:
//! plotting crates (plotters) lay text out with system fonts, which a
//! headless CI machine lacks, and these plots need a few hundred lines.

use std::fmt::Write;

/// One curve.
pub struct Series {
    /// Legend text.
    pub name: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// Stroke colour.
    pub color: &'static str,
}

/// One panel of stacked axes.
pub struct Panel {
    /// Y-axis label.
    pub y_label: String,
    /// The curves.
    pub series: Vec<Series>,
}

/// A figure of panels sharing the x axis.
pub struct Figure {
    /// Title.
    pub title: String,
    /// X-axis label.
    pub x_label: String,
    /// The panels, top to bottom.
    pub panels: Vec<Panel>,
}

/// Series colours, in order.
pub const COLORS: [&str; 6] = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"];

/// Round tick steps (1, 2, 5 × 10^k) covering [lo, hi].
pub(crate) fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-300);
    let raw = span / target as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let count = |s: f64| (span / s - target as f64).abs();
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).fold(10.0 * mag, |best, s| if count(s) < count(best) { s } else { best });
    let mut t = (lo / step).ceil() * step;
    let mut out = vec![];
    while t <= hi + 1e-9 * step {
        out.push(if t.abs() < 1e-12 * step { 0.0 } else { t });
        t += step;
    }
    out
}

pub(crate) fn fmt_tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-2 {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

pub(crate) fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * (1.0 + hi.abs()) {
        // One value: a span of 10 % around it (not ±1, which drew 499-501 rpm).
        let pad = (0.05 * lo.abs()).max(1e-9);
        return (lo - pad, hi + pad);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

impl Figure {
    /// The figure as an SVG document.
    pub fn render(&self) -> String {
        let (w, ph, left, right, top, gap) = (900.0, 200.0, 80.0, 170.0, 40.0, 30.0);
        let h = top + self.panels.len() as f64 * (ph + gap) + 30.0;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let _ = writeln!(s, r#"<text x="{}" y="22" font-size="15" text-anchor="middle">{}</text>"#, w / 2.0, esc(&self.title));
        let (x0, x1) = range(self.panels.iter().flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|p| p.0))));
        let pw = w - left - right;
        for (pi, p) in self.panels.iter().enumerate() {
            let py = top + pi as f64 * (ph + gap);
            let (y0, y1) = range(p.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
            let sx = |x: f64| left + (x - x0) / (x1 - x0) * pw;
            let sy = |y: f64| py + ph - (y - y0) / (y1 - y0) * ph;
            let _ = writeln!(s, r##"<rect x="{left}" y="{py}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##);
            for t in ticks(y0, y1, 5) {
                let y = sy(t);
                let _ = writeln!(s, r##"<line x1="{left}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}" stroke="#ddd"/>"##, left + pw);
                let _ =
                    writeln!(s, r#"<text class="tick" x="{:.2}" y="{:.2}" text-anchor="end">{}</text>"#, left - 5.0, y + 4.0, fmt_tick(t));
            }
            for t in ticks(x0, x1, 10) {
                let x = sx(t);
                let _ = writeln!(s, r##"<line x1="{x:.2}" y1="{py}" x2="{x:.2}" y2="{:.2}" stroke="#eee"/>"##, py + ph);
                if pi + 1 == self.panels.len() {
                    let _ = writeln!(
                        s,
                        r#"<text class="tick" x="{x:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
                        py + ph + 15.0,
                        fmt_tick(t)
                    );
                }
            }
            let _ = writeln!(
                s,
                r#"<text x="18" y="{:.2}" transform="rotate(-90 18 {:.2})" text-anchor="middle">{}</text>"#,
                py + ph / 2.0,
                py + ph / 2.0,
                esc(&p.y_label)
            );
            for (si, ser) in p.series.iter().enumerate() {
                let mut d = String::new();
                for &(x, y) in ser.points.iter().filter(|(x, y)| x.is_finite() && y.is_finite()) {
                    let _ = write!(d, "{:.2},{:.2} ", sx(x), sy(y));
                }
                let _ = writeln!(s, r#"<polyline fill="none" stroke="{}" stroke-width="1.3" points="{}"/>"#, ser.color, d.trim_end());
                // Markers where the points are few enough to tell apart (a series of one point is visible too).
                if ser.points.len() <= 200 {
                    for &(x, y) in ser.points.iter().filter(|(x, y)| x.is_finite() && y.is_finite()) {
                        let _ = writeln!(
                            s,
                            r#"<circle cx="{:.2}" cy="{:.2}" r="2.5" fill="{}"><title>{}: {} {}, {}</title></circle>"#,
                            sx(x),
                            sy(y),
                            ser.color,
                            esc(&ser.name),
                            esc(&self.x_label),
                            fmt_tick_exact(x),
                            fmt_tick_exact(y)
                        );
                    }
                }
                let ly = py + 15.0 + si as f64 * 16.0;
                let lx = left + pw + 10.0;
                let _ = writeln!(
                    s,
                    r#"<line x1="{lx}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="2"/>"#,
                    ly - 4.0,
                    lx + 18.0,
                    ly - 4.0,
                    ser.color
                );
                let _ = writeln!(s, r#"<text x="{:.1}" y="{ly:.1}">{}</text>"#, lx + 23.0, esc(&ser.name));
            }
        }
        let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#, left + pw / 2.0, h - 8.0, esc(&self.x_label));
        s.push_str("</svg>\n");
        s
    }
}

/// A value for a tooltip: 6 significant digits.
fn fmt_tick_exact(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e6 || v.abs() < 1e-3) {
        format!("{v:.5e}")
    } else {
        format!("{}", (v * 1e6).round() / 1e6)
    }
}

/// Text labels placed beside points so that no two overlap and none leaves
/// its panel: each label tries the right, left, top and bottom of its point
/// and is left out (its point keeps its tooltip) where all four collide.
pub(crate) struct Labels {
    bounds: [f64; 4],
    taken: Vec<[f64; 4]>,
}

/// Width of a label of `chars` characters at `font_px` (sans-serif, a
/// generous average so that real glyphs fit inside the box).
pub(crate) fn text_width(chars: usize, font_px: f64) -> f64 {
    0.62 * font_px * chars as f64
}

impl Labels {
    /// Labels inside the box `[x0, y0, x1, y1]`.
    pub(crate) fn new(bounds: [f64; 4]) -> Labels {
        Labels { bounds, taken: vec![] }
    }

    /// Keep `b` free (a marker).
    pub(crate) fn reserve(&mut self, b: [f64; 4]) {
        self.taken.push(b);
    }

    /// Where `text` goes beside the point `(cx, cy)`: `(x, y, anchor)` of an
    /// SVG `<text>`, or `None` where every side collides.
    pub(crate) fn place(&mut self, cx: f64, cy: f64, text: &str, font_px: f64) -> Option<(f64, f64, &'static str)> {
        let (w, h, gap) = (text_width(text.chars().count(), font_px), font_px, 6.0);
        let options = [
            ([cx + gap, cy - h / 2.0, cx + gap + w, cy + h / 2.0], (cx + gap, cy + h / 3.0, "start")),
            ([cx - gap - w, cy - h / 2.0, cx - gap, cy + h / 2.0], (cx - gap, cy + h / 3.0, "end")),
            ([cx - w / 2.0, cy - gap - h, cx + w / 2.0, cy - gap], (cx, cy - gap - h / 6.0, "middle")),
            ([cx - w / 2.0, cy + gap, cx + w / 2.0, cy + gap + h], (cx, cy + gap + 5.0 * h / 6.0, "middle")),
        ];
        let [bx0, by0, bx1, by1] = self.bounds;
        let overlaps = |a: &[f64; 4], b: &[f64; 4]| a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
        for (b, at) in options {
            if b[0] >= bx0 && b[2] <= bx1 && b[1] >= by0 && b[3] <= by1 && !self.taken.iter().any(|t| overlaps(t, &b)) {
                self.taken.push(b);
                return Some(at);
            }
        }
        None
    }
}

/// `t` as SVG text (`&`, `<`, `>` escaped).
pub(crate) fn esc(t: &str) -> String {
    t.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn labels_never_overlap_and_stay_inside() {
        // A tight cluster: the labels that fit are placed apart, the rest left out.
        let mut l = Labels::new([0.0, 0.0, 300.0, 200.0]);
        let mut boxes = vec![];
        for k in 0..40 {
            let (cx, cy) = (100.0 + (k % 5) as f64 * 3.0, 100.0 + (k / 5) as f64 * 2.0);
            if let Some((x, y, anchor)) = l.place(cx, cy, "3.0 / R-1.0", 10.0) {
                let w = text_width(11, 10.0);
                let x0 = match anchor {
                    "start" => x,
                    "end" => x - w,
                    _ => x - w / 2.0,
                };
                boxes.push([x0, y - 10.0, x0 + w, y + 2.0]);
            }
        }
        assert!((2..=8).contains(&boxes.len()), "{} placed", boxes.len());
        for (i, a) in boxes.iter().enumerate() {
            assert!(a[0] >= 0.0 && a[2] <= 300.0);
            for b in &boxes[..i] {
                let sep = a[2] <= b[0] + 0.5 || b[2] <= a[0] + 0.5 || a[3] <= b[1] + 2.5 || b[3] <= a[1] + 2.5;
                assert!(sep, "{a:?} overlaps {b:?}");
            }
        }
    }

    #[test]
    fn one_value_spans_ten_percent_around_it() {
        assert_eq!(range([500.0].into_iter()), (475.0, 525.0));
        let t = ticks(475.0, 525.0, 10);
        assert!(t.contains(&500.0) && t.windows(2).all(|w| (w[1] - w[0] - 5.0).abs() < 1e-9), "{t:?}");
    }

    #[test]
    fn ticks_are_round_and_cover() {
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(-0.37, 0.81, 5);
        assert!(t.first().unwrap() >= &-0.37 && t.last().unwrap() <= &0.81 && t.len() >= 4);
    }
}
