//! Min/max decimation: each pixel column of the plot gets the smallest and largest sample
//! of the ticks it covers, so that a 10 000-sample window drawn on 1 000 pixels keeps every
//! peak (a clonus beat, a reflex spike) that plain subsampling would drop.

/// The extent of the finite samples one column covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    pub min: f32,
    pub max: f32,
}

impl Span {
    pub fn point(v: f32) -> Self {
        Span { min: v, max: v }
    }

    pub fn include(self, v: f32) -> Self {
        Span {
            min: self.min.min(v),
            max: self.max.max(v),
        }
    }

    pub fn union(self, other: Span) -> Self {
        Span {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }
}

/// Splits the samples of `parts` (one logical sequence, oldest first) into `columns` runs of
/// near-equal length and writes each run's [`Span`] into `out` (`None`: the run holds no
/// finite sample, a gap). Column `c` covers samples `c·n/columns .. (c+1)·n/columns`.
/// Returns the span of all finite samples. `out` is reused so a frame allocates nothing.
pub fn min_max_columns(
    parts: [&[f32]; 2],
    columns: usize,
    out: &mut Vec<Option<Span>>,
) -> Option<Span> {
    out.clear();
    let n = parts[0].len() + parts[1].len();
    if columns == 0 || n == 0 {
        return None;
    }
    let mut samples = parts[0].iter().chain(parts[1]).copied();
    let mut total: Option<Span> = None;
    let mut lo = 0usize;
    for c in 0..columns {
        let hi = ((c as u64 + 1) * n as u64 / columns as u64) as usize;
        let mut span: Option<Span> = None;
        for v in samples.by_ref().take(hi - lo) {
            if v.is_finite() {
                span = Some(span.map_or(Span::point(v), |s| s.include(v)));
            }
        }
        if let Some(s) = span {
            total = Some(total.map_or(s, |t| t.union(s)));
        }
        out.push(span);
        lo = hi;
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(parts: [&[f32]; 2], columns: usize, expected: &[Option<(f32, f32)>]) {
        let mut out = Vec::new();
        min_max_columns(parts, columns, &mut out);
        let got: Vec<_> = out.iter().map(|s| s.map(|s| (s.min, s.max))).collect();
        assert_eq!(got, expected);
    }

    #[test]
    fn each_column_keeps_its_extremes() {
        check(
            [&[1.0, 5.0, -2.0, 0.0, 3.0, 3.0], &[]],
            3,
            &[Some((1.0, 5.0)), Some((-2.0, 0.0)), Some((3.0, 3.0))],
        );
    }

    #[test]
    fn the_two_halves_of_a_ring_read_as_one_sequence() {
        check(
            [&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]],
            2,
            &[Some((1.0, 3.0)), Some((4.0, 6.0))],
        );
        check(
            [&[1.0], &[9.0, 2.0, 3.0]],
            2,
            &[Some((1.0, 9.0)), Some((2.0, 3.0))],
        );
    }

    #[test]
    fn uneven_splits_cover_every_sample_once() {
        // 7 samples on 3 columns: runs of 2, 2, 3.
        check(
            [&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &[]],
            3,
            &[Some((0.0, 1.0)), Some((2.0, 3.0)), Some((4.0, 6.0))],
        );
    }

    #[test]
    fn a_single_spike_survives_heavy_decimation() {
        let mut samples = vec![0.0f32; 10_000];
        samples[4_321] = 42.0;
        let mut out = Vec::new();
        let total = min_max_columns([&samples, &[]], 1_000, &mut out).unwrap();
        assert_eq!(total.max, 42.0);
        assert_eq!(out.len(), 1_000);
        assert_eq!(
            out[432],
            Some(Span {
                min: 0.0,
                max: 42.0
            })
        );
        assert_eq!(out.iter().filter(|s| s.unwrap().max > 0.0).count(), 1);
    }

    #[test]
    fn missing_samples_are_skipped_and_empty_columns_are_gaps() {
        let nan = f32::NAN;
        check(
            [&[nan, nan, nan, 2.0, nan, -1.0], &[]],
            3,
            &[None, Some((2.0, 2.0)), Some((-1.0, -1.0))],
        );
        // More columns than samples: some columns are empty.
        check(
            [&[1.0, 2.0], &[]],
            4,
            &[None, Some((1.0, 1.0)), None, Some((2.0, 2.0))],
        );
    }

    #[test]
    fn nothing_to_decimate_gives_nothing() {
        check([&[], &[]], 5, &[]);
        check([&[1.0], &[]], 0, &[]);
        let mut out = vec![None];
        assert_eq!(min_max_columns([&[f32::NAN], &[]], 1, &mut out), None);
        assert_eq!(out, [None]);
    }
}
