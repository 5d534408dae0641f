//! Simulated trainers: a two-mass series-elastic actuator driving the limb, and a virtual
//! trainee whose hand holds the limb with a finite impedance and follows a scripted maneuver,
//! so the interaction torque emerges from the physics rather than being assumed.
//!
//! Coordinates are joint-side: `q` (rad) turns positive where positive torque pushes it
//! (plantarflexion on the ankle, flexion on the arm: q = forearm segment angle = 180° − elbow
//! angle). The motor's angle and inertia are reflected through the whole drivetrain.
//!
//! ```text
//!   current cmd → [C620 current loop, limit] → η·Kt·i → motor Jm, bm, Coulomb + stiction
//!                                                   │ θm
//!                                       backlash dead-band ± b/2
//!                                                   │
//!                                         series spring ks (AS5311 measures it)
//!                                                   │ q
//!        gravity (m g l cos q) ─→ limb IL, bL ←─ hand k_h(q* − q) + b_h(q̇* − q̇), saturated
//! ```
//! With the limb fixed the motor side is (2.1) on the ankle and (4.14) on the arm (see the
//! comments in `params/sim-*.toml`). Every parameter lives in those files.

pub mod trainee;

use crate::params::PlantParams;
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::f64::consts::PI;

const G: f64 = 9.81;

/// What the hand does this tick (set by the trainee, integrated by the plant each sub-step).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Hand {
    pub target_q_rad: f64,
    pub target_qd_rad_s: f64,
    pub stiffness_nm_per_rad: f64,
    pub damping_nm_s_per_rad: f64,
    /// The hand's torque is saturated at ± this.
    pub limit_nm: f64,
}

/// Raw sensor readings of one tick, joint-side units, after noise and quantisation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Readings {
    pub joint_angle_rad: f64,
    pub motor_angle_rad: f64,
    pub spring_deflection_rad: f64,
    pub motor_current_a: f64,
}

/// The true state, for scoring and tests (a real trainer has no such thing).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Truth {
    pub q_rad: f64,
    pub qd_rad_s: f64,
    pub motor_rad: f64,
    pub motor_rad_s: f64,
    pub current_a: f64,
    /// Torque the limb exerts on the trainee's hand (the negative of the hand's torque).
    pub felt_torque_nm: f64,
    pub spring_torque_nm: f64,
}

#[derive(Debug, Clone)]
pub struct SeaPlant {
    p: PlantParams,
    dt_s: f64,
    imperfect: bool,
    th_m: f64,
    w_m: f64,
    q: f64,
    qd: f64,
    i_a: f64,
    hand_nm: f64,
    rng: StdRng,
}

/// A standard normal draw (Box–Muller), without allocation.
pub(crate) fn gauss(rng: &mut StdRng) -> f64 {
    use rand::Rng;
    let u1: f64 = rng.r#gen::<f64>().max(1e-300);
    let u2: f64 = rng.r#gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

fn quantize(x: f64, step: f64) -> f64 {
    if step > 0.0 {
        (x / step).round() * step
    } else {
        x
    }
}

impl SeaPlant {
    /// A plant at rest with the limb at clinical angle `angle_deg`, the spring relaxed.
    /// `imperfect = false` switches off friction, stiction, backlash, noise and quantisation
    /// (for tests that isolate a model).
    pub fn new(p: PlantParams, dt_s: f64, angle_deg: f64, imperfect: bool, seed: u64) -> Self {
        let q = ((angle_deg - p.angle_offset_deg) / p.angle_sign).to_radians();
        let mut s = Self {
            p,
            dt_s,
            imperfect,
            th_m: q,
            w_m: 0.0,
            q,
            qd: 0.0,
            i_a: 0.0,
            hand_nm: 0.0,
            rng: StdRng::seed_from_u64(seed),
        };
        // Start with the spring holding the limb's weight so the first ticks are quiet.
        let g = s.gravity_nm();
        s.th_m = q - g / p.spring_stiffness_nm_per_rad;
        s
    }

    pub fn params(&self) -> &PlantParams {
        &self.p
    }

    /// Clinical angle of a joint-side angle.
    pub fn clinical_deg(&self, q_rad: f64) -> f64 {
        self.p.angle_offset_deg + self.p.angle_sign * q_rad.to_degrees()
    }

    /// Joint-side angle of a clinical angle.
    pub fn joint_rad(&self, clinical_deg: f64) -> f64 {
        ((clinical_deg - self.p.angle_offset_deg) / self.p.angle_sign).to_radians()
    }

    fn gravity_nm(&self) -> f64 {
        self.p.gravity_sign * self.p.link_mass_kg * G * self.p.link_com_m * self.q.cos()
    }

    fn backlash(&self, x: f64) -> f64 {
        if !self.imperfect {
            return x;
        }
        let b = self.p.backlash_deg.to_radians() / 2.0;
        if x > b {
            x - b
        } else if x < -b {
            x + b
        } else {
            0.0
        }
    }

    /// Advances one tick (1 ms) under a current command and the hand.
    pub fn step(&mut self, current_cmd_a: f64, hand: &Hand) {
        let p = self.p;
        let n = p.substeps.max(1);
        let h = self.dt_s / f64::from(n);
        let cmd = if current_cmd_a.is_finite() {
            current_cmd_a.clamp(-p.current_limit_a, p.current_limit_a)
        } else {
            0.0
        };
        let alpha = 1.0 - (-2.0 * PI * p.current_bandwidth_hz * h).exp();
        let stop_lo = p.hard_stop_min_deg.min(p.hard_stop_max_deg);
        let stop_hi = p.hard_stop_max_deg.max(p.hard_stop_min_deg);
        for _ in 0..n {
            self.i_a += (cmd - self.i_a) * alpha;
            let tau_m = p.efficiency * p.torque_constant_nm_per_a * self.i_a;
            let tau_s = p.spring_stiffness_nm_per_rad * self.backlash(self.th_m - self.q);
            // The hand: a saturated impedance around the trainee's target.
            let raw = hand.stiffness_nm_per_rad * (hand.target_q_rad - self.q)
                + hand.damping_nm_s_per_rad * (hand.target_qd_rad_s - self.qd);
            self.hand_nm = raw.clamp(-hand.limit_nm, hand.limit_nm);
            // Mechanical end stops (clinical angles).
            let clin = self.clinical_deg(self.q);
            let mut stop_clin = 0.0;
            if clin > stop_hi {
                stop_clin = -p.hard_stop_stiffness_nm_per_deg * (clin - stop_hi);
            } else if clin < stop_lo {
                stop_clin = p.hard_stop_stiffness_nm_per_deg * (stop_lo - clin);
            }
            let tau_stop =
                p.angle_sign * stop_clin - if stop_clin != 0.0 { 0.5 * self.qd } else { 0.0 };
            let tau_link = tau_s + self.hand_nm + self.gravity_nm()
                - p.link_damping_nm_s_per_rad * self.qd
                + tau_stop;
            self.qd += tau_link / p.link_inertia_kgm2 * h;
            self.q += self.qd * h;

            // Motor side with viscous, Coulomb friction and stiction.
            let drive = tau_m - tau_s - p.motor_damping_nm_s_per_rad * self.w_m;
            if self.imperfect {
                let v_stick = p.stiction_velocity_dps.to_radians();
                let j = p.motor_inertia_kgm2;
                if self.w_m.abs() < v_stick {
                    // Stuck until the drive overcomes the breakaway torque.
                    self.w_m = if drive.abs() < p.stiction_nm {
                        0.0
                    } else {
                        self.w_m + (drive - p.coulomb_friction_nm * drive.signum()) / j * h
                    };
                } else {
                    let w_new =
                        self.w_m + (drive - p.coulomb_friction_nm * self.w_m.signum()) / j * h;
                    // Friction can stop the motor but never reverse it within a step.
                    self.w_m = if w_new * self.w_m < 0.0 { 0.0 } else { w_new };
                }
            } else {
                self.w_m += drive / p.motor_inertia_kgm2 * h;
            }
            self.th_m += self.w_m * h;
        }
    }

    /// Sensor readings of the current state.
    pub fn read(&mut self) -> Readings {
        let p = self.p;
        let spring = self.backlash(self.th_m - self.q);
        if !self.imperfect {
            return Readings {
                joint_angle_rad: self.q,
                motor_angle_rad: self.th_m,
                spring_deflection_rad: spring,
                motor_current_a: self.i_a,
            };
        }
        let angle_step = 2.0 * PI / f64::from(1u32 << p.angle_bits.min(24));
        let angle_noise = p.angle_noise_deg.to_radians() * gauss(&mut self.rng);
        let defl_noise = p.deflection_noise_rad * gauss(&mut self.rng);
        let cur_noise = p.current_noise_a * gauss(&mut self.rng);
        Readings {
            joint_angle_rad: quantize(self.q + angle_noise, angle_step),
            motor_angle_rad: quantize(self.th_m, p.motor_angle_resolution_rad),
            spring_deflection_rad: quantize(spring + defl_noise, p.deflection_resolution_rad),
            motor_current_a: self.i_a + cur_noise,
        }
    }

    pub fn truth(&self) -> Truth {
        let spring = self.p.spring_stiffness_nm_per_rad * self.backlash(self.th_m - self.q);
        Truth {
            q_rad: self.q,
            qd_rad_s: self.qd,
            motor_rad: self.th_m,
            motor_rad_s: self.w_m,
            current_a: self.i_a,
            felt_torque_nm: -self.hand_nm,
            spring_torque_nm: spring,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::sim_hardware;
    use protocol::TrainerKind;

    /// With the limb held fixed, a current step rings at the open-loop natural frequency the
    /// seed identified: ≈16 Hz on the ankle (2.1), ≈3 Hz on the arm (4.14).
    fn ring_hz(kind: TrainerKind, start_deg: f64) -> f64 {
        let hw = sim_hardware(kind).unwrap().hw;
        let mut plant = SeaPlant::new(hw.plant, 1e-3, start_deg, false, 1);
        let hold = Hand {
            target_q_rad: plant.joint_rad(start_deg),
            target_qd_rad_s: 0.0,
            stiffness_nm_per_rad: 1e5,
            damping_nm_s_per_rad: 50.0,
            limit_nm: 1e6,
        };
        let mut trace = vec![];
        for _ in 0..3000 {
            plant.step(1.0, &hold);
            trace.push(plant.truth().spring_torque_nm);
        }
        let mean = trace[2000..].iter().sum::<f64>() / 1000.0;
        let mut ups = vec![];
        for k in 1..1500 {
            if trace[k - 1] < mean && trace[k] >= mean {
                ups.push(k);
            }
        }
        1000.0 * (ups.len() - 1) as f64 / (ups[ups.len() - 1] - ups[0]) as f64
    }

    #[test]
    fn open_loop_natural_frequencies_match_the_seed() {
        let ankle = ring_hz(TrainerKind::Ankle, 0.0);
        assert!((ankle - 15.5).abs() < 1.5, "ankle {ankle} Hz");
        let arm = ring_hz(TrainerKind::Arm, 90.0);
        assert!((arm - 3.0).abs() < 0.4, "arm {arm} Hz");
    }

    #[test]
    fn quantisation_and_noise_are_on_only_when_asked() {
        let hw = sim_hardware(TrainerKind::Arm).unwrap().hw;
        let mut a = SeaPlant::new(hw.plant, 1e-3, 90.3, true, 7);
        let r = a.read();
        let step = 2.0 * PI / 16384.0;
        assert!(((r.joint_angle_rad / step) - (r.joint_angle_rad / step).round()).abs() < 1e-6);
        let mut b = SeaPlant::new(hw.plant, 1e-3, 90.3, false, 7);
        assert_eq!(b.read().joint_angle_rad, b.truth().q_rad);
    }
}
