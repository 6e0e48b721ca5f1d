//! Does the saving survive the drive? The designed law and the law the drive
//! rebuilds from its table, each simulated on the f64 reference and judged by
//! the one verdict (`opt::limits`); and the coarsest table that stays within
//! a given share of the designed energy and within every limit.

use super::rebuild::{from_table, Interp};
use super::segments;
use super::table::{min_intervals, validate_intervals, Frame, Table};
use super::{readback, Format};
use crate::error::{Error, Result};
use crate::law::MotionLaw;
use crate::machine::Machine;
use crate::multi::MultiAxis;
use crate::opt::limits::Limits;
use crate::sim::multi::simulate_laws;
use crate::sim::{simulate, simulate_phased, SimOptions, SimResult};
use rayon::prelude::*;
use serde::Serialize;

/// What to check: the axis, its designed law and limits, the export's frame,
/// and the machine around it when the axis is one of several on a bus.
pub struct Target<'a> {
    /// The axis's machine (its own bus).
    pub machine: &'a Machine,
    /// The designed law (mechanism side, the law's own frame).
    pub law: &'a MotionLaw,
    /// The limits every result is judged by.
    pub limits: Limits,
    /// Phase, side and units of the export.
    pub frame: Frame,
    /// The machine of several axes this one belongs to, and its index there.
    pub multi: Option<(&'a MultiAxis, usize)>,
}

/// One simulated law, as the comparison reports it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Figures {
    /// Mains energy per cycle [J] (the axis on its own bus).
    pub energy_j: f64,
    /// Peak |M_m| [N m].
    pub peak_torque_nm: f64,
    /// Max tracking error [rad].
    pub max_tracking_rad: f64,
    /// RMS motor torque [N m].
    pub rms_torque_nm: f64,
    /// Every limit holds and the machine follows the law.
    pub feasible: bool,
    /// The limits broken, the worst first.
    pub violations: Vec<String>,
}

/// The whole machine with the designed law and with the rebuilt one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MultiCheck {
    /// Mains energy of the machine on its common bus, designed [J].
    pub designed_energy_j: f64,
    /// … with this axis's rebuilt law [J].
    pub rebuilt_energy_j: f64,
    /// `100 (rebuilt − designed) / designed`.
    pub energy_change_pct: f64,
    /// Common brake energy, designed and rebuilt [J].
    pub designed_brake_j: f64,
    /// …
    pub rebuilt_brake_j: f64,
    /// Peak mains power, designed and rebuilt [W].
    pub designed_peak_grid_power_w: f64,
    /// …
    pub rebuilt_peak_grid_power_w: f64,
}

/// The designed law beside the law rebuilt from a table of `points` intervals.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Check {
    /// The interpolation.
    pub interp: Interp,
    /// Table intervals per cycle `N` (`N + 1` rows, the last closing the
    /// cycle); for `segments` the pieces.
    pub points: usize,
    /// Master step of the table [deg] (`None` for segments).
    pub step_deg: Option<f64>,
    /// The designed law.
    pub designed: Figures,
    /// The rebuilt law.
    pub rebuilt: Figures,
    /// `100 (rebuilt − designed) / designed` of the mains energy.
    pub energy_change_pct: f64,
    /// The machine, for an axis of several on one bus.
    pub machine: Option<MultiCheck>,
}

/// One table size the search tried.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Rung {
    /// Table intervals.
    pub points: usize,
    /// Mains energy of the rebuilt law [J] (`None`: the run failed).
    pub energy_j: Option<f64>,
    /// Its change from the designed energy [%].
    pub energy_change_pct: Option<f64>,
    /// Every limit holds.
    pub feasible: bool,
    /// Within the energy tolerance and feasible.
    pub passes: bool,
}

/// The coarsest table of one interpolation that keeps the design.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Coarsest {
    /// The interpolation.
    pub interp: Interp,
    /// The tolerance on the energy change [%].
    pub max_energy_loss_pct: f64,
    /// The fewest table intervals from which every ladder size up to twice
    /// as many holds: the size to use; `None` if none up to `cap` does.
    pub points: Option<usize>,
    /// The smallest ladder size that holds at all: sizes just above it may
    /// not (a drive's samples fall on other phases of the table's intervals).
    pub first_pass: Option<usize>,
    /// The check at `points`.
    pub check: Option<Check>,
    /// Largest table the search would try.
    pub cap: usize,
    /// Every size tried, ascending.
    pub ladder: Vec<Rung>,
}

/// Table sizes per octave of the search ladder: its sizes are 4.4 % apart.
pub const RUNGS_PER_OCTAVE: usize = 16;

impl Figures {
    fn of(r: &SimResult, limits: &Limits, designed: &MotionLaw, table: bool) -> Figures {
        // The tracking default is the designed law's (25 % of its smallest stroke).
        let v = limits.verdict(designed, r);
        let violations =
            if table { v.violations.iter().map(|s| s.replacen("of interval ", "of table interval ", 1)).collect() } else { v.violations };
        Figures {
            energy_j: r.energy_j,
            peak_torque_nm: r.peak_torque_nm,
            max_tracking_rad: r.max_tracking_error_rad,
            rms_torque_nm: r.rms_torque_nm,
            feasible: v.feasible,
            violations,
        }
    }
}

/// The change from `old` to `new` [%], relative to `old`, or to 1 µJ where
/// `old` is smaller (a law of 0 J is not a 0/0).
fn change_pct(new: f64, old: f64) -> f64 {
    100.0 * (new - old) / old.abs().max(1e-6)
}

impl Target<'_> {
    /// The designed law at the export's phase.
    pub fn designed(&self) -> Result<Figures> {
        let r = simulate_phased(self.machine, self.law, self.frame.tau_s(self.law), &SimOptions::default())?;
        Ok(Figures::of(&r, &self.limits, self.law, false))
    }

    /// The law a drive rebuilds by `interp` from a table of `n` intervals
    /// (ignored for `segments`), in the machine's master frame.
    pub fn rebuilt(&self, interp: Interp, n: usize) -> Result<MotionLaw> {
        match interp {
            Interp::Segments => {
                let p = segments::pieces(self.law, &self.frame)?;
                segments::rebuild(&p, self.law, &self.frame)
            }
            _ => {
                validate_intervals(self.law, n, "setting `points`")?;
                from_table(&Table::sample(self.law, n, self.frame.phase_deg), interp)
            }
        }
    }

    /// The designed law beside the rebuilt one.
    pub fn check(&self, interp: Interp, n: usize, designed: &Figures) -> Result<Check> {
        self.check_law(interp, self.rebuilt(interp, n)?, designed)
    }

    /// The designed law beside the law a drive rebuilds by `interp` from the
    /// file `text` written in `format` (a table of `n` intervals, or the
    /// segments): the file read back (`readback`), so its rounding and range
    /// are checked, not the law's idea of it.
    pub fn check_written(&self, interp: Interp, format: Format, text: &str, n: usize, designed: &Figures) -> Result<Check> {
        let law = match format {
            Format::Segments => {
                let written = segments::pieces(self.law, &self.frame)?;
                segments::rebuild(&readback::pieces(text, &written)?, self.law, &self.frame)?
            }
            _ => {
                validate_intervals(self.law, n, "setting `points`")?;
                let t = Table::sample(self.law, n, self.frame.phase_deg);
                from_table(&readback::table(format, text, &t, &self.frame)?, interp)?
            }
        };
        self.check_law(interp, law, designed)
    }

    /// The designed law beside `law`, the rebuilt one.
    fn check_law(&self, interp: Interp, law: MotionLaw, designed: &Figures) -> Result<Check> {
        let r = simulate(self.machine, &law, &SimOptions::default())?;
        let rebuilt = Figures::of(&r, &self.limits, self.law, interp != Interp::Segments);
        let points = law.segments[0].intervals;
        let machine = match self.multi {
            Some((m, a)) => Some(self.multi_check(m, a, &law)?),
            None => None,
        };
        Ok(Check {
            interp,
            points,
            step_deg: (interp != Interp::Segments).then(|| self.law.cycle_deg / points as f64),
            energy_change_pct: change_pct(rebuilt.energy_j, designed.energy_j),
            designed: designed.clone(),
            rebuilt,
            machine,
        })
    }

    fn multi_check(&self, m: &MultiAxis, a: usize, rebuilt: &MotionLaw) -> Result<MultiCheck> {
        let mut laws = m.laws()?;
        let mut phases: Vec<f64> = m.axes.iter().map(|x| x.phase_deg).collect();
        laws[a] = self.law.clone();
        phases[a] = self.frame.phase_deg;
        let d = simulate_laws(m, &laws, &phases, &SimOptions::default())?;
        // The rebuilt law is already in the machine's master frame.
        laws[a] = rebuilt.clone();
        phases[a] = 0.0;
        let r = simulate_laws(m, &laws, &phases, &SimOptions::default())?;
        Ok(MultiCheck {
            designed_energy_j: d.energy_j,
            rebuilt_energy_j: r.energy_j,
            energy_change_pct: change_pct(r.energy_j, d.energy_j),
            designed_brake_j: d.brake_j,
            rebuilt_brake_j: r.brake_j,
            designed_peak_grid_power_w: d.peak_grid_power_w,
            rebuilt_peak_grid_power_w: r.peak_grid_power_w,
        })
    }

    /// One rung of the search: a table size and whether it keeps the design.
    fn rung(&self, interp: Interp, n: usize, designed: &Figures, tol_pct: f64) -> Result<Rung> {
        let law = self.rebuilt(interp, n)?;
        match simulate(self.machine, &law, &SimOptions::default()) {
            Ok(r) => {
                let f = Figures::of(&r, &self.limits, self.law, true);
                let pct = change_pct(f.energy_j, designed.energy_j);
                Ok(Rung {
                    points: n,
                    energy_j: Some(f.energy_j),
                    energy_change_pct: Some(pct),
                    feasible: f.feasible,
                    passes: f.feasible && pct.abs() <= tol_pct,
                })
            }
            // A table so coarse the drive loses the law: a failed rung, not a failed search.
            Err(Error::Diverged(_)) => Ok(Rung { points: n, energy_j: None, energy_change_pct: None, feasible: false, passes: false }),
            Err(e) => Err(e),
        }
    }

    /// The fewest table intervals from which every size up to twice as many
    /// on the ladder (`RUNGS_PER_OCTAVE` per octave, from the law's own
    /// intervals) rebuilds a law within `tol_pct` % of the designed energy
    /// (either way: a cheaper rebuilt law is another law, not a saving) and
    /// within every limit. Monotone by construction: a looser tolerance
    /// passes every rung a tighter one does, so its answer is never larger.
    pub fn coarsest(&self, interp: Interp, tol_pct: f64, designed: &Figures) -> Result<Coarsest> {
        if !(tol_pct.is_finite() && tol_pct >= 0.0) {
            return Err(Error::input(format!("setting `max_energy_loss_pct` = {tol_pct}: must be a finite number >= 0")));
        }
        let cap = self.cap();
        if !designed.feasible {
            return Err(Error::Infeasible(format!(
                "the designed law itself breaks {}: no table keeps what the design does not hold",
                designed.violations.join("; ")
            )));
        }
        if interp == Interp::Segments {
            let c = self.check(interp, 0, designed)?;
            let pass = c.rebuilt.feasible && c.energy_change_pct.abs() <= tol_pct;
            return Ok(Coarsest {
                interp,
                max_energy_loss_pct: tol_pct,
                points: pass.then_some(c.points),
                first_pass: pass.then_some(c.points),
                check: Some(c),
                cap,
                ladder: vec![],
            });
        }
        let ladder = ladder(min_intervals(self.law), cap);
        let mut rungs: Vec<Rung> = vec![];
        let mut found = None;
        let mut run = 0;
        for chunk in ladder.chunks(RUNGS_PER_OCTAVE) {
            let rs: Vec<Result<Rung>> = chunk.par_iter().map(|n| self.rung(interp, *n, designed, tol_pct)).collect();
            for r in rs {
                let r = r?;
                run = if r.passes { run + 1 } else { 0 };
                rungs.push(r);
                if run == RUNGS_PER_OCTAVE + 1 {
                    found = Some(rungs[rungs.len() - run].points);
                    break;
                }
            }
            if found.is_some() {
                break;
            }
        }
        // At the cap a shorter run of passes to its end counts: no finer table is tried.
        if found.is_none() && run > 0 && rungs.last().is_some_and(|r| r.points == cap) {
            found = Some(rungs[rungs.len() - run].points);
        }
        let check = match found {
            Some(n) => Some(self.check(interp, n, designed)?),
            None => None,
        };
        let first_pass = rungs.iter().find(|r| r.passes).map(|r| r.points);
        Ok(Coarsest { interp, max_energy_loss_pct: tol_pct, points: found, first_pass, check, cap, ladder: rungs })
    }

    /// Largest table the search tries: four rows per current tick (finer
    /// tables rebuild the law between ticks the drive never samples), at
    /// least two octaves above the law's intervals.
    fn cap(&self) -> usize {
        let ticks = crate::sim::reference::ticks_per_cycle(self.machine, self.law);
        (4 * ticks).max(4 * min_intervals(self.law)).min(super::table::MAX_CAM_ROWS - 1)
    }
}

/// The search's table sizes: `⌈n0 · 2^(k/RUNGS_PER_OCTAVE)⌉`, `k = 0, 1, …`,
/// without repeats, up to `cap` (which closes the ladder).
pub fn ladder(n0: usize, cap: usize) -> Vec<usize> {
    let mut out: Vec<usize> = vec![];
    for k in 0.. {
        let n = ((n0 as f64) * 2f64.powf(k as f64 / RUNGS_PER_OCTAVE as f64)).ceil() as usize;
        let n = n.min(cap);
        if out.last() != Some(&n) {
            out.push(n);
        }
        if n >= cap {
            break;
        }
    }
    out
}
