//! Several axes on one DC bus (docs/model.md §8): the spec's identities on
//! the f64 reference, the batch backends' bits, ledgers, the machine file's
//! errors and the command's JSON.

mod common;
use ecocam::config::Source;
use ecocam::machine::Machine;
use ecocam::multi::MultiAxis;
use ecocam::sim::backend::{MultiBatch, MultiPoint};
use ecocam::sim::multi::simulate_multi;
use ecocam::sim::{simulate, Backend, Evaluator, Execution, SimOptions};
use std::path::{Path, PathBuf};

const REF: &str = include_str!("../sweeps/reference/machine.toml");
const PROFILE: &str = include_str!("../sweeps/reference/profile.toml");

/// The reference machine file with its bus at `c_uf` µF and `vbrake` V.
fn axis_text(c_uf: f64, vbrake: f64) -> String {
    REF.replace("capacitance_uf = 470.0         # C", &format!("capacitance_uf = {c_uf}"))
        .replace("vbrake_v = 820.0               # brake chopper clamp", &format!("vbrake_v = {vbrake}"))
}

/// A folder with `axis.toml` (own bus `own_uf`, 700 V) and `profile.toml`, and a
/// machine file of the given axes (name, phase) on a common bus of `c_uf` µF.
fn machine(dir: &Path, own_uf: f64, c_uf: f64, axes: &[(&str, f64)]) -> PathBuf {
    std::fs::write(dir.join("axis.toml"), axis_text(own_uf, 700.0)).unwrap();
    std::fs::write(dir.join("profile.toml"), PROFILE).unwrap();
    let mut s = format!("name = \"m\"\nmaster_rpm = 500.0\n[bus]\ncapacitance_uf = {c_uf}\nvdc_v = 565.0\nvbrake_v = 700.0\n");
    for (n, p) in axes {
        s += &format!("[[axis]]\nname = \"{n}\"\nmachine = \"axis.toml\"\nprofile = \"profile.toml\"\nphase_deg = {p:?}\n");
    }
    let f = dir.join("m.toml");
    std::fs::write(&f, s).unwrap();
    f
}

/// Two identical axes in phase on one bus of C cost exactly what two
/// separate buses of C/2 cost: every tick's bus state is twice one axis's,
/// and doubling is exact in binary (the independent model: 137.5506 J).
#[test]
fn two_axes_in_phase_on_c_cost_two_separate_buses_of_half_c() {
    let d = tempfile::tempdir().unwrap();
    let m = MultiAxis::from_file(&machine(d.path(), 30.0, 60.0, &[("a", 0.0), ("b", 0.0)])).unwrap();
    let r = simulate_multi(&m, &SimOptions::default()).unwrap();
    assert_eq!(r.energy_j.to_bits(), r.separate_bus_energy_j.to_bits(), "{} vs {}", r.energy_j, r.separate_bus_energy_j);
    assert!((r.energy_j - 137.5506).abs() < 5e-4, "{}", r.energy_j);
    assert!(r.brake_j > 40.0, "a third burnt in the brake: {}", r.brake_j);
    assert_eq!(r.brake_j.to_bits(), r.separate_bus_brake_j.to_bits());
    // The machine's ledger closes: the axes' entries + brake + Δcapacitor.
    assert!(r.ledger_residual_j.abs() < 1e-9 * r.energy_j, "{}", r.ledger_residual_j);
    // Peak mains power: twice one axis's peak tick on its own bus.
    assert!((r.peak_grid_power_w - 6584.0).abs() < 5.0, "{}", r.peak_grid_power_w);
}

/// Half a cycle apart the two axes take the same inverter energy (the
/// second's trace is the first's shifted), and sharing the bus then pays.
#[test]
fn half_a_cycle_apart_the_axes_take_the_same_inverter_energy() {
    let d = tempfile::tempdir().unwrap();
    let mut m = MultiAxis::from_file(&machine(d.path(), 30.0, 60.0, &[("a", 0.0), ("b", 375.0)])).unwrap();
    m = m.clone();
    let r = simulate_multi(&m, &SimOptions { trace: true }).unwrap();
    let (a, b) = (&r.axes[0], &r.axes[1]);
    // One warm-up cycle leaves ~1e-5 of the periodic steady state (model §7).
    assert!(
        (a.inverter_energy_j - b.inverter_energy_j).abs() < 2e-5 * a.inverter_energy_j,
        "{} vs {}",
        a.inverter_energy_j,
        b.inverter_energy_j
    );
    let (ta, tb) = (a.alone.trace.as_ref().unwrap(), b.alone.trace.as_ref().unwrap());
    let n = ta.len();
    let shift = n * 375 / 750;
    let worst = (0..n).map(|k| (ta[k].p_inverter_w - tb[(k + shift) % n].p_inverter_w).abs()).fold(0.0, f64::max);
    let scale = ta.iter().map(|x| x.p_inverter_w.abs()).fold(0.0, f64::max);
    assert!(worst < 1e-2 * scale, "b's trace is a's shifted by half a cycle: worst {worst} W of {scale} W");
    assert!(r.energy_j < r.separate_bus_energy_j, "{} vs {}", r.energy_j, r.separate_bus_energy_j);
}

/// A machine of one axis gives exactly the bits of that axis alone on the
/// common bus, on the f64 reference and on the CPU batch.
#[test]
fn a_machine_of_one_axis_is_that_axis_alone_on_the_common_bus() {
    let d = tempfile::tempdir().unwrap();
    let m = MultiAxis::from_file(&machine(d.path(), 30.0, 45.0, &[("only", 0.0)])).unwrap();
    let law = m.laws().unwrap().pop().unwrap();
    let alone = simulate(&m.on_common_bus(0), &law, &SimOptions::default()).unwrap();
    let r = simulate_multi(&m, &SimOptions::default()).unwrap();
    assert_eq!(r.energy_j.to_bits(), alone.energy_j.to_bits());
    assert_eq!(r.brake_j.to_bits(), alone.ledger.brake_j.to_bits());
    assert_eq!(r.capacitor_j.to_bits(), alone.ledger.capacitor_j.to_bits());
    assert!(alone.ledger.brake_j > 0.0, "the brake works here");
    let mut ev = Evaluator::new(Backend::Cpu).unwrap();
    let b = ev.evaluate_multi(&m).unwrap();
    let one = ev.evaluate(&m.on_common_bus(0), std::slice::from_ref(&law)).pop().unwrap().unwrap();
    assert_eq!(b.energy_j.to_bits(), one.energy_j.to_bits(), "the batch bus over one trace is the axis's own bus");
    assert_eq!(b.brake_j.to_bits(), one.ledger.brake_j.to_bits());
}

/// Phases one whole cycle apart are the same phase, to the bit.
#[test]
fn phases_a_whole_cycle_apart_give_the_same_bits() {
    let d = tempfile::tempdir().unwrap();
    let a = MultiAxis::from_file(&machine(d.path(), 30.0, 60.0, &[("a", 0.0), ("b", 100.3)])).unwrap();
    let b = MultiAxis::from_file(&machine(d.path(), 30.0, 60.0, &[("a", -750.0), ("b", 850.3)])).unwrap();
    assert_eq!(a.axes[1].phase_deg.to_bits(), b.axes[1].phase_deg.to_bits());
    let (ra, rb) = (simulate_multi(&a, &SimOptions::default()).unwrap(), simulate_multi(&b, &SimOptions::default()).unwrap());
    assert_eq!(ra.energy_j.to_bits(), rb.energy_j.to_bits());
    let mut ev = Evaluator::new(Backend::Cpu).unwrap();
    assert_eq!(ev.evaluate_multi(&a).unwrap().energy_j.to_bits(), ev.evaluate_multi(&b).unwrap().energy_j.to_bits());
}

/// The f32 batch of a machine agrees with the f64 reference within the
/// kernel's tolerances, and its ledgers close.
#[test]
fn the_batch_machine_agrees_with_the_f64_reference() {
    let d = tempfile::tempdir().unwrap();
    let m = MultiAxis::from_file(&machine(d.path(), 30.0, 60.0, &[("a", 0.0), ("b", 90.0), ("c", 431.7)])).unwrap();
    let f = simulate_multi(&m, &SimOptions::default()).unwrap();
    let b = Evaluator::new(Backend::Cpu).unwrap().evaluate_multi(&m).unwrap();
    // The peak mains power is one tick's energy where the capacitor runs
    // empty (a threshold): 1e-3, as the saturating candidates' figures.
    for (x, y, what, tol) in [
        (b.energy_j, f.energy_j, "energy", 1e-4),
        (b.separate_bus_energy_j, f.separate_bus_energy_j, "separate", 1e-4),
        (b.brake_j, f.brake_j, "brake", 1e-4),
        (b.peak_grid_power_w, f.peak_grid_power_w, "peak power", 1e-3),
    ] {
        assert!((x - y).abs() < tol * y.abs().max(1.0), "{what}: f32 {x} f64 {y}");
    }
    for (x, y) in b.axes.iter().zip(&f.axes) {
        assert!((x.inverter_energy_j - y.inverter_energy_j).abs() < 1e-4 * y.inverter_energy_j, "{}", x.name);
    }
    assert!(b.ledger_residual_j.abs() < 2e-5 * b.energy_j, "{}", b.ledger_residual_j);
}

/// The GPU's machine (WGSL `cycle` and `bus_cycle`) gives the CPU's bits in
/// the GPU's arithmetic, for a batch of machine points. Skips without an
/// adapter unless ECOCAM_REQUIRE_GPU=1.
#[test]
fn gpu_and_cpu_agree_bit_for_bit_on_machines() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    let d = tempfile::tempdir().unwrap();
    let m = MultiAxis::from_file(&machine(d.path(), 30.0, 60.0, &[("a", 0.0), ("b", 90.0), ("c", 431.7)])).unwrap();
    let mb = MultiBatch::new(&m);
    let base = MultiPoint::of(&m).unwrap();
    let points: Vec<MultiPoint> =
        (0..7).map(|k| MultiPoint { phases_deg: base.phases_deg.iter().map(|p| p + 37.5 * k as f64).collect(), ..base.clone() }).collect();
    let mut g = Evaluator::new(Backend::Gpu).unwrap();
    let mut c = Evaluator::open(&Execution { arith: Some(gpu.arith), ..Execution::on(Backend::Cpu) }).unwrap();
    let (rg, rc) = (g.evaluate_multi_batch(&m, &mb, &points), c.evaluate_multi_batch(&m, &mb, &points));
    assert!(g.take_notices().is_empty(), "the GPU ran");
    for (k, (x, y)) in rg.iter().zip(&rc).enumerate() {
        let (x, y) = (x.as_ref().unwrap(), y.as_ref().unwrap());
        assert_eq!(
            (x.energy_j.to_bits(), x.brake_j.to_bits(), x.peak_grid_power_w.to_bits(), x.capacitor_j.to_bits()),
            (y.energy_j.to_bits(), y.brake_j.to_bits(), y.peak_grid_power_w.to_bits(), y.capacitor_j.to_bits()),
            "point {k}"
        );
        for (a, b) in x.axes.iter().zip(&y.axes) {
            assert_eq!(a.inverter_energy_j.to_bits(), b.inverter_energy_j.to_bits(), "point {k} axis {}", a.name);
        }
    }
}

/// Bad machine files are named: the axis, the field, the rule.
#[test]
fn bad_machine_files_name_the_axis_and_the_rule() {
    let d = tempfile::tempdir().unwrap();
    let f = machine(d.path(), 30.0, 60.0, &[("a", 0.0)]);
    let text = std::fs::read_to_string(&f).unwrap();
    let err = |t: &str| MultiAxis::from_toml(Source { file: "m.toml", text: t }, Some(d.path())).unwrap_err().to_string();
    let dup = format!("{text}[[axis]]\nname = \"a\"\nmachine = \"axis.toml\"\nprofile = \"profile.toml\"\n");
    assert!(err(&dup).contains("axis[2].name") && err(&dup).contains("unique"), "{}", err(&dup));
    std::fs::write(d.path().join("short.toml"), PROFILE.replace("master_deg = 30.0", "master_deg = 60.0")).unwrap();
    let cyc = format!("{text}[[axis]]\nname = \"b\"\nmachine = \"axis.toml\"\nprofile = \"short.toml\"\n");
    let e = err(&cyc);
    assert!(e.contains("axis[2] `b`") && e.contains("780") && e.contains("750") && e.contains("same master cycle"), "{e}");
    std::fs::write(d.path().join("fast.toml"), axis_text(30.0, 700.0).replace("ti_us = 62.5", "ti_us = 31.25")).unwrap();
    let ti = format!("{text}[[axis]]\nname = \"b\"\nmachine = \"fast.toml\"\nprofile = \"profile.toml\"\n");
    let e = err(&ti);
    assert!(e.contains("axis[2] `b`") && e.contains("current period"), "{e}");
    let free = text.replace("phase_deg = 0.0", "phase_deg = 100.0\nphase_free_deg = [200.0, 300.0]");
    assert!(err(&free).contains("outside phase_free_deg"), "{}", err(&free));
    let wide = text.replace("phase_deg = 0.0", "phase_free_deg = [0.0, 900.0]");
    assert!(err(&wide).contains("more than the cycle"), "{}", err(&wide));
    let rev = text.replace("phase_deg = 0.0", "phase_free_deg = [90.0, 10.0]");
    assert!(err(&rev).contains("phase_free_deg") && err(&rev).contains("low to high"), "{}", err(&rev));
    let none = format!("axis = []\n{}", text.split("[[axis]]").next().unwrap());
    assert!(err(&none).contains("no axes") && err(&none).contains("[[axis]]"), "{}", err(&none));
    let nested = text.replace("machine = \"axis.toml\"", "machine = \"m.toml\"");
    assert!(err(&nested).contains("itself a machine of several axes"), "{}", err(&nested));
    let space = text.replace("name = \"a\"", "name = \"press one\"");
    assert!(err(&space).contains("axis[1].name"), "{}", err(&space));
    assert!(Machine::from_file(&f).is_err(), "a one-axis loader refuses a machine of several axes");
}

/// `ecocam simulate --machine` on a machine of several axes: the JSON keys
/// of the interface, and the `--out` files.
#[test]
fn simulate_reports_the_machine_and_every_axis() {
    let d = tempfile::tempdir().unwrap();
    let f = machine(d.path(), 30.0, 60.0, &[("a", 0.0), ("b", 180.0)]);
    let out = d.path().join("o");
    let o = common::ecocam().args(["simulate", "--json", "--machine"]).arg(&f).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in ["energy_j", "brake_j", "peak_grid_power_w", "mean_grid_power_w", "separate_bus_energy_j", "axes"] {
        assert!(!v[k].is_null(), "{k}: {v}");
    }
    for k in
        ["name", "phase_deg", "inverter_energy_j", "copper_j", "friction_j", "peak_torque_nm", "rms_torque_nm", "max_tracking_error_rad"]
    {
        assert!(!v["axes"][1][k].is_null(), "axes[].{k}");
    }
    assert_eq!(v["axes"][1]["phase_deg"], 180.0);
    assert!(v["energy_j"].as_f64().unwrap() < v["separate_bus_energy_j"].as_f64().unwrap());
    for file in ["trace-a.csv", "trace-b.csv", "bus.csv", "power.svg", "result.json"] {
        assert!(out.join(file).exists(), "{file}");
    }
    let bus = std::fs::read_to_string(out.join("bus.csv")).unwrap();
    assert_eq!(bus.lines().count(), 4001, "one row a tick of the measured cycle");
    let e = common::ecocam().args(["simulate", "--machine"]).arg(&f).args(["--stroke-deg", "50"]).output().unwrap();
    assert_eq!(e.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&e.stderr).contains("--stroke-deg"));
}
