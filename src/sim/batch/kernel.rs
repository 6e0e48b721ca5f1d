//! The CPU batch kernel: `shaders/cycle.wgsl` written for lane vectors,
//! function for function in the same order and with the same names (tested).
//! A WGSL invocation is one lane here; where WGSL writes `if (c) { … }` for
//! its one candidate, this kernel writes a per-lane `select` or a loop over
//! lanes. The differences that change no value (one long tick loop instead of
//! dispatch slices, lane masks, the caches of `cache.rs`) are listed in
//! `docs/kernel.md`; `model §N` tags name the section of `docs/model.md` that
//! each step implements.

// The functions take what their WGSL twins take, argument for argument (the
// shader has no structs of borrowed state to group them in).
#![allow(clippy::too_many_arguments)]

use super::arith::{kahan_add, rsqrt, table_index};
use super::cache::{Cell, Clamps, IntervalMaxima, PieceCell, Sink};
use super::lanes::{Arith, Simd, M, U, V};
use super::layout::{Header, Out, Params, NO_TRACE, STATUS_NONFINITE, STATUS_OK, STATUS_OVERCURRENT};
use super::prepare::{BatchMachine, Candidates};
use bytemuck::Zeroable;

/// model §1 (tabulated): the first `Q` of `[1/J, J', dW/dθ, J]` at `th`,
/// linearly interpolated (three table entries per node).
#[inline(always)]
fn mech<A: Arith, const N: usize, const Q: usize>(simd: Simd<N>, p: &Params, tab: &[[f32; 4]], th: V<N>, cache: &mut Cell<N>) -> [V<N>; Q] {
    let x = th * simd.splat(p.tab_scale);
    let fl = x.floor();
    let u = x - fl;
    // `table_index` of every lane at once.
    let idx = (fl + simd.splat(12_582_912.0)).to_bits().and(p.tab_n - 1);
    // The early return keeps the cached cell in registers on the common path
    // (one `if` around the load instead cost ~100 instructions a tick).
    if idx.eq(cache.idx).all() {
        return std::array::from_fn(|q| V::fma::<A>(u, cache.del[q], cache.val[q]));
    }
    cache.load(p, tab, idx);
    std::array::from_fn(|q| V::fma::<A>(u, cache.del[q], cache.val[q]))
}

/// model §1: `W` at `th`, from the third table entry of each node.
#[inline(always)]
fn potential<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, tab: &[[f32; 4]], th: V<N>) -> V<N> {
    let x = th * simd.splat(p.tab_scale);
    let fl = x.floor();
    let u = x - fl;
    let mut r = simd.splat(0.0);
    for l in 0..N {
        let w = tab[3 * (p.tab_base as usize + table_index(fl[l], p.tab_n - 1)) + 2];
        r[l] = A::fma(u[l], w[1], w[0]);
    }
    r
}

/// Plant state (model §4): θ, ω, i_d, i_q, ∫i_d, ∫i_q, ∫(i_d² + i_q²),
/// friction energy. WGSL `struct S` has the fields `th, w, id, iq, qd, qq, cu,
/// fr`; here they are lanes vectors at these indices (`x[QD]` is WGSL's `x.qd`).
/// An array, not a struct: with named struct fields LLVM's SLP vectoriser split
/// the RK4 updates into 128-bit pieces and spilled, and the kernel ran at 45 %
/// of this speed (measured, `cargo bench --bench batch`).
type S<const N: usize> = [V<N>; 8];
const TH: usize = 0;
const W: usize = 1;
const ID: usize = 2;
const IQ: usize = 3;
const QD: usize = 4;
const QQ: usize = 5;
const CU: usize = 6;
const FR: usize = 7;

/// Right-hand side of the plant: model §1 eq. 1 (mechanism with friction) and
/// model §2 (d-q currents), plus the integrands of model §4.
#[inline(always)]
fn deriv<A: Arith, const N: usize>(
    simd: Simd<N>,
    p: &Params,
    tab: &[[f32; 4]],
    x: &S<N>,
    vd: V<N>,
    vq: V<N>,
    cell: &mut Cell<N>,
    clamps: &Clamps<N>,
) -> S<N> {
    let th = x[TH];
    let w = x[W];
    let id = x[ID];
    let iq = x[IQ];
    let [inv_j, dj, dw] = mech::<A, N, 3>(simd, p, tab, th, cell);
    let tm = V::fma::<A>(simd.splat(p.k_rel), id, simd.splat(p.k_lambda)) * iq;
    // model §1a: M_c and the gearbox's own Coulomb term M_g. Without a gearbox
    // term (M_g = 0) it would add a zero of ω's sign to a term of ω's sign:
    // skipped, the same bits. Where both clamps bind in every lane, ±M_c (± M_g)
    // comes without the clamps' multiply, max and min (cache.rs `Clamps`): the
    // same bits, off ω's path from one RK4 stage to the next.
    let mc = if w.ge(clamps.w_bound).all() {
        clamps.mc_pos
    } else if clamps.w_bound_neg.ge(w).all() {
        clamps.mc_neg
    } else if w.abs().ge(clamps.w_bound).all() {
        // Both signs: `M_c·(±1)` and `fma(M_g, ±1, ·)` by sign bits.
        let mc = simd.splat(p.fr_mc).signed_by(w);
        if p.fr_mg != 0.0 {
            mc + simd.splat(p.fr_mg).signed_by(w)
        } else {
            mc
        }
    } else {
        let wc = (w * simd.splat(p.fr_inv_weps)).max(simd.splat(-1.0)).min(simd.splat(1.0));
        let mut mc = simd.splat(p.fr_mc) * wc;
        if p.fr_mg != 0.0 {
            let wg = (w * simd.splat(p.fr_inv_wepsg)).max(simd.splat(-1.0)).min(simd.splat(1.0));
            mc = V::fma::<A>(simd.splat(p.fr_mg), wg, mc);
        }
        mc
    };
    let mr = V::fma::<A>(simd.splat(p.fr_b), w, mc);
    let mut f = (tm - mr) - dw;
    f = V::fma::<A>(simd.splat(-0.5) * dj, w * w, f);
    let dwdt = f * inv_j;
    let did = V::fma::<A>(simd.splat(p.plq_ld) * w, iq, V::fma::<A>(-simd.splat(p.r_ld), id, vd * simd.splat(p.inv_ld)));
    let diq = V::fma::<A>(
        -simd.splat(p.p_lq) * w,
        V::fma::<A>(simd.splat(p.ld), id, simd.splat(p.lambda)),
        V::fma::<A>(-simd.splat(p.r_lq), iq, vq * simd.splat(p.inv_lq)),
    );
    // ∫(i_d² + i_q²): the 3/2 R_s factor is applied per tick, since a factor
    // common to all RK4 stages invites a GPU compiler to factor it out (NIR does).
    let isq = V::fma::<A>(id, id, iq * iq);
    // [TH, W, ID, IQ, QD, QQ, CU, FR]
    [w, dwdt, did, diq, id, iq, isq, mr * w]
}

/// `x + h k`, field for field.
#[inline(always)]
fn axpy<A: Arith, const N: usize>(x: &S<N>, k: &S<N>, h: V<N>) -> S<N> {
    let mut y = *x;
    for i in 0..8 {
        y[i] = V::fma::<A>(k[i], h, x[i]);
    }
    y
}

/// model §4: the RK4 update `x + h/6 (k1 + 2 k2 + 2 k3 + k4)`.
#[inline(always)]
fn rk4_combine<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, x: V<N>, k1: V<N>, k2: V<N>, k3: V<N>, k4: V<N>) -> V<N> {
    let s = V::fma::<A>(simd.splat(2.0), k2 + k3, k1 + k4);
    V::fma::<A>(simd.splat(p.h_sixth), s, x)
}

/// model §4: the RK4 increment `h/6 (k1 + 2 k2 + 2 k3 + k4)` alone, for the
/// slow states θ and ω, which `kahan_add` adds to their state.
#[inline(always)]
fn rk4_increment<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, k1: V<N>, k2: V<N>, k3: V<N>, k4: V<N>) -> V<N> {
    let s = V::fma::<A>(simd.splat(2.0), k2 + k3, k1 + k4);
    simd.splat(p.h_sixth) * s
}

/// Stored energies of a state (model §6): kinetic `½Jω²`, potential `W`,
/// magnetic `¾(L_d i_d² + L_q i_q²)`. WGSL `struct Stored`.
#[derive(Clone, Copy)]
struct Stored<const N: usize> {
    kin: V<N>,
    pot: V<N>,
    mag: V<N>,
}

#[inline(always)]
fn stored<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, tab: &[[f32; 4]], x: &S<N>) -> Stored<N> {
    let [_, _, _, jm] = mech::<A, N, 4>(simd, p, tab, x[TH], &mut Cell::new(simd));
    let wp = potential::<A, N>(simd, p, tab, x[TH]);
    let ek = (simd.splat(0.5) * jm) * (x[W] * x[W]);
    let em = V::fma::<A>(simd.splat(p.m_ld) * x[ID], x[ID], (simd.splat(p.m_lq) * x[IQ]) * x[IQ]);
    Stored { kin: ek, pot: wp, mag: em }
}

/// The law at `t` (model §7: evaluated at `t mod T`): θ*, ω* and the piece
/// (interval) index per lane; `cur` holds each lane's piece, moved forward
/// (ticks come in time order) or back to the first piece at a new cycle.
#[inline(always)]
fn law<A: Arith, const N: usize>(
    simd: Simd<N>,
    c: &Candidates,
    hd: &[Header],
    period: V<N>,
    inv_period: V<N>,
    advance: V<N>,
    t: V<N>,
    cur: &mut PieceCell<N>,
) -> (V<N>, V<N>, U<N>) {
    let cyc = (t * inv_period).floor();
    let mut tm = V::fma::<A>(-cyc, period, t);
    let mut cy = cyc;
    let neg = tm.lt(simd.splat(0.0));
    tm = V::select(tm, tm + period, neg);
    cy = V::select(cy, cy - simd.splat(1.0), neg);
    let ge = tm.ge(period);
    tm = V::select(tm, tm - period, ge);
    cy = V::select(cy, cy + simd.splat(1.0), ge);
    if !tm.ge(cur.t0).and(tm.lt(cur.t1)).all() {
        cur.seek(c, hd, tm);
    }
    let u = (tm - cur.t0) * cur.inv_h;
    let cf = &cur.c;
    let pos = V::fma::<A>(V::fma::<A>(V::fma::<A>(V::fma::<A>(V::fma::<A>(cf[5], u, cf[4]), u, cf[3]), u, cf[2]), u, cf[1]), u, cf[0]);
    let d = &cur.dc;
    let dpos = V::fma::<A>(V::fma::<A>(V::fma::<A>(V::fma::<A>(d[4], u, d[3]), u, d[2]), u, d[1]), u, d[0]);
    let th = V::fma::<A>(cy, advance, pos);
    let om = dpos * cur.inv_h;
    (th, om, cur.idx)
}

/// Exponent bits not all ones (all ones: inf or NaN), per lane.
#[inline(always)]
fn is_finite<const N: usize>(simd: Simd<N>, v: V<N>) -> M<N> {
    const EXP: u32 = 0x7F80_0000;
    v.to_bits().and(EXP).eq(simd.usplat(EXP)).not()
}

/// model §3 step 1, the position loop: `ω_ref` and the tracking error
/// `|θ*_m − θ_m| / i`, reported mechanism-side (model §1a).
#[inline(always)]
fn position_loop<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, th_ref: V<N>, om_ref: V<N>, th: V<N>) -> (V<N>, V<N>) {
    let err = th_ref - th;
    let w_ref = V::fma::<A>(simd.splat(p.kp_pos), err, simd.splat(p.kff_pos) * om_ref);
    (w_ref, err.abs() * simd.splat(p.inv_ratio))
}

/// model §3 step 2, the velocity loop with conditional integration: `i_q*`
/// and the integrator `I_v`, held while the reference saturates at `i_max`.
#[inline(always)]
fn velocity_loop<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, w_ref: V<N>, w: V<N>, i_v: V<N>) -> (V<N>, V<N>) {
    let e = w_ref - w;
    let u = V::fma::<A>(simd.splat(p.kp_vel), e, i_v);
    let sat = u.abs().gt(simd.splat(p.i_max));
    let lim = V::select(simd.splat(-p.i_max), simd.splat(p.i_max), u.gt(simd.splat(0.0)));
    (V::select(u, lim, sat), V::select(V::fma::<A>(simd.splat(p.ki_vel_tv), e, i_v), i_v, sat))
}

/// What the current loops give the plant and keep (WGSL `struct Volts`).
#[derive(Clone, Copy)]
struct Volts<const N: usize> {
    vd: V<N>,
    vq: V<N>,
    i_d_int: V<N>,
    i_q_int: V<N>,
}

/// model §3 step 3, the current loops with the voltage limit: both voltages
/// scaled onto the circle `v_lim` (`1/|v|` by Newton steps) and neither
/// integrator moving while they are.
#[inline(always)]
fn current_loop<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, iq_ref: V<N>, x: &S<N>, i_d_int: V<N>, i_q_int: V<N>) -> Volts<N> {
    let ed = -x[ID];
    let eq = iq_ref - x[IQ];
    let vd = V::fma::<A>(simd.splat(p.kp_cur), ed, i_d_int);
    let vq = V::fma::<A>(simd.splat(p.kp_cur), eq, i_q_int);
    let v2 = V::fma::<A>(vd, vd, vq * vq);
    let over = v2.gt(simd.splat(p.v_lim2));
    // No lane at the limit: its three Newton steps, on the chain from one
    // tick to the next, skipped (the selects below would keep these values).
    if !over.any() {
        return Volts {
            vd,
            vq,
            i_d_int: V::fma::<A>(simd.splat(p.ki_cur_ti), ed, i_d_int),
            i_q_int: V::fma::<A>(simd.splat(p.ki_cur_ti), eq, i_q_int),
        };
    }
    let sc = simd.splat(p.v_lim) * rsqrt::<A, N>(simd, V::select(simd.splat(1.0), v2, over));
    Volts {
        vd: V::select(vd, vd * sc, over),
        vq: V::select(vq, vq * sc, over),
        i_d_int: V::select(V::fma::<A>(simd.splat(p.ki_cur_ti), ed, i_d_int), i_d_int, over),
        i_q_int: V::select(V::fma::<A>(simd.splat(p.ki_cur_ti), eq, i_q_int), i_q_int, over),
    }
}

/// model §3 step 4 and §4, the plant step: RK4 over one current period in
/// `n_sub` steps with the voltages held, the tick's integrals restarted, θ and
/// ω by compensated sums (their carries `c_th`, `c_w`).
#[inline(always)]
fn plant_step<A: Arith, const N: usize>(
    simd: Simd<N>,
    p: &Params,
    tab: &[[f32; 4]],
    x: &mut S<N>,
    c_th: &mut V<N>,
    c_w: &mut V<N>,
    vd: V<N>,
    vq: V<N>,
    cell: &mut Cell<N>,
    clamps: &Clamps<N>,
) {
    let z = simd.splat(0.0);
    x[QD] = z;
    x[QQ] = z;
    x[CU] = z;
    x[FR] = z;
    let h = simd.splat(p.h);
    let hh = simd.splat(p.h_half);
    for _ in 0..p.n_sub {
        let k1 = deriv::<A, N>(simd, p, tab, x, vd, vq, cell, clamps);
        let k2 = deriv::<A, N>(simd, p, tab, &axpy::<A, N>(x, &k1, hh), vd, vq, cell, clamps);
        let k3 = deriv::<A, N>(simd, p, tab, &axpy::<A, N>(x, &k2, hh), vd, vq, cell, clamps);
        let k4 = deriv::<A, N>(simd, p, tab, &axpy::<A, N>(x, &k3, h), vd, vq, cell, clamps);
        (x[TH], *c_th) = kahan_add(x[TH], *c_th, rk4_increment::<A, N>(simd, p, k1[TH], k2[TH], k3[TH], k4[TH]));
        (x[W], *c_w) = kahan_add(x[W], *c_w, rk4_increment::<A, N>(simd, p, k1[W], k2[W], k3[W], k4[W]));
        for q in ID..8 {
            x[q] = rk4_combine::<A, N>(simd, p, x[q], k1[q], k2[q], k3[q], k4[q]);
        }
    }
}

/// model §4: the energy into the inverter over the tick, `3/2 (v_d ∫i_d + v_q ∫i_q)`.
#[inline(always)]
fn inverter_energy<A: Arith, const N: usize>(simd: Simd<N>, vd: V<N>, vq: V<N>, x: &S<N>) -> V<N> {
    simd.splat(1.5) * V::fma::<A>(vd, x[QD], vq * x[QQ])
}

/// model §5, the DC bus in energy form: the capacitor energy after the tick,
/// the mains energy it took and the brake energy it burnt.
#[inline(always)]
pub(super) fn bus<const N: usize>(simd: Simd<N>, p: &Params, e_cap: V<N>, e_in: V<N>) -> (V<N>, V<N>, V<N>) {
    let z = simd.splat(0.0);
    let pos_in = e_in.gt(z);
    let take = e_cap.min(e_in);
    let grid = V::select(z, e_in - take, pos_in);
    let e_cap_n = V::select(e_cap - e_in, e_cap - take, pos_in);
    let br_on = e_cap_n.gt(simd.splat(p.e_max));
    let br = V::select(z, e_cap_n - simd.splat(p.e_max), br_on);
    (V::select(e_cap_n, simd.splat(p.e_max), br_on), grid, br)
}

/// The divergence check: per lane, a finite state (and bus), and whether
/// `|i|²` passed `(10 i_max)²`. WGSL returns the status code itself.
#[inline(always)]
fn diverged<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, x: &S<N>, e_cap: V<N>) -> (M<N>, M<N>) {
    // Branch-free over lanes and values (it vectorises). A loop, not a fold:
    // a closure does not inherit the caller's target features, and `fold`
    // left out of line kept its intrinsics as calls (3x slower, measured).
    let mut finite = is_finite(simd, e_cap);
    for v in x {
        finite = finite.and(is_finite(simd, *v));
    }
    (finite, V::fma::<A>(x[ID], x[ID], x[IQ] * x[IQ]).gt(simd.splat(p.i_lim2)))
}

/// `|M_m|` of a state (model §2).
#[inline(always)]
fn torque<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, x: &S<N>) -> V<N> {
    (V::fma::<A>(simd.splat(p.k_rel), x[ID], simd.splat(p.k_lambda)) * x[IQ]).abs()
}

/// The sums and maxima of the measured cycle with the carries of their
/// compensated sums (WGSL `struct Sums`).
#[derive(Clone, Copy)]
struct Sums<const N: usize> {
    e_grid: V<N>,
    copper: V<N>,
    friction: V<N>,
    brake: V<N>,
    i2: V<N>,
    t2: V<N>,
    inverter: V<N>,
    peak: V<N>,
    c_e_grid: V<N>,
    c_copper: V<N>,
    c_friction: V<N>,
    c_brake: V<N>,
    c_i2: V<N>,
    c_t2: V<N>,
    c_inverter: V<N>,
}

/// model §6-7, the per-tick accumulation: mains, copper, friction and brake
/// energy, `Σ(i_d² + i_q²)`, `Σ M_m²`, the inverter energy and the peak
/// torque, in lanes `meas`.
#[inline(always)]
fn accumulate<A: Arith, const N: usize>(
    simd: Simd<N>,
    p: &Params,
    s: &Sums<N>,
    meas: M<N>,
    grid: V<N>,
    br: V<N>,
    e_in: V<N>,
    x: &S<N>,
    tq: V<N>,
) -> Sums<N> {
    // A macro, not a closure: a closure does not inherit the caller's target
    // features, and its intrinsics stayed calls (the kernel ran 3x slower).
    macro_rules! kahan_add_in {
        ($v:expr, $c:expr, $inc:expr, $m:expr) => {{
            let (a, b) = kahan_add($v, $c, $inc);
            (V::select($v, a, $m), V::select($c, b, $m))
        }};
    }
    let (e_grid, c_e_grid) = kahan_add_in!(s.e_grid, s.c_e_grid, grid, meas);
    let (copper, c_copper) = kahan_add_in!(s.copper, s.c_copper, simd.splat(p.k15r) * x[CU], meas);
    let (friction, c_friction) = kahan_add_in!(s.friction, s.c_friction, x[FR], meas);
    let (brake, c_brake) = kahan_add_in!(s.brake, s.c_brake, br, meas);
    let (i2, c_i2) = kahan_add_in!(s.i2, s.c_i2, V::fma::<A>(x[ID], x[ID], x[IQ] * x[IQ]), meas);
    let (t2, c_t2) = kahan_add_in!(s.t2, s.c_t2, tq * tq, meas);
    let (inverter, c_inverter) = kahan_add_in!(s.inverter, s.c_inverter, e_in, meas);
    Sums {
        e_grid,
        copper,
        friction,
        brake,
        i2,
        t2,
        inverter,
        peak: V::select(s.peak, s.peak.max(tq), meas),
        c_e_grid,
        c_copper,
        c_friction,
        c_brake,
        c_i2,
        c_t2,
        c_inverter,
    }
}

/// One machine cycle (warm-up and measured, model §6) for up to `N`
/// candidates `ids` of one machine `bm` (WGSL `cycle`, one invocation per
/// lane): each tick is the steps above, in the order of model §3-7. `Simd`
/// proves that this CPU runs `N` lanes. Lanes whose header keeps a trace
/// write their per-tick inverter energy at `sink.eins[l · stride + k]`.
#[inline(always)]
pub(super) fn cycle<A: Arith, const N: usize>(simd: Simd<N>, bm: &BatchMachine, c: &Candidates, ids: &[usize], sink: &mut Sink) {
    let (mi, stride) = (sink.mi, sink.stride);
    let p = &bm.params;
    let tab = &bm.table[..];
    let live = ids.len();
    // Per-lane candidate data; unused lanes repeat the last candidate.
    let hd: Vec<Header> = (0..N).map(|l| c.headers[ids[l.min(live - 1)]]).collect();
    // Tick counts as lane vectors: the per-tick masks are vector compares.
    let total = simd.uvector(std::array::from_fn(|l| hd[l].n_ticks * (p.warmup + 1)));
    let first_measured = simd.uvector(std::array::from_fn(|l| hd[l].n_ticks * p.warmup));
    let max_total = *total.to_array().iter().max().unwrap();
    let period = simd.vector(std::array::from_fn(|l| hd[l].period));
    let inv_period = simd.vector(std::array::from_fn(|l| hd[l].inv_period));
    let advance = simd.vector(std::array::from_fn(|l| hd[l].advance));
    let tau = simd.vector(std::array::from_fn(|l| hd[l].tau));
    let traced: [bool; N] = std::array::from_fn(|l| l < live && hd[l].trace != NO_TRACE);
    let tracing = traced.iter().any(|t| *t);
    let mut cur = PieceCell::at_start(simd, &hd);

    // model §6: start at rest in static equilibrium at θ*(0).
    let (th0, _, _) = law::<A, N>(simd, c, &hd, period, inv_period, advance, simd.splat(0.0) - tau, &mut cur);
    // model §1a: the law is mechanism-side; the controller works on the motor shaft.
    let ratio = simd.splat(p.ratio);
    let th0 = th0 * ratio;
    let [_, _, dw0] = mech::<A, N, 3>(simd, p, tab, th0, &mut Cell::new(simd));
    let iq0 = dw0 * simd.splat(p.inv_k_lambda);
    let z = simd.splat(0.0);
    let mut x: S<N> = [z; 8];
    x[TH] = th0;
    x[IQ] = iq0;
    let mut i_v = iq0;
    let mut i_d_int = z;
    let mut i_q_int = simd.splat(p.rs) * iq0;
    let mut w_ref = z;
    let mut iq_ref = iq0;
    let mut e_cap = z;
    // The carries of θ's and ω's compensated sums.
    let (mut c_th, mut c_w) = (z, z);
    let mut sums = Sums {
        e_grid: z,
        copper: z,
        friction: z,
        brake: z,
        i2: z,
        t2: z,
        inverter: z,
        peak: z,
        c_e_grid: z,
        c_copper: z,
        c_friction: z,
        c_brake: z,
        c_i2: z,
        c_t2: z,
        c_inverter: z,
    };
    let mut track = z;
    let mut start = Stored { kin: z, pot: z, mag: z };
    let mut start_cap = z;
    let mut status = [STATUS_OK; N];
    // Lanes whose status is still ok.
    let mut alive = simd.mask(|_| true);
    let mut tick_out = [0u32; N];
    let mut cell = Cell::new(simd);
    let clamps = Clamps::new(simd, p);
    let mut ivm = IntervalMaxima::new(simd, mi);

    for k in 0..max_total {
        // Lanes still running: inside their own tick count and not diverged.
        let kk = simd.usplat(k);
        let run = total.gt(kk).and(alive);
        if !run.any() {
            break;
        }
        let meas = run.and(first_measured.gt(kk).not());
        let t = simd.splat(k as f32) * simd.splat(p.t_i);
        let (th_l, om_l, idx) = law::<A, N>(simd, c, &hd, period, inv_period, advance, t - tau, &mut cur);
        ivm.enter(idx);
        let th_ref = th_l * ratio;
        let om_ref = om_l * ratio;
        if first_measured.eq(kk).any() {
            let st = stored::<A, N>(simd, p, tab, &x);
            for l in 0..N {
                if k == first_measured[l] {
                    start.kin[l] = st.kin[l];
                    start.pot[l] = st.pot[l];
                    start.mag[l] = st.mag[l];
                    start_cap[l] = e_cap[l];
                }
            }
        }
        if k % p.pos_every == 0 {
            let (w, ae) = position_loop::<A, N>(simd, p, th_ref, om_ref, x[TH]);
            w_ref = w;
            track = V::select(track, track.max(ae), meas);
            ivm.track(ae, meas);
        }
        if k % p.vel_every == 0 {
            (iq_ref, i_v) = velocity_loop::<A, N>(simd, p, w_ref, x[W], i_v);
        }
        let v = current_loop::<A, N>(simd, p, iq_ref, &x, i_d_int, i_q_int);
        (i_d_int, i_q_int) = (v.i_d_int, v.i_q_int);
        let x_old = x;
        plant_step::<A, N>(simd, p, tab, &mut x, &mut c_th, &mut c_w, v.vd, v.vq, &mut cell, &clamps);
        let e_in = inverter_energy::<A, N>(simd, v.vd, v.vq, &x);
        let (e_cap_n, grid, br) = bus(simd, p, e_cap, e_in);
        let (finite, over) = diverged::<A, N>(simd, p, &x, e_cap_n);
        // The per-lane decisions only when some lane is out.
        if !finite.all() || over.any() {
            for l in 0..N {
                if !run.lane(l) {
                    continue;
                }
                if !finite.lane(l) {
                    status[l] = STATUS_NONFINITE;
                    tick_out[l] = k;
                } else if over.lane(l) {
                    status[l] = STATUS_OVERCURRENT;
                    tick_out[l] = k;
                }
            }
            alive = simd.mask(|l| status[l] == STATUS_OK);
        }
        // A lane that diverged at this tick stops here, before its sums (the
        // WGSL invocation breaks out of its loop at the same point).
        let ok = run.and(alive);
        let meas = meas.and(ok);
        if !run.all() {
            for q in 0..8 {
                x[q] = V::select(x_old[q], x[q], run);
            }
        }
        // (The carries of a lane that stopped run on unseen: its state is
        // restored every tick, so they reach no output.)
        e_cap = V::select(e_cap, e_cap_n, ok);
        if tracing {
            for l in 0..N {
                if traced[l] && ok.lane(l) {
                    sink.eins[l * stride + k as usize] = e_in[l];
                }
            }
        }
        // The warm-up cycle adds nothing (every select keeps the sums).
        if meas.any() {
            let tq = torque::<A, N>(simd, p, &x);
            sums = accumulate::<A, N>(simd, p, &sums, meas, grid, br, e_in, &x, tq);
            ivm.torque(tq, meas);
        }
    }
    let ivl = ivm.finish();
    let st = stored::<A, N>(simd, p, tab, &x);
    for l in 0..live {
        // model §6: RMS phase current, sqrt(mean(i_d² + i_q²)/2)
        let ms = sums.i2[l] * hd[l].inv_2n;
        let rms = if ms > 0.0 { ms * rsqrt::<A, N>(simd, simd.splat(ms))[0] } else { 0.0 };
        // RMS motor torque, sqrt(mean(M_m²)) = sqrt(2 Σ M² · 1/(2N)).
        let mt = (sums.t2[l] + sums.t2[l]) * hd[l].inv_2n;
        let rmst = if mt > 0.0 { mt * rsqrt::<A, N>(simd, simd.splat(mt))[0] } else { 0.0 };
        sink.o[l] = if status[l] != STATUS_OK {
            Out { status: status[l], tick: tick_out[l], ..Out::zeroed() }
        } else {
            #[rustfmt::skip]
            let out = Out {
                status: status[l], tick: tick_out[l], energy: sums.e_grid[l], peak_torque: sums.peak[l],
                max_track: track[l], rms_current: rms, copper: sums.copper[l], friction: sums.friction[l],
                brake: sums.brake[l], kinetic: st.kin[l] - start.kin[l], potential: st.pot[l] - start.pot[l],
                magnetic: st.mag[l] - start.mag[l], capacitor: e_cap[l] - start_cap[l], rms_torque: rmst,
                inverter: sums.inverter[l], pad2: 0.0,
            };
            out
        };
        sink.iv[l * mi..(l + 1) * mi].copy_from_slice(&ivl[l * mi..(l + 1) * mi]);
    }
}

// Its own file: the functions of this one mirror the shader's (tests/batch.rs).
#[cfg(test)]
mod tests;
