//! Turning the rt thread's per-tick samples into 50 Hz trace frames for zenoh and into the
//! full-rate trace a trial record carries. Pure: no I/O, testable with plain data.

use protocol::{SAMPLES_PER_FRAME, SCHEMA_VERSION, TraceColumns, TraceFrame};
use uuid::Uuid;

/// One tick's worth of what the link publishes and records.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickSample {
    pub tick: u64,
    pub angle_deg: f32,
    pub velocity_dps: f32,
    pub torque_desired_nm: f32,
    pub torque_user_nm: f32,
    pub torque_estimated_nm: f32,
    pub motor_current_a: f32,
    pub phase: u8,
    pub fsr_contact_mask: u8,
    pub inversion_deg: f32,
    pub tap_force_n: f32,
    pub tap_along_mm: f32,
    pub tap_across_mm: f32,
}

impl TickSample {
    /// The rt sample as the link publishes and records it (f32 columns).
    pub fn from_sample(s: &crate::rt::Sample) -> Self {
        TickSample {
            tick: s.tick,
            angle_deg: s.angle_deg as f32,
            velocity_dps: s.velocity_dps as f32,
            torque_desired_nm: s.torque_desired_nm as f32,
            torque_user_nm: s.torque_user_nm as f32,
            torque_estimated_nm: s.torque_estimated_nm as f32,
            motor_current_a: s.motor_current_a as f32,
            phase: s.phase as u8,
            fsr_contact_mask: s.fsr_contact_mask,
            inversion_deg: s.inversion_deg as f32,
            tap_force_n: s.tap_force_n as f32,
            tap_along_mm: s.tap_position_mm[0] as f32,
            tap_across_mm: s.tap_position_mm[1] as f32,
        }
    }
}

/// Collects consecutive samples into frames of [`SAMPLES_PER_FRAME`]. A frame is closed early
/// when the next sample is not the next tick or belongs to another trial, so every frame's
/// samples are contiguous from `first_tick`.
pub struct FrameBatcher {
    device: String,
    current: Option<TraceFrame>,
}

impl FrameBatcher {
    pub fn new(device: &str) -> Self {
        FrameBatcher {
            device: device.to_owned(),
            current: None,
        }
    }

    /// Adds a sample; returns a finished frame when one is complete or had to be closed.
    pub fn push(&mut self, s: &TickSample, trial_id: Option<Uuid>) -> Option<TraceFrame> {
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
    pub fn flush(&mut self) -> Option<TraceFrame> {
        self.current.take()
    }
}

/// Records a trial's full-rate trace.
#[derive(Default)]
pub struct TraceRecorder {
    columns: TraceColumns,
}

impl TraceRecorder {
    pub fn new() -> Self {
        TraceRecorder {
            columns: TraceColumns {
                v: SCHEMA_VERSION,
                ..Default::default()
            },
        }
    }

    pub fn push(&mut self, s: &TickSample) {
        let c = &mut self.columns;
        c.tick.push(s.tick);
        c.angle_deg.push(s.angle_deg);
        c.velocity_dps.push(s.velocity_dps);
        c.torque_desired_nm.push(s.torque_desired_nm);
        c.torque_user_nm.push(s.torque_user_nm);
        c.torque_estimated_nm.push(s.torque_estimated_nm);
        c.motor_current_a.push(s.motor_current_a);
        c.phase.push(s.phase);
        c.fsr_contact_mask.push(s.fsr_contact_mask);
        c.inversion_deg.push(s.inversion_deg);
        c.tap_force_n.push(s.tap_force_n);
        c.tap_along_mm.push(s.tap_along_mm);
        c.tap_across_mm.push(s.tap_across_mm);
    }

    pub fn columns(&self) -> &TraceColumns {
        &self.columns
    }

    /// The trace as the trial record carries it: zstd-compressed CBOR.
    pub fn finish(self) -> (TraceColumns, Vec<u8>) {
        let cbor = protocol::encode(&self.columns);
        // Level 3 compresses a 1 kHz trace several-fold in well under a millisecond per second
        // of trace; compressing an in-memory buffer cannot fail.
        let zstd = zstd::encode_all(cbor.as_slice(), 3).expect("zstd of an in-memory buffer");
        (self.columns, zstd)
    }
}

/// Reverses [`TraceRecorder::finish`]: what the server and tools do with `trace_zstd`.
pub fn decode_trace(zstd_bytes: &[u8]) -> anyhow::Result<TraceColumns> {
    let cbor = zstd::decode_all(zstd_bytes)?;
    Ok(protocol::decode(&cbor)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(tick: u64) -> TickSample {
        TickSample {
            tick,
            angle_deg: tick as f32 * 0.1,
            ..Default::default()
        }
    }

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

    #[test]
    fn traces_compress_and_decode_back() {
        let mut r = TraceRecorder::new();
        for t in 0..3000 {
            let mut s = sample(t);
            s.torque_user_nm = (t as f32 * 0.01).sin();
            r.push(&s);
        }
        let (cols, z) = r.finish();
        assert_eq!(cols.len(), 3000);
        assert_eq!(cols.tick_gaps(), 0);
        let back = decode_trace(&z).unwrap();
        assert_eq!(back, cols);
        assert!(
            z.len() < protocol::encode(&cols).len() / 2,
            "{} bytes",
            z.len()
        );
    }
}
