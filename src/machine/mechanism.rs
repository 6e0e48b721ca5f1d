//! Mechanisms by reduced inertia: `J(θ)`, `J'(θ)`, `W(θ)`, `dW/dθ` at the motor shaft
//! (model §1). The slider-crank uses its closed-form kinematics; any other 1-DOF
//! mechanism is a table over one turn.

use std::f64::consts::TAU;

/// Reduced-inertia quantities at one shaft angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MechPoint {
    /// Reduced inertia `J` [kg m²].
    pub j: f64,
    /// `dJ/dθ` [kg m²/rad].
    pub dj: f64,
    /// Potential energy `W` [J] (gravity), up to a constant.
    pub w: f64,
    /// `dW/dθ` [N m].
    pub dw: f64,
}

/// Direction of the slider axis relative to gravity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SliderAxis {
    /// Slider axis vertical, slider above the crank (the reference case).
    Vertical,
    /// Slider axis vertical, slider below the crank.
    VerticalDown,
    /// Slider axis horizontal: only the rod's sideways motion lifts mass.
    Horizontal,
}

/// Slider-crank ("manovellismo di spinta"), `θ = 0` at the outer dead centre.
#[derive(Clone, Debug, PartialEq)]
pub struct SliderCrank {
    /// Crank radius `r` [m].
    pub r: f64,
    /// Connecting rod length `l` [m].
    pub l: f64,
    /// Offset `e` of the slider line from the crank axis [m].
    pub e: f64,
    /// Slider mass `m_s` [kg].
    pub m_s: f64,
    /// Rod mass `m_b` [kg].
    pub m_b: f64,
    /// Rod centre of mass at this fraction of the rod from the crank pin.
    pub a: f64,
    /// Rod inertia about its centre of mass `J_b` [kg m²].
    pub j_b: f64,
    /// Crank-side inertia `J_c` (rotor, coupling, crank, flywheel) [kg m²].
    pub j_c: f64,
    /// Direction of gravity relative to the slider axis.
    pub axis: SliderAxis,
    /// Gravity [m/s²].
    pub g: f64,
}

impl SliderCrank {
    /// Unit "up" vector in the mechanism frame (x along the slider axis, away
    /// from the crank; y across it, the side of the offset).
    fn up(&self) -> (f64, f64) {
        match self.axis {
            SliderAxis::Vertical => (1.0, 0.0),
            SliderAxis::VerticalDown => (-1.0, 0.0),
            SliderAxis::Horizontal => (0.0, 1.0),
        }
    }

    /// `J`, `J'`, `W`, `dW/dθ` at `theta` [rad], closed form.
    pub fn eval(&self, theta: f64) -> MechPoint {
        let (r, l, e, a) = (self.r, self.l, self.e, self.a);
        let (sn, cs) = theta.sin_cos();
        // s: lateral offset of the crank pin from the slider line; c = l cos φ.
        let s = r * sn - e;
        let c = (l * l - s * s).sqrt();
        let x_s = r * cs + c;
        let dx = -r * sn - r * cs * s / c;
        let ddx = -r * cs + r * sn * s / c - r * r * cs * cs * l * l / (c * c * c);
        // Rod angle φ = −asin(s/l).
        let dphi = -r * cs / c;
        let ddphi = r * sn / c - s * r * r * cs * cs / (c * c * c);
        // Rod centre of mass G = A + a (B − A), A crank pin, B slider pin.
        let gx = (1.0 - a) * r * cs + a * x_s;
        let gy = (1.0 - a) * r * sn + a * e;
        let dgx = -(1.0 - a) * r * sn + a * dx;
        let dgy = (1.0 - a) * r * cs;
        let ddgx = -(1.0 - a) * r * cs + a * ddx;
        let ddgy = -(1.0 - a) * r * sn;
        let j = self.j_c + self.m_s * dx * dx + self.m_b * (dgx * dgx + dgy * dgy) + self.j_b * dphi * dphi;
        let dj = 2.0 * (self.m_s * dx * ddx + self.m_b * (dgx * ddgx + dgy * ddgy) + self.j_b * dphi * ddphi);
        let (ux, uy) = self.up();
        let w = self.g * (self.m_s * (x_s * ux + e * uy) + self.m_b * (gx * ux + gy * uy));
        let dw = self.g * (self.m_s * dx * ux + self.m_b * (dgx * ux + dgy * uy));
        MechPoint { j, dj, w, dw }
    }
}

/// A mechanism tabulated on a uniform grid over one turn (`θ_i = i·2π/n`).
/// `J` is a cubic Hermite interpolant of the `J`, `J'` columns, so `J'` is its
/// exact derivative; `dW/dθ` is linear and `W` its exact integral: the energy
/// ledger closes for a table as for the closed form.
#[derive(Clone, Debug, PartialEq)]
pub struct MechTable {
    /// `J` per node [kg m²].
    pub j: Vec<f64>,
    /// `J'` per node [kg m²/rad].
    pub dj: Vec<f64>,
    /// `dW/dθ` per node [N m].
    pub dw: Vec<f64>,
    /// `W` at the nodes (integral of the linear `dW/dθ`), derived.
    w: Vec<f64>,
}

impl MechTable {
    /// Build from node values; the caller has checked lengths and finiteness.
    pub fn new(j: Vec<f64>, dj: Vec<f64>, dw: Vec<f64>) -> Self {
        let n = j.len();
        let h = TAU / n as f64;
        let mut w = vec![0.0; n + 1];
        for i in 0..n {
            w[i + 1] = w[i] + 0.5 * h * (dw[i] + dw[(i + 1) % n]);
        }
        MechTable { j, dj, dw, w }
    }

    /// `∫dW/dθ dθ` over one turn: zero for a conservative potential.
    pub fn potential_drift(&self) -> f64 {
        self.w[self.j.len()]
    }

    /// `J`, `J'`, `W`, `dW/dθ` at `theta` [rad]: cubic Hermite `J`, linear `dW/dθ`, its exact integral `W`.
    pub fn eval(&self, theta: f64) -> MechPoint {
        let n = self.j.len();
        let h = TAU / n as f64;
        let turns = (theta / TAU).floor();
        let x = (theta - turns * TAU) / h;
        let i = (x.floor() as usize).min(n - 1);
        let u = x - i as f64;
        let k = (i + 1) % n;
        // Cubic Hermite basis on [0, 1].
        let u2 = u * u;
        let u3 = u2 * u;
        let (h00, h10, h01, h11) = (2.0 * u3 - 3.0 * u2 + 1.0, u3 - 2.0 * u2 + u, -2.0 * u3 + 3.0 * u2, u3 - u2);
        let (d00, d10, d01, d11) = (6.0 * u2 - 6.0 * u, 3.0 * u2 - 4.0 * u + 1.0, -6.0 * u2 + 6.0 * u, 3.0 * u2 - 2.0 * u);
        let j = h00 * self.j[i] + h10 * h * self.dj[i] + h01 * self.j[k] + h11 * h * self.dj[k];
        let dj = (d00 * self.j[i] + d01 * self.j[k]) / h + d10 * self.dj[i] + d11 * self.dj[k];
        let dw = self.dw[i] + (self.dw[k] - self.dw[i]) * u;
        let w = self.w[i] + h * (self.dw[i] * u + 0.5 * (self.dw[k] - self.dw[i]) * u2) + turns * self.potential_drift();
        MechPoint { j, dj, w, dw }
    }
}

/// A 1-DOF mechanism by its reduced inertia (model §1).
#[derive(Clone, Debug, PartialEq)]
pub enum Mechanism {
    /// Slider-crank, closed-form kinematics.
    SliderCrank(SliderCrank),
    /// Any mechanism, as a table over one turn.
    Table(MechTable),
}

impl Mechanism {
    /// `J`, `J'`, `W`, `dW/dθ` at `theta` [rad].
    #[inline]
    pub fn eval(&self, theta: f64) -> MechPoint {
        match self {
            Mechanism::SliderCrank(m) => m.eval(theta),
            Mechanism::Table(t) => t.eval(theta),
        }
    }

    /// Sample over one turn on `n` nodes: the table form of any mechanism.
    pub fn tabulate(&self, n: usize) -> MechTable {
        let pts: Vec<_> = (0..n).map(|i| self.eval(i as f64 * TAU / n as f64)).collect();
        MechTable::new(pts.iter().map(|p| p.j).collect(), pts.iter().map(|p| p.dj).collect(), pts.iter().map(|p| p.dw).collect())
    }
}
