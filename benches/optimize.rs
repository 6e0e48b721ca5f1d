//! The optimiser on the CPU fallback: one cubic run with a reduced population
//! budget (the full default run, both splines, is timed in docs/benchmarks.md), and
//! the SQP alone from the 3-4-5 law with B₀ the Hessian guess or a scaled
//! identity (`SqpSettings::hessian_guess`).

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::law::{Profile, SplineDegree};
use ecocam::machine::Machine;
use ecocam::opt::cam::{CamProblem, CamSpec};
use ecocam::opt::run::{optimize, OptOptions};
use ecocam::opt::sqp::{sqp, SqpSettings};
use ecocam::opt::Problem;
use ecocam::sim::{Backend, Evaluator};
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let m = Machine::reference();
    let p = Profile::reference();
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.settings.cmaes.budget = 2560;
    let mut g = c.benchmark_group("optimize");
    g.sample_size(10).measurement_time(Duration::from_secs(20)).warm_up_time(Duration::from_secs(1));
    g.bench_function("cubic_cma2560_sqp_cpu", |b| b.iter(|| optimize(&m, &p, &o, &mut ecocam::observe::Quiet).unwrap().energy_j));
    let prob =
        CamProblem::new(&m, &p, &CamSpec::new(SplineDegree::Cubic), Arc::new(Mutex::new(Evaluator::new(Backend::Cpu).unwrap()))).unwrap();
    let z0 = vec![vec![0.0; prob.dim()]];
    for (name, guess) in [("sqp_from_345_hessian_guess", true), ("sqp_from_345_scaled_identity", false)] {
        let s = SqpSettings { hessian_guess: guess, ..SqpSettings::default() };
        g.bench_function(name, |b| b.iter(|| sqp(&prob, &z0, &s).pop().unwrap().f));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
