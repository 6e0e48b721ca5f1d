#![warn(missing_docs)]
// Units are written in brackets (`[N m]`, `[rad/s]`): not intra-doc links.
#![allow(rustdoc::broken_intra_doc_links)]
// `!(x <= limit)` is how this crate refuses NaN together with a value out of
// range (a NaN compares false both ways); `partial_cmp` would hide that.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
//! ecocam: energy-optimal motion laws for servo-driven mechanisms.
//!
//! Modules follow the domain and the data flow, each using only those before
//! it: `machine` (mechanism, motor, drive, bus, files) → `law` (cam laws,
//! splines, profiles, limits) → `multi` (several axes on one bus) → `sim`
//! (the virtual prototype: f64 reference, f32 batch on CPU and GPU) → `opt`
//! (the cam problem, CMA-ES, SQP, the bound, several axes) → `report`
//! (tables, JSON, CSV, SVG) → `sweep` (design points, resume, shards);
//! `export` takes a law to the drive (cam tables, segments, the drive's
//! rebuilt law re-simulated); `doctor` checks the backends. `observe` carries progress
//! and notices back to the caller: the library prints nothing. All
//! quantities are SI inside; degrees and rpm only at the edges. The model is
//! defined in `docs/model.md`.

pub mod config;
pub mod doctor;
pub mod error;
pub mod export;
pub mod files;
pub mod identify;
pub mod law;
pub mod machine;
pub mod multi;
pub mod numeric;
pub mod observe;
pub mod opt;
pub mod report;
pub mod rng;
pub mod sim;
pub mod sweep;
pub mod trace;

pub use error::{Error, Result};
