//! The per-tick step shared by the real-time loop and the `simulate` / `ablation` commands:
//! readings → safety watchdog → torque estimate → behaviour model → SEA controller → safety
//! limits → motor command, plus trial bookkeeping (start/stop, per-trial jitter, summary).
//!
//! **Invariant:** [`Engine::step`] and [`Engine::command`] never allocate, lock, sleep or do
//! I/O; everything they hold is inline (`Copy` parameters, fixed arrays).

use super::autopilot::Autopilot;
use crate::behavior::clonus::ClonusState;
use crate::behavior::{Model, ModelEvent, ModelInput, Phase, TapReject, jitter};
use crate::control::{ControllerKind, Estimate, SeaController, TorqueEstimator};
use crate::hw::{HwError, MotorCommand, Sensors, SimFault, Trainer};
use crate::params::{BehaviorParams, HwParams, ParamSet, SetId};
use crate::plant::Truth;
use crate::plant::trainee::Maneuver;
use crate::safety::{FaultKind, Observation, Safety, Transition};
use protocol::{ConditionId, TrainerKind};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use uuid::Uuid;

/// The loop period.
pub const DT_S: f64 = 1e-3;

/// One tick of the trace (the contract's sample fields).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Sample {
    pub tick: u64,
    pub t_s: f64,
    pub angle_deg: f64,
    pub velocity_dps: f64,
    /// What the behaviour model asks the trainee to feel (limb on hand).
    pub torque_desired_nm: f64,
    /// What the trainee feels: the plant's truth in simulation, the estimate on hardware.
    pub torque_user_nm: f64,
    /// (4.18) from the spring deflection.
    pub torque_estimated_nm: f64,
    pub motor_current_a: f64,
    /// The current commanded this tick, after the safety limits.
    pub motor_command_a: f64,
    pub phase: Phase,
    /// Ankle: bit `i` set when plantar FSR `i` is above the clonus contact threshold.
    pub fsr_contact_mask: u8,
    /// Ankle: inversion/eversion angle, inversion negative.
    pub inversion_deg: f64,
    /// Ankle: the calibrated, unfiltered tendon load-cell force `F = 0.56·ADC − 0.011`.
    pub tap_force_n: f64,
    /// Ankle: where the hammer is relative to the sweet spot's centre (along, across), mm.
    pub tap_position_mm: [f64; 2],
}

/// A command from the async side (or the autopilot), applied between two ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum RtCommand {
    SelectCondition {
        condition: ConditionId,
        set: SetId,
        params: BehaviorParams,
    },
    StartTrial {
        trial_id: Uuid,
        maneuver: Option<Maneuver>,
    },
    StopTrial,
    SetJitter {
        jitter_pct: f64,
    },
    SetController(ControllerKind),
    EStop,
    ResetEStop,
    /// Forwarded to the trainer (simulated trainers only).
    Inject(SimFault),
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    WrongTrainer,
    TrialRunning,
    NoTrial,
    Faulted,
    BadJitter,
    ManeuverForOtherTrainer,
}

impl Refusal {
    pub fn as_str(self) -> &'static str {
        match self {
            Refusal::WrongTrainer => "the parameter set or condition is for the other trainer",
            Refusal::TrialRunning => "a trial is running",
            Refusal::NoTrial => "no trial is running",
            Refusal::Faulted => "a fault is active",
            Refusal::BadJitter => "jitter must be within 0..=50 %",
            Refusal::ManeuverForOtherTrainer => "the maneuver is for the other trainer",
        }
    }
}

/// What happened, with the tick it happened on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RtEvent {
    pub tick: u64,
    pub trial_id: Option<Uuid>,
    pub kind: RtEventKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum RtEventKind {
    ConditionSelected {
        condition: ConditionId,
        set: SetId,
    },
    TrialStarted {
        condition: ConditionId,
        maneuver: Option<Maneuver>,
    },
    TrialEnded {
        summary: TrialSummary,
    },
    ClonusTriggered,
    ClonusBeat {
        beats: u32,
    },
    ClonusSustained {
        beats: u32,
    },
    ClonusStopped,
    ValidTap {
        peak_force_n: f64,
        angle_deg: f64,
    },
    InvalidTap {
        reason: TapReject,
        peak_force_n: f64,
        angle_deg: f64,
    },
    Catch {
        angle_deg: f64,
    },
    Fault(FaultKind),
    FaultCleared,
    EStop,
    EStopReset,
    Refused(Refusal),
}

impl RtEventKind {
    /// The wire event kind (`None` for local bookkeeping the wire does not carry).
    pub fn protocol_kind(&self) -> Option<protocol::EventKind> {
        use protocol::EventKind as K;
        Some(match self {
            RtEventKind::TrialStarted { .. } => K::TrialStarted,
            RtEventKind::TrialEnded { .. } => K::TrialEnded,
            RtEventKind::ClonusTriggered => K::ClonusTriggered,
            RtEventKind::ClonusBeat { .. } => K::ClonusBeat,
            RtEventKind::ClonusSustained { .. } => K::ClonusSustained,
            RtEventKind::ValidTap { .. } => K::ValidTap,
            RtEventKind::InvalidTap { .. } => K::InvalidTap,
            RtEventKind::Catch { .. } => K::Catch,
            RtEventKind::Fault(_) => K::Fault,
            RtEventKind::FaultCleared => K::FaultCleared,
            RtEventKind::EStop => K::EStop,
            RtEventKind::ConditionSelected { .. }
            | RtEventKind::ClonusStopped
            | RtEventKind::EStopReset
            | RtEventKind::Refused(_) => return None,
        })
    }

    /// A short snake_case name (the `kind` of the contract's summary `events`).
    pub fn name(&self) -> &'static str {
        match self {
            RtEventKind::ConditionSelected { .. } => "condition_selected",
            RtEventKind::TrialStarted { .. } => "trial_started",
            RtEventKind::TrialEnded { .. } => "trial_ended",
            RtEventKind::ClonusTriggered => "clonus_triggered",
            RtEventKind::ClonusBeat { .. } => "clonus_beat",
            RtEventKind::ClonusSustained { .. } => "clonus_sustained",
            RtEventKind::ClonusStopped => "clonus_stopped",
            RtEventKind::ValidTap { .. } => "valid_tap",
            RtEventKind::InvalidTap { .. } => "invalid_tap",
            RtEventKind::Catch { .. } => "catch",
            RtEventKind::Fault(_) => "fault",
            RtEventKind::FaultCleared => "fault_cleared",
            RtEventKind::EStop => "e_stop",
            RtEventKind::EStopReset => "e_stop_reset",
            RtEventKind::Refused(_) => "refused",
        }
    }

    /// Human-readable detail (allocates: call it on the async side).
    pub fn detail(&self) -> Option<String> {
        match self {
            RtEventKind::ConditionSelected { condition, set } => {
                Some(format!("{condition} with {set}"))
            }
            RtEventKind::TrialStarted {
                condition,
                maneuver,
            } => Some(match maneuver {
                Some(m) => format!("{condition}, {m}"),
                None => condition.to_string(),
            }),
            RtEventKind::ClonusBeat { beats } | RtEventKind::ClonusSustained { beats } => {
                Some(format!("{beats} beats"))
            }
            RtEventKind::ValidTap {
                peak_force_n,
                angle_deg,
            } => Some(format!("{peak_force_n:.1} N at {angle_deg:.1}°")),
            RtEventKind::InvalidTap {
                reason,
                peak_force_n,
                angle_deg,
            } => Some(format!(
                "{}: {peak_force_n:.1} N at {angle_deg:.1}°",
                reason.as_str()
            )),
            RtEventKind::Catch { angle_deg } => Some(format!("at {angle_deg:.1}°")),
            RtEventKind::Fault(f) => Some(f.as_str().to_string()),
            RtEventKind::Refused(r) => Some(r.as_str().to_string()),
            RtEventKind::TrialEnded { summary } => Some(format!(
                "{} samples, rmse {:.3} Nm",
                summary.samples, summary.rmse_nm
            )),
            _ => None,
        }
    }
}

/// Where the engine's events go: a ring in the rt loop, a Vec in `simulate`.
pub trait EventSink {
    fn emit(&mut self, e: RtEvent);
}

impl EventSink for Vec<RtEvent> {
    fn emit(&mut self, e: RtEvent) {
        self.push(e);
    }
}

/// Samples kept after a valid tap to measure the reflex (1.2 s).
const REFLEX_WINDOW: usize = 1200;

/// The per-trial summary (the contract's fields that come from the loop). `Copy` and inline so
/// it can cross the event ring; the technique list is built on the async side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialSummary {
    pub trial_id: Uuid,
    pub condition: ConditionId,
    pub parameter_set: SetId,
    pub maneuver: Option<Maneuver>,
    pub controller: ControllerKind,
    pub jitter_pct: f64,
    /// The factors drawn for this trial, named by [`jitter::keys`].
    pub jitter_factors: [f64; 4],
    pub start_tick: u64,
    pub end_tick: u64,
    pub samples: u64,
    pub rmse_nm: f64,
    pub max_abs_torque_nm: f64,
    pub clonus_state: Option<ClonusState>,
    pub clonus_beats: Option<u32>,
    pub clonus_frequency_hz: Option<f64>,
    pub reflex_triggered: Option<bool>,
    pub reflex_peak_torque_nm: Option<f64>,
    pub reflex_peak_time_ms: Option<f64>,
    pub reflex_duration_ms: Option<f64>,
    pub catch_angle_deg: Option<f64>,
    pub tap_angle_deg: Option<f64>,
    pub tap_force_n: Option<f64>,
    pub faults: u32,
}

#[derive(Debug, Clone, Copy)]
struct TrialAcc {
    id: Uuid,
    maneuver: Option<Maneuver>,
    factors: [f64; 4],
    start_tick: u64,
    samples: u64,
    sq_err: f64,
    max_abs: f64,
    tap_tick: Option<u64>,
    tap_angle: Option<f64>,
    tap_force: Option<f64>,
    baseline_nm: f64,
    reflex: [f32; REFLEX_WINDOW],
    reflex_len: usize,
    catch_angle: Option<f64>,
    faults: u32,
}

/// What the engine is configured with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineConfig {
    pub trainer: TrainerKind,
    pub hw: HwParams,
    pub controller: ControllerKind,
    pub seed: u64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    #[error(transparent)]
    Model(#[from] crate::behavior::ModelError),
    #[error("parameter set {set} is for the {found} trainer, not the {wanted}")]
    WrongTrainer {
        set: String,
        found: TrainerKind,
        wanted: TrainerKind,
    },
}

/// The per-tick core.
pub struct Engine {
    cfg: EngineConfig,
    condition: ConditionId,
    set: SetId,
    params: BehaviorParams,
    model: Model,
    estimator: TorqueEstimator,
    controller: SeaController,
    safety: Safety,
    rng: StdRng,
    jitter_pct: f64,
    tick: u64,
    trial: Option<TrialAcc>,
    /// A slow low-pass of the felt torque: the pre-tap baseline.
    slow_torque_nm: f64,
    last_estimate: Estimate,
    autopilot: Option<Autopilot>,
    wall_ms_at_tick0: u64,
}

impl Engine {
    pub fn new(
        cfg: EngineConfig,
        condition: ConditionId,
        set: &ParamSet,
    ) -> Result<Self, EngineError> {
        if set.trainer() != cfg.trainer || condition.trainer() != cfg.trainer {
            return Err(EngineError::WrongTrainer {
                set: set.id().to_string(),
                found: set.trainer(),
                wanted: cfg.trainer,
            });
        }
        let p = &cfg.hw;
        Ok(Self {
            cfg,
            condition,
            set: set.id(),
            params: set.behavior,
            model: Model::new(condition, &set.behavior, DT_S)?,
            estimator: TorqueEstimator::new(&p.control, &p.plant, DT_S),
            controller: SeaController::new(cfg.controller, &p.control, &p.plant, DT_S),
            safety: Safety::new(p.safety, p.plant.angle_sign, DT_S),
            rng: StdRng::seed_from_u64(cfg.seed ^ 0x5eed_1a77),
            jitter_pct: 0.0,
            tick: 0,
            trial: None,
            slow_torque_nm: 0.0,
            last_estimate: Estimate::default(),
            autopilot: None,
            wall_ms_at_tick0: 0,
        })
    }

    /// Lets the virtual trainee run one trial after another (see [`Autopilot`]).
    pub fn enable_autopilot(&mut self, wall_ms_now: u64) {
        self.autopilot = Some(Autopilot::new());
        self.wall_ms_at_tick0 = wall_ms_now.saturating_sub(self.tick);
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Sets the wall-clock time (ms since the Unix epoch) of the current tick, for trial ids.
    pub fn set_wall_clock_ms(&mut self, wall_ms_now: u64) {
        self.wall_ms_at_tick0 = wall_ms_now.saturating_sub(self.tick);
    }
    pub fn condition(&self) -> ConditionId {
        self.condition
    }
    pub fn parameter_set(&self) -> SetId {
        self.set
    }
    pub fn jitter_pct(&self) -> f64 {
        self.jitter_pct
    }
    pub fn trial_id(&self) -> Option<Uuid> {
        self.trial.map(|t| t.id)
    }
    pub fn safety(&self) -> &Safety {
        &self.safety
    }
    pub fn controller(&self) -> ControllerKind {
        self.controller.kind()
    }

    fn emit(&self, sink: &mut impl EventSink, kind: RtEventKind) {
        sink.emit(RtEvent {
            tick: self.tick,
            trial_id: self.trial_id(),
            kind,
        });
    }

    /// A v7 UUID from the loop's clock and its own random bits (no syscalls).
    pub fn new_trial_id(&mut self) -> Uuid {
        let mut bytes = [0u8; 10];
        self.rng.fill(&mut bytes);
        uuid::Builder::from_unix_timestamp_millis(self.wall_ms_at_tick0 + self.tick, &bytes)
            .into_uuid()
    }

    /// Applies one command.
    pub fn command(
        &mut self,
        cmd: RtCommand,
        trainer: &mut dyn Trainer,
        sink: &mut impl EventSink,
    ) {
        match cmd {
            RtCommand::SelectCondition {
                condition,
                set,
                params,
            } => {
                if self.trial.is_some() {
                    return self.emit(sink, RtEventKind::Refused(Refusal::TrialRunning));
                }
                if params.trainer() != self.cfg.trainer || condition.trainer() != self.cfg.trainer {
                    return self.emit(sink, RtEventKind::Refused(Refusal::WrongTrainer));
                }
                match Model::new(condition, &params, DT_S) {
                    Ok(m) => {
                        self.model = m;
                        self.condition = condition;
                        self.set = set;
                        self.params = params;
                        self.emit(sink, RtEventKind::ConditionSelected { condition, set });
                    }
                    Err(_) => self.emit(sink, RtEventKind::Refused(Refusal::WrongTrainer)),
                }
            }
            RtCommand::StartTrial { trial_id, maneuver } => {
                if self.trial.is_some() {
                    return self.emit(sink, RtEventKind::Refused(Refusal::TrialRunning));
                }
                if let Some(m) = maneuver
                    && !m.is_for(self.cfg.trainer)
                {
                    return self.emit(sink, RtEventKind::Refused(Refusal::ManeuverForOtherTrainer));
                }
                let span = self.jitter_pct / 100.0;
                let mut factors = [1.0; 4];
                if span > 0.0 {
                    for f in &mut factors {
                        *f = 1.0 + self.rng.gen_range(-span..=span);
                    }
                }
                let params = jitter::apply(self.condition, self.params, factors);
                if let Ok(m) = Model::new(self.condition, &params, DT_S) {
                    self.model = m;
                }
                self.controller.reset();
                self.trial = Some(TrialAcc {
                    id: trial_id,
                    maneuver,
                    factors,
                    start_tick: self.tick,
                    samples: 0,
                    sq_err: 0.0,
                    max_abs: 0.0,
                    tap_tick: None,
                    tap_angle: None,
                    tap_force: None,
                    baseline_nm: 0.0,
                    reflex: [0.0; REFLEX_WINDOW],
                    reflex_len: 0,
                    catch_angle: None,
                    faults: 0,
                });
                if let Some(m) = maneuver {
                    trainer.begin_maneuver(m);
                }
                self.emit(
                    sink,
                    RtEventKind::TrialStarted {
                        condition: self.condition,
                        maneuver,
                    },
                );
            }
            RtCommand::StopTrial => match self.finish_trial() {
                Some(summary) => {
                    sink.emit(RtEvent {
                        tick: self.tick,
                        trial_id: Some(summary.trial_id),
                        kind: RtEventKind::TrialEnded { summary },
                    });
                }
                None => self.emit(sink, RtEventKind::Refused(Refusal::NoTrial)),
            },
            RtCommand::SetJitter { jitter_pct } => {
                if jitter_pct.is_finite() && (0.0..=50.0).contains(&jitter_pct) {
                    self.jitter_pct = jitter_pct;
                } else {
                    self.emit(sink, RtEventKind::Refused(Refusal::BadJitter));
                }
            }
            RtCommand::SetController(kind) => {
                let p = &self.cfg.hw;
                self.controller = SeaController::new(kind, &p.control, &p.plant, DT_S);
                self.cfg.controller = kind;
            }
            RtCommand::EStop => {
                self.safety.estop();
                self.controller.reset();
                self.emit(sink, RtEventKind::EStop);
            }
            RtCommand::ResetEStop => {
                if self.safety.reset_estop() {
                    self.emit(sink, RtEventKind::EStopReset);
                } else {
                    self.emit(sink, RtEventKind::Refused(Refusal::Faulted));
                }
            }
            RtCommand::Inject(f) => trainer.inject(f),
        }
    }

    fn finish_trial(&mut self) -> Option<TrialSummary> {
        let t = self.trial.take()?;
        let mut s = TrialSummary {
            trial_id: t.id,
            condition: self.condition,
            parameter_set: self.set,
            maneuver: t.maneuver,
            controller: self.controller.kind(),
            jitter_pct: self.jitter_pct,
            jitter_factors: t.factors,
            start_tick: t.start_tick,
            end_tick: self.tick,
            samples: t.samples,
            rmse_nm: if t.samples > 0 {
                (t.sq_err / t.samples as f64).sqrt()
            } else {
                0.0
            },
            max_abs_torque_nm: t.max_abs,
            clonus_state: None,
            clonus_beats: None,
            clonus_frequency_hz: None,
            reflex_triggered: None,
            reflex_peak_torque_nm: None,
            reflex_peak_time_ms: None,
            reflex_duration_ms: None,
            catch_angle_deg: t.catch_angle,
            tap_angle_deg: t.tap_angle,
            tap_force_n: t.tap_force,
            faults: t.faults,
        };
        match &self.model {
            Model::Clonus(c) => {
                s.clonus_state = Some(c.state());
                s.clonus_beats = Some(c.beats());
                s.clonus_frequency_hz = c.frequency_hz();
            }
            Model::Reflex(_) => {
                s.reflex_triggered = Some(t.tap_tick.is_some());
                if t.tap_tick.is_some() && t.reflex_len > 0 {
                    let w = &t.reflex[..t.reflex_len];
                    let (k_pk, pk) = w
                        .iter()
                        .enumerate()
                        .fold((0, f32::MIN), |a, (k, &x)| if x > a.1 { (k, x) } else { a });
                    s.reflex_peak_torque_nm = Some(f64::from(pk));
                    s.reflex_peak_time_ms = Some(k_pk as f64);
                    // Duration: from the first to the last tick above 10 % of the peak.
                    let thr = 0.1 * pk;
                    let first = w.iter().position(|&x| x > thr);
                    let last = w.iter().rposition(|&x| x > thr);
                    if let (Some(a), Some(b)) = (first, last) {
                        s.reflex_duration_ms = Some((b - a) as f64);
                    }
                }
            }
            Model::Arm(_) => {}
        }
        Some(s)
    }

    /// One tick. `reading` is what the trainer returned, `truth` the simulation's ground truth
    /// (if any), `late_us` how late the loop woke. Returns the motor command and the sample.
    pub fn step(
        &mut self,
        reading: Result<Sensors, HwError>,
        truth: Option<Truth>,
        late_us: f64,
        sink: &mut impl EventSink,
    ) -> (MotorCommand, Sample) {
        let p = self.cfg.hw.plant;
        let s = reading.as_ref().ok();
        let clinical = |q_rad: f64| p.angle_offset_deg + p.angle_sign * q_rad.to_degrees();
        let angle_deg = s.map_or(f64::NAN, |s| clinical(s.joint_angle_rad));
        let obs = Observation {
            sequence: s.map(|s| s.sequence),
            all_finite: s.is_some_and(|s| s.all_finite()),
            angle_deg,
            late_us,
        };
        match self.safety.observe(&obs) {
            Some(Transition::Fault(f)) => {
                if let Some(t) = &mut self.trial {
                    t.faults += 1;
                }
                self.controller.reset();
                self.estimator.reset();
                self.emit(sink, RtEventKind::Fault(f));
            }
            Some(Transition::Cleared) => self.emit(sink, RtEventKind::FaultCleared),
            None => {}
        }

        let t_s = self.tick as f64 * DT_S;
        let mut sample = Sample {
            tick: self.tick,
            t_s,
            angle_deg,
            phase: Phase::Fault,
            ..Default::default()
        };
        if let (Some(s), BehaviorParams::Ankle(a)) = (s, &self.params) {
            // Raw exam-technique inputs for the trace (technique feedback is computed from it).
            sample.fsr_contact_mask = s
                .fsr_n
                .iter()
                .enumerate()
                .filter(|(_, f)| **f > a.clonus.contact_threshold_n)
                .fold(0u8, |m, (i, _)| m | (1 << i));
            sample.inversion_deg = s.inversion_deg;
            sample.tap_force_n = a.dtr.adc_gain_n_per_count * s.tap_adc + a.dtr.adc_offset_n;
            sample.tap_position_mm = s.tap_position_mm;
        }
        let mut current_a = 0.0;
        if let (Some(s), None) = (s, self.safety.fault()) {
            let e = self.estimator.step(
                s.joint_angle_rad,
                s.motor_angle_rad,
                s.spring_deflection_rad,
            );
            self.last_estimate = e;
            let input = ModelInput {
                t_s,
                angle_deg,
                velocity_dps: p.angle_sign * e.qd_rad_s.to_degrees(),
                accel_dps2: p.angle_sign * e.qdd_rad_s2.to_degrees(),
                interaction_torque_nm: e.interaction_torque_nm,
                max_fsr_n: s.max_fsr_n(),
                inversion_deg: s.inversion_deg,
                tap_adc: s.tap_adc,
                tap_position_mm: s.tap_position_mm,
                rate_lead_s: self.cfg.hw.control.ff_lead_ms * 1e-3,
            };
            let (rendered, event) = self.model.step(&input);
            if let Some(ev) = event {
                self.model_event(ev, sink);
            }
            let desired = rendered.torque_nm + self.safety.bumper_nm(angle_deg);
            let u = self.controller.step(
                desired,
                rendered.muscle_torque_nm,
                rendered.time_rate_nm_s,
                &e,
            );
            let applied = self.safety.limit(u.motor_torque_nm);
            self.controller.applied(applied);
            current_a = applied / self.cfg.hw.control.nominal_torque_constant_nm_per_a;
            sample.velocity_dps = input.velocity_dps;
            sample.torque_desired_nm = desired;
            sample.torque_estimated_nm = e.interaction_torque_nm;
            sample.torque_user_nm = truth.map_or(e.interaction_torque_nm, |t| t.felt_torque_nm);
            sample.motor_current_a = s.motor_current_a;
            sample.phase = if self.safety.estopped() {
                Phase::Fault
            } else {
                rendered.phase
            };
        } else {
            // Faulted or no reading: torque off, nothing else runs.
            self.safety.limit(0.0);
            sample.motor_current_a = s.map_or(0.0, |s| s.motor_current_a);
            sample.torque_user_nm = truth.map_or(0.0, |t| t.felt_torque_nm);
        }
        if self.safety.tripped() {
            current_a = 0.0;
        }
        sample.motor_command_a = current_a;

        // Trial bookkeeping.
        let alpha = DT_S / (0.05 + DT_S);
        self.slow_torque_nm += (sample.torque_user_nm - self.slow_torque_nm) * alpha;
        if let Some(t) = &mut self.trial {
            t.samples += 1;
            let err = sample.torque_desired_nm - sample.torque_user_nm;
            if err.is_finite() {
                t.sq_err += err * err;
            }
            if sample.torque_user_nm.is_finite() {
                t.max_abs = t.max_abs.max(sample.torque_user_nm.abs());
            }
            if t.tap_tick.is_some() && t.reflex_len < REFLEX_WINDOW {
                t.reflex[t.reflex_len] = (sample.torque_user_nm - t.baseline_nm) as f32;
                t.reflex_len += 1;
            }
        }
        if let Some(mut ap) = self.autopilot.take() {
            ap.after_tick(self, sink);
            self.autopilot = Some(ap);
        }
        self.tick += 1;
        (MotorCommand { current_a }, sample)
    }

    /// The autopilot's hook: it issues commands through the same path as the async side.
    pub(crate) fn autopilot_command(
        &mut self,
        cmd: RtCommand,
        pending: &mut Option<Maneuver>,
        sink: &mut impl EventSink,
    ) {
        // The trainer is not reachable from here; remember the maneuver so the loop can start
        // it on the trainer before the next read.
        if let RtCommand::StartTrial { maneuver, .. } = cmd {
            *pending = maneuver;
        }
        let mut none = NoTrainer;
        self.command(cmd, &mut none, sink);
    }

    fn model_event(&mut self, ev: ModelEvent, sink: &mut impl EventSink) {
        let kind = match ev {
            ModelEvent::ClonusTriggered => RtEventKind::ClonusTriggered,
            ModelEvent::ClonusBeat { beats } => RtEventKind::ClonusBeat { beats },
            ModelEvent::ClonusSustained { beats } => RtEventKind::ClonusSustained { beats },
            ModelEvent::ClonusStopped => RtEventKind::ClonusStopped,
            ModelEvent::ValidTap {
                peak_force_n,
                angle_deg,
            } => {
                let base = self.slow_torque_nm;
                if let Some(t) = &mut self.trial
                    && t.tap_tick.is_none()
                {
                    t.tap_tick = Some(self.tick);
                    t.tap_angle = Some(angle_deg);
                    t.tap_force = Some(peak_force_n);
                    t.baseline_nm = base;
                }
                RtEventKind::ValidTap {
                    peak_force_n,
                    angle_deg,
                }
            }
            ModelEvent::InvalidTap {
                reason,
                peak_force_n,
                angle_deg,
            } => {
                if let Some(t) = &mut self.trial
                    && t.tap_angle.is_none()
                {
                    t.tap_angle = Some(angle_deg);
                    t.tap_force = Some(peak_force_n);
                }
                RtEventKind::InvalidTap {
                    reason,
                    peak_force_n,
                    angle_deg,
                }
            }
            ModelEvent::Catch { angle_deg, .. } => {
                if let Some(t) = &mut self.trial
                    && t.catch_angle.is_none()
                {
                    t.catch_angle = Some(angle_deg);
                }
                RtEventKind::Catch { angle_deg }
            }
        };
        self.emit(sink, kind);
    }
}

/// Stands in for the trainer when the autopilot issues commands from inside `step`.
struct NoTrainer;

impl Trainer for NoTrainer {
    fn kind(&self) -> TrainerKind {
        TrainerKind::Arm
    }
    fn start(&mut self) -> Result<(), HwError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Sensors, HwError> {
        Err(HwError::NotStarted)
    }
    fn write(&mut self, _cmd: MotorCommand) -> Result<(), HwError> {
        Ok(())
    }
    fn stop(&mut self) {}
}

/// One full tick against a trainer: read, step, write. The rt loop and `simulate` both call
/// exactly this.
pub fn tick_once(
    engine: &mut Engine,
    trainer: &mut dyn Trainer,
    late_us: f64,
    sink: &mut impl EventSink,
) -> Sample {
    let reading = trainer.read();
    let truth = trainer.truth();
    let (cmd, sample) = engine.step(reading, truth, late_us, sink);
    // A failed write leaves the motor as the driver's own watchdog decides; the next read
    // reports the fault.
    let _ = trainer.write(cmd);
    if let Some(ap) = &mut engine.autopilot
        && let Some(m) = ap.take_pending_maneuver()
    {
        trainer.begin_maneuver(m);
    }
    sample
}
