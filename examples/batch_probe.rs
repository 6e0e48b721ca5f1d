use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::sim::batch::*;
fn main() {
    let m = Machine::reference();
    let bm = BatchMachine::new(&m);
    let mut c = Candidates::default();
    for law in ["345", "cubic-spline", "quintic-spline"] {
        let l = Profile::reference().with_law(&LawSpec::parse(law).unwrap()).build().unwrap();
        c.push(&l, m.drive.t_i).unwrap();
    }
    let n = 512;
    for i in 0..n { let l = Profile::reference().with_rpm(if std::env::var("MIX").is_ok() { 100.0 + (i % 10) as f64 * 100.0 } else { 500.0 }).unwrap().with_law(&LawSpec::parse("cubic-spline").unwrap()).build().unwrap(); c.push(&l, m.drive.t_i).unwrap(); }
    let t = std::time::Instant::now();
    let o = run_cpu(&bm, &c, ArithMode::default());
    let dt = t.elapsed().as_secs_f64();
    println!("{} candidates in {dt:.3} s = {:.0}/s", c.len(), c.len() as f64 / dt);
    for i in 0..3 {
        let r = o.result(i, &c).unwrap();
        println!("{:?}", (r.energy_j, r.peak_torque_nm, r.max_tracking_error_rad, r.rms_current_a, r.ledger_residual_j));
    }
    let u = run_cpu(&bm, &c, ArithMode { fused_fma: false, flush_denormals: false });
    println!("fused vs unfused energy {} {}", o.out[0].energy, u.out[0].energy);
    let mut g = ecocam::sim::gpu::Gpu::new().unwrap();
    println!("gpu {:?} arith {:?}", g.info, g.arith);
    let t = std::time::Instant::now();
    let go = g.run(&bm, &c).unwrap();
    println!("gpu {:.3}s", t.elapsed().as_secs_f64());
    let co = run_cpu(&bm, &c, g.arith);
    println!("mismatches {:?}", go.mismatches(&co));
    for i in 0..6 { println!("{i} gpu {:?}\n  cpu {:?}", go.out[i], co.out[i]); }
    let same: Vec<usize> = (0..c.len()).filter(|&i| go.out[i] == co.out[i]).collect();
    println!("same {:?}", &same[..same.len().min(20)]);
}
#[allow(dead_code)]
fn unused() {}
