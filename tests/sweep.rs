//! Sweeps: crash and resume, shards and merge, infeasible points, bad files.

use std::path::{Path, PathBuf};
use std::process::Stdio;

mod common;
use common::{ecocam, rows};

/// A 4-point sweep file in `dir` (cheap: a short population stage).
fn tiny(dir: &Path, extra: &str) -> PathBuf {
    let f = dir.join("tiny.toml");
    std::fs::write(&f, format!("name = \"t\"\naction = \"optimize\"\nseed = 3\nbackend = \"cpu\"\nbudget = 256\n{extra}\n[axes]\nrpm = [300.0, 600.0]\nstroke_deg = [60.0, 100.0]\n")).unwrap();
    f
}

fn sweep(file: &Path, out: &Path, args: &[&str]) -> std::process::Output {
    ecocam().arg("sweep").arg(file).arg("--out").arg(out).arg("--quiet").args(args).output().unwrap()
}

#[test]
fn killed_run_resumes_to_the_same_bits() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let whole = d.path().join("whole");
    assert!(sweep(&f, &whole, &["--group", "1"]).status.success());
    // Kill -9 once the first point is on disk, then resume.
    let cut = d.path().join("cut");
    let mut child = ecocam()
        .arg("sweep")
        .arg(&f)
        .arg("--out")
        .arg(&cut)
        .args(["--quiet", "--group", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !cut.join("points/000000.json").exists() && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let done = std::fs::read_dir(cut.join("points"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "json"))
        .count();
    assert!((1..4).contains(&done), "killed in the middle: {done} points done");
    // Without --resume the folder is refused, not overwritten.
    let again = sweep(&f, &cut, &["--group", "1"]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    assert!(sweep(&f, &cut, &["--group", "1", "--resume"]).status.success());
    assert_eq!(rows(&cut), rows(&whole));
}

#[test]
fn shards_merged_equal_the_whole_run_and_merge_checks() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let whole = d.path().join("whole");
    assert!(sweep(&f, &whole, &[]).status.success());
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    assert!(sweep(&f, &a, &["--shard", "1/2"]).status.success());
    assert!(sweep(&f, &b, &["--shard", "2/2"]).status.success());
    // One shard alone: the missing points are named.
    let m = ecocam().args(["merge", "--sweep"]).arg(&f).arg(&a).output().unwrap();
    assert_eq!(m.status.code(), Some(2));
    let e = String::from_utf8_lossy(&m.stderr);
    assert!(e.contains("2 of 4 points missing") && e.contains("rpm=300.0;stroke_deg=100.0"), "{e}");
    let merged = d.path().join("merged");
    let m = ecocam().args(["merge", "--sweep"]).arg(&f).arg(&a).arg(&b).arg("--out").arg(&merged).output().unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    assert_eq!(rows(&merged), rows(&whole));
    assert!(merged.join("laws/000003-cubic.toml").exists());
    // An edited point file is caught by its checksum.
    let p = b.join("points/000001.json");
    let mut row: ecocam::sweep::Row = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    row.energy_j = Some(1.0);
    std::fs::write(a.join("points/000001.json"), serde_json::to_string(&row).unwrap()).unwrap();
    let m = ecocam().args(["merge", "--sweep"]).arg(&f).arg(&a).arg(&b).output().unwrap();
    assert_eq!(m.status.code(), Some(2));
    let e = String::from_utf8_lossy(&m.stderr);
    assert!(e.contains("000001.json") && e.contains("checksum"), "{e}");
    // A duplicate that disagrees (with a valid checksum) is an error too.
    row.checksum = Some(ecocam::sweep::integrity::row_checksum(&row));
    std::fs::write(a.join("points/000001.json"), serde_json::to_string(&row).unwrap()).unwrap();
    std::fs::copy(b.join("laws/000001-cubic.toml"), a.join("laws/000001-cubic.toml")).unwrap();
    let m = ecocam().args(["merge", "--sweep"]).arg(&f).arg(&a).arg(&b).output().unwrap();
    assert_eq!(m.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&m.stderr).contains("different results"));
}

/// The sweep `tiny` with one changed line.
fn tiny_with(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let f = tiny(dir, "");
    let text = std::fs::read_to_string(&f).unwrap().replace(from, to);
    let g = dir.join(name);
    std::fs::write(&g, text).unwrap();
    g
}

#[test]
fn resume_refuses_a_folder_of_another_run_naming_what_differs() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let out = d.path().join("o");
    assert!(sweep(&f, &out, &[]).status.success());
    let cases = [
        ("seed.toml", "seed = 3", "seed = 4", "the seed"),
        ("budget.toml", "budget = 256", "budget = 320", "the budget"),
        ("action.toml", "action = \"optimize\"", "action = \"simulate\"", "the action"),
        ("machine.toml", "name = \"t\"", "name = \"t\"\nmachine = \"m.toml\"", "the machine"),
        ("limits.toml", "[axes]", "[limits]\ntorque_nm = 100.0\n[axes]", "the limits"),
    ];
    let mut m = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/machine.toml")).unwrap();
    m = m.replace("slider_mass_kg = 2.0", "slider_mass_kg = 2.5");
    assert!(m.contains("2.5"));
    std::fs::write(d.path().join("m.toml"), m).unwrap();
    for (name, from, to, why) in cases {
        let g = tiny_with(d.path(), name, from, to);
        let o = sweep(&g, &out, &["--resume"]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {e}");
        assert!(e.contains(why) && e.contains("differs") && e.contains("--recompute"), "{name}: {e}");
    }
    // --recompute redoes them, and says so.
    let g = tiny_with(d.path(), "seed2.toml", "seed = 3", "seed = 4");
    let o = sweep(&g, &out, &["--resume", "--recompute"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("recomputing point 0"));
    let fresh = d.path().join("fresh");
    assert!(sweep(&g, &fresh, &[]).status.success());
    assert_eq!(rows(&out), rows(&fresh));
}

/// Point files of an earlier optimiser (their fingerprint has no `solver`,
/// or another one) or of an earlier kernel are not continued by this one: the
/// same inputs and seed would give other optima, and the folder would mix them.
#[test]
fn resume_refuses_points_of_another_optimiser() {
    use ecocam::sweep::{integrity, Row};
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let out = d.path().join("o");
    assert!(sweep(&f, &out, &[]).status.success());
    let file = out.join("points/000000.json");
    let mut r: Row = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(r.fingerprint.as_ref().unwrap().solver.as_deref(), Some(ecocam::opt::SOLVER));
    // As an earlier version wrote it: no solver field, a valid checksum.
    r.fingerprint.as_mut().unwrap().solver = None;
    r.checksum = Some(integrity::row_checksum(&r));
    let text = serde_json::to_string_pretty(&r).unwrap();
    assert!(!text.contains("\"solver\""));
    std::fs::write(&file, text).unwrap();
    let o = sweep(&f, &out, &["--resume"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("the optimiser differs") && e.contains("none recorded"), "{e}");
    // Points of the kernel before its compensated sums (other bits): refused.
    let mut r: Row = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let fp = r.fingerprint.as_mut().unwrap();
    fp.solver = Some(ecocam::opt::SOLVER.into());
    assert_eq!(fp.arith, format!("f32 fused, kernel {}", ecocam::sim::batch::KERNEL_REVISION));
    fp.arith = "f32 fused".into();
    r.checksum = Some(integrity::row_checksum(&r));
    std::fs::write(&file, serde_json::to_string_pretty(&r).unwrap()).unwrap();
    let o = sweep(&f, &out, &["--resume"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("the arithmetic differs (found f32 fused, this run has f32 fused, kernel 2)"), "{e}");
    // A simulate sweep records no optimiser, and resumes.
    let s = d.path().join("s.toml");
    std::fs::write(&s, "name = \"s\"\naction = \"simulate\"\n[axes]\nrpm = [300.0, 600.0]\n").unwrap();
    let so = d.path().join("so");
    assert!(sweep(&s, &so, &[]).status.success());
    let whole = rows(&so);
    assert!(!std::fs::read_to_string(so.join("points/000000.json")).unwrap().contains("\"solver\""));
    std::fs::remove_file(so.join("points/000001.json")).unwrap();
    let o = sweep(&s, &so, &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows(&so), whole);
}

#[test]
fn altered_point_or_law_files_are_refused_on_resume() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let out = d.path().join("o");
    assert!(sweep(&f, &out, &[]).status.success());
    // A deleted law file.
    let law = out.join("laws/000002-cubic.toml");
    let text = std::fs::read_to_string(&law).unwrap();
    std::fs::remove_file(&law).unwrap();
    let e = String::from_utf8_lossy(&sweep(&f, &out, &["--resume"]).stderr).to_string();
    assert!(e.contains("000002.json") && e.contains("missing"), "{e}");
    // An edited law file.
    std::fs::write(&law, text.replace("free_points_deg", "# edited\nfree_points_deg")).unwrap();
    let e = String::from_utf8_lossy(&sweep(&f, &out, &["--resume"]).stderr).to_string();
    assert!(e.contains("000002-cubic.toml") && e.contains("edited"), "{e}");
    std::fs::write(&law, &text).unwrap();
    // An edited point file.
    let p = out.join("points/000003.json");
    let t = std::fs::read_to_string(&p).unwrap();
    let energy = t.lines().find(|l| l.contains("\"energy_j\"")).unwrap().to_string();
    std::fs::write(&p, t.replace(&energy, "  \"energy_j\": 1.0,")).unwrap();
    let o = sweep(&f, &out, &["--resume"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(e.contains("000003.json") && e.contains("checksum"), "{e}");
    std::fs::write(&p, &t).unwrap();
    assert!(sweep(&f, &out, &["--resume"]).status.success());
}

#[test]
fn a_second_writer_fails_naming_the_holder_and_a_stale_lock_is_taken_over() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let out = d.path().join("o");
    std::fs::create_dir_all(&out).unwrap();
    // A live ecocam holds the lock: a child ecocam process that waits on stdin.
    let mut holder =
        ecocam().arg("sweep").arg(&f).arg("--out").arg(&out).args(["--quiet"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let lock = out.join(".lock-all");
    let t0 = std::time::Instant::now();
    while !lock.exists() && t0.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let o = sweep(&f, &out, &["--resume"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains(&format!("pid {}", holder.id())) && e.contains("another ecocam"), "{e}");
    holder.kill().unwrap();
    holder.wait().unwrap();
    // kill -9 left the holder's pid behind (the kernel released its lock):
    // the next run takes it and says so.
    assert_eq!(std::fs::read_to_string(&lock).unwrap().trim(), holder.id().to_string());
    let o = sweep(&f, &out, &["--resume"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("stale lock"), "{e}");
    assert_eq!(std::fs::read_to_string(&lock).unwrap(), "", "released at the end (the file stays, emptied)");
}

#[test]
fn a_sweep_name_is_a_plain_word_inside_the_output_folder() {
    let d = tempfile::tempdir().unwrap();
    for name in ["../x", "/tmp/x", "a/b", "..", "", "my map", "tab\tname", "naïve", "a;b"] {
        let f = d.path().join("n.toml");
        std::fs::write(&f, format!("name = {name:?}\naction = \"simulate\"\n[axes]\nrpm = [300.0]\n")).unwrap();
        let o = ecocam().arg("sweep").arg(&f).current_dir(d.path()).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {e}");
        assert!(e.contains("name") && e.contains("out/<name>"), "{name}: {e}");
    }
}

#[test]
fn merge_refuses_shards_of_different_runs() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let g = tiny_with(d.path(), "seed.toml", "seed = 3", "seed = 4");
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    assert!(sweep(&f, &a, &["--shard", "1/2"]).status.success());
    assert!(sweep(&g, &b, &["--shard", "2/2"]).status.success());
    let m = ecocam().args(["merge", "--sweep"]).arg(&f).arg(&a).arg(&b).output().unwrap();
    let e = String::from_utf8_lossy(&m.stderr);
    assert_eq!(m.status.code(), Some(2), "{e}");
    assert!(e.contains("the seed") && e.contains("does not belong"), "{e}");
}

#[test]
fn infeasible_points_are_kept_with_the_reason() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "[limits]\ntorque_nm = 30.0\n");
    let out = d.path().join("o");
    assert!(sweep(&f, &out, &[]).status.success());
    let r = rows(&out);
    assert_eq!(r.len(), 4);
    let bad: Vec<_> = r.iter().filter(|x| x["feasible"] == false).collect();
    assert!(!bad.is_empty(), "600 rpm, 100° needs more than 30 N m");
    for x in bad {
        assert!(x["reason"].as_str().unwrap().contains("peak torque"), "{x}");
    }
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5);
    assert!(out.join("saving_map.svg").exists() && out.join("energy_vs_speed.svg").exists());
    // The curves' points carry markers and tooltips; ticks are round.
    let svg = std::fs::read_to_string(out.join("energy_vs_speed.svg")).unwrap();
    assert!(svg.contains("<circle") && svg.contains("<title>3-4-5: master speed [rpm] 300"), "{svg}");
    let map = std::fs::read_to_string(out.join("saving_map.svg")).unwrap();
    assert_eq!(map.matches("<title>").count(), 4, "a tooltip per cell");
    assert!(map.contains("<title>600 rpm, stroke 100°: infeasible: peak torque"), "{map}");
}

#[test]
fn bad_sweep_files_are_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    let cases = [
        ("name = \"x\"\naction = \"optimize\"\n[axes]\nrpm = [100.0]\nspeed = [1.0]\n", "unknown field `speed`"),
        ("name = \"x\"\naction = \"tune\"\n[axes]\n", "tune"),
        ("name = \"x\"\naction = \"simulate\"\n[axes]\nrpm = [0.0]\n", "axes.rpm: value 0 must be a finite number > 0"),
        ("name = \"x\"\naction = \"simulate\"\n[axes]\nrpm = []\n", "at least one value"),
        ("name = \"x\"\naction = \"simulate\"\n[axes]\nspline = [\"septic\"]\n", "unknown spline `septic`"),
        ("name = \"x\"\naction = \"simulate\"\n[axes]\nintervals = [3]\n", "axes.intervals: value 3"),
        ("action = \"simulate\"\n[axes]\n", "missing field `name`"),
        ("name = \"x\"\naction = \"simulate\"\nmachine = \"nope.toml\"\n[axes]\n", "nope.toml"),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let f = d.path().join(format!("s{i}.toml"));
        std::fs::write(&f, text).unwrap();
        let o = sweep(&f, &d.path().join(format!("o{i}")), &[]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code() == Some(2) || o.status.code() == Some(1), "{text}: {e}");
        assert!(e.contains(needle), "{text}: `{needle}` not in {e}");
        assert!(!e.contains("panicked"));
    }
    let o = sweep(&tiny(d.path(), ""), &d.path().join("z"), &["--shard", "3/2"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn shipped_sweep_files_load() {
    use ecocam::sweep::Sweep;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps");
    let n = |f: &str| Sweep::from_file(&root.join(f)).unwrap().points().len();
    assert_eq!(n("reference.toml"), 2);
    assert_eq!(n("speeds.toml"), 10);
    assert_eq!(n("strokes.toml"), 8);
    assert_eq!(n("map.toml"), 100);
    assert_eq!(n("tiny.toml"), 4);
}

/// One folder, one run: the first writer fixes the folder's identity (its
/// fingerprint and points); a writer of another run is refused before it
/// writes a point, with or without --resume, whichever shard, one after the
/// other or at the same time; shards of one run share a folder.
#[test]
fn a_folder_holds_one_run_whoever_writes_it_and_whenever() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let g = tiny_with(d.path(), "seed.toml", "seed = 3", "seed = 4");
    let h = tiny_with(d.path(), "axes.toml", "rpm = [300.0, 600.0]", "rpm = [300.0, 900.0]");
    let shared = d.path().join("shared");
    assert!(sweep(&f, &shared, &["--shard", "1/2"]).status.success());
    let ident = std::fs::read_to_string(shared.join("run.json")).unwrap();
    let points_before = std::fs::read_dir(shared.join("points")).unwrap().count();
    for (file, args, why) in [
        (&g, vec!["--shard", "2/2"], "the seed differs"),
        (&g, vec!["--shard", "2/2", "--resume"], "the seed differs"),
        (&g, vec!["--shard", "2/2", "--resume", "--recompute"], "the seed differs"),
        (&g, vec![], "the seed differs"),
        (&h, vec!["--shard", "2/2"], "points"),
    ] {
        let o = sweep(file, &shared, &args);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains("holds another run") && e.contains(why) && e.contains("sweep.toml"), "{args:?}: {e}");
    }
    // Nothing was written: the folder's identity, sweep file and points are the first run's.
    assert_eq!(std::fs::read_to_string(shared.join("run.json")).unwrap(), ident);
    assert!(std::fs::read_to_string(shared.join("sweep.toml")).unwrap().contains("seed = 3"));
    assert_eq!(std::fs::read_dir(shared.join("points")).unwrap().count(), points_before);
    // The run's other shard joins it; the folder then merges to the whole run.
    assert!(sweep(&f, &shared, &["--shard", "2/2"]).status.success());
    let whole = d.path().join("whole");
    assert!(sweep(&f, &whole, &[]).status.success());
    let merged = d.path().join("merged");
    let m = ecocam().args(["merge", "--sweep"]).arg(&f).arg(&shared).arg("--out").arg(&merged).output().unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    assert_eq!(rows(&merged), rows(&whole));
    // A merge into a folder of another run is refused.
    let other = d.path().join("other");
    assert!(sweep(&g, &other, &["--shard", "1/2"]).status.success());
    let m = ecocam().args(["merge", "--sweep"]).arg(&f).arg(&shared).arg("--out").arg(&other).output().unwrap();
    let e = String::from_utf8_lossy(&m.stderr);
    assert_eq!(m.status.code(), Some(2), "{e}");
    assert!(e.contains("holds another run") && e.contains("the seed differs"), "{e}");
    // At the same time: a whole-folder run holds the folder; a shard of the
    // same run and a shard of another run are refused while it runs.
    let slow = tiny_with(d.path(), "slow.toml", "budget = 256", "budget = 20000");
    let busy = d.path().join("busy");
    let mut holder = ecocam()
        .arg("sweep")
        .arg(&slow)
        .arg("--out")
        .arg(&busy)
        .args(["--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !(busy.join(".lock-all").exists() && busy.join("run.json").exists()) && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let o = sweep(&slow, &busy, &["--shard", "2/2"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("a whole-folder run") && e.contains(&format!("pid {}", holder.id())) && e.contains("shard 2/2"), "{e}");
    let o = sweep(&g, &busy, &["--shard", "1/2"]);
    assert_eq!(o.status.code(), Some(2));
    holder.kill().unwrap();
    holder.wait().unwrap();
}

/// A plot over an axis of one value would be an empty frame: none is drawn,
/// and the run's summary lists only the files written.
#[test]
fn no_plot_is_drawn_over_an_axis_of_one_value() {
    let d = tempfile::tempdir().unwrap();
    for (axes, map, speed) in
        [("rpm = [500.0]", false, false), ("rpm = [500.0]\nstroke_deg = [60.0, 100.0]", true, false), ("rpm = [300.0, 500.0]", true, true)]
    {
        let f = d.path().join("s.toml");
        std::fs::write(&f, format!("name = \"one\"\naction = \"simulate\"\n[axes]\n{axes}\n")).unwrap();
        let out = d.path().join(format!("o{}", axes.len()));
        let o = sweep(&f, &out, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!((out.join("saving_map.svg").exists(), out.join("energy_vs_speed.svg").exists()), (map, speed), "{axes}");
        assert!(out.join("results.csv").exists());
    }
}

/// Two runs of different seeds started at the same moment into one new
/// folder: the folder lock lets one fix the identity, the other is refused.
#[test]
fn two_runs_started_together_into_one_folder_leave_one_run() {
    let d = tempfile::tempdir().unwrap();
    let f = tiny(d.path(), "");
    let g = tiny_with(d.path(), "seed.toml", "seed = 3", "seed = 4");
    let out = d.path().join("both");
    let spawn = |file: &Path, shard: &str| {
        ecocam()
            .arg("sweep")
            .arg(file)
            .arg("--out")
            .arg(&out)
            .args(["--quiet", "--shard", shard])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(&f, "1/2"), spawn(&g, "2/2"));
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    let codes = (a.status.code(), b.status.code());
    assert!(
        codes == (Some(0), Some(2)) || codes == (Some(2), Some(0)),
        "{codes:?}: {} / {}",
        String::from_utf8_lossy(&a.stderr),
        String::from_utf8_lossy(&b.stderr)
    );
    let loser = if codes.0 == Some(2) { &a } else { &b };
    let e = String::from_utf8_lossy(&loser.stderr);
    assert!(e.contains("holds another run") && e.contains("the seed differs"), "{e}");
    // Every point file in the folder belongs to the winner's seed.
    let seed = if codes.0 == Some(0) { 3 } else { 4 };
    for p in std::fs::read_dir(out.join("points")).unwrap() {
        let r: ecocam::sweep::Row = serde_json::from_str(&std::fs::read_to_string(p.unwrap().path()).unwrap()).unwrap();
        assert_eq!(r.fingerprint.unwrap().seed, seed);
    }
}
