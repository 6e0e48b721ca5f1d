//! The classic cam laws as normalised shapes `s(τ)`, `τ ∈ [0, 1]`, `s(0) = 0`,
//! `s(1) = 1`, with exact first to third derivatives in `τ`.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// A classic law by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum ClassicLaw {
    /// `10τ³ − 15τ⁴ + 6τ⁵`.
    Poly345,
    /// Cycloidal law (sine acceleration).
    Cycloidal,
    /// Modified trapezoid acceleration.
    ModifiedTrapezoid,
    /// Modified sine acceleration.
    ModifiedSine,
}

impl ClassicLaw {
    /// The names `parse` takes.
    pub const NAMES: &'static str = "345, cycloidal, modified-trapezoid, modified-sine";

    /// The law of a name (`345`, `cycloidal`, …).
    pub fn parse(s: &str) -> Option<ClassicLaw> {
        Some(match s {
            "345" | "3-4-5" | "poly345" => ClassicLaw::Poly345,
            "cycloidal" => ClassicLaw::Cycloidal,
            "modified-trapezoid" | "mod-trap" => ClassicLaw::ModifiedTrapezoid,
            "modified-sine" | "mod-sine" => ClassicLaw::ModifiedSine,
            _ => return None,
        })
    }

    /// The law's name as `parse` takes it.
    pub fn name(self) -> &'static str {
        match self {
            ClassicLaw::Poly345 => "345",
            ClassicLaw::Cycloidal => "cycloidal",
            ClassicLaw::ModifiedTrapezoid => "modified-trapezoid",
            ClassicLaw::ModifiedSine => "modified-sine",
        }
    }

    /// The shape, ready to evaluate.
    pub fn shape(self) -> Shape {
        match self {
            ClassicLaw::Poly345 => Shape::Poly345,
            // Acceleration pieces (start, constant, amplitude, frequency, phase) at unit
            // amplitude; the amplitude that reaches s(1) = 1 is found by integration.
            ClassicLaw::Cycloidal => Shape::Harmonic(Harmonic::new(&[(0.0, 0.0, 1.0, TAU, 0.0)])),
            ClassicLaw::ModifiedTrapezoid => Shape::Harmonic(Harmonic::new(&[
                (0.0, 0.0, 1.0, 4.0 * PI, 0.0),
                (0.125, 1.0, 0.0, 1.0, 0.0),
                (0.375, 0.0, 1.0, 4.0 * PI, FRAC_PI_2),
                (0.625, -1.0, 0.0, 1.0, 0.0),
                (0.875, 0.0, -1.0, 4.0 * PI, FRAC_PI_2),
            ])),
            ClassicLaw::ModifiedSine => Shape::Harmonic(Harmonic::new(&[
                (0.0, 0.0, 1.0, 4.0 * PI, 0.0),
                (0.125, 0.0, 1.0, 4.0 * PI / 3.0, FRAC_PI_2),
                (0.875, 0.0, -1.0, 4.0 * PI, FRAC_PI_2),
            ])),
        }
    }
}

/// A normalised rise shape.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// The 3-4-5 polynomial.
    Poly345,
    /// Piecewise harmonic acceleration, integrated in closed form.
    Harmonic(Harmonic),
}

impl Shape {
    /// `[s, s', s'', s''']` at `τ`.
    pub fn eval(&self, tau: f64) -> [f64; 4] {
        match self {
            Shape::Poly345 => {
                let t = tau;
                let t2 = t * t;
                [
                    t2 * t * (10.0 + t * (-15.0 + 6.0 * t)),
                    t2 * (30.0 + t * (-60.0 + 30.0 * t)),
                    t * (60.0 + t * (-180.0 + 120.0 * t)),
                    60.0 + t * (-360.0 + 360.0 * t),
                ]
            }
            Shape::Harmonic(h) => h.eval(tau),
        }
    }
}

/// Piecewise acceleration `c + a sin(k u + φ)`, `u = τ − τ_j`, integrated exactly.
#[derive(Clone, Debug, PartialEq)]
pub struct Harmonic {
    /// (τ_j, c, a, k, φ, s_j, s'_j) per piece, already scaled so that s(1) = 1.
    pieces: Vec<[f64; 7]>,
}

fn piece_eval(p: &[f64; 7], u: f64) -> [f64; 4] {
    let [_, c, a, k, phi, s0, v0] = *p;
    let (sn, cs) = (k * u + phi).sin_cos();
    let (sp, cp) = phi.sin_cos();
    let acc = c + a * sn;
    let vel = v0 + c * u - a / k * (cs - cp);
    let pos = s0 + v0 * u + 0.5 * c * u * u - a / k * ((sn - sp) / k - u * cp);
    [pos, vel, acc, a * k * cs]
}

impl Harmonic {
    fn new(spec: &[(f64, f64, f64, f64, f64)]) -> Harmonic {
        let mut pieces: Vec<[f64; 7]> = Vec::with_capacity(spec.len());
        let (mut s, mut v) = (0.0, 0.0);
        for (i, &(t0, c, a, k, phi)) in spec.iter().enumerate() {
            let p = [t0, c, a, k, phi, s, v];
            let t1 = spec.get(i + 1).map_or(1.0, |n| n.0);
            let end = piece_eval(&p, t1 - t0);
            s = end[0];
            v = end[1];
            pieces.push(p);
        }
        // Scale amplitudes and integration constants so that s(1) = 1.
        for p in &mut pieces {
            for idx in [1, 2, 5, 6] {
                p[idx] /= s;
            }
        }
        Harmonic { pieces }
    }

    fn eval(&self, tau: f64) -> [f64; 4] {
        let i = self.pieces.partition_point(|p| p[0] <= tau).saturating_sub(1);
        let p = &self.pieces[i];
        piece_eval(p, tau - p[0])
    }
}
