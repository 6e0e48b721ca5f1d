//! Design-space sweeps: a base machine and profile, axes (master speed,
//! stroke, dwell, spline degree, intervals), and at each point the 3-4-5
//! baseline and, optionally, the optimal law. Points run in groups whose
//! population stages share batch calls; each finished point is written
//! atomically as its own file, so a killed run loses only the points in flight
//! and `--resume` continues; `--shard K/N` takes every N-th point, `merge`
//! assembles shards and checks them.

pub mod chain;
pub mod design;
pub mod designs;
pub mod file;
pub mod integrity;
pub mod plot;

use crate::error::{Error, Result};
use crate::law::{Profile, SegmentSpec, SplineDegree};
use crate::opt::cam::Limits;
use crate::opt::run::{optimize_designs_from, OptOptions};
use crate::report::write_file;
use crate::sim::{simulate, Backend, SimOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub use file::{Action, Sweep};
pub use integrity::Fingerprint;

/// One design point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Position in the sweep's fixed order.
    pub index: usize,
    /// Master speed [rpm].
    pub rpm: f64,
    /// Largest stroke [deg] (`None`: the profile's).
    pub stroke_deg: Option<f64>,
    /// Dwell length [master deg] (`None`: the profile's).
    pub dwell_deg: Option<f64>,
    /// Spline degree.
    pub spline: SplineDegree,
    /// Intervals per move.
    pub intervals: usize,
    /// The design: a value of every design axis (empty for a duty-cycle sweep).
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub design: design::Design,
    /// Index of the design in `Designs::all` (0 without designs).
    #[serde(default)]
    pub design_index: usize,
}

impl Point {
    /// A stable text key: what a result file must match to be resumed.
    pub fn key(&self) -> String {
        let val = |v: &serde_json::Value| v.as_str().map_or_else(|| v.to_string(), str::to_string);
        format!("{}{}", self.duty_key(), self.design.iter().map(|(k, v)| format!(";{k}={}", val(v))).collect::<String>())
    }

    /// The key of the duty cycle alone (the designs of one duty point share it).
    pub fn duty_key(&self) -> String {
        let o = |v: Option<f64>| v.map_or("profile".to_string(), |x| format!("{x:?}"));
        format!("rpm={:?};stroke_deg={};dwell_deg={};spline={};intervals={}", self.rpm, o(self.stroke_deg), o(self.dwell_deg), self.spline.name(), self.intervals)
    }
}

/// The result row of one point (JSON Lines and CSV).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Point index.
    pub index: usize,
    /// The point's key (`Point::key`).
    pub key: String,
    /// Master speed [rpm].
    pub rpm: f64,
    /// Largest stroke [deg].
    pub stroke_deg: Option<f64>,
    /// Dwell length [master deg].
    pub dwell_deg: Option<f64>,
    /// Spline degree.
    pub spline: String,
    /// Intervals per move.
    pub intervals: usize,
    /// The point's design (design sweeps only).
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub design: design::Design,
    /// Mains energy of the 3-4-5 law [J].
    pub baseline_energy_j: Option<f64>,
    /// Peak torque of the 3-4-5 law [N m].
    pub baseline_peak_torque_nm: Option<f64>,
    /// The 3-4-5 law meets the torque limit.
    pub baseline_feasible: Option<bool>,
    /// Mains energy of the optimal law [J] (f64 reference).
    pub energy_j: Option<f64>,
    /// Saving against the 3-4-5 law [%].
    pub saving_pct: Option<f64>,
    /// Peak torque of the optimal law [N m].
    pub peak_torque_nm: Option<f64>,
    /// Max tracking error of the optimal law [rad].
    pub max_tracking_error_rad: Option<f64>,
    /// RMS motor torque of the result (optimal law, or 3-4-5 for `simulate`) [N m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_torque_nm: Option<f64>,
    /// The point's result meets every limit.
    pub feasible: bool,
    /// Why a point is infeasible or failed.
    pub reason: Option<String>,
    /// Evaluations spent.
    pub evaluations: usize,
    /// The optimal law as a profile file, relative to the output folder.
    pub law_file: Option<String>,
    /// Chained sweeps: the point whose optimum this point started from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chained_from: Option<usize>,
    /// Chained sweeps: the optimum's variables z (`OptResult::z`), the start of
    /// the chain's next point, exact (shortest round-trip decimals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variables: Option<Vec<f64>>,
    /// Wall time of the point (not part of the result: excluded from comparisons).
    pub seconds: f64,
    /// What determined this result beyond the axis values (`integrity::Fingerprint`).
    #[serde(default)]
    pub fingerprint: Option<Fingerprint>,
    /// SHA-256 of the law file `law_file`.
    #[serde(default)]
    pub law_checksum: Option<String>,
    /// SHA-256 of this row's content (timing and this field aside).
    #[serde(default)]
    pub checksum: Option<String>,
}

impl Row {
    /// The row without its timing, for bit-for-bit comparisons.
    pub fn untimed(&self) -> Row {
        Row { seconds: 0.0, ..self.clone() }
    }
}

/// `--shard K/N`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shard {
    /// This shard, 1 ≤ K ≤ N.
    pub k: usize,
    /// Number of shards.
    pub n: usize,
}

impl Shard {
    /// Parse `K/N`.
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = || Error::input(format!("--shard {s}: expected K/N with 1 <= K <= N"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (k.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if k == 0 || n == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }
    /// The shard runs point `index`.
    pub fn owns(&self, index: usize) -> bool {
        index % self.n == self.k - 1
    }
}

/// How a sweep runs.
pub struct RunOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Continue a run: skip the points already written.
    pub resume: bool,
    /// Run only this shard's points (whole chains in a chained sweep).
    pub shard: Option<Shard>,
    /// No progress output.
    pub quiet: bool,
    /// Override the sweep file's backend.
    pub backend: Option<Backend>,
    /// Points whose population stages share batch calls (in a chained sweep:
    /// chains stepping side by side).
    pub group: usize,
    /// On `--resume`, recompute the points whose files belong to another run
    /// (fingerprint) or were altered (checksum) instead of refusing.
    pub recompute: bool,
}

fn point_file(out: &Path, index: usize) -> PathBuf {
    out.join("points").join(format!("{index:06}.json"))
}

/// Read a point file: its row, checked against the point it must hold, its
/// own checksum and its law file's.
fn read_point(f: &Path, dir: &Path, p: &Point) -> Result<Row> {
    let text = std::fs::read_to_string(f).map_err(|e| Error::io(f, e))?;
    let row: Row = serde_json::from_str(&text).map_err(|e| Error::input(format!("{}: not a point result ({e})", f.display())))?;
    if row.key != p.key() {
        return Err(Error::input(format!("{}: holds point `{}`, but this sweep's point {} is `{}`: another sweep wrote this folder", f.display(), row.key, p.index, p.key())));
    }
    integrity::verify_row(&row, dir, f)?;
    Ok(row)
}

/// Read a finished point's row, if there is one for exactly this point and
/// this run (`want`); with `recompute`, a point of another run or an altered
/// file counts as not finished (said in `notes`).
fn finished(out: &Path, p: &Point, want: &Fingerprint, recompute: bool, notes: &mut Vec<String>) -> Result<Option<Row>> {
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
        Err(Error::Input(m)) => Err(Error::Input(format!("{m}; pass --recompute to recompute such points, or use another --out"))),
        Err(e) => Err(e),
    }
}

/// The arithmetic the sweep's evaluations will run in, for the fingerprint.
pub fn arith_of(sw: &Sweep, backend: Backend) -> Result<String> {
    if sw.action == Action::Simulate || backend == Backend::Reference {
        return Ok("f64 reference".into());
    }
    let ev = crate::sim::Evaluator::new(backend)?;
    let m = ev.cpu_mode;
    Ok(format!("f32 {}{}, kernel {}", if m.fused_fma { "fused" } else { "unfused" }, if m.flush_denormals { "+ftz" } else { "" }, crate::sim::batch::KERNEL_REVISION))
}

/// The profile of a point: base profile at its speed, stroke and dwell.
pub fn point_profile(base: &Profile, p: &Point) -> Result<Profile> {
    let mut prof = base.clone().with_rpm(p.rpm)?;
    if let Some(s) = p.stroke_deg {
        prof = prof.with_stroke(s)?;
    }
    if let Some(d) = p.dwell_deg {
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::input(format!("dwell_deg {d}: must be > 0")));
        }
        for seg in &mut prof.segments {
            if let SegmentSpec::Dwell = seg.spec {
                seg.master_deg = d;
            }
        }
    }
    Ok(prof)
}

/// Run a sweep under the output folder's lock, write its point files and
/// assembled results; returns the rows of this run's points (finished earlier or now).
pub fn run(sw: &Sweep, o: &RunOptions, progress: &mut dyn FnMut(&str, usize, usize)) -> Result<Vec<Row>> {
    let all = sw.points();
    // A shard takes whole chains (without a chain, every point is one).
    let every = chain::chains(sw, &all);
    let chains: Vec<Vec<usize>> = every.iter().enumerate().filter(|(c, _)| o.shard.is_none_or(|s| s.owns(*c))).map(|(_, ch)| ch.clone()).collect();
    let mut points: Vec<&Point> = chains.iter().flatten().map(|&i| &all[i]).collect();
    points.sort_by_key(|p| p.index);
    let mut own = vec![false; all.len()];
    points.iter().for_each(|p| own[p.index] = true);
    // Each spine up to its last point this run owns: the points before it
    // that other shards own are computed here too, in memory only.
    let spines: Vec<Vec<usize>> = chain::spines(sw, &all, &every)
        .into_iter()
        .filter_map(|mut s| {
            let last = s.iter().rposition(|&i| own[i])?;
            s.truncate(last + 1);
            Some(s)
        })
        .collect();
    std::fs::create_dir_all(o.out.join("points")).map_err(|e| Error::io(&o.out, e))?;
    let lock = integrity::Lock::take(&o.out, &o.shard.map_or("all".to_string(), |s| format!("shard-{}-of-{}", s.k, s.n)))?;
    if let Some(n) = &lock.notice {
        eprintln!("ecocam: {n}");
    }
    let backend = o.backend.unwrap_or(sw.backend);
    let want = Fingerprint::of(sw, &arith_of(sw, backend)?);
    let mut done: Vec<Option<Row>> = vec![None; all.len()];
    let mut notes = vec![];
    for p in &points {
        let found = finished(&o.out, p, &want, o.recompute && o.resume, &mut notes)?;
        for n in notes.drain(..) {
            eprintln!("ecocam: {n}");
        }
        match found {
            Some(r) if o.resume => done[p.index] = Some(r),
            Some(_) => {
                return Err(Error::input(format!(
                    "{}: already holds results of this sweep; pass --resume to continue it, or another --out",
                    o.out.display()
                )))
            }
            None => {}
        }
    }
    write_file(&o.out.join("sweep.toml"), &sw.text)?;
    let total = points.len();
    let count = |d: &[Option<Row>]| d.iter().zip(&own).filter(|(r, o)| r.is_some() && **o).count();
    // Chains step side by side: step s of every chain of a group is one
    // optimisation group (cold sweeps: chains of one point, `group` at a time).
    // The spines first: then every chain's first point is done.
    for cg in spines.chunks(o.group.max(1)).chain(chains.chunks(o.group.max(1))) {
        let len = cg.iter().map(Vec::len).max().unwrap_or(0);
        for step in 0..len {
            let mut todo: Vec<Point> = vec![];
            let mut starts: Vec<Option<Chained>> = vec![];
            for ch in cg {
                let Some(&i) = ch.get(step) else { continue };
                if done[i].is_some() {
                    continue;
                }
                // The nearest earlier feasible point of the chain, as its file holds it.
                let start = ch[..step].iter().rev().filter_map(|&j| done[j].as_ref()).find(|r| r.feasible).and_then(|r| r.variables.clone().map(|z| Chained { from: r.index, z }));
                todo.push(all[i].clone());
                starts.push(start);
            }
            if todo.is_empty() {
                continue;
            }
            progress("baseline", count(&done), total);
            let mut new = run_group(sw, &todo, &starts, backend, &mut |stage| progress(stage, count(&done), total))?;
            // A chained point that ends infeasible is run cold too, and the
            // better result kept: a neighbour's optimum can lead the short
            // refinement astray where a limit becomes active.
            let retry: Vec<usize> = (0..todo.len()).filter(|&k| new[k].0.chained_from.is_some() && !new[k].0.feasible).collect();
            if !retry.is_empty() {
                let pts: Vec<Point> = retry.iter().map(|&k| todo[k].clone()).collect();
                let cold = run_group(sw, &pts, &vec![None; pts.len()], backend, &mut |stage| progress(stage, count(&done), total))?;
                for (k, c) in retry.into_iter().zip(cold) {
                    let chained = &new[k].0;
                    let better = |a: &Row, b: &Row| (a.feasible && !b.feasible) || (a.feasible == b.feasible && a.energy_j.unwrap_or(f64::INFINITY) < b.energy_j.unwrap_or(f64::INFINITY));
                    let spent = chained.evaluations + c.0.evaluations;
                    if better(&c.0, chained) {
                        new[k] = c;
                    }
                    new[k].0.evaluations = spent;
                }
            }
            for (mut r, law) in new {
                let mine = own[r.index];
                if let (Some(name), Some(text), true) = (&r.law_file, &law, mine) {
                    write_file(&o.out.join(name), text)?;
                }
                r.fingerprint = Some(want.clone());
                r.checksum = Some(integrity::row_checksum(&r));
                // One file per point, written atomically: the point is done when it exists.
                let text = serde_json::to_string_pretty(&r).expect("json");
                if mine {
                    write_file(&point_file(&o.out, r.index), &text)?;
                }
                // The chain goes on from the file's content, as a resumed run would.
                let back: Row = serde_json::from_str(&text).map_err(|e| Error::input(format!("point {}: its file does not read back ({e})", r.index)))?;
                let i = back.index;
                done[i] = Some(back);
            }
        }
    }
    progress("done", count(&done), total);
    let rows: Vec<Row> = points.iter().filter_map(|p| done[p.index].clone()).collect();
    // The assembled results are written under the lock too.
    write_results(&o.out, sw, &rows)?;
    drop(lock);
    Ok(rows)
}

/// Where a chained point starts: its neighbour's optimum.
#[derive(Clone)]
struct Chained {
    from: usize,
    z: Vec<f64>,
}

/// Baselines and optima of a group of points; each row with its law file's text.
fn run_group(sw: &Sweep, group: &[Point], starts: &[Option<Chained>], backend: Backend, stage: &mut dyn FnMut(&str)) -> Result<Vec<(Row, Option<String>)>> {
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let machines: Vec<&crate::machine::Machine> = group.iter().map(|p| sw.machine_of(p)).collect();
    let limits: Vec<Limits> = group.iter().map(|p| sw.limits_of(p)).collect();
    let profiles: Vec<Result<Profile>> = group.iter().map(|p| point_profile(&sw.profile, p)).collect();
    // Baselines (the base profile's laws) on the f64 reference, each on its point's machine.
    let base: Vec<Result<crate::sim::SimResult>> =
        profiles.par_iter().zip(&machines).map(|(p, m)| p.as_ref().map_err(|e| e.clone()).and_then(|p| simulate(m, &p.build()?, &SimOptions::default()))).collect();
    let mut rows: Vec<Row> = group
        .iter()
        .zip(&base)
        .enumerate()
        .map(|(k, (p, b))| {
            let limit = &limits[k];
            let (be, bp, bf, reason) = match (b, &profiles[k]) {
                (Ok(b), Ok(prof)) => {
                    let untracked = prof.build().ok().and_then(|l| limit.untracked(&l, b));
                    let torque_ok = b.intervals.iter().all(|i| i.peak_torque_nm <= limit.torque_nm);
                    let rms = limit.rms_torque_nm.filter(|r| b.rms_torque_nm > *r).map(|r| format!("3-4-5 law: RMS torque {:.3} N m exceeds the rated torque {r} N m", b.rms_torque_nm));
                    let why = untracked.map(|u| format!("3-4-5 law: {u}")).or(rms);
                    (Some(b.energy_j), Some(b.peak_torque_nm), Some(torque_ok && why.is_none()), why)
                }
                (Err(e), _) | (_, Err(e)) => (None, None, None, Some(format!("baseline: {e}"))),
            };
            Row {
                index: p.index,
                key: p.key(),
                rpm: p.rpm,
                stroke_deg: p.stroke_deg,
                dwell_deg: p.dwell_deg,
                spline: p.spline.name().into(),
                intervals: p.intervals,
                design: p.design.clone(),
                baseline_energy_j: be,
                baseline_peak_torque_nm: bp,
                baseline_feasible: bf,
                energy_j: None,
                saving_pct: None,
                peak_torque_nm: None,
                max_tracking_error_rad: None,
                rms_torque_nm: b.as_ref().ok().map(|b| b.rms_torque_nm),
                feasible: bf.unwrap_or(false),
                reason: reason.or_else(|| (bf == Some(false)).then(|| format!("3-4-5 law exceeds the torque limit {} N m", limit.torque_nm))),
                evaluations: 1,
                law_file: None,
                chained_from: None,
                variables: None,
                seconds: 0.0,
                fingerprint: None,
                law_checksum: None,
                checksum: None,
            }
        })
        .collect();
    let mut laws: Vec<Option<String>> = vec![None; group.len()];
    if sw.action == Action::Optimize {
        stage("optimize");
        let mut jobs = vec![];
        let mut baselines = vec![];
        let mut which = vec![];
        for (k, (p, prof)) in group.iter().zip(&profiles).enumerate() {
            if let Ok(prof) = prof {
                let mut oo = OptOptions::new(p.spline);
                oo.problem.intervals = p.intervals;
                oo.problem.limits = Some(limits[k]);
                oo.exec.backend = backend;
                oo.settings.cmaes.budget = sw.budget;
                // Each point its own stream: results do not depend on grouping or shards.
                oo.settings.seed = sw.seed.wrapping_mul(1_000_003).wrapping_add(p.index as u64);
                if let (Some(c), Some(st)) = (&sw.chain, &starts[k]) {
                    oo.settings.cmaes.budget = c.budget;
                    oo.settings.sqp.max_iter = c.iterations;
                    oo.settings.sqp.infeasible_iter = c.infeasible_iterations;
                    oo.settings.seeds = c.seeds;
                    oo.settings.refine_345 = c.refine_345;
                    oo.settings.cmaes.broken_start_budget = c.broken_start_budget;
                    oo.start = Some(st.z.clone());
                    rows[k].chained_from = Some(st.from);
                }
                jobs.push((machines[k], prof.clone(), oo));
                baselines.push(rows[k].baseline_energy_j);
                which.push(k);
            }
        }
        let res = optimize_designs_from(&jobs, &baselines, &mut |s, _| stage(s))?;
        for (k, r) in which.into_iter().zip(res) {
            let row = &mut rows[k];
            row.evaluations = 0;
            match r {
                Err(e) => {
                    row.feasible = false;
                    row.reason = Some(format!("optimisation failed: {e}"));
                }
                Ok(r) => {
                    let name = format!("laws/{:06}-{}.toml", row.index, r.spline);
                    let law_text = crate::report::profile_toml(&r.profile, &format!("sweep point {}: {}", row.index, row.key));
                    row.law_checksum = Some(integrity::sha256(&law_text));
                    laws[k] = Some(law_text);
                    row.energy_j = Some(r.energy_j);
                    row.saving_pct = row.baseline_energy_j.map(|b| crate::opt::saving_pct(r.energy_j, b));
                    row.peak_torque_nm = Some(r.peak_torque_nm);
                    row.max_tracking_error_rad = Some(r.max_tracking_error_rad);
                    row.rms_torque_nm = Some(r.rms_torque_nm);
                    row.feasible = r.feasible;
                    row.reason = r.violated.clone();
                    row.evaluations = r.evaluations;
                    row.law_file = Some(name);
                    if sw.chain.is_some() {
                        row.variables = Some(r.z.clone());
                    }
                }
            }
        }
    }
    let dt = t0.elapsed().as_secs_f64() / group.len().max(1) as f64;
    rows.iter_mut().for_each(|r| r.seconds = dt);
    Ok(rows.into_iter().zip(laws).collect())
}

/// Header of `results.csv`.
pub const CSV_HEADER: &str = "index,rpm,stroke_deg,dwell_deg,spline,intervals,baseline_energy_j,baseline_peak_torque_nm,baseline_feasible,energy_j,saving_pct,peak_torque_nm,max_tracking_error_rad,feasible,reason,evaluations,seconds,law_file";

fn opt<T: std::fmt::Display>(v: &Option<T>) -> String {
    v.as_ref().map_or(String::new(), |x| x.to_string())
}

/// The rows as `results.csv`.
pub fn csv(rows: &[Row]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\",{},{:.3},{}\n",
            r.index,
            r.rpm,
            opt(&r.stroke_deg),
            opt(&r.dwell_deg),
            r.spline,
            r.intervals,
            opt(&r.baseline_energy_j),
            opt(&r.baseline_peak_torque_nm),
            opt(&r.baseline_feasible),
            opt(&r.energy_j),
            opt(&r.saving_pct),
            opt(&r.peak_torque_nm),
            opt(&r.max_tracking_error_rad),
            r.feasible,
            r.reason.as_deref().unwrap_or("").replace('"', "'"),
            r.evaluations,
            r.seconds,
            r.law_file.as_deref().unwrap_or("")
        );
    }
    s
}

/// The files `write_results` writes.
pub const RESULT_FILES: [&str; 4] = ["results.jsonl", "results.csv", "saving_map.svg", "energy_vs_speed.svg"];

/// The files `write_results` adds for a sweep with design axes.
pub const DESIGN_FILES: [&str; 3] = ["designs.csv", "pareto.csv", "pareto.svg"];

/// The result files of this sweep.
pub fn result_files(sw: &Sweep) -> Vec<&'static str> {
    let mut v = RESULT_FILES.to_vec();
    if sw.designs.is_some() {
        v.extend(DESIGN_FILES);
    }
    v
}

/// `results.csv` of a design sweep: the columns of `csv`, then the RMS
/// torque and one column per design axis.
pub fn design_csv(sw: &Sweep, rows: &[Row]) -> String {
    let axes: Vec<String> = sw.designs.as_ref().map_or(vec![], |d| d.axes.iter().map(|a| a.name().to_string()).collect());
    let base = csv(rows);
    let mut lines = base.lines();
    let mut s = format!("{},rms_torque_nm{}\n", lines.next().unwrap_or(CSV_HEADER), axes.iter().map(|a| format!(",{a}")).collect::<String>());
    for (line, r) in lines.zip(rows) {
        let cells: String = axes.iter().map(|a| format!(",{}", r.design.get(a).map_or(String::new(), |v| v.as_str().map_or_else(|| v.to_string(), str::to_string)))).collect();
        s += &format!("{line},{}{cells}\n", opt(&r.rms_torque_nm));
    }
    s
}

/// Write `results.jsonl`, `results.csv` and the plots for the rows at hand.
pub fn write_results(out: &Path, sw: &Sweep, rows: &[Row]) -> Result<Vec<PathBuf>> {
    let jsonl: String = rows.iter().map(|r| serde_json::to_string(r).expect("json") + "\n").collect();
    let mut files = vec![];
    for (name, text) in [
        ("results.jsonl".to_string(), jsonl),
        ("results.csv".to_string(), if sw.designs.is_some() { design_csv(sw, rows) } else { csv(rows) }),
        ("saving_map.svg".to_string(), plot::saving_map(&sw.name, rows)),
        ("energy_vs_speed.svg".to_string(), plot::energy_vs_speed(&sw.name, rows)),
    ] {
        let p = out.join(name);
        write_file(&p, &text)?;
        files.push(p);
    }
    if sw.designs.is_some() {
        for (name, text) in [("designs.csv", designs::designs_csv(sw, rows)), ("pareto.csv", designs::pareto_csv(sw, rows)), ("pareto.svg", designs::pareto_svg(sw, rows))] {
            let p = out.join(name);
            write_file(&p, &text)?;
            files.push(p);
        }
    }
    Ok(files)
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
        let mut names: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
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
                return Err(Error::input(format!("{}: does not belong to this sweep's run ({why}; reference {})", f.display(), wf.display())));
            }
            let idx = row.index;
            match &rows[idx] {
                Some((old, of)) if old.untimed() != row.untimed() => {
                    return Err(Error::input(format!("point {} is in {} and {} with different results", row.index, of.display(), f.display())))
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
    std::fs::create_dir_all(out.join("points")).map_err(|e| Error::io(out, e))?;
    for r in &rows {
        let f = point_file(out, r.index);
        if !f.exists() {
            write_file(&f, &serde_json::to_string_pretty(r).expect("json"))?;
        }
        // The optimal laws travel with their points.
        if let Some(l) = &r.law_file {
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
