//! Property test: random and mutated machine, profile and sweep files and
//! mechanism tables never make the loaders or the simulator panic; a loader
//! either refuses with an input error or gives a value whose simulation is an
//! input error, a reported divergence, or a finite result whose ledger closes.

use ecocam::config::Source;
use ecocam::law::Profile;
use ecocam::machine::Machine;
use ecocam::sim::{simulate, SimOptions};
use ecocam::Error;
use proptest::prelude::*;
use std::path::Path;

const NASTY: [&str; 14] =
    ["0", "-1", "1e300", "-1e300", "1e-300", "nan", "inf", "1e9", "1e-9", "\"x\"", "[]", "99999999999999999999", "0.0001", "-0.0"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// One mutation of a text: (kind, position, pick) chosen by proptest.
fn mutate(text: &str, kind: u8, pos: usize, pick: usize) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return text.to_string();
    }
    let i = pos % lines.len();
    match kind % 6 {
        0 => {
            lines.remove(i);
        }
        1 => {
            // Replace the first number of the line by a nasty value.
            let l = &lines[i];
            if let Some(s) = l.find(|c: char| c.is_ascii_digit()) {
                let e = l[s..].find(|c: char| !(c.is_ascii_alphanumeric() || c == '.' || c == '-' || c == '+')).map_or(l.len(), |e| s + e);
                lines[i] = format!("{}{}{}", &l[..s], NASTY[pick % NASTY.len()], &l[e..]);
            }
        }
        2 => {
            let d = lines[i].clone();
            lines.insert(i, d);
        }
        3 => lines[i].insert_str(0, ["# ", "[", "x = 1", "\u{feff}", "= ="][pick % 5]),
        4 => {
            let l = lines[i].clone();
            lines[i] = l.chars().take(pick % (l.len() + 1)).collect();
        }
        _ => lines.truncate(i),
    }
    lines.join("\n")
}

/// Simulate if the run is short (a mutated speed can ask for millions of ticks).
fn check_run(m: &Machine, p: &Profile) {
    let Ok(law) = p.build() else { return };
    if law.period / m.drive.t_i * (m.warmup_cycles as f64 + 1.0) > 40_000.0 {
        return;
    }
    match simulate(m, &law, &SimOptions::default()) {
        Ok(r) => {
            assert!(r.energy_j.is_finite() && r.peak_torque_nm.is_finite(), "non-finite result {r:?}");
            assert!(
                r.ledger_residual_j.abs() <= 1e-6 * r.ledger.total().abs().max(r.energy_j.abs()) + 1e-6,
                "ledger residual {}",
                r.ledger_residual_j
            );
        }
        Err(Error::Input(_)) | Err(Error::Diverged(_)) => {}
        Err(e) => panic!("unexpected error kind: {e}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_machine_files(kind in 0u8..6, pos in 0usize..200, pick in 0usize..100, kind2 in 0u8..6, pos2 in 0usize..200) {
        let text = std::fs::read_to_string(root().join("sweeps/reference/machine.toml")).unwrap();
        let t = mutate(&mutate(&text, kind, pos, pick), kind2, pos2, pick / 3);
        match Machine::from_toml(Source { file: "m.toml", text: &t }, Some(&root().join("sweeps/reference"))) {
            Ok(m) => check_run(&m, &Profile::reference()),
            Err(Error::Input(msg)) => prop_assert!(msg.contains("m.toml"), "{msg}"),
            Err(e) => prop_assert!(false, "not an input error: {e}"),
        }
    }

    #[test]
    fn mutated_profile_files(kind in 0u8..6, pos in 0usize..200, pick in 0usize..100, kind2 in 0u8..6, pos2 in 0usize..200) {
        let text = std::fs::read_to_string(root().join("sweeps/reference/profile-cubic.toml")).unwrap();
        let t = mutate(&mutate(&text, kind, pos, pick), kind2, pos2, pick / 3);
        match Profile::from_toml(Source { file: "p.toml", text: &t }) {
            Ok(p) => check_run(&Machine::reference(), &p),
            Err(Error::Input(msg)) => prop_assert!(msg.contains("p.toml"), "{msg}"),
            Err(e) => prop_assert!(false, "not an input error: {e}"),
        }
    }

    #[test]
    fn mutated_gear_machines_and_design_sweeps(kind in 0u8..6, pos in 0usize..1400, pick in 0usize..100, which in 0u8..3) {
        // The drive-train machine, the design sweep and the catalogue: input
        // errors naming their file, or designs whose cycles close their ledger.
        let (file, name) = [("sweeps/gear/machine.toml", "m.toml"), ("sweeps/gear.toml", "s.toml"), ("sweeps/gear/motors.toml", "c.toml")][which as usize];
        let text = std::fs::read_to_string(root().join(file)).unwrap();
        let t = mutate(&text, kind, pos % text.len().max(1), pick);
        let src = Source { file: name, text: &t };
        let r = match which {
            0 => Machine::from_toml(src, None).map(|m| check_run(&m, &Profile::reference())),
            1 => ecocam::sweep::Sweep::from_toml(src, Some(&root().join("sweeps"))).map(|sw| {
                let pts = sw.points();
                assert!(!pts.is_empty());
                check_run(sw.machine_of(&pts[pts.len() / 2]), &Profile::reference());
            }),
            _ => ecocam::sweep::design::Catalogue::from_toml(src).map(|_| ()),
        };
        match r {
            Ok(()) => {}
            Err(Error::Input(msg)) => prop_assert!(msg.contains(name) || msg.contains("gear/"), "{msg}"),
            Err(e) => prop_assert!(false, "not an input error: {e}"),
        }
    }

    #[test]
    fn mutated_sweep_files(kind in 0u8..6, pos in 0usize..200, pick in 0usize..100) {
        let text = std::fs::read_to_string(root().join("sweeps/map.toml")).unwrap();
        let t = mutate(&text, kind, pos, pick);
        match ecocam::sweep::Sweep::from_toml(Source { file: "s.toml", text: &t }, Some(&root().join("sweeps"))) {
            Ok(sw) => prop_assert!(!sw.points().is_empty()),
            Err(Error::Input(_)) => {}
            Err(e) => prop_assert!(false, "not an input error: {e}"),
        }
    }

    #[test]
    fn random_mechanism_tables(n in 0usize..40, seed in 0u64..1000, bad_row in 0usize..40, nasty in 0usize..14) {
        // A valid-looking table (constant J plus a harmonic), one cell possibly nasty.
        let mut s = String::from("theta_deg,j_kgm2,dj_kgm2_per_rad,dw_nm\n");
        for i in 0..n {
            let th = i as f64 * 360.0 / n.max(1) as f64;
            let a = th.to_radians();
            let k = (seed % 7) as f64 * 0.01;
            let j = format!("{}", 0.05 + k * a.cos());
            let cells = [format!("{th}"), j, format!("{}", -k * a.sin()), format!("{}", (seed % 3) as f64 * a.sin())];
            let mut cells = cells.to_vec();
            if i == bad_row {
                cells[(seed % 4) as usize] = NASTY[nasty].to_string();
            }
            s += &(cells.join(",") + "\n");
        }
        match ecocam::machine::file::parse_table("t.csv", &s) {
            Ok(t) => {
                let mut m = Machine::reference();
                m.mechanism = ecocam::machine::Mechanism::Table(t);
                check_run(&m, &Profile::reference().with_rpm(1500.0).unwrap());
            }
            Err(Error::Input(msg)) => prop_assert!(msg.contains("t.csv"), "{msg}"),
            Err(e) => prop_assert!(false, "not an input error: {e}"),
        }
    }
}
