//! The solvers on problems with known optima.

use ecocam::opt::sqp::{sqp, SqpSettings};
use ecocam::opt::{Eval, EvalError, Problem};
use nalgebra::{DMatrix, DVector};

struct Hs {
    n: usize,
    ne: usize,
    ni: usize,
    lo: Vec<f64>,
    hi: Vec<f64>,
    a: DMatrix<f64>,
    b: DVector<f64>,
    f: fn(&DVector<f64>) -> Eval,
}

impl Problem for Hs {
    fn dim(&self) -> usize {
        self.n
    }
    fn n_eq(&self) -> usize {
        self.ne
    }
    fn n_ineq(&self) -> usize {
        self.ni
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lo.clone(), self.hi.clone())
    }
    fn linear(&self) -> (DMatrix<f64>, DVector<f64>) {
        (self.a.clone(), self.b.clone())
    }
    fn eval(&self, xs: &[DVector<f64>]) -> Vec<Result<Eval, EvalError>> {
        xs.iter().map(|x| Ok((self.f)(x))).collect()
    }
}

/// Settings for smooth f64 problems (the defaults are those of the noisy f32
/// cam problem): a small difference step, a wide first trust region, tight
/// tolerances, no KKT stop.
fn smooth() -> SqpSettings {
    SqpSettings { max_iter: 100, infeasible_iter: 0, fd_step: 1e-6, trust0: 0.5, xtol: 1e-9, ctol: 1e-9, ftol: 0.0, hessian_guess: true }
}

fn check(p: &Hs, x0: &[f64], xs: &[f64], fs: f64) {
    let r = &sqp(p, &[x0.to_vec()], &smooth())[0];
    assert!(r.converged(), "{r:?}");
    for (a, b) in r.x.iter().zip(xs) {
        assert!((a - b).abs() < 1e-6, "x {:?} vs {xs:?}", r.x);
    }
    assert!((r.f - fs).abs() < 1e-6 * (1.0 + fs.abs()), "f {} vs {fs}", r.f);
    assert!(r.violation < 1e-8);
    eprintln!("{} iterations, {} evaluations", r.iterations, r.evaluations);
}

#[test]
fn sqp_finds_the_known_optimum_of_hock_schittkowski_35() {
    let p = Hs {
        n: 3,
        ne: 0,
        ni: 0,
        lo: vec![0.0; 3],
        hi: vec![f64::INFINITY; 3],
        a: DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 2.0]),
        b: DVector::from_column_slice(&[3.0]),
        f: |x| Eval {
            f: 9.0 - 8.0 * x[0] - 6.0 * x[1] - 4.0 * x[2]
                + 2.0 * x[0] * x[0]
                + 2.0 * x[1] * x[1]
                + x[2] * x[2]
                + 2.0 * x[0] * x[1]
                + 2.0 * x[0] * x[2],
            c: vec![],
        },
    };
    check(&p, &[0.5, 0.5, 0.5], &[4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0], 1.0 / 9.0);
}

#[test]
fn sqp_finds_the_known_optimum_of_hock_schittkowski_71_with_an_equality_and_an_inequality() {
    let p = Hs {
        n: 4,
        ne: 1,
        ni: 1,
        lo: vec![1.0; 4],
        hi: vec![5.0; 4],
        a: DMatrix::zeros(0, 4),
        b: DVector::zeros(0),
        f: |x| Eval { f: x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2], c: vec![x.dot(x) - 40.0, 25.0 - x[0] * x[1] * x[2] * x[3]] },
    };
    check(&p, &[1.0, 5.0, 5.0, 1.0], &[1.0, 4.742_999_63, 3.821_149_98, 1.379_408_29], 17.014_017_3);
}

#[test]
fn sqp_finds_the_known_optimum_of_hock_schittkowski_76_with_linear_inequalities() {
    let p = Hs {
        n: 4,
        ne: 0,
        ni: 0,
        lo: vec![0.0; 4],
        hi: vec![f64::INFINITY; 4],
        a: DMatrix::from_row_slice(3, 4, &[1.0, 2.0, 1.0, 1.0, 3.0, 1.0, 2.0, -1.0, 0.0, -1.0, -4.0, 0.0]),
        b: DVector::from_column_slice(&[5.0, 4.0, -1.5]),
        f: |x| Eval {
            f: x[0] * x[0] + 0.5 * x[1] * x[1] + x[2] * x[2] + 0.5 * x[3] * x[3] - x[0] * x[2] + x[2] * x[3] - x[0] - 3.0 * x[1] + x[2]
                - x[3],
            c: vec![],
        },
    };
    check(&p, &[0.5; 4], &[3.0 / 11.0, 23.0 / 11.0, 0.0, 6.0 / 11.0], -4.681_818_181_8);
}

#[test]
fn infeasible_problem_names_the_violated_constraint() {
    // x ≥ 2 (nonlinear form) inside the box [0, 1]: cannot hold.
    let p = Hs {
        n: 1,
        ne: 0,
        ni: 1,
        lo: vec![0.0],
        hi: vec![1.0],
        a: DMatrix::zeros(0, 1),
        b: DVector::zeros(0),
        f: |x| Eval { f: x[0] * x[0], c: vec![2.0 - x[0]] },
    };
    let r = &sqp(&p, &[vec![0.5]], &smooth())[0];
    assert!(!r.converged() || r.violation > 0.5, "{r:?}");
    assert!((r.violation - 1.0).abs() < 1e-6, "closest point x = 1 violates by 1: {r:?}");
}

#[test]
fn cmaes_solves_rosenbrock_10d() {
    use ecocam::opt::cmaes::{Cmaes, CmaesSettings, RankKey};
    let f = |x: &DVector<f64>| (0..9).map(|i| 100.0 * (x[i + 1] - x[i] * x[i]).powi(2) + (1.0 - x[i]).powi(2)).sum::<f64>();
    let mut es =
        Cmaes::new(&[0.0; 10], 0.5, (vec![-5.0; 10], vec![5.0; 10]), &CmaesSettings { population: 64, ..CmaesSettings::default() }, 1);
    let mut best = f64::INFINITY;
    let mut evals = 0;
    while evals < 200_000 && best > 1e-10 {
        let xs = es.ask();
        let keys: Vec<_> = xs.iter().map(|x| RankKey::new(f(x), 0.0)).collect();
        best = best.min(keys.iter().map(|k| k.value).fold(f64::INFINITY, f64::min));
        evals += xs.len();
        es.tell(&xs, &keys);
    }
    eprintln!("Rosenbrock 10-D: f = {best:.2e} after {evals} evaluations");
    assert!(best < 1e-10, "{best}");
    assert!((es.mean.iter().map(|v| (v - 1.0).abs()).fold(0.0, f64::max)) < 1e-4);
}

#[test]
fn cmaes_is_deterministic_and_respects_bounds() {
    use ecocam::opt::cmaes::{Cmaes, CmaesSettings};
    let mut a = Cmaes::new(&[0.0; 3], 1.0, (vec![-0.1; 3], vec![0.2; 3]), &CmaesSettings { population: 16, ..CmaesSettings::default() }, 9);
    let mut b = Cmaes::new(&[0.0; 3], 1.0, (vec![-0.1; 3], vec![0.2; 3]), &CmaesSettings { population: 16, ..CmaesSettings::default() }, 9);
    let (xa, xb) = (a.ask(), b.ask());
    assert_eq!(xa, xb);
    assert!(xa.iter().all(|x| x.iter().all(|v| (-0.1..=0.2).contains(v))));
}

/// Rosenbrock in 3-D, recording every point each batch call holds.
struct Recorded {
    calls: std::sync::Mutex<Vec<Vec<DVector<f64>>>>,
}

impl Problem for Recorded {
    fn dim(&self) -> usize {
        3
    }
    fn eval(&self, xs: &[DVector<f64>]) -> Vec<Result<Eval, EvalError>> {
        self.calls.lock().unwrap().push(xs.to_vec());
        xs.iter()
            .map(|x| Ok(Eval { f: (0..2).map(|i| 100.0 * (x[i + 1] - x[i] * x[i]).powi(2) + (1.0 - x[i]).powi(2)).sum(), c: vec![] }))
            .collect()
    }
}

/// A rejected step leaves x where it was: the next iteration reuses its
/// differences instead of evaluating them again, so no point is ever
/// evaluated twice, and the SQP still converges.
#[test]
fn a_rejected_step_costs_no_second_differences() {
    let p = Recorded { calls: Default::default() };
    // A first trust region far too wide for Rosenbrock: early steps are rejected.
    let s = SqpSettings { trust0: 1000.0, ..smooth() };
    let r = &sqp(&p, &[vec![-1.2, 1.0, 0.5]], &s)[0];
    assert!(r.converged(), "{r:?}");
    assert!(r.x.iter().all(|v| (v - 1.0).abs() < 1e-5), "{:?}", r.x);
    let calls = p.calls.lock().unwrap();
    let mut seen = std::collections::HashSet::new();
    let evaluated: usize = calls.iter().map(Vec::len).sum();
    for x in calls.iter().flatten() {
        assert!(seen.insert(x.iter().map(|v| v.to_bits()).collect::<Vec<u64>>()), "{x:?} evaluated twice");
    }
    assert_eq!(r.evaluations, evaluated, "the count reported is the count evaluated");
    let fd_batches = calls.iter().filter(|c| c.len() == 6).count();
    assert!(
        r.iterations > fd_batches,
        "no step was rejected ({} iterations, {fd_batches} difference batches): the test proves nothing",
        r.iterations
    );
}
