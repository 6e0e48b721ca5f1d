//! Identification from drive traces (docs/identify.md): traces made by the
//! f64 reference from a machine the fit does not see (heavier, more
//! frictional, a warm winding), sampled as a scope samples them (20-bit
//! encoder at 1 ms; currents and voltages at 0.25 ms as the mean over one
//! position-loop period, 0.25 N m and 0.4 V noise, 0.01 N m steps).

use ecocam::identify::scope::{record, Scope};
use ecocam::identify::{identify, Parts, Settings};
use ecocam::law::Profile;
use ecocam::machine::Machine;
use ecocam::sim::{simulate, SimOptions};
use ecocam::trace::{Role, Trace};
use ecocam::Error;
use std::path::{Path, PathBuf};
use std::process::Command;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/identify")
}
fn nominal() -> Machine {
    Machine::from_file(&dir().join("nominal.toml")).unwrap()
}
fn truth() -> Machine {
    Machine::from_file(&dir().join("heavier.toml")).unwrap()
}
/// The true machine's mechanism and friction on the nominal motor: what a torque channel alone can determine.
fn truth_mech() -> Machine {
    Machine { motor: nominal().motor, ..truth() }
}
fn profile() -> Profile {
    Profile::from_file(&dir().join("profile.toml")).unwrap()
}
fn cubic_optimum() -> Profile {
    Profile::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/optimal-cubic-n12.toml")).unwrap()
}
fn traced(m: &Machine, rpm: f64, channels: &[Role], seed: u64, start_s: f64, cycles: usize) -> Trace {
    let law = profile().with_rpm(rpm).unwrap().build().unwrap();
    let scope = Scope { channels: channels.to_vec(), seed, start_s, cycles, ..Scope::default() };
    record(m, &law, &scope, &format!("trace-{rpm}rpm.csv")).unwrap()
}
fn energy(m: &Machine, p: &Profile) -> f64 {
    simulate(m, &p.build().unwrap(), &SimOptions::default()).unwrap().energy_j
}
fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

/// The example traces in sweeps/identify/ are what the reference simulator
/// makes of heavier.toml (ECOCAM_BLESS=1 writes them anew).
#[test]
fn the_example_traces_are_what_the_reference_simulator_makes_of_the_heavier_machine() {
    let chans = [Role::Iq, Role::Id, Role::Vd, Role::Vq];
    for (rpm, seed, start) in [(500.0, 1, 0.037), (350.0, 2, 0.1)] {
        let csv = traced(&truth(), rpm, &chans, seed, start, 2).to_csv();
        let path = dir().join(format!("trace-{rpm}rpm.csv"));
        if std::env::var_os("ECOCAM_BLESS").is_some() {
            std::fs::write(&path, &csv).unwrap();
        }
        let have = std::fs::read_to_string(&path).unwrap();
        assert!(
            have == csv,
            "{} differs from what the reference makes; ECOCAM_BLESS=1 cargo test --release --test identify writes it",
            path.display()
        );
        // And it reads back to the same channels (positions at 1 ms, currents at 0.25 ms, one file).
        let t = Trace::from_csv("x", &have).unwrap();
        let step = |r: Role| {
            let c = t.channel(r).unwrap();
            c.t_s[1] - c.t_s[0]
        };
        assert!((step(Role::Position) - 1e-3).abs() < 1e-9 && (step(Role::Iq) - 0.25e-3).abs() < 1e-9);
    }
}

/// The traced law's energy on the fitted machine within 0.5 % of the true
/// machine's, another law at the same speed (the Table 2 cubic optimum)
/// within 1 %: from one master speed, and from two. The nominal file is 29 % off.
#[test]
fn the_traced_law_and_another_law_cost_on_the_fitted_machine_what_they_cost_on_the_true_one() {
    let (t, nom) = (truth_mech(), nominal());
    let (e345, ecub) = (energy(&t, &profile()), energy(&t, &cubic_optimum()));
    assert!(rel(energy(&nom, &profile()), e345) > 0.2, "the nominal machine is far off, or the case proves nothing");
    let one = vec![traced(&t, 500.0, &[Role::Torque], 1, 0.037, 5)];
    let two = vec![one[0].clone(), traced(&t, 350.0, &[Role::Torque], 2, 0.1, 5)];
    for traces in [one, two] {
        let f = identify(&nom, &traces, &Settings::default()).unwrap();
        let m = f.machine().unwrap();
        let (a, b) = (energy(&m, &profile()), energy(&m, &cubic_optimum()));
        assert!(rel(a, e345) < 0.005, "{} traces: traced law {a} J against {e345} J", traces.len());
        assert!(rel(b, ecub) < 0.01, "{} traces: cubic optimum {b} J against {ecub} J", traces.len());
        let (bv, mc) = f.friction();
        assert!(rel(bv, 0.03) < 0.05 && rel(mc, 0.5) < 0.05, "friction b = {bv}, M_c = {mc} (true 0.03, 0.5)");
        // The fit's own error bars cover the truth: J at mid-range within 3 standard errors (or 0.5 %).
        let th = 50f64.to_radians();
        let ([j, se], _) = f.band(th);
        let jt = t.mechanism.eval(th).j;
        assert!((j - jt).abs() < (3.0 * se).max(0.005 * jt), "J(50°) = {j} ± {se}, true {jt}");
    }
}

/// From two master speeds with voltage channels, R_s and K_t each within 1 %.
#[test]
fn two_master_speeds_with_voltages_give_the_resistance_and_torque_constant_within_one_percent() {
    let t = truth();
    let chans = [Role::Iq, Role::Id, Role::Vd, Role::Vq];
    let traces = vec![traced(&t, 500.0, &chans, 3, 0.0, 4), traced(&t, 350.0, &chans, 4, 0.2, 4)];
    let f = identify(&nominal(), &traces, &Settings::default()).unwrap();
    assert!(f.parts.motor);
    assert!(rel(f.rs, t.motor.rs) < 0.01, "R_s {} against {}", f.rs, t.motor.rs);
    assert!(rel(f.kt(), t.motor.kt) < 0.01, "K_t {} against {}", f.kt(), t.motor.kt);
    let m = f.machine().unwrap();
    assert!(rel(energy(&m, &profile()), energy(&t, &profile())) < 0.005);
    for name in ["resistance", "torque_constant"] {
        assert!(f.parameters.iter().any(|p| p.name == name && p.determined), "{name} determined");
    }
}

/// One master speed of a symmetric law names the blind direction in words;
/// a second speed removes it. Asked for explicitly, the mechanism is refused (exit 3).
#[test]
fn one_speed_of_a_symmetric_law_cannot_tell_inertia_from_gravity_and_says_so() {
    let t = truth_mech();
    let one = vec![traced(&t, 500.0, &[Role::Torque], 1, 0.0, 3)];
    let f = identify(&nominal(), &one, &Settings::default()).unwrap();
    assert_eq!(f.blind.len(), 1);
    assert!(
        f.blind[0].words.contains("trace a second master speed") || f.blind[0].words.contains("Trace a second master speed"),
        "{}",
        f.blind[0].words
    );
    let two = vec![one[0].clone(), traced(&t, 350.0, &[Role::Torque], 2, 0.0, 3)];
    assert!(identify(&nominal(), &two, &Settings::default()).unwrap().blind.is_empty());
    let asked = Settings { fit: Some(Parts { mechanism: true, friction: true, motor: false }), ..Settings::default() };
    let e = identify(&nominal(), &one, &asked).unwrap_err();
    assert!(matches!(e, Error::Undetermined(_)) && e.exit_code() == 3, "{e}");
    assert!(e.to_string().contains("second master speed"), "{e}");
    // Motor constants asked for without voltage channels: not determined either.
    let motor = Settings { fit: Some(Parts { mechanism: false, friction: false, motor: true }), ..Settings::default() };
    let e = identify(&nominal(), &two, &motor).unwrap_err().to_string();
    assert!(e.contains("vq_v") && e.contains("Nothing written"), "{e}");
}

/// A trace in which the axis stands still determines only the holding torque.
#[test]
fn a_trace_where_the_axis_stands_still_determines_only_the_holding_torque() {
    let still = Trace::from_csv("still.csv", "time_ms,position_deg,torque_nm\n0,10,4.5\n1,10,4.6\n2,10,4.4\n3,10,4.5\n").unwrap();
    let e = identify(&nominal(), &[still], &Settings::default()).unwrap_err();
    assert_eq!(e.exit_code(), 3);
    let s = e.to_string();
    assert!(
        s.contains("still.csv: the axis does not move")
            && s.contains("holding torque (4.5000 N m at 10.000°)")
            && s.contains("Nothing written"),
        "{s}"
    );
}

/// The formulation takes no second difference of the positions, and a
/// current channel one sample (0.25 ms) late is found as a time offset, not
/// read as a lighter inertia: J and the energy stay where they were.
#[test]
fn a_late_current_channel_is_found_as_a_delay_not_read_as_inertia() {
    let t = truth_mech();
    let mut traces = vec![traced(&t, 500.0, &[Role::Torque], 5, 0.0, 4), traced(&t, 350.0, &[Role::Torque], 6, 0.0, 4)];
    let base = identify(&nominal(), &traces, &Settings::default()).unwrap();
    for tr in &mut traces {
        for c in &mut tr.channels {
            if c.role == Role::Torque {
                c.t_s.iter_mut().for_each(|s| *s += 0.25e-3);
            }
        }
    }
    let late = identify(&nominal(), &traces, &Settings::default()).unwrap();
    for (a, b) in base.traces.iter().zip(&late.traces) {
        assert!(
            (b.current_delay_s - a.current_delay_s - 0.25e-3).abs() < 0.02e-3,
            "delay {} then {}",
            a.current_delay_s,
            b.current_delay_s
        );
    }
    let th = 50f64.to_radians();
    let (ja, jb, jt) = (base.band(th).0[0], late.band(th).0[0], t.mechanism.eval(th).j);
    assert!(rel(ja, jt) < 0.005 && rel(jb, jt) < 0.005, "J(50°): {ja}, late {jb}, true {jt}");
    let e = energy(&t, &profile());
    assert!(rel(energy(&late.machine().unwrap(), &profile()), e) < 0.005);
}

/// The fitted table is a machine file every command reads: it loads, its
/// identified range is the traced one, and a law beyond it is a violation.
#[test]
fn a_law_beyond_the_identified_range_is_a_violation() {
    let traces = vec![traced(&truth_mech(), 500.0, &[Role::Torque], 1, 0.0, 3), traced(&truth_mech(), 350.0, &[Role::Torque], 2, 0.0, 3)];
    let f = identify(&nominal(), &traces, &Settings::default()).unwrap();
    let m = f.machine().unwrap();
    let [lo, hi] = m.identified_range.unwrap();
    // The measured positions: the law's 0° … 100° and the drive's tracking error (6° at most here).
    assert!(
        lo.to_degrees() < 0.0 && lo.to_degrees() > -6.0 && hi.to_degrees() > 100.0 && hi.to_degrees() < 106.0,
        "range {}° … {}°",
        lo.to_degrees(),
        hi.to_degrees()
    );
    let lim = ecocam::opt::limits::Limits::of_machine(&m);
    let inside = profile().build().unwrap();
    let r = simulate(&m, &inside, &SimOptions::default()).unwrap();
    assert!(lim.verdict(&inside, &r).feasible);
    let beyond = profile().with_stroke(120.0).unwrap().build().unwrap();
    let r = simulate(&m, &beyond, &SimOptions::default()).unwrap();
    let v = lim.verdict(&beyond, &r);
    assert!(
        !v.feasible && v.violations.iter().any(|s| s.contains("beyond the range the machine was identified over")),
        "{:?}",
        v.violations
    );
}

fn ecocam(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ecocam")).args(args).output().unwrap()
}

/// `ecocam identify` on the example's nominal machine and both traces, into `out`.
fn identify_example(out: &Path, extra: &[&str]) -> std::process::Output {
    let d = dir();
    let (m, a, b) = (d.join("nominal.toml"), d.join("trace-500rpm.csv"), d.join("trace-350rpm.csv"));
    let mut args = vec!["identify", "--machine", m.to_str().unwrap(), "--trace", a.to_str().unwrap(), "--trace", b.to_str().unwrap()];
    args.extend_from_slice(&["--out", out.to_str().unwrap()]);
    args.extend_from_slice(extra);
    ecocam(&args)
}

/// The command end to end on the example: exit 0, the fitted machine file
/// and its table written and read by `simulate`, the JSON keys, the plots.
#[test]
fn identify_writes_a_machine_file_that_simulate_reads() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fitted.toml");
    let d = dir();
    let plots = tmp.path().join("plots");
    let profile_file = d.join("profile.toml");
    let o = identify_example(&out, &["--profile", profile_file.to_str().unwrap(), "--plots", plots.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in ["parameters", "residual_rms_nm", "r2", "identified_range_deg", "traces"] {
        assert!(j.get(k).is_some(), "key {k}");
    }
    let p = &j["parameters"][0];
    for k in ["name", "value", "unit", "std_error", "determined"] {
        assert!(p.get(k).is_some(), "parameters[].{k}");
    }
    let t0 = &j["traces"][0];
    for k in ["position_samples", "cycles", "period_s"] {
        assert!(t0.get(k).is_some(), "traces[].{k}");
    }
    let replay = &t0["replay"];
    let (en, ef) = (replay["energy_nominal_j"].as_f64().unwrap(), replay["energy_fitted_j"].as_f64().unwrap());
    let et = energy(&truth(), &profile());
    assert!(rel(ef, et) < 0.005 && rel(en, et) > 0.2, "fitted {ef}, nominal {en}, true {et}");
    assert!((replay["master_rpm"].as_f64().unwrap() - 500.0).abs() < 0.5);
    assert!(tmp.path().join("fitted-mechanism.csv").is_file());
    for f in ["torque_fit.svg", "inertia.svg"] {
        assert!(std::fs::read_to_string(tmp.path().join("plots").join(f)).unwrap().starts_with("<svg"));
    }
    // Every command takes it.
    let o = ecocam(&["simulate", "--machine", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(rel(s["energy_j"].as_f64().unwrap(), et) < 0.005);
    let o = ecocam(&["simulate", "--machine", out.to_str().unwrap(), "--stroke-deg", "120"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("beyond the range the machine was identified over"));
}

/// Bad input names the flag, file and rule (exit 2); nothing is written.
#[test]
fn bad_identify_input_is_refused_in_words() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("f.toml");
    let trace = dir().join("trace-500rpm.csv");
    let run = |extra: &[&str]| {
        let mut a = vec!["identify", "--trace", trace.to_str().unwrap(), "--out", out.to_str().unwrap()];
        a.extend_from_slice(extra);
        let o = ecocam(&a);
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (c, e) = run(&["--fit", "mechanism,gears"]);
    assert_eq!(c, Some(2));
    assert!(e.contains("`gears` is not a part"), "{e}");
    let (c, e) = run(&["--column", "angle=MAIN.fPos"]);
    assert_eq!(c, Some(2));
    assert!(e.contains("`angle` is not a role"), "{e}");
    let (c, e) = run(&["--column", "position=MAIN.fPos"]);
    assert_eq!(c, Some(2));
    assert!(e.contains("is a generic CSV"), "{e}");
    let (c, e) = run(&["--window-ms", "0"]);
    assert_eq!(c, Some(2));
    assert!(e.contains("--window-ms 0"), "{e}");
    let no_torque = tmp.path().join("nt.csv");
    std::fs::write(&no_torque, "time_ms,position_deg\n0,0\n1,1\n2,2\n").unwrap();
    let o = ecocam(&["identify", "--trace", no_torque.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no torque channel: give torque_nm, iq_a or current_arms"));
    assert!(!out.exists(), "nothing written");
}

/// A TwinCAT Scope export of the same recording (tab separated, decimal
/// comma, its own time column per channel) fits to the same machine as the CSV.
#[test]
fn a_twincat_scope_export_fits_like_the_same_trace_as_csv() {
    let tr = Trace::from_csv("x", &std::fs::read_to_string(dir().join("trace-500rpm.csv")).unwrap()).unwrap();
    let pos = tr.channel(Role::Position).unwrap();
    let iq = tr.channel(Role::Iq).unwrap();
    let mut s = String::from(
        "Name\tpress\r\nFile\tC:\\\\scope.svdx\r\n\r\nName\tAxis position\tName\tIq\r\nSymbolName\tMAIN.fPos\tSymbolName\tMAIN.fIq\r\n",
    );
    s += "SampleTime[ms]\t1\tSampleTime[ms]\t0,25\r\nUnit\t° (Degree)\tUnit\tA (Ampere)\r\n\r\n";
    for k in 0..iq.t_s.len() {
        let p = pos.t_s.get(k).map_or("\t".to_string(), |t| format!("{}\t{}", t * 1e3, pos.v[k].to_degrees()).replace('.', ","));
        s += &format!("{p}\t{}\t{}\r\n", (iq.t_s[k] * 1e3).to_string().replace('.', ","), iq.v[k].to_string().replace('.', ","));
    }
    let tmp = tempfile::tempdir().unwrap();
    let f = tmp.path().join("scope.csv");
    std::fs::write(&f, s).unwrap();
    let o = ecocam(&[
        "identify",
        "--machine",
        dir().join("nominal.toml").to_str().unwrap(),
        "--trace",
        f.to_str().unwrap(),
        "--column",
        "iq=MAIN.fIq",
        "--out",
        tmp.path().join("tc.toml").to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // The same channels as the CSV's position and iq: the same fit.
    let csv = Trace { file: "x".into(), channels: vec![pos.clone(), iq.clone()] };
    let f = identify(&nominal(), &[csv], &Settings::default()).unwrap();
    let r2 = j["r2"].as_f64().unwrap();
    assert!((r2 - f.r2).abs() < 1e-6, "{r2} vs {}", f.r2);
    assert_eq!(j["traces"][0]["torque_from"], "iq_a");
}

/// The law `optimize` finds on the fitted machine, run on the true machine,
/// costs within 1 % of the law it finds on the true machine (measured: 0.0001 %).
#[test]
fn the_law_optimised_on_the_fitted_machine_is_as_good_on_the_true_machine() {
    let tmp = tempfile::tempdir().unwrap();
    let d = dir();
    let fitted = tmp.path().join("fitted.toml");
    let o = identify_example(&fitted, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let optimum = |machine: &Path, out: &str| -> PathBuf {
        let dir = tmp.path().join(out);
        let o = ecocam(&[
            "optimize",
            "--machine",
            machine.to_str().unwrap(),
            "--spline",
            "cubic",
            "--backend",
            "cpu",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dir.join("optimal-cubic.toml")
    };
    let on_fit = Profile::from_file(&optimum(&fitted, "fit")).unwrap();
    // optimize keeps the law inside the range the machine was identified over.
    let lim = ecocam::opt::limits::Limits::of_machine(&Machine::from_file(&fitted).unwrap());
    assert!(lim.range_rad.is_some() && lim.out_of_range(&on_fit.build().unwrap()).is_none());
    let on_true = Profile::from_file(&optimum(&d.join("heavier.toml"), "true")).unwrap();
    let (a, b) = (energy(&truth(), &on_fit), energy(&truth(), &on_true));
    assert!(a <= b * 1.01, "the fitted machine's optimum costs {a} J on the true machine, its own optimum {b} J");
    assert!(b < energy(&truth(), &profile()) * 0.8, "the optimum saves on the true machine");
}

/// Behind a gearbox the rotor, gear inertia and gear losses stay the
/// datasheet's and the rest is the mechanism's: positions from the motor
/// encoder or (`load_side`) the mechanism, torque or RMS current, the same fit.
#[test]
fn behind_a_gearbox_the_mechanism_is_fitted_from_motor_or_load_positions_and_any_torque_channel() {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/gear/machine.toml"))
        .unwrap()
        .replace("ratio = 1.0 ", "ratio = 3.0 ");
    assert!(text.contains("ratio = 3.0"));
    let src = |t: &str| Machine::from_toml(ecocam::config::Source { file: "geared.toml", text: t }, None).unwrap();
    let nom = src(&text);
    let heavy = src(&text.replace("slider_mass_kg = 2.0", "slider_mass_kg = 3.1").replace("coulomb_nm = 0.3 ", "coulomb_nm = 0.5 "));
    let e = energy(&heavy, &profile());
    assert!(rel(energy(&nom, &profile()), e) > 0.1);
    for (chan, load_side) in [(Role::Torque, false), (Role::CurrentRms, false), (Role::Torque, true)] {
        let mut traces = vec![traced(&heavy, 500.0, &[chan], 1, 0.0, 5), traced(&heavy, 350.0, &[chan], 2, 0.0, 5)];
        if load_side {
            for t in &mut traces {
                for c in t.channels.iter_mut().filter(|c| c.role == Role::Position) {
                    c.v.iter_mut().for_each(|v| *v /= 3.0);
                }
            }
        }
        let f = identify(&nom, &traces, &Settings { load_side, ..Settings::default() }).unwrap();
        assert!(f.notes.iter().any(|n| n.contains("kept from the datasheet")), "{:?}", f.notes);
        let m = f.machine().unwrap();
        assert_eq!((m.gear.ratio, m.motor.rotor_inertia), (3.0, nom.motor.rotor_inertia));
        let got = energy(&m, &profile());
        let th5 = 50f64.to_radians();
        assert!(
            rel(got, e) < 0.005,
            "{chan:?}, load side {load_side}: {got} J against {e} J; friction {:?}; J(50°) {} vs {}; W'(50°) {} vs {}; delays {:?}",
            f.friction(),
            f.band(th5).0[0],
            heavy.mechanism.eval(th5).j,
            f.band(th5).1[0],
            heavy.mechanism.eval(th5).dw,
            f.traces.iter().map(|t| t.current_delay_s).collect::<Vec<_>>()
        );
        let (hi, th) = (f.range_rad[1].to_degrees(), 50f64.to_radians());
        assert!(hi > 100.0 && hi < 106.0, "the range is the mechanism's: {hi}°");
        assert!(rel(f.band(th).0[0], heavy.mechanism.eval(th).j) < 0.01);
    }
}
