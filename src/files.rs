//! What a run reads and where it may write. Every writer of ecocam goes
//! through `destination`: it replaces only a regular file or creates a new
//! one; a folder, a device, a FIFO or a socket is refused (never written
//! through: a run as root once renamed a temporary file over /dev/null); a
//! symbolic link is followed to the regular file it names and that file is
//! replaced, the link kept, or the link is refused (dangling, looping, or to
//! anything else); and a file this run read as an input is never an output.
//! `ensure_writable_file` and `ensure_writable_folder` run these rules, and a
//! write probe, before a command computes anything, so an unwritable
//! destination costs no computation.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The files this process read as inputs: (device, inode, path as given).
static INPUTS: Mutex<Vec<(u64, u64, PathBuf)>> = Mutex::new(Vec::new());

/// Identity of a file: device and inode (so a link, a `..` or a hard link to
/// an input is the input).
fn identity(m: &std::fs::Metadata) -> (u64, u64) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        (m.dev(), m.ino())
    }
    #[cfg(not(unix))]
    {
        let _ = m;
        (0, 0)
    }
}

/// Record `path` as an input of this run (`config::read` does, for every
/// file a loader reads).
pub fn register_input(path: &Path) {
    if let Ok(m) = std::fs::metadata(path) {
        let id = identity(&m);
        if id != (0, 0) {
            let mut v = INPUTS.lock().unwrap_or_else(|e| e.into_inner());
            if !v.iter().any(|(d, i, _)| (*d, *i) == id) {
                v.push((id.0, id.1, path.to_path_buf()));
            }
        }
    }
}

/// The input of this run that `m` is, if it is one.
fn input_named(m: &std::fs::Metadata) -> Option<PathBuf> {
    let id = identity(m);
    if id == (0, 0) {
        return None;
    }
    INPUTS.lock().unwrap_or_else(|e| e.into_inner()).iter().find(|(d, i, _)| (*d, *i) == id).map(|(_, _, p)| p.clone())
}

/// What a non-regular file is, in words.
fn kind_of(ft: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_char_device() || ft.is_block_device() {
            return "a device";
        }
        if ft.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if ft.is_socket() {
            return "a socket";
        }
    }
    if ft.is_dir() {
        "a folder"
    } else if ft.is_file() {
        "a file"
    } else {
        "not a regular file"
    }
}

/// The rule every refusal names.
const RULE: &str = "ecocam replaces only a regular file or writes a new one";

/// The file a write to `path` replaces or creates: `path` itself, or the
/// regular file a link at `path` names (the link is kept). Refused: a
/// folder, a device, a FIFO, a socket, a dangling or looping link, a link to
/// any of these, and an input of this run.
pub fn destination(path: &Path) -> Result<PathBuf> {
    let refuse = |what: String| Err(Error::input(format!("{}: {what}; {RULE} (choose another output path)", path.display())));
    match std::fs::symlink_metadata(path) {
        // Not there (ENOTDIR: a part of the way is a file, which the folder checks name).
        Err(e) if e.kind() == std::io::ErrorKind::NotFound || e.raw_os_error() == Some(20) => Ok(path.to_path_buf()),
        Err(e) => Err(Error::io(path, e)),
        Ok(m) if m.file_type().is_symlink() => {
            let to = std::fs::read_link(path).map_or("?".into(), |t| t.display().to_string());
            match std::fs::canonicalize(path) {
                Err(e) if e.raw_os_error() == Some(40) => refuse(format!("is a link to {to}, which is part of a loop of links")),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => refuse(format!("is a link to {to}, which does not exist")),
                Err(e) => Err(Error::io(path, e)),
                Ok(target) => {
                    let tm = std::fs::metadata(&target).map_err(|e| Error::io(&target, e))?;
                    if !tm.file_type().is_file() {
                        return refuse(format!("is a link to {}, which is {}", target.display(), kind_of(&tm.file_type())));
                    }
                    if let Some(input) = input_named(&tm) {
                        return refuse(format!("is a link to {}, which this run reads as its input {}", target.display(), input.display()));
                    }
                    Ok(target)
                }
            }
        }
        Ok(m) if m.file_type().is_file() => match input_named(&m) {
            Some(input) => refuse(format!("is the input {} of this run", input.display())),
            None => Ok(path.to_path_buf()),
        },
        Ok(m) => refuse(format!("is {}", kind_of(&m.file_type()))),
    }
}

/// A file can be created in folder `dir` (which exists): a probe file is
/// created and removed, so a read-only file system, a folder without write
/// permission, or one under /proc is found however the run's user is privileged.
fn probe(dir: &Path, shown: &Path) -> Result<()> {
    static SEQ: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let p = dir.join(format!(".ecocam-probe.{}.{n}", std::process::id()));
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&p) {
        Ok(_) => {
            let _ = std::fs::remove_file(&p);
            Ok(())
        }
        Err(e) => Err(Error::input(format!(
            "{}: cannot write there: creating a file in {} failed ({e}); found before the run, nothing computed (choose a writable output path)",
            shown.display(),
            dir.display()
        ))),
    }
}

/// The nearest folder of `path` (itself or an ancestor) that exists, after
/// checking that every existing part of the way is a folder (or a link to one).
pub(crate) fn nearest_existing(path: &Path, shown: &Path) -> Result<PathBuf> {
    for a in path.ancestors() {
        let a = if a.as_os_str().is_empty() { Path::new(".") } else { a };
        match std::fs::symlink_metadata(a) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound || e.raw_os_error() == Some(20) => continue,
            Err(e) => return Err(Error::io(a, e)),
            Ok(m) if m.file_type().is_symlink() => match std::fs::metadata(a) {
                Ok(t) if t.is_dir() => return Ok(a.to_path_buf()),
                Ok(t) => {
                    return Err(Error::input(format!(
                        "{}: {} is a link to {}, not a folder",
                        shown.display(),
                        a.display(),
                        kind_of(&t.file_type())
                    )))
                }
                Err(e) => {
                    let to = std::fs::read_link(a).map_or("?".into(), |t| t.display().to_string());
                    let why = if e.raw_os_error() == Some(40) { "which is part of a loop of links" } else { "which does not exist" };
                    return Err(Error::input(format!("{}: {} is a link to {to}, {why}", shown.display(), a.display())));
                }
            },
            Ok(m) if m.is_dir() => return Ok(a.to_path_buf()),
            Ok(m) => {
                return Err(Error::input(format!("{}: {} is {}, not a folder", shown.display(), a.display(), kind_of(&m.file_type()))))
            }
        }
    }
    Ok(PathBuf::from("."))
}

/// Before the run: a file output at `path` obeys `destination`'s rules and
/// its folder can take a new file.
pub fn ensure_writable_file(path: &Path) -> Result<()> {
    let target = destination(path)?;
    let parent = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let dir = nearest_existing(&parent, path)?;
    probe(&dir, path)
}

/// Before the run: a folder output at `dir` is a folder (or can be made one)
/// that can take new files.
pub fn ensure_writable_folder(dir: &Path) -> Result<()> {
    if let Ok(m) = std::fs::metadata(dir) {
        if !m.is_dir() {
            return Err(Error::input(format!(
                "{}: is {}, not a folder; the output folder must be a folder or a new path",
                dir.display(),
                kind_of(&m.file_type())
            )));
        }
    }
    let at = nearest_existing(dir, dir)?;
    probe(&at, dir)
}
