//! ecocam: energy-optimal motion laws for servo-driven mechanisms.
//!
//! Modules follow the domain: `machine` (mechanism, motor, drive, bus, files),
//! `law` (cam laws, profiles), `sim` (the virtual prototype), `report` (tables,
//! CSV, SVG). All quantities are SI inside; degrees and rpm only at the edges.

pub mod config;
pub mod doctor;
pub mod error;
pub mod law;
pub mod machine;
pub mod opt;
pub mod report;
pub mod rng;
pub mod sim;
pub mod sweep;

pub use error::{Error, Result};
