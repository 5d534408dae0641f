//! The per-tick step shared by the real-time loop and the `simulate` / `ablation` commands:
//! readings → safety watchdog → torque estimate → behaviour model → SEA controller → safety
//! limits → motor command, plus trial bookkeeping (start/stop, per-trial jitter, summary).
//!
//! **Invariant:** [`Engine::step`] and [`Engine::command`] never allocate, lock, sleep or do
//! I/O; everything they hold is inline (`Copy` parameters, fixed arrays).

use super::autopilot::{Autopilot, AutopilotOrder, AutopilotView};
use super::command::{Refusal, RtCommand};
use super::event::{EventSink, RtEvent, RtEventKind, TrialEnd};
use super::sample::Sample;
use super::trial::TrialAcc;
use crate::behavior::{Model, ModelEvent, ModelInput, jitter};
use crate::control::{ControllerKind, Estimate, SeaController, TorqueEstimator};
use crate::hw::{HwError, MotorCommand, Sensors, Trainer};
use crate::params::{BehaviorParams, HwParams, ParamSet, SetId};
use crate::plant::Truth;
use crate::safety::{Observation, Safety, Transition};
use protocol::{ConditionId, Phase, TrainerKind};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use uuid::Uuid;

/// The loop period.
pub const DT_S: f64 = 1e-3;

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

    /// Applies one command from the async side (or a caller driving the engine): the
    /// autopilot, if it runs, keeps off the trainer for a while after a condition, start or
    /// stop that was not its own.
    pub fn command(
        &mut self,
        cmd: RtCommand,
        trainer: &mut dyn Trainer,
        sink: &mut impl EventSink,
    ) {
        if matches!(
            cmd,
            RtCommand::SelectCondition { .. } | RtCommand::StartTrial { .. } | RtCommand::StopTrial
        ) && let Some(a) = &mut self.autopilot
        {
            a.yield_to_operator(self.tick);
        }
        self.apply(cmd, trainer, sink);
    }

    /// Applies one command, from whichever source.
    fn apply(&mut self, cmd: RtCommand, trainer: &mut dyn Trainer, sink: &mut impl EventSink) {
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
                let thresholds = params.technique_thresholds(self.condition);
                self.trial = Some(TrialAcc::new(
                    trial_id, maneuver, factors, thresholds, self.tick,
                ));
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
                Some(end) => {
                    sink.emit(RtEvent {
                        tick: self.tick,
                        trial_id: Some(end.trial_id),
                        kind: RtEventKind::TrialEnded(end),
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

    fn finish_trial(&mut self) -> Option<TrialEnd> {
        let t = self.trial.take()?;
        Some(TrialEnd {
            trial_id: t.id,
            condition: self.condition,
            parameter_set: self.set,
            maneuver: t.maneuver,
            controller: self.controller.kind(),
            jitter_pct: self.jitter_pct,
            jitter_factors: t.factors,
            thresholds: t.thresholds,
            start_tick: t.start_tick,
            end_tick: self.tick,
            samples: t.samples,
            tap_angle_deg: t.tap_angle,
            tap_force_n: t.tap_force,
            faults: t.faults,
            summary: t.summary(&self.model),
        })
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
            hw_fault: reading.as_ref().err().and_then(HwError::fault),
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
                stretch_lead_s: self.cfg.hw.control.ff_stretch_lead_ms * 1e-3,
                stretch_lead_s_per_nm: self.cfg.hw.control.ff_stretch_lead_ms_per_nm * 1e-3,
            };
            let (rendered, event) = self.model.step(&input);
            if let Some(ev) = event {
                self.model_event(ev, sink);
            }
            let desired = self
                .safety
                .limit_rendered(rendered.torque_nm + self.safety.bumper_nm(angle_deg));
            let u = self.controller.step(
                desired,
                rendered.muscle_torque_nm,
                rendered.time_rate_nm_s,
                rendered.stretch_rate_nm_s,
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
            t.record(&sample);
        }
        (MotorCommand { current_a }, sample)
    }

    /// Ends the tick [`Engine::step`] computed: events and commands from here on carry the
    /// next tick.
    fn advance_tick(&mut self) {
        self.tick += 1;
    }

    /// The autopilot's order for the end of this tick, if it runs and has one.
    fn autopilot_order(&mut self) -> Option<AutopilotOrder> {
        let view = AutopilotView {
            tick: self.tick,
            condition: self.condition,
            trial_running: self.trial.is_some(),
            tripped: self.safety.tripped(),
        };
        self.autopilot.as_mut()?.next_order(&view)
    }

    fn model_event(&mut self, ev: ModelEvent, sink: &mut impl EventSink) {
        let kind = match ev {
            ModelEvent::ClonusTriggered => RtEventKind::ClonusTriggered,
            ModelEvent::ClonusBeat { beats } => RtEventKind::ClonusBeat { beats },
            ModelEvent::ClonusSustained { beats } => RtEventKind::ClonusSustained { beats },
            ModelEvent::ClonusStopped => RtEventKind::ClonusStopped,
            ModelEvent::TapAccepted { angle_deg } => {
                // The reflex window starts at the crossing; the event waits for the peak.
                let base = self.slow_torque_nm;
                if let Some(t) = &mut self.trial
                    && t.tap_tick.is_none()
                {
                    t.tap_tick = Some(self.tick);
                    t.tap_angle = Some(angle_deg);
                    t.baseline_nm = base;
                }
                return;
            }
            ModelEvent::ValidTap {
                peak_force_n,
                angle_deg,
            } => {
                if let Some(t) = &mut self.trial
                    && t.tap_force.is_none()
                {
                    t.tap_force = Some(peak_force_n);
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

/// One full tick against a trainer: read, step, write, then the autopilot's order (if any)
/// through [`Engine::command`], as the async side's commands go. The rt loop and `simulate`
/// both call exactly this.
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
    match engine.autopilot_order() {
        Some(AutopilotOrder::Start(m)) => {
            let trial_id = engine.new_trial_id();
            let start = RtCommand::StartTrial {
                trial_id,
                maneuver: Some(m),
            };
            engine.apply(start, trainer, sink);
        }
        Some(AutopilotOrder::Stop) => engine.apply(RtCommand::StopTrial, trainer, sink),
        None => {}
    }
    engine.advance_tick();
    sample
}
