//! The command line's output: standard output written fallibly (a full disk
//! or a closed stream is an error, exit 1), diagnostics on standard error
//! written fallibly too (a run's work and exit code never depend on whether
//! its log could be written), and the terminal's observer of long calls.

use super::progress::Bar;
use ecocam::observe::Observer;
use ecocam::{Error, Result};
use std::io::Write;

/// Write `text` to standard output; a closed pipe (`| head`) ends the
/// process quietly, as Unix tools do (SIGPIPE restored in `main`).
pub fn stdout(text: &str) -> Result<()> {
    let mut o = std::io::stdout().lock();
    o.write_all(text.as_bytes()).and_then(|_| o.flush()).map_err(|e| Error::io_on("writing to standard output", e))
}

/// Write a diagnostic line to standard error, ignoring a failure to write it.
pub fn diag_line(text: &str) {
    let mut e = std::io::stderr().lock();
    let _ = e.write_all(text.as_bytes()).and_then(|_| e.write_all(b"\n")).and_then(|_| e.flush());
}

/// `out!(...)`: formatted text to standard output, `?` on failure.
macro_rules! out {
    ($($t:tt)*) => { $crate::cli::out::stdout(&format!($($t)*))? };
}
/// `outln!(...)`: a formatted line to standard output.
macro_rules! outln {
    ($($t:tt)*) => { $crate::cli::out::stdout(&(format!($($t)*) + "\n"))? };
}
/// `diag!(...)`: a formatted line to standard error, never failing.
macro_rules! diag {
    ($($t:tt)*) => { $crate::cli::out::diag_line(&format!($($t)*)) };
}
pub(crate) use {diag, out, outln};

/// Progress on a bar (or plain lines, or nothing when quiet) and notices
/// as `ecocam: …` lines on standard error.
pub struct Term {
    bar: Bar,
}

impl Term {
    /// A bar named `name`; `quiet` draws no progress (notices still show).
    pub fn new(name: &str, quiet: bool) -> Term {
        Term { bar: Bar::new(name, quiet) }
    }
    /// Close the bar.
    pub fn finish(&self) {
        self.bar.finish();
    }
}

impl Observer for Term {
    fn progress(&mut self, stage: &str, fraction: f64) {
        self.bar.set(stage, fraction);
    }
    fn notice(&mut self, text: &str) {
        self.bar.suspend(|| diag_line(&format!("ecocam: {text}")));
    }
}
