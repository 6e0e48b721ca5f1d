#!/usr/bin/env python3
"""A JAX/XLA peer of the CPU batch kernel: the spec (virtual-prototype.md) in f32,
vectorised over candidates, on the inputs `examples/peer_export.rs` writes.

It is the yardstick of issue 12 ("3x the JAX peer on the same machine"), not part
of ecocam: the same spec, the same mechanism table and law pieces as the kernel,
written the way XLA runs it fastest of what was tried (arrays over the batch, the
state stacked as one [8, B] array, one `lax.scan` over position periods with the
ticks of a period unrolled so that the loop rates are static, the RK4 sub-steps
as a `lax.fori_loop`, the warm-up cycle and the measured cycle as two scans).
Measured on a 2-core AMD EPYC (Zen 1), jax 0.10.2, batch 1024, one core:
sub-steps unrolled in Python 345/s (XLA's fusion of 4 unrolled sub-steps costs 6x
one), as `fori_loop` 937/s (unroll=2: 793/s); the state as a tuple of 8 arrays
instead of one stacked array 254/s; the table gathered as [B, 8] rows, [8, B] or
[tab_n, 3, 4]: the same; without the gathers (timing only) +16 %. Plain f32 sums
(the kernel compensates its sums, ~5 % of its time): at 500 rpm the peer agrees
with the kernel to a median 1.4e-6 of the energy; 4 of 256 candidates, all
saturating the torque limit, differ by 1e-5 to 2.6e-4 (there the kernel is
within 3e-6 of the f64 reference, the peer 2.3e-4 from it: plain f32 is less
accurate where the drive saturates).

    python3 jax_peer.py DIR [--batch 4096] [--repeat 3] [--check]

--check compares the first N candidates of DIR with the CPU batch's energies
(`out.f32`) and the f64 reference's (`reference.f64`); without it, the script
times `--repeat` runs of `--batch` candidates (the exported laws repeated) and
prints candidates/s. Run one process per core, pinned, single-threaded XLA:

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \
      taskset -c 0 python3 jax_peer.py DIR
"""
import argparse
import json
import os
import time

import numpy as np
import jax
import jax.numpy as jnp
from jax import lax

jax.config.update("jax_enable_x64", False)


def load(d):
    p = json.load(open(os.path.join(d, "params.json")))
    tab = np.fromfile(os.path.join(d, "table.f32"), dtype="<f4").reshape(p["tab_n"], 3, 4)
    pieces = np.fromfile(os.path.join(d, "pieces.f32"), dtype="<f4").reshape(p["n_candidates"], p["n_pieces"], 8)
    out = np.fromfile(os.path.join(d, "out.f32"), dtype="<f4").reshape(p["n_candidates"], 4)
    ref = np.fromfile(os.path.join(d, "reference.f64"), dtype="<f8")
    return p, tab, pieces, out, ref


def make_cycle(p, tab):
    f = lambda k: jnp.float32(p[k])
    tab = jnp.asarray(tab)
    mask = p["tab_n"] - 1
    n_sub, pos_every, vel_every = p["n_sub"], p["pos_every"], p["vel_every"]
    assert pos_every % vel_every == 0
    n_ticks, warmup = p["n_ticks"], p["warmup"]
    assert n_ticks % pos_every == 0
    # Direct drive only: the gearbox terms of spec 1a are not written here.
    assert p["ratio"] == 1.0 and p["fr_mg"] == 0.0, "the peer runs direct-drive machines only"
    h, hh, t_i = f("h"), f("h") * 0.5, f("t_i")
    period, inv_period = f("period"), f("inv_period")

    # Per node [1/J, J', dW/dθ, J] and their differences to the next node, as
    # rows of the batch-last layout: one gather of 8 per stage. (Gathering
    # [B, 8] rows or the [tab_n, 3, 4] table as it is: the same speed, measured.)
    tab8t = tab[:, :2, :].reshape(-1, 8).T

    def mech(th):
        x = th * f("tab_scale")
        fl = jnp.floor(x)
        u = x - fl
        idx = fl.astype(jnp.int32) & mask
        r = tab8t.at[:, idx].get(mode="promise_in_bounds")  # [8, B]
        v = r[:4] + u * r[4:]
        return [v[q] for q in range(4)], idx, u

    def deriv(x, vd, vq):
        th, w, i_d, i_q = x[0], x[1], x[2], x[3]
        (inv_j, dj, dw, _), _, _ = mech(th)
        tm = (f("k_rel") * i_d + f("k_lambda")) * i_q
        wc = jnp.clip(w * f("fr_inv_weps"), -1.0, 1.0)
        mr = f("fr_b") * w + f("fr_mc") * wc
        dwdt = ((tm - mr) - dw - 0.5 * dj * w * w) * inv_j
        did = vd * f("inv_ld") - f("r_ld") * i_d + f("plq_ld") * w * i_q
        diq = vq * f("inv_lq") - f("r_lq") * i_q - f("p_lq") * w * (f("ld") * i_d + f("lambda"))
        return jnp.stack([w, dwdt, did, diq, i_d, i_q, i_d * i_d + i_q * i_q, mr * w])

    def plant(x, vd, vq):
        x = x.at[4:].set(0.0)
        def rk4(_, x):
            k1 = deriv(x, vd, vq)
            k2 = deriv(x + hh * k1, vd, vq)
            k3 = deriv(x + hh * k2, vd, vq)
            k4 = deriv(x + h * k3, vd, vq)
            return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        return lax.fori_loop(0, n_sub, rk4, x)

    def law(pc, t):
        # pc: [B, P, 8]; the piece whose start is the last <= t mod T.
        cyc = jnp.floor(t * inv_period)
        tm = jnp.broadcast_to(t - cyc * period, pc.shape[:1])
        k = jnp.sum(tm[:, None] >= pc[:, 1:, 6], axis=1)
        q = jnp.take_along_axis(pc, k[:, None, None], axis=1)[:, 0, :]
        u = (tm - q[:, 6]) * q[:, 7]
        c = [q[:, j] for j in range(6)]
        pos = ((((c[5] * u + c[4]) * u + c[3]) * u + c[2]) * u + c[1]) * u + c[0]
        dpos = (((5.0 * c[5] * u + 4.0 * c[4]) * u + 3.0 * c[3]) * u + 2.0 * c[2]) * u + c[1]
        return pos, dpos * q[:, 7]

    def tick(s, pc, k, j, measured):
        x, i_v, i_di, i_qi, w_ref, iq_ref, e_cap, acc = s
        t = k.astype(jnp.float32) * t_i
        if j == 0:  # position tick
            th_ref, om_ref = law(pc, t)
            err = th_ref - x[0]
            w_ref = f("kp_pos") * err + f("kff_pos") * om_ref
            if measured:
                acc = acc.at[2].max(jnp.abs(err))
        if j % vel_every == 0:  # velocity tick
            e = w_ref - x[1]
            u = f("kp_vel") * e + i_v
            sat = jnp.abs(u) > f("i_max")
            iq_ref = jnp.where(sat, jnp.sign(u) * f("i_max"), u)
            i_v = jnp.where(sat, i_v, i_v + f("ki_vel_tv") * e)
        ed = -x[2]
        eq = iq_ref - x[3]
        vd = f("kp_cur") * ed + i_di
        vq = f("kp_cur") * eq + i_qi
        vn = jnp.sqrt(vd * vd + vq * vq)
        over = vn > f("v_lim")
        sc = jnp.where(over, f("v_lim") / vn, 1.0)
        vd, vq = vd * sc, vq * sc
        i_di = jnp.where(over, i_di, i_di + f("ki_cur_ti") * ed)
        i_qi = jnp.where(over, i_qi, i_qi + f("ki_cur_ti") * eq)
        x = plant(x, vd, vq)
        e_in = 1.5 * (vd * x[4] + vq * x[5])
        take = jnp.minimum(e_cap, e_in)
        grid = jnp.where(e_in > 0.0, e_in - take, 0.0)
        e_cap = jnp.where(e_in > 0.0, e_cap - take, e_cap - e_in)
        brake = jnp.maximum(e_cap - f("e_max"), 0.0)
        e_cap = jnp.minimum(e_cap, f("e_max"))
        if measured:
            tq = jnp.abs((f("k_rel") * x[2] + f("k_lambda")) * x[3])
            acc = acc.at[0].add(grid).at[1].max(tq).at[3].add(f("k15r") * x[6]).at[4].add(x[7]).at[5].add(brake)
        return (x, i_v, i_di, i_qi, w_ref, iq_ref, e_cap, acc)

    def scan_cycles(s, pc, k0, n, measured):
        def body(s, kb):
            for j in range(pos_every):
                s = tick(s, pc, kb + j, j, measured)
            return s, None
        ks = k0 + pos_every * jnp.arange(n // pos_every, dtype=jnp.int32)
        s, _ = lax.scan(body, s, ks)
        return s

    def stored(x):
        v, idx, u = mech(x[0])
        node = tab[idx]
        wpot = node[:, 2, 0] + u * node[:, 2, 1]
        return 0.5 * v[3] * x[1] * x[1], wpot, f("m_ld") * x[2] * x[2] + f("m_lq") * x[3] * x[3]

    @jax.jit
    def cycle(pc):
        b = pc.shape[0]
        z = jnp.zeros(b, jnp.float32)
        th0, _ = law(pc, z)
        v0, _, _ = mech(th0)
        iq0 = v0[2] * f("inv_k_lambda")
        x = jnp.stack([th0, z, z, iq0, z, z, z, z])
        acc = jnp.zeros((6, b), jnp.float32)
        s = (x, iq0, z, f("rs") * iq0, z, iq0, z, acc)
        s = scan_cycles(s, pc, 0, warmup * n_ticks, False)
        st0 = stored(s[0])
        cap0 = s[6]
        s = scan_cycles(s, pc, warmup * n_ticks, n_ticks, True)
        st1 = stored(s[0])
        acc = s[7]
        ledger = acc[3] + acc[4] + acc[5] + (st1[0] - st0[0]) + (st1[1] - st0[1]) + (st1[2] - st0[2]) + (s[6] - cap0)
        return acc[0], acc[1], acc[2], acc[3], acc[0] - ledger

    return cycle


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args()
    p, tab, pieces, out, ref = load(a.dir)
    cycle = make_cycle(p, tab)
    if a.check:
        e, pk, tr, cu, res = (np.asarray(v) for v in cycle(jnp.asarray(pieces)))
        d = (e - out[:, 0]) / out[:, 0]
        print(f"{len(e)} candidates: energy vs CPU batch rel. max {np.abs(d).max():.2e}, median {np.median(np.abs(d)):.2e}")
        print(f"peak torque vs CPU batch rel. max {np.abs(pk / out[:, 1] - 1).max():.2e}; tracking {np.abs(tr / out[:, 2] - 1).max():.2e}; copper {np.abs(cu / out[:, 3] - 1).max():.2e}")
        r = np.abs(e[: len(ref)] / ref - 1)
        print(f"energy vs f64 reference (first {len(ref)}): rel. max {r.max():.2e}; candidate 0: {e[0]:.6f} J (f64 {ref[0]:.6f} J)")
        print(f"ledger residual / energy: max {np.abs(res / e).max():.2e}")
        return
    reps = -(-a.batch // len(pieces))
    pc = jnp.asarray(np.concatenate([pieces] * reps)[: a.batch])
    t0 = time.perf_counter()
    jax.block_until_ready(cycle(pc))
    comp = time.perf_counter() - t0
    times = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(cycle(pc))
        times.append(time.perf_counter() - t0)
    best = min(times)
    print(json.dumps({"batch": a.batch, "first_call_s": round(comp, 3), "times_s": [round(t, 3) for t in times],
                      "candidates_per_s": round(a.batch / best, 1), "jax": jax.__version__, "pid": os.getpid()}))


if __name__ == "__main__":
    main()
