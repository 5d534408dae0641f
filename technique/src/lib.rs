//! Technique feedback: how well the trainee performed the exam maneuver, measured from the
//! trial's full-rate trace ([`TraceColumns`]) and its condition — never from the name of the
//! maneuver a virtual trainee ran, so the same code grades a person on hardware.
//!
//! One implementation, used by the gateway (the `simulate` summary and the `TrialRecord` the
//! link sends) and by the server (recomputed when a trial is stored). Thresholds come from the
//! seed (section beside each); [`Thresholds::SEED`] holds them, and a caller may pass others.
//!
//! - Ankle clonus (ch. 2, table 2.1): peak dorsiflexion velocity against 200 °/s; how long the
//!   applied dorsiflexion torque stayed above 3 Nm; which of the 8 plantar FSRs the hand
//!   touched; foot inversion (must be neutral or everted within 2°).
//! - Achilles tendon tap (ch. 3.3): ankle angle at the tap against the 0–10° DF window,
//!   filtered (4th-order Butterworth, 20 Hz) peak tap force against 13 N, and whether the
//!   hammer landed on the 2 cm × 1 cm sweet spot.
//! - Arm stretch (ch. 4, Park model phase 1 and the 1 s passive-stretch protocol of 4.2D):
//!   mean stretch speed against 60 °/s, range of motion covered, stretch duration against
//!   about 1 s, and direction (extension tests the biceps, flexion the triceps).

#![forbid(unsafe_code)]

mod outcome;

pub use outcome::{BeatCounter, Outcome, OutcomeRules, outcome};

use dsp::Butterworth4;
use protocol::{ConditionId, TechniqueMetric, TraceColumns};

/// Why a trace cannot be graded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TechniqueError {
    #[error("trace column `{column}` has {found} samples, `tick` has {expected}")]
    ColumnLength {
        column: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("trace ticks are not strictly increasing at sample {0}")]
    TicksNotIncreasing(usize),
}

/// Every threshold the feedback compares against. Angles follow the seed's convention:
/// dorsiflexion and inversion negative, elbow 45° flexed to 150° extended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    /// Table 2.1: clonus needs a dorsiflexion faster than this.
    pub clonus_velocity_dps: f64,
    /// Dorsiflexion torque that sustains clonus: table 2.1's 3 Nm for the seed (Day 1); a
    /// trial's own set's `clonus.sustain_torque_nm` under [`Thresholds::for_trial`].
    pub clonus_torque_nm: f64,
    /// How long the torque must stay above [`Self::clonus_torque_nm`]: five beats (the seed's
    /// sustained-clonus definition) at the 5 Hz low end of the clinical 5–8 Hz. **[choice]**
    pub clonus_hold_s: f64,
    /// Low-pass time constant applied to the torque before the hold is timed, so the
    /// oscillation of clonus itself does not break the hold (about one 6 Hz beat). **[choice]**
    pub clonus_torque_smoothing_s: f64,
    /// Ch. 2: the foot must not be inverted beyond this tolerance (models.md **[choice: 2°]**).
    pub inversion_tolerance_deg: f64,
    /// Ch. 3.3: a valid tap lands with the ankle in `[min, max]` (0–10° DF).
    pub tap_angle_min_deg: f64,
    pub tap_angle_max_deg: f64,
    /// Ch. 3.3: filtered peak tap force a valid tap exceeds.
    pub tap_force_n: f64,
    /// Ch. 3.3: the load-cell low-pass (4th-order Butterworth).
    pub tap_filter_hz: f64,
    /// Filtered force above which a tap is taken to have happened at all. **[choice]**
    pub tap_detect_n: f64,
    /// Ch. 3.3: the sweet spot, 2 cm along the tendon by 1 cm across.
    pub sweet_spot_length_mm: f64,
    pub sweet_spot_width_mm: f64,
    /// Park model phase 1 (models.md §3): a catch happens only above this mean stretch speed.
    pub stretch_velocity_dps: f64,
    /// Protocol of seed 4.2D: a passive stretch through the ROM within about 1 s.
    pub stretch_duration_s: f64,
    /// Durations within this fraction of [`Self::stretch_duration_s`] count as "about 1 s".
    /// **[choice: ±50 %]**
    pub stretch_duration_tolerance: f64,
    /// The elbow ROM (45°–150°) and the share of it a stretch should cover. **[choice: 75 %,
    /// so that MAS 4's bumper at 130° still passes]**
    pub arm_rom_deg: f64,
    pub stretch_range_fraction: f64,
    /// Speed below which the limb counts as still (stroke boundaries). **[choice]**
    pub moving_dps: f64,
    /// Strokes shorter than this are hand tremor, not a stretch. **[choice]**
    pub min_stroke_deg: f64,
}

impl Thresholds {
    /// The seed's values.
    pub const SEED: Thresholds = Thresholds {
        clonus_velocity_dps: 200.0,
        clonus_torque_nm: 3.0,
        clonus_hold_s: 1.0,
        clonus_torque_smoothing_s: 0.15,
        inversion_tolerance_deg: 2.0,
        tap_angle_min_deg: -10.0,
        tap_angle_max_deg: 0.0,
        tap_force_n: 13.0,
        tap_filter_hz: 20.0,
        tap_detect_n: 2.0,
        sweet_spot_length_mm: 20.0,
        sweet_spot_width_mm: 10.0,
        stretch_velocity_dps: 60.0,
        stretch_duration_s: 1.0,
        stretch_duration_tolerance: 0.5,
        arm_rom_deg: 105.0,
        stretch_range_fraction: 0.75,
        moving_dps: 10.0,
        min_stroke_deg: 5.0,
    };
}

/// The parameter-set fields a trial's own thresholds come from, by their dotted name in the
/// set (and in a trial's jitter map): table 2.1's trigger speed and sustaining torque, the
/// foot-inversion tolerance, the level's tap threshold (ch. 3.3, one per DTR 2–4) and the
/// spasticity catch's speed gate vL (4.4).
pub const TRIAL_PARAMS: [&str; 5] = [
    "clonus.trigger_velocity_dps",
    "clonus.sustain_torque_nm",
    "clonus.inversion_tolerance_deg",
    "dtr.tap_threshold_n",
    "spasticity.velocity_gate_dps",
];

impl Thresholds {
    /// The thresholds a trial was run with: [`Thresholds::SEED`] with each of
    /// [`TRIAL_PARAMS`] that `param` knows replaced by the trial's own value, times the factor
    /// `jitter` drew for it (1 where it drew none). `param(name, level)` reads the set;
    /// `level` is the index into a per-level list (DTR 2–4 → 0–2), `None` for a scalar. A
    /// value that is not finite and positive (a corrupt set) leaves the seed's threshold.
    /// Day 2's sustaining torque is 2 Nm, not table 2.1's 3 Nm: the trial is graded against
    /// what it rendered, not against Day 1's.
    pub fn for_trial(
        condition: ConditionId,
        param: impl Fn(&str, Option<usize>) -> Option<f64>,
        jitter: impl Fn(&str) -> Option<f64>,
    ) -> Thresholds {
        let mut t = Thresholds::SEED;
        let level = match condition {
            ConditionId::Dtr(l) => Some(usize::from(l.clamp(2, 4) - 2)),
            _ => None,
        };
        for name in TRIAL_PARAMS {
            let idx = if name == "dtr.tap_threshold_n" {
                level
            } else {
                None
            };
            if name == "dtr.tap_threshold_n" && idx.is_none() {
                continue;
            }
            let Some(v) = param(name, idx) else { continue };
            let f = jitter(name)
                .filter(|f| f.is_finite() && *f > 0.0)
                .unwrap_or(1.0);
            let v = v * f;
            let floor_ok = v > 0.0 || (name == "clonus.inversion_tolerance_deg" && v == 0.0);
            if !(v.is_finite() && floor_ok) {
                continue;
            }
            match name {
                "clonus.trigger_velocity_dps" => t.clonus_velocity_dps = v,
                "clonus.sustain_torque_nm" => t.clonus_torque_nm = v,
                "clonus.inversion_tolerance_deg" => t.inversion_tolerance_deg = v,
                "dtr.tap_threshold_n" => t.tap_force_n = v,
                _ => t.stretch_velocity_dps = v,
            }
        }
        t
    }
}

impl Default for Thresholds {
    fn default() -> Self {
        Self::SEED
    }
}

/// Metric names, stable for clients and the server's store.
pub mod names {
    pub const PEAK_DORSIFLEXION_VELOCITY: &str = "peak_dorsiflexion_velocity_dps";
    pub const TORQUE_HOLD: &str = "torque_above_threshold_s";
    pub const HAND_PLACEMENT: &str = "plantar_sensors_touched";
    pub const FOOT_INVERSION: &str = "foot_inversion_deg";
    pub const TAP_ANGLE: &str = "ankle_angle_at_tap_deg";
    pub const TAP_FORCE: &str = "peak_tap_force_n";
    pub const TAP_SPOT: &str = "tap_sweet_spot_offset_mm";
    pub const STRETCH_VELOCITY: &str = "stretch_velocity_dps";
    pub const STRETCH_RANGE: &str = "stretch_range_deg";
    pub const STRETCH_DURATION: &str = "stretch_duration_s";
    pub const STRETCH_DIRECTION: &str = "stretch_direction";
}

/// The technique feedback of one trial. Optional columns a trace lacks (an older gateway's)
/// just leave their metrics out; an inconsistent trace is an error.
pub fn evaluate(
    trace: &TraceColumns,
    condition: ConditionId,
    t: &Thresholds,
) -> Result<Vec<TechniqueMetric>, TechniqueError> {
    check_shape(trace)?;
    Ok(match condition {
        ConditionId::Clonus => clonus(trace, t),
        ConditionId::Dtr(_) => tap(trace, t),
        _ => stretch(trace, condition, t),
    })
}

fn check_shape(c: &TraceColumns) -> Result<(), TechniqueError> {
    check_columns(
        c,
        &[
            ("angle_deg", c.angle_deg.len()),
            ("velocity_dps", c.velocity_dps.len()),
            ("torque_estimated_nm", c.torque_estimated_nm.len()),
        ],
    )
}

/// Every `required` column has one value per tick, so does every optional column that is
/// there at all, and the ticks increase.
fn check_columns(
    c: &TraceColumns,
    required: &[(&'static str, usize)],
) -> Result<(), TechniqueError> {
    let n = c.tick.len();
    let optional = [
        ("fsr_contact_mask", c.fsr_contact_mask.len()),
        ("inversion_deg", c.inversion_deg.len()),
        ("tap_force_n", c.tap_force_n.len()),
        ("tap_along_mm", c.tap_along_mm.len()),
        ("tap_across_mm", c.tap_across_mm.len()),
    ];
    for (column, found) in required
        .iter()
        .copied()
        .chain(optional.into_iter().filter(|(_, len)| *len != 0))
    {
        if found != n {
            return Err(TechniqueError::ColumnLength {
                column,
                expected: n,
                found,
            });
        }
    }
    if let Some(i) = c.tick.windows(2).position(|w| w[1] <= w[0]) {
        return Err(TechniqueError::TicksNotIncreasing(i + 1));
    }
    Ok(())
}

fn metric(
    name: &str,
    value: f64,
    threshold: f64,
    unit: &str,
    ok: bool,
    hint: String,
) -> TechniqueMetric {
    TechniqueMetric {
        metric: name.to_owned(),
        value,
        threshold,
        unit: unit.to_owned(),
        ok,
        hint,
    }
}

/// Seconds between two samples (ticks are milliseconds).
fn span_s(c: &TraceColumns, from: usize, to: usize) -> f64 {
    c.tick[to].saturating_sub(c.tick[from]) as f64 * 1e-3
}

fn finite(x: f32) -> Option<f64> {
    let x = f64::from(x);
    x.is_finite().then_some(x)
}

/// Clinical wording of an ankle angle (negative = dorsiflexion).
fn ankle_words(angle_deg: f64) -> String {
    if angle_deg < 0.0 {
        format!("{:.1}° dorsiflexion", -angle_deg)
    } else if angle_deg > 0.0 {
        format!("{angle_deg:.1}° plantarflexion")
    } else {
        "neutral".to_owned()
    }
}

fn clonus(c: &TraceColumns, t: &Thresholds) -> Vec<TechniqueMetric> {
    let mut out = Vec::with_capacity(4);

    // Table 2.1: dorsiflexion is negative velocity.
    let peak_df_dps = c
        .velocity_dps
        .iter()
        .filter_map(|&v| finite(v))
        .map(|v| -v)
        .fold(0.0, f64::max);
    let ok = peak_df_dps > t.clonus_velocity_dps;
    out.push(metric(
        names::PEAK_DORSIFLEXION_VELOCITY,
        peak_df_dps,
        t.clonus_velocity_dps,
        "deg/s",
        ok,
        if ok {
            format!(
                "good speed: you dorsiflexed at {peak_df_dps:.0} °/s, above the {:.0} °/s that triggers clonus",
                t.clonus_velocity_dps
            )
        } else {
            format!(
                "dorsiflex faster: you reached {peak_df_dps:.0} °/s, the reflex needs more than {:.0} °/s",
                t.clonus_velocity_dps
            )
        },
    ));

    // Table 2.1: the trainee's dorsiflexion torque (positive interaction torque) must stay above
    // the threshold to sustain clonus. It is smoothed first: clonus itself makes it oscillate.
    let mut smooth = None::<f64>;
    let (mut longest_s, mut run_start) = (0.0_f64, None::<usize>);
    for i in 0..c.len() {
        let Some(x) = finite(c.torque_estimated_nm[i]) else {
            run_start = None;
            continue;
        };
        let y = match smooth {
            None => x,
            Some(y) => {
                let dt = span_s(c, i - 1, i);
                let alpha = dt / (t.clonus_torque_smoothing_s + dt);
                y + alpha * (x - y)
            }
        };
        smooth = Some(y);
        if y > t.clonus_torque_nm {
            let start = *run_start.get_or_insert(i);
            longest_s = longest_s.max(span_s(c, start, i) + 1e-3);
        } else {
            run_start = None;
        }
    }
    let ok = longest_s >= t.clonus_hold_s;
    out.push(metric(
        names::TORQUE_HOLD,
        longest_s,
        t.clonus_hold_s,
        "s",
        ok,
        if ok {
            format!(
                "good hold: you kept more than {:.0} Nm of dorsiflexion torque for {longest_s:.1} s",
                t.clonus_torque_nm
            )
        } else {
            format!(
                "keep pushing after the stroke: your dorsiflexion torque stayed above {:.0} Nm for only {longest_s:.2} s; hold it for at least {:.1} s to sustain clonus",
                t.clonus_torque_nm, t.clonus_hold_s
            )
        },
    ));

    // Ch. 2: the hand on the plantar metatarsal FSRs.
    if !c.fsr_contact_mask.is_empty() {
        let touched = c.fsr_contact_mask.iter().fold(0u8, |m, &x| m | x);
        let list: Vec<String> = (0..8)
            .filter(|i| touched & (1 << i) != 0)
            .map(|i| (i + 1).to_string())
            .collect();
        let n = list.len();
        let ok = n >= 1;
        out.push(metric(
            names::HAND_PLACEMENT,
            n as f64,
            1.0,
            "sensors",
            ok,
            if ok {
                format!(
                    "hand placement good: plantar sensor{} {} touched",
                    if n == 1 { "" } else { "s" },
                    list.join(", ")
                )
            } else {
                "put your hand on the ball of the foot: none of the 8 plantar sensors was touched"
                    .to_owned()
            },
        ));
    }

    // Ch. 2: the foot neutral or everted (inversion negative).
    if !c.inversion_deg.is_empty() {
        let most_inverted = c
            .inversion_deg
            .iter()
            .filter_map(|&x| finite(x))
            .fold(f64::INFINITY, f64::min);
        let most_inverted = if most_inverted.is_finite() {
            most_inverted
        } else {
            0.0
        };
        let ok = most_inverted >= -t.inversion_tolerance_deg;
        out.push(metric(
            names::FOOT_INVERSION,
            most_inverted,
            -t.inversion_tolerance_deg,
            "deg",
            ok,
            if ok {
                "foot position good: neutral or everted".to_owned()
            } else {
                format!(
                    "keep the foot neutral or slightly everted: it was inverted by {:.1}°, clonus needs less than {:.0}°",
                    -most_inverted, t.inversion_tolerance_deg
                )
            },
        ));
    }
    out
}

fn tap(c: &TraceColumns, t: &Thresholds) -> Vec<TechniqueMetric> {
    let mut out = Vec::with_capacity(3);
    if c.tap_force_n.is_empty() || c.is_empty() {
        return out;
    }
    // The seed filters the load cell in real time at 1 kHz; a gap is bridged by the filter.
    let mut filter = Butterworth4::new(t.tap_filter_hz, 1e-3);
    let (mut peak_n, mut peak_i) = (0.0_f64, 0usize);
    for (i, &f) in c.tap_force_n.iter().enumerate() {
        let y = filter.step(finite(f).unwrap_or(0.0));
        if y > peak_n {
            (peak_n, peak_i) = (y, i);
        }
    }
    if peak_n < t.tap_detect_n {
        out.push(metric(
            names::TAP_FORCE,
            peak_n,
            t.tap_force_n,
            "N",
            false,
            format!(
                "no tap was detected: strike the Achilles tendon briskly, more than {:.0} N",
                t.tap_force_n
            ),
        ));
        return out;
    }
    // The moment of the tap: the raw impact's peak, shortly before the filtered one.
    let window = peak_i.saturating_sub(100)..=peak_i;
    let onset = window
        .clone()
        .zip(c.tap_force_n[window].iter())
        .fold((peak_i, f64::MIN), |best, (i, &f)| match finite(f) {
            Some(f) if f > best.1 => (i, f),
            _ => best,
        })
        .0;
    let angle = finite(c.angle_deg[onset]).unwrap_or(f64::NAN);
    let (lo, hi) = (t.tap_angle_min_deg, t.tap_angle_max_deg);
    let ok = (lo..=hi).contains(&angle);
    let nearest = if (angle - lo).abs() < (angle - hi).abs() {
        lo
    } else {
        hi
    };
    out.push(metric(
        names::TAP_ANGLE,
        angle,
        nearest,
        "deg",
        ok,
        if ok {
            format!(
                "ankle position good: {} at the tap",
                ankle_words(angle)
            )
        } else if angle > hi {
            format!(
                "dorsiflex the foot a little before tapping: the ankle was at {}, tap between neutral and {:.0}° dorsiflexion",
                ankle_words(angle),
                -lo
            )
        } else if angle < lo {
            format!(
                "relax the dorsiflexion before tapping: the ankle was at {}, tap between neutral and {:.0}° dorsiflexion",
                ankle_words(angle),
                -lo
            )
        } else {
            "the ankle angle at the tap was not measured".to_owned()
        },
    ));

    let ok = peak_n > t.tap_force_n;
    out.push(metric(
        names::TAP_FORCE,
        peak_n,
        t.tap_force_n,
        "N",
        ok,
        if ok {
            format!("tap force good: {peak_n:.1} N")
        } else {
            format!(
                "tap more firmly: the filtered peak was {peak_n:.1} N, a reflex needs more than {:.0} N",
                t.tap_force_n
            )
        },
    ));

    if !c.tap_along_mm.is_empty() && !c.tap_across_mm.is_empty() {
        let along = finite(c.tap_along_mm[onset]).unwrap_or(f64::NAN);
        let across = finite(c.tap_across_mm[onset]).unwrap_or(f64::NAN);
        let offset_mm = along.hypot(across);
        let ok = along.abs() <= t.sweet_spot_length_mm / 2.0
            && across.abs() <= t.sweet_spot_width_mm / 2.0;
        out.push(metric(
            names::TAP_SPOT,
            offset_mm,
            t.sweet_spot_width_mm / 2.0,
            "mm",
            ok,
            if ok {
                "on the sweet spot".to_owned()
            } else {
                format!(
                    "aim for the tendon's sweet spot: the hammer landed {along:.0} mm along and {across:.0} mm across from its centre; the spot is {:.0} cm × {:.0} cm",
                    t.sweet_spot_length_mm / 10.0,
                    t.sweet_spot_width_mm / 10.0
                )
            },
        ));
    }
    out
}

/// One movement in one direction: from the first moving sample to the extreme angle before
/// the limb turns back.
#[derive(Debug, Clone, Copy)]
struct Stroke {
    /// +1 extension (angle increasing), −1 flexion.
    direction: f64,
    start: usize,
    end: usize,
    range_deg: f64,
}

fn strokes(c: &TraceColumns, t: &Thresholds) -> Vec<Stroke> {
    let mut out = vec![];
    let n = c.len();
    let mut i = 0;
    while i < n {
        let v = finite(c.velocity_dps[i]).unwrap_or(0.0);
        if v.abs() <= t.moving_dps || finite(c.angle_deg[i]).is_none() {
            i += 1;
            continue;
        }
        let direction = v.signum();
        let start = i;
        // Follow the stroke until the limb moves back the other way.
        let mut j = i;
        let mut end = i;
        let mut extreme = f64::from(c.angle_deg[i]);
        while j < n {
            let vj = finite(c.velocity_dps[j]).unwrap_or(0.0);
            if vj * direction < -t.moving_dps {
                break;
            }
            if let Some(a) = finite(c.angle_deg[j])
                && (a - extreme) * direction > 0.0
            {
                extreme = a;
                end = j;
            }
            j += 1;
        }
        let range_deg = (extreme - f64::from(c.angle_deg[start])) * direction;
        if range_deg >= t.min_stroke_deg && end > start {
            out.push(Stroke {
                direction,
                start,
                end,
                range_deg,
            });
        }
        i = j.max(i + 1);
    }
    out
}

fn stretch(c: &TraceColumns, condition: ConditionId, t: &Thresholds) -> Vec<TechniqueMetric> {
    let mut out = Vec::with_capacity(4);
    // Models.md §3: biceps spasticity is felt on extension, triceps spasticity on flexion.
    let (wanted, muscle) = match condition {
        ConditionId::SpBiceps(_) => (1.0, Some("biceps")),
        ConditionId::SpTriceps(_) => (-1.0, Some("triceps")),
        _ => (0.0, None),
    };
    let all = strokes(c, t);
    let chosen = if wanted == 0.0 {
        all.first().copied()
    } else {
        all.iter().copied().find(|s| s.direction == wanted)
    };
    let word = |d: f64| if d > 0.0 { "extension" } else { "flexion" };
    let tests = |d: f64| if d > 0.0 { "biceps" } else { "triceps" };

    let Some(s) = chosen else {
        let hint = match (muscle, all.first()) {
            (Some(m), Some(first)) => format!(
                "stretch into {}: {m} spasticity shows on {}, you only moved into {}",
                word(wanted),
                word(wanted),
                word(first.direction)
            ),
            (Some(m), None) => format!(
                "no stretch was detected: move the forearm briskly into {} to test the {m}",
                word(wanted)
            ),
            (None, _) => "no stretch was detected: move the forearm through its range in about 1 s"
                .to_owned(),
        };
        out.push(metric(
            names::STRETCH_DIRECTION,
            0.0,
            wanted,
            "sign",
            false,
            hint,
        ));
        return out;
    };

    let duration_s = span_s(c, s.start, s.end);
    let speed_dps = if duration_s > 0.0 {
        s.range_deg / duration_s
    } else {
        0.0
    };
    let ok = speed_dps >= t.stretch_velocity_dps;
    out.push(metric(
        names::STRETCH_VELOCITY,
        speed_dps,
        t.stretch_velocity_dps,
        "deg/s",
        ok,
        if ok {
            format!("stretch speed good: {speed_dps:.0} °/s on average")
        } else {
            format!(
                "stretch faster: you averaged {speed_dps:.0} °/s, a spastic catch only shows above {:.0} °/s",
                t.stretch_velocity_dps
            )
        },
    ));

    let range_needed = t.arm_rom_deg * t.stretch_range_fraction;
    let ok = s.range_deg >= range_needed;
    out.push(metric(
        names::STRETCH_RANGE,
        s.range_deg,
        range_needed,
        "deg",
        ok,
        if ok {
            format!("range good: you covered {:.0}° of the elbow's range", s.range_deg)
        } else {
            format!(
                "move through the whole range: you covered {:.0}°, go through at least {range_needed:.0}° of the {:.0}° ROM",
                s.range_deg, t.arm_rom_deg
            )
        },
    ));

    let (lo, hi) = (
        t.stretch_duration_s * (1.0 - t.stretch_duration_tolerance),
        t.stretch_duration_s * (1.0 + t.stretch_duration_tolerance),
    );
    let ok = (lo..=hi).contains(&duration_s);
    out.push(metric(
        names::STRETCH_DURATION,
        duration_s,
        t.stretch_duration_s,
        "s",
        ok,
        if ok {
            format!("timing good: the stretch took {duration_s:.2} s")
        } else if duration_s > hi {
            format!(
                "stretch in one brisk movement: it took {duration_s:.1} s, aim for about {:.0} s",
                t.stretch_duration_s
            )
        } else {
            format!(
                "slow down a little: the stretch took {duration_s:.2} s, aim for about {:.0} s",
                t.stretch_duration_s
            )
        },
    ));

    let ok = wanted == 0.0 || s.direction == wanted;
    out.push(metric(
        names::STRETCH_DIRECTION,
        s.direction,
        wanted,
        "sign",
        ok,
        format!(
            "you stretched into {}, which tests the {}",
            word(s.direction),
            tests(s.direction)
        ),
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::SCHEMA_VERSION;

    /// A trace from per-sample closures, 1 kHz from tick 0.
    fn trace(n: usize, angle: impl Fn(f64) -> f64, velocity: impl Fn(f64) -> f64) -> TraceColumns {
        let ts: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        TraceColumns {
            v: SCHEMA_VERSION,
            tick: (0..n as u64).collect(),
            angle_deg: ts.iter().map(|&t| angle(t) as f32).collect(),
            velocity_dps: ts.iter().map(|&t| velocity(t) as f32).collect(),
            torque_desired_nm: vec![0.0; n],
            torque_user_nm: vec![0.0; n],
            torque_estimated_nm: vec![0.0; n],
            motor_current_a: vec![0.0; n],
            phase: vec![0; n],
            ..Default::default()
        }
    }

    fn find<'a>(m: &'a [TechniqueMetric], name: &str) -> &'a TechniqueMetric {
        m.iter()
            .find(|x| x.metric == name)
            .unwrap_or_else(|| panic!("no {name} in {m:?}"))
    }

    #[test]
    fn inconsistent_columns_are_an_error_not_a_panic() {
        let mut c = trace(100, |_| 0.0, |_| 0.0);
        c.velocity_dps.pop();
        assert!(matches!(
            evaluate(&c, ConditionId::Clonus, &Thresholds::SEED),
            Err(TechniqueError::ColumnLength {
                column: "velocity_dps",
                ..
            })
        ));
        let mut c = trace(10, |_| 0.0, |_| 0.0);
        c.tick[5] = 2;
        assert_eq!(
            evaluate(&c, ConditionId::Healthy, &Thresholds::SEED),
            Err(TechniqueError::TicksNotIncreasing(5))
        );
        let empty = TraceColumns::default();
        for cond in [
            ConditionId::Clonus,
            ConditionId::Dtr(2),
            ConditionId::Healthy,
        ] {
            assert!(evaluate(&empty, cond, &Thresholds::SEED).is_ok());
        }
    }

    /// A Day-2 set sustains clonus at 2 Nm (models.md §1): 2.5 Nm held for 1.5 s is enough
    /// against the trial's own thresholds, not against Day 1's 3 Nm; a jitter factor drawn
    /// for the sustaining torque moves the threshold with it.
    #[test]
    fn a_trial_is_graded_against_its_own_set_and_jitter() {
        let mut c = trace(3000, |_| 0.0, |_| 0.0);
        for i in 0..3000 {
            c.torque_estimated_nm[i] = if (300..1800).contains(&i) { 2.5 } else { 0.0 };
        }
        let day2 = |name: &str, level: Option<usize>| match (name, level) {
            ("clonus.sustain_torque_nm", None) => Some(2.0),
            ("clonus.trigger_velocity_dps", None) => Some(200.0),
            ("dtr.tap_threshold_n", Some(2)) => Some(13.0),
            ("dtr.tap_threshold_n", Some(_)) => Some(20.0),
            _ => None,
        };
        let t = Thresholds::for_trial(ConditionId::Clonus, day2, |_| None);
        assert_eq!(t.clonus_torque_nm, 2.0);
        assert!(
            find(
                &evaluate(&c, ConditionId::Clonus, &t).unwrap(),
                names::TORQUE_HOLD
            )
            .ok
        );
        assert!(
            !find(
                &evaluate(&c, ConditionId::Clonus, &Thresholds::SEED).unwrap(),
                names::TORQUE_HOLD
            )
            .ok
        );
        // Jittered up by 30 % the threshold is 2.6 Nm: 2.5 Nm no longer holds.
        let up = |n: &str| (n == "clonus.sustain_torque_nm").then_some(1.3);
        let t = Thresholds::for_trial(ConditionId::Clonus, day2, up);
        assert!((t.clonus_torque_nm - 2.6).abs() < 1e-12);
        assert!(
            !find(
                &evaluate(&c, ConditionId::Clonus, &t).unwrap(),
                names::TORQUE_HOLD
            )
            .ok
        );
        // The tap threshold is the level's; a corrupt value leaves the seed's.
        assert_eq!(
            Thresholds::for_trial(ConditionId::Dtr(2), day2, |_| None).tap_force_n,
            20.0
        );
        assert_eq!(
            Thresholds::for_trial(ConditionId::Dtr(4), day2, |_| None).tap_force_n,
            13.0
        );
        let bad = |_: &str, _: Option<usize>| Some(f64::NAN);
        assert_eq!(
            Thresholds::for_trial(ConditionId::Clonus, bad, |_| None),
            Thresholds::SEED
        );
    }

    #[test]
    fn the_torque_hold_is_the_longest_run_above_threshold() {
        let mut c = trace(3000, |_| 0.0, |_| 0.0);
        // 0.5 s above, a dip, then 1.2 s above.
        for i in 0..3000 {
            c.torque_estimated_nm[i] = if (100..600).contains(&i) || (1000..2200).contains(&i) {
                5.0
            } else {
                0.0
            };
        }
        let m = evaluate(&c, ConditionId::Clonus, &Thresholds::SEED).unwrap();
        let hold = find(&m, names::TORQUE_HOLD);
        assert!((hold.value - 1.2).abs() < 0.1, "{hold:?}");
        assert!(hold.ok);
    }

    #[test]
    fn a_flexion_stretch_does_not_test_the_biceps() {
        let c = trace(
            1200,
            |t| 150.0 - 105.0 * t.min(1.0),
            |t| if t < 1.0 { -105.0 } else { 0.0 },
        );
        let m = evaluate(&c, ConditionId::SpBiceps(2), &Thresholds::SEED).unwrap();
        let d = find(&m, names::STRETCH_DIRECTION);
        assert!(!d.ok && d.hint.contains("extension"), "{d:?}");
        let m = evaluate(&c, ConditionId::SpTriceps(2), &Thresholds::SEED).unwrap();
        assert!(find(&m, names::STRETCH_DIRECTION).ok);
        assert!(find(&m, names::STRETCH_VELOCITY).ok);
        assert!(find(&m, names::STRETCH_DURATION).ok);
    }

    #[test]
    fn the_tap_filter_has_unit_dc_gain() {
        let mut f = Butterworth4::new(20.0, 1e-3);
        let mut y = 0.0;
        for _ in 0..2000 {
            y = f.step(1.0);
        }
        assert!((y - 1.0).abs() < 1e-6);
    }
}
