//! Dense QP sub-problems solved with Clarabel (an interior-point conic solver):
//! minimise ½ xᵀ P x + qᵀ x subject to `A_eq x = b_eq` and `A_in x ≤ b_in`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

/// Solution of a QP.
pub struct QpSolution {
    /// The minimiser.
    pub x: DVector<f64>,
    /// Multipliers of the equalities.
    pub y_eq: DVector<f64>,
    /// Multipliers of the inequalities (≥ 0).
    pub y_in: DVector<f64>,
}

/// Why a QP has no solution.
#[derive(Debug, Clone, PartialEq)]
pub enum QpError {
    /// The constraints admit no point.
    Infeasible,
    /// The solver stopped otherwise (its status).
    Failed(String),
}

fn csc(m: &DMatrix<f64>, upper_only: bool) -> CscMatrix<f64> {
    let (rows, cols) = m.shape();
    let (mut colptr, mut rowval, mut nzval) = (vec![0usize], vec![], vec![]);
    for j in 0..cols {
        for i in 0..rows {
            if upper_only && i > j {
                continue;
            }
            let v = m[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows, cols, colptr, rowval, nzval)
}

/// Minimise `½ xᵀ P x + qᵀ x` subject to `A_eq x = b_eq` and `A_in x ≤ b_in`.
pub fn solve(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a_eq: &DMatrix<f64>,
    b_eq: &DVector<f64>,
    a_in: &DMatrix<f64>,
    b_in: &DVector<f64>,
) -> Result<QpSolution, QpError> {
    let n = q.len();
    let (me, mi) = (b_eq.len(), b_in.len());
    let mut a = DMatrix::zeros(me + mi, n);
    let mut b = vec![0.0; me + mi];
    for i in 0..me {
        a.set_row(i, &a_eq.row(i));
        b[i] = b_eq[i];
    }
    for i in 0..mi {
        a.set_row(me + i, &a_in.row(i));
        b[me + i] = b_in[i];
    }
    let mut cones = vec![];
    if me > 0 {
        cones.push(SupportedConeT::ZeroConeT(me));
    }
    if mi > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(mi));
    }
    let settings = DefaultSettingsBuilder::default().verbose(false).max_iter(200).build().map_err(|e| QpError::Failed(format!("{e:?}")))?;
    let mut solver = DefaultSolver::new(&csc(p, true), q.as_slice(), &csc(&a, false), &b, &cones, settings)
        .map_err(|e| QpError::Failed(format!("{e:?}")))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => return Err(QpError::Infeasible),
        s => return Err(QpError::Failed(format!("{s:?}"))),
    }
    let z = &solver.solution.z;
    Ok(QpSolution {
        x: DVector::from_column_slice(&solver.solution.x),
        y_eq: DVector::from_iterator(me, z[..me].iter().copied()),
        y_in: DVector::from_iterator(mi, z[me..].iter().copied()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn small_qp() {
        // min x² + y² − 2x − 4y  s.t. x + y ≤ 1  →  x = 0, y = 1, multiplier 2.
        let p = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 2.0]);
        let q = DVector::from_column_slice(&[-2.0, -4.0]);
        let s = solve(
            &p,
            &q,
            &DMatrix::zeros(0, 2),
            &DVector::zeros(0),
            &DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
            &DVector::from_column_slice(&[1.0]),
        )
        .unwrap();
        assert!((s.x[0] - 0.0).abs() < 1e-6 && (s.x[1] - 1.0).abs() < 1e-6, "{:?}", s.x);
        assert!((s.y_in[0] - 2.0).abs() < 1e-5);
        let inf = solve(
            &p,
            &q,
            &DMatrix::zeros(0, 2),
            &DVector::zeros(0),
            &DMatrix::from_row_slice(2, 2, &[1.0, 0.0, -1.0, 0.0]),
            &DVector::from_column_slice(&[-1.0, -1.0]),
        );
        assert_eq!(inf.err(), Some(QpError::Infeasible));
    }
}
