//! The sliding window of the newest samples, indexed by tick so that gaps stay visible.
//!
//! Sample of tick `t` lives in slot `t % capacity` of each channel; ticks the window never
//! received hold NaN, which the decimator skips and the plot shows as a break in the line.

use super::WINDOW_TICKS;

/// The channels the live view plots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    AngleDeg,
    VelocityDps,
    /// The interaction torque the trainee applies (`torque_user_nm`).
    TorqueNm,
}

impl Channel {
    pub const ALL: [Channel; 3] = [Channel::AngleDeg, Channel::VelocityDps, Channel::TorqueNm];

    fn index(self) -> usize {
        match self {
            Channel::AngleDeg => 0,
            Channel::VelocityDps => 1,
            Channel::TorqueNm => 2,
        }
    }
}

#[derive(Debug, Clone)]
pub struct TraceWindow {
    capacity: usize,
    /// One past the newest tick held; `None` until the first frame.
    end_tick: Option<u64>,
    channels: [Vec<f32>; 3],
    /// Ticks skipped between frames since the window started (lost or never sent).
    pub missing_ticks: u64,
    /// Samples written since the window started.
    pub samples: u64,
}

impl Default for TraceWindow {
    fn default() -> Self {
        TraceWindow::new(WINDOW_TICKS)
    }
}

impl TraceWindow {
    pub fn new(capacity: usize) -> Self {
        assert!(capacity > 0, "a window holds at least one tick");
        TraceWindow {
            capacity,
            end_tick: None,
            channels: std::array::from_fn(|_| vec![f32::NAN; capacity]),
            missing_ticks: 0,
            samples: 0,
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// One past the newest tick held.
    pub fn end_tick(&self) -> Option<u64> {
        self.end_tick
    }

    /// The oldest tick the window spans (it may hold NaN there).
    pub fn start_tick(&self) -> Option<u64> {
        self.end_tick
            .map(|e| e.saturating_sub(self.capacity as u64))
    }

    pub fn clear(&mut self) {
        for c in &mut self.channels {
            c.fill(f32::NAN);
        }
        self.end_tick = None;
    }

    /// Adds consecutive samples starting at `first_tick`. Columns of unequal length are cut
    /// to the shortest. A frame far behind the window (the gateway restarted its tick
    /// count) starts the window afresh; a late frame inside the window fills its gap.
    pub fn push(&mut self, first_tick: u64, angle: &[f32], velocity: &[f32], torque: &[f32]) {
        let len = angle.len().min(velocity.len()).min(torque.len());
        if len == 0 {
            return;
        }
        let cap = self.capacity as u64;
        let frame_end = first_tick + len as u64;
        let end = match self.end_tick {
            Some(end) if frame_end + cap >= end => end,
            _ => {
                self.clear();
                first_tick
            }
        };
        if first_tick > end {
            self.missing_ticks += first_tick - end;
            // The slots of the skipped ticks still hold samples from one window ago.
            let skipped = (first_tick - end).min(cap);
            for t in end..end + skipped {
                let slot = (t % cap) as usize;
                for c in &mut self.channels {
                    c[slot] = f32::NAN;
                }
            }
        }
        let new_end = end.max(frame_end);
        let oldest_kept = new_end.saturating_sub(cap);
        let columns = [angle, velocity, torque];
        for i in 0..len {
            let t = first_tick + i as u64;
            if t < oldest_kept {
                continue;
            }
            let slot = (t % cap) as usize;
            for (c, src) in self.channels.iter_mut().zip(columns) {
                c[slot] = src[i];
            }
        }
        self.samples += len as u64;
        self.end_tick = Some(new_end);
    }

    /// The window of one channel, oldest sample first, as two slices whose concatenation
    /// spans exactly `capacity` ticks ending at [`end_tick`](Self::end_tick).
    pub fn slices(&self, ch: Channel) -> [&[f32]; 2] {
        let values = &self.channels[ch.index()];
        let split = match self.end_tick {
            Some(end) => (end % self.capacity as u64) as usize,
            None => 0,
        };
        let (newer, older) = values.split_at(split);
        [older, newer]
    }

    /// The value at `tick`, if the window holds it.
    pub fn value_at(&self, ch: Channel, tick: u64) -> Option<f32> {
        let end = self.end_tick?;
        if tick >= end || tick + (self.capacity as u64) < end {
            return None;
        }
        let v = self.channels[ch.index()][(tick % self.capacity as u64) as usize];
        v.is_finite().then_some(v)
    }

    /// Calls `f(angle, torque)` for the last `span` ticks, every `stride`-th tick, oldest
    /// first, skipping ticks without data (the torque–angle loop).
    pub fn for_each_pair(&self, span: usize, stride: usize, mut f: impl FnMut(f32, f32)) {
        let Some(end) = self.end_tick else { return };
        let span = span.min(self.capacity) as u64;
        let stride = stride.max(1) as u64;
        let cap = self.capacity as u64;
        let a = &self.channels[Channel::AngleDeg.index()];
        let m = &self.channels[Channel::TorqueNm.index()];
        let mut t = end.saturating_sub(span);
        while t < end {
            let slot = (t % cap) as usize;
            if a[slot].is_finite() && m[slot].is_finite() {
                f(a[slot], m[slot]);
            }
            t += stride;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The window's angle channel, oldest first, NaN shown as `None`.
    fn angles(w: &TraceWindow) -> Vec<Option<f32>> {
        let [a, b] = w.slices(Channel::AngleDeg);
        a.iter()
            .chain(b)
            .map(|v| v.is_finite().then_some(*v))
            .collect()
    }

    fn push(w: &mut TraceWindow, first_tick: u64, values: &[f32]) {
        w.push(first_tick, values, values, values);
    }

    #[test]
    fn samples_land_in_tick_order_and_slide() {
        let mut w = TraceWindow::new(4);
        push(&mut w, 10, &[1.0, 2.0]);
        assert_eq!(angles(&w), [None, None, Some(1.0), Some(2.0)]);
        assert_eq!((w.start_tick(), w.end_tick()), (Some(8), Some(12)));
        push(&mut w, 12, &[3.0, 4.0, 5.0]);
        assert_eq!(angles(&w), [Some(2.0), Some(3.0), Some(4.0), Some(5.0)]);
        assert_eq!(w.samples, 5);
        assert_eq!(w.missing_ticks, 0);
    }

    #[test]
    fn a_gap_shows_as_missing_samples_and_is_counted() {
        let mut w = TraceWindow::new(6);
        push(&mut w, 0, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        push(&mut w, 8, &[9.0, 10.0]);
        assert_eq!(
            angles(&w),
            [Some(5.0), Some(6.0), None, None, Some(9.0), Some(10.0)]
        );
        assert_eq!(w.missing_ticks, 2);
        // The late frame fills its gap.
        push(&mut w, 6, &[7.0, 8.0]);
        assert_eq!(angles(&w).iter().flatten().count(), 6);
        assert_eq!(w.value_at(Channel::AngleDeg, 7), Some(8.0));
    }

    #[test]
    fn a_jump_longer_than_the_window_clears_it() {
        let mut w = TraceWindow::new(4);
        push(&mut w, 0, &[1.0, 2.0, 3.0, 4.0]);
        push(&mut w, 100, &[7.0]);
        assert_eq!(angles(&w), [None, None, None, Some(7.0)]);
    }

    #[test]
    fn a_restarted_tick_count_starts_afresh() {
        let mut w = TraceWindow::new(4);
        push(&mut w, 1_000, &[1.0, 2.0, 3.0, 4.0]);
        push(&mut w, 0, &[5.0, 6.0]);
        assert_eq!(w.end_tick(), Some(2));
        assert_eq!(angles(&w), [None, None, Some(5.0), Some(6.0)]);
    }

    #[test]
    fn values_outside_the_window_are_not_found() {
        let mut w = TraceWindow::new(4);
        push(&mut w, 0, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(w.value_at(Channel::AngleDeg, 1), None);
        assert_eq!(w.value_at(Channel::AngleDeg, 2), Some(3.0));
        assert_eq!(w.value_at(Channel::AngleDeg, 5), Some(6.0));
        assert_eq!(w.value_at(Channel::AngleDeg, 6), None);
    }

    #[test]
    fn pairs_come_oldest_first_with_a_stride() {
        let mut w = TraceWindow::new(8);
        w.push(
            0,
            &[0.0, 1.0, 2.0, 3.0, 4.0],
            &[0.0; 5],
            &[10.0, 11.0, 12.0, 13.0, 14.0],
        );
        let mut seen = Vec::new();
        w.for_each_pair(4, 2, |a, m| seen.push((a, m)));
        assert_eq!(seen, [(1.0, 11.0), (3.0, 13.0)]);
    }
}
