//! Backends behind one call: `auto` (a hardware GPU if there is one, else the
//! CPU batch), `gpu`, `cpu` (the f32 batch kernel on rayon) and `reference`
//! (the f64 simulator, one law per rayon task).

use super::batch::{run_cpu, ArithMode, BatchMachine, BatchOut, Candidates};
use super::gpu::Gpu;
use super::{simulate, SimOptions, SimResult};
use crate::error::{Error, Result};
use crate::law::{LawSpec, MotionLaw, Profile, SegmentSpec, SplineBasis, SplineDegree};
use crate::machine::Machine;
use crate::rng::Rng;
use rayon::prelude::*;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    Auto,
    Gpu,
    Cpu,
    Reference,
}

/// Evaluates many laws on one machine with the chosen backend.
pub struct Evaluator {
    pub backend: Backend,
    gpu: Option<Gpu>,
    /// Arithmetic of the CPU batch kernel: the canonical mode, or the GPU's
    /// so that a fallback reproduces the GPU's bits.
    pub cpu_mode: ArithMode,
    /// Said once when the GPU fails and the CPU takes over.
    pub notice: Option<String>,
}

impl Evaluator {
    pub fn new(backend: Backend) -> Result<Evaluator> {
        let mut e = Evaluator { backend, gpu: None, cpu_mode: ArithMode::default(), notice: None };
        match backend {
            Backend::Gpu => {
                let g = Gpu::new()?;
                e.cpu_mode = g.arith;
                e.gpu = Some(g);
            }
            Backend::Auto => {
                // A software adapter (llvmpipe) is slower than the CPU kernel: auto skips it.
                if let Ok(g) = Gpu::new() {
                    if g.info.device_type != "Cpu" {
                        e.cpu_mode = g.arith;
                        e.gpu = Some(g);
                    }
                }
            }
            Backend::Cpu | Backend::Reference => {}
        }
        Ok(e)
    }

    /// The backend that actually runs: `auto` resolved.
    pub fn active(&self) -> &'static str {
        match (self.backend, &self.gpu) {
            (Backend::Reference, _) => "reference",
            (_, Some(_)) => "gpu",
            _ => "cpu",
        }
    }

    pub fn gpu_name(&self) -> Option<&str> {
        self.gpu.as_ref().map(|g| g.info.name.as_str())
    }

    /// Run a prepared batch on the batch backends, falling back to the CPU (in
    /// the GPU's arithmetic) if the GPU fails; the notice says so once.
    pub fn run_batch(&mut self, bm: &BatchMachine, c: &Candidates) -> BatchOut {
        if let Some(g) = self.gpu.as_mut() {
            match g.run(bm, c) {
                Ok(o) => return o,
                Err(e) => {
                    let msg = format!("ecocam: {e}; continuing on the CPU with the GPU's arithmetic ({:?})", self.cpu_mode);
                    eprintln!("{msg}");
                    self.notice = Some(msg);
                    self.gpu = None;
                }
            }
        }
        run_cpu(bm, c, self.cpu_mode)
    }

    /// Evaluate laws; each result is its own (a diverged law does not stop the rest).
    pub fn evaluate(&mut self, m: &Machine, laws: &[MotionLaw]) -> Vec<Result<SimResult>> {
        let bm = (self.backend != Backend::Reference).then(|| BatchMachine::new(m));
        self.evaluate_prepared(m, bm.as_ref(), laws)
    }

    /// The same with the machine already prepared for the batch kernels
    /// (`None` only for the reference backend).
    pub fn evaluate_prepared(&mut self, m: &Machine, bm: Option<&BatchMachine>, laws: &[MotionLaw]) -> Vec<Result<SimResult>> {
        match bm {
            Some(bm) if self.backend != Backend::Reference => {
                let (c, bad) = candidates(m, laws);
                let out = self.run_batch(bm, &c);
                collect(&out, &c, bad)
            }
            _ => reference_all(m, laws),
        }
    }

    /// Without a GPU the evaluator holds no state: callers may then evaluate
    /// concurrently through `CpuEvaluator` instead of taking turns.
    pub fn cpu_only(&self) -> Option<CpuEvaluator> {
        self.gpu.is_none().then_some(CpuEvaluator { reference: self.backend == Backend::Reference, mode: self.cpu_mode })
    }
}

/// A stateless CPU evaluator (batch kernel, or the f64 reference).
#[derive(Clone, Copy, Debug)]
pub struct CpuEvaluator {
    pub reference: bool,
    pub mode: ArithMode,
}

impl CpuEvaluator {
    pub fn evaluate(&self, m: &Machine, bm: &BatchMachine, laws: &[MotionLaw]) -> Vec<Result<SimResult>> {
        if self.reference {
            return reference_all(m, laws);
        }
        let (c, bad) = candidates(m, laws);
        collect(&run_cpu(bm, &c, self.mode), &c, bad)
    }
}

/// The f64 reference on every law, one rayon task each.
fn reference_all(m: &Machine, laws: &[MotionLaw]) -> Vec<Result<SimResult>> {
    laws.par_iter().map(|l| simulate(m, l, &SimOptions::default())).collect()
}

fn candidates(m: &Machine, laws: &[MotionLaw]) -> (Candidates, Vec<Option<Error>>) {
    let mut c = Candidates::default();
    let mut bad: Vec<Option<Error>> = vec![];
    for l in laws {
        match c.push(l, m.drive.t_i) {
            Ok(()) => bad.push(None),
            Err(e) => bad.push(Some(e)),
        }
    }
    (c, bad)
}

/// Results in the order of the laws, the refused ones as their errors.
fn collect(out: &BatchOut, c: &Candidates, bad: Vec<Option<Error>>) -> Vec<Result<SimResult>> {
    let mut k = 0;
    bad.into_iter()
        .map(|b| match b {
            Some(e) => Err(e),
            None => {
                let r = out.result(k, c);
                k += 1;
                r
            }
        })
        .collect()
}

/// Random candidates for checks and benchmarks: the reference cycle at a
/// master speed in [100, 1000] rpm, a stroke in [20, 160]°, cubic or quintic
/// splines with 6 to 16 intervals, via-points perturbed from the 3-4-5 start.
pub fn random_laws(n: usize, seed: u64) -> Vec<MotionLaw> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| {
            let rpm = rng.range(100.0, 1000.0);
            let stroke = rng.range(20.0, 160.0);
            let degree = if rng.uniform() < 0.5 { SplineDegree::Cubic } else { SplineDegree::Quintic };
            let intervals = 6 + rng.below(11);
            let basis = SplineBasis::new(degree, intervals).unwrap();
            let mut p = Profile::reference().with_rpm(rpm).unwrap().with_stroke(stroke).unwrap();
            let mut at = p.start_deg;
            for seg in &mut p.segments {
                if let SegmentSpec::Move { to_deg, law } = &mut seg.spec {
                    // Via-points perturbed by up to 3 % of the stroke.
                    let free = basis.from_345(at, *to_deg).iter().map(|q| q + 0.03 * stroke * (2.0 * rng.uniform() - 1.0)).collect();
                    *law = LawSpec::Spline { degree, intervals, free_deg: Some(free) };
                    at = *to_deg;
                }
            }
            p.build().unwrap()
        })
        .collect()
}
