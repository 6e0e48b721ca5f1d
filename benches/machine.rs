//! Several axes on one bus (docs/model.md §8): the batch in axis-cycles per
//! second against the one-axis kernel's candidates per second on the same
//! laws (the target: within 20 %), the joint optimisation of the shipped line
//! (`sweeps/line/line.toml`, reduced budget) and its capacitor sweep (three
//! capacitances, simulate). CPU model: `ecocam::sim::batch::cpu_model()`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ecocam::multi::MultiAxis;
use ecocam::opt::multi::{optimize_multi, MultiOptions};
use ecocam::sim::backend::{MultiBatch, MultiPoint};
use ecocam::sim::batch::{ArithMode, BatchMachine, Candidates};
use ecocam::sim::{Backend, Evaluator, Execution};
use ecocam::sweep::{run, RunOptions, Sweep};
use std::path::Path;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    eprintln!("CPU: {}", ecocam::sim::batch::cpu_model());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps");
    let line = MultiAxis::from_file(&root.join("line/line.toml")).unwrap();
    let mut g = c.benchmark_group("machine");
    g.sample_size(10).measurement_time(Duration::from_secs(10)).warm_up_time(Duration::from_secs(1));
    // 342 machine candidates of the line's three axes (1 026 axis-cycles),
    // the pusher's and indexer's phases spread; the same 1 026 laws as
    // one-axis candidates on their own buses.
    let n = 342;
    let base = MultiPoint::of(&line).unwrap();
    let points: Vec<MultiPoint> =
        (0..n).map(|k| MultiPoint { phases_deg: vec![0.0, 2.19 * k as f64, 750.0 - 1.3 * k as f64], ..base.clone() }).collect();
    let mb = MultiBatch::new(&line);
    let mut ev = Evaluator::new(Backend::Cpu).unwrap();
    g.throughput(Throughput::Elements(3 * n as u64));
    g.bench_function("batch_342_machines_of_3_axes_cpu [axis-cycles]", |b| b.iter(|| ev.evaluate_multi_batch(&line, &mb, &points).len()));
    let bms: Vec<BatchMachine> = line.axes.iter().map(|a| BatchMachine::new(&a.machine)).collect();
    let refs: Vec<&BatchMachine> = bms.iter().collect();
    let mut one = Candidates::default();
    for p in &points {
        for (a, l) in p.laws.iter().enumerate() {
            one.push_axis(l, line.axes[a].machine.drive.t_i, a as u32, line.tau_s(p.phases_deg[a]), None).unwrap();
        }
    }
    g.bench_function("batch_1026_one_axis_candidates_cpu [candidates]", |b| {
        b.iter(|| ecocam::sim::batch::run_cpu_on(&refs, &one, ArithMode::default()).out.len())
    });
    g.finish();

    let mut g = c.benchmark_group("machine_optimize");
    g.sample_size(10).measurement_time(Duration::from_secs(60)).warm_up_time(Duration::from_secs(1));
    let mut o = MultiOptions::new(&line);
    o.spline = Some(ecocam::law::SplineDegree::Cubic);
    o.alone_budget = 640;
    o.joint.max_iter = 20;
    o.exec = Execution::on(Backend::Cpu);
    g.bench_function("line_3_axes_cubic_cma640_joint20_cpu", |b| {
        b.iter(|| optimize_multi(&line, &o, &mut ecocam::observe::Quiet).unwrap().best.result.energy_j)
    });
    g.finish();
    // The default optimisation of 3, 10 and 30 axes (`optimize --machine … --spline cubic`):
    // the cost in the axes (issue 34: 30 axes within 45 s and 3.5x ten axes' time).
    let mut g = c.benchmark_group("machine_scale");
    g.sample_size(10).measurement_time(Duration::from_secs(30)).warm_up_time(Duration::from_secs(1));
    for (name, file) in [("3", "line/line.toml"), ("10", "line/line10.toml"), ("30", "line/line30.toml")] {
        let m = MultiAxis::from_file(&root.join(file)).unwrap();
        let mut o = MultiOptions::new(&m);
        o.spline = Some(ecocam::law::SplineDegree::Cubic);
        o.exec = Execution::on(Backend::Cpu);
        g.bench_function(format!("optimize_{name}_axes_cubic_default_cpu"), |b| {
            b.iter(|| optimize_multi(&m, &o, &mut ecocam::observe::Quiet).unwrap().best.result.energy_j)
        });
    }
    let text = std::fs::read_to_string(root.join("line.toml"))
        .unwrap()
        .replace("action = \"optimize\"", "action = \"simulate\"")
        .replace("[30.0, 60.0, 120.0, 250.0, 500.0, 1000.0, 2000.0]", "[60.0, 500.0, 2000.0]")
        // A simulate sweep does not chain.
        .replace("[chain]\naxis = \"bus.capacitance_uf\"", "");
    assert!(text.contains("[60.0, 500.0, 2000.0]"), "sweeps/line.toml changed: update this benchmark");
    let sw = Sweep::from_toml(ecocam::config::Source { file: "line.toml", text: &text }, Some(&root)).unwrap();
    g.bench_function("line_capacitor_sweep_3_points_simulate", |b| {
        b.iter(|| {
            let d = tempfile::tempdir().unwrap();
            let o = RunOptions {
                out: d.path().to_path_buf(),
                resume: false,
                shard: None,
                exec: Execution::default(),
                backend: Some(Backend::Cpu),
                group: 16,
                recompute: false,
            };
            run(&sw, &o, &mut ecocam::observe::Quiet).unwrap().len()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
