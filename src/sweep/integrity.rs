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
    let d = Sha256::digest(text.as_bytes());
    d.iter().map(|b| format!("{b:02x}")).collect()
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
        None => return Err(Error::input(format!("{}: has no checksum (written by an older ecocam): rerun the point or the sweep", what.display()))),
        Some(c) if *c != row_checksum(r) => {
            return Err(Error::input(format!("{}: its content does not match its checksum: the file was edited or corrupted", what.display())))
        }
        Some(_) => {}
    }
    let files = r.law_file.iter().map(|l| (l, r.law_checksum.as_deref())).chain(r.axis_laws.iter().map(|a| (&a.file, Some(a.checksum.as_str()))));
    for (l, sum) in files {
        let p = dir.join(l);
        let text = std::fs::read_to_string(&p).map_err(|_| Error::input(format!("{}: names the law file {}, which is missing or unreadable", what.display(), p.display())))?;
        if sum != Some(sha256(&text).as_str()) {
            return Err(Error::input(format!("{}: the law file {} does not match the point's checksum: it was edited or replaced", what.display(), p.display())));
        }
    }
    Ok(())
}

/// A sweep's `name`: it becomes the folder `out/<name>`, so no absolute path,
/// `..`, separator or control character.
pub fn check_name(file: &str, name: &str) -> Result<()> {
    let bad = name.is_empty() || name == "." || name == ".." || name.contains(['/', '\\']) || name.chars().any(|c| c.is_control()) || Path::new(name).is_absolute();
    if bad {
        return Err(Error::input(format!(
            "{file}: name = {name:?}: a sweep's name becomes the folder out/<name>: use letters, digits, '-', '_' or '.', without separators or '..'"
        )));
    }
    Ok(())
}

/// An exclusive lock on an output folder for one shard: a second writer of the
/// same shard fails at once naming the holder; a lock whose process is gone
/// (kill -9) is taken over, and said so. Removed when dropped.
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
    /// Said when a stale lock was taken over.
    pub notice: Option<String>,
}

impl Lock {
    /// Take the lock `name` in `dir`.
    pub fn take(dir: &Path, name: &str) -> Result<Lock> {
        let path = dir.join(format!(".lock-{name}"));
        let me = std::process::id();
        let mut notice = None;
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    use std::io::Write;
                    f.write_all(format!("{me}\n").as_bytes()).map_err(|e| Error::io(&path, e))?;
                    return Ok(Lock { path, notice });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let text = std::fs::read_to_string(&path).unwrap_or_default();
                    let pid: Option<u32> = text.trim().parse().ok();
                    match pid {
                        Some(p) if alive(p) => {
                            return Err(Error::input(format!(
                                "{}: another ecocam (pid {p}) is writing this folder ({}); wait for it, or use another --out",
                                dir.display(),
                                path.display()
                            )))
                        }
                        _ => {
                            notice = Some(format!(
                                "{}: took over a stale lock of {} (that process is gone)",
                                dir.display(),
                                pid.map_or("an unknown process".to_string(), |p| format!("pid {p}"))
                            ));
                            let _ = std::fs::remove_file(&path);
                        }
                    }
                }
                Err(e) => return Err(Error::io(&path, e)),
            }
        }
        Err(Error::input(format!("{}: could not take the lock {}", dir.display(), path.display())))
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether process `pid` runs ecocam (Linux `/proc`); elsewhere every pid
/// counts as alive, so a stale lock is removed by hand.
fn alive(pid: u32) -> bool {
    let proc = Path::new("/proc");
    if !proc.exists() {
        return true;
    }
    match std::fs::read_to_string(proc.join(pid.to_string()).join("comm")) {
        Ok(comm) => comm.trim().starts_with("ecocam") || pid == std::process::id(),
        Err(_) => false,
    }
}
