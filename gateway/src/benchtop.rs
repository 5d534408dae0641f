//! `gateway benchtop`: the seed's benchtop results reproduced on the simulated trainers
//! (plant imperfections on), each figure beside the seed's.
//!
//! - Chirp (2.3A, fig. 2.7): the ankle, foot held fixed, tracks `4 + 2 sin φ(t)` Nm (2–6 Nm,
//!   4 Nm peak to peak) while the frequency sweeps 0 → 10 Hz over 10 s; RMSE command vs the
//!   spring-deflection torque (2.4). Seed: < 0.22 Nm.
//! - Torque estimation: ankle (2.3A, fig. 2.6), foot constrained, random loads up to ±10 Nm put
//!   on by the motor, (2.4) against the joint's true torque — seed 0.20 Nm; arm (4.3A, fig.
//!   4.9), the healthy forearm moved through the ROM within 1 s, (4.18) against the felt
//!   torque — seed 0.16 Nm.
//! - DTR 2/3/4 (3.5, fig. 3.9): the foot held near neutral, a valid tap; RMSE command vs the
//!   spring torque over the trial — seed 0.17 / 0.24 / 0.19 Nm — and the actuation lag, the
//!   shift that best aligns the spring torque with the command over the reflex — seed ~25 ms.
//! - No tap (3.5, fig. 3.8): the foot moved by hand at 1 → 2.5 Hz, only (3.1) rendered. Seed
//!   0.18 Nm.
//! - Percent error (4.3A): table 4.4's high-gain RMSE over |maximum torque| per condition.
//!   Seed: < 2.3 % SP, < 2.5 % LR, < 2.8 % CR.
//!
//! Each trainer runs its controller as the seed ran it ([`ControllerKind::research`]): the
//! ankle chapter 2's feedback with the command and motor-inertia feedforward, the arm table
//! 4.4's high gain.
//!
//! Every row gives the figure against the trainer's own estimate (the seed's measure) and
//! against the truth the simulation knows: the felt torque on the arm, the true spring torque
//! on the ankle (whose hand also holds the foot's own weight, so "felt" there is the spring's
//! torque plus `mf g l cos θ`; the seed's ankle sensor was the spring).

use crate::behavior::{Model, ModelInput};
use crate::control::{ControllerKind, SeaController, TorqueEstimator};
use crate::params::{self, HwParams};
use crate::plant::trainee::APPROACH_S;
use crate::plant::{Hand, SeaPlant, Truth};
use crate::rt::{RtEventKind, Sample};
use crate::sim::{self, SEED_TABLE_4_4, SimError, SimSpec};
use protocol::{ConditionId, Maneuver, TrainerKind};
use serde::Serialize;
use std::f64::consts::PI;

const DT_S: f64 = 1e-3;
const G: f64 = 9.81;

/// One benchtop figure beside the seed's.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    /// A stable name, e.g. `chirp`, `dtr-3`, `percent-cr-2`.
    pub test: String,
    pub unit: &'static str,
    /// Against the trainer's own estimate (the seed's measure).
    pub estimated: f64,
    /// Against the simulation's truth (felt torque on the arm, true spring torque on the ankle).
    pub truth: f64,
    /// The seed's figure; `seed_is_bound` when the seed reports "below" it.
    pub seed: f64,
    pub seed_is_bound: bool,
}

impl BenchRow {
    /// Our estimate-side figure is at or below the seed's.
    pub fn meets(&self) -> bool {
        self.estimated <= self.seed
    }

    /// Our figure against the simulation's truth is at or below the seed's.
    pub fn truth_meets(&self) -> bool {
        self.truth <= self.seed
    }
}

/// The plant, the estimator and the controller without a behaviour model or a trainee: the
/// rig of a bench test, driven tick by tick with a desired torque and a hand.
struct Rig {
    hw: HwParams,
    plant: SeaPlant,
    est: TorqueEstimator,
    ctl: SeaController,
}

impl Rig {
    fn new(trainer: TrainerKind, angle_deg: f64, seed: u64) -> Result<Self, SimError> {
        let hw = params::sim_hardware(trainer)?.hw;
        Ok(Self {
            hw,
            plant: SeaPlant::new(hw.plant, DT_S, angle_deg, true, seed),
            est: TorqueEstimator::new(&hw.control, &hw.plant, DT_S),
            ctl: SeaController::new(
                ControllerKind::research(trainer),
                &hw.control,
                &hw.plant,
                DT_S,
            ),
        })
    }

    /// A hand (or fixture) holding the limb at `angle_deg`.
    fn hold(&self, angle_deg: f64, stiffness_nm_per_rad: f64) -> Hand {
        Hand {
            target_q_rad: self.plant.joint_rad(angle_deg),
            target_qd_rad_s: 0.0,
            stiffness_nm_per_rad,
            damping_nm_s_per_rad: stiffness_nm_per_rad * 0.01,
            limit_nm: 1e6,
        }
    }

    /// One tick: read, estimate, `desired(estimate, clinical angle)` → controller (or, with
    /// `open_loop`, that many Nm of motor torque directly) → plant. Returns the desired torque,
    /// the estimate and the truth at the reading.
    fn tick(
        &mut self,
        hand: &Hand,
        open_loop: Option<f64>,
        mut desired: impl FnMut(&crate::control::Estimate, f64) -> (f64, f64, Option<f64>),
    ) -> (f64, f64, Truth) {
        let r = self.plant.read();
        let truth = self.plant.truth();
        let e = self.est.step(
            r.joint_angle_rad,
            r.motor_angle_rad,
            r.spring_deflection_rad,
        );
        let angle_deg = self.plant.clinical_deg(r.joint_angle_rad);
        let (want, muscle, rate) = desired(&e, angle_deg);
        let limit = self.hw.safety.torque_limit_nm;
        let u = match open_loop {
            Some(u) => u,
            None => {
                let u = self
                    .ctl
                    .step(want, muscle, rate, 0.0, &e) // the rig's models have no stretch-driven edges
                    .motor_torque_nm
                    .clamp(-limit, limit);
                self.ctl.applied(u);
                u
            }
        };
        self.plant
            .step(u / self.hw.control.nominal_torque_constant_nm_per_a, hand);
        (want, e.interaction_torque_nm, truth)
    }
}

fn rmse(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (a, b) in pairs {
        s += (a - b) * (a - b);
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// The ankle's truth beside its (2.4) estimate: the spring torque on the foot.
fn ankle_truth(t: &Truth) -> f64 {
    t.spring_torque_nm
}

/// Chirp 0 → 10 Hz, 2–6 Nm, foot held fixed (2.3A).
fn chirp() -> Result<BenchRow, SimError> {
    let mut rig = Rig::new(TrainerKind::Ankle, 0.0, 11)?;
    let hand = rig.hold(0.0, 1e4);
    let (secs, f_max) = (10.0, 10.0);
    let (mut est, mut tru) = (vec![], vec![]);
    // One second of settling on the chirp's 4 Nm mean first.
    for k in 0..((secs + 1.0) / DT_S) as usize {
        let t = k as f64 * DT_S - 1.0;
        let want = if t < 0.0 {
            4.0
        } else {
            4.0 + 2.0 * (2.0 * PI * f_max / (2.0 * secs) * t * t).sin()
        };
        let (d, e, truth) = rig.tick(&hand, None, |_, _| (want, want, None));
        if t >= 0.0 {
            est.push((d, e));
            tru.push((d, ankle_truth(&truth)));
        }
    }
    Ok(BenchRow {
        test: "chirp".into(),
        unit: "Nm",
        estimated: rmse(est.into_iter()),
        truth: rmse(tru.into_iter()),
        seed: 0.22,
        seed_is_bound: true,
    })
}

/// Ankle torque estimation (2.4): foot constrained, the motor loads the spring with a random
/// smooth torque up to ±10 Nm, the estimate against the spring's true torque.
fn ankle_estimation() -> Result<BenchRow, SimError> {
    let mut rig = Rig::new(TrainerKind::Ankle, 0.0, 12)?;
    let hand = rig.hold(0.0, 1e5);
    // A sum of incommensurate sines, 0.2–3 Hz, peaking near 10 Nm.
    let load = |t: f64| {
        4.0 * (2.0 * PI * 0.23 * t).sin()
            + 3.0 * (2.0 * PI * 0.71 * t + 1.0).sin()
            + 2.0 * (2.0 * PI * 1.9 * t + 2.0).sin()
            + 1.0 * (2.0 * PI * 2.9 * t + 0.5).sin()
    };
    let mut pairs = vec![];
    for k in 0..(20.0 / DT_S) as usize {
        let t = k as f64 * DT_S;
        let (_, e, truth) = rig.tick(&hand, Some(load(t)), |_, _| (0.0, 0.0, None));
        if t > 1.0 {
            pairs.push((e, ankle_truth(&truth)));
        }
    }
    let r = rmse(pairs.into_iter());
    Ok(BenchRow {
        test: "estimation-ankle".into(),
        unit: "Nm",
        estimated: r,
        truth: r,
        seed: 0.20,
        seed_is_bound: false,
    })
}

/// Arm torque estimation (4.18): the healthy forearm through the ROM within 1 s, the estimate
/// against the felt torque, over the stretch out and back.
fn arm_estimation() -> Result<BenchRow, SimError> {
    let spec = SimSpec::new(
        ConditionId::Healthy,
        Maneuver::PassiveStretch,
        ControllerKind::FbFfDobHg,
    )?;
    let run = sim::run(&spec)?;
    let r = rmse(window(&run.samples, 0.0, 2.0).map(|s| (s.torque_estimated_nm, s.torque_user_nm)));
    Ok(BenchRow {
        test: "estimation-arm".into(),
        unit: "Nm",
        estimated: r,
        truth: r,
        seed: 0.16,
        seed_is_bound: false,
    })
}

/// Samples whose script time lies in `[from_s, to_s)`.
fn window(samples: &[Sample], from_s: f64, to_s: f64) -> impl Iterator<Item = &Sample> {
    samples
        .iter()
        .filter(move |s| (from_s..to_s).contains(&(s.t_s - APPROACH_S)))
}

/// The foot's own weight the hand holds beside the spring, `mf g l cos θ` (plantarflexion).
fn foot_weight_nm(hw: &HwParams, angle_deg: f64) -> f64 {
    hw.plant.gravity_sign
        * hw.plant.link_mass_kg
        * G
        * hw.plant.link_com_m
        * angle_deg.to_radians().cos()
}

/// DTR `level`: a valid tap on the foot held near neutral (3.5); the tracking RMSE over the
/// trial and the actuation lag over the reflex.
fn dtr(level: u8) -> Result<(BenchRow, f64), SimError> {
    let spec = SimSpec::new(
        ConditionId::Dtr(level),
        Maneuver::Tap,
        ControllerKind::research(TrainerKind::Ankle),
    )?;
    let hw = spec.hw;
    let run = sim::run(&spec)?;
    let est =
        rmse(window(&run.samples, 0.0, 2.0).map(|s| (s.torque_desired_nm, s.torque_estimated_nm)));
    let tru = rmse(window(&run.samples, 0.0, 2.0).map(|s| {
        (
            s.torque_desired_nm,
            s.torque_user_nm - foot_weight_nm(&hw, s.angle_deg),
        )
    }));
    let tap = run.events.iter().find_map(|e| match e.kind {
        RtEventKind::ValidTap { .. } => Some(e.tick),
        _ => None,
    });
    let lag = tap.map_or(f64::NAN, |tick| lag_ms(&run.samples, tick));
    let seed = [0.17, 0.24, 0.19][usize::from(level.clamp(2, 4) - 2)];
    Ok((
        BenchRow {
            test: format!("dtr-{level}"),
            unit: "Nm",
            estimated: est,
            truth: tru,
            seed,
            seed_is_bound: false,
        },
        lag,
    ))
}

/// The shift (ms, 0–100) that best aligns the estimated torque with the command over the
/// 600 ms after `tap_tick` (least squares).
fn lag_ms(samples: &[Sample], tap_tick: u64) -> f64 {
    let Some(i0) = samples.iter().position(|s| s.tick >= tap_tick) else {
        return f64::NAN;
    };
    let n = 600.min(samples.len().saturating_sub(i0 + 100));
    (0..=100usize)
        .map(|k| {
            let e: f64 = (0..n)
                .map(|j| {
                    let d =
                        samples[i0 + j].torque_desired_nm - samples[i0 + j + k].torque_estimated_nm;
                    d * d
                })
                .sum();
            (k, e)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(f64::NAN, |(k, _)| k as f64)
}

/// No tap (3.5, fig. 3.8): the hand moves the foot ±10° about 5° DF at a frequency rising from
/// 1 to 2.5 Hz over 8 s; only (3.1) is rendered.
fn no_tap() -> Result<BenchRow, SimError> {
    let mut rig = Rig::new(TrainerKind::Ankle, -5.0, 13)?;
    let set = params::default_behavior(TrainerKind::Ankle)?;
    let mut model =
        Model::new(ConditionId::Dtr(2), &set.behavior, DT_S).map_err(|_| SimError::NoSummary)?;
    let k_h = rig.hw.trainee.hand_stiffness_nm_per_deg.to_degrees();
    let b_h = rig.hw.trainee.hand_damping_nm_per_dps.to_degrees();
    let sign = rig.hw.plant.angle_sign;
    let secs = 8.0;
    let (mut est, mut tru) = (vec![], vec![]);
    for k in 0..((secs + 1.0) / DT_S) as usize {
        let t = k as f64 * DT_S - 1.0;
        let (pos, vel) = if t < 0.0 {
            (-5.0, 0.0)
        } else {
            // φ = 2π (f0 t + (f1 − f0) t² / 2T)
            let phase = 2.0 * PI * (t + 1.5 * t * t / (2.0 * secs));
            let f = 1.0 + 1.5 * t / secs;
            (-5.0 + 10.0 * phase.sin(), 10.0 * 2.0 * PI * f * phase.cos())
        };
        let hand = Hand {
            target_q_rad: rig.plant.joint_rad(pos),
            target_qd_rad_s: (vel * sign).to_radians(),
            stiffness_nm_per_rad: k_h,
            damping_nm_s_per_rad: b_h,
            limit_nm: rig.hw.trainee.push_limit_nm,
        };
        let ts = k as f64 * DT_S;
        let (d, e, truth) = rig.tick(&hand, None, |e, angle_deg| {
            let (r, _) = model.step(&ModelInput {
                t_s: ts,
                angle_deg,
                velocity_dps: sign * e.qd_rad_s.to_degrees(),
                accel_dps2: sign * e.qdd_rad_s2.to_degrees(),
                interaction_torque_nm: e.interaction_torque_nm,
                ..Default::default()
            });
            (r.torque_nm, r.muscle_torque_nm, r.time_rate_nm_s)
        });
        if t >= 0.0 {
            est.push((d, e));
            tru.push((d, ankle_truth(&truth)));
        }
    }
    Ok(BenchRow {
        test: "no-tap".into(),
        unit: "Nm",
        estimated: rmse(est.into_iter()),
        truth: rmse(tru.into_iter()),
        seed: 0.18,
        seed_is_bound: false,
    })
}

/// Table 4.4's high-gain RMSE over |maximum desired torque| of the trial, per condition.
fn percent_errors() -> Result<Vec<BenchRow>, SimError> {
    let mut rows = vec![];
    for (condition, _) in SEED_TABLE_4_4 {
        let spec = SimSpec::new(
            condition,
            Maneuver::PassiveStretch,
            ControllerKind::FbFfDobHg,
        )?;
        let run = sim::run(&spec)?;
        let end_s = if matches!(condition, ConditionId::SpBiceps(_)) {
            1.0
        } else {
            2.0
        };
        let peak = window(&run.samples, 0.0, end_s)
            .map(|s| s.torque_desired_nm.abs())
            .fold(0.0, f64::max);
        let est = sim::tracking_rmse_measured_nm(condition, &run.samples);
        let felt = sim::tracking_rmse_nm(condition, &run.samples);
        let seed = match condition {
            ConditionId::LeadPipe(_) => 2.5,
            ConditionId::Cogwheel(_) => 2.8,
            _ => 2.3,
        };
        rows.push(BenchRow {
            test: format!("percent-{condition}"),
            unit: "%",
            estimated: 100.0 * est / peak,
            truth: 100.0 * felt / peak,
            seed,
            seed_is_bound: true,
        });
    }
    Ok(rows)
}

/// Every benchtop figure, in the order of the seed's chapters.
pub fn benchtop() -> Result<Vec<BenchRow>, SimError> {
    let mut rows = vec![chirp()?, ankle_estimation()?, arm_estimation()?];
    let mut lags = vec![];
    for level in 2..=4 {
        let (row, lag) = dtr(level)?;
        rows.push(row);
        lags.push(lag);
    }
    rows.push(no_tap()?);
    let lag = lags.iter().sum::<f64>() / lags.len() as f64;
    rows.push(BenchRow {
        test: "actuation-lag".into(),
        unit: "ms",
        estimated: lag,
        truth: lag,
        seed: 25.0,
        seed_is_bound: false,
    });
    rows.extend(percent_errors()?);
    Ok(rows)
}

/// The rows as a table: ours (estimate, truth) beside the seed's.
pub fn benchtop_table(rows: &[BenchRow]) -> String {
    let mut out = String::from(
        "test                  | estimate  | truth     | seed       | meets (estimate / truth)\n\
         ----------------------+-----------+-----------+------------+-------------------------\n",
    );
    for r in rows {
        out.push_str(&format!(
            "{:<22}| {:>7.3} {:<2}| {:>7.3} {:<2}| {}{:>6.3} {:<2} | {} / {}\n",
            r.test,
            r.estimated,
            r.unit,
            r.truth,
            r.unit,
            if r.seed_is_bound { "< " } else { "  " },
            r.seed,
            r.unit,
            if r.meets() { "yes" } else { "no" },
            if r.truth_meets() { "yes" } else { "no" }
        ));
    }
    out.push_str(
        "(estimate: against the trainer's own torque estimate, the seed's measure; truth: \
         against the felt torque on the arm, the true spring torque on the ankle, and on the \
         DTR rows the torque the hand holding the foot feels less the foot's own weight)\n",
    );
    out
}
