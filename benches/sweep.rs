//! A small sweep end to end on the CPU fallback (sweeps/tiny.toml: 4 points);
//! sweeps/map.toml (100 points) is timed in the README.

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::sim::Backend;
use ecocam::sweep::{run, RunOptions, Sweep};
use std::path::Path;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let sw = Sweep::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/tiny.toml")).unwrap();
    let mut g = c.benchmark_group("sweep");
    g.sample_size(10).measurement_time(Duration::from_secs(30)).warm_up_time(Duration::from_secs(1));
    g.bench_function("tiny_4_points_cpu", |b| {
        b.iter(|| {
            let d = tempfile::tempdir().unwrap();
            let o = RunOptions { out: d.path().to_path_buf(), resume: false, shard: None, quiet: true, backend: Some(Backend::Cpu), group: 16, recompute: false };
            run(&sw, &o, &mut |_, _, _| {}).unwrap().len()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
