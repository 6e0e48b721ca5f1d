//! The ideal-tracking bound of `ecocam bound`: converged discretisation, below
//! every law, the analytic optimum of a pure inertia, and the command line.

use ecocam::law::{ClassicLaw, LawSpec, Profile, SegmentSpec};
use ecocam::machine::{Friction, Machine, MechTable, Mechanism};
use ecocam::opt::bound::{ideal_bound, BoundSettings};
use ecocam::sim::ideal::ideal_energy;

#[test]
fn discretisation_converges_on_the_reference_case() {
    let m = Machine::reference();
    let b = ideal_bound(&m, &Profile::reference(), m.motor.m_max, &BoundSettings { rel_tol: 0.0, ..BoundSettings::default() }).unwrap();
    let e: Vec<f64> = b.discretisation.iter().map(|l| l.energy_j).collect();
    eprintln!("bound against discretisation: {:?}", b.discretisation);
    assert_eq!(e.len(), 4);
    for w in e.windows(2) {
        assert!((w[0] - w[1]).abs() < 1e-3 * w[1], "doubling changed the bound by more than 1e-3: {e:?}");
        // Each space holds the coarser one: the bound can only go down (to rounding).
        assert!(w[1] <= w[0] * (1.0 + 1e-9), "{e:?}");
    }
    assert_eq!(b.ideal.brake_j, 0.0, "the reference bus never clamps on the bounding law");
    assert!(b.ideal.peak_torque_nm <= m.motor.m_max);
}

#[test]
fn bound_is_below_every_law_on_the_ideal_model() {
    let m = Machine::reference();
    let p = Profile::reference();
    let b = ideal_bound(&m, &p, m.motor.m_max, &BoundSettings::default()).unwrap();
    let mut laws: Vec<(String, ecocam::law::MotionLaw)> =
        [ClassicLaw::Poly345, ClassicLaw::Cycloidal, ClassicLaw::ModifiedSine, ClassicLaw::ModifiedTrapezoid]
            .iter()
            .map(|l| (l.name().to_string(), p.clone().with_law(&LawSpec::Classic(*l)).build().unwrap()))
            .collect();
    // Cubic and quintic splines through perturbed 3-4-5 samples.
    for (k, spec) in ["cubic-spline", "quintic-spline"].iter().enumerate() {
        for seed in 0..4u64 {
            let mut q = p.clone().with_law(&LawSpec::parse(spec).unwrap());
            for seg in &mut q.segments {
                if let SegmentSpec::Move { law: LawSpec::Spline { degree, intervals, free_deg }, to_deg } = &mut seg.spec {
                    let basis = ecocam::law::SplineBasis::new(*degree, *intervals).unwrap();
                    let from = if *to_deg > 50.0 { 0.0 } else { 100.0 };
                    let mut f = basis.from_345(from, *to_deg);
                    for (j, v) in f.iter_mut().enumerate() {
                        *v += 2.0 * (((j as u64 * 7 + seed * 13 + k as u64) % 11) as f64 / 10.0 - 0.5);
                    }
                    *free_deg = Some(f);
                }
            }
            laws.push((format!("{spec} {seed}"), q.build().unwrap()));
        }
    }
    for (name, l) in &laws {
        let e = ideal_energy(&m, l).energy_j;
        assert!(b.ideal_bound_j < e, "{name}: {e} J is below the bound {} J", b.ideal_bound_j);
    }
}

#[test]
fn pure_inertia_bound_is_the_constant_jerk_cubic() {
    // Constant inertia, no gravity, no friction: min ∫ M² between rest positions
    // is the cubic θ = h(3τ² − 2τ³), ∫α² dt = 12 h²/T³, E = 3/2 R_s J² · 12 h²/(k_T² T³) per move.
    let j = 0.05;
    let mut m = Machine::reference();
    m.mechanism = Mechanism::Table(MechTable::new(vec![j; 16], vec![0.0; 16], vec![0.0; 16]));
    m.friction = Friction { b: 0.0, mc: 0.0, w_eps: 1.0 };
    let p = Profile::reference();
    let law = p.build().unwrap();
    let kt = m.motor.torque_per_iq();
    let mut analytic = 0.0;
    for s in law.segments.iter().filter(|s| s.is_move()) {
        let h = s.theta1 - s.theta0;
        analytic += 1.5 * m.motor.rs * j * j * 12.0 * h * h / (kt * kt * s.dt.powi(3));
    }
    let b = ideal_bound(&m, &p, m.motor.m_max, &BoundSettings::default()).unwrap();
    let rel = (b.ideal_bound_j - analytic).abs() / analytic;
    eprintln!("bound {} J, analytic {analytic} J, rel {rel:e}", b.ideal_bound_j);
    assert!(rel < 1e-4, "bound {} J vs analytic {analytic} J", b.ideal_bound_j);
}

#[test]
fn a_binding_torque_limit_holds_and_raises_the_bound() {
    let m = Machine::reference();
    let p = Profile::reference();
    let free = ideal_bound(&m, &p, m.motor.m_max, &BoundSettings::default()).unwrap();
    let lim = 0.8 * free.ideal.peak_torque_nm;
    let b = ideal_bound(&m, &p, lim, &BoundSettings::default()).unwrap();
    assert!(b.ideal.peak_torque_nm <= lim * (1.0 + 1e-5), "peak {} vs limit {lim}", b.ideal.peak_torque_nm);
    assert!(b.ideal_bound_j > free.ideal_bound_j);
}

#[test]
fn bound_command_reports_the_documented_keys() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ecocam")).args(["bound", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in ["ideal_bound_j", "ideal_baseline_j", "ideal_law_j", "discretisation"] {
        assert!(v.get(k).is_some(), "missing {k}: {v}");
    }
    let (b, base) = (v["ideal_bound_j"].as_f64().unwrap(), v["ideal_baseline_j"].as_f64().unwrap());
    assert!(b > 0.0 && b < base);
}

/// A bound is a bound, or says what it is: the default on the reference case
/// converged and within its torque limit; an impossible torque limit is
/// infeasible (exit 3, JSON `feasible` false, the reason named), a descending
/// or oversized discretisation refused before any work.
#[test]
fn a_bound_that_breaks_its_limit_or_did_not_converge_is_not_a_bound() {
    let m = Machine::reference();
    let ok = ideal_bound(&m, &Profile::reference(), m.motor.m_max, &BoundSettings::default()).unwrap();
    assert!(ok.converged && ok.feasible && ok.reason.is_none(), "{:?}", ok.reason);
    let tight = ideal_bound(&m, &Profile::reference(), 1.0, &BoundSettings::default()).unwrap();
    assert!(!tight.feasible && tight.ideal.peak_torque_nm > 30.0);
    assert!(tight.reason.as_deref().unwrap().contains("torque limit 1 N m"), "{:?}", tight.reason);
    let one =
        ideal_bound(&m, &Profile::reference(), m.motor.m_max, &BoundSettings { levels: vec![24], ..BoundSettings::default() }).unwrap();
    assert!(!one.converged && one.reason.as_deref().unwrap().contains("at least two"));
    let run = |args: &[&str]| std::process::Command::new(env!("CARGO_BIN_EXE_ecocam")).arg("bound").args(args).output().unwrap();
    let o = run(&["--torque-limit-nm", "1", "--json"]);
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((v["feasible"].as_bool(), v["converged"].as_bool()), (Some(false), Some(true)));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a bound"));
    for (args, needle) in [(["--discretisation", "48,24"], "24 after 48 is not finer"), (["--discretisation", "100000"], "[2, 1024]")] {
        let o = run(&args);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code() == Some(2) && e.contains(needle), "{args:?}: {e}");
    }
    let o = run(&["--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(o.status.success() && v["converged"] == true && v["feasible"] == true);
}
