//! The f64 check of an optimum: the winner simulated on the f64 reference as
//! its profile file gives it back, runners-up where it fails there.

use crate::error::Result;
use crate::law::Profile;
use crate::machine::Machine;
use crate::opt::cam::CamProblem;
use crate::opt::cmaes::RankKey;
use crate::sim::{simulate, SimOptions, SimResult};
use nalgebra::DVector;

/// The winner `cands[0]` checked on f64 and, where it fails there, the
/// f32-feasible runners-up in rank order up to the first that holds. The f32
/// peak torque can sit ~1e-3 below the f64 one where the current saturates:
/// a winner over the limit on f64 by 0.12 % was seen (1000 rpm / 66.7° of the
/// map) beside feasible runners-up.
pub(super) fn verified_in_rank_order<T>(
    cands: &[(RankKey, Vec<f64>)],
    mut verify: impl FnMut(&[f64]) -> Result<T>,
    holds: impl Fn(&T) -> bool,
) -> Result<Vec<T>> {
    let mut out: Vec<T> = vec![];
    for (i, (k, z)) in cands.iter().enumerate() {
        if i > 0 && k.infeasible {
            continue;
        }
        out.push(verify(z)?);
        if holds(out.last().expect("pushed")) {
            break;
        }
    }
    Ok(out)
}

/// A point simulated on the f64 reference as its profile file gives it back.
pub(super) struct F64Verdict {
    pub(super) z: Vec<f64>,
    pub(super) prof: Profile,
    pub(super) r: SimResult,
    pub(super) feasible: bool,
    pub(super) violations: Vec<String>,
}

pub(super) fn f64_verify(machine: &Machine, p: &CamProblem, z: &[f64]) -> Result<F64Verdict> {
    let prof = p.profile_at(z);
    let law = prof.build()?;
    let r = simulate(machine, &law, &SimOptions::default())?;
    let v = p.limits.verdict_with(&law, &r, p.lin_violation(&DVector::from_column_slice(z)));
    Ok(F64Verdict { z: z.to_vec(), prof, r, feasible: v.feasible, violations: v.violations })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only the winner is checked when it holds; otherwise the f32-feasible
    /// runners-up in rank order, up to the first that holds.
    #[test]
    fn runners_up_are_checked_on_f64_only_when_the_winner_fails_there() {
        let key = |infeasible: bool, v: f64| RankKey { infeasible, value: v };
        let cands: Vec<(RankKey, Vec<f64>)> = vec![
            (key(false, 1.0), vec![0.0]),
            (key(false, 2.0), vec![1.0]),
            (key(true, 0.5), vec![2.0]),
            (key(false, 3.0), vec![3.0]),
            (key(false, 4.0), vec![4.0]),
        ];
        let run = |holds_on_f64: &[f64]| {
            let mut seen = vec![];
            let out = verified_in_rank_order(
                &cands,
                |z| {
                    seen.push(z[0]);
                    Ok((z[0], holds_on_f64.contains(&z[0])))
                },
                |c| c.1,
            )
            .unwrap();
            assert_eq!(out.iter().map(|c| c.0).collect::<Vec<_>>(), seen);
            seen
        };
        assert_eq!(run(&[0.0, 1.0, 3.0]), vec![0.0], "a winner that holds is checked alone");
        assert_eq!(run(&[1.0, 3.0]), vec![0.0, 1.0], "the first runner-up that holds ends the checks");
        assert_eq!(run(&[2.0, 3.0]), vec![0.0, 1.0, 3.0], "an f32-infeasible runner-up is skipped");
        assert_eq!(run(&[]), vec![0.0, 1.0, 3.0, 4.0], "none holds: every f32-feasible one is checked");
    }
}
