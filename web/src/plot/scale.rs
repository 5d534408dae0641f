//! Axis ranges that hold still: rounded to 1-2-5 steps, grown at once when the data leaves
//! them, shrunk only when the data uses less than a third of them — so that the trace does
//! not breathe with every frame.

use super::decimate::Span;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub lo: f32,
    pub hi: f32,
}

impl Range {
    pub fn width(self) -> f32 {
        self.hi - self.lo
    }

    pub fn contains(self, s: Span) -> bool {
        s.min >= self.lo && s.max <= self.hi
    }

    /// Where `v` falls between `top` (at `hi`) and `top + height` (at `lo`), in pixels.
    pub fn to_px(self, v: f32, top: f64, height: f64) -> f64 {
        let f = f64::from((v - self.lo) / self.width());
        top + height * (1.0 - f)
    }

    /// The grid values inside the range, `step` apart.
    pub fn ticks(self, step: f32) -> impl Iterator<Item = f32> {
        let first = (self.lo / step).ceil() as i64;
        let last = (self.hi / step).floor() as i64;
        (first..=last).map(move |k| k as f32 * step)
    }
}

/// The 1-2-5 step that cuts `width` into at most `max_ticks` intervals.
pub fn nice_step(width: f32, max_ticks: usize) -> f32 {
    let raw = (width / max_ticks.max(1) as f32).max(f32::MIN_POSITIVE);
    let magnitude = 10f32.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw * 0.9999)
        .unwrap_or(10.0 * magnitude)
}

/// `s` padded by 5 % on each side (and widened to `min_width`), rounded out to its steps.
pub fn nice_range(s: Span, min_width: f32, max_ticks: usize) -> Range {
    let mid = (s.min + s.max) / 2.0;
    let half = ((s.max - s.min) * 0.55).max(min_width / 2.0);
    let (lo, hi) = (mid - half, mid + half);
    let step = nice_step(hi - lo, max_ticks);
    Range {
        lo: (lo / step).floor() * step,
        hi: (hi / step).ceil() * step,
    }
}

/// One axis's range across frames.
#[derive(Debug, Clone)]
pub struct AutoRange {
    current: Option<Range>,
    min_width: f32,
    max_ticks: usize,
}

impl AutoRange {
    pub fn new(min_width: f32, max_ticks: usize) -> Self {
        AutoRange {
            current: None,
            min_width,
            max_ticks,
        }
    }

    /// The range for this frame: it holds `data` and every value of `include` (threshold
    /// lines, so the trainee sees how far off they are).
    pub fn update(&mut self, data: Option<Span>, include: &[f32]) -> Range {
        let wanted = include
            .iter()
            .fold(data, |acc, v| {
                Some(acc.map_or(Span::point(*v), |s| s.include(*v)))
            })
            .unwrap_or(Span {
                min: -1.0,
                max: 1.0,
            });
        let fitted = nice_range(wanted, self.min_width, self.max_ticks);
        let next = match self.current {
            Some(cur) if cur.contains(wanted) && cur.width() <= 3.0 * fitted.width() => cur,
            _ => fitted,
        };
        self.current = Some(next);
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_are_one_two_five() {
        for (width, ticks, step) in [
            (10.0, 5, 2.0),
            (100.0, 4, 50.0),
            (7.0, 7, 1.0),
            (0.3, 3, 0.1),
            (450.0, 5, 100.0),
        ] {
            let got = nice_step(width, ticks);
            assert!(
                (got - step).abs() < 1e-4 * step,
                "{width}/{ticks}: {got} != {step}"
            );
        }
    }

    #[test]
    fn ranges_hold_the_data_and_round_out() {
        let r = nice_range(
            Span {
                min: -3.2,
                max: 47.0,
            },
            1.0,
            5,
        );
        assert!(r.lo <= -3.2 && r.hi >= 47.0, "{r:?}");
        assert_eq!((r.lo, r.hi), (-20.0, 60.0));
        // A flat line still gets an axis.
        let flat = nice_range(Span::point(2.0), 4.0, 4);
        assert!(
            flat.width() >= 4.0 && flat.lo <= 2.0 && flat.hi >= 2.0,
            "{flat:?}"
        );
    }

    #[test]
    fn the_range_grows_at_once_and_shrinks_only_when_far_too_wide() {
        let mut a = AutoRange::new(1.0, 5);
        let r1 = a.update(
            Some(Span {
                min: 0.0,
                max: 10.0,
            }),
            &[],
        );
        assert_eq!(a.update(Some(Span { min: 1.0, max: 9.0 }), &[]), r1);
        let r2 = a.update(
            Some(Span {
                min: 0.0,
                max: 40.0,
            }),
            &[],
        );
        assert!(r2.hi >= 40.0);
        assert_eq!(
            a.update(
                Some(Span {
                    min: 0.0,
                    max: 20.0
                }),
                &[]
            ),
            r2
        );
        let r3 = a.update(Some(Span { min: 0.0, max: 2.0 }), &[]);
        assert!(r3.width() < r2.width() / 3.0, "{r3:?}");
    }

    #[test]
    fn thresholds_are_kept_in_view() {
        let mut a = AutoRange::new(1.0, 5);
        let r = a.update(
            Some(Span {
                min: -20.0,
                max: 30.0,
            }),
            &[200.0, -200.0],
        );
        assert!(r.lo <= -200.0 && r.hi >= 200.0, "{r:?}");
        assert_eq!(
            a.update(None, &[]),
            nice_range(
                Span {
                    min: -1.0,
                    max: 1.0
                },
                1.0,
                5
            )
        );
    }

    #[test]
    fn pixels_run_top_down_and_ticks_stay_inside() {
        let r = Range { lo: 0.0, hi: 10.0 };
        assert_eq!(r.to_px(10.0, 5.0, 100.0), 5.0);
        assert_eq!(r.to_px(0.0, 5.0, 100.0), 105.0);
        let ticks: Vec<f32> = Range { lo: -3.0, hi: 7.0 }.ticks(2.5).collect();
        assert_eq!(ticks, [-2.5, 0.0, 2.5, 5.0]);
    }
}
