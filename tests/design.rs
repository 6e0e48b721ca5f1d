//! Design sweeps: axes over machine keys and motor catalogues, their errors,
//! the ranking and Pareto front, and resume, shards, merge and fingerprints
//! exactly as for duty-cycle sweeps.

use ecocam::config::Source;
use ecocam::machine::Machine;
use ecocam::sweep::Sweep;
use std::path::{Path, PathBuf};
mod common;
use common::{ecocam, rows};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// A sweep from text, its relative paths from `sweeps/`.
fn sweep_of(text: &str) -> ecocam::Result<Sweep> {
    Sweep::from_toml(Source { file: "test.toml", text }, Some(&root().join("sweeps")))
}

fn err_of(text: &str) -> String {
    sweep_of(text).map(|_| ()).unwrap_err().to_string()
}

const HEAD: &str = "name = \"d\"\nmachine = \"gear/machine.toml\"\naction = \"simulate\"\n";

#[test]
fn a_machine_key_axis_crosses_the_duty_axes_with_designs_innermost() {
    let sw = sweep_of(&format!("{HEAD}[axes]\nrpm = [300.0, 500.0]\ngear.ratio = [1.0, 2.5]\n\"bus.capacitance_uf\" = [470.0, 1000.0]\n"))
        .unwrap();
    let pts = sw.points();
    assert_eq!(pts.len(), 8);
    // Designs innermost, axes in file order (the last fastest).
    assert_eq!(
        pts[0].key(),
        "rpm=300.0;stroke_deg=profile;dwell_deg=profile;spline=cubic;intervals=12;gear.ratio=1.0;bus.capacitance_uf=470.0"
    );
    assert_eq!(
        pts[3].key(),
        "rpm=300.0;stroke_deg=profile;dwell_deg=profile;spline=cubic;intervals=12;gear.ratio=2.5;bus.capacitance_uf=1000.0"
    );
    assert_eq!(pts[4].rpm, 500.0);
    assert_eq!(pts[0].duty_key(), pts[3].duty_key());
    // Each design's machine is the file with that value and nothing else changed.
    let base = Machine::from_file(&root().join("sweeps/gear/machine.toml")).unwrap();
    let m = sw.machine_of(&pts[3]);
    assert_eq!(m.gear.ratio, 2.5);
    assert!((m.bus.c - 1000e-6).abs() < 1e-18);
    let mut expect = base.clone();
    expect.gear.ratio = 2.5;
    expect.bus.c = m.bus.c;
    // The drive is given by bandwidths: the design's gains follow its plant (model §3a).
    expect.tune();
    assert_eq!(*m, expect);
    assert!(m.drive.kp_vel < base.drive.kp_vel, "ratio 2.5 reflects less inertia: a smaller K_P^v for the same bandwidth");
    assert_eq!(*sw.machine_of(&pts[0]), base);
    // A duty-cycle sweep keeps its keys (no design part).
    let duty = sweep_of("name = \"d\"\naction = \"simulate\"\n[axes]\nrpm = [300.0]\n").unwrap();
    assert_eq!(duty.points()[0].key(), "rpm=300.0;stroke_deg=profile;dwell_deg=profile;spline=cubic;intervals=12");
    assert!(duty.designs.is_none());
}

#[test]
fn bad_design_axes_name_the_axis_and_the_rule() {
    let e = err_of(&format!("{HEAD}[axes]\ngear.ratoi = [2.0]\n"));
    assert!(e.contains("axes.gear.ratoi") && e.contains("unknown field `ratoi`"), "{e}");
    let e = err_of(&format!("{HEAD}[axes]\ngear.ratio = [2.0, 0.0]\n"));
    assert!(e.contains("axes.gear.ratio") && e.contains("value 0") && e.contains("must lie in"), "{e}");
    let e = err_of(&format!("{HEAD}[axes]\ngearbox.ratio = [2.0]\n"));
    assert!(e.contains("no section [gearbox]"), "{e}");
    let e = err_of(&format!("{HEAD}[axes]\n\"bus.vbrake_v\" = [500.0]\n"));
    assert!(e.contains("axes.bus.vbrake_v") && e.contains("must be above vdc_v"), "{e}");
    let e = err_of(&format!("{HEAD}[axes]\n\"bus.capacitance_f\" = [1e-3]\n"));
    assert!(e.contains("given twice") && e.contains("capacitance_uf"), "{e}");
    let e = err_of(&format!("{HEAD}[axes]\nmotor = [\"R-1.0\"]\n"));
    assert!(e.contains("axes.motor") && e.contains("needs a catalogue"), "{e}");
    let e = err_of(&format!("{HEAD}[axes]\nmotor = {{ catalogue = \"gear/motors.toml\", names = [\"R-9\"] }}\n"));
    assert!(e.contains("no motor named `R-9`") && e.contains("R-0.25"), "{e}");
    let e = err_of(&format!("{HEAD}[axes]\ngear.ratio = \"two\"\n"));
    assert!(e.contains("axes.gear.ratio") && e.contains("list of numbers"), "{e}");
    // Integer keys take integral values.
    let sw = sweep_of(&format!("{HEAD}[axes]\n\"drive.n_sub\" = [2, 8]\n")).unwrap();
    assert_eq!(sw.machine_of(&sw.points()[1]).drive.n_sub, 8);
    let e = err_of(&format!("{HEAD}[axes]\n\"drive.n_sub\" = [2.5]\n"));
    assert!(e.contains("axes.drive.n_sub"), "{e}");
}

#[test]
fn catalogue_entries_obey_the_motor_rules() {
    use ecocam::sweep::design::Catalogue;
    let parse = |t: &str| Catalogue::from_toml(Source { file: "motors.toml", text: t }).map(|_| ()).unwrap_err().to_string();
    let good = "pole_pairs = 5\nresistance_ohm = 0.68\nld_mh = 10.35\nlq_mh = 10.35\nkt_nm_per_a = 3.23\ntorque_max_nm = 118.8\n";
    let e = parse(&format!("[[motor]]\n{good}"));
    assert!(e.contains("motor[1]") && e.contains("missing field `name`"), "{e}");
    let e = parse(&format!("[[motor]]\nname = \"A\"\n{good}[[motor]]\nname = \"A\"\n{good}"));
    assert!(e.contains("motor[2]") && e.contains("used twice"), "{e}");
    let e = parse(&format!("[[motor]]\nname = \"A\"\n{}", good.replace("0.68", "-1.0")));
    assert!(e.contains("motors.toml:4:18") && e.contains("motor[1] (`A`).resistance_ohm") && e.contains("must be > 0"), "{e}");
    let e = parse(&format!("[[motor]]\nname = \"A\"\n{good}rated_torque_nm = 200.0\n"));
    assert!(e.contains("rated_torque_nm") && e.contains("cannot exceed the peak"), "{e}");
    let e = parse(&format!("[[motor]]\nname = \"A\"\n{good}inertia = 1.0\n"));
    assert!(e.contains("unknown field `inertia`"), "{e}");
    let e = parse("notes = \"empty\"\nmotor = []\n");
    assert!(e.contains("at least one"), "{e}");
    // The shipped catalogue loads, every entry with its rotor inertia and rating.
    let c = Catalogue::from_file(&root().join("sweeps/gear/motors.toml")).unwrap();
    assert_eq!(c.names, ["R-0.25", "R-0.5", "R-1.0", "R-2.0"]);
}

/// With motor of the catalogue, ratio 1 and no gearbox losses the
/// shipped gear machine is the reference machine: the same cycle.
#[test]
fn the_gear_machine_with_r1_and_ratio_1_is_the_reference() {
    let text = std::fs::read_to_string(root().join("sweeps/gear/machine.toml")).unwrap();
    // With the reference drive's gains in place of the bandwidths (which give
    // K_I^dq = R_s ω_i instead of the reference's 26 000 V/(A s)).
    let gains =
        "kp_pos_per_s = 45.0\nkp_vel_as_per_rad = 25.0\nki_vel_a_per_rad = 1900.0\nkp_cur_v_per_a = 50.0\nki_cur_v_per_as = 26000.0\n";
    let text: String = text
        .lines()
        .filter(|l| !l.contains("bandwidth_rad_s =") && !l.starts_with("velocity_integral_ratio"))
        .map(|l| if l == "[drive]" { format!("[drive]\n{gains}") } else { format!("{l}\n") })
        .collect();
    let lossless = text
        .replace("inertia_kgm2 = 1.0e-4", "inertia_kgm2 = 0.0")
        .replace("viscous_nms_per_rad = 2.0e-4", "viscous_nms_per_rad = 0.0")
        .replace("coulomb_nm = 0.05 ", "coulomb_nm = 0.0 ");
    let m = Machine::from_toml(Source { file: "m.toml", text: &lossless }, None).unwrap();
    assert_eq!(m.gear.friction.mc, 0.0);
    let law = ecocam::law::Profile::reference().build().unwrap();
    let a = ecocam::sim::simulate(&m, &law, &Default::default()).unwrap();
    let b = ecocam::sim::simulate(&Machine::reference(), &law, &Default::default()).unwrap();
    assert!((a.energy_j - b.energy_j).abs() < 1e-9 * b.energy_j, "{} vs {}", a.energy_j, b.energy_j);
}

fn run(file: &Path, out: &Path, args: &[&str]) -> std::process::Output {
    ecocam().arg("sweep").arg(file).arg("--out").arg(out).arg("--quiet").args(args).output().unwrap()
}

/// A design sweep file in `dir` with the shipped gear machine and catalogue.
fn design_file(dir: &Path, action: &str, budget: usize, axes: &str) -> PathBuf {
    let s = root().join("sweeps");
    let f = dir.join("d.toml");
    std::fs::write(
        &f,
        format!(
            "name = \"d\"\nmachine = \"{}\"\naction = \"{action}\"\nseed = 5\nbackend = \"cpu\"\nbudget = {budget}\n[axes]\n{axes}\n",
            s.join("gear/machine.toml").display()
        )
        .replace("CAT", &s.join("gear/motors.toml").display().to_string()),
    )
    .unwrap();
    f
}

fn csv(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| l.split(',').map(str::to_string).collect()).collect()
}

/// `designs.csv` ranks the designs that meet every limit by energy, best
/// first, then lists the excluded ones with their reason; the Pareto front is
/// the non-dominated set of the feasible ones; the SVG shows them apart.
#[test]
fn designs_are_ranked_and_the_pareto_front_is_non_dominated() {
    let d = tempfile::tempdir().unwrap();
    let f =
        design_file(d.path(), "simulate", 0, "rpm = [300.0, 500.0]\ngear.ratio = [1.0, 2.0, 3.0, 4.0]\nmotor = { catalogue = \"CAT\" }");
    let out = d.path().join("out");
    let o = run(&f, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = csv(&out.join("designs.csv"));
    let h = &t[0];
    let col = |n: &str| h.iter().position(|c| c == n).unwrap_or_else(|| panic!("designs.csv lacks {n}: {h:?}"));
    let (duty, rank, energy, feasible, ratio, motor) =
        (col("duty_point"), col("rank"), col("energy_j"), col("feasible"), col("gear.ratio"), col("motor"));
    assert_eq!(t.len(), 1 + 2 * 16);
    let mut seen_excluded = false;
    let mut n_feasible = 0;
    for w in t[1..].windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if a[duty] != b[duty] {
            seen_excluded = false;
            continue;
        }
        if a[rank] == "-" {
            seen_excluded = true;
        }
        assert!(!(seen_excluded && b[rank] != "-"), "a ranked design after an excluded one: {b:?}");
        if b[rank] != "-" {
            let (ea, eb): (f64, f64) = (a[energy].parse().unwrap(), b[energy].parse().unwrap());
            assert!(ea <= eb, "ranked by energy: {ea} then {eb}");
            assert_eq!(b[rank].parse::<usize>().unwrap(), a[rank].parse::<usize>().unwrap() + 1);
        }
    }
    for r in &t[1..] {
        assert_eq!(r[rank] != "-", r[feasible] == "true");
        n_feasible += (r[feasible] == "true") as usize;
        if r[feasible] != "true" {
            assert!(r.join(",").contains("exceeded by"), "an excluded design names its limit: {r:?}");
        }
        assert!(["1.0", "2.0", "3.0", "4.0"].contains(&r[ratio].as_str()) && r[motor].starts_with("R-"));
    }
    assert!((4..32).contains(&n_feasible), "{n_feasible} feasible designs");
    // Pareto: front members are not dominated; every other feasible one is.
    let p = csv(&out.join("pareto.csv"));
    let (pd, pe, pt, pf, po) = (
        0,
        p[0].iter().position(|c| c == "energy_j").unwrap(),
        p[0].iter().position(|c| c == "peak_torque_nm").unwrap(),
        p[0].iter().position(|c| c == "feasible").unwrap(),
        p[0].iter().position(|c| c == "on_front").unwrap(),
    );
    let pts: Vec<(String, f64, f64, bool, bool)> =
        p[1..].iter().map(|r| (r[pd].clone(), r[pe].parse().unwrap(), r[pt].parse().unwrap(), r[pf] == "true", r[po] == "true")).collect();
    for a in pts.iter().filter(|a| a.3) {
        let dominated = pts.iter().any(|b| b.3 && b.0 == a.0 && b.1 <= a.1 && b.2 <= a.2 && (b.1 < a.1 || b.2 < a.2));
        assert_eq!(a.4, !dominated, "{a:?}");
    }
    assert!(pts.iter().all(|a| a.3 || !a.4), "an infeasible design is never on the front");
    assert!(pts.iter().filter(|a| a.4).count() >= 2);
    let svg = std::fs::read_to_string(out.join("pareto.svg")).unwrap();
    assert!(svg.contains("<circle") && svg.contains("excluded by") && svg.contains("duty point 1"), "pareto.svg");
    plots_inform(&svg, pts.len());
    // results.csv carries the design columns.
    let r = csv(&out.join("results.csv"));
    assert!(r[0].ends_with(&["rms_torque_nm".to_string(), "gear.ratio".to_string(), "motor".to_string()]), "{:?}", r[0]);
}

/// A design sweep resumes after a lost point to the same bits, its shards
/// merge to the whole run, and a changed catalogue is another run.
#[test]
fn design_sweeps_resume_shard_merge_and_fingerprint_like_the_others() {
    let d = tempfile::tempdir().unwrap();
    let cat = d.path().join("motors.toml");
    std::fs::copy(root().join("sweeps/gear/motors.toml"), &cat).unwrap();
    let f = design_file(
        d.path(),
        "optimize",
        192,
        &format!("rpm = [300.0]\ngear.ratio = [1.0, 2.0]\nmotor = {{ catalogue = \"{}\", names = [\"R-0.5\", \"R-1.0\"] }}", cat.display()),
    );
    let whole = d.path().join("whole");
    let o = run(&f, &whole, &["--group", "4"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let all = rows(&whole);
    assert_eq!(all.len(), 4);
    assert!(all.iter().all(|r| r["design"]["motor"].is_string() && r["energy_j"].is_number()));
    // The population stages of different machines share batches: one point at a time gives the same bits.
    let single = d.path().join("single");
    assert!(run(&f, &single, &["--group", "1"]).status.success());
    assert_eq!(rows(&single), all);
    // Resume after a lost point.
    std::fs::remove_file(whole.join("points/000002.json")).unwrap();
    assert!(run(&f, &whole, &["--resume"]).status.success());
    assert_eq!(rows(&whole), all);
    // Shards merged equal the whole.
    let (s1, s2) = (d.path().join("s1"), d.path().join("s2"));
    assert!(run(&f, &s1, &["--shard", "1/2"]).status.success());
    assert!(run(&f, &s2, &["--shard", "2/2"]).status.success());
    let merged = d.path().join("merged");
    let o = ecocam().arg("merge").arg("--sweep").arg(&f).arg("--out").arg(&merged).arg(&s1).arg(&s2).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows(&merged), all);
    assert!(merged.join("designs.csv").exists() && merged.join("pareto.svg").exists());
    // An edited catalogue is another machine: resume refuses and names it.
    let text = std::fs::read_to_string(&cat).unwrap().replace("resistance_ohm = 1.713", "resistance_ohm = 1.8");
    std::fs::write(&cat, text).unwrap();
    let o = run(&f, &whole, &["--resume"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("the machine differs"), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A plot that informs: ticks on 1-2-5 steps, every point named by a tooltip,
/// visible labels that never overlap one another.
fn plots_inform(svg: &str, n_points: usize) {
    let texts = |class: &str| -> Vec<(f64, f64, String, String)> {
        svg.split(&format!("<text class=\"{class}\" "))
            .skip(1)
            .map(|t| {
                let attr = |k: &str| t.split(&format!("{k}=\"")).nth(1).and_then(|r| r.split('"').next()).unwrap_or("").to_string();
                let body = t.split('>').nth(1).unwrap().split('<').next().unwrap().to_string();
                (attr("x").parse().unwrap(), attr("y").parse().unwrap(), attr("text-anchor"), body)
            })
            .collect()
    };
    // Ticks: per axis (same y for x ticks, same x for y ticks) equal 1-2-5 steps.
    let ticks = texts("tick");
    let mut groups: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for (x, y, anchor, v) in &ticks {
        // One group per axis: x ticks share their y; y ticks their x and panel (300 px + 60 px gap from y = 40).
        let key = if anchor == "middle" { format!("x@{y}") } else { format!("y@{x}@{}", ((y - 40.0) / 360.0).floor()) };
        groups.entry(key).or_default().push(v.parse().unwrap_or_else(|_| panic!("tick `{v}`")));
    }
    assert!(groups.len() >= 2, "{groups:?}");
    for (k, v) in &groups {
        let mut v = v.clone();
        v.sort_by(f64::total_cmp);
        v.dedup();
        if v.len() < 2 {
            continue;
        }
        let step = v[1] - v[0];
        let m = step / 10f64.powf(step.log10().floor());
        assert!([1.0, 2.0, 5.0].iter().any(|c| (m - c).abs() < 1e-6), "{k}: step {step} of {v:?}");
        assert!(v.windows(2).all(|w| (w[1] - w[0] - step).abs() < 1e-6 * step), "{k}: {v:?}");
    }
    // Every point carries a tooltip.
    let titled = svg.matches("<title>").count();
    assert!(titled >= n_points, "{titled} tooltips for {n_points} points");
    // Labels (estimated with the placer's own width rule) never overlap.
    let boxes: Vec<[f64; 4]> = texts("label")
        .iter()
        .map(|(x, y, anchor, t)| {
            let w = 0.62 * 9.0 * t.chars().count() as f64;
            let x0 = match anchor.as_str() {
                "start" => *x,
                "end" => x - w,
                _ => x - w / 2.0,
            };
            [x0, y - 7.0, x0 + w, y + 1.0]
        })
        .collect();
    assert!(!boxes.is_empty());
    for (i, a) in boxes.iter().enumerate() {
        for b in &boxes[..i] {
            assert!(a[2] <= b[0] + 0.2 || b[2] <= a[0] + 0.2 || a[3] <= b[1] + 0.2 || b[3] <= a[1] + 0.2, "labels overlap: {a:?} {b:?}");
        }
    }
}
