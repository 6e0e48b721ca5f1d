//! Decoding what the kernels wrote: `BatchOut` per candidate back to SI f64
//! `SimResult`s (or a divergence error), and bit-for-bit comparison of two runs.

use super::layout::{BusOut, Out, STATUS_NONFINITE, STATUS_OK};
use super::prepare::Candidates;
use crate::error::{Error, Result};
use crate::sim::{IntervalMax, Ledger, SimResult, F32_LEDGER_REL_TOL};

/// Output of a batch: one `Out` per candidate and `max_intervals` pairs
/// (peak torque, max tracking error) per candidate.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchOut {
    /// One result per candidate.
    pub out: Vec<Out>,
    /// (peak torque [N m], max tracking error [rad]) per interval, `max_intervals` per candidate.
    pub intervals: Vec<[f32; 2]>,
    /// Interval slots per candidate.
    pub max_intervals: usize,
    /// The traced candidates' inverter energy of every tick, at each one's
    /// `Header::trace` (empty when none is traced).
    pub eins: Vec<f32>,
    /// One shared bus per machine candidate of several axes (`Candidates::buses`).
    pub buses: Vec<BusOut>,
}

impl BatchOut {
    /// Every output bit of candidates, for equality checks: (index, field) of the
    /// first difference and the count of differing candidates.
    pub fn mismatches(&self, o: &BatchOut) -> (usize, Option<(usize, &'static str)>) {
        const F: [&str; 14] = [
            "status",
            "tick",
            "energy",
            "peak_torque",
            "max_track",
            "rms_current",
            "copper",
            "friction",
            "brake",
            "kinetic",
            "potential",
            "magnetic",
            "capacitor",
            "rms_torque",
        ];
        let mut count = 0;
        let mut first = None;
        for i in 0..self.out.len().min(o.out.len()) {
            let a: &[u32] = bytemuck::cast_slice(std::slice::from_ref(&self.out[i]));
            let b: &[u32] = bytemuck::cast_slice(std::slice::from_ref(&o.out[i]));
            let mut diff = a[..14].iter().zip(&b[..14]).position(|(x, y)| x != y).map(|f| F[f]);
            if diff.is_none() {
                let (ia, ib) = (
                    &self.intervals[i * self.max_intervals..(i + 1) * self.max_intervals],
                    &o.intervals[i * o.max_intervals..(i + 1) * o.max_intervals],
                );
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

    /// Candidate `i`'s per-tick inverter energies (`None` if it was not traced).
    pub fn trace(&self, i: usize, cands: &Candidates, warmup: u32) -> Option<&[f32]> {
        let h = &cands.headers[i];
        let at = h.trace as usize;
        (h.trace != super::layout::NO_TRACE).then(|| &self.eins[at..at + h.n_ticks as usize * (warmup as usize + 1)])
    }

    /// One candidate's result in SI f64, or its divergence as an error.
    pub fn result(&self, i: usize, cands: &Candidates) -> Result<SimResult> {
        self.result_as(i, cands, i)
    }

    /// The same, the error naming the candidate `shown` (its place in the
    /// whole batch when this is one chunk of it).
    pub fn result_as(&self, i: usize, cands: &Candidates, shown: usize) -> Result<SimResult> {
        let o = &self.out[i];
        let h = &cands.headers[i];
        if o.status != STATUS_OK {
            let what = if o.status == STATUS_NONFINITE { "a state became non-finite" } else { "current beyond 10x the limit" };
            return Err(Error::Diverged(format!(
                "candidate {shown}: {what} at tick {} (t = {:.6} s)",
                o.tick,
                o.tick as f64 * h.period as f64 / h.n_ticks as f64
            )));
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
        // model §6: the ledger closes, or this is not a result (as in f64).
        let residual = o.energy as f64 - ledger.total();
        let scale = ledger.magnitude(o.energy as f64);
        if !(residual.abs() <= F32_LEDGER_REL_TOL * scale + 1e-6) {
            return Err(Error::Diverged(format!(
                "candidate {shown}: the f32 energy ledger does not close: mains {:.6e} J − (copper {:.6e} + friction {:.6e} + brake {:.6e} + Δkinetic {:.6e} + Δpotential {:.6e} + Δmagnetic {:.6e} + Δcapacitor {:.6e}) = residual {residual:.3e} J, beyond {F32_LEDGER_REL_TOL:e} of the terms: the f32 kernel does not resolve this cycle of {} ticks (`setting `backend` reference` simulates it in f64)",
                o.energy, ledger.copper_j, ledger.friction_j, ledger.brake_j, ledger.kinetic_j, ledger.potential_j, ledger.magnetic_j, ledger.capacitor_j, h.n_ticks
            )));
        }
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
            rms_torque_nm: o.rms_torque as f64,
            ledger_residual_j: o.energy as f64 - ledger.total(),
            inverter_energy_j: o.inverter as f64,
            ledger,
            ticks_per_cycle: h.n_ticks as usize,
            period_s: h.period as f64,
            intervals,
            trace: None,
        })
    }

    /// Machine candidate `g` (`Candidates::push_multi`) of the machine `m`
    /// at `phases_deg`, in SI f64: each axis's result on its own bus and the
    /// common bus's figures; a divergence or a ledger that does not close
    /// (the machine's or an axis's, f32 tolerance) is an error.
    pub fn machine(
        &self,
        g: usize,
        cands: &Candidates,
        m: &crate::multi::MultiAxis,
        phases_deg: &[f64],
    ) -> Result<crate::sim::multi::MultiResult> {
        use crate::sim::multi::{assemble, AxisResult};
        let bh = &cands.buses[g];
        let mut axes = vec![];
        for (a, &ci) in cands.bus_axes[bh.first as usize..(bh.first + bh.n_axes) as usize].iter().enumerate() {
            let name = &m.axes[a].name;
            let r = self.result_as(ci as usize, cands, ci as usize).map_err(|e| match e {
                Error::Diverged(s) => Error::Diverged(format!("machine candidate {g}, axis `{name}`: {s}")),
                e => e,
            })?;
            axes.push(AxisResult::of(name, phases_deg[a], r));
        }
        let b = &self.buses[g];
        let r = assemble(
            m,
            b.energy as f64,
            b.brake as f64,
            b.peak_grid as f64,
            b.capacitor as f64,
            (b.e_low as f64, b.e_high as f64),
            axes,
            bh.n_ticks as usize,
            None,
        );
        r.require_closed_ledger(F32_LEDGER_REL_TOL, 1e-6)
            .map_err(|e| Error::Diverged(format!("machine candidate {g}: {}", e.message())))?;
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;

    /// A batch result whose ledger does not close is an error naming the
    /// candidate, the residual and the rule; one that closes is a result.
    #[test]
    fn a_batch_result_whose_ledger_does_not_close_is_not_a_result() {
        let m = crate::machine::Machine::reference();
        let law = crate::law::Profile::reference().build().unwrap();
        let mut c = Candidates::default();
        c.push(&law, m.drive.t_i).unwrap();
        let mut o = Out::zeroed();
        o.status = STATUS_OK;
        o.energy = 10.0;
        o.copper = 9.0;
        o.friction = 1.0;
        let mut b = BatchOut {
            out: vec![o],
            intervals: vec![[0.0; 2]; c.max_intervals().max(1)],
            max_intervals: c.max_intervals().max(1),
            eins: vec![],
            buses: vec![],
        };
        let r = b.result_as(0, &c, 7).expect("closes: 10 = 9 + 1");
        assert_eq!(r.ledger_residual_j, 0.0);
        b.out[0].friction = 0.99;
        let e = b.result_as(0, &c, 7).unwrap_err().to_string();
        assert!(
            e.contains("candidate 7") && e.contains("ledger does not close") && e.contains("1e-4") && e.contains("residual 1.000e-2 J"),
            "{e}"
        );
        b.out[0].energy = f32::NAN;
        assert!(b.result_as(0, &c, 7).is_err(), "a NaN energy is no result");
    }
}
