//! The machine: mechanism, friction, PMSM, drive (sampled cascade), DC bus.
//! Everything here is SI; `file` reads the TOML machine files.

pub mod file;
pub mod mechanism;

pub use mechanism::{MechPoint, MechTable, Mechanism, SliderAxis, SliderCrank};

/// Friction torque at the motor shaft: viscous + regularised Coulomb.
#[derive(Clone, Debug, PartialEq)]
pub struct Friction {
    /// Viscous coefficient `b` [N m s/rad].
    pub b: f64,
    /// Coulomb torque `M_c` [N m].
    pub mc: f64,
    /// Regularisation speed `ω_ε` [rad/s].
    pub w_eps: f64,
}

impl Friction {
    /// `M_r(ω) = b ω + M_c clamp(ω/ω_ε, −1, 1)` [N m] at `w` [rad/s] (spec §1).
    #[inline]
    pub fn torque(&self, w: f64) -> f64 {
        self.b * w + self.mc * (w / self.w_eps).clamp(-1.0, 1.0)
    }
}

/// Permanent-magnet synchronous motor in the d-q frame (spec §2).
#[derive(Clone, Debug, PartialEq)]
pub struct Motor {
    /// Pole pairs `p`.
    pub pole_pairs: u32,
    /// Stator resistance `R_s` [Ω].
    pub rs: f64,
    /// d-axis inductance `L_d` [H].
    pub ld: f64,
    /// q-axis inductance `L_q` [H].
    pub lq: f64,
    /// Torque constant `K_t` [N m/A], per RMS ampere.
    pub kt: f64,
    /// Torque limit `M_max` [N m].
    pub m_max: f64,
}

impl Motor {
    /// Pole pairs as a number.
    pub fn p(&self) -> f64 {
        self.pole_pairs as f64
    }
    /// Flux linkage `λ_m = √2 K_t / (3 p)` [Wb].
    pub fn lambda(&self) -> f64 {
        std::f64::consts::SQRT_2 * self.kt / (3.0 * self.p())
    }
    /// Torque per q-axis ampere, `3/2 p λ_m` [N m/A].
    pub fn torque_per_iq(&self) -> f64 {
        1.5 * self.p() * self.lambda()
    }
    /// q-axis current limit `i_max = M_max / (3/2 p λ_m)` [A].
    pub fn i_max(&self) -> f64 {
        self.m_max / self.torque_per_iq()
    }
    /// `M_m = 3/2 p (λ_m i_q + (L_d − L_q) i_d i_q)` [N m] (spec §2).
    #[inline]
    pub fn torque(&self, id: f64, iq: f64) -> f64 {
        1.5 * self.p() * (self.lambda() * iq + (self.ld - self.lq) * id * iq)
    }
}

/// Sampled P / PI / PI cascade (spec §3).
#[derive(Clone, Debug, PartialEq)]
pub struct Drive {
    /// Position gain `K_P^p` [1/s].
    pub kp_pos: f64,
    /// Velocity feed-forward `K_FF^p` [1].
    pub kff_pos: f64,
    /// Velocity gain `K_P^v` [A s/rad].
    pub kp_vel: f64,
    /// Velocity integral gain `K_I^v` [A/rad].
    pub ki_vel: f64,
    /// Current gain `K_P^dq` [V/A].
    pub kp_cur: f64,
    /// Current integral gain `K_I^dq` [V/(A s)].
    pub ki_cur: f64,
    /// Current period `T_i` [s]; position and velocity periods are multiples.
    pub t_i: f64,
    /// `T_p / T_i`.
    pub pos_every: u32,
    /// `T_v / T_i`.
    pub vel_every: u32,
    /// RK4 sub-steps per current period.
    pub n_sub: u32,
}

impl Drive {
    /// Position period `T_p` [s].
    pub fn t_p(&self) -> f64 {
        self.t_i * self.pos_every as f64
    }
    /// Velocity period `T_v` [s].
    pub fn t_v(&self) -> f64 {
        self.t_i * self.vel_every as f64
    }
}

/// Rectifier + DC-bus capacitor + brake chopper (spec §5).
#[derive(Clone, Debug, PartialEq)]
pub struct Bus {
    /// Capacitance `C` [F].
    pub c: f64,
    /// Rectified mains level `v̄_dc` [V].
    pub vdc: f64,
    /// Brake chopper clamp `v_brake` [V].
    pub vbrake: f64,
}

impl Bus {
    /// Inverter voltage limit `v̄_dc / √3` [V].
    pub fn v_lim(&self) -> f64 {
        self.vdc / 3f64.sqrt()
    }
    /// Capacitor energy above the rectifier level at which the brake clamps,
    /// `e_max = ½ C (v_brake² − v̄_dc²)` [J].
    pub fn e_max(&self) -> f64 {
        0.5 * self.c * (self.vbrake * self.vbrake - self.vdc * self.vdc)
    }
    /// Bus voltage [V] for a capacitor energy `e` [J] above the rectifier level.
    pub fn voltage(&self, e: f64) -> f64 {
        (self.vdc * self.vdc + 2.0 * e / self.c).sqrt()
    }
}

/// The whole machine of one virtual prototype.
#[derive(Clone, Debug, PartialEq)]
pub struct Machine {
    /// The mechanism (spec §1).
    pub mechanism: Mechanism,
    /// Friction at the motor shaft (spec §1).
    pub friction: Friction,
    /// The PMSM (spec §2).
    pub motor: Motor,
    /// The sampled cascade (spec §3).
    pub drive: Drive,
    /// Rectifier, capacitor and brake (spec §5).
    pub bus: Bus,
    /// Warm-up cycles before the measured one.
    pub warmup_cycles: u32,
}

impl Machine {
    /// The embedded default: the seed paper's machine with this project's
    /// reconstruction of what it does not publish (reference-case.md).
    pub fn reference() -> Machine {
        Machine {
            mechanism: Mechanism::SliderCrank(SliderCrank {
                r: 0.100,
                l: 0.300,
                e: 0.0,
                m_s: 2.0,
                m_b: 1.4,
                a: 0.5,
                j_b: 0.010,
                j_c: 0.0265,
                axis: SliderAxis::Vertical,
                g: 9.81,
            }),
            friction: Friction { b: 0.02, mc: 0.3, w_eps: 0.05 },
            motor: Motor { pole_pairs: 5, rs: 0.68, ld: 10.35e-3, lq: 10.35e-3, kt: 3.23, m_max: 118.8 },
            drive: Drive {
                kp_pos: 45.0,
                kff_pos: 1.20,
                kp_vel: 25.0,
                ki_vel: 1900.0,
                kp_cur: 50.0,
                ki_cur: 26000.0,
                t_i: 62.5e-6,
                pos_every: 4,
                vel_every: 2,
                n_sub: 4,
            },
            bus: Bus { c: 470e-6, vdc: 565.0, vbrake: 820.0 },
            warmup_cycles: 1,
        }
    }
}
