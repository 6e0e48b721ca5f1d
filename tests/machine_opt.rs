//! Optimising a machine of several axes on one bus: the incremental
//! evaluator is exact, the joint optimum is never worse than its starts,
//! limits hold, and the files it writes read back to the bit.

mod common;
use ecocam::multi::MultiAxis;
use ecocam::opt::cam::CamSpec;
use ecocam::opt::multi::{optimize_multi, MultiOptions, MultiProblem};
use ecocam::sim::backend::{MultiBatch, MultiPoint};
use ecocam::sim::{Backend, Evaluator, Execution};
use nalgebra::DVector;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

const REF: &str = include_str!("../sweeps/reference/machine.toml");
const PROFILE: &str = include_str!("../sweeps/reference/profile.toml");

/// Two reference axes on own buses of 30 µF and a common one of 60 µF (700 V
/// brake), the second's phase free over the whole cycle.
fn machine(dir: &Path) -> PathBuf {
    let axis = REF
        .replace("capacitance_uf = 470.0         # C", "capacitance_uf = 30.0")
        .replace("vbrake_v = 820.0               # brake chopper clamp", "vbrake_v = 700.0");
    std::fs::write(dir.join("axis.toml"), axis).unwrap();
    std::fs::write(dir.join("profile.toml"), PROFILE).unwrap();
    let s = "name = \"two\"\nmaster_rpm = 500.0\n[bus]\ncapacitance_uf = 60.0\nvdc_v = 565.0\nvbrake_v = 700.0\n\
             [[axis]]\nname = \"a\"\nmachine = \"axis.toml\"\nprofile = \"profile.toml\"\n\
             [[axis]]\nname = \"b\"\nmachine = \"axis.toml\"\nprofile = \"profile.toml\"\nphase_deg = 0.0\nphase_free_deg = [0.0, 750.0]\n";
    let f = dir.join("two.toml");
    std::fs::write(&f, s).unwrap();
    f
}

/// An evaluation that changes one axis re-simulates that axis alone and
/// re-runs the bus on the other's stored trace: the bits of simulating every
/// axis again, and of the batch's own bus kernel over both.
#[test]
fn the_incremental_evaluation_is_exact() {
    let d = tempfile::tempdir().unwrap();
    let m = MultiAxis::from_file(&machine(d.path())).unwrap();
    let specs = vec![CamSpec::new(ecocam::law::SplineDegree::Cubic); 2];
    let ev = || Arc::new(Mutex::new(Evaluator::new(Backend::Cpu).unwrap()));
    let warm = MultiProblem::new(&m, &specs, true, None, ev()).unwrap();
    let n = ecocam::opt::Problem::dim(&warm);
    assert_eq!(n, 2 * 18 + 1, "18 via-points an axis and one free phase");
    let x0 = DVector::from_fn(n, |i, _| if i == n - 1 { 0.2 } else { 0.01 * ((i as f64) * 0.7).sin() });
    let mut x1 = x0.clone();
    x1[3] += 1e-3; // one via-point of axis a
    let mut x2 = x0.clone();
    x2[n - 1] += 1e-3; // the phase of axis b
    let warm_r: Vec<_> =
        [x0.clone(), x1.clone(), x2.clone()].iter().map(|x| warm.simulate(std::slice::from_ref(x)).pop().unwrap().unwrap()).collect();
    let runs = warm.axis_runs.load(std::sync::atomic::Ordering::Relaxed);
    assert_eq!(runs, 4, "two axes, then one axis each: {runs}");
    let cold = MultiProblem::new(&m, &specs, true, None, ev()).unwrap();
    for (x, w) in [x0, x1, x2].iter().zip(&warm_r) {
        let c = cold.simulate(std::slice::from_ref(x)).pop().unwrap().unwrap();
        assert_eq!(
            (w.energy_j.to_bits(), w.brake_j.to_bits(), w.peak_grid_power_w.to_bits()),
            (c.energy_j.to_bits(), c.brake_j.to_bits(), c.peak_grid_power_w.to_bits())
        );
        // The batch's own machine candidate: each axis's cycle and the bus kernel.
        let laws = cold.laws_at(x.as_slice()).unwrap();
        let p = MultiPoint { laws, phases_deg: cold.phases_at(x.as_slice()) };
        let b = Evaluator::new(Backend::Cpu).unwrap().evaluate_multi_batch(&m, &MultiBatch::new(&m), &[p]).pop().unwrap().unwrap();
        assert_eq!(b.energy_j.to_bits(), c.energy_j.to_bits());
        assert_eq!(b.peak_grid_power_w.to_bits(), c.peak_grid_power_w.to_bits());
    }
}

/// The joint optimum of laws and phases is never worse than the profiles'
/// laws at the file's phases, their best phases, or the axes optimised alone;
/// every candidate it reports meets its limits where it says so.
#[test]
fn the_joint_optimum_is_never_worse_than_its_starts() {
    let d = tempfile::tempdir().unwrap();
    let m = MultiAxis::from_file(&machine(d.path())).unwrap();
    let mut o = MultiOptions::new(&m);
    o.spline = Some(ecocam::law::SplineDegree::Cubic);
    o.alone_budget = 640;
    o.joint.max_iter = 15;
    o.exec = Execution::on(Backend::Cpu);
    let r = optimize_multi(&m, &o, &mut ecocam::observe::Quiet).unwrap();
    let e = r.best.result.energy_j;
    assert!(r.best.feasible, "{:?}", r.best.violated);
    let bp = r.baseline_best_phase.as_ref().unwrap();
    for (what, p) in [("baseline", &r.baseline), ("alone", &r.alone), ("baseline at its best phase", bp)] {
        assert!(!p.feasible || e <= p.result.energy_j, "{what}: {} < {e}", p.result.energy_j);
    }
    // Phasing alone: in phase 137.55 J (a third in the brakes), about 95 J apart.
    assert!((r.baseline.result.energy_j - 137.56).abs() < 0.05, "{}", r.baseline.result.energy_j);
    assert!(bp.result.energy_j < 100.0, "{}", bp.result.energy_j);
    assert!(e < 0.7 * r.baseline.result.energy_j, "laws and phases together: {e}");
    assert!(e < r.alone.result.energy_j, "sharing the bus pays: {e} vs {}", r.alone.result.energy_j);
    assert!(r.axis_runs > 0);
    // The two axes are the same machine, profile and limits: optimised alone once.
    let alone = r.stages.iter().find(|s| s.name == ecocam::opt::run::StageKind::EachAxisAlone).unwrap();
    assert_eq!(alone.iterations, 1, "one distinct axis");
    let (za, zb) = (&r.alone_results[0].as_ref().unwrap().z, &r.alone_results[1].as_ref().unwrap().z);
    assert_eq!(za, zb);
    // Every joint SQP stage says, typed, what stopped it.
    for st in r.stages.iter().filter(|s| s.name == ecocam::opt::run::StageKind::JointSqp) {
        assert!(matches!(st.stop, Some(ecocam::opt::run::StageStop::Sqp(_))), "{:?}", st.stop);
    }
}

/// A limit on the peak mains power is met by the result, or the result says it is not.
#[test]
fn a_grid_power_limit_is_held() {
    let d = tempfile::tempdir().unwrap();
    let m = MultiAxis::from_file(&machine(d.path())).unwrap();
    let mut o = MultiOptions::new(&m);
    o.spline = Some(ecocam::law::SplineDegree::Cubic);
    o.alone_budget = 640;
    o.joint.max_iter = 15;
    o.grid_limit_w = Some(4_500.0);
    o.exec = Execution::on(Backend::Cpu);
    let r = optimize_multi(&m, &o, &mut ecocam::observe::Quiet).unwrap();
    assert!(
        !r.baseline.feasible && r.baseline.violated.iter().any(|v| v.contains("peak mains power")),
        "the 3-4-5 laws in phase need 6.6 kW"
    );
    assert!(r.best.feasible, "{:?}", r.best.violated);
    assert!(r.best.result.peak_grid_power_w <= 4_500.0 * (1.0 + 1e-6), "{}", r.best.result.peak_grid_power_w);
}

/// `optimize --machine … --out DIR` writes each axis's law and the machine
/// file with the chosen phases, which `simulate --machine` reads back to the
/// reported energy, bit for bit; the JSON carries the interface's keys.
#[test]
fn optimize_out_files_read_back_to_the_bit() {
    let d = tempfile::tempdir().unwrap();
    let f = machine(d.path());
    let out = d.path().join("o");
    let o = common::ecocam()
        .args(["optimize", "--spline", "cubic", "--budget", "640", "--backend", "cpu", "--json", "--machine"])
        .arg(&f)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = &v["results"][0];
    for k in ["energy_j", "brake_j", "peak_grid_power_w", "feasible", "axes"] {
        assert!(!r[k].is_null(), "results[].{k}");
    }
    for k in ["name", "phase_deg", "inverter_energy_j", "points"] {
        assert!(!r["axes"][0][k].is_null(), "results[].axes[].{k}");
    }
    // Beside the bound, the gap that remains; each stage's typed stop in words.
    let (bound, gap) = (v["ideal_bound_j"].as_f64().unwrap(), v["gap_to_bound_j"].as_f64().unwrap());
    assert!((r["energy_j"].as_f64().unwrap() - bound - gap).abs() < 1e-9 && gap > 0.0, "bound {bound}, gap {gap}");
    assert!(v["gap_to_bound_pct"].as_f64().unwrap() > 0.0 && v["share_of_reachable_saving_pct"].as_f64().unwrap() > 0.0);
    let joint = v["stages"].as_array().unwrap().iter().find(|s| s["name"] == "joint sqp").unwrap();
    assert!(joint["stop"].as_str().is_some_and(|w| !w.is_empty()), "{joint}");
    for top in ["baseline", "alone"] {
        for k in ["energy_j", "brake_j", "peak_grid_power_w", "feasible", "axes"] {
            assert!(!v[top][k].is_null(), "{top}.{k}");
        }
    }
    let s = common::ecocam().args(["simulate", "--json", "--machine"]).arg(out.join("machine-optimal.toml")).output().unwrap();
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    let w: serde_json::Value = serde_json::from_slice(&s.stdout).unwrap();
    assert_eq!(w["energy_j"].as_f64().unwrap().to_bits(), r["energy_j"].as_f64().unwrap().to_bits());
    assert_eq!(w["axes"][1]["phase_deg"], r["axes"][1]["phase_deg"]);
    let both = common::ecocam().args(["optimize", "--spline", "both", "--machine"]).arg(&f).output().unwrap();
    assert_eq!(both.status.code(), Some(2));
}
