//! The resolution schedule of an optimisation: which intervals per move,
//! coarse to fine.

use super::Level;
use crate::error::Result;

/// The resolution schedule: which intervals per move, coarse to fine. Each
/// level starts from the previous optimum prolonged exactly, so it can only
/// improve on it; a level must therefore be a multiple of the one before.
#[derive(Clone, Debug, PartialEq)]
pub enum Levels {
    /// Halve `problem.intervals` while it stays even and at least 12, then run
    /// up from there (24 → 12, 24; 48 → 12, 24, 48; 12 → 12; 20 → 20). The default:
    /// a law finer than the paper's is never optimised from scratch.
    Halving,
    /// Exactly these, coarse to fine.
    List(Vec<usize>),
    /// From `problem.intervals`, doubling while a level improves the saving by
    /// at least `min_gain_pct` points, up to `cap` intervals.
    Auto {
        /// Most intervals per move.
        cap: usize,
        /// Least improvement of the saving that earns another doubling [% points].
        min_gain_pct: f64,
    },
}

impl Levels {
    /// `auto`'s defaults: a doubling that gained at least 0.5 points of saving
    /// buys the next one, up to 768 intervals. Measured on the reference case
    /// (cubic, saving against the 3-4-5 law): 12 → 24 +5.40, → 48 +2.59,
    /// → 96 +1.41, → 192 +0.43 points (27.00 → 26.80 J, 6.3 s → 26.7 s for
    /// the level): auto stops there on the gain; the cap does not bind.
    pub const AUTO: Levels = Levels::Auto { cap: 768, min_gain_pct: 0.5 };

    /// Parse `--intervals`: `N`, `N1,N2,…` or `auto`.
    pub fn parse(s: &str) -> Result<(usize, Levels)> {
        let max = crate::law::spline::MAX_INTERVALS;
        let bad = |why: &str| crate::Error::input(format!("setting `intervals` = {s}: {why}"));
        if s.trim() == "auto" {
            return Ok((12, Levels::AUTO));
        }
        let list: Vec<usize> = s
            .split(',')
            .map(|x| x.trim().parse::<usize>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad("expected N, a list N1,N2,… or auto"))?;
        for (i, &n) in list.iter().enumerate() {
            if n <= 3 || n > max {
                return Err(bad(&format!("{n} intervals: needs 3 < n <= {max}")));
            }
            if i > 0 && (n <= list[i - 1] || n % list[i - 1] != 0) {
                return Err(bad(&format!(
                    "{n} follows {}: each level must be a larger multiple of the one before (the coarser optimum is prolonged exactly)",
                    list[i - 1]
                )));
            }
        }
        match list.as_slice() {
            [] => Err(bad("no intervals")),
            [n] => Ok((*n, Levels::Halving)),
            _ => Ok((*list.last().expect("nonempty"), Levels::List(list))),
        }
    }

    /// The intervals of level `level` (0 first), or `None` when the schedule
    /// is done; `done` holds the levels run so far, `saving` maps an energy to
    /// its saving [%].
    pub fn intervals(&self, level: usize, n: usize, done: Option<&[Level]>, saving: &dyn Fn(f64) -> Option<f64>) -> Option<usize> {
        match self {
            Levels::Halving => {
                let mut chain = vec![n];
                while chain[0] % 2 == 0 && chain[0] / 2 >= 12 {
                    chain.insert(0, chain[0] / 2);
                }
                chain.get(level).copied()
            }
            Levels::List(l) => l.get(level).copied(),
            Levels::Auto { cap, min_gain_pct } => {
                if level == 0 {
                    return Some(n);
                }
                auto_next(*cap, *min_gain_pct, done?, saving).ok()
            }
        }
    }

    /// Why `auto` ran no further level after `done`, in words; `None` for the
    /// other schedules (they run what they list).
    pub fn stop_reason(&self, done: &[Level], saving: &dyn Fn(f64) -> Option<f64>) -> Option<String> {
        match self {
            Levels::Auto { cap, min_gain_pct } => auto_next(*cap, *min_gain_pct, done, saving).err(),
            _ => None,
        }
    }
}

/// `auto`'s next level after `done`, or why there is none.
fn auto_next(cap: usize, min_gain_pct: f64, done: &[Level], saving: &dyn Fn(f64) -> Option<f64>) -> std::result::Result<usize, String> {
    let last = done.last().ok_or("no level ran")?;
    if let [.., prev, _] = done {
        let (Some(a), Some(b)) = (saving(prev.energy_j), saving(last.energy_j)) else {
            return Err("the profile's own law does not simulate: no saving to compare levels by".into());
        };
        if b - a < min_gain_pct {
            return Err(format!(
                "stopped on the gain: n = {} → {} gained {:.2} points of saving (< {min_gain_pct})",
                prev.intervals,
                last.intervals,
                b - a
            ));
        }
    }
    let next = 2 * last.intervals;
    if next > cap {
        return Err(format!("stopped at the cap: n = {next} is above {cap} intervals"));
    }
    Ok(next)
}
