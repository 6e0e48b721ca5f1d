//! Integrity of results and of the command line: no meaningless result called
//! a success, no panic on a closed or full output, no runaway sizes.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

fn ecocam(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_ecocam")).env("ECOCAM_ADAPTER", "none-wanted-here").args(args).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stdout).to_string(), String::from_utf8_lossy(&o.stderr).to_string())
}

#[test]
fn a_full_disk_is_an_io_error_not_a_panic() {
    if !Path::new("/dev/full").exists() {
        return;
    }
    let f = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ecocam")).args(["simulate", "--json"]).stdout(f).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("writing to standard output") && !e.contains("panicked"), "{e}");
}

#[cfg(unix)]
#[test]
fn a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    // The reader is gone before ecocam writes a byte (as `| head -c 10` after its 10 bytes).
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecocam"))
        .args(["simulate", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(c.stdout.take());
    let mut err = String::new();
    c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    let st = c.wait().unwrap();
    assert!(err.is_empty(), "a closed pipe says nothing: {err}");
    assert_eq!(st.signal(), Some(13), "ends by SIGPIPE like other Unix tools: {st:?}");
}

#[test]
fn a_cycle_the_drive_cannot_sample_is_an_input_error() {
    let (code, _, e) = ecocam(&["simulate", "--rpm", "5e5"]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("position ticks") && e.contains("segment 1"), "{e}");
    let (code, _, e) = ecocam(&["simulate", "--rpm", "1e-6"]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("current ticks") && e.contains("cap"), "{e}");
    // The batch backends refuse it the same way.
    let (code, _, e) = ecocam(&["simulate", "--rpm", "5e5", "--backend", "cpu"]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("position ticks"), "{e}");
}

#[test]
fn a_ledger_that_does_not_close_is_a_divergence_naming_its_terms() {
    let d = tempfile::tempdir().unwrap();
    let m = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/machine.toml")).unwrap();
    assert!(m.contains("gravity_m_s2 = 9.81"));
    let f = d.path().join("g.toml");
    std::fs::write(&f, m.replace("gravity_m_s2 = 9.81", "gravity_m_s2 = 1e6")).unwrap();
    let (code, out, e) = ecocam(&["simulate", "--machine", f.to_str().unwrap()]);
    assert_eq!(code, 3, "{e}");
    assert!(e.contains("ledger does not close") && e.contains("residual") && e.contains("copper") && e.contains("Δpotential"), "{e}");
    assert!(out.is_empty());
}

#[test]
fn runaway_sizes_are_refused_before_any_work() {
    let d = tempfile::tempdir().unwrap();
    let f = d.path().join("big.toml");
    std::fs::write(&f, "name = \"big\"\naction = \"simulate\"\n[axes]\nrpm = { from = 100.0, to = 1000.0, steps = 100000000000 }\n")
        .unwrap();
    let t = std::time::Instant::now();
    let (code, _, e) = ecocam(&["sweep", f.to_str().unwrap(), "--out", d.path().join("o").to_str().unwrap()]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("axes.rpm") && e.contains("100000000000") && e.contains("cap"), "{e}");
    std::fs::write(&f, "name = \"big\"\naction = \"simulate\"\n[axes]\nrpm = { from = 100.0, to = 1000.0, steps = 1000 }\nstroke_deg = { from = 20.0, to = 160.0, steps = 1001 }\n").unwrap();
    let (code, _, e) = ecocam(&["sweep", f.to_str().unwrap(), "--out", d.path().join("o").to_str().unwrap()]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("1001000 points") && e.contains("cap"), "{e}");
    let (code, _, e) = ecocam(&["optimize", "--cam-step-deg", "1e-7", "--out", d.path().join("c").to_str().unwrap(), "--budget", "64"]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("rows") && e.contains("cap"), "{e}");
    // The cap raised: 4·10⁹ steps are refused by the memory they would hold, before any allocation.
    std::fs::write(&f, "name = \"big\"\naction = \"simulate\"\n[axes]\nrpm = { from = 100.0, to = 1000.0, steps = 4000000000 }\n").unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_ecocam"))
        .env("ECOCAM_MAX_POINTS", "100000000000")
        .args(["sweep", f.to_str().unwrap(), "--out", d.path().join("o").to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("axes.rpm") && e.contains("4000000000 points") && e.contains("GB") && e.contains("free"), "{e}");
    // The doctor: a run of weeks and gigabytes is refused with its estimate.
    let (code, _, e) = ecocam(&["doctor", "--candidates", "100000000"]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("--candidates 100000000") && e.contains("370.0 GB") && e.contains("5.7 h"), "{e}");
    for bad in ["lots", "-1", "1e7", "0"] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_ecocam"))
            .env("ECOCAM_MAX_POINTS", bad)
            .args(["sweep", f.to_str().unwrap()])
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bad}: {e}");
        assert!(e.contains("ECOCAM_MAX_POINTS") && e.contains(bad), "{bad}: {e}");
    }
    assert!(t.elapsed().as_secs() < 60, "refused before work");
}

#[test]
fn a_budget_without_end_stops_on_stagnation_and_says_so() {
    let (code, out, e) = ecocam(&["optimize", "--backend", "cpu", "--spline", "cubic", "--budget", "18446744073709551615", "--json"]);
    assert_eq!(code, 0, "{e}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let st = &v["results"][0]["stages"][0];
    assert_eq!(st["name"], "cma-es");
    assert!(st["stop"].as_str().unwrap().contains("stagnation"), "{st}");
    assert!(st["evaluations"].as_u64().unwrap() < 200_000, "{st}");
    // It found the default run's optimum (Table 2) or better.
    assert!(v["results"][0]["energy_j"].as_f64().unwrap() < 31.368 + 1e-3, "{}", v["results"][0]["energy_j"]);
    // The default budget ends before any stagnation: no stop reason.
    let (_, out, _) = ecocam(&["optimize", "--backend", "cpu", "--spline", "cubic", "--budget", "2560", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["results"][0]["stages"][0].get("stop").is_none());
}

#[test]
fn a_law_the_machine_does_not_follow_is_never_feasible() {
    // 900 rpm, 144°: the torque limit caps the current reference and the slider lags by radians.
    let (code, out, e) =
        ecocam(&["optimize", "--backend", "cpu", "--rpm", "900", "--stroke-deg", "144", "--spline", "cubic", "--budget", "128", "--json"]);
    // Reported, and never as a success (trust round three: exit 3).
    assert_eq!(code, 3, "{e}");
    assert!(e.contains("the baseline law already breaks a limit") && e.contains("tracking"), "{e}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let r = &v["results"][0];
    assert_eq!(r["feasible"], false, "{r}");
    assert!(r["violated"].as_str().unwrap().contains("tracking error"), "{r}");
}

/// The reference machine with a constant-inertia table mechanism from `csv` (bytes).
fn table_machine(dir: &Path, csv: &[u8]) -> std::path::PathBuf {
    std::fs::write(dir.join("t.csv"), csv).unwrap();
    let m = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/machine.toml")).unwrap();
    let start = m.find("[mechanism]").unwrap();
    let end = m.find("[friction]").unwrap();
    let text = format!("{}[mechanism]\ntype = \"table\"\nfile = \"t.csv\"\n\n{}", &m[..start], &m[end..]);
    let f = dir.join("m.toml");
    std::fs::write(&f, text).unwrap();
    f
}

fn table_rows(dj: impl Fn(usize) -> f64) -> String {
    let mut s = String::from("theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n");
    for i in 0..8 {
        s += &format!("{},{},{},0\n", i * 45, 0.05, dj(i));
    }
    s
}

#[test]
fn byte_order_marks_are_accepted_and_non_utf8_is_an_input_error_with_its_offset() {
    let d = tempfile::tempdir().unwrap();
    let mut csv = b"\xef\xbb\xbf".to_vec();
    csv.extend_from_slice(table_rows(|_| 0.0).as_bytes());
    let f = table_machine(d.path(), &csv);
    let (code, _, e) = ecocam(&["simulate", "--machine", f.to_str().unwrap()]);
    assert_eq!(code, 0, "a CSV with a BOM loads: {e}");
    // A profile with a Latin-1 byte.
    let p = d.path().join("p.toml");
    std::fs::write(&p, b"master_rpm = 500.0\n# caf\xe9\n").unwrap();
    let (code, _, e) = ecocam(&["simulate", "--profile", p.to_str().unwrap()]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("p.toml") && e.contains("not UTF-8") && e.contains("byte offset 24") && e.contains("line 2"), "{e}");
}

/// A table's `dj` is checked against its `j` at every size: the reference
/// slider-crank tabulated on 8 to 4 096 rows loads, and the same table with
/// `dj` negated, doubled, halved, zeroed, constant or per degree is refused
/// naming the file, the rows' lines and the rule — at every size (before, the
/// Hermite-dip check let these through above a few rows, energies up to 5 % off).
#[test]
fn a_table_whose_dj_disagrees_with_j_is_refused_at_every_size_naming_the_rows() {
    use ecocam::machine::file::parse_table;
    let mech = &ecocam::machine::Machine::reference().mechanism;
    for n in [8, 12, 16, 64, 512, 4096] {
        let t = mech.tabulate(n);
        let csv = |dj: &dyn Fn(usize) -> f64| -> String {
            let mut s = String::from("theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n");
            for i in 0..n {
                s += &format!("{:?},{:?},{:?},{:?}\n", i as f64 * 360.0 / n as f64, t.j[i], dj(i), t.dw[i]);
            }
            s
        };
        assert!(parse_table("t.csv", &csv(&|i| t.dj[i])).is_ok(), "{n} rows of the true table");
        let mean_dj = t.dj.iter().map(|x| x.abs()).sum::<f64>() / n as f64;
        type Variant<'a> = (&'static str, Box<dyn Fn(usize) -> f64 + 'a>);
        let variants: [Variant; 6] = [
            ("negated", Box::new(|i| -t.dj[i])),
            ("doubled", Box::new(|i| 2.0 * t.dj[i])),
            ("halved", Box::new(|i| 0.5 * t.dj[i])),
            ("zeroed", Box::new(|_| 0.0)),
            ("constant", Box::new(move |_| mean_dj)),
            ("per degree", Box::new(|i| t.dj[i].to_radians())),
        ];
        for (what, dj) in variants {
            let e = parse_table("t.csv", &csv(&*dj)).expect_err(&format!("{n} rows, dj {what}")).to_string();
            assert!(
                e.contains("t.csv:")
                    && e.contains("dj_kgm2_per_rad disagrees with j_kgm2")
                    && e.contains("lines ")
                    && e.contains("per radian"),
                "{n} rows, {what}: {e}"
            );
        }
    }
    // Through the binary: the rows' lines are named (row i = 3 is line 5).
    let d = tempfile::tempdir().unwrap();
    let f = table_machine(d.path(), table_rows(|i| if i == 3 { 0.5 } else { 0.0 }).as_bytes());
    let (code, _, e) = ecocam(&["simulate", "--machine", f.to_str().unwrap()]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("t.csv:5:") && e.contains("lines 5"), "{e}");
}

#[test]
fn intervals_without_a_spline_law_are_refused() {
    let (code, _, e) = ecocam(&["simulate", "--intervals", "24"]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("--intervals 24") && e.contains("--law"), "{e}");
    let (code, _, e) = ecocam(&["simulate", "--law", "cycloidal", "--intervals", "24"]);
    assert_eq!(code, 2, "{e}");
    let (code, _, _) = ecocam(&["simulate", "--law", "cubic-spline", "--intervals", "24"]);
    assert_eq!(code, 0);
}

#[test]
fn absurd_magnitudes_are_refused_in_a_few_digits() {
    for (flag, v) in [("--stroke-deg", "1e300"), ("--stroke-deg", "1e-9"), ("--rpm", "1e300")] {
        let (code, _, e) = ecocam(&["simulate", flag, v]);
        assert_eq!(code, 2, "{flag} {v}: {e}");
        assert!(e.len() < 400 && !e.contains("000000000000"), "{flag} {v}: {e}");
    }
    // In a profile file too, and a move of 1e-9° is no move.
    let d = tempfile::tempdir().unwrap();
    let p0 = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/profile.toml")).unwrap();
    for (to, want) in [("to_deg = 1e300", "must lie in"), ("to_deg = 0.000000001", "shorter than")] {
        let p = d.path().join("p.toml");
        std::fs::write(&p, p0.replacen("to_deg = 100.0", to, 1)).unwrap();
        let (code, _, e) = ecocam(&["simulate", "--profile", p.to_str().unwrap()]);
        assert_eq!(code, 2, "{to}: {e}");
        assert!(e.contains(want) && e.len() < 400 && !e.contains("000000000000"), "{to}: {e}");
    }
}

#[test]
fn starved_drives_and_impossible_limits_are_not_successes() {
    let d = tempfile::tempdir().unwrap();
    // A 5 V bus: the current loop saturates and the slider cannot follow.
    let m = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/machine.toml")).unwrap();
    assert!(m.contains("vdc_v = 565.0"), "reference bus level");
    let f = d.path().join("m.toml");
    std::fs::write(&f, m.replace("vdc_v = 565.0", "vdc_v = 5.0")).unwrap();
    for args in [
        vec!["optimize", "--backend", "cpu", "--machine", f.to_str().unwrap(), "--spline", "cubic", "--budget", "64", "--json"],
        vec!["optimize", "--backend", "cpu", "--torque-limit-nm", "0.001", "--spline", "cubic", "--budget", "64", "--json"],
    ] {
        let (code, out, e) = ecocam(&args);
        if code != 0 {
            // A divergence report is an honest answer too, never a silent 0 J.
            assert_eq!(code, 3, "{args:?}: {e}");
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let r = &v["results"][0];
        assert_eq!(r["feasible"], false, "{args:?}: {r}");
        assert!(r["violated"].is_string(), "{args:?}: {r}");
    }
    // A sweep point whose moves the drive cannot sample is kept, infeasible, with the reason.
    let s = d.path().join("s.toml");
    std::fs::write(&s, "name = \"fast\"\naction = \"simulate\"\n[axes]\nrpm = [500.0, 500000.0]\n").unwrap();
    let out = d.path().join("o");
    let (code, _, e) = ecocam(&["sweep", s.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert_eq!(code, 0, "{e}");
    let rows: Vec<serde_json::Value> =
        std::fs::read_to_string(out.join("results.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows[0]["feasible"], true);
    assert_eq!(rows[1]["feasible"], false);
    assert!(rows[1]["reason"].as_str().unwrap().contains("position ticks"), "{}", rows[1]);
}

#[test]
fn simulate_says_when_the_machine_cannot_follow() {
    // 10 000 rpm: the slider lags by most of its stroke; the energy alone (lower than at 500 rpm) would mislead.
    let (code, out, e) = ecocam(&["simulate", "--backend", "reference", "--rpm", "1e4", "--json"]);
    assert_eq!(code, 0, "{e}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["feasible"], false, "{v}");
    let why: Vec<&str> = v["violations"].as_array().unwrap().iter().map(|x| x.as_str().unwrap()).collect();
    assert!(why.iter().any(|w| w.contains("tracking error") && w.contains("does not follow")), "{why:?}");
    let (_, text, _) = ecocam(&["simulate", "--backend", "reference", "--rpm", "1e4"]);
    assert!(text.contains("NOT FEASIBLE") && text.contains("tracking error"), "{text}");
    // A stroke of 100 turns breaks the torque limit too.
    let (_, out, _) = ecocam(&["simulate", "--backend", "reference", "--stroke-deg", "36000", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["feasible"], false);
    assert!(v["violations"].as_array().unwrap().iter().any(|w| w.as_str().unwrap().contains("torque")), "{}", v["violations"]);
    // The reference case holds every limit; a limit flag makes it break one.
    let (_, out, _) = ecocam(&["simulate", "--backend", "reference", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!((v["feasible"].as_bool(), v["violations"].as_array().map(Vec::len)), (Some(true), Some(0)), "{v}");
    let (_, text, _) = ecocam(&["simulate", "--backend", "reference"]);
    assert!(text.lines().any(|l| l.starts_with("limits") && l.contains("hold (peak torque")), "{text}");
    let (_, out, _) = ecocam(&["simulate", "--backend", "reference", "--torque-limit-nm", "40", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["feasible"], false, "53 N m peak against 40");
}

#[test]
fn a_sweep_axis_or_catalogue_that_repeats_a_value_is_refused_naming_it() {
    let d = tempfile::tempdir().unwrap();
    let run = |axes: &str| {
        let s = d.path().join("s.toml");
        std::fs::write(&s, format!("name = \"rep\"\naction = \"simulate\"\n[axes]\n{axes}\n")).unwrap();
        ecocam(&["sweep", s.to_str().unwrap(), "--out", d.path().join("o").to_str().unwrap(), "--quiet"])
    };
    for (axes, field, value) in [
        ("rpm = [500.0, 600.0, 500.0]", "axes.rpm", "500"),
        ("stroke_deg = [100.0, 100.0]", "axes.stroke_deg", "100"),
        ("spline = [\"cubic\", \"cubic\"]", "axes.spline", "cubic"),
        ("intervals = [12, 24, 12]", "axes.intervals", "12"),
        ("\"gear.ratio\" = [2.0, 2.0]", "axes.gear.ratio", "2"),
        ("rpm = { from = 500.0, to = 500.0, steps = 3 }", "axes.rpm", "500"),
    ] {
        let (code, _, e) = run(axes);
        assert_eq!(code, 2, "{axes}: {e}");
        assert!(e.contains("s.toml") && e.contains(field) && e.contains(value) && e.contains("twice"), "{axes}: {e}");
    }
    // Motor names of a catalogue axis, the catalogue beside the sweep file.
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/gear/motors.toml"), d.path().join("motors.toml")).unwrap();
    let (code, _, e) = run("motor = { catalogue = \"motors.toml\", names = [\"R-0.5\", \"R-1.0\", \"R-0.5\"] }");
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("axes.motor") && e.contains("R-0.5") && e.contains("twice"), "{e}");
}

/// A folder holding ecocam output without its identity and without points
/// (another run's leftovers: `points/` and `run.json` removed) is refused,
/// naming the stray files; a whole run with `--resume --recompute` removes
/// them, says which, and leaves only its own files.
#[test]
fn a_folder_of_another_runs_leftovers_is_refused_or_cleaned_by_name() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    let sweep = |extra: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_ecocam"));
        c.arg("sweep")
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/tiny.toml"))
            .arg("--out")
            .arg(&out)
            .arg("--quiet")
            .args(extra);
        c.output().unwrap()
    };
    assert!(sweep(&[]).status.success());
    std::fs::remove_dir_all(out.join("points")).unwrap();
    std::fs::remove_file(out.join("run.json")).unwrap();
    std::fs::write(out.join("laws/000099-cubic.toml"), "# another run's law\n").unwrap();
    let o = sweep(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("no run identity (run.json) and no points") && err.contains("laws/000000-cubic.toml"), "{err}");
    let o = sweep(&["--resume", "--recompute"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("removed another run's leftovers"), "{err}");
    assert!(!out.join("laws/000099-cubic.toml").exists(), "the stray law is gone");
    assert!(out.join("run.json").exists() && out.join("laws/000000-cubic.toml").exists());
}
