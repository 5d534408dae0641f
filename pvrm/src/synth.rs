//! Synthetic patients: the arm of chapter 4 with a known catch angle, H and Q (or lead-pipe
//! or cogwheel rigidity), stretched by a clinician-like hand and recorded the way the PVRM
//! rig records (seed 5.3–5.4), written in the recording format.
//!
//! **This is how the pipeline is tested. It is not evidence about patients**: every number
//! below is the generator's own, drawn around the research's figures, and a pipeline that
//! recovers them has only shown that it inverts this generator.
//!
//! The limb: the forearm + hand segment about the elbow, `I φ̈f = τclinician − m g LCOM cos φf
//! − τmuscle` (5.2), with the upper arm held near vertical (a slow sway of ±1.5°). The muscle:
//! the spasticity model of (4.3)–(4.7) (the gateway's, re-stated here so that this crate does
//! not depend on the gateway) with raised-cosine catch and release edges; lead-pipe (4.1) and
//! cogwheel (4.2) for rigidity. The clinician: a hand of finite impedance that holds the
//! forearm's weight and drives it toward a reference that keeps accelerating until the end
//! of the range (a fast stretch is flung, not paced), then holds, then resets slowly.

use crate::format::Muscle;
use crate::process::{G_MPS2, Segment};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::f64::consts::PI;
use std::fmt::Write as _;

/// Sensor and model imperfections (the defaults are the "realistic" cohort's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Noise {
    /// White noise on each IMU's inclination, deg RMS.
    pub imu_angle_deg: f64,
    /// White noise on each gyroscope, °/s RMS.
    pub gyro_dps: f64,
    /// Each gyroscope's constant bias per trial, drawn with this SD, °/s.
    pub gyro_bias_dps: f64,
    pub ft_force_n: f64,
    pub ft_torque_nm: f64,
    /// The F/T sensor's offset per trial, drawn with this SD (force; torque a tenth of it, Nm).
    pub ft_offset_n: f64,
    /// How far each subject's true segment mass, COM and inertia lie from the anthropometric
    /// table's (relative SD).
    pub anthropometric: f64,
    /// Where the PVRM's one clock starts (its IMUs and F/T share it), up to this many seconds.
    pub rig_clock_offset_s: f64,
    /// The sEMG receiver's clock: offset up to this many seconds, drift with this SD (ppm).
    pub emg_clock_offset_s: f64,
    pub emg_drift_ppm: f64,
    /// sEMG baseline noise (mV RMS) and mains interference amplitude (mV).
    pub emg_noise_mv: f64,
    pub emg_mains_mv: f64,
}

impl Noise {
    pub const REALISTIC: Noise = Noise {
        imu_angle_deg: 0.5,
        gyro_dps: 1.0,
        gyro_bias_dps: 1.5,
        ft_force_n: 0.3,
        ft_torque_nm: 0.03,
        ft_offset_n: 0.5,
        anthropometric: 0.05,
        rig_clock_offset_s: 5.0,
        emg_clock_offset_s: 2.0,
        emg_drift_ppm: 50.0,
        emg_noise_mv: 0.005,
        emg_mains_mv: 0.05,
    };
    pub const NONE: Noise = Noise {
        imu_angle_deg: 0.0,
        gyro_dps: 0.0,
        gyro_bias_dps: 0.0,
        ft_force_n: 0.0,
        ft_torque_nm: 0.0,
        ft_offset_n: 0.0,
        anthropometric: 0.0,
        rig_clock_offset_s: 0.0,
        emg_clock_offset_s: 0.0,
        emg_drift_ppm: 0.0,
        emg_noise_mv: 0.001,
        emg_mains_mv: 0.0,
    };
}

/// What cohort to generate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthConfig {
    pub seed: u64,
    /// Spasticity subjects per MAS level.
    pub subjects_per_level: usize,
    pub mas_levels: Vec<u8>,
    /// Also lead-pipe and cogwheel rigidity (UPDRS 1–3) and healthy subjects, the research's
    /// planned recruitment (table 5.3: 40 + 30 + 30 + 10 = 110 at 10 per group).
    pub rigidity_and_healthy: bool,
    /// Fast stretches per muscle group (the protocol's 3).
    pub fast_per_muscle: usize,
    /// Slow extension–flexion cycles (the protocol's 5; 0 writes no slow trial).
    pub slow_cycles: usize,
    pub noise: Noise,
    /// The first this-many fast trials of every subject carry a voluntary contraction of the
    /// stretched muscle (sEMG only), which the 70 % MVIC rule must reject.
    pub voluntary_trials: usize,
    /// The next this-many fast trials are stretched too slowly to catch (below vL).
    pub gated_trials: usize,
    /// **[choice]** The catch and release edges' rise, ms: electromechanical delay plus the
    /// twitch's rise (the gateway renders 120 ms; a patient's reflex rises in 40–100 ms).
    pub edge_ms: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            subjects_per_level: 10,
            mas_levels: vec![1, 2, 3, 4],
            rigidity_and_healthy: false,
            fast_per_muscle: 3,
            slow_cycles: 5,
            noise: Noise::REALISTIC,
            voluntary_trials: 0,
            gated_trials: 0,
            edge_ms: 80.0,
        }
    }
}

/// A synthetic subject's truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TruthSubject {
    pub id: String,
    pub condition: crate::format::Condition,
    /// MAS of the spastic muscle group (the other is MAS 0), or the UPDRS score (rigidity).
    pub level: u8,
    pub spastic_muscle: Option<Muscle>,
    /// In stretch coordinates, the biceps' scale (triceps: 195° − elbow angle).
    pub catch_angle_deg: f64,
    pub h_nm_per_rad_s: f64,
    pub q: f64,
    pub d_deg: f64,
    pub k_post_nm_per_deg: f64,
    pub rom_deg: f64,
    pub trials: Vec<TruthTrial>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TruthTrial {
    pub trial: String,
    /// Where and how fast the model caught (none: no catch on this stretch).
    pub catch_onset_deg: Option<f64>,
    pub catch_onset_velocity_dps: Option<f64>,
    pub voluntary: bool,
}

/// A cohort: the files of the recording format and the truth behind them.
#[derive(Debug, Clone, PartialEq)]
pub struct Cohort {
    pub files: Vec<(String, Vec<u8>)>,
    pub truth: Vec<TruthSubject>,
}

/// Table 4.1's per-level constants the research did not extract from patients (D from Park
/// et al., θROM and kpost tuned by clinicians).
const D_DEG: [f64; 4] = [60.0, 50.0, 30.0, 25.0];
const ROM_DEG: [f64; 4] = [150.0, 150.0, 150.0, 130.0];
const K_POST: [f64; 4] = [0.0, 0.0, 0.05, 0.05];
/// (4.1) τavg for UPDRS 1–3, flexion and extension.
const LR_FLEXION_NM: [f64; 3] = [1.2, 2.0, 2.6];
const LR_EXTENSION_NM: [f64; 3] = [2.0, 2.5, 3.2];
const MIRROR_SUM_DEG: f64 = 195.0;
const SIM_HZ: f64 = 2000.0;

fn gauss(rng: &mut StdRng) -> f64 {
    // Box–Muller (rand 0.8 without rand_distr).
    let u1: f64 = rng.r#gen::<f64>().max(1e-300);
    let u2: f64 = rng.r#gen();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

fn normal(rng: &mut StdRng, mean: f64, sd: f64) -> f64 {
    mean + sd * gauss(rng)
}

/// The spasticity parameters of one subject (stretch coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SpParams {
    catch_deg: f64,
    h_nm_per_rad_s: f64,
    q: f64,
    d_deg: f64,
    k_post_nm_per_deg: f64,
    rom_deg: f64,
    b_pre_nm_per_dps: f64,
    b_post_nm_per_dps: f64,
    gate_dps: f64,
    edge_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum SpState {
    Rest,
    Pre {
        t0: f64,
        s0: f64,
        gated: bool,
    },
    Catch {
        t0: f64,
        dur: f64,
        pre: f64,
        amp: f64,
    },
    Post {
        s0: f64,
        level: f64,
    },
    Reset {
        t0: f64,
        from: f64,
    },
}

/// (4.3)–(4.7) with raised-cosine edges, as the gateway renders it.
#[derive(Debug, Clone, Copy)]
struct Spastic {
    p: SpParams,
    state: SpState,
    edge: (f64, f64, f64),
    edge_now: f64,
    peak_s: f64,
    last: f64,
}

impl Spastic {
    fn new(p: SpParams) -> Self {
        Self {
            p,
            state: SpState::Rest,
            edge: (0.0, 0.0, 0.0),
            edge_now: 0.0,
            peak_s: f64::MIN,
            last: 0.0,
        }
    }

    fn ramp(&self, t: f64) -> f64 {
        let (from, to, t0) = self.edge;
        if self.p.edge_s <= 0.0 {
            return to;
        }
        let x = ((t - t0) / self.p.edge_s).clamp(0.0, 1.0);
        from + (to - from) * 0.5 * (1.0 - (PI * x).cos())
    }

    /// Stretch angle `s`, speed `v`; returns the resisting torque and a catch onset.
    fn step(&mut self, t: f64, s: f64, v: f64) -> (f64, Option<(f64, f64)>) {
        let p = self.p;
        let mut onset = None;
        self.peak_s = match self.state {
            SpState::Pre { .. } | SpState::Post { .. } => self.peak_s.max(s),
            _ => s,
        };
        let reversed = v < -10.0 && s < self.peak_s - 3.0;
        let prev = self.state;
        self.state = match self.state {
            SpState::Rest if v > 5.0 => SpState::Pre {
                t0: t,
                s0: s,
                gated: false,
            },
            SpState::Pre { .. } | SpState::Post { .. } if reversed => SpState::Reset {
                t0: t,
                from: self.last,
            },
            SpState::Pre { gated: false, .. } if v <= 5.0 && s < p.catch_deg => SpState::Pre {
                t0: t,
                s0: s,
                gated: false,
            },
            SpState::Pre {
                t0,
                s0,
                gated: false,
            } if s >= p.catch_deg => {
                let avg = (s - s0) / (t - t0).max(1e-3);
                if avg >= p.gate_dps {
                    onset = Some((s, v)); // (4.4)
                    SpState::Catch {
                        t0: t,
                        dur: p.d_deg / avg, // ΔTcatch = D / θ̇pre_avg
                        pre: p.b_pre_nm_per_dps * v,
                        amp: p.h_nm_per_rad_s * v.to_radians(),
                    }
                } else {
                    SpState::Pre {
                        t0,
                        s0,
                        gated: true,
                    }
                }
            }
            SpState::Catch { t0, dur, pre, amp } if t - t0 >= dur => SpState::Post {
                s0: s,
                level: pre + p.q * amp,
            },
            SpState::Reset { .. } if v > 5.0 => SpState::Pre {
                t0: t,
                s0: s,
                gated: false,
            },
            other => other,
        };
        let entered = std::mem::discriminant(&prev) != std::mem::discriminant(&self.state);
        let mut tau = match self.state {
            SpState::Rest | SpState::Pre { .. } => {
                self.edge_now = 0.0;
                // (4.3); **[choice]** a muscle being shortened adds no tone: each of the two
                // models speaks for its own muscle only.
                p.b_pre_nm_per_dps * v.max(0.0)
            }
            SpState::Catch { pre, amp, .. } => {
                if entered {
                    self.edge = (0.0, amp, t);
                }
                self.edge_now = self.ramp(t);
                pre + self.edge_now // (4.5), δ = 1
            }
            SpState::Post { s0, level } => {
                if entered {
                    self.edge = (self.edge_now, level, t);
                }
                self.edge_now = self.ramp(t);
                p.k_post_nm_per_deg * (s - s0) + p.b_post_nm_per_dps * v + self.edge_now // (4.6)
            }
            SpState::Reset { t0, from } => from * (-120.0 * (t - t0)).exp(), // (4.7)
        };
        if s > p.rom_deg {
            tau += 0.3 * (s - p.rom_deg) + 0.05 * v.max(0.0); // (4.6) ROM bumper
        }
        if !matches!(self.state, SpState::Reset { .. }) {
            self.last = tau;
        }
        (tau, onset)
    }
}

#[derive(Debug, Clone, Copy)]
enum Tone {
    /// The spastic muscle's model, in its own stretch coordinates; the other group is healthy.
    Spastic(Muscle, Spastic),
    LeadPipe {
        level: usize,
    },
    Cogwheel {
        level: usize,
    },
    Healthy,
}

impl Tone {
    /// Muscle torque, positive toward flexion (resisting extension), and a catch onset.
    fn step(
        &mut self,
        t: f64,
        elbow_deg: f64,
        elbow_dps: f64,
    ) -> (f64, Option<(Muscle, f64, f64)>) {
        match self {
            // As the trainer renders it: the spastic group's model alone (4.3)–(4.7); the
            // other group adds nothing.
            Tone::Spastic(m, model) => match m {
                Muscle::Biceps => {
                    let (tau, o) = model.step(t, elbow_deg, elbow_dps);
                    (tau, o.map(|(s, v)| (Muscle::Biceps, s, v)))
                }
                Muscle::Triceps => {
                    let (tau, o) = model.step(t, MIRROR_SUM_DEG - elbow_deg, -elbow_dps);
                    (-tau, o.map(|(s, v)| (Muscle::Triceps, s, v)))
                }
            },
            Tone::LeadPipe { level } | Tone::Cogwheel { level } => {
                let tau_avg = if elbow_dps >= 0.0 {
                    LR_EXTENSION_NM[*level]
                } else {
                    LR_FLEXION_NM[*level]
                };
                let lr = tau_avg * (elbow_dps / 66.0).tanh(); // (4.1), resisting the motion
                match self {
                    Tone::Cogwheel { .. } => (lr * (PI * 6.0 * t).sin().abs(), None), // (4.2)
                    _ => (lr, None),
                }
            }
            Tone::Healthy => (0.002 * elbow_dps, None),
        }
    }
}

/// What the clinician does in one trial.
#[derive(Debug, Clone)]
enum Plan {
    /// Rest, fast stretch from `from` to `to` accelerating toward `speed_dps`, hold, slow reset.
    Fast {
        from: f64,
        to: f64,
        rest_s: f64,
        speed_dps: f64,
    },
    /// `cycles` sinusoidal extension–flexion cycles peaking at `peak_dps`.
    Slow {
        lo: f64,
        hi: f64,
        cycles: usize,
        peak_dps: f64,
    },
}

/// The clinician's hand: where it wants the elbow and how fast, decided online from what it
/// feels. **[choice]** A fast stretch is flung: the reference keeps accelerating until the
/// clinician feels the catch (40 ms after its onset: a human's fastest reaction to a felt
/// force), then carries on at 70 % of the speed felt, never more than 30° ahead of the limb (the hand goes
/// with the arm), to the end of the range; holds 0.5 s; resets slowly (minimum jerk, 2.5 s,
/// below vL); rests. This is the stretch the research's "catch at peak velocity" presumes.
#[derive(Debug, Clone)]
struct Clinician {
    plan: Plan,
    phase: u8,
    t_phase: f64,
    angle: f64,
    velocity: f64,
    cruise_dps: Option<f64>,
    reached: f64,
    done: bool,
}

impl Clinician {
    fn new(plan: Plan) -> Self {
        let angle = match plan {
            Plan::Fast { from, .. } => from,
            Plan::Slow { lo, .. } => lo,
        };
        Self {
            plan,
            phase: 0,
            t_phase: 0.0,
            angle,
            velocity: 0.0,
            cruise_dps: None,
            reached: angle,
            done: false,
        }
    }

    /// Advances to `t`; `caught_s` is when the muscle caught (if it has), `limb_deg` and
    /// `limb_dps` the elbow's angle and speed.
    fn step(&mut self, t: f64, dt: f64, caught_s: Option<f64>, limb_deg: f64, limb_dps: f64) {
        match self.plan.clone() {
            Plan::Slow {
                lo,
                hi,
                cycles,
                peak_dps,
            } => {
                let a = (hi - lo) / 2.0;
                let period = 2.0 * PI * a / peak_dps;
                let u = t - 1.0;
                let w = 2.0 * PI / period;
                if u < 0.0 || u > cycles as f64 * period {
                    self.angle = lo;
                    self.velocity = 0.0;
                } else {
                    self.angle = lo + a * (1.0 - (w * u).cos());
                    self.velocity = a * w * (w * u).sin();
                }
                self.done = u > cycles as f64 * period + 1.0;
            }
            Plan::Fast {
                from,
                to,
                rest_s,
                speed_dps,
            } => {
                let dir = (to - from).signum();
                let v = match self.phase {
                    0 => {
                        if t >= rest_s {
                            self.phase = 1;
                            self.t_phase = t;
                        }
                        0.0
                    }
                    1 => {
                        let u = t - self.t_phase;
                        if self.cruise_dps.is_none() && caught_s.is_some_and(|c| t - c >= 0.04) {
                            self.cruise_dps = Some(0.7 * (dir * limb_dps).max(0.0));
                        }
                        let v = match self.cruise_dps {
                            Some(c) => c,
                            None => speed_dps * (1.0 - (-u / 0.06).exp()) * (1.0 + 0.25 * u),
                        };
                        if (to - self.angle) * dir <= v * dt {
                            self.phase = 2;
                            self.t_phase = t;
                            self.angle = to;
                            self.reached = to;
                            0.0
                        } else {
                            dir * v
                        }
                    }
                    2 => {
                        if t - self.t_phase >= 0.5 {
                            self.phase = 3;
                            self.t_phase = t;
                            self.reached = self.angle;
                        }
                        0.0
                    }
                    3 => {
                        let reset_s = 2.5;
                        let u = ((t - self.t_phase) / reset_s).min(1.0);
                        if u >= 1.0 {
                            self.phase = 4;
                            self.t_phase = t;
                        }
                        let sj = 30.0 * u * u - 60.0 * u.powi(3) + 30.0 * u.powi(4);
                        (from - self.reached) * sj / reset_s
                    }
                    _ => {
                        self.done = t - self.t_phase >= 0.4;
                        0.0
                    }
                };
                self.velocity = v;
                self.angle += v * dt;
                if let (1, Some(cruise)) = (self.phase, self.cruise_dps) {
                    // The hand goes with the arm: at most 30° ahead of it (≈ 31 Nm of push)
                    // while the arm is held back, less as it comes up to the cruising speed, so
                    // a released arm is not flung past it.
                    let short = (1.0 - dir * limb_dps / cruise.max(1.0)).clamp(0.0, 1.0);
                    let ahead = (self.angle - limb_deg) * dir;
                    if ahead > 30.0 * short {
                        self.angle = limb_deg + dir * 30.0 * short;
                    }
                }
            }
        }
    }
}

/// The simulated truth of one trial at 2 kHz.
struct Run {
    t: Vec<f64>,
    phi_f: Vec<f64>,
    omega_f: Vec<f64>,
    phi_u: Vec<f64>,
    omega_u: Vec<f64>,
    tau_clinician: Vec<f64>,
    onset: Option<(Muscle, f64, f64, f64)>,
}

fn simulate(plan: &Plan, tone: Tone, seg: Segment, rng: &mut StdRng) -> Run {
    let dt = 1.0 / SIM_HZ;
    let sway_phase = rng.r#gen::<f64>() * 2.0 * PI;
    let w_sway = 2.0 * PI * 0.4;
    // The upper arm sways slowly about vertical (elbow → shoulder points up: φu ≈ 90°).
    let upper = |t: f64| {
        (
            90.0 + 1.5 * (w_sway * t + sway_phase).sin(),
            1.5 * w_sway * (w_sway * t + sway_phase).cos(),
        )
    };
    // **[choice]** The hand: 60 Nm/rad and 3 Nm/(rad/s) about the reference (damping ratio
    // ≈ 0.7 on the forearm), plus the forearm's weight held.
    let k_hand = 60.0;
    let b_hand = 3.0;
    let mut clinician = Clinician::new(plan.clone());
    let mut tone = tone;
    let (u0, _) = upper(0.0);
    let mut phi = u0 + clinician.angle;
    let mut omega = 0.0f64; // dps
    let cap = 60 * SIM_HZ as usize;
    let mut run = Run {
        t: Vec::new(),
        phi_f: Vec::new(),
        omega_f: Vec::new(),
        phi_u: Vec::new(),
        omega_u: Vec::new(),
        tau_clinician: Vec::new(),
        onset: None,
    };
    for k in 0..cap {
        let t = k as f64 * dt;
        let (pu, wu_dps) = upper(t);
        let theta = phi - pu;
        let theta_dot = omega - wu_dps;
        clinician.step(t, dt, run.onset.map(|o| o.3), theta, theta_dot);
        if clinician.done {
            break;
        }
        let (tau_m, onset) = tone.step(t, theta, theta_dot);
        if let (Some((m, s, v)), None) = (onset, run.onset) {
            run.onset = Some((m, s, v, t));
        }
        let gravity = seg.mass_kg * G_MPS2 * seg.com_m * phi.to_radians().cos();
        let hold = seg.mass_kg * G_MPS2 * seg.com_m * (pu + clinician.angle).to_radians().cos();
        let drive = k_hand * (clinician.angle - theta).to_radians()
            + b_hand * (clinician.velocity - theta_dot).to_radians();
        let tau_c = hold + drive;
        run.t.push(t);
        run.phi_f.push(phi);
        run.omega_f.push(omega);
        run.phi_u.push(pu);
        run.omega_u.push(wu_dps);
        run.tau_clinician.push(tau_c);
        // (5.2): I φ̈f = τclinician − m g LCOM cos φf − τmuscle (semi-implicit Euler).
        let alpha = (tau_c - gravity - tau_m) / seg.inertia_elbow_kgm2; // rad/s²
        omega += alpha.to_degrees() * dt;
        phi += omega * dt;
    }
    run
}

/// Linear interpolation on the 2 kHz grid.
fn at(v: &[f64], t: f64) -> f64 {
    let x = (t * SIM_HZ).clamp(0.0, (v.len() - 1) as f64);
    let i = (x.floor() as usize).min(v.len() - 2);
    let u = x - i as f64;
    v[i] + u * (v[i + 1] - v[i])
}

/// A stream's clock: `t_stream = offset + (1 + drift) · t_true`.
#[derive(Debug, Clone, Copy)]
struct Clock {
    offset_s: f64,
    drift: f64,
}

impl Clock {
    /// True times of the stream's samples at `hz` over `[0, duration]`, with their own stamps.
    fn samples(&self, hz: f64, duration_s: f64) -> Vec<(f64, f64)> {
        let first = (self.offset_s * hz).ceil() as i64;
        let mut out = vec![];
        let mut k = first;
        loop {
            let stamp = k as f64 / hz;
            let t = (stamp - self.offset_s) / (1.0 + self.drift);
            if t > duration_s {
                break;
            }
            if t >= 0.0 {
                out.push((stamp, t));
            }
            k += 1;
        }
        out
    }
}

/// The trigger line: high for 100 ms after the start and before the end.
fn sync_level(t: f64, duration_s: f64) -> u8 {
    u8::from((0.2..0.3).contains(&t) || (duration_s - 0.4..duration_s - 0.3).contains(&t))
}

/// sEMG envelope parameters of one trial (true time).
struct EmgPlan {
    /// Reflex bursts: (muscle, start, length, SD mV).
    bursts: Vec<(usize, f64, f64, f64)>,
}

impl EmgPlan {
    fn sd_at(&self, ch: usize, t: f64) -> f64 {
        self.bursts
            .iter()
            .filter(|b| b.0 == ch && t >= b.1 && t < b.1 + b.2)
            .map(|b| b.3)
            .fold(0.0, f64::max)
    }
}

fn write_emg(
    out: &mut String,
    clock: Clock,
    duration_s: f64,
    plan: &EmgPlan,
    noise: &Noise,
    rng: &mut StdRng,
) {
    out.push_str("t_s,biceps_mv,triceps_mv,sync\n");
    let dc = [normal(rng, 0.0, 0.3), normal(rng, 0.0, 0.3)];
    let slope = [normal(rng, 0.0, 0.02), normal(rng, 0.0, 0.02)];
    let mains_phase = rng.r#gen::<f64>() * 2.0 * PI;
    for (stamp, t) in clock.samples(crate::format::EMG_HZ, duration_s) {
        let mut v = [0.0; 2];
        for (ch, x) in v.iter_mut().enumerate() {
            let sd = plan.sd_at(ch, t);
            *x = dc[ch]
                + slope[ch] * t
                + noise.emg_mains_mv * (2.0 * PI * 50.0 * t + mains_phase).sin()
                + noise.emg_noise_mv * gauss(rng)
                + sd * gauss(rng);
        }
        let _ = writeln!(
            out,
            "{stamp:.6},{:.5},{:.5},{}",
            v[0],
            v[1],
            sync_level(t, duration_s)
        );
    }
}

struct TrialFiles {
    imu_upper: String,
    imu_forearm: String,
    ft: String,
    emg: String,
}

fn record(run: &Run, emg_plan: &EmgPlan, lf_m: f64, noise: &Noise, rng: &mut StdRng) -> TrialFiles {
    let duration = run.t[run.t.len() - 1];
    let mut u = |a: f64| (rng.r#gen::<f64>() * 2.0 - 1.0) * a;
    // The PVRM's one clock stamps its IMUs and its F/T sensor; the sEMG receiver has its own.
    let ft_clock = Clock {
        offset_s: u(noise.rig_clock_offset_s).abs(),
        drift: 0.0,
    };
    let imu_u_clock = ft_clock;
    let imu_f_clock = ft_clock;
    let emg_offset_s = u(noise.emg_clock_offset_s).abs();
    let emg_clock = Clock {
        offset_s: emg_offset_s,
        drift: normal(rng, 0.0, noise.emg_drift_ppm) * 1e-6,
    };
    let imu = |clock: Clock, phi: &[f64], omega: &[f64], rng: &mut StdRng| {
        let bias = normal(rng, 0.0, noise.gyro_bias_dps);
        let mut s = String::from("t_s,angle_deg,gyro_dps,sync\n");
        for (stamp, t) in clock.samples(crate::format::IMU_HZ, duration) {
            let _ = writeln!(
                s,
                "{stamp:.6},{:.4},{:.4},{}",
                at(phi, t) + noise.imu_angle_deg * gauss(rng),
                at(omega, t) + bias + noise.gyro_dps * gauss(rng),
                sync_level(t, duration)
            );
        }
        s
    };
    let imu_upper = imu(imu_u_clock, &run.phi_u, &run.omega_u, rng);
    let imu_forearm = imu(imu_f_clock, &run.phi_f, &run.omega_f, rng);
    // The clinician's torque reaches the sensor as a force at Lf and a couple (5.1).
    let kappa = 0.05 + 0.15 * rng.r#gen::<f64>();
    let fz_offset = normal(rng, 0.0, noise.ft_offset_n);
    let ty_offset = normal(rng, 0.0, noise.ft_offset_n / 10.0);
    let mut ft = String::from("t_s,fx_n,fy_n,fz_n,tx_nm,ty_nm,tz_nm,sync\n");
    for (stamp, t) in ft_clock.samples(crate::format::FT_HZ, duration) {
        let tau = at(&run.tau_clinician, t);
        let _ = writeln!(
            ft,
            "{stamp:.6},{:.4},{:.4},{:.4},{:.5},{:.5},{:.5},{}",
            noise.ft_force_n * gauss(rng),
            noise.ft_force_n * gauss(rng),
            (1.0 - kappa) * tau / lf_m + fz_offset + noise.ft_force_n * gauss(rng),
            noise.ft_torque_nm * gauss(rng),
            kappa * tau + ty_offset + noise.ft_torque_nm * gauss(rng),
            noise.ft_torque_nm * gauss(rng),
            sync_level(t, duration)
        );
    }
    let mut emg = String::new();
    write_emg(&mut emg, emg_clock, duration, emg_plan, noise, rng);
    TrialFiles {
        imu_upper,
        imu_forearm,
        ft,
        emg,
    }
}

/// The condition groups of a cohort, in order: (condition, level).
fn groups(c: &SynthConfig) -> Vec<(crate::format::Condition, u8)> {
    use crate::format::Condition as C;
    let mut g: Vec<(C, u8)> = c.mas_levels.iter().map(|&m| (C::Spasticity, m)).collect();
    if c.rigidity_and_healthy {
        g.extend((1..=3).map(|u| (C::LeadPipe, u)));
        g.extend((1..=3).map(|u| (C::Cogwheel, u)));
        g.push((C::Healthy, 0));
    }
    g
}

/// How many subjects the cohort holds.
pub fn cohort_size(c: &SynthConfig) -> usize {
    groups(c).len() * c.subjects_per_level
}

/// The whole cohort in memory.
pub fn cohort(c: &SynthConfig) -> Cohort {
    let mut files = vec![];
    let mut truth = vec![];
    for i in 0..cohort_size(c) {
        let (f, t) = subject(c, i);
        files.extend(f);
        truth.push(t);
    }
    Cohort { files, truth }
}

/// Subject `index` (below [`cohort_size`]) of the cohort, deterministic in the seed and the
/// index alone, so a benchmark can generate one subject at a time.
pub fn subject(c: &SynthConfig, index: usize) -> (Vec<(String, Vec<u8>)>, TruthSubject) {
    use crate::format::Condition as C;
    let (condition, level) = groups(c)[index / c.subjects_per_level.max(1)];
    let mut rng = StdRng::seed_from_u64(c.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index as u64);
    let noise = c.noise;
    let id = format!("S{:03}", index + 1);
    let body_mass_kg = normal(&mut rng, 75.0, 12.0).clamp(45.0, 120.0);
    let forearm_length_m = normal(&mut rng, 0.27, 0.02).clamp(0.22, 0.32);
    let lf_m = forearm_length_m - 0.03;
    let table = Segment::forearm_hand(body_mass_kg, forearm_length_m);
    let mut off = || 1.0 + noise.anthropometric * gauss(&mut rng);
    let seg = Segment {
        mass_kg: table.mass_kg * off(),
        com_m: table.com_m * off(),
        inertia_elbow_kgm2: table.inertia_elbow_kgm2 * off(),
    };
    let (catch_deg, h, q, li) = if condition == C::Spasticity && level >= 1 {
        let li = usize::from(level - 1);
        let r = crate::analysis::RESEARCH[li];
        (
            normal(&mut rng, r.catch_angle_deg.0, r.catch_angle_deg.1).clamp(65.0, 130.0),
            normal(&mut rng, r.h.0, r.h.1).clamp(0.8, 6.0),
            normal(&mut rng, r.q.0, r.q.1).clamp(0.1, 0.9),
            li,
        )
    } else {
        (f64::NAN, f64::NAN, f64::NAN, 0)
    };
    let sp = SpParams {
        catch_deg,
        h_nm_per_rad_s: h,
        q,
        d_deg: D_DEG[li],
        k_post_nm_per_deg: K_POST[li],
        rom_deg: ROM_DEG[li],
        b_pre_nm_per_dps: 0.005,
        b_post_nm_per_dps: 0.005,
        gate_dps: 60.0,
        edge_s: c.edge_ms * 1e-3,
    };
    // **[choice]** One spastic muscle group per subject, alternating biceps / triceps: the
    // trainer renders one at a time (4.2B(4)), and a patient's two groups often differ (5.2).
    let spastic_muscle = if index.is_multiple_of(2) {
        Muscle::Biceps
    } else {
        Muscle::Triceps
    };
    let new_tone = || match condition {
        C::Spasticity => Tone::Spastic(spastic_muscle, Spastic::new(sp)),
        C::LeadPipe => Tone::LeadPipe {
            level: usize::from(level.clamp(1, 3) - 1),
        },
        C::Cogwheel => Tone::Cogwheel {
            level: usize::from(level.clamp(1, 3) - 1),
        },
        C::Healthy => Tone::Healthy,
    };
    let dir = id.clone();
    let mut files: Vec<(String, Vec<u8>)> = vec![];
    let (mas, updrs) = match condition {
        C::Spasticity => (Some(level), None),
        C::LeadPipe | C::Cogwheel => (None, Some(level)),
        C::Healthy => (Some(0), None),
    };
    // The spastic group's MAS; the other group is MAS 0 (healthy).
    let other = match condition {
        C::Spasticity => Some(0),
        _ => mas,
    };
    let (biceps_mas, triceps_mas) = match spastic_muscle {
        Muscle::Biceps => (mas, other),
        Muscle::Triceps => (other, mas),
    };
    let info = crate::format::SubjectInfo {
        id: id.clone(),
        condition,
        biceps_mas,
        triceps_mas,
        updrs,
        body_mass_kg: (body_mass_kg * 10.0).round() / 10.0,
        upper_arm_length_m: 0.30,
        forearm_length_m: (forearm_length_m * 1000.0).round() / 1000.0,
        lf_m: (lf_m * 1000.0).round() / 1000.0,
        clinician: format!("C{}", 1 + index % 3),
        side: if index.is_multiple_of(2) {
            crate::format::Side::Right
        } else {
            crate::format::Side::Left
        },
        contracture: false,
    };
    // The analysis reads the rounded values, as it would read a tape measure's.
    let lf_m = info.lf_m;
    let header = "# A synthetic subject written by `pvrm synth`: not a patient.\n";
    files.push((
        format!("{dir}/subject.toml"),
        format!("{header}{}", toml::to_string(&info).unwrap_or_default()).into_bytes(),
    ));
    let mvic_sd = [
        normal(&mut rng, 0.8, 0.15).clamp(0.4, 1.4),
        normal(&mut rng, 0.8, 0.15).clamp(0.4, 1.4),
    ];
    // MVIC: 1 s rest, 2 s contraction, 1 s rest; EMG only.
    for (ch, m) in [Muscle::Biceps, Muscle::Triceps].into_iter().enumerate() {
        for k in 1..=3 {
            let plan = EmgPlan {
                bursts: vec![(ch, 1.0, 2.0, mvic_sd[ch] * normal(&mut rng, 0.95, 0.05))],
            };
            let mut s = String::new();
            let clock = Clock {
                offset_s: rng.r#gen::<f64>() * noise.emg_clock_offset_s,
                drift: 0.0,
            };
            write_emg(&mut s, clock, 4.0, &plan, &noise, &mut rng);
            files.push((
                format!("{dir}/mvic-{}-{k}/emg.csv", m.as_str()),
                s.into_bytes(),
            ));
        }
    }
    let mut truth_trials = vec![];
    let mut write_trial = |name: String,
                           run: &Run,
                           emg_plan: EmgPlan,
                           rng: &mut StdRng,
                           voluntary: bool,
                           files: &mut Vec<(String, Vec<u8>)>| {
        let tf = record(run, &emg_plan, lf_m, &noise, rng);
        for (f, body) in [
            ("imu_upper.csv", tf.imu_upper),
            ("imu_forearm.csv", tf.imu_forearm),
            ("ft.csv", tf.ft),
            ("emg.csv", tf.emg),
        ] {
            files.push((format!("{dir}/{name}/{f}"), body.into_bytes()));
        }
        truth_trials.push(TruthTrial {
            trial: name,
            catch_onset_deg: run.onset.map(|o| o.1),
            catch_onset_velocity_dps: run.onset.map(|o| o.2),
            voluntary,
        });
    };
    if c.slow_cycles > 0 {
        let plan = Plan::Slow {
            lo: 55.0,
            hi: 140.0,
            cycles: c.slow_cycles,
            peak_dps: 25.0,
        };
        let run = simulate(&plan, new_tone(), seg, &mut rng);
        let emg_plan = EmgPlan { bursts: vec![] };
        write_trial("slow-1".into(), &run, emg_plan, &mut rng, false, &mut files);
    }
    let mut fast_index = 0usize;
    for m in [Muscle::Biceps, Muscle::Triceps] {
        for k in 1..=c.fast_per_muscle {
            let voluntary = fast_index < c.voluntary_trials;
            let gated = !voluntary && fast_index < c.voluntary_trials + c.gated_trials;
            fast_index += 1;
            let speed = if gated {
                35.0
            } else {
                normal(&mut rng, 200.0, 25.0).clamp(150.0, 280.0)
            };
            let rest_s = 0.7 + 0.3 * rng.r#gen::<f64>();
            let (from, to) = match m {
                Muscle::Biceps => (45.0 + 3.0 * gauss(&mut rng).clamp(-1.0, 1.0), 150.0),
                Muscle::Triceps => (150.0 - 3.0 * gauss(&mut rng).clamp(-1.0, 1.0), 45.0),
            };
            let plan = Plan::Fast {
                from,
                to,
                rest_s,
                speed_dps: speed,
            };
            let run = simulate(&plan, new_tone(), seg, &mut rng);
            let ch = match m {
                Muscle::Biceps => 0,
                Muscle::Triceps => 1,
            };
            let mut bursts = vec![];
            if let Some((mm, _, _, t)) = run.onset {
                let mch = match mm {
                    Muscle::Biceps => 0,
                    Muscle::Triceps => 1,
                };
                // The stretch reflex: a burst ~25 ms after the catch, 150 ms long.
                bursts.push((mch, t + 0.025, 0.15, 0.25 * mvic_sd[mch]));
            }
            if voluntary {
                bursts.push((ch, rest_s - 0.2, 1.1, 0.95 * mvic_sd[ch]));
            }
            let emg_plan = EmgPlan { bursts };
            write_trial(
                format!("fast-{}-{k}", m.as_str()),
                &run,
                emg_plan,
                &mut rng,
                voluntary,
                &mut files,
            );
        }
    }
    let truth = TruthSubject {
        id,
        condition,
        level,
        spastic_muscle: (condition == C::Spasticity).then_some(spastic_muscle),
        catch_angle_deg: catch_deg,
        h_nm_per_rad_s: h,
        q,
        d_deg: sp.d_deg,
        k_post_nm_per_deg: sp.k_post_nm_per_deg,
        rom_deg: sp.rom_deg,
        trials: truth_trials,
    };
    (files, truth)
}
