//! One error type for the library: input errors (exit 2), diverged simulations
//! (exit 3) and I/O failures (exit 1). Messages name the file, field, value and rule.

use std::fmt;

/// What went wrong; each kind has its own exit code (`exit_code`).
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// Bad input: a file, field or value that breaks a rule.
    Input(String),
    /// A simulation whose state left the physical range.
    Diverged(String),
    /// Reading or writing a file failed.
    Io(String),
    /// The GPU could not be used (no adapter, device lost, out of memory).
    Device(String),
}

impl Error {
    /// A bad-input error with this message.
    pub fn input(msg: impl Into<String>) -> Self {
        Error::Input(msg.into())
    }
    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, e: std::io::Error) -> Self {
        Error::Io(format!("{}: {e}", path.display()))
    }
    /// The message without its kind.
    pub fn message(&self) -> &str {
        match self {
            Error::Input(m) | Error::Diverged(m) | Error::Io(m) | Error::Device(m) => m,
        }
    }
    /// Process exit code the CLI uses for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input(_) => 2,
            Error::Diverged(_) => 3,
            Error::Io(_) => 1,
            Error::Device(_) => 4,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Input(m) => write!(f, "input error: {m}"),
            Error::Diverged(m) => write!(f, "simulation diverged: {m}"),
            Error::Io(m) => write!(f, "i/o error: {m}"),
            Error::Device(m) => write!(f, "GPU unavailable: {m}"),
        }
    }
}

impl std::error::Error for Error {}

/// Result with the crate's error.
pub type Result<T> = std::result::Result<T, Error>;
