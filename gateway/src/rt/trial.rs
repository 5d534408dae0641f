//! The running trial's bookkeeping: what the loop accumulates tick by tick (tracking error,
//! peak torque, the reflex window after a valid tap, the catch angle) and the contract's
//! summary it becomes when the trial ends. Inline data only: it lives inside the engine.

use super::sample::Sample;
use crate::behavior::Model;
use protocol::Maneuver;
use uuid::Uuid;

/// Samples kept after a valid tap to measure the reflex (1.2 s).
const REFLEX_WINDOW: usize = 1200;

#[derive(Debug, Clone, Copy)]
pub(super) struct TrialAcc {
    pub id: Uuid,
    pub maneuver: Option<Maneuver>,
    pub factors: [f64; 4],
    /// The technique thresholds of the trial's own (jittered) parameter set.
    pub thresholds: technique::Thresholds,
    pub start_tick: u64,
    pub samples: u64,
    sq_err: f64,
    max_abs: f64,
    pub tap_tick: Option<u64>,
    pub tap_angle: Option<f64>,
    pub tap_force: Option<f64>,
    pub baseline_nm: f64,
    reflex: [f32; REFLEX_WINDOW],
    reflex_len: usize,
    pub catch_angle: Option<f64>,
    pub faults: u32,
}

impl TrialAcc {
    pub(super) fn new(
        id: Uuid,
        maneuver: Option<Maneuver>,
        factors: [f64; 4],
        thresholds: technique::Thresholds,
        start_tick: u64,
    ) -> Self {
        TrialAcc {
            id,
            maneuver,
            factors,
            thresholds,
            start_tick,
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
        }
    }

    /// Accounts one tick's sample.
    pub(super) fn record(&mut self, sample: &Sample) {
        self.samples += 1;
        let err = sample.torque_desired_nm - sample.torque_user_nm;
        if err.is_finite() {
            self.sq_err += err * err;
        }
        if sample.torque_user_nm.is_finite() {
            self.max_abs = self.max_abs.max(sample.torque_user_nm.abs());
        }
        if self.tap_tick.is_some() && self.reflex_len < REFLEX_WINDOW {
            self.reflex[self.reflex_len] = (sample.torque_user_nm - self.baseline_nm) as f32;
            self.reflex_len += 1;
        }
    }

    /// The contract's summary of the trial, with the outcome `model` measured. Its technique
    /// list stays empty (an empty `Vec` does not allocate): it is graded from the trace on
    /// the async side.
    pub(super) fn summary(&self, model: &Model) -> protocol::TrialSummary {
        let t = self;
        let mut s = protocol::TrialSummary {
            rmse_nm: Some(if t.samples > 0 {
                (t.sq_err / t.samples as f64).sqrt()
            } else {
                0.0
            }),
            max_abs_torque_nm: Some(t.max_abs),
            clonus_state: None,
            clonus_beats: None,
            clonus_frequency_hz: None,
            reflex_triggered: None,
            reflex_peak_torque_nm: None,
            reflex_peak_time_ms: None,
            reflex_duration_ms: None,
            catch_angle_deg: t.catch_angle,
            technique: Vec::new(),
        };
        match model {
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
        s
    }
}
