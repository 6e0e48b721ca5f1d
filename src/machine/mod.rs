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
    /// `M_r(ω) = b ω + M_c clamp(ω/ω_ε, −1, 1)` [N m] at `w` [rad/s] (model §1).
    #[inline]
    pub fn torque(&self, w: f64) -> f64 {
        self.b * w + self.mc * (w / self.w_eps).clamp(-1.0, 1.0)
    }

    /// This (mechanism-side) friction as the motor sees it behind ratio `i`
    /// (model §1a): `b/i²`, `M_c/i`, smoothing `i ω_ε`. Exact for `i = 1`.
    pub fn behind(&self, i: f64) -> Friction {
        Friction { b: self.b / (i * i), mc: self.mc / i, w_eps: i * self.w_eps }
    }

    /// `dM_r/dω` [N m s/rad] (the Coulomb ramp inside `|ω| < ω_ε`).
    pub fn slope(&self, w: f64) -> f64 {
        if (w / self.w_eps).abs() < 1.0 {
            self.b + self.mc / self.w_eps
        } else {
            self.b
        }
    }
}

/// Gearbox between motor and mechanism (model §1a): `θ_m = i θ_L`. Its
/// inertia and losses are on the motor shaft.
#[derive(Clone, Debug, PartialEq)]
pub struct Gear {
    /// Ratio `i` [1]: motor turns per mechanism turn.
    pub ratio: f64,
    /// Inertia `J_g` referred to the motor shaft [kg m²].
    pub inertia: f64,
    /// Viscous `b_g`, no-load (Coulomb) `M_g` losses and their smoothing
    /// `ω_εg`, on the motor shaft.
    pub friction: Friction,
}

impl Gear {
    /// Direct drive: ratio 1, no inertia, no losses.
    pub fn direct() -> Gear {
        Gear { ratio: 1.0, inertia: 0.0, friction: Friction { b: 0.0, mc: 0.0, w_eps: 1.0 } }
    }
}

/// Permanent-magnet synchronous motor in the d-q frame (model §2).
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
    /// Rotor inertia `J_rotor` [kg m²] (model §1a; 0 when folded into the
    /// mechanism's crank-side inertia, as in the reference case).
    pub rotor_inertia: f64,
    /// Rated (continuous) torque [N m]: when given, the RMS motor torque over
    /// the cycle is a limit of `optimize` and sweeps (thermal check).
    pub rated_torque: Option<f64>,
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
    /// `M_m = 3/2 p (λ_m i_q + (L_d − L_q) i_d i_q)` [N m] (model §2).
    #[inline]
    pub fn torque(&self, id: f64, iq: f64) -> f64 {
        1.5 * self.p() * (self.lambda() * iq + (self.ld - self.lq) * id * iq)
    }
}

/// Sampled P / PI / PI cascade (model §3).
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
    /// The loop bandwidths the gains were computed from (model §3a), where
    /// the machine file gave them instead of gains.
    pub bandwidths: Option<Bandwidths>,
}

/// Loop bandwidths (model §3a): each loop given this way gets its gains from
/// the plant it drives (`Machine::tune`); `None` keeps the file's gains.
#[derive(Clone, Debug, PartialEq)]
pub struct Bandwidths {
    /// Current loop `ω_i` [rad/s].
    pub current_rad_s: Option<f64>,
    /// Velocity loop `ω_v` [rad/s].
    pub velocity_rad_s: Option<f64>,
    /// Velocity integral ratio `a` (`K_I^v = K_P^v ω_v / a`), default 4.
    pub velocity_integral_ratio: f64,
    /// Position loop `ω_p` [rad/s].
    pub position_rad_s: Option<f64>,
}

/// Default velocity integral ratio `a` of model §3a.
pub const VELOCITY_INTEGRAL_RATIO: f64 = 4.0;

/// A bandwidth above this fraction of its loop's sampling rate (`ω T`) is
/// warned of: phase margin goes fast beyond (the reference drive runs its
/// current loop at 0.30, its velocity loop at 0.18).
pub const BANDWIDTH_WARN: f64 = 0.5;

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

/// Rectifier + DC-bus capacitor + brake chopper (model §5).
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
    /// The mechanism (model §1).
    pub mechanism: Mechanism,
    /// Friction at the motor shaft (model §1).
    pub friction: Friction,
    /// The PMSM (model §2).
    pub motor: Motor,
    /// The sampled cascade (model §3).
    pub drive: Drive,
    /// Rectifier, capacitor and brake (model §5).
    pub bus: Bus,
    /// Gearbox (model §1a); `Gear::direct()` for direct drive.
    pub gear: Gear,
    /// Warm-up cycles before the measured one.
    pub warmup_cycles: u32,
    /// The mechanism angles that traces determined (`ecocam identify`),
    /// mechanism side [rad]: a law beyond them (by `RANGE_MARGIN_DEG`) runs
    /// where the model is the nominal machine's, and is a violation.
    pub identified_range: Option<[f64; 2]>,
}

/// How far a law may leave a fitted machine's identified range [deg]
/// (the tracking error of the traced law itself reaches about 1°).
pub const RANGE_MARGIN_DEG: f64 = 2.0;

impl Machine {
    /// The embedded default: the seed paper's machine with this project's
    /// reconstruction of what it does not publish (`docs/model.md`, "The reference case").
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
            motor: Motor {
                pole_pairs: 5,
                rs: 0.68,
                ld: 10.35e-3,
                lq: 10.35e-3,
                kt: 3.23,
                m_max: 118.8,
                rotor_inertia: 0.0,
                rated_torque: None,
            },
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
                bandwidths: None,
            },
            bus: Bus { c: 470e-6, vdc: 565.0, vbrake: 820.0 },
            gear: Gear::direct(),
            warmup_cycles: 1,
            identified_range: None,
        }
    }

    /// `J̄`: the inertia the motor sees, averaged over one mechanism turn
    /// (model §3a) [kg m²], on 4 096 points.
    pub fn mean_inertia(&self) -> f64 {
        const N: usize = 4096;
        let turn = std::f64::consts::TAU * self.gear.ratio;
        (0..N).map(|k| self.shaft(turn * k as f64 / N as f64).j).sum::<f64>() / N as f64
    }

    /// Compute the gains of the loops given as bandwidths (model §3a):
    /// `K_P^dq = L_q ω_i`, `K_I^dq = R_s ω_i`, `K_P^v = J̄ ω_v / k_T`,
    /// `K_I^v = K_P^v ω_v / a`, `K_P^p = ω_p`.
    pub fn tune(&mut self) {
        let Some(b) = self.drive.bandwidths.clone() else { return };
        if let Some(w) = b.current_rad_s {
            self.drive.kp_cur = self.motor.lq * w;
            self.drive.ki_cur = self.motor.rs * w;
        }
        if let Some(w) = b.velocity_rad_s {
            self.drive.kp_vel = self.mean_inertia() * w / self.motor.torque_per_iq();
            self.drive.ki_vel = self.drive.kp_vel * w / b.velocity_integral_ratio;
        }
        if let Some(w) = b.position_rad_s {
            self.drive.kp_pos = w;
        }
    }

    /// Each loop's bandwidth as its gains make it (model §3a read backwards:
    /// `ω_i = K_P^dq / L_q`, `ω_v = K_P^v k_T / J̄`, `ω_p = K_P^p`), with the
    /// gain that sets it and the loop's period: (gain key, ω [rad/s], T [s]).
    pub fn loop_bandwidths(&self) -> [(&'static str, f64, f64); 3] {
        let d = &self.drive;
        [
            ("kp_cur_v_per_a (current loop)", d.kp_cur / self.motor.lq, d.t_i),
            ("kp_vel_as_per_rad (velocity loop)", d.kp_vel * self.motor.torque_per_iq() / self.mean_inertia(), d.t_v()),
            ("kp_pos_per_s (position loop)", d.kp_pos, d.t_p()),
        ]
    }

    /// The gains computed from bandwidths and every bandwidth too close to
    /// its sampling rate (`ω T > BANDWIDTH_WARN`), as lines for the user;
    /// for a drive given by its gains, the bandwidths those make that are.
    pub fn tuning_notes(&self) -> Vec<String> {
        let d = &self.drive;
        let Some(b) = &self.drive.bandwidths else {
            // Gains given directly: the same warning on the bandwidths they make.
            return self
                .loop_bandwidths()
                .iter()
                .filter(|(_, w, t)| w * t > BANDWIDTH_WARN)
                .map(|(key, w, t)| format!("the gain {key} makes a bandwidth of {w:.4e} rad/s, {:.2} of its sampling rate (ω T, T = {t:e} s): above {BANDWIDTH_WARN} the loop loses its phase margin fast", w * t))
                .collect();
        };
        let mut out = vec![];
        let mut warn = |name: &str, w: f64, t: f64| {
            if w * t > BANDWIDTH_WARN {
                out.push(format!("the {name} bandwidth {w} rad/s is {:.2} of its sampling rate (ω T, T = {t:e} s): above {BANDWIDTH_WARN} the loop loses its phase margin fast", w * t));
            }
        };
        if let Some(w) = b.current_rad_s {
            warn("current", w, d.t_i);
        }
        if let Some(w) = b.velocity_rad_s {
            warn("velocity", w, d.t_v());
        }
        if let Some(w) = b.position_rad_s {
            warn("position", w, d.t_p());
        }
        let mut s = String::from("drive gains from bandwidths (model §3a):");
        if b.current_rad_s.is_some() {
            s += &format!(" K_P^dq = {:.4} V/A, K_I^dq = {:.1} V/(A s);", d.kp_cur, d.ki_cur);
        }
        if b.velocity_rad_s.is_some() {
            s += &format!(" K_P^v = {:.4} A s/rad, K_I^v = {:.2} A/rad (J̄ = {:.5} kg m²);", d.kp_vel, d.ki_vel, self.mean_inertia());
        }
        if b.position_rad_s.is_some() {
            s += &format!(" K_P^p = {:.3} 1/s;", d.kp_pos);
        }
        out.insert(0, s.trim_end_matches(';').to_string());
        out
    }

    /// The mechanism angles a law may reach [rad]: the identified range
    /// widened by `RANGE_MARGIN_DEG`, where the machine was identified.
    pub fn allowed_range(&self) -> Option<[f64; 2]> {
        let m = RANGE_MARGIN_DEG.to_radians();
        self.identified_range.map(|[lo, hi]| [lo - m, hi + m])
    }

    /// Gear ratio `i` (1 for direct drive).
    pub fn ratio(&self) -> f64 {
        self.gear.ratio
    }

    /// `J`, `J'`, `W`, `dW/dθ` per unit of the motor angle `th_m` [rad] (spec
    /// §1a): `J_rotor + J_g + J_L/i²`, `J_L'/i³`, `W_L`, `W_L'/i` at `θ_L = θ_m/i`.
    /// For direct drive with `J_rotor = 0` it is exactly the mechanism's.
    #[inline]
    pub fn shaft(&self, th_m: f64) -> MechPoint {
        let i = self.gear.ratio;
        let mp = self.mechanism.eval(th_m / i);
        MechPoint { j: (self.motor.rotor_inertia + self.gear.inertia) + mp.j / (i * i), dj: mp.dj / (i * i * i), w: mp.w, dw: mp.dw / i }
    }

    /// Friction torque on the motor shaft at `w_m` [rad/s] (model §1a): the
    /// mechanism's behind the ratio plus the gearbox's own.
    #[inline]
    pub fn shaft_friction(&self, w_m: f64) -> f64 {
        self.friction.behind(self.gear.ratio).torque(w_m) + self.gear.friction.torque(w_m)
    }

    /// The drive train referred to the mechanism: `J_L + i²(J_rotor + J_g)`,
    /// `J_L'`, `W_L`, `W_L'` at `th` [rad]. The motor torque of a motion is the
    /// inverse dynamics of these, plus `load_friction`, divided by `i`.
    #[inline]
    pub fn load_point(&self, th: f64) -> MechPoint {
        let i = self.gear.ratio;
        let mp = self.mechanism.eval(th);
        MechPoint { j: (i * i) * (self.motor.rotor_inertia + self.gear.inertia) + mp.j, ..mp }
    }

    /// Friction of the drive train referred to the mechanism at `w` [rad/s]:
    /// `i · M_r,motor(i ω)`.
    #[inline]
    pub fn load_friction(&self, w: f64) -> f64 {
        let i = self.gear.ratio;
        self.friction.torque(w) + i * self.gear.friction.torque(i * w)
    }

    /// `d load_friction / dω` [N m s/rad].
    pub fn load_friction_slope(&self, w: f64) -> f64 {
        let i = self.gear.ratio;
        self.friction.slope(w) + i * i * self.gear.friction.slope(i * w)
    }

    /// The viscous part of `load_friction`, `b + i² b_g` [N m s/rad].
    pub fn load_viscous(&self) -> f64 {
        let i = self.gear.ratio;
        self.friction.b + i * i * self.gear.friction.b
    }
}
