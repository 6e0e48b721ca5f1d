//! The command line: JSON interfaces of `simulate` and `doctor`.

use std::process::Command;

fn run(args: &[&str]) -> (i32, serde_json::Value, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_ecocam")).args(args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    let v = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("json: {e}: {}\n{err}", String::from_utf8_lossy(&o.stdout)));
    (o.status.code().unwrap(), v, err)
}

#[test]
fn simulate_json_has_the_promised_keys() {
    let (code, v, _) = run(&["simulate", "--json"]);
    assert_eq!(code, 0);
    for k in ["energy_j", "peak_torque_nm", "max_tracking_error_rad", "rms_current_a", "ledger", "backend"] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    for k in ["copper_j", "friction_j", "brake_j", "kinetic_j", "potential_j", "magnetic_j", "capacitor_j"] {
        assert!(v["ledger"][k].is_f64(), "missing ledger.{k}");
    }
    assert!((v["energy_j"].as_f64().unwrap() - 46.46).abs() < 0.1);
}

#[test]
fn simulate_backends_agree_on_the_reference_case() {
    let (_, r, _) = run(&["simulate", "--json", "--backend", "reference"]);
    let (_, c, _) = run(&["simulate", "--json", "--backend", "cpu"]);
    assert_eq!(c["backend"], "cpu");
    let (er, ec) = (r["energy_j"].as_f64().unwrap(), c["energy_j"].as_f64().unwrap());
    assert!((er - ec).abs() < 1e-4 * er, "{er} vs {ec}");
    // A law the batch kernels cannot take is a clear input error.
    let o = Command::new(env!("CARGO_BIN_EXE_ecocam")).args(["simulate", "--backend", "cpu", "--law", "cycloidal"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("piecewise polynomials"));
}

#[test]
fn doctor_json_reports_backends() {
    let (code, v, err) = run(&["doctor", "--candidates", "24", "--json"]);
    assert_eq!(code, 0, "{err}");
    assert!(v["adapters"].is_array());
    assert!(v.get("bit_mismatches").is_some());
    let gpu = !v["gpu"].is_null();
    if gpu {
        assert_eq!(v["bit_mismatches"], 0, "CPU and GPU differ: {}", v["first_mismatch"]);
    } else {
        assert!(v["bit_mismatches"].is_null());
    }
    for b in ["reference", "cpu"] {
        assert!(v["backends"][b]["candidates_per_s"].as_f64().unwrap() > 0.0);
    }
    let d = v["backends"]["cpu"]["max_rel_diff_vs_reference"].as_f64().unwrap();
    assert!(d < 1e-2, "cpu vs reference {d}");
    assert!(v["backends"]["reference"]["max_rel_diff_vs_reference"].is_null());
}

/// `ECOCAM_GPU_CHUNK` splits doctor's batch into double-buffered chunks with
/// the bits of one call; a value that is not a positive whole number is an
/// input error naming the variable, before any work. Skips without an
/// adapter unless ECOCAM_REQUIRE_GPU=1.
#[test]
fn doctor_checks_the_chunked_gpu_path_and_names_a_bad_chunk_setting() {
    let doctor = |chunk: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_ecocam"))
            .env("ECOCAM_GPU_CHUNK", chunk)
            .args(["doctor", "--candidates", "24", "--json"])
            .output()
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
        (o.status.code().unwrap(), v, String::from_utf8_lossy(&o.stderr).to_string())
    };
    for bad in ["lots", "-1", "1e7", "0"] {
        let (code, v, err) = doctor(bad);
        assert_eq!(code, 2, "ECOCAM_GPU_CHUNK={bad}: {err}");
        assert!(v.is_null(), "no report for a refused setting");
        assert!(err.contains(&format!("ECOCAM_GPU_CHUNK = \"{bad}\": must be a positive whole number")), "{err}");
    }
    let (code, v, err) = doctor("10");
    if v["gpu"].is_null() {
        assert!(std::env::var("ECOCAM_REQUIRE_GPU").map_or(true, |v| v != "1"), "ECOCAM_REQUIRE_GPU=1 but no GPU: {err}");
        return;
    }
    assert_eq!(code, 0, "{err}");
    assert_eq!((v["gpu"]["chunk"].as_u64(), v["gpu"]["chunks"].as_u64()), (Some(10), Some(3)));
    assert_eq!(v["bit_mismatches"], 0, "chunked GPU and CPU differ: {}", v["first_mismatch"]);
}

#[test]
fn optimize_rejects_bad_flags() {
    for (args, needle) in [
        (vec!["optimize", "--intervals", "3"], "--intervals 3"),
        (vec!["optimize", "--torque-limit-nm=-1"], "--torque-limit-nm -1"),
        (vec!["optimize", "--cam-step-deg", "0"], "--cam-step-deg"),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_ecocam")).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(needle), "{args:?}");
    }
}

#[test]
fn gpu_backend_without_adapter_is_a_clear_error_and_auto_falls_back() {
    let o = Command::new(env!("CARGO_BIN_EXE_ecocam"))
        .env("ECOCAM_ADAPTER", "no-such-adapter")
        .args(["simulate", "--backend", "gpu"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(4));
    // With adapters on the machine (llvmpipe in CI) the name that matches none
    // is said, with the adapters there are; without any, that there is none.
    let err = String::from_utf8_lossy(&o.stderr);
    let named = err.contains("ECOCAM_ADAPTER=\"no-such-adapter\" matches none of this machine's GPU adapters (");
    assert!(named || err.contains("no GPU adapter found"), "{err}");
    if std::env::var("ECOCAM_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        assert!(named, "an adapter exists here (ECOCAM_REQUIRE_GPU=1): {err}");
    }
    let (code, v, _) = {
        let o = Command::new(env!("CARGO_BIN_EXE_ecocam"))
            .env("ECOCAM_ADAPTER", "no-such-adapter")
            .args(["simulate", "--backend", "auto", "--json"])
            .output()
            .unwrap();
        (o.status.code().unwrap(), serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap(), ())
    };
    assert_eq!(code, 0);
    assert_eq!(v["backend"], "cpu");
}
