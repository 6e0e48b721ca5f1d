"""A JAX/XLA port of the virtual prototype, written from docs/model.md alone
(no ecocam code): the reference case (the values of
sweeps/identify/nominal.toml), f32, a batch of candidates of the 3-4-5 law.
It prints the first candidate's energies (the spec's 46.46 J) and the batch's
rate; docs/benchmarks.md ("Against JAX") runs it one pinned process per core:

    python port.py [batch=4096] [repetitions=2]
"""
import sys, time, math
import numpy as np
import jax, jax.numpy as jnp
from jax import lax

# --- machine (reference case) ---
r, l, e = 0.100, 0.300, 0.0
ms, mb, a, Jb, Jc, g = 2.0, 1.4, 0.5, 0.010, 0.0265, 9.81
b_f, Mc, weps = 0.02, 0.3, 0.05
p, Rs, Ld, Lq, Kt, Mmax = 5, 0.68, 10.35e-3, 10.35e-3, 3.23, 118.8
kp_pos, kff, kp_vel, ki_vel, kp_cur, ki_cur = 45.0, 1.20, 25.0, 1900.0, 50.0, 26000.0
Tp, Tv, Ti, n_sub = 250e-6, 125e-6, 62.5e-6, 4
C, vdc, vbr = 470e-6, 565.0, 820.0
lam = math.sqrt(2) * Kt / (3 * p)
kT = 1.5 * p * lam
i_max = Mmax / kT
v_lim = vdc / math.sqrt(3)
e_max = 0.5 * C * (vbr**2 - vdc**2)
h = Ti / n_sub

# --- mechanism table, f64 closed-form kinematics, numeric derivatives ---
NT = 4096
def kin(th):
    s = r * np.sin(th) - e
    xs = r * np.cos(th) + np.sqrt(l * l - s * s)
    pin = np.stack([r * np.sin(th), r * np.cos(th)])
    sl = np.stack([np.full_like(th, e), xs])
    G = pin + a * (sl - pin)
    phi = -np.arcsin(s / l)
    return xs, G, phi
def mech(th, d=1e-6):
    xs1, G1, p1 = kin(th - d); xs2, G2, p2 = kin(th + d)
    dxs = (xs2 - xs1) / (2 * d); dG = (G2 - G1) / (2 * d); dphi = (p2 - p1) / (2 * d)
    J = Jc + ms * dxs**2 + mb * (dG**2).sum(0) + Jb * dphi**2
    xs, G, _ = kin(th)
    W = g * (ms * xs + mb * G[1])
    return J, W
th_n = np.arange(NT + 1) * 2 * np.pi / NT
J = mech(th_n)[0]
d = 1e-5
dJ = (mech(th_n + d)[0] - mech(th_n - d)[0]) / (2 * d)
dW = (mech(th_n + d)[1] - mech(th_n - d)[1]) / (2 * d)
inv_j = 1.0 / J
f32 = np.float32
# Rows of 1/J, J', dW/dθ at the nodes, then their increments to the next node:
# one gathered row per lookup (six gathers per lookup ran at half the rate).
TAB = jnp.asarray(np.stack([c[:-1] for c in (inv_j, dJ, dW)] + [c[1:] - c[:-1] for c in (inv_j, dJ, dW)], 1), f32)
scale = f32(NT / (2 * np.pi))

# --- law: rise 0->100 deg in 0.12 s, dwell 0.01 s, return in 0.12 s ---
T = 0.25; Tr = 0.12; Td = 0.01; H = math.radians(100.0)
def law(t):
    tm = t - jnp.floor(t / T) * T
    def p345(u):
        return u**3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2
    u1 = jnp.clip(tm / Tr, 0, 1); u2 = jnp.clip((tm - Tr - Td) / Tr, 0, 1)
    s1, v1 = p345(u1); s2, v2 = p345(u2)
    rise = tm < Tr; ret = tm >= Tr + Td
    th = jnp.where(rise, H * s1, jnp.where(ret, H * (1 - s2), H))
    om = jnp.where(rise, H * v1 / Tr, jnp.where(ret, -H * v2 / Tr, 0.0))
    return th.astype(f32), om.astype(f32)

def look(th):
    x = th * scale; fl = jnp.floor(x); u = x - fl
    i = jnp.bitwise_and(fl.astype(jnp.int32), NT - 1)
    row = TAB.at[i].get(mode='promise_in_bounds')  # i is masked into range
    return [row[q] + u * row[3 + q] for q in range(3)]

def deriv(th, w, i_d, i_q, vd, vq):
    ij, dj, dw = look(th)
    tm = (1.5 * p * (Ld - Lq) * i_d + kT) * i_q
    mr = b_f * w + Mc * jnp.clip(w / weps, -1.0, 1.0)
    dwdt = (tm - mr - dw - 0.5 * dj * w * w) * ij
    did = (vd - Rs * i_d + p * w * Lq * i_q) / Ld
    diq = (vq - Rs * i_q - p * w * (Ld * i_d + lam)) / Lq
    return w, dwdt, did, diq, i_d, i_q, i_d * i_d + i_q * i_q, mr * w

def plant(x, vd, vq):
    x = x[:4] + tuple(jnp.zeros_like(x[0]) for _ in range(4))
    def sub(_, x):
        k1 = deriv(*x[:4], vd, vq)
        k2 = deriv(*[xi + 0.5 * h * ki for xi, ki in zip(x[:4], k1[:4])], vd, vq)
        k3 = deriv(*[xi + 0.5 * h * ki for xi, ki in zip(x[:4], k2[:4])], vd, vq)
        k4 = deriv(*[xi + h * ki for xi, ki in zip(x[:4], k3[:4])], vd, vq)
        return tuple(xi + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4) for xi, a1, a2, a3, a4 in zip(x, k1, k2, k3, k4))
    return lax.fori_loop(0, n_sub, sub, x)

n_cyc = int(round(T / Ti))
def cycle(tau):
    th0, _ = law(-tau)
    _, _, dw0 = look(th0)
    iq0 = dw0 / kT
    z = jnp.zeros_like(th0)
    st = dict(x=(th0, z, z, iq0, z, z, z, z), iv=iq0, idi=z, iqi=Rs * iq0, wref=z, iqref=iq0, ecap=z, eg=z, cu=z, fr=z, br=z)
    def tick(k, s):
        t = k.astype(f32) * f32(Ti) - tau
        thr, omr = law(t)
        x = s['x']
        wref = jnp.where(k % 4 == 0, kp_pos * (thr - x[0]) + kff * omr, s['wref'])
        ev = wref - x[1]; u = kp_vel * ev + s['iv']
        sat = jnp.abs(u) > i_max
        velt = k % 2 == 0
        iqref = jnp.where(velt, jnp.where(sat, jnp.sign(u) * i_max, u), s['iqref'])
        iv = jnp.where(velt & ~sat, s['iv'] + ki_vel * Tv * ev, s['iv'])
        ed = -x[2]; eq = iqref - x[3]
        vd = kp_cur * ed + s['idi']; vq = kp_cur * eq + s['iqi']
        v2 = vd * vd + vq * vq; over = v2 > v_lim**2
        sc = v_lim / jnp.sqrt(jnp.where(over, v2, 1.0))
        idi = jnp.where(over, s['idi'], s['idi'] + ki_cur * Ti * ed)
        iqi = jnp.where(over, s['iqi'], s['iqi'] + ki_cur * Ti * eq)
        vd = jnp.where(over, vd * sc, vd); vq = jnp.where(over, vq * sc, vq)
        x = plant(x, vd, vq)
        ein = 1.5 * (vd * x[4] + vq * x[5])
        pos = ein > 0; take = jnp.minimum(s['ecap'], ein)
        grid = jnp.where(pos, ein - take, 0.0)
        ecap = jnp.where(pos, s['ecap'] - take, s['ecap'] - ein)
        br = jnp.maximum(ecap - e_max, 0.0); ecap = jnp.minimum(ecap, e_max)
        meas = k >= n_cyc
        return dict(x=x, iv=iv, idi=idi, iqi=iqi, wref=wref, iqref=iqref, ecap=ecap,
                    eg=s['eg'] + jnp.where(meas, grid, 0.0), cu=s['cu'] + jnp.where(meas, 1.5 * Rs * x[6], 0.0),
                    fr=s['fr'] + jnp.where(meas, x[7], 0.0), br=s['br'] + jnp.where(meas, br, 0.0))
    s = lax.fori_loop(0, 2 * n_cyc, tick, st)
    return s['eg'], s['cu'], s['fr'], s['br']

run = jax.jit(jax.vmap(cycle))
if __name__ == '__main__':
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 4096
    reps = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    tau = jnp.zeros((n,), f32)
    out = run(tau); jax.block_until_ready(out)
    print('energy %.4f J, copper %.4f, friction %.4f, brake %.4f' % tuple(float(o[0]) for o in out), flush=True)
    best = 1e9
    for _ in range(reps):
        t0 = time.perf_counter(); jax.block_until_ready(run(tau)); best = min(best, time.perf_counter() - t0)
    print('batch %d: %.3f s, %.1f candidates/s (one process)' % (n, best, n / best), flush=True)
