//! Putting streams recorded on different clocks onto one time base.
//!
//! **[choice]** Every stream records the rig's shared trigger line in its `sync` column (the
//! PVRM raises it at the start and at the end of each trial; the wireless sEMG receiver
//! records it on its trigger input). Each edge is placed half-way between the last sample
//! before it and the first after it, and the sEMG clock is mapped onto the F/T sensor's (the
//! reference) by the line `t_ref = a + b·t_stream` through its edges: the offset always, the
//! drift when it is resolvable (see [`clock_map`]). The PVRM's own streams share its clock;
//! their edges are only checked against the F/T sensor's (`process.rs`).

/// Why a trial's streams could not be aligned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlignError {
    #[error(
        "{file} has {found} sync edges, {reference} has {expected}: the trigger line was not recorded alike"
    )]
    EdgeCount {
        file: String,
        found: usize,
        reference: String,
        expected: usize,
    },
    #[error("{file}: no sync edge (the trigger line never changed)")]
    NoEdges { file: String },
    #[error(
        "{file}: its clock runs {ppm:.0} ppm off the reference's (more than 1000 ppm is no clock drift)"
    )]
    Drift { file: String, ppm: f64 },
    #[error(
        "{file}: its sync edges lie {offset_ms:.1} ms from the F/T sensor's: the PVRM's streams must share one clock"
    )]
    RigClock { file: String, offset_ms: f64 },
    #[error("the streams do not overlap in time after alignment")]
    NoOverlap,
}

/// A linear clock map `t_ref = offset_s + scale · t`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ClockMap {
    pub offset_s: f64,
    pub scale: f64,
}

impl ClockMap {
    pub const IDENTITY: ClockMap = ClockMap {
        offset_s: 0.0,
        scale: 1.0,
    };
    pub fn apply(&self, t: f64) -> f64 {
        self.offset_s + self.scale * t
    }
    /// The drift in parts per million.
    pub fn drift_ppm(&self) -> f64 {
        (self.scale - 1.0) * 1e6
    }
}

/// **[choice]** The sync line is high above 0.5 (it is recorded as 0/1).
pub fn sync_edges(t_s: &[f64], sync: &[f64]) -> Vec<f64> {
    let high = |v: f64| v > 0.5;
    t_s.windows(2)
        .zip(sync.windows(2))
        .filter(|(_, s)| high(s[0]) != high(s[1]))
        .map(|(t, _)| 0.5 * (t[0] + t[1]))
        .collect()
}

/// The map that takes `edges` (a stream's clock, sampled every `period_s`) onto
/// `reference_edges` (sampled every `reference_period_s`).
///
/// **[choice]** An edge is only known to within its stream's sample period, so over one
/// trial (a few seconds) a fitted drift is mostly quantisation: 10 ms over 5 s reads as
/// 2000 ppm, while a real crystal drifts 10–100 ppm (0.05–0.5 ms over a trial). The drift is
/// therefore applied only when it exceeds three times what quantisation alone could fake
/// (`1e6 · period / span`); otherwise the map is the mean offset of the edges, which keeps
/// the error within half a sample period of the coarser stream.
pub fn clock_map(
    file: &str,
    edges: &[f64],
    period_s: f64,
    reference: &str,
    reference_edges: &[f64],
    reference_period_s: f64,
) -> Result<ClockMap, AlignError> {
    if edges.is_empty() {
        return Err(AlignError::NoEdges {
            file: file.to_string(),
        });
    }
    if edges.len() != reference_edges.len() {
        return Err(AlignError::EdgeCount {
            file: file.to_string(),
            found: edges.len(),
            reference: reference.to_string(),
            expected: reference_edges.len(),
        });
    }
    let n = edges.len() as f64;
    let offset_only = ClockMap {
        offset_s: reference_edges
            .iter()
            .zip(edges)
            .map(|(r, e)| r - e)
            .sum::<f64>()
            / n,
        scale: 1.0,
    };
    let span = edges[edges.len() - 1] - edges[0];
    if edges.len() < 2 || span <= 0.0 {
        return Ok(offset_only);
    }
    let mx = edges.iter().sum::<f64>() / n;
    let my = reference_edges.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (x, y) in edges.iter().zip(reference_edges) {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
    }
    let fitted = ClockMap {
        offset_s: my - sxy / sxx * mx,
        scale: sxy / sxx,
    };
    let resolution_ppm = 1e6 * period_s.max(reference_period_s) / span;
    if fitted.drift_ppm().abs() <= 3.0 * resolution_ppm {
        return Ok(offset_only);
    }
    if fitted.drift_ppm().abs() > 1000.0 {
        return Err(AlignError::Drift {
            file: file.to_string(),
            ppm: fitted.drift_ppm(),
        });
    }
    Ok(fitted)
}

/// Linear interpolation of `(xs, ys)` at `at` (both increasing); clamps beyond the ends.
pub fn interpolate(xs: &[f64], ys: &[f64], at: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(at.len());
    let mut k = 0usize;
    let n = xs.len();
    for &x in at {
        if n == 0 {
            out.push(f64::NAN);
            continue;
        }
        while k + 1 < n && xs[k + 1] < x {
            k += 1;
        }
        if x <= xs[0] {
            out.push(ys[0]);
        } else if k + 1 >= n {
            out.push(ys[n - 1]);
        } else {
            let u = (x - xs[k]) / (xs[k + 1] - xs[k]);
            out.push(ys[k] + u * (ys[k + 1] - ys[k]));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_offset_and_drift_from_edges() {
        // A stream whose clock reads 1.5 s ahead and runs 200 ppm fast.
        // A stream whose clock reads 1.5 s ahead and runs 200 ppm fast, over 100 s: the drift
        // is far above what 1 ms sampling could fake (3 · 10 ppm), so it is applied.
        let truth = [0.3, 0.4, 100.2, 100.3];
        let stream: Vec<f64> = truth.iter().map(|t| 1.5 + t * (1.0 + 200e-6)).collect();
        let m = clock_map("emg.csv", &stream, 1e-3, "ft.csv", &truth, 1e-3).unwrap();
        for (s, t) in stream.iter().zip(truth) {
            assert!((m.apply(*s) - t).abs() < 1e-9);
        }
        assert!((m.drift_ppm() + 200.0).abs() < 0.1, "{}", m.drift_ppm());
        // Over a 5 s trial sampled at 10 ms the same drift is below resolution: offset only.
        let truth = [0.3, 0.4, 5.2, 5.3];
        let stream: Vec<f64> = truth.iter().map(|t| 1.5 + t * (1.0 + 200e-6)).collect();
        let m = clock_map("imu.csv", &stream, 1e-2, "ft.csv", &truth, 2.5e-3).unwrap();
        assert_eq!(m.scale, 1.0);
        assert!((m.apply(stream[0]) - truth[0]).abs() < 1e-3);
        let err = clock_map("emg.csv", &stream[..3], 1e-3, "ft.csv", &truth, 1e-3).unwrap_err();
        assert!(err.to_string().contains("emg.csv has 3 sync edges"));
    }

    #[test]
    fn edges_are_half_way_between_samples() {
        let t = [0.0, 0.01, 0.02, 0.03, 0.04];
        let s = [0.0, 0.0, 1.0, 1.0, 0.0];
        assert_eq!(sync_edges(&t, &s), vec![0.015, 0.035]);
        let y = interpolate(&[0.0, 1.0, 2.0], &[0.0, 10.0, 30.0], &[-1.0, 0.5, 1.5, 3.0]);
        assert_eq!(y, vec![0.0, 5.0, 20.0, 30.0]);
    }
}
