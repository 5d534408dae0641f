//! What a frame costs: the last and mean draw time, and frames per second over the last
//! second, as the browser's `performance.now()` measured them.

use std::collections::VecDeque;

/// Draw times of the most recent frames, kept for the mean.
const MEAN_OVER: usize = 120;

#[derive(Debug, Clone, Default)]
pub struct FrameStats {
    /// Draw time of each recent frame, ms, newest last.
    durations_ms: VecDeque<f64>,
    /// Start time of each frame of the last second, ms, newest last.
    starts_ms: VecDeque<f64>,
    /// Frames drawn since the view opened.
    pub frames: u64,
    pub max_ms: f64,
}

impl FrameStats {
    /// Records a frame that started at `start_ms` and took `duration_ms`.
    pub fn record(&mut self, start_ms: f64, duration_ms: f64) {
        self.frames += 1;
        self.max_ms = self.max_ms.max(duration_ms);
        if self.durations_ms.len() == MEAN_OVER {
            self.durations_ms.pop_front();
        }
        self.durations_ms.push_back(duration_ms);
        self.starts_ms.push_back(start_ms);
        self.forget_before(start_ms - 1000.0);
    }

    fn forget_before(&mut self, t_ms: f64) {
        while self.starts_ms.front().is_some_and(|t| *t <= t_ms) {
            self.starts_ms.pop_front();
        }
    }

    pub fn last_ms(&self) -> f64 {
        self.durations_ms.back().copied().unwrap_or(0.0)
    }

    pub fn mean_ms(&self) -> f64 {
        if self.durations_ms.is_empty() {
            return 0.0;
        }
        self.durations_ms.iter().sum::<f64>() / self.durations_ms.len() as f64
    }

    /// Frames whose start lies in the second before `now_ms`.
    pub fn fps(&mut self, now_ms: f64) -> f64 {
        self.forget_before(now_ms - 1000.0);
        self.starts_ms.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_and_rate_come_from_the_recorded_frames() {
        let mut s = FrameStats::default();
        assert_eq!((s.last_ms(), s.mean_ms()), (0.0, 0.0));
        // 60 frames at 60 Hz, alternately 1 and 3 ms.
        for i in 1..=60 {
            s.record(i as f64 * 1000.0 / 60.0, if i % 2 == 0 { 3.0 } else { 1.0 });
        }
        assert_eq!(s.last_ms(), 3.0);
        assert_eq!(s.mean_ms(), 2.0);
        assert_eq!(s.max_ms, 3.0);
        assert_eq!(s.fps(1000.0), 60.0);
        // Half a second without frames halves the rate; two seconds empties it.
        assert_eq!(s.fps(1500.0), 30.0);
        assert_eq!(s.fps(3000.0), 0.0);
        assert_eq!(s.frames, 60);
    }

    #[test]
    fn the_mean_covers_only_recent_frames() {
        let mut s = FrameStats::default();
        for i in 0..MEAN_OVER {
            s.record(i as f64, 10.0);
        }
        for i in 0..MEAN_OVER {
            s.record((MEAN_OVER + i) as f64, 2.0);
        }
        assert_eq!(s.mean_ms(), 2.0);
        assert_eq!(s.max_ms, 10.0);
    }
}
