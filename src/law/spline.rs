//! Splines through virtual via-points (the paper's section 3): a move split into
//! `n` equal intervals, a cubic (C2) or quintic (C4) spline through
//! `q_0 … q_n` with zero velocity and acceleration (and jerk, quintic) at both
//! ends. Those end conditions fix `q_1` and `q_{n−1}`; `q_2 … q_{n−2}` are free.
//!
//! The spline is linear in its points, so one LU solve per (degree, n) gives the
//! map from `z = [q_0, q_n, q_2 … q_{n−2}]` to every piece's coefficients in the
//! normalised local variable `u ∈ [0, 1]` (`t = t_i + u h`). In `u` the system
//! does not depend on the move's duration, which only scales the derivatives.

use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector};

/// Largest number of intervals per move: room for `--intervals auto`'s
/// doublings from 12 to 768 (the map is a dense n × n matrix, 8 MB at 1024).
pub const MAX_INTERVALS: usize = 1024;

/// Degree of a spline through via-points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplineDegree {
    /// Degree 3: C2, zero velocity and acceleration at the ends.
    Cubic,
    /// Degree 5: C4, zero velocity, acceleration and jerk at the ends.
    Quintic,
}

impl SplineDegree {
    /// The polynomial degree (3 or 5).
    pub fn degree(self) -> usize {
        match self {
            SplineDegree::Cubic => 3,
            SplineDegree::Quintic => 5,
        }
    }
    /// Highest derivative continuous at the inner knots.
    pub fn continuity(self) -> usize {
        self.degree() - 1
    }
    /// Derivatives that vanish at both ends.
    pub fn end_derivatives(self) -> usize {
        self.degree().div_ceil(2)
    }
    /// `cubic` or `quintic`.
    pub fn name(self) -> &'static str {
        match self {
            SplineDegree::Cubic => "cubic",
            SplineDegree::Quintic => "quintic",
        }
    }
    /// The degree of a name (`cubic`, `quintic`).
    pub fn parse(s: &str) -> Option<SplineDegree> {
        match s {
            "cubic" | "cubic-spline" => Some(SplineDegree::Cubic),
            "quintic" | "quintic-spline" => Some(SplineDegree::Quintic),
            _ => None,
        }
    }
}

/// `k!/(k−d)!`: the factor of `u^{k−d}` in the d-th derivative of `u^k`.
fn falling(k: usize, d: usize) -> f64 {
    if d > k {
        0.0
    } else {
        ((k - d + 1)..=k).map(|x| x as f64).product()
    }
}

/// The linear map from `z` to piece coefficients, for one (degree, n).
#[derive(Clone, Debug, PartialEq)]
pub struct SplineBasis {
    /// Degree of the spline.
    pub degree: SplineDegree,
    /// Intervals `n` of the move.
    pub n: usize,
    /// Rows: `n·(p+1)` coefficients (piece-major), then `q_1`, `q_{n−1}`; columns: `z`.
    map: DMatrix<f64>,
}

impl SplineBasis {
    /// The map for `n` equal intervals (3 < n ≤ `MAX_INTERVALS`).
    pub fn new(degree: SplineDegree, n: usize) -> Result<SplineBasis> {
        if n <= 3 || n > MAX_INTERVALS {
            return Err(Error::input(format!(
                "intervals = {n}: a {} spline needs 3 < n <= {MAX_INTERVALS} (n − 3 free points)",
                degree.name()
            )));
        }
        let (s, r) = Self::system(degree, n);
        let lu = s.lu();
        let map = lu.solve(&r).ok_or_else(|| Error::input(format!("{} spline system with n = {n} is singular", degree.name())))?;
        Ok(SplineBasis { degree, n, map })
    }

    /// The full spline system `S c = R z` (unknowns: coefficients, then q_1, q_{n−1}).
    fn system(degree: SplineDegree, n: usize) -> (DMatrix<f64>, DMatrix<f64>) {
        let p = degree.degree();
        let pc = p + 1;
        let m = n * pc + 2;
        let (q1, qn1) = (n * pc, n * pc + 1);
        let mut s = DMatrix::zeros(m, m);
        let mut r = DMatrix::zeros(m, n - 1);
        let mut row = 0;
        // Which unknown or z column carries point q_j.
        let point = |j: usize| -> (Option<usize>, Option<usize>) {
            if j == 0 {
                (None, Some(0))
            } else if j == n {
                (None, Some(1))
            } else if j == 1 {
                (Some(q1), None)
            } else if j == n - 1 {
                (Some(qn1), None)
            } else {
                (None, Some(j))
            }
        };
        for i in 0..n {
            for (end, j) in [(0, i), (1, i + 1)] {
                for k in 0..pc {
                    if end == 1 || k == 0 {
                        s[(row, i * pc + k)] = 1.0;
                    }
                }
                match point(j) {
                    (Some(u), _) => s[(row, u)] = -1.0,
                    (_, Some(z)) => r[(row, z)] = 1.0,
                    _ => unreachable!(),
                }
                row += 1;
            }
        }
        for i in 1..n {
            for d in 1..=degree.continuity() {
                for k in d..pc {
                    s[(row, (i - 1) * pc + k)] = falling(k, d);
                }
                s[(row, i * pc + d)] -= falling(d, d);
                row += 1;
            }
        }
        for d in 1..=degree.end_derivatives() {
            s[(row, d)] = falling(d, d);
            row += 1;
            for k in d..pc {
                s[(row, (n - 1) * pc + k)] = falling(k, d);
            }
            row += 1;
        }
        debug_assert_eq!(row, m);
        (s, r)
    }

    /// Number of free points, `n − 3`.
    pub fn free_count(&self) -> usize {
        self.n - 3
    }

    fn z(&self, q0: f64, qn: f64, free: &[f64]) -> DVector<f64> {
        assert_eq!(free.len(), self.free_count(), "free points");
        let mut z = DVector::zeros(self.n - 1);
        z[0] = q0;
        z[1] = qn;
        for (j, f) in free.iter().enumerate() {
            z[2 + j] = *f;
        }
        z
    }

    /// Piece coefficients `c_k` of `Σ c_k u^k`, padded to degree 5.
    pub fn coeffs(&self, q0: f64, qn: f64, free: &[f64]) -> Vec<[f64; 6]> {
        let c = &self.map * self.z(q0, qn, free);
        let pc = self.degree.degree() + 1;
        (0..self.n)
            .map(|i| {
                let mut a = [0.0; 6];
                a[..pc].copy_from_slice(&c.as_slice()[i * pc..(i + 1) * pc]);
                a
            })
            .collect()
    }

    /// All knot values `q_0 … q_n`.
    pub fn points(&self, q0: f64, qn: f64, free: &[f64]) -> Vec<f64> {
        let c = &self.map * self.z(q0, qn, free);
        let m = self.n * (self.degree.degree() + 1);
        let mut q = vec![q0, c[m]];
        q.extend_from_slice(free);
        q.push(c[m + 1]);
        q.push(qn);
        q
    }

    /// The d-th derivative with respect to `u` at (piece i, u), as a linear form
    /// in `z` (divide by `h^d` for time derivatives).
    pub fn row(&self, i: usize, u: f64, d: usize) -> DVector<f64> {
        let pc = self.degree.degree() + 1;
        let mut w = DVector::zeros(self.n - 1);
        for k in d..pc {
            let f = falling(k, d) * u.powi((k - d) as i32);
            w += self.map.row(i * pc + k).transpose() * f;
        }
        w
    }

    /// The free points of the spline on `fine` (same degree, `fine.n` a
    /// multiple of `n`) that is this spline at `free`, as a function: its
    /// samples at the finer knots. Exact: this spline is piecewise of the same
    /// degree on the finer knots, as smooth at them, with the same end
    /// conditions, and the spline through given points with those conditions is
    /// unique.
    pub fn prolong(&self, q0: f64, qn: f64, free: &[f64], fine: &SplineBasis) -> Result<Vec<f64>> {
        if fine.degree != self.degree || !fine.n.is_multiple_of(self.n) {
            return Err(Error::input(format!(
                "intervals {} -> {}: a {} spline is prolonged exactly only to a multiple of its intervals",
                self.n,
                fine.n,
                self.degree.name()
            )));
        }
        let pp = PiecewisePoly { coeffs: self.coeffs(q0, qn, free) };
        let pts = self.points(q0, qn, free);
        let k = fine.n / self.n;
        // Knot j of the fine spline is x = j/k in coarse interval units; whole
        // x are coarse knots, given exactly.
        Ok((2..=fine.n - 2).map(|j| if j % k == 0 { pts[j / k] } else { pp.eval_u(j as f64 / k as f64)[0] }).collect())
    }

    /// The 3-4-5 law sampled at the free knots: the initial guess.
    pub fn from_345(&self, q0: f64, qn: f64) -> Vec<f64> {
        (2..=self.n - 2)
            .map(|j| {
                let t = j as f64 / self.n as f64;
                q0 + (qn - q0) * t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
            })
            .collect()
    }
}

/// A move as piecewise polynomials of degree ≤ 5 on equal intervals, in the
/// normalised local variable: what splines (and 3-4-5) become for evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct PiecewisePoly {
    /// Coefficients per interval in the local variable `u ∈ [0, 1]` [rad].
    pub coeffs: Vec<[f64; 6]>,
}

impl PiecewisePoly {
    /// `[θ, dθ/du, d²θ/du², d³θ/du³]` at `x ∈ [0, n]` (piece `floor(x)`).
    pub fn eval_u(&self, x: f64) -> [f64; 4] {
        let n = self.coeffs.len();
        let i = (x.floor().max(0.0) as usize).min(n - 1);
        Self::eval_piece(&self.coeffs[i], x - i as f64)
    }

    /// `[θ, dθ/du, d²θ/du², d³θ/du³]` of one piece `Σ c_k u^k` at `u`.
    pub fn eval_piece(c: &[f64; 6], u: f64) -> [f64; 4] {
        let p = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))));
        let v = c[1] + u * (2.0 * c[2] + u * (3.0 * c[3] + u * (4.0 * c[4] + u * 5.0 * c[5])));
        let a = 2.0 * c[2] + u * (6.0 * c[3] + u * (12.0 * c[4] + u * 20.0 * c[5]));
        let j = 6.0 * c[3] + u * (24.0 * c[4] + u * 60.0 * c[5]);
        [p, v, a, j]
    }
}
