fn main() {
    let m = ecocam::machine::Machine::reference();
    let law = ecocam::law::Profile::reference().build().unwrap();
    let r = ecocam::sim::simulate(&m, &law, &Default::default()).unwrap();
    println!("{:#?}", (r.energy_j, r.peak_torque_nm, r.max_tracking_error_rad, r.rms_current_a, r.ledger, r.ledger_residual_j));
}
