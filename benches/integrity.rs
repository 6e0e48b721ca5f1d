//! What the checks of issue 27 cost before any work: loading a sweep file of
//! 10⁵ points (every point's profile built once), the folder identity of it
//! (the points' keys hashed one at a time), and the `dj` check of a
//! 4 096-row mechanism table.

use criterion::{criterion_group, criterion_main, Criterion};
use ecocam::config::Source;
use ecocam::sweep::integrity::{Fingerprint, Identity};
use ecocam::sweep::Sweep;
use std::time::Duration;

const BIG: &str = "name = \"big\"\naction = \"simulate\"\n[axes]\nrpm = { from = 100.0, to = 1000.0, steps = 1000 }\nstroke_deg = { from = 20.0, to = 160.0, steps = 100 }\n";

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("checks");
    g.sample_size(10).measurement_time(Duration::from_secs(10)).warm_up_time(Duration::from_secs(1));
    g.bench_function("load_sweep_100k_points", |b| {
        b.iter(|| Sweep::from_toml(Source { file: "big.toml", text: BIG }, None).unwrap().count())
    });
    let sw = Sweep::from_toml(Source { file: "big.toml", text: BIG }, None).unwrap();
    let fp = Fingerprint::of(&sw, "f64 reference");
    g.bench_function("folder_identity_100k_points", |b| b.iter(|| Identity::of(&sw, &fp).points));
    let t = ecocam::machine::Machine::reference().mechanism.tabulate(4096);
    let mut csv = String::from("theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n");
    for i in 0..4096 {
        csv += &format!("{:?},{:?},{:?},{:?}\n", i as f64 * 360.0 / 4096.0, t.j[i], t.dj[i], t.dw[i]);
    }
    g.bench_function("mechanism_table_4096_rows_parse_and_dj_check", |b| {
        b.iter(|| ecocam::machine::file::parse_table("t.csv", &csv).unwrap().j.len())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
