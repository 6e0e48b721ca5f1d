//! Host preparation for the batch kernels: the machine as `Params` and a
//! mechanism table (`BatchMachine`), the laws as headers and polynomial pieces
//! (`Candidates`). All f64 on the host, rounded to f32 once.

use super::layout::{BusHeader, Header, Params, Piece};
use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::{Machine, MechTable};

/// Nodes of the mechanism table over one turn: doubling it changes the
/// reference-case energy by ~1e-7 relative (tested), well inside the 1e-5 of `docs/model.md` §1.
pub const TABLE_NODES: usize = 4096;

/// The machine prepared for the kernels: constants and the mechanism table
/// (per node: `[J, J', dW/dθ, W]` and the differences to the next node).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchMachine {
    /// The kernel constants.
    pub params: Params,
    /// The mechanism table, three entries per node.
    pub table: Vec<[f32; 4]>,
    /// Current period `T_i` [s], for tick counts.
    pub t_i: f64,
}

impl BatchMachine {
    /// The machine with `TABLE_NODES` table nodes.
    pub fn new(m: &Machine) -> BatchMachine {
        Self::with_table(m, TABLE_NODES)
    }

    /// `nodes` is rounded up to a power of two.
    pub fn with_table(m: &Machine, nodes: usize) -> BatchMachine {
        let nodes = nodes.next_power_of_two();
        // One mechanism turn (model §1a), in motor-shaft units: J_rotor + J_g +
        // J_L/i², J_L'/i³, W_L'/i; exactly the mechanism's for direct drive.
        let mech: MechTable = m.mechanism.tabulate(nodes);
        let i = m.ratio();
        let j0 = m.motor.rotor_inertia + m.gear.inertia;
        let tab = MechTable::new(
            mech.j.iter().map(|j| j0 + j / (i * i)).collect(),
            mech.dj.iter().map(|d| d / (i * i * i)).collect(),
            mech.dw.iter().map(|d| d / i).collect(),
        );
        let wv: Vec<f64> = (0..nodes).map(|i| m.mechanism.eval(i as f64 * std::f64::consts::TAU / nodes as f64).w).collect();
        // Per node: [1/J, J', dW/dθ, J], the differences to the next node, and
        // [W, ΔW, 0, 0]. 1/J is tabulated rather than computed (its linear
        // interpolation differs from 1/J_interp by O(h²) ≈ 1e-7 relative).
        let mut table = Vec::with_capacity(3 * nodes);
        for i in 0..nodes {
            let k = (i + 1) % nodes;
            table.push([(1.0 / tab.j[i]) as f32, tab.dj[i] as f32, tab.dw[i] as f32, tab.j[i] as f32]);
            table.push([
                (1.0 / tab.j[k] - 1.0 / tab.j[i]) as f32,
                (tab.dj[k] - tab.dj[i]) as f32,
                (tab.dw[k] - tab.dw[i]) as f32,
                (tab.j[k] - tab.j[i]) as f32,
            ]);
            table.push([wv[i] as f32, (wv[k] - wv[i]) as f32, 0.0, 0.0]);
        }
        let mo = &m.motor;
        let d = &m.drive;
        let p = mo.p();
        let lam = mo.lambda();
        let kl = mo.torque_per_iq();
        let h = d.t_i / d.n_sub as f64;
        let fr = m.friction.behind(i);
        let params = Params {
            tab_n: nodes as u32,
            n_sub: d.n_sub,
            pos_every: d.pos_every,
            vel_every: d.vel_every,
            tab_scale: (nodes as f64 / (std::f64::consts::TAU * i)) as f32,
            fr_b: (fr.b + m.gear.friction.b) as f32,
            fr_mc: fr.mc as f32,
            fr_inv_weps: (1.0 / fr.w_eps) as f32,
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
            tab_base: 0,
            ratio: i as f32,
            inv_ratio: (1.0 / i) as f32,
            fr_mg: m.gear.friction.mc as f32,
            fr_inv_wepsg: (1.0 / m.gear.friction.w_eps) as f32,
            pad1: 0,
        };
        assert_eq!(table.len(), 3 * params.tab_n as usize);
        BatchMachine { params, table, t_i: d.t_i }
    }
}

/// A batch of candidates, flattened for the kernels.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Candidates {
    /// One header per candidate.
    pub headers: Vec<Header>,
    /// The pieces of all candidates, each candidate's in order.
    pub pieces: Vec<Piece>,
    /// Interval layout of each candidate (for per-interval results).
    pub intervals: Vec<Vec<crate::law::Interval>>,
    /// Slots of the per-tick inverter-energy traces of the traced candidates.
    pub trace_len: usize,
    /// Machine candidates of several axes on one bus (model §8), each over
    /// consecutive traced candidates (`push_multi`).
    pub buses: Vec<BusHeader>,
    /// The candidates of each machine candidate's axes, in axis order.
    pub bus_axes: Vec<u32>,
    /// Keep the traces after the bus has run (the GPU reads them back only then).
    pub keep_traces: bool,
}

impl Candidates {
    /// Number of candidates.
    pub fn len(&self) -> usize {
        self.headers.len()
    }
    /// No candidates.
    pub fn is_empty(&self) -> bool {
        self.headers.is_empty()
    }
    /// Most intervals of any candidate.
    pub fn max_intervals(&self) -> usize {
        self.headers.iter().map(|h| h.n_pieces as usize).max().unwrap_or(0)
    }

    /// Add a law for machine 0; its moves must be polynomial (3-4-5 or splines) or dwells.
    pub fn push(&mut self, law: &MotionLaw, t_i: f64) -> Result<()> {
        self.push_on(law, t_i, 0)
    }

    /// Add a law for the batch's machine `machine` (whose current period is `t_i`).
    pub fn push_on(&mut self, law: &MotionLaw, t_i: f64, machine: u32) -> Result<()> {
        self.push_axis(law, t_i, machine, 0.0, None)
    }

    /// Add a machine candidate of several axes on one bus (model §8): each
    /// axis `(law, machine, tau)` on the batch's machine `machine` (prepared
    /// as `axes_bm[machine]`), all of one cycle and one current period; the bus
    /// whose capacitor clamps at `e_max` [J] sums their inverter energies.
    pub fn push_multi(&mut self, axes: &[(&MotionLaw, u32, f64)], bms: &[&BatchMachine], e_max: f64) -> Result<()> {
        let first = self.bus_axes.len() as u32;
        let (h0, c0) = (self.headers.len(), self.trace_len);
        let mut ticks: Option<(u32, u32)> = None;
        for (a, &(law, machine, tau)) in axes.iter().enumerate() {
            let bm = bms[machine as usize];
            if let Err(e) = self.push_axis(law, bm.t_i, machine, tau, Some(bm.params.warmup)) {
                self.truncate(h0, first as usize, c0);
                return Err(e);
            }
            let h = *self.headers.last().expect("pushed");
            let t = (h.n_ticks, bm.params.warmup);
            if ticks.is_some_and(|t0| t0 != t) {
                self.truncate(h0, first as usize, c0);
                return Err(Error::input(format!("axis {}: {} ticks a cycle and {} warm-up cycles, where axis 1 has {} and {}: the axes of one bus share one master cycle and one current period (model §8)", a + 1, t.0, t.1, ticks.unwrap().0, ticks.unwrap().1)));
            }
            ticks = Some(t);
            self.bus_axes.push((self.headers.len() - 1) as u32);
        }
        let (n_ticks, warmup) = ticks.ok_or_else(|| Error::input("a machine needs at least one axis"))?;
        self.buses.push(BusHeader { first, n_axes: axes.len() as u32, n_ticks, warmup, e_max: e_max as f32, count: 0, slice: 0, pad1: 0 });
        Ok(())
    }

    /// Drop the candidates from header `h0`, bus axis `a0` and trace slot `c0` on.
    fn truncate(&mut self, h0: usize, a0: usize, c0: usize) {
        if let Some(h) = self.headers.get(h0) {
            self.pieces.truncate(h.first_piece as usize);
        }
        self.headers.truncate(h0);
        self.intervals.truncate(h0);
        self.bus_axes.truncate(a0);
        self.trace_len = c0;
    }

    /// Add a law delayed by `tau` [s] (model §8) for the batch's machine
    /// `machine`; with `trace = Some(warmup)` (that machine's warm-up cycles)
    /// the kernel keeps its inverter energy of every tick (`BatchOut::trace`).
    pub fn push_axis(&mut self, law: &MotionLaw, t_i: f64, machine: u32, tau: f64, trace: Option<u32>) -> Result<()> {
        let first = self.pieces.len() as u32;
        let pieces = law.pieces().map_err(|si| {
            Error::input(format!("segment {}: the batch backends take piecewise polynomials (345 or splines); use setting `backend` reference for the other classic laws", si + 1))
        })?;
        for (_, t0, h, c) in pieces {
            let mut cf = [0f32; 6];
            for k in 0..6 {
                cf[k] = c[k] as f32;
            }
            self.pieces.push(Piece { c: cf, t_start: t0 as f32, inv_h: (1.0 / h) as f32 });
        }
        let n_pieces = self.pieces.len() as u32 - first;
        let n_ticks = (law.period / t_i).round().max(1.0) as u32;
        let trace = match trace {
            Some(warmup) => {
                let at = self.trace_len;
                self.trace_len += n_ticks as usize * (warmup as usize + 1);
                u32::try_from(at)
                    .ok()
                    .filter(|a| *a != super::layout::NO_TRACE)
                    .ok_or_else(|| Error::input("the batch's inverter-energy traces exceed 2^32 slots: split it"))?
            }
            None => super::layout::NO_TRACE,
        };
        self.headers.push(Header {
            first_piece: first,
            n_pieces,
            n_ticks,
            machine,
            period: law.period as f32,
            inv_period: (1.0 / law.period) as f32,
            advance: law.advance as f32,
            inv_2n: (0.5 / n_ticks as f64) as f32,
            tau: tau as f32,
            trace,
        });
        self.intervals.push(law.intervals());
        Ok(())
    }
}
