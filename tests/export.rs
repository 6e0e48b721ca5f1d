//! From the design to the drive: the tables and segments `export` writes read
//! back as the law's points, the laws a drive rebuilds from them (exact where
//! the mathematics says so, converging where it does not), the coarsest-table
//! search, the check of an axis on its machine's bus, and bad input named.

mod common;
use common::ecocam;
use ecocam::export::{Frame, Interp, Target};
use ecocam::law::{MotionLaw, Profile};
use ecocam::machine::Machine;
use ecocam::opt::limits::Limits;
use std::path::{Path, PathBuf};

const DEG: f64 = 180.0 / std::f64::consts::PI;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The paper's Table 2 cubic optimum (n = 12) and the n = 48 one.
fn table2() -> MotionLaw {
    Profile::from_file(&repo("sweeps/reference/optimal-cubic-n12.toml")).unwrap().build().unwrap()
}
fn n48() -> MotionLaw {
    Profile::from_file(&repo("sweeps/reference/optimal-cubic-n48.toml")).unwrap().build().unwrap()
}

fn target<'a>(m: &'a Machine, law: &'a MotionLaw, phase_deg: f64) -> Target<'a> {
    Target { machine: m, law, limits: Limits::of_motor(&m.motor), frame: Frame { phase_deg, ..Frame::degrees() }, multi: None }
}

/// Largest |a − b| of position and of velocity over `k` instants of the cycle.
fn max_diff(a: &MotionLaw, b: &MotionLaw, tau_b: f64, k: usize) -> (f64, f64) {
    let (mut p, mut v) = (0.0f64, 0.0f64);
    for i in 0..k {
        let t = a.period * (i as f64 + 0.37) / k as f64;
        let (x, y) = (a.eval_periodic(t), b.eval_periodic(t - tau_b));
        p = p.max((x.pos - y.pos).abs());
        v = v.max((x.vel - y.vel).abs());
    }
    (p, v)
}

/// `segments` is the law itself: its pieces, carried across the cycle's end
/// by a phase, rebuild the designed law to rounding and its energy to 1e-9
/// (Table 2 optimum, n = 48 optimum, the 3-4-5 reference; phases 0, 100°
/// and 745°, which splits a piece at the wrap).
#[test]
fn the_segments_rebuild_the_designed_energy_to_1e_9() {
    let m = Machine::reference();
    for law in [table2(), n48(), Profile::reference().build().unwrap()] {
        for phase in [0.0, 100.0, 745.0] {
            let t = target(&m, &law, phase);
            let d = t.designed().unwrap();
            let c = t.check(Interp::Segments, 0, &d).unwrap();
            assert!(
                c.energy_change_pct.abs() < 1e-7,
                "phase {phase}: {} % ({} vs {} J)",
                c.energy_change_pct,
                c.rebuilt.energy_j,
                d.energy_j
            );
            assert!(c.rebuilt.feasible && c.step_deg.is_none());
            let rebuilt = t.rebuilt(Interp::Segments, 0).unwrap();
            let (dp, dv) = max_diff(&rebuilt, &law, t.frame.tau_s(&law), 4001);
            assert!(dp < 1e-12 && dv < 1e-9, "phase {phase}: position {dp:e} rad, velocity {dv:e} rad/s");
        }
    }
}

/// A cubic-spline law is a periodic C2 piecewise cubic: on a table whose
/// points hold its knots (30° and 15° for Table 2) both the periodic cubic
/// spline and the quintic Hermite rebuild it exactly; off the knots (26
/// intervals) neither does, so the test sees the difference.
#[test]
fn hermite5_and_cubic_rebuild_a_cubic_law_exactly_on_its_knots() {
    let m = Machine::reference();
    let law = table2();
    let t = target(&m, &law, 0.0);
    let d = t.designed().unwrap();
    for interp in [Interp::Hermite5, Interp::Cubic] {
        for n in [25, 50] {
            let r = t.rebuilt(interp, n).unwrap();
            let (dp, dv) = max_diff(&r, &law, 0.0, 4001);
            assert!(dp < 1e-12 && dv < 1e-9, "{interp:?} at {n}: position {dp:e} rad, velocity {dv:e} rad/s");
            let c = t.check(interp, n, &d).unwrap();
            assert!(c.energy_change_pct.abs() < 1e-7, "{interp:?} at {n}: {} %", c.energy_change_pct);
        }
        let (dp, _) = max_diff(&t.rebuilt(interp, 26).unwrap(), &law, 0.0, 4001);
        assert!(dp > 1e-5, "{interp:?} off the knots is not exact: {dp:e} rad");
    }
}

/// The linear rebuild's extra energy falls at every halving of the step from
/// 7.5° (100 intervals) to 0.06° (12 800), at second order over each two
/// halvings (measured 1.98-2.13; a single halving alternates between about
/// 1.3 and 2.8 as the drive's position ticks fall on table points or between).
#[test]
fn the_linear_rebuild_converges_at_second_order_as_the_step_halves() {
    let m = Machine::reference();
    let law = table2();
    let t = target(&m, &law, 0.0);
    let d = t.designed().unwrap();
    let err: Vec<f64> = (0..8).map(|k| t.check(Interp::Linear, 100 << k, &d).unwrap().rebuilt.energy_j - d.energy_j).collect();
    eprintln!("linear: extra energy {err:?} J");
    for w in err.windows(2) {
        assert!(w[0] > w[1] && w[1] > 0.0, "{err:?}");
    }
    for k in 3..6 {
        let order = (err[k] / err[k + 2]).log2() / 2.0;
        assert!((1.7..2.4).contains(&order), "order over {} -> {} intervals: {order}", 100 << k, 100 << (k + 2));
    }
}

/// The search's answer never grows as the tolerance loosens, holds at every
/// ladder size from it up to twice it, and follows a size that does not;
/// the quintic Hermite keeps Table 2 at its own 25 intervals (30°, the knots).
#[test]
fn the_coarsest_table_search_is_monotone() {
    let m = Machine::reference();
    let law = table2();
    let t = target(&m, &law, 0.0);
    let d = t.designed().unwrap();
    for (interp, tols) in [(Interp::Linear, vec![0.1, 0.3, 1.0, 3.0]), (Interp::Cubic, vec![0.01, 0.1, 1.0])] {
        let mut last = usize::MAX;
        for tol in tols {
            let c = t.coarsest(interp, tol, &d).unwrap();
            let n = c.points.unwrap_or_else(|| panic!("{interp:?} within {tol} %: none"));
            assert!(n <= last, "{interp:?}: {n} intervals within {tol} % after {last} for a tighter tolerance");
            last = n;
            let k = c.ladder.iter().position(|r| r.points == n).unwrap();
            assert!(c.ladder[k..].iter().take_while(|r| r.points <= 2 * n).all(|r| r.passes), "{interp:?} {tol}: {:?}", c.ladder);
            assert!(k == 0 || !c.ladder[k - 1].passes);
            assert!(c.first_pass.unwrap() <= n);
            let chk = c.check.unwrap();
            assert!(chk.rebuilt.feasible && chk.energy_change_pct.abs() <= tol && chk.points == n);
        }
    }
    assert_eq!(t.coarsest(Interp::Hermite5, 0.1, &d).unwrap().points, Some(25));
}

fn cells(line: &str, sep: char) -> Vec<String> {
    line.split(sep).map(|s| s.trim().to_string()).collect()
}

/// Readers of each file, written from the formats' layouts, not from the writers.
fn read_csv(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut l = text.lines();
    let head = cells(l.next().unwrap(), ',');
    (head, l.map(|r| cells(r, ',').iter().map(|c| c.parse().unwrap()).collect()).collect())
}

fn read_kas(text: &str) -> Vec<(f64, f64)> {
    let l: Vec<&str> = text.lines().collect();
    assert_eq!((l[0], l[1], *l.last().unwrap()), ("CYCLIC;YES;", "TABLE_BEGIN;;", "TABLE_END;;"));
    l[2..l.len() - 1]
        .iter()
        .map(|r| {
            let c = cells(r, ';');
            assert_eq!(c[2], "SPLINE");
            (c[0].parse().unwrap(), c[1].parse().unwrap())
        })
        .collect()
}

/// `(FunctionType, PointType, [MasterPos, SlavePos, SlaveVelo, SlaveAcc])` per element.
fn read_st(text: &str) -> Vec<(String, String, [f64; 4])> {
    assert!(text.contains("VAR_GLOBAL") && text.contains("OF MC_MotionFunctionPoint := [") && text.trim_end().ends_with("END_VAR"));
    let mut out = vec![];
    for (i, line) in text.lines().filter(|l| l.trim_start().starts_with("(PointIndex")).enumerate() {
        let body = line.trim().trim_end_matches(',').trim_start_matches('(').trim_end_matches(')');
        let f: std::collections::HashMap<&str, &str> = body.split(", ").map(|kv| kv.split_once(" := ").unwrap()).collect();
        assert_eq!(f["PointIndex"], (i + 1).to_string());
        assert_eq!(f["RelIndexNextPoint"], "1");
        let v = |k: &str| -> f64 { f[k].parse().unwrap() };
        out.push((
            f["FunctionType"].to_string(),
            f["PointType"].to_string(),
            [v("MasterPos"), v("SlavePos"), v("SlaveVelo"), v("SlaveAcc")],
        ));
    }
    out
}

/// Every format read back is the law at its points: master `i/N` of the
/// units per cycle, slave the law at `φ − phase` times the scale (and the
/// gear ratio on the motor side); segments evaluated there are the same.
#[test]
fn every_exported_file_reads_back_as_the_laws_points() {
    let dir = tempfile::tempdir().unwrap();
    let law = table2();
    let (n, phase, units, scale) = (150usize, 100.0, 1.0, 0.5);
    let tau = phase / law.cycle_deg * law.period;
    let expect = |i: usize| -> (f64, f64, f64) {
        let k = law.eval_periodic(law.period * (i as f64 / n as f64) - tau);
        let rate = units / law.period; // master units per second
        (units * (i as f64 / n as f64), k.pos * DEG * scale, k.vel * DEG * scale / rate)
    };
    let run = |format: &str, extra: &[&str]| -> String {
        let f = dir.path().join(format);
        let mut c = ecocam();
        c.args(["export", "--profile"]).arg(repo("sweeps/reference/optimal-cubic-n12.toml"));
        c.args(["--format", format, "--phase-deg", "100", "--master-units", "1", "--slave-scale", "0.5", "--out"]).arg(&f).args(extra);
        let o = c.output().unwrap();
        assert!(o.status.success(), "{format}: {}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(&f).unwrap()
    };
    let close = |a: f64, b: f64, tol: f64, what: &str| assert!((a - b).abs() <= tol * b.abs().max(1.0), "{what}: {a} vs {b}");

    let (head, rows) = read_csv(&run("points", &["--points", "150", "--derivatives"]));
    assert_eq!(head[..3], ["master", "slave", "slave_velocity_unit_per_master_unit"]);
    assert_eq!(rows.len(), n + 1);
    for (i, r) in rows.iter().enumerate() {
        let (x, y, v) = expect(i);
        close(r[0], x, 1e-15, "points master");
        close(r[1], y, 1e-12, "points slave");
        close(r[2], v, 1e-9, "points velocity");
        close(r[4], v * units / law.period, 1e-9, "points velocity per s");
    }

    let st = read_st(&run("iec-st", &["--points", "150"]));
    assert_eq!(st.len(), n + 1);
    for (i, (func, _, v)) in st.iter().enumerate() {
        let (x, y, vel) = expect(i);
        assert_eq!(func, "MOTIONFUNCTYPE_POLYNOM5_MM");
        close(v[0], x, 1e-15, "st master");
        close(v[1], y, 1e-12, "st slave");
        close(v[2], vel, 1e-9, "st velocity");
    }
    // The dwell's points are rest points (v = a = 0), a move's are motion points.
    assert!(st.iter().any(|p| p.1 == "MOTIONPOINTTYPE_REST") && st.iter().any(|p| p.1 == "MOTIONPOINTTYPE_MOTION"));

    let kas = read_kas(&run("kas", &["--points", "150"]));
    assert_eq!(kas.len(), n + 1);
    for (i, (x, y)) in kas.iter().enumerate() {
        let e = expect(i);
        close(*x, e.0, 1e-11, "kas master");
        close(*y, e.1, 1e-11, "kas slave");
    }

    let (head, rows) = read_csv(&run("rockwell", &["--points", "150"]));
    assert_eq!(head, ["MASTER", "SLAVE", "SegmentType"]);
    for (i, r) in rows.iter().enumerate() {
        let e = expect(i);
        assert_eq!((r[0] as f32, r[1] as f32, r[2]), (e.0 as f32, e.1 as f32, 1.0), "rockwell row {i}");
    }

    let (head, pieces) = read_csv(&run("segments", &[]));
    assert_eq!(head[..4], ["piece", "master_start", "master_end", "c0_slave"]);
    assert_eq!(pieces.len(), 26, "25 pieces, one split at the cycle's end by the phase");
    for i in 0..n {
        let (x, y, _) = expect(i);
        let p = pieces.iter().find(|p| p[1] <= x && x <= p[2]).unwrap();
        let u = (x - p[1]) / (p[2] - p[1]);
        let s: f64 = (0..6).map(|k| p[3 + k] * u.powi(k as i32)).sum();
        close(s, y, 1e-11, "segments slave");
    }
}

/// On the motor side the slave is the law times the gear ratio (the geared
/// indexer of sweeps/line, i = 4).
#[test]
fn the_motor_side_table_is_the_law_times_the_gear_ratio() {
    let dir = tempfile::tempdir().unwrap();
    let f = |side: &str| -> Vec<Vec<f64>> {
        let p = dir.path().join(side);
        let o = ecocam()
            .args(["export", "--machine"])
            .arg(repo("sweeps/line/indexer.toml"))
            .arg("--profile")
            .arg(repo("sweeps/line/indexer-profile.toml"))
            .args(["--format", "points", "--step-deg", "5", "--no-check", "--slave-side", side, "--out"])
            .arg(&p)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (head, rows) = read_csv(&std::fs::read_to_string(p).unwrap());
        assert_eq!(head[1], format!("{}_deg", if side == "motor" { "motor" } else { "slave" }));
        rows
    };
    let (load, motor) = (f("load"), f("motor"));
    assert_eq!(load.len(), motor.len());
    assert!(load.iter().zip(&motor).all(|(l, m)| (m[1] - 4.0 * l[1]).abs() <= 1e-12 * m[1].abs().max(1.0)));
    assert!(load.iter().any(|l| l[1].abs() > 1.0));
}

/// A table the drive cannot follow within the limits is not reported as a
/// success: linear at the law's 25 intervals peaks above M_max (exit 3), and
/// the file is written all the same.
#[test]
fn a_table_that_breaks_a_limit_fails_with_exit_3_and_keeps_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("cam.csv");
    let o = ecocam()
        .args(["export", "--profile"])
        .arg(repo("sweeps/reference/optimal-cubic-n12.toml"))
        .args(["--format", "points", "--points", "25", "--check-interp", "linear", "--json", "--out"])
        .arg(&f)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not feasible") && err.contains("peak torque of table interval"), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in ["energy_j", "peak_torque_nm", "max_tracking_rad", "rms_torque_nm", "feasible"] {
        assert!(v["designed"].get(k).is_some() && v["rebuilt"].get(k).is_some(), "{k}");
    }
    assert_eq!(
        (v["points"].as_u64(), v["rebuilt"]["feasible"].as_bool(), v["designed"]["feasible"].as_bool()),
        (Some(25), Some(false), Some(true))
    );
    assert!(v["energy_change_pct"].as_f64().unwrap() > 100.0);
    assert_eq!(std::fs::read_to_string(&f).unwrap().lines().count(), 27);
}

/// An axis of a machine on one bus: the designed machine is the machine file's
/// (its energy to the bit of `simulate --machine`), its segments rebuild it,
/// and a 360-point linear table costs the machine more.
#[test]
fn an_axis_of_a_machine_is_checked_on_the_common_bus() {
    let sim = ecocam().args(["simulate", "--json", "--machine"]).arg(repo("sweeps/line/line.toml")).output().unwrap();
    let e: f64 = serde_json::from_slice::<serde_json::Value>(&sim.stdout).unwrap()["energy_j"].as_f64().unwrap();
    let check = |interp: &str, extra: &[&str]| -> serde_json::Value {
        let o = ecocam()
            .args(["export", "--machine"])
            .arg(repo("sweeps/line/line.toml"))
            .args(["--axis", "press", "--check-interp", interp, "--json"])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let s = check("segments", &[]);
    assert_eq!(s["machine"]["designed_energy_j"].as_f64().unwrap().to_bits(), e.to_bits());
    assert!(s["machine"]["energy_change_pct"].as_f64().unwrap().abs() < 1e-7);
    let l = check("linear", &["--points", "360"]);
    let pct = l["machine"]["energy_change_pct"].as_f64().unwrap();
    assert!(pct > 0.1, "a linear table costs the machine energy: {pct} %");
}

fn fails(args: &[&str], code: i32, needles: &[&str]) {
    let o = ecocam().arg("export").args(args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` not in {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

/// Bad input is named: a step that does not divide the cycle, a table below
/// the law's intervals, NaN in a profile, a law that is no polynomial as
/// segments, an interpolation a format cannot carry, a zero scale, a table
/// without a size, a machine of several axes without `--axis`; a file that
/// cannot be written leaves nothing behind.
#[test]
fn bad_export_input_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let n12 = repo("sweeps/reference/optimal-cubic-n12.toml");
    let n12 = n12.to_str().unwrap();
    let out = dir.path().join("x.csv");
    let out = out.to_str().unwrap();
    fails(&["--profile", n12, "--check-interp", "linear", "--step-deg", "7"], 2, &["--step-deg 7", "does not divide the cycle of 750°"]);
    fails(
        &["--profile", n12, "--check-interp", "linear", "--points", "20"],
        2,
        &["--points", "20 table intervals", "below the law's own 25 intervals"],
    );
    let text = std::fs::read_to_string(n12).unwrap().replacen("[8.466597637794454,", "[nan,", 1);
    let nan = dir.path().join("nan.toml");
    std::fs::write(&nan, text).unwrap();
    fails(&["--profile", nan.to_str().unwrap(), "--format", "segments", "--out", out], 2, &["nan.toml", "free_points_deg", "finite"]);
    let cyc = dir.path().join("cyc.toml");
    std::fs::write(&cyc, "master_rpm = 500.0\nstart_deg = 0.0\n[[segment]]\ntype = \"move\"\nmaster_deg = 360.0\nto_deg = 90.0\nlaw = \"cycloidal\"\n[[segment]]\ntype = \"move\"\nmaster_deg = 360.0\nto_deg = 0.0\nlaw = \"345\"\n").unwrap();
    fails(&["--profile", cyc.to_str().unwrap(), "--format", "segments", "--out", out], 2, &["segment 1", "not a polynomial"]);
    fails(
        &["--profile", n12, "--format", "kas", "--check-interp", "linear", "--points", "100", "--out", out],
        2,
        &["a kas file carries cubic interpolation only"],
    );
    fails(&["--profile", n12, "--format", "points", "--points", "100", "--slave-scale", "0", "--out", out], 2, &["--slave-scale 0"]);
    fails(&["--profile", n12, "--format", "points", "--out", out], 2, &["--points N or --step-deg D"]);
    fails(&["--profile", n12, "--format", "segments", "--points", "100", "--out", out], 2, &["segments are the law's own pieces"]);
    fails(
        &["--machine", repo("sweeps/line/line.toml").to_str().unwrap(), "--check-interp", "segments"],
        2,
        &["--axis", "press, pusher, indexer"],
    );
    // optimize's cam tables repeat every cycle too.
    let o = ecocam()
        .args(["optimize", "--cam-step-deg", "0.7", "--budget", "64", "--out", dir.path().join("o").to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(2) && err.contains("--cam-step-deg 0.7: the step does not divide the cycle of 750°"), "{err}");
    // A parent that is a file, or a dangling link: named as such, nothing left in the folder.
    let blocker = dir.path().join("blocker");
    std::fs::write(&blocker, "").unwrap();
    let bad = blocker.join("cam.csv");
    fails(&["--profile", n12, "--format", "segments", "--out", bad.to_str().unwrap()], 2, &["blocker is a file, not a folder"]);
    let link = dir.path().join("gone");
    std::os::unix::fs::symlink(dir.path().join("nowhere"), &link).unwrap();
    fails(
        &["--profile", n12, "--format", "segments", "--out", link.join("cam.csv").to_str().unwrap()],
        2,
        &["gone is a link to", "which does not exist"],
    );
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert!(left.iter().all(|f| !f.ends_with(".tmp")), "{left:?}");
}

/// Every value written is finite and representable in its format (f32 for a
/// REAL, the digits a writer prints), or the export is refused naming the
/// row and the scales; the row cap counts rows, the closing one included.
#[test]
fn an_export_writes_only_values_its_format_can_hold() {
    let d = tempfile::tempdir().unwrap();
    let prof = repo("sweeps/reference/optimal-cubic-n12.toml");
    let export = |extra: &[&str]| {
        let out = d.path().join("t.out");
        let _ = std::fs::remove_file(&out);
        let mut args = vec!["export", "--profile", prof.to_str().unwrap(), "--out", out.to_str().unwrap(), "--no-check"];
        args.extend_from_slice(extra);
        let o = ecocam().args(&args).output().unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned(), out.exists())
    };
    for (extra, says) in [
        (vec!["--format", "points", "--points", "360", "--slave-scale", "1e308"], "is not finite in a double"),
        (vec!["--format", "iec-st", "--points", "360", "--slave-scale", "1e308"], "is not finite in a double"),
        (vec!["--format", "points", "--points", "360", "--slave-scale", "1e-320"], "below the smallest normal number of a double"),
        (vec!["--format", "rockwell", "--points", "360", "--slave-scale", "1e308"], "is not finite in a 32-bit REAL"),
        (vec!["--format", "rockwell", "--points", "360", "--slave-scale", "1e-50"], "below the smallest normal number of a 32-bit REAL"),
        (vec!["--format", "rockwell", "--points", "360", "--master-units", "1e40"], "is not finite in a 32-bit REAL"),
        (vec!["--format", "kas", "--points", "360", "--slave-scale", "1e-15"], "the largest slave value is 0"),
    ] {
        let (code, err, written) = export(&extra);
        assert_eq!(code, Some(2), "{extra:?}: {err}");
        assert!(err.contains(says), "{extra:?}: {err}");
        assert!(!written, "{extra:?}: nothing written");
    }
    let (code, err, _) = export(&["--format", "points", "--points", "10000000"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("10000001 rows, above the cap of 10000000 rows"), "{err}");
}

/// The check re-simulates the file as written and read back: where the
/// printed digits carry the law (KAS, 12 decimals, degrees), it agrees with
/// the check of the unrounded table; where they do not (slave units of 1e-9
/// degree: about five significant digits), the rounding shows in the energy
/// (measured: 0.10 %).
#[test]
fn the_export_check_simulates_the_file_written_not_the_law() {
    let m = Machine::reference();
    let law = table2();
    for (scale, agrees) in [(None, true), (Some(1e-9), false)] {
        let t = Target { frame: Frame { slave_scale: scale, ..Frame::degrees() }, ..target(&m, &law, 0.0) };
        let d = t.designed().unwrap();
        let table = ecocam::export::Table::sample(&law, 360, 0.0);
        let text = ecocam::export::write::kas_csv(&table, &t.frame).unwrap();
        let idea = t.check(Interp::Cubic, 360, &d).unwrap();
        let file = t.check_written(Interp::Cubic, ecocam::export::Format::Kas, &text, 360, &d).unwrap();
        let gap = (file.rebuilt.energy_j - idea.rebuilt.energy_j).abs() / idea.rebuilt.energy_j;
        if agrees {
            assert!(gap < 1e-9, "12 decimals of degrees carry the law: {gap:e}");
        } else {
            eprintln!("slave units of {scale:?}°: the file's energy {gap:e} from the table's");
            assert!(
                gap > 1e-4,
                "a few significant digits move the energy: {gap:e} ({} vs {} J)",
                file.rebuilt.energy_j,
                idea.rebuilt.energy_j
            );
        }
    }
}
