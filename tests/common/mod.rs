//! Helpers shared by the integration tests (each test file includes this
//! module; not every file uses every helper).
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

/// A GPU to test on; `None` (the test then skips) without an adapter, unless
/// ECOCAM_REQUIRE_GPU=1 (CI sets it, with llvmpipe installed): then a panic.
pub fn gpu_or_skip() -> Option<ecocam::sim::gpu::Gpu> {
    match ecocam::sim::gpu::Gpu::new() {
        Ok(g) => Some(g),
        Err(e) => {
            if std::env::var("ECOCAM_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("ECOCAM_REQUIRE_GPU=1 but no GPU: {e}");
            }
            eprintln!("skipping: {e}");
            None
        }
    }
}

/// The binary, kept off any GPU.
pub fn ecocam() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ecocam"));
    c.env("ECOCAM_ADAPTER", "none-wanted-here");
    c
}

/// The rows of a sweep folder's `results.jsonl`, timing zeroed.
pub fn rows(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("results.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["seconds"] = serde_json::json!(0);
            v
        })
        .collect()
}
