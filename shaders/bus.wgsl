// The shared DC bus of several axes (model §8), one invocation per machine
// candidate: the per-tick inverter energies its axes' `cycle` wrote (`eins`),
// summed in axis order, through the bus of model §5 (the `bus` of cycle.wgsl,
// which this file is appended to). Mirror of src/sim/batch/bus.rs. Like
// `cycle`, a dispatch advances each machine by at most `slice` ticks and keeps
// its state in `bus_states` (llvmpipe's loop limiter); no bit depends on it.

struct BusHeader {
    first: u32, n_axes: u32, n_ticks: u32, warmup: u32,
    e_max: f32, count: u32, slice: u32, pad1: u32,
}

struct BusOut {
    energy: f32, brake: f32, peak_grid: f32, capacitor: f32,
    e_low: f32, e_high: f32, pad1: f32, pad2: f32,
}

struct BusLoop {
    e_cap: f32, e_grid: f32, c_e_grid: f32, brake: f32,
    c_brake: f32, peak: f32, start_cap: f32, e_low: f32,
    e_high: f32, k_next: u32, pad1: u32, pad2: u32,
}

@group(0) @binding(8) var<storage, read> bus_headers: array<BusHeader>;
@group(0) @binding(9) var<storage, read> bus_axes: array<u32>;
@group(0) @binding(10) var<storage, read_write> bus_outs: array<BusOut>;
@group(0) @binding(11) var<storage, read_write> bus_states: array<BusLoop>;

// One machine candidate's bus over its cycle (warm-up and measured), one
// slice of ticks per dispatch.
@compute @workgroup_size(64)
fn bus_cycle(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let mc = gid.x + gid.y * nwg.x * 64u;
    if (mc >= bus_headers[0].count) {
        return;
    }
    let bh = bus_headers[mc];
    P.e_max = bh.e_max;
    let total = bh.n_ticks * (bh.warmup + 1u);
    let first_measured = bh.n_ticks * bh.warmup;
    var B = bus_states[mc];
    if (B.k_next == 0u) {
        B = BusLoop(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.40282347e38, 0.0, 0u, 0u, 0u);
    } else if (B.k_next >= total) {
        return;
    }
    let k_end = min(total, B.k_next + bh.slice);
    var k = B.k_next;
    for (; k < k_end; k++) {
        // model §8: the axes' inverter energies, summed in axis order.
        var e_in = eins[headers[bus_axes[bh.first]].trace + k];
        for (var a = 1u; a < bh.n_axes; a++) {
            e_in = e_in + eins[headers[bus_axes[bh.first + a]].trace + k];
        }
        if (k == first_measured) {
            B.start_cap = B.e_cap;
        }
        let b = bus(B.e_cap, e_in);
        B.e_cap = b.x;
        if (k >= first_measured) {
            let eg = kahan_add(B.e_grid, B.c_e_grid, b.y);
            B.e_grid = eg.x;
            B.c_e_grid = eg.y;
            let bk = kahan_add(B.brake, B.c_brake, b.z);
            B.brake = bk.x;
            B.c_brake = bk.y;
            B.peak = max(B.peak, b.y);
            B.e_low = min(B.e_low, B.e_cap);
            B.e_high = max(B.e_high, B.e_cap);
        }
    }
    B.k_next = k;
    bus_states[mc] = B;
    if (k >= total) {
        bus_outs[mc] = BusOut(B.e_grid, B.brake, B.peak, B.e_cap - B.start_cap, B.e_low, B.e_high, 0.0, 0.0);
    }
}
