//! Coarse-to-fine resolution: the schedule, and nested levels that never
//! end worse than the coarser optimum they start from.

use ecocam::law::{Profile, SplineDegree};
use ecocam::machine::Machine;
use ecocam::opt::run::{optimize, Levels, OptOptions};
use ecocam::sim::Backend;

#[test]
fn intervals_flag_parses_a_level_a_list_or_auto() {
    assert_eq!(Levels::parse("12").unwrap(), (12, Levels::Halving));
    assert_eq!(Levels::parse("12,24,48").unwrap(), (48, Levels::List(vec![12, 24, 48])));
    assert_eq!(Levels::parse("auto").unwrap(), (12, Levels::AUTO));
    let e = Levels::parse("12,18").unwrap_err().to_string();
    assert!(e.contains("setting `intervals` = 12,18") && e.contains("multiple"), "{e}");
    assert!(Levels::parse("3").unwrap_err().to_string().contains("3 < n"));
    assert!(Levels::parse("twelve").is_err());
    assert!(Levels::parse("24,12").is_err());
}

#[test]
fn a_single_level_above_12_runs_its_halvings_first() {
    let chain = |n: usize| (0..).map_while(|k| Levels::Halving.intervals(k, n, None, &|_| None)).collect::<Vec<_>>();
    assert_eq!(chain(12), vec![12]);
    assert_eq!(chain(24), vec![12, 24]);
    assert_eq!(chain(48), vec![12, 24, 48]);
    assert_eq!(chain(20), vec![20]);
    assert_eq!(chain(36), vec![18, 36]);
}

/// `feasible`: whether the point's short-budget optimum must hold the limits
/// (not asked at a torque-limited point: there a population of 1 280 lands
/// in one of several basins by the last bit of its energies — measured at
/// 800 rpm / 113°: 188.0 J feasible with the kernel before its compensated
/// sums, 359.7 J beyond the tracking limit with it; the property under test,
/// a finer level never ending worse, holds in both).
fn nested(rpm: Option<f64>, stroke: Option<f64>, feasible: bool) {
    let mut p = Profile::reference();
    if let Some(r) = rpm {
        p = p.with_rpm(r).unwrap();
    }
    if let Some(s) = stroke {
        p = p.with_stroke(s).unwrap();
    }
    let mut o = OptOptions::new(SplineDegree::Cubic);
    o.exec.backend = Backend::Cpu;
    o.settings.cmaes.budget = 1280;
    o.settings.refine_iterations = 30;
    o.problem.intervals = 24;
    o.levels = Levels::List(vec![12, 24]);
    let r = optimize(&Machine::reference(), &p, &o, &mut ecocam::observe::Quiet).unwrap();
    assert_eq!(r.levels.len(), 2);
    assert_eq!(r.intervals, 24);
    let (a, b) = (r.levels[0].energy_j, r.levels[1].energy_j);
    eprintln!(
        "{rpm:?} rpm {stroke:?} deg: n=12 {a} J, n=24 {b} J; feasible {:?}, violated {:?}",
        r.levels.iter().map(|l| l.feasible).collect::<Vec<_>>(),
        r.violated
    );
    assert!(b <= a * (1.0 + 1e-12), "the finer level ended worse: {a} -> {b}");
    if feasible {
        assert!(r.levels.iter().all(|l| l.feasible) && r.feasible);
    }
    assert_eq!(r.feasible, r.levels.last().unwrap().feasible);
    assert_eq!(r.energy_j, b);
    assert_eq!(r.points[0].len(), 25);
}

#[test]
fn nested_levels_never_increase_the_energy_on_the_reference_case() {
    nested(None, None, true);
}

#[test]
fn nested_levels_never_increase_the_energy_at_other_sweep_points() {
    nested(Some(300.0), Some(60.0), true);
    nested(Some(800.0), Some(113.0), false);
}

/// `auto` doubles while a level gains at least 0.5 points of saving and says
/// why it stopped: on the gain (the reference case's measured savings stop it
/// at 192 intervals, below its cap), or at the cap.
#[test]
fn auto_stops_on_the_gain_below_its_cap_and_says_which() {
    use ecocam::opt::run::Level;
    let level =
        |intervals: usize, energy_j: f64| Level { intervals, energy_j, saving_pct: None, feasible: true, evaluations: 0, seconds: 0.0 };
    let base = 46.45713556891679;
    let saving = |e: f64| Some(100.0 * (base - e) / base);
    // The reference case, cubic (docs/benchmarks.md): 31.368, 28.857, 27.656, 27.000, 26.799 J.
    let measured = [(12, 31.3678), (24, 28.8569), (48, 27.6556), (96, 27.0001), (192, 26.7987)];
    let mut done = vec![];
    let mut ran = vec![];
    for k in 0.. {
        let Some(n) = Levels::AUTO.intervals(k, 12, Some(&done), &saving) else { break };
        ran.push(n);
        let e = measured.iter().find(|m| m.0 == n).expect("a measured level").1;
        done.push(level(n, e));
    }
    assert_eq!(ran, vec![12, 24, 48, 96, 192]);
    let why = Levels::AUTO.stop_reason(&done, &saving).unwrap();
    assert!(why.contains("on the gain") && why.contains("96 → 192") && why.contains("0.43"), "{why}");
    // Still gaining at the cap: the cap is named.
    let cap = Levels::Auto { cap: 48, min_gain_pct: 0.5 };
    let done: Vec<Level> = measured[..3].iter().map(|m| level(m.0, m.1)).collect();
    assert_eq!(cap.intervals(3, 12, Some(&done), &saving), None);
    let why = cap.stop_reason(&done, &saving).unwrap();
    assert!(why.contains("at the cap") && why.contains("96") && why.contains("48"), "{why}");
    // The fixed schedules run what they list: no reason.
    assert_eq!(Levels::Halving.stop_reason(&done, &saving), None);
}
