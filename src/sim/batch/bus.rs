//! The shared DC bus of several axes (model §8) on the CPU: the twin of
//! `shaders/bus.wgsl`, one machine candidate at a time. The axes' per-tick
//! inverter energies (their `cycle` traces) are summed in axis order and run
//! through the kernel's `bus` (model §5), the sums compensated as in `cycle`:
//! the same bits as the GPU's, and for one axis the bits of that axis's own
//! `cycle` on this bus.

use super::arith::kahan_add;
use super::kernel::bus;
use super::lanes::Simd;
use super::layout::{BusHeader, BusOut, Header, Params};
use bytemuck::Zeroable;

/// One machine candidate's bus over its cycle, warm-up and measured (WGSL
/// `bus_cycle`, whose dispatch slices change no bit).
pub(super) fn bus_cycle(bh: &BusHeader, headers: &[Header], bus_axes: &[u32], eins: &[f32]) -> BusOut {
    let axes = &bus_axes[bh.first as usize..(bh.first + bh.n_axes) as usize];
    let traces: Vec<&[f32]> = axes.iter().map(|&c| &eins[headers[c as usize].trace as usize..]).collect();
    bus_over(bh, &traces)
}

/// The bus of `bh` over the axes' `traces` (each at least the cycle's ticks
/// with warm-up), in axis order: `bus_cycle`'s arithmetic on traces kept by
/// the caller (the optimiser re-runs the bus on stored traces when one axis
/// changes: the bits of running every axis again).
pub fn bus_over(bh: &BusHeader, traces: &[&[f32]]) -> BusOut {
    let p = Params { e_max: bh.e_max, ..Params::zeroed() };
    let total = bh.n_ticks * (bh.warmup + 1);
    let first_measured = bh.n_ticks * bh.warmup;
    let simd = Simd::<1>::SCALAR;
    let z = simd.splat(0.0);
    let (mut e_cap, mut e_grid, mut c_e_grid, mut brake, mut c_brake, mut peak, mut start_cap) = (z, z, z, z, z, z, z);
    let (mut e_low, mut e_high) = (simd.splat(f32::MAX), z);
    for k in 0..total {
        // model §8: the axes' inverter energies, summed in axis order.
        let mut e_in = traces[0][k as usize];
        for t in &traces[1..] {
            e_in += t[k as usize];
        }
        if k == first_measured {
            start_cap = e_cap;
        }
        let (e_cap_n, grid, br) = bus(simd, &p, e_cap, simd.vector([e_in]));
        e_cap = e_cap_n;
        if k >= first_measured {
            (e_grid, c_e_grid) = kahan_add(e_grid, c_e_grid, grid);
            (brake, c_brake) = kahan_add(brake, c_brake, br);
            peak = peak.max(grid);
            e_low = e_low.min(e_cap);
            e_high = e_high.max(e_cap);
        }
    }
    BusOut {
        energy: e_grid[0],
        brake: brake[0],
        peak_grid: peak[0],
        capacitor: (e_cap - start_cap)[0],
        e_low: e_low[0],
        e_high: e_high[0],
        pad1: 0.0,
        pad2: 0.0,
    }
}
