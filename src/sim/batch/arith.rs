//! The arithmetic helpers of the batch kernels, without a division, a `sqrt`
//! or a float→int conversion: `shaders/arith.wgsl` written for lane vectors,
//! function for function in the same order (tested). `kernel.rs` (one tick)
//! and `bus.rs` (the shared bus) use them.

use super::lanes::{Arith, Simd, V};

/// One Newton step of `1/sqrt(x)` from `y`.
#[inline(always)]
fn rsqrt_step<A: Arith, const N: usize>(simd: Simd<N>, x: V<N>, y: V<N>) -> V<N> {
    let t = (x * y) * y;
    y * V::fma::<A>(simd.splat(-0.5), t, simd.splat(1.5))
}

/// `1/sqrt(x)` for positive normal `x`: integer seed and three Newton steps.
#[inline(always)]
pub(super) fn rsqrt<A: Arith, const N: usize>(simd: Simd<N>, x: V<N>) -> V<N> {
    let y = simd.usplat(0x5F37_59DF).wrapping_sub(x.to_bits().shr1()).to_float();
    rsqrt_step::<A, N>(simd, x, rsqrt_step::<A, N>(simd, x, rsqrt_step::<A, N>(simd, x, y)))
}

/// Table index of `fl = floor(x)` modulo the node count (a power of two):
/// `fl + 1.5·2^23` lies in [2^23, 2^24) for |fl| < 2^22, where the mantissa
/// bits hold `fl + 2^22` exactly, and 2^22 is a multiple of the node count. No
/// float→int conversion, so no saturation rules to mirror.
#[inline(always)]
pub(super) fn table_index(fl: f32, mask: u32) -> usize {
    ((fl + 12_582_912.0).to_bits() & mask) as usize
}

/// Compensated (Kahan) summation: `s + inc` and the new carry `c`, the part
/// of the earlier increments that `s` could not hold. θ and ω take ~10⁵
/// sub-step increments a cycle, each far below their own ulp at slow master
/// speeds, and the sums over the measured cycle up to ~10⁶ terms: plain f32
/// lost 0.28 % of the energy at 10 rpm (200 000 ticks a cycle) and 0.53 % at
/// 1 rpm against the f64 reference, 4e-7 and 3e-7 with this (measured).
#[inline(always)]
pub(super) fn kahan_add<const N: usize>(s: V<N>, c: V<N>, inc: V<N>) -> (V<N>, V<N>) {
    let y = inc - c;
    let t = s + y;
    (t, (t - s) - y)
}
