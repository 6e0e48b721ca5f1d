//! The optimiser on the reference case: the paper's Table 2 analogue,
//! determinism, gradients, infeasibility, outputs.

use ecocam::law::{Profile, SplineDegree};
use ecocam::machine::Machine;
use ecocam::opt::cam::{CamProblem, CamSpec, Limits};
use ecocam::opt::run::{optimize, OptOptions, OptResult};
use ecocam::opt::Problem;
use ecocam::sim::{Backend, Evaluator};
use nalgebra::DVector;

fn run(o: &OptOptions) -> OptResult {
    optimize(&Machine::reference(), &Profile::reference(), o, &mut ecocam::observe::Quiet).unwrap()
}

#[test]
fn table2_cubic_saves_at_least_31_percent_and_beats_quintic() {
    let base = 46.457;
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    let cubic = run(&o);
    o.problem.degree = SplineDegree::Quintic;
    let quintic = run(&o);
    let saving = |r: &OptResult| 100.0 * (1.0 - r.energy_j / base);
    eprintln!("cubic {:.3} J ({:.2} %), quintic {:.3} J ({:.2} %)", cubic.energy_j, saving(&cubic), quintic.energy_j, saving(&quintic));
    assert!(saving(&cubic) >= 31.0, "cubic saves {:.2} %", saving(&cubic));
    assert!(cubic.energy_j < quintic.energy_j, "smoother laws are less efficient (paper)");
    for r in [&cubic, &quintic] {
        assert!(r.feasible && r.violated.is_none());
        assert!(r.peak_torque_nm <= 118.8);
        assert_eq!(r.points.len(), 2);
        assert_eq!(r.points[0].len(), 13);
        assert!((r.energy_j - r.energy_batch_j).abs() < 1e-4 * r.energy_j, "f32 and f64 agree at the optimum");
    }
    // The main job's Table 2 (README), to the bit (default seed and budget, canonical CPU
    // arithmetic): a refactoring that changes any operation's order shows here.
    assert_eq!(cubic.energy_j.to_bits(), 31.367796923716906f64.to_bits(), "cubic {}", cubic.energy_j);
    assert_eq!(quintic.energy_j.to_bits(), 33.50294391721106f64.to_bits(), "quintic {}", quintic.energy_j);
    assert_eq!(cubic.energy_batch_j.to_bits(), 31.367761611938477f64.to_bits(), "cubic f32 {}", cubic.energy_batch_j);
    assert_eq!(quintic.energy_batch_j.to_bits(), 33.50291061401367f64.to_bits(), "quintic f32 {}", quintic.energy_batch_j);
    // The optimum docs/export.md takes to the drive is this one, to the bit.
    let fixture =
        Profile::from_file(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/reference/optimal-cubic-n12.toml"))).unwrap();
    assert_eq!(fixture, cubic.profile, "sweeps/reference/optimal-cubic-n12.toml is no longer the default optimum: regenerate it");
}

#[test]
fn same_seed_same_bits_on_any_thread_count() {
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.settings.cmaes.budget = 1280;
    o.settings.sqp.max_iter = 3;
    let on = |t: usize, o: &OptOptions| rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| run(o));
    let (a, b) = (on(1, &o), on(2, &o));
    assert_eq!(a.energy_j.to_bits(), b.energy_j.to_bits());
    assert_eq!(a.points, b.points);
    o.settings.seed = 2;
    let c = on(2, &o);
    assert_ne!(a.points, c.points, "another seed explores otherwise");
}

#[test]
fn gpu_and_cpu_backends_give_the_same_optimum() {
    let Ok(gpu) = ecocam::sim::gpu::Gpu::new() else {
        assert!(std::env::var("ECOCAM_REQUIRE_GPU").map_or(true, |v| v != "1"), "ECOCAM_REQUIRE_GPU=1 but no GPU");
        return;
    };
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.settings.cmaes.budget = 640;
    o.settings.sqp.max_iter = 2;
    o.exec.backend = Backend::Gpu;
    let g = run(&o);
    o.exec.backend = Backend::Cpu;
    o.exec.arith = Some(gpu.arith);
    let c = run(&o);
    assert_eq!(g.energy_batch_j.to_bits(), c.energy_batch_j.to_bits());
    assert_eq!(g.points, c.points);
}

#[test]
fn finite_difference_gradient_is_consistent_across_steps() {
    // f32 evaluations carry rounding noise: measure it, then pick steps where
    // noise/h is small against the gradient.
    let m = Machine::reference();
    let lim = Limits { torque_nm: 118.8, tracking_rad: None, rms_current_a: None, rms_torque_nm: None, range_rad: None };
    let p = CamProblem::new(
        &m,
        &Profile::reference(),
        &CamSpec { limits: Some(lim), ..CamSpec::new(SplineDegree::Cubic) },
        std::sync::Arc::new(std::sync::Mutex::new(Evaluator::new(Backend::Cpu).unwrap())),
    )
    .unwrap();
    let n = p.dim();
    let z0 = DVector::from_element(n, 0.0);
    // Noise: second differences along one axis at a tiny spacing, where the
    // smooth part is negligible.
    let pts: Vec<DVector<f64>> = (0..40)
        .map(|k| {
            let mut z = z0.clone();
            z[3] += k as f64 * 1e-7;
            z
        })
        .collect();
    let f: Vec<f64> = p.eval(&pts).into_iter().map(|e| e.unwrap().f).collect();
    let d2: Vec<f64> = f.windows(3).map(|w| (w[0] - 2.0 * w[1] + w[2]) / 2f64.sqrt() / 2f64.sqrt()).collect();
    let noise = (d2.iter().map(|x| x * x).sum::<f64>() / d2.len() as f64).sqrt();
    let grad = |h: f64| -> Vec<f64> {
        let mut pts = vec![];
        for j in 0..n {
            for s in [1.0, -1.0] {
                let mut z = z0.clone();
                z[j] += s * h;
                pts.push(z);
            }
        }
        let e: Vec<f64> = p.eval(&pts).into_iter().map(|e| e.unwrap().f).collect();
        (0..n).map(|j| (e[2 * j] - e[2 * j + 1]) / (2.0 * h)).collect()
    };
    let (g1, g2) = (grad(1e-4), grad(3e-4));
    let gmax = g1.iter().map(|v| v.abs()).fold(0.0, f64::max);
    eprintln!("energy noise {noise:.2e} J; noise/h at h = 1e-4: {:.2e} J/stroke; largest gradient {gmax:.2} J/stroke", noise / 1e-4);
    assert!(noise < 1e-4, "f32 energy noise {noise}");
    assert!(noise / 1e-4 < 1e-2 * gmax, "the step 1e-4 resolves the gradient");
    for j in 0..n {
        assert!((g1[j] - g2[j]).abs() < 2e-2 * gmax, "component {j}: {} vs {}", g1[j], g2[j]);
    }
}

#[test]
fn an_impossible_torque_limit_is_reported_with_the_violated_constraint() {
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.settings.cmaes.budget = 640;
    o.settings.sqp.max_iter = 3;
    o.problem.limits = Some(Limits { torque_nm: 5.0, tracking_rad: None, rms_current_a: None, rms_torque_nm: None, range_rad: None });
    let r = run(&o);
    assert!(!r.feasible);
    let v = r.violated.unwrap();
    assert!(v.contains("peak torque of interval") && v.contains("5 N m"), "{v}");
}

#[test]
fn out_files_reload_and_give_the_reported_energy() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ecocam"))
        .args(["optimize", "--spline", "cubic", "--budget", "640", "--backend", "cpu", "--json", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["baseline"]["energy_j"].as_f64().unwrap() > 46.0);
    let r = &v["results"][0];
    for k in ["spline", "energy_j", "saving_pct", "peak_torque_nm", "max_tracking_error_rad", "evaluations", "seconds", "points"] {
        assert!(r.get(k).is_some(), "results[0].{k}");
    }
    let again = std::process::Command::new(env!("CARGO_BIN_EXE_ecocam"))
        .args(["simulate", "--json", "--profile"])
        .arg(dir.path().join("optimal-cubic.toml"))
        .output()
        .unwrap();
    let s: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(s["energy_j"].as_f64().unwrap().to_bits(), r["energy_j"].as_f64().unwrap().to_bits());
    let cam = std::fs::read_to_string(dir.path().join("cam-cubic.csv")).unwrap();
    let rows: Vec<&str> = cam.lines().collect();
    assert_eq!(rows.len(), 1 + 7501, "750° at 0.1°, both ends");
    assert!(rows[0].starts_with("master_deg,slave_deg"));
    let last: Vec<f64> = rows[7501].split(',').map(|x| x.parse().unwrap()).collect();
    assert!((last[0] - 750.0).abs() < 1e-9 && last[1].abs() < 1e-6);
    for f in ["laws.svg", "power.svg", "results.json"] {
        assert!(dir.path().join(f).exists(), "{f}");
    }
}

/// On a GPU the SQP stages of a group run in lockstep (one batch call holds
/// every point's finite differences): each point's optimum is the one it
/// reaches alone, bit for bit.
#[test]
fn lockstep_refinement_on_a_gpu_changes_no_bit() {
    use ecocam::opt::run::optimize_many;
    if ecocam::sim::gpu::Gpu::new().is_err() {
        assert!(std::env::var("ECOCAM_REQUIRE_GPU").map_or(true, |v| v != "1"), "ECOCAM_REQUIRE_GPU=1 but no GPU");
        return;
    }
    let m = Machine::reference();
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.settings.cmaes.budget = 128;
    o.settings.sqp.max_iter = 3;
    o.exec.backend = Backend::Gpu;
    let jobs: Vec<(Profile, OptOptions)> =
        [60.0, 100.0, 140.0].iter().map(|&s| (Profile::reference().with_stroke(s).unwrap(), o.clone())).collect();
    let together = optimize_many(&m, &jobs, &mut ecocam::observe::Quiet).unwrap();
    for (k, job) in jobs.iter().enumerate() {
        let alone = optimize_many(&m, std::slice::from_ref(job), &mut ecocam::observe::Quiet).unwrap().pop().unwrap().unwrap();
        let t = together[k].as_ref().unwrap();
        assert_eq!(t.energy_batch_j.to_bits(), alone.energy_batch_j.to_bits(), "stroke point {k}");
        assert_eq!(t.points, alone.points, "stroke point {k}");
    }
}

/// The lockstep itself: laws submitted from several threads at once come back
/// as direct evaluations give them, in fewer batch calls.
#[test]
fn a_lockstep_shares_batch_calls_and_returns_each_its_own() {
    use ecocam::opt::lockstep::{Lockstep, Participant};
    use ecocam::sim::batch::BatchMachine;
    use std::sync::{Arc, Mutex};
    let m = Arc::new(Machine::reference());
    let bm = Arc::new(BatchMachine::new(&m));
    let laws = ecocam::doctor::random_laws(24, 4);
    let ev = Arc::new(Mutex::new(ecocam::sim::Evaluator::new(Backend::Cpu).unwrap()));
    let direct: Vec<f64> = ev.lock().unwrap().evaluate(&m, &laws).into_iter().map(|r| r.unwrap().energy_j).collect();
    let ls = Lockstep::new(4, ev.clone());
    let got: Vec<Vec<f64>> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4)
            .map(|t| {
                let (ls, m, bm, laws) = (ls.clone(), m.clone(), bm.clone(), &laws);
                s.spawn(move || {
                    let _p = Participant(ls.clone());
                    // Two rounds of three laws each.
                    let mut out = vec![];
                    for r in 0..2 {
                        let mine: Vec<_> = (0..3).map(|i| laws[t * 6 + r * 3 + i].clone()).collect();
                        out.extend(ls.evaluate(&m, &bm, &mine).into_iter().map(|x| x.unwrap().energy_j));
                    }
                    out
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (t, g) in got.iter().enumerate() {
        for (i, e) in g.iter().enumerate() {
            assert_eq!(e.to_bits(), direct[t * 6 + i].to_bits(), "thread {t}, law {i}");
        }
    }
    let (calls, n) = ls.calls();
    assert_eq!(n, 24);
    assert_eq!(calls, 2, "4 threads × 2 rounds: every round one call");
}

/// A given start (a neighbour's optimum) runs the finest level from it and is
/// never beaten on the f64 check by a worse result; a start of the wrong
/// size or with `--intervals auto` is an input error naming why.
#[test]
fn a_start_point_is_refined_never_lost_and_checked() {
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.settings.cmaes.budget = 640;
    let first = run(&o);
    assert_eq!(first.z.len(), 18, "two moves of 9 free via-points");
    // From its own optimum with a short refinement: not worse, in one level.
    let mut again = o.clone();
    again.start = Some(first.z.clone());
    again.settings.cmaes.budget = 0;
    again.settings.sqp.max_iter = 5;
    let r = run(&again);
    assert!(r.energy_j <= first.energy_j, "{} > {}", r.energy_j, first.energy_j);
    assert_eq!(r.levels.len(), 1);
    assert!(r.evaluations < first.evaluations / 2, "{} vs {}", r.evaluations, first.evaluations);
    let mut bad = again.clone();
    bad.start = Some(vec![0.0; 17]);
    let e = optimize(&Machine::reference(), &Profile::reference(), &bad, &mut ecocam::observe::Quiet).unwrap_err().to_string();
    assert!(e.contains("17 variables") && e.contains("18"), "{e}");
    bad.start = Some(first.z.clone());
    bad.levels = ecocam::opt::run::Levels::AUTO;
    let e = optimize(&Machine::reference(), &Profile::reference(), &bad, &mut ecocam::observe::Quiet).unwrap_err().to_string();
    assert!(e.contains("auto"), "{e}");
}

/// `refine_345` adds the 3-4-5 law (z = 0) to a start's SQP seeds: the result
/// is then the better of a run from the start alone and one from z = 0 alone.
#[test]
fn refine_345_brings_back_the_cold_basin_from_a_bad_start() {
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.settings.cmaes.budget = 0;
    o.settings.seeds = 0;
    o.settings.sqp.max_iter = 4;
    // A poor start: every via-point 4 % of a stroke late.
    let bad: Vec<f64> = (0..18).map(|i| if i % 9 < 8 { -0.04 } else { 0.0 }).collect();
    let from = |z: Vec<f64>, both: bool| {
        let mut a = o.clone();
        a.start = Some(z);
        a.settings.refine_345 = both;
        run(&a)
    };
    let (alone, zero, both) = (from(bad.clone(), false), from(vec![0.0; 18], false), from(bad, true));
    // The precondition that lets the test fail: z = 0 beats the bad start.
    assert!(zero.energy_j < 0.99 * alone.energy_j, "from 0: {} J, from the bad start: {} J", zero.energy_j, alone.energy_j);
    // The same SQP seeds side by side keep their bits: the better one wins.
    assert_eq!(both.energy_j.to_bits(), zero.energy_j.to_bits(), "{} J vs {} J", both.energy_j, zero.energy_j);
    assert!(both.evaluations > alone.evaluations);
}

/// `broken_start_budget` lengthens the population stage only where the start
/// breaks a limit of the problem (decided on the first generation, which
/// evaluates the start); a start that meets every limit keeps `budget`.
#[test]
fn a_start_that_breaks_a_limit_gets_the_longer_population_stage() {
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.settings.cmaes.budget = 0;
    o.settings.cmaes.broken_start_budget = Some(640);
    o.settings.seeds = 1;
    o.settings.sqp.max_iter = 1;
    o.start = Some(vec![0.0; 18]);
    let population = |torque_nm: f64| {
        let mut a = o.clone();
        a.problem.limits = Some(Limits { torque_nm, ..Limits::of_motor(&Machine::reference().motor) });
        let r = run(&a);
        assert_eq!(r.stages[0].name.name(), "cma-es");
        r.stages[0].evaluations
    };
    // The 3-4-5 law (z = 0) peaks at 53.2 N m on the reference case (`ecocam simulate`).
    assert_eq!(population(118.8), 65, "a start within the limit: one generation of 64 and the start");
    // Generations of 64 while they fit in 640 evaluations.
    assert_eq!(population(45.0), 65 + 8 * 64, "a start over a 45 N m limit");
}

/// The cam problem's Hessian guess is the Gauss-Newton part of the
/// ideal-tracking copper energy's Hessian: symmetric positive definite, and
/// near the full second derivative of that energy (central differences in
/// f64), whose rest is the torque's own curvature in z.
#[test]
fn the_hessian_guess_is_near_the_ideal_copper_energys_second_derivative() {
    let m = Machine::reference();
    let p = CamProblem::new(
        &m,
        &Profile::reference(),
        &CamSpec::new(SplineDegree::Cubic),
        std::sync::Arc::new(std::sync::Mutex::new(Evaluator::new(Backend::Cpu).unwrap())),
    )
    .unwrap();
    let n = p.dim();
    let z0 = DVector::from_element(n, 0.0);
    let g = p.hessian_guess(&z0).expect("a guess");
    assert_eq!(g.nrows(), n);
    assert!((&g - g.transpose()).amax() <= 1e-12 * g.amax(), "symmetric");
    assert!(g.clone().cholesky().is_some(), "positive definite");
    let cu = |z: &DVector<f64>| ecocam::sim::ideal::ideal_energy(&m, &p.law_at(z.as_slice()).unwrap()).copper_j;
    let h = 1e-3;
    let mut fd = nalgebra::DMatrix::<f64>::zeros(n, n);
    for i in 0..n {
        for j in 0..n {
            let at = |a: f64, b: f64| {
                let mut z = z0.clone();
                z[i] += a;
                z[j] += b;
                cu(&z)
            };
            fd[(i, j)] = (at(h, h) - at(h, -h) - at(-h, h) + at(-h, -h)) / (4.0 * h * h);
        }
    }
    let rel = (&g - &fd).norm() / fd.norm();
    eprintln!("|guess − FD Hessian| / |FD Hessian| = {rel:.3e}; largest entry {:.1} J/stroke²", fd.amax());
    // Measured: 3.7e-3.
    assert!(rel < 0.02, "{rel}");
}

/// From the 3-4-5 law, the SQP started from the Hessian guess converges to
/// the point the one started from a scaled identity reaches in its 40
/// iterations (or below) with under half the evaluations
/// (`SqpSettings::hessian_guess`; measured: 585 against 1 423, 31.3678 J
/// against 31.3679 J; with the kernel before its compensated sums 429
/// against 1 386).
#[test]
fn the_hessian_guess_cuts_the_refinement_at_the_same_optimum() {
    use ecocam::opt::sqp::{sqp, SqpSettings};
    let m = Machine::reference();
    let p = CamProblem::new(
        &m,
        &Profile::reference(),
        &CamSpec::new(SplineDegree::Cubic),
        std::sync::Arc::new(std::sync::Mutex::new(Evaluator::new(Backend::Cpu).unwrap())),
    )
    .unwrap();
    let z0 = vec![vec![0.0; p.dim()]];
    let with = sqp(&p, &z0, &SqpSettings::default()).pop().unwrap();
    let without = sqp(&p, &z0, &SqpSettings { hessian_guess: false, ..SqpSettings::default() }).pop().unwrap();
    eprintln!(
        "guess: {:.6} J, {} evaluations ({:?}); identity: {:.6} J, {} evaluations ({:?})",
        with.f, with.evaluations, with.status, without.f, without.evaluations, without.status
    );
    assert!(with.converged(), "{:?}", with.status);
    assert!(with.violation <= 1e-6 && without.violation <= 1e-6);
    assert!(with.f <= without.f * (1.0 + 1e-6), "{} vs {}", with.f, without.f);
    assert!(2 * with.evaluations < without.evaluations, "{} vs {}", with.evaluations, without.evaluations);
}

/// A refinement that will take long says so, with its estimate, before it
/// starts (trust round three, class 8): the n = 96 level of the reference case
/// (about 94 variables, 200 iterations) is announced; the process is not
/// waited for.
#[test]
fn a_long_refinement_is_announced_with_its_estimate_before_it_starts() {
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_ecocam"))
        .args(["optimize", "--spline", "cubic", "--intervals", "96", "--budget", "64"])
        .env("ECOCAM_ADAPTER", "none-wanted-here")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let err = child.stderr.take().unwrap();
    let line = std::io::BufReader::new(err).lines().map_while(|l| l.ok()).find(|l| l.contains("the refinement of"));
    let _ = child.kill();
    let _ = child.wait();
    let line = line.expect("an estimate before a long refinement");
    assert!(line.contains("may take up to about") && line.contains("iterations × up to") && line.contains("ms each"), "{line}");
}
