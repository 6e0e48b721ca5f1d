//! The gearbox of model §1a in all three backends: exact equivalence with the
//! direct drive it reduces to, the inertia-matching ratio, the ledger, the
//! RMS torque, direct-drive bits unchanged, and CPU/GPU bit equality for
//! batches that mix machines.

mod common;
use ecocam::doctor::random_laws;
use ecocam::law::{MotionLaw, Profile};
use ecocam::machine::{Friction, Gear, Machine, MechTable, Mechanism};
use ecocam::sim::batch::{run_cpu, run_cpu_on, ArithMode, BatchMachine, Candidates};
use ecocam::sim::{simulate, SimOptions, SimResult};

fn run(m: &Machine, law: &MotionLaw) -> SimResult {
    simulate(m, law, &SimOptions::default()).expect("simulation runs")
}

/// A mechanism of constant inertia `j` without gravity, with friction `b`, `mc`, `w_eps`.
fn table_machine(j: f64, b: f64, mc: f64, w_eps: f64) -> Machine {
    let mut m = Machine::reference();
    m.mechanism = Mechanism::Table(MechTable::new(vec![j; 64], vec![0.0; 64], vec![0.0; 64]));
    m.friction = Friction { b, mc, w_eps };
    m
}

fn geared(mut m: Machine, ratio: f64) -> Machine {
    m.gear = Gear { ratio, ..Gear::direct() };
    m
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// A table mechanism behind ratio i, with load inertia i²J, friction i²b and
/// i·M_c, smoothing ω_ε/i and every stroke divided by i, is the direct drive
/// of J, b, M_c, ω_ε with the full strokes.
#[test]
fn a_gearbox_with_scaled_load_is_the_equivalent_direct_drive() {
    let (j, b, mc, we) = (0.04, 0.02, 0.3, 0.05);
    let direct = table_machine(j, b, mc, we);
    let law = Profile::reference().build().unwrap();
    let d = run(&direct, &law);
    for i in [2.5, 7.0, 0.4] {
        let m = geared(table_machine(i * i * j, i * i * b, i * mc, we / i), i);
        let law_i = Profile::reference().with_stroke(100.0 / i).unwrap().build().unwrap();
        let g = run(&m, &law_i);
        assert!(rel(g.energy_j, d.energy_j) < 1e-9, "i = {i}: {} vs {} J", g.energy_j, d.energy_j);
        assert!(rel(g.ledger.copper_j, d.ledger.copper_j) < 1e-9, "i = {i}: copper");
        assert!(rel(g.ledger.friction_j, d.ledger.friction_j) < 1e-9, "i = {i}: friction");
        assert!(rel(g.peak_torque_nm, d.peak_torque_nm) < 1e-9, "i = {i}: peak torque");
        assert!(
            rel(g.max_tracking_error_rad, d.max_tracking_error_rad / i) < 1e-9,
            "i = {i}: tracking {} vs {}/i",
            g.max_tracking_error_rad,
            d.max_tracking_error_rad
        );
        assert!(rel(g.rms_torque_nm, d.rms_torque_nm) < 1e-9, "i = {i}: RMS torque");
        // The f32 batch on the geared machine: the same cycle to f32 accuracy.
        let bm = BatchMachine::new(&m);
        let mut c = Candidates::default();
        c.push(&law_i, m.drive.t_i).unwrap();
        let o = run_cpu(&bm, &c, ArithMode::default()).result(0, &c).unwrap();
        assert!(rel(o.energy_j, g.energy_j) < 1e-4, "i = {i}: batch {} vs {} J", o.energy_j, g.energy_j);
        assert!(rel(o.max_tracking_error_rad, g.max_tracking_error_rad) < 1e-3, "i = {i}: batch tracking");
        assert!(rel(o.rms_torque_nm, g.rms_torque_nm) < 1e-4, "i = {i}: batch RMS torque {} vs {}", o.rms_torque_nm, g.rms_torque_nm);
    }
}

/// For a pure inertia the copper-optimal ratio is the inertia match
/// `i = sqrt(J_L / J_rotor)`: found by a fine ratio sweep, to 1 %.
#[test]
fn the_copper_optimal_ratio_is_the_inertia_match() {
    let (j_l, j_rotor) = (0.05, 0.002);
    let law = Profile::reference().build().unwrap();
    let copper = |i: f64| {
        let mut m = geared(table_machine(j_l, 0.0, 0.0, 1.0), i);
        m.motor.rotor_inertia = j_rotor;
        run(&m, &law).ledger.copper_j
    };
    let ratios: Vec<f64> = (0..=60).map(|k| 4.0 + 0.025 * k as f64).collect();
    let cu: Vec<f64> = ratios.iter().map(|&i| copper(i)).collect();
    let k = (1..cu.len() - 1).min_by(|&a, &b| cu[a].total_cmp(&cu[b])).unwrap();
    assert!(cu[k] < cu[0] && cu[k] < cu[cu.len() - 1], "a minimum inside the sweep: {cu:?}");
    // The parabola through the three points around the grid minimum.
    let (a, b, c) = (cu[k - 1], cu[k], cu[k + 1]);
    let best = ratios[k] + 0.025 * 0.5 * (a - c) / (a - 2.0 * b + c);
    let matched = (j_l / j_rotor).sqrt();
    assert!(rel(best, matched) < 0.01, "copper-optimal ratio {best:.4}, inertia match {matched:.4}");
    // And the match is worth having: 30 % off it costs copper.
    assert!(copper(matched * 1.3) > 1.02 * cu[k] && copper(matched / 1.3) > 1.02 * cu[k]);
}

/// Gearbox losses go to the friction entry of the ledger, which still closes:
/// the entry grows by the gearbox's own loss work ∫(b_g ω_m + M_g clamp) ω_m dt.
#[test]
fn gearbox_losses_are_friction_and_the_ledger_closes() {
    let law = Profile::reference().build().unwrap();
    let i = 4.0;
    let mut lossless = geared(Machine::reference(), i);
    lossless.gear.inertia = 1e-3;
    lossless.motor.rotor_inertia = 5e-4;
    let mut lossy = lossless.clone();
    lossy.gear.friction = Friction { b: 2e-3, mc: 0.15, w_eps: 0.5 };
    let a = run(&lossless, &law);
    let r = simulate(&lossy, &law, &SimOptions { trace: true }).unwrap();
    for x in [&a, &r] {
        assert!(x.ledger_residual_j.abs() < 1e-6 * x.energy_j, "ledger residual {} of {} J", x.ledger_residual_j, x.energy_j);
    }
    let t_i = lossy.drive.t_i;
    let gear_work: f64 = r
        .trace
        .as_ref()
        .unwrap()
        .iter()
        .map(|row| {
            let w_m = i * row.omega_rad_s;
            lossy.gear.friction.torque(w_m) * w_m * t_i
        })
        .sum();
    let extra = r.ledger.friction_j - a.ledger.friction_j;
    assert!(gear_work > 0.5, "the losses are not negligible: {gear_work} J");
    assert!(rel(extra, gear_work) < 0.02, "friction entry grew by {extra} J, gearbox loss work {gear_work} J");
    // The mains pay for them, less what the losses save in braking copper.
    assert!(r.energy_j > a.energy_j + 0.3 * gear_work, "mains {} J vs {} J without losses", r.energy_j, a.energy_j);
}

/// No `[gear]` section, or one of ratio 1 without losses: today's bits.
#[test]
fn direct_drive_bits_are_unchanged() {
    let law = Profile::reference().build().unwrap();
    let m = Machine::reference();
    assert_eq!(run(&m, &law).energy_j.to_bits(), 46.45713556891679f64.to_bits());
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/reference/machine.toml")).unwrap();
    let with_gear = format!("{text}\n[gear]\nratio = 1.0\n");
    let src = ecocam::config::Source { file: "gear.toml", text: &with_gear };
    let mg = Machine::from_toml(src, None).unwrap();
    assert_eq!(mg.gear.ratio, 1.0);
    assert_eq!(
        run(&mg, &law).energy_j.to_bits(),
        run(&Machine::from_toml(ecocam::config::Source { file: "m.toml", text: &text }, None).unwrap(), &law).energy_j.to_bits()
    );
    let mut c = Candidates::default();
    c.push(&law, m.drive.t_i).unwrap();
    let o = run_cpu(&BatchMachine::new(&m), &c, ArithMode::default());
    assert_eq!(o.out[0].energy.to_bits(), (46.45714569091797_f64 as f32).to_bits());
    let og = run_cpu(&BatchMachine::new(&mg), &c, ArithMode::default());
    assert_eq!(
        og.out[0],
        run_cpu(
            &BatchMachine::new(&Machine::from_toml(ecocam::config::Source { file: "m.toml", text: &text }, None).unwrap()),
            &c,
            ArithMode::default()
        )
        .out[0]
    );
}

/// The RMS torque is sqrt(mean M²) over the ticks: for the reference 3-4-5
/// law it lies between the mean |M| bound and the peak, and the f32 batch agrees.
#[test]
fn rms_torque_is_measured_in_every_backend() {
    let m = Machine::reference();
    let law = Profile::reference().build().unwrap();
    let r = simulate(&m, &law, &SimOptions { trace: true }).unwrap();
    let tr = r.trace.as_ref().unwrap();
    let ms = tr.iter().map(|x| x.torque_nm * x.torque_nm).sum::<f64>() / tr.len() as f64;
    assert!(rel(r.rms_torque_nm, ms.sqrt()) < 1e-12, "{} vs {}", r.rms_torque_nm, ms.sqrt());
    assert!(r.rms_torque_nm > 5.0 && r.rms_torque_nm < r.peak_torque_nm, "{} N m", r.rms_torque_nm);
    let mut c = Candidates::default();
    c.push(&law, m.drive.t_i).unwrap();
    let b = run_cpu(&BatchMachine::new(&m), &c, ArithMode::default()).result(0, &c).unwrap();
    assert!(rel(b.rms_torque_nm, r.rms_torque_nm) < 1e-4, "{} vs {}", b.rms_torque_nm, r.rms_torque_nm);
}

/// Machines for the mixed batches: direct drive, a lossy 1.8:1 gearbox with
/// rotor and gearbox inertia, a 0.6:1 step-up. (At 3.7:1 the fastest random
/// laws ask 270 rad/s of the motor, beyond its voltage: the drive then loses
/// the law, and f32 and f64 part ways as for any untracked law.)
fn machines() -> Vec<Machine> {
    let mut a = geared(Machine::reference(), 1.8);
    a.motor.rotor_inertia = 1.2e-3;
    a.gear.inertia = 4e-4;
    a.gear.friction = Friction { b: 1e-3, mc: 0.08, w_eps: 0.3 };
    let mut b = geared(Machine::reference(), 0.6);
    b.mechanism = match &b.mechanism {
        Mechanism::SliderCrank(s) => Mechanism::SliderCrank(ecocam::machine::SliderCrank { j_c: 0.01, ..s.clone() }),
        o => o.clone(),
    };
    vec![Machine::reference(), a, b]
}

/// One batch holding candidates of several machines gives, bit for bit, what
/// each machine's own batch gives: lanes never mix machines, and a lane does
/// not depend on its neighbours.
#[test]
fn a_mixed_machine_batch_equals_the_per_machine_batches() {
    let ms = machines();
    let bms: Vec<BatchMachine> = ms.iter().map(BatchMachine::new).collect();
    let laws = random_laws(40, 3);
    let mut c = Candidates::default();
    for (k, l) in laws.iter().enumerate() {
        c.push_on(l, ms[k % 3].drive.t_i, (k % 3) as u32).unwrap();
    }
    let refs: Vec<&BatchMachine> = bms.iter().collect();
    let mixed = run_cpu_on(&refs, &c, ArithMode::default());
    for (mk, bm) in bms.iter().enumerate() {
        let mut own = Candidates::default();
        let idx: Vec<usize> = (0..laws.len()).filter(|k| k % 3 == mk).collect();
        for &k in &idx {
            own.push(&laws[k], ms[mk].drive.t_i).unwrap();
        }
        let o = run_cpu(bm, &own, ArithMode::default());
        for (j, &k) in idx.iter().enumerate() {
            assert_eq!(o.out[j], mixed.out[k], "machine {mk}, law {k}");
            let (a, b) = (
                &o.intervals[j * o.max_intervals..][..own.intervals[j].len()],
                &mixed.intervals[k * mixed.max_intervals..][..own.intervals[j].len()],
            );
            assert_eq!(a, b, "machine {mk}, law {k}: intervals");
        }
    }
    // Different machines do give different cycles.
    assert_ne!(mixed.out[0].energy, mixed.out[1].energy);
}

/// The f32 batch agrees with the f64 reference on geared machines within the
/// tolerances of `tests/batch.rs` (inside the torque limit: 1e-4 energy).
#[test]
fn f32_batch_agrees_with_the_f64_reference_behind_a_gearbox() {
    let ms = machines();
    for m in &ms[1..] {
        let laws = random_laws(12, 9);
        let bm = BatchMachine::new(m);
        let mut c = Candidates::default();
        for l in &laws {
            c.push(l, m.drive.t_i).unwrap();
        }
        let o = run_cpu(&bm, &c, ArithMode::default());
        for (k, l) in laws.iter().enumerate() {
            let r = match simulate(m, l, &SimOptions::default()) {
                Ok(r) => r,
                Err(_) => {
                    assert!(o.result(k, &c).is_err(), "law {k}: diverged on f64, not in the batch");
                    continue;
                }
            };
            let b = o.result(k, &c).unwrap();
            let tol = if r.peak_torque_nm >= m.motor.m_max { 1e-3 } else { 1e-4 };
            assert!(rel(b.energy_j, r.energy_j) < tol, "ratio {}, law {k}: {} vs {} J", m.gear.ratio, b.energy_j, r.energy_j);
            assert!(rel(b.ledger.friction_j, r.ledger.friction_j) < 10.0 * tol, "ratio {}, law {k}: friction", m.gear.ratio);
            assert!(rel(b.rms_torque_nm, r.rms_torque_nm) < tol, "ratio {}, law {k}: RMS torque", m.gear.ratio);
            assert!(b.ledger_residual_j.abs() < 2e-5 * b.energy_j);
        }
    }
}

/// 96 random laws on the three machines of `machines()`, interleaved.
fn mixed_batch(ms: &[Machine]) -> (Vec<BatchMachine>, Vec<MotionLaw>, Candidates) {
    let bms: Vec<BatchMachine> = ms.iter().map(BatchMachine::new).collect();
    let laws = random_laws(96, 21);
    let mut c = Candidates::default();
    for (k, l) in laws.iter().enumerate() {
        c.push_on(l, ms[(k * 7) % 3].drive.t_i, ((k * 7) % 3) as u32).unwrap();
    }
    (bms, laws, c)
}

/// GPU and CPU give the same bits on a batch of mixed, geared machines.
/// Skips without an adapter unless ECOCAM_REQUIRE_GPU=1 (CI, llvmpipe).
#[test]
fn gpu_and_cpu_agree_bit_for_bit_on_mixed_geared_machines() {
    let Some(mut gpu) = common::gpu_or_skip() else { return };
    let ms = machines();
    let (bms, _, c) = mixed_batch(&ms);
    let refs: Vec<&BatchMachine> = bms.iter().collect();
    let g = gpu.run_on(&refs, &c).unwrap();
    let cpu = run_cpu_on(&refs, &c, gpu.arith);
    assert_eq!(g.mismatches(&cpu), (0, None));
}

/// The ideal-tracking model and its bound see the gearbox too: the scaled
/// geared machine of the first test has the direct drive's ideal energy and bound.
#[test]
fn ideal_model_and_bound_are_those_of_the_equivalent_direct_drive() {
    use ecocam::opt::bound::{ideal_bound, BoundSettings};
    use ecocam::sim::ideal::ideal_energy;
    let (j, b, mc, we) = (0.04, 0.02, 0.3, 0.05);
    let direct = table_machine(j, b, mc, we);
    let d = ideal_energy(&direct, &Profile::reference().build().unwrap());
    let bd = ideal_bound(&direct, &Profile::reference(), direct.motor.m_max, &BoundSettings::default()).unwrap();
    for i in [2.5, 0.4] {
        let m = geared(table_machine(i * i * j, i * i * b, i * mc, we / i), i);
        let p = Profile::reference().with_stroke(100.0 / i).unwrap();
        let g = ideal_energy(&m, &p.build().unwrap());
        assert!(rel(g.energy_j, d.energy_j) < 1e-9 && rel(g.peak_torque_nm, d.peak_torque_nm) < 1e-9, "i = {i}: {g:?} vs {d:?}");
        let bg = ideal_bound(&m, &p, m.motor.m_max, &BoundSettings::default()).unwrap();
        assert!(rel(bg.ideal_bound_j, bd.ideal_bound_j) < 1e-6, "i = {i}: bound {} vs {}", bg.ideal_bound_j, bd.ideal_bound_j);
    }
    // Rotor and gearbox inertia and losses raise the ideal energy of a law.
    let mut heavy = geared(table_machine(0.05, 0.0, 0.0, 1.0), 3.0);
    let law = Profile::reference().build().unwrap();
    let e0 = ideal_energy(&heavy, &law).energy_j;
    heavy.motor.rotor_inertia = 2e-3;
    heavy.gear.friction = Friction { b: 1e-3, mc: 0.1, w_eps: 0.5 };
    let e1 = ideal_energy(&heavy, &law);
    assert!(e1.energy_j > e0 && e1.friction_j > 0.0, "{e0} → {e1:?}");
}

/// A rated torque below the 3-4-5 law's RMS torque is a limit the optimum
/// meets (or names): the thermal check of `optimize`.
#[test]
fn optimize_holds_the_rated_torque_as_an_rms_limit() {
    use ecocam::law::SplineDegree;
    use ecocam::opt::run::{optimize, OptOptions};
    let mut m = Machine::reference();
    let p = Profile::reference();
    let base = run(&m, &p.build().unwrap());
    m.motor.rated_torque = Some(0.93 * base.rms_torque_nm);
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.settings.cmaes.budget = 640;
    o.exec.backend = ecocam::sim::Backend::Cpu;
    let r = optimize(&m, &p, &o, &mut ecocam::observe::Quiet).unwrap();
    let rated = m.motor.rated_torque.unwrap();
    if r.feasible {
        assert!(r.rms_torque_nm <= rated * (1.0 + 1e-6), "RMS {} N m above the rating {rated}", r.rms_torque_nm);
    } else {
        assert!(r.violated.as_deref().unwrap_or("").contains("RMS torque"), "{:?}", r.violated);
    }
    // And an impossible rating is never reported feasible.
    m.motor.rated_torque = Some(1.0);
    let r = optimize(&m, &p, &o, &mut ecocam::observe::Quiet).unwrap();
    assert!(!r.feasible && r.violated.as_deref().unwrap_or("").contains("RMS torque <= rated torque 1 N m"), "{:?}", r.violated);
}

/// Double-buffered chunks (`Gpu::chunk`) give the bits of one batch call on
/// mixed machines; the evaluator's streamed chunks give the CPU's results
/// with each failure in its place (a law the kernels refuse, one that
/// diverges) and no fallback taken. Skips without an adapter unless
/// ECOCAM_REQUIRE_GPU=1 (CI, llvmpipe).
#[test]
fn gpu_chunks_in_flight_two_at_a_time_give_the_bits_of_one_call() {
    use ecocam::law::LawSpec;
    use ecocam::sim::{Backend, Evaluator};
    let Some(mut gpu) = common::gpu_or_skip() else { return };
    let ms = machines();
    let (bms, laws, c) = mixed_batch(&ms);
    let refs: Vec<&BatchMachine> = bms.iter().collect();
    assert_eq!(gpu.chunk_len(96), 96, "the default keeps an optimisation's batch in one chunk");
    let one = gpu.run_on(&refs, &c).unwrap();
    gpu.chunk = 7;
    assert_eq!(gpu.chunk_len(96), 7);
    let chunked = gpu.run_on(&refs, &c).unwrap();
    assert_eq!(chunked.max_intervals, one.max_intervals);
    assert_eq!(chunked.mismatches(&one), (0, None));
    assert_eq!(chunked.out.len(), 96);

    let mut ev = Evaluator::new(Backend::Gpu).unwrap();
    ev.set_gpu_chunk(5);
    let mut cpu = Evaluator::new(Backend::Cpu).unwrap();
    cpu.cpu_mode = ev.cpu_mode;
    let refused = Profile::reference().with_law(&LawSpec::parse("cycloidal").unwrap()).build().unwrap();
    // An unstable plant (the inductances of tests/batch.rs) diverges.
    let mut unstable = Machine::reference();
    unstable.motor.ld = 1e-6;
    unstable.motor.lq = 1e-6;
    let (mut ms, mut bms) = (ms, bms);
    bms.push(BatchMachine::new(&unstable));
    ms.push(unstable);
    let mut list: Vec<(usize, &MotionLaw)> = laws[..23].iter().enumerate().map(|(k, l)| (k % 3, l)).collect();
    list.insert(6, (0, &refused));
    list.insert(13, (3, &laws[3]));
    let on: Vec<(&Machine, Option<&BatchMachine>)> = ms.iter().zip(&bms).map(|(m, b)| (m, Some(b))).collect();
    let g = ev.evaluate_on(&on, &list);
    let cp = cpu.evaluate_on(&on, &list);
    let n = ev.take_notices();
    assert!(n.is_empty(), "the GPU fell back: {n:?}");
    assert_eq!(ev.active(), "gpu");
    assert_eq!(g.len(), list.len());
    for (k, (a, b)) in g.iter().zip(&cp).enumerate() {
        match (a, b) {
            (Ok(a), Ok(b)) => assert_eq!(
                (a.energy_j.to_bits(), a.peak_torque_nm.to_bits(), &a.intervals),
                (b.energy_j.to_bits(), b.peak_torque_nm.to_bits(), &b.intervals),
                "law {k}"
            ),
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "law {k}"),
            _ => panic!("law {k}: GPU {:?}, CPU {:?}", a.as_ref().map(|r| r.energy_j), b.as_ref().map(|r| r.energy_j)),
        }
    }
    assert!(g[6].as_ref().unwrap_err().to_string().contains("piecewise polynomials"));
    let e = g[13].as_ref().unwrap_err().to_string();
    assert!(e.contains("candidate 12:"), "the divergence names its place in the whole batch: {e}");
    assert!(ev.evaluate_on(&on, &[]).is_empty());
}
