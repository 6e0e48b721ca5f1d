//! The batched evaluator: one machine, many candidates (a periodic law as
//! piecewise polynomials of degree ≤ 5, at its own master speed and stroke),
//! simulated in f32 by the same kernel on the CPU (`kernel.rs`) and on a GPU
//! (`shaders/cycle.wgsl`, statement for statement the same).
//!
//! The parts, as vello keeps each WGSL stage beside its CPU twin:
//! - `layout`: the structs shared with WGSL, status codes, bindings, sizes;
//! - `prepare`: the machine and the laws turned into those structs;
//! - `arith`: the CPU twin of `shaders/arith.wgsl` (Newton `1/sqrt`, the
//!   table index, compensated sums);
//! - `kernel`: the CPU twin of `shaders/cycle.wgsl`, function for function;
//! - `bus`: the CPU twin of `shaders/bus.wgsl`, the common bus of several axes;
//! - `cache`: what only the CPU kernel keeps (table cell, law piece, interval
//!   maxima as lane vectors);
//! - `lanes`: the lane vectors and the `Simd` token that proves their
//!   instructions;
//! - `runner`: threads, arithmetic modes and target features of the CPU run;
//! - `decode`: the kernels' output back to SI results, and bit comparisons.
//!
//! Bit-for-bit rules, followed by both kernels:
//! - every multiply that feeds an add is an explicit `fma`; what `fma` means
//!   (fused, or multiply-round-add-round as on llvmpipe) is probed on the GPU
//!   and reproduced by the CPU kernel's `Arith` mode;
//! - no division, sqrt or transcendental: constants come precomputed from the
//!   host (f64, rounded once), the mechanism (with `1/J`) is a table, `1/|v|` is
//!   three Newton steps from an integer seed;
//! - a fixed order of every reduction (ticks in time order, one lane per
//!   candidate, no cross-lane sums);
//! - denormals: the kernel does not rely on them; the probe reports whether the
//!   GPU flushes them, and the CPU kernel then sets FTZ/DAZ to match.

/// The kernels' revision (both twins): bumped whenever a result's bits change
/// for the same inputs, and part of a sweep's f32 arithmetic in its
/// fingerprint, so that a folder is not continued by a kernel that gives
/// other bits. 2: θ, ω and the cycle's sums by compensated summation.
pub const KERNEL_REVISION: u32 = 2;

mod arith;
mod bus;
pub mod decode;
pub use bus::bus_over;
mod cache;
mod kernel;
mod lanes;
pub mod layout;
pub mod prepare;
pub mod runner;

pub use decode::BatchOut;
pub use lanes::WIDTHS;
pub use layout::{Header, Loop, Out, Params, Piece, STATUS_NONFINITE, STATUS_OK, STATUS_OVERCURRENT};
pub use prepare::{BatchMachine, Candidates, TABLE_NODES};
pub use runner::{avx512, best_lanes, cpu_model, lane_path, run_cpu, run_cpu_on, run_cpu_width, validate_lanes, ArithMode, Avx512Check};
