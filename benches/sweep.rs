//! A small sweep end to end on the CPU fallback (sweeps/tiny.toml: 4 points),
//! one row of sweeps/map.toml (900 rpm, 4 strokes) cold and chained, and
//! four points of its spine (20°, 700-1000 rpm) chained and cold;
//! the whole map.toml (100 points) is timed in docs/benchmarks.md.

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
            let o = RunOptions {
                out: d.path().to_path_buf(),
                resume: false,
                shard: None,
                exec: ecocam::sim::Execution::default(),
                backend: Some(Backend::Cpu),
                group: 16,
                recompute: false,
            };
            run(&sw, &o, &mut ecocam::observe::Quiet).unwrap().len()
        })
    });
    // One row of the map: its settings, four strokes, with and without its chain.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps");
    let map = std::fs::read_to_string(root.join("map.toml")).unwrap();
    let row = map
        .replace("rpm = { from = 100.0, to = 1000.0, steps = 10 }", "rpm = [900.0]")
        .replace("stroke_deg = { from = 20.0, to = 160.0, steps = 10 }", "stroke_deg = { from = 20.0, to = 66.66666666666667, steps = 4 }");
    assert!(row.contains("[chain]") && row.contains("rpm = [900.0]"), "map.toml changed: update this benchmark");
    let cold_text = row[..row.find("[chain]").unwrap()].to_string() + &row[row.find("[axes]").unwrap()..];
    for (name, text) in [("map_row_900rpm_4_strokes_chained", row.clone()), ("map_row_900rpm_4_strokes_cold", cold_text)] {
        let sw = Sweep::from_toml(ecocam::config::Source { file: name, text: &text }, Some(&root)).unwrap();
        assert_eq!(sw.chain.is_some(), name.ends_with("chained"));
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
                run(&sw, &o, &mut ecocam::observe::Quiet).unwrap().len()
            })
        });
    }
    // The map's spine: its 20° column at 700-1000 rpm, chained from 1000 rpm
    // down against every point cold (the map without a spine).
    let column = map
        .replace("rpm = { from = 100.0, to = 1000.0, steps = 10 }", "rpm = [700.0, 800.0, 900.0, 1000.0]")
        .replace("stroke_deg = { from = 20.0, to = 160.0, steps = 10 }", "stroke_deg = [20.0]");
    assert!(column.contains("\nspine = \"rpm\"") && column.contains("stroke_deg = [20.0]"), "map.toml changed: update this benchmark");
    let heads_cold: String = column.lines().filter(|l| !l.starts_with("spine")).map(|l| format!("{l}\n")).collect();
    for (name, text) in [("map_column_20deg_4_speeds_spine", column), ("map_column_20deg_4_speeds_cold", heads_cold)] {
        let sw = Sweep::from_toml(ecocam::config::Source { file: name, text: &text }, Some(&root)).unwrap();
        assert_eq!(sw.chain.as_ref().unwrap().spine.is_some(), name.ends_with("spine"));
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
                run(&sw, &o, &mut ecocam::observe::Quiet).unwrap().len()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
