//! The layout shared by the host, the CPU kernel and `shaders/cycle.wgsl`:
//! `#[repr(C)]` + bytemuck structs whose WGSL twins have the same field names
//! in the same order (`tests/batch.rs` checks every field's offset and size
//! against the layout naga computes from the shader), the status codes, and
//! the bindings of the GPU kernel.

use bytemuck::{Pod, Zeroable};

/// Defines a struct shared with WGSL and its `FIELDS` (name, offset, size
/// in bytes, in declaration order), which `tests/batch.rs` compares with
/// the layout naga computes for the shader's struct of the same name.
macro_rules! shared {
    ($(#[$m:meta])* pub struct $name:ident { $($(#[$fm:meta])* pub $f:ident : $t:ty,)* }) => {
        $(#[$m])*
        pub struct $name { $($(#[$fm])* pub $f: $t,)* }
        impl $name {
            /// Every field: name, byte offset, byte size.
            pub const FIELDS: &'static [(&'static str, usize, usize)] = &[$((stringify!($f), std::mem::offset_of!($name, $f), std::mem::size_of::<$t>()),)*];
        }
    };
}

shared! {
/// Machine constants of the kernel, all derived on the host in f64 and rounded
/// once (`BatchMachine::with_table`). WGSL `struct Params`; the GPU holds one
/// per machine of a batch (`machines[header.machine]`). Symbols as in the
/// spec: `p` pole pairs, `λ_m` flux linkage, `h = T_i / n_sub` the RK4 step.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Params {
    /// Nodes of the mechanism table over one turn (a power of two).
    pub tab_n: u32,
    /// RK4 sub-steps per current period `n_sub` (model §4).
    pub n_sub: u32,
    /// `T_p / T_i`: a position tick every this many current ticks (model §3).
    pub pos_every: u32,
    /// `T_v / T_i`: a velocity tick every this many current ticks (model §3).
    pub vel_every: u32,
    /// `tab_n / (2π i)` [1/rad]: table nodes per radian of the motor shaft
    /// (the table spans one mechanism turn, model §1a).
    pub tab_scale: f32,
    /// Viscous friction on the motor shaft `b/i² + b_g` [N m s/rad] (model §1, §1a).
    pub fr_b: f32,
    /// Coulomb friction of the mechanism on the motor shaft `M_c/i` [N m] (model §1a).
    pub fr_mc: f32,
    /// `1/(i ω_ε)` [s/rad]: inverse regularisation speed of that term (model §1a).
    pub fr_inv_weps: f32,
    /// `3/2·p·λ_m` [N m/A]: torque per q-axis ampere (model §2).
    pub k_lambda: f32,
    /// `3/2·p·(L_d − L_q)` [N m/A²]: reluctance torque factor (model §2).
    pub k_rel: f32,
    /// `1/(3/2·p·λ_m)` [A/(N m)], for the static equilibrium (model §6).
    pub inv_k_lambda: f32,
    /// `1/L_d` [1/H].
    pub inv_ld: f32,
    /// `R_s/L_d` [1/s].
    pub r_ld: f32,
    /// `p·L_q/L_d` [1].
    pub plq_ld: f32,
    /// `1/L_q` [1/H].
    pub inv_lq: f32,
    /// `R_s/L_q` [1/s].
    pub r_lq: f32,
    /// `p/L_q` [1/H].
    pub p_lq: f32,
    /// `L_d` [H].
    pub ld: f32,
    /// `λ_m = √2 K_t/(3p)` [Wb] (model §2).
    pub lambda: f32,
    /// `3/2·R_s` [Ω]: copper power per `i_d² + i_q²` (model §6).
    pub k15r: f32,
    /// `3/4·L_d` [H]: magnetic energy per `i_d²` (model §6).
    pub m_ld: f32,
    /// `3/4·L_q` [H]: magnetic energy per `i_q²` (model §6).
    pub m_lq: f32,
    /// `R_s` [Ω], for `I_q = R_s i_q` at the static equilibrium (model §6).
    pub rs: f32,
    /// `i_max = M_max/(3/2·p·λ_m)` [A]: the q-current limit (model §3 step 2).
    pub i_max: f32,
    /// `(10·i_max)²` [A²]: beyond it a candidate has diverged.
    pub i_lim2: f32,
    /// `K_P^p` [1/s]: position gain (model §3 step 1).
    pub kp_pos: f32,
    /// `K_FF^p` [1]: velocity feed-forward (model §3 step 1).
    pub kff_pos: f32,
    /// `K_P^v` [A s/rad]: velocity gain (model §3 step 2).
    pub kp_vel: f32,
    /// `K_I^v·T_v` [A s/rad]: velocity integrator increment per rad/s of error.
    pub ki_vel_tv: f32,
    /// `K_P^dq` [V/A]: current gain (model §3 step 3).
    pub kp_cur: f32,
    /// `K_I^dq·T_i` [V/A]: current integrator increment per ampere of error.
    pub ki_cur_ti: f32,
    /// `T_i` [s]: current period, one tick.
    pub t_i: f32,
    /// `h = T_i/n_sub` [s]: RK4 step (model §4).
    pub h: f32,
    /// `h/2` [s].
    pub h_half: f32,
    /// `h/6` [s].
    pub h_sixth: f32,
    /// `v_lim = v̄_dc/√3` [V]: the voltage circle (model §3 step 3).
    pub v_lim: f32,
    /// `v_lim²` [V²].
    pub v_lim2: f32,
    /// `e_max = ½C(v_brake² − v̄_dc²)` [J]: where the brake clamps (model §5).
    pub e_max: f32,
    /// Warm-up cycles before the measured one (model §6).
    pub warmup: u32,
    /// Candidates of this dispatch (set per GPU chunk).
    pub n_candidates: u32,
    /// Interval slots per candidate in the `ivs` buffer.
    pub max_intervals: u32,
    /// Ticks per GPU dispatch (see cycle.wgsl); the CPU kernel ignores it.
    pub slice: u32,
    /// First node of this machine's table in the `tab` buffer (0 on the CPU,
    /// where each machine keeps its own table).
    pub tab_base: u32,
    /// Gear ratio `i` [1] (model §1a): `θ*_m = i θ*`, `ω*_m = i ω*`.
    pub ratio: f32,
    /// `1/i` [1]: the tracking error is reported mechanism-side, `|θ*_m − θ_m|/i`.
    pub inv_ratio: f32,
    /// Gearbox no-load (Coulomb) torque `M_g` [N m] (model §1a).
    pub fr_mg: f32,
    /// `1/ω_εg` [s/rad]: inverse regularisation speed of the gearbox's Coulomb term.
    pub fr_inv_wepsg: f32,
    /// Pads the struct to 16-byte units.
    pub pad1: u32,
}
}

shared! {
/// One candidate's cycle. WGSL `struct Header`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Header {
    /// Index of the candidate's first `Piece`.
    pub first_piece: u32,
    /// Pieces (intervals) of the law over one period.
    pub n_pieces: u32,
    /// Ticks per cycle `N = round(T/T_i)` (model §7).
    pub n_ticks: u32,
    /// The candidate's machine: its index in the batch's machines.
    pub machine: u32,
    /// Period `T` of the law [s].
    pub period: f32,
    /// `1/T` [1/s].
    pub inv_period: f32,
    /// Slave advance per cycle [rad] (0, or whole turns).
    pub advance: f32,
    /// `1/(2N)`, for the RMS current.
    pub inv_2n: f32,
    /// Delay of the law `τ` [s] (model §8): the law runs at `(t − τ) mod T`.
    pub tau: f32,
    /// Index of this candidate's first slot in the inverter-energy traces
    /// (`eins`: one per tick, warm-up included), or `NO_TRACE`.
    pub trace: u32,
}
}

shared! {
/// One polynomial piece (one interval of the law): `θ = Σ c_k u^k` [rad],
/// `u = (t − t_start)·inv_h`. WGSL `struct Piece`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Piece {
    /// Coefficients in the normalised variable `u ∈ [0, 1)` [rad].
    pub c: [f32; 6],
    /// Start of the piece within the period [s].
    pub t_start: f32,
    /// `1/duration` [1/s].
    pub inv_h: f32,
}
}

/// `Header::trace` of a candidate whose per-tick inverter energy is not kept.
pub const NO_TRACE: u32 = u32::MAX;

/// A candidate that ran its cycle to the end.
pub const STATUS_OK: u32 = 0;
/// A state became inf or NaN.
pub const STATUS_NONFINITE: u32 = 1;
/// `|i|` beyond 10 `i_max`.
pub const STATUS_OVERCURRENT: u32 = 2;

shared! {
/// What the kernel writes per candidate (f32, SI). WGSL `struct Out`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Out {
    /// `STATUS_*`.
    pub status: u32,
    /// Tick of the divergence (0 when ok).
    pub tick: u32,
    /// Mains energy `E_grid` of the measured cycle [J] (model §6).
    pub energy: f32,
    /// Peak `|M_m|` [N m].
    pub peak_torque: f32,
    /// Max `|θ* − θ|` at position ticks [rad].
    pub max_track: f32,
    /// RMS phase current [A].
    pub rms_current: f32,
    /// Copper energy [J].
    pub copper: f32,
    /// Friction energy [J].
    pub friction: f32,
    /// Brake energy [J].
    pub brake: f32,
    /// Change of kinetic energy over the cycle [J].
    pub kinetic: f32,
    /// Change of potential energy [J].
    pub potential: f32,
    /// Change of magnetic energy [J].
    pub magnetic: f32,
    /// Change of capacitor energy [J].
    pub capacitor: f32,
    /// RMS motor torque over the measured cycle [N m].
    pub rms_torque: f32,
    /// Energy into the inverter over the measured cycle `Σ E_in` [J] (model §4).
    pub inverter: f32,
    /// Padding to 64 bytes.
    pub pad2: f32,
}
}

shared! {
/// Everything the tick loop carries from one GPU dispatch to the next
/// (WGSL `struct Loop`): the host sizes the `states` buffer from this twin.
/// The CPU kernel runs one long loop and keeps these in registers.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Loop {
    /// θ [rad].
    pub th: f32,
    /// ω [rad/s].
    pub w: f32,
    /// i_d [A].
    pub id: f32,
    /// i_q [A].
    pub iq: f32,
    /// Velocity integrator `I_v` [A].
    pub i_v: f32,
    /// d-current integrator `I_d` [V].
    pub i_d_int: f32,
    /// q-current integrator `I_q` [V].
    pub i_q_int: f32,
    /// Held velocity reference [rad/s].
    pub w_ref: f32,
    /// Held q-current reference [A].
    pub iq_ref: f32,
    /// Capacitor energy above the rectifier level `e` [J].
    pub e_cap: f32,
    /// Mains energy so far [J].
    pub e_grid: f32,
    /// Copper energy so far [J].
    pub copper: f32,
    /// Friction energy so far [J].
    pub friction: f32,
    /// Brake energy so far [J].
    pub brake: f32,
    /// Peak torque so far [N m].
    pub peak: f32,
    /// Max tracking error so far [rad].
    pub track: f32,
    /// Σ(i_d² + i_q²) so far [A²].
    pub i2: f32,
    /// Kinetic energy at the start of the measured cycle [J].
    pub start_kin: f32,
    /// Potential energy at the start of the measured cycle [J].
    pub start_pot: f32,
    /// Magnetic energy at the start of the measured cycle [J].
    pub start_mag: f32,
    /// Capacitor energy at the start of the measured cycle [J].
    pub start_cap: f32,
    /// Σ M_m² so far [N² m²].
    pub t2: f32,
    /// Carry of θ's compensated update (`kahan_add`) [rad].
    pub c_th: f32,
    /// Carry of ω's compensated update [rad/s].
    pub c_w: f32,
    /// Carry of the mains energy sum [J].
    pub c_e_grid: f32,
    /// Carry of the copper energy sum [J].
    pub c_copper: f32,
    /// Carry of the friction energy sum [J].
    pub c_friction: f32,
    /// Carry of the brake energy sum [J].
    pub c_brake: f32,
    /// Carry of Σ(i_d² + i_q²) [A²].
    pub c_i2: f32,
    /// Carry of Σ M_m² [N² m²].
    pub c_t2: f32,
    /// Next tick to run (0: not started).
    pub k_next: u32,
    /// Piece cursor of the law.
    pub cur: u32,
    /// `STATUS_*`.
    pub status: u32,
    /// Tick of the divergence.
    pub tick_out: u32,
    /// Inverter energy so far [J].
    pub inverter: f32,
    /// Carry of the inverter energy sum [J].
    pub c_inverter: f32,
    /// Padding.
    pub pad5: u32,
    /// Padding.
    pub pad6: u32,
}
}

shared! {
/// One machine candidate of several axes on one bus (model §8), for
/// `bus_cycle`: its axes are the candidates `bus_axes[first .. first +
/// n_axes]`, in axis order, each with a trace. WGSL `struct BusHeader`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct BusHeader {
    /// Index of its first axis in `bus_axes`.
    pub first: u32,
    /// Its axes.
    pub n_axes: u32,
    /// Ticks per cycle `N` (the same for every axis).
    pub n_ticks: u32,
    /// Warm-up cycles before the measured one.
    pub warmup: u32,
    /// `e_max = ½C(v_brake² − v̄_dc²)` of the common bus [J] (model §5).
    pub e_max: f32,
    /// Machine candidates of this dispatch (set per GPU chunk).
    pub count: u32,
    /// Ticks per dispatch (see `bus.wgsl`); the CPU ignores it.
    pub slice: u32,
    /// Padding.
    pub pad1: u32,
}
}

shared! {
/// What `bus_cycle` writes per machine candidate (f32, SI). WGSL `struct BusOut`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct BusOut {
    /// Mains energy of the measured cycle `E_grid` [J].
    pub energy: f32,
    /// Brake energy of the measured cycle [J].
    pub brake: f32,
    /// Most mains energy one measured tick took [J] (÷ `T_i`: the peak mains power).
    pub peak_grid: f32,
    /// Change of capacitor energy over the measured cycle [J].
    pub capacitor: f32,
    /// Least capacitor energy after a measured tick [J].
    pub e_low: f32,
    /// Most capacitor energy after a measured tick [J].
    pub e_high: f32,
    /// Padding.
    pub pad1: f32,
    /// Padding.
    pub pad2: f32,
}
}

shared! {
/// What `bus_cycle` carries from one GPU dispatch to the next. WGSL `struct BusLoop`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct BusLoop {
    /// Capacitor energy `e` [J].
    pub e_cap: f32,
    /// Mains energy so far [J].
    pub e_grid: f32,
    /// Carry of its compensated sum.
    pub c_e_grid: f32,
    /// Brake energy so far [J].
    pub brake: f32,
    /// Carry of its compensated sum.
    pub c_brake: f32,
    /// Most mains energy of a tick so far [J].
    pub peak: f32,
    /// `e` at the start of the measured cycle [J].
    pub start_cap: f32,
    /// Least `e` so far [J].
    pub e_low: f32,
    /// Most `e` so far [J].
    pub e_high: f32,
    /// Next tick (0: not started).
    pub k_next: u32,
    /// Padding.
    pub pad1: u32,
    /// Padding.
    pub pad2: u32,
}
}

/// The bindings of `shaders/cycle.wgsl` (`@group(0) @binding(N)`), their one home
/// on the host side.
pub mod binding {
    /// `machines: array<Params>`, one per machine of the batch (read).
    pub const PARAMS: u32 = 0;
    /// `tab: array<vec4<f32>>`, the mechanism table (read).
    pub const TABLE: u32 = 1;
    /// `headers: array<Header>` (read).
    pub const HEADERS: u32 = 2;
    /// `pieces: array<Piece>` (read).
    pub const PIECES: u32 = 3;
    /// `outs: array<Out>` (read_write).
    pub const OUTS: u32 = 4;
    /// `ivs: array<vec2<f32>>`, per-interval (peak torque, tracking) (read_write).
    pub const IVS: u32 = 5;
    /// `states: array<Loop>` (read_write).
    pub const STATES: u32 = 6;
    /// `eins: array<f32>`, per-tick inverter energies of traced candidates (read_write).
    pub const EINS: u32 = 7;
    /// `bus_headers: array<BusHeader>` (read).
    pub const BUS_HEADERS: u32 = 8;
    /// `bus_axes: array<u32>`: the candidates of each machine's axes (read).
    pub const BUS_AXES: u32 = 9;
    /// `bus_outs: array<BusOut>` (read_write).
    pub const BUS_OUTS: u32 = 10;
    /// `bus_states: array<BusLoop>` (read_write).
    pub const BUS_STATES: u32 = 11;
    /// The storage bindings of `cycle` and whether each is read-only.
    pub const STORAGE: [(u32, bool); 8] =
        [(PARAMS, true), (TABLE, true), (HEADERS, true), (PIECES, true), (OUTS, false), (IVS, false), (STATES, false), (EINS, false)];
    /// The storage bindings of `bus_cycle`.
    pub const BUS_STORAGE: [(u32, bool); 7] =
        [(PARAMS, true), (HEADERS, true), (EINS, false), (BUS_HEADERS, true), (BUS_AXES, true), (BUS_OUTS, false), (BUS_STATES, false)];
}

/// Bytes of each buffer element, from the Rust twins (never a literal).
pub mod bytes {
    use super::*;
    use std::mem::size_of;
    /// One table entry (`vec4<f32>`).
    pub const TABLE_ENTRY: u64 = size_of::<[f32; 4]>() as u64;
    /// One `Header`.
    pub const HEADER: u64 = size_of::<Header>() as u64;
    /// One `Piece`.
    pub const PIECE: u64 = size_of::<Piece>() as u64;
    /// One `Out`.
    pub const OUT: u64 = size_of::<Out>() as u64;
    /// One per-interval pair (`vec2<f32>`).
    pub const INTERVAL: u64 = size_of::<[f32; 2]>() as u64;
    /// One `Loop` state.
    pub const LOOP: u64 = size_of::<Loop>() as u64;
    /// One machine's `Params`.
    pub const PARAMS: u64 = size_of::<Params>() as u64;
    /// One inverter-energy slot.
    pub const EIN: u64 = size_of::<f32>() as u64;
    /// One `BusHeader`.
    pub const BUS_HEADER: u64 = size_of::<BusHeader>() as u64;
    /// One `BusOut`.
    pub const BUS_OUT: u64 = size_of::<BusOut>() as u64;
    /// One `BusLoop`.
    pub const BUS_LOOP: u64 = size_of::<BusLoop>() as u64;
}
