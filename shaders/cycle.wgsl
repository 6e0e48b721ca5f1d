// One machine cycle per invocation: the f32 batch kernel of ecocam.
// Mirror of src/sim/batch/kernel.rs, function for function in the same order
// and with the same names (the Rust kernel runs LANES candidates at once; here
// one invocation is one lane). Structs: src/sim/batch/layout.rs. Tags
// (`model §N`) name the section of docs/model.md each step implements; the
// differences from the CPU twin are listed in docs/kernel.md.
//
// Bit-for-bit rules (docs/kernel.md):
// - every multiply that feeds an add is an explicit fma(); the host probes
//   whether this adapter fuses it and runs the CPU kernel in the same mode;
// - no division, sqrt or transcendental: host-side constants, a mechanism
//   table (with 1/J), 1/|v| by Newton steps from an integer seed;
// - reductions in tick order, one invocation per candidate; θ, ω and the
//   cycle's sums by compensated (Kahan) summation, which needs every float
//   operation exact (the host's SPIR-V marks them NoContraction);
// - min/max only on non-NaN values; no float->int conversion (bit tricks).
//
// A dispatch advances every candidate by at most P.slice ticks and keeps the
// whole loop state in `states`: llvmpipe ends any invocation after 65535 loop
// iterations in all (its loop limiter), and long dispatches stall hardware
// GPUs. The host issues dispatches until every candidate is done; saving and
// restoring f32 state changes no bit, so the CPU kernel runs one long loop.

struct Params {
    tab_n: u32, n_sub: u32, pos_every: u32, vel_every: u32,
    tab_scale: f32, fr_b: f32, fr_mc: f32, fr_inv_weps: f32,
    k_lambda: f32, k_rel: f32, inv_k_lambda: f32, inv_ld: f32,
    r_ld: f32, plq_ld: f32, inv_lq: f32, r_lq: f32,
    p_lq: f32, ld: f32, lambda: f32, k15r: f32,
    m_ld: f32, m_lq: f32, rs: f32, i_max: f32,
    i_lim2: f32, kp_pos: f32, kff_pos: f32, kp_vel: f32,
    ki_vel_tv: f32, kp_cur: f32, ki_cur_ti: f32, t_i: f32,
    h: f32, h_half: f32, h_sixth: f32, v_lim: f32,
    v_lim2: f32, e_max: f32, warmup: u32, n_candidates: u32,
    max_intervals: u32, slice: u32, tab_base: u32, ratio: f32,
    inv_ratio: f32, fr_mg: f32, fr_inv_wepsg: f32, pad1: u32,
}

struct Header {
    first_piece: u32, n_pieces: u32, n_ticks: u32, machine: u32,
    period: f32, inv_period: f32, advance: f32, inv_2n: f32,
    tau: f32, trace: u32,
}

struct Piece {
    c: array<f32, 6>,
    t_start: f32,
    inv_h: f32,
}

struct Out {
    status: u32, tick: u32, energy: f32, peak_torque: f32,
    max_track: f32, rms_current: f32, copper: f32, friction: f32,
    brake: f32, kinetic: f32, potential: f32, magnetic: f32,
    capacitor: f32, rms_torque: f32, inverter: f32, pad2: f32,
}

// One Params per machine of the batch; each invocation copies its candidate's
// into the private P (the CPU kernel runs each chunk with one machine).
@group(0) @binding(0) var<storage, read> machines: array<Params>;
var<private> P: Params;
@group(0) @binding(1) var<storage, read> tab: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> headers: array<Header>;
@group(0) @binding(3) var<storage, read> pieces: array<Piece>;
@group(0) @binding(4) var<storage, read_write> outs: array<Out>;
@group(0) @binding(5) var<storage, read_write> ivs: array<vec2<f32>>;
@group(0) @binding(6) var<storage, read_write> states: array<Loop>;
@group(0) @binding(7) var<storage, read_write> eins: array<f32>;

// Everything the tick loop carries from one tick to the next.
struct Loop {
    th: f32, w: f32, id: f32, iq: f32,
    i_v: f32, i_d_int: f32, i_q_int: f32, w_ref: f32,
    iq_ref: f32, e_cap: f32, e_grid: f32, copper: f32,
    friction: f32, brake: f32, peak: f32, track: f32,
    i2: f32, start_kin: f32, start_pot: f32, start_mag: f32,
    start_cap: f32, t2: f32, c_th: f32, c_w: f32,
    c_e_grid: f32, c_copper: f32, c_friction: f32, c_brake: f32,
    c_i2: f32, c_t2: f32,
    k_next: u32, cur: u32, status: u32, tick_out: u32,
    inverter: f32, c_inverter: f32, pad5: u32, pad6: u32,
}

const STATUS_OK: u32 = 0u;
const STATUS_NONFINITE: u32 = 1u;
const STATUS_OVERCURRENT: u32 = 2u;
const NO_TRACE: u32 = 0xFFFFFFFFu;

// model §1 (tabulated): [1/J, J', dW/dθ, J] at th, linearly interpolated
// (three vec4 per node).
fn mech(th: f32) -> vec4<f32> {
    let x = th * P.tab_scale;
    let fl = floor(x);
    let u = x - fl;
    let i = table_index(fl, P.tab_n - 1u);
    let b = 3u * (P.tab_base + i);
    let val = tab[b];
    let del = tab[b + 1u];
    return vec4<f32>(fma(u, del.x, val.x), fma(u, del.y, val.y), fma(u, del.z, val.z), fma(u, del.w, val.w));
}

// model §1: W at th.
fn potential(th: f32) -> f32 {
    let x = th * P.tab_scale;
    let fl = floor(x);
    let u = x - fl;
    let w = tab[3u * (P.tab_base + table_index(fl, P.tab_n - 1u)) + 2u];
    return fma(u, w.y, w.x);
}

// Plant state (model §4): θ, ω, i_d, i_q, ∫i_d, ∫i_q, ∫(i_d² + i_q²), friction energy.
struct S {
    th: f32, w: f32, id: f32, iq: f32, qd: f32, qq: f32, cu: f32, fr: f32,
}

// Right-hand side: model §1 eq. 1 (mechanism with friction), model §2 (d-q
// currents), plus the integrands of model §4.
fn deriv(x: S, vd: f32, vq: f32) -> S {
    let th = x.th;
    let w = x.w;
    let id = x.id;
    let iq = x.iq;
    let m = mech(th);
    let inv_j = m.x;
    let dj = m.y;
    let dw = m.z;
    let tm = fma(P.k_rel, id, P.k_lambda) * iq;
    let wc = min(max(w * P.fr_inv_weps, -1.0), 1.0);
    // model §1a: the gearbox's own Coulomb term. Without one (M_g = 0) it would
    // add a zero of ω's sign to a term of ω's sign: skipped, the same bits.
    var mc = P.fr_mc * wc;
    if (P.fr_mg != 0.0) {
        let wg = min(max(w * P.fr_inv_wepsg, -1.0), 1.0);
        mc = fma(P.fr_mg, wg, mc);
    }
    let mr = fma(P.fr_b, w, mc);
    var f = (tm - mr) - dw;
    f = fma(-0.5 * dj, w * w, f);
    let dwdt = f * inv_j;
    let did = fma(P.plq_ld * w, iq, fma(-P.r_ld, id, vd * P.inv_ld));
    let diq = fma(-P.p_lq * w, fma(P.ld, id, P.lambda), fma(-P.r_lq, iq, vq * P.inv_lq));
    // ∫(i_d² + i_q²): the 3/2 R_s factor is applied per tick, since a factor
    // common to all RK4 stages invites the compiler to factor it out (NIR does).
    let isq = fma(id, id, iq * iq);
    return S(w, dwdt, did, diq, id, iq, isq, mr * w);
}

fn axpy(x: S, k: S, h: f32) -> S {
    return S(fma(k.th, h, x.th), fma(k.w, h, x.w), fma(k.id, h, x.id), fma(k.iq, h, x.iq),
             fma(k.qd, h, x.qd), fma(k.qq, h, x.qq), fma(k.cu, h, x.cu), fma(k.fr, h, x.fr));
}

// model §4: the RK4 update x + h/6 (k1 + 2 k2 + 2 k3 + k4).
fn rk4_combine(x: f32, k1: f32, k2: f32, k3: f32, k4: f32) -> f32 {
    let s = fma(2.0, k2 + k3, k1 + k4);
    return fma(P.h_sixth, s, x);
}

// model §4: the RK4 increment h/6 (k1 + 2 k2 + 2 k3 + k4) alone, for the slow
// states θ and ω, which kahan_add adds to their state.
fn rk4_increment(k1: f32, k2: f32, k3: f32, k4: f32) -> f32 {
    let s = fma(2.0, k2 + k3, k1 + k4);
    return P.h_sixth * s;
}

// Stored energies of a state (model §6): kinetic, potential, magnetic.
struct Stored { kin: f32, pot: f32, mag: f32 }

fn stored(x: S) -> Stored {
    let m = mech(x.th);
    let jm = m.w;
    let wp = potential(x.th);
    let ek = (0.5 * jm) * (x.w * x.w);
    let em = fma(P.m_ld * x.id, x.id, (P.m_lq * x.iq) * x.iq);
    return Stored(ek, wp, em);
}

struct LawOut { th: f32, om: f32, idx: u32, cur: u32 }

// The law at t (model §7: evaluated at t mod T): θ*, ω*, the piece index and
// the moved piece cursor.
fn law(hd: Header, t: f32, cur_in: u32) -> LawOut {
    let cyc = floor(t * hd.inv_period);
    var tm = fma(-cyc, hd.period, t);
    var cy = cyc;
    let neg = tm < 0.0;
    tm = select(tm, tm + hd.period, neg);
    cy = select(cy, cy - 1.0, neg);
    let ge = tm >= hd.period;
    tm = select(tm, tm - hd.period, ge);
    cy = select(cy, cy + 1.0, ge);
    let end = hd.first_piece + hd.n_pieces;
    var k = cur_in;
    if (tm < pieces[k].t_start) {
        k = hd.first_piece;
    }
    while (k + 1u < end && tm >= pieces[k + 1u].t_start) {
        k += 1u;
    }
    let pc = pieces[k];
    let u = (tm - pc.t_start) * pc.inv_h;
    let cf = pc.c;
    let pos = fma(fma(fma(fma(fma(cf[5], u, cf[4]), u, cf[3]), u, cf[2]), u, cf[1]), u, cf[0]);
    let dpos = fma(fma(fma(fma(5.0 * cf[5], u, 4.0 * cf[4]), u, 3.0 * cf[3]), u, 2.0 * cf[2]), u, cf[1]);
    return LawOut(fma(cy, hd.advance, pos), dpos * pc.inv_h, k - hd.first_piece, k);
}

fn is_finite(v: f32) -> bool {
    // exponent bits all ones: inf or NaN
    return (bitcast<u32>(v) & 0x7F800000u) != 0x7F800000u;
}

// model §3 step 1, the position loop: (ω_ref, tracking error |θ*_m − θ_m| / i),
// the error reported mechanism-side (model §1a).
fn position_loop(th_ref: f32, om_ref: f32, th: f32) -> vec2<f32> {
    let err = th_ref - th;
    let w_ref = fma(P.kp_pos, err, P.kff_pos * om_ref);
    return vec2<f32>(w_ref, abs(err) * P.inv_ratio);
}

// model §3 step 2, the velocity loop with conditional integration: (i_q*, I_v),
// the integrator held while the reference saturates at i_max.
fn velocity_loop(w_ref: f32, w: f32, i_v: f32) -> vec2<f32> {
    let e = w_ref - w;
    let u = fma(P.kp_vel, e, i_v);
    let sat = abs(u) > P.i_max;
    let lim = select(-P.i_max, P.i_max, u > 0.0);
    return vec2<f32>(select(u, lim, sat), select(fma(P.ki_vel_tv, e, i_v), i_v, sat));
}

struct Volts { vd: f32, vq: f32, i_d_int: f32, i_q_int: f32 }

// model §3 step 3, the current loops with the voltage limit: both voltages
// scaled onto the circle v_lim (1/|v| by Newton steps) and neither integrator
// moving while they are.
fn current_loop(iq_ref: f32, x: S, i_d_int: f32, i_q_int: f32) -> Volts {
    let ed = -x.id;
    let eq = iq_ref - x.iq;
    let vd = fma(P.kp_cur, ed, i_d_int);
    let vq = fma(P.kp_cur, eq, i_q_int);
    let v2 = fma(vd, vd, vq * vq);
    let over = v2 > P.v_lim2;
    let sc = P.v_lim * rsqrt(select(1.0, v2, over));
    return Volts(select(vd, vd * sc, over), select(vq, vq * sc, over),
                 select(fma(P.ki_cur_ti, ed, i_d_int), i_d_int, over),
                 select(fma(P.ki_cur_ti, eq, i_q_int), i_q_int, over));
}

struct Plant { x: S, c_th: f32, c_w: f32 }

// model §3 step 4 and §4, the plant step: RK4 over one current period in n_sub
// steps with the voltages held, the tick's integrals restarted, θ and ω by
// compensated sums (their carries c_th, c_w).
fn plant_step(x0: S, c_th0: f32, c_w0: f32, vd: f32, vq: f32) -> Plant {
    var x = x0;
    var c_th = c_th0;
    var c_w = c_w0;
    x.qd = 0.0;
    x.qq = 0.0;
    x.cu = 0.0;
    x.fr = 0.0;
    let h = P.h;
    let hh = P.h_half;
    for (var sub = 0u; sub < P.n_sub; sub++) {
        let k1 = deriv(x, vd, vq);
        let k2 = deriv(axpy(x, k1, hh), vd, vq);
        let k3 = deriv(axpy(x, k2, hh), vd, vq);
        let k4 = deriv(axpy(x, k3, h), vd, vq);
        let th_n = kahan_add(x.th, c_th, rk4_increment(k1.th, k2.th, k3.th, k4.th));
        let w_n = kahan_add(x.w, c_w, rk4_increment(k1.w, k2.w, k3.w, k4.w));
        c_th = th_n.y;
        c_w = w_n.y;
        x = S(th_n.x,
              w_n.x,
              rk4_combine(x.id, k1.id, k2.id, k3.id, k4.id),
              rk4_combine(x.iq, k1.iq, k2.iq, k3.iq, k4.iq),
              rk4_combine(x.qd, k1.qd, k2.qd, k3.qd, k4.qd),
              rk4_combine(x.qq, k1.qq, k2.qq, k3.qq, k4.qq),
              rk4_combine(x.cu, k1.cu, k2.cu, k3.cu, k4.cu),
              rk4_combine(x.fr, k1.fr, k2.fr, k3.fr, k4.fr));
    }
    return Plant(x, c_th, c_w);
}

// model §4: the energy into the inverter over the tick, 3/2 (v_d ∫i_d + v_q ∫i_q).
fn inverter_energy(vd: f32, vq: f32, x: S) -> f32 {
    return 1.5 * fma(vd, x.qd, vq * x.qq);
}

// model §5, the DC bus in energy form: (capacitor energy after the tick, mains
// energy taken, brake energy burnt).
fn bus(e_cap: f32, e_in: f32) -> vec3<f32> {
    let pos_in = e_in > 0.0;
    let take = min(e_cap, e_in);
    let grid = select(0.0, e_in - take, pos_in);
    let e_cap_n = select(e_cap - e_in, e_cap - take, pos_in);
    let br_on = e_cap_n > P.e_max;
    let br = select(0.0, e_cap_n - P.e_max, br_on);
    return vec3<f32>(select(e_cap_n, P.e_max, br_on), grid, br);
}

// The divergence check: a non-finite state (or bus), or |i|² beyond (10 i_max)².
fn diverged(x: S, e_cap: f32) -> u32 {
    let finite = is_finite(x.th) && is_finite(x.w) && is_finite(x.id) && is_finite(x.iq) && is_finite(x.qd)
        && is_finite(x.qq) && is_finite(x.cu) && is_finite(x.fr) && is_finite(e_cap);
    if (!finite) {
        return STATUS_NONFINITE;
    }
    if (fma(x.id, x.id, x.iq * x.iq) > P.i_lim2) {
        return STATUS_OVERCURRENT;
    }
    return STATUS_OK;
}

// |M_m| of a state (model §2).
fn torque(x: S) -> f32 {
    return abs(fma(P.k_rel, x.id, P.k_lambda) * x.iq);
}

// The sums and maxima of the measured cycle with the carries of their
// compensated sums.
struct Sums {
    e_grid: f32, copper: f32, friction: f32, brake: f32, i2: f32, t2: f32, inverter: f32, peak: f32,
    c_e_grid: f32, c_copper: f32, c_friction: f32, c_brake: f32, c_i2: f32, c_t2: f32, c_inverter: f32,
}

// model §6-7, the per-tick accumulation: mains, copper, friction and brake
// energy, Σ(i_d² + i_q²), Σ M_m², the inverter energy and the peak torque
// (measured ticks only).
fn accumulate(s: Sums, grid: f32, br: f32, e_in: f32, x: S, tq: f32) -> Sums {
    let eg = kahan_add(s.e_grid, s.c_e_grid, grid);
    let cp = kahan_add(s.copper, s.c_copper, P.k15r * x.cu);
    let fr = kahan_add(s.friction, s.c_friction, x.fr);
    let bk = kahan_add(s.brake, s.c_brake, br);
    let ii = kahan_add(s.i2, s.c_i2, fma(x.id, x.id, x.iq * x.iq));
    let tt = kahan_add(s.t2, s.c_t2, tq * tq);
    let iv = kahan_add(s.inverter, s.c_inverter, e_in);
    return Sums(eg.x, cp.x, fr.x, bk.x, ii.x, tt.x, iv.x, max(s.peak, tq), eg.y, cp.y, fr.y, bk.y, ii.y, tt.y, iv.y);
}

// One machine cycle (warm-up and measured, model §6) of candidate ci, one
// slice of ticks per dispatch: each tick is the steps above, in the order of
// model §3-7.
@compute @workgroup_size(64)
fn cycle(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let ci = gid.x + gid.y * nwg.x * 64u;
    if (ci >= machines[0].n_candidates) {
        return;
    }
    let hd = headers[ci];
    P = machines[hd.machine];
    let mi = P.max_intervals;
    let ivb = ci * mi;
    let total = hd.n_ticks * (P.warmup + 1u);
    let first_measured = hd.n_ticks * P.warmup;
    var L = states[ci];
    if (L.k_next == 0u) {
        // First slice. model §6: start at rest in static equilibrium at θ*(0).
        for (var q = 0u; q < mi; q++) {
            ivs[ivb + q] = vec2<f32>(0.0, 0.0);
        }
        let l0 = law(hd, 0.0 - hd.tau, hd.first_piece);
        // model §1a: the law is mechanism-side; the controller works on the motor shaft.
        let th0 = l0.th * P.ratio;
        let dw0 = mech(th0).z;
        let iq0 = dw0 * P.inv_k_lambda;
        L = Loop(th0, 0.0, 0.0, iq0, iq0, 0.0, P.rs * iq0, 0.0, iq0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                 0u, l0.cur, STATUS_OK, 0u, 0.0, 0.0, 0u, 0u);
    } else if (L.k_next >= total || L.status != STATUS_OK) {
        return;
    }
    var x = S(L.th, L.w, L.id, L.iq, 0.0, 0.0, 0.0, 0.0);
    var i_v = L.i_v;
    var i_d_int = L.i_d_int;
    var i_q_int = L.i_q_int;
    var w_ref = L.w_ref;
    var iq_ref = L.iq_ref;
    var e_cap = L.e_cap;
    // The carries of θ's and ω's compensated sums.
    var c_th = L.c_th;
    var c_w = L.c_w;
    var sums = Sums(L.e_grid, L.copper, L.friction, L.brake, L.i2, L.t2, L.inverter, L.peak,
                    L.c_e_grid, L.c_copper, L.c_friction, L.c_brake, L.c_i2, L.c_t2, L.c_inverter);
    var track = L.track;
    var start = Stored(L.start_kin, L.start_pot, L.start_mag);
    var start_cap = L.start_cap;
    var status = L.status;
    var tick_out = L.tick_out;
    var cur = L.cur;
    let k_end = min(total, L.k_next + P.slice);
    var k = L.k_next;

    for (; k < k_end; k++) {
        let meas = k >= first_measured;
        let t = f32(k) * P.t_i;
        let lw = law(hd, t - hd.tau, cur);
        cur = lw.cur;
        let idx = lw.idx;
        let th_ref = lw.th * P.ratio;
        let om_ref = lw.om * P.ratio;
        if (k == first_measured) {
            start = stored(x);
            start_cap = e_cap;
        }
        if (k % P.pos_every == 0u) {
            let pl = position_loop(th_ref, om_ref, x.th);
            w_ref = pl.x;
            let ae = pl.y;
            track = select(track, max(track, ae), meas);
            if (meas) {
                var s = ivs[ivb + idx];
                s.y = select(s.y, ae, ae > s.y);
                ivs[ivb + idx] = s;
            }
        }
        if (k % P.vel_every == 0u) {
            let vl = velocity_loop(w_ref, x.w, i_v);
            iq_ref = vl.x;
            i_v = vl.y;
        }
        let v = current_loop(iq_ref, x, i_d_int, i_q_int);
        i_d_int = v.i_d_int;
        i_q_int = v.i_q_int;
        let ps = plant_step(x, c_th, c_w, v.vd, v.vq);
        x = ps.x;
        c_th = ps.c_th;
        c_w = ps.c_w;
        let e_in = inverter_energy(v.vd, v.vq, x);
        let b = bus(e_cap, e_in);
        let dv = diverged(x, b.x);
        if (dv != STATUS_OK) {
            status = dv;
            tick_out = k;
            break;
        }
        e_cap = b.x;
        if (hd.trace != NO_TRACE) {
            eins[hd.trace + k] = e_in;
        }
        let tq = torque(x);
        if (meas) {
            sums = accumulate(sums, b.y, b.z, e_in, x, tq);
            var s = ivs[ivb + idx];
            s.x = select(s.x, tq, tq > s.x);
            ivs[ivb + idx] = s;
        }
    }
    if (status == STATUS_OK && k < total) {
        // Slice done, cycle not: keep the state for the next dispatch.
        states[ci] = Loop(x.th, x.w, x.id, x.iq, i_v, i_d_int, i_q_int, w_ref, iq_ref, e_cap, sums.e_grid, sums.copper,
                          sums.friction, sums.brake, sums.peak, track, sums.i2, start.kin, start.pot, start.mag, start_cap,
                          sums.t2, c_th, c_w, sums.c_e_grid, sums.c_copper, sums.c_friction, sums.c_brake, sums.c_i2,
                          sums.c_t2, k, cur, status, tick_out, sums.inverter, sums.c_inverter, 0u, 0u);
        return;
    }
    // Finished (or diverged): mark done for later dispatches, write the result.
    states[ci].k_next = total;
    states[ci].status = status;
    let st = stored(x);
    // model §6: RMS phase current, sqrt(mean(i_d² + i_q²)/2)
    let ms = sums.i2 * hd.inv_2n;
    let rms = select(0.0, ms * rsqrt(select(1.0, ms, ms > 0.0)), ms > 0.0);
    // RMS motor torque, sqrt(mean(M_m²)) = sqrt(2 Σ M² · 1/(2N)).
    let mt = (sums.t2 + sums.t2) * hd.inv_2n;
    let rmst = select(0.0, mt * rsqrt(select(1.0, mt, mt > 0.0)), mt > 0.0);
    if (status != STATUS_OK) {
        outs[ci] = Out(status, tick_out, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        return;
    }
    outs[ci] = Out(status, tick_out, sums.e_grid, sums.peak, track, rms, sums.copper, sums.friction, sums.brake,
                   st.kin - start.kin, st.pot - start.pot, st.mag - start.mag, e_cap - start_cap, rmst, sums.inverter, 0.0);
}
