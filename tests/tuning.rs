//! Drives tuned to each design (model §3a): gains from loop bandwidths, the
//! same drive as its gains where the bandwidths are those gains', re-tuning
//! with the plant, the warning near the sampling rate, and the refusals.

use ecocam::config::Source;
use ecocam::law::Profile;
use ecocam::machine::Machine;
use ecocam::sim::{simulate, SimOptions};
use std::path::Path;

fn reference_text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/machine.toml")).unwrap()
}

/// The reference machine file with the `[drive]` lines of `keys` replaced by `with`.
fn with_drive(keys: &[&str], with: &str) -> String {
    let mut out = String::new();
    for line in reference_text().lines() {
        if keys.iter().any(|k| line.trim_start().starts_with(&format!("{k} "))) {
            continue;
        }
        out += line;
        out += "\n";
        if line.trim() == "[drive]" {
            out += with;
        }
    }
    out
}

fn parse(text: &str) -> ecocam::error::Result<Machine> {
    Machine::from_toml(Source { file: "m.toml", text }, None)
}

const GAINS: [&str; 5] = ["kp_pos_per_s", "kp_vel_as_per_rad", "ki_vel_a_per_rad", "kp_cur_v_per_a", "ki_cur_v_per_as"];

#[test]
fn gains_follow_the_bandwidth_formulas_of_model_3a() {
    let m = parse(&with_drive(&GAINS, "current_bandwidth_rad_s = 4000.0\nvelocity_bandwidth_rad_s = 800.0\nvelocity_integral_ratio = 5.0\nposition_bandwidth_rad_s = 40.0\n")).unwrap();
    let d = &m.drive;
    assert_eq!(d.kp_cur, m.motor.lq * 4000.0);
    assert_eq!(d.ki_cur, m.motor.rs * 4000.0);
    let jbar = m.mean_inertia();
    assert!((d.kp_vel - jbar * 800.0 / m.motor.torque_per_iq()).abs() < 1e-12 * d.kp_vel);
    assert!((d.ki_vel - d.kp_vel * 800.0 / 5.0).abs() < 1e-12 * d.ki_vel);
    assert_eq!(d.kp_pos, 40.0);
    assert_eq!(d.kff_pos, 1.2, "the feed-forward stays as given");
    // J̄ of the direct drive is the mechanism's mean inertia over a turn (4 096 points):
    // the reference slider-crank swings between its dead-centre and mid-stroke inertias.
    let j: Vec<f64> = (0..360).map(|k| m.shaft((k as f64).to_radians()).j).collect();
    let (lo, hi) = (j.iter().cloned().fold(f64::MAX, f64::min), j.iter().cloned().fold(0.0, f64::max));
    assert!(jbar > lo && jbar < hi, "{lo} < {jbar} < {hi}");
    let notes = m.tuning_notes();
    assert!(notes[0].contains("K_P^dq") && notes[0].contains("K_P^v") && notes[0].contains("K_P^p"), "{notes:?}");
    assert_eq!(notes.len(), 1, "no bandwidth near its sampling rate: {notes:?}");
}

#[test]
fn bandwidths_of_the_reference_gains_simulate_the_reference_energy() {
    // ω_v = K_P^v k_T / J̄ and a = K_P^v ω_v / K_I^v give back K_P^v = 25, K_I^v = 1900.
    let r = Machine::reference();
    let (kt, jbar) = (r.motor.torque_per_iq(), r.mean_inertia());
    let w_v = r.drive.kp_vel * kt / jbar;
    let a = r.drive.kp_vel * w_v / r.drive.ki_vel;
    let m = parse(&with_drive(
        &["kp_pos_per_s", "kp_vel_as_per_rad", "ki_vel_a_per_rad"],
        &format!("velocity_bandwidth_rad_s = {w_v:?}\nvelocity_integral_ratio = {a:?}\nposition_bandwidth_rad_s = 45.0\n"),
    ))
    .unwrap();
    assert!((m.drive.kp_vel - 25.0).abs() < 1e-12 && (m.drive.ki_vel - 1900.0).abs() < 1e-9, "{} {}", m.drive.kp_vel, m.drive.ki_vel);
    let law = Profile::reference().build().unwrap();
    let (e0, e1) =
        (simulate(&r, &law, &SimOptions::default()).unwrap().energy_j, simulate(&m, &law, &SimOptions::default()).unwrap().energy_j);
    assert!((e1 - e0).abs() < 1e-9 * e0, "{e0} J with the gains, {e1} J with their bandwidths");
}

#[test]
fn a_geared_design_is_retuned_to_the_inertia_its_motor_sees() {
    let bw = "velocity_bandwidth_rad_s = 700.0\n";
    let direct = parse(&with_drive(&["kp_vel_as_per_rad", "ki_vel_a_per_rad"], bw)).unwrap();
    let geared =
        parse(&format!("{}\n[gear]\nratio = 3.0\ninertia_kgm2 = 1e-4\n", with_drive(&["kp_vel_as_per_rad", "ki_vel_a_per_rad"], bw)))
            .unwrap();
    // J̄ = J_rotor-side terms + J_L / i²: the same ω_v needs K_P^v in proportion to J̄.
    let (jd, jg) = (direct.mean_inertia(), geared.mean_inertia());
    assert!(jg < jd, "the gearbox reflects less inertia: {jg} vs {jd}");
    assert!((geared.drive.kp_vel / direct.drive.kp_vel - jg / jd).abs() < 1e-12);
    // The velocity loop's crossover K_P^v k_T / J̄ is the bandwidth on both.
    for m in [&direct, &geared] {
        assert!((m.drive.kp_vel * m.motor.torque_per_iq() / m.mean_inertia() - 700.0).abs() < 1e-9);
    }
}

#[test]
fn a_bandwidth_near_its_sampling_rate_is_warned_of_and_beyond_nyquist_refused() {
    // T_v = 125 µs: ω_v T_v = 0.6 is warned of, 4.0 > π refused.
    let m = parse(&with_drive(&["kp_vel_as_per_rad", "ki_vel_a_per_rad"], "velocity_bandwidth_rad_s = 4800.0\n")).unwrap();
    let notes = m.tuning_notes();
    assert!(notes.iter().any(|n| n.contains("velocity bandwidth 4800") && n.contains("0.60")), "{notes:?}");
    let e = parse(&with_drive(&["kp_vel_as_per_rad", "ki_vel_a_per_rad"], "velocity_bandwidth_rad_s = 32000.0\n")).unwrap_err().to_string();
    assert!(e.contains("m.toml") && e.contains("velocity_bandwidth_rad_s = 32000") && e.contains("Nyquist"), "{e}");
    // The reference gains' own loops warn of nothing: a drive by gains has no notes.
    assert!(Machine::reference().tuning_notes().is_empty());
}

#[test]
fn a_loop_given_twice_or_a_ratio_without_its_bandwidth_is_refused() {
    let e = parse(&with_drive(&[], "current_bandwidth_rad_s = 4000.0\n")).unwrap_err().to_string();
    assert!(e.contains("current loop is given twice") && e.contains("current_bandwidth_rad_s") && e.contains("kp_cur_v_per_a"), "{e}");
    let e = parse(&with_drive(&[], "velocity_integral_ratio = 4.0\n")).unwrap_err().to_string();
    assert!(e.contains("velocity_integral_ratio") && e.contains("velocity_bandwidth_rad_s"), "{e}");
    for bad in ["-5.0", "0.0", "nan"] {
        let e = parse(&with_drive(&["kp_pos_per_s"], &format!("position_bandwidth_rad_s = {bad}\n"))).unwrap_err().to_string();
        assert!(e.contains("position_bandwidth_rad_s"), "{bad}: {e}");
    }
    // A string where a number belongs: the line and column of the value.
    let e = parse(&with_drive(&["kp_pos_per_s"], "position_bandwidth_rad_s = \"fast\"\n")).unwrap_err().to_string();
    assert!(e.contains("m.toml:34:") && e.contains("expected f64"), "{e}");
    // Through the binary: the computed gains are printed on standard error.
    let d = tempfile::tempdir().unwrap();
    let f = d.path().join("m.toml");
    std::fs::write(&f, with_drive(&["kp_pos_per_s"], "position_bandwidth_rad_s = 45.0\n")).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_ecocam"))
        .args(["simulate", "--backend", "reference", "--machine", f.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains("K_P^p = 45.000"), "{err}");
}
