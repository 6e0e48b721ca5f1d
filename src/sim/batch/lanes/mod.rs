//! Lane vectors for the CPU batch kernel: `V<N>` holds one f32 per candidate
//! of a chunk of `N` (16 on AVX-512F, 8 on AVX2 + FMA, 1 for the scalar path,
//! chosen at run time by `runner`). On x86-64 every operation of `V<8>` is an
//! AVX2 + FMA intrinsic and every operation of `V<16>` an AVX-512F one (the
//! runner runs them only on CPUs that have those); other CPUs use plain loops
//! over lanes that the compiler turns into SIMD where it can. Why the
//! intrinsics: on this Zen 1 LLVM's SLP vectoriser split the loops' lanes
//! into 128-bit pieces, shuffles and spills (measured: 337 → 287 ms for the
//! intrinsics alone, `cargo bench --bench batch -- lanes_8`).
//! Lanes are independent and each does the same operations in the same order
//! whatever `N`, so every width gives the same bits. The arithmetic mode `A`
//! fixes what `fma` means, so the CPU kernel can reproduce a GPU whose `fma`
//! is fused (hardware) or not (llvmpipe).
//!
//! Safety by construction: a `V<N>`, `U<N>` or `M<N>` is made only through a
//! `Simd<N>`, the proof (made only by `Simd::detect`) that this CPU has the
//! instructions their operations are made of, or from vectors that exist;
//! their lanes are private to this module, so no safe code outside it can
//! make one otherwise.

// The portable paths loop over lanes, indexing several vectors by the lane as
// the shader indexes its one candidate; iterators would hide that mirror.
#![allow(clippy::needless_range_loop)]

use std::ops::{Add, Mul, Neg, Sub};

/// Lane widths the runner can choose (`--lanes`).
pub const WIDTHS: [usize; 3] = [1, 8, 16];

/// Proof that this CPU runs the operations of `V<N>` (as `pulp`'s tokens):
/// AVX2 + FMA for 8 lanes and AVX-512F (with AVX2 + FMA) for 16 on x86-64,
/// nothing for 1 lane or elsewhere (plain loops). Only `detect` makes one
/// (and `SCALAR`, the one-lane proof every CPU has).
///
/// The proof is carried by the vectors themselves: `V<N>`, `U<N>` and `M<N>`
/// keep their lanes private to this module and are made only by the token's
/// constructors (`splat`, `vector`, `usplat`, `uvector`, `mask`) or by
/// operations on vectors that exist, so every vector on which an intrinsic of
/// `x8`/`x16` runs proves that this CPU has it. Safe code cannot build a
/// `V<8>` on a CPU without AVX2.
#[derive(Clone, Copy, Debug)]
pub struct Simd<const N: usize>(());

impl<const N: usize> Simd<N> {
    /// The proof, where this CPU has the instructions.
    pub fn detect() -> Option<Simd<N>> {
        #[cfg(target_arch = "x86_64")]
        {
            if N == 8 || N == 16 {
                let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
                if !avx2 || (N == 16 && !is_x86_feature_detected!("avx512f")) {
                    return None;
                }
            }
        }
        Some(Simd(()))
    }
    /// `x` in every lane.
    #[inline(always)]
    pub fn splat(self, x: f32) -> V<N> {
        V([x; N])
    }
    /// The vector of these lanes.
    #[inline(always)]
    pub fn vector(self, lanes: [f32; N]) -> V<N> {
        V(lanes)
    }
    /// `x` in every lane of a `U`.
    #[inline(always)]
    pub fn usplat(self, x: u32) -> U<N> {
        U([x; N])
    }
    /// The `U` of these lanes.
    #[inline(always)]
    pub fn uvector(self, lanes: [u32; N]) -> U<N> {
        U(lanes)
    }
    /// The mask of `f(lane)`.
    #[inline(always)]
    pub fn mask(self, f: impl Fn(usize) -> bool) -> M<N> {
        M(std::array::from_fn(|l| if f(l) { u32::MAX } else { 0 }))
    }
}

/// `Simd::rows` by per-lane loads.
///
/// # Safety
/// As `Simd::rows`.
#[inline(always)]
unsafe fn rows_portable<const N: usize>(tab: &[[f32; 4]], at: &[usize; N]) -> [V<N>; 4] {
    // SAFETY: at[l] < tab.len() (the caller's contract).
    std::array::from_fn(|q| V(std::array::from_fn(|l| unsafe { tab.get_unchecked(at[l])[q] })))
}

impl Simd<1> {
    /// One lane is plain scalar code on every CPU.
    pub const SCALAR: Simd<1> = Simd(());
}

/// One f32 per candidate of a chunk of `N`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct V<const N: usize>([f32; N]);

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

/// `x8::$f(args)` when `N` is 8 and `x16::$f(args)` when `N` is 16 on
/// x86-64, else `$portable`.
macro_rules! simd_or {
    ($f:ident ($($arg:expr),*), $portable:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            if N == 8 {
                return x8::$f($($arg),*);
            }
            if N == 16 {
                return x16::$f($($arg),*);
            }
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
                simd_or!($f(self, o), {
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

impl<const N: usize> Simd<N> {
    /// `r[q][l] = tab[at[l]][q]`: one row of four per lane, as four lane
    /// vectors (a table cell of every lane).
    ///
    /// # Safety
    /// Every `at[l] < tab.len()`.
    #[inline(always)]
    pub unsafe fn rows(self, tab: &[[f32; 4]], at: &[usize; N]) -> [V<N>; 4] {
        simd_or!(rows(tab, at), rows_portable(tab, at))
    }
}

impl<const N: usize> Neg for V<N> {
    type Output = V<N>;
    #[inline(always)]
    fn neg(self) -> V<N> {
        simd_or!(neg(self), self.map(|x| -x))
    }
}

macro_rules! lane_index {
    ($t:ident, $e:ty) => {
        impl<const N: usize> std::ops::Index<usize> for $t<N> {
            type Output = $e;
            #[inline(always)]
            fn index(&self, l: usize) -> &$e {
                &self.0[l]
            }
        }
        impl<const N: usize> std::ops::IndexMut<usize> for $t<N> {
            #[inline(always)]
            fn index_mut(&mut self, l: usize) -> &mut $e {
                &mut self.0[l]
            }
        }
    };
}
lane_index!(V, f32);
lane_index!(U, u32);

/// A lane mask: all ones (true) or zero per lane, as SIMD compares give it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct M<const N: usize>([u32; N]);

impl<const N: usize> M<N> {
    /// The mask of `f(lane)`, from vectors that prove the lanes.
    #[inline(always)]
    fn from_fn(f: impl Fn(usize) -> bool) -> M<N> {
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
        simd_or!(any(self), self.0.iter().any(|b| *b != 0))
    }
    /// Every lane is set.
    #[inline(always)]
    pub fn all(self) -> bool {
        simd_or!(all(self), self.0.iter().all(|b| *b != 0))
    }
    /// Lane-wise not.
    #[inline(always)]
    pub fn not(self) -> M<N> {
        simd_or!(not(self), M(self.0.map(|b| !b)))
    }
    /// Lane-wise and.
    #[inline(always)]
    pub fn and(self, o: M<N>) -> M<N> {
        simd_or!(and(self, o), {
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
pub struct U<const N: usize>([u32; N]);

impl<const N: usize> U<N> {
    /// The lanes.
    #[inline(always)]
    pub fn to_array(self) -> [u32; N] {
        self.0
    }
    /// `self & m` per lane.
    #[inline(always)]
    pub fn and(self, m: u32) -> U<N> {
        simd_or!(uand(self, m), U(self.0.map(|x| x & m)))
    }
    /// `self == o` per lane.
    #[inline(always)]
    pub fn eq(self, o: U<N>) -> M<N> {
        simd_or!(ueq(self, o), M::from_fn(|l| self.0[l] == o.0[l]))
    }
    /// `self > o` per lane, unsigned.
    #[inline(always)]
    pub fn gt(self, o: U<N>) -> M<N> {
        simd_or!(ugt(self, o), M::from_fn(|l| self.0[l] > o.0[l]))
    }
    /// `self − o` per lane, wrapping.
    #[inline(always)]
    pub fn wrapping_sub(self, o: U<N>) -> U<N> {
        simd_or!(usub(self, o), U(std::array::from_fn(|l| self.0[l].wrapping_sub(o.0[l]))))
    }
    /// `self >> 1` per lane (logical).
    #[inline(always)]
    pub fn shr1(self) -> U<N> {
        simd_or!(ushr1(self), U(self.0.map(|x| x >> 1)))
    }
    /// The floats of these bits (`f32::from_bits`).
    #[inline(always)]
    pub fn to_float(self) -> V<N> {
        V(self.0.map(f32::from_bits))
    }
}

impl<const N: usize> V<N> {
    /// The bits of each lane (`f32::to_bits`).
    #[inline(always)]
    pub fn to_bits(self) -> U<N> {
        U(self.0.map(f32::to_bits))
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
        if !A::FUSED {
            // Multiply, round, add, round: the lane-wise ops at every width.
            return a * b + c;
        }
        simd_or!(fma(a, b, c), {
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
        simd_or!(min(o, self), self.zip(o, |a, b| if b < a { b } else { a }))
    }
    /// WGSL `max` on non-NaN inputs.
    #[inline(always)]
    pub fn max(self, o: V<N>) -> V<N> {
        simd_or!(max(o, self), self.zip(o, |a, b| if b > a { b } else { a }))
    }
    /// `|x|` per lane.
    #[inline(always)]
    pub fn abs(self) -> V<N> {
        simd_or!(abs(self), self.map(f32::abs))
    }
    /// `self · (±1)`, the sign of `s` per lane (its sign bit XORed in):
    /// exactly what `self * clamp(s·c, −1, 1)` gives where the clamp binds.
    #[inline(always)]
    pub fn signed_by(self, s: V<N>) -> V<N> {
        simd_or!(signed_by(self, s), self.zip(s, |a, b| f32::from_bits(a.to_bits() ^ (b.to_bits() & 0x8000_0000))))
    }
    /// `floor(x)` per lane.
    #[inline(always)]
    pub fn floor(self) -> V<N> {
        simd_or!(floor(self), self.map(f32::floor))
    }
    /// `self > o` per lane.
    #[inline(always)]
    pub fn gt(self, o: V<N>) -> M<N> {
        simd_or!(gt(self, o), M::from_fn(|l| self.0[l] > o.0[l]))
    }
    /// `self ≥ o` per lane.
    #[inline(always)]
    pub fn ge(self, o: V<N>) -> M<N> {
        simd_or!(ge(self, o), M::from_fn(|l| self.0[l] >= o.0[l]))
    }
    /// `self < o` per lane.
    #[inline(always)]
    pub fn lt(self, o: V<N>) -> M<N> {
        o.gt(self)
    }
    /// WGSL `select(f, t, m)`: `t` where `m`, else `f`.
    #[inline(always)]
    pub fn select(f: V<N>, t: V<N>, m: M<N>) -> V<N> {
        simd_or!(select(f, t, m), {
            let mut r = [0.0; N];
            for l in 0..N {
                r[l] = if m.0[l] != 0 { t.0[l] } else { f.0[l] };
            }
            V(r)
        })
    }
}

#[cfg(target_arch = "x86_64")]
mod x16;
#[cfg(target_arch = "x86_64")]
mod x8;

#[cfg(test)]
mod tests {
    use super::*;

    /// Signed zeros, ties of `floor`, denormals, extremes and infinities.
    const VALUES: [f32; 16] = [
        0.0,
        -0.0,
        1.5,
        -1.5,
        2.5,
        -2.5,
        1e-40,
        -1e-40,
        f32::MAX,
        f32::MIN_POSITIVE,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.499_999_97,
        -0.499_999_97,
        8_388_609.0,
        -3.0,
    ];

    fn bits<const N: usize>(v: V<N>) -> [u32; N] {
        v.0.map(f32::to_bits)
    }

    /// Every operation of `V<N>` against the scalar rule it stands for, bit
    /// for bit, on every pair of `VALUES` (rotated): the rules the portable
    /// loops spell out, so the intrinsics of `x8`/`x16` are tested where they run.
    fn ops_follow_the_scalar_rules<const N: usize>(simd: Simd<N>) {
        for off in 0..16 / N {
            let a = simd.vector(std::array::from_fn(|l| VALUES[off * N + l]));
            for k in 0..16 {
                let b = simd.vector(std::array::from_fn(|l| VALUES[(off * N + l + k) % 16]));
                let c = simd.vector(std::array::from_fn(|l| VALUES[(off * N + l + 2 * k + 1) % 16]));
                let lane = |f: &dyn Fn(f32, f32, f32) -> f32| -> [u32; N] { std::array::from_fn(|l| f(a.0[l], b.0[l], c.0[l]).to_bits()) };
                assert_eq!(bits(a + b), lane(&|x, y, _| x + y), "add {a:?} {b:?}");
                assert_eq!(bits(a - b), lane(&|x, y, _| x - y), "sub");
                assert_eq!(bits(a * b), lane(&|x, y, _| x * y), "mul");
                assert_eq!(bits(V::fma::<Fused>(a, b, c)), lane(&|x, y, z| x.mul_add(y, z)), "fused fma");
                assert_eq!(bits(V::fma::<Unfused>(a, b, c)), lane(&|x, y, z| x * y + z), "unfused fma");
                assert_eq!(bits(a.min(b)), lane(&|x, y, _| if y < x { y } else { x }), "min");
                assert_eq!(bits(a.max(b)), lane(&|x, y, _| if y > x { y } else { x }), "max");
                let gt = a.gt(b);
                let ge = a.ge(b);
                assert_eq!(gt, M::from_fn(|l| a.0[l] > b.0[l]), "gt");
                assert_eq!(ge, M::from_fn(|l| a.0[l] >= b.0[l]), "ge");
                assert_eq!(
                    bits(V::select(b, c, gt)),
                    std::array::from_fn(|l| if gt.lane(l) { c.0[l] } else { b.0[l] }.to_bits()),
                    "select"
                );
                assert_eq!(gt.not(), M::from_fn(|l| !gt.lane(l)), "not");
                assert_eq!(gt.and(ge), M::from_fn(|l| gt.lane(l) && ge.lane(l)), "and");
                assert_eq!(gt.any(), (0..N).any(|l| gt.lane(l)), "any");
                assert_eq!(ge.all(), (0..N).all(|l| ge.lane(l)), "all");
                assert_eq!(
                    a.to_bits().and(0x7F).eq(b.to_bits().and(0x7F)),
                    M::from_fn(|l| a.0[l].to_bits() & 0x7F == b.0[l].to_bits() & 0x7F),
                    "integer and, eq"
                );
                let (ua, ub) = (a.to_bits(), b.to_bits());
                assert_eq!(ua.gt(ub), M::from_fn(|l| ua.0[l] > ub.0[l]), "unsigned gt");
                assert_eq!(ua.wrapping_sub(ub).0, std::array::from_fn(|l| ua.0[l].wrapping_sub(ub.0[l])), "wrapping sub");
            }
            assert_eq!(bits(-a), a.0.map(|x| (-x).to_bits()), "neg");
            assert_eq!(bits(a.abs()), a.0.map(|x| x.abs().to_bits()), "abs");
            let tab: Vec<[f32; 4]> = (0..2 * N + 3).map(|r| std::array::from_fn(|q| VALUES[(r * 4 + q + off) % 16])).collect();
            let at: [usize; N] = std::array::from_fn(|l| (l * 7 + off * 3) % tab.len());
            // SAFETY: every at[l] < tab.len().
            let r = unsafe { simd.rows(&tab, &at) };
            for q in 0..4 {
                assert_eq!(bits(r[q]), std::array::from_fn(|l| tab[at[l]][q].to_bits()), "rows, column {q}");
            }
            let b = simd.vector(std::array::from_fn(|l| VALUES[(off * N + l + 3) % 16]));
            assert_eq!(
                bits(a.signed_by(b)),
                std::array::from_fn(|l| (a.0[l] * if b.0[l].is_sign_negative() { -1.0 } else { 1.0 }).to_bits()),
                "signed by: times ±1"
            );
            assert_eq!(bits(a.floor()), a.0.map(|x| x.floor().to_bits()), "floor");
            assert_eq!(a.to_bits().shr1().0, a.0.map(|x| x.to_bits() >> 1), "shift");
            assert_eq!(bits(a.to_bits().to_float()), bits(a), "bits round trip");
            let nan = simd.splat(f32::NAN);
            assert!(!a.gt(nan).any() && !nan.ge(a).any(), "ordered compares are false on NaN");
        }
    }

    #[test]
    fn every_lane_width_follows_the_scalar_rules() {
        ops_follow_the_scalar_rules(Simd::<1>::SCALAR);
        match Simd::<8>::detect() {
            Some(s) => ops_follow_the_scalar_rules(s),
            None => eprintln!("no AVX2 + FMA here: the 8-lane intrinsics were not run"),
        }
        match Simd::<16>::detect() {
            Some(s) => ops_follow_the_scalar_rules(s),
            None => eprintln!("no AVX-512F here: the 16-lane intrinsics were not run"),
        }
    }

    /// The proof follows the CPU: 8 lanes where it has AVX2 and FMA, 16
    /// where it also has AVX-512F, on x86-64; always elsewhere.
    #[test]
    fn a_token_exists_only_where_the_cpu_has_its_instructions() {
        assert!(Simd::<1>::detect().is_some());
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
            assert_eq!(Simd::<8>::detect().is_some(), avx2);
            assert_eq!(Simd::<16>::detect().is_some(), avx2 && is_x86_feature_detected!("avx512f"));
        }
    }
}
