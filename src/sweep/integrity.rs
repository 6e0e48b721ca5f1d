//! What proves that the parts of a sweep folder belong to one run: the
//! fingerprint of everything that determines a point, checksums of each point
//! file's content and of the law file it names, the lock that keeps a second
//! writer out, and the rule that keeps a sweep's output inside `out/`.

use super::{Action, Row, Sweep};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// Hex SHA-256 of a text.
pub fn sha256(text: &str) -> String {
    hex(&Sha256::digest(text.as_bytes()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Everything that determines a point's result besides its axis values (which
/// its `key` holds). Machine, profile and limits enter as hashes of their full
/// f64 description (`{:?}` prints the shortest exact decimal of every number).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fingerprint {
    /// SHA-256 of the machine.
    pub machine: String,
    /// SHA-256 of the base profile.
    pub profile: String,
    /// `simulate` or `optimize`.
    pub action: Action,
    /// The sweep's seed.
    pub seed: u64,
    /// CMA-ES evaluations per point.
    pub budget: usize,
    /// SHA-256 of the limits.
    pub limits: String,
    /// The arithmetic of the evaluations: `f64 reference`, or the f32 batch's
    /// `fused`/`unfused` fma, `+ftz` when denormals are flushed, and its
    /// `kernel` revision (`sim::batch::KERNEL_REVISION`).
    pub arith: String,
    /// The program version that computed it.
    pub version: String,
    /// The chain (`ChainSpec::describe`); absent for cold sweeps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chain: Option<String>,
    /// The optimiser's revision (`opt::SOLVER`), for `optimize` sweeps: an
    /// optimiser that finds other optima must not continue another's folder.
    /// Absent for `simulate` sweeps (and in folders of versions before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<String>,
}

impl Fingerprint {
    /// The fingerprint of a sweep's points run in arithmetic `arith`.
    pub fn of(sw: &Sweep, arith: &str) -> Fingerprint {
        Fingerprint {
            // A design sweep's machines too (catalogue entries, rewritten keys).
            machine: sha256(&match &sw.multi {
                Some(m) => format!("{m:?}{:?}", sw.design_multis),
                None if sw.design_machines.is_empty() => format!("{:?}", sw.machine),
                None => format!("{:?}{:?}", sw.machine, sw.design_machines),
            }),
            profile: sha256(&format!("{:?}", sw.profile)),
            action: sw.action,
            seed: sw.seed,
            budget: sw.budget,
            limits: sha256(&format!("{:?}", sw.limits)),
            arith: if sw.action == Action::Simulate { "f64 reference".into() } else { arith.to_string() },
            version: env!("CARGO_PKG_VERSION").to_string(),
            chain: sw.chain.as_ref().map(|c| c.describe()),
            solver: (sw.action == Action::Optimize).then(|| crate::opt::SOLVER.to_string()),
        }
    }

    /// The first field in which `self` (found) differs from `want`, in words.
    pub fn differs(&self, want: &Fingerprint) -> Option<String> {
        let fields = [
            ("the machine", short(&self.machine), short(&want.machine)),
            ("the profile", short(&self.profile), short(&want.profile)),
            ("the action", format!("{:?}", self.action), format!("{:?}", want.action)),
            ("the seed", self.seed.to_string(), want.seed.to_string()),
            ("the budget", self.budget.to_string(), want.budget.to_string()),
            ("the limits", short(&self.limits), short(&want.limits)),
            ("the arithmetic", self.arith.clone(), want.arith.clone()),
            ("the program version", self.version.clone(), want.version.clone()),
            ("the chain", self.chain.clone().unwrap_or_else(|| "none".into()), want.chain.clone().unwrap_or_else(|| "none".into())),
            // Absent on both sides (simulate sweeps) is equal.
            ("the optimiser", solver_label(&self.solver), solver_label(&want.solver)),
        ];
        fields.into_iter().find(|(_, a, b)| a != b).map(|(name, a, b)| format!("{name} differs (found {a}, this run has {b})"))
    }
}

fn solver_label(s: &Option<String>) -> String {
    s.clone().unwrap_or_else(|| "none recorded (an earlier version, or a simulate sweep)".into())
}

fn short(h: &str) -> String {
    format!("sha256 {}…", &h[..h.len().min(12)])
}

/// The checksum of a row's content: all of it but its timing and the checksum itself.
pub fn row_checksum(r: &Row) -> String {
    let mut c = r.clone();
    c.seconds = 0.0;
    c.checksum = None;
    sha256(&serde_json::to_string(&c).expect("rows serialise"))
}

/// Check a point file's own checksum and its law file's; `what` names the file.
pub fn verify_row(r: &Row, dir: &Path, what: &Path) -> Result<()> {
    match &r.checksum {
        None => {
            return Err(Error::input(format!(
                "{}: has no checksum (written by an older ecocam): rerun the point or the sweep",
                what.display()
            )))
        }
        Some(c) if *c != row_checksum(r) => {
            return Err(Error::input(format!(
                "{}: its content does not match its checksum: the file was edited or corrupted",
                what.display()
            )))
        }
        Some(_) => {}
    }
    let files =
        r.law_file.iter().map(|l| (l, r.law_checksum.as_deref())).chain(r.axis_laws.iter().map(|a| (&a.file, Some(a.checksum.as_str()))));
    for (l, sum) in files {
        let p = dir.join(l);
        let text = std::fs::read_to_string(&p)
            .map_err(|_| Error::input(format!("{}: names the law file {}, which is missing or unreadable", what.display(), p.display())))?;
        if sum != Some(sha256(&text).as_str()) {
            return Err(Error::input(format!(
                "{}: the law file {} does not match the point's checksum: it was edited or replaced",
                what.display(),
                p.display()
            )));
        }
    }
    Ok(())
}

/// A sweep's `name`: it becomes the folder `out/<name>` and a word in
/// scripts, so ASCII letters, digits, `-`, `_` and `.` only, not `.` or `..`.
pub fn validate_name(file: &str, name: &str) -> Result<()> {
    let bad = name.is_empty() || name == "." || name == ".." || !name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
    if bad {
        return Err(Error::input(format!(
            "{file}: name = {name:?}: a sweep's name becomes the folder out/<name>: use letters, digits, '-', '_' or '.', without separators or '..'"
        )));
    }
    Ok(())
}

/// The identity of a sweep folder, `run.json`: the fingerprint of its run and
/// a digest of its points (their keys, in order), fixed by the first writer.
/// Every later writer (resume or not, any shard, a merge) must match it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identity {
    /// The run's fingerprint.
    pub fingerprint: Fingerprint,
    /// How many points the sweep has.
    pub points: usize,
    /// SHA-256 of the points' keys, one per line, in index order.
    pub points_sha256: String,
}

/// The file that holds a folder's `Identity`.
pub const IDENTITY_FILE: &str = "run.json";

impl Identity {
    /// The identity of `sw`'s run with fingerprint `fingerprint`.
    pub fn of(sw: &Sweep, fingerprint: &Fingerprint) -> Identity {
        // SHA-256 of the keys joined by newlines, one key at a time.
        let mut h = Sha256::new();
        let mut n = 0;
        for p in sw.iter_points() {
            if n > 0 {
                h.update(b"\n");
            }
            h.update(p.key().as_bytes());
            n += 1;
        }
        Identity { fingerprint: fingerprint.clone(), points: n, points_sha256: hex(&h.finalize()) }
    }
}

/// Claim folder `dir` for a run of `sw` with fingerprint `want` as the writer
/// `name` (`all`, `shard-K-of-N` or `merge`). Under a folder-level lock: a
/// whole-folder writer and a shard writer at once are refused; the folder's
/// identity is read and must be this run's, or, where there is none yet
/// (a new folder, or one of a version before identities), every point file
/// already there must belong to this run (unless `recompute`) and the
/// identity and `sweep.toml` are written. Returns the writer's own lock.
pub fn claim(dir: &Path, sw: &Sweep, want: &Fingerprint, name: &str, recompute: bool) -> Result<Lock> {
    // The identity first, outside the lock: hashing 10⁶ keys takes 0.5 s,
    // and an array of shards takes the folder lock one after the other.
    let mine = Identity::of(sw, want);
    let folder = Lock::wait(dir, "folder", std::time::Duration::from_secs(60))?;
    let mut own = Lock::take(dir, name)?;
    let whole = name == "all";
    for (other, pid) in live_locks(dir)? {
        if other == "folder" || other == name {
            continue;
        }
        let clash =
            (whole && other.starts_with("shard-")) || (name.starts_with("shard-") && other == "all") || other == "merge" || name == "merge";
        if clash {
            return Err(Error::input(format!(
                "{}: {} (pid {pid}) is writing this folder; a {} cannot run beside it: wait for it, or use another setting `out`",
                dir.display(),
                describe_writer(&other),
                describe_writer(name)
            )));
        }
    }
    let idf = dir.join(IDENTITY_FILE);
    let refuse = |why: String| {
        Error::input(format!(
            "{}: holds another run ({why}); its sweep file is {}; a folder holds one run: use another setting `out`, or recompute the whole folder as this run (setting `resume` setting `recompute`, without setting `shard`)",
            dir.display(),
            dir.join("sweep.toml").display()
        ))
    };
    match std::fs::read_to_string(&idf) {
        Ok(text) => {
            let found: Identity = serde_json::from_str(&text).map_err(|e| {
                Error::input(format!(
                    "{}: not a sweep folder's identity ({e}); remove the folder or use another setting `out`",
                    idf.display()
                ))
            })?;
            let why = found.fingerprint.differs(want).or_else(|| {
                (found.points != mine.points || found.points_sha256 != mine.points_sha256).then(|| {
                    format!(
                        "its axes make {} points (sha256 {}…), this sweep's {} (sha256 {}…)",
                        found.points,
                        &found.points_sha256[..12],
                        mine.points,
                        &mine.points_sha256[..12]
                    )
                })
            });
            if let Some(why) = why {
                // Only a whole-folder run that recomputes every point may make
                // the folder its own, and only while nobody else writes it.
                if !(recompute && whole && live_locks(dir)?.iter().all(|(n, _)| n == "folder" || n == name)) {
                    return Err(refuse(why));
                }
                crate::report::write_file(&dir.join("sweep.toml"), &sw.text)?;
                crate::report::write_file(&idf, &serde_json::to_string_pretty(&mine).expect("json"))?;
                let n =
                    format!("{}: held another run ({why}); setting `recompute` makes it this run's, every point recomputed", dir.display());
                own.notice = Some(own.notice.take().map_or(n.clone(), |o| format!("{o}; {n}")));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            // Outputs without points and without an identity are another run's
            // leftovers: refused, or removed (each named) by a whole run that
            // recomputes the folder.
            let points = point_fingerprints(dir)?;
            let stray = if points.is_empty() { leftovers(dir)? } else { vec![] };
            if !stray.is_empty() {
                let names: Vec<String> = stray.iter().take(6).map(|p| p.strip_prefix(dir).unwrap_or(p).display().to_string()).collect();
                let more = if stray.len() > 6 { format!(" and {} more", stray.len() - 6) } else { String::new() };
                if !(recompute && whole) {
                    return Err(Error::input(format!(
                        "{}: holds ecocam output ({}{more}) but no run identity ({IDENTITY_FILE}) and no points: another run's leftovers; remove them, use another setting `out`, or pass setting `resume` setting `recompute` (a whole run, without setting `shard`) to remove them and recompute every point",
                        dir.display(),
                        names.join(", ")
                    )));
                }
                for p in &stray {
                    let r = if p.is_dir() { std::fs::remove_dir_all(p) } else { std::fs::remove_file(p) };
                    r.map_err(|e| Error::io(p, e))?;
                }
                let n = format!("{}: removed another run's leftovers without an identity: {}{more}", dir.display(), names.join(", "));
                own.notice = Some(own.notice.take().map_or(n.clone(), |o| format!("{o}; {n}")));
            }
            if !recompute {
                for (f, fp) in points {
                    match fp {
                        Some(fp) => {
                            if let Some(why) = fp.differs(want) {
                                return Err(refuse(format!("{}: {why}", f.display())));
                            }
                        }
                        None => return Err(refuse(format!("{} has no fingerprint", f.display()))),
                    }
                }
            }
            crate::report::write_file(&dir.join("sweep.toml"), &sw.text)?;
            crate::report::write_file(&idf, &serde_json::to_string_pretty(&mine).expect("json"))?;
        }
        Err(e) => return Err(Error::io(&idf, e)),
    }
    drop(folder);
    Ok(own)
}

fn describe_writer(name: &str) -> String {
    match name {
        "all" => "a whole-folder run".into(),
        "merge" => "a merge".into(),
        s => match s.strip_prefix("shard-").and_then(|r| r.split_once("-of-")) {
            Some((k, n)) => format!("shard {k}/{n}"),
            None => s.to_string(),
        },
    }
}

/// The locks of `dir` whose process still runs, other than this process's.
fn live_locks(dir: &Path) -> Result<Vec<(String, u32)>> {
    let mut out = vec![];
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?.flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        let Some(name) = n.strip_prefix(".lock-") else { continue };
        if let Some(p) = holder(&e.path())? {
            out.push((name.to_string(), p));
        }
    }
    out.sort();
    Ok(out)
}

/// The fingerprints of the point files under `dir/points` (`None` where a
/// file has none or is not a point result).
fn point_fingerprints(dir: &Path) -> Result<Vec<(PathBuf, Option<Fingerprint>)>> {
    let pd = dir.join("points");
    let Ok(rd) = std::fs::read_dir(&pd) else { return Ok(vec![]) };
    let mut files: Vec<PathBuf> = rd.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
    files.sort();
    Ok(files
        .into_iter()
        .map(|f| {
            let fp = std::fs::read_to_string(&f).ok().and_then(|t| serde_json::from_str::<Row>(&t).ok()).and_then(|r| r.fingerprint);
            (f, fp)
        })
        .collect())
}

/// The ecocam outputs in `dir` a run without points can have left: the
/// result files, the plots, `sweep.toml`, and the law files under `laws/`.
fn leftovers(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = vec![];
    let Ok(rd) = std::fs::read_dir(dir) else { return Ok(out) };
    let known: Vec<&str> = super::output::RESULT_FILES
        .iter()
        .chain(&super::output::DESIGN_FILES)
        .chain(&super::output::MACHINE_DESIGN_FILES)
        .copied()
        .chain(["sweep.toml", "results.json"])
        .collect();
    let mut names: Vec<(String, PathBuf)> = rd.flatten().map(|e| (e.file_name().to_string_lossy().into_owned(), e.path())).collect();
    names.sort();
    for (n, p) in names {
        if n == "laws" {
            let mut laws: Vec<PathBuf> = std::fs::read_dir(&p).map_err(|e| Error::io(&p, e))?.flatten().map(|e| e.path()).collect();
            laws.sort();
            out.extend(laws);
        } else if known.contains(&n.as_str()) {
            out.push(p);
        }
    }
    Ok(out)
}

/// An exclusive lock on an output folder for one writer (`all`,
/// `shard-K-of-N`, `merge`, and the short-lived `folder`): a kernel file
/// lock (`flock`) on `.lock-NAME`, which the kernel releases when the process
/// ends however it ends (kill -9 included), so a lock is never stale. The
/// file holds the holder's pid for messages and stays (emptied) when
/// released: unlinking a lock file lets a waiter lock the removed inode while
/// a newcomer locks a new one (two holders). Measured before this design:
/// a create-new lock file and a pid check let two writers in together (3 of
/// 6 runs of `two_runs_started_together_into_one_folder_leave_one_run`).
#[derive(Debug)]
pub struct Lock {
    file: std::fs::File,
    /// Said when the lock was last held by a process that ended without
    /// releasing it (kill -9).
    pub notice: Option<String>,
}

/// What holds the lock file `path`: `Some(pid)` (0 while the holder has not
/// written it yet) when a process holds it, `None` when it is free.
fn holder(path: &Path) -> Result<Option<u32>> {
    let f = match std::fs::OpenOptions::new().read(true).write(true).open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(Error::io(path, e)),
    };
    match f.try_lock() {
        Ok(()) => Ok(None),
        Err(std::fs::TryLockError::WouldBlock) => Ok(Some(read_pid(path).unwrap_or(0))),
        Err(std::fs::TryLockError::Error(e)) => Err(Error::io(path, e)),
    }
}

fn read_pid(path: &Path) -> Option<u32> {
    std::fs::read_to_string(path).ok().and_then(|t| t.trim().parse().ok())
}

impl Lock {
    /// Take the lock `name` in `dir`, or fail at once naming its holder.
    pub fn take(dir: &Path, name: &str) -> Result<Lock> {
        use std::io::{Seek, Write};
        let path = dir.join(format!(".lock-{name}"));
        let mut file =
            std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(|e| Error::io(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                // The holder writes its pid right after it locks: give it a moment.
                let mut pid = read_pid(&path);
                for _ in 0..50 {
                    if pid.is_some() {
                        break;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(10));
                    pid = read_pid(&path);
                }
                return Err(Error::input(format!(
                    "{}: another ecocam ({}) is writing this folder ({}); wait for it, or use another setting `out`",
                    dir.display(),
                    pid.map_or("pid not yet written".to_string(), |p| format!("pid {p}")),
                    path.display()
                )));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
        }
        let me = std::process::id();
        let notice = read_pid(&path).filter(|&p| p != me).map(|p| {
            format!(
                "{}: took over the lock {} of pid {p}, which ended without releasing it (a stale lock of a killed run)",
                dir.display(),
                path.display()
            )
        });
        file.set_len(0)
            .and_then(|_| file.rewind())
            .and_then(|_| file.write_all(format!("{me}\n").as_bytes()))
            .and_then(|_| file.flush())
            .map_err(|e| Error::io(&path, e))?;
        Ok(Lock { file, notice })
    }

    /// Take the lock `name`, waiting up to `patience` while a live process holds it.
    pub fn wait(dir: &Path, name: &str, patience: std::time::Duration) -> Result<Lock> {
        let t0 = std::time::Instant::now();
        loop {
            match Lock::take(dir, name) {
                Err(Error::Input(m)) if t0.elapsed() < patience && m.contains("another ecocam") => {
                    std::thread::sleep(std::time::Duration::from_millis(20))
                }
                r => return r,
            }
        }
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        // Emptied, then released (closing the file releases the flock).
        let _ = self.file.set_len(0);
        let _ = self.file.unlock();
    }
}
