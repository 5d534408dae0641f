//! Turning the rt thread's per-tick samples into the 50 Hz trace frames published on zenoh.
//! Pure: no I/O, testable with plain data.

use crate::record::TickSample;
use protocol::{SAMPLES_PER_FRAME, SCHEMA_VERSION, TraceFrame};
use uuid::Uuid;

/// Collects consecutive samples into frames of [`SAMPLES_PER_FRAME`]. A frame is closed early
/// when the next sample is not the next tick or belongs to another trial, so every frame's
/// samples are contiguous from `first_tick`.
pub(super) struct FrameBatcher {
    device: String,
    current: Option<TraceFrame>,
}

impl FrameBatcher {
    pub(super) fn new(device: &str) -> Self {
        FrameBatcher {
            device: device.to_owned(),
            current: None,
        }
    }

    /// Adds a sample; returns a finished frame when one is complete or had to be closed.
    pub(super) fn push(&mut self, s: &TickSample, trial_id: Option<Uuid>) -> Option<TraceFrame> {
        let mut done = None;
        if let Some(f) = &self.current {
            let contiguous = f.first_tick + f.len() as u64 == s.tick;
            if !contiguous || f.trial_id != trial_id {
                done = self.current.take();
            }
        }
        let f = self.current.get_or_insert_with(|| TraceFrame {
            v: SCHEMA_VERSION,
            device: self.device.clone(),
            trial_id,
            first_tick: s.tick,
            first_tick_unix_ns: None,
            angle_deg: Vec::with_capacity(SAMPLES_PER_FRAME),
            velocity_dps: Vec::with_capacity(SAMPLES_PER_FRAME),
            torque_desired_nm: Vec::with_capacity(SAMPLES_PER_FRAME),
            torque_user_nm: Vec::with_capacity(SAMPLES_PER_FRAME),
            torque_estimated_nm: Vec::with_capacity(SAMPLES_PER_FRAME),
        });
        f.angle_deg.push(s.angle_deg);
        f.velocity_dps.push(s.velocity_dps);
        f.torque_desired_nm.push(s.torque_desired_nm);
        f.torque_user_nm.push(s.torque_user_nm);
        f.torque_estimated_nm.push(s.torque_estimated_nm);
        if f.len() >= SAMPLES_PER_FRAME {
            // Only one frame can finish per push unless a discontinuity closed the previous one
            // and this sample also filled the new one, which needs SAMPLES_PER_FRAME == 1.
            if done.is_none() {
                done = self.current.take();
            }
        }
        done
    }

    /// The partial frame, for a flush at shutdown or at a trial's end.
    pub(super) fn flush(&mut self) -> Option<TraceFrame> {
        self.current.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::test_sample as sample;

    #[test]
    fn frames_hold_twenty_contiguous_ticks() {
        let mut b = FrameBatcher::new("arm-1");
        let frames: Vec<_> = (100..160)
            .filter_map(|t| b.push(&sample(t), None))
            .collect();
        assert_eq!(frames.len(), 3);
        for (i, f) in frames.iter().enumerate() {
            assert_eq!(f.first_tick, 100 + 20 * i as u64);
            assert_eq!(f.len(), SAMPLES_PER_FRAME);
        }
        assert!(b.flush().is_none());
    }

    #[test]
    fn a_gap_or_a_new_trial_closes_the_frame_early() {
        let mut b = FrameBatcher::new("arm-1");
        for t in 0..5 {
            assert!(b.push(&sample(t), None).is_none());
        }
        let early = b.push(&sample(9), None).expect("gap closes the frame");
        assert_eq!((early.first_tick, early.len()), (0, 5));
        let trial = Some(Uuid::now_v7());
        let early = b
            .push(&sample(10), trial)
            .expect("new trial closes the frame");
        assert_eq!(
            (early.first_tick, early.len(), early.trial_id),
            (9, 1, None)
        );
        let rest = b.flush().unwrap();
        assert_eq!((rest.first_tick, rest.trial_id), (10, trial));
    }
}
