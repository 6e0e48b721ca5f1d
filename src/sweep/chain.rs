//! Chained sweeps: the points along one axis form a chain in which each point
//! starts from the optimum of the one before it (its variables z are
//! stroke-relative, so they carry over to another stroke, speed, dwell or
//! design) with a short population stage and a short refinement. A point
//! depends only on its inputs and its chain's earlier points, so thread count,
//! grouping, resume and shards (which own whole chains) keep every bit.
//!
//! A spine (`[chain] spine = "rpm"`) chains the chains' first points too,
//! along a second axis: only the spine's first point then runs the full
//! population stage. A shard computes the spine points its chains need (those
//! of other shards in memory only, with the same bits), so shards still merge
//! identical to the whole.

use super::design::Designs;
use super::file::{Action, DUTY_AXES};
use super::{Point, Sweep};
use crate::config::Source;
use crate::error::Result;
use serde::Deserialize;

/// The axes that cannot chain: a neighbour's optimum has other variables.
pub const UNCHAINABLE: [&str; 2] = ["spline", "intervals"];

/// Default population-stage evaluations of a chain step: 0, one generation
/// around the neighbour's optimum (which it evaluates too). See
/// docs/sweeps.md ("Chained sweeps") for the measurements behind it.
pub const CHAIN_BUDGET: usize = 0;

/// Default SQP iterations of a chain step: at most 100. A chained point
/// stops on the SQP's own tests after 30-50 iterations (measured on map.toml,
/// docs/sweeps.md, "Chained sweeps"); a cap of 30 stopped most of them short (8 cells
/// 0.10-0.38 % above their cold run), 40 too (one cell then ended infeasible
/// and its chain took a worse branch). 100 costs 9 % more evaluations than 30.
pub const CHAIN_ITERATIONS: usize = 100;

/// Default further SQP iterations of a chain step whose seed still violates a
/// limit: 25 (`SqpSettings::infeasible_iter`).
pub const CHAIN_INFEASIBLE_ITERATIONS: usize = 25;

/// Default seeds of a chain step handed to SQP beside the start: 1 (the
/// population stage's best, if distinct from the start).
pub const CHAIN_SEEDS: usize = 1;

/// The `[chain]` of a sweep file.
#[derive(Clone, Debug, PartialEq)]
pub struct ChainSpec {
    /// The axis along which points chain (`rpm`, `stroke_deg`, `dwell_deg` or
    /// a design axis). Default: the last chainable axis of `[axes]`.
    pub axis: String,
    /// Population-stage evaluations of each point after a chain's first.
    /// Default `CHAIN_BUDGET`. The first point runs the sweep's `budget`.
    pub budget: usize,
    /// SQP iterations per seed of each point after a chain's first. Default `CHAIN_ITERATIONS`.
    pub iterations: usize,
    /// Further SQP iterations while a seed violates a limit. Default `CHAIN_INFEASIBLE_ITERATIONS`.
    pub infeasible_iterations: usize,
    /// Population-stage points handed to SQP beside the start. Default `CHAIN_SEEDS`.
    pub seeds: usize,
    /// The chains' first points chained along a second axis. Default `None`:
    /// every chain's first point starts cold.
    pub spine: Option<Spine>,
    /// Also refine every chained point from the 3-4-5 law, as a cold run
    /// does (`OptSettings::refine_345`). Default false.
    pub refine_345: bool,
    /// Population-stage evaluations of a chained point whose start breaks a
    /// limit there (`CmaesSettings::broken_start_budget`). Default `None`: `budget`.
    pub broken_start_budget: Option<usize>,
}

/// The axis along which the chains' first points chain, and from which end.
#[derive(Clone, Debug, PartialEq)]
pub struct Spine {
    /// An axis of the sweep other than the chain's.
    pub axis: String,
    /// Start at the axis's last value as the file lists it (`spine_from =
    /// "last"`) instead of its first. Measured on map.toml: from 1000 rpm down,
    /// the cold start is the cheapest point (cost per evaluation ∝ 1/rpm).
    pub from_last: bool,
}

impl ChainSpec {
    /// The fingerprint's text of a chain.
    pub fn describe(&self) -> String {
        let mut d = format!(
            "axis={};budget={};iterations={};infeasible_iterations={};seeds={}",
            self.axis, self.budget, self.iterations, self.infeasible_iterations, self.seeds
        );
        // Without a spine the text is what it was before spines: old folders still resume.
        if let Some(sp) = &self.spine {
            d += &format!(";spine={};spine_from={}", sp.axis, if sp.from_last { "last" } else { "first" });
        }
        if self.refine_345 {
            d += ";refine_345=true";
        }
        if let Some(b) = self.broken_start_budget {
            d += &format!(";broken_start_budget={b}");
        }
        d
    }
}

/// The point's key without the chain axis: what the points of one chain share.
fn chain_key(p: &Point, axis: &str) -> String {
    let mut q = p.clone();
    match axis {
        "rpm" => q.rpm = 0.0,
        "stroke_deg" => q.stroke_deg = None,
        "dwell_deg" => q.dwell_deg = None,
        _ => {
            q.design.remove(axis);
        }
    }
    q.key()
}

/// The chains of a sweep's points: point indices, each chain in the order of
/// its axis's values as the file lists them; chains in the order of their
/// first point. Without a `[chain]`, every point is a chain of its own.
pub fn chains<P: std::borrow::Borrow<Point>>(sw: &Sweep, points: impl IntoIterator<Item = P>) -> Vec<Vec<usize>> {
    let Some(c) = &sw.chain else { return points.into_iter().map(|p| vec![p.borrow().index]).collect() };
    // Points are generated with every axis in its listed order: index order is the axis order.
    group_by_key(points.into_iter().map(|p| (chain_key(p.borrow(), &c.axis), p.borrow().index)))
}

/// Point indices grouped by key, groups in the order of their first member.
fn group_by_key(items: impl Iterator<Item = (String, usize)>) -> Vec<Vec<usize>> {
    let mut group: std::collections::HashMap<String, usize> = Default::default();
    let mut out: Vec<Vec<usize>> = vec![];
    for (k, i) in items {
        let n = out.len();
        let g = *group.entry(k).or_insert(n);
        if g == n {
            out.push(vec![]);
        }
        out[g].push(i);
    }
    out
}

/// The spines of a sweep: the first points of `chains` that differ only in
/// the spine axis, each spine in the axis's order (reversed with
/// `spine_from = "last"`). Empty without a spine.
pub fn spines(sw: &Sweep, chains: &[Vec<usize>]) -> Vec<Vec<usize>> {
    let Some(sp) = sw.chain.as_ref().and_then(|c| c.spine.as_ref()) else { return vec![] };
    let mut out = group_by_key(chains.iter().map(|ch| (chain_key(&sw.point(ch[0]), &sp.axis), ch[0])));
    if sp.from_last {
        out.iter_mut().for_each(|s| s.reverse());
    }
    out
}

/// Where a chained point starts: its neighbour's optimum.
#[derive(Clone)]
pub(crate) struct Chained {
    /// The point whose optimum it is.
    pub(crate) from: usize,
    /// That optimum's variables.
    pub(crate) z: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ChainFile {
    pub(super) axis: Option<String>,
    pub(super) budget: Option<i64>,
    pub(super) iterations: Option<i64>,
    pub(super) infeasible_iterations: Option<i64>,
    pub(super) seeds: Option<i64>,
    pub(super) spine: Option<String>,
    pub(super) spine_from: Option<String>,
    pub(super) refine_345: Option<bool>,
    pub(super) broken_start_budget: Option<i64>,
}

/// The `[chain]` table of a sweep file, checked against the sweep's axes.
pub(super) fn parse(src: &Source, c: &ChainFile, action: Action, axes: &toml::Table, designs: Option<&Designs>) -> Result<ChainSpec> {
    if action != Action::Optimize {
        return Err(src.err("chain", "a chain starts each point from its neighbour's optimum: it needs action = \"optimize\""));
    }
    let design_names: Vec<String> = designs.map_or(vec![], |d| d.axes.iter().map(|a| a.name().to_string()).collect());
    let mut chainable: Vec<String> = vec![];
    for k in axes.keys() {
        if DUTY_AXES.contains(&k.as_str()) {
            if !UNCHAINABLE.contains(&k.as_str()) {
                chainable.push(k.clone());
            }
        } else {
            chainable.extend(design_names.iter().filter(|n| *n == k || n.starts_with(&format!("{k}."))).cloned());
        }
    }
    let axis = match &c.axis {
        Some(a) if chainable.contains(a) => a.clone(),
        Some(a) if UNCHAINABLE.contains(&a.as_str()) => {
            return Err(src.err(
                "chain.axis",
                format!("`{a}` cannot chain: a neighbour's optimum has other variables (chain along one of: {})", chainable.join(", ")),
            ))
        }
        Some(a) => {
            return Err(src.err(
                "chain.axis",
                format!(
                    "`{a}` is not an axis of this sweep (chainable axes: {})",
                    if chainable.is_empty() { "none".to_string() } else { chainable.join(", ") }
                ),
            ))
        }
        None => chainable
            .last()
            .cloned()
            .ok_or_else(|| src.err("chain", "no axis to chain along: give rpm, stroke_deg, dwell_deg or a design axis under [axes]"))?,
    };
    let count = |k: &str, v: Option<i64>, min: i64, default: usize| -> Result<usize> {
        match v {
            None => Ok(default),
            Some(x) if x >= min => Ok(x as usize),
            Some(x) => Err(src.err(&format!("chain.{k}"), format!("value {x} must be >= {min}"))),
        }
    };
    let spine = match (&c.spine, &c.spine_from) {
        (None, None) => None,
        (None, Some(_)) => {
            return Err(src.err("chain.spine_from", "needs a spine: give chain.spine, the axis along which the chains' first points chain"))
        }
        (Some(a), _) if *a == axis => {
            return Err(src.err("chain.spine", format!("`{a}` is the chain's own axis: a spine runs along another one")))
        }
        (Some(a), _) if !chainable.contains(a) => {
            let others: Vec<&str> = chainable.iter().filter(|x| **x != axis).map(String::as_str).collect();
            return Err(src.err(
                "chain.spine",
                format!(
                    "`{a}` cannot carry a spine (axes it can run along: {})",
                    if others.is_empty() { "none".to_string() } else { others.join(", ") }
                ),
            ));
        }
        (Some(a), from) => Some(Spine {
            axis: a.clone(),
            from_last: match from.as_deref() {
                None | Some("first") => false,
                Some("last") => true,
                Some(x) => {
                    return Err(src.err(
                        "chain.spine_from",
                        format!("`{x}`: must be \"first\" or \"last\" (the end of the spine axis, as the file lists it, that starts cold)"),
                    ))
                }
            },
        }),
    };
    Ok(ChainSpec {
        spine,
        refine_345: c.refine_345.unwrap_or(false),
        broken_start_budget: c.broken_start_budget.map(|b| count("broken_start_budget", Some(b), 0, 0)).transpose()?,
        axis,
        budget: count("budget", c.budget, 0, CHAIN_BUDGET)?,
        iterations: count("iterations", c.iterations, 1, CHAIN_ITERATIONS)?,
        infeasible_iterations: count("infeasible_iterations", c.infeasible_iterations, 0, CHAIN_INFEASIBLE_ITERATIONS)?,
        seeds: count("seeds", c.seeds, 0, CHAIN_SEEDS)?,
    })
}
