//! Identification: the machine as its drive's traces show it (docs/identify.md).
//!
//! The motor torque of model §1/§1a, referred to the mechanism,
//!
//! ```text
//! i M_m = J(θ) θ̈ + ½ J'(θ) θ̇² + W'(θ) + b θ̇ + M_c sat(θ̇/ω_ε) + (gearbox, known)
//! ```
//!
//! is linear in `J`, `W'`, `b` and `M_c`. Multiplied by a smooth window
//! `φ(t)` that vanishes at both ends and integrated by parts, the inertia
//! term becomes `−∫ J(θ) θ̇ φ' dt`, a sum over position increments: no
//! derivative of the positions is taken beyond the first difference of
//! the `½ J' θ̇²` term, so encoder noise does not bias the inertia as
//! a second difference does. Each window is one equation; the unknowns are
//! corrections to the nominal machine's `J` and `W'` (Legendre series over
//! the traversed range), `b` and `M_c`, with the nominal machine as a
//! Gaussian prior: a direction the traces do not determine stays at the
//! nominal machine's shape, and says so. With voltage channels the d-q
//! voltage equations give `R_s` and the flux linkage the same way. A time
//! offset between the current and position channels (a filtered scope
//! channel lags by half its window) is found per trace by the fit itself.

pub mod fitted;
pub mod replay;
pub mod scope;

use crate::error::{Error, Result};
use crate::machine::Machine;
use crate::trace::{Channel, Role, Trace};
use nalgebra::{DMatrix, DVector};
use std::f64::consts::{PI, TAU};

/// What to fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Parts {
    /// `J(θ)` and `W'(θ)` over the traversed range.
    pub mechanism: bool,
    /// `b` and `M_c`.
    pub friction: bool,
    /// `R_s` and the flux linkage (so `K_t`), from voltage channels.
    pub motor: bool,
}

impl Parts {
    /// Parse `mechanism,friction,motor` (any of them, comma separated).
    pub fn parse(s: &str) -> Result<Parts> {
        let mut p = Parts { mechanism: false, friction: false, motor: false };
        for w in s.split(',').map(str::trim) {
            match w {
                "mechanism" => p.mechanism = true,
                "friction" => p.friction = true,
                "motor" => p.motor = true,
                other => {
                    return Err(Error::input(format!(
                        "--fit {s}: `{other}` is not a part; use mechanism, friction, motor (comma separated)"
                    )))
                }
            }
        }
        Ok(p)
    }
}

/// Settings of a fit, with their defaults beside them.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// Positions are the mechanism's (load side), not the motor encoder's. Default false.
    pub load_side: bool,
    /// What to fit; `None` (default): all that the channels determine.
    pub fit: Option<Parts>,
    /// Width of one window [s]; default `max(8 ms, 8 position samples)`.
    pub window_s: Option<f64>,
    /// Legendre terms of each of `J` and `W'` over the range. Default 8.
    pub terms: usize,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings { load_side: false, fit: None, window_s: None, terms: 8 }
    }
}

/// A trace that spans less than this [rad, mechanism side] does not move.
pub const STILL_RAD: f64 = 1e-3;
/// A parameter is determined where the traces shrink its prior's standard
/// deviation to less than this fraction.
pub const DETERMINED_RATIO: f64 = 0.5;
/// Neighbouring windows overlap by half: their noise correlates by 1/3
/// (Hann windows), so the variance of a sum grows by 1 + 2/3.
const OVERLAP_INFLATION: f64 = 5.0 / 3.0;

/// One fitted (or reported) quantity.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Parameter {
    /// `inertia`, `gravity_torque`, `viscous_friction`, `coulomb_friction`, `resistance`, `torque_constant`, `flux_linkage`.
    pub name: String,
    /// The mechanism angle of a function of angle [deg].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub at_deg: Option<f64>,
    /// Estimate [unit].
    pub value: f64,
    /// Its nominal value [unit].
    pub nominal: f64,
    /// Unit (mechanism side for the mechanism and its friction).
    pub unit: &'static str,
    /// Standard error [unit].
    pub std_error: f64,
    /// Whether the traces determine it (`DETERMINED_RATIO`); if not, the value leans on the nominal machine.
    pub determined: bool,
}

/// The words of the blind direction of one speed.
pub const INERTIA_VS_GRAVITY: &str = "the traces do not tell the inertia from the gravity torque: they pass every angle at one speed (one master speed, a symmetric law), where the torque is the same function of angle on the rise and the return, so a heavier inertia and a lighter gravity torque fit alike; only their smoothness over the angle tells them apart here, and where it does not the nominal machine's shape is kept (the prior). Trace a second master speed (or another law) to determine them";

/// A direction of the unknowns that the traces do not determine.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Blind {
    /// `inertia_vs_gravity`.
    pub kind: &'static str,
    /// What it means and what to trace.
    pub words: String,
}

/// What one trace gave.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TraceFit {
    /// The file.
    pub file: String,
    /// Position samples used.
    pub position_samples: usize,
    /// Torque (or current) samples used.
    pub torque_samples: usize,
    /// Windows (equations) of the trace.
    pub windows: usize,
    /// Its span [s].
    pub duration_s: f64,
    /// The period of its motion [s], where it holds 1.5 cycles or more.
    pub period_s: Option<f64>,
    /// Cycles it holds (`duration / period`).
    pub cycles: Option<f64>,
    /// The traversed range, mechanism side [deg].
    pub range_deg: [f64; 2],
    /// How late the torque (current) channel's time stamps are against the positions' [s], as fitted.
    pub current_delay_s: f64,
    /// Where the torque came from: `torque_nm`, `iq_a` or `current_arms`.
    pub torque_from: &'static str,
}

/// The basis of the corrections of `J` and `W'`: Legendre polynomials in
/// `x = (2θ − lo − hi)/(hi − lo)` over the traversed range.
#[derive(Clone, Debug, PartialEq)]
pub struct Basis {
    /// Low end of the range, mechanism side [rad].
    pub lo: f64,
    /// High end [rad].
    pub hi: f64,
    /// Terms.
    pub terms: usize,
}

impl Basis {
    /// `P_k(x(θ))` and `dP_k/dθ` for every k, θ clamped to the range.
    pub fn eval(&self, th: f64) -> (Vec<f64>, Vec<f64>) {
        let s = 2.0 / (self.hi - self.lo);
        let x = ((th - self.lo) * s - 1.0).clamp(-1.0, 1.0);
        let n = self.terms;
        let (mut p, mut d) = (vec![0.0; n], vec![0.0; n]);
        p[0] = 1.0;
        if n > 1 {
            p[1] = x;
            d[1] = 1.0;
        }
        for k in 1..n.saturating_sub(1) {
            let kf = k as f64;
            p[k + 1] = ((2.0 * kf + 1.0) * x * p[k] - kf * p[k - 1]) / (kf + 1.0);
            d[k + 1] = d[k - 1] + (2.0 * kf + 1.0) * p[k];
        }
        for v in &mut d {
            *v *= s;
        }
        (p, d)
    }
}

/// A finished fit.
#[derive(Clone, Debug)]
pub struct Fit {
    /// The nominal machine it started from.
    pub nominal: Machine,
    /// What was fitted.
    pub parts: Parts,
    /// The correction basis.
    pub basis: Basis,
    /// Corrections of `J` [kg m²] and `W'` [N m] per term, then `b`, `M_c` (mechanism side).
    pub p: DVector<f64>,
    /// Their posterior covariance.
    pub cov: DMatrix<f64>,
    /// `R_s` [Ω]: fitted, or the nominal's.
    pub rs: f64,
    /// `λ_m` [Wb]: fitted, or the nominal's.
    pub lambda: f64,
    /// Standard error of `rs` (0 where not fitted).
    pub rs_se: f64,
    /// Standard error of `lambda` (0 where not fitted).
    pub lambda_se: f64,
    /// Parameters as reported.
    pub parameters: Vec<Parameter>,
    /// RMS of the torque residual, motor side [N m].
    pub residual_rms_nm: f64,
    /// Share of the windows' torque the fit explains.
    pub r2: f64,
    /// The traversed range, mechanism side [rad].
    pub range_rad: [f64; 2],
    /// Per trace.
    pub traces: Vec<TraceFit>,
    /// What the traces do not determine.
    pub blind: Vec<Blind>,
    /// Notes for the user (kept parts, fall-backs).
    pub notes: Vec<String>,
    /// Measured and fitted torque per trace: (file, t [s], measured, fitted), motor side, window means.
    pub torque_windows: Vec<(String, Vec<WindowTorque>)>,
}

/// A window's centre [s], its measured and its fitted mean torque, motor side [N m].
pub type WindowTorque = (f64, f64, f64);

/// One trace made ready: mechanism-side positions and the torque source.
struct Prepared<'a> {
    file: String,
    raw: &'a Channel,
    t: Vec<f64>,
    th: Vec<f64>,
    torque: &'a Channel,
    kind: Role,
    id: Option<&'a Channel>,
    iq: Option<&'a Channel>,
    vd: Option<&'a Channel>,
    vq: Option<&'a Channel>,
    span: (f64, f64),
}

/// Hann window on `[t0, t0 + w]` and its derivative.
fn hann(t: f64, t0: f64, w: f64) -> (f64, f64) {
    let u = (t - t0) / w;
    if !(0.0..=1.0).contains(&u) {
        return (0.0, 0.0);
    }
    // φ = sin²(πu), φ' = (π/w) sin(2πu) = (2π/w) sin(πu) cos(πu).
    let (s, c) = (PI * u).sin_cos();
    (s * s, 2.0 * PI / w * s * c)
}

/// `∫ c(t − δ) φ(t) dt` and `∫ c(t − δ) φ'(t) dt` by the trapezoid rule on the channel's own samples.
fn channel_integral(c: &Channel, f: impl Fn(usize) -> f64, delay: f64, t0: f64, w: f64) -> (f64, f64) {
    let lo = c.t_s.partition_point(|&s| s - delay < t0).saturating_sub(1);
    let (mut a, mut b) = (0.0, 0.0);
    let mut k = lo;
    while k + 1 < c.t_s.len() && c.t_s[k] - delay <= t0 + w {
        let (s0, s1) = (c.t_s[k] - delay, c.t_s[k + 1] - delay);
        let (p0, d0) = hann(s0, t0, w);
        let (p1, d1) = hann(s1, t0, w);
        let (v0, v1) = (f(k), f(k + 1));
        a += 0.5 * (v0 * p0 + v1 * p1) * (s1 - s0);
        b += 0.5 * (v0 * d0 + v1 * d1) * (s1 - s0);
        k += 1;
    }
    (a, b)
}

/// Bayesian least squares: `min |A p − y|²/σ² + Σ ((p − p0)/s)²`, σ² from a
/// fit under a prior a thousand times weaker. Returns the mean, covariance and σ².
fn bayes(a: &DMatrix<f64>, y: &DVector<f64>, p0: &DVector<f64>, s: &DVector<f64>) -> Result<(DVector<f64>, DMatrix<f64>, f64)> {
    let (n, k) = a.shape();
    let ata = a.transpose() * a;
    let aty = a.transpose() * y;
    let solve = |sig2: f64, weak: f64| -> Option<(DVector<f64>, DMatrix<f64>)> {
        let mut h = &ata / sig2;
        let mut g = &aty / sig2;
        for j in 0..k {
            let w = 1.0 / (s[j] * weak).powi(2);
            h[(j, j)] += w;
            g[j] += w * p0[j];
        }
        let ch = h.cholesky()?;
        Some((ch.solve(&g), ch.inverse()))
    };
    let scale = y.norm_squared().max(1e-300) / n.max(1) as f64;
    let singular =
        || Error::Undetermined("the fit's equations are singular: the traces do not determine the unknowns. Nothing written".into());
    let (p_weak, _) = solve(scale, 1e3).ok_or_else(singular)?;
    let r = a * &p_weak - y;
    let dof = (n as f64 - k as f64).max(1.0);
    let sig2 = (r.norm_squared() / dof).max(1e-30 * scale) * OVERLAP_INFLATION;
    let (p, cov) = solve(sig2, 1.0).ok_or_else(singular)?;
    Ok((p, cov, sig2))
}

/// Sub-step of the refined position grid [s]: the window sums are midpoint
/// rules, whose error grows with the step squared (1 ms positions read the
/// traced law's energy 4.8 % low unrefined, 0.05 % refined to 0.1 ms).
pub const SUB_STEP_S: f64 = 1e-4;

/// The positions of `c` on the mechanism side, refined between samples by
/// the cubic Hermite curve with central-difference slopes (Catmull-Rom):
/// the samples themselves are kept, the curve only fills in between.
fn positions(c: &Channel, ratio: f64) -> (Vec<f64>, Vec<f64>) {
    let (t, x): (&[f64], Vec<f64>) = (&c.t_s, c.v.iter().map(|v| v / ratio).collect());
    let n = t.len();
    let slope = |k: usize| -> f64 {
        let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
        (x[b] - x[a]) / (t[b] - t[a])
    };
    let (mut tt, mut xx) = (vec![t[0]], vec![x[0]]);
    for k in 0..n - 1 {
        let h = t[k + 1] - t[k];
        let sub = ((h / SUB_STEP_S - 1e-9).ceil() as usize).clamp(1, 64);
        let (m0, m1) = (slope(k) * h, slope(k + 1) * h);
        for j in 1..=sub {
            let u = j as f64 / sub as f64;
            let (u2, u3) = (u * u, u * u * u);
            let v = if j == sub {
                x[k + 1]
            } else {
                (2.0 * u3 - 3.0 * u2 + 1.0) * x[k] + (u3 - 2.0 * u2 + u) * m0 + (-2.0 * u3 + 3.0 * u2) * x[k + 1] + (u3 - u2) * m1
            };
            tt.push(if j == sub { t[k + 1] } else { t[k] + u * h });
            xx.push(v);
        }
    }
    (tt, xx)
}

/// Period of a motion by the self-similarity of its increments; `None` below 1.5 cycles.
pub fn period_of(t: &[f64], th: &[f64]) -> Option<f64> {
    let n = t.len();
    if n < 16 {
        return None;
    }
    let dt = (t[n - 1] - t[0]) / (n - 1) as f64;
    // Decimate to at most 3000 samples: the search is quadratic.
    let step = n.div_ceil(3000);
    let d: Vec<f64> = (step..n).step_by(step).map(|k| th[k] - th[k - step]).collect();
    let m = d.len();
    let scale = d.iter().map(|x| x * x).sum::<f64>() / m as f64;
    if scale <= 0.0 {
        return None;
    }
    let cost = |lag: usize| -> f64 { (0..m - lag).map(|k| (d[k + lag] - d[k]).powi(2)).sum::<f64>() / (m - lag) as f64 / scale };
    let max_lag = (m as f64 / 1.5) as usize;
    let costs: Vec<f64> = (0..=max_lag).map(|l| if l < 4 { f64::INFINITY } else { cost(l) }).collect();
    let best = costs.iter().copied().fold(f64::INFINITY, f64::min);
    if !(best < 0.05) {
        return None;
    }
    // Past the first decorrelation, the first local minimum inside the
    // global minimum's basin: the period, not a multiple of it.
    let first = (4..=max_lag).find(|&l| costs[l] > 0.3)?;
    let lag = (first.max(5)..=max_lag)
        .find(|&l| costs[l] < 0.05 + 2.0 * best && (l + 1 > max_lag || costs[l] <= costs[l + 1]) && costs[l] <= costs[l - 1])?;
    let (c0, c1) = (costs[lag - 1], costs[lag]);
    let c2 = costs.get(lag + 1).copied().unwrap_or(2.0 * c1 - c0);
    let den = c0 - 2.0 * c1 + c2;
    let off = if den > 0.0 { (0.5 * (c0 - c2) / den).clamp(-0.5, 0.5) } else { 0.0 };
    // Refine on every sample around the decimated estimate.
    let coarse = (lag as f64 + off) * step as f64;
    let dd: Vec<f64> = (1..n).map(|k| th[k] - th[k - 1]).collect();
    let full = |l: usize| -> f64 { (0..dd.len() - l).map(|k| (dd[k + l] - dd[k]).powi(2)).sum::<f64>() / (dd.len() - l) as f64 };
    let c = coarse.round() as usize;
    let reach = (step + 1).max(c / 20);
    let lags: Vec<usize> = (c.saturating_sub(reach).max(2)..=(c + reach).min(n - 3)).collect();
    let costs: Vec<f64> = lags.iter().map(|&l| full(l)).collect();
    let k = (0..costs.len()).min_by(|a, b| costs[*a].total_cmp(&costs[*b]))?;
    let mut best_lag = lags[k] as f64;
    if k > 0 && k + 1 < costs.len() {
        let den = costs[k - 1] - 2.0 * costs[k] + costs[k + 1];
        if den > 0.0 {
            best_lag += (0.5 * (costs[k - 1] - costs[k + 1]) / den).clamp(-0.5, 0.5);
        }
    }
    Some(best_lag * dt)
}

/// Whether the traces pass some angle at two different speeds: the one
/// thing that tells inertia from gravity torque (at one speed, `θ̇²` and so
/// `θ̈` are the same function of `θ` on every passage, and any change of
/// `J` is matched by one of `W'`). Passages are the runs of one direction;
/// two differ where their `θ̇²` over a shared stretch differs by 10 %.
pub fn passages_differ(traces: &[(Vec<f64>, Vec<f64>)]) -> bool {
    let mut passages: Vec<Vec<(f64, f64)>> = vec![];
    for (t, th) in traces {
        let w: Vec<(f64, f64)> =
            t.windows(2).zip(th.windows(2)).map(|(t, x)| (0.5 * (x[0] + x[1]), (x[1] - x[0]) / (t[1] - t[0]))).collect();
        let rms = (w.iter().map(|p| p.1 * p.1).sum::<f64>() / w.len().max(1) as f64).sqrt();
        let mut cur: Vec<(f64, f64)> = vec![];
        let mut sign = 0.0;
        for &(x, v) in &w {
            let s = if v.abs() > 0.05 * rms { v.signum() } else { 0.0 };
            if s != sign || s == 0.0 {
                if cur.len() >= 8 {
                    passages.push(std::mem::take(&mut cur));
                }
                cur.clear();
                sign = s;
            }
            if s != 0.0 {
                cur.push((x, v * v));
            }
        }
        if cur.len() >= 8 {
            passages.push(cur);
        }
    }
    for p in &mut passages {
        p.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let at = |p: &[(f64, f64)], x: f64| -> f64 {
        let k = p.partition_point(|q| q.0 < x).clamp(1, p.len() - 1);
        let (a, b) = (p[k - 1], p[k]);
        if b.0 > a.0 {
            a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0)
        } else {
            a.1
        }
    };
    let n = passages.len().min(60);
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (&passages[i], &passages[j]);
            let (lo, hi) = (a[0].0.max(b[0].0), a[a.len() - 1].0.min(b[b.len() - 1].0));
            let span = (a[a.len() - 1].0 - a[0].0).max(b[b.len() - 1].0 - b[0].0);
            if !(hi - lo > 0.2 * span) {
                continue;
            }
            let (mut d, mut m) = (0.0, 0.0);
            for k in 0..=20 {
                let x = lo + (hi - lo) * k as f64 / 20.0;
                let (va, vb) = (at(a, x), at(b, x));
                d += (va - vb).abs();
                m += 0.5 * (va + vb);
            }
            if d > 0.1 * m {
                return true;
            }
        }
    }
    false
}

/// Fit the machine `m` to `traces` (docs/identify.md).
pub fn identify(m: &Machine, traces: &[Trace], s: &Settings) -> Result<Fit> {
    if traces.is_empty() {
        return Err(Error::input("identify needs at least one trace (--trace FILE)"));
    }
    if !(2..=24).contains(&s.terms) {
        return Err(Error::input(format!("setting `terms` = {}: between 2 and 24 Legendre terms", s.terms)));
    }
    let ratio = m.gear.ratio;
    let pos_ratio = if s.load_side { 1.0 } else { ratio };
    let mut prepared = vec![];
    for tr in traces {
        let pos = tr.channel(Role::Position).ok_or_else(|| Error::input(format!("{}: no position channel", tr.file)))?;
        let (kind, torque) = [Role::Torque, Role::Iq, Role::CurrentRms]
            .iter()
            .find_map(|r| tr.channel(*r).map(|c| (*r, c)))
            .ok_or_else(|| Error::input(format!("{}: no torque channel: give torque_nm, iq_a or current_arms", tr.file)))?;
        let (t, th) = positions(pos, pos_ratio);
        let span = (t[0].max(torque.t_s[0]), t[t.len() - 1].min(torque.t_s[torque.t_s.len() - 1]));
        if !(span.1 > span.0) {
            return Err(Error::input(format!(
                "{}: the position ({} … {} s) and torque ({} … {} s) channels do not overlap in time",
                tr.file,
                t[0],
                t[t.len() - 1],
                torque.t_s[0],
                torque.t_s[torque.t_s.len() - 1]
            )));
        }
        let (lo, hi) = th.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        if hi - lo < STILL_RAD {
            let hold = torque.v.iter().sum::<f64>() / torque.v.len() as f64;
            return Err(Error::Undetermined(format!(
                "{}: the axis does not move (its position spans {:.4}° over {:.3} s): such a trace determines only the holding torque ({hold:.4} {} at {:.3}°), not the inertia, friction or motor; trace the machine running its law. Nothing written",
                tr.file,
                (hi - lo).to_degrees(),
                span.1 - span.0,
                if kind == Role::Torque { "N m" } else { "A" },
                lo.to_degrees()
            )));
        }
        let iq = tr.channel(Role::Iq).or_else(|| tr.channel(Role::CurrentRms));
        prepared.push(Prepared {
            file: tr.file.clone(),
            raw: pos,
            t,
            th,
            torque,
            kind,
            id: tr.channel(Role::Id),
            iq,
            vd: tr.channel(Role::Vd),
            vq: tr.channel(Role::Vq),
            span,
        });
    }
    let has_voltage = prepared.iter().all(|p| p.vq.is_some() && p.iq.is_some());
    let parts = match s.fit {
        Some(p) => {
            if p.motor && !has_voltage {
                let lacking: Vec<&str> = prepared.iter().filter(|p| p.vq.is_none() || p.iq.is_none()).map(|p| p.file.as_str()).collect();
                return Err(Error::Undetermined(format!(
                    "--fit motor: the resistance and torque constant need the q voltage and current (vq_v and iq_a or current_arms) in every trace; {} lack them. Nothing written",
                    lacking.join(", ")
                )));
            }
            p
        }
        None => Parts { mechanism: true, friction: true, motor: has_voltage },
    };
    let lo = prepared.iter().flat_map(|p| p.th.iter()).copied().fold(f64::INFINITY, f64::min);
    let hi = prepared.iter().flat_map(|p| p.th.iter()).copied().fold(f64::NEG_INFINITY, f64::max);
    if hi - lo >= TAU - 1e-9 {
        return Err(Error::input(format!(
            "the traces cover {:.1}° of the mechanism: identification of a mechanism that turns whole turns is not supported yet (its range must stay within one turn)",
            (hi - lo).to_degrees()
        )));
    }
    let basis = Basis { lo, hi, terms: s.terms };
    let told_apart = passages_differ(&prepared.iter().map(|p| (p.t.clone(), p.th.clone())).collect::<Vec<_>>());
    if parts.mechanism && !told_apart && s.fit.is_some_and(|f| f.mechanism) {
        return Err(Error::Undetermined(format!("--fit mechanism: {INERTIA_VS_GRAVITY}. Nothing written")));
    }
    let kt = s.terms;
    let np = 2 * kt + 2;
    let mut notes = vec![];
    let p_nom = m.motor.p();

    // Windows per trace.
    let mut windows: Vec<Vec<f64>> = vec![];
    let mut width = 0.0f64;
    for p in &prepared {
        let dt = (p.t[p.t.len() - 1] - p.t[0]) / (p.t.len() - 1) as f64;
        let w = s.window_s.unwrap_or((8e-3f64).max(8.0 * dt));
        if !(w > 2.0 * dt) {
            return Err(Error::input(format!("setting `window_s` = {w}: must span more than two position samples ({dt:e} s apart)")));
        }
        width = w;
        let starts: Vec<f64> = (0..).map(|k| p.span.0 + 0.5 * w * k as f64).take_while(|t0| t0 + w <= p.span.1).collect();
        if starts.len() < 4 {
            return Err(Error::input(format!(
                "{}: {:.4} s of data holds {} windows of {} s: a trace needs at least four",
                p.file,
                p.span.1 - p.span.0,
                starts.len(),
                w
            )));
        }
        windows.push(starts);
    }

    // Mechanical regressors and the nominal's share of each window.
    let nom = |th: f64| m.load_point(th);
    let gear_loss = |w: f64| ratio * m.gear.friction.torque(ratio * w);
    let eps = m.friction.w_eps;
    // One row of `a` (and of `h`) per window, every trace's stacked.
    let n_eq: usize = windows.iter().map(Vec::len).sum();
    let mut a = DMatrix::zeros(n_eq, np);
    let mut h = DVector::zeros(n_eq);
    let mut r = 0;
    for (p, starts) in prepared.iter().zip(&windows) {
        for &t0 in starts {
            let k0 = p.t.partition_point(|&t| t < t0).saturating_sub(1);
            let mut k = k0;
            while k + 1 < p.t.len() && p.t[k] <= t0 + width {
                let (dt, dth) = (p.t[k + 1] - p.t[k], p.th[k + 1] - p.th[k]);
                let tm = 0.5 * (p.t[k] + p.t[k + 1]);
                let thm = 0.5 * (p.th[k] + p.th[k + 1]);
                let (ph, dph) = hann(tm, t0, width);
                k += 1;
                if ph == 0.0 && dph == 0.0 {
                    continue;
                }
                let w = dth / dt;
                let (bp, bd) = basis.eval(thm);
                for j in 0..kt {
                    a[(r, j)] += -dph * bp[j] * dth - 0.5 * bd[j] * w * w * ph * dt;
                    a[(r, kt + j)] += ph * bp[j] * dt;
                }
                a[(r, 2 * kt)] += ph * dth;
                a[(r, 2 * kt + 1)] += ph * (w / eps).clamp(-1.0, 1.0) * dt;
                let q = nom(thm);
                h[r] += -dph * q.j * dth - 0.5 * q.dj * w * w * ph * dt + q.dw * ph * dt + gear_loss(w) * ph * dt;
            }
            r += 1;
        }
    }

    // Prior: the nominal machine, loosely.
    let mean_j = (0..33).map(|k| nom(lo + (hi - lo) * k as f64 / 32.0).j).sum::<f64>() / 33.0;
    let torque_scale = prepared
        .iter()
        .map(|p| {
            let f = if p.kind == Role::Torque { 1.0 } else { m.motor.torque_per_iq() };
            (p.torque.v.iter().map(|v| (v * f).powi(2)).sum::<f64>() / p.torque.v.len() as f64).sqrt() * ratio
        })
        .fold(0.0, f64::max)
        .max(1e-9);
    let w_rms = prepared
        .iter()
        .map(|p| {
            let d: Vec<f64> = p.t.windows(2).zip(p.th.windows(2)).map(|(t, x)| (x[1] - x[0]) / (t[1] - t[0])).collect();
            (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt()
        })
        .fold(0.0, f64::max)
        .max(1e-9);
    let mut p0 = DVector::zeros(np);
    let mut sd = DVector::zeros(np);
    const FIXED: f64 = 1e-9;
    for j in 0..kt {
        let decay = 1.0 / (1.0 + j as f64);
        sd[j] = if parts.mechanism { 0.5 * mean_j * decay } else { FIXED * mean_j };
        sd[kt + j] = if parts.mechanism { 0.5 * torque_scale * decay } else { FIXED * torque_scale };
    }
    p0[2 * kt] = m.friction.b;
    p0[2 * kt + 1] = m.friction.mc;
    sd[2 * kt] = if parts.friction { (2.0 * m.friction.b).max(0.1 * torque_scale / w_rms) } else { FIXED * m.friction.b.max(1e-6) };
    sd[2 * kt + 1] = if parts.friction { (2.0 * m.friction.mc).max(0.1 * torque_scale) } else { FIXED * m.friction.mc.max(1e-6) };
    let prior_cov = DMatrix::from_diagonal(&sd.map(|x| x * x));

    // The torque of each window from the torque channel, as a function of the delay and λ.
    // Each trace's motor torque at its torque channel's samples for a flux
    // linkage λ (the d current read at those stamps once, not per delay).
    let id_at: Vec<Vec<f64>> =
        prepared.iter().map(|p| p.torque.t_s.iter().map(|&t| p.id.and_then(|d| d.at(t)).unwrap_or(0.0)).collect()).collect();
    let torque_samples = |ti: usize, lambda: f64| -> Vec<f64> {
        let (p, per_a, rel) = (&prepared[ti], 1.5 * p_nom * lambda, 1.5 * p_nom * (m.motor.ld - m.motor.lq));
        let c = p.torque;
        (0..c.v.len())
            .map(|k| match p.kind {
                Role::Torque => c.v[k],
                Role::Iq => (per_a + rel * id_at[ti][k]) * c.v[k],
                _ => per_a * std::f64::consts::SQRT_2 * c.v[k],
            })
            .collect()
    };
    // The windows' torque integrals of a trace at a delay (mechanism side).
    let torque_y = |ti: usize, samples: &[f64], delay: f64| -> Vec<f64> {
        let c = prepared[ti].torque;
        windows[ti].iter().map(|&t0| ratio * channel_integral(c, |k| samples[k], delay, t0, width).0).collect()
    };

    let stack = |ys: &[Vec<f64>]| -> DVector<f64> { DVector::from_iterator(n_eq, ys.iter().flatten().copied()) };
    let lambda_nom = m.motor.lambda();
    let rss_of = |ys: &[Vec<f64>]| -> f64 {
        let y = stack(ys) - &h;
        match bayes(&a, &y, &(p0.clone()), &sd) {
            Ok((p, _, _)) => (&a * p - y).norm_squared(),
            Err(_) => f64::INFINITY,
        }
    };

    // Delay per trace: grid, then a parabola through the best three; two sweeps.
    let mut delays = vec![0.0; prepared.len()];
    let nominal_samples: Vec<Vec<f64>> = (0..prepared.len()).map(|ti| torque_samples(ti, lambda_nom)).collect();
    let mut ys: Vec<Vec<f64>> = (0..prepared.len()).map(|ti| torque_y(ti, &nominal_samples[ti], 0.0)).collect();
    for _sweep in 0..2 {
        for (ti, p) in prepared.iter().enumerate() {
            let dts = (p.torque.t_s[p.torque.t_s.len() - 1] - p.torque.t_s[0]) / (p.torque.t_s.len() - 1) as f64;
            let max = (4.0 * dts).clamp(0.25e-3, 0.25 * width);
            let step = max / 40.0;
            let mut best = (f64::INFINITY, 0.0);
            let mut grid = vec![];
            for g in -40..=40 {
                let d = g as f64 * step;
                ys[ti] = torque_y(ti, &nominal_samples[ti], d);
                let c = rss_of(&ys);
                grid.push((d, c));
                if c < best.0 {
                    best = (c, d);
                }
            }
            let i = grid.iter().position(|g| g.1 == best.0).unwrap_or(40);
            let mut d = best.1;
            if i > 0 && i + 1 < grid.len() {
                let (c0, c1, c2) = (grid[i - 1].1, grid[i].1, grid[i + 1].1);
                let den = c0 - 2.0 * c1 + c2;
                if den > 0.0 {
                    d += step * (0.5 * (c0 - c2) / den).clamp(-0.5, 0.5);
                }
            } else {
                notes.push(format!(
                    "{}: the best time offset of the torque channel lies at the edge of the search (±{:.3} ms)",
                    p.file,
                    max * 1e3
                ));
            }
            delays[ti] = d;
            ys[ti] = torque_y(ti, &nominal_samples[ti], d);
        }
    }

    // The motor from the voltage equations.
    let (mut rs, mut lambda, mut rs_se, mut lambda_se) = (m.motor.rs, lambda_nom, 0.0, 0.0);
    let mut motor_prior = (0.0, 0.0);
    if parts.motor {
        let (ld, lq) = (m.motor.ld, m.motor.lq);
        let mut rows: Vec<([f64; 2], f64)> = vec![];
        for ((p, st), &delay) in prepared.iter().zip(&windows).zip(&delays) {
            let (iq, vq) = (p.iq.expect("checked"), p.vq.expect("checked"));
            let iq_f = if iq.role == Role::CurrentRms { std::f64::consts::SQRT_2 } else { 1.0 };
            for &t0 in st {
                let (i_phi, i_dphi) = channel_integral(iq, |k| iq_f * iq.v[k], delay, t0, width);
                let (vq_phi, _) = channel_integral(vq, |k| vq.v[k], delay, t0, width);
                // ∫ ω_m φ, ∫ ω_m i_d φ, ∫ ω_m i_q φ on the position grid.
                let (mut w_phi, mut wid_phi, mut wiq_phi) = (0.0, 0.0, 0.0);
                let k0 = p.t.partition_point(|&t| t < t0).saturating_sub(1);
                let mut k = k0;
                while k + 1 < p.t.len() && p.t[k] <= t0 + width {
                    let tm = 0.5 * (p.t[k] + p.t[k + 1]);
                    let (ph, _) = hann(tm, t0, width);
                    let dth_m = ratio * (p.th[k + 1] - p.th[k]);
                    w_phi += ph * dth_m;
                    wid_phi += ph * dth_m * p.id.and_then(|c| c.at(tm + delay)).unwrap_or(0.0);
                    wiq_phi += ph * dth_m * iq.at(tm + delay).map_or(0.0, |v| iq_f * v);
                    k += 1;
                }
                rows.push(([i_phi, p_nom * w_phi], vq_phi + lq * i_dphi - p_nom * ld * wid_phi));
                if let (Some(vd), Some(id)) = (p.vd, p.id) {
                    let (d_phi, d_dphi) = channel_integral(id, |k| id.v[k], delay, t0, width);
                    let (vd_phi, _) = channel_integral(vd, |k| vd.v[k], delay, t0, width);
                    rows.push(([d_phi, 0.0], vd_phi + ld * d_dphi + p_nom * lq * wiq_phi));
                }
            }
        }
        let am = DMatrix::from_fn(rows.len(), 2, |r, c| rows[r].0[c]);
        let ym = DVector::from_iterator(rows.len(), rows.iter().map(|r| r.1));
        let pm0 = DVector::from_vec(vec![m.motor.rs, lambda_nom]);
        let sm = DVector::from_vec(vec![0.5 * m.motor.rs, 0.3 * lambda_nom]);
        let (pm, cm, _) = bayes(&am, &ym, &pm0, &sm)?;
        rs = pm[0];
        lambda = pm[1];
        rs_se = cm[(0, 0)].sqrt();
        lambda_se = cm[(1, 1)].sqrt();
        motor_prior = (sm[0], sm[1]);
        if !(rs > 0.0 && lambda > 0.0) {
            return Err(Error::Undetermined(format!(
                "the voltage equations give R_s = {rs:.4} Ω and λ_m = {lambda:.5} Wb: not a motor; check the units and signs of vd_v, vq_v, iq_a. Nothing written"
            )));
        }
        ys = (0..prepared.len()).map(|ti| torque_y(ti, &torque_samples(ti, lambda), delays[ti])).collect();
    } else if prepared.iter().any(|p| p.kind != Role::Torque) {
        notes.push(format!(
            "torque from current through the nominal torque constant {} N m/A: without voltage channels K_t is not fitted, and the inertia, gravity torque and friction scale with it",
            m.motor.kt
        ));
    }

    // The mechanism.
    let y = stack(&ys) - &h;
    let (p, cov, _) = bayes(&a, &y, &p0, &sd)?;
    let res = &a * &p - &y;
    let ytot = stack(&ys);
    let mean_y = ytot.mean();
    let tss = ytot.iter().map(|v| (v - mean_y).powi(2)).sum::<f64>();
    let r2 = 1.0 - res.norm_squared() / tss.max(1e-300);
    // A window's ∫φ dt is w/2: its equation in N m of (mechanism-side) torque, then motor side.
    let residual_rms_nm = (res.norm_squared() / n_eq as f64).sqrt() / (0.5 * width) / ratio;
    let mut torque_windows = vec![];
    {
        let fitted = &a * &p + &h;
        let mut r = 0;
        for ((pp, st), yy) in prepared.iter().zip(&windows).zip(&ys) {
            let mut v = vec![];
            for (k, &t0) in st.iter().enumerate() {
                let f = 1.0 / (0.5 * width) / ratio;
                v.push((t0 + 0.5 * width, yy[k] * f, fitted[r] * f));
                r += 1;
            }
            torque_windows.push((pp.file.clone(), v));
        }
    }

    let mut blind = vec![];
    if parts.mechanism && !told_apart {
        blind.push(Blind { kind: "inertia_vs_gravity", words: INERTIA_VS_GRAVITY.into() });
    }

    // Parameters as reported.
    let mut parameters = vec![];
    let ratio_det = |post: f64, prior: f64| post < DETERMINED_RATIO * prior;
    if parts.mechanism {
        for k in 0..9 {
            let th = lo + (hi - lo) * k as f64 / 8.0;
            let (bp, _) = basis.eval(th);
            let q = m.mechanism.eval(th);
            for (name, off, nominal, unit) in [("inertia", 0, q.j, "kg m^2"), ("gravity_torque", kt, q.dw, "N m")] {
                let g = DVector::from_fn(np, |j, _| if j >= off && j < off + kt { bp[j - off] } else { 0.0 });
                let value = nominal + g.dot(&p);
                let se = (g.transpose() * &cov * &g)[(0, 0)].max(0.0).sqrt();
                let prior = (g.transpose() * &prior_cov * &g)[(0, 0)].max(0.0).sqrt();
                parameters.push(Parameter {
                    name: name.into(),
                    at_deg: Some(th.to_degrees()),
                    value,
                    nominal,
                    unit,
                    std_error: se,
                    determined: ratio_det(se, prior),
                });
            }
        }
    }
    if parts.friction {
        for (j, name, unit, nominal) in
            [(2 * kt, "viscous_friction", "N m s/rad", m.friction.b), (2 * kt + 1, "coulomb_friction", "N m", m.friction.mc)]
        {
            let se = cov[(j, j)].sqrt();
            parameters.push(Parameter {
                name: name.into(),
                at_deg: None,
                value: p[j],
                nominal,
                unit,
                std_error: se,
                determined: ratio_det(se, sd[j]),
            });
        }
    }
    if parts.motor {
        let kt_of = |l: f64| 3.0 * p_nom * l / std::f64::consts::SQRT_2;
        parameters.push(Parameter {
            name: "resistance".into(),
            at_deg: None,
            value: rs,
            nominal: m.motor.rs,
            unit: "ohm",
            std_error: rs_se,
            determined: ratio_det(rs_se, motor_prior.0),
        });
        parameters.push(Parameter {
            name: "flux_linkage".into(),
            at_deg: None,
            value: lambda,
            nominal: lambda_nom,
            unit: "Wb",
            std_error: lambda_se,
            determined: ratio_det(lambda_se, motor_prior.1),
        });
        parameters.push(Parameter {
            name: "torque_constant".into(),
            at_deg: None,
            value: kt_of(lambda),
            nominal: m.motor.kt,
            unit: "N m/A",
            std_error: kt_of(lambda_se),
            determined: ratio_det(lambda_se, motor_prior.1),
        });
    }
    if m.gear.ratio != 1.0 || m.motor.rotor_inertia != 0.0 || m.gear.inertia != 0.0 {
        notes.push(format!(
            "the rotor ({} kg m²) and gearbox ({} kg m², its losses) are kept from the datasheet; the rest of the inertia and friction is attributed to the mechanism",
            m.motor.rotor_inertia, m.gear.inertia
        ));
    }
    if !parts.friction {
        notes.push("friction kept at the nominal machine's (not fitted)".into());
    }
    if !parts.mechanism {
        notes.push("mechanism kept at the nominal machine's (not fitted)".into());
    }
    if !parts.motor {
        notes.push("motor resistance and torque constant kept at the nominal machine's (no voltage channels, or not asked)".into());
    }
    let trace_fits = prepared
        .iter()
        .zip(&windows)
        .zip(&delays)
        .map(|((p, st), d)| {
            let period = period_of(&p.raw.t_s, &p.raw.v);
            let dur = p.span.1 - p.span.0;
            let (a, b) = p.th.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
            TraceFit {
                file: p.file.clone(),
                position_samples: p.raw.t_s.iter().filter(|t| **t >= p.span.0 && **t <= p.span.1).count(),
                torque_samples: p.torque.t_s.iter().filter(|t| **t >= p.span.0 && **t <= p.span.1).count(),
                windows: st.len(),
                duration_s: dur,
                period_s: period,
                cycles: period.map(|t| dur / t),
                range_deg: [a.to_degrees(), b.to_degrees()],
                current_delay_s: *d,
                torque_from: p.kind.si_column(),
            }
        })
        .collect();
    let fit = Fit {
        nominal: m.clone(),
        parts,
        basis,
        p,
        cov,
        rs,
        lambda,
        rs_se,
        lambda_se,
        parameters,
        residual_rms_nm,
        r2,
        range_rad: [lo, hi],
        traces: trace_fits,
        blind,
        notes,
        torque_windows,
    };
    if let Some((th, j)) = fit.min_inertia() {
        if j <= 0.0 {
            return Err(Error::Undetermined(format!(
                "the fitted inertia is {j:.4e} kg m² at {:.2}°: not a mechanism; the traces do not determine it (more cycles, a second master speed). Nothing written",
                th.to_degrees()
            )));
        }
    }
    Ok(fit)
}

impl Fit {
    /// The correction of `J` and `W'` and their slopes at `th` (mechanism side), inside the range.
    pub fn correction(&self, th: f64) -> (f64, f64, f64) {
        let (bp, bd) = self.basis.eval(th);
        let k = self.basis.terms;
        let dj: f64 = (0..k).map(|j| self.p[j] * bp[j]).sum();
        let djp: f64 = (0..k).map(|j| self.p[j] * bd[j]).sum();
        let dw: f64 = (0..k).map(|j| self.p[k + j] * bp[j]).sum();
        (dj, djp, dw)
    }

    /// Fitted `J` and `W'` (mechanism side) with their standard errors at `th`.
    pub fn band(&self, th: f64) -> ([f64; 2], [f64; 2]) {
        let (bp, _) = self.basis.eval(th);
        let k = self.basis.terms;
        let np = self.p.len();
        let q = self.nominal.mechanism.eval(th);
        let (dj, _, dw) = self.correction(th);
        let se = |off: usize| {
            let g = DVector::from_fn(np, |j, _| if j >= off && j < off + k { bp[j - off] } else { 0.0 });
            (g.transpose() * &self.cov * &g)[(0, 0)].max(0.0).sqrt()
        };
        ([q.j + dj, se(0)], [q.dw + dw, se(k)])
    }

    /// The smallest fitted inertia over the range and where.
    fn min_inertia(&self) -> Option<(f64, f64)> {
        let [lo, hi] = self.range_rad;
        (0..=200).map(|k| lo + (hi - lo) * k as f64 / 200.0).map(|th| (th, self.band(th).0[0])).min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Fitted viscous and Coulomb friction, mechanism side.
    pub fn friction(&self) -> (f64, f64) {
        let k = self.basis.terms;
        (self.p[2 * k], self.p[2 * k + 1])
    }

    /// The fitted torque constant [N m/A].
    pub fn kt(&self) -> f64 {
        3.0 * self.nominal.motor.p() * self.lambda / std::f64::consts::SQRT_2
    }
}
