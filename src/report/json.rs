//! The JSON documents of the command line, as serde types: `ecocam simulate
//! --json` (`SimulateReport`) and `ecocam optimize --json` (`OptimizeReport`).
//! Their keys are an interface: scripts read them.

use crate::law::{MotionLaw, Profile, SegmentSpec};
use crate::opt::bound::{Bound, BoundLevel};
use crate::opt::cam::Limits;
use crate::opt::run::OptResult;
use crate::sim::ideal::IdealResult;
use crate::sim::{Backend, SimResult};
use serde::Serialize;

/// What case ran, for the reports.
#[derive(Clone, Debug, Serialize)]
pub struct CaseInfo {
    /// The machine and profile, in words.
    pub label: String,
    /// Master speed [rpm].
    pub master_rpm: f64,
    /// Master angle of one cycle [deg].
    pub cycle_master_deg: f64,
    /// The law of every move, by name.
    pub laws: Vec<String>,
}

impl CaseInfo {
    /// The case of `profile` as built into `law`.
    pub fn new(label: &str, profile: &Profile, law: &MotionLaw) -> CaseInfo {
        CaseInfo {
            label: label.to_string(),
            master_rpm: profile.master_rpm,
            cycle_master_deg: law.cycle_deg,
            laws: profile
                .segments
                .iter()
                .filter_map(|s| match &s.spec {
                    SegmentSpec::Move { law, .. } => Some(law.name()),
                    _ => None,
                })
                .collect(),
        }
    }
}

/// `ecocam simulate --json`: the result's fields, then the backend that ran
/// (`reference`, `cpu`, `gpu`), the adapter and the case.
#[derive(Clone, Debug, Serialize)]
pub struct SimulateReport<'a> {
    /// The simulation result.
    #[serde(flatten)]
    pub result: &'a SimResult,
    /// Whether it meets the limits `optimize` holds it to (`feasible`,
    /// `violations`), as a sweep row says.
    #[serde(flatten)]
    pub verdict: crate::opt::limits::Verdict,
    /// The backend that ran.
    pub backend: &'a str,
    /// The GPU adapter, when one ran.
    pub adapter: Option<String>,
    /// The case.
    pub case: CaseInfo,
}

/// The baseline of `ecocam optimize`: the profile's own law on the f64 reference.
#[derive(Clone, Debug, Serialize)]
pub struct Baseline {
    /// The baseline law (`345`).
    pub law: &'static str,
    /// Mains energy per cycle [J].
    pub energy_j: f64,
    /// Peak |M_m| [N m].
    pub peak_torque_nm: f64,
    /// Max tracking error [rad].
    pub max_tracking_error_rad: f64,
}

/// One optimum in `ecocam optimize --json`: the result and its saving.
#[derive(Clone, Debug, Serialize)]
pub struct OptimumReport<'a> {
    /// The optimum.
    #[serde(flatten)]
    pub result: &'a OptResult,
    /// Saving against the baseline [%].
    pub saving_pct: f64,
    /// The optimum on the ideal-tracking model [J] (with `OptimizeReport::with_ideal`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ideal_law_j: Option<f64>,
    /// Its share of the saving any law could reach on that model [%].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub share_of_reachable_saving_pct: Option<f64>,
}

/// `ecocam optimize --json`.
#[derive(Clone, Debug, Serialize)]
pub struct OptimizeReport<'a> {
    /// The case, in words.
    pub case: &'a str,
    /// The baseline law.
    pub baseline: Baseline,
    /// One optimum per spline degree.
    pub results: Vec<OptimumReport<'a>>,
    /// The limits the optima meet.
    pub limits: Limits,
    /// The backend asked for.
    pub backend: Backend,
    /// Seed of the population stage.
    pub seed: u64,
    /// The ideal-tracking comparison.
    #[serde(flatten)]
    pub ideal: Option<&'a IdealSummary>,
}

impl<'a> OptimizeReport<'a> {
    /// The report of `results` against the baseline `base`.
    pub fn new(
        case: &'a str,
        base: &SimResult,
        results: &'a [OptResult],
        limits: Limits,
        backend: Backend,
        seed: u64,
    ) -> OptimizeReport<'a> {
        OptimizeReport {
            case,
            baseline: Baseline {
                law: "345",
                energy_j: base.energy_j,
                peak_torque_nm: base.peak_torque_nm,
                max_tracking_error_rad: base.max_tracking_error_rad,
            },
            results: results
                .iter()
                .map(|r| OptimumReport {
                    result: r,
                    saving_pct: crate::opt::saving_pct(r.energy_j, base.energy_j),
                    ideal_law_j: None,
                    share_of_reachable_saving_pct: None,
                })
                .collect(),
            limits,
            backend,
            seed,
            ideal: None,
        }
    }

    /// The same with the ideal-tracking comparison, also per optimum.
    pub fn with_ideal(mut self, ideal: &'a IdealSummary) -> OptimizeReport<'a> {
        for (i, r) in self.results.iter_mut().enumerate() {
            r.ideal_law_j = ideal.ideal_law_j.get(i).copied();
            r.share_of_reachable_saving_pct = ideal.share_of_reachable_saving_pct.get(i).copied();
        }
        self.ideal = Some(ideal);
        self
    }
}

/// The ideal-tracking comparison (`ecocam bound`, and beside each optimum of
/// `ecocam optimize`).
#[derive(Clone, Debug, Serialize)]
pub struct BoundReport<'a> {
    /// The case, in words.
    pub case: &'a str,
    /// The least ideal energy any law could reach [J].
    pub ideal_bound_j: f64,
    /// The profile's own law (3-4-5) on the ideal model [J].
    pub ideal_baseline_j: f64,
    /// The given law on the ideal model [J] (null without one).
    pub ideal_law_j: Option<f64>,
    /// The given law's share of the saving any law could reach [%].
    pub share_of_reachable_saving_pct: Option<f64>,
    /// The bound at every discretisation level.
    pub discretisation: &'a [BoundLevel],
    /// Change between the last two levels, relative.
    pub converged_rel_change: f64,
    /// Peak torque of the bounding law [N m] and the limit it meets.
    pub bound_peak_torque_nm: f64,
    /// The torque limit [N m].
    pub torque_limit_nm: f64,
    /// What the brake would burn on the bounding law (0: the bus never clamps) [J].
    pub bound_brake_j: f64,
    /// The discretisation and the minimisation converged.
    pub converged: bool,
    /// The bounding law meets the torque limit.
    pub feasible: bool,
    /// Why the bound is not one, if it is not.
    pub reason: Option<String>,
}

/// The share [%] of the saving any law could reach (baseline − bound) that a
/// law's energy reaches, all on the ideal model.
fn share_of_reachable(baseline_j: f64, bound_j: f64, law_j: f64) -> f64 {
    100.0 * (baseline_j - law_j) / (baseline_j - bound_j)
}

impl<'a> BoundReport<'a> {
    /// The report of a bound, the baseline and optionally a law, all on the ideal model.
    pub fn new(case: &'a str, b: &'a Bound, base: &IdealResult, law: Option<&IdealResult>, limit: f64) -> BoundReport<'a> {
        BoundReport {
            case,
            ideal_bound_j: b.ideal_bound_j,
            ideal_baseline_j: base.energy_j,
            ideal_law_j: law.map(|l| l.energy_j),
            share_of_reachable_saving_pct: law.map(|l| share_of_reachable(base.energy_j, b.ideal_bound_j, l.energy_j)),
            discretisation: &b.discretisation,
            converged_rel_change: b.converged_rel_change,
            bound_peak_torque_nm: b.ideal.peak_torque_nm,
            torque_limit_nm: limit,
            bound_brake_j: b.ideal.brake_j,
            converged: b.converged,
            feasible: b.feasible,
            reason: b.reason.clone(),
        }
    }

    /// As text.
    pub fn text(&self) -> String {
        let mut s = format!(
            "ecocam bound: {}\nideal-tracking model: the law followed exactly, copper 3/2 R_s (M/k_T)^2 + friction, torque <= {:.2} N m\n",
            self.case, self.torque_limit_nm
        );
        s += "discretisation (intervals per move)   least ideal energy   Gauss-Newton iterations\n";
        for l in self.discretisation {
            s += &format!("  {:>6}                              {:>10.4} J          {:>5}\n", l.intervals, l.energy_j, l.iterations);
        }
        s += &format!(
            "bound: {:.4} J (last refinement changed it by {:.1e}); its peak torque {:.2} N m",
            self.ideal_bound_j, self.converged_rel_change, self.bound_peak_torque_nm
        );
        s += &if self.bound_brake_j > 0.0 {
            format!("; the bus would clamp: {} J to the brake\n", super::fixed(self.bound_brake_j, 4))
        } else {
            "; the DC bus never clamps\n".into()
        };
        s += &format!(
            "3-4-5 law on the same model: {:.4} J (the saving any law could reach: {:.2} %)\n",
            self.ideal_baseline_j,
            crate::opt::saving_pct(self.ideal_bound_j, self.ideal_baseline_j)
        );
        if let (Some(l), Some(p)) = (self.ideal_law_j, self.share_of_reachable_saving_pct) {
            s += &format!("given law on the same model: {l:.4} J: it reaches {p:.1} % of the saving any law could reach on this machine\n");
        }
        if let Some(r) = &self.reason {
            s += &format!("NOT A BOUND: {r}\n");
        }
        s
    }
}

/// The ideal-tracking comparison of `ecocam optimize`: the bound, the baseline
/// and every optimum on the same ideal model.
#[derive(Clone, Debug, Serialize)]
pub struct IdealSummary {
    /// The least ideal energy any law could reach [J].
    pub ideal_bound_j: f64,
    /// The profile's own law on the ideal model [J].
    pub ideal_baseline_j: f64,
    /// Per optimum (in the order of `results`): its ideal energy [J].
    pub ideal_law_j: Vec<f64>,
    /// Per optimum: its share of the saving any law could reach [%].
    pub share_of_reachable_saving_pct: Vec<f64>,
    /// The bound at every discretisation level.
    pub discretisation: Vec<BoundLevel>,
    #[serde(skip)]
    splines: Vec<String>,
}

impl IdealSummary {
    /// The comparison of `results` with the bound `b` and the baseline `base`.
    pub fn new(b: &Bound, base: &IdealResult, results: &[OptResult], m: &crate::machine::Machine) -> crate::Result<IdealSummary> {
        let laws: Vec<f64> =
            results.iter().map(|r| Ok(crate::sim::ideal::ideal_energy(m, &r.profile.build()?).energy_j)).collect::<crate::Result<_>>()?;
        Ok(IdealSummary {
            ideal_bound_j: b.ideal_bound_j,
            ideal_baseline_j: base.energy_j,
            share_of_reachable_saving_pct: laws.iter().map(|l| share_of_reachable(base.energy_j, b.ideal_bound_j, *l)).collect(),
            ideal_law_j: laws,
            discretisation: b.discretisation.clone(),
            splines: results.iter().map(|r| format!("{} n={}", r.spline, r.intervals)).collect(),
        })
    }

    /// The lines of the text report.
    pub fn text(&self) -> String {
        let mut s = format!(
            "Ideal-tracking model (law followed exactly): any law >= {:.3} J, the 3-4-5 law {:.3} J ({:.2} % reachable)\n",
            self.ideal_bound_j,
            self.ideal_baseline_j,
            crate::opt::saving_pct(self.ideal_bound_j, self.ideal_baseline_j)
        );
        for ((name, l), p) in self.splines.iter().zip(&self.ideal_law_j).zip(&self.share_of_reachable_saving_pct) {
            s += &format!(
                "  optimal {name}: {l:.3} J on that model: it reaches {p:.1} % of the saving any law could reach on this machine\n"
            );
        }
        s
    }
}
