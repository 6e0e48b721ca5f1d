//! The f64 scalar reference simulator: `docs/model.md` §1-7 statement by
//! statement (`model §N` tags).

use super::*;
use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::Machine;

/// Plant state: θ, ω, i_d, i_q, then the per-tick integrals ∫i_d, ∫i_q,
/// copper energy and friction energy (reset every tick).
type State = [f64; 8];

struct Plant<'a> {
    m: &'a Machine,
    p: f64,
    lambda: f64,
}

impl Plant<'_> {
    /// Right-hand side: model §1 eq. 1 (mechanism with friction), model §2
    /// (d-q currents), and the integrands of model §4.
    #[inline]
    fn deriv(&self, x: &State, vd: f64, vq: f64) -> State {
        let mo = &self.m.motor;
        let [th, w, id, iq, ..] = *x;
        // model §1a: the mechanism and the gearbox as the motor shaft sees them.
        let mp = self.m.shaft(th);
        let tm = mo.torque(id, iq);
        let mr = self.m.shaft_friction(w);
        let dw = (tm - mr - mp.dw) / mp.j - mp.dj * w * w / (2.0 * mp.j);
        let did = (vd - mo.rs * id + self.p * w * mo.lq * iq) / mo.ld;
        let diq = (vq - mo.rs * iq - self.p * w * (mo.ld * id + self.lambda)) / mo.lq;
        [w, dw, did, diq, id, iq, 1.5 * mo.rs * (id * id + iq * iq), mr * w]
    }

    /// model §4: classical RK4 over one current period in `n_sub` steps, voltages held.
    fn step(&self, x: &mut State, vd: f64, vq: f64) {
        let n = self.m.drive.n_sub;
        let h = self.m.drive.t_i / n as f64;
        for _ in 0..n {
            let k1 = self.deriv(x, vd, vq);
            let k2 = self.deriv(&add(x, &k1, 0.5 * h), vd, vq);
            let k3 = self.deriv(&add(x, &k2, 0.5 * h), vd, vq);
            let k4 = self.deriv(&add(x, &k3, h), vd, vq);
            for i in 0..8 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    }

    /// Stored energies (model §6): kinetic, potential, magnetic.
    fn stored(&self, x: &State) -> (f64, f64, f64) {
        let mp = self.m.shaft(x[0]);
        let mo = &self.m.motor;
        (0.5 * mp.j * x[1] * x[1], mp.w, 0.75 * (mo.ld * x[2] * x[2] + mo.lq * x[3] * x[3]))
    }
}

#[inline]
fn add(x: &State, k: &State, h: f64) -> State {
    let mut y = *x;
    for i in 0..8 {
        y[i] += h * k[i];
    }
    y
}

/// Ticks per cycle, `N = round(T / T_i)` (model §7).
pub fn ticks_per_cycle(m: &Machine, law: &MotionLaw) -> usize {
    (law.period / m.drive.t_i).round().max(1.0) as usize
}

/// Simulate warm-up cycles and one measured cycle of `law` on `m`.
pub fn simulate(m: &Machine, law: &MotionLaw, opt: &SimOptions) -> Result<SimResult> {
    check_resolution(m, law)?;
    let mo = &m.motor;
    let d = &m.drive;
    let plant = Plant { m, p: mo.p(), lambda: mo.lambda() };
    let n = ticks_per_cycle(m, law);
    let total = (m.warmup_cycles as usize + 1) * n;
    let first = total - n;
    let i_max = mo.i_max();
    let v_lim = m.bus.v_lim();
    let e_max = m.bus.e_max();
    let (t_i, t_v) = (d.t_i, d.t_v());

    // model §1a: the law is mechanism-side; the controller works on the motor shaft.
    let ratio = m.ratio();
    // model §6: start at rest in static equilibrium at θ*(0).
    let th0 = ratio * law.eval_periodic(0.0).pos;
    let iq0 = m.shaft(th0).dw / mo.torque_per_iq();
    let mut x: State = [th0, 0.0, 0.0, iq0, 0.0, 0.0, 0.0, 0.0];
    let (mut i_v, mut i_d_int, mut i_q_int) = (iq0, 0.0, mo.rs * iq0);
    let (mut w_ref, mut iq_ref) = (0.0, iq0);
    let mut e_cap = 0.0f64;

    let intervals = law.intervals();
    let mut imax: Vec<IntervalMax> = intervals
        .iter()
        .map(|iv| IntervalMax {
            segment: iv.segment,
            index: iv.index,
            t_start_s: iv.t_start,
            t_end_s: iv.t_end,
            peak_torque_nm: 0.0,
            max_tracking_error_rad: 0.0,
            tracking_samples: 0,
        })
        .collect();
    let mut led = Ledger::default();
    let (mut e_grid, mut peak, mut track, mut i2, mut t2) = (0.0, 0.0f64, 0.0f64, 0.0, 0.0);
    let mut start = (0.0, 0.0, 0.0, 0.0);
    let mut trace = opt.trace.then(|| Vec::with_capacity(n));

    for k in 0..total {
        let t = k as f64 * t_i;
        // model §7: the law at t mod T.
        let (cyc, tm) = law.wrap(t);
        let kin = law.eval(tm);
        let th_ref_l = kin.pos + cyc * law.advance;
        let th_ref = ratio * th_ref_l;
        let measured = k >= first;
        if k == first {
            let (ek, ep, em) = plant.stored(&x);
            start = (ek, ep, em, e_cap);
        }
        let iv = if measured { law.interval_of(tm) } else { 0 };
        // model §3 step 1: position loop
        if k % d.pos_every as usize == 0 {
            let err = th_ref - x[0];
            w_ref = d.kp_pos * err + d.kff_pos * (ratio * kin.vel);
            if measured {
                // model §1a: reported mechanism-side, |θ*_m − θ_m| / i.
                let ae = err.abs() / ratio;
                track = track.max(ae);
                let s = &mut imax[iv];
                s.max_tracking_error_rad = s.max_tracking_error_rad.max(ae);
                s.tracking_samples += 1;
            }
        }
        // model §3 step 2: velocity loop, conditional integration
        if k % d.vel_every as usize == 0 {
            let e = w_ref - x[1];
            let u = d.kp_vel * e + i_v;
            if u.abs() > i_max {
                iq_ref = i_max.copysign(u);
            } else {
                iq_ref = u;
                i_v += d.ki_vel * e * t_v;
            }
        }
        // model §3 step 3: current loops and the voltage circle
        let (ed, eq) = (0.0 - x[2], iq_ref - x[3]);
        let (mut vd, mut vq) = (d.kp_cur * ed + i_d_int, d.kp_cur * eq + i_q_int);
        let vn = (vd * vd + vq * vq).sqrt();
        if vn > v_lim {
            vd *= v_lim / vn;
            vq *= v_lim / vn;
        } else {
            i_d_int += d.ki_cur * ed * t_i;
            i_q_int += d.ki_cur * eq * t_i;
        }
        // model §3 step 4 and §4: the plant over one current period, voltages held
        x[4..8].fill(0.0);
        plant.step(&mut x, vd, vq);
        // model §4: energy into the inverter over the tick
        let e_in = 1.5 * (vd * x[4] + vq * x[5]);
        // model §5: DC bus in energy form
        let mut grid = 0.0;
        if e_in > 0.0 {
            let take = e_cap.min(e_in);
            e_cap -= take;
            grid = e_in - take;
        } else {
            e_cap -= e_in;
        }
        let mut brake = 0.0;
        if e_cap > e_max {
            brake = e_cap - e_max;
            e_cap = e_max;
        }
        check(&x, k, t + t_i, law, i_max)?;
        // model §6-7: sums and maxima over the measured cycle
        if measured {
            e_grid += grid;
            led.copper_j += x[6];
            led.friction_j += x[7];
            led.brake_j += brake;
            let torque = mo.torque(x[2], x[3]);
            peak = peak.max(torque.abs());
            let s = &mut imax[iv];
            s.peak_torque_nm = s.peak_torque_nm.max(torque.abs());
            i2 += x[2] * x[2] + x[3] * x[3];
            t2 += torque * torque;
            if let Some(tr) = trace.as_mut() {
                tr.push(TraceRow {
                    t_s: tm,
                    master_deg: law.master_deg(tm),
                    theta_ref_rad: th_ref_l - cyc * law.advance,
                    omega_ref_rad_s: kin.vel,
                    theta_rad: x[0] / ratio - cyc * law.advance,
                    omega_rad_s: x[1] / ratio,
                    id_a: x[2],
                    iq_a: x[3],
                    vd_v: vd,
                    vq_v: vq,
                    torque_nm: torque,
                    p_inverter_w: e_in / t_i,
                    p_mains_w: grid / t_i,
                    v_bus_v: m.bus.voltage(e_cap),
                });
            }
        }
    }
    let (ek, ep, em) = plant.stored(&x);
    led.kinetic_j = ek - start.0;
    led.potential_j = ep - start.1;
    led.magnetic_j = em - start.2;
    led.capacitor_j = e_cap - start.3;
    // model §6: the ledger must close; a run whose does not is not a result.
    let residual = e_grid - led.total();
    let scale = led.magnitude(e_grid);
    if !(residual.abs() <= LEDGER_REL_TOL * scale + 1e-9) {
        return Err(Error::Diverged(format!(
            "the energy ledger does not close: mains {e_grid:.6e} J − (copper {:.6e} + friction {:.6e} + brake {:.6e} + Δkinetic {:.6e} + Δpotential {:.6e} + Δmagnetic {:.6e} + Δcapacitor {:.6e}) = residual {residual:.3e} J, beyond {LEDGER_REL_TOL:e} of the terms: the integration is not resolving this machine (step too coarse for its dynamics)",
            led.copper_j, led.friction_j, led.brake_j, led.kinetic_j, led.potential_j, led.magnetic_j, led.capacitor_j
        )));
    }
    Ok(SimResult {
        energy_j: e_grid,
        peak_torque_nm: peak,
        max_tracking_error_rad: track,
        rms_current_a: (i2 / n as f64 / 2.0).sqrt(),
        rms_torque_nm: (t2 / n as f64).sqrt(),
        ledger_residual_j: e_grid - led.total(),
        ledger: led,
        ticks_per_cycle: n,
        period_s: law.period,
        intervals: imax,
        trace,
    })
}

/// Stop a run whose state left the physical range, saying when and what.
fn check(x: &State, k: usize, t: f64, law: &MotionLaw, i_max: f64) -> Result<()> {
    const NAMES: [&str; 4] = ["theta", "omega", "i_d", "i_q"];
    let when = || {
        let (c, tm) = law.wrap(t);
        format!("at t = {t:.6} s (tick {k}, cycle {}, master {:.2}°)", c as u64, law.master_deg(tm))
    };
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        let name = NAMES.get(i).copied().unwrap_or("energy integral");
        return Err(Error::Diverged(format!("{}: state {name} = {} is not finite", when(), x[i])));
    }
    let i = (x[2] * x[2] + x[3] * x[3]).sqrt();
    if i > 10.0 * i_max {
        return Err(Error::Diverged(format!("{}: current |i| = {i:.1} A exceeds 10x the limit i_max = {i_max:.2} A", when())));
    }
    Ok(())
}
