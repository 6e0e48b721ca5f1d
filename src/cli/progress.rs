//! Progress of long stages on stderr: an indicatif bar on a terminal, plain
//! lines (one per stage) otherwise, nothing when quiet.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;

/// A progress bar on a terminal, one line per stage otherwise, nothing when quiet.
pub struct Bar {
    bar: Option<ProgressBar>,
    plain: bool,
    name: String,
    last_stage: Mutex<String>,
}

impl Bar {
    /// A bar named `name`.
    pub fn new(name: &str, quiet: bool) -> Bar {
        let tty = std::io::stderr().is_terminal();
        let bar = (!quiet && tty).then(|| {
            let b = ProgressBar::with_draw_target(Some(1000), ProgressDrawTarget::stderr());
            b.set_style(
                ProgressStyle::with_template("{prefix:>16} {msg:<22} [{bar:30}] {percent:>3}% eta {eta}")
                    .expect("template")
                    .progress_chars("=> "),
            );
            b.set_prefix(name.to_string());
            b
        });
        Bar { bar, plain: !quiet && !tty, name: name.to_string(), last_stage: Mutex::new(String::new()) }
    }

    /// Show the stage and the fraction done (0 to 1).
    pub fn set(&self, stage: &str, fraction: f64) {
        if let Some(b) = &self.bar {
            b.set_message(stage.to_string());
            b.set_position((fraction.clamp(0.0, 1.0) * 1000.0) as u64);
        } else if self.plain {
            let mut last = self.last_stage.lock().expect("progress");
            if *last != stage {
                super::out::diag_line(&format!("{}: {stage}", self.name));
                *last = stage.to_string();
            }
        }
    }

    /// Run `f` (which writes to standard error) with the bar hidden.
    pub fn suspend(&self, f: impl FnOnce()) {
        match &self.bar {
            Some(b) => b.suspend(f),
            None => f(),
        }
    }

    /// Close the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
