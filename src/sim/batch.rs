//! The batched evaluator: one machine, many candidates (a periodic law as
//! piecewise polynomials of degree ≤ 5, at its own master speed and stroke),
//! simulated in f32 by the same kernel on the CPU (this file, `cpu_kernel`) and
//! on a GPU (`shaders/cycle.wgsl`, statement for statement the same).
//!
//! Bit-for-bit rules, followed by both kernels:
//! - every multiply that feeds an add is an explicit `fma`; what `fma` means
//!   (fused, or multiply-round-add-round as on llvmpipe) is probed on the GPU
//!   and reproduced by the CPU kernel's `Arith` mode;
//! - no division, sqrt or transcendental: constants come precomputed from the
//!   host (f64, rounded once), the mechanism (with `1/J`) is a table, `1/|v|` is
//!   three Newton steps from an integer seed;
//! - a fixed order of every reduction (ticks in time order, one lane per
//!   candidate, no cross-lane sums);
//! - denormals: the kernel does not rely on them; the probe reports whether the
//!   GPU flushes them, and the CPU kernel then sets FTZ/DAZ to match.

use super::lanes::{Arith, Fused, Unfused, LANES, M, V};
use super::{IntervalMax, Ledger, SimResult};
use crate::error::{Error, Result};
use crate::law::{Motion, MotionLaw, Shape};
use crate::machine::{Machine, MechTable};
use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// Nodes of the mechanism table over one turn: doubling it changes the
/// reference-case energy by ~1e-7 relative (tested), well inside the spec's 1e-5.
pub const TABLE_NODES: usize = 4096;

/// Machine constants of the kernel, all derived on the host in f64 and rounded
/// once. Layout shared with WGSL (`struct Params`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Params {
    pub tab_n: u32,
    pub n_sub: u32,
    pub pos_every: u32,
    pub vel_every: u32,
    pub tab_scale: f32,
    pub fr_b: f32,
    pub fr_mc: f32,
    pub fr_inv_weps: f32,
    pub k_lambda: f32,
    pub k_rel: f32,
    pub inv_k_lambda: f32,
    pub inv_ld: f32,
    pub r_ld: f32,
    pub plq_ld: f32,
    pub inv_lq: f32,
    pub r_lq: f32,
    pub p_lq: f32,
    pub ld: f32,
    pub lambda: f32,
    pub k15r: f32,
    pub m_ld: f32,
    pub m_lq: f32,
    pub rs: f32,
    pub i_max: f32,
    pub i_lim2: f32,
    pub kp_pos: f32,
    pub kff_pos: f32,
    pub kp_vel: f32,
    pub ki_vel_tv: f32,
    pub kp_cur: f32,
    pub ki_cur_ti: f32,
    pub t_i: f32,
    pub h: f32,
    pub h_half: f32,
    pub h_sixth: f32,
    pub v_lim: f32,
    pub v_lim2: f32,
    pub e_max: f32,
    pub warmup: u32,
    pub n_candidates: u32,
    pub max_intervals: u32,
    /// Ticks per GPU dispatch (see cycle.wgsl); the CPU kernel ignores it.
    pub slice: u32,
    pub _pad: [u32; 2],
}

/// One candidate's cycle. Layout shared with WGSL (`struct Header`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Header {
    pub first_piece: u32,
    pub n_pieces: u32,
    pub n_ticks: u32,
    pub _pad0: u32,
    pub period: f32,
    pub inv_period: f32,
    pub advance: f32,
    /// `1/(2N)`, for the RMS current.
    pub inv_2n: f32,
}

/// One polynomial piece (one interval of the law): `θ = Σ c_k u^k`,
/// `u = (t − t_start)·inv_h`. Layout shared with WGSL (`struct Piece`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Piece {
    pub c: [f32; 6],
    pub t_start: f32,
    pub inv_h: f32,
}

/// Status of a candidate.
pub const STATUS_OK: u32 = 0;
pub const STATUS_NONFINITE: u32 = 1;
pub const STATUS_OVERCURRENT: u32 = 2;

/// What the kernel writes per candidate. Layout shared with WGSL (`struct Out`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Out {
    pub status: u32,
    pub tick: u32,
    pub energy: f32,
    pub peak_torque: f32,
    pub max_track: f32,
    pub rms_current: f32,
    pub copper: f32,
    pub friction: f32,
    pub brake: f32,
    pub kinetic: f32,
    pub potential: f32,
    pub magnetic: f32,
    pub capacitor: f32,
    pub _pad: [f32; 3],
}

/// The machine prepared for the kernels: constants and the mechanism table
/// (per node: `[J, J', dW/dθ, W]` and the differences to the next node).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchMachine {
    pub params: Params,
    pub table: Vec<[f32; 4]>,
    pub t_i: f64,
}

impl BatchMachine {
    pub fn new(m: &Machine) -> BatchMachine {
        Self::with_table(m, TABLE_NODES)
    }

    /// `nodes` is rounded up to a power of two.
    pub fn with_table(m: &Machine, nodes: usize) -> BatchMachine {
        let nodes = nodes.next_power_of_two();
        let tab: MechTable = m.mechanism.tabulate(nodes);
        let wv: Vec<f64> = (0..nodes).map(|i| m.mechanism.eval(i as f64 * std::f64::consts::TAU / nodes as f64).w).collect();
        // Per node: [1/J, J', dW/dθ, J], the differences to the next node, and
        // [W, ΔW, 0, 0]. 1/J is tabulated rather than computed (its linear
        // interpolation differs from 1/J_interp by O(h²) ≈ 1e-7 relative).
        let mut table = Vec::with_capacity(3 * nodes);
        for i in 0..nodes {
            let k = (i + 1) % nodes;
            table.push([(1.0 / tab.j[i]) as f32, tab.dj[i] as f32, tab.dw[i] as f32, tab.j[i] as f32]);
            table.push([(1.0 / tab.j[k] - 1.0 / tab.j[i]) as f32, (tab.dj[k] - tab.dj[i]) as f32, (tab.dw[k] - tab.dw[i]) as f32, (tab.j[k] - tab.j[i]) as f32]);
            table.push([wv[i] as f32, (wv[k] - wv[i]) as f32, 0.0, 0.0]);
        }
        let mo = &m.motor;
        let d = &m.drive;
        let p = mo.p();
        let lam = mo.lambda();
        let kl = mo.torque_per_iq();
        let h = d.t_i / d.n_sub as f64;
        let params = Params {
            tab_n: nodes as u32,
            n_sub: d.n_sub,
            pos_every: d.pos_every,
            vel_every: d.vel_every,
            tab_scale: (nodes as f64 / std::f64::consts::TAU) as f32,
            fr_b: m.friction.b as f32,
            fr_mc: m.friction.mc as f32,
            fr_inv_weps: (1.0 / m.friction.w_eps) as f32,
            k_lambda: kl as f32,
            k_rel: (1.5 * p * (mo.ld - mo.lq)) as f32,
            inv_k_lambda: (1.0 / kl) as f32,
            inv_ld: (1.0 / mo.ld) as f32,
            r_ld: (mo.rs / mo.ld) as f32,
            plq_ld: (p * mo.lq / mo.ld) as f32,
            inv_lq: (1.0 / mo.lq) as f32,
            r_lq: (mo.rs / mo.lq) as f32,
            p_lq: (p / mo.lq) as f32,
            ld: mo.ld as f32,
            lambda: lam as f32,
            k15r: (1.5 * mo.rs) as f32,
            m_ld: (0.75 * mo.ld) as f32,
            m_lq: (0.75 * mo.lq) as f32,
            rs: mo.rs as f32,
            i_max: mo.i_max() as f32,
            i_lim2: (100.0 * mo.i_max() * mo.i_max()) as f32,
            kp_pos: d.kp_pos as f32,
            kff_pos: d.kff_pos as f32,
            kp_vel: d.kp_vel as f32,
            ki_vel_tv: (d.ki_vel * d.t_v()) as f32,
            kp_cur: d.kp_cur as f32,
            ki_cur_ti: (d.ki_cur * d.t_i) as f32,
            t_i: d.t_i as f32,
            h: h as f32,
            h_half: (0.5 * h) as f32,
            h_sixth: (h / 6.0) as f32,
            v_lim: m.bus.v_lim() as f32,
            v_lim2: (m.bus.v_lim() * m.bus.v_lim()) as f32,
            e_max: m.bus.e_max() as f32,
            warmup: m.warmup_cycles,
            n_candidates: 0,
            max_intervals: 0,
            // llvmpipe stops an invocation after 65535 loop iterations: a tick
            // costs 1 + n_sub of them, plus piece steps of the law.
            slice: (24_576 / (d.n_sub + 2)).max(16),
            _pad: [0; 2],
        };
        assert_eq!(table.len(), 3 * params.tab_n as usize);
        BatchMachine { params, table, t_i: d.t_i }
    }
}

/// A batch of candidates, flattened for the kernels.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Candidates {
    pub headers: Vec<Header>,
    pub pieces: Vec<Piece>,
    /// Interval layout of each candidate (for per-interval results).
    pub intervals: Vec<Vec<crate::law::Interval>>,
}

impl Candidates {
    pub fn len(&self) -> usize {
        self.headers.len()
    }
    pub fn is_empty(&self) -> bool {
        self.headers.is_empty()
    }
    pub fn max_intervals(&self) -> usize {
        self.headers.iter().map(|h| h.n_pieces as usize).max().unwrap_or(0)
    }

    /// Add a law; its moves must be polynomial (3-4-5 or splines) or dwells.
    pub fn push(&mut self, law: &MotionLaw, t_i: f64) -> Result<()> {
        let first = self.pieces.len() as u32;
        for (si, s) in law.segments.iter().enumerate() {
            let mut add = |c: [f64; 6], t0: f64, h: f64| {
                let mut cf = [0f32; 6];
                for k in 0..6 {
                    cf[k] = c[k] as f32;
                }
                self.pieces.push(Piece { c: cf, t_start: t0 as f32, inv_h: (1.0 / h) as f32 });
            };
            match &s.motion {
                Motion::Dwell => add([s.theta0, 0.0, 0.0, 0.0, 0.0, 0.0], s.t0, s.dt),
                Motion::Classic(Shape::Poly345) => {
                    let hgt = s.theta1 - s.theta0;
                    add([s.theta0, 0.0, 0.0, 10.0 * hgt, -15.0 * hgt, 6.0 * hgt], s.t0, s.dt)
                }
                Motion::Classic(_) => {
                    self.pieces.truncate(first as usize);
                    return Err(Error::input(format!(
                        "segment {}: the batch backends take piecewise polynomials (345 or splines); use --backend reference for the other classic laws",
                        si + 1
                    )));
                }
                Motion::Poly(pp) => {
                    let h = s.dt / pp.coeffs.len() as f64;
                    for (i, c) in pp.coeffs.iter().enumerate() {
                        add(*c, s.t0 + i as f64 * h, h);
                    }
                }
            }
        }
        let n_pieces = self.pieces.len() as u32 - first;
        let n_ticks = (law.period / t_i).round().max(1.0) as u32;
        self.headers.push(Header {
            first_piece: first,
            n_pieces,
            n_ticks,
            _pad0: 0,
            period: law.period as f32,
            inv_period: (1.0 / law.period) as f32,
            advance: law.advance as f32,
            inv_2n: (0.5 / n_ticks as f64) as f32,
        });
        self.intervals.push(law.intervals());
        Ok(())
    }
}

/// Output of a batch: one `Out` per candidate and `max_intervals` pairs
/// (peak torque, max tracking error) per candidate.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchOut {
    pub out: Vec<Out>,
    pub intervals: Vec<[f32; 2]>,
    pub max_intervals: usize,
}

impl BatchOut {
    /// Every output bit of candidates, for equality checks: (index, field) of the
    /// first difference and the count of differing candidates.
    pub fn mismatches(&self, o: &BatchOut) -> (usize, Option<(usize, &'static str)>) {
        const F: [&str; 13] = [
            "status", "tick", "energy", "peak_torque", "max_track", "rms_current", "copper", "friction", "brake", "kinetic", "potential", "magnetic",
            "capacitor",
        ];
        let mut count = 0;
        let mut first = None;
        for i in 0..self.out.len().min(o.out.len()) {
            let a: &[u32] = bytemuck::cast_slice(std::slice::from_ref(&self.out[i]));
            let b: &[u32] = bytemuck::cast_slice(std::slice::from_ref(&o.out[i]));
            let mut diff = a[..13].iter().zip(&b[..13]).position(|(x, y)| x != y).map(|f| F[f]);
            if diff.is_none() {
                let (ia, ib) = (&self.intervals[i * self.max_intervals..(i + 1) * self.max_intervals], &o.intervals[i * o.max_intervals..(i + 1) * o.max_intervals]);
                if ia.iter().zip(ib).any(|(x, y)| x[0].to_bits() != y[0].to_bits() || x[1].to_bits() != y[1].to_bits()) {
                    diff = Some("intervals");
                }
            }
            if let Some(f) = diff {
                count += 1;
                first.get_or_insert((i, f));
            }
        }
        count += self.out.len().abs_diff(o.out.len());
        (count, first)
    }

    /// One candidate's result in SI f64, or its divergence as an error.
    pub fn result(&self, i: usize, cands: &Candidates) -> Result<SimResult> {
        let o = &self.out[i];
        let h = &cands.headers[i];
        if o.status != STATUS_OK {
            let what = if o.status == STATUS_NONFINITE { "a state became non-finite" } else { "current beyond 10x the limit" };
            return Err(Error::Diverged(format!("candidate {i}: {what} at tick {} (t = {:.6} s)", o.tick, o.tick as f64 * h.period as f64 / h.n_ticks as f64)));
        }
        let ledger = Ledger {
            copper_j: o.copper as f64,
            friction_j: o.friction as f64,
            brake_j: o.brake as f64,
            kinetic_j: o.kinetic as f64,
            potential_j: o.potential as f64,
            magnetic_j: o.magnetic as f64,
            capacitor_j: o.capacitor as f64,
        };
        let iv = &self.intervals[i * self.max_intervals..];
        let intervals = cands.intervals[i]
            .iter()
            .enumerate()
            .map(|(k, it)| IntervalMax {
                segment: it.segment,
                index: it.index,
                t_start_s: it.t_start,
                t_end_s: it.t_end,
                peak_torque_nm: iv[k][0] as f64,
                max_tracking_error_rad: iv[k][1] as f64,
                tracking_samples: 0,
            })
            .collect();
        Ok(SimResult {
            energy_j: o.energy as f64,
            peak_torque_nm: o.peak_torque as f64,
            max_tracking_error_rad: o.max_track as f64,
            rms_current_a: o.rms_current as f64,
            ledger_residual_j: o.energy as f64 - ledger.total(),
            ledger,
            ticks_per_cycle: h.n_ticks as usize,
            period_s: h.period as f64,
            intervals,
            trace: None,
        })
    }
}

/// Which arithmetic the CPU kernel uses (see the module header).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ArithMode {
    pub fused_fma: bool,
    pub flush_denormals: bool,
}

impl Default for ArithMode {
    /// The canonical mode: IEEE fused multiply-add, denormals kept.
    fn default() -> Self {
        ArithMode { fused_fma: true, flush_denormals: false }
    }
}

/// Run the batch on the CPU: chunks of `LANES` candidates spread over rayon's
/// threads; each candidate's result depends on nothing but its own inputs.
pub fn run_cpu(m: &BatchMachine, c: &Candidates, mode: ArithMode) -> BatchOut {
    let n = c.len();
    let mi = c.max_intervals().max(1);
    let mut out = vec![Out::zeroed(); n];
    let mut intervals = vec![[0f32; 2]; n * mi];
    out.par_chunks_mut(LANES).zip(intervals.par_chunks_mut(LANES * mi)).enumerate().for_each(|(ci, (o, iv))| {
        let _ftz = mode.flush_denormals.then(denormal_guard);
        run_chunk_dispatch(m, c, ci * LANES, o, iv, mi, mode.fused_fma);
    });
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

fn run_chunk_dispatch(m: &BatchMachine, c: &Candidates, first: usize, o: &mut [Out], iv: &mut [[f32; 2]], mi: usize, fused: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: the features were detected at run time.
            unsafe {
                if fused {
                    chunk_avx2::<Fused>(m, c, first, o, iv, mi)
                } else {
                    chunk_avx2::<Unfused>(m, c, first, o, iv, mi)
                }
            }
            return;
        }
    }
    if fused {
        run_chunk::<Fused>(m, c, first, o, iv, mi)
    } else {
        run_chunk::<Unfused>(m, c, first, o, iv, mi)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chunk_avx2<A: Arith>(m: &BatchMachine, c: &Candidates, first: usize, o: &mut [Out], iv: &mut [[f32; 2]], mi: usize) {
    run_chunk::<A>(m, c, first, o, iv, mi)
}

/// Table index of `fl = floor(x)` modulo the node count (a power of two):
/// `fl + 1.5·2^23` lies in [2^23, 2^24) for |fl| < 2^22, where the mantissa
/// bits hold `fl + 2^22` exactly, and 2^22 is a multiple of the node count. No
/// float→int conversion, so no saturation rules to mirror; WGSL does the same.
#[inline(always)]
fn table_index(fl: f32, mask: u32) -> usize {
    ((fl + 12_582_912.0).to_bits() & mask) as usize
}

/// Table lookup per lane: the first `Q` of `[J, J', dW/dθ, W]`, linearly
/// interpolated at `th`.
#[inline(always)]
fn mech<A: Arith, const Q: usize>(p: &Params, tab: &[[f32; 4]], th: V) -> [V; Q] {
    let mut cache = Cell::default();
    mech_cached::<A, Q>(p, tab, th, &mut cache)
}

/// The table cell each lane used last, as lane vectors: consecutive RK4
/// stages nearly always fall in the same cell, and reusing its values skips
/// the per-lane loads (the values, hence the bits, are the same).
#[derive(Clone, Copy)]
struct Cell {
    idx: [u32; LANES],
    val: [V; 4],
    del: [V; 4],
}

impl Default for Cell {
    fn default() -> Self {
        Cell { idx: [u32::MAX; LANES], val: [V::splat(0.0); 4], del: [V::splat(0.0); 4] }
    }
}

#[inline(always)]
fn mech_cached<A: Arith, const Q: usize>(p: &Params, tab: &[[f32; 4]], th: V, cache: &mut Cell) -> [V; Q] {
    let x = th * V::splat(p.tab_scale);
    let fl = x.floor();
    let u = x - fl;
    let mask = p.tab_n - 1;
    debug_assert_eq!(tab.len(), 3 * p.tab_n as usize);
    let mut idx = [0u32; LANES];
    let mut changed = false;
    for l in 0..LANES {
        idx[l] = table_index(fl.0[l], mask) as u32;
        changed |= idx[l] != cache.idx[l];
    }
    if !changed {
        return std::array::from_fn(|q| V::fma::<A>(u, cache.del[q], cache.val[q]));
    }
    for l in 0..LANES {
        let i = idx[l] as usize;
        if cache.idx[l] != i as u32 {
            cache.idx[l] = i as u32;
            // SAFETY: i ≤ mask = tab_n − 1 and tab.len() == 3 tab_n (BatchMachine::with_table).
            let (val, del) = unsafe { (tab.get_unchecked(3 * i), tab.get_unchecked(3 * i + 1)) };
            for q in 0..4 {
                cache.val[q].0[l] = val[q];
                cache.del[q].0[l] = del[q];
            }
        }
    }
    std::array::from_fn(|q| V::fma::<A>(u, cache.del[q], cache.val[q]))
}

/// `W` per lane, from the third entry of each node.
#[inline(always)]
fn potential<A: Arith>(p: &Params, tab: &[[f32; 4]], th: V) -> V {
    let x = th * V::splat(p.tab_scale);
    let fl = x.floor();
    let u = x - fl;
    let mut r = V::splat(0.0);
    for l in 0..LANES {
        let w = tab[3 * table_index(fl.0[l], p.tab_n - 1) + 2];
        r.0[l] = A::fma(u.0[l], w[1], w[0]);
    }
    r
}

/// Plant state: θ, ω, i_d, i_q, ∫i_d, ∫i_q, ∫(i_d² + i_q²), friction energy.
type S = [V; 8];

/// Right-hand side of the plant (mirrors `deriv` in cycle.wgsl).
#[inline(always)]
fn deriv<A: Arith>(p: &Params, tab: &[[f32; 4]], x: &S, vd: V, vq: V, cell: &mut Cell) -> S {
    let [th, w, id, iq, ..] = *x;
    let [inv_j, dj, dw] = mech_cached::<A, 3>(p, tab, th, cell);
    let tm = V::fma::<A>(V::splat(p.k_rel), id, V::splat(p.k_lambda)) * iq;
    let wc = (w * V::splat(p.fr_inv_weps)).max(V::splat(-1.0)).min(V::splat(1.0));
    let mr = V::fma::<A>(V::splat(p.fr_b), w, V::splat(p.fr_mc) * wc);
    let mut f = (tm - mr) - dw;
    f = V::fma::<A>(V::splat(-0.5) * dj, w * w, f);
    let dwdt = f * inv_j;
    let did = V::fma::<A>(V::splat(p.plq_ld) * w, iq, V::fma::<A>(-V::splat(p.r_ld), id, vd * V::splat(p.inv_ld)));
    let diq = V::fma::<A>(-V::splat(p.p_lq) * w, V::fma::<A>(V::splat(p.ld), id, V::splat(p.lambda)), V::fma::<A>(-V::splat(p.r_lq), iq, vq * V::splat(p.inv_lq)));
    // ∫(i_d² + i_q²): the 3/2 R_s factor is applied per tick, since a factor
    // common to all RK4 stages invites a GPU compiler to factor it out (NIR does).
    let isq = V::fma::<A>(id, id, iq * iq);
    [w, dwdt, did, diq, id, iq, isq, mr * w]
}

#[inline(always)]
fn axpy<A: Arith>(x: &S, k: &S, h: V) -> S {
    let mut y = *x;
    for i in 0..8 {
        y[i] = V::fma::<A>(k[i], h, x[i]);
    }
    y
}

/// Stored energies (kinetic, potential, magnetic) of a state.
#[inline(always)]
fn stored<A: Arith>(p: &Params, tab: &[[f32; 4]], x: &S) -> [V; 3] {
    let [_, _, _, jm] = mech::<A, 4>(p, tab, x[0]);
    let wp = potential::<A>(p, tab, x[0]);
    let ek = (V::splat(0.5) * jm) * (x[1] * x[1]);
    let em = V::fma::<A>(V::splat(p.m_ld) * x[2], x[2], (V::splat(p.m_lq) * x[3]) * x[3]);
    [ek, wp, em]
}

/// The law at `t` per lane: θ*, ω* and the piece (interval) index; `cur` is each
/// lane's piece cursor, moved forward (ticks come in time order) or back to the
/// first piece at a new cycle (mirrors `law` in cycle.wgsl).
#[inline(always)]
fn law<A: Arith>(c: &Candidates, hd: &[Header], period: V, inv_period: V, advance: V, t: V, cur: &mut [u32; LANES]) -> (V, V, [u32; LANES]) {
    let cyc = (t * inv_period).floor();
    let mut tm = V::fma::<A>(-cyc, period, t);
    let mut cy = cyc;
    let neg = tm.lt(V::splat(0.0));
    tm = V::select(tm, tm + period, neg);
    cy = V::select(cy, cy - V::splat(1.0), neg);
    let ge = tm.ge(period);
    tm = V::select(tm, tm - period, ge);
    cy = V::select(cy, cy + V::splat(1.0), ge);
    let mut th = V::splat(0.0);
    let mut om = V::splat(0.0);
    let mut idx = [0u32; LANES];
    for l in 0..LANES {
        let h = &hd[l];
        let end = h.first_piece + h.n_pieces;
        let mut k = cur[l];
        if tm.0[l] < c.pieces[k as usize].t_start {
            k = h.first_piece;
        }
        while k + 1 < end && tm.0[l] >= c.pieces[k as usize + 1].t_start {
            k += 1;
        }
        cur[l] = k;
        let pc = &c.pieces[k as usize];
        let u = (tm.0[l] - pc.t_start) * pc.inv_h;
        let cf = &pc.c;
        let pos = A::fma(A::fma(A::fma(A::fma(A::fma(cf[5], u, cf[4]), u, cf[3]), u, cf[2]), u, cf[1]), u, cf[0]);
        let dpos = A::fma(A::fma(A::fma(A::fma(5.0 * cf[5], u, 4.0 * cf[4]), u, 3.0 * cf[3]), u, 2.0 * cf[2]), u, cf[1]);
        th.0[l] = A::fma(cy.0[l], advance.0[l], pos);
        om.0[l] = dpos * pc.inv_h;
        idx[l] = k - h.first_piece;
    }
    (th, om, idx)
}

/// The kernel over one chunk of `LANES` candidates (mirrors `main` in cycle.wgsl).
#[inline(always)]
fn run_chunk<A: Arith>(bm: &BatchMachine, c: &Candidates, first: usize, o: &mut [Out], iv: &mut [[f32; 2]], mi: usize) {
    let p = &bm.params;
    let tab = &bm.table[..];
    let live = o.len();
    // Per-lane candidate data; unused lanes repeat the last candidate.
    let hd: Vec<Header> = (0..LANES).map(|l| c.headers[first + l.min(live - 1)]).collect();
    let n_ticks: Vec<u32> = hd.iter().map(|h| h.n_ticks).collect();
    let total: Vec<u32> = n_ticks.iter().map(|n| n * (p.warmup + 1)).collect();
    let first_measured: Vec<u32> = n_ticks.iter().map(|n| n * p.warmup).collect();
    let max_total = *total.iter().max().unwrap();
    let period = V(std::array::from_fn(|l| hd[l].period));
    let inv_period = V(std::array::from_fn(|l| hd[l].inv_period));
    let advance = V(std::array::from_fn(|l| hd[l].advance));
    let mut cur: [u32; LANES] = std::array::from_fn(|l| hd[l].first_piece);

    // Static equilibrium at θ*(0).
    let (th0, _, _) = law::<A>(c, &hd, period, inv_period, advance, V::splat(0.0), &mut cur);
    let [_, _, dw0] = mech::<A, 3>(p, tab, th0);
    let iq0 = dw0 * V::splat(p.inv_k_lambda);
    let z = V::splat(0.0);
    let mut x: S = [th0, z, z, iq0, z, z, z, z];
    let mut i_v = iq0;
    let mut i_d_int = z;
    let mut i_q_int = V::splat(p.rs) * iq0;
    let mut w_ref = z;
    let mut iq_ref = iq0;
    let mut e_cap = z;
    let mut e_grid = z;
    let mut copper = z;
    let mut friction = z;
    let mut brake = z;
    let mut peak = z;
    let mut track = z;
    let mut i2 = z;
    let mut start = [z; 4];
    let mut status = [STATUS_OK; LANES];
    let mut tick_out = [0u32; LANES];
    let mut ivl = vec![[0f32; 2]; LANES * mi];
    let mut cell = Cell::default();
    let h = V::splat(p.h);
    let hh = V::splat(p.h_half);
    let h6 = V::splat(p.h_sixth);

    for k in 0..max_total {
        // Lanes still running: inside their own tick count and not diverged.
        let run = M(std::array::from_fn(|l| k < total[l] && status[l] == STATUS_OK));
        if !run.any() {
            break;
        }
        let meas = M(std::array::from_fn(|l| run.0[l] && k >= first_measured[l]));
        let t = V::splat(k as f32) * V::splat(p.t_i);
        let (th_ref, om_ref, idx) = law::<A>(c, &hd, period, inv_period, advance, t, &mut cur);
        for l in 0..LANES {
            if k == first_measured[l] {
                let st = stored::<A>(p, tab, &x);
                start[0].0[l] = st[0].0[l];
                start[1].0[l] = st[1].0[l];
                start[2].0[l] = st[2].0[l];
                start[3].0[l] = e_cap.0[l];
            }
        }
        // 1. position loop
        if k % p.pos_every == 0 {
            let err = th_ref - x[0];
            w_ref = V::fma::<A>(V::splat(p.kp_pos), err, V::splat(p.kff_pos) * om_ref);
            let ae = err.abs();
            track = V::select(track, track.max(ae), meas);
            for l in 0..LANES {
                if meas.0[l] {
                    let s = &mut ivl[l * mi + idx[l] as usize];
                    s[1] = if ae.0[l] > s[1] { ae.0[l] } else { s[1] };
                }
            }
        }
        // 2. velocity loop
        if k % p.vel_every == 0 {
            let e = w_ref - x[1];
            let u = V::fma::<A>(V::splat(p.kp_vel), e, i_v);
            let sat = u.abs().gt(V::splat(p.i_max));
            let lim = V::select(V::splat(-p.i_max), V::splat(p.i_max), u.gt(V::splat(0.0)));
            iq_ref = V::select(u, lim, sat);
            i_v = V::select(V::fma::<A>(V::splat(p.ki_vel_tv), e, i_v), i_v, sat);
        }
        // 3. current loops and the voltage circle
        let ed = -x[2];
        let eq = iq_ref - x[3];
        let mut vd = V::fma::<A>(V::splat(p.kp_cur), ed, i_d_int);
        let mut vq = V::fma::<A>(V::splat(p.kp_cur), eq, i_q_int);
        let v2 = V::fma::<A>(vd, vd, vq * vq);
        let over = v2.gt(V::splat(p.v_lim2));
        let sc = V::splat(p.v_lim) * V::rsqrt::<A>(V::select(V::splat(1.0), v2, over));
        vd = V::select(vd, vd * sc, over);
        vq = V::select(vq, vq * sc, over);
        i_d_int = V::select(V::fma::<A>(V::splat(p.ki_cur_ti), ed, i_d_int), i_d_int, over);
        i_q_int = V::select(V::fma::<A>(V::splat(p.ki_cur_ti), eq, i_q_int), i_q_int, over);
        // 4. plant: RK4, n_sub steps
        let x_old = x;
        for q in 4..8 {
            x[q] = z;
        }
        for _ in 0..p.n_sub {
            let k1 = deriv::<A>(p, tab, &x, vd, vq, &mut cell);
            let k2 = deriv::<A>(p, tab, &axpy::<A>(&x, &k1, hh), vd, vq, &mut cell);
            let k3 = deriv::<A>(p, tab, &axpy::<A>(&x, &k2, hh), vd, vq, &mut cell);
            let k4 = deriv::<A>(p, tab, &axpy::<A>(&x, &k3, h), vd, vq, &mut cell);
            for q in 0..8 {
                let s = V::fma::<A>(V::splat(2.0), k2[q] + k3[q], k1[q] + k4[q]);
                x[q] = V::fma::<A>(h6, s, x[q]);
            }
        }
        let e_in = V::splat(1.5) * V::fma::<A>(vd, x[4], vq * x[5]);
        // 5. DC bus in energy form
        let pos_in = e_in.gt(z);
        let take = e_cap.min(e_in);
        let e_cap_a = e_cap - take;
        let grid = V::select(z, e_in - take, pos_in);
        let mut e_cap_n = V::select(e_cap - e_in, e_cap_a, pos_in);
        let br_on = e_cap_n.gt(V::splat(p.e_max));
        let br = V::select(z, e_cap_n - V::splat(p.e_max), br_on);
        e_cap_n = V::select(e_cap_n, V::splat(p.e_max), br_on);
        // divergence: non-finite state or |i|² beyond (10 i_max)²
        let i_sq = V::fma::<A>(x[2], x[2], x[3] * x[3]);
        // Exponent bits all ones (inf, NaN) in any state, or overcurrent, in any lane?
        const EXP: u32 = 0x7F80_0000;
        let mut bad = false;
        for l in 0..LANES {
            let nonfinite = x.iter().chain(std::iter::once(&e_cap_n)).any(|v| v.0[l].to_bits() & EXP == EXP);
            bad |= nonfinite | (i_sq.0[l] > p.i_lim2);
        }
        for l in 0..LANES {
            if !bad || !run.0[l] {
                continue;
            }
            let finite = x.iter().all(|v| v.0[l].is_finite()) && e_cap_n.0[l].is_finite();
            if !finite {
                status[l] = STATUS_NONFINITE;
                tick_out[l] = k;
            } else if i_sq.0[l] > p.i_lim2 {
                status[l] = STATUS_OVERCURRENT;
                tick_out[l] = k;
            }
        }
        // A lane that diverged at this tick stops here, before its sums (the
        // WGSL invocation breaks out of its loop at the same point).
        let ok = M(std::array::from_fn(|l| run.0[l] && status[l] == STATUS_OK));
        let meas = meas.and(ok);
        for q in 0..8 {
            x[q] = V::select(x_old[q], x[q], run);
        }
        e_cap = V::select(e_cap, e_cap_n, ok);
        let tq = (V::fma::<A>(V::splat(p.k_rel), x[2], V::splat(p.k_lambda)) * x[3]).abs();
        e_grid = V::select(e_grid, e_grid + grid, meas);
        copper = V::select(copper, V::fma::<A>(V::splat(p.k15r), x[6], copper), meas);
        friction = V::select(friction, friction + x[7], meas);
        brake = V::select(brake, brake + br, meas);
        peak = V::select(peak, peak.max(tq), meas);
        i2 = V::select(i2, i2 + i_sq, meas);
        for l in 0..LANES {
            if meas.0[l] {
                let s = &mut ivl[l * mi + idx[l] as usize];
                s[0] = if tq.0[l] > s[0] { tq.0[l] } else { s[0] };
            }
        }
    }
    let st = stored::<A>(p, tab, &x);
    for l in 0..live {
        // mean of i² over the cycle, halved: the RMS phase current
        let ms = i2.0[l] * hd[l].inv_2n;
        let rms = if ms > 0.0 { ms * V::rsqrt::<A>(V::splat(ms)).0[0] } else { 0.0 };
        o[l] = if status[l] != STATUS_OK {
            Out { status: status[l], tick: tick_out[l], ..Out::zeroed() }
        } else {
            Out {
            status: status[l],
            tick: tick_out[l],
            energy: e_grid.0[l],
            peak_torque: peak.0[l],
            max_track: track.0[l],
            rms_current: rms,
            copper: copper.0[l],
            friction: friction.0[l],
            brake: brake.0[l],
            kinetic: st[0].0[l] - start[0].0[l],
            potential: st[1].0[l] - start[1].0[l],
            magnetic: st[2].0[l] - start[2].0[l],
            capacitor: e_cap.0[l] - start[3].0[l],
            _pad: [0.0; 3],
            }
        };
        iv[l * mi..(l + 1) * mi].copy_from_slice(&ivl[l * mi..(l + 1) * mi]);
    }
}
