//! Bad input: every rule breaks with a clear message (file, line, field, value,
//! rule) and exit code 2, never a panic.

use std::path::{Path, PathBuf};
use std::process::Command;

fn ref_file(name: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference").join(name)).unwrap()
}

/// Run `ecocam simulate` with a machine or profile file of the given text.
fn simulate_with(kind: &str, text: &str, extra: &[&str]) -> (i32, String) {
    let dir = tempfile::tempdir().unwrap();
    let path: PathBuf = dir.path().join(format!("{kind}.toml"));
    std::fs::write(&path, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ecocam"))
        .args(["simulate", &format!("--{kind}"), path.to_str().unwrap()])
        .args(extra)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!err.contains("panicked"), "panic: {err}");
    (out.status.code().unwrap_or(-1), err)
}

/// The reference machine with one line replaced.
fn machine_with(from: &str, to: &str) -> String {
    let t = ref_file("machine.toml");
    assert!(t.contains(from), "fixture lacks `{from}`");
    t.replacen(from, to, 1)
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).unwrap() + 1
}

fn expect(kind: &str, text: &str, parts: &[&str]) {
    let (code, err) = simulate_with(kind, text, &[]);
    assert_eq!(code, 2, "exit code for: {err}");
    for p in parts {
        assert!(err.contains(p), "message lacks `{p}`:\n{err}");
    }
}

#[test]
fn malformed_toml_names_file_line_and_column() {
    let t = machine_with("pole_pairs = 5", "pole_pairs = = 5");
    let line = line_of(&t, "pole_pairs");
    expect("machine", &t, &[&format!("machine.toml:{line}:14:"), "invalid string"]);
}

#[test]
fn unknown_field_is_rejected() {
    let t = machine_with("pole_pairs = 5", "pole_pairs = 5\npole_pair = 5");
    let line = line_of(&t, "pole_pair =");
    expect("machine", &t, &[&format!("machine.toml:{line}:1:"), "unknown field `pole_pair`", "expected one of"]);
}

#[test]
fn missing_field_is_named() {
    expect("machine", &machine_with("resistance_ohm = 0.68", ""), &["motor", "resistance_ohm"]);
    expect("machine", &machine_with("ld_mh = 10.35", ""), &["motor", "`ld_h`", "`ld_mh`"]);
}

#[test]
fn quantity_given_twice_is_rejected() {
    expect("machine", &machine_with("ld_mh = 10.35", "ld_mh = 10.35\nld_h = 0.01035"), &["given twice", "ld_mh", "ld_h"]);
}

#[test]
fn non_positive_physical_values_are_rejected() {
    for (from, to, field) in [
        ("slider_mass_kg = 2.0", "slider_mass_kg = -2.0", "mechanism.slider_mass_kg"),
        ("rod_mass_kg = 1.4", "rod_mass_kg = 0", "mechanism.rod_mass_kg"),
        ("crank_inertia_kgm2 = 0.0265", "crank_inertia_kgm2 = 0.0", "mechanism.crank_inertia_kgm2"),
        ("rod_inertia_kgm2 = 0.010", "rod_inertia_kgm2 = -0.01", "mechanism.rod_inertia_kgm2"),
        ("resistance_ohm = 0.68", "resistance_ohm = 0", "motor.resistance_ohm"),
        ("ld_mh = 10.35", "ld_mh = -10.35", "motor.ld_mh"),
        ("lq_mh = 10.35", "lq_mh = 0.0", "motor.lq_mh"),
        ("capacitance_uf = 470.0", "capacitance_uf = -1", "bus.capacitance_uf"),
    ] {
        let (code, err) = simulate_with("machine", &machine_with(from, to), &[]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains(field) && err.contains("must be > 0"), "{err}");
        assert!(err.contains("machine.toml:"), "no position in: {err}");
    }
}

#[test]
fn locking_slider_crank_is_rejected() {
    expect("machine", &machine_with("rod_length_mm = 300.0", "rod_length_mm = 100.0"), &["locks", "l > r + |e|"]);
    expect("machine", &machine_with("offset_mm = 0.0", "offset_mm = -250.0"), &["locks"]);
}

#[test]
fn sample_periods_must_be_integer_multiples() {
    expect("machine", &machine_with("tp_us = 250.0", "tp_us = 240.0"), &["tp", "not an integer multiple", "ti"]);
    expect("machine", &machine_with("tv_us = 125.0", "tv_us = 30.0"), &["tv", "not an integer multiple"]);
}

#[test]
fn non_finite_numbers_are_rejected() {
    expect("machine", &machine_with("kt_nm_per_a = 3.23", "kt_nm_per_a = nan"), &["motor.kt_nm_per_a", "finite"]);
    expect("machine", &machine_with("vdc_v = 565.0", "vdc_v = inf"), &["bus.vdc_v", "finite"]);
    expect("profile", &ref_file("profile.toml").replacen("to_deg = 100.0", "to_deg = -inf", 1), &["to_deg", "finite"]);
}

#[test]
fn bad_mechanism_type_and_table() {
    expect("machine", &machine_with("type = \"slider-crank\"", "type = \"cam\""), &["mechanism.type", "unknown mechanism type `cam`"]);
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("m.csv");
    std::fs::write(&csv, "theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n0,0.05,0,0\n90,0.05,0,0\n").unwrap();
    let mut t = ref_file("machine.toml");
    let a = t.find("[mechanism]").unwrap();
    let b = t.find("[friction]").unwrap();
    t.replace_range(a..b, &format!("[mechanism]\ntype = \"table\"\nfile = \"{}\"\n\n", csv.display()));
    expect("machine", &t, &["m.csv", "at least 8 rows"]);
    let rows: String = (0..8).map(|i| format!("{},{},0,{}\n", i * 45, if i == 3 { -1.0 } else { 0.05 }, 0)).collect();
    std::fs::write(&csv, format!("theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n{rows}")).unwrap();
    expect("machine", &t, &["m.csv:5:", "j_kgm2 = -1 must be > 0"]);
    let rows: String = (0..8).map(|i| format!("{},0.05,0,1.0\n", i * 45)).collect();
    std::fs::write(&csv, format!("theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n{rows}")).unwrap();
    expect("machine", &t, &["m.csv", "integrates to", "potential"]);
    let rows: String = (0..8).map(|i| format!("{},0.05,0,0\n", i * 40)).collect();
    std::fs::write(&csv, format!("theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n{rows}")).unwrap();
    expect("machine", &t, &["m.csv:3:", "uniform grid"]);
    std::fs::remove_file(&csv).unwrap();
    let (code, err) = simulate_with("machine", &t, &[]);
    assert_eq!(code, 1, "a missing file is an i/o error: {err}");
    assert!(err.contains("m.csv"));
}

#[test]
fn bad_profile_files_are_refused_naming_the_field_and_rule() {
    let p = ref_file("profile.toml");
    expect("profile", "master_rpm = 500.0\n", &["at least one [[segment]]"]);
    expect("profile", &p.replacen("master_deg = 30.0", "master_deg = 0.0", 1), &["segment[2].master_deg", "must be > 0"]);
    expect("profile", &p.replacen("to_deg = 100.0", "to_deg = 0.0", 1), &["shorter than"]);
    expect("profile", &p.replacen("to_deg = 0.0", "to_deg = 10.0", 1), &["periodic"]);
    expect("profile", &p.replacen("law = \"345\"", "law = \"trapezoid\"", 1), &["profile.toml:", "unknown law `trapezoid`"]);
    expect("profile", &p.replacen("type = \"dwell\"", "type = \"pause\"", 1), &["segment[2].type", "unknown segment type"]);
    expect("profile", &p.replacen("master_rpm = 500.0", "master_rpm = -500.0", 1), &["master_rpm", "must be > 0"]);
    expect("profile", &p.replacen("master_rpm = 500.0", "", 1), &["master_rpm"]);
}

#[test]
fn bad_command_line_values() {
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_ecocam")).arg("simulate").args(args).output().unwrap();
        (o.status.code().unwrap(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let (c, e) = run(&["--rpm", "0"]);
    assert!(c == 2 && e.contains("--rpm"), "{e}");
    let (c, e) = run(&["--stroke-deg", "nan"]);
    assert!(c == 2 && e.contains("--stroke-deg"), "{e}");
    let (c, e) = run(&["--law", "bogus"]);
    assert!(c == 2 && e.contains("unknown law"), "{e}");
    let (c, e) = run(&["--machine", "/nonexistent/machine.toml"]);
    assert!(c == 1 && e.contains("/nonexistent/machine.toml"), "{e}");
}

#[test]
fn diverging_run_exits_3_and_says_when() {
    let (code, err) =
        // A winding of 500 Ω (R T_i / L = 3, one RK4 step a tick): the
        // integration, not the drive, leaves the physical range.
        simulate_with("machine", &machine_with("resistance_ohm = 0.68", "resistance_ohm = 500.0").replacen("n_sub = 4", "n_sub = 1", 1), &[]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("diverged") && err.contains("at t = "), "{err}");
}

#[test]
fn bad_gear_and_drive_train_keys() {
    let with = |extra: &str| format!("{}\n[gear]\n{extra}\n", ref_file("machine.toml"));
    expect("machine", &with("ratio = 0.0"), &["gear.ratio", "value 0", "must lie in"]);
    expect("machine", &with("inertia_kgm2 = 1e-3"), &["gear", "missing field", "ratio"]);
    expect("machine", &with("ratio = 3.0\ninertia_kgm2 = -1e-3"), &["gear.inertia_kgm2", "must be >= 0"]);
    expect("machine", &with("ratio = 3.0\nefficiency = 0.9"), &["unknown field `efficiency`"]);
    expect("machine", &with("ratio = 3.0\ncoulomb_smoothing_rad_s = 0.5\ncoulomb_smoothing_rpm = 5.0"), &["gear", "given twice"]);
    expect(
        "machine",
        &machine_with("torque_max_nm = 118.8", "torque_max_nm = 118.8\nrated_torque_nm = 150.0"),
        &["motor", "rated_torque_nm = 150", "cannot exceed the peak"],
    );
    expect(
        "machine",
        &machine_with("torque_max_nm = 118.8", "torque_max_nm = 118.8\nrotor_inertia_kgm2 = -0.1"),
        &["motor.rotor_inertia_kgm2", "must be >= 0"],
    );
}

/// Clear words (trust round three, class 9): each names what is wrong and how to fix it.
#[test]
fn vague_refusals_name_the_value_and_the_fix() {
    let bin = env!("CARGO_BIN_EXE_ecocam");
    let run = |args: &[&str], env: &[(&str, &str)]| {
        let mut c = Command::new(bin);
        c.args(args).env("ECOCAM_ADAPTER", "none-wanted-here");
        for (k, v) in env {
            c.env(k, v);
        }
        let o = c.output().unwrap();
        (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    // A negative number is the value of its flag, judged by the flag's rule.
    let (c, e) = run(&["simulate", "--rpm", "-500"], &[]);
    assert!(c == 2 && e.contains("--rpm -500: the master speed must be a finite number > 0"), "{e}");
    // A count too large for the machine is said so, not "digits only".
    let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/tiny.toml");
    let (c, e) = run(&["sweep", tiny.to_str().unwrap()], &[("ECOCAM_MAX_POINTS", "123456789012345678901")]);
    assert!(c == 2 && e.contains("above the largest count this machine holds"), "{e}");
    let d = tempfile::tempdir().unwrap();
    // master_rpm and [bus] without [[axis]]: no axes.
    let m = d.path().join("m.toml");
    std::fs::write(&m, "master_rpm = 500.0\n[bus]\ncapacitance_uf = 60.0\nvdc_v = 565.0\nvbrake_v = 700.0\n").unwrap();
    let (c, e) = run(&["simulate", "--machine", m.to_str().unwrap()], &[]);
    assert!(c == 2 && e.contains("no axes") && e.contains("[[axis]]"), "{e}");
    // A NUL byte: not a text file, with where.
    let n = d.path().join("n.toml");
    std::fs::write(&n, b"name = \"x\"\x00\n").unwrap();
    let (c, e) = run(&["simulate", "--machine", n.to_str().unwrap()], &[]);
    assert!(c == 2 && e.contains("a NUL byte at byte offset 10 (line 1)"), "{e}");
    // A range's count that is not a count names the key and its value.
    let sw = d.path().join("s.toml");
    for bad in ["2.5", "-3"] {
        std::fs::write(&sw, format!("name = \"s\"\naction = \"simulate\"\n[axes]\nrpm = {{ from = 300.0, to = 600.0, steps = {bad} }}\n"))
            .unwrap();
        let (c, e) = run(&["sweep", sw.to_str().unwrap(), "--out", d.path().join("o").to_str().unwrap()], &[]);
        assert!(c == 2 && e.contains(&format!("axes.rpm.steps: steps = {bad}: the number of points")), "{e}");
    }
    // A [drive] with feed-forward alone: every loop's missing gains at once.
    let text = ref_file("machine.toml");
    let only_ff: String = text.lines().filter(|l| !(l.starts_with("kp_") || l.starts_with("ki_"))).map(|l| format!("{l}\n")).collect();
    let m = d.path().join("ff.toml");
    std::fs::write(&m, only_ff).unwrap();
    let (c, e) = run(&["simulate", "--machine", m.to_str().unwrap()], &[]);
    assert!(c == 2 && e.contains("missing for position") && e.contains("velocity:") && e.contains("current:"), "{e}");
    // `axis.<name>.…` keys on a one-axis machine: said as such.
    std::fs::write(&sw, "name = \"s\"\naction = \"simulate\"\n[axes]\n\"axis.press.phase_deg\" = [0.0, 10.0]\n").unwrap();
    let (c, e) = run(&["sweep", sw.to_str().unwrap(), "--out", d.path().join("o2").to_str().unwrap()], &[]);
    assert!(c == 2 && e.contains("belong to a machine of several axes"), "{e}");
    // Gains given directly obey the bandwidths' Nyquist rule (model §3a):
    // K_P^p = 20 000 /s at T_p = 250 µs is ω T = 5 > π; 5 000 /s (1.25) is warned of.
    for (kp, code, says) in [("20000.0", 2, "beyond the loop's Nyquist limit π"), ("5000.0", 0, "loses its phase margin fast")] {
        let m = d.path().join("g.toml");
        let t: String =
            text.lines().map(|l| if l.starts_with("kp_pos_per_s") { format!("kp_pos_per_s = {kp}\n") } else { format!("{l}\n") }).collect();
        std::fs::write(&m, t).unwrap();
        let (c, e) = run(&["simulate", "--machine", m.to_str().unwrap()], &[]);
        assert!(c == code && e.contains(says) && e.contains("kp_pos_per_s"), "{kp}: {e}");
    }
}
