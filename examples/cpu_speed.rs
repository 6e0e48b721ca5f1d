//! Throughput of the CPU batch kernel on reference-case candidates.
use ecocam::law::Profile;
use ecocam::machine::Machine;
use ecocam::sim::batch::*;
fn main() {
    let n: usize = std::env::args().nth(1).map_or(2048, |s| s.parse().unwrap());
    let m = Machine::reference();
    let bm = BatchMachine::new(&m);
    let law = Profile::reference().build().unwrap();
    let mut c = Candidates::default();
    for _ in 0..n { c.push(&law, m.drive.t_i).unwrap(); }
    let t = std::time::Instant::now();
    let o = run_cpu(&bm, &c, ArithMode::default());
    let dt = t.elapsed().as_secs_f64();
    println!("{n} reference candidates in {dt:.3} s = {:.0}/s (energy {})", n as f64 / dt, o.out[0].energy);
}
