//! The f64 scalar reference simulator: `docs/model.md` §1-7 statement by
//! statement (`model §N` tags).

use super::*;
use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::{Bus, Drive, Machine};

/// Plant state (model §4): θ, ω, i_d, i_q on the motor shaft, then the
/// per-tick integrals ∫i_d, ∫i_q, copper and friction energy (restarted every
/// tick). The kernels' `S` has the same fields in the same order.
#[derive(Clone, Copy, Debug, PartialEq)]
struct State {
    th: f64,
    w: f64,
    id: f64,
    iq: f64,
    qd: f64,
    qq: f64,
    cu: f64,
    fr: f64,
}

/// `$f` on every field of the states named, in field order.
macro_rules! each_field {
    (|$($x:ident),+| $e:expr) => {
        State {
            th: { let [$($x),+] = [$($x.th),+]; $e },
            w: { let [$($x),+] = [$($x.w),+]; $e },
            id: { let [$($x),+] = [$($x.id),+]; $e },
            iq: { let [$($x),+] = [$($x.iq),+]; $e },
            qd: { let [$($x),+] = [$($x.qd),+]; $e },
            qq: { let [$($x),+] = [$($x.qq),+]; $e },
            cu: { let [$($x),+] = [$($x.cu),+]; $e },
            fr: { let [$($x),+] = [$($x.fr),+]; $e },
        }
    };
}

impl State {
    /// The named state's fields (model §4), for the divergence message.
    fn fields(&self) -> [(&'static str, f64); 8] {
        [
            ("theta", self.th),
            ("omega", self.w),
            ("i_d", self.id),
            ("i_q", self.iq),
            ("energy integral", self.qd),
            ("energy integral", self.qq),
            ("energy integral", self.cu),
            ("energy integral", self.fr),
        ]
    }
}

/// `x + h k`, field for field (the kernels' `axpy`).
#[inline]
fn axpy(x: &State, k: &State, h: f64) -> State {
    each_field!(|x, k| x + h * k)
}

struct Plant<'a> {
    m: &'a Machine,
    p: f64,
    lambda: f64,
}

impl Plant<'_> {
    /// Right-hand side: model §1 eq. 1 (mechanism with friction), model §2
    /// (d-q currents), and the integrands of model §4 (the kernels' `deriv`).
    #[inline]
    fn deriv(&self, x: &State, vd: f64, vq: f64) -> State {
        let mo = &self.m.motor;
        let State { th, w, id, iq, .. } = *x;
        // model §1a: the mechanism and the gearbox as the motor shaft sees them.
        let mp = self.m.shaft(th);
        let tm = mo.torque(id, iq);
        let mr = self.m.shaft_friction(w);
        let dwdt = (tm - mr - mp.dw) / mp.j - mp.dj * w * w / (2.0 * mp.j);
        let did = (vd - mo.rs * id + self.p * w * mo.lq * iq) / mo.ld;
        let diq = (vq - mo.rs * iq - self.p * w * (mo.ld * id + self.lambda)) / mo.lq;
        State { th: w, w: dwdt, id: did, iq: diq, qd: id, qq: iq, cu: 1.5 * mo.rs * (id * id + iq * iq), fr: mr * w }
    }

    /// model §3 step 4 and §4, the plant step: classical RK4 over one current
    /// period in `n_sub` steps with the voltages held, the tick's integrals
    /// restarted.
    fn plant_step(&self, x: &mut State, vd: f64, vq: f64) {
        (x.qd, x.qq, x.cu, x.fr) = (0.0, 0.0, 0.0, 0.0);
        let n = self.m.drive.n_sub;
        let h = self.m.drive.t_i / n as f64;
        for _ in 0..n {
            let k1 = self.deriv(x, vd, vq);
            let k2 = self.deriv(&axpy(x, &k1, 0.5 * h), vd, vq);
            let k3 = self.deriv(&axpy(x, &k2, 0.5 * h), vd, vq);
            let k4 = self.deriv(&axpy(x, &k3, h), vd, vq);
            // model §4: the RK4 update `x + h/6 (k1 + 2 k2 + 2 k3 + k4)`.
            *x = each_field!(|x, k1, k2, k3, k4| x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4));
        }
    }

    /// Stored energies of a state (model §6; the kernels' `stored`).
    fn stored(&self, x: &State) -> Stored {
        let mp = self.m.shaft(x.th);
        let mo = &self.m.motor;
        Stored { kin: 0.5 * mp.j * x.w * x.w, pot: mp.w, mag: 0.75 * (mo.ld * x.id * x.id + mo.lq * x.iq * x.iq) }
    }
}

/// Stored energies (model §6): kinetic `½Jω²`, potential `W`, magnetic
/// `¾(L_d i_d² + L_q i_q²)` [J].
#[derive(Clone, Copy, Debug, Default)]
struct Stored {
    kin: f64,
    pot: f64,
    mag: f64,
}

/// model §3 step 1, the position loop: `ω_ref` and the tracking error
/// `|θ*_m − θ_m| / i`, reported mechanism-side (model §1a).
#[inline]
fn position_loop(d: &Drive, ratio: f64, th_ref: f64, om_ref_l: f64, th: f64) -> (f64, f64) {
    let err = th_ref - th;
    let w_ref = d.kp_pos * err + d.kff_pos * (ratio * om_ref_l);
    (w_ref, err.abs() / ratio)
}

/// model §3 step 2, the velocity loop with conditional integration: `i_q*`
/// and the integrator `I_v`, held while the reference saturates at `i_max`.
#[inline]
fn velocity_loop(d: &Drive, i_max: f64, t_v: f64, w_ref: f64, w: f64, i_v: f64) -> (f64, f64) {
    let e = w_ref - w;
    let u = d.kp_vel * e + i_v;
    if u.abs() > i_max {
        (i_max.copysign(u), i_v)
    } else {
        (u, i_v + d.ki_vel * e * t_v)
    }
}

/// What the current loops give the plant and keep.
#[derive(Clone, Copy, Debug)]
struct Volts {
    vd: f64,
    vq: f64,
    i_d_int: f64,
    i_q_int: f64,
}

/// model §3 step 3, the current loops with the voltage limit: both voltages
/// scaled onto the circle `v_lim` and neither integrator moving while they are.
#[inline]
fn current_loop(d: &Drive, v_lim: f64, iq_ref: f64, x: &State, i_d_int: f64, i_q_int: f64) -> Volts {
    let (ed, eq) = (0.0 - x.id, iq_ref - x.iq);
    let (vd, vq) = (d.kp_cur * ed + i_d_int, d.kp_cur * eq + i_q_int);
    let vn = (vd * vd + vq * vq).sqrt();
    if vn > v_lim {
        Volts { vd: vd * (v_lim / vn), vq: vq * (v_lim / vn), i_d_int, i_q_int }
    } else {
        Volts { vd, vq, i_d_int: i_d_int + d.ki_cur * ed * d.t_i, i_q_int: i_q_int + d.ki_cur * eq * d.t_i }
    }
}

/// model §4: the energy into the inverter over the tick, `3/2 (v_d ∫i_d + v_q ∫i_q)`.
#[inline]
fn inverter_energy(v: &Volts, x: &State) -> f64 {
    1.5 * (v.vd * x.qd + v.vq * x.qq)
}

/// model §5, the DC bus in energy form: the capacitor energy after the tick,
/// the mains energy it took and the brake energy it burnt (the kernels' `bus`).
#[inline]
fn bus(e_cap: f64, e_in: f64, e_max: f64) -> (f64, f64, f64) {
    let (mut e_cap_n, mut grid) = (e_cap, 0.0);
    if e_in > 0.0 {
        let take = e_cap.min(e_in);
        e_cap_n -= take;
        grid = e_in - take;
    } else {
        e_cap_n -= e_in;
    }
    if e_cap_n > e_max {
        (e_max, grid, e_cap_n - e_max)
    } else {
        (e_cap_n, grid, 0.0)
    }
}

/// The law's sample of one tick, kept for `record` (model §7-8).
#[derive(Clone, Copy, Debug, Default)]
struct LawSample {
    /// θ* in the law's own cycle, mechanism side [rad].
    th_ref_rad: f64,
    /// ω*, mechanism side [rad/s].
    om_ref_rad_s: f64,
    /// The law's interval at this tick.
    interval: usize,
    /// The law's cycles completed.
    cycles: f64,
    /// The voltages the current loops gave [V].
    vd_v: f64,
    vq_v: f64,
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
    r.require_closed_ledger()?;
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
    start: Stored,
    trace: Option<Vec<TraceRow>>,
    /// This tick's law sample, interval and voltages, for `record`.
    at: LawSample,
}

impl<'a> AxisRun<'a> {
    /// At rest in static equilibrium at `θ*(0)` of the law delayed by `tau` (model §6, §8).
    pub(crate) fn new(m: &'a Machine, law: &'a MotionLaw, tau: f64, trace: bool) -> Result<AxisRun<'a>> {
        validate_resolution(m, law)?;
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
            x: State { th: th0, w: 0.0, id: 0.0, iq: iq0, qd: 0.0, qq: 0.0, cu: 0.0, fr: 0.0 },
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
            start: Stored::default(),
            trace: trace.then(|| Vec::with_capacity(n)),
            at: LawSample::default(),
        })
    }

    /// Tick `k`: the loops of model §3 and the plant of §4; returns the energy
    /// into the inverter `E_in`, or the divergence.
    pub(crate) fn tick(&mut self, k: usize) -> Result<f64> {
        let (law, d) = (self.law, &self.m.drive);
        let t = k as f64 * d.t_i;
        // model §7-8: the law at (t − τ) mod T.
        let (cyc, tm) = law.wrap(t - self.tau);
        let kin = law.eval(tm);
        let th_ref_l = kin.pos + cyc * law.advance;
        let th_ref = self.ratio * th_ref_l;
        let measured = k >= self.first;
        if k == self.first {
            self.start = self.plant.stored(&self.x);
        }
        let iv = if measured { law.interval_of(tm) } else { 0 };
        if k.is_multiple_of(d.pos_every as usize) {
            let (w_ref, ae) = position_loop(d, self.ratio, th_ref, kin.vel, self.x.th);
            self.w_ref = w_ref;
            if measured {
                self.track = self.track.max(ae);
                let s = &mut self.imax[iv];
                s.max_tracking_error_rad = s.max_tracking_error_rad.max(ae);
                s.tracking_samples += 1;
            }
        }
        if k.is_multiple_of(d.vel_every as usize) {
            (self.iq_ref, self.i_v) = velocity_loop(d, self.i_max, self.t_v, self.w_ref, self.x.w, self.i_v);
        }
        let v = current_loop(d, self.v_lim, self.iq_ref, &self.x, self.i_d_int, self.i_q_int);
        (self.i_d_int, self.i_q_int) = (v.i_d_int, v.i_q_int);
        self.plant.plant_step(&mut self.x, v.vd, v.vq);
        self.at = LawSample {
            th_ref_rad: th_ref_l - cyc * law.advance,
            om_ref_rad_s: kin.vel,
            interval: iv,
            cycles: cyc,
            vd_v: v.vd,
            vq_v: v.vq,
        };
        let e_in = inverter_energy(&v, &self.x);
        diverged(&self.x, k, t + d.t_i, law, self.i_max)?;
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
        self.led.copper_j += x.cu;
        self.led.friction_j += x.fr;
        self.inverter += e_in;
        let torque = mo.torque(x.id, x.iq);
        self.peak = self.peak.max(torque.abs());
        let at = self.at;
        let s = &mut self.imax[at.interval];
        s.peak_torque_nm = s.peak_torque_nm.max(torque.abs());
        self.i2 += x.id * x.id + x.iq * x.iq;
        self.t2 += torque * torque;
        if let Some(tr) = self.trace.as_mut() {
            let t_i = self.m.drive.t_i;
            // The master's time in its cycle: the same for every axis of a machine.
            let (_, t_master) = self.law.wrap(k as f64 * t_i);
            tr.push(TraceRow {
                t_s: t_master,
                master_deg: self.law.master_deg(t_master),
                theta_ref_rad: at.th_ref_rad,
                omega_ref_rad_s: at.om_ref_rad_s,
                theta_rad: x.th / self.ratio - at.cycles * self.law.advance,
                omega_rad_s: x.w / self.ratio,
                id_a: x.id,
                iq_a: x.iq,
                vd_v: at.vd_v,
                vq_v: at.vq_v,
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
        let end = self.plant.stored(&self.x);
        let mut led = self.led;
        led.kinetic_j = end.kin - self.start.kin;
        led.potential_j = end.pot - self.start.pot;
        led.magnetic_j = end.mag - self.start.mag;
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
        BusRun {
            bus: bus.clone(),
            e_max: bus.e_max(),
            first,
            e_cap: 0.0,
            start_cap: 0.0,
            e_grid: 0.0,
            brake: 0.0,
            peak_grid: 0.0,
            e_range: (f64::INFINITY, f64::NEG_INFINITY),
        }
    }

    /// Tick `k` with `e_in` into the inverters: the mains energy it takes and
    /// the brake energy it burns (model §5).
    pub(crate) fn tick(&mut self, k: usize, e_in: f64) -> (f64, f64) {
        if k == self.first {
            self.start_cap = self.e_cap;
        }
        let (e_cap, grid, brake) = bus(self.e_cap, e_in, self.e_max);
        self.e_cap = e_cap;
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
    pub(crate) fn require_closed_ledger(&self) -> Result<()> {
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

/// The divergence check: stop a run whose state left the physical range (not
/// finite, or `|i|` above `10 i_max`), saying when and what.
fn diverged(x: &State, k: usize, t: f64, law: &MotionLaw, i_max: f64) -> Result<()> {
    let when = || {
        let (c, tm) = law.wrap(t);
        format!("at t = {t:.6} s (tick {k}, cycle {}, master {:.2}°)", c as u64, law.master_deg(tm))
    };
    if let Some((name, v)) = x.fields().into_iter().find(|(_, v)| !v.is_finite()) {
        return Err(Error::Diverged(format!("{}: state {name} = {v} is not finite", when())));
    }
    let i = (x.id * x.id + x.iq * x.iq).sqrt();
    if i > 10.0 * i_max {
        return Err(Error::Diverged(format!("{}: current |i| = {i:.1} A exceeds 10x the limit i_max = {i_max:.2} A", when())));
    }
    Ok(())
}
