//! Low-level SEA torque control (seed 2.2C, 4.2C), each piece a pure struct with a `step`:
//! - [`TorqueEstimator`]: spring torque (2.4) and the interaction torque estimate (4.18);
//! - [`CascadedPi`]: the velocity-sourced feedback `C_FB` — a torque loop that commands a
//!   *change* of motor velocity on top of the measured motion, a PI velocity loop around the
//!   motor, and the motor driver's own PI current loop (simulated in the plant);
//! - [`Feedforward`]: the model-based `C_FF` (4.13);
//! - [`Dob`]: the disturbance observer `C_DOB` with the nominal plant (4.15) and the low-pass
//!   (4.16), discretised at 1 kHz;
//! - [`SeaController`]: the four settings of the seed's ablation (table 4.4) on top of them.
//!
//! Torques are limb on hand (the sign convention of `behavior`), joint-side units. Motor
//! quantities are reflected to the joint.

pub mod loop_shape;

use crate::params::{ControlParams, PlantParams};
use dsp::{Biquad, FilteredDerivative};
use std::fmt;
use std::str::FromStr;

const G: f64 = 9.81;

/// The four controller settings of the seed's ablation (table 4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum ControllerKind {
    #[serde(rename = "fb")]
    Fb,
    #[serde(rename = "fb-ff")]
    FbFf,
    #[serde(rename = "fb-ff-dob")]
    FbFfDob,
    #[serde(rename = "fb-ff-dob-hg")]
    FbFfDobHg,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 4] = [
        ControllerKind::Fb,
        ControllerKind::FbFf,
        ControllerKind::FbFfDob,
        ControllerKind::FbFfDobHg,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            ControllerKind::Fb => "fb",
            ControllerKind::FbFf => "fb-ff",
            ControllerKind::FbFfDob => "fb-ff-dob",
            ControllerKind::FbFfDobHg => "fb-ff-dob-hg",
        }
    }
    /// The setting the seed ran each trainer with: the ankle (2.2C) feedback on the spring
    /// torque with the command and motor inertia fed forward — `fb-ff` with the ankle's
    /// nominal link at zero (`sim-ankle.toml`) — and no DOB (its (4.15) nominal plant is the
    /// arm's); the arm (4.2C) table 4.4's high gain.
    pub fn research(trainer: protocol::TrainerKind) -> ControllerKind {
        match trainer {
            protocol::TrainerKind::Ankle => ControllerKind::FbFf,
            protocol::TrainerKind::Arm => ControllerKind::FbFfDobHg,
        }
    }
    pub fn feedforward(self) -> bool {
        self != ControllerKind::Fb
    }
    pub fn dob(self) -> bool {
        matches!(self, ControllerKind::FbFfDob | ControllerKind::FbFfDobHg)
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown controller `{0}` (expected fb, fb-ff, fb-ff-dob or fb-ff-dob-hg)")]
pub struct UnknownController(pub String);

impl FromStr for ControllerKind {
    type Err = UnknownController;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ControllerKind::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| UnknownController(s.to_string()))
    }
}

/// The estimator's view of the trainer this tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Estimate {
    pub q_rad: f64,
    pub qd_rad_s: f64,
    pub qdd_rad_s2: f64,
    pub motor_rad_s: f64,
    /// (2.4): spring torque on the limb, from the measured deflection.
    pub spring_torque_nm: f64,
    /// (4.18): interaction torque, limb on hand.
    pub interaction_torque_nm: f64,
}

/// A steady-state Kalman filter on the link side of the SEA: state `[θ, θ̇, τh, τ̇h]` with
/// `IT θ̈ = τs + τg + τh` ((4.17) rearranged: the spring torque τs measured, the gravity τg of
/// the nominal link, τh the hand's torque on the link), measured by the joint encoder. The
/// hand's torque is a random walk (`walk`), or, with `rate_walk` > 0, a torque whose *rate*
/// walks too (an integrated random walk): a hand that leans on the limb changes its torque
/// smoothly, and a filter that knows so follows a ramp without the lag of a plain walk. Its
/// `−τh` is the interaction torque (4.18) without double-differencing the encoder; the gain is
/// solved once at construction (Riccati iteration), so a tick is a few multiply-adds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkObserver {
    dt_s: f64,
    inertia: f64,
    /// The gain with the joint encoder as the measurement.
    gain: [f64; 4],
    /// The gain with the drive-side angle ([`DriveSideAngle`]) as the measurement.
    gain_fine: Option<[f64; 4]>,
    x: [f64; 4],
    started: bool,
}

/// Which angle the [`LinkObserver`] is given this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkAngle {
    /// The joint encoder's.
    Joint(f64),
    /// The drive side's, backlash removed: finer, when the spring is loaded.
    Fine(f64),
}

/// The steady-state Kalman gain of the link filter (Riccati iteration) for a measurement of
/// variance `r`.
fn observer_gain(inertia: f64, q_walk: f64, q_rate: f64, r: f64, dt_s: f64) -> [f64; 4] {
    const N: usize = 4;
    let a = [
        [1.0, dt_s, 0.0, 0.0],
        [0.0, 1.0, dt_s / inertia, 0.0],
        [0.0, 0.0, 1.0, dt_s],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let mut p = [[0.0; N]; N];
    p[0][0] = r;
    p[1][1] = 1.0;
    p[2][2] = 1.0;
    // Without a rate walk the rate state starts known (zero) and stays so: the three-state
    // filter.
    p[3][3] = if q_rate > 0.0 { 1.0 } else { 0.0 };
    let mut k = [0.0; N];
    for _ in 0..20_000 {
        // Predict: P = A P Aᵀ + Q.
        let mut ap = [[0.0; N]; N];
        for (r_, row) in ap.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = (0..N).map(|m| a[r_][m] * p[m][c]).sum();
            }
        }
        let mut pn = [[0.0; N]; N];
        for (r_, row) in pn.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = (0..N).map(|m| ap[r_][m] * a[c][m]).sum();
            }
        }
        pn[2][2] += q_walk;
        pn[3][3] += q_rate;
        // Correct with H = [1 0 0 0].
        let s = pn[0][0] + r;
        for (m, km) in k.iter_mut().enumerate() {
            *km = pn[m][0] / s;
        }
        for r_ in 0..N {
            for c in 0..N {
                p[r_][c] = pn[r_][c] - k[r_] * pn[0][c];
            }
        }
    }
    k
}

impl LinkObserver {
    /// `fine_noise_rad`: the drive-side angle's noise, if the filter is also given that angle.
    pub fn new(
        inertia_kgm2: f64,
        walk_nm_per_sqrt_s: f64,
        rate_walk_nm_per_s_sqrt_s: f64,
        angle_noise_rad: f64,
        fine_noise_rad: Option<f64>,
        dt_s: f64,
    ) -> Self {
        let i = inertia_kgm2.max(1e-6);
        let q_walk = walk_nm_per_sqrt_s * walk_nm_per_sqrt_s * dt_s;
        let q_rate = rate_walk_nm_per_s_sqrt_s * rate_walk_nm_per_s_sqrt_s * dt_s;
        Self {
            dt_s,
            inertia: i,
            gain: observer_gain(i, q_walk, q_rate, angle_noise_rad * angle_noise_rad, dt_s),
            gain_fine: fine_noise_rad.map(|n| observer_gain(i, q_walk, q_rate, n * n, dt_s)),
            x: [0.0; 4],
            started: false,
        }
    }

    pub fn reset(&mut self) {
        self.started = false;
    }

    /// One tick: the link angle measured now and the known torques on the link (spring +
    /// gravity) over the last tick. Returns `(θ̇, θ̈, τh)`. A fine angle given to a filter built
    /// without its noise is taken as the joint encoder's.
    pub fn step(&mut self, angle: LinkAngle, known_nm: f64) -> (f64, f64, f64) {
        let (y, gain) = match (angle, self.gain_fine) {
            (LinkAngle::Fine(y), Some(g)) => (y, g),
            (LinkAngle::Fine(y) | LinkAngle::Joint(y), _) => (y, self.gain),
        };
        if !self.started {
            self.x = [y, 0.0, -known_nm, 0.0];
            self.started = true;
        }
        let [q, qd, th, thd] = self.x;
        let acc = (known_nm + th) / self.inertia;
        let pred = [
            q + qd * self.dt_s,
            qd + acc * self.dt_s,
            th + thd * self.dt_s,
            thd,
        ];
        let e = y - pred[0];
        for (m, x) in self.x.iter_mut().enumerate() {
            *x = pred[m] + gain[m] * e;
        }
        let qdd = (known_nm + self.x[2]) / self.inertia;
        (self.x[1], qdd, self.x[2])
    }
}

/// The link angle seen from the drive side, the motor's angle less the spring's deflection
/// (seed 4.2C), with the gearbox's backlash taken out. Between the motor and the spring the
/// gear's gap puts the drive side ahead of the link by a fixed offset on whichever flank
/// carries the load: `θm − Δ = θF ± b/2`. So while the spring is loaded the drive side is the
/// link angle plus a constant, some 30× finer than the joint encoder (the rotor's encoder
/// through the whole reduction, and the AS5311); with the spring unloaded the gear floats in
/// its gap and says nothing of the link. Each flank's offset is learned against the joint
/// encoder (a running mean: the encoder's quantisation averages out as the limb moves, and a
/// constant error in it is a constant angle, which no torque depends on), so neither the gap
/// nor its wear need a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSideAngle {
    /// Deflections within ± this count as unloaded (the gear in its gap).
    loaded_rad: f64,
    alpha: f64,
    /// The drive side less the joint encoder on the positive / negative flank.
    offset_rad: [Option<f64>; 2],
}

/// The running mean of each flank's offset: long against the encoder's quantisation at any
/// stretch speed, short against a trial.
const FLANK_OFFSET_TAU_S: f64 = 0.2;

impl DriveSideAngle {
    pub fn new(fine_noise_rad: f64, dt_s: f64) -> Self {
        Self {
            // Three standard deviations of the deflection's own noise.
            loaded_rad: 3.0 * fine_noise_rad,
            alpha: 1.0 - (-dt_s / FLANK_OFFSET_TAU_S).exp(),
            offset_rad: [None; 2],
        }
    }

    pub fn reset(&mut self) {
        self.offset_rad = [None; 2];
    }

    /// The link angle for the observer: the drive side's on a loaded flank, else the joint
    /// encoder's.
    pub fn step(&mut self, joint_rad: f64, motor_rad: f64, deflection_rad: f64) -> LinkAngle {
        let flank = if deflection_rad > self.loaded_rad {
            0
        } else if deflection_rad < -self.loaded_rad {
            1
        } else {
            return LinkAngle::Joint(joint_rad);
        };
        let drive = motor_rad - deflection_rad;
        let raw = drive - joint_rad;
        let offset = match self.offset_rad[flank] {
            Some(c) => c + self.alpha * (raw - c),
            None => raw,
        };
        self.offset_rad[flank] = Some(offset);
        LinkAngle::Fine(drive - offset)
    }
}

/// Velocities, accelerations and the interaction torque from the raw encoders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueEstimator {
    ks: f64,
    gravity_sign: f64,
    link_inertia: f64,
    link_mass: f64,
    link_com: f64,
    link_vel: FilteredDerivative,
    link_acc: FilteredDerivative,
    motor_vel: FilteredDerivative,
    drive_side: bool,
    observer: Option<LinkObserver>,
    fine_angle: Option<DriveSideAngle>,
}

impl TorqueEstimator {
    pub fn new(c: &ControlParams, plant: &PlantParams, dt_s: f64) -> Self {
        Self {
            ks: plant.spring_stiffness_nm_per_rad,
            gravity_sign: plant.gravity_sign,
            link_inertia: c.nominal_link_inertia_kgm2,
            link_mass: c.nominal_link_mass_kg,
            link_com: c.nominal_link_com_m,
            link_vel: FilteredDerivative::new(c.link_velocity_filter_hz, dt_s),
            link_acc: FilteredDerivative::new(c.link_accel_filter_hz, dt_s),
            motor_vel: FilteredDerivative::new(c.motor_velocity_filter_hz, dt_s),
            drive_side: c.drive_side_link_velocity,
            observer: c.link_observer_nm_per_sqrt_s.map(|w| {
                LinkObserver::new(
                    c.nominal_link_inertia_kgm2,
                    w,
                    c.link_observer_rate_nm_per_s_sqrt_s.unwrap_or(0.0),
                    c.link_observer_angle_noise_rad,
                    c.drive_side_angle_noise_rad,
                    dt_s,
                )
            }),
            fine_angle: c
                .drive_side_angle_noise_rad
                .map(|n| DriveSideAngle::new(n, dt_s)),
        }
    }

    pub fn reset(&mut self) {
        self.link_vel.reset();
        self.link_acc.reset();
        self.motor_vel.reset();
        if let Some(o) = &mut self.observer {
            o.reset();
        }
        if let Some(f) = &mut self.fine_angle {
            f.reset();
        }
    }

    pub fn step(&mut self, joint_rad: f64, motor_rad: f64, deflection_rad: f64) -> Estimate {
        let angle = match &mut self.fine_angle {
            Some(f) => f.step(joint_rad, motor_rad, deflection_rad),
            None => LinkAngle::Joint(joint_rad),
        };
        let link_rad = match angle {
            _ if self.drive_side => motor_rad - deflection_rad,
            LinkAngle::Fine(y) | LinkAngle::Joint(y) => y,
        };
        let qd = self.link_vel.step(link_rad);
        let qdd = self.link_acc.step(qd);
        let wm = self.motor_vel.step(motor_rad);
        let spring = self.ks * deflection_rad; // (2.4) τ = ks·R·ΔL, joint side
        // (4.18) τ̂user = τs + IT θ̈F + mT g l cos θF, with τs = ks(θF − θm) the seed's
        // trainee-side spring torque; limb on hand it is the negative of that sum.
        let gravity = self.gravity_sign * self.link_mass * G * self.link_com * joint_rad.cos();
        let (qd, qdd, interaction) = match &mut self.observer {
            // The spring and gravity push the link with `spring + gravity` (the plant's link
            // equation); the hand's torque on the link is the rest, and the limb-on-hand
            // interaction torque its negative (= spring + gravity − IT θ̈, (4.18)).
            Some(o) => {
                let (w, a, hand_nm) = o.step(angle, spring + gravity);
                (w, a, -hand_nm)
            }
            None => (qd, qdd, spring + gravity - self.link_inertia * qdd),
        };
        Estimate {
            q_rad: joint_rad,
            qd_rad_s: qd,
            qdd_rad_s2: qdd,
            motor_rad_s: wm,
            spring_torque_nm: spring,
            interaction_torque_nm: interaction,
        }
    }
}

/// Velocity-sourced cascaded PI feedback `C_FB`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadedPi {
    kp_torque: f64,
    ki_torque: f64,
    kp_vel: f64,
    ki_vel: f64,
    dt_s: f64,
    int_torque: f64,
    int_vel: f64,
    int_vel_limit_a: f64,
    /// This tick's integrator increments, undone if the command saturates (anti-windup).
    inc_torque: f64,
    inc_vel: f64,
}

/// What the feedback computed this tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FeedbackOut {
    pub current_a: f64,
    pub motor_velocity_ref_rad_s: f64,
}

impl CascadedPi {
    pub fn new(
        kp_torque: f64,
        ki_torque: f64,
        kp_vel: f64,
        ki_vel: f64,
        current_limit_a: f64,
        dt_s: f64,
    ) -> Self {
        Self {
            kp_torque,
            ki_torque,
            kp_vel,
            ki_vel,
            dt_s,
            int_torque: 0.0,
            int_vel: 0.0,
            int_vel_limit_a: current_limit_a,
            inc_torque: 0.0,
            inc_vel: 0.0,
        }
    }

    pub fn reset(&mut self) {
        self.int_torque = 0.0;
        self.int_vel = 0.0;
        self.inc_torque = 0.0;
        self.inc_vel = 0.0;
    }

    /// `torque_error_nm` = desired − estimated interaction torque.
    pub fn step(&mut self, torque_error_nm: f64, link_rad_s: f64, motor_rad_s: f64) -> FeedbackOut {
        // Torque loop: a change of motor velocity on top of the measured motion (load motion
        // compensation): the spring's deflection rate is what changes the torque.
        let before = self.int_torque;
        self.int_torque += self.ki_torque * torque_error_nm * self.dt_s;
        self.int_torque = self.int_torque.clamp(-50.0, 50.0);
        self.inc_torque = self.int_torque - before;
        let delta_w = self.kp_torque * torque_error_nm + self.int_torque;
        let w_ref = link_rad_s + delta_w;
        // Velocity loop around the motor (fights stiction and backlash).
        let ev = w_ref - motor_rad_s;
        let before = self.int_vel;
        self.int_vel = (self.int_vel + self.ki_vel * ev * self.dt_s)
            .clamp(-self.int_vel_limit_a, self.int_vel_limit_a);
        self.inc_vel = self.int_vel - before;
        FeedbackOut {
            current_a: self.kp_vel * ev + self.int_vel,
            motor_velocity_ref_rad_s: w_ref,
        }
    }

    /// Conditional integration (anti-windup): the command was clipped, `excess_sign` the
    /// side it was clipped on; this tick's integration toward that side is undone, so the
    /// integrators do not wind up against the limit and throw the loop into a limit cycle.
    pub fn unwind(&mut self, excess_sign: f64) {
        if self.inc_vel * excess_sign > 0.0 {
            self.int_vel -= self.inc_vel;
        }
        if self.inc_torque * excess_sign > 0.0 {
            self.int_torque -= self.inc_torque;
        }
        self.inc_vel = 0.0;
        self.inc_torque = 0.0;
    }
}

/// Model-based feedforward `C_FF` (4.13).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feedforward {
    motor_inertia: f64,
    link_inertia: f64,
    link_mass: f64,
    link_com: f64,
    gravity_sign: f64,
    ks: f64,
    dt_s: f64,
    prev_w_ref: Option<f64>,
    prev_muscle: Option<f64>,
    rate_gain: f64,
    stretch_gain: f64,
    accel_lp: Biquad,
    rate_lp: Biquad,
}

/// The feedforward's two outputs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FeedforwardOut {
    /// (4.13) motor torque.
    pub torque_nm: f64,
    /// Motor velocity on top of the link's: the rate of the wanted spring deflection.
    pub velocity_rad_s: f64,
}

impl Feedforward {
    pub fn new(c: &ControlParams, plant: &PlantParams, dt_s: f64) -> Self {
        Self {
            motor_inertia: c.nominal_motor_inertia_kgm2,
            link_inertia: c.nominal_link_inertia_kgm2,
            link_mass: c.nominal_link_mass_kg,
            link_com: c.nominal_link_com_m,
            gravity_sign: plant.gravity_sign,
            ks: plant.spring_stiffness_nm_per_rad,
            dt_s,
            prev_w_ref: None,
            prev_muscle: None,
            rate_gain: c.ff_rate_gain,
            stretch_gain: c.ff_stretch_gain,
            accel_lp: Biquad::lowpass(
                c.motor_accel_filter_hz.unwrap_or(c.link_accel_filter_hz),
                std::f64::consts::FRAC_1_SQRT_2,
                dt_s,
            ),
            rate_lp: Biquad::lowpass(c.ff_rate_filter_hz, std::f64::consts::FRAC_1_SQRT_2, dt_s),
        }
    }

    pub fn reset(&mut self) {
        self.prev_w_ref = None;
        self.prev_muscle = None;
        self.accel_lp.reset();
        self.rate_lp.reset();
    }

    /// The spring torque that makes the trainee feel `desired_nm`: `desired + IT θ̈F −
    /// (gravity on the trainer's own link)`, the rearranged (4.17).
    pub fn spring_wanted_nm(&self, desired_nm: f64, e: &Estimate) -> f64 {
        let gravity = self.gravity_sign * self.link_mass * G * self.link_com * e.q_rad.cos();
        desired_nm - gravity + self.link_inertia * e.qdd_rad_s2
    }

    /// The motor velocity on top of the link's that deflects the spring at the rate the
    /// model's *time-driven* torque changes: in a velocity-sourced SEA the spring carries τd
    /// when the motor moves at θ̇m = θ̇F + τ̇d/ks (τs = ks(θm − θF), limb on hand). Only the
    /// part of τ̇d driven by time (cogwheel modulation, catch and release edges, reset decay) is
    /// fed forward, from the model's own state: the part depending on the measured θ̇ and θ̈
    /// would close a loop through the rendered damping, so it stays in feedback — except the
    /// edges driven by the stretch that the model foresees (`stretch_rate_nm_s`, the catch's
    /// onset and release): brief and bounded, and what the drive must start building before
    /// the limb gets there. Each has its own gain.
    pub fn velocity_step(&mut self, time_rate_nm_s: f64, stretch_rate_nm_s: f64) -> f64 {
        let rate = self.rate_gain * time_rate_nm_s + self.stretch_gain * stretch_rate_nm_s;
        self.rate_lp.step(rate) / self.ks
    }

    /// The ankle's form: the rate of the whole muscle torque, by finite difference.
    pub fn muscle_rate_nm_s(&mut self, muscle_nm: f64) -> f64 {
        let rate = match self.prev_muscle {
            Some(p) => (muscle_nm - p) / self.dt_s,
            None => 0.0,
        };
        self.prev_muscle = Some(muscle_nm);
        rate
    }

    /// Feedforward motor torque for desired interaction torque `desired_nm`.
    ///
    /// (4.13) `τm_ff = −IΔ θ̈F − mΔ g l cos θF + Im θ̈m_ref − τmuscle`: with the rendered
    /// dynamics already inside `desired_nm` (4.8) this is the spring torque that makes the
    /// trainee feel `desired_nm` — `desired + IT θ̈F − (gravity on the trainer's own link)` —
    /// plus the motor's inertia along the reference velocity. That spring torque is also the
    /// seed's "previous spring torque" term: the motor holds the spring where it is wanted.
    pub fn step(&mut self, desired_nm: f64, e: &Estimate, motor_velocity_ref_rad_s: f64) -> f64 {
        let spring_wanted = self.spring_wanted_nm(desired_nm, e);
        let acc = match self.prev_w_ref {
            Some(w) => (motor_velocity_ref_rad_s - w) / self.dt_s,
            None => 0.0,
        };
        self.prev_w_ref = Some(motor_velocity_ref_rad_s);
        let acc_ref = self.accel_lp.step(acc);
        spring_wanted + self.motor_inertia * acc_ref // (4.13)
    }
}

/// Disturbance observer `C_DOB`: `d̂ = Q·(Pn⁻¹ τs − u)`, subtracted from the next command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dob {
    q: Biquad,
    q_pn_inv: Biquad,
    limit_nm: f64,
    d_hat: f64,
}

impl Dob {
    pub fn new(c: &ControlParams, dt_s: f64) -> Self {
        let [pn_k, pn_d1, pn_d0] = c.dob_nominal; // (4.15) Pn = k / (s² + d1 s + d0)
        let [q_k, q_d1, q_d0] = c.dob_filter; // (4.16) Q = k / (s² + d1 s + d0)
        Self {
            q: Biquad::from_s([0.0, 0.0, q_k], [1.0, q_d1, q_d0], dt_s),
            // Q·Pn⁻¹ = (k_Q / k_Pn)(s² + d1 s + d0)_Pn / (s² + d1 s + d0)_Q: proper, realisable.
            q_pn_inv: Biquad::from_s(
                [q_k / pn_k, q_k / pn_k * pn_d1, q_k / pn_k * pn_d0],
                [1.0, q_d1, q_d0],
                dt_s,
            ),
            limit_nm: c.dob_limit_nm,
            d_hat: 0.0,
        }
    }

    pub fn reset(&mut self) {
        self.q.reset();
        self.q_pn_inv.reset();
        self.d_hat = 0.0;
    }

    /// Updates the estimate from the motor torque `u_nm` commanded last tick and the spring
    /// torque measured now; returns the compensation to subtract.
    pub fn step(&mut self, u_nm: f64, spring_torque_nm: f64) -> f64 {
        let d = self.q_pn_inv.step(spring_torque_nm) - self.q.step(u_nm);
        self.d_hat = d.clamp(-self.limit_nm, self.limit_nm);
        self.d_hat
    }
}

/// Output of one controller tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControlOut {
    pub current_a: f64,
    pub motor_torque_nm: f64,
}

/// The full low-level controller in one of the four ablation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeaController {
    kind: ControllerKind,
    fb: CascadedPi,
    ff: Feedforward,
    dob: Dob,
    kt: f64,
    last_u_nm: f64,
    ff_velocity: bool,
}

impl SeaController {
    pub fn new(kind: ControllerKind, c: &ControlParams, plant: &PlantParams, dt_s: f64) -> Self {
        let (kp, ki) = if kind == ControllerKind::FbFfDobHg {
            (c.hg_torque_kp_rad_s_per_nm, c.hg_torque_ki_rad_s2_per_nm)
        } else {
            (c.torque_kp_rad_s_per_nm, c.torque_ki_rad_s2_per_nm)
        };
        Self {
            kind,
            fb: CascadedPi::new(
                kp,
                ki,
                c.velocity_kp_a_s_per_rad,
                c.velocity_ki_a_per_rad,
                plant.current_limit_a,
                dt_s,
            ),
            ff: Feedforward::new(c, plant, dt_s),
            dob: Dob::new(c, dt_s),
            kt: c.nominal_torque_constant_nm_per_a,
            last_u_nm: 0.0,
            ff_velocity: c.feedforward_velocity,
        }
    }

    pub fn kind(&self) -> ControllerKind {
        self.kind
    }

    pub fn reset(&mut self) {
        self.fb.reset();
        self.ff.reset();
        self.dob.reset();
        self.last_u_nm = 0.0;
    }

    /// `muscle_nm` is the model's muscle-tone part of `desired_nm`; `time_rate_nm_s` the rate
    /// of its time-driven part (see [`Feedforward::velocity_step`]), `None` to differentiate
    /// `muscle_nm` as a whole (the ankle models); `stretch_rate_nm_s` the foreseen rate of its
    /// stretch-driven edges.
    pub fn step(
        &mut self,
        desired_nm: f64,
        muscle_nm: f64,
        time_rate_nm_s: Option<f64>,
        stretch_rate_nm_s: f64,
        e: &Estimate,
    ) -> ControlOut {
        let err = desired_nm - e.interaction_torque_nm;
        // C_FF's velocity part: the motor reference also carries the wanted deflection rate.
        let w_ff = if self.kind.feedforward() && self.ff_velocity {
            {
                let rate = match time_rate_nm_s {
                    Some(r) => r,
                    None => self.ff.muscle_rate_nm_s(muscle_nm),
                };
                self.ff.velocity_step(rate, stretch_rate_nm_s)
            }
        } else {
            0.0
        };
        let fb = self.fb.step(err, e.qd_rad_s + w_ff, e.motor_rad_s);
        let mut u_nm = fb.current_a * self.kt;
        if self.kind.feedforward() {
            u_nm += self.ff.step(desired_nm, e, fb.motor_velocity_ref_rad_s);
        }
        if self.kind.dob() {
            u_nm -= self.dob.step(self.last_u_nm, e.spring_torque_nm);
        }
        self.last_u_nm = u_nm;
        ControlOut {
            current_a: u_nm / self.kt,
            motor_torque_nm: u_nm,
        }
    }

    /// Tells the controller what was actually applied (after safety), so the observer and the
    /// integrators do not wind up against a clamp.
    pub fn applied(&mut self, motor_torque_nm: f64) {
        let excess_nm = self.last_u_nm - motor_torque_nm;
        if excess_nm.abs() > 1e-9 {
            self.fb.unwind(excess_nm.signum());
        }
        self.last_u_nm = motor_torque_nm;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::sim_hardware;
    use protocol::TrainerKind;

    /// Ticks the feedback against a desired torque far beyond what the drive can give for
    /// 300 ms, then asks for the opposite: how many ticks until the command turns round.
    /// `clip_reported`: the controller is told what the clamp let through.
    fn ticks_to_turn_round(clip_reported: bool) -> usize {
        let hw = sim_hardware(TrainerKind::Arm).unwrap().hw;
        let mut c = SeaController::new(ControllerKind::Fb, &hw.control, &hw.plant, 1e-3);
        let limit_nm = hw.safety.torque_limit_nm;
        let e = Estimate::default();
        for _ in 0..300 {
            let u = c.step(15.0, 0.0, Some(0.0), 0.0, &e).motor_torque_nm;
            c.applied(if clip_reported {
                u.clamp(-limit_nm, limit_nm)
            } else {
                u
            });
        }
        (1..=1000)
            .find(|_| {
                let u = c.step(-15.0, 0.0, Some(0.0), 0.0, &e).motor_torque_nm;
                c.applied(if clip_reported {
                    u.clamp(-limit_nm, limit_nm)
                } else {
                    u
                });
                u < 0.0
            })
            .unwrap_or(usize::MAX)
    }

    /// Conditional integration: held against the torque clamp, the integrators do not wind
    /// up, so the command turns round as soon as the error does; wound up, it takes tens of
    /// milliseconds, the seed of a limit cycle at high gain.
    #[test]
    fn a_clamped_command_does_not_wind_up_the_integrators() {
        let clipped = ticks_to_turn_round(true);
        let wound_up = ticks_to_turn_round(false);
        assert!(clipped <= 2, "{clipped}");
        assert!(wound_up > 10 * clipped, "{wound_up} vs {clipped}");
    }
}

#[cfg(test)]
mod observer_tests {
    use super::{DriveSideAngle, LinkAngle, LinkObserver};
    use std::f64::consts::PI;

    /// A link of 0.046 kg m² pushed by a known 1 Nm and a hand of −3 Nm, measured exactly:
    /// the observer finds the hand's torque.
    #[test]
    fn the_observer_finds_a_constant_hand_torque() {
        let (i, dt) = (0.046, 1e-3);
        let mut o = LinkObserver::new(i, 30.0, 0.0, 1.4e-4, None, dt);
        let (mut q, mut qd) = (0.3, 0.0);
        let mut last = (0.0, 0.0, 0.0);
        for _ in 0..3000 {
            last = o.step(LinkAngle::Joint(q), 1.0);
            let acc = (1.0 - 3.0) / i;
            qd += acc * dt;
            q += qd * dt;
        }
        assert!((last.2 + 3.0).abs() < 0.05, "{last:?}");
    }

    /// One stretch of a link of 0.046 kg m² with a hand torque that swings (the cogwheel's
    /// 6 Hz) and the spring loaded, read by the 14-bit joint encoder and by the drive side
    /// (finer, with the gear's 0.3° backlash on the loaded flank): the hand torque's RMS
    /// error over the stretch, from the joint encoder alone or with the drive side.
    fn hand_torque_error_nm(fine: bool) -> f64 {
        let (i, dt) = (0.046, 1e-3);
        let noise = 1.0e-5;
        let mut o = LinkObserver::new(i, 1.0, 10.0, 1.4e-4, fine.then_some(noise), dt);
        let mut drive = DriveSideAngle::new(noise, dt);
        let step = 2.0 * PI / 16384.0;
        let gap = 0.15_f64.to_radians();
        let (mut q, mut qd) = (0.3, 2.0);
        let (mut sum, mut n) = (0.0, 0);
        for k in 0..2000 {
            let t = k as f64 * dt;
            // The spring pushes the link with 2 Nm and a swing; the hand's torque balances
            // most of it, so the link keeps moving.
            let spring = 2.0 + 0.5 * (2.0 * PI * 6.0 * t).sin();
            let hand = -2.0 - 0.4 * (2.0 * PI * 6.0 * t + 0.3).sin();
            let deflection = spring / 58.6;
            let joint = (q / step).round() * step;
            let motor = q + deflection + gap;
            let angle = if fine {
                drive.step(joint, motor, deflection)
            } else {
                LinkAngle::Joint(joint)
            };
            let (_, _, est) = o.step(angle, spring);
            if t > 0.5 {
                sum += (est - hand) * (est - hand);
                n += 1;
            }
            qd += (spring + hand) / i * dt;
            q += qd * dt;
        }
        (sum / f64::from(n)).sqrt()
    }

    /// The drive side, its backlash taken out, is the finer measurement: the observer's hand
    /// torque error falls to less than half of the joint encoder's alone (measured: 0.048
    /// against 0.126 Nm; what is left is the filter's lag on the 6 Hz swing).
    #[test]
    fn the_drive_side_angle_sharpens_the_hand_torque() {
        let joint = hand_torque_error_nm(false);
        let fine = hand_torque_error_nm(true);
        assert!(fine < joint / 2.0, "fine {fine} Nm vs joint {joint} Nm");
    }

    /// The drive side's flank offsets are learned against the joint encoder: the angle it
    /// gives is the link's within the encoder's quantisation averaged out, on either flank
    /// (the gap moves the drive side by the whole backlash when the load turns round); with
    /// the gear in its gap it hands over the joint encoder.
    #[test]
    fn the_drive_side_angle_takes_the_backlash_out() {
        let dt = 1e-3;
        let mut drive = DriveSideAngle::new(1.0e-5, dt);
        let step = 2.0 * PI / 16384.0;
        let gap = 0.15_f64.to_radians();
        let mut worst = [0.0_f64; 2];
        let mut handed_over = false;
        for k in 0..4000 {
            let t = k as f64 * dt;
            let q = 0.5 + 0.3 * (2.0 * PI * 0.7 * t).sin();
            let joint = (q / step).round() * step;
            // The load turns round every second: 1 s on one flank, 1 s on the other, with a
            // few ms in the gap between.
            let phase = t % 2.0;
            let (deflection, side) = if phase < 0.995 {
                (0.02, 1.0)
            } else if !(1.0..1.995).contains(&phase) {
                (0.0, 0.0)
            } else {
                (-0.02, -1.0)
            };
            let motor = q + deflection + side * gap;
            match drive.step(joint, motor, deflection) {
                LinkAngle::Fine(y) => {
                    // After a flank has been seen for a while.
                    if t % 1.0 > 0.6 && t > 2.0 {
                        let f = usize::from(side < 0.0);
                        worst[f] = worst[f].max((y - q).abs());
                    }
                }
                LinkAngle::Joint(y) => {
                    assert_eq!(side, 0.0, "handed over only in the gap");
                    assert_eq!(y, joint);
                    handed_over = true;
                }
            }
        }
        assert!(handed_over);
        for w in worst {
            assert!(w < step / 4.0, "{w} rad against the encoder's {step}");
        }
    }
}
