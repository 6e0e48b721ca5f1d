//! Chained sweeps: each point starts from its chain neighbour's optimum; the
//! bits do not depend on threads, resume or shards (which own whole chains);
//! a chained point is never worse on the f64 reference than the law it started
//! from; bad `[chain]` tables are clear errors.

use std::path::{Path, PathBuf};

mod common;
use common::{ecocam, rows};

/// 2 speeds × 3 strokes, chained along the strokes; short stages (cheap).
fn chained(dir: &Path, chain: &str) -> PathBuf {
    let f = dir.join("chain.toml");
    std::fs::write(
        &f,
        format!("name = \"c\"\naction = \"optimize\"\nseed = 5\nbackend = \"cpu\"\nbudget = 256\n[axes]\nrpm = [300.0, 600.0]\nstroke_deg = [60.0, 80.0, 100.0]\n{chain}\n"),
    )
    .unwrap();
    f
}

const CHAIN: &str = "[chain]\niterations = 6\ninfeasible_iterations = 4";

fn sweep(file: &Path, out: &Path, args: &[&str]) -> std::process::Output {
    ecocam().arg("sweep").arg(file).arg("--out").arg(out).arg("--quiet").args(args).output().unwrap()
}

fn ok(o: &std::process::Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn chained_points_start_from_their_neighbour_at_a_fraction_of_the_cost() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    ok(&sweep(&chained(d.path(), CHAIN), &out, &[]));
    let r = rows(&out);
    assert_eq!(r.len(), 6);
    // Points 0-2 are 300 rpm at 60, 80, 100°, points 3-5 the same at 600 rpm.
    for head in [0, 3] {
        assert!(r[head].get("chained_from").is_none(), "a chain's first point starts cold");
        assert!(r[head]["feasible"].as_bool().unwrap());
        for k in 1..3 {
            let p = &r[head + k];
            assert_eq!(p["chained_from"].as_u64(), Some((head + k - 1) as u64), "point {}: {p}", head + k);
            assert_eq!(p["variables"].as_array().unwrap().len(), r[head]["variables"].as_array().unwrap().len());
            // One generation and 6 SQP iterations of one or two seeds, against
            // the cold point's 256 + four seeds' refinement.
            assert!(p["evaluations"].as_u64().unwrap() * 2 < r[head]["evaluations"].as_u64().unwrap(), "{p}");
        }
    }
    // Energy grows with the stroke along each chain (kinetic energy ∝ stroke²).
    for c in [0, 3] {
        let e: Vec<f64> = (c..c + 3).map(|i| r[i]["energy_j"].as_f64().unwrap()).collect();
        assert!(e[0] < e[1] && e[1] < e[2], "{e:?}");
    }
}

#[test]
fn chained_bits_survive_threads_resume_and_shards() {
    let d = tempfile::tempdir().unwrap();
    let f = chained(d.path(), CHAIN);
    let whole = d.path().join("whole");
    ok(&sweep(&f, &whole, &[]));
    // One thread, one chain at a time.
    let one = d.path().join("one");
    ok(&ecocam()
        .env("RAYON_NUM_THREADS", "1")
        .arg("sweep")
        .arg(&f)
        .arg("--out")
        .arg(&one)
        .args(["--quiet", "--group", "1"])
        .output()
        .unwrap());
    assert_eq!(rows(&one), rows(&whole));
    // A lost point in the middle of a chain: the resumed run redoes it from
    // its predecessor's file and keeps its successor.
    let cut = d.path().join("cut");
    ok(&sweep(&f, &cut, &[]));
    std::fs::remove_file(cut.join("points/000001.json")).unwrap();
    std::fs::remove_file(cut.join("laws/000001-cubic.toml")).unwrap();
    ok(&sweep(&f, &cut, &["--resume"]));
    assert_eq!(rows(&cut), rows(&whole));
    assert_eq!(
        std::fs::read_to_string(cut.join("laws/000001-cubic.toml")).unwrap(),
        std::fs::read_to_string(whole.join("laws/000001-cubic.toml")).unwrap()
    );
    // Shards take whole chains: 1/2 the 300 rpm chain, 2/2 the 600 rpm one.
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    ok(&sweep(&f, &a, &["--shard", "1/2"]));
    ok(&sweep(&f, &b, &["--shard", "2/2"]));
    let idx = |dir: &Path| rows(dir).iter().map(|r| r["index"].as_u64().unwrap()).collect::<Vec<_>>();
    assert_eq!(idx(&a), vec![0, 1, 2]);
    assert_eq!(idx(&b), vec![3, 4, 5]);
    let merged = d.path().join("merged");
    ok(&ecocam().args(["merge", "--sweep"]).arg(&f).arg(&a).arg(&b).arg("--out").arg(&merged).output().unwrap());
    assert_eq!(rows(&merged), rows(&whole));
}

#[test]
fn a_spine_chains_the_first_points_and_shards_still_merge_into_the_whole() {
    let d = tempfile::tempdir().unwrap();
    let f = chained(d.path(), &format!("{CHAIN}\nspine = \"rpm\"\nspine_from = \"last\""));
    let whole = d.path().join("whole");
    ok(&sweep(&f, &whole, &[]));
    let r = rows(&whole);
    // 600 rpm / 60° (point 3) alone starts cold; 300 rpm / 60° starts from it.
    assert!(r[3].get("chained_from").is_none(), "{}", r[3]);
    assert_eq!(r[0]["chained_from"].as_u64(), Some(3), "{}", r[0]);
    assert!(r[0]["evaluations"].as_u64().unwrap() * 2 < r[3]["evaluations"].as_u64().unwrap(), "{} vs {}", r[0], r[3]);
    for i in [1, 2, 4, 5] {
        assert_eq!(r[i]["chained_from"].as_u64(), Some(i as u64 - 1));
    }
    // The spine's start is 600 rpm's optimum: z is stroke- and timing-relative,
    // so at 300 rpm (a quarter of the kinetic energy) it starts near its optimum.
    let (e300, e600) = (r[0]["energy_j"].as_f64().unwrap(), r[3]["energy_j"].as_f64().unwrap());
    assert!(e300 < e600, "{e300} J at 300 rpm, {e600} J at 600");
    // Shard 1/2 owns the 300 rpm chain: it computes 600 rpm / 60° in memory
    // (no file) and gets the same bits as the whole run.
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    ok(&sweep(&f, &a, &["--shard", "1/2"]));
    ok(&sweep(&f, &b, &["--shard", "2/2"]));
    assert!(!a.join("points/000003.json").exists() && !a.join("laws/000003-cubic.toml").exists());
    assert_eq!(rows(&a), r[..3].to_vec());
    assert_eq!(rows(&b), r[3..].to_vec());
    let merged = d.path().join("merged");
    ok(&ecocam().args(["merge", "--sweep"]).arg(&f).arg(&a).arg(&b).arg("--out").arg(&merged).output().unwrap());
    assert_eq!(rows(&merged), r);
    // One thread, one chain at a time; and a lost spine point redone on resume.
    let one = d.path().join("one");
    ok(&ecocam()
        .env("RAYON_NUM_THREADS", "1")
        .arg("sweep")
        .arg(&f)
        .arg("--out")
        .arg(&one)
        .args(["--quiet", "--group", "1"])
        .output()
        .unwrap());
    assert_eq!(rows(&one), r);
    std::fs::remove_file(one.join("points/000003.json")).unwrap();
    std::fs::remove_file(one.join("points/000000.json")).unwrap();
    ok(&sweep(&f, &one, &["--resume"]));
    assert_eq!(rows(&one), r);
}

#[test]
fn a_chained_folder_is_not_resumed_by_another_chain_or_a_cold_sweep() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    ok(&sweep(&chained(d.path(), CHAIN), &out, &[]));
    for other in [
        "",
        "[chain]\niterations = 7\ninfeasible_iterations = 4",
        "[chain]\naxis = \"rpm\"\niterations = 6\ninfeasible_iterations = 4",
        &format!("{CHAIN}\nspine = \"rpm\""),
        &format!("{CHAIN}\nrefine_345 = true"),
        &format!("{CHAIN}\nbroken_start_budget = 100"),
    ] {
        let o = sweep(&chained(d.path(), other), &out, &["--resume"]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{other}: {e}");
        assert!(e.contains("the chain differs"), "{other}: {e}");
    }
}

#[test]
fn a_chained_point_is_never_worse_on_f64_than_the_law_it_started_from() {
    use ecocam::opt::cam::{CamProblem, CamSpec};
    use ecocam::sim::{simulate, Backend, Evaluator, SimOptions};
    use ecocam::sweep::{point_profile, Sweep};
    let d = tempfile::tempdir().unwrap();
    let f = chained(d.path(), CHAIN);
    let out = d.path().join("o");
    ok(&sweep(&f, &out, &[]));
    let sw = Sweep::from_file(&f).unwrap();
    let points = sw.points();
    let r = rows(&out);
    let ev = std::sync::Arc::new(std::sync::Mutex::new(Evaluator::new(Backend::Cpu).unwrap()));
    let mut checked = 0;
    for row in &r {
        let Some(from) = row["chained_from"].as_u64() else { continue };
        let z: Vec<f64> = r[from as usize]["variables"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let p = &points[row["index"].as_u64().unwrap() as usize];
        let prof = point_profile(&sw.profile, p).unwrap();
        let cam = CamProblem::new(&sw.machine, &prof, &CamSpec::new(p.spline), ev.clone()).unwrap();
        // The neighbour's optimum mapped to this point's stroke and timing.
        let start = simulate(&sw.machine, &cam.profile_at(&z).build().unwrap(), &SimOptions::default()).unwrap();
        let e = row["energy_j"].as_f64().unwrap();
        // A start that breaks a limit here may lose to a feasible result.
        let start_ok = cam.constraints_of(&start).iter().all(|c| *c <= 1e-6);
        assert!(e <= start.energy_j || !start_ok, "point {}: {e} J, its start {} J", row["index"], start.energy_j);
        assert!(row["feasible"].as_bool().unwrap() || !start_ok, "a feasible start gives a feasible result: {row}");
        checked += 1;
    }
    assert_eq!(checked, 4);
}

#[test]
fn bad_chain_tables_are_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    let cases = [
        ("[chain]\naxis = \"spline\"", "chain.axis: `spline` cannot chain"),
        ("[chain]\naxis = \"dwell_deg\"", "chain.axis: `dwell_deg` is not an axis of this sweep (chainable axes: rpm, stroke_deg)"),
        ("[chain]\nbudget = -1", "chain.budget: value -1 must be >= 0"),
        ("[chain]\niterations = 0", "chain.iterations: value 0 must be >= 1"),
        ("[chain]\nlength = 3", "unknown field `length`"),
        ("[chain]\nspine = \"stroke_deg\"", "chain.spine: `stroke_deg` is the chain's own axis"),
        ("[chain]\nspine = \"spline\"", "chain.spine: `spline` cannot carry a spine (axes it can run along: rpm)"),
        ("[chain]\nspine = \"rpm\"\nspine_from = \"top\"", "chain.spine_from: `top`: must be \"first\" or \"last\""),
        ("[chain]\nspine_from = \"last\"", "chain.spine_from: needs a spine"),
        ("[chain]\nbroken_start_budget = -5", "chain.broken_start_budget: value -5 must be >= 0"),
    ];
    for (i, (chain, needle)) in cases.iter().enumerate() {
        let dir = d.path().join(format!("c{i}"));
        std::fs::create_dir_all(&dir).unwrap();
        let o = sweep(&chained(&dir, chain), &dir.join("o"), &[]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{chain}: {e}");
        assert!(e.contains(needle) && e.contains("chain.toml"), "{chain}: `{needle}` not in {e}");
    }
    let f = d.path().join("sim.toml");
    std::fs::write(&f, "name = \"s\"\naction = \"simulate\"\n[axes]\nrpm = [300.0, 600.0]\n[chain]\n").unwrap();
    let o = sweep(&f, &d.path().join("so"), &[]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(e.contains("chain") && e.contains("action = \"optimize\""), "{e}");
}

#[test]
fn the_default_chain_axis_is_the_last_and_the_shipped_map_chains_its_strokes() {
    use ecocam::sweep::chain::{chains, spines, ChainSpec, Spine};
    use ecocam::sweep::Sweep;
    let d = tempfile::tempdir().unwrap();
    let sw = Sweep::from_file(&chained(d.path(), "[chain]")).unwrap();
    assert_eq!(sw.chain.as_ref().unwrap().axis, "stroke_deg");
    // Axes listed the other way round: the last is rpm.
    let f = d.path().join("r.toml");
    std::fs::write(&f, "name = \"r\"\naction = \"optimize\"\n[axes]\nstroke_deg = [60.0, 80.0]\nrpm = [300.0, 600.0, 900.0]\n[chain]\n")
        .unwrap();
    let sw = Sweep::from_file(&f).unwrap();
    assert_eq!(sw.chain.as_ref().unwrap().axis, "rpm");
    assert_eq!(chains(&sw, sw.points()), vec![vec![0, 2, 4], vec![1, 3, 5]]);
    let map = Sweep::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/map.toml")).unwrap();
    assert_eq!(
        map.chain,
        Some(ChainSpec {
            axis: "stroke_deg".into(),
            budget: 0,
            iterations: 100,
            infeasible_iterations: 25,
            seeds: 1,
            spine: Some(Spine { axis: "rpm".into(), from_last: true }),
            refine_345: true,
            broken_start_budget: Some(6000)
        })
    );
    let points = map.points();
    let ch = chains(&map, &points);
    // One spine: the 20° points from 1000 rpm down.
    let sp = spines(&map, &ch);
    assert_eq!(sp.len(), 1);
    assert_eq!(sp[0].iter().map(|&i| points[i].rpm).collect::<Vec<_>>(), (1..=10).rev().map(|k| 100.0 * k as f64).collect::<Vec<_>>());
    assert!(sp[0].iter().all(|&i| points[i].stroke_deg == Some(20.0)));
    assert_eq!(ch.len(), 10);
    for c in &ch {
        assert_eq!(c.len(), 10);
        assert_eq!(points[c[0]].stroke_deg, Some(20.0));
        assert!(c.iter().all(|&i| points[i].rpm == points[c[0]].rpm));
        assert!(c.windows(2).all(|w| points[w[0]].stroke_deg < points[w[1]].stroke_deg));
    }
}
