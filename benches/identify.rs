//! Identification of five cycles of the reference law traced at 0.125 ms
//! (position, torque, d-q currents and voltages, every channel at 0.125 ms,
//! the mean over one position-loop period as a scope shows it) from the
//! heavier machine of sweeps/identify/: the whole fit, delay search included.

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::identify::scope::{record, Scope};
use ecocam::identify::{identify, Settings};
use ecocam::law::Profile;
use ecocam::machine::Machine;
use ecocam::trace::Role;

fn fit(c: &mut Criterion) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/identify");
    let truth = Machine::from_file(&dir.join("heavier.toml")).unwrap();
    let nominal = Machine::from_file(&dir.join("nominal.toml")).unwrap();
    let law = Profile::from_file(&dir.join("profile.toml")).unwrap().build().unwrap();
    let scope = Scope {
        position_period_s: 0.125e-3,
        current_period_s: 0.125e-3,
        cycles: 5,
        channels: vec![Role::Iq, Role::Id, Role::Vd, Role::Vq],
        ..Scope::default()
    };
    let trace = record(&truth, &law, &scope, "bench.csv").unwrap();
    let traces = [trace];
    c.bench_function("identify_five_cycles_at_0125ms", |b| b.iter(|| identify(&nominal, &traces, &Settings::default()).unwrap().r2));
}

criterion_group! { name = benches; config = Criterion::default().sample_size(10); targets = fit }
criterion_main!(benches);
