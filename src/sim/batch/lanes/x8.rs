//! `V<8>` and `M<8>` on AVX2 + FMA. Each function is IEEE-identical to the
//! portable loop it replaces (same rounding, same NaN and signed-zero rules).
//! Only for `N == 8`; the generic signatures let the callers stay generic.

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
pub fn signed_by<const N: usize>(a: V<N>, s: V<N>) -> V<N> {
    unsafe { from(_mm256_xor_ps(to(a), _mm256_and_ps(to(s), _mm256_set1_ps(-0.0)))) }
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
#[inline(always)]
fn ufrom<const N: usize>(v: __m256i) -> U<N> {
    let mut r = U([0; N]);
    unsafe { _mm256_storeu_si256(r.0.as_mut_ptr() as *mut __m256i, v) };
    r
}
#[inline(always)]
pub fn ugt<const N: usize>(a: U<N>, b: U<N>) -> M<N> {
    // Unsigned `>` as signed `>` of both with the sign bit flipped.
    unsafe {
        let s = _mm256_set1_epi32(i32::MIN);
        mfrom(_mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_xor_si256(uto(a), s), _mm256_xor_si256(uto(b), s))))
    }
}
#[inline(always)]
pub fn usub<const N: usize>(a: U<N>, b: U<N>) -> U<N> {
    unsafe { ufrom(_mm256_sub_epi32(uto(a), uto(b))) }
}
#[inline(always)]
pub fn ushr1<const N: usize>(a: U<N>) -> U<N> {
    unsafe { ufrom(_mm256_srli_epi32::<1>(uto(a))) }
}

/// `Simd::rows` on 8 lanes: a 128-bit load per row, lanes l and l + 4 in the
/// halves of one register, then the 4 × 4 transpose within each half (16
/// instructions where per-lane loads took ~50 loads and inserts).
///
/// # Safety
/// Every `at[l] < tab.len()`.
#[inline(always)]
pub unsafe fn rows<const N: usize>(tab: &[[f32; 4]], at: &[usize; N]) -> [V<N>; 4] {
    debug_assert!(N == 8);
    let p = tab.as_ptr();
    macro_rules! pair {
        ($a:expr, $b:expr) => {
            // SAFETY: at[l] < tab.len() (the caller's contract): 16 readable bytes each.
            unsafe {
                _mm256_insertf128_ps::<1>(
                    _mm256_castps128_ps256(_mm_loadu_ps(p.add(at[$a]) as *const f32)),
                    _mm_loadu_ps(p.add(at[$b]) as *const f32),
                )
            }
        };
    }
    let (r0, r1, r2, r3) = (pair!(0, 4), pair!(1, 5), pair!(2, 6), pair!(3, 7));
    // SAFETY: AVX as in `bin!`.
    unsafe {
        let (t0, t1) = (_mm256_unpacklo_ps(r0, r1), _mm256_unpacklo_ps(r2, r3));
        let (t2, t3) = (_mm256_unpackhi_ps(r0, r1), _mm256_unpackhi_ps(r2, r3));
        [
            from(_mm256_shuffle_ps::<0x44>(t0, t1)),
            from(_mm256_shuffle_ps::<0xEE>(t0, t1)),
            from(_mm256_shuffle_ps::<0x44>(t2, t3)),
            from(_mm256_shuffle_ps::<0xEE>(t2, t3)),
        ]
    }
}
