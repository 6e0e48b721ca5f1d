//! CMA-ES (Hansen's (μ/μ_w, λ) evolution strategy) with an ask/tell interface:
//! one generation is one batch call. Points are clamped into the box before
//! they are evaluated, and the clamped point is what the distribution learns
//! from; ranking is feasibility-first (Deb's rule) on a key the caller gives.

use crate::rng::Rng;
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use std::cmp::Ordering;

/// Settings of the population stage. Every default is written here once.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CmaesSettings {
    /// Points per generation λ. Default 64: one generation is one batch call,
    /// 8 chunks of the CPU kernel's 8 lanes (Hansen's default for 18
    /// variables would be 12; larger populations search more globally).
    pub population: usize,
    /// Evaluations of the stage. Default 20 000: the budget of the main job's
    /// Table 2 (`ecocam optimize --budget`), about 4 s per spline on 2 cores.
    pub budget: usize,
    /// Initial step σ₀ in variable units. Default `None`: the problem's own
    /// suggestion (`CamProblem::suggested_sigma`, from the torque limit);
    /// measured, a fixed σ₀ ended sweep points on laws costing up to 2× the
    /// 3-4-5 law.
    pub sigma0: Option<f64>,
    /// Evaluations of the stage when it has a start (`OptOptions::start`) that
    /// breaks a limit of this problem, decided after the first generation
    /// (which evaluates the start). Default `None`: `budget`. A neighbour's
    /// optimum carried past the torque limit is where a short refinement
    /// fails; measured on map.toml (docs/sweeps.md, "Chained sweeps").
    pub broken_start_budget: Option<usize>,
}

impl CmaesSettings {
    /// Every setting within its rule, or the first that is not, named by field
    /// (Clarabel's `validate`): nothing is clamped silently.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |field: &str, v: String, rule: &str| Err(crate::Error::input(format!("CmaesSettings.{field} = {v}: {rule}")));
        if self.population < MIN_POPULATION {
            return bad("population", self.population.to_string(), "a generation needs at least 4 points (half of them recombine)");
        }
        if let Some(s) = self.sigma0 {
            if !(s.is_finite() && s > 0.0) {
                return bad("sigma0", s.to_string(), "the initial step must be a finite number > 0 (or None: the problem's own)");
            }
        }
        if self.broken_start_budget == Some(0) {
            return bad("broken_start_budget", "0".into(), "must be at least 1 (or None: the budget)");
        }
        Ok(())
    }
}

/// The fewest points of a generation: μ = λ/2 of them recombine.
pub const MIN_POPULATION: usize = 4;

/// Why a population stage stopped before its budget (argmin's typed
/// termination): its JSON and text are the words of `Display`.
#[derive(Clone, Debug, PartialEq)]
pub enum CmaesStop {
    /// No improvement above `rel` relative in `generations` generations.
    Stagnation {
        /// The window [generations].
        generations: usize,
        /// The relative improvement that counts.
        rel: f64,
        /// Evaluations used.
        used: usize,
        /// The stage's budget of evaluations.
        budget: usize,
    },
}

impl std::fmt::Display for CmaesStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CmaesStop::Stagnation { generations, rel, used, budget } => {
                write!(f, "stagnation: no improvement above {rel:e} relative in {generations} generations ({used} of its budget of {budget} evaluations used)")
            }
        }
    }
}

impl serde::Serialize for CmaesStop {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl Default for CmaesSettings {
    fn default() -> Self {
        CmaesSettings { population: 64, budget: 20_000, sigma0: None, broken_start_budget: None }
    }
}

/// Feasibility-first ranking key (Deb's rule): every feasible point before
/// every infeasible one; feasible points by cost, infeasible ones by violation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RankKey {
    /// The point breaks a constraint (or did not evaluate).
    pub infeasible: bool,
    /// Cost when feasible, violation when not.
    pub value: f64,
}

impl RankKey {
    /// The key of a point of cost `f` and constraint violation `violation` (≥ 0).
    pub fn new(f: f64, violation: f64) -> RankKey {
        if violation > 0.0 || !f.is_finite() {
            RankKey { infeasible: true, value: if violation.is_finite() { violation } else { f64::INFINITY } }
        } else {
            RankKey { infeasible: false, value: f }
        }
    }
    /// The key of a verified result: feasible ones by cost, before every
    /// infeasible one.
    pub fn feasible_first(f: f64, feasible: bool) -> RankKey {
        RankKey::new(f, (!feasible) as u8 as f64)
    }
    /// A point that could not be evaluated: last of all.
    pub const FAILED: RankKey = RankKey { infeasible: true, value: f64::INFINITY };
    /// The total order of the ranking (`total_cmp` on the value).
    pub fn rank_cmp(&self, o: &RankKey) -> Ordering {
        self.infeasible.cmp(&o.infeasible).then(self.value.total_cmp(&o.value))
    }
}

/// CMA-ES state.
pub struct Cmaes {
    n: usize,
    /// Points per generation λ.
    pub lambda: usize,
    mu: usize,
    w: Vec<f64>,
    mueff: f64,
    cs: f64,
    ds: f64,
    cc: f64,
    c1: f64,
    cmu: f64,
    chi_n: f64,
    /// Mean of the distribution.
    pub mean: DVector<f64>,
    /// Global step size σ.
    pub sigma: f64,
    c: DMatrix<f64>,
    b: DMatrix<f64>,
    d: DVector<f64>,
    ps: DVector<f64>,
    pc: DVector<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    rng: Rng,
    /// Generations told so far.
    pub generation: usize,
    eigen_age: usize,
}

impl Cmaes {
    /// A distribution centred on `x0` with step `sigma0`, inside the box
    /// `bounds` (lower, upper), `settings.population` points per generation
    /// (at least `MIN_POPULATION`: `CmaesSettings::validate`), drawing from
    /// the stream `seed`.
    pub fn new(x0: &[f64], sigma0: f64, bounds: (Vec<f64>, Vec<f64>), settings: &CmaesSettings, seed: u64) -> Cmaes {
        let (lo, hi) = bounds;
        let sigma = sigma0;
        let n = x0.len();
        debug_assert!(settings.population >= MIN_POPULATION, "CmaesSettings::validate");
        let lambda = settings.population;
        let mu = lambda / 2;
        let mut w: Vec<f64> = (0..mu).map(|i| ((mu as f64) + 0.5).ln() - ((i + 1) as f64).ln()).collect();
        let sw: f64 = w.iter().sum();
        w.iter_mut().for_each(|x| *x /= sw);
        let mueff = 1.0 / w.iter().map(|x| x * x).sum::<f64>();
        let nf = n as f64;
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let ds = 1.0 + 2.0 * (((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + cs;
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let c1 = 2.0 / ((nf + 1.3).powi(2) + mueff);
        let cmu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0).powi(2) + mueff));
        Cmaes {
            n,
            lambda,
            mu,
            w,
            mueff,
            cs,
            ds,
            cc,
            c1,
            cmu,
            chi_n: nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf)),
            mean: DVector::from_column_slice(x0),
            sigma,
            c: DMatrix::identity(n, n),
            b: DMatrix::identity(n, n),
            d: DVector::from_element(n, 1.0),
            ps: DVector::zeros(n),
            pc: DVector::zeros(n),
            lo,
            hi,
            rng: Rng::new(seed),
            generation: 0,
            eigen_age: 0,
        }
    }

    /// The next generation's points (already inside the box).
    pub fn ask(&mut self) -> Vec<DVector<f64>> {
        (0..self.lambda)
            .map(|_| {
                let z = DVector::from_iterator(self.n, (0..self.n).map(|_| self.rng.normal()));
                let y = &self.b * z.component_mul(&self.d);
                let x = &self.mean + self.sigma * y;
                DVector::from_iterator(self.n, (0..self.n).map(|i| x[i].clamp(self.lo[i], self.hi[i])))
            })
            .collect()
    }

    /// Update from the evaluated generation and its ranking keys.
    pub fn tell(&mut self, xs: &[DVector<f64>], keys: &[RankKey]) {
        let n = self.n as f64;
        let mut order: Vec<usize> = (0..xs.len()).collect();
        order.sort_by(|&a, &b| keys[a].rank_cmp(&keys[b]).then(a.cmp(&b)));
        let old = self.mean.clone();
        let ys: Vec<DVector<f64>> = order[..self.mu].iter().map(|&k| (&xs[k] - &old) / self.sigma).collect();
        let mut yw = DVector::zeros(self.n);
        for (wi, y) in self.w.iter().zip(&ys) {
            yw += *wi * y;
        }
        self.mean = &old + self.sigma * &yw;
        // C^{-1/2} yw = B D^{-1} Bᵀ yw
        let cinv = &self.b * DMatrix::from_diagonal(&self.d.map(|x| 1.0 / x)) * self.b.transpose();
        self.ps = (1.0 - self.cs) * &self.ps + (self.cs * (2.0 - self.cs) * self.mueff).sqrt() * (&cinv * &yw);
        let gen = (self.generation + 1) as f64;
        let hsig = self.ps.norm() / (1.0 - (1.0 - self.cs).powf(2.0 * gen)).sqrt() / self.chi_n < 1.4 + 2.0 / (n + 1.0);
        let hs = if hsig { 1.0 } else { 0.0 };
        self.pc = (1.0 - self.cc) * &self.pc + hs * (self.cc * (2.0 - self.cc) * self.mueff).sqrt() * &yw;
        let mut rank_mu = DMatrix::zeros(self.n, self.n);
        for (wi, y) in self.w.iter().zip(&ys) {
            rank_mu += *wi * y * y.transpose();
        }
        let dh = (1.0 - hs) * self.cc * (2.0 - self.cc);
        self.c = (1.0 - self.c1 - self.cmu) * &self.c + self.c1 * (&self.pc * self.pc.transpose() + dh * &self.c) + self.cmu * rank_mu;
        self.sigma *= ((self.cs / self.ds) * (self.ps.norm() / self.chi_n - 1.0)).exp();
        self.generation += 1;
        self.eigen_age += 1;
        if self.eigen_age as f64 > 1.0 / ((self.c1 + self.cmu) * n * 10.0) {
            self.eigen_age = 0;
            let c = 0.5 * (&self.c + self.c.transpose());
            let e = SymmetricEigen::new(c.clone());
            self.c = c;
            self.b = e.eigenvectors;
            self.d = e.eigenvalues.map(|v| v.max(1e-30).sqrt());
        }
    }

    /// Largest standard deviation of the distribution along a coordinate.
    pub fn spread(&self) -> f64 {
        self.sigma * (0..self.n).map(|i| self.c[(i, i)].sqrt()).fold(0.0, f64::max)
    }
}
