//! From the design to the drive (`docs/export.md`): a law written as the cam
//! tables drives take (`write`), or as its own polynomial segments
//! (`segments`); the law a drive's cam engine rebuilds from them (`rebuild`:
//! linear, periodic cubic spline, quintic Hermite, segments), re-simulated on
//! the f64 reference beside the designed law, and the coarsest table that
//! keeps the saving (`check`).

pub mod check;
pub mod readback;
pub mod rebuild;
pub mod segments;
pub mod table;
pub mod write;

pub use check::{Check, Coarsest, Figures, Target};
pub use rebuild::Interp;
pub use segments::SegmentPiece;
pub use table::{Frame, Side, Table};
pub use write::Format;

pub(crate) const DEG: f64 = 180.0 / std::f64::consts::PI;
