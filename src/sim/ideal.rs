//! The ideal-tracking model: the motor follows the law θ(t) exactly, its
//! torque is the inverse dynamics of model §1, `i_d = 0` and `i_q = M/k_T`, so
//! the inverter delivers copper `3/2 R_s i_q²` plus the shaft power `M ω`. Over
//! a periodic cycle the stored energies return, and with a DC bus that never
//! clamps the mains energy is copper + friction; `brake_j` says what the brake
//! would burn if the regenerated energy overflowed the capacitor. This is the
//! model of `ecocam bound`: no controller, no current dynamics, no voltage limit.

use crate::law::MotionLaw;
use crate::machine::Machine;

/// Gauss-Legendre nodes and weights on [0, 1], 4 points (exact to degree 7).
pub(crate) const GAUSS4: [(f64, f64); 4] = [
    (0.069_431_844_202_973_71, 0.173_927_422_568_726_93),
    (0.330_009_478_207_571_87, 0.326_072_577_431_273_07),
    (0.669_990_521_792_428_1, 0.326_072_577_431_273_07),
    (0.930_568_155_797_026_3, 0.173_927_422_568_726_93),
];

/// Quadrature sub-intervals per segment: at least this many, and a multiple of
/// the segment's own intervals, so every sub-interval lies in one polynomial piece.
pub const MIN_SUBINTERVALS: usize = 192;

/// One cycle of a law on the ideal-tracking model.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct IdealResult {
    /// Mains energy per cycle: copper + friction + brake [J].
    pub energy_j: f64,
    /// Copper energy `∫ 3/2 R_s (M/k_T)² dt` [J].
    pub copper_j: f64,
    /// Friction energy `∫ M_r ω dt` [J].
    pub friction_j: f64,
    /// Energy the brake would burn (0 when the bus never clamps) [J].
    pub brake_j: f64,
    /// Peak |M| [N m].
    pub peak_torque_nm: f64,
}

/// Motor torque of the inverse dynamics at the mechanism's (θ, ω, α) (model §1
/// eq. 1 solved for `M_m`, behind the gearbox of §1a).
#[inline]
pub fn torque(m: &Machine, th: f64, w: f64, a: f64) -> f64 {
    let mp = m.load_point(th);
    (mp.j * a + 0.5 * mp.dj * w * w + mp.dw + m.load_friction(w)) / m.ratio()
}

/// The quadrature points of a law over one period: (t, weight) in time order.
pub fn quadrature(law: &MotionLaw) -> Vec<(f64, f64)> {
    let mut q = vec![];
    for s in &law.segments {
        let per = s.intervals.max(1);
        let sub = per * MIN_SUBINTERVALS.div_ceil(per);
        let h = s.dt / sub as f64;
        for i in 0..sub {
            for (u, w) in GAUSS4 {
                q.push((s.t0 + (i as f64 + u) * h, w * h));
            }
        }
    }
    q
}

/// The law on the ideal-tracking model.
pub fn ideal_energy(m: &Machine, law: &MotionLaw) -> IdealResult {
    let kt = m.motor.torque_per_iq();
    let c = 1.5 * m.motor.rs / (kt * kt);
    let (mut copper, mut friction, mut peak) = (0.0, 0.0, 0.0f64);
    let mut power = vec![];
    for (t, w) in quadrature(law) {
        let k = law.eval(t);
        let tq = torque(m, k.pos, k.vel, k.acc);
        let cu = c * tq * tq;
        let fr = m.load_friction(k.vel) * k.vel;
        copper += w * cu;
        friction += w * fr;
        peak = peak.max(tq.abs());
        power.push(w * (cu + tq * (m.ratio() * k.vel)));
    }
    let brake = bus_brake(m, &power);
    IdealResult { energy_j: copper + friction + brake, copper_j: copper, friction_j: friction, brake_j: brake, peak_torque_nm: peak }
}

/// Brake energy of the second of two cycles of the bus in energy form (spec
/// §5) fed with these energies per quadrature point, in time order.
fn bus_brake(m: &Machine, energy: &[f64]) -> f64 {
    let e_max = m.bus.e_max();
    let mut e = 0.0f64;
    let mut brake = 0.0;
    for cycle in 0..2 {
        for &p in energy {
            if p > 0.0 {
                e -= e.min(p);
            } else {
                e -= p;
            }
            if e > e_max {
                if cycle == 1 {
                    brake += e - e_max;
                }
                e = e_max;
            }
        }
    }
    brake
}
