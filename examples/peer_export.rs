//! Writes the CPU batch kernel's inputs and results for an outside peer
//! implementation of the spec (`scripts/peer/jax_peer.py`), so that both are
//! measured on the same work and checked against each other candidate by
//! candidate:
//!
//! ```text
//! cargo run --release --example peer_export -- DIR [N]
//! ```
//!
//! writes to DIR: `params.json` (the kernel constants, `layout::Params`),
//! `table.f32` (the mechanism table, `tab_n × 3 × 4` little-endian f32),
//! `pieces.f32` (per candidate and piece `c0..c5, t_start, inv_h`),
//! `out.f32` (the CPU batch's energy, peak torque, max tracking error and
//! copper energy per candidate) and `reference.f64` (the f64 reference's
//! energy for the first 16). The N candidates (default 256) are cubic n = 12
//! laws of the reference cycle (500 rpm) with via-points perturbed by up to
//! 3 % of the stroke; candidate 0 is the unperturbed law.

#![recursion_limit = "256"]

use ecocam::doctor::perturbed_spline;
use ecocam::law::{MotionLaw, Profile, SplineDegree};
use ecocam::machine::Machine;
use ecocam::rng::Rng;
use ecocam::sim::batch::{run_cpu, ArithMode, BatchMachine, Candidates};
use ecocam::sim::{simulate, SimOptions};
use std::io::Write;

fn laws(n: usize) -> Vec<MotionLaw> {
    let mut rng = Rng::new(17);
    // 3 % of the reference stroke (100°); candidate 0 unperturbed.
    (0..n).map(|i| perturbed_spline(Profile::reference(), SplineDegree::Cubic, 12, if i == 0 { 0.0 } else { 3.0 }, &mut rng)).collect()
}

fn write_f32(path: &std::path::Path, v: impl IntoIterator<Item = f32>) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    for x in v {
        f.write_all(&x.to_le_bytes())?;
    }
    f.flush()
}

fn main() -> std::io::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = std::path::PathBuf::from(args.next().expect("usage: peer_export DIR [N]"));
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(256);
    std::fs::create_dir_all(&dir)?;
    let m = Machine::reference();
    let bm = BatchMachine::new(&m);
    let laws = laws(n);
    let mut c = Candidates::default();
    for l in &laws {
        c.push(l, m.drive.t_i).unwrap();
    }
    let p = &bm.params;
    let h = &c.headers[0];
    assert!(c.headers.iter().all(|x| x.n_pieces == h.n_pieces && x.n_ticks == h.n_ticks), "one cycle shape per export");
    let params = serde_json::json!({
        "tab_n": p.tab_n, "n_sub": p.n_sub, "pos_every": p.pos_every, "vel_every": p.vel_every,
        "tab_scale": p.tab_scale, "fr_b": p.fr_b, "fr_mc": p.fr_mc, "fr_inv_weps": p.fr_inv_weps,
        "k_lambda": p.k_lambda, "k_rel": p.k_rel, "inv_k_lambda": p.inv_k_lambda,
        "inv_ld": p.inv_ld, "r_ld": p.r_ld, "plq_ld": p.plq_ld, "inv_lq": p.inv_lq, "r_lq": p.r_lq,
        "p_lq": p.p_lq, "ld": p.ld, "lambda": p.lambda, "k15r": p.k15r, "m_ld": p.m_ld, "m_lq": p.m_lq,
        "rs": p.rs, "i_max": p.i_max, "kp_pos": p.kp_pos, "kff_pos": p.kff_pos, "kp_vel": p.kp_vel,
        "ki_vel_tv": p.ki_vel_tv, "kp_cur": p.kp_cur, "ki_cur_ti": p.ki_cur_ti, "t_i": p.t_i,
        "h": p.h, "v_lim": p.v_lim, "v_lim2": p.v_lim2, "e_max": p.e_max, "warmup": p.warmup,
        "n_candidates": n, "n_pieces": h.n_pieces, "n_ticks": h.n_ticks, "period": h.period,
        "inv_period": h.inv_period, "ratio": p.ratio, "fr_mg": p.fr_mg, "cpu": ecocam::sim::batch::cpu_model(),
    });
    std::fs::write(dir.join("params.json"), serde_json::to_string_pretty(&params).unwrap())?;
    write_f32(&dir.join("table.f32"), bm.table.iter().flatten().copied())?;
    write_f32(&dir.join("pieces.f32"), c.pieces.iter().flat_map(|pc| pc.c.iter().copied().chain([pc.t_start, pc.inv_h])))?;
    let out = run_cpu(&bm, &c, ArithMode::default());
    write_f32(&dir.join("out.f32"), out.out.iter().flat_map(|o| [o.energy, o.peak_torque, o.max_track, o.copper]))?;
    let mut f = std::fs::File::create(dir.join("reference.f64"))?;
    for l in laws.iter().take(16) {
        f.write_all(&simulate(&m, l, &SimOptions::default()).unwrap().energy_j.to_le_bytes())?;
    }
    println!("{n} candidates, {} pieces, {} ticks a cycle; candidate 0: {} J (CPU batch)", h.n_pieces, h.n_ticks, out.out[0].energy);
    Ok(())
}
