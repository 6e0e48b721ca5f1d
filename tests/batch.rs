//! The batched evaluator: shared layouts, CPU-GPU bit equality, thread-count
//! invariance, agreement with the f64 reference, divergence reports.

mod common;
use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::doctor::random_laws;
use ecocam::sim::batch::*;
use ecocam::sim::{simulate, SimOptions};
use std::mem::{offset_of, size_of};

fn batch(m: &Machine, laws: &[ecocam::law::MotionLaw]) -> (BatchMachine, Candidates) {
    let bm = BatchMachine::new(m);
    let mut c = Candidates::default();
    for l in laws {
        c.push(l, m.drive.t_i).unwrap();
    }
    (bm, c)
}

/// Field names of a WGSL struct, in order.
fn wgsl_fields(src: &str, name: &str) -> Vec<String> {
    let start = src.find(&format!("struct {name} {{")).unwrap_or_else(|| panic!("struct {name}"));
    let body = &src[start..src[start..].find('}').unwrap() + start];
    let body = &body[body.find('{').unwrap() + 1..];
    // Fields are `name: type`; a comma inside `array<f32, 6>` starts no field.
    body.split(',').filter(|f| f.contains(':')).filter_map(|f| f.split(':').next()).map(|s| s.trim().to_string()).collect()
}

#[test]
fn shared_struct_layouts_match_the_shader() {
    let src = include_str!("../shaders/cycle.wgsl");
    assert_eq!(size_of::<Params>(), 192);
    assert_eq!(size_of::<Params>() % 16, 0, "uniform buffers bind in 16-byte units");
    assert_eq!(size_of::<Header>(), 32);
    assert_eq!(size_of::<Piece>(), 32);
    assert_eq!(size_of::<Out>(), 64);
    let params = wgsl_fields(src, "Params");
    assert_eq!(params.len(), 48);
    // Every Rust field sits at 4 × its index in the WGSL struct.
    let rust = [
        ("tab_n", offset_of!(Params, tab_n)),
        ("tab_scale", offset_of!(Params, tab_scale)),
        ("k_lambda", offset_of!(Params, k_lambda)),
        ("p_lq", offset_of!(Params, p_lq)),
        ("k15r", offset_of!(Params, k15r)),
        ("i_lim2", offset_of!(Params, i_lim2)),
        ("t_i", offset_of!(Params, t_i)),
        ("h_sixth", offset_of!(Params, h_sixth)),
        ("v_lim2", offset_of!(Params, v_lim2)),
        ("e_max", offset_of!(Params, e_max)),
        ("warmup", offset_of!(Params, warmup)),
        ("n_candidates", offset_of!(Params, n_candidates)),
        ("max_intervals", offset_of!(Params, max_intervals)),
        ("slice", offset_of!(Params, slice)),
        ("tab_base", offset_of!(Params, tab_base)),
        ("ratio", offset_of!(Params, ratio)),
        ("inv_ratio", offset_of!(Params, inv_ratio)),
        ("fr_mg", offset_of!(Params, fr_mg)),
        ("fr_inv_wepsg", offset_of!(Params, fr_inv_wepsg)),
    ];
    for (name, off) in rust {
        let i = params.iter().position(|f| f == name).unwrap_or_else(|| panic!("WGSL Params lacks {name}"));
        assert_eq!(4 * i, off, "Params.{name}");
    }
    let header = wgsl_fields(src, "Header");
    assert_eq!(header, ["first_piece", "n_pieces", "n_ticks", "machine", "period", "inv_period", "advance", "inv_2n"]);
    assert_eq!(offset_of!(Header, period), 16);
    assert_eq!(offset_of!(Header, advance), 24);
    assert_eq!(wgsl_fields(src, "Piece"), ["c", "t_start", "inv_h"]);
    assert_eq!(offset_of!(Piece, t_start), 24);
    let out = wgsl_fields(src, "Out");
    assert_eq!(&out[..14], ["status", "tick", "energy", "peak_torque", "max_track", "rms_current", "copper", "friction", "brake", "kinetic", "potential", "magnetic", "capacitor", "rms_torque"]);
    assert_eq!(offset_of!(Out, rms_torque), 52);
    assert_eq!(offset_of!(Out, energy), 8);
    assert_eq!(offset_of!(Out, capacitor), 48);
    // The dispatch-to-dispatch state: the host sizes its buffer from the Rust twin.
    assert_eq!(size_of::<Loop>(), 152);
    let lp = wgsl_fields(src, "Loop");
    assert_eq!(lp.len(), 38);
    for (name, off) in [("th", offset_of!(Loop, th)), ("i2", offset_of!(Loop, i2)), ("start_kin", offset_of!(Loop, start_kin)), ("start_cap", offset_of!(Loop, start_cap)), ("t2", offset_of!(Loop, t2)), ("c_th", offset_of!(Loop, c_th)), ("c_t2", offset_of!(Loop, c_t2)), ("k_next", offset_of!(Loop, k_next)), ("tick_out", offset_of!(Loop, tick_out))] {
        let i = lp.iter().position(|f| f == name).unwrap_or_else(|| panic!("WGSL Loop lacks {name}"));
        assert_eq!(4 * i, off, "Loop.{name}");
    }
}

/// Function names of a source, in order (`fn name(` or `fn name<`).
fn fn_names(src: &str) -> Vec<String> {
    src.lines()
        .filter_map(|l| {
            let t = l.trim_start();
            let t = t.strip_prefix("pub(super) ").unwrap_or(t);
            let t = t.strip_prefix("fn ")?;
            Some(t.split(|c: char| c == '(' || c == '<').next()?.to_string())
        })
        .collect()
}

#[test]
fn cpu_kernel_mirrors_the_shader_function_for_function() {
    let wgsl = fn_names(include_str!("../shaders/cycle.wgsl"));
    // `default` is the CPU-only table-cell cache's constructor.
    let rust: Vec<String> = fn_names(include_str!("../src/sim/batch/kernel.rs")).into_iter().filter(|n| n != "default").collect();
    assert_eq!(rust, wgsl, "src/sim/batch/kernel.rs and shaders/cycle.wgsl must have the same functions in the same order");
    assert_eq!(wgsl.last().map(String::as_str), Some("cycle"));
}

#[test]
fn cpu_batch_reference_energy_is_the_documented_bits() {
    let m = Machine::reference();
    let law = Profile::reference().build().unwrap();
    let (bm, c) = batch(&m, std::slice::from_ref(&law));
    let o = run_cpu(&bm, &c, ArithMode::default());
    // `ecocam simulate --backend cpu` on the reference case (f32, canonical fused mode).
    assert_eq!(o.out[0].energy.to_bits(), 46.45714569091797f32.to_bits(), "{}", o.out[0].energy);
}

/// f32 batch against the f64 reference. Tolerances: candidates inside the
/// torque limit 1e-4 (energy, peak torque, RMS current) and 1e-3 or 1e-6 rad
/// (tracking); candidates that drive the velocity loop into its current limit
/// switch on a threshold, where one rounding can flip a tick's decision, so
/// they get 1e-3 and 1e-2. Per-interval maxima: a tick within f32 rounding of a
/// knot may fall on either side, so 98 % of them to 1e-4, all to 1e-2.
/// Torques also get an absolute floor: the position loop turns one f32 ulp of
/// θ (2.4e-7 rad near 1 rad) into K_P^p K_P^v k_T ulp ≈ 6e-4 N m of current
/// reference, so a peak torque cannot agree better than about 1e-3 N m.
#[test]
fn f32_batch_agrees_with_the_f64_reference() {
    let m = Machine::reference();
    let laws = random_laws(48, 7);
    let (bm, c) = batch(&m, &laws);
    let reference: Vec<_> = laws.iter().map(|l| simulate(&m, l, &SimOptions::default()).unwrap()).collect();
    let saturated = |r: &ecocam::sim::SimResult| r.peak_torque_nm >= m.motor.m_max;
    let n_sat = reference.iter().filter(|r| saturated(r)).count();
    assert!(n_sat > 0 && n_sat < laws.len(), "both kinds of candidate are covered ({n_sat} saturated)");
    for mode in [ArithMode::default(), ArithMode { fused_fma: false, flush_denormals: false }] {
        let out = run_cpu(&bm, &c, mode);
        let (mut worst, mut worst_sat) = ([0.0f64; 3], [0.0f64; 3]);
        let (mut iv_total, mut iv_loose) = (0, 0);
        for (i, r) in reference.iter().enumerate() {
            let b = out.result(i, &c).unwrap();
            let sat = saturated(r);
            let (tol, tol_t) = if sat { (1e-3, 1e-2) } else { (1e-4, 1e-3) };
            let de = (b.energy_j - r.energy_j).abs() / r.energy_j;
            const TORQUE_FLOOR: f64 = 2e-3;
            let dp = ((b.peak_torque_nm - r.peak_torque_nm).abs() - TORQUE_FLOOR).max(0.0) / r.peak_torque_nm;
            let dt = (b.max_tracking_error_rad - r.max_tracking_error_rad).abs();
            assert!(de < tol, "candidate {i}: energy {} vs {}", b.energy_j, r.energy_j);
            assert!(dp < tol, "candidate {i}: peak torque {} vs {}", b.peak_torque_nm, r.peak_torque_nm);
            assert!(dt < tol_t * r.max_tracking_error_rad || dt < 1e-6, "candidate {i}: tracking {} vs {}", b.max_tracking_error_rad, r.max_tracking_error_rad);
            assert!((b.rms_current_a - r.rms_current_a).abs() < tol * r.rms_current_a);
            // The ledger closes in f32 too, to f32 summation error.
            assert!(b.ledger_residual_j.abs() < 2e-5 * b.energy_j, "candidate {i}: residual {}", b.ledger_residual_j);
            for (x, y) in b.intervals.iter().zip(&r.intervals) {
                let d = ((x.peak_torque_nm - y.peak_torque_nm).abs() - TORQUE_FLOOR).max(0.0) / r.peak_torque_nm;
                assert!(d < 1e-2, "candidate {i} interval {}/{}: {} vs {}", x.segment, x.index, x.peak_torque_nm, y.peak_torque_nm);
                iv_total += 1;
                iv_loose += (d > 1e-4) as usize;
            }
            let w = if sat { &mut worst_sat } else { &mut worst };
            w[0] = w[0].max(de);
            w[1] = w[1].max(dp);
            w[2] = w[2].max(dt / r.max_tracking_error_rad);
        }
        assert!(iv_loose * 50 <= iv_total, "{iv_loose} of {iv_total} interval maxima beyond 1e-4");
        eprintln!(
            "{mode:?}: max relative difference vs f64 (energy, peak torque, tracking): inside the torque limit {:.1e} {:.1e} {:.1e}, saturated {:.1e} {:.1e} {:.1e}; interval maxima beyond 1e-4: {iv_loose}/{iv_total}",
            worst[0], worst[1], worst[2], worst_sat[0], worst_sat[1], worst_sat[2]
        );
    }
}

/// Slow master speeds: long cycles (66 667 to 2 000 000 ticks) of sub-step
/// increments far below the states' own ulp. The kernel adds θ's and ω's
/// increments and the cycle's sums with compensated summation; plain f32 was
/// off by −0.28 % in energy at 10 rpm and −0.53 % at 1 rpm, with a ledger
/// residual of 1.4e-3 of its terms at 10 rpm (measured).
#[test]
fn f32_batch_holds_its_accuracy_at_slow_master_speeds() {
    let m = Machine::reference();
    for rpm in [30.0, 10.0, 1.0] {
        let law = Profile::reference().with_rpm(rpm).unwrap().build().unwrap();
        let r = simulate(&m, &law, &SimOptions::default()).unwrap();
        let (bm, c) = batch(&m, std::slice::from_ref(&law));
        for mode in [ArithMode::default(), ArithMode { fused_fma: false, flush_denormals: false }] {
            let b = run_cpu(&bm, &c, mode).result(0, &c).unwrap();
            let rel = |x: f64, y: f64| (x - y).abs() / y.abs();
            let terms = b.ledger.copper_j.abs() + b.ledger.friction_j.abs() + b.ledger.brake_j.abs() + b.ledger.kinetic_j.abs() + b.ledger.potential_j.abs() + b.ledger.magnetic_j.abs() + b.ledger.capacitor_j.abs();
            eprintln!(
                "{rpm} rpm {mode:?}: energy {:.1e}, copper {:.1e}, peak torque {:.1e}, tracking {:.1e}, RMS current {:.1e}, ledger residual {:.1e} of its terms",
                rel(b.energy_j, r.energy_j),
                rel(b.ledger.copper_j, r.ledger.copper_j),
                rel(b.peak_torque_nm, r.peak_torque_nm),
                rel(b.max_tracking_error_rad, r.max_tracking_error_rad),
                rel(b.rms_current_a, r.rms_current_a),
                b.ledger_residual_j.abs() / terms
            );
            assert!(rel(b.energy_j, r.energy_j) < 2e-5, "{rpm} rpm: energy {} vs {}", b.energy_j, r.energy_j);
            assert!(rel(b.ledger.copper_j, r.ledger.copper_j) < 2e-5, "{rpm} rpm: copper {} vs {}", b.ledger.copper_j, r.ledger.copper_j);
            assert!(rel(b.rms_current_a, r.rms_current_a) < 2e-5, "{rpm} rpm: RMS current {} vs {}", b.rms_current_a, r.rms_current_a);
            // The torque floor of `f32_batch_agrees_with_the_f64_reference` (one
            // f32 ulp of θ is ≈ 6e-4 N m of torque reference): measured 4.8e-4 N m at 30 rpm.
            assert!(((b.peak_torque_nm - r.peak_torque_nm).abs() - 2e-3).max(0.0) < 1e-4 * r.peak_torque_nm, "{rpm} rpm: peak torque {} vs {}", b.peak_torque_nm, r.peak_torque_nm);
            assert!(b.ledger_residual_j.abs() < 2e-5 * terms, "{rpm} rpm: ledger residual {} of {terms} J", b.ledger_residual_j);
        }
    }
}

#[test]
fn cpu_batch_is_identical_for_any_thread_count() {
    let m = Machine::reference();
    let laws = random_laws(67, 11);
    let (bm, c) = batch(&m, &laws);
    for mode in [ArithMode::default(), ArithMode { fused_fma: false, flush_denormals: false }] {
        let runs: Vec<BatchOut> = [1, 2, 7]
            .iter()
            .map(|&t| rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| run_cpu(&bm, &c, mode)))
            .collect();
        assert_eq!(runs[0].mismatches(&runs[1]), (0, None));
        assert_eq!(runs[0].mismatches(&runs[2]), (0, None));
    }
}

#[test]
fn a_candidate_does_not_depend_on_its_batch_neighbours() {
    let m = Machine::reference();
    let laws = random_laws(13, 5);
    let (bm, c) = batch(&m, &laws);
    let all = run_cpu(&bm, &c, ArithMode::default());
    for i in [0, 7, 12] {
        let (_, one) = batch(&m, &laws[i..i + 1]);
        let o = run_cpu(&bm, &one, ArithMode::default());
        assert_eq!(o.out[0], all.out[i], "candidate {i}");
    }
}

#[test]
fn table_grid_is_fine_enough() {
    // Spec §1: doubling the grid changes the cycle energy by < 1e-5 relative.
    let m = Machine::reference();
    let law = Profile::reference().build().unwrap();
    let e = |nodes| {
        let bm = BatchMachine::with_table(&m, nodes);
        let mut c = Candidates::default();
        c.push(&law, m.drive.t_i).unwrap();
        run_cpu(&bm, &c, ArithMode::default()).out[0].energy as f64
    };
    let (a, b) = (e(TABLE_NODES), e(2 * TABLE_NODES));
    assert!((a - b).abs() < 1e-5 * a, "{a} vs {b}");
}

#[test]
fn diverging_candidate_is_reported_and_isolated() {
    let mut m = Machine::reference();
    let laws = random_laws(9, 3);
    let (bm, c) = batch(&m, &laws);
    let good = run_cpu(&bm, &c, ArithMode::default());
    // A stroke far beyond what the motor can follow at 1000 rpm trips the current check? No:
    // the torque limit holds the current; make the plant itself unstable instead.
    m.motor.ld = 1e-6;
    m.motor.lq = 1e-6;
    let bad = BatchMachine::new(&m);
    let o = run_cpu(&bad, &c, ArithMode::default());
    for i in 0..c.len() {
        assert_ne!(o.out[i].status, STATUS_OK);
        let e = o.result(i, &c).unwrap_err().to_string();
        assert!(e.contains(&format!("candidate {i}")) && e.contains("tick"), "{e}");
    }
    assert!(o.out.iter().all(|x| x.energy == 0.0), "a diverged candidate reports no numbers");
    assert!(good.out.iter().all(|x| x.status == STATUS_OK));
}

#[test]
fn non_polynomial_laws_are_refused_by_the_batch() {
    let law = Profile::reference().with_law(&LawSpec::parse("cycloidal").unwrap()).build().unwrap();
    let mut c = Candidates::default();
    let e = c.push(&law, 62.5e-6).unwrap_err().to_string();
    assert!(e.contains("piecewise polynomials") && e.contains("--backend reference"), "{e}");
    assert!(c.is_empty() && c.pieces.is_empty());
}

/// GPU and CPU give the same bits. Skips without an adapter unless
/// ECOCAM_REQUIRE_GPU=1 (CI sets it, with llvmpipe installed).
#[test]
fn gpu_and_cpu_agree_bit_for_bit() {
    let Some(mut gpu) = common::gpu_or_skip() else { return };
    let m = Machine::reference();
    let laws = random_laws(1024, 42);
    let (bm, c) = batch(&m, &laws);
    let g = gpu.run(&bm, &c).unwrap();
    let cpu = run_cpu(&bm, &c, gpu.arith);
    assert_eq!(g.out.len(), 1024);
    let (count, first) = g.mismatches(&cpu);
    if let Some((i, _)) = first {
        eprintln!("gpu {:?}\ncpu {:?}", g.out[i], cpu.out[i]);
    }
    assert_eq!(count, 0, "{count} candidates differ; first: {first:?} on {:?} ({:?})", gpu.info.name, gpu.arith);
    assert!(g.out.iter().all(|o| o.status == STATUS_OK));
    // The second call reuses the buffers and gives the same bits again.
    let again = gpu.run(&bm, &c).unwrap();
    assert_eq!(again.mismatches(&g), (0, None));
}

/// `--lanes 1|8|16`: every lane width gives the same bits, in both arithmetic
/// modes and with denormals flushed, on any thread count.
#[test]
fn every_lane_width_gives_the_same_bits() {
    let m = Machine::reference();
    let laws = random_laws(37, 17);
    let (bm, c) = batch(&m, &laws);
    for mode in [ArithMode::default(), ArithMode { fused_fma: false, flush_denormals: false }, ArithMode { fused_fma: true, flush_denormals: true }] {
        let w8 = run_cpu_width(&[&bm], &c, mode, 8);
        for w in [1, 16] {
            let o = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap().install(|| run_cpu_width(&[&bm], &c, mode, w));
            assert_eq!(o.mismatches(&w8), (0, None), "{w} lanes against 8, {mode:?}");
        }
    }
    // The width in force follows --lanes.
    set_lanes(Some(1)).unwrap();
    assert_eq!(lanes(), 1);
    set_lanes(None).unwrap();
    assert_eq!(lanes(), best_lanes());
    assert!(set_lanes(Some(4)).unwrap_err().to_string().contains("1, 8 or 16"));
}

/// A chunk with few live lanes runs at the narrowest width that holds them
/// (1, 4 or 8 lanes): batches of every size from 1 to 17 give, at widths 8
/// and 16, the bits of the scalar kernel, in both arithmetic modes.
#[test]
fn narrow_tail_chunks_give_the_bits_of_the_scalar_kernel() {
    let m = Machine::reference();
    let laws = random_laws(17, 29);
    for mode in [ArithMode::default(), ArithMode { fused_fma: false, flush_denormals: false }] {
        for n in [1, 2, 3, 4, 5, 7, 8, 9, 12, 17] {
            let (bm, c) = batch(&m, &laws[..n]);
            let scalar = run_cpu_width(&[&bm], &c, mode, 1);
            for w in [8, 16] {
                assert_eq!(run_cpu_width(&[&bm], &c, mode, w).mismatches(&scalar), (0, None), "{n} candidates at {w} lanes, {mode:?}");
            }
        }
    }
}
