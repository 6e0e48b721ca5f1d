// The arithmetic helpers of the batch kernels (no division, sqrt or
// float->int conversion). Mirror of src/sim/batch/arith.rs, function for
// function in the same order; the host prepends this file to cycle.wgsl and
// bus.wgsl (one module).

// Newton steps written out: no loops, which llvmpipe's limiter would count.
fn rsqrt_step(x: f32, y: f32) -> f32 {
    let t = (x * y) * y;
    return y * fma(-0.5, t, 1.5);
}

fn rsqrt(x: f32) -> f32 {
    let y = bitcast<f32>(0x5F3759DFu - (bitcast<u32>(x) >> 1u));
    return rsqrt_step(x, rsqrt_step(x, rsqrt_step(x, y)));
}

fn table_index(fl: f32, mask: u32) -> u32 {
    return bitcast<u32>(fl + 12582912.0) & mask;
}

// Compensated (Kahan) summation: (s + inc, the new carry). Needs exact float
// semantics: the SPIR-V path marks every operation NoContraction, so no
// compiler folds (t - s) - y to zero.
fn kahan_add(s: f32, c: f32, inc: f32) -> vec2<f32> {
    let y = inc - c;
    let t = s + y;
    return vec2<f32>(t, (t - s) - y);
}
