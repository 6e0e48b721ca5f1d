//! What one optimisation is given: the solvers' settings (every default
//! written once, beside its reason), the resolution schedule's start, and
//! what it returns (`OptResult`, its stages and levels).

use super::Levels;
use crate::law::{Profile, SplineDegree};
use crate::opt::cam::CamSpec;
use crate::opt::cmaes::CmaesSettings;
use crate::opt::sqp::SqpSettings;
use crate::sim::Execution;

/// Settings of the pipeline's solvers. Every default is written once, in
/// `CmaesSettings`, `SqpSettings` and here.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct OptSettings {
    /// The population stage.
    pub cmaes: CmaesSettings,
    /// The refinement.
    pub sqp: SqpSettings,
    /// Distinct points of the population stage handed to SQP (beside the
    /// start). Default 3: on the reference case the winner came from the best
    /// or second-best point; more seeds cost one batch share each.
    pub seeds: usize,
    /// Seed of the population stage's random stream: same seed, same bits. Default 1.
    pub seed: u64,
    /// Population-stage evaluations at every level after the first, around the
    /// prolonged coarser optimum. Default `REFINE_BUDGET`.
    pub refine_budget: usize,
    /// SQP iterations per seed at every level after the first. Default
    /// `REFINE_ITERATIONS`.
    pub refine_iterations: usize,
    /// With a start (`OptOptions::start` or a coarser optimum), also refine
    /// from the 3-4-5 law (z = 0), as a cold run does. Default false. Measured
    /// on map.toml (docs/sweeps.md, "Chained sweeps"): it brings chained points back
    /// to the cold run's basin where the chain followed a worse branch, for
    /// about twice the refinement's evaluations.
    pub refine_345: bool,
}

/// Default `refine_budget`: 0, the SQP alone from the prolonged optimum (one
/// generation still evaluates the start). Measured on the reference case,
/// cubic 12, 24, 48: see docs/benchmarks.md, "Levels".
pub const REFINE_BUDGET: usize = 0;

/// Default `refine_iterations`: 200. Measured on the reference case, cubic
/// 12, 24, 48: 40 iterations (the first level's) stopped at 27.99 J at n = 48,
/// 1.2 % above the 27.66 J that 200 reach; the SQP then stops by itself (153).
pub const REFINE_ITERATIONS: usize = 200;

impl OptSettings {
    /// Every setting within its rule, or the first that is not, named by field.
    pub fn validate(&self) -> crate::Result<()> {
        self.cmaes.validate()?;
        self.sqp.validate()
    }
}

impl Default for OptSettings {
    fn default() -> Self {
        OptSettings {
            cmaes: CmaesSettings::default(),
            sqp: SqpSettings::default(),
            seeds: 3,
            seed: 1,
            refine_budget: REFINE_BUDGET,
            refine_iterations: REFINE_ITERATIONS,
            refine_345: false,
        }
    }
}

/// One optimisation: the problem, the solver settings, the execution.
#[derive(Clone, Debug, PartialEq)]
pub struct OptOptions {
    /// What is optimised (`problem.intervals`: the finest level, or the first for `Levels::Auto`).
    pub problem: CamSpec,
    /// The resolution schedule.
    pub levels: Levels,
    /// How.
    pub settings: OptSettings,
    /// Where.
    pub exec: Execution,
    /// Variables to start from (`OptResult::z` of a neighbouring point: z is
    /// stroke-relative, so it carries over to another stroke, speed or
    /// machine). Default `None`: the 3-4-5 law. With a start only the finest
    /// level runs (the start is already a finest-level optimum), and the start
    /// competes on the f64 check, so the result is never worse than it.
    pub start: Option<Vec<f64>>,
}

impl OptOptions {
    /// The defaults for moves of the given spline degree.
    pub fn new(degree: SplineDegree) -> OptOptions {
        OptOptions {
            problem: CamSpec::new(degree),
            levels: Levels::Halving,
            settings: OptSettings::default(),
            exec: Execution::default(),
            start: None,
        }
    }
}

/// Where a level's search starts.
#[derive(Clone, Debug)]
pub(super) enum Start {
    /// The 3-4-5 samples, `z = 0`.
    Law345,
    /// A coarser level's optimum, prolonged exactly.
    Prolonged(Profile),
    /// Given variables.
    Variables(Vec<f64>),
}

/// The kind of a stage of an optimisation (its JSON `name`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum StageKind {
    /// The population search (`cma-es`).
    #[serde(rename = "cma-es")]
    Cmaes,
    /// The local refinement (`sqp`).
    #[serde(rename = "sqp")]
    Sqp,
    /// The candidates re-simulated on the f64 reference (`f64 check`).
    #[serde(rename = "f64 check")]
    F64Verify,
    /// Several axes: each axis optimised alone on its own bus.
    #[serde(rename = "each axis alone")]
    EachAxisAlone,
    /// Several axes: the scans of every free phase.
    #[serde(rename = "phase scans")]
    PhaseScans,
    /// Several axes: the SQP over every axis's variables and phases.
    #[serde(rename = "joint sqp")]
    JointSqp,
}

impl StageKind {
    /// The stage's name in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            StageKind::Cmaes => "cma-es",
            StageKind::Sqp => "sqp",
            StageKind::F64Verify => "f64 check",
            StageKind::EachAxisAlone => "each axis alone",
            StageKind::PhaseScans => "phase scans",
            StageKind::JointSqp => "joint sqp",
        }
    }
}

impl std::fmt::Display for StageKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// Iterations, evaluations and time of one stage.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Stage {
    /// Which stage.
    pub name: StageKind,
    /// Generations or iterations.
    pub iterations: usize,
    /// Points evaluated.
    pub evaluations: usize,
    /// Wall time [s].
    pub seconds: f64,
    /// What stopped the stage, where it says: a population search that
    /// stagnated before its budget, an SQP's reason (JSON: its words).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop: Option<StageStop>,
}

/// Why a stage stopped, typed: the population search's or the SQP's own reason.
#[derive(Clone, Debug, PartialEq)]
pub enum StageStop {
    /// The population search stopped before its budget.
    Cmaes(crate::opt::cmaes::CmaesStop),
    /// Why the SQP of the best seed stopped.
    Sqp(crate::opt::sqp::SqpStatus),
}

impl std::fmt::Display for StageStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StageStop::Cmaes(c) => write!(f, "{c}"),
            StageStop::Sqp(s) => write!(f, "{s}"),
        }
    }
}

impl serde::Serialize for StageStop {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl Stage {
    /// A stage without a typed stop (phase scans, checks), timed from `since`.
    pub fn timed(name: StageKind, iterations: usize, evaluations: usize, since: std::time::Instant) -> Stage {
        Stage { name, iterations, evaluations, seconds: since.elapsed().as_secs_f64(), stop: None }
    }

    /// The stage of an SQP over `refined` seeds: its most iterations,
    /// `evaluations` points and `seconds`.
    pub fn of_sqp(name: StageKind, refined: &[crate::opt::sqp::SqpResult], evaluations: usize, seconds: f64) -> Stage {
        // The best seed's reason (the ranking the stage's caller uses).
        let best = refined.iter().min_by(|a, b| a.rank_key().rank_cmp(&b.rank_key()));
        Stage {
            name,
            iterations: refined.iter().map(|r| r.iterations).max().unwrap_or(0),
            evaluations,
            seconds,
            stop: best.map(|r| StageStop::Sqp(r.status.clone())),
        }
    }
}

/// The optimal law of one spline degree and what it measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct OptResult {
    /// `cubic` or `quintic`.
    pub spline: String,
    /// Intervals per move.
    pub intervals: usize,
    /// Mains energy of the optimum on the f64 reference [J].
    pub energy_j: f64,
    /// The same on the backend that optimised (f32).
    pub energy_batch_j: f64,
    /// Peak |M_m| on the f64 reference [N m].
    pub peak_torque_nm: f64,
    /// Max tracking error on the f64 reference [rad].
    pub max_tracking_error_rad: f64,
    /// RMS phase current on the f64 reference [A].
    pub rms_current_a: f64,
    /// RMS motor torque on the f64 reference [N m].
    pub rms_torque_nm: f64,
    /// Every limit holds on the f64 reference.
    pub feasible: bool,
    /// The most violated constraint, when infeasible.
    pub violated: Option<String>,
    /// Every violated limit, the worst first (empty when feasible).
    pub violations: Vec<String>,
    /// Points evaluated in all.
    pub evaluations: usize,
    /// Wall time [s].
    pub seconds: f64,
    /// Knots q_0 … q_n of each move [deg].
    pub points: Vec<Vec<f64>>,
    /// The optimum's variables (free via-points as `(q − q_345)/stroke`): a
    /// start for a neighbouring point (`OptOptions::start`).
    #[serde(skip)]
    pub z: Vec<f64>,
    /// The stages in order.
    pub stages: Vec<Stage>,
    /// The optimal law as a profile.
    #[serde(skip)]
    pub profile: Profile,
    /// Every resolution level, coarse to fine (the last is this result).
    pub levels: Vec<Level>,
    /// Why `--intervals auto` ran no finer level (the gain, the cap); absent
    /// for the other schedules.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub levels_stop: Option<String>,
}

/// One resolution level of a nested optimisation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Level {
    /// Intervals per move.
    pub intervals: usize,
    /// Mains energy of the level's optimum on the f64 reference [J].
    pub energy_j: f64,
    /// Saving against the profile's own law [%] (absent if it does not simulate).
    pub saving_pct: Option<f64>,
    /// Every limit holds.
    pub feasible: bool,
    /// Points evaluated at this level.
    pub evaluations: usize,
    /// Wall time of this level [s].
    pub seconds: f64,
}

impl Level {
    pub(super) fn of(r: &OptResult, baseline_j: Option<f64>) -> Level {
        Level {
            intervals: r.intervals,
            energy_j: r.energy_j,
            saving_pct: baseline_j.map(|b| crate::opt::saving_pct(r.energy_j, b)),
            feasible: r.feasible,
            evaluations: r.evaluations,
            seconds: r.seconds,
        }
    }
}
