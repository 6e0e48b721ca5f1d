//! Where ecocam may write (trust round three, class 1): every writer replaces
//! only a regular file or creates a new one; a FIFO, a folder, a dangling or
//! looping link, an input of the run are refused, before any computation; a
//! link to a regular file is followed and the link kept. No test here points
//! an output at /dev.

mod common;
use common::ecocam;
use std::path::Path;

fn run(args: &[&str]) -> (i32, String, String) {
    let o = ecocam().args(args).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn profile_in(dir: &Path) -> String {
    let p = dir.join("p.toml");
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/optimal-cubic-n12.toml"), &p).unwrap();
    p.to_str().unwrap().to_string()
}

fn export_to(profile: &str, out: &Path) -> (i32, String, String) {
    run(&["export", "--profile", profile, "--format", "points", "--points", "360", "--no-check", "--out", out.to_str().unwrap()])
}

fn mkfifo(p: &Path) {
    let c = std::ffi::CString::new(p.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0, "mkfifo {}", p.display());
}

/// A FIFO, a folder, a dangling link and a loop of links are refused with
/// what they are (exit 2, nothing written), and stay what they were.
#[test]
fn a_writer_replaces_no_fifo_folder_or_broken_link() {
    let d = tempfile::tempdir().unwrap();
    let p = profile_in(d.path());
    let fifo = d.path().join("fifo");
    mkfifo(&fifo);
    std::os::unix::fs::symlink("nowhere", d.path().join("dangling")).unwrap();
    std::os::unix::fs::symlink("loopB", d.path().join("loopA")).unwrap();
    std::os::unix::fs::symlink("loopA", d.path().join("loopB")).unwrap();
    std::fs::create_dir(d.path().join("folder")).unwrap();
    for (name, says) in [
        ("fifo", "is a FIFO (named pipe)"),
        ("folder", "is a folder"),
        ("dangling", "is a link to nowhere, which does not exist"),
        ("loopA", "is a link to loopB, which is part of a loop of links"),
    ] {
        let (code, out, err) = export_to(&p, &d.path().join(name));
        assert_eq!(code, 2, "{name}: {err}");
        assert!(err.contains(says) && err.contains("ecocam replaces only a regular file or writes a new one"), "{name}: {err}");
        assert!(!out.contains("wrote"), "{name}: {out}");
    }
    let ft = std::fs::symlink_metadata(&fifo).unwrap().file_type();
    assert!(std::os::unix::fs::FileTypeExt::is_fifo(&ft), "the FIFO is still a FIFO");
    assert!(std::fs::symlink_metadata(d.path().join("dangling")).unwrap().file_type().is_symlink());
    assert!(!d.path().join("nowhere").exists(), "nothing created behind the dangling link");
    assert!(std::fs::read_dir(d.path()).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().contains(".tmp")), "no temporary left");
}

/// A link to a regular file: the file is replaced, the link stays a link.
#[test]
fn a_link_to_a_regular_file_is_followed_and_kept() {
    let d = tempfile::tempdir().unwrap();
    let p = profile_in(d.path());
    let target = d.path().join("table.csv");
    std::fs::write(&target, "old\n").unwrap();
    let link = d.path().join("link.csv");
    std::os::unix::fs::symlink("table.csv", &link).unwrap();
    let (code, _, err) = export_to(&p, &link);
    assert_eq!(code, 0, "{err}");
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link is kept");
    let text = std::fs::read_to_string(&target).unwrap();
    assert!(text.starts_with("master_deg,slave_deg") && text.lines().count() == 362, "the target holds the table: {}", &text[..40]);
}

/// An output that is one of the run's inputs (the profile, the machine
/// file, or a link to one) is refused naming both, and the input is untouched.
#[test]
fn an_input_of_the_run_is_never_its_output() {
    let d = tempfile::tempdir().unwrap();
    let p = profile_in(d.path());
    let before = std::fs::read(&p).unwrap();
    let (code, _, err) = export_to(&p, Path::new(&p));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains(&format!("{p}: is the input {p} of this run")), "{err}");
    std::os::unix::fs::symlink("p.toml", d.path().join("alias.toml")).unwrap();
    let (code, _, err) = export_to(&p, &d.path().join("alias.toml"));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("which this run reads as its input") && err.contains("p.toml"), "{err}");
    let m = d.path().join("m.toml");
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/machine.toml"), &m).unwrap();
    let mb = std::fs::read(&m).unwrap();
    let (code, _, err) = run(&[
        "export",
        "--machine",
        m.to_str().unwrap(),
        "--profile",
        &p,
        "--format",
        "points",
        "--points",
        "360",
        "--no-check",
        "--out",
        m.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("is the input") && err.contains("m.toml"), "{err}");
    assert_eq!(std::fs::read(&p).unwrap(), before, "the profile is untouched");
    assert_eq!(std::fs::read(&m).unwrap(), mb, "the machine file is untouched");
}

/// A destination that cannot take a file is found before the computation
/// (exit 2, input error, no result printed): a folder under /proc for every
/// user, and a read-only folder for a user whom permissions bind (root
/// writes into a mode-555 folder, so there the run must succeed).
#[test]
fn an_unwritable_destination_is_found_before_the_run() {
    for args in [
        vec!["optimize", "--budget", "64", "--spline", "cubic", "--out", "/proc/self/ecocam-out"],
        vec!["simulate", "--out", "/proc/self/ecocam-out"],
        vec!["export", "--format", "points", "--points", "360", "--out", "/proc/self/x.csv"],
    ] {
        let (code, out, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("cannot write there") && err.contains("nothing computed"), "{args:?}: {err}");
        assert!(out.is_empty(), "{args:?}: nothing reported: {out}");
    }
    let d = tempfile::tempdir().unwrap();
    let ro = d.path().join("ro");
    std::fs::create_dir(&ro).unwrap();
    std::fs::set_permissions(&ro, std::os::unix::fs::PermissionsExt::from_mode(0o555)).unwrap();
    let (code, _, err) = run(&["simulate", "--out", ro.join("sim").to_str().unwrap()]);
    let root = unsafe { libc::geteuid() } == 0;
    if root {
        assert_eq!(code, 0, "root may write into a mode-555 folder: {err}");
        assert!(ro.join("sim/result.json").exists());
    } else {
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("cannot write there"), "{err}");
    }
    std::fs::set_permissions(&ro, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
}

/// A folder output that is a file is refused before the run.
#[test]
fn a_folder_output_that_is_a_file_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = d.path().join("f");
    std::fs::write(&f, "keep").unwrap();
    let (code, _, err) = run(&["simulate", "--out", f.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("is a file, not a folder"), "{err}");
    assert_eq!(std::fs::read_to_string(&f).unwrap(), "keep");
}

/// A closed standard output loses the report: exit 1 with the reason on
/// standard error, as for an unwritable one; `> /dev/null` is a choice and runs.
#[test]
fn a_closed_standard_output_is_an_error_not_a_lost_report() {
    let bin = env!("CARGO_BIN_EXE_ecocam");
    for args in ["simulate", "simulate --json"] {
        let o = std::process::Command::new("sh").arg("-c").arg(format!("exec \"$0\" {args} >&-")).arg(bin).output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{args}");
        assert!(String::from_utf8_lossy(&o.stderr).contains("standard output is closed"), "{args}");
    }
    let o = std::process::Command::new("sh").arg("-c").arg("exec \"$0\" simulate --json > /dev/null").arg(bin).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
}
