//! Batch calls shared by problems refined side by side on a GPU: each SQP
//! iteration of every live problem puts its finite-difference laws into ONE
//! batch call instead of taking turns with small ones. A caller's laws wait
//! until every live participant has submitted (or left), then the last to
//! arrive runs them all. A candidate's result does not depend on which others
//! share its batch, so the bits are those of separate calls.

use crate::error::Result;
use crate::law::MotionLaw;
use crate::machine::Machine;
use crate::sim::batch::BatchMachine;
use crate::sim::{Evaluator, SimResult};
use std::collections::HashMap;
use std::sync::{Arc, Condvar, Mutex};

struct Pending {
    ticket: u64,
    machine: Arc<Machine>,
    bm: Arc<BatchMachine>,
    laws: Vec<MotionLaw>,
}

#[derive(Default)]
struct State {
    live: usize,
    next: u64,
    pending: Vec<Pending>,
    done: HashMap<u64, Vec<Result<SimResult>>>,
    /// Batch calls run, and laws in them (for the benchmark's report).
    calls: usize,
    laws: usize,
}

/// The shared batch calls of `participants` problems on one evaluator.
pub struct Lockstep {
    state: Mutex<State>,
    cv: Condvar,
    evaluator: Arc<Mutex<Evaluator>>,
}

impl Lockstep {
    /// A lockstep of `participants` problems (each must `leave` once done).
    pub fn new(participants: usize, evaluator: Arc<Mutex<Evaluator>>) -> Arc<Lockstep> {
        Arc::new(Lockstep { state: Mutex::new(State { live: participants, ..State::default() }), cv: Condvar::new(), evaluator })
    }

    /// Evaluate `laws` on `machine` with the others' of this round.
    pub fn evaluate(&self, machine: &Arc<Machine>, bm: &Arc<BatchMachine>, laws: &[MotionLaw]) -> Vec<Result<SimResult>> {
        let mut st = self.state.lock().expect("lockstep");
        let ticket = st.next;
        st.next += 1;
        st.pending.push(Pending { ticket, machine: machine.clone(), bm: bm.clone(), laws: laws.to_vec() });
        if st.pending.len() >= st.live {
            self.run_round(&mut st);
        }
        loop {
            if let Some(r) = st.done.remove(&ticket) {
                return r;
            }
            st = self.cv.wait(st).expect("lockstep");
        }
    }

    /// A participant is done: the others no longer wait for it.
    pub fn leave(&self) {
        let mut st = self.state.lock().expect("lockstep");
        st.live = st.live.saturating_sub(1);
        if !st.pending.is_empty() && st.pending.len() >= st.live {
            self.run_round(&mut st);
        }
    }

    /// Batch calls run so far and the laws they held.
    pub fn calls(&self) -> (usize, usize) {
        let st = self.state.lock().expect("lockstep");
        (st.calls, st.laws)
    }

    fn run_round(&self, st: &mut State) {
        let round = std::mem::take(&mut st.pending);
        // The distinct machines of the round, each with its preparation.
        let mut machines: Vec<(&Machine, Option<&BatchMachine>)> = vec![];
        let mut idx = vec![];
        for p in &round {
            let k = match machines.iter().position(|(m, _)| **m == *p.machine) {
                Some(k) => k,
                None => {
                    machines.push((&p.machine, Some(&p.bm)));
                    machines.len() - 1
                }
            };
            idx.push(k);
        }
        let on: Vec<(usize, &MotionLaw)> = round.iter().zip(&idx).flat_map(|(p, &k)| p.laws.iter().map(move |l| (k, l))).collect();
        let mut res = self.evaluator.lock().expect("evaluator").evaluate_on(&machines, &on).into_iter();
        st.calls += 1;
        st.laws += on.len();
        for p in &round {
            let r: Vec<Result<SimResult>> = (0..p.laws.len()).map(|_| res.next().expect("one result per law")).collect();
            st.done.insert(p.ticket, r);
        }
        self.cv.notify_all();
    }
}

/// Leaves its lockstep when dropped (a participant that fails or panics
/// must not keep the others waiting).
pub struct Participant(pub Arc<Lockstep>);

impl Drop for Participant {
    fn drop(&mut self) {
        self.0.leave();
    }
}
