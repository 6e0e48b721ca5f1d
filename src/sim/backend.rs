//! Backends behind one call: `auto` (a hardware GPU if there is one, else the
//! CPU batch), `gpu`, `cpu` (the f32 batch kernel on rayon) and `reference`
//! (the f64 simulator, one law per rayon task).

use super::batch::{avx512, best_lanes, run_cpu_width, validate_lanes, ArithMode, BatchMachine, BatchOut, Candidates};
use super::gpu::{ChunkSource, Gpu, GpuSettings};
use super::{simulate, SimOptions, SimResult};
use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::Machine;
use rayon::prelude::*;

/// Which simulator evaluates the laws.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// A hardware GPU if there is one, else the CPU batch.
    Auto,
    /// The WGSL kernel on a GPU (llvmpipe included).
    Gpu,
    /// The f32 batch kernel on the CPU (rayon).
    Cpu,
    /// The f64 reference simulator, one law per rayon task.
    Reference,
}

/// Where and how simulations run: set once by the caller (the command line,
/// from its flags, with the environment variables named below as fallbacks)
/// and handed down; nothing in the library reads the environment.
#[derive(Clone, Debug, PartialEq)]
pub struct Execution {
    /// Backend of the batch evaluations. Default `auto`.
    pub backend: Backend,
    /// Arithmetic of the CPU batch. Default `None`: canonical (fused), or
    /// the GPU's when one runs.
    pub arith: Option<ArithMode>,
    /// Lane width of the CPU batch kernel, 1, 8 or 16 (`--lanes`). Default
    /// `None`: `best_lanes()` for this CPU. Every width gives the same bits.
    pub lanes: Option<usize>,
    /// How a GPU is opened.
    pub gpu: GpuSettings,
}

impl Default for Execution {
    fn default() -> Self {
        Execution { backend: Backend::Auto, arith: None, lanes: None, gpu: GpuSettings::default() }
    }
}

impl Execution {
    /// The defaults on `backend`.
    pub fn on(backend: Backend) -> Execution {
        Execution { backend, ..Execution::default() }
    }
    /// The CPU kernel's lane width: `lanes`, else the CPU's best.
    pub fn lane_width(&self) -> usize {
        self.lanes.unwrap_or_else(best_lanes)
    }
}

/// Evaluate the items that were built and put each failure back in its place:
/// `eval` gets the `Ok` items in order and returns one result for each.
pub fn in_order<T, U>(items: Vec<Result<T>>, eval: impl FnOnce(&[T]) -> Vec<Result<U>>) -> Vec<Result<U>> {
    let mut ok = Vec::with_capacity(items.len());
    let errs: Vec<Option<Error>> = items
        .into_iter()
        .map(|it| match it {
            Ok(t) => {
                ok.push(t);
                None
            }
            Err(e) => Some(e),
        })
        .collect();
    let mut res = eval(&ok).into_iter();
    errs.into_iter().map(|e| e.map_or_else(|| res.next().expect("one result per built item"), Err)).collect()
}

/// The laws as batch candidates, run by `run`, decoded in the laws' order;
/// a law the batch kernels cannot take comes back as its error.
fn batch_in_order(m: &Machine, laws: &[MotionLaw], run: impl FnOnce(&Candidates) -> BatchOut) -> Vec<Result<SimResult>> {
    let on: Vec<(usize, &MotionLaw)> = laws.iter().map(|l| (0, l)).collect();
    batch_in_order_on(&[m], &on, run)
}

/// The same for laws each on one of several machines (`(machine, law)`).
fn batch_in_order_on(ms: &[&Machine], laws: &[(usize, &MotionLaw)], run: impl FnOnce(&Candidates) -> BatchOut) -> Vec<Result<SimResult>> {
    let Built { c, built } = Built::new(ms, laws);
    in_order(built, |ok| {
        let out = run(&c);
        (0..ok.len()).map(|k| out.result(k, &c)).collect()
    })
}

/// Laws built for the batch kernels: their candidates and, per law, whether
/// it was built (a law the kernels cannot take keeps its error here).
struct Built {
    c: Candidates,
    built: Vec<Result<()>>,
}

impl Built {
    fn new(ms: &[&Machine], laws: &[(usize, &MotionLaw)]) -> Built {
        let mut c = Candidates::default();
        let built =
            laws.iter().map(|&(k, l)| super::validate_resolution(ms[k], l).and_then(|_| c.push_on(l, ms[k].drive.t_i, k as u32))).collect();
        Built { c, built }
    }
}

impl ChunkSource for Built {
    fn candidates(&self) -> &Candidates {
        &self.c
    }
}

/// Evaluate laws on the GPU as a stream of chunks (`Gpu::run_stream`): the
/// host builds chunk k+1 and decodes chunk k-1 while the GPU runs chunk k.
fn gpu_in_order_on(g: &mut Gpu, ms: &[&Machine], bms: &[&BatchMachine], laws: &[(usize, &MotionLaw)]) -> Result<Vec<Result<SimResult>>> {
    let per = g.chunk_len(laws.len());
    let mut rest = laws.chunks(per);
    let mut res = Vec::with_capacity(laws.len());
    // Candidates built before this chunk: a divergence names its place in the whole batch.
    let mut before = 0;
    g.run_stream(
        bms,
        || rest.next().map(|chunk| Built::new(ms, chunk)),
        |b, out| {
            let n = b.c.len();
            res.extend(in_order(b.built, |ok| (0..ok.len()).map(|k| out.result_as(k, &b.c, before + k)).collect()));
            before += n;
        },
    )?;
    Ok(res)
}

/// Evaluates many laws on one machine with the chosen backend.
pub struct Evaluator {
    /// The backend asked for.
    pub backend: Backend,
    gpu: Option<Gpu>,
    /// Arithmetic of the CPU batch kernel: the canonical mode, or the GPU's
    /// so that a fallback reproduces the GPU's bits.
    pub cpu_mode: ArithMode,
    /// Lane width of the CPU batch kernel.
    pub lanes: usize,
    notices: Vec<String>,
}

impl Evaluator {
    /// Open `backend` with the default execution settings.
    pub fn new(backend: Backend) -> Result<Evaluator> {
        Self::open(&Execution::on(backend))
    }

    /// Open the execution's backend (`gpu` fails without an adapter; `auto`
    /// falls back to the CPU silently) with its lanes and arithmetic.
    pub fn open(x: &Execution) -> Result<Evaluator> {
        if let Some(w) = x.lanes {
            validate_lanes(w)?;
        }
        let mut e = Evaluator { backend: x.backend, gpu: None, cpu_mode: ArithMode::default(), lanes: x.lane_width(), notices: vec![] };
        match x.backend {
            Backend::Gpu => {
                let mut g = Gpu::open(&x.gpu)?;
                e.notices.extend(g.driver_notes.drain(..).map(|n| format!("GPU driver: {n}")));
                e.cpu_mode = g.arith;
                e.gpu = Some(g);
            }
            Backend::Auto => {
                // A software adapter (llvmpipe) is slower than the CPU kernel: auto skips it.
                if let Ok(mut g) = Gpu::open(&x.gpu) {
                    e.notices.extend(g.driver_notes.drain(..).map(|n| format!("GPU driver: {n}")));
                    if g.info.device_type != "Cpu" {
                        e.cpu_mode = g.arith;
                        e.gpu = Some(g);
                    }
                }
            }
            Backend::Cpu | Backend::Reference => {}
        }
        if let Some(a) = x.arith {
            e.cpu_mode = a;
        }
        if e.lanes == 16 && x.backend != Backend::Reference && avx512().is_some_and(|c| !c.same_bits) {
            e.notices.push(format!(
                "the AVX-512F kernel gave other bits than the 8-lane kernel in its start-up check; 16 lanes run as two 8-lane halves (please report this CPU: {})",
                super::batch::cpu_model()
            ));
        }
        Ok(e)
    }

    /// What happened that the user should know (a GPU that failed and the
    /// CPU took over, a start-up check that failed), taken once.
    pub fn take_notices(&mut self) -> Vec<String> {
        let mut n = std::mem::take(&mut self.notices);
        if let Some(g) = self.gpu.as_ref() {
            n.extend(g.take_errors().into_iter().map(|e| format!("GPU error: {e}")));
        }
        n
    }

    /// The backend that actually runs: `auto` resolved.
    pub fn active(&self) -> &'static str {
        match (self.backend, &self.gpu) {
            (Backend::Reference, _) => "reference",
            (_, Some(_)) => "gpu",
            _ => "cpu",
        }
    }

    /// The GPU adapter's name, when one runs.
    pub fn gpu_name(&self) -> Option<&str> {
        self.gpu.as_ref().map(|g| g.info.name.as_str())
    }

    /// The GPU failed: note it and continue on the CPU in its arithmetic.
    fn gpu_failed(&mut self, e: Error) {
        self.notices.push(format!("{e}; continuing on the CPU with the GPU's arithmetic ({:?})", self.cpu_mode));
        self.gpu = None;
    }

    /// Candidates per GPU chunk (`Gpu::chunk`); no effect without a GPU.
    pub fn set_gpu_chunk(&mut self, chunk: usize) {
        if let Some(g) = self.gpu.as_mut() {
            g.chunk = chunk.max(1);
        }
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
                let on: Vec<(usize, &MotionLaw)> = laws.iter().map(|l| (0, l)).collect();
                self.batch_on(&[m], &[bm], &on)
            }
            _ => reference_all(m, laws),
        }
    }

    /// Evaluate laws each on one of several machines, in one batch call:
    /// `machines[k]` is a machine with its batch preparation (`None` only for
    /// the reference backend), `laws` are `(k, law)`.
    pub fn evaluate_on(&mut self, machines: &[(&Machine, Option<&BatchMachine>)], laws: &[(usize, &MotionLaw)]) -> Vec<Result<SimResult>> {
        let ms: Vec<&Machine> = machines.iter().map(|(m, _)| *m).collect();
        let bms: Option<Vec<&BatchMachine>> = machines.iter().map(|(_, b)| *b).collect();
        match bms {
            Some(bms) if self.backend != Backend::Reference => self.batch_on(&ms, &bms, laws),
            _ => laws.par_iter().map(|&(k, l)| simulate(ms[k], l, &SimOptions::default())).collect(),
        }
    }

    /// The batch backends on laws each on one of several machines: streamed
    /// through the GPU, or (without one, or after it failed) the CPU batch.
    fn batch_on(&mut self, ms: &[&Machine], bms: &[&BatchMachine], laws: &[(usize, &MotionLaw)]) -> Vec<Result<SimResult>> {
        if let Some(g) = self.gpu.as_mut() {
            match gpu_in_order_on(g, ms, bms, laws) {
                Ok(r) => return r,
                Err(e) => self.gpu_failed(e),
            }
        }
        batch_in_order_on(ms, laws, |c| run_cpu_width(bms, c, self.cpu_mode, self.lanes))
    }

    /// Without a GPU the evaluator holds no state: callers may then evaluate
    /// concurrently through `CpuEvaluator` instead of taking turns.
    pub fn cpu_only(&self) -> Option<CpuEvaluator> {
        self.gpu.is_none().then_some(CpuEvaluator { reference: self.backend == Backend::Reference, mode: self.cpu_mode, lanes: self.lanes })
    }
}

/// A stateless CPU evaluator (batch kernel, or the f64 reference).
#[derive(Clone, Copy, Debug)]
pub struct CpuEvaluator {
    /// Run the f64 reference instead of the batch kernel.
    pub reference: bool,
    /// Arithmetic of the batch kernel.
    pub mode: ArithMode,
    /// Lane width of the batch kernel.
    pub lanes: usize,
}

impl CpuEvaluator {
    /// Evaluate laws; each result is its own.
    pub fn evaluate(&self, m: &Machine, bm: &BatchMachine, laws: &[MotionLaw]) -> Vec<Result<SimResult>> {
        if self.reference {
            return reference_all(m, laws);
        }
        batch_in_order(m, laws, |c| run_cpu_width(&[bm], c, self.mode, self.lanes))
    }
}

/// The f64 reference on every law, one rayon task each.
fn reference_all(m: &Machine, laws: &[MotionLaw]) -> Vec<Result<SimResult>> {
    laws.par_iter().map(|l| simulate(m, l, &SimOptions::default())).collect()
}

/// One point of a machine of several axes: every axis's law and phase
/// [master deg], in axis order.
#[derive(Clone, Debug)]
pub struct MultiPoint {
    /// The axes' laws.
    pub laws: Vec<MotionLaw>,
    /// The axes' phases [master deg].
    pub phases_deg: Vec<f64>,
}

impl MultiPoint {
    /// The machine's own laws and phases.
    pub fn of(m: &crate::multi::MultiAxis) -> Result<MultiPoint> {
        Ok(MultiPoint { laws: m.laws()?, phases_deg: m.axes.iter().map(|a| a.phase_deg).collect() })
    }
}

/// A machine's axes prepared for the batch kernels, once.
pub struct MultiBatch {
    /// One per axis, in axis order.
    pub axes: Vec<BatchMachine>,
}

impl MultiBatch {
    /// Prepare every axis's machine.
    pub fn new(m: &crate::multi::MultiAxis) -> MultiBatch {
        MultiBatch { axes: m.axes.iter().map(|a| BatchMachine::new(&a.machine)).collect() }
    }
}

impl Evaluator {
    /// One cycle of the machine at its own laws and phases.
    pub fn evaluate_multi(&mut self, m: &crate::multi::MultiAxis) -> Result<super::multi::MultiResult> {
        let p = MultiPoint::of(m)?;
        self.evaluate_multi_batch(m, &MultiBatch::new(m), std::slice::from_ref(&p)).pop().expect("one result")
    }

    /// Machine points in one batch call (model §8): each axis of each point a
    /// candidate with its trace, each point's bus over them; the f64
    /// reference runs each point as `sim::multi::simulate_laws`. Each result
    /// is its own.
    pub fn evaluate_multi_batch(
        &mut self,
        m: &crate::multi::MultiAxis,
        mb: &MultiBatch,
        points: &[MultiPoint],
    ) -> Vec<Result<super::multi::MultiResult>> {
        use super::multi::simulate_laws;
        if self.backend == Backend::Reference {
            return points.par_iter().map(|p| simulate_laws(m, &p.laws, &p.phases_deg, &SimOptions::default())).collect();
        }
        let bms: Vec<&BatchMachine> = mb.axes.iter().collect();
        let mut c = Candidates::default();
        let built: Vec<Result<()>> = points
            .iter()
            .map(|p| {
                for (a, law) in p.laws.iter().enumerate() {
                    super::validate_resolution(&m.axes[a].machine, law)
                        .map_err(|e| Error::input(format!("axis `{}`: {}", m.axes[a].name, e.message())))?;
                }
                let axes: Vec<(&MotionLaw, u32, f64)> =
                    p.laws.iter().enumerate().map(|(a, l)| (l, a as u32, m.tau_s(p.phases_deg[a]))).collect();
                c.push_multi(&axes, &bms, m.bus.e_max())
            })
            .collect();
        let out = match self.gpu.as_mut().map(|g| g.run_on(&bms, &c)) {
            Some(Ok(o)) => o,
            Some(Err(e)) => {
                self.gpu_failed(e);
                run_cpu_width(&bms, &c, self.cpu_mode, self.lanes)
            }
            None => run_cpu_width(&bms, &c, self.cpu_mode, self.lanes),
        };
        let mut g = 0;
        built
            .into_iter()
            .zip(points)
            .map(|(b, p)| {
                b?;
                g += 1;
                out.machine(g - 1, &c, m, &p.phases_deg)
            })
            .collect()
    }
}

/// One axis-candidate evaluated with its trace: the result on its own bus
/// and its inverter energy of every tick, warm-up included.
#[derive(Clone, Debug)]
pub struct Traced {
    /// The result, on the axis's own bus.
    pub result: SimResult,
    /// `E_in` per tick (f32, as the kernel wrote it).
    pub trace: Vec<f32>,
}

impl Evaluator {
    /// Laws on machines (`(machine, law, tau)`, `machines[k]` prepared as
    /// `bms[k]`) in one batch call, each with its trace (model §8); each result
    /// is its own. Batch backends only.
    pub fn evaluate_traced(
        &mut self,
        machines: &[&Machine],
        bms: &[&BatchMachine],
        items: &[(usize, &MotionLaw, f64)],
    ) -> Vec<Result<Traced>> {
        let mut c = Candidates { keep_traces: true, ..Candidates::default() };
        let built: Vec<Result<()>> = items
            .iter()
            .map(|&(k, l, tau)| {
                super::validate_resolution(machines[k], l)
                    .and_then(|_| c.push_axis(l, machines[k].drive.t_i, k as u32, tau, Some(bms[k].params.warmup)))
            })
            .collect();
        let out = match self.gpu.as_mut().map(|g| g.run_on(bms, &c)) {
            Some(Ok(o)) => o,
            Some(Err(e)) => {
                self.gpu_failed(e);
                run_cpu_width(bms, &c, self.cpu_mode, self.lanes)
            }
            None => run_cpu_width(bms, &c, self.cpu_mode, self.lanes),
        };
        let mut i = 0;
        built
            .into_iter()
            .zip(items)
            .map(|(b, &(k, _, _))| {
                b?;
                i += 1;
                let r = out.result(i - 1, &c)?;
                let trace = out.trace(i - 1, &c, bms[k].params.warmup).expect("traced").to_vec();
                Ok(Traced { result: r, trace })
            })
            .collect()
    }
}
