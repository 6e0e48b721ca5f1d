//! Motion laws: the classic cam laws, splines through via-points, and the
//! periodic cycle of dwells and moves they form (SI: s, rad).

pub mod classic;
pub mod limits;
pub mod profile;
pub mod spline;

pub use classic::{ClassicLaw, Shape};
pub use limits::{KinLimits, LinearIneq};
pub use profile::{LawSpec, Profile, ProfileSegment, SegmentSpec};
pub use spline::{PiecewisePoly, SplineBasis, SplineDegree};

/// Position and its first three time derivatives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Kin {
    /// Position [rad].
    pub pos: f64,
    /// Velocity [rad/s].
    pub vel: f64,
    /// Acceleration [rad/s²].
    pub acc: f64,
    /// Jerk [rad/s³].
    pub jerk: f64,
}

/// How a segment moves between its end angles.
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// Hold the angle.
    Dwell,
    /// A classic normalised shape scaled to the stroke and duration.
    Classic(Shape),
    /// Piecewise polynomials on `intervals` equal pieces (splines), absolute angles.
    Poly(PiecewisePoly),
    /// Polynomial pieces of any lengths, `(t_start [s], h [s], c)` in time
    /// order from the segment's start, `θ = Σ c_k u^k`, `u = (t − t_start)/h`
    /// [rad]: a law rebuilt from a drive's polynomial segments (`export`).
    Pieces(Vec<(f64, f64, [f64; 6])>),
}

/// One segment of the cycle, in time and motor angle.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// Start time within the period [s].
    pub t0: f64,
    /// Duration [s].
    pub dt: f64,
    /// Angle at the start [rad].
    pub theta0: f64,
    /// Angle at the end [rad].
    pub theta1: f64,
    /// How it moves.
    pub motion: Motion,
    /// Equal intervals the segment is split into for per-interval maxima.
    pub intervals: usize,
}

impl Segment {
    /// Position and derivatives at `t` [s] within the segment's period.
    pub fn eval(&self, t: f64) -> Kin {
        let h = self.theta1 - self.theta0;
        match &self.motion {
            Motion::Dwell => Kin { pos: self.theta0, ..Kin::default() },
            Motion::Classic(shape) => {
                let inv = 1.0 / self.dt;
                let tau = ((t - self.t0) * inv).clamp(0.0, 1.0);
                let [s, s1, s2, s3] = shape.eval(tau);
                Kin { pos: self.theta0 + h * s, vel: h * s1 * inv, acc: h * s2 * inv * inv, jerk: h * s3 * inv * inv * inv }
            }
            Motion::Poly(pp) => {
                let n = pp.coeffs.len() as f64;
                let inv = n / self.dt;
                let [p, v, a, j] = pp.eval_u(((t - self.t0) * inv).clamp(0.0, n));
                Kin { pos: p, vel: v * inv, acc: a * inv * inv, jerk: j * inv * inv * inv }
            }
            Motion::Pieces(pieces) => {
                let i = pieces.partition_point(|p| p.0 <= t).saturating_sub(1);
                let (t0, h, c) = &pieces[i];
                let inv = 1.0 / h;
                let [p, v, a, j] = PiecewisePoly::eval_piece(c, ((t - t0) * inv).clamp(0.0, 1.0));
                Kin { pos: p, vel: v * inv, acc: a * inv * inv, jerk: j * inv * inv * inv }
            }
        }
    }

    /// A move, not a dwell.
    pub fn is_move(&self) -> bool {
        !matches!(self.motion, Motion::Dwell)
    }
}

/// One interval of the law, for per-interval maxima (model §7).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Interval {
    /// Segment index.
    pub segment: usize,
    /// Interval within the segment.
    pub index: usize,
    /// Start within the period [s].
    pub t_start: f64,
    /// End within the period [s].
    pub t_end: f64,
}

/// A periodic motion law: the master cycle as a sequence of segments.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionLaw {
    /// Cycle period `T` [s].
    pub period: f64,
    /// Master degrees per cycle (for output only).
    pub cycle_deg: f64,
    /// Net motor displacement per cycle [rad]: 0, or whole turns for a rotating crank.
    pub advance: f64,
    /// The segments in time order.
    pub segments: Vec<Segment>,
}

/// One polynomial piece of a law: `(segment, t_start [s], duration h [s], c)`
/// with `θ = Σ c_k u^k`, `u = (t − t_start)/h` (`MotionLaw::pieces`).
pub type LawPiece = (usize, f64, f64, [f64; 6]);

impl MotionLaw {
    fn segment_at(&self, t: f64) -> usize {
        self.segments.partition_point(|s| s.t0 <= t).saturating_sub(1)
    }

    /// The law at `t ∈ [0, T)`.
    pub fn eval(&self, t: f64) -> Kin {
        self.segments[self.segment_at(t)].eval(t)
    }

    /// The law at any `t ≥ 0`: evaluated at `t mod T`, advanced by whole cycles.
    pub fn eval_periodic(&self, t: f64) -> Kin {
        let (c, tm) = self.wrap(t);
        let mut k = self.eval(tm);
        k.pos += c * self.advance;
        k
    }

    /// Cycle count and time within the cycle.
    pub fn wrap(&self, t: f64) -> (f64, f64) {
        let c = (t / self.period).floor();
        let tm = t - c * self.period;
        if tm >= self.period {
            (c + 1.0, tm - self.period)
        } else if tm < 0.0 {
            (c - 1.0, tm + self.period)
        } else {
            (c, tm)
        }
    }

    /// All intervals in cycle order.
    pub fn intervals(&self) -> Vec<Interval> {
        let mut out = vec![];
        for (si, s) in self.segments.iter().enumerate() {
            for j in 0..s.intervals {
                let w = s.dt / s.intervals as f64;
                out.push(Interval { segment: si, index: j, t_start: s.t0 + j as f64 * w, t_end: s.t0 + (j + 1) as f64 * w });
            }
        }
        out
    }

    /// Index into `intervals()` of the interval holding `t ∈ [0, T)` (half-open).
    pub fn interval_of(&self, t: f64) -> usize {
        let si = self.segment_at(t);
        let s = &self.segments[si];
        let before: usize = self.segments[..si].iter().map(|s| s.intervals).sum();
        let j = (((t - s.t0) / s.dt * s.intervals as f64).floor().max(0.0) as usize).min(s.intervals - 1);
        before + j
    }

    /// The law as polynomial pieces (`LawPiece`) in time order: `(segment, t_start [s],
    /// duration h [s], c)` with `θ = Σ c_k u^k`, `u = (t − t_start)/h ∈ [0, 1]`
    /// [rad]; a dwell is one constant piece, the 3-4-5 law one quintic, a
    /// spline its intervals. The batch kernels run these pieces, and the
    /// `segments` export writes them. Err(segment index) for a classic law
    /// that is not a polynomial.
    pub fn pieces(&self) -> std::result::Result<Vec<LawPiece>, usize> {
        let mut out = vec![];
        for (si, s) in self.segments.iter().enumerate() {
            match &s.motion {
                Motion::Dwell => out.push((si, s.t0, s.dt, [s.theta0, 0.0, 0.0, 0.0, 0.0, 0.0])),
                Motion::Classic(Shape::Poly345) => {
                    let hgt = s.theta1 - s.theta0;
                    out.push((si, s.t0, s.dt, [s.theta0, 0.0, 0.0, 10.0 * hgt, -15.0 * hgt, 6.0 * hgt]))
                }
                Motion::Classic(_) => return Err(si),
                Motion::Poly(pp) => {
                    let h = s.dt / pp.coeffs.len() as f64;
                    for (i, c) in pp.coeffs.iter().enumerate() {
                        out.push((si, s.t0 + i as f64 * h, h, *c));
                    }
                }
                Motion::Pieces(p) => out.extend(p.iter().map(|(t0, h, c)| (si, *t0, *h, *c))),
            }
        }
        Ok(out)
    }

    /// Master angle [deg] of a time within the cycle.
    pub fn master_deg(&self, t: f64) -> f64 {
        t / self.period * self.cycle_deg
    }
}
