//! The points of a sweep: their fixed order, one at a time, and what they
//! cost in memory.

use super::{Point, Sweep};
use crate::config::Source;
use crate::error::Result;

/// Memory one point costs a run, from its loading to its assembled results
/// (point, chain entry, row, its part of results.jsonl), measured: peak RSS
/// of a 2 000-point simulate sweep less that of a 200-point one, 3.7 KB per
/// point; rounded up.
pub const BYTES_PER_POINT: usize = 4096;

/// The memory this machine has free for a run [bytes] (Linux
/// `/proc/meminfo` MemAvailable); `None` where it cannot be read.
fn available_memory() -> Option<usize> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb.saturating_mul(1024))
}

/// Refuse `n` points (of axis or sweep `field`) that would not fit in this
/// machine's free memory, with the estimate, before anything is allocated.
pub(super) fn points_fit(src: &Source, field: &str, n: usize) -> Result<()> {
    let need = n.saturating_mul(BYTES_PER_POINT);
    match available_memory() {
        Some(free) if need > free => Err(src.err(
            field,
            format!("{n} points would hold about {:.1} GB over the run ({} bytes each), more than the {:.1} GB this machine has free; split the sweep (setting `shard` K/N runs a part, `merge` assembles them) or take fewer values", need as f64 / 1e9, BYTES_PER_POINT, free as f64 / 1e9),
        )),
        _ => Ok(()),
    }
}

impl Sweep {
    /// All points, in a fixed order: rpm outermost, then stroke, dwell,
    /// spline, intervals, and the designs innermost (the designs of one duty
    /// cycle are consecutive).
    pub fn points(&self) -> Vec<Point> {
        self.iter_points().collect()
    }

    /// How many points the axes make.
    pub fn count(&self) -> usize {
        let nd = self.design_list.len();
        [self.rpm.len(), self.stroke_deg.len(), self.dwell_deg.len(), self.spline.len(), self.intervals.len(), nd]
            .iter()
            .fold(1usize, |a, b| a.saturating_mul(*b))
    }

    /// The points of `points`, one at a time (index order), without holding
    /// them all: a million-point sweep is checked and fingerprinted in
    /// constant memory.
    pub fn iter_points(&self) -> impl Iterator<Item = Point> + '_ {
        (0..self.count()).map(|index| self.point(index))
    }

    /// Point `index` of `points` (index < `count`), decoded from its index.
    pub fn point(&self, index: usize) -> Point {
        let designs = &self.design_list;
        let (nd, ni, ns, nw, nst) = (designs.len(), self.intervals.len(), self.spline.len(), self.dwell_deg.len(), self.stroke_deg.len());
        // Mixed radix, the designs innermost (the order of nested loops over
        // rpm, stroke, dwell, spline, intervals and designs).
        let mut k = index;
        let mut digit = |n: usize| {
            let d = k % n;
            k /= n;
            d
        };
        let (di, ii, si, wi, ti) = (digit(nd), digit(ni), digit(ns), digit(nw), digit(nst));
        Point {
            index,
            rpm: self.rpm[k],
            stroke_deg: self.stroke_deg[ti],
            dwell_deg: self.dwell_deg[wi],
            spline: self.spline[si],
            intervals: self.intervals[ii],
            design: designs[di].clone(),
            design_index: di,
        }
    }
}
