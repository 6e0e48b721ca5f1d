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

/// The library names its settings (`setting `rpm` = 5e6: …`); the command
/// line says them as the flags that set them (`--rpm 5e6: …`): every setting
/// `a_b` a library message names is the flag `--a-b`.
pub fn in_flag_words(text: &str) -> String {
    const MARK: &str = "setting `";
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(i) = rest.find(MARK) {
        out.push_str(&rest[..i]);
        let after = &rest[i + MARK.len()..];
        match after.find('`') {
            Some(j) if j > 0 && after[..j].bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_') => {
                out.push_str("--");
                out.push_str(&after[..j].replace('_', "-"));
                rest = &after[j + 1..];
                if let Some(r) = rest.strip_prefix(" = ") {
                    out.push(' ');
                    rest = r;
                }
            }
            _ => {
                out.push_str(MARK);
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// Write a diagnostic line to standard error (settings in flag words),
/// ignoring a failure to write it.
pub fn diag_line(text: &str) {
    let text = in_flag_words(text);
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

#[cfg(test)]
mod tests {
    /// A setting named by the library reads as its flag, with its value.
    #[test]
    fn library_settings_read_as_their_flags() {
        assert_eq!(
            super::in_flag_words("input error: setting `stroke_deg` = 1e9: the stroke must lie in [1, 2]"),
            "input error: --stroke-deg 1e9: the stroke must lie in [1, 2]"
        );
        assert_eq!(super::in_flag_words("use another setting `out`, or setting `resume`"), "use another --out, or --resume");
        assert_eq!(super::in_flag_words("axis `out` of setting `x y`"), "axis `out` of setting `x y`");
    }
}
