//! What the CPU kernel keeps that its WGSL twin does not need: a WGSL
//! invocation loads the table cell, the law's piece and the interval record
//! it uses, while the CPU kernel runs `N` lanes at once and keeps each of
//! these as lane vectors, rebuilt only when a lane moves on. Each holds the
//! values the per-lane loads would give, so no bit changes (`docs/kernel.md`
//! lists these differences).

// Per-lane loops index several lane vectors by the lane (see lanes/).
#![allow(clippy::needless_range_loop)]

use super::lanes::{Simd, M, U, V};
use super::layout::{Header, Out, Params};
use super::prepare::Candidates;

/// The table cell each lane used last, as lane vectors: consecutive RK4
/// stages nearly always fall in the same cell, and reusing its values skips
/// the per-lane loads.
#[derive(Clone, Copy)]
pub(super) struct Cell<const N: usize> {
    simd: Simd<N>,
    pub(super) idx: U<N>,
    pub(super) val: [V<N>; 4],
    pub(super) del: [V<N>; 4],
}

impl<const N: usize> Cell<N> {
    /// No cell loaded yet.
    pub(super) fn new(simd: Simd<N>) -> Self {
        Cell { simd, idx: simd.usplat(u32::MAX), val: [simd.splat(0.0); 4], del: [simd.splat(0.0); 4] }
    }
}

impl<const N: usize> Cell<N> {
    /// Load every lane's cell `idx` (table node index) as whole vectors, a
    /// row of four per lane transposed (`Simd::rows`): per-lane stores into a
    /// vector that is then loaded whole stall store forwarding, and per-lane
    /// loads with inserts cost twice the transpose (measured).
    #[inline(always)]
    pub(super) fn load(&mut self, p: &Params, tab: &[[f32; 4]], idx: U<N>) {
        assert!(tab.len() >= 3 * (p.tab_base + p.tab_n) as usize);
        self.idx = idx;
        let base: [usize; N] = std::array::from_fn(|l| 3 * (p.tab_base as usize + (idx[l] & (p.tab_n - 1)) as usize));
        let next: [usize; N] = std::array::from_fn(|l| base[l] + 1);
        // Row loads, not gathers: `vgatherdps` (AVX2) made the 8-lane kernel
        // 2-3 % slower on Zen 1 (measured), and Intel's Downfall microcode
        // slows gathers further.
        // SAFETY: base[l] + 1 < 3 (tab_base + tab_n) ≤ tab.len() (masked index, assert above).
        (self.val, self.del) = unsafe { (self.simd.rows(tab, &base), self.simd.rows(tab, &next)) };
    }
}

/// The speeds from which the friction's clamps bind (model §1a: `M_c`'s and
/// the gearbox's `M_g`'s `clamp(ω/ω_ε, −1, 1)` is ±1): where every lane is at
/// least that fast, the Coulomb term is `±M_c (± M_g)`, a constant where the
/// lanes share a sign and by sign bits where not: the bits the clamp gives,
/// without its multiplies, min and max on ω's chain from one RK4 stage to the
/// next (the chain that bounds the kernel, docs/benchmarks.md).
#[derive(Clone, Copy)]
pub(super) struct Clamps<const N: usize> {
    /// `|ω|` from which both clamps give ±1 (+inf: never taken as bound),
    /// and its negative.
    pub(super) w_bound: V<N>,
    pub(super) w_bound_neg: V<N>,
    /// The Coulomb term where every lane has ω ≥ bound, and ω ≤ −bound.
    pub(super) mc_pos: V<N>,
    pub(super) mc_neg: V<N>,
}

impl<const N: usize> Clamps<N> {
    pub(super) fn new(simd: Simd<N>, p: &Params) -> Self {
        let mut w = binds_from(p.fr_inv_weps);
        // `M_c·(±1)`, then `fma(M_g, ±1, ·)` = the rounded sum, as the kernel forms them.
        let (mut pos, mut neg) = (p.fr_mc, -p.fr_mc);
        if p.fr_mg != 0.0 {
            w = w.max(binds_from(p.fr_inv_wepsg));
            pos += p.fr_mg;
            neg += -p.fr_mg;
        }
        Clamps { w_bound: simd.splat(w), w_bound_neg: simd.splat(-w), mc_pos: simd.splat(pos), mc_neg: simd.splat(neg) }
    }

    /// Never taken as bound: the clamps' arithmetic in every lane (tests).
    #[cfg(test)]
    pub(super) fn never(simd: Simd<N>, p: &Params) -> Self {
        let c = Self::new(simd, p);
        Clamps { w_bound: simd.splat(f32::INFINITY), w_bound_neg: simd.splat(f32::NEG_INFINITY), ..c }
    }
}

/// The least `t ≥ 0` with `fl(t·c) ≥ 1` in f32, so that `|ω| ≥ t` gives
/// `|fl(ω·c)| ≥ 1` (rounding is monotone); +inf where `c` is not a positive
/// finite number or no such `t` is found near `1/c`.
pub(super) fn binds_from(c: f32) -> f32 {
    if !(c > 0.0 && c.is_finite()) {
        return f32::INFINITY;
    }
    let mut t = (1.0 / c as f64) as f32;
    for _ in 0..4 {
        if !t.is_finite() || t * c >= 1.0 {
            break;
        }
        t = t.next_up();
    }
    if !(t.is_finite() && t * c >= 1.0) {
        return f32::INFINITY;
    }
    while t > 0.0 && t.next_down() * c >= 1.0 {
        t = t.next_down();
    }
    t
}

/// The piece of the law each lane is in, its coefficients as lane vectors:
/// a tick nearly always falls in its lane's piece of the tick before, and
/// then the law is one vector Horner. `t1` is the next piece's start (+inf
/// after the last). WGSL's cursor is the piece index `k` alone.
#[derive(Clone, Copy)]
pub(super) struct PieceCell<const N: usize> {
    k: [u32; N],
    /// `k` − the law's first piece: the interval index.
    pub(super) idx: U<N>,
    pub(super) t0: V<N>,
    pub(super) t1: V<N>,
    pub(super) inv_h: V<N>,
    pub(super) c: [V<N>; 6],
    pub(super) dc: [V<N>; 5],
}

impl<const N: usize> PieceCell<N> {
    /// Each lane at its law's first piece, loaded at the first `seek` (t0 = +inf).
    pub(super) fn at_start(simd: Simd<N>, hd: &[Header]) -> Self {
        PieceCell {
            k: std::array::from_fn(|l| hd[l].first_piece),
            idx: simd.usplat(0),
            t0: simd.splat(f32::INFINITY),
            t1: simd.splat(0.0),
            inv_h: simd.splat(0.0),
            c: [simd.splat(0.0); 6],
            dc: [simd.splat(0.0); 5],
        }
    }

    /// Move each lane to the piece holding its `tm`: forward (ticks come in
    /// time order), or back to the first piece at a new cycle.
    #[inline(always)]
    pub(super) fn seek(&mut self, c: &Candidates, hd: &[Header], tm: V<N>) {
        for l in 0..N {
            let h = &hd[l];
            let end = h.first_piece + h.n_pieces;
            let mut k = self.k[l];
            if tm[l] < c.pieces[k as usize].t_start {
                k = h.first_piece;
            }
            while k + 1 < end && tm[l] >= c.pieces[k as usize + 1].t_start {
                k += 1;
            }
            self.k[l] = k;
            self.idx[l] = k - h.first_piece;
            let pc = &c.pieces[k as usize];
            self.t0[l] = pc.t_start;
            self.t1[l] = if k + 1 < end { c.pieces[k as usize + 1].t_start } else { f32::INFINITY };
            self.inv_h[l] = pc.inv_h;
            let cf = &pc.c;
            for q in 0..6 {
                self.c[q][l] = cf[q];
            }
            // The derivative's coefficients, as WGSL's `law` forms them.
            self.dc[0][l] = cf[1];
            self.dc[1][l] = 2.0 * cf[2];
            self.dc[2][l] = 3.0 * cf[3];
            self.dc[3][l] = 4.0 * cf[4];
            self.dc[4][l] = 5.0 * cf[5];
        }
    }
}

/// The per-interval maxima (`[0]` torque, `[1]` tracking) of `N` lanes, `mi`
/// intervals each: the maxima of each lane's current interval run as lane
/// vectors and are merged into the record when the lane leaves it. They are
/// maxima of non-negative, finite values, which no merge order changes, so
/// the record holds the bits of WGSL's per-tick update.
pub(super) struct IntervalMaxima<const N: usize> {
    simd: Simd<N>,
    mi: usize,
    record: Vec<[f32; 2]>,
    at: U<N>,
    track: V<N>,
    torque: V<N>,
}

impl<const N: usize> IntervalMaxima<N> {
    pub(super) fn new(simd: Simd<N>, mi: usize) -> Self {
        IntervalMaxima { simd, mi, record: vec![[0f32; 2]; N * mi], at: simd.usplat(0), track: simd.splat(0.0), torque: simd.splat(0.0) }
    }

    // Inlined like the rest: a call would keep the running maxima in memory
    // instead of registers.
    #[inline(always)]
    fn merge(&mut self, l: usize) {
        let s = &mut self.record[l * self.mi + self.at[l] as usize];
        s[0] = if self.torque[l] > s[0] { self.torque[l] } else { s[0] };
        s[1] = if self.track[l] > s[1] { self.track[l] } else { s[1] };
    }

    /// The lanes are in intervals `idx` at this tick.
    #[inline(always)]
    pub(super) fn enter(&mut self, idx: U<N>) {
        let same = idx.eq(self.at);
        if !same.all() {
            for l in 0..N {
                if !same.lane(l) {
                    self.merge(l);
                }
            }
            let z = self.simd.splat(0.0);
            self.track = V::select(z, self.track, same);
            self.torque = V::select(z, self.torque, same);
            self.at = idx;
        }
    }

    /// A tracking error in lanes `meas`.
    #[inline(always)]
    pub(super) fn track(&mut self, ae: V<N>, meas: M<N>) {
        self.track = V::select(self.track, self.track.max(ae), meas);
    }

    /// A torque in lanes `meas`.
    #[inline(always)]
    pub(super) fn torque(&mut self, tq: V<N>, meas: M<N>) {
        self.torque = V::select(self.torque, self.torque.max(tq), meas);
    }

    /// The record, every lane's last interval merged: `mi` pairs per lane.
    pub(super) fn finish(mut self) -> Vec<[f32; 2]> {
        for l in 0..N {
            self.merge(l);
        }
        self.record
    }
}

/// A chunk's output buffers, per lane: its `Out`, `mi` interval records, and
/// `stride` inverter-energy slots (`stride` = 0 when no lane keeps a trace).
/// WGSL writes the same into its storage buffers at the candidate's place.
pub(super) struct Sink<'a> {
    pub(super) o: &'a mut [Out],
    pub(super) iv: &'a mut [[f32; 2]],
    pub(super) mi: usize,
    pub(super) eins: &'a mut [f32],
    pub(super) stride: usize,
}

impl Sink<'_> {
    /// Lanes `from..to` of this chunk as a chunk of their own.
    pub(super) fn lanes(&mut self, from: usize, to: usize) -> Sink<'_> {
        let (mi, st) = (self.mi, self.stride);
        Sink { o: &mut self.o[from..to], iv: &mut self.iv[from * mi..to * mi], mi, eins: &mut self.eins[from * st..to * st], stride: st }
    }
}

#[cfg(test)]
mod tests {
    use super::binds_from;

    /// The bound is the least f32 from which `t·c` rounds to 1 or more, so
    /// every |ω| at or above it clamps to ±1 and no smaller one is taken.
    #[test]
    fn the_clamp_bound_is_the_least_speed_at_which_the_clamp_binds() {
        for c in [20.0f32, 1.0 / 0.05, 1.0 / 0.031, 3.0, 7.0, 1e-30, 1e30, 0.1, 1.0 / 3.0] {
            let t = binds_from(c);
            assert!(t.is_finite() && t * c >= 1.0, "c = {c}: t = {t}");
            assert!(t.next_down() * c < 1.0, "c = {c}: {t} is not the least");
        }
        for c in [0.0, -1.0, f32::INFINITY, f32::NAN] {
            assert_eq!(binds_from(c), f32::INFINITY, "c = {c}: never taken as bound");
        }
    }
}
