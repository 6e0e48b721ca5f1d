//! Classic cam laws: end conditions, exact derivatives, textbook peak values.

use ecocam::law::{ClassicLaw, Profile};

const ALL: [ClassicLaw; 4] = [ClassicLaw::Poly345, ClassicLaw::Cycloidal, ClassicLaw::ModifiedTrapezoid, ClassicLaw::ModifiedSine];

fn peak(law: ClassicLaw, d: usize) -> f64 {
    let s = law.shape();
    (0..=100_000).map(|i| s.eval(i as f64 / 100_000.0)[d].abs()).fold(0.0, f64::max)
}

#[test]
fn every_classic_law_rises_from_rest_to_rest_over_its_stroke() {
    for law in ALL {
        let s = law.shape();
        let a = s.eval(0.0);
        let b = s.eval(1.0);
        assert!(a[0].abs() < 1e-14 && (b[0] - 1.0).abs() < 1e-14, "{law:?} position {a:?} {b:?}");
        for d in 1..3 {
            assert!(a[d].abs() < 1e-12 && b[d].abs() < 1e-12, "{law:?} derivative {d}: {} {}", a[d], b[d]);
        }
    }
}

#[test]
fn derivatives_match_finite_differences() {
    let h = 1e-6;
    for law in ALL {
        let s = law.shape();
        for i in 1..200 {
            let t = i as f64 / 200.0 + 0.00123;
            if t >= 1.0 - h {
                continue;
            }
            let (a, b, c) = (s.eval(t - h), s.eval(t), s.eval(t + h));
            for d in 0..3 {
                let fd = (c[d] - a[d]) / (2.0 * h);
                assert!((fd - b[d + 1]).abs() < 1e-5 * (1.0 + b[d + 1].abs()), "{law:?} d{} at {t}: fd {fd} vs {}", d + 1, b[d + 1]);
            }
        }
    }
}

#[test]
fn textbook_peak_values() {
    // Velocity and acceleration peaks of the normalised laws (cam design tables).
    let cases = [
        (ClassicLaw::Poly345, 1.875, 10.0 / 3f64.sqrt()),
        (ClassicLaw::Cycloidal, 2.0, std::f64::consts::TAU),
        (ClassicLaw::ModifiedTrapezoid, 2.0, 4.888),
        (ClassicLaw::ModifiedSine, 1.76, 5.528),
    ];
    for (law, v, a) in cases {
        assert!((peak(law, 1) - v).abs() < 2e-3 * v, "{law:?} peak velocity {}", peak(law, 1));
        assert!((peak(law, 2) - a).abs() < 2e-3 * a, "{law:?} peak acceleration {}", peak(law, 2));
    }
}

#[test]
fn profile_law_is_periodic_and_continuous() {
    let law = Profile::reference().build().unwrap();
    let n = 7500;
    let mut prev = law.eval(0.0);
    for i in 1..n {
        let k = law.eval(i as f64 / n as f64 * law.period);
        assert!((k.pos - prev.pos).abs() < 1e-3 && (k.vel - prev.vel).abs() < 0.1, "jump at {i}");
        prev = k;
    }
    let end = law.eval(law.period * (1.0 - 1e-12));
    assert!(end.pos.abs() < 1e-9 && end.vel.abs() < 1e-6);
    assert_eq!(law.interval_of(0.0), 0);
    assert_eq!(law.interval_of(0.12), 1); // dwell starts at 360° master = 0.12 s: half-open
    assert_eq!(law.interval_of(0.2499), 2);
}
