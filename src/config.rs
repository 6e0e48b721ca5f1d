//! Shared helpers for the TOML input files (machine, profile, sweep): parse with
//! serde, then check every value with an error that names file, line, field,
//! value and rule. Quantities may be given in SI or in a named human unit
//! (`ld_mh`, `capacitance_uf`, ...): exactly one spelling per quantity.

use crate::error::{Error, Result};
use serde::de::DeserializeOwned;
use toml::Spanned;

/// A numeric field as read from a file, with its position.
pub type Num = Option<Spanned<f64>>;
/// Optional integer value of a file, with its place in the file.
pub type Int = Option<Spanned<i64>>;

/// The text of one input file and its name for messages.
#[derive(Clone, Copy)]
pub struct Source<'a> {
    /// File name for messages.
    pub file: &'a str,
    /// Its text.
    pub text: &'a str,
}

/// What a value must satisfy.
#[derive(Clone, Copy, Debug)]
pub enum Rule {
    /// Finite (not NaN or infinite).
    Finite,
    /// Finite and > 0.
    Positive,
    /// Finite and ≥ 0.
    NonNegative,
    /// Closed interval.
    Range(f64, f64),
}

/// A number for a message: plain when short, in exponent form when it would
/// print more than a few digits (1e300 is not 301 characters).
pub fn short_num(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e7 || v.abs() < 1e-4) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

impl Rule {
    fn violation(self, v: f64) -> Option<String> {
        if !v.is_finite() {
            return Some("must be a finite number".into());
        }
        match self {
            Rule::Finite => None,
            Rule::Positive if v <= 0.0 => Some("must be > 0".into()),
            Rule::NonNegative if v < 0.0 => Some("must be >= 0".into()),
            Rule::Range(lo, hi) if v < lo || v > hi => Some(format!("must lie in [{}, {}]", short_num(lo), short_num(hi))),
            _ => None,
        }
    }
}

impl<'a> Source<'a> {
    /// Parse the whole file into `T`; syntax, unknown and missing fields come
    /// back with the file name, line and column.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T> {
        toml::from_str(self.text).map_err(|e| {
            let pos = e
                .span()
                .map(|s| {
                    let (l, c) = self.line_col(s.start);
                    format!(":{l}:{c}")
                })
                .unwrap_or_default();
            let msg = e.message().trim_end();
            Error::input(format!("{}{pos}: {msg}", self.file))
        })
    }

    /// 1-based line and column of a byte offset.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let before = &self.text[..offset.min(self.text.len())];
        let line = before.matches('\n').count() + 1;
        let col = before.rsplit('\n').next().map_or(0, |s| s.chars().count()) + 1;
        (line, col)
    }

    fn at(&self, span: std::ops::Range<usize>) -> String {
        let (l, c) = self.line_col(span.start);
        format!("{}:{l}:{c}", self.file)
    }

    /// An error about a field whose position is known.
    pub fn err_at(&self, span: std::ops::Range<usize>, field: &str, msg: impl std::fmt::Display) -> Error {
        Error::input(format!("{}: {field}: {msg}", self.at(span)))
    }

    /// An error about a field (or section) without a position.
    pub fn err(&self, field: &str, msg: impl std::fmt::Display) -> Error {
        Error::input(format!("{}: {field}: {msg}", self.file))
    }

    /// Resolve a quantity that may be spelled in several units: `spellings` are
    /// (key, value, factor to SI). Exactly one must be present unless `default`.
    pub fn quantity(&self, section: &str, spellings: &[(&str, &Num, f64)], rule: Rule, default: Option<f64>) -> Result<f64> {
        let given: Vec<_> = spellings.iter().filter(|(_, v, _)| v.is_some()).collect();
        match given.len() {
            0 => default.ok_or_else(|| {
                let keys: Vec<_> = spellings.iter().map(|(k, _, _)| format!("`{k}`")).collect();
                self.err(section, format!("missing field: give one of {}", keys.join(", ")))
            }),
            1 => {
                let (key, v, factor) = given[0];
                let v = v.as_ref().unwrap();
                let field = format!("{section}.{key}");
                if let Some(why) = rule.violation(*v.get_ref()) {
                    return Err(self.err_at(v.span(), &field, format!("value {} {why}", short_num(*v.get_ref()))));
                }
                let si = v.get_ref() * factor;
                if let Some(why) = rule.violation(si) {
                    return Err(self.err_at(v.span(), &field, format!("value {} {why}", short_num(*v.get_ref()))));
                }
                Ok(si)
            }
            _ => {
                let keys: Vec<_> = given.iter().map(|(k, _, _)| format!("`{k}`")).collect();
                Err(self.err(section, format!("the same quantity is given twice ({}): keep one", keys.join(" and "))))
            }
        }
    }

    /// A quantity with a single spelling.
    pub fn num(&self, section: &str, key: &str, v: &Num, rule: Rule, default: Option<f64>) -> Result<f64> {
        self.quantity(section, &[(key, v, 1.0)], rule, default)
    }

    /// An integer count in `[lo, hi]`.
    pub fn int(&self, section: &str, key: &str, v: &Int, lo: i64, hi: i64, default: Option<i64>) -> Result<i64> {
        match v {
            None => default.ok_or_else(|| self.err(section, format!("missing field `{key}`"))),
            Some(s) => {
                let x = *s.get_ref();
                if x < lo || x > hi {
                    Err(self.err_at(s.span(), &format!("{section}.{key}"), format!("value {x} must be an integer in [{lo}, {hi}]")))
                } else {
                    Ok(x)
                }
            }
        }
    }
}

/// Read a file for one of the loaders, mapping I/O errors.
pub fn read(path: &std::path::Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // An input of this run is never one of its outputs (`files::destination`).
    crate::files::register_input(path);
    if let Some(at) = bytes.iter().position(|b| *b == 0) {
        let line = bytes[..at].iter().filter(|b| **b == b'\n').count() + 1;
        return Err(Error::input(format!(
            "{}: a NUL byte at byte offset {at} (line {line}): not a text file; ecocam reads TOML and CSV text",
            path.display()
        )));
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..at].iter().filter(|b| **b == b'\n').count() + 1;
        Error::input(format!(
            "{}: not UTF-8 text: invalid byte 0x{:02x} at byte offset {at} (line {line}); save the file as UTF-8",
            path.display(),
            e.as_bytes()[at]
        ))
    })?;
    // A byte-order mark (editors on Windows write one) is not content.
    Ok(text.strip_prefix('\u{feff}').map(str::to_string).unwrap_or(text))
}
