//! Lane vectors for the CPU batch kernel: `V<N>` holds one f32 per candidate
//! of a chunk of `N` (16 on AVX-512F, 8 on AVX2 + FMA, 1 for the scalar path,
//! chosen at run time by `runner`); every operation is a plain loop over lanes
//! that the compiler turns into SIMD of the width the function is compiled for.
//! Lanes are independent and each does the same operations in the same order
//! whatever `N`, so every width gives the same bits. The arithmetic mode `A` fixes what `fma` means, so the CPU kernel
//! can reproduce a GPU whose `fma` is fused (hardware) or not (llvmpipe).

use std::ops::{Add, Mul, Neg, Sub};

/// Lane widths the runner can choose (`--lanes`).
pub const WIDTHS: [usize; 3] = [1, 8, 16];

/// One f32 per candidate of a chunk of `N`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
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

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const N: usize> $tr for V<N> {
            type Output = V<N>;
            #[inline(always)]
            fn $f(self, o: V<N>) -> V<N> {
                let mut r = [0.0; N];
                for l in 0..N {
                    r[l] = self.0[l] $op o.0[l];
                }
                V(r)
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
        self.map(|x| -x)
    }
}

/// A lane mask.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M<const N: usize>(pub [bool; N]);

impl<const N: usize> M<N> {
    /// Some lane is set.
    #[inline(always)]
    pub fn any(self) -> bool {
        self.0.iter().any(|b| *b)
    }
    /// Lane-wise and.
    #[inline(always)]
    pub fn and(self, o: M<N>) -> M<N> {
        let mut r = [false; N];
        for l in 0..N {
            r[l] = self.0[l] && o.0[l];
        }
        M(r)
    }
}

impl<const N: usize> V<N> {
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
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = A::fma(a.0[l], b.0[l], c.0[l]);
        }
        V(r)
    }
    /// WGSL `min`/`max` on non-NaN inputs.
    #[inline(always)]
    pub fn min(self, o: V<N>) -> V<N> {
        self.zip(o, |a, b| if b < a { b } else { a })
    }
    /// WGSL `max` on non-NaN inputs.
    #[inline(always)]
    pub fn max(self, o: V<N>) -> V<N> {
        self.zip(o, |a, b| if b > a { b } else { a })
    }
    /// `|x|` per lane.
    #[inline(always)]
    pub fn abs(self) -> V<N> {
        self.map(f32::abs)
    }
    /// `floor(x)` per lane.
    #[inline(always)]
    pub fn floor(self) -> V<N> {
        self.map(f32::floor)
    }
    /// `self > o` per lane.
    #[inline(always)]
    pub fn gt(self, o: V<N>) -> M<N> {
        let mut r = [false; N];
        for l in 0..N {
            r[l] = self.0[l] > o.0[l];
        }
        M(r)
    }
    /// `self ≥ o` per lane.
    #[inline(always)]
    pub fn ge(self, o: V<N>) -> M<N> {
        let mut r = [false; N];
        for l in 0..N {
            r[l] = self.0[l] >= o.0[l];
        }
        M(r)
    }
    /// `self < o` per lane.
    #[inline(always)]
    pub fn lt(self, o: V<N>) -> M<N> {
        o.gt(self)
    }
    /// WGSL `select(f, t, m)`: `t` where `m`, else `f`.
    #[inline(always)]
    pub fn select(f: V<N>, t: V<N>, m: M<N>) -> V<N> {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = if m.0[l] { t.0[l] } else { f.0[l] };
        }
        V(r)
    }
}
