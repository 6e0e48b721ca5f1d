//! Small numerical kernels shared across the layers (below `machine`):
//! periodic cubic splines on uniform grids.

/// Solve the cyclic tridiagonal system with constant sub-, main and super
/// diagonal `a`, `b`, `c` (corners `c` at (n−1, 0) and `a` at (0, n−1)),
/// `n ≥ 3`, by the Thomas algorithm and one Sherman-Morrison correction.
pub fn cyclic_tridiagonal(a: f64, b: f64, c: f64, r: &[f64]) -> Vec<f64> {
    let n = r.len();
    assert!(n >= 3, "a cyclic system needs 3 unknowns");
    let gamma = -b;
    let mut diag = vec![b; n];
    diag[0] = b - gamma;
    diag[n - 1] = b - a * c / gamma;
    let solve = |rhs: &[f64]| -> Vec<f64> {
        let mut cp = vec![0.0; n];
        let mut x = vec![0.0; n];
        let mut beta = diag[0];
        x[0] = rhs[0] / beta;
        for i in 1..n {
            cp[i] = c / beta;
            beta = diag[i] - a * cp[i];
            x[i] = (rhs[i] - a * x[i - 1]) / beta;
        }
        for i in (0..n - 1).rev() {
            x[i] -= cp[i + 1] * x[i + 1];
        }
        x
    };
    let x = solve(r);
    let mut u = vec![0.0; n];
    u[0] = gamma;
    u[n - 1] = c;
    let z = solve(&u);
    let fact = (x[0] + a * x[n - 1] / gamma) / (1.0 + z[0] + a * z[n - 1] / gamma);
    x.iter().zip(&z).map(|(x, z)| x - fact * z).collect()
}

/// Slopes at the nodes of the periodic cubic spline through `y` (period
/// `n = y.len() ≥ 3` nodes, spacing `h`): `m_{i−1} + 4 m_i + m_{i+1} =
/// 3 (y_{i+1} − y_{i−1}) / h`.
pub fn periodic_spline_slopes(y: &[f64], h: f64) -> Vec<f64> {
    let n = y.len();
    let r: Vec<f64> = (0..n).map(|i| 3.0 * (y[(i + 1) % n] - y[(i + n - 1) % n]) / h).collect();
    cyclic_tridiagonal(1.0, 4.0, 1.0, &r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cyclic solver against the dense system it stands for.
    #[test]
    fn the_cyclic_solver_solves_the_cyclic_system() {
        let r: Vec<f64> = (0..7).map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.3).collect();
        let x = cyclic_tridiagonal(1.0, 4.0, 1.0, &r);
        let n = r.len();
        for i in 0..n {
            let lhs = x[(i + n - 1) % n] + 4.0 * x[i] + x[(i + 1) % n];
            assert!((lhs - r[i]).abs() < 1e-14, "row {i}: {lhs} vs {}", r[i]);
        }
    }

    /// The slopes of a sampled sinusoid converge to its derivative at fourth order.
    #[test]
    fn periodic_spline_slopes_converge_at_fourth_order() {
        let err = |n: usize| {
            let h = std::f64::consts::TAU / n as f64;
            let y: Vec<f64> = (0..n).map(|i| (2.0 * i as f64 * h).cos()).collect();
            periodic_spline_slopes(&y, h).iter().enumerate().map(|(i, m)| (m + 2.0 * (2.0 * i as f64 * h).sin()).abs()).fold(0.0, f64::max)
        };
        let order = (err(32) / err(64)).log2();
        assert!((3.8..4.2).contains(&order), "order {order}");
    }
}
