//! The CPU runner of the batch kernel: chunks of `LANES` candidates spread
//! over rayon's threads, the arithmetic mode (fused or unfused `fma`, FTZ/DAZ)
//! and the run-time choice of target features. Each candidate's result depends
//! on nothing but its own inputs, whatever the thread count.

use super::cache::Sink;
use super::decode::BatchOut;
use super::kernel;
use super::lanes::{Arith, Fused, Simd, Unfused, WIDTHS};
use super::layout::{Out, NO_TRACE};
use super::prepare::{BatchMachine, Candidates};
use crate::error::{Error, Result};
use bytemuck::Zeroable;
use rayon::prelude::*;

/// One chunk's outputs: its `Out`s, interval records, inverter-energy traces
/// and trace stride.
type ChunkOut = (Vec<Out>, Vec<[f32; 2]>, Vec<f32>, usize);

/// Which arithmetic the CPU kernel uses (see `sim::batch`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ArithMode {
    /// `fma(a, b, c)` rounds once (IEEE fused); false: multiply, round, add,
    /// round (what llvmpipe's WGSL `fma` does).
    pub fused_fma: bool,
    /// Flush denormal results and inputs to zero (x86 FTZ + DAZ), as a GPU
    /// whose probe says it flushes.
    pub flush_denormals: bool,
}

impl Default for ArithMode {
    /// The canonical mode: IEEE fused multiply-add, denormals kept.
    fn default() -> Self {
        ArithMode { fused_fma: true, flush_denormals: false }
    }
}

/// Refuse a lane width the kernel does not run (`--lanes`).
pub fn validate_lanes(width: usize) -> Result<()> {
    if WIDTHS.contains(&width) {
        Ok(())
    } else {
        Err(Error::input(format!("setting `lanes` = {width}: the CPU kernel runs 1, 8 or 16 lanes")))
    }
}

/// The CPU's model name, or the architecture when the OS does not say
/// (named beside every throughput figure).
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_string()))
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// The lane width for this CPU: 8 with AVX2 + FMA (16 there are two 8-lane
/// halves, as fast; 1 lane is 5× slower), 1 on an x86-64 without them (8
/// lanes would run lane by lane), 8 (portable code, NEON on aarch64)
/// elsewhere; with AVX-512F, 16 or 8, whichever runs a short calibration
/// batch faster (once per process), 16 only when its start-up check passed.
/// The choice changes no bit, only speed.
pub fn best_lanes() -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(c) = avx512() {
            return if c.same_bits && c.faster { 16 } else { 8 };
        }
        if Simd::<8>::detect().is_none() {
            return 1;
        }
    }
    8
}

/// What the start-up check of the AVX-512F path found (`avx512`).
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Avx512Check {
    /// 16 calibration candidates, both arithmetic modes, gave the 8-lane
    /// path's bits in every output and interval record.
    pub same_bits: bool,
    /// The 16-lane path ran them at least as fast as 8 lanes (best of two).
    pub faster: bool,
}

/// The AVX-512F path's start-up check, once per process; `None` on a CPU
/// without AVX-512F. The 16-lane intrinsics (`lanes::x16`) were written on a
/// machine without AVX-512: should they ever disagree with the 8-lane path,
/// 16 lanes run as two 8-lane halves (same bits as 8 lanes) and the evaluator
/// notes it (`Evaluator::take_notices`), rather than results that differ by width.
pub fn avx512() -> Option<Avx512Check> {
    #[cfg(target_arch = "x86_64")]
    {
        if Simd::<16>::detect().is_some() {
            static CHECK: std::sync::OnceLock<Avx512Check> = std::sync::OnceLock::new();
            return Some(*CHECK.get_or_init(calibrate));
        }
    }
    None
}

#[cfg(target_arch = "x86_64")]
/// The calibration laws: 16 lanes of different speeds and strokes (short
/// cycles), so that lanes take different branches of every select.
fn calibration_batch(m: &crate::machine::Machine) -> Option<Candidates> {
    let mut c = Candidates::default();
    for k in 0..16 {
        let rpm = 600.0 + 50.0 * k as f64;
        let stroke = 40.0 + 8.0 * k as f64;
        let law = crate::law::Profile::reference().with_rpm(rpm).and_then(|p| p.with_stroke(stroke)).and_then(|p| p.build()).ok()?;
        c.push(&law, m.drive.t_i).ok()?;
    }
    Some(c)
}

/// Run the calibration batch at 16 lanes (AVX-512F intrinsics) and at 8, in
/// both arithmetic modes, comparing every bit; time fused runs (best of two).
#[cfg(target_arch = "x86_64")]
fn calibrate() -> Avx512Check {
    let fail = Avx512Check { same_bits: false, faster: false };
    let m = crate::machine::Machine::reference();
    let Some(c) = calibration_batch(&m) else { return fail };
    let bm = BatchMachine::new(&m);
    let ids: Vec<usize> = (0..16).collect();
    let mi = c.max_intervals().max(1);
    let run = |w: usize, fused: bool| {
        let mut o = vec![Out::zeroed(); 16];
        let mut iv = vec![[0f32; 2]; 16 * mi];
        let mut sink = Sink { o: &mut o, iv: &mut iv, mi, eins: &mut [], stride: 0 };
        let t = std::time::Instant::now();
        if let (16, Some(t)) = (w, Simd::<16>::detect()) {
            // SAFETY: `t` proves AVX-512F, AVX2 and FMA.
            unsafe {
                if fused {
                    chunk_avx512::<Fused, 16>(t, &bm, &c, &ids, &mut sink)
                } else {
                    chunk_avx512::<Unfused, 16>(t, &bm, &c, &ids, &mut sink)
                }
            }
        } else {
            run_halves(&bm, &c, &ids, &mut sink, fused);
        }
        let secs = t.elapsed();
        (bytemuck::cast_slice::<Out, u8>(&o).to_vec(), iv, secs)
    };
    let mut same_bits = true;
    for fused in [true, false] {
        let (o16, iv16, _) = run(16, fused);
        let (o8, iv8, _) = run(8, fused);
        same_bits &= o16 == o8 && iv16.iter().flatten().map(|x| x.to_bits()).eq(iv8.iter().flatten().map(|x| x.to_bits()));
    }
    let time = |w: usize| (0..2).map(|_| run(w, true).2).min().unwrap_or_default();
    Avx512Check { same_bits, faster: same_bits && time(16) <= time(8) }
}

/// The instruction set a width runs with on this CPU, in words.
pub fn lane_path(width: usize) -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if width == 16 {
            match avx512() {
                Some(c) if c.same_bits => return "AVX-512F",
                Some(_) => return "AVX2 + FMA (two 8-lane halves: the AVX-512F path failed its start-up check)",
                None => {}
            }
        }
        if Simd::<8>::detect().is_some() {
            return match width {
                1 => "scalar (FMA)",
                16 => "AVX2 + FMA (two 8-lane halves)",
                _ => "AVX2 + FMA",
            };
        }
        return if width == 8 { "portable (SSE2, software fma; lane by lane)" } else { "portable (SSE2, software fma)" };
    }
    #[allow(unreachable_code)]
    if cfg!(target_arch = "aarch64") {
        if width == 1 {
            "scalar"
        } else {
            "NEON"
        }
    } else {
        "portable"
    }
}

/// Run a batch of one machine on the CPU (every header's `machine` is 0).
pub fn run_cpu(m: &BatchMachine, c: &Candidates, mode: ArithMode) -> BatchOut {
    run_cpu_on(&[m], c, mode)
}

/// Run a batch on the CPU whose candidates name their machine in `ms` by
/// `Header::machine`, at the CPU's best lane width. Lanes of one chunk share
/// a machine: the candidates of each machine are taken in order, `LANES` at a
/// time. Lanes are independent, so which candidates share a chunk changes no
/// bit of any result.
pub fn run_cpu_on(ms: &[&BatchMachine], c: &Candidates, mode: ArithMode) -> BatchOut {
    run_cpu_width(ms, c, mode, best_lanes())
}

/// `run_cpu_on` with `width` lanes (1, 8 or 16; another width runs as 8).
pub fn run_cpu_width(ms: &[&BatchMachine], c: &Candidates, mode: ArithMode, width: usize) -> BatchOut {
    match width {
        1 => run_lanes::<1>(ms, c, mode),
        16 => run_lanes::<16>(ms, c, mode),
        _ => run_lanes::<8>(ms, c, mode),
    }
}

fn run_lanes<const N: usize>(ms: &[&BatchMachine], c: &Candidates, mode: ArithMode) -> BatchOut {
    let n = c.len();
    let mi = c.max_intervals().max(1);
    let mut by_machine: Vec<Vec<usize>> = vec![vec![]; ms.len()];
    for (i, h) in c.headers.iter().enumerate() {
        by_machine[h.machine as usize].push(i);
    }
    // A chunk runs until its longest lane is done: candidates of similar tick
    // counts share chunks (a population has one count; mixed batches gain,
    // measured on the doctor's random laws below).
    for ids in &mut by_machine {
        ids.sort_by_key(|&i| c.headers[i].n_ticks * (ms[c.headers[i].machine as usize].params.warmup + 1));
    }
    let chunks: Vec<(usize, &[usize])> = by_machine.iter().enumerate().flat_map(|(k, ids)| ids.chunks(N).map(move |ch| (k, ch))).collect();
    // Ticks a traced lane of machine k writes: its chunk's trace stride.
    let stride = |k: usize, ids: &[usize]| {
        ids.iter()
            .filter(|&&i| c.headers[i].trace != NO_TRACE)
            .map(|&i| c.headers[i].n_ticks as usize * (ms[k].params.warmup as usize + 1))
            .max()
            .unwrap_or(0)
    };
    let done: Vec<ChunkOut> = chunks
        .par_iter()
        .map(|&(k, ids)| {
            let _ftz = mode.flush_denormals.then(denormal_guard);
            let st = stride(k, ids);
            let mut o = vec![Out::zeroed(); ids.len()];
            let mut iv = vec![[0f32; 2]; N * mi];
            let mut eins = vec![0f32; N * st];
            run_tail_aware::<N>(ms[k], c, ids, &mut Sink { o: &mut o, iv: &mut iv, mi, eins: &mut eins, stride: st }, mode.fused_fma);
            (o, iv, eins, st)
        })
        .collect();
    let mut out = vec![Out::zeroed(); n];
    let mut intervals = vec![[0f32; 2]; n * mi];
    let mut eins = vec![0f32; c.trace_len];
    for ((k, ids), (o, iv, e, st)) in chunks.iter().zip(done) {
        for (l, &i) in ids.iter().enumerate() {
            out[i] = o[l];
            intervals[i * mi..(i + 1) * mi].copy_from_slice(&iv[l * mi..(l + 1) * mi]);
            let h = &c.headers[i];
            if h.trace != NO_TRACE {
                let len = h.n_ticks as usize * (ms[*k].params.warmup as usize + 1);
                eins[h.trace as usize..h.trace as usize + len].copy_from_slice(&e[l * st..l * st + len]);
            }
        }
    }
    // model §8: the shared buses, over the traces, one machine candidate a task.
    let buses = c.buses.par_iter().map(|bh| super::bus::bus_cycle(bh, &c.headers, &c.bus_axes, &eins)).collect();
    BatchOut { out, intervals, max_intervals: mi, eins, buses }
}

/// A chunk of `N` lanes, or, when few of them are live, of the narrowest
/// width that runs them fastest: lanes are independent and their operation
/// order does not depend on the width, so the bits are the same, and the
/// empty lanes (which repeat the last candidate) cost nothing. Measured
/// (`cargo bench --bench batch -- candidates`, AMD EPYC Zen 1): one candidate
/// 2.15 ms scalar, 3.33 ms in 8 lanes; four 3.3-3.8 ms in 8 lanes (a 4-lane
/// chunk of plain loops ran an SQP iteration's 36 + 4 in 22.9 ms against
/// 14.1 ms with the tail in 8 lanes of intrinsics).
fn run_tail_aware<const N: usize>(m: &BatchMachine, c: &Candidates, ids: &[usize], sink: &mut Sink, fused: bool) {
    match ids.len() {
        1 if N > 1 => run_chunk::<1>(m, c, ids, sink, fused),
        2..=8 if N > 8 => run_chunk::<8>(m, c, ids, sink, fused),
        _ => run_chunk::<N>(m, c, ids, sink, fused),
    }
}

/// Sets x86 FTZ and DAZ for this thread while alive.
struct FtzGuard(#[allow(dead_code)] u32);

#[allow(deprecated)]
fn denormal_guard() -> FtzGuard {
    #[cfg(target_arch = "x86_64")]
    unsafe {
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        let old = _mm_getcsr();
        _mm_setcsr(old | 0x8040);
        FtzGuard(old)
    }
    #[cfg(not(target_arch = "x86_64"))]
    FtzGuard(0)
}

impl Drop for FtzGuard {
    #[allow(deprecated)]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        unsafe {
            std::arch::x86_64::_mm_setcsr(self.0);
        }
    }
}

/// One chunk of `N` lanes with the best target features this CPU has:
/// `mul_add` is a hardware FMA only when the function is compiled for it.
/// Every path runs the kernel with a `Simd` proof of the lanes it uses.
fn run_chunk<const N: usize>(m: &BatchMachine, c: &Candidates, ids: &[usize], sink: &mut Sink, fused: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = Simd::<8>::detect();
        if N == 16 {
            match (Simd::<N>::detect(), avx512()) {
                (Some(t), Some(check)) if check.same_bits => {
                    // SAFETY: `t` proves AVX-512F, AVX2 and FMA, the features the function enables.
                    unsafe {
                        if fused {
                            chunk_avx512::<Fused, N>(t, m, c, ids, sink)
                        } else {
                            chunk_avx512::<Unfused, N>(t, m, c, ids, sink)
                        }
                    }
                }
                // Without AVX-512 a 16-lane vector is plain loops over two ymm
                // (22 000 instructions a tick against 2 × 1 980 for two 8-lane
                // halves of intrinsics, callgrind): run the halves (same bits).
                _ if avx2.is_some() => run_halves(m, c, ids, sink, fused),
                _ => lane_by_lane(m, c, ids, sink, fused),
            }
            return;
        }
        match (Simd::<N>::detect(), avx2) {
            (Some(t), Some(a)) => {
                // SAFETY: `a` proves AVX2 and FMA, the features the function enables.
                unsafe {
                    if fused {
                        chunk_avx2::<Fused, N>(t, a, m, c, ids, sink)
                    } else {
                        chunk_avx2::<Unfused, N>(t, a, m, c, ids, sink)
                    }
                }
                return;
            }
            // `V<8>` is AVX2 + FMA intrinsics on x86-64: a CPU without them
            // runs the chunk lane by lane (lanes are independent: same bits).
            (None, _) => return lane_by_lane(m, c, ids, sink, fused),
            (Some(_), None) => {}
        }
    }
    let t = Simd::<N>::detect().expect("plain lanes run on every CPU");
    if fused {
        kernel::cycle::<Fused, N>(t, m, c, ids, sink)
    } else {
        kernel::cycle::<Unfused, N>(t, m, c, ids, sink)
    }
}

/// A chunk of up to 16 candidates as 8-lane chunks (the bits of 16 lanes).
fn run_halves(m: &BatchMachine, c: &Candidates, ids: &[usize], sink: &mut Sink, fused: bool) {
    for (h, half) in ids.chunks(8).enumerate() {
        let n = half.len();
        let mut part = sink.lanes(8 * h, 8 * h + n);
        run_chunk::<8>(m, c, half, &mut part, fused);
    }
}

/// A chunk's candidates one at a time in the scalar kernel.
fn lane_by_lane(m: &BatchMachine, c: &Candidates, ids: &[usize], sink: &mut Sink, fused: bool) {
    for (j, id) in ids.iter().enumerate() {
        run_chunk::<1>(m, c, std::slice::from_ref(id), &mut sink.lanes(j, j + 1), fused);
    }
}

/// The kernel compiled for AVX2 + FMA; `_avx2` proves the CPU has them.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn chunk_avx2<A: Arith, const N: usize>(
    t: Simd<N>,
    _avx2: Simd<8>,
    m: &BatchMachine,
    c: &Candidates,
    ids: &[usize],
    sink: &mut Sink,
) {
    kernel::cycle::<A, N>(t, m, c, ids, sink)
}

/// The kernel compiled for AVX-512F; `t` proves the CPU has it.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn chunk_avx512<A: Arith, const N: usize>(t: Simd<N>, m: &BatchMachine, c: &Candidates, ids: &[usize], sink: &mut Sink) {
    kernel::cycle::<A, N>(t, m, c, ids, sink)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::type_complexity)]
    use super::*;

    /// The fallback of an x86-64 without AVX2 + FMA (and the 16-lane halves)
    /// give the 8-lane chunk's bits, in both arithmetic modes.
    #[test]
    fn lane_by_lane_and_halves_give_the_bits_of_a_whole_chunk() {
        let m = crate::machine::Machine::reference();
        let bm = BatchMachine::new(&m);
        let mut c = Candidates::default();
        for (k, rpm) in [300.0, 500.0, 700.0, 900.0, 1100.0].iter().enumerate() {
            let law = crate::law::Profile::reference()
                .with_rpm(*rpm)
                .and_then(|p| p.with_stroke(60.0 + 10.0 * k as f64))
                .and_then(|p| p.build())
                .unwrap();
            c.push(&law, m.drive.t_i).unwrap();
        }
        let ids: Vec<usize> = (0..5).collect();
        let mi = c.max_intervals().max(1);
        for fused in [true, false] {
            let run = |f: &dyn Fn(&mut [Out], &mut [[f32; 2]])| {
                let mut o = vec![Out::zeroed(); 5];
                let mut iv = vec![[0f32; 2]; 16 * mi];
                f(&mut o, &mut iv);
                (o.iter().map(|x| bytemuck::bytes_of(x).to_vec()).collect::<Vec<_>>(), iv[..5 * mi].to_vec())
            };
            let sink = |o: &mut [Out], iv: &mut [[f32; 2]], f: &dyn Fn(&mut Sink)| f(&mut Sink { o, iv, mi, eins: &mut [], stride: 0 });
            let whole = run(&|o, iv| sink(o, &mut iv[..8 * mi], &|s| run_chunk::<8>(&bm, &c, &ids, s, fused)));
            let one = run(&|o, iv| sink(o, iv, &|s| lane_by_lane(&bm, &c, &ids, s, fused)));
            let sixteen = run(&|o, iv| sink(o, iv, &|s| run_chunk::<16>(&bm, &c, &ids, s, fused)));
            assert_eq!(whole, one, "lane by lane, fused {fused}");
            assert_eq!(whole, sixteen, "16 lanes, fused {fused}");
            assert!(whole.0.iter().all(|b| b[..4] == [0, 0, 0, 0]), "every candidate ran (status ok)");
            let energy = |b: &[u8]| f32::from_le_bytes([b[8], b[9], b[10], b[11]]);
            assert!(whole.0.iter().all(|b| energy(b) > 1.0), "energies of a few joules");
        }
    }

    /// Where the CPU has AVX-512F, its 16-lane intrinsics pass the start-up
    /// check (the same bits as 8 lanes on 16 different laws, both modes),
    /// so the 16-lane path really runs, and 16 lanes are chosen only then.
    /// Elsewhere there is no check and the width is 8 or 1.
    #[test]
    fn the_avx512_path_gives_the_bits_of_8_lanes_where_the_cpu_has_it() {
        match avx512() {
            Some(c) => {
                assert!(c.same_bits, "the AVX-512F kernel differs from the 8-lane kernel: {c:?}");
                assert_eq!(lane_path(16), "AVX-512F");
                assert!(best_lanes() == 16 || best_lanes() == 8);
                assert_eq!(best_lanes() == 16, c.faster);
            }
            None => {
                #[cfg(target_arch = "x86_64")]
                assert!(!is_x86_feature_detected!("avx512f") || !is_x86_feature_detected!("avx2"));
                assert!(best_lanes() == 8 || best_lanes() == 1);
                assert_ne!(lane_path(16), "AVX-512F");
                eprintln!("no AVX-512F here: the 16-lane intrinsics were not run");
            }
        }
    }
}
