//! Coarse-to-fine optimisation on the CPU fallback: `ecocam optimize --spline
//! cubic --intervals 12,24,48` with the default budgets, and the ideal bound.

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::law::{Profile, SplineDegree};
use ecocam::machine::Machine;
use ecocam::opt::bound::{ideal_bound, BoundSettings};
use ecocam::opt::run::{optimize, Levels, OptOptions};
use ecocam::sim::Backend;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let m = Machine::reference();
    let p = Profile::reference();
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.problem.intervals = 48;
    o.levels = Levels::List(vec![12, 24, 48]);
    let mut g = c.benchmark_group("levels");
    g.sample_size(10).measurement_time(Duration::from_secs(60)).warm_up_time(Duration::from_secs(1));
    g.bench_function("cubic_12_24_48_cpu", |b| b.iter(|| optimize(&m, &p, &o, &mut ecocam::observe::Quiet).unwrap().energy_j));
    g.finish();
    let mut g = c.benchmark_group("bound");
    g.sample_size(20);
    g.bench_function("reference_case", |b| b.iter(|| ideal_bound(&m, &p, m.motor.m_max, &BoundSettings::default()).unwrap().ideal_bound_j));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
