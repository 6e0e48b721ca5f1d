//! A design sweep against a duty-cycle sweep of the same work: 4 points each,
//! at the reference duty cycle on the gear machine (ratio 2, motor ),
//! budget 640. The duty sweep varies the dwell by a degree (4 near-identical
//! cycles on one machine); the design sweep varies the bus capacitance by
//! 1 µF (4 near-identical machines, whose population stages share batch calls
//! with a machine index per candidate). Equal times mean design points cost
//! what duty-cycle points cost.

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::config::Source;
use ecocam::sim::Backend;
use ecocam::sweep::{run, RunOptions, Sweep};
use std::path::Path;
use std::time::Duration;

fn sweep(axes: &str) -> Sweep {
    let text = format!(
        "name = \"bench\"\nmachine = \"gear/machine.toml\"\naction = \"optimize\"\nseed = 3\nbackend = \"cpu\"\nbudget = 640\n[axes]\n\"gear.ratio\" = [2.0]\n{axes}\n"
    );
    Sweep::from_toml(Source { file: "bench.toml", text: &text }, Some(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps"))).unwrap()
}

fn bench(c: &mut Criterion) {
    let duty = sweep("dwell_deg = [30.0, 31.0, 32.0, 33.0]");
    let design = sweep("\"bus.capacitance_uf\" = [470.0, 471.0, 472.0, 473.0]");
    assert_eq!(duty.design_machines.len(), 1);
    assert_eq!(design.design_machines.len(), 4);
    let mut g = c.benchmark_group("design");
    g.sample_size(10).measurement_time(Duration::from_secs(40)).warm_up_time(Duration::from_secs(1));
    for (name, sw) in [("duty_cycle_sweep_4_points", &duty), ("design_sweep_4_machines", &design)] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let d = tempfile::tempdir().unwrap();
                let o = RunOptions {
                    out: d.path().to_path_buf(),
                    resume: false,
                    shard: None,
                    exec: ecocam::sim::Execution::default(),
                    backend: Some(Backend::Cpu),
                    group: 16,
                    recompute: false,
                };
                run(sw, &o, &mut ecocam::observe::Quiet).unwrap().len()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
