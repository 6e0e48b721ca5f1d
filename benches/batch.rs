//! Candidates per second of each backend on the reference case:
//! f64 reference (one core), CPU batch (all cores), GPU batch (if an adapter).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::sim::batch::{lane_path, run_cpu, run_cpu_width, ArithMode, BatchMachine, Candidates};
use ecocam::sim::gpu::Gpu;
use ecocam::sim::{simulate, SimOptions};
use std::time::Duration;

fn candidates(m: &Machine, n: usize) -> Candidates {
    let law = Profile::reference().with_law(&LawSpec::parse("cubic-spline").unwrap()).build().unwrap();
    let mut c = Candidates::default();
    for _ in 0..n {
        c.push(&law, m.drive.t_i).unwrap();
    }
    c
}

fn backends(cr: &mut Criterion) {
    let m = Machine::reference();
    let law = Profile::reference().with_law(&LawSpec::parse("cubic-spline").unwrap()).build().unwrap();
    let bm = BatchMachine::new(&m);
    let mut g = cr.benchmark_group("candidates");
    g.sample_size(10).measurement_time(Duration::from_secs(8)).warm_up_time(Duration::from_secs(1));
    g.throughput(Throughput::Elements(1));
    g.bench_function("reference_f64_1core", |b| b.iter(|| simulate(&m, &law, &SimOptions::default()).unwrap().energy_j));
    let n = 1024;
    let c = candidates(&m, n);
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("cpu_batch_all_cores", |b| b.iter(|| run_cpu(&bm, &c, ArithMode::default()).out[0].energy));
    // Each lane width (`--lanes`), the same bits; the CPU model names the figure.
    eprintln!("CPU: {}", ecocam::sim::batch::cpu_model());
    for w in ecocam::sim::batch::WIDTHS {
        g.bench_function(format!("cpu_batch_lanes_{w} [{}]", lane_path(w)), |b| {
            b.iter(|| run_cpu_width(&[&bm], &c, ArithMode::default(), w).out[0].energy)
        });
    }
    // One SQP iteration of one seed on a cubic n = 12 law: 36 central
    // differences then 4 line-search trials (two narrow tail chunks).
    let (c36, c4) = (candidates(&m, 36), candidates(&m, 4));
    g.throughput(Throughput::Elements(40));
    // The narrow chunks alone: one candidate (as a lone line-search trial) and four.
    let c1 = candidates(&m, 1);
    g.throughput(Throughput::Elements(1));
    g.bench_function("cpu_batch_1_candidate", |b| b.iter(|| run_cpu(&bm, &c1, ArithMode::default()).out[0].energy));
    g.throughput(Throughput::Elements(4));
    g.bench_function("cpu_batch_4_candidates", |b| b.iter(|| run_cpu(&bm, &c4, ArithMode::default()).out[0].energy));
    g.throughput(Throughput::Elements(40));
    g.bench_function("cpu_sqp_iteration_36_plus_4", |b| {
        b.iter(|| run_cpu(&bm, &c36, ArithMode::default()).out[0].energy + run_cpu(&bm, &c4, ArithMode::default()).out[0].energy)
    });
    match Gpu::new() {
        Ok(mut gpu) => {
            let n = if gpu.info.device_type == "Cpu" { 256 } else { 65536 };
            let c = candidates(&m, n);
            gpu.run(&bm, &c).unwrap();
            g.throughput(Throughput::Elements(n as u64));
            let name = format!("gpu_batch [{}]", gpu.info.name);
            g.bench_function(name, |b| b.iter(|| gpu.run(&bm, &c).unwrap().out[0].energy));
        }
        Err(e) => eprintln!("no GPU benchmark: {e}"),
    }
    g.finish();
}

/// The GPU host: laws built, run and decoded through the evaluator, as one
/// call (chunk = the batch: build, then run, then decode) and as two
/// double-buffered chunks (the host builds and decodes while the GPU runs).
fn gpu_host(cr: &mut Criterion) {
    use ecocam::sim::{Backend, Evaluator};
    let mut ev = match Evaluator::new(Backend::Gpu) {
        Ok(e) => e,
        Err(e) => return eprintln!("no GPU host benchmark: {e}"),
    };
    let m = Machine::reference();
    let bm = BatchMachine::new(&m);
    let software = ev.gpu_name().is_some_and(|n| n.contains("llvmpipe"));
    // Chunks run one after another, so each must fill the device alone:
    // llvmpipe runs a workgroup (64 candidates) per thread (four per chunk
    // here), a hardware GPU takes `DEFAULT_CHUNK` candidates per chunk.
    let (n, split) = if software { (512, 2) } else { (2 * ecocam::sim::gpu::DEFAULT_CHUNK, 2) };
    let laws = ecocam::doctor::random_laws(n, 5);
    let mut g = cr.benchmark_group("gpu_host");
    g.sample_size(10).measurement_time(Duration::from_secs(if software { 20 } else { 8 })).warm_up_time(Duration::from_secs(1));
    g.throughput(Throughput::Elements(n as u64));
    let name = ev.gpu_name().unwrap_or("?").to_string();
    for chunks in [1, split] {
        ev.set_gpu_chunk(n / chunks);
        ev.evaluate_prepared(&m, Some(&bm), &laws);
        g.bench_function(format!("{n}_laws_{chunks}_chunks [{name}]"), |b| b.iter(|| ev.evaluate_prepared(&m, Some(&bm), &laws).len()));
    }
    let n = ev.take_notices();
    assert!(n.is_empty(), "the GPU fell back: {n:?}");
    g.finish();
}

/// The FMA peak of this CPU: ten independent chains of 8-lane fused
/// multiply-adds per core (the FMA latency is 4 cycles and Zen 3 and Intel
/// cores issue two a cycle, so ten chains keep both units busy), on every core
/// at once. The kernel's fraction of this peak is in docs/benchmarks.md.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_chains(iters: u64) -> f32 {
    use std::arch::x86_64::*;
    let (x, y) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    let mut a: [__m256; 10] = std::array::from_fn(|k| _mm256_set1_ps(k as f32));
    for _ in 0..iters {
        for v in &mut a {
            *v = _mm256_fmadd_ps(*v, x, y);
        }
    }
    let s = a.iter().fold(_mm256_setzero_ps(), |s, v| _mm256_add_ps(s, *v));
    let mut r = [0f32; 8];
    _mm256_storeu_ps(r.as_mut_ptr(), s);
    r[0]
}

fn peak(cr: &mut Criterion) {
    #[cfg(target_arch = "x86_64")]
    {
        use rayon::prelude::*;
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            return eprintln!("no AVX2 + FMA: no FMA peak");
        }
        let threads = rayon::current_num_threads();
        let iters = 20_000_000u64;
        let mut g = cr.benchmark_group("peak");
        g.sample_size(10).measurement_time(Duration::from_secs(5)).warm_up_time(Duration::from_secs(1));
        // Flops: two per lane of each FMA.
        g.throughput(Throughput::Elements(threads as u64 * iters * 10 * 8 * 2));
        g.bench_function(format!("fma_flops_all_cores [{}, {threads} threads]", ecocam::sim::batch::cpu_model()), |b| {
            b.iter(|| {
                // SAFETY: AVX2 and FMA detected above.
                (0..threads).into_par_iter().map(|_| unsafe { fma_chains(std::hint::black_box(iters)) }).sum::<f32>()
            })
        });
        g.finish();
    }
}

criterion_group!(benches, backends, gpu_host, peak);
criterion_main!(benches);
