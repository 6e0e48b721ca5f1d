//! The batched evaluator: shared layouts, CPU-GPU bit equality, thread-count
//! invariance, agreement with the f64 reference, divergence reports.

mod common;
use ecocam::doctor::random_laws;
use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::sim::batch::*;
use ecocam::sim::{simulate, SimOptions};
use std::mem::size_of;

fn batch(m: &Machine, laws: &[ecocam::law::MotionLaw]) -> (BatchMachine, Candidates) {
    let bm = BatchMachine::new(m);
    let mut c = Candidates::default();
    for l in laws {
        c.push(l, m.drive.t_i).unwrap();
    }
    (bm, c)
}

/// Every member of a WGSL struct as naga lays it out: (name, offset, size),
/// and the struct's size.
fn wgsl_layout(module: &naga::Module, layouter: &naga::proc::Layouter, name: &str) -> (Vec<(String, usize, usize)>, usize) {
    let (h, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("WGSL has no struct {name}"));
    let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("{name} is not a struct") };
    let fields = members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize, layouter[m.ty].size as usize)).collect();
    assert_eq!(layouter[h].size, *span);
    (fields, *span as usize)
}

/// Every field of every struct the host shares with the shader (`Params`,
/// `Header`, `Piece`, `Out`, `Loop`, `BusHeader`, `BusOut`, `BusLoop`) has the
/// same name, offset and size on both sides, the WGSL side as naga lays it
/// out; the structs' sizes agree.
#[test]
fn shared_struct_layouts_match_the_shader() {
    let module = naga::front::wgsl::parse_str(concat!(
        include_str!("../shaders/arith.wgsl"),
        include_str!("../shaders/cycle.wgsl"),
        include_str!("../shaders/bus.wgsl")
    ))
    .expect("the shader parses");
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).expect("layout");
    use ecocam::sim::batch::layout::{BusHeader, BusLoop, BusOut};
    #[allow(clippy::type_complexity)]
    let rust: [(&str, &[(&str, usize, usize)], usize); 8] = [
        ("Params", Params::FIELDS, size_of::<Params>()),
        ("Header", Header::FIELDS, size_of::<Header>()),
        ("Piece", Piece::FIELDS, size_of::<Piece>()),
        ("Out", Out::FIELDS, size_of::<Out>()),
        ("Loop", Loop::FIELDS, size_of::<Loop>()),
        ("BusHeader", BusHeader::FIELDS, size_of::<BusHeader>()),
        ("BusOut", BusOut::FIELDS, size_of::<BusOut>()),
        ("BusLoop", BusLoop::FIELDS, size_of::<BusLoop>()),
    ];
    for (name, fields, size) in rust {
        let (wgsl, wsize) = wgsl_layout(&module, &layouter, name);
        let rust: Vec<(String, usize, usize)> = fields.iter().map(|(n, o, s)| (n.to_string(), *o, *s)).collect();
        assert_eq!(rust, wgsl, "struct {name}: Rust fields (name, offset, size) against the shader's");
        assert_eq!(size, wsize, "struct {name}: size");
    }
    assert_eq!(size_of::<Params>() % 16, 0, "storage arrays of Params stride in 16-byte units");
    assert_eq!(Params::FIELDS.len(), 48, "every Params field is listed");
}

/// Function names of a source, in order (`fn name(` or `fn name<`, whatever
/// its visibility: `pub`, `pub(super)`, `pub(crate)`).
fn fn_names(src: &str) -> Vec<String> {
    src.lines()
        .filter_map(|l| {
            let mut t = l.trim_start();
            for vis in ["pub(super) ", "pub(crate) ", "pub "] {
                t = t.strip_prefix(vis).unwrap_or(t);
            }
            let t = t.strip_prefix("fn ")?;
            Some(t.split(['(', '<']).next()?.to_string())
        })
        .collect()
}

/// The body of `fn cycle` in a source: from its signature to the end of the file.
fn cycle_body(src: &str) -> &str {
    let at = src.find("fn cycle").expect("fn cycle");
    &src[at..]
}

/// The named steps of one tick (model §3-7), in the order both kernels call
/// them: the law's sample, the loops, the plant, the bus, the check.
const STEPS: [&str; 10] =
    ["law", "position_loop", "velocity_loop", "current_loop", "plant_step", "inverter_energy", "bus", "diverged", "torque", "accumulate"];

/// Functions of the CPU twins that their shaders do not have, each for a
/// reason: `bus_over` is `bus_cycle`'s loop over traces the caller keeps (the
/// optimiser re-runs the bus on stored traces when one axis changes).
const CPU_ONLY: [&str; 1] = ["bus_over"];

/// Calls of the tick's steps inside `cycle`, in textual order.
fn step_calls(body: &str) -> Vec<&'static str> {
    let mut calls = vec![];
    let b = body.as_bytes();
    for (i, _) in body.char_indices() {
        for s in STEPS {
            let after = &body[i..];
            let starts_word = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_' || b[i - 1] == b'.');
            if starts_word && after.starts_with(s) && (after[s.len()..].starts_with('(') || after[s.len()..].starts_with("::<")) {
                calls.push(s);
            }
        }
    }
    calls
}

/// The CPU kernel and the shader define the same functions in the same
/// order, the tick's named steps among them, and `cycle` calls the steps in
/// the same order on both sides.
#[test]
fn cpu_kernel_mirrors_the_shader_function_for_function() {
    let wgsl_src = include_str!("../shaders/cycle.wgsl");
    let rust_src = include_str!("../src/sim/batch/kernel.rs");
    let wgsl = fn_names(wgsl_src);
    // `default` is the CPU-only table-cell cache's constructor.
    let rust: Vec<String> = fn_names(rust_src).into_iter().filter(|n| n != "default").collect();
    assert_eq!(rust, wgsl, "src/sim/batch/kernel.rs and shaders/cycle.wgsl must have the same functions in the same order");
    assert_eq!(wgsl.last().map(String::as_str), Some("cycle"));
    let at = |n: &str| wgsl.iter().position(|f| f == n).unwrap_or_else(|| panic!("no step {n}"));
    assert!(STEPS.windows(2).all(|w| at(w[0]) < at(w[1])), "the steps are defined in the spec's order: {wgsl:?}");
    let (wc, rc) = (step_calls(cycle_body(wgsl_src)), step_calls(cycle_body(rust_src)));
    let once_at_rest_then_each_tick: Vec<&str> = std::iter::once("law").chain(STEPS).collect();
    assert_eq!(wc, once_at_rest_then_each_tick, "the shader samples the law at rest, then its tick calls each step once, in order");
    assert_eq!(rc, wc, "the CPU kernel's tick calls the steps as the shader's does");
    // The arithmetic helpers, one file on each side.
    let (wa, ra) = (include_str!("../shaders/arith.wgsl"), include_str!("../src/sim/batch/arith.rs"));
    assert_eq!(fn_names(wa), fn_names(ra), "src/sim/batch/arith.rs and shaders/arith.wgsl");
    assert_eq!(fn_names(wa), ["rsqrt_step", "rsqrt", "table_index", "kahan_add"]);
    // The shared bus of several axes: one function, calling the same steps.
    let (wb, rb) = (include_str!("../shaders/bus.wgsl"), include_str!("../src/sim/batch/bus.rs"));
    let rust_bus: Vec<String> = fn_names(rb).into_iter().filter(|n| !CPU_ONLY.contains(&n.as_str())).collect();
    assert_eq!(rust_bus, fn_names(wb), "src/sim/batch/bus.rs and shaders/bus.wgsl, beside the CPU-only {CPU_ONLY:?}");
    assert_eq!(fn_names(wb), ["bus_cycle"]);
    assert!(CPU_ONLY.iter().all(|f| fn_names(rb).iter().any(|n| n == f)), "every CPU-only function exists: {CPU_ONLY:?}");
    let calls = |src: &str| -> Vec<String> {
        ["bus(", "kahan_add("]
            .iter()
            .flat_map(|c| std::iter::repeat_n(c.to_string(), cycle_body_of(src, "bus_cycle").matches(c).count()))
            .collect()
    };
    assert_eq!(calls(wb), calls(rb), "both buses call the kernel's bus and compensated sums alike");
    assert_eq!(calls(wb).len(), 3, "one bus step, two compensated sums a tick");
}

/// The f64 reference is the third column: it defines the tick's named steps
/// (model §3-5) and its `tick` calls them in the kernels' order, then the bus
/// runs each tick as the kernels' `bus`.
#[test]
fn the_f64_reference_names_the_kernels_steps_and_calls_them_in_their_order() {
    let src = include_str!("../src/sim/reference.rs");
    let names = fn_names(src);
    let reference_steps = ["position_loop", "velocity_loop", "current_loop", "plant_step", "inverter_energy", "bus", "diverged"];
    for s in reference_steps {
        assert!(names.iter().any(|n| n == s), "src/sim/reference.rs defines `{s}`: {names:?}");
    }
    let body = cycle_body_of(src, "tick(&mut self, k: usize) -> Result<f64>");
    let tick = &body[..body.find("\n    }\n").expect("tick's end")];
    let order: Vec<&str> = ["position_loop(", "velocity_loop(", "current_loop(", "plant_step(", "inverter_energy(", "diverged("]
        .iter()
        .map(|c| (tick.find(c).unwrap_or_else(|| panic!("tick calls {c}")), *c))
        .collect::<std::collections::BTreeMap<_, _>>()
        .into_values()
        .collect();
    assert_eq!(
        order,
        ["position_loop(", "velocity_loop(", "current_loop(", "plant_step(", "inverter_energy(", "diverged("],
        "the reference's tick, in the kernels' order"
    );
    assert!(cycle_body_of(src, "tick(&mut self, k: usize, e_in").contains("bus(self.e_cap, e_in"), "the bus tick is `bus`");
}

/// The body of `fn name` in a source.
fn cycle_body_of<'a>(src: &'a str, name: &str) -> &'a str {
    &src[src.find(&format!("fn {name}")).expect("fn")..]
}

#[test]
fn cpu_batch_reference_energy_is_the_documented_bits() {
    let m = Machine::reference();
    let law = Profile::reference().build().unwrap();
    let (bm, c) = batch(&m, std::slice::from_ref(&law));
    let o = run_cpu(&bm, &c, ArithMode::default());
    // `ecocam simulate --backend cpu` on the reference case (f32, canonical fused mode).
    assert_eq!(o.out[0].energy.to_bits(), (46.45714569091797_f64 as f32).to_bits(), "{}", o.out[0].energy);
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
            assert!(
                dt < tol_t * r.max_tracking_error_rad || dt < 1e-6,
                "candidate {i}: tracking {} vs {}",
                b.max_tracking_error_rad,
                r.max_tracking_error_rad
            );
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
            let terms = b.ledger.copper_j.abs()
                + b.ledger.friction_j.abs()
                + b.ledger.brake_j.abs()
                + b.ledger.kinetic_j.abs()
                + b.ledger.potential_j.abs()
                + b.ledger.magnetic_j.abs()
                + b.ledger.capacitor_j.abs();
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
            assert!(
                ((b.peak_torque_nm - r.peak_torque_nm).abs() - 2e-3).max(0.0) < 1e-4 * r.peak_torque_nm,
                "{rpm} rpm: peak torque {} vs {}",
                b.peak_torque_nm,
                r.peak_torque_nm
            );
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
    assert!(e.contains("piecewise polynomials") && e.contains("setting `backend` reference"), "{e}");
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
    for mode in
        [ArithMode::default(), ArithMode { fused_fma: false, flush_denormals: false }, ArithMode { fused_fma: true, flush_denormals: true }]
    {
        let w8 = run_cpu_width(&[&bm], &c, mode, 8);
        for w in [1, 16] {
            let o = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap().install(|| run_cpu_width(&[&bm], &c, mode, w));
            assert_eq!(o.mismatches(&w8), (0, None), "{w} lanes against 8, {mode:?}");
        }
    }
    // The width in force follows the execution settings (`--lanes`).
    use ecocam::sim::{Backend, Evaluator, Execution};
    let one = Execution { lanes: Some(1), ..Execution::on(Backend::Cpu) };
    assert_eq!(Evaluator::open(&one).unwrap().lanes, 1);
    assert_eq!(Evaluator::open(&Execution::on(Backend::Cpu)).unwrap().lanes, best_lanes());
    let four = Execution { lanes: Some(4), ..Execution::on(Backend::Cpu) };
    assert!(Evaluator::open(&four).err().unwrap().to_string().contains("1, 8 or 16"));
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
