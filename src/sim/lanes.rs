//! Lane vectors for the CPU batch kernel: `V<N>` holds one f32 per candidate
//! of a chunk of `N` (16 on AVX-512F, 8 on AVX2 + FMA, 1 for the scalar path,
//! chosen at run time by `runner`). On x86-64 every operation of `V<8>` is an
//! AVX2 + FMA intrinsic (the runner runs 8 lanes there only on CPUs that have
//! both); other widths and other CPUs use plain loops over lanes that the
//! compiler turns into SIMD of the width the function is compiled for. Why the
//! intrinsics: on this Zen 1 LLVM's SLP vectoriser split the loops' lanes
//! into 128-bit pieces, shuffles and spills (measured: 337 → 287 ms for the
//! intrinsics alone, `cargo bench --bench batch -- lanes_8`).
//! Lanes are independent and each does the same operations in the same order
//! whatever `N`, so every width gives the same bits. The arithmetic mode `A` fixes what `fma` means, so the CPU kernel
//! can reproduce a GPU whose `fma` is fused (hardware) or not (llvmpipe).

use std::ops::{Add, Mul, Neg, Sub};

/// Lane widths the runner can choose (`--lanes`).
pub const WIDTHS: [usize; 3] = [1, 8, 16];

/// Whether `V<8>` runs on AVX2 + FMA intrinsics (x86-64): the 8-lane kernel
/// may then only run where the CPU has both (`runner` checks).
pub const X8_INTRINSICS: bool = cfg!(target_arch = "x86_64");

/// One f32 per candidate of a chunk of `N`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct V<const N: usize>(pub [f32; N]);

/// Meaning of `fma(a, b, c)`.
pub trait Arith: Copy + Send + Sync + 'static {
    /// `fma` rounds once.
    const FUSED: bool;
    /// `a·b + c` in this mode.
    fn fma(a: f32, b: f32, c: f32) -> f32;
}

/// IEEE fused multiply-add: one rounding.
#[derive(Clone, Copy)]
pub struct Fused;
/// Multiply, round, add, round: what llvmpipe's WGSL `fma` does.
#[derive(Clone, Copy)]
pub struct Unfused;

impl Arith for Fused {
    const FUSED: bool = true;
    #[inline(always)]
    fn fma(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

impl Arith for Unfused {
    const FUSED: bool = false;
    #[inline(always)]
    fn fma(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// `$x8` (an `x8` function) when `N` is 8 on x86-64, else `$portable`.
macro_rules! x8_or {
    ($x8:expr, $portable:expr) => {{
        #[cfg(target_arch = "x86_64")]
        if N == 8 {
            return $x8;
        }
        $portable
    }};
}

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const N: usize> $tr for V<N> {
            type Output = V<N>;
            #[inline(always)]
            fn $f(self, o: V<N>) -> V<N> {
                x8_or!(x8::$f(self, o), {
                    let mut r = [0.0; N];
                    for l in 0..N {
                        r[l] = self.0[l] $op o.0[l];
                    }
                    V(r)
                })
            }
        }
    };
}
lanewise!(Add, add, +);
lanewise!(Sub, sub, -);
lanewise!(Mul, mul, *);

impl<const N: usize> Neg for V<N> {
    type Output = V<N>;
    #[inline(always)]
    fn neg(self) -> V<N> {
        x8_or!(x8::neg(self), self.map(|x| -x))
    }
}

/// A lane mask: all ones (true) or zero per lane, as SIMD compares give it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct M<const N: usize>(pub [u32; N]);

impl<const N: usize> M<N> {
    /// The mask of `f(lane)`.
    #[inline(always)]
    pub fn from_fn(f: impl Fn(usize) -> bool) -> M<N> {
        M(std::array::from_fn(|l| if f(l) { u32::MAX } else { 0 }))
    }
    /// Lane `l` is set.
    #[inline(always)]
    pub fn lane(self, l: usize) -> bool {
        self.0[l] != 0
    }
    /// Some lane is set.
    #[inline(always)]
    pub fn any(self) -> bool {
        x8_or!(x8::any(self), self.0.iter().any(|b| *b != 0))
    }
    /// Every lane is set.
    #[inline(always)]
    pub fn all(self) -> bool {
        x8_or!(x8::all(self), self.0.iter().all(|b| *b != 0))
    }
    /// Lane-wise not.
    #[inline(always)]
    pub fn not(self) -> M<N> {
        x8_or!(x8::not(self), M(self.0.map(|b| !b)))
    }
    /// Lane-wise or.
    #[inline(always)]
    pub fn or(self, o: M<N>) -> M<N> {
        x8_or!(x8::or(self, o), {
            let mut r = [0; N];
            for l in 0..N {
                r[l] = self.0[l] | o.0[l];
            }
            M(r)
        })
    }
    /// Lane-wise and.
    #[inline(always)]
    pub fn and(self, o: M<N>) -> M<N> {
        x8_or!(x8::and(self, o), {
            let mut r = [0; N];
            for l in 0..N {
                r[l] = self.0[l] & o.0[l];
            }
            M(r)
        })
    }
}

/// One u32 per lane (float bits, table indices).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct U<const N: usize>(pub [u32; N]);

impl<const N: usize> U<N> {
    /// `x` in every lane.
    #[inline(always)]
    pub fn splat(x: u32) -> U<N> {
        U([x; N])
    }
    /// `self & m` per lane.
    #[inline(always)]
    pub fn and(self, m: u32) -> U<N> {
        x8_or!(x8::uand(self, m), U(self.0.map(|x| x & m)))
    }
    /// `self == o` per lane.
    #[inline(always)]
    pub fn eq(self, o: U<N>) -> M<N> {
        x8_or!(x8::ueq(self, o), M::from_fn(|l| self.0[l] == o.0[l]))
    }
}

impl<const N: usize> V<N> {
    /// The bits of each lane (`f32::to_bits`).
    #[inline(always)]
    pub fn to_bits(self) -> U<N> {
        U(self.0.map(f32::to_bits))
    }
    /// `x` in every lane.
    #[inline(always)]
    pub fn splat(x: f32) -> V<N> {
        V([x; N])
    }
    /// `f` on every lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f32) -> f32) -> V<N> {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = f(self.0[l]);
        }
        V(r)
    }
    /// `f` on every pair of lanes.
    #[inline(always)]
    pub fn zip(self, o: V<N>, f: impl Fn(f32, f32) -> f32) -> V<N> {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = f(self.0[l], o.0[l]);
        }
        V(r)
    }
    /// `a·b + c` per lane in mode `A`.
    #[inline(always)]
    pub fn fma<A: Arith>(a: V<N>, b: V<N>, c: V<N>) -> V<N> {
        x8_or!(if A::FUSED { x8::fma(a, b, c) } else { x8::add(x8::mul(a, b), c) }, {
            let mut r = [0.0; N];
            for l in 0..N {
                r[l] = A::fma(a.0[l], b.0[l], c.0[l]);
            }
            V(r)
        })
    }
    /// WGSL `min`/`max` on non-NaN inputs.
    #[inline(always)]
    pub fn min(self, o: V<N>) -> V<N> {
        // x86 `min(a, b)` is `a < b ? a : b`: `min(o, self)` is this rule.
        x8_or!(x8::min(o, self), self.zip(o, |a, b| if b < a { b } else { a }))
    }
    /// WGSL `max` on non-NaN inputs.
    #[inline(always)]
    pub fn max(self, o: V<N>) -> V<N> {
        x8_or!(x8::max(o, self), self.zip(o, |a, b| if b > a { b } else { a }))
    }
    /// `|x|` per lane.
    #[inline(always)]
    pub fn abs(self) -> V<N> {
        x8_or!(x8::abs(self), self.map(f32::abs))
    }
    /// `floor(x)` per lane.
    #[inline(always)]
    pub fn floor(self) -> V<N> {
        x8_or!(x8::floor(self), self.map(f32::floor))
    }
    /// `self > o` per lane.
    #[inline(always)]
    pub fn gt(self, o: V<N>) -> M<N> {
        x8_or!(x8::gt(self, o), M::from_fn(|l| self.0[l] > o.0[l]))
    }
    /// `self ≥ o` per lane.
    #[inline(always)]
    pub fn ge(self, o: V<N>) -> M<N> {
        x8_or!(x8::ge(self, o), M::from_fn(|l| self.0[l] >= o.0[l]))
    }
    /// `self < o` per lane.
    #[inline(always)]
    pub fn lt(self, o: V<N>) -> M<N> {
        o.gt(self)
    }
    /// WGSL `select(f, t, m)`: `t` where `m`, else `f`.
    #[inline(always)]
    pub fn select(f: V<N>, t: V<N>, m: M<N>) -> V<N> {
        x8_or!(x8::select(f, t, m), {
            let mut r = [0.0; N];
            for l in 0..N {
                r[l] = if m.0[l] != 0 { t.0[l] } else { f.0[l] };
            }
            V(r)
        })
    }
}

/// `V<8>` and `M<8>` on AVX2 + FMA. Each function is IEEE-identical to the
/// portable loop it replaces (same rounding, same NaN and signed-zero rules).
/// Only for `N == 8`; the generic signatures let the callers stay generic.
#[cfg(target_arch = "x86_64")]
mod x8 {
    use super::{M, U, V};
    use std::arch::x86_64::*;

    #[inline(always)]
    fn to<const N: usize>(v: V<N>) -> __m256 {
        debug_assert!(N == 8);
        // SAFETY: N == 8 (every caller checks), so 32 readable bytes.
        unsafe { _mm256_loadu_ps(v.0.as_ptr()) }
    }
    #[inline(always)]
    fn from<const N: usize>(v: __m256) -> V<N> {
        let mut r = V([0.0; N]);
        // SAFETY: as in `to`.
        unsafe { _mm256_storeu_ps(r.0.as_mut_ptr(), v) };
        r
    }
    #[inline(always)]
    fn mto<const N: usize>(m: M<N>) -> __m256 {
        // SAFETY: as in `to`.
        unsafe { _mm256_loadu_ps(m.0.as_ptr() as *const f32) }
    }
    #[inline(always)]
    fn mfrom<const N: usize>(v: __m256) -> M<N> {
        let mut r = M([0; N]);
        // SAFETY: as in `to`.
        unsafe { _mm256_storeu_ps(r.0.as_mut_ptr() as *mut f32, v) };
        r
    }
    macro_rules! bin {
        ($f:ident, $i:ident) => {
            #[inline(always)]
            pub fn $f<const N: usize>(a: V<N>, b: V<N>) -> V<N> {
                // SAFETY: the 8-lane kernel runs only on AVX2 + FMA CPUs (runner).
                unsafe { from($i(to(a), to(b))) }
            }
        };
    }
    bin!(add, _mm256_add_ps);
    bin!(sub, _mm256_sub_ps);
    bin!(mul, _mm256_mul_ps);
    bin!(min, _mm256_min_ps);
    bin!(max, _mm256_max_ps);
    // SAFETY (all below): as in `bin!`.
    #[inline(always)]
    pub fn fma<const N: usize>(a: V<N>, b: V<N>, c: V<N>) -> V<N> {
        unsafe { from(_mm256_fmadd_ps(to(a), to(b), to(c))) }
    }
    #[inline(always)]
    pub fn neg<const N: usize>(a: V<N>) -> V<N> {
        unsafe { from(_mm256_xor_ps(to(a), _mm256_set1_ps(-0.0))) }
    }
    #[inline(always)]
    pub fn abs<const N: usize>(a: V<N>) -> V<N> {
        unsafe { from(_mm256_andnot_ps(_mm256_set1_ps(-0.0), to(a))) }
    }
    #[inline(always)]
    pub fn floor<const N: usize>(a: V<N>) -> V<N> {
        unsafe { from(_mm256_floor_ps(to(a))) }
    }
    #[inline(always)]
    pub fn gt<const N: usize>(a: V<N>, b: V<N>) -> M<N> {
        unsafe { mfrom(_mm256_cmp_ps::<_CMP_GT_OQ>(to(a), to(b))) }
    }
    #[inline(always)]
    pub fn ge<const N: usize>(a: V<N>, b: V<N>) -> M<N> {
        unsafe { mfrom(_mm256_cmp_ps::<_CMP_GE_OQ>(to(a), to(b))) }
    }
    #[inline(always)]
    pub fn select<const N: usize>(f: V<N>, t: V<N>, m: M<N>) -> V<N> {
        unsafe { from(_mm256_blendv_ps(to(f), to(t), mto(m))) }
    }
    #[inline(always)]
    pub fn any<const N: usize>(m: M<N>) -> bool {
        unsafe { _mm256_movemask_ps(mto(m)) != 0 }
    }
    #[inline(always)]
    pub fn not<const N: usize>(m: M<N>) -> M<N> {
        unsafe { mfrom(_mm256_xor_ps(mto(m), _mm256_castsi256_ps(_mm256_set1_epi32(-1)))) }
    }
    #[inline(always)]
    pub fn all<const N: usize>(m: M<N>) -> bool {
        unsafe { _mm256_movemask_ps(mto(m)) == 0xFF }
    }
    #[inline(always)]
    pub fn or<const N: usize>(a: M<N>, b: M<N>) -> M<N> {
        unsafe { mfrom(_mm256_or_ps(mto(a), mto(b))) }
    }
    #[inline(always)]
    fn uto<const N: usize>(u: U<N>) -> __m256i {
        // SAFETY: as in `to`.
        unsafe { _mm256_loadu_si256(u.0.as_ptr() as *const __m256i) }
    }
    #[inline(always)]
    pub fn uand<const N: usize>(a: U<N>, m: u32) -> U<N> {
        let mut r = U([0; N]);
        unsafe { _mm256_storeu_si256(r.0.as_mut_ptr() as *mut __m256i, _mm256_and_si256(uto(a), _mm256_set1_epi32(m as i32))) };
        r
    }
    #[inline(always)]
    pub fn ueq<const N: usize>(a: U<N>, b: U<N>) -> M<N> {
        unsafe { mfrom(_mm256_castsi256_ps(_mm256_cmpeq_epi32(uto(a), uto(b)))) }
    }
    #[inline(always)]
    pub fn and<const N: usize>(a: M<N>, b: M<N>) -> M<N> {
        unsafe { mfrom(_mm256_and_ps(mto(a), mto(b))) }
    }
}
