//! Export and check of the Table 2 cubic optimum (sweeps/reference/optimal-cubic-n12.toml)
//! in each interpolation: sample the table, write the format that carries it,
//! rebuild the law the drive runs and simulate both on the f64 reference; and
//! the coarsest-table search of every interpolation.

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::export::{segments, write, Format, Frame, Interp, Table, Target};
use ecocam::law::Profile;
use ecocam::machine::Machine;
use ecocam::opt::limits::Limits;

fn export(c: &mut Criterion) {
    let m = Machine::reference();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/reference/optimal-cubic-n12.toml");
    let law = Profile::from_file(&path).unwrap().build().unwrap();
    let f = Frame::degrees();
    let t = Target { machine: &m, law: &law, limits: Limits::of_motor(&m.motor), frame: f, multi: None };
    let designed = t.designed().unwrap();
    // Sizes: the common 360 points for linear, the coarsest within 0.1 % for the others.
    for (interp, n) in [(Interp::Linear, 360), (Interp::Cubic, 63), (Interp::Hermite5, 25), (Interp::Segments, 0)] {
        c.bench_function(&format!("export_check_table2_{}", interp.name()), |b| {
            b.iter(|| {
                // The file written, then its check as the drive reads it back.
                let (text, format) = match interp {
                    Interp::Segments => (write::segments_csv(&segments::pieces(&law, &f).unwrap(), &f).unwrap(), Format::Segments),
                    Interp::Linear => (write::points_csv(&Table::sample(&law, n, 0.0), &f, true).unwrap(), Format::Points),
                    Interp::Cubic => (write::kas_csv(&Table::sample(&law, n, 0.0), &f).unwrap(), Format::Kas),
                    Interp::Hermite5 => (write::iec_st(&Table::sample(&law, n, 0.0), &f, interp, "cam", "bench").unwrap(), Format::IecSt),
                };
                (text.len(), t.check_written(interp, format, &text, n, &designed).unwrap().energy_change_pct)
            })
        });
    }
    let mut g = c.benchmark_group("export_search");
    g.sample_size(10);
    g.bench_function("coarsest_table2_all_interpolations_0.1pct", |b| {
        b.iter(|| Interp::TABLES.iter().map(|i| t.coarsest(*i, 0.1, &designed).unwrap().points.unwrap()).sum::<usize>())
    });
    g.finish();
}

criterion_group!(benches, export);
criterion_main!(benches);
