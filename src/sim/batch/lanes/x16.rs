//! `V<16>` and `M<16>` on AVX-512F, the same operations as `x8` on zmm
//! registers; compares give a `__mmask16`, widened to all-ones/zero lanes for
//! `M` (`vpmovm2d`-free: `maskz_mov` of all-ones, AVX-512F only). Each is
//! IEEE-identical to the portable loop (VMINPS/VMAXPS return the second
//! operand on ties and NaN like their AVX forms; `roundscale` 0x09 is floor).
//! Only for `N == 16`, and run only where the runner found AVX-512F and the
//! start-up check passed (`runner::avx512`): this session's CPU had none, so
//! these ran first on the CI's and users' machines.

use super::{M, U, V};
use std::arch::x86_64::*;

#[inline(always)]
fn to<const N: usize>(v: V<N>) -> __m512 {
    debug_assert!(N == 16);
    // SAFETY: N == 16 (every caller checks), so 64 readable bytes.
    unsafe { _mm512_loadu_ps(v.0.as_ptr()) }
}
#[inline(always)]
fn from<const N: usize>(v: __m512) -> V<N> {
    let mut r = V([0.0; N]);
    // SAFETY: as in `to`.
    unsafe { _mm512_storeu_ps(r.0.as_mut_ptr(), v) };
    r
}
#[inline(always)]
fn uto<const N: usize>(u: U<N>) -> __m512i {
    // SAFETY: as in `to`.
    unsafe { _mm512_loadu_si512(u.0.as_ptr() as *const __m512i) }
}
#[inline(always)]
fn ufrom<const N: usize>(v: __m512i) -> U<N> {
    let mut r = U([0; N]);
    // SAFETY: as in `to`.
    unsafe { _mm512_storeu_si512(r.0.as_mut_ptr() as *mut __m512i, v) };
    r
}
/// The mask register of `m` (a lane is set where it is non-zero).
#[inline(always)]
fn kto<const N: usize>(m: M<N>) -> __mmask16 {
    // SAFETY: as in `to`.
    unsafe {
        let v = _mm512_loadu_si512(m.0.as_ptr() as *const __m512i);
        _mm512_test_epi32_mask(v, v)
    }
}
/// All-ones lanes where `k` is set, zero elsewhere.
#[inline(always)]
fn kfrom<const N: usize>(k: __mmask16) -> M<N> {
    let mut r = M([0; N]);
    // SAFETY: as in `to`.
    unsafe { _mm512_storeu_si512(r.0.as_mut_ptr() as *mut __m512i, _mm512_maskz_mov_epi32(k, _mm512_set1_epi32(-1))) };
    r
}
macro_rules! bin {
    ($f:ident, $i:ident) => {
        #[inline(always)]
        pub fn $f<const N: usize>(a: V<N>, b: V<N>) -> V<N> {
            // SAFETY: the 16-lane kernel runs on AVX-512F CPUs only (runner).
            unsafe { from($i(to(a), to(b))) }
        }
    };
}
bin!(add, _mm512_add_ps);
bin!(sub, _mm512_sub_ps);
bin!(mul, _mm512_mul_ps);
bin!(min, _mm512_min_ps);
bin!(max, _mm512_max_ps);
// SAFETY (all below): as in `bin!`.
#[inline(always)]
pub fn fma<const N: usize>(a: V<N>, b: V<N>, c: V<N>) -> V<N> {
    unsafe { from(_mm512_fmadd_ps(to(a), to(b), to(c))) }
}
#[inline(always)]
fn bits(a: __m512) -> __m512i {
    unsafe { _mm512_castps_si512(a) }
}
#[inline(always)]
fn float(a: __m512i) -> __m512 {
    unsafe { _mm512_castsi512_ps(a) }
}
#[inline(always)]
pub fn neg<const N: usize>(a: V<N>) -> V<N> {
    unsafe { from(float(_mm512_xor_si512(bits(to(a)), _mm512_set1_epi32(i32::MIN)))) }
}
#[inline(always)]
pub fn signed_by<const N: usize>(a: V<N>, s: V<N>) -> V<N> {
    let sign = unsafe { _mm512_and_si512(bits(to(s)), _mm512_set1_epi32(i32::MIN)) };
    unsafe { from(float(_mm512_xor_si512(bits(to(a)), sign))) }
}
#[inline(always)]
pub fn abs<const N: usize>(a: V<N>) -> V<N> {
    unsafe { from(float(_mm512_andnot_si512(_mm512_set1_epi32(i32::MIN), bits(to(a))))) }
}
#[inline(always)]
pub fn floor<const N: usize>(a: V<N>) -> V<N> {
    // imm 0x09: round toward −∞, no precision exception, scale 0.
    unsafe { from(_mm512_roundscale_ps::<0x09>(to(a))) }
}
#[inline(always)]
pub fn gt<const N: usize>(a: V<N>, b: V<N>) -> M<N> {
    unsafe { kfrom(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(to(a), to(b))) }
}
#[inline(always)]
pub fn ge<const N: usize>(a: V<N>, b: V<N>) -> M<N> {
    unsafe { kfrom(_mm512_cmp_ps_mask::<_CMP_GE_OQ>(to(a), to(b))) }
}
#[inline(always)]
pub fn select<const N: usize>(f: V<N>, t: V<N>, m: M<N>) -> V<N> {
    // `mask_blend(k, a, b)` takes `b` where `k` is set.
    unsafe { from(_mm512_mask_blend_ps(kto(m), to(f), to(t))) }
}
#[inline(always)]
pub fn any<const N: usize>(m: M<N>) -> bool {
    kto(m) != 0
}
#[inline(always)]
pub fn all<const N: usize>(m: M<N>) -> bool {
    kto(m) == 0xFFFF
}
#[inline(always)]
fn mto<const N: usize>(m: M<N>) -> __m512i {
    uto(U(m.0))
}
#[inline(always)]
fn mfrom<const N: usize>(v: __m512i) -> M<N> {
    M(ufrom::<N>(v).0)
}
#[inline(always)]
pub fn not<const N: usize>(m: M<N>) -> M<N> {
    unsafe { mfrom(_mm512_xor_si512(mto(m), _mm512_set1_epi32(-1))) }
}
#[inline(always)]
pub fn and<const N: usize>(a: M<N>, b: M<N>) -> M<N> {
    unsafe { mfrom(_mm512_and_si512(mto(a), mto(b))) }
}
#[inline(always)]
pub fn uand<const N: usize>(a: U<N>, m: u32) -> U<N> {
    unsafe { ufrom(_mm512_and_si512(uto(a), _mm512_set1_epi32(m as i32))) }
}
#[inline(always)]
pub fn ueq<const N: usize>(a: U<N>, b: U<N>) -> M<N> {
    unsafe { kfrom(_mm512_cmpeq_epi32_mask(uto(a), uto(b))) }
}
#[inline(always)]
pub fn ugt<const N: usize>(a: U<N>, b: U<N>) -> M<N> {
    unsafe { kfrom(_mm512_cmpgt_epu32_mask(uto(a), uto(b))) }
}
#[inline(always)]
pub fn usub<const N: usize>(a: U<N>, b: U<N>) -> U<N> {
    unsafe { ufrom(_mm512_sub_epi32(uto(a), uto(b))) }
}
#[inline(always)]
pub fn ushr1<const N: usize>(a: U<N>) -> U<N> {
    unsafe { ufrom(_mm512_srli_epi32::<1>(uto(a))) }
}

/// `Simd::rows` on 16 lanes: per-lane loads (no AVX-512 machine was at hand
/// to measure a transpose on).
///
/// # Safety
/// Every `at[l] < tab.len()`.
#[inline(always)]
pub unsafe fn rows<const N: usize>(tab: &[[f32; 4]], at: &[usize; N]) -> [V<N>; 4] {
    // SAFETY: the caller's contract.
    unsafe { super::rows_portable(tab, at) }
}
