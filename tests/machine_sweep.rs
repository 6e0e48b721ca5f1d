//! Sweeps over a machine of several axes on one bus: design axes by dotted
//! path into the machine file and its axes' files, the rows and fronts, and
//! resume, shards and fingerprints as for one axis.

mod common;
use common::{ecocam, rows};
use std::path::{Path, PathBuf};

/// The shipped line (`sweeps/line/`) copied into `dir`, with a sweep file of
/// `body` naming it.
fn line(dir: &Path, body: &str) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/line");
    std::fs::create_dir_all(dir.join("line")).unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join("line").join(e.file_name())).unwrap();
    }
    let f = dir.join("s.toml");
    std::fs::write(&f, format!("name = \"s\"\nmachine = \"line/line.toml\"\n{body}")).unwrap();
    f
}

fn sweep(f: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    ecocam().arg("sweep").arg(f).arg("--out").arg(out).args(["--quiet", "--backend", "cpu"]).args(extra).output().unwrap()
}

/// The rows of a sweep of `f` into `out` that must succeed.
fn swept(f: &Path, out: &Path) -> Vec<serde_json::Value> {
    let o = sweep(f, out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    rows(out)
}

/// A simulate sweep over the common capacitor and a phase: one row per
/// design with the machine's bus figures; a larger capacitor burns less in
/// the brake; both fronts are written; shards merged equal the whole run.
#[test]
fn a_machine_sweep_varies_the_bus_and_the_phases() {
    let d = tempfile::tempdir().unwrap();
    let f = line(
        d.path(),
        "action = \"simulate\"\n[axes]\n\"bus.capacitance_uf\" = [60.0, 2000.0]\n\"axis.pusher.phase_deg\" = [0.0, 375.0]\n",
    );
    let out = d.path().join("o");
    let r = swept(&f, &out);
    assert_eq!(r.len(), 4);
    for x in &r {
        for k in ["baseline_energy_j", "peak_grid_power_w", "brake_j", "separate_bus_energy_j"] {
            assert!(x[k].as_f64().is_some(), "{k}: {x}");
        }
    }
    let brake = |c: f64, p: f64| {
        r.iter().find(|x| x["design"]["bus.capacitance_uf"] == c && x["design"]["axis.pusher.phase_deg"] == p).unwrap()["brake_j"]
            .as_f64()
            .unwrap()
    };
    assert!(brake(2000.0, 0.0) < brake(60.0, 0.0), "{} vs {}", brake(2000.0, 0.0), brake(60.0, 0.0));
    // The separate buses do not depend on the common capacitor.
    assert_eq!(r[0]["separate_bus_energy_j"], r[2]["separate_bus_energy_j"]);
    for file in ["designs.csv", "pareto.csv", "pareto.svg", "pareto_power.csv", "pareto_power.svg"] {
        assert!(out.join(file).exists(), "{file}");
    }
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains("peak_grid_power_w") && csv.lines().next().unwrap().contains("bus.capacitance_uf"));
    // Two shards into two folders, merged: the whole run's rows.
    let (s1, s2) = (d.path().join("s1"), d.path().join("s2"));
    assert!(sweep(&f, &s1, &["--shard", "1/2"]).status.success());
    assert!(sweep(&f, &s2, &["--shard", "2/2"]).status.success());
    let m = ecocam().args(["merge", "--sweep"]).arg(&f).arg(&s1).arg(&s2).arg("--out").arg(d.path().join("m")).output().unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let strip = |v: Vec<serde_json::Value>| {
        v.into_iter()
            .map(|mut x| {
                x.as_object_mut().unwrap().remove("checksum");
                x
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(rows(&d.path().join("m"))), strip(r));
    // An axis's machine file edited: another run, refused on resume.
    let pusher = d.path().join("line/pusher.toml");
    std::fs::write(&pusher, std::fs::read_to_string(&pusher).unwrap().replace("slider_mass_kg = 4.0", "slider_mass_kg = 4.5")).unwrap();
    let e = sweep(&f, &out, &["--resume"]);
    assert_eq!(e.status.code(), Some(2), "{}", String::from_utf8_lossy(&e.stderr));
    assert!(String::from_utf8_lossy(&e.stderr).contains("the machine differs"), "{}", String::from_utf8_lossy(&e.stderr));
}

/// An optimize sweep over a machine: each point's laws and machine file are
/// written and checksummed, and the machine file reads back to the row's
/// energy, bit for bit.
#[test]
fn a_machine_optimize_sweep_writes_laws_that_read_back() {
    let d = tempfile::tempdir().unwrap();
    let f = line(d.path(), "action = \"optimize\"\nbudget = 320\n[axes]\n\"bus.capacitance_uf\" = [500.0]\n");
    let out = d.path().join("o");
    let r = &swept(&f, &out)[0];
    assert!(r["energy_j"].as_f64().unwrap() <= r["baseline_energy_j"].as_f64().unwrap());
    assert_eq!(r["axis_laws"].as_array().unwrap().len(), 3);
    let mf = out.join(r["law_file"].as_str().unwrap());
    let s = ecocam().args(["simulate", "--json", "--machine"]).arg(&mf).output().unwrap();
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    let v: serde_json::Value = serde_json::from_slice(&s.stdout).unwrap();
    assert_eq!(v["energy_j"].as_f64().unwrap().to_bits(), r["energy_j"].as_f64().unwrap().to_bits());
    // An axis's law file edited: the point is refused on resume.
    let law = out.join(r["axis_laws"][1]["file"].as_str().unwrap());
    std::fs::write(&law, std::fs::read_to_string(&law).unwrap() + "\n# edited\n").unwrap();
    let e = sweep(&f, &out, &["--resume"]);
    assert_eq!(e.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&e.stderr).contains("does not match the point's checksum"), "{}", String::from_utf8_lossy(&e.stderr));
}

/// Keys that do not belong to a machine of several axes are named.
#[test]
fn bad_machine_sweep_keys_are_named() {
    let d = tempfile::tempdir().unwrap();
    for (body, want) in [
        ("action = \"simulate\"\n[axes]\nstroke_deg = [50.0]\n", "axes.stroke_deg"),
        ("action = \"simulate\"\n[axes]\n\"axis.nope.gear.ratio\" = [2.0]\n", "no axis `nope`"),
        ("action = \"simulate\"\n[axes]\n\"axis.indexer.gear.ratoi\" = [2.0]\n", "ratoi"),
        ("action = \"simulate\"\n[axes]\n\"axis.press.phase_deg\" = [1.0e9]\n", "axis.press.phase_deg"),
        ("action = \"simulate\"\nprofile = \"x.toml\"\n[axes]\nrpm = [500.0]\n", "profile"),
    ] {
        let f = line(d.path(), body);
        let o = sweep(&f, &d.path().join("o"), &[]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{body}: {e}");
        assert!(e.contains(want), "{body}: {e}");
    }
}

/// The shipped capacitor sweep of the line (`sweeps/line.toml`) chains along
/// the capacitor: each point starts from its smaller neighbour's optimum and
/// checks it on its own bus, so the joint energy never rises with the
/// capacitor (a larger capacitor only stores more of what the brake burns).
#[test]
fn the_line_capacitor_sweep_never_rises_with_the_capacitor() {
    let d = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps");
    let body = std::fs::read_to_string(src.join("line.toml")).unwrap();
    assert!(body.contains("[chain]") && body.contains("bus.capacitance_uf"), "the shipped sweep chains along the capacitor");
    let f = line(d.path(), &body.lines().filter(|l| !l.starts_with("name") && !l.starts_with("machine")).collect::<Vec<_>>().join("\n"));
    let out = d.path().join("o");
    let mut r = swept(&f, &out);
    r.sort_by(|a, b| a["design"]["bus.capacitance_uf"].as_f64().partial_cmp(&b["design"]["bus.capacitance_uf"].as_f64()).unwrap());
    assert_eq!(r.len(), 7);
    for w in r.windows(2) {
        let (a, b) = (w[0]["energy_j"].as_f64().unwrap(), w[1]["energy_j"].as_f64().unwrap());
        let c = w[1]["design"]["bus.capacitance_uf"].as_f64().unwrap();
        assert!(w[1]["feasible"] == true, "{}", w[1]);
        assert!(!w[1]["chained_from"].is_null(), "point at {c} µF chained");
        assert!(b <= a * (1.0 + 1e-9), "{c} µF: {b} J above the smaller capacitor's {a} J");
    }
}

/// Along a speed, a neighbour's optimum can break a limit at the next point
/// (the indexer's torque at a faster master): the row says why that point is
/// not bound by it.
#[test]
fn a_chained_machine_point_says_why_its_neighbours_optimum_does_not_bind_it() {
    let d = tempfile::tempdir().unwrap();
    let f = line(
        d.path(),
        "action = \"optimize\"\nbudget = 300\n[axes]\nspline = [\"cubic\"]\nrpm = [500.0, 650.0]\n[chain]\naxis = \"rpm\"\n",
    );
    let out = d.path().join("o");
    let r = swept(&f, &out);
    let fast = r.iter().find(|x| x["rpm"] == 650.0).unwrap();
    assert_eq!(fast["chained_from"], 0);
    let note = fast["chain_note"].as_str().unwrap_or_default();
    assert!(note.contains("the optimum of point 0 breaks a limit on this machine") && note.contains("torque"), "{fast}");
}
