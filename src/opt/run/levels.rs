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
    /// `auto`'s defaults: a 0.1-point improvement buys a doubling, up to 96 intervals.
    pub const AUTO: Levels = Levels::Auto { cap: 96, min_gain_pct: 0.1 };

    /// Parse `--intervals`: `N`, `N1,N2,…` or `auto`.
    pub fn parse(s: &str) -> Result<(usize, Levels)> {
        let max = crate::law::spline::MAX_INTERVALS;
        let bad = |why: &str| crate::Error::input(format!("--intervals {s}: {why}"));
        if s.trim() == "auto" {
            return Ok((12, Levels::AUTO));
        }
        let list: Vec<usize> = s.split(',').map(|x| x.trim().parse::<usize>()).collect::<std::result::Result<_, _>>().map_err(|_| bad("expected N, a list N1,N2,… or auto"))?;
        for (i, &n) in list.iter().enumerate() {
            if n <= 3 || n > max {
                return Err(bad(&format!("{n} intervals: needs 3 < n <= {max}")));
            }
            if i > 0 && (n <= list[i - 1] || n % list[i - 1] != 0) {
                return Err(bad(&format!("{n} follows {}: each level must be a larger multiple of the one before (the coarser optimum is prolonged exactly)", list[i - 1])));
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
                let d = done?;
                let last = d.last()?;
                if 2 * last.intervals > *cap {
                    return None;
                }
                if d.len() >= 2 {
                    let prev = &d[d.len() - 2];
                    let gain = saving(last.energy_j)? - saving(prev.energy_j)?;
                    if gain < *min_gain_pct {
                        return None;
                    }
                }
                Some(2 * last.intervals)
            }
        }
    }
}

