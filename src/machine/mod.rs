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
    #[inline]
    pub fn torque(&self, w: f64) -> f64 {
        self.b * w + self.mc * (w / self.w_eps).clamp(-1.0, 1.0)
    }
}

/// Permanent-magnet synchronous motor in the d-q frame (spec §2).
#[derive(Clone, Debug, PartialEq)]
pub struct Motor {
    pub pole_pairs: u32,
    pub rs: f64,
    pub ld: f64,
    pub lq: f64,
    /// Torque constant `K_t` [N m/A], per RMS ampere.
    pub kt: f64,
    /// Torque limit `M_max` [N m].
    pub m_max: f64,
}

impl Motor {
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
    #[inline]
    pub fn torque(&self, id: f64, iq: f64) -> f64 {
        1.5 * self.p() * (self.lambda() * iq + (self.ld - self.lq) * id * iq)
    }
}

/// Sampled P / PI / PI cascade (spec §3).
#[derive(Clone, Debug, PartialEq)]
pub struct Drive {
    pub kp_pos: f64,
    pub kff_pos: f64,
    pub kp_vel: f64,
    pub ki_vel: f64,
    pub kp_cur: f64,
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
    pub fn t_p(&self) -> f64 {
        self.t_i * self.pos_every as f64
    }
    pub fn t_v(&self) -> f64 {
        self.t_i * self.vel_every as f64
    }
}

/// Rectifier + DC-bus capacitor + brake chopper (spec §5).
#[derive(Clone, Debug, PartialEq)]
pub struct Bus {
    pub c: f64,
    /// Rectified mains level `v̄_dc` [V].
    pub vdc: f64,
    /// Brake chopper clamp `v_brake` [V].
    pub vbrake: f64,
}

impl Bus {
    /// Inverter voltage limit `v̄_dc / √3`.
    pub fn v_lim(&self) -> f64 {
        self.vdc / 3f64.sqrt()
    }
    /// Capacitor energy above the rectifier level at which the brake clamps.
    pub fn e_max(&self) -> f64 {
        0.5 * self.c * (self.vbrake * self.vbrake - self.vdc * self.vdc)
    }
    /// Bus voltage for a capacitor energy `e` above the rectifier level.
    pub fn voltage(&self, e: f64) -> f64 {
        (self.vdc * self.vdc + 2.0 * e / self.c).sqrt()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Machine {
    pub mechanism: Mechanism,
    pub friction: Friction,
    pub motor: Motor,
    pub drive: Drive,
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
