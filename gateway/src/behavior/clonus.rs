//! Ankle clonus (seed ch. 2): trigger and sustain criteria, the two impedance modes (2.2) and
//! (2.3), beat counting from the angle (`technique::BeatCounter`, the counter the server
//! recomputes a trial's outcome with), and the trial's `no_clonus / unsustained / sustained`
//! state.
//!
//! Angles follow the seed: dorsiflexion (DF) negative, 0 = neutral. The torque returned is the
//! torque the foot exerts on the trainee's hand, positive toward plantarflexion, which is also
//! the DF torque the trainee applies when the foot is held still.

use super::{ModelEvent, Rendered};
use crate::params::ClonusParams;
use dsp::Biquad;
use protocol::{ClonusState, Phase};
use std::f64::consts::{FRAC_1_SQRT_2, PI};
pub use technique::BeatCounter;

/// What the clonus model reads each tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ClonusInput {
    pub t_s: f64,
    pub angle_deg: f64,
    pub velocity_dps: f64,
    /// The trainee's dorsiflexion torque (the estimated interaction torque).
    pub df_torque_nm: f64,
    /// Any forefoot FSR above its contact threshold, in newtons of the largest one.
    pub max_fsr_n: f64,
    /// Inversion/eversion angle; inversion negative.
    pub inversion_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clonus {
    p: ClonusParams,
    dt_s: f64,
    active: bool,
    trigger_s: f64,
    /// Mode weight: 0 = non-clonus (2.3), 1 = clonus (2.2).
    weight: f64,
    fast_df_until_s: f64,
    sustain_lp: Biquad,
    prev_ref_deg: f64,
    episode: BeatCounter,
    best_beats: u32,
    best_frequency_hz: Option<f64>,
    state: ClonusState,
}

impl Clonus {
    pub fn new(p: ClonusParams, dt_s: f64) -> Self {
        Self {
            p,
            dt_s,
            active: false,
            trigger_s: 0.0,
            weight: 0.0,
            fast_df_until_s: f64::NEG_INFINITY,
            sustain_lp: Biquad::lowpass(p.sustain_filter_hz, FRAC_1_SQRT_2, dt_s),
            prev_ref_deg: p.mean_deg,
            episode: BeatCounter::new(p.beat_hysteresis_deg, 0.0),
            best_beats: 0,
            best_frequency_hz: None,
            state: ClonusState::NoClonus,
        }
    }

    pub fn state(&self) -> ClonusState {
        self.state
    }
    pub fn beats(&self) -> u32 {
        self.best_beats.max(self.episode.beats)
    }
    pub fn frequency_hz(&self) -> Option<f64> {
        if self.episode.beats >= self.best_beats {
            self.episode.frequency_hz().or(self.best_frequency_hz)
        } else {
            self.best_frequency_hz
        }
    }
    pub fn is_active(&self) -> bool {
        self.active
    }

    fn trigger_criteria(&self, i: &ClonusInput) -> bool {
        i.t_s <= self.fast_df_until_s
            && i.df_torque_nm > self.p.trigger_torque_nm
            && i.max_fsr_n > self.p.contact_threshold_n
            && i.inversion_deg >= -self.p.inversion_tolerance_deg
    }

    pub fn step(&mut self, i: &ClonusInput) -> (Rendered, Option<ModelEvent>) {
        let p = self.p;
        let mut event = None;
        // Table 2.1: dorsiflexion (negative velocity) faster than the threshold opens the
        // trigger window.
        if -i.velocity_dps > p.trigger_velocity_dps {
            self.fast_df_until_s = i.t_s + p.trigger_window_ms * 1e-3;
        }
        let sustain_torque_nm = self.sustain_lp.step(i.df_torque_nm);
        if !self.active {
            if self.trigger_criteria(i) {
                self.active = true;
                self.trigger_s = i.t_s;
                self.sustain_lp.settle(i.df_torque_nm);
                self.episode = BeatCounter::new(p.beat_hysteresis_deg, i.angle_deg);
                self.prev_ref_deg = p.mean_deg;
                if self.state == ClonusState::NoClonus {
                    self.state = ClonusState::Unsustained;
                }
                event = Some(ModelEvent::ClonusTriggered);
            }
        } else if sustain_torque_nm < p.sustain_torque_nm {
            // The trainee's torque dropped: the oscillation stops.
            self.active = false;
            self.end_episode();
            event = Some(ModelEvent::ClonusStopped);
        } else if self.episode.step(i.t_s, i.angle_deg) {
            let n = self.episode.beats;
            if n >= p.sustained_beats && self.state != ClonusState::Sustained {
                self.state = ClonusState::Sustained;
                event = Some(ModelEvent::ClonusSustained { beats: n });
            } else {
                event = Some(ModelEvent::ClonusBeat { beats: n });
            }
        }

        let blend_step = if p.mode_blend_ms > 0.0 {
            self.dt_s / (p.mode_blend_ms * 1e-3)
        } else {
            1.0
        };
        let target = if self.active { 1.0 } else { 0.0 };
        self.weight += (target - self.weight).clamp(-blend_step, blend_step);

        // (2.3) non-clonus impedance around neutral.
        let tau_nc =
            -p.kp_nonclonus_nm_per_deg * i.angle_deg - p.kd_nonclonus_nm_per_dps * i.velocity_dps;
        // (2.2) clonus impedance around a sinusoidal reference; its velocity by differentiating.
        let ref_deg = p.mean_deg
            + p.amplitude_deg * (2.0 * PI * p.frequency_hz * (i.t_s - self.trigger_s)).sin();
        let ref_dps = (ref_deg - self.prev_ref_deg) / self.dt_s;
        self.prev_ref_deg = ref_deg;
        let tau_c = p.kp_clonus_nm_per_deg * (ref_deg - i.angle_deg)
            + p.kd_clonus_nm_per_dps * (ref_dps - i.velocity_dps);
        let w = self.weight;
        let torque_nm = (1.0 - w) * tau_nc + w * tau_c;
        let _ = sustain_torque_nm;
        (
            Rendered {
                torque_nm,
                muscle_torque_nm: torque_nm,
                time_rate_nm_s: None,
                stretch_rate_nm_s: 0.0,
                phase: if self.active {
                    Phase::Clonus
                } else {
                    Phase::NonClonus
                },
            },
            event,
        )
    }

    fn end_episode(&mut self) {
        if self.episode.beats >= self.best_beats {
            self.best_beats = self.episode.beats;
            self.best_frequency_hz = self.episode.frequency_hz();
        }
        self.episode = BeatCounter::new(self.p.beat_hysteresis_deg, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{BehaviorParams, behavior_set};

    const DT: f64 = 1e-3;

    fn params(set: &str) -> ClonusParams {
        match behavior_set(set).unwrap().behavior {
            BehaviorParams::Ankle(a) => a.clonus,
            BehaviorParams::Arm(_) => unreachable!("ankle set"),
        }
    }

    /// A foot (inertia 0.05 kg·m²) driven by the model's torque and held by a hand of finite
    /// impedance around −20° after a DF stroke at `stroke_dps`; the hand lets go at
    /// `hold_until_s`. Records the angle trace, the model's final state and its events.
    struct Run {
        angle: Vec<f64>,
        events: Vec<(f64, ModelEvent)>,
        model: Clonus,
    }

    fn run(
        p: ClonusParams,
        stroke_dps: f64,
        fsr_n: f64,
        inversion_deg: f64,
        hold_until_s: f64,
        seconds: f64,
    ) -> Run {
        let mut m = Clonus::new(p, DT);
        let (inertia, k_hand, b_hand, hold_deg) = (0.05, 0.7, 0.02, -20.0);
        let stroke_s = -hold_deg / stroke_dps;
        let (mut th, mut v) = (0.0f64, 0.0f64);
        let (mut angle, mut events) = (vec![], vec![]);
        let mut torque = 0.0;
        for k in 0..(seconds / DT) as usize {
            let t = k as f64 * DT;
            let hand_nm = if t < stroke_s {
                // The stroke itself: the hand drives the foot along the ramp.
                th = -stroke_dps * t;
                v = -stroke_dps;
                // What the hand must push against: the model's torque.
                -torque
            } else if t < hold_until_s {
                k_hand * (hold_deg - th) - b_hand * v
            } else {
                0.0
            };
            if t >= stroke_s {
                let acc_dps2 = (torque + hand_nm) / inertia * 180.0 / PI;
                v += acc_dps2 * DT;
                th += v * DT;
            }
            let (r, e) = m.step(&ClonusInput {
                t_s: t,
                angle_deg: th,
                velocity_dps: v,
                df_torque_nm: -hand_nm,
                max_fsr_n: fsr_n,
                inversion_deg,
            });
            torque = r.torque_nm;
            if let Some(e) = e {
                events.push((t, e));
            }
            angle.push(th);
        }
        Run {
            angle,
            events,
            model: m,
        }
    }

    fn count_beats_in_trace(angle: &[f64]) -> (u32, Option<f64>) {
        let mut c = BeatCounter::new(0.4, angle[0]);
        for (k, a) in angle.iter().enumerate() {
            c.step(k as f64 * DT, *a);
        }
        (c.beats, c.frequency_hz())
    }

    #[test]
    fn a_fast_stroke_held_above_threshold_sustains_at_6_hz() {
        let r = run(params("ankle-day1"), 300.0, 3.0, 0.0, 10.0, 4.0);
        assert_eq!(r.model.state(), ClonusState::Sustained, "{:?}", r.events);
        // Measure the oscillation independently of the model, from the angle trace.
        let (beats, f) = count_beats_in_trace(&r.angle[200..]);
        assert!(beats >= 5, "beats {beats}");
        let f = f.unwrap();
        assert!((f - 6.0).abs() <= 0.3, "frequency {f}");
        let fm = r.model.frequency_hz().unwrap();
        assert!((fm - 6.0).abs() <= 0.3, "model frequency {fm}");
    }

    #[test]
    fn slow_strokes_no_contact_and_inversion_never_trigger() {
        for (stroke, fsr, inv) in [(150.0, 3.0, 0.0), (300.0, 0.0, 0.0), (300.0, 3.0, -5.0)] {
            let r = run(params("ankle-day1"), stroke, fsr, inv, 10.0, 2.0);
            assert_eq!(
                r.model.state(),
                ClonusState::NoClonus,
                "{stroke} {fsr} {inv}"
            );
            assert!(r.events.is_empty());
        }
        // Eversion and the 2° tolerance do not block it.
        let r = run(params("ankle-day1"), 300.0, 3.0, -1.5, 10.0, 2.0);
        assert_ne!(r.model.state(), ClonusState::NoClonus);
    }

    #[test]
    fn letting_go_stops_the_clonus_before_five_beats() {
        let r = run(params("ankle-day1"), 300.0, 3.0, 0.0, 0.25, 2.0);
        assert_eq!(r.model.state(), ClonusState::Unsustained, "{:?}", r.events);
        assert!(
            r.events
                .iter()
                .any(|(_, e)| *e == ModelEvent::ClonusStopped)
        );
        assert!(r.model.beats() < 5);
        // After it stops the foot no longer oscillates.
        let stop_t = r
            .events
            .iter()
            .find(|(_, e)| *e == ModelEvent::ClonusStopped)
            .unwrap()
            .0;
        let tail = &r.angle[((stop_t + 0.3) / DT) as usize..];
        let (beats, _) = count_beats_in_trace(tail);
        assert_eq!(beats, 0);
    }
}
