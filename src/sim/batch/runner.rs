//! The CPU runner of the batch kernel: chunks of `LANES` candidates spread
//! over rayon's threads, the arithmetic mode (fused or unfused `fma`, FTZ/DAZ)
//! and the run-time choice of target features. Each candidate's result depends
//! on nothing but its own inputs, whatever the thread count.

use super::decode::BatchOut;
use super::kernel;
use super::layout::Out;
use super::prepare::{BatchMachine, Candidates};
use crate::sim::lanes::{Arith, Fused, Unfused, LANES};
use bytemuck::Zeroable;
use rayon::prelude::*;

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

/// Run a batch of one machine on the CPU (every header's `machine` is 0).
pub fn run_cpu(m: &BatchMachine, c: &Candidates, mode: ArithMode) -> BatchOut {
    run_cpu_on(&[m], c, mode)
}

/// Run a batch on the CPU whose candidates name their machine in `ms` by
/// `Header::machine`. Lanes of one chunk share a machine: the candidates of
/// each machine are taken in order, `LANES` at a time. Lanes are independent,
/// so which candidates share a chunk changes no bit of any result.
pub fn run_cpu_on(ms: &[&BatchMachine], c: &Candidates, mode: ArithMode) -> BatchOut {
    let n = c.len();
    let mi = c.max_intervals().max(1);
    let mut by_machine: Vec<Vec<usize>> = vec![vec![]; ms.len()];
    for (i, h) in c.headers.iter().enumerate() {
        by_machine[h.machine as usize].push(i);
    }
    let chunks: Vec<(usize, &[usize])> = by_machine.iter().enumerate().flat_map(|(k, ids)| ids.chunks(LANES).map(move |ch| (k, ch))).collect();
    let done: Vec<(Vec<Out>, Vec<[f32; 2]>)> = chunks
        .par_iter()
        .map(|&(k, ids)| {
            let _ftz = mode.flush_denormals.then(denormal_guard);
            let mut o = vec![Out::zeroed(); ids.len()];
            let mut iv = vec![[0f32; 2]; LANES * mi];
            run_chunk(ms[k], c, ids, &mut o, &mut iv, mi, mode.fused_fma);
            (o, iv)
        })
        .collect();
    let mut out = vec![Out::zeroed(); n];
    let mut intervals = vec![[0f32; 2]; n * mi];
    for ((_, ids), (o, iv)) in chunks.iter().zip(done) {
        for (l, &i) in ids.iter().enumerate() {
            out[i] = o[l];
            intervals[i * mi..(i + 1) * mi].copy_from_slice(&iv[l * mi..(l + 1) * mi]);
        }
    }
    BatchOut { out, intervals, max_intervals: mi }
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

/// One chunk with the best target features this CPU has: `mul_add` is a
/// hardware FMA only when the function is compiled for it.
fn run_chunk(m: &BatchMachine, c: &Candidates, ids: &[usize], o: &mut [Out], iv: &mut [[f32; 2]], mi: usize, fused: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: the features were detected at run time.
            unsafe {
                if fused {
                    chunk_avx2::<Fused>(m, c, ids, o, iv, mi)
                } else {
                    chunk_avx2::<Unfused>(m, c, ids, o, iv, mi)
                }
            }
            return;
        }
    }
    if fused {
        kernel::cycle::<Fused>(m, c, ids, o, iv, mi)
    } else {
        kernel::cycle::<Unfused>(m, c, ids, o, iv, mi)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chunk_avx2<A: Arith>(m: &BatchMachine, c: &Candidates, ids: &[usize], o: &mut [Out], iv: &mut [[f32; 2]], mi: usize) {
    kernel::cycle::<A>(m, c, ids, o, iv, mi)
}
