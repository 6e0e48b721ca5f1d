//! The CPU-only shortcuts of `deriv` against the arithmetic they stand for.
use super::*;
use crate::machine::Machine;

/// ω at, beside and far from the clamps' bound `b`, of both signs.
fn speeds(b: f32) -> [f32; 12] {
    [b, b.next_up(), b.next_down(), -b, -b.next_up(), -b.next_down(), 10.0, -10.0, 1e-3, -1e-3, 0.0, -0.0]
}

fn derivs<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, tab: &[[f32; 4]], w: [f32; N], clamps: &Clamps<N>) -> Vec<u32> {
    let mut x: S<N> = [simd.splat(0.0); 8];
    (x[TH], x[W], x[ID], x[IQ]) = (simd.splat(0.3), simd.vector(w), simd.splat(0.5), simd.splat(2.0));
    let k = deriv::<A, N>(simd, p, tab, &x, simd.splat(40.0), simd.splat(-25.0), &mut Cell::new(simd), clamps);
    k.iter().flat_map(|v| (0..N).map(|l| v[l].to_bits())).collect()
}

fn shortcut_keeps_bits<A: Arith, const N: usize>(simd: Simd<N>, p: &Params, tab: &[[f32; 4]]) {
    let (fast, slow) = (Clamps::new(simd, p), Clamps::never(simd, p));
    let s = speeds(fast.w_bound[0]);
    // Every speed in every lane, then lanes of one sign, of both signs, and one lane below the bound.
    let mut sets: Vec<[f32; N]> = s.iter().map(|w| [*w; N]).collect();
    sets.push(std::array::from_fn(|l| s[l % 2]));
    sets.push(std::array::from_fn(|l| s[3 + l % 2]));
    sets.push(std::array::from_fn(|l| s[[0, 3, 6, 7][l % 4]]));
    sets.push(std::array::from_fn(|l| if l == N - 1 { s[2] } else { s[6] }));
    for w in sets {
        assert_eq!(derivs::<A, N>(simd, p, tab, w, &fast), derivs::<A, N>(simd, p, tab, w, &slow), "ω = {w:?}, M_g = {}", p.fr_mg);
    }
}

/// The friction shortcut of `deriv` (`Clamps`) gives the bits of the
/// clamps' arithmetic for every ω, in one lane and in eight, both
/// arithmetic modes, with and without the gearbox's Coulomb term.
#[test]
fn the_friction_shortcut_gives_the_bits_of_the_clamps() {
    let bm = BatchMachine::new(&Machine::reference());
    let tab = &bm.table[..];
    for gear in [false, true] {
        let mut p = bm.params;
        if gear {
            (p.fr_mg, p.fr_inv_wepsg) = (0.37, 1.0 / 0.031);
        }
        // The bound is the larger ω_ε: the machine's (0.05 rad/s), not the gearbox's 0.031.
        let (b, eps) = (Clamps::new(Simd::<1>::SCALAR, &p).w_bound[0], 1.0 / p.fr_inv_weps);
        assert!((b / eps - 1.0).abs() < 1e-6, "the bound is ω_ε = {eps}: {b}");
        shortcut_keeps_bits::<super::super::lanes::Fused, 1>(Simd::<1>::SCALAR, &p, tab);
        shortcut_keeps_bits::<super::super::lanes::Unfused, 1>(Simd::<1>::SCALAR, &p, tab);
        if let Some(s8) = Simd::<8>::detect() {
            shortcut_keeps_bits::<super::super::lanes::Fused, 8>(s8, &p, tab);
            shortcut_keeps_bits::<super::super::lanes::Unfused, 8>(s8, &p, tab);
        }
    }
}
