//! Splines through virtual via-points: end conditions, continuity, convergence
//! order, the linear map against a direct solve, limits against dense evaluation.

use ecocam::law::limits::spline_limits;
use ecocam::law::{KinLimits, LawSpec, PiecewisePoly, Profile, SegmentSpec, SplineBasis, SplineDegree};
use ecocam::machine::Machine;
use ecocam::sim::{simulate, SimOptions};
use nalgebra::{DMatrix, DVector};

const DEGREES: [SplineDegree; 2] = [SplineDegree::Cubic, SplineDegree::Quintic];

/// Deterministic pseudo-random numbers in [−1, 1) (SplitMix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// A random spline of the given degree: 3-4-5 samples plus noise.
fn random_spline(deg: SplineDegree, n: usize, rng: &mut Rng) -> (SplineBasis, f64, f64, Vec<f64>) {
    let b = SplineBasis::new(deg, n).unwrap();
    let (q0, qn) = (0.3, 2.0);
    let x: Vec<f64> = b.from_345(q0, qn).iter().map(|v| v + 0.2 * rng.next()).collect();
    (b, q0, qn, x)
}

#[allow(clippy::needless_range_loop)] // the formula's indices d and k
fn derivs(c: &[f64; 6], u: f64) -> [f64; 6] {
    let mut out = [0.0; 6];
    for d in 0..6 {
        for k in d..6 {
            let f: f64 = ((k - d + 1)..=k).map(|x| x as f64).product();
            out[d] += c[k] * f * u.powi((k - d) as i32);
        }
    }
    out
}

#[test]
fn free_parameter_count_and_interpolation() {
    let mut rng = Rng(1);
    for deg in DEGREES {
        for n in [4, 5, 12, 33, 64] {
            let (b, q0, qn, x) = random_spline(deg, n, &mut rng);
            assert_eq!(b.free_count(), n - 3);
            let q = b.points(q0, qn, &x);
            assert_eq!(q.len(), n + 1);
            let c = b.coeffs(q0, qn, &x);
            for i in 0..n {
                assert!((derivs(&c[i], 0.0)[0] - q[i]).abs() < 1e-12, "{deg:?} n={n} knot {i}");
                assert!((derivs(&c[i], 1.0)[0] - q[i + 1]).abs() < 1e-12, "{deg:?} n={n} knot {}", i + 1);
            }
        }
    }
}

#[test]
fn every_spline_move_starts_and_ends_at_rest_with_its_stroke() {
    let mut rng = Rng(2);
    for deg in DEGREES {
        for n in [4, 7, 12, 64] {
            let (b, q0, qn, x) = random_spline(deg, n, &mut rng);
            let c = b.coeffs(q0, qn, &x);
            let (s, e) = (derivs(&c[0], 0.0), derivs(&c[n - 1], 1.0));
            assert!((s[0] - q0).abs() < 1e-12 && (e[0] - qn).abs() < 1e-12);
            for d in 1..=deg.end_derivatives() {
                assert!(s[d].abs() < 1e-12 && e[d].abs() < 1e-12, "{deg:?} n={n} d{d}: {} {}", s[d], e[d]);
            }
        }
    }
}

#[test]
fn continuity_up_to_the_promised_derivative_and_a_jump_in_the_next() {
    let mut rng = Rng(3);
    for deg in DEGREES {
        let n = 12;
        let (b, q0, qn, x) = random_spline(deg, n, &mut rng);
        let c = b.coeffs(q0, qn, &x);
        let mut biggest_jump: f64 = 0.0;
        for i in 1..n {
            let (l, r) = (derivs(&c[i - 1], 1.0), derivs(&c[i], 0.0));
            for d in 0..=deg.continuity() {
                assert!((l[d] - r[d]).abs() < 1e-9 * (1.0 + l[d].abs()), "{deg:?} knot {i} d{d}: {} vs {}", l[d], r[d]);
            }
            let d = deg.continuity() + 1;
            biggest_jump = biggest_jump.max((l[d] - r[d]).abs());
        }
        assert!(biggest_jump > 1e-3, "{deg:?}: derivative {} should jump, max jump {biggest_jump}", deg.continuity() + 1);
    }
}

/// The 4-5-6-7 polynomial: zero velocity, acceleration and jerk at both ends.
fn p4567(t: f64) -> f64 {
    t.powi(4) * (35.0 + t * (-84.0 + t * (70.0 - 20.0 * t)))
}

fn max_error(deg: SplineDegree, n: usize) -> f64 {
    let b = SplineBasis::new(deg, n).unwrap();
    let x: Vec<f64> = (2..=n - 2).map(|j| p4567(j as f64 / n as f64)).collect();
    let pp = PiecewisePoly { coeffs: b.coeffs(0.0, 1.0, &x) };
    (0..=4000).map(|k| k as f64 / 4000.0).map(|t| (pp.eval_u(t * n as f64)[0] - p4567(t)).abs()).fold(0.0, f64::max)
}

#[test]
fn convergence_order_on_the_4567_polynomial() {
    // Interpolation theory: O(h^4) for the cubic, O(h^6) for the quintic.
    for (deg, order) in [(SplineDegree::Cubic, 4.0), (SplineDegree::Quintic, 6.0)] {
        let errs: Vec<f64> = [16, 32, 64].iter().map(|&n| max_error(deg, n)).collect();
        for w in errs.windows(2) {
            let observed = (w[0] / w[1]).log2();
            eprintln!("{deg:?}: errors {errs:?}, observed order {observed:.2}");
            assert!((observed - order).abs() < 0.25, "{deg:?}: observed order {observed:.2}, errors {errs:?}");
        }
    }
}

/// Direct solve of the whole spline system in absolute time (another
/// formulation: unknowns a_{i,k} of Σ a_k (t − t_i)^k, knots q_1, q_{n−1}).
fn direct(deg: SplineDegree, n: usize, dt: f64, q0: f64, qn: f64, x: &[f64]) -> Vec<[f64; 6]> {
    let p = deg.degree();
    let pc = p + 1;
    let h = dt / n as f64;
    let m = n * pc + 2;
    let mut s = DMatrix::<f64>::zeros(m, m);
    let mut r = DVector::<f64>::zeros(m);
    let mut q: Vec<Option<f64>> = vec![None; n + 1];
    q[0] = Some(q0);
    q[n] = Some(qn);
    for (j, v) in x.iter().enumerate() {
        q[j + 2] = Some(*v);
    }
    let unknown = |j: usize| if j == 1 { n * pc } else { n * pc + 1 };
    let dpow = |k: usize, d: usize, t: f64| -> f64 {
        if d > k {
            0.0
        } else {
            ((k - d + 1)..=k).map(|v| v as f64).product::<f64>() * t.powi((k - d) as i32)
        }
    };
    let mut row = 0;
    for i in 0..n {
        for (t, j) in [(0.0, i), (h, i + 1)] {
            for k in 0..pc {
                s[(row, i * pc + k)] = dpow(k, 0, t);
            }
            match q[j] {
                Some(v) => r[row] = v,
                None => s[(row, unknown(j))] = -1.0,
            }
            row += 1;
        }
    }
    for i in 1..n {
        for d in 1..=deg.continuity() {
            for k in 0..pc {
                s[(row, (i - 1) * pc + k)] = dpow(k, d, h);
                s[(row, i * pc + k)] -= dpow(k, d, 0.0);
            }
            row += 1;
        }
    }
    for d in 1..=deg.end_derivatives() {
        for k in 0..pc {
            s[(row, k)] = dpow(k, d, 0.0);
            s[(row + 1, (n - 1) * pc + k)] = dpow(k, d, h);
        }
        row += 2;
    }
    let a = s.lu().solve(&r).unwrap();
    // Back to the normalised variable u = (t − t_i)/h: c_k = a_k h^k.
    (0..n)
        .map(|i| {
            let mut c = [0.0; 6];
            for k in 0..pc {
                c[k] = a[i * pc + k] * h.powi(k as i32);
            }
            c
        })
        .collect()
}

#[test]
fn linear_map_agrees_with_direct_solve() {
    let mut rng = Rng(4);
    for deg in DEGREES {
        for n in [4, 9, 12, 20] {
            let b = SplineBasis::new(deg, n).unwrap();
            for _ in 0..5 {
                let (q0, qn) = (rng.next(), 2.0 + rng.next());
                let x: Vec<f64> = (0..n - 3).map(|_| 2.0 * rng.next()).collect();
                let a = b.coeffs(q0, qn, &x);
                let d = direct(deg, n, 0.12, q0, qn, &x);
                for i in 0..n {
                    for k in 0..6 {
                        assert!(
                            (a[i][k] - d[i][k]).abs() < 1e-9 * (1.0 + d[i][k].abs()),
                            "{deg:?} n={n} piece {i} c{k}: {} vs {}",
                            a[i][k],
                            d[i][k]
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn limit_inequalities_match_dense_evaluation() {
    let mut rng = Rng(5);
    let dt = 0.12;
    for deg in DEGREES {
        let n = 12;
        let (b, q0, qn, x) = random_spline(deg, n, &mut rng);
        let lim = KinLimits { vel_max: Some(40.0), acc_max: Some(900.0), jerk_max: Some(5e4), pos_min: Some(-0.1), pos_max: Some(2.2) };
        let dense = 16;
        let ineq = spline_limits(&b, q0, qn, dt, &lim, dense);
        assert_eq!(ineq.a.ncols(), n - 3);
        // Each row's slack is limit − |value| at its sample: the tightest row must
        // equal the dense maximum of each quantity to within the sampling error.
        let pp = PiecewisePoly { coeffs: b.coeffs(q0, qn, &x) };
        let h = dt / n as f64;
        let m = 2000 * n; // a multiple of n: the knots are among the samples
        let dense_max =
            |d: usize| (0..=m).map(|k| pp.eval_u(k as f64 / m as f64 * n as f64)[d].abs() / h.powi(d as i32)).fold(0.0, f64::max);
        let slack = &ineq.b - &ineq.a * DVector::from_column_slice(&x);
        for (d, name, limit) in [(1, "ω", 40.0), (2, "α", 900.0), (3, "jerk", 5e4)] {
            let rows: Vec<usize> = (0..ineq.rows()).filter(|&r| ineq.labels[r].starts_with(name)).collect();
            let sampled = rows.iter().map(|&r| limit - slack[r]).fold(f64::MIN, f64::max);
            let exact = dense_max(d);
            let exact_rows = deg == SplineDegree::Cubic && d >= 2;
            let tol = if exact_rows { 1e-9 } else { 2e-2 };
            assert!(sampled <= exact * (1.0 + 1e-9), "{deg:?} {name}: sampled {sampled} above dense {exact}");
            assert!((exact - sampled) <= tol * exact, "{deg:?} {name}: sampled {sampled} vs dense {exact}");
        }
        // Position rows: the value itself at each sample.
        let pmax = (0..=m).map(|k| pp.eval_u(k as f64 / m as f64 * n as f64)[0]).fold(f64::MIN, f64::max);
        let rows: Vec<usize> = (0..ineq.rows()).filter(|&r| ineq.labels[r].starts_with("θ <=")).collect();
        let sampled = rows.iter().map(|&r| 2.2 - slack[r]).fold(f64::MIN, f64::max);
        assert!((pmax - sampled).abs() < 1e-3 * pmax, "θ max {pmax} vs {sampled}");
        // A law inside every limit satisfies every row; one outside breaks one.
        let tight = KinLimits { vel_max: Some(0.5 * dense_max(1)), ..KinLimits::default() };
        let t = spline_limits(&b, q0, qn, dt, &tight, dense);
        let (worst, row) = t.worst(&x).unwrap();
        assert!(worst > 0.0 && t.labels[row].starts_with("ω"), "{worst} {}", t.labels[row]);
    }
}

#[test]
fn bad_spline_input() {
    for n in [0, 1, 3] {
        let e = SplineBasis::new(SplineDegree::Cubic, n).unwrap_err().to_string();
        assert!(e.contains(&format!("intervals = {n}")) && e.contains("3 < n"), "{e}");
    }
    let p = |body: &str| {
        let text = format!("master_rpm = 500.0\n[[segment]]\ntype = \"move\"\nmaster_deg = 360.0\nto_deg = 100.0\n{body}\n[[segment]]\ntype = \"move\"\nmaster_deg = 360.0\nto_deg = 0.0\nlaw = \"345\"\n");
        Profile::from_toml(ecocam::config::Source { file: "p.toml", text: &text })
    };
    let e = p("law = \"cubic-spline\"\nintervals = 3").unwrap_err().to_string();
    assert!(e.contains("intervals") && e.contains("[4, 1024]"), "{e}");
    let e = p("law = \"cubic-spline\"\nintervals = 6\nfree_points_deg = [10.0, 50.0]").unwrap_err().to_string();
    assert!(e.contains("p.toml:8:") && e.contains("2 points given") && e.contains("has 3 free points"), "{e}");
    let e = p("law = \"quintic-spline\"\nintervals = 6\nfree_points_deg = [10.0, nan, 90.0]").unwrap_err().to_string();
    assert!(e.contains("free_points_deg") && e.contains("point 2 = NaN must be a finite number"), "{e}");
    let e = p("law = \"345\"\nintervals = 6").unwrap_err().to_string();
    assert!(e.contains("only a spline law has intervals"), "{e}");
    let ok = p("law = \"cubic-spline\"\nintervals = 6\nfree_points_deg = [20.0, 50.0, 80.0]").unwrap();
    assert!(
        matches!(&ok.segments[0].spec, SegmentSpec::Move { law: LawSpec::Spline { intervals: 6, free_deg: Some(v), .. }, .. } if v.len() == 3)
    );
}

#[test]
fn explicit_345_points_equal_the_default_start() {
    let b = SplineBasis::new(SplineDegree::Quintic, 12).unwrap();
    let pts: Vec<f64> = b.from_345(0.0, 100f64.to_radians()).iter().map(|v| v.to_degrees()).collect();
    let implicit = Profile::reference().with_law(&LawSpec::parse("quintic-spline").unwrap());
    let mut explicit = implicit.clone();
    if let SegmentSpec::Move { law: LawSpec::Spline { free_deg, .. }, .. } = &mut explicit.segments[0].spec {
        *free_deg = Some(pts);
    }
    let m = Machine::reference();
    let a = simulate(&m, &implicit.build().unwrap(), &SimOptions::default()).unwrap();
    let e = simulate(&m, &explicit.build().unwrap(), &SimOptions::default()).unwrap();
    assert!((a.energy_j - e.energy_j).abs() < 1e-9 * a.energy_j);
}

#[test]
fn reference_case_with_345_start_splines_costs_about_the_345_law() {
    let m = Machine::reference();
    let base = simulate(&m, &Profile::reference().build().unwrap(), &SimOptions::default()).unwrap().energy_j;
    for (name, tol) in [("cubic-spline", 0.005), ("quintic-spline", 0.02)] {
        let law = Profile::reference().with_law(&LawSpec::parse(name).unwrap()).build().unwrap();
        let r = simulate(&m, &law, &SimOptions::default()).unwrap();
        assert!((r.energy_j - base).abs() < tol * base, "{name}: {} J vs 3-4-5 {base} J", r.energy_j);
        assert_eq!(r.intervals.len(), 12 + 1 + 12);
        assert!((r.energy_j - r.ledger.total()).abs() < 1e-6 * r.energy_j);
    }
}

#[test]
fn spline_profile_file_loads_with_limits() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/profile-cubic.toml");
    let p = Profile::from_file(&path).unwrap();
    assert!((p.limits.vel_max.unwrap() - 600.0 * std::f64::consts::TAU / 60.0).abs() < 1e-12);
    assert_eq!(p.limits.acc_max, Some(3000.0));
    let mut same = Profile::reference().with_law(&LawSpec::parse("cubic-spline").unwrap());
    same.limits = p.limits;
    assert_eq!(p, same);
}

#[test]
fn prolongation_to_finer_knots_is_exact_for_both_degrees() {
    let mut rng = Rng(77);
    for deg in DEGREES {
        for (n, fine_n) in [(12, 24), (12, 48), (8, 24)] {
            let (b, q0, qn, x) = random_spline(deg, n, &mut rng);
            let fine = SplineBasis::new(deg, fine_n).unwrap();
            let xf = b.prolong(q0, qn, &x, &fine).unwrap();
            assert_eq!(xf.len(), fine_n - 3);
            let coarse = PiecewisePoly { coeffs: b.coeffs(q0, qn, &x) };
            let finer = PiecewisePoly { coeffs: fine.coeffs(q0, qn, &xf) };
            // Dense samples of position and its first three derivatives (per unit of the move's duration).
            let k = (fine_n / n) as f64;
            let mut worst = [0.0f64; 4];
            for s in 0..=4000 {
                let t = s as f64 / 4000.0;
                let a = coarse.eval_u(t * n as f64);
                let f = finer.eval_u(t * fine_n as f64);
                for d in 0..4 {
                    // d/du of the fine spline is (1/k)^d of the coarse one.
                    let fd = f[d] * k.powi(d as i32);
                    worst[d] = worst[d].max((fd - a[d]).abs() / (1.0 + a[d].abs()));
                }
            }
            // Position and velocity to 1e-12; acceleration and jerk carry the
            // rounding of the spline solves times k² and k³ (measured 3e-13, 2e-12 at k = 4).
            assert!(
                worst[0] < 1e-12 && worst[1] < 1e-12 && worst[2] < 1e-10 && worst[3] < 1e-10,
                "{} {n} -> {fine_n}: {worst:?}",
                deg.name()
            );
        }
        // Only to multiples: 12 -> 18 is refused with the rule.
        let (b, q0, qn, x) = random_spline(deg, 12, &mut rng);
        let e = b.prolong(q0, qn, &x, &SplineBasis::new(deg, 18).unwrap()).unwrap_err().to_string();
        assert!(e.contains("multiple"), "{e}");
    }
}
