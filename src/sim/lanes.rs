//! Lane vectors for the CPU batch kernel: `V` holds one f32 per candidate of a
//! chunk; every operation is a plain loop over lanes that the compiler turns
//! into SIMD. The arithmetic mode `A` fixes what `fma` means, so the CPU kernel
//! can reproduce a GPU whose `fma` is fused (hardware) or not (llvmpipe).

use std::ops::{Add, Mul, Neg, Sub};

/// Candidates per lane vector.
pub const LANES: usize = 8;

/// One f32 per candidate of a chunk.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct V(pub [f32; LANES]);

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
        impl $tr for V {
            type Output = V;
            #[inline(always)]
            fn $f(self, o: V) -> V {
                let mut r = [0.0; LANES];
                for l in 0..LANES {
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

impl Neg for V {
    type Output = V;
    #[inline(always)]
    fn neg(self) -> V {
        self.map(|x| -x)
    }
}

/// A lane mask.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M(pub [bool; LANES]);

impl M {
    /// Some lane is set.
    #[inline(always)]
    pub fn any(self) -> bool {
        self.0.iter().any(|b| *b)
    }
    /// Lane-wise and.
    #[inline(always)]
    pub fn and(self, o: M) -> M {
        let mut r = [false; LANES];
        for l in 0..LANES {
            r[l] = self.0[l] && o.0[l];
        }
        M(r)
    }
}

impl V {
    /// `x` in every lane.
    #[inline(always)]
    pub fn splat(x: f32) -> V {
        V([x; LANES])
    }
    /// `f` on every lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f32) -> f32) -> V {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = f(self.0[l]);
        }
        V(r)
    }
    /// `f` on every pair of lanes.
    #[inline(always)]
    pub fn zip(self, o: V, f: impl Fn(f32, f32) -> f32) -> V {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = f(self.0[l], o.0[l]);
        }
        V(r)
    }
    /// `a·b + c` per lane in mode `A`.
    #[inline(always)]
    pub fn fma<A: Arith>(a: V, b: V, c: V) -> V {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = A::fma(a.0[l], b.0[l], c.0[l]);
        }
        V(r)
    }
    /// WGSL `min`/`max` on non-NaN inputs.
    #[inline(always)]
    pub fn min(self, o: V) -> V {
        self.zip(o, |a, b| if b < a { b } else { a })
    }
    /// WGSL `max` on non-NaN inputs.
    #[inline(always)]
    pub fn max(self, o: V) -> V {
        self.zip(o, |a, b| if b > a { b } else { a })
    }
    /// `|x|` per lane.
    #[inline(always)]
    pub fn abs(self) -> V {
        self.map(f32::abs)
    }
    /// `floor(x)` per lane.
    #[inline(always)]
    pub fn floor(self) -> V {
        self.map(f32::floor)
    }
    /// `self > o` per lane.
    #[inline(always)]
    pub fn gt(self, o: V) -> M {
        let mut r = [false; LANES];
        for l in 0..LANES {
            r[l] = self.0[l] > o.0[l];
        }
        M(r)
    }
    /// `self ≥ o` per lane.
    #[inline(always)]
    pub fn ge(self, o: V) -> M {
        let mut r = [false; LANES];
        for l in 0..LANES {
            r[l] = self.0[l] >= o.0[l];
        }
        M(r)
    }
    /// `self < o` per lane.
    #[inline(always)]
    pub fn lt(self, o: V) -> M {
        o.gt(self)
    }
    /// WGSL `select(f, t, m)`: `t` where `m`, else `f`.
    #[inline(always)]
    pub fn select(f: V, t: V, m: M) -> V {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = if m.0[l] { t.0[l] } else { f.0[l] };
        }
        V(r)
    }
}
