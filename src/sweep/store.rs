//! The point files of a sweep folder: one atomic file per finished point,
//! read back only when it holds exactly this point of this run (key,
//! fingerprint, checksums), and the merge of several folders (shards).

use super::integrity::{self, Fingerprint};
use super::output::write_results;
use super::{Point, Row, Sweep};
use crate::error::{Error, Result};
use crate::report::write_file;
use std::path::{Path, PathBuf};

pub(super) fn point_file(out: &Path, index: usize) -> PathBuf {
    out.join("points").join(format!("{index:06}.json"))
}

/// Read a point file: its row, checked against the point it must hold, its
/// own checksum and its law file's.
fn read_point(f: &Path, dir: &Path, p: &Point) -> Result<Row> {
    let text = std::fs::read_to_string(f).map_err(|e| Error::io(f, e))?;
    let row: Row = serde_json::from_str(&text).map_err(|e| Error::input(format!("{}: not a point result ({e})", f.display())))?;
    if row.key != p.key() {
        return Err(Error::input(format!(
            "{}: holds point `{}`, but this sweep's point {} is `{}`: another sweep wrote this folder",
            f.display(),
            row.key,
            p.index,
            p.key()
        )));
    }
    integrity::verify_row(&row, dir, f)?;
    Ok(row)
}

/// Read a finished point's row, if there is one for exactly this point and
/// this run (`want`); with `recompute`, a point of another run or an altered
/// file counts as not finished (said in `notes`).
pub(super) fn finished(out: &Path, p: &Point, want: &Fingerprint, recompute: bool, notes: &mut Vec<String>) -> Result<Option<Row>> {
    let f = point_file(out, p.index);
    if !f.exists() {
        return Ok(None);
    }
    let checked = read_point(&f, out, p).and_then(|row| match row.fingerprint.as_ref().map(|fp| fp.differs(want)) {
        Some(None) => Ok(row),
        Some(Some(why)) => Err(Error::input(format!("{}: belongs to another run: {why}", f.display()))),
        None => Err(Error::input(format!("{}: has no fingerprint (written by an older ecocam)", f.display()))),
    });
    match checked {
        Ok(row) => Ok(Some(row)),
        Err(e) if recompute && matches!(e, Error::Input(_)) => {
            notes.push(format!("{e}; recomputing point {}", p.index));
            Ok(None)
        }
        Err(Error::Input(m)) => {
            Err(Error::Input(format!("{m}; pass setting `recompute` to recompute such points, or use another setting `out`")))
        }
        Err(e) => Err(e),
    }
}

/// Gather the point files of several output folders (shards): each must
/// belong to this sweep (fingerprint: machine, profile, action, seed, budget,
/// limits, program version, and one arithmetic for all) and be unaltered
/// (checksums of the point and its law file); duplicates must agree, and every
/// point of the sweep must be present.
pub fn merge(sw: &Sweep, dirs: &[PathBuf]) -> Result<(Vec<Row>, Vec<String>)> {
    let points = sw.points();
    let mut rows: Vec<Option<(Row, PathBuf)>> = vec![None; points.len()];
    let mut notes = vec![];
    let mut want: Option<(Fingerprint, PathBuf)> = None;
    for d in dirs {
        let pd = d.join("points");
        let rd = std::fs::read_dir(&pd).map_err(|e| Error::io(&pd, e))?;
        let mut names: Vec<PathBuf> =
            rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
        names.sort();
        for f in names {
            let text = std::fs::read_to_string(&f).map_err(|e| Error::io(&f, e))?;
            let row: Row = serde_json::from_str(&text).map_err(|e| Error::input(format!("{}: not a point result ({e})", f.display())))?;
            let Some(p) = points.get(row.index) else {
                return Err(Error::input(format!("{}: point {} is not in this sweep ({} points)", f.display(), row.index, points.len())));
            };
            let row = read_point(&f, d, p)?;
            let Some(fp) = row.fingerprint.clone() else {
                return Err(Error::input(format!("{}: has no fingerprint (written by an older ecocam): rerun that shard", f.display())));
            };
            // The sweep file fixes every field but the arithmetic, which the first file sets for all.
            let (w, wf) = want.get_or_insert_with(|| (Fingerprint::of(sw, &fp.arith), f.clone()));
            if let Some(why) = fp.differs(w) {
                return Err(Error::input(format!(
                    "{}: does not belong to this sweep's run ({why}; reference {})",
                    f.display(),
                    wf.display()
                )));
            }
            let idx = row.index;
            match &rows[idx] {
                Some((old, of)) if old.untimed() != row.untimed() => {
                    return Err(Error::input(format!(
                        "point {} is in {} and {} with different results",
                        row.index,
                        of.display(),
                        f.display()
                    )))
                }
                Some((_, of)) => notes.push(format!("point {} is in both {} and {} (identical)", row.index, of.display(), f.display())),
                None => rows[idx] = Some((row, f.clone())),
            }
        }
    }
    let missing: Vec<usize> = rows.iter().enumerate().filter(|(_, r)| r.is_none()).map(|(i, _)| i).collect();
    if !missing.is_empty() {
        let list: Vec<String> = missing.iter().take(20).map(|i| format!("{i} ({})", points[*i].key())).collect();
        return Err(Error::input(format!(
            "{} of {} points missing: {}{}",
            missing.len(),
            points.len(),
            list.join(", "),
            if missing.len() > 20 { ", …" } else { "" }
        )));
    }
    Ok((rows.into_iter().map(|r| r.expect("checked").0).collect(), notes))
}

/// `merge` into the folder `out`: the point files that are not there yet, the
/// optimal law files they name (found in any of `dirs`), and the assembled
/// results and plots. Returns the rows and the merge's notes.
pub fn merge_into(sw: &Sweep, dirs: &[PathBuf], out: &Path) -> Result<(Vec<Row>, Vec<String>)> {
    let (rows, notes) = merge(sw, dirs)?;
    crate::report::create_dir(&out.join("points"))?;
    let want = rows.first().and_then(|r| r.fingerprint.clone()).ok_or_else(|| Error::input("nothing to merge: the sweep has no points"))?;
    let _lock = integrity::claim(out, sw, &want, "merge", false)?;
    for r in &rows {
        let f = point_file(out, r.index);
        if !f.exists() {
            write_file(&f, &serde_json::to_string_pretty(r).expect("json"))?;
        }
        // The optimal laws travel with their points.
        for l in r.law_file.iter().chain(r.axis_laws.iter().map(|a| &a.file)) {
            let dst = out.join(l);
            if !dst.exists() {
                if let Some(src) = dirs.iter().map(|d| d.join(l)).find(|p| p.exists()) {
                    let text = std::fs::read_to_string(&src).map_err(|e| Error::io(&src, e))?;
                    write_file(&dst, &text)?;
                }
            }
        }
    }
    write_results(out, sw, &rows)?;
    Ok((rows, notes))
}
