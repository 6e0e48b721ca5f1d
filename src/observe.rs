//! What long library calls tell their caller while they run, as argmin's
//! observers do: the stage and how far it is, and notices the user should
//! read. The library prints nothing itself; the command line draws the
//! progress and prints the notices.

/// Receives a long call's progress and notices. Both methods default to
/// doing nothing.
pub trait Observer {
    /// The work is at `stage`, `fraction` (0 to 1) of it done.
    fn progress(&mut self, stage: &str, fraction: f64) {
        let _ = (stage, fraction);
    }
    /// Something the user should know: a fallback taken, a file recomputed,
    /// a stale lock taken over.
    fn notice(&mut self, text: &str) {
        let _ = text;
    }
}

/// Observes nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Quiet;

impl Observer for Quiet {}

/// Collects the notices and drops the progress (tests, callers that report
/// notices at the end).
#[derive(Clone, Debug, Default)]
pub struct Notices(pub Vec<String>);

impl Observer for Notices {
    fn notice(&mut self, text: &str) {
        self.0.push(text.to_string());
    }
}
