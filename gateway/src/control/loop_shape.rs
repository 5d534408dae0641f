//! Loop shaping of the SEA torque controller: the frequency response of the torque loop,
//! broken at the torque error, on the linearised two-mass plant of the simulated trainer
//! ((4.9)/(4.10), with the limb fixed (2.1)/(4.14)) held by the trainee's hand, with every
//! other loop of the controller closed (velocity loop, feedforward (4.13), DOB (4.15)/(4.16)).
//!
//! The controller is evaluated exactly as it is discretised in [`super`] (Tustin biquads,
//! backward differences, forward-Euler integrators) at `z = e^{jωT}`; the continuous plant
//! gets a zero-order hold and `delay_samples` whole samples of computation delay. Gravity,
//! friction, backlash and saturation are left out (they are what the margins are for). The
//! rendered behaviour enters as a linear model `τd = −B θ̇ − I θ̈` (limb on hand, joint
//! side): `B` is the steepest slope of the muscle tone (lead-pipe (4.1) at zero velocity:
//! τavg / ωthresh), `I` the rendered forearm inertia (4.12).
//!
//! Pure functions, no I/O; used by the tests and to pick the gains in `params/sim-*.toml`.

use super::ControllerKind;
use crate::params::{ControlParams, PlantParams, TraineeParams};
use std::f64::consts::{FRAC_1_SQRT_2, PI};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A complex number (only what the frequency response needs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Complex {
    pub re: f64,
    pub im: f64,
}

impl Complex {
    pub const fn new(re: f64, im: f64) -> Self {
        Self { re, im }
    }
    pub fn real(re: f64) -> Self {
        Self { re, im: 0.0 }
    }
    /// `e^{jθ}`.
    pub fn cis(theta: f64) -> Self {
        Self::new(theta.cos(), theta.sin())
    }
    pub fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }
    pub fn arg(self) -> f64 {
        self.im.atan2(self.re)
    }
    pub fn recip(self) -> Self {
        let d = self.re * self.re + self.im * self.im;
        Self::new(self.re / d, -self.im / d)
    }
}

impl Add for Complex {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.re + o.re, self.im + o.im)
    }
}
impl Sub for Complex {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.re - o.re, self.im - o.im)
    }
}
impl Mul for Complex {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        Self::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}
impl Mul<Complex> for f64 {
    type Output = Complex;
    fn mul(self, o: Complex) -> Complex {
        Complex::new(self * o.re, self * o.im)
    }
}
impl Div for Complex {
    type Output = Self;
    #[allow(clippy::suspicious_arithmetic_impl)] // Division is multiplication by the inverse.
    fn div(self, o: Self) -> Self {
        self * o.recip()
    }
}
impl Neg for Complex {
    type Output = Self;
    fn neg(self) -> Self {
        Self::new(-self.re, -self.im)
    }
}

/// The linearised behaviour the controller renders (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderedLinear {
    /// Rendered damping, Nm/(rad/s).
    pub damping_nm_s_per_rad: f64,
    /// Rendered inertia, kg·m².
    pub inertia_kgm2: f64,
}

/// Everything the loop depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSpec {
    pub kind: ControllerKind,
    pub control: ControlParams,
    pub plant: PlantParams,
    pub trainee: TraineeParams,
    pub rendered: RenderedLinear,
    pub dt_s: f64,
    /// Whole samples of delay between reading the sensors and the motor acting on the command.
    pub delay_samples: u32,
    /// The old muscle-rate velocity feedforward (rate of the whole muscle torque, hence of the
    /// rendered damping along the measured motion). The controller now feeds forward only the
    /// model's time-driven rate, an exogenous input that does not enter the loop.
    pub muscle_rate_feedforward: bool,
}

/// Tustin discretisation of `(n2 s² + n1 s + n0) / (d2 s² + d1 s + d0)` at `z` (as
/// [`dsp::Biquad::from_s`]).
fn tustin(num: [f64; 3], den: [f64; 3], z: Complex, dt_s: f64) -> Complex {
    let zi = z.recip();
    let one = Complex::real(1.0);
    let s = (2.0 / dt_s) * ((one - zi) / (one + zi));
    let poly = |c: [f64; 3]| c[0] * (s * s) + c[1] * s + Complex::real(c[2]);
    poly(num) / poly(den)
}

/// A second-order Butterworth low-pass at `fc_hz`, pre-warped (as `Biquad::lowpass`).
fn lowpass(fc_hz: f64, z: Complex, dt_s: f64) -> Complex {
    let wc = 2.0 / dt_s * (PI * fc_hz * dt_s).tan();
    tustin(
        [0.0, 0.0, wc * wc],
        [1.0, wc / FRAC_1_SQRT_2, wc * wc],
        z,
        dt_s,
    )
}

/// The torque loop's frequency response `L(jω)` at `omega_rad_s`, broken at the torque error
/// (so `1 + L` is the return difference the torque error sees).
pub fn torque_loop(spec: &LoopSpec, omega_rad_s: f64) -> Complex {
    let (c, p, h, r) = (&spec.control, &spec.plant, &spec.trainee, &spec.rendered);
    let t = spec.dt_s;
    let one = Complex::real(1.0);
    let s = Complex::new(0.0, omega_rad_s);
    let z = Complex::cis(omega_rad_s * t);
    let zi = z.recip();
    // Plant (joint side): motor Jm θ̈m + bm θ̇m + ks(θm − q) = η u, link IL q̈ + (bL + bh) q̇ +
    // (ks + kh) q = ks θm, the hand a spring-damper to a fixed target.
    let ks = p.spring_stiffness_nm_per_rad;
    let kh = h.hand_stiffness_nm_per_deg.to_degrees();
    let bh = h.hand_damping_nm_per_dps.to_degrees();
    let a = p.motor_inertia_kgm2 * (s * s) + p.motor_damping_nm_s_per_rad * s + Complex::real(ks);
    let b = p.link_inertia_kgm2 * (s * s)
        + (p.link_damping_nm_s_per_rad + bh) * s
        + Complex::real(ks + kh);
    let det = a * b - Complex::real(ks * ks);
    // Zero-order hold, the current loop's first-order lag and the computation delay.
    let zoh = (one - Complex::cis(-omega_rad_s * t)) / (t * s);
    let current = one / (one + (1.0 / (2.0 * PI * p.current_bandwidth_hz)) * s);
    let mut delay = one;
    for _ in 0..spec.delay_samples {
        delay = delay * zi;
    }
    let g = p.efficiency * (zoh * current * delay);
    // Per unit of commanded motor torque:
    let motor = (b / det) * g;
    let link = (ks * (one / det)) * g;
    let diff = (1.0 / t) * (one - zi);
    let qd = lowpass(c.link_velocity_filter_hz, z, t) * diff * link;
    let qdd = lowpass(c.link_accel_filter_hz, z, t) * diff * qd;
    let wm = lowpass(c.motor_velocity_filter_hz, z, t) * diff * motor;
    let spring = ks * (motor - link);
    let y = spring - c.nominal_link_inertia_kgm2 * qdd; // (4.18)
    let desired = -(r.damping_nm_s_per_rad * qd) - r.inertia_kgm2 * qdd; // linear (4.8)
    let integ = t * (one / (one - zi));
    let hg = spec.kind == ControllerKind::FbFfDobHg;
    let (kp, ki) = if hg {
        (c.hg_torque_kp_rad_s_per_nm, c.hg_torque_ki_rad_s2_per_nm)
    } else {
        (c.torque_kp_rad_s_per_nm, c.torque_ki_rad_s2_per_nm)
    };
    let torque_pi = Complex::real(kp) + ki * integ;
    let vel_pi = c.nominal_torque_constant_nm_per_a
        * (Complex::real(c.velocity_kp_a_s_per_rad) + c.velocity_ki_a_per_rad * integ);
    // The motor torque u as u = k_dw Δω + k_u u, with Δω the torque loop's output.
    let muscle = -(r.damping_nm_s_per_rad * qd);
    let w_ff = if spec.kind.feedforward() && spec.muscle_rate_feedforward {
        (1.0 / ks) * (lowpass(c.ff_rate_filter_hz, z, t) * diff * muscle)
    } else {
        Complex::real(0.0)
    };
    let mut k_u = vel_pi * (qd + w_ff - wm);
    let mut k_dw = vel_pi;
    if spec.kind.feedforward() {
        // (4.13): the wanted spring torque and the motor inertia along the reference.
        let acc_hz = c.motor_accel_filter_hz.unwrap_or(c.link_accel_filter_hz);
        let acc_ref = c.nominal_motor_inertia_kgm2 * (lowpass(acc_hz, z, t) * diff);
        k_u = k_u + desired + c.nominal_link_inertia_kgm2 * qdd + acc_ref * (qd + w_ff);
        k_dw = k_dw + acc_ref;
    }
    if spec.kind.dob() {
        // (4.15)/(4.16): u = (u_c − Q Pn⁻¹ τs) / (1 − Q z⁻¹).
        let [pn_k, pn_d1, pn_d0] = c.dob_nominal;
        let [q_k, q_d1, q_d0] = c.dob_filter;
        let q = tustin([0.0, 0.0, q_k], [1.0, q_d1, q_d0], z, t);
        let r = q_k / pn_k;
        let q_pn_inv = tustin([r, r * pn_d1, r * pn_d0], [1.0, q_d1, q_d0], z, t);
        let den = one - q * zi;
        k_u = (k_u - q_pn_inv * spring) / den;
        k_dw = k_dw / den;
    }
    let u_per_dw = k_dw / (one - k_u);
    torque_pi * u_per_dw * (y - desired)
}

/// Crossovers and margins of a loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    /// The highest gain crossover, Hz.
    pub crossover_hz: f64,
    /// The smallest phase margin over all gain crossovers, degrees.
    pub phase_margin_deg: f64,
    /// The smallest gain margin over all phase crossovers above the first gain crossover, dB.
    pub gain_margin_db: f64,
}

/// Scans `L(jω)` from 0.1 Hz to just below Nyquist on a log grid.
pub fn margins(spec: &LoopSpec) -> Margins {
    let nyquist_hz = 0.5 / spec.dt_s;
    let n = 3000;
    let f_at = |k: usize| 0.1 * (0.9 * nyquist_hz / 0.1).powf(k as f64 / n as f64);
    let l_at = |f: f64| torque_loop(spec, 2.0 * PI * f);
    let mut out = Margins {
        crossover_hz: f64::NAN,
        phase_margin_deg: f64::INFINITY,
        gain_margin_db: f64::INFINITY,
    };
    let mut prev = l_at(f_at(0));
    let mut first_crossover = None;
    for k in 1..=n {
        let f = f_at(k);
        let l = l_at(f);
        if (prev.abs() - 1.0) * (l.abs() - 1.0) <= 0.0 {
            let pm = 180.0 + l.arg().to_degrees();
            out.phase_margin_deg = out.phase_margin_deg.min(pm);
            out.crossover_hz = f;
            first_crossover.get_or_insert(f);
        }
        // A phase crossover: the response crosses the negative real axis.
        if prev.im * l.im < 0.0 && l.re < 0.0 && first_crossover.is_some() && l.abs() > 0.0 {
            out.gain_margin_db = out.gain_margin_db.min(-20.0 * l.abs().log10());
        }
        prev = l;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::sim_hardware;
    use protocol::TrainerKind;

    fn spec(kind: ControllerKind, damping: f64) -> LoopSpec {
        let hw = sim_hardware(TrainerKind::Arm).unwrap().hw;
        LoopSpec {
            kind,
            control: hw.control,
            plant: hw.plant,
            trainee: hw.trainee,
            rendered: RenderedLinear {
                damping_nm_s_per_rad: damping,
                inertia_kgm2: 0.071,
            },
            dt_s: 1e-3,
            delay_samples: 1,
            muscle_rate_feedforward: false,
        }
    }

    #[test]
    fn the_discretised_filters_match_their_continuous_prototypes_well_below_nyquist() {
        let t = 1e-3;
        let w = 2.0 * PI * 5.0;
        let z = Complex::cis(w * t);
        let lp = lowpass(25.0, z, t);
        // |H(j 2π 5)| of a 25 Hz Butterworth: 1 / sqrt(1 + (5/25)^4).
        assert!((lp.abs() - 1.0 / (1.0f64 + 0.2f64.powi(4)).sqrt()).abs() < 1e-3);
        let pn = tustin([0.0, 0.0, 2524.0], [1.0, 13.0, 2524.0], z, t);
        let s = Complex::new(0.0, w);
        let exact = Complex::real(2524.0) / (s * s + 13.0 * s + Complex::real(2524.0));
        assert!((pn - exact).abs() < 0.01 * exact.abs());
    }

    /// Every setting of the ablation on the healthy arm (rendered forearm inertia only): at
    /// least 45° of phase margin and 6 dB of gain margin; the first three cross near the
    /// seed's ~10 Hz torque loop, the high-gain setting well above them (seed 4.2D: with
    /// `C_FF` and `C_DOB` "the torque loop P gain … could be further increased").
    #[test]
    fn every_setting_has_45_degrees_of_phase_margin_on_the_healthy_arm() {
        let mut crossover = vec![];
        for kind in ControllerKind::ALL {
            let m = margins(&spec(kind, 0.0));
            assert!(m.phase_margin_deg >= 45.0, "{kind}: {m:?}");
            assert!(m.gain_margin_db >= 6.0, "{kind}: {m:?}");
            let band = if kind == ControllerKind::FbFfDobHg {
                15.0..30.0
            } else {
                5.0..15.0
            };
            assert!(band.contains(&m.crossover_hz), "{kind}: {m:?}");
            crossover.push(m.crossover_hz);
        }
        assert!(crossover[3] > 1.5 * crossover[2], "{crossover:?}");
    }

    /// The settings before loop shaping (1.07 / 1.6 rad/s per Nm with the muscle-rate velocity
    /// feedforward, 25 Hz velocity filter) leave the lead-pipe loop with far less margin than
    /// today's, whose high gain is higher still (1.8): the margin was lost to the feedforward
    /// of the whole muscle rate, a loop through the rendered damping, not to the gain.
    #[test]
    fn the_old_gains_had_too_little_margin_for_the_lead_pipe() {
        let mut old = spec(ControllerKind::FbFfDobHg, 2.8);
        old.control.torque_kp_rad_s_per_nm = 1.07;
        old.control.hg_torque_kp_rad_s_per_nm = 1.6;
        old.control.hg_torque_ki_rad_s2_per_nm = 15.0;
        old.control.link_velocity_filter_hz = 25.0;
        old.muscle_rate_feedforward = true;
        let now = margins(&spec(ControllerKind::FbFfDobHg, 2.8));
        let before = margins(&old);
        assert!(before.phase_margin_deg < 15.0, "{before:?}");
        assert!(
            now.phase_margin_deg > before.phase_margin_deg + 10.0,
            "{now:?}"
        );
    }

    /// Rendering a steep damper through the same loop costs phase: the margins fall as the
    /// rendered damping grows (this is what limits the lead-pipe and cogwheel conditions).
    #[test]
    fn rendered_damping_costs_phase_margin() {
        let soft = margins(&spec(ControllerKind::Fb, 0.5));
        let steep = margins(&spec(ControllerKind::Fb, 2.8));
        assert!(
            steep.phase_margin_deg < soft.phase_margin_deg,
            "{soft:?} {steep:?}"
        );
    }
}
