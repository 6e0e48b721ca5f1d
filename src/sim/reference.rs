//! The f64 scalar reference simulator: `docs/model.md` §1-7 statement by
//! statement (`model §N` tags).

use super::*;
use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::{Bus, Machine};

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
    simulate_phased(m, law, 0.0, opt)
}

/// The same with the law running `tau` seconds late (model §8: `θ*(t) =
/// L(t − τ)`); `tau = 0` is `simulate`, to the bit.
pub fn simulate_phased(m: &Machine, law: &MotionLaw, tau: f64, opt: &SimOptions) -> Result<SimResult> {
    let mut axis = AxisRun::new(m, law, tau, opt.trace)?;
    let mut bus = BusRun::new(&m.bus, axis.first, m.drive.t_i);
    for k in 0..axis.total {
        let e_in = axis.tick(k)?;
        let (grid, _) = bus.tick(k, e_in);
        axis.record(k, e_in, grid, &bus);
    }
    let r = axis.finish(&bus);
    r.check_ledger()?;
    Ok(r)
}

/// One axis run alone, tick by tick (model §1-4, §6-7): its controller and
/// plant, its measured sums; the bus is the caller's (`BusRun`), so one axis
/// on its own bus (`simulate`) and several on one (`sim::multi`) run the same
/// arithmetic.
pub(crate) struct AxisRun<'a> {
    m: &'a Machine,
    law: &'a MotionLaw,
    plant: Plant<'a>,
    tau: f64,
    /// Ticks per cycle.
    pub(crate) n: usize,
    /// Ticks in all, warm-up included.
    pub(crate) total: usize,
    /// The first measured tick.
    pub(crate) first: usize,
    i_max: f64,
    v_lim: f64,
    t_v: f64,
    ratio: f64,
    x: State,
    i_v: f64,
    i_d_int: f64,
    i_q_int: f64,
    w_ref: f64,
    iq_ref: f64,
    imax: Vec<IntervalMax>,
    led: Ledger,
    peak: f64,
    track: f64,
    i2: f64,
    t2: f64,
    inverter: f64,
    start: (f64, f64, f64),
    trace: Option<Vec<TraceRow>>,
    /// This tick's law sample and interval, for `record`.
    at: (f64, f64, f64, usize, f64, f64, f64),
}

impl<'a> AxisRun<'a> {
    /// At rest in static equilibrium at `θ*(0)` of the law delayed by `tau` (model §6, §8).
    pub(crate) fn new(m: &'a Machine, law: &'a MotionLaw, tau: f64, trace: bool) -> Result<AxisRun<'a>> {
        check_resolution(m, law)?;
        let mo = &m.motor;
        let plant = Plant { m, p: mo.p(), lambda: mo.lambda() };
        let n = ticks_per_cycle(m, law);
        let total = (m.warmup_cycles as usize + 1) * n;
        // model §1a: the law is mechanism-side; the controller works on the motor shaft.
        let ratio = m.ratio();
        let th0 = ratio * law.eval_periodic(0.0 - tau).pos;
        let iq0 = m.shaft(th0).dw / mo.torque_per_iq();
        let imax = law
            .intervals()
            .iter()
            .map(|iv| IntervalMax { segment: iv.segment, index: iv.index, t_start_s: iv.t_start, t_end_s: iv.t_end, peak_torque_nm: 0.0, max_tracking_error_rad: 0.0, tracking_samples: 0 })
            .collect();
        Ok(AxisRun {
            m,
            law,
            plant,
            tau,
            n,
            total,
            first: total - n,
            i_max: mo.i_max(),
            v_lim: m.bus.v_lim(),
            t_v: m.drive.t_v(),
            ratio,
            x: [th0, 0.0, 0.0, iq0, 0.0, 0.0, 0.0, 0.0],
            i_v: iq0,
            i_d_int: 0.0,
            i_q_int: mo.rs * iq0,
            w_ref: 0.0,
            iq_ref: iq0,
            imax,
            led: Ledger::default(),
            peak: 0.0,
            track: 0.0,
            i2: 0.0,
            t2: 0.0,
            inverter: 0.0,
            start: (0.0, 0.0, 0.0),
            trace: trace.then(|| Vec::with_capacity(n)),
            at: (0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0),
        })
    }

    /// Tick `k`: the loops of model §3 and the plant of §4; returns the energy
    /// into the inverter `E_in`, or the divergence.
    pub(crate) fn tick(&mut self, k: usize) -> Result<f64> {
        let (law, d) = (self.law, &self.m.drive);
        let t_i = d.t_i;
        let t = k as f64 * t_i;
        // model §7-8: the law at (t − τ) mod T.
        let (cyc, tm) = law.wrap(t - self.tau);
        let kin = law.eval(tm);
        let th_ref_l = kin.pos + cyc * law.advance;
        let th_ref = self.ratio * th_ref_l;
        let measured = k >= self.first;
        let x = &mut self.x;
        if k == self.first {
            self.start = self.plant.stored(x);
        }
        let iv = if measured { law.interval_of(tm) } else { 0 };
        // model §3 step 1: position loop
        if k % d.pos_every as usize == 0 {
            let err = th_ref - x[0];
            self.w_ref = d.kp_pos * err + d.kff_pos * (self.ratio * kin.vel);
            if measured {
                // model §1a: reported mechanism-side, |θ*_m − θ_m| / i.
                let ae = err.abs() / self.ratio;
                self.track = self.track.max(ae);
                let s = &mut self.imax[iv];
                s.max_tracking_error_rad = s.max_tracking_error_rad.max(ae);
                s.tracking_samples += 1;
            }
        }
        // model §3 step 2: velocity loop, conditional integration
        if k % d.vel_every as usize == 0 {
            let e = self.w_ref - x[1];
            let u = d.kp_vel * e + self.i_v;
            if u.abs() > self.i_max {
                self.iq_ref = self.i_max.copysign(u);
            } else {
                self.iq_ref = u;
                self.i_v += d.ki_vel * e * self.t_v;
            }
        }
        // model §3 step 3: current loops and the voltage circle
        let (ed, eq) = (0.0 - x[2], self.iq_ref - x[3]);
        let (mut vd, mut vq) = (d.kp_cur * ed + self.i_d_int, d.kp_cur * eq + self.i_q_int);
        let vn = (vd * vd + vq * vq).sqrt();
        if vn > self.v_lim {
            vd *= self.v_lim / vn;
            vq *= self.v_lim / vn;
        } else {
            self.i_d_int += d.ki_cur * ed * t_i;
            self.i_q_int += d.ki_cur * eq * t_i;
        }
        // model §3 step 4 and §4: the plant over one current period, voltages held
        x[4..8].fill(0.0);
        self.plant.step(x, vd, vq);
        self.at = (tm, th_ref_l - cyc * law.advance, kin.vel, iv, vd, vq, cyc);
        // model §4: energy into the inverter over the tick
        let e_in = 1.5 * (vd * x[4] + vq * x[5]);
        check(x, k, t + t_i, law, self.i_max)?;
        Ok(e_in)
    }

    /// The measured sums of tick `k` (model §6-7), after its bus step:
    /// `e_in` the tick's inverter energy, `grid` the mains energy the bus took.
    pub(crate) fn record(&mut self, k: usize, e_in: f64, grid: f64, bus: &BusRun) {
        if k < self.first {
            return;
        }
        let x = &self.x;
        let mo = &self.m.motor;
        self.led.copper_j += x[6];
        self.led.friction_j += x[7];
        self.inverter += e_in;
        let torque = mo.torque(x[2], x[3]);
        self.peak = self.peak.max(torque.abs());
        let (_, th_ref, w_ref, iv, vd, vq, cyc) = self.at;
        let s = &mut self.imax[iv];
        s.peak_torque_nm = s.peak_torque_nm.max(torque.abs());
        self.i2 += x[2] * x[2] + x[3] * x[3];
        self.t2 += torque * torque;
        if let Some(tr) = self.trace.as_mut() {
            let t_i = self.m.drive.t_i;
            // The master's time in its cycle: the same for every axis of a machine.
            let (_, t_master) = self.law.wrap(k as f64 * t_i);
            tr.push(TraceRow {
                t_s: t_master,
                master_deg: self.law.master_deg(t_master),
                theta_ref_rad: th_ref,
                omega_ref_rad_s: w_ref,
                theta_rad: x[0] / self.ratio - cyc * self.law.advance,
                omega_rad_s: x[1] / self.ratio,
                id_a: x[2],
                iq_a: x[3],
                vd_v: vd,
                vq_v: vq,
                torque_nm: torque,
                p_inverter_w: e_in / t_i,
                p_mains_w: grid / t_i,
                v_bus_v: bus.voltage(),
            });
        }
    }

    /// The measured cycle's result; the capacitor and brake entries from the
    /// bus this axis ran on (the caller's, for an axis on a shared bus: its
    /// own are 0 there).
    pub(crate) fn finish(self, bus: &BusRun) -> SimResult {
        let (ek, ep, em) = self.plant.stored(&self.x);
        let mut led = self.led;
        led.kinetic_j = ek - self.start.0;
        led.potential_j = ep - self.start.1;
        led.magnetic_j = em - self.start.2;
        led.brake_j = bus.brake;
        led.capacitor_j = bus.e_cap - bus.start_cap;
        let n = self.n;
        SimResult {
            energy_j: bus.e_grid,
            peak_torque_nm: self.peak,
            max_tracking_error_rad: self.track,
            rms_current_a: (self.i2 / n as f64 / 2.0).sqrt(),
            rms_torque_nm: (self.t2 / n as f64).sqrt(),
            ledger_residual_j: bus.e_grid - led.total(),
            inverter_energy_j: self.inverter,
            ledger: led,
            ticks_per_cycle: n,
            period_s: self.law.period,
            intervals: self.imax,
            trace: self.trace,
        }
    }
}

/// The DC bus of model §5, tick by tick, with its sums over the measured
/// cycle: mains and brake energy, the capacitor at the cycle's start, the
/// peak mains energy of a tick and the capacitor's range.
#[derive(Clone, Debug)]
pub(crate) struct BusRun {
    bus: Bus,
    e_max: f64,
    first: usize,
    /// Capacitor energy above the rectifier level `e` [J].
    pub(crate) e_cap: f64,
    /// `e` at the start of the measured cycle.
    pub(crate) start_cap: f64,
    /// Mains energy of the measured cycle.
    pub(crate) e_grid: f64,
    /// Brake energy of the measured cycle.
    pub(crate) brake: f64,
    /// Most mains energy one measured tick took.
    pub(crate) peak_grid: f64,
    /// Least and most `e` over the measured cycle (after each tick).
    pub(crate) e_range: (f64, f64),
}

impl BusRun {
    /// An empty capacitor (`e = 0`), measuring from tick `first`.
    pub(crate) fn new(bus: &Bus, first: usize, _t_i: f64) -> BusRun {
        BusRun { bus: bus.clone(), e_max: bus.e_max(), first, e_cap: 0.0, start_cap: 0.0, e_grid: 0.0, brake: 0.0, peak_grid: 0.0, e_range: (f64::INFINITY, f64::NEG_INFINITY) }
    }

    /// Tick `k` with `e_in` into the inverters: the mains energy it takes and
    /// the brake energy it burns (model §5).
    pub(crate) fn tick(&mut self, k: usize, e_in: f64) -> (f64, f64) {
        if k == self.first {
            self.start_cap = self.e_cap;
        }
        let mut grid = 0.0;
        if e_in > 0.0 {
            let take = self.e_cap.min(e_in);
            self.e_cap -= take;
            grid = e_in - take;
        } else {
            self.e_cap -= e_in;
        }
        let mut brake = 0.0;
        if self.e_cap > self.e_max {
            brake = self.e_cap - self.e_max;
            self.e_cap = self.e_max;
        }
        if k >= self.first {
            self.e_grid += grid;
            self.brake += brake;
            self.peak_grid = self.peak_grid.max(grid);
            self.e_range = (self.e_range.0.min(self.e_cap), self.e_range.1.max(self.e_cap));
        }
        (grid, brake)
    }

    /// The bus voltage now [V].
    pub(crate) fn voltage(&self) -> f64 {
        self.bus.voltage(self.e_cap)
    }

}

impl SimResult {
    /// model §6: the ledger must close; a run whose does not is not a result.
    pub(crate) fn check_ledger(&self) -> Result<()> {
        let (led, e_grid, residual) = (&self.ledger, self.energy_j, self.ledger_residual_j);
        let scale = led.magnitude(e_grid);
        if !(residual.abs() <= LEDGER_REL_TOL * scale + 1e-9) {
            return Err(Error::Diverged(format!(
                "the energy ledger does not close: mains {e_grid:.6e} J − (copper {:.6e} + friction {:.6e} + brake {:.6e} + Δkinetic {:.6e} + Δpotential {:.6e} + Δmagnetic {:.6e} + Δcapacitor {:.6e}) = residual {residual:.3e} J, beyond {LEDGER_REL_TOL:e} of the terms: the integration is not resolving this machine (step too coarse for its dynamics)",
                led.copper_j, led.friction_j, led.brake_j, led.kinetic_j, led.potential_j, led.magnetic_j, led.capacitor_j
            )));
        }
        Ok(())
    }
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
