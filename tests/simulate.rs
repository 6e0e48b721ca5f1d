//! Physics of the reference simulator: spec figures, ledger, convergence,
//! an analytic special case, and the reference files.

use ecocam::law::{ClassicLaw, LawSpec, MotionLaw, Profile};
use ecocam::machine::{Friction, Machine, MechTable, Mechanism};
use ecocam::sim::{simulate, SimOptions, SimResult};
use std::path::Path;

fn run(m: &Machine, law: &MotionLaw) -> SimResult {
    simulate(m, law, &SimOptions::default()).expect("simulation runs")
}

fn reference() -> SimResult {
    run(&Machine::reference(), &Profile::reference().build().unwrap())
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn reference_case_matches_the_checked_figures() {
    let r = reference();
    // docs/model.md, the reference case: 46.46 J (copper 43.72, friction 2.74, brake 0), 53.2 N m, 0.107 rad.
    assert!(rel(r.energy_j, 46.46) < 0.002, "energy {}", r.energy_j);
    assert!(rel(r.ledger.copper_j, 43.72) < 0.002, "copper {}", r.ledger.copper_j);
    assert!(rel(r.ledger.friction_j, 2.74) < 0.005, "friction {}", r.ledger.friction_j);
    assert_eq!(r.ledger.brake_j, 0.0);
    assert!(rel(r.peak_torque_nm, 53.2) < 0.002, "peak {}", r.peak_torque_nm);
    assert!(rel(r.max_tracking_error_rad, 0.107) < 0.005, "track {}", r.max_tracking_error_rad);
    assert_eq!(r.ticks_per_cycle, 4000);
    // Per-interval maxima: rise, dwell, return; their max is the global max.
    assert_eq!(r.intervals.len(), 3);
    let pk = r.intervals.iter().map(|i| i.peak_torque_nm).fold(0.0, f64::max);
    assert_eq!(pk, r.peak_torque_nm);
    let tr = r.intervals.iter().map(|i| i.max_tracking_error_rad).fold(0.0, f64::max);
    assert_eq!(tr, r.max_tracking_error_rad);
    // 1000 position ticks per cycle, each in exactly one interval: 480 + 40 + 480.
    let samples: Vec<_> = r.intervals.iter().map(|i| i.tracking_samples).collect();
    assert_eq!(samples, vec![480, 40, 480]);
    // The 3-4-5 figure of the main job (README) to the bit: any change of operation order shows here.
    assert_eq!(r.energy_j.to_bits(), 46.45713556891679f64.to_bits(), "energy {:?}", r.energy_j);
}

#[test]
fn energy_ledger_closes() {
    for law in ["345", "cycloidal", "modified-trapezoid", "modified-sine"] {
        let p = Profile::reference().with_law(&LawSpec::parse(law).unwrap());
        let r = run(&Machine::reference(), &p.build().unwrap());
        let closure = (r.energy_j - r.ledger.total()).abs();
        assert!(closure < 1e-6 * r.energy_j, "{law}: residual {closure} J of {} J", r.energy_j);
    }
}

#[test]
fn ledger_closes_when_the_brake_works() {
    // A small capacitor and low clamp: regeneration must go to the brake.
    let mut m = Machine::reference();
    m.bus.c = 20e-6;
    m.bus.vbrake = 600.0;
    let law = Profile::reference().with_rpm(1000.0).unwrap().build().unwrap();
    let r = run(&m, &law);
    assert!(r.ledger.brake_j > 0.1, "brake {}", r.ledger.brake_j);
    assert!((r.energy_j - r.ledger.total()).abs() < 1e-6 * r.energy_j);
    // Energy that the brake burns is drawn from the mains again: more than with the big bus.
    let big = run(&Machine::reference(), &law);
    assert!(r.energy_j > big.energy_j);
}

#[test]
fn doubling_substeps_converges() {
    let law = Profile::reference().build().unwrap();
    let mut m = Machine::reference();
    let e4 = run(&m, &law).energy_j;
    m.drive.n_sub = 8;
    let e8 = run(&m, &law).energy_j;
    assert!(rel(e4, e8) < 1e-5, "n_sub 4 → 8: {e4} vs {e8}");
    assert_ne!(e4, e8, "the sub-step count must reach the integrator");
}

#[test]
fn one_more_warmup_cycle_changes_little() {
    let law = Profile::reference().build().unwrap();
    let mut m = Machine::reference();
    let e1 = run(&m, &law).energy_j;
    m.warmup_cycles = 2;
    let e2 = run(&m, &law).energy_j;
    assert!(rel(e1, e2) < 1e-4, "{e1} vs {e2}");
}

/// Constant inertia, no friction or gravity, stiff loops: copper energy is the
/// inverse-dynamics value 3/2 R_s ∫ (J α / k_T)² dt.
#[test]
fn copper_energy_matches_inverse_dynamics() {
    let j = 0.05;
    let mut m = Machine::reference();
    m.mechanism = Mechanism::Table(MechTable::new(vec![j; 16], vec![0.0; 16], vec![0.0; 16]));
    m.friction = Friction { b: 0.0, mc: 0.0, w_eps: 1.0 };
    let d = &mut m.drive;
    d.kff_pos = 1.0;
    d.kp_pos = 300.0;
    d.kp_vel = 60.0;
    d.ki_vel = 3000.0;
    d.pos_every = 1;
    d.vel_every = 1;
    for law in [ClassicLaw::Poly345, ClassicLaw::Cycloidal] {
        let ml = Profile::reference().with_law(&LawSpec::Classic(law)).build().unwrap();
        let r = run(&m, &ml);
        let kt = m.motor.torque_per_iq();
        let n = 200_000;
        let h = ml.period / n as f64;
        let ideal: f64 = (0..n)
            .map(|i| {
                let a = ml.eval((i as f64 + 0.5) * h).acc;
                1.5 * m.motor.rs * (j * a / kt).powi(2) * h
            })
            .sum();
        assert!(rel(r.ledger.copper_j, ideal) < 0.01, "{law:?}: copper {} vs inverse dynamics {ideal}", r.ledger.copper_j);
        assert!(r.ledger.potential_j.abs() < 1e-12 && r.ledger.friction_j == 0.0);
    }
}

#[test]
fn tabulated_slider_crank_matches_closed_form() {
    let m = Machine::reference();
    let law = Profile::reference().build().unwrap();
    let exact = run(&m, &law);
    let mut t = m.clone();
    t.mechanism = Mechanism::Table(m.mechanism.tabulate(1440));
    let tab = run(&t, &law);
    assert!(rel(tab.energy_j, exact.energy_j) < 1e-5, "{} vs {}", tab.energy_j, exact.energy_j);
    assert!((tab.energy_j - tab.ledger.total()).abs() < 1e-6 * tab.energy_j);
}

#[test]
fn slider_crank_derivatives_are_exact() {
    let m = Machine::reference().mechanism;
    let h = 1e-5;
    for i in 0..72 {
        let th = i as f64 * 0.0873 + 0.01;
        let (a, b, c) = (m.eval(th - h), m.eval(th), m.eval(th + h));
        let dj = (c.j - a.j) / (2.0 * h);
        let dw = (c.w - a.w) / (2.0 * h);
        assert!((dj - b.dj).abs() < 1e-7 * (1.0 + b.dj.abs()), "J' at {th}: {dj} vs {}", b.dj);
        assert!((dw - b.dw).abs() < 1e-6 * (1.0 + b.dw.abs()), "W' at {th}: {dw} vs {}", b.dw);
    }
    // Outer dead centre: no slider velocity, so J = J_c + rod terms only; W' = 0.
    let p0 = m.eval(0.0);
    assert!(p0.dw.abs() < 1e-12);
    // Gravity pulls the slider down: lifting it (θ from 180° towards 90°... ) costs energy.
    assert!(m.eval(std::f64::consts::FRAC_PI_2).dw < 0.0);
}

#[test]
fn reference_files_give_the_same_bits_as_the_embedded_default() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference");
    let m = Machine::from_file(&root.join("machine.toml")).unwrap();
    let p = Profile::from_file(&root.join("profile.toml")).unwrap();
    assert_eq!(m, Machine::reference());
    assert_eq!(p, Profile::reference());
    let a = run(&m, &p.build().unwrap());
    let b = reference();
    assert_eq!(a.energy_j.to_bits(), b.energy_j.to_bits());
    assert_eq!(a, b);
}

#[test]
fn overrides_change_timing_and_stroke() {
    let p = Profile::reference();
    let slow = p.clone().with_rpm(250.0).unwrap().build().unwrap();
    assert!((slow.period - 0.5).abs() < 1e-15);
    let half = p.clone().with_stroke(50.0).unwrap().build().unwrap();
    let peak = |l: &MotionLaw| (0..1000).map(|i| l.eval(i as f64 / 1000.0 * l.period).pos).fold(f64::MIN, f64::max);
    assert!((peak(&half) - 50f64.to_radians()).abs() < 1e-9);
    // Half the stroke at the same speed costs less energy.
    let m = Machine::reference();
    assert!(run(&m, &half).energy_j < 0.5 * reference().energy_j);
}

#[test]
fn trace_is_consistent_with_the_totals() {
    let law = Profile::reference().build().unwrap();
    let m = Machine::reference();
    let r = simulate(&m, &law, &SimOptions { trace: true }).unwrap();
    let tr = r.trace.as_ref().unwrap();
    assert_eq!(tr.len(), r.ticks_per_cycle);
    let e: f64 = tr.iter().map(|row| row.p_mains_w * m.drive.t_i).sum();
    assert!(rel(e, r.energy_j) < 1e-12);
    let pk = tr.iter().map(|row| row.torque_nm.abs()).fold(0.0, f64::max);
    assert_eq!(pk, r.peak_torque_nm);
    assert!(tr.iter().all(|row| row.v_bus_v >= m.bus.vdc && row.v_bus_v <= m.bus.vbrake + 1e-9));
}

#[test]
fn stiff_plant_beyond_rk4_stability_reports_divergence() {
    let mut m = Machine::reference();
    // R h / L ≈ 10 with L = 1 µH: far outside RK4's stability region.
    m.motor.ld = 1e-6;
    m.motor.lq = 1e-6;
    let err = simulate(&m, &Profile::reference().build().unwrap(), &SimOptions::default()).unwrap_err();
    let msg = err.to_string();
    assert_eq!(err.exit_code(), 3);
    assert!(msg.contains("at t = ") && msg.contains("tick") && (msg.contains("exceeds 10x") || msg.contains("not finite")), "{msg}");
}
