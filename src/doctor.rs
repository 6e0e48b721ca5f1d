//! `ecocam doctor`: which backends this machine has, whether CPU and GPU give
//! the same bits, how far f32 is from the f64 reference, and how fast each is.

use crate::law::{LawSpec, MotionLaw, Profile, SegmentSpec, SplineBasis, SplineDegree};
use crate::machine::Machine;
use crate::observe::Observer;
use crate::rng::Rng;
use crate::sim::batch::{cpu_model, lane_path, run_cpu, run_cpu_width, ArithMode, BatchMachine, BatchOut, Candidates};
use crate::sim::gpu::{adapters, AdapterSummary, Gpu};
use crate::sim::Execution;
use crate::sim::{simulate, SimOptions, SimResult};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Largest relative differences against the f64 reference.
#[derive(Debug, Serialize, Default, Clone, Copy)]
pub struct RelDiff {
    /// Mains energy.
    pub energy: f64,
    /// Peak torque.
    pub peak_torque: f64,
    /// Max tracking error.
    pub tracking_error: f64,
}

/// One backend's speed and accuracy.
#[derive(Debug, Serialize)]
pub struct BackendReport {
    /// Throughput [candidates/s].
    pub candidates_per_s: f64,
    /// Wall time [s].
    pub seconds: f64,
    /// Largest of the three relative differences below (null for the reference).
    pub max_rel_diff_vs_reference: Option<f64>,
    /// Largest differences over all candidates.
    pub rel_diff_vs_reference: Option<RelDiff>,
    /// The same, over candidates that stay inside the torque limit.
    pub rel_diff_inside_torque_limit: Option<RelDiff>,
    /// Arithmetic mode of a batch backend.
    pub arith: Option<ArithMode>,
}

/// The GPU that ran.
#[derive(Debug, Serialize)]
pub struct GpuReport {
    /// Its adapter.
    pub adapter: AdapterSummary,
    /// Its probed arithmetic.
    pub arith: ArithMode,
    /// Kernel loaded as SPIR-V with every float operation NoContraction.
    pub exact_spirv: bool,
    /// Candidates per double-buffered chunk (`ECOCAM_GPU_CHUNK`).
    pub chunk: usize,
    /// Chunks the check's batch ran as.
    pub chunks: usize,
}

/// The CPU and the lane width its batch kernel ran with.
#[derive(Debug, Serialize)]
pub struct CpuReport {
    /// The CPU model (`/proc/cpuinfo`), for any throughput figure.
    pub model: String,
    /// Cores rayon uses.
    pub threads: usize,
    /// Lane width of the CPU kernel that ran (`--lanes` forces one).
    pub lanes: usize,
    /// The instruction set of that width here (AVX-512F, AVX2 + FMA, …).
    pub path: &'static str,
    /// Each width on the first candidates: throughput and bit mismatches
    /// against the width that ran.
    pub widths: Vec<WidthReport>,
    /// With AVX-512F: its 16-lane path's start-up check (same bits as 8
    /// lanes, and whether it was the faster); null without AVX-512F.
    pub avx512: Option<crate::sim::batch::Avx512Check>,
}

/// One lane width in `CpuReport`.
#[derive(Debug, Serialize)]
pub struct WidthReport {
    /// Lanes.
    pub lanes: usize,
    /// Its instruction set here.
    pub path: &'static str,
    /// Candidates run.
    pub candidates: usize,
    /// Throughput [candidates/s].
    pub candidates_per_s: f64,
    /// Candidates whose bits differ from the width that ran (must be 0).
    pub bit_mismatches: usize,
}

/// What `ecocam doctor` found.
#[derive(Debug, Serialize)]
pub struct Report {
    /// Candidates run.
    pub candidates: usize,
    /// The first of them also run on the f64 reference (the accuracy figures'
    /// sample): at most `REFERENCE_CANDIDATES`.
    pub reference_candidates: usize,
    /// The CPU and its kernel's lane width.
    pub cpu: CpuReport,
    /// Adapters found, best first.
    pub adapters: Vec<AdapterSummary>,
    /// The GPU that ran, if any.
    pub gpu: Option<GpuReport>,
    /// Why no GPU ran.
    pub gpu_error: Option<String>,
    /// CPU (in the GPU's arithmetic) against GPU, over all fields and candidates.
    pub bit_mismatches: Option<usize>,
    /// The first differing candidate and field.
    pub first_mismatch: Option<String>,
    /// Per backend (`reference`, `cpu`, `gpu`).
    pub backends: std::collections::BTreeMap<String, BackendReport>,
}

fn diffs(out: &BatchOut, c: &Candidates, reference: &[SimResult], m_max: f64) -> (RelDiff, RelDiff) {
    let (mut all, mut inside) = (RelDiff::default(), RelDiff::default());
    for (i, r) in reference.iter().enumerate() {
        let Ok(b) = out.result(i, c) else { continue };
        let d = RelDiff {
            energy: (b.energy_j - r.energy_j).abs() / r.energy_j.abs().max(1e-12),
            peak_torque: (b.peak_torque_nm - r.peak_torque_nm).abs() / r.peak_torque_nm.abs().max(1e-12),
            tracking_error: (b.max_tracking_error_rad - r.max_tracking_error_rad).abs() / r.max_tracking_error_rad.abs().max(1e-12),
        };
        for (acc, take) in [(&mut all, true), (&mut inside, r.peak_torque_nm < m_max)] {
            if take {
                acc.energy = acc.energy.max(d.energy);
                acc.peak_torque = acc.peak_torque.max(d.peak_torque);
                acc.tracking_error = acc.tracking_error.max(d.tracking_error);
            }
        }
    }
    (all, inside)
}

fn batch_report(out: &BatchOut, c: &Candidates, reference: &[SimResult], secs: f64, m_max: f64, arith: ArithMode) -> BackendReport {
    let (all, inside) = diffs(out, c, reference, m_max);
    BackendReport {
        candidates_per_s: c.len() as f64 / secs,
        seconds: secs,
        max_rel_diff_vs_reference: Some(all.energy.max(all.peak_torque).max(all.tracking_error)),
        rel_diff_vs_reference: Some(all),
        rel_diff_inside_torque_limit: Some(inside),
        arith: Some(arith),
    }
}

/// The f64 reference runs at most this many of the candidates (11 ms each on
/// one core): enough for the accuracy figures, while the batch backends'
/// throughput takes as many as asked.
pub const REFERENCE_CANDIDATES: usize = 4096;

/// Most candidates of one doctor run: every candidate's law, pieces and
/// results are held at once (about `BYTES_PER_CANDIDATE` each).
pub const MAX_CANDIDATES: usize = 1 << 21;

/// Memory per candidate, measured: peak RSS of `ecocam doctor --candidates
/// 65536` (310 MB) less that of `--candidates 4096` (90 MB), per candidate.
pub const BYTES_PER_CANDIDATE: usize = 3700;

/// Refuse a run that cannot finish in reason, with its estimate.
pub fn validate_size(n: usize) -> crate::error::Result<()> {
    if n == 0 {
        return Err(crate::Error::input("setting `candidates` = 0: run at least one candidate"));
    }
    if n > MAX_CANDIDATES {
        let gb = (n as f64) * BYTES_PER_CANDIDATE as f64 / 1e9;
        return Err(crate::Error::input(format!(
            "setting `candidates` = {n}: above the cap of {MAX_CANDIDATES}; it would hold about {gb:.1} GB of candidates at once and run the CPU kernel for about {} (at 4 900 of its random candidates/s on 2 AMD EPYC cores); throughput figures need far fewer (the device check runs 4 096 and 2^19)",
            crate::report::duration(n as f64 / 4900.0)
        )));
    }
    Ok(())
}

/// Run the checks on `n` random candidates (seeded: the same on every
/// machine), the CPU kernel at `exec`'s lane width, the GPU opened with its
/// settings.
pub fn run(n: usize, exec: &Execution, obs: &mut dyn Observer) -> Report {
    let m = Machine::reference();
    let laws = random_laws(n, 20261213);
    let bm = BatchMachine::new(&m);
    let mut c = Candidates::default();
    for l in &laws {
        c.push(l, m.drive.t_i).expect("random laws are polynomial");
    }
    let mut backends = std::collections::BTreeMap::new();
    obs.progress("f64 reference", 0.0);
    let t = Instant::now();
    let k_ref = n.min(REFERENCE_CANDIDATES);
    let reference: Vec<SimResult> =
        laws[..k_ref].par_iter().map(|l| simulate(&m, l, &SimOptions::default()).expect("random laws simulate")).collect();
    let secs = t.elapsed().as_secs_f64();
    backends.insert(
        "reference".into(),
        BackendReport {
            candidates_per_s: k_ref as f64 / secs,
            seconds: secs,
            max_rel_diff_vs_reference: None,
            rel_diff_vs_reference: None,
            rel_diff_inside_torque_limit: None,
            arith: None,
        },
    );
    obs.progress("CPU batch", 0.25);
    let ran = exec.lane_width();
    let canonical = ArithMode::default();
    let t = Instant::now();
    let cpu = run_cpu_width(&[&bm], &c, canonical, ran);
    let secs = t.elapsed().as_secs_f64();
    backends.insert("cpu".into(), batch_report(&cpu, &c, &reference, secs, m.motor.m_max, canonical));
    // Every lane width on the first candidates: the same bits, their speeds.
    obs.progress("CPU lane widths", 0.5);
    let k = n.min(128);
    let mut head = Candidates::default();
    for l in &laws[..k] {
        head.push(l, m.drive.t_i).expect("random laws are polynomial");
    }
    let runs: Vec<(usize, BatchOut, f64)> = crate::sim::batch::WIDTHS
        .iter()
        .map(|&w| {
            let t = Instant::now();
            let o = run_cpu_width(&[&bm], &head, canonical, w);
            (w, o, t.elapsed().as_secs_f64())
        })
        .collect();
    let base = &runs.iter().find(|r| r.0 == ran).expect("the width in force is one of WIDTHS").1;
    let widths = runs
        .iter()
        .map(|(w, o, secs)| WidthReport {
            lanes: *w,
            path: lane_path(*w),
            candidates: k,
            candidates_per_s: k as f64 / secs,
            bit_mismatches: o.mismatches(base).0,
        })
        .collect();
    let cpu_report = CpuReport {
        model: cpu_model(),
        threads: rayon::current_num_threads(),
        lanes: ran,
        path: lane_path(ran),
        widths,
        avx512: crate::sim::batch::avx512(),
    };
    let (mut gpu_report, mut gpu_error, mut bit_mismatches, mut first_mismatch) = (None, None, None, None);
    obs.progress("GPU", 0.75);
    match Gpu::open(&exec.gpu) {
        Err(e) => gpu_error = Some(e.to_string()),
        Ok(mut g) => {
            // Warm-up call: pipeline compilation and buffer allocation are not throughput.
            let mut small = Candidates::default();
            small.push(&laws[0], m.drive.t_i).unwrap();
            let _ = g.run(&bm, &small);
            let t = Instant::now();
            match g.run(&bm, &c) {
                Err(e) => gpu_error = Some(e.to_string()),
                Ok(out) => {
                    let secs = t.elapsed().as_secs_f64();
                    backends.insert("gpu".into(), batch_report(&out, &c, &reference, secs, m.motor.m_max, g.arith));
                    let same = if g.arith == canonical { cpu.clone() } else { run_cpu(&bm, &c, g.arith) };
                    let (count, first) = out.mismatches(&same);
                    bit_mismatches = Some(count);
                    first_mismatch = first.map(|(i, f)| format!("candidate {i}, field {f}"));
                }
            }
            let chunks = n.div_ceil(g.chunk_len(n));
            gpu_report = Some(GpuReport { adapter: g.info.clone(), arith: g.arith, exact_spirv: g.exact, chunk: g.chunk, chunks });
        }
    }
    Report {
        candidates: n,
        reference_candidates: k_ref,
        cpu: cpu_report,
        adapters: adapters().0,
        gpu: gpu_report,
        gpu_error,
        bit_mismatches,
        first_mismatch,
        backends,
    }
}

impl Report {
    /// What disagrees, if anything does: CPU against GPU bits, a lane width
    /// against the one that ran, or the AVX-512F start-up check.
    pub fn disagreement(&self) -> Option<String> {
        let mut why = vec![];
        if let Some(k) = self.bit_mismatches.filter(|k| *k > 0) {
            why.push(format!(
                "CPU and GPU differ on {k} of {} candidates (first: {})",
                self.candidates,
                self.first_mismatch.as_deref().unwrap_or("?")
            ));
        }
        for w in self.cpu.widths.iter().filter(|w| w.bit_mismatches > 0) {
            why.push(format!("{} lanes differ from {} lanes on {} candidates", w.lanes, self.cpu.lanes, w.bit_mismatches));
        }
        if self.cpu.avx512.is_some_and(|c| !c.same_bits) {
            why.push("the AVX-512F start-up check failed".into());
        }
        (!why.is_empty()).then(|| why.join("; "))
    }

    /// The report as text.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let c = &self.cpu;
        s += &format!("CPU: {} ({} threads), batch kernel {} lanes ({})\n", c.model, c.threads, c.lanes, c.path);
        for w in &c.widths {
            s += &format!(
                "  --lanes {:<2} {:<30} {:>8.0} cand/s on {} candidates, {}\n",
                w.lanes,
                w.path,
                w.candidates_per_s,
                w.candidates,
                if w.bit_mismatches == 0 { "same bits".to_string() } else { format!("{} DIFFER", w.bit_mismatches) }
            );
        }
        match c.avx512 {
            Some(a) if a.same_bits => {
                s += &format!(
                    "  AVX-512F start-up check: same bits as 8 lanes; 16 lanes {} on its calibration batch\n",
                    if a.faster { "faster" } else { "slower" }
                )
            }
            Some(_) => s += "  AVX-512F start-up check FAILED: other bits than 8 lanes, 16 lanes run as two 8-lane halves\n",
            None => {}
        }
        s += &format!("adapters ({}):\n", self.adapters.len());
        for a in &self.adapters {
            s += &format!("  {} [{} {}] {}\n", a.name, a.backend, a.device_type, a.driver);
        }
        match (&self.gpu, &self.gpu_error) {
            (Some(g), _) => {
                s += &format!(
                    "GPU in use: {} (fma {}, denormals {}, kernel {}; chunks of up to {} candidates, this batch in {})\n",
                    g.adapter.name,
                    if g.arith.fused_fma { "fused" } else { "unfused" },
                    if g.arith.flush_denormals { "flushed" } else { "kept" },
                    if g.exact_spirv { "SPIR-V with NoContraction" } else { "WGSL (driver may contract)" },
                    g.chunk,
                    g.chunks
                )
            }
            (None, Some(e)) => s += &format!("GPU: none ({e})\n"),
            _ => {}
        }
        match self.bit_mismatches {
            Some(0) => s += &format!("CPU vs GPU: all {} candidates equal bit for bit\n", self.candidates),
            Some(k) => {
                s += &format!(
                    "CPU vs GPU: {k} of {} candidates differ; first: {}\n",
                    self.candidates,
                    self.first_mismatch.as_deref().unwrap_or("?")
                )
            }
            None => s += "CPU vs GPU: not compared (no GPU)\n",
        }
        s += &format!("{} random candidates (100-1000 rpm, strokes 20-160°, cubic and quintic splines):\n", self.candidates);
        s += "  backend     cand/s   max rel diff vs f64: energy   peak torque   tracking   (inside the torque limit: energy, torque)\n";
        for (name, b) in &self.backends {
            match (&b.rel_diff_vs_reference, &b.rel_diff_inside_torque_limit) {
                (Some(d), Some(i)) => {
                    s += &format!(
                        "  {name:<10} {:>8.0}   {:>26.1e} {:>13.1e} {:>10.1e}   ({:.1e}, {:.1e})\n",
                        b.candidates_per_s, d.energy, d.peak_torque, d.tracking_error, i.energy, i.peak_torque
                    )
                }
                _ => {
                    s += &format!(
                        "  {name:<10} {:>8.0}   (the reference, on the first {} candidates)\n",
                        b.candidates_per_s, self.reference_candidates
                    )
                }
            }
        }
        s
    }
}

/// `p` with every move a spline of `degree` and `intervals` through the 3-4-5
/// law's via-points, each moved by a uniform draw in ±`amp_deg`.
pub fn perturbed_spline(mut p: Profile, degree: SplineDegree, intervals: usize, amp_deg: f64, rng: &mut Rng) -> MotionLaw {
    let basis = SplineBasis::new(degree, intervals).unwrap();
    let mut at = p.start_deg;
    for seg in &mut p.segments {
        if let SegmentSpec::Move { to_deg, law } = &mut seg.spec {
            let free = basis.from_345(at, *to_deg).iter().map(|q| q + amp_deg * (2.0 * rng.uniform() - 1.0)).collect();
            *law = LawSpec::Spline { degree, intervals, free_deg: Some(free) };
            at = *to_deg;
        }
    }
    p.build().unwrap()
}

/// The doctor's random candidates (the batch tests draw theirs here too): the
/// reference cycle at a master speed in [100, 1000] rpm, a stroke in
/// [20, 160]°, cubic or quintic splines with 6 to 16 intervals, via-points
/// perturbed from the 3-4-5 start. The same `seed` gives the same laws on
/// every machine.
pub fn random_laws(n: usize, seed: u64) -> Vec<MotionLaw> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| {
            let rpm = rng.range(100.0, 1000.0);
            let stroke = rng.range(20.0, 160.0);
            let degree = if rng.uniform() < 0.5 { SplineDegree::Cubic } else { SplineDegree::Quintic };
            let intervals = 6 + rng.below(11);
            let p = Profile::reference().with_rpm(rpm).unwrap().with_stroke(stroke).unwrap();
            // Via-points perturbed by up to 3 % of the stroke.
            perturbed_spline(p, degree, intervals, 0.03 * stroke, &mut rng)
        })
        .collect()
}
