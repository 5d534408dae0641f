//! Faster-than-real-time runs of the rt code path ([`tick_once`]) against the simulated
//! trainer: the `simulate` and `ablation` commands and the tests that measure traces.

use crate::control::ControllerKind;
use crate::hw::{SimTrainer, Trainer};
use crate::params::{self, HwParams, ParamSet};
use crate::plant::trainee::{APPROACH_S, ManeuverScript};
use crate::record;
use crate::rt::{
    Engine, EngineConfig, RtCommand, RtEvent, RtEventKind, Sample, TrialEnd, tick_once,
};
use protocol::{ConditionId, Maneuver, TrainerKind};
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Params(#[from] params::ParamError),
    #[error(transparent)]
    Engine(#[from] crate::rt::EngineError),
    #[error("maneuver `{maneuver}` is for the other trainer, not the {trainer}")]
    ManeuverForOtherTrainer {
        maneuver: Maneuver,
        trainer: TrainerKind,
    },
    #[error("the trial did not end (no summary)")]
    NoSummary,
    #[error("--seconds must be positive and at most 600, got {0}")]
    BadSeconds(f64),
}

/// One simulated trial.
#[derive(Debug, Clone)]
pub struct SimSpec {
    pub condition: ConditionId,
    pub maneuver: Maneuver,
    pub controller: ControllerKind,
    /// Defaults to the maneuver's duration.
    pub seconds: Option<f64>,
    pub seed: u64,
    pub jitter_pct: f64,
    pub imperfect: bool,
    pub params: ParamSet,
    pub hw: HwParams,
}

impl SimSpec {
    /// The built-in default behaviour set and simulated hardware of the condition's trainer.
    pub fn new(
        condition: ConditionId,
        maneuver: Maneuver,
        controller: ControllerKind,
    ) -> Result<Self, SimError> {
        let trainer = condition.trainer();
        Ok(Self {
            condition,
            maneuver,
            controller,
            seconds: None,
            seed: 1,
            jitter_pct: 0.0,
            imperfect: true,
            params: params::default_behavior(trainer)?,
            hw: params::sim_hardware(trainer)?.hw,
        })
    }
}

#[derive(Debug, Clone)]
pub struct SimRun {
    pub trial: TrialEnd,
    pub events: Vec<RtEvent>,
    pub samples: Vec<Sample>,
}

/// Runs one trial: start at tick 0 with the maneuver, stop after `seconds`.
pub fn run(spec: &SimSpec) -> Result<SimRun, SimError> {
    let trainer_kind = spec.condition.trainer();
    if !spec.maneuver.is_for(trainer_kind) {
        return Err(SimError::ManeuverForOtherTrainer {
            maneuver: spec.maneuver,
            trainer: trainer_kind,
        });
    }
    let seconds = spec.seconds.unwrap_or_else(|| spec.maneuver.duration_s());
    if !(seconds > 0.0 && seconds <= 600.0) {
        return Err(SimError::BadSeconds(seconds));
    }
    let mut engine = Engine::new(
        EngineConfig {
            trainer: trainer_kind,
            hw: spec.hw,
            controller: spec.controller,
            seed: spec.seed,
        },
        spec.condition,
        &spec.params,
    )?;
    let mut trainer = SimTrainer::new(
        trainer_kind,
        spec.hw,
        spec.maneuver.start_deg(),
        spec.imperfect,
        spec.seed,
    );
    trainer.start().map_err(|_| SimError::NoSummary)?;
    let mut events: Vec<RtEvent> = vec![];
    engine.command(
        RtCommand::SetJitter {
            jitter_pct: spec.jitter_pct,
        },
        &mut trainer,
        &mut events,
    );
    engine.set_wall_clock_ms(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64),
    );
    let trial_id = engine.new_trial_id();
    engine.command(
        RtCommand::StartTrial {
            trial_id,
            maneuver: Some(spec.maneuver),
        },
        &mut trainer,
        &mut events,
    );
    let n = (seconds * 1000.0).round() as usize;
    let mut samples = Vec::with_capacity(n);
    for _ in 0..n {
        samples.push(tick_once(&mut engine, &mut trainer, 0.0, &mut events));
    }
    engine.command(RtCommand::StopTrial, &mut trainer, &mut events);
    let trial = events
        .iter()
        .rev()
        .find_map(|e| match &e.kind {
            RtEventKind::TrialEnded(end) => Some(end.clone()),
            _ => None,
        })
        .ok_or(SimError::NoSummary)?;
    Ok(SimRun {
        trial,
        events,
        samples,
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct EventJson {
    pub tick: u64,
    pub kind: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

/// The contract's summary object: the trial's identity and the loop's own counts around the
/// wire summary (technique included), then the trial's events.
#[derive(Debug, Clone, Serialize)]
pub struct SummaryJson {
    pub condition: ConditionId,
    pub maneuver: Option<Maneuver>,
    pub controller: ControllerKind,
    pub parameter_set: String,
    pub trial_id: String,
    pub jitter_pct: f64,
    pub jitter: Vec<(String, f64)>,
    pub samples: u64,
    #[serde(flatten)]
    pub summary: protocol::TrialSummary,
    pub events: Vec<EventJson>,
}

impl SummaryJson {
    pub fn new(run: &SimRun, _p: &ParamSet) -> Self {
        let t = &run.trial;
        let keys = crate::behavior::jitter::keys(t.condition);
        Self {
            condition: t.condition,
            maneuver: t.maneuver,
            controller: t.controller,
            parameter_set: t.parameter_set.to_string(),
            trial_id: t.trial_id.to_string(),
            jitter_pct: t.jitter_pct,
            jitter: keys
                .iter()
                .zip(t.jitter_factors)
                .filter(|(k, _)| !k.is_empty())
                .map(|(k, f)| (k.to_string(), f))
                .collect(),
            samples: t.samples,
            summary: record::wire_summary(t, &record::trace_columns(&run.samples)),
            events: run
                .events
                .iter()
                .map(|e| EventJson {
                    tick: e.tick,
                    kind: e.kind.name(),
                    detail: e.kind.detail(),
                })
                .collect(),
        }
    }
}

/// The conditions of the seed's table 4.4, with its values (FB, FB+FF, FB+FF+DOB, HG).
pub const SEED_TABLE_4_4: [(ConditionId, [f64; 4]); 10] = [
    (ConditionId::SpBiceps(1), [0.357, 0.268, 0.190, 0.122]),
    (ConditionId::SpBiceps(2), [0.336, 0.263, 0.188, 0.122]),
    (ConditionId::SpBiceps(3), [0.469, 0.388, 0.293, 0.212]),
    (ConditionId::SpBiceps(4), [0.662, 0.410, 0.314, 0.236]),
    (ConditionId::LeadPipe(1), [0.135, 0.098, 0.084, 0.069]),
    (ConditionId::LeadPipe(2), [0.162, 0.108, 0.090, 0.070]),
    (ConditionId::LeadPipe(3), [0.156, 0.106, 0.103, 0.087]),
    (ConditionId::Cogwheel(1), [0.333, 0.170, 0.122, 0.094]),
    (ConditionId::Cogwheel(2), [0.293, 0.237, 0.163, 0.111]),
    (ConditionId::Cogwheel(3), [0.396, 0.335, 0.192, 0.132]),
];

/// The torque-tracking RMSE of a passive-stretch trial "throughout the ROM": extension only
/// for spasticity, extension and flexion for rigidity (seed 4.2D). Against the torque the
/// trainee truly felt.
pub fn tracking_rmse_nm(condition: ConditionId, samples: &[Sample]) -> f64 {
    tracking_rmse_by(condition, samples, |s| s.torque_user_nm)
}

/// The same RMSE against the trainer's own measurement, the interaction torque estimate
/// (4.18) — what the seed's table 4.4 could measure: its load cell had been removed after the
/// estimation test (seed 4.2D), and its high-gain values (0.069 Nm for LR 1) lie below that
/// test's own estimation error (0.16 Nm), which only a comparison with the estimate allows.
pub fn tracking_rmse_measured_nm(condition: ConditionId, samples: &[Sample]) -> f64 {
    tracking_rmse_by(condition, samples, |s| s.torque_estimated_nm)
}

fn tracking_rmse_by(
    condition: ConditionId,
    samples: &[Sample],
    torque_nm: impl Fn(&Sample) -> f64,
) -> f64 {
    let end_s = match condition {
        ConditionId::SpBiceps(_) | ConditionId::SpTriceps(_) => 1.0,
        _ => 2.0,
    };
    let (mut sum, mut n) = (0.0, 0usize);
    for s in samples {
        let script = s.t_s - APPROACH_S;
        if (0.0..end_s).contains(&script) {
            let e = s.torque_desired_nm - torque_nm(s);
            sum += e * e;
            n += 1;
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct AblationRow {
    pub condition: ConditionId,
    pub controller: ControllerKind,
    /// Desired vs the torque the trainee felt (the simulation's ground truth).
    pub rmse_mean_nm: f64,
    pub rmse_se_nm: f64,
    /// Desired vs the trainer's own estimate (4.18), the seed's measure.
    pub rmse_measured_mean_nm: f64,
    pub rmse_measured_se_nm: f64,
    pub seed_rmse_nm: f64,
}

/// Mean and standard error of the mean.
fn mean_se(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let sd = if x.len() > 1 {
        (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (mean, sd / n.sqrt())
}

/// The seed's table 4.4 experiment: `trials` passive stretches per condition × controller,
/// each trial with its own noise seed. `conditions` defaults to all ten.
pub fn ablation(
    trials: u32,
    conditions: Option<&[ConditionId]>,
) -> Result<Vec<AblationRow>, SimError> {
    ablation_with(trials, conditions, None, None, true)
}

/// [`ablation`] on a given arm hardware set (`None`: the built-in `sim-arm`) and behaviour set
/// (`None`: the built-in `arm-default`); `imperfect` false switches the plant's friction,
/// backlash, quantisation and noise off (diagnosis).
pub fn ablation_with(
    trials: u32,
    conditions: Option<&[ConditionId]>,
    hw: Option<HwParams>,
    behavior: Option<&ParamSet>,
    imperfect: bool,
) -> Result<Vec<AblationRow>, SimError> {
    let mut rows = vec![];
    for (condition, seed_values) in SEED_TABLE_4_4 {
        if conditions.is_some_and(|c| !c.contains(&condition)) {
            continue;
        }
        for (ci, controller) in ControllerKind::ALL.into_iter().enumerate() {
            let (mut felt, mut measured) = (vec![], vec![]);
            for trial in 0..trials.max(1) {
                let mut spec = SimSpec::new(condition, Maneuver::PassiveStretch, controller)?;
                spec.seed = 1000 + u64::from(trial) * 7919;
                spec.imperfect = imperfect;
                if let Some(h) = hw {
                    spec.hw = h;
                }
                if let Some(b) = behavior {
                    spec.params = b.clone();
                }
                let r = run(&spec)?;
                felt.push(tracking_rmse_nm(condition, &r.samples));
                measured.push(tracking_rmse_measured_nm(condition, &r.samples));
            }
            let (rmse_mean_nm, rmse_se_nm) = mean_se(&felt);
            let (rmse_measured_mean_nm, rmse_measured_se_nm) = mean_se(&measured);
            rows.push(AblationRow {
                condition,
                controller,
                rmse_mean_nm,
                rmse_se_nm,
                rmse_measured_mean_nm,
                rmse_measured_se_nm,
                seed_rmse_nm: seed_values[ci],
            });
        }
    }
    Ok(rows)
}

/// Renders the ablation as the seed's table, ours beside theirs: each cell is the RMSE
/// against the felt torque, against the trainer's own estimate (the seed's measure), and the
/// seed's value.
pub fn ablation_table(rows: &[AblationRow]) -> String {
    let mut out = String::from(
        "condition      | FB                    | FB+FF                 | FB+FF+DOB             | FB+FF+DOB (HG)\n\
         ---------------+-----------------------+-----------------------+-----------------------+----------------------\n",
    );
    let mut conditions: Vec<ConditionId> = rows.iter().map(|r| r.condition).collect();
    conditions.dedup();
    for c in conditions {
        out.push_str(&format!("{:<15}", c.to_string()));
        for k in ControllerKind::ALL {
            if let Some(r) = rows.iter().find(|r| r.condition == c && r.controller == k) {
                out.push_str(&format!(
                    "| {:.3} m {:.3} s {:.3} ",
                    r.rmse_mean_nm, r.rmse_measured_mean_nm, r.seed_rmse_nm
                ));
            }
        }
        out.push('\n');
    }
    out.push_str(
        "(Nm, means over trials: first the RMSE against the torque the trainee felt, m = against \
         the trainer's own estimate (4.18) as the seed measured, s = the seed's table 4.4 value; \
         standard errors in --format json)\n",
    );
    out
}
