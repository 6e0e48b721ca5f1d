//! One reference-case cycle on the f64 reference simulator.

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::law::Profile;
use ecocam::machine::Machine;
use ecocam::sim::{simulate, SimOptions};

fn reference_cycle(c: &mut Criterion) {
    let m = Machine::reference();
    let law = Profile::reference().build().unwrap();
    c.bench_function("reference_f64_cycle", |b| b.iter(|| simulate(&m, &law, &SimOptions::default()).unwrap().energy_j));
}

criterion_group!(benches, reference_cycle);
criterion_main!(benches);
