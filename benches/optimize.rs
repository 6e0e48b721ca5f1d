//! The optimiser on the CPU fallback: one cubic run with a reduced population
//! budget (the full default run, both splines, is timed in the README).

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::law::{Profile, SplineDegree};
use ecocam::machine::Machine;
use ecocam::opt::run::{optimize, OptOptions};
use ecocam::sim::Backend;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let m = Machine::reference();
    let p = Profile::reference();
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.settings.cmaes.budget = 2560;
    let mut g = c.benchmark_group("optimize");
    g.sample_size(10).measurement_time(Duration::from_secs(20)).warm_up_time(Duration::from_secs(1));
    g.bench_function("cubic_cma2560_sqp_cpu", |b| b.iter(|| optimize(&m, &p, &o, &mut |_, _| {}).unwrap().energy_j));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
