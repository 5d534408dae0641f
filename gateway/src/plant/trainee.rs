//! The virtual trainee: scripted maneuvers (the contract's names) executed by a hand of finite
//! impedance. The trainee sets where its hand wants the limb to be; the plant decides where
//! the limb actually goes, so a catch slows the stretch and a clonus shakes the hand.
//!
//! Every maneuver first moves the limb from wherever it is to its start angle
//! ([`APPROACH_S`]), runs its script, and returns to its start angle; `duration_s` covers it
//! all. Angles are clinical (ankle DF negative; elbow 45° flexed … 150° extended).

use crate::params::TraineeParams;
use protocol::Maneuver;
use std::f64::consts::PI;

/// Time spent moving to a maneuver's start angle before its script begins.
pub const APPROACH_S: f64 = 0.4;

/// How the virtual trainee runs each of the contract's maneuvers: where it starts and how
/// long it lasts (the names and which trainer each is for live in `protocol`).
pub trait ManeuverScript {
    /// Start (and end) angle of the maneuver.
    fn start_deg(self) -> f64;
    /// Total length including the approach and the return.
    fn duration_s(self) -> f64;
}

impl ManeuverScript for Maneuver {
    fn start_deg(self) -> f64 {
        match self {
            Maneuver::PassiveStretch | Maneuver::SlowStretch => 45.0,
            Maneuver::Tap | Maneuver::TapWeak | Maneuver::TapOffSpot => -5.0,
            Maneuver::TapOffAngle => 5.0,
            _ => 0.0,
        }
    }

    fn duration_s(self) -> f64 {
        APPROACH_S
            + match self {
                Maneuver::PassiveStretch => 2.4,
                Maneuver::SlowStretch => 12.4,
                Maneuver::FastDorsiflexHold
                | Maneuver::FastDorsiflexNoContact
                | Maneuver::FastDorsiflexInverted => 4.0,
                Maneuver::FastDorsiflexRelease => 2.0,
                Maneuver::SlowDorsiflex => 4.5,
                Maneuver::Tap
                | Maneuver::TapWeak
                | Maneuver::TapOffAngle
                | Maneuver::TapOffSpot => 2.0,
                Maneuver::Rest => 1.0,
            }
    }
}

/// The maneuvers the autopilot cycles through for a condition.
pub fn autopilot_cycle(condition: protocol::ConditionId) -> &'static [Maneuver] {
    use protocol::ConditionId as C;
    match condition {
        C::Clonus => &[
            Maneuver::FastDorsiflexHold,
            Maneuver::FastDorsiflexRelease,
            Maneuver::SlowDorsiflex,
        ],
        C::Dtr(_) => &[
            Maneuver::Tap,
            Maneuver::Tap,
            Maneuver::TapWeak,
            Maneuver::TapOffAngle,
        ],
        _ => &[
            Maneuver::PassiveStretch,
            Maneuver::PassiveStretch,
            Maneuver::SlowStretch,
        ],
    }
}

/// What the trainee does this tick, in clinical units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Action {
    pub target_deg: f64,
    pub target_dps: f64,
    pub stiffness_nm_per_deg: f64,
    pub damping_nm_per_dps: f64,
    pub limit_nm: f64,
    /// Force on each of the 8 forefoot FSRs.
    pub fsr_n: f64,
    pub inversion_deg: f64,
    /// Hammer force on the tendon this tick.
    pub tap_force_n: f64,
    pub tap_position_mm: [f64; 2],
}

/// A raised-cosine move from `a` to `b` over `secs`, evaluated at `t` in [0, secs].
fn cosine_move(a: f64, b: f64, secs: f64, t: f64) -> (f64, f64) {
    let u = (t / secs).clamp(0.0, 1.0);
    let pos = a + (b - a) * (1.0 - (PI * u).cos()) / 2.0;
    let vel = if (0.0..=secs).contains(&t) {
        (b - a) * PI / (2.0 * secs) * (PI * u).sin()
    } else {
        0.0
    };
    (pos, vel)
}

/// How much of the examiner's lead over the limb, below the effort's lead, slows the stretch.
const PACE_SOFT_DEG: f64 = 2.0;

/// The examiner's progress through a stretch (passive and slow stretch), one leg out and one
/// back: each leg's clock runs only as fast as the limb lets the hand lead it within the
/// examiner's effort.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pace {
    /// 0: out (45° → 150°), 1: back, 2: done.
    leg: u8,
    /// Where the leg started and where it is headed (clinical °), and its unhindered length.
    from_deg: f64,
    to_deg: f64,
    secs: f64,
    /// Seconds of the leg done (the script time of an unhindered leg).
    leg_s: f64,
    /// How fast the leg advances now, 0..1 of the script's speed.
    rate: f64,
    /// How long the leg has been held up at the effort.
    held_s: f64,
}

impl Pace {
    fn leg(leg: u8, from_deg: f64, to_deg: f64, secs: f64) -> Pace {
        Pace {
            leg,
            from_deg,
            to_deg,
            secs,
            leg_s: 0.0,
            rate: 1.0,
            held_s: 0.0,
        }
    }

    /// The hand's target on the leg now.
    fn target(&self) -> (f64, f64) {
        let (pos, vel) = cosine_move(self.from_deg, self.to_deg, self.secs, self.leg_s);
        (pos, if self.leg < 2 { vel * self.rate } else { 0.0 })
    }
}

/// The scripted trainee.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trainee {
    p: TraineeParams,
    maneuver: Maneuver,
    from_deg: f64,
    start_s: f64,
    pace: Pace,
}

impl Trainee {
    pub fn new(p: TraineeParams, angle_deg: f64) -> Self {
        Self {
            p,
            maneuver: Maneuver::Rest,
            from_deg: angle_deg,
            start_s: 0.0,
            pace: Pace::leg(2, angle_deg, angle_deg, 1.0),
        }
    }

    pub fn maneuver(&self) -> Maneuver {
        self.maneuver
    }

    /// Starts `m` at time `t_s` from the limb's current angle.
    pub fn begin(&mut self, m: Maneuver, t_s: f64, angle_deg: f64) {
        self.maneuver = m;
        self.start_s = t_s;
        self.from_deg = angle_deg;
        self.pace = match self.stretch_script() {
            Some((from, to, secs)) => Pace::leg(0, from, to, secs),
            None => Pace::leg(2, angle_deg, angle_deg, 1.0),
        };
    }

    /// The outward stretch (from the maneuver's start angle to 150°) and its length, for the
    /// stretch maneuvers.
    fn stretch_script(&self) -> Option<(f64, f64, f64)> {
        let secs = match self.maneuver {
            Maneuver::PassiveStretch => 1.0,
            Maneuver::SlowStretch => 6.0,
            _ => return None,
        };
        Some((self.maneuver.start_deg(), 150.0, secs))
    }

    /// The examiner feels the limb this tick (`limb_deg`, clinical) and paces the stretch:
    /// the hand may lead the limb by at most `stretch_effort_nm / hand_stiffness`, so a catch
    /// holds the stretch up rather than winding the hand up, and a leg held up at that effort
    /// for `end_feel_ms` has reached the end of the limb's range (an end-feel): the examiner
    /// turns back from there, or, on the way back, stops there. An unhindered stretch runs
    /// exactly on its script.
    pub fn feel(&mut self, t_s: f64, dt_s: f64, limb_deg: f64) {
        let Some((from, to, secs)) = self.stretch_script() else {
            return;
        };
        if self.script_time_s(t_s) < 0.0 || self.pace.leg >= 2 {
            return;
        }
        let p = &self.p;
        let pace = &mut self.pace;
        let (target, _) = pace.target();
        let lead_deg = (target - limb_deg) * (pace.to_deg - pace.from_deg).signum();
        let effort_deg = p.stretch_effort_nm / p.hand_stiffness_nm_per_deg.max(1e-9);
        pace.rate = ((effort_deg - lead_deg) / PACE_SOFT_DEG).clamp(0.0, 1.0);
        pace.leg_s = (pace.leg_s + pace.rate * dt_s).min(pace.secs);
        pace.held_s = if pace.rate < 0.1 {
            pace.held_s + dt_s
        } else {
            0.0
        };
        if pace.leg_s >= pace.secs || pace.held_s * 1e3 >= p.end_feel_ms {
            let (at, _) = pace.target();
            *pace = if pace.leg == 0 {
                // Back from the hand's angle at the script's speed: the lead unwinds smoothly.
                let back_s = (secs * (at - from) / (to - from)).max(0.1);
                Pace::leg(1, at, from, back_s)
            } else if pace.leg_s >= pace.secs {
                Pace::leg(2, at, at, 1.0)
            } else {
                // Held up on the way back: the examiner stops pressing and holds the limb.
                Pace::leg(2, limb_deg, limb_deg, 1.0)
            };
        }
    }

    /// Seconds into the running maneuver's script (negative during the approach).
    pub fn script_time_s(&self, t_s: f64) -> f64 {
        t_s - self.start_s - APPROACH_S
    }

    /// The trainee's action at time `t_s`.
    pub fn act(&self, t_s: f64) -> Action {
        let p = &self.p;
        let m = self.maneuver;
        let start = m.start_deg();
        let t = self.script_time_s(t_s);
        // A no-contact stroke is made holding the foot elsewhere (heel, shin) from the start:
        // the hand never reaches the plantar sensors, not even while approaching.
        let contact = if m == Maneuver::FastDorsiflexNoContact {
            0.0
        } else {
            p.contact_force_n
        };
        let mut a = Action {
            target_deg: start,
            target_dps: 0.0,
            stiffness_nm_per_deg: p.hold_stiffness_nm_per_deg,
            damping_nm_per_dps: p.hand_damping_nm_per_dps,
            limit_nm: p.push_limit_nm,
            fsr_n: contact,
            ..Default::default()
        };
        if m == Maneuver::Rest {
            // The hand rests on the limb and holds it where it was.
            a.target_deg = self.from_deg;
            return a;
        }
        if self.stretch_script().is_some() {
            // A stretch is made in one grip from the approach on: softening the hand as the
            // stretch starts would let the limb sag back first (a transient no examiner makes).
            a.stiffness_nm_per_deg = p.hand_stiffness_nm_per_deg;
        }
        if t < 0.0 {
            let (pos, vel) = cosine_move(self.from_deg, start, APPROACH_S, t + APPROACH_S);
            a.target_deg = pos;
            a.target_dps = vel;
            return a;
        }
        let stroke = |a: &mut Action, stroke_s: f64, to: f64, hold_s: f64| {
            let (pos, vel) = if t < stroke_s {
                cosine_move(start, to, stroke_s, t)
            } else if t < stroke_s + hold_s {
                (to, 0.0)
            } else {
                cosine_move(to, start, 0.4, t - stroke_s - hold_s)
            };
            a.target_deg = pos;
            a.target_dps = vel;
            // A firm grip for the stroke, the clinician's finite impedance while holding.
            if t >= stroke_s {
                a.stiffness_nm_per_deg = p.hand_stiffness_nm_per_deg;
            }
        };
        match m {
            Maneuver::PassiveStretch | Maneuver::SlowStretch => {
                // Out and back at the examiner's pace (`feel`).
                let (pos, vel) = self.pace.target();
                a.target_deg = pos;
                a.target_dps = vel;
                a.stiffness_nm_per_deg = p.hand_stiffness_nm_per_deg;
            }
            Maneuver::FastDorsiflexHold => stroke(&mut a, 0.12, -20.0, 3.2),
            Maneuver::FastDorsiflexNoContact => stroke(&mut a, 0.12, -20.0, 3.2),
            Maneuver::FastDorsiflexInverted => {
                stroke(&mut a, 0.12, -20.0, 3.2);
                a.inversion_deg = -5.0;
            }
            Maneuver::FastDorsiflexRelease => {
                stroke(&mut a, 0.12, -20.0, 1.4);
                if (0.17..1.5).contains(&t) {
                    // Let go: the hand leaves the foot.
                    a.stiffness_nm_per_deg = 0.0;
                    a.damping_nm_per_dps = 0.0;
                    a.fsr_n = 0.0;
                }
            }
            Maneuver::SlowDorsiflex => stroke(&mut a, 2.0, -20.0, 2.0),
            Maneuver::Tap | Maneuver::TapWeak | Maneuver::TapOffAngle | Maneuver::TapOffSpot => {
                let force = if m == Maneuver::TapWeak {
                    p.weak_tap_force_n
                } else {
                    p.tap_force_n
                };
                let dt = t - 0.5;
                let dur = p.tap_duration_ms * 1e-3;
                if (0.0..dur).contains(&dt) {
                    a.tap_force_n = force * (PI * dt / dur).sin();
                }
                if m == Maneuver::TapOffSpot {
                    a.tap_position_mm = [15.0, 0.0];
                }
            }
            Maneuver::Rest => {}
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm_trainee() -> Trainee {
        let hw = crate::params::sim_hardware(protocol::TrainerKind::Arm)
            .unwrap()
            .hw;
        Trainee::new(hw.trainee, 45.0)
    }

    #[test]
    fn an_unhindered_stretch_runs_on_its_script_and_a_held_limb_paces_it() {
        // The limb follows the hand: the target is the plain raised cosine, out and back.
        let mut t = arm_trainee();
        t.begin(Maneuver::PassiveStretch, 0.0, 45.0);
        let dt = 1e-3;
        for k in 0..2800 {
            let now = k as f64 * dt;
            let script = t.script_time_s(now);
            let want = if script < 0.0 {
                45.0
            } else if script < 1.0 {
                cosine_move(45.0, 150.0, 1.0, script).0
            } else {
                cosine_move(150.0, 45.0, 1.0, script - 1.0).0
            };
            let a = t.act(now);
            assert!(
                (a.target_deg - want).abs() < 0.5,
                "{now}: {} vs {want}",
                a.target_deg
            );
            t.feel(now + dt, dt, a.target_deg);
        }
        // A limb stuck at 100°: the hand leads it by at most the effort's worth (8°, plus the
        // soft band), then the examiner feels the end and comes back.
        let mut t = arm_trainee();
        t.begin(Maneuver::PassiveStretch, 0.0, 45.0);
        let mut max_target = f64::MIN;
        for k in 0..2800 {
            let now = k as f64 * dt;
            let a = t.act(now);
            max_target = max_target.max(a.target_deg);
            let limb = a.target_deg.min(100.0);
            t.feel(now + dt, dt, limb);
        }
        assert!(max_target <= 108.5, "{max_target}");
        assert!(t.act(2.8).target_deg < 50.0, "{}", t.act(2.8).target_deg);
    }

    #[test]
    fn strokes_are_fast_enough() {
        // Fast dorsiflexion: 20° in 0.12 s with a raised cosine peaks at 262 °/s.
        let (_, v) = cosine_move(0.0, -20.0, 0.12, 0.06);
        assert!(v < -200.0);
        // The slow stretch stays under 30 °/s.
        let (_, v) = cosine_move(45.0, 150.0, 6.0, 3.0);
        assert!(v < 30.0);
    }
}
