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
mod group;
pub mod integrity;
mod multi_group;
mod output;
pub mod plot;
mod points;
mod store;

use crate::error::{Error, Result};
use crate::law::SplineDegree;
use crate::observe::Observer;
use crate::report::write_file;
use crate::sim::{Backend, Execution};
use chain::Chained;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use store::{finished, point_file};

pub use file::{Action, Sweep};
pub use group::{arith_of, point_profile};
pub use integrity::Fingerprint;
pub use output::{csv, design_csv, result_files, write_results, CSV_HEADER, DESIGN_FILES, MACHINE_DESIGN_FILES, RESULT_FILES};
pub use points::BYTES_PER_POINT;
pub use store::{merge, merge_into};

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
        format!(
            "rpm={:?};stroke_deg={};dwell_deg={};spline={};intervals={}",
            self.rpm,
            o(self.stroke_deg),
            o(self.dwell_deg),
            self.spline.name(),
            self.intervals
        )
    }
}

/// A finished row and the law files it names (file name, text).
pub(crate) type RowWithLaws = (Row, Vec<(String, String)>);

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
    /// The optimal law as a profile file, relative to the output folder (on
    /// a machine of several axes: its machine file, which names `axis_laws`).
    pub law_file: Option<String>,
    /// A machine of several axes: the result's peak mains power [W].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_grid_power_w: Option<f64>,
    /// … its brake energy [J].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub brake_j: Option<f64>,
    /// … what the same axes at the same phases cost on buses of their own [J].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub separate_bus_energy_j: Option<f64>,
    /// … the baseline's peak mains power [W].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_peak_grid_power_w: Option<f64>,
    /// … each axis's optimal law and phase, its file checksummed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axis_laws: Vec<AxisLaw>,
    /// Chained sweeps: the point whose optimum this point started from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chained_from: Option<usize>,
    /// Chained sweeps: the optimum's variables z (`OptResult::z`), the start of
    /// the chain's next point, exact (shortest round-trip decimals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variables: Option<Vec<f64>>,
    /// Chained sweeps of a machine of several axes: why this point is not
    /// bound by its neighbour's optimum (it breaks a limit here), where it is not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chain_note: Option<String>,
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

/// One axis's law of a sweep point on a machine of several axes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AxisLaw {
    /// The axis.
    pub axis: String,
    /// Its phase [master deg].
    pub phase_deg: f64,
    /// Its law as a profile file, relative to the output folder.
    pub file: String,
    /// SHA-256 of that file.
    pub checksum: String,
}

impl Row {
    /// The row of point `p` before any result: its axis values, not feasible.
    pub fn blank(p: &Point) -> Row {
        Row {
            index: p.index,
            key: p.key(),
            rpm: p.rpm,
            stroke_deg: p.stroke_deg,
            dwell_deg: p.dwell_deg,
            spline: p.spline.name().into(),
            intervals: p.intervals,
            design: p.design.clone(),
            baseline_energy_j: None,
            baseline_peak_torque_nm: None,
            baseline_feasible: None,
            energy_j: None,
            saving_pct: None,
            peak_torque_nm: None,
            max_tracking_error_rad: None,
            rms_torque_nm: None,
            feasible: false,
            reason: None,
            evaluations: 1,
            law_file: None,
            peak_grid_power_w: None,
            brake_j: None,
            separate_bus_energy_j: None,
            baseline_peak_grid_power_w: None,
            axis_laws: vec![],
            chained_from: None,
            variables: None,
            chain_note: None,
            seconds: 0.0,
            fingerprint: None,
            law_checksum: None,
            checksum: None,
        }
    }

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
        let bad = || Error::input(format!("setting `shard` = {s}: expected K/N with 1 <= K <= N"));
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
    /// Override the sweep file's backend.
    pub backend: Option<Backend>,
    /// Lanes, arithmetic and GPU settings of the evaluations; the backend is
    /// `backend` if given, else the sweep file's.
    pub exec: Execution,
    /// Points whose population stages share batch calls (in a chained sweep:
    /// chains stepping side by side).
    pub group: usize,
    /// On `--resume`, recompute the points whose files belong to another run
    /// (fingerprint) or were altered (checksum) instead of refusing.
    pub recompute: bool,
}

/// Run a sweep under the output folder's lock, write its point files and
/// assembled results; returns the rows of this run's points (finished earlier or now).
pub fn run(sw: &Sweep, o: &RunOptions, obs: &mut dyn Observer) -> Result<Vec<Row>> {
    // Points are decoded from their indices when needed, never all held:
    // what a point costs before it runs is its chain entry and 9 bytes.
    let n_all = sw.count();
    // A shard takes whole chains (without a chain, every point is one).
    let every = chain::chains(sw, sw.iter_points());
    let all_spines = chain::spines(sw, &every);
    let chains: Vec<Vec<usize>> = match o.shard {
        None => every,
        Some(s) => every.into_iter().enumerate().filter(|(c, _)| s.owns(*c)).map(|(_, ch)| ch).collect(),
    };
    let mut points: Vec<usize> = chains.iter().flatten().copied().collect();
    points.sort_unstable();
    let mut own = vec![false; n_all];
    points.iter().for_each(|&i| own[i] = true);
    // Each spine up to its last point this run owns: the points before it
    // that other shards own are computed here too, in memory only.
    let spines: Vec<Vec<usize>> = all_spines
        .into_iter()
        .filter_map(|mut s| {
            let last = s.iter().rposition(|&i| own[i])?;
            s.truncate(last + 1);
            Some(s)
        })
        .collect();
    crate::report::create_dir(&o.out.join("points"))?;
    let exec = Execution { backend: o.backend.unwrap_or(sw.backend), ..o.exec.clone() };
    let want = Fingerprint::of(sw, &arith_of(sw, &exec)?);
    // One folder, one run: its identity is checked (or fixed) before any point is written.
    let lock = integrity::claim(
        &o.out,
        sw,
        &want,
        &o.shard.map_or("all".to_string(), |s| format!("shard-{}-of-{}", s.k, s.n)),
        o.recompute && o.resume,
    )?;
    if let Some(n) = &lock.notice {
        obs.notice(n);
    }
    // Boxed: a point not done costs 8 bytes, not a whole row (728).
    let mut done: Vec<Option<Box<Row>>> = vec![None; n_all];
    let mut notes = vec![];
    for &i in &points {
        let p = sw.point(i);
        let found = finished(&o.out, &p, &want, o.recompute && o.resume, &mut notes)?;
        for n in notes.drain(..) {
            obs.notice(&n);
        }
        match found {
            Some(r) if o.resume => done[p.index] = Some(Box::new(r)),
            Some(_) => {
                return Err(Error::input(format!(
                    "{}: already holds results of this sweep; pass setting `resume` to continue it, or another setting `out`",
                    o.out.display()
                )))
            }
            None => {}
        }
    }
    let total = points.len();
    let count = |d: &[Option<Box<Row>>]| d.iter().zip(&own).filter(|(r, o)| r.is_some() && **o).count();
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
                let start = ch[..step]
                    .iter()
                    .rev()
                    .filter_map(|&j| done[j].as_ref())
                    .find(|r| r.feasible)
                    .and_then(|r| r.variables.clone().map(|z| Chained { from: r.index, z }));
                todo.push(sw.point(i));
                starts.push(start);
            }
            if todo.is_empty() {
                continue;
            }
            let mut at = Points { obs: &mut *obs, done: count(&done), total };
            at.progress("baseline", 0.0);
            let mut new = group::run_group(sw, &todo, &starts, &exec, &mut at)?;
            // A chained point that ends infeasible is run cold too, and the
            // better result kept: a neighbour's optimum can lead the short
            // refinement astray where a limit becomes active.
            let retry: Vec<usize> = (0..todo.len()).filter(|&k| new[k].0.chained_from.is_some() && !new[k].0.feasible).collect();
            if !retry.is_empty() {
                let pts: Vec<Point> = retry.iter().map(|&k| todo[k].clone()).collect();
                let cold = group::run_group(sw, &pts, &vec![None; pts.len()], &exec, &mut at)?;
                for (k, c) in retry.into_iter().zip(cold) {
                    let chained = &new[k].0;
                    let better = |a: &Row, b: &Row| {
                        (a.feasible && !b.feasible)
                            || (a.feasible == b.feasible && a.energy_j.unwrap_or(f64::INFINITY) < b.energy_j.unwrap_or(f64::INFINITY))
                    };
                    let spent = chained.evaluations + c.0.evaluations;
                    if better(&c.0, chained) {
                        new[k] = c;
                    }
                    new[k].0.evaluations = spent;
                }
            }
            for (mut r, laws) in new {
                let mine = own[r.index];
                if mine {
                    for (name, text) in &laws {
                        write_file(&o.out.join(name), text)?;
                    }
                }
                r.fingerprint = Some(want.clone());
                r.checksum = Some(integrity::row_checksum(&r));
                // One file per point, written atomically: the point is done when it exists.
                let text = serde_json::to_string_pretty(&r).expect("json");
                if mine {
                    write_file(&point_file(&o.out, r.index), &text)?;
                }
                // The chain goes on from the file's content, as a resumed run would.
                let back: Row = serde_json::from_str(&text)
                    .map_err(|e| Error::input(format!("point {}: its file does not read back ({e})", r.index)))?;
                let i = back.index;
                done[i] = Some(Box::new(back));
            }
        }
    }
    Points { obs: &mut *obs, done: count(&done), total }.progress("done", 0.0);
    let rows: Vec<Row> = points.iter().filter_map(|&i| done[i].take().map(|b| *b)).collect();
    // The assembled results are written under the lock too.
    write_results(&o.out, sw, &rows)?;
    drop(lock);
    Ok(rows)
}

/// A sweep's observer seen by one group of points: each stage named with the
/// points finished so far, the fraction that of the points.
struct Points<'a> {
    obs: &'a mut dyn Observer,
    done: usize,
    total: usize,
}

impl Observer for Points<'_> {
    fn progress(&mut self, stage: &str, _fraction: f64) {
        self.obs.progress(&format!("{stage} ({}/{} points)", self.done, self.total), self.done as f64 / self.total.max(1) as f64);
    }
    fn notice(&mut self, text: &str) {
        self.obs.notice(text);
    }
}
