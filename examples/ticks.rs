//! Instructions per tick of the CPU batch kernel, for callgrind:
//!
//! ```text
//! cargo build --release --example ticks
//! valgrind --tool=callgrind --toggle-collect='*chunk_avx*' target/release/examples/ticks 8
//! ```
//!
//! runs one chunk of `width` (1, 8 or 16) reference-case candidates (cubic
//! spline laws, one thread) and prints the ticks a lane ran; divide the
//! collected instructions by them. 16 lanes on a CPU without AVX-512F are two
//! 8-lane halves. (valgrind does not run AVX-512: count 16 lanes with `perf
//! stat -e instructions` there.)

use ecocam::law::{LawSpec, Profile};
use ecocam::machine::Machine;
use ecocam::sim::batch::{run_cpu_width, ArithMode, BatchMachine, Candidates};

fn main() {
    let width: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(8);
    let m = Machine::reference();
    let law = Profile::reference().with_law(&LawSpec::parse("cubic-spline").unwrap()).build().unwrap();
    let bm = BatchMachine::new(&m);
    let mut c = Candidates::default();
    for _ in 0..width {
        c.push(&law, m.drive.t_i).unwrap();
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    // An optional second argument repeats the chunk (for `perf record`).
    let repeat: usize = std::env::args().nth(2).and_then(|a| a.parse().ok()).unwrap_or(1);
    let mut out = pool.install(|| run_cpu_width(&[&bm], &c, ArithMode::default(), width));
    for _ in 1..repeat {
        out = pool.install(|| run_cpu_width(&[&bm], &c, ArithMode::default(), width));
    }
    let ticks = c.headers[0].n_ticks * (bm.params.warmup + 1);
    println!("width {width}: {ticks} ticks per lane, energy {} J", out.out[0].energy);
}
