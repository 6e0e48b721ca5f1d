//! One error type for the library, each kind with its exit code: input errors
//! (2), diverged simulations and results that break their limits (3), I/O
//! failures (1, keeping the `io::Error` as its source), an unusable GPU (4)
//! and backends that disagree (5). Messages name the file, field, value and
//! rule.

use std::fmt;
use std::sync::Arc;

/// What went wrong; each kind has its own exit code (`exit_code`).
#[derive(Debug, Clone)]
pub enum Error {
    /// Bad input: a file, field or value that breaks a rule.
    Input(String),
    /// A simulation whose state left the physical range.
    Diverged(String),
    /// Reading or writing a file or stream failed: what was being done, and
    /// the I/O error (the `source`).
    Io {
        /// What was being read or written (a path, "standard output").
        what: String,
        /// The operating system's error.
        source: Arc<std::io::Error>,
    },
    /// The GPU could not be used (no adapter, device lost, out of memory).
    Device(String),
    /// A result that cannot count as a success: a law that breaks a limit or
    /// that the machine does not follow, where the command promised one
    /// that holds (exit 3, as a diverged run: neither is a result).
    Infeasible(String),
    /// Traces that do not determine what was asked of them (`identify`,
    /// exit 3: nothing written).
    Undetermined(String),
    /// Two backends gave different bits for the same candidates, or a
    /// start-up check failed (`ecocam doctor`).
    Mismatch(String),
}

impl Error {
    /// A bad-input error with this message.
    pub fn input(msg: impl Into<String>) -> Self {
        Error::Input(msg.into())
    }
    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, e: std::io::Error) -> Self {
        Error::Io { what: path.display().to_string(), source: Arc::new(e) }
    }
    /// An I/O error on something that is not a file (`what`: "writing to standard output").
    pub fn io_on(what: impl Into<String>, e: std::io::Error) -> Self {
        Error::Io { what: what.into(), source: Arc::new(e) }
    }
    /// The message without its kind.
    pub fn message(&self) -> String {
        match self {
            Error::Input(m)
            | Error::Diverged(m)
            | Error::Infeasible(m)
            | Error::Undetermined(m)
            | Error::Device(m)
            | Error::Mismatch(m) => m.clone(),
            Error::Io { what, source } => format!("{what}: {source}"),
        }
    }
    /// Process exit code the CLI uses for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input(_) => 2,
            Error::Diverged(_) | Error::Infeasible(_) | Error::Undetermined(_) => 3,
            Error::Io { .. } => 1,
            Error::Device(_) => 4,
            Error::Mismatch(_) => 5,
        }
    }
}

/// Same kind and same message (an I/O error: the same path and error kind).
impl PartialEq for Error {
    fn eq(&self, o: &Error) -> bool {
        match (self, o) {
            (Error::Io { what: a, source: x }, Error::Io { what: b, source: y }) => {
                a == b && x.kind() == y.kind() && x.to_string() == y.to_string()
            }
            _ => std::mem::discriminant(self) == std::mem::discriminant(o) && self.message() == o.message(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Input(m) => write!(f, "input error: {m}"),
            Error::Diverged(m) => write!(f, "simulation diverged: {m}"),
            Error::Infeasible(m) => write!(f, "not feasible: {m}"),
            Error::Undetermined(m) => write!(f, "not determined: {m}"),
            Error::Io { what, source } => write!(f, "i/o error: {what}: {source}"),
            Error::Device(m) => write!(f, "GPU unavailable: {m}"),
            Error::Mismatch(m) => write!(f, "backends disagree: {m}"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source.as_ref()),
            _ => None,
        }
    }
}

/// Result with the crate's error.
pub type Result<T> = std::result::Result<T, Error>;

#[cfg(test)]
mod tests {
    use super::*;

    /// An I/O error keeps the operating system's error as its source, names
    /// the path, and exits 1; a disagreement between backends exits 5.
    #[test]
    fn io_errors_keep_their_source_and_kinds_keep_their_exit_codes() {
        let e = Error::io(std::path::Path::new("/x/y.toml"), std::io::Error::from(std::io::ErrorKind::NotFound));
        let src = std::error::Error::source(&e).expect("an io source");
        assert_eq!(src.downcast_ref::<std::io::Error>().map(|e| e.kind()), Some(std::io::ErrorKind::NotFound));
        assert!(e.to_string().starts_with("i/o error: /x/y.toml: "), "{e}");
        assert_eq!(e.exit_code(), 1);
        assert_eq!(Error::Mismatch("cpu vs gpu".into()).exit_code(), 5);
        assert_eq!(Error::input("a"), Error::input("a"));
        assert_ne!(Error::input("a"), Error::Diverged("a".into()));
    }
}
