//! Complete verdicts (trust round three, classes 3 and 4): a machine of
//! several axes gets each axis's verdict and the machine's, with every limit
//! flag honoured per axis; an optimum that breaks a limit lists every limit
//! it breaks, exits 3 and is written under a name that says so.

mod common;
use common::ecocam;
use std::path::Path;

fn line() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/line/line.toml").to_str().unwrap().to_string()
}

fn json(args: &[&str]) -> (i32, serde_json::Value) {
    let o = ecocam().args(args).output().unwrap();
    let v = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{args:?}: {e}: {}", String::from_utf8_lossy(&o.stderr)));
    (o.status.code().unwrap_or(-1), v)
}

/// At 5 000 rpm the line's axes cannot follow their laws (the indexer lags
/// 11 rad): each axis says so, and so does the machine; at the files' speed
/// they hold, and a torque limit flag below an axis's peak breaks that axis.
#[test]
fn every_axis_of_a_machine_gets_its_verdict_and_the_machine_one() {
    let (code, v) = json(&["simulate", "--machine", &line(), "--rpm", "5000", "--json"]);
    assert_eq!(code, 0, "simulate reports, it does not fail");
    assert_eq!(v["feasible"], false);
    let axes = v["axes"].as_array().unwrap();
    let indexer = axes.iter().find(|a| a["name"] == "indexer").unwrap();
    assert_eq!(indexer["feasible"], false);
    let why = indexer["violations"][0].as_str().unwrap();
    assert!(why.starts_with("tracking error 11.0") && why.contains("does not follow"), "{why}");
    assert!(v["violations"].as_array().unwrap().iter().any(|s| s.as_str().unwrap().starts_with("axis `indexer`: tracking error")), "{v}");
    let (_, ok) = json(&["simulate", "--machine", &line(), "--json"]);
    assert_eq!(ok["feasible"], true, "{}", ok["violations"]);
    assert!(ok["axes"].as_array().unwrap().iter().all(|a| a["feasible"] == true && a["violations"].as_array().unwrap().is_empty()));
    // The press peaks at 53.19 N m: a 50 N m limit breaks it, and every other axis whose peak is above.
    let (_, t) = json(&["simulate", "--machine", &line(), "--json", "--torque-limit-nm", "50"]);
    assert_eq!(t["feasible"], false);
    for a in t["axes"].as_array().unwrap() {
        let over = a["peak_torque_nm"].as_f64().unwrap() > 50.0 * (1.0 + 1e-6);
        assert_eq!(a["feasible"], !over, "{}: peak {} against 50 N m", a["name"], a["peak_torque_nm"]);
    }
    let (_, tr) = json(&["simulate", "--machine", &line(), "--json", "--tracking-limit-rad", "0.01"]);
    assert!(tr["violations"].as_array().unwrap().iter().any(|s| s.as_str().unwrap().contains("tracking error of interval")), "{tr}");
}

/// An optimum that breaks limits lists every one it breaks (here the
/// tracking limit asked for and the motor's torque limit), exits 3, and
/// writes its law as `infeasible-cubic.toml`, never as `optimal-…`.
#[test]
fn an_infeasible_optimum_lists_every_broken_limit_and_exits_3() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    let o = ecocam()
        .args(["optimize", "--tracking-limit-rad", "1e-6", "--spline", "cubic", "--budget", "64", "--json", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = &v["results"][0];
    assert_eq!(r["feasible"], false);
    let all: Vec<&str> = r["violations"].as_array().unwrap().iter().map(|s| s.as_str().unwrap()).collect();
    assert!(all.iter().any(|s| s.starts_with("tracking error of interval")), "{all:?}");
    assert!(all.iter().any(|s| s.starts_with("peak torque of interval")), "the torque limit is listed too: {all:?}");
    assert_eq!(r["violated"].as_str(), Some(all[0]), "`violated` is the worst");
    assert!(out.join("infeasible-cubic.toml").exists() && out.join("cam-infeasible-cubic.csv").exists());
    assert!(!out.join("optimal-cubic.toml").exists());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("NOT FEASIBLE") && err.contains("peak torque"), "{err}");
}

/// The line's file with `from` replaced by `to`, beside the axes' files.
fn line_with(dir: &Path, from: &str, to: &str) -> String {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/line");
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
    }
    let text = std::fs::read_to_string(src.join("line.toml")).unwrap();
    assert!(text.contains(from), "{from}");
    let f = dir.join("changed.toml");
    std::fs::write(&f, text.replacen(from, to, 1)).unwrap();
    f.to_str().unwrap().to_string()
}

/// A common bus whose voltage is not its drives' is refused naming the axis
/// and the key (the drives limit their voltage by their own files' bus).
#[test]
fn a_common_bus_must_have_its_drives_voltages() {
    let d = tempfile::tempdir().unwrap();
    let f = line_with(d.path(), "vdc_v = 565.0", "vdc_v = 50.0");
    let o = ecocam().args(["simulate", "--machine", &f]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("axis[1] `press`") && err.contains("bus.vdc_v = 565 V, the common bus's 50 V"), "{err}");
}

/// Phases are compared modulo the cycle: 745° of a 750° cycle is -5°,
/// inside a free range of [-10°, 10°]; 30° is not.
#[test]
fn a_phase_lies_in_its_free_range_modulo_the_cycle() {
    let d = tempfile::tempdir().unwrap();
    let ok = line_with(d.path(), "phase_deg = 0.0\nphase_free_deg = [0.0, 750.0]", "phase_deg = 745.0\nphase_free_deg = [-10.0, 10.0]");
    let o = ecocam().args(["simulate", "--machine", &ok]).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let bad = line_with(d.path(), "phase_deg = 0.0\nphase_free_deg = [0.0, 750.0]", "phase_deg = 30.0\nphase_free_deg = [-10.0, 10.0]");
    let o = ecocam().args(["simulate", "--machine", &bad]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("lies outside phase_free_deg"));
}

/// A machine no candidate of which holds every limit (a 60 N m torque limit
/// on every axis of the line: the indexer's 3-4-5 law needs 106 N m) is
/// reported NOT FEASIBLE with exit 3, never with its baseline as the
/// optimum, and its files say so; the machine file written names the axes'
/// files relative to itself.
#[test]
fn a_machine_without_a_feasible_candidate_exits_3_and_its_files_say_so() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    let o = ecocam()
        .args(["optimize", "--machine", &line(), "--torque-limit-nm", "60", "--spline", "cubic", "--budget", "640", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let (text, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("NOT FEASIBLE: no candidate of the machine holds every limit"), "{err}");
    assert!(text.contains("NOT FEASIBLE: no candidate holds every limit; the least violating"), "{text}");
    assert!(!text.lines().any(|l| l.starts_with("optimum (")), "{text}");
    let m = std::fs::read_to_string(out.join("machine-infeasible.toml")).unwrap();
    assert!(!out.join("machine-optimal.toml").exists() && out.join("pusher-infeasible.toml").exists());
    for l in m.lines().filter(|l| l.starts_with("machine = ")) {
        assert!(!l.starts_with("machine = \"/"), "relative, not absolute: {l}");
    }
    // Read back from the folder it names its files relative to.
    let again = ecocam().args(["simulate", "--machine"]).arg(out.join("machine-infeasible.toml")).output().unwrap();
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
}
