//! A trial's outcome measured from its trace alone: tracking error, peak torque, the clonus
//! state and beats, the tendon reflex after the valid tap, the spasticity catch angle.
//!
//! The gateway measures the same things inside the loop from its models; the server cannot
//! take a device's word for them (a learner's "sustained clonus" is what a curriculum counts),
//! so it recomputes them here from the trace it stores. Every rule follows what the gateway's
//! models do, reading the model's phase column where the model decided (a clonus episode, the
//! reflex window, the catch); `gateway/tests/outcome.rs` holds the two to each other on every
//! condition.

use crate::TechniqueError;
use protocol::{ClonusState, ConditionId, Phase, TraceColumns};

/// The loop period: one trace sample per tick.
const DT_S: f64 = 1e-3;
/// Samples of the reflex window after a valid tap (1.2 s), as the loop keeps.
const REFLEX_WINDOW: usize = 1200;
/// Time constant of the slow torque average a reflex is measured above (the loop's 50 ms).
const BASELINE_TAU_S: f64 = 0.05;

/// The rules an outcome is judged by that belong to the trial's parameter set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutcomeRules {
    /// Beats of one episode that make clonus sustained (seed ch. 2: ≥ 5 consecutive beats).
    pub sustained_beats: u32,
    /// The beat detector's hysteresis on the ankle angle. **[choice]** (`ankle-day1.toml`)
    pub beat_hysteresis_deg: f64,
}

impl OutcomeRules {
    /// The seed's definition, which every built-in ankle set uses.
    pub const SEED: OutcomeRules = OutcomeRules {
        sustained_beats: 5,
        beat_hysteresis_deg: 0.4,
    };
}

impl Default for OutcomeRules {
    fn default() -> Self {
        Self::SEED
    }
}

/// What a trace says happened; `None` where a field does not apply to the condition.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Outcome {
    pub rmse_nm: f64,
    pub max_abs_torque_nm: f64,
    pub clonus_state: Option<ClonusState>,
    pub clonus_beats: Option<u32>,
    pub clonus_frequency_hz: Option<f64>,
    pub reflex_triggered: Option<bool>,
    pub reflex_peak_torque_nm: Option<f64>,
    pub reflex_peak_time_ms: Option<f64>,
    pub reflex_duration_ms: Option<f64>,
    pub catch_angle_deg: Option<f64>,
}

/// Counts oscillation beats from an angle signal with hysteresis: one beat per completed
/// dorsiflexion excursion (a local minimum followed by a rise of more than the hysteresis).
/// The gateway's clonus model counts its beats with this same counter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeatCounter {
    hysteresis_deg: f64,
    seeking_min: bool,
    extreme_deg: f64,
    pub beats: u32,
    first_beat_s: f64,
    last_beat_s: f64,
}

impl BeatCounter {
    pub fn new(hysteresis_deg: f64, angle_deg: f64) -> Self {
        Self {
            hysteresis_deg,
            seeking_min: true,
            extreme_deg: angle_deg,
            beats: 0,
            first_beat_s: 0.0,
            last_beat_s: 0.0,
        }
    }

    /// Feeds one sample; returns true when a beat completes.
    pub fn step(&mut self, t_s: f64, angle_deg: f64) -> bool {
        if self.seeking_min {
            if angle_deg < self.extreme_deg {
                self.extreme_deg = angle_deg;
            } else if angle_deg > self.extreme_deg + self.hysteresis_deg {
                self.seeking_min = false;
                self.extreme_deg = angle_deg;
                if self.beats == 0 {
                    self.first_beat_s = t_s;
                }
                self.beats += 1;
                self.last_beat_s = t_s;
                return true;
            }
        } else if angle_deg > self.extreme_deg {
            self.extreme_deg = angle_deg;
        } else if angle_deg < self.extreme_deg - self.hysteresis_deg {
            self.seeking_min = true;
            self.extreme_deg = angle_deg;
        }
        false
    }

    /// Mean beat frequency, from the first to the last beat.
    pub fn frequency_hz(&self) -> Option<f64> {
        (self.beats >= 2 && self.last_beat_s > self.first_beat_s)
            .then(|| f64::from(self.beats - 1) / (self.last_beat_s - self.first_beat_s))
    }
}

/// The outcome of a trial of `condition` from its trace.
pub fn outcome(
    trace: &TraceColumns,
    condition: ConditionId,
    rules: &OutcomeRules,
) -> Result<Outcome, TechniqueError> {
    crate::check_columns(
        trace,
        &[
            ("angle_deg", trace.angle_deg.len()),
            ("torque_desired_nm", trace.torque_desired_nm.len()),
            ("torque_user_nm", trace.torque_user_nm.len()),
            ("phase", trace.phase.len()),
        ],
    )?;
    let mut o = tracking(trace);
    match condition {
        ConditionId::Clonus => clonus(trace, rules, &mut o),
        ConditionId::Dtr(_) => reflex(trace, &mut o),
        ConditionId::SpBiceps(_) | ConditionId::SpTriceps(_) => {
            o.catch_angle_deg =
                first_of(trace, Phase::Catch).map(|i| f64::from(trace.angle_deg[i]));
        }
        ConditionId::Healthy | ConditionId::LeadPipe(_) | ConditionId::Cogwheel(_) => {}
    }
    Ok(o)
}

/// RMS of desired − felt torque over every sample (a non-finite error adds nothing but still
/// counts, as in the loop), and the largest felt torque.
fn tracking(c: &TraceColumns) -> Outcome {
    let (mut sq, mut max_abs) = (0.0_f64, 0.0_f64);
    for (&d, &u) in c.torque_desired_nm.iter().zip(&c.torque_user_nm) {
        let err = f64::from(d) - f64::from(u);
        if err.is_finite() {
            sq += err * err;
        }
        if u.is_finite() {
            max_abs = max_abs.max(f64::from(u).abs());
        }
    }
    let n = c.tick.len();
    Outcome {
        rmse_nm: if n > 0 { (sq / n as f64).sqrt() } else { 0.0 },
        max_abs_torque_nm: max_abs,
        ..Outcome::default()
    }
}

fn first_of(c: &TraceColumns, phase: Phase) -> Option<usize> {
    c.phase.iter().position(|&p| p == phase.code())
}

/// Clonus episodes are the runs of the model's `clonus` phase. Each starts a beat counter at
/// its first sample's angle and feeds it the rest; the trial's beats and frequency are the
/// best episode's (the later one on a tie), and it is sustained once an episode reaches
/// `rules.sustained_beats`.
fn clonus(c: &TraceColumns, rules: &OutcomeRules, o: &mut Outcome) {
    let code = Phase::Clonus.code();
    let mut state = ClonusState::NoClonus;
    let mut episode: Option<BeatCounter> = None;
    let (mut best_beats, mut best_hz) = (0_u32, None);
    let end_episode = |e: &BeatCounter, best_beats: &mut u32, best_hz: &mut Option<f64>| {
        if e.beats >= *best_beats {
            *best_beats = e.beats;
            *best_hz = e.frequency_hz();
        }
    };
    for i in 0..c.tick.len() {
        let angle_deg = f64::from(c.angle_deg[i]);
        let in_clonus = c.phase[i] == code;
        match (&mut episode, in_clonus) {
            (None, true) => {
                episode = Some(BeatCounter::new(rules.beat_hysteresis_deg, angle_deg));
                if state == ClonusState::NoClonus {
                    state = ClonusState::Unsustained;
                }
            }
            (Some(e), true) => {
                if e.step(c.tick[i] as f64 * DT_S, angle_deg) && e.beats >= rules.sustained_beats {
                    state = ClonusState::Sustained;
                }
            }
            (Some(e), false) => {
                end_episode(e, &mut best_beats, &mut best_hz);
                episode = None;
            }
            (None, false) => {}
        }
    }
    if let Some(e) = &episode {
        end_episode(e, &mut best_beats, &mut best_hz);
    }
    o.clonus_state = Some(state);
    o.clonus_beats = Some(best_beats);
    o.clonus_frequency_hz = best_hz;
}

/// The reflex window opens at the first sample of the model's `reflex` phase (the valid tap)
/// and holds the felt torque above its slow average just before the tap, for 1.2 s: the peak,
/// when it came, and how long the torque stayed above 10 % of the peak.
///
/// The loop's slow average runs from the gateway's start, the trace's only from the trial's:
/// it starts here at the first sample's torque, which differs only when a tap comes within a
/// few time constants (50 ms) of the trial's start.
fn reflex(c: &TraceColumns, o: &mut Outcome) {
    let tap = first_of(c, Phase::Reflex);
    o.reflex_triggered = Some(tap.is_some());
    let Some(tap) = tap else { return };
    let alpha = DT_S / (BASELINE_TAU_S + DT_S);
    let mut baseline_nm = c.torque_user_nm.first().map_or(0.0, |&u| f64::from(u));
    for &u in c.torque_user_nm.iter().take(tap).skip(1) {
        baseline_nm += (f64::from(u) - baseline_nm) * alpha;
    }
    let end = (tap + REFLEX_WINDOW).min(c.tick.len());
    // The loop keeps the window as f32, and so does this.
    let w: Vec<f32> = c.torque_user_nm[tap..end]
        .iter()
        .map(|&u| (f64::from(u) - baseline_nm) as f32)
        .collect();
    if w.is_empty() {
        return;
    }
    let (k_pk, pk) = w
        .iter()
        .enumerate()
        .fold((0, f32::MIN), |a, (k, &x)| if x > a.1 { (k, x) } else { a });
    o.reflex_peak_torque_nm = Some(f64::from(pk));
    o.reflex_peak_time_ms = Some(k_pk as f64);
    let thr = 0.1 * pk;
    if let (Some(a), Some(b)) = (
        w.iter().position(|&x| x > thr),
        w.iter().rposition(|&x| x > thr),
    ) {
        o.reflex_duration_ms = Some((b - a) as f64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(n: usize) -> TraceColumns {
        TraceColumns {
            v: protocol::SCHEMA_VERSION,
            tick: (100..100 + n as u64).collect(),
            angle_deg: vec![0.0; n],
            velocity_dps: vec![0.0; n],
            torque_desired_nm: vec![0.0; n],
            torque_user_nm: vec![0.0; n],
            torque_estimated_nm: vec![0.0; n],
            motor_current_a: vec![0.0; n],
            phase: vec![Phase::NonClonus.code(); n],
            ..Default::default()
        }
    }

    /// A 6 Hz, 2° oscillation in the clonus phase over `ticks` samples from `from`.
    fn oscillate(c: &mut TraceColumns, from: usize, ticks: usize) {
        for i in from..from + ticks {
            let t = (i - from) as f64 * DT_S;
            c.angle_deg[i] = (-10.0 + 2.0 * (2.0 * std::f64::consts::PI * 6.0 * t).sin()) as f32;
            c.phase[i] = Phase::Clonus.code();
        }
    }

    #[test]
    fn tracking_error_and_peak_come_from_every_sample() {
        let mut c = trace(4);
        c.torque_desired_nm = vec![1.0, 1.0, 1.0, 1.0];
        c.torque_user_nm = vec![0.0, 2.0, 1.0, -3.0];
        let o = outcome(&c, ConditionId::Healthy, &OutcomeRules::SEED).unwrap();
        assert!((o.rmse_nm - ((1.0 + 1.0 + 0.0 + 16.0) / 4.0_f64).sqrt()).abs() < 1e-12);
        assert_eq!(o.max_abs_torque_nm, 3.0);
        assert_eq!(o.clonus_state, None);
        assert_eq!(o.catch_angle_deg, None);
    }

    #[test]
    fn clonus_without_its_phase_is_no_clonus_whatever_the_angle_does() {
        let mut c = trace(3000);
        oscillate(&mut c, 500, 2000);
        c.phase
            .iter_mut()
            .for_each(|p| *p = Phase::NonClonus.code());
        let o = outcome(&c, ConditionId::Clonus, &OutcomeRules::SEED).unwrap();
        assert_eq!(o.clonus_state, Some(ClonusState::NoClonus));
        assert_eq!(o.clonus_beats, Some(0));
    }

    #[test]
    fn a_short_episode_is_unsustained_and_a_long_one_sustained() {
        let mut c = trace(3000);
        // 0.5 s at 6 Hz: the first rise from the trigger angle is a beat (as in the model),
        // then three minima, then the phase ends.
        oscillate(&mut c, 200, 500);
        let o = outcome(&c, ConditionId::Clonus, &OutcomeRules::SEED).unwrap();
        assert_eq!(o.clonus_state, Some(ClonusState::Unsustained));
        assert_eq!(o.clonus_beats, Some(4));
        // A second episode of 1.5 s: the first rise and nine minima.
        oscillate(&mut c, 1200, 1500);
        let o = outcome(&c, ConditionId::Clonus, &OutcomeRules::SEED).unwrap();
        assert_eq!(o.clonus_state, Some(ClonusState::Sustained));
        assert_eq!(o.clonus_beats, Some(10));
        // Nine periods from the first rise (5 ms in) to the last (1.475 s): 6.1 Hz.
        let hz = o.clonus_frequency_hz.unwrap();
        assert!((hz - 9.0 / 1.47).abs() < 0.02, "{hz}");
        // A stricter set needs more beats in one episode.
        let strict = OutcomeRules {
            sustained_beats: 11,
            ..OutcomeRules::SEED
        };
        let o = outcome(&c, ConditionId::Clonus, &strict).unwrap();
        assert_eq!(o.clonus_state, Some(ClonusState::Unsustained));
    }

    #[test]
    fn the_reflex_is_measured_above_the_torque_before_the_tap() {
        let mut c = trace(3000);
        c.phase.iter_mut().for_each(|p| *p = Phase::PreTap.code());
        c.torque_user_nm.iter_mut().for_each(|u| *u = 2.0);
        for i in 1000..2000 {
            c.phase[i] = Phase::Reflex.code();
        }
        // A 100 ms half-sine of 5 Nm, 50 ms after the tap.
        for k in 0..100 {
            c.torque_user_nm[1050 + k] += 5.0 * (std::f32::consts::PI * k as f32 / 100.0).sin();
        }
        let o = outcome(&c, ConditionId::Dtr(3), &OutcomeRules::SEED).unwrap();
        assert_eq!(o.reflex_triggered, Some(true));
        assert!((o.reflex_peak_torque_nm.unwrap() - 5.0).abs() < 1e-3);
        assert_eq!(o.reflex_peak_time_ms, Some(100.0));
        assert!((o.reflex_duration_ms.unwrap() - 93.0).abs() <= 1.0);
        let mut none = trace(100);
        none.phase
            .iter_mut()
            .for_each(|p| *p = Phase::PreTap.code());
        let o = outcome(&none, ConditionId::Dtr(3), &OutcomeRules::SEED).unwrap();
        assert_eq!(o.reflex_triggered, Some(false));
        assert_eq!(o.reflex_peak_torque_nm, None);
    }

    #[test]
    fn the_catch_angle_is_the_angle_where_the_catch_phase_begins() {
        let mut c = trace(1000);
        for i in 0..1000 {
            c.angle_deg[i] = 45.0 + i as f32 * 0.1;
            c.phase[i] = if (400..600).contains(&i) {
                Phase::Catch.code()
            } else {
                Phase::PreCatch.code()
            };
        }
        let o = outcome(&c, ConditionId::SpBiceps(2), &OutcomeRules::SEED).unwrap();
        assert_eq!(o.catch_angle_deg, Some(f64::from(45.0_f32 + 400.0 * 0.1)));
    }

    #[test]
    fn a_trace_whose_columns_disagree_is_refused() {
        let mut c = trace(10);
        c.phase.pop();
        assert!(matches!(
            outcome(&c, ConditionId::Clonus, &OutcomeRules::SEED),
            Err(TechniqueError::ColumnLength {
                column: "phase",
                ..
            })
        ));
    }
}
