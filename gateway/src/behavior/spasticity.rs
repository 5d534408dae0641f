//! Spasticity (Park et al.'s model with the seed's parameters, (4.3)–(4.7), table 4.1).
//!
//! Phases: pre-catch `τ = bpre θ̇` (4.3); a catch at θcatch only if the mean pre-catch stretch
//! speed reached vL (4.4); the catch `τ = τpre_end + H θ̇catch_init δ(t)` with δ = 1 for
//! ΔT = D / θ̇pre_avg and Q afterwards (4.5); post-catch `τ = kpost(θ − θpost_init) + bpost θ̇ +
//! τcatch_end` plus a ROM bumper beyond θROM (4.6); and, once the motion reverses, a reset
//! `τ = τterminal e^(−βt)` (4.7).
//!
//! The model runs in *stretch coordinates*: for the biceps the elbow angle itself (felt on
//! extension), for the triceps the mirrored angle `mirror_sum − θ` (felt on flexion). The
//! returned torque is limb on hand, positive toward flexion: positive for the biceps, negative
//! for the triceps. **[choice]** H multiplies the catch speed in rad/s (models.md). With
//! `onset_deg` > 0, as the built-in set has it, δ rises to 1 as a raised cosine over that much
//! stretch past θcatch and falls to Q over as much stretch after ΔT (the stretch-reflex
//! threshold: reflex activity grows with the stretch past it; `arm-default.toml` cites it), so
//! the catch arrives within 3° whatever the speed. With `onset_deg` 0 the edges are (4.5)'s
//! steps in time when `edge_ms` is 0, and raised cosines of `edge_ms` otherwise (diagnosis).
//! The catch is reported where the rendered torque has reached 90 % of the catch (the phase
//! `CatchOnset` until then), so the summary's catch angle is what the trainee was given, not
//! the parameter.

use crate::params::SpasticityParams;

/// **[choice]** A release driven by the stretch also runs on by time, over this many times the
/// catch onset's own duration (`onset_deg` at the onset's speed: ~80 ms at 166 °/s, of the
/// order of a muscle's relaxation), so a limb held still after ΔTcatch is released too. At 1×
/// the release outran the limb it lets go (sp-biceps-2, high gain, felt: 0.61 Nm against 0.49
/// at 4× and 0.49 with no time course at all).
const RELEASE_TIME_FACTOR: f64 = 4.0;

/// The slope of a raised cosine from `from` to `to`, per unit of its progress, at progress
/// `x` (zero outside [0, 1)): the rate of an edge in time or over the stretch.
fn raised_cosine_slope(from: f64, to: f64, x: f64) -> f64 {
    if (0.0..1.0).contains(&x) {
        (to - from) * 0.5 * std::f64::consts::PI * (std::f64::consts::PI * x).sin()
    } else {
        0.0
    }
}

/// Which muscle is spastic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Muscle {
    Biceps,
    Triceps,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Waiting for a stretch to start.
    Rest,
    /// Stretching, before the catch angle.
    Pre {
        start_s: f64,
        start_deg: f64,
        gated_out: bool,
    },
    Catch {
        start_s: f64,
        duration_s: f64,
        pre_end_nm: f64,
        amplitude_nm: f64,
    },
    Post {
        start_deg: f64,
        catch_end_nm: f64,
    },
    Reset {
        start_s: f64,
        terminal_nm: f64,
    },
}

/// The spasticity phase, for the trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum SpPhase {
    PreCatch,
    /// The catch's torque on its way up, before it has reached 90 % (its reported angle).
    CatchOnset,
    Catch,
    PostCatch,
    Reset,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Spasticity {
    p: SpasticityParams,
    muscle: Muscle,
    level: usize,
    dt_s: f64,
    state: State,
    /// The smoothed catch/release component (edge-limited).
    edge_nm: f64,
    /// The edge under way: raised cosine from `ramp.0` to `ramp.1`, started at `ramp.2`.
    ramp: (f64, f64, f64),
    last_nm: f64,
    /// The furthest stretch (stretch coordinates) of the stretch under way.
    peak_deg: f64,
    /// The catch under way has been reported (its torque reached 90 % of the catch).
    catch_reported: bool,
    /// A step (4.5) the torque took this tick that nobody could see coming (the catch): its
    /// size, given to `C_FF` as this tick's rate (Nm / dt).
    step_now_nm: f64,
    /// With `onset_deg` > 0, the stretch (stretch coordinates) where the edge under way
    /// started and the furthest stretch since: the edge's progress is their difference.
    edge_start_deg: f64,
    edge_far_deg: f64,
    /// The stretch speed at the catch's onset (°/s), for the release's time course.
    edge_speed_dps: f64,
}

/// A catch this tick: the clinical angle and stretch speed at its onset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct CatchOnset {
    pub angle_deg: f64,
    pub stretch_velocity_dps: f64,
}

impl Spasticity {
    /// `mas` is the Modified Ashworth score 1–4 (clamped).
    pub(super) fn new(p: SpasticityParams, muscle: Muscle, mas: u8, dt_s: f64) -> Self {
        Self {
            p,
            muscle,
            level: usize::from(mas.clamp(1, 4) - 1),
            dt_s,
            state: State::Rest,
            edge_nm: 0.0,
            ramp: (0.0, 0.0, 0.0),
            last_nm: 0.0,
            peak_deg: f64::MIN,
            catch_reported: false,
            step_now_nm: 0.0,
            edge_start_deg: 0.0,
            edge_far_deg: 0.0,
            edge_speed_dps: 0.0,
        }
    }

    /// The edges are driven by the stretch (`onset_deg` > 0), not by time.
    fn angle_driven(&self) -> bool {
        self.p.onset_deg[self.level] > 0.0
    }

    /// The edge under way at stretch `s` and time `t_s`: driven by the stretch (`onset_deg` >
    /// 0; the `release` also runs on by time) or by time. Moves the furthest stretch on.
    fn edge_at(&mut self, s: f64, t_s: f64, release: bool) -> f64 {
        self.edge_far_deg = self.edge_far_deg.max(s);
        if self.angle_driven() {
            self.angle_ramp_at(self.ramp, release.then_some(t_s))
        } else {
            self.ramp_at(self.ramp, t_s)
        }
    }

    /// The edge `ramp` driven by the stretch: a raised cosine over `onset_deg` of stretch past
    /// where it started, on the furthest stretch reached (a limb that yields back a little does
    /// not undo a reflex under way). With `t_s` (the release), the edge also runs on by time,
    /// over RELEASE_TIME_FACTOR times the onset's duration at the catch's speed, whichever is
    /// further: a release is an inhibition, and a limb held still after ΔTcatch is released.
    fn angle_ramp_at(&self, ramp: (f64, f64, f64), t_s: Option<f64>) -> f64 {
        let (from, to, t0) = ramp;
        let onset = self.p.onset_deg[self.level];
        let by_angle = (self.edge_far_deg - self.edge_start_deg) / onset;
        let by_time = t_s.map_or(0.0, |t| {
            (t - t0) * self.edge_speed_dps / (RELEASE_TIME_FACTOR * onset)
        });
        let x = by_angle.max(by_time).clamp(0.0, 1.0);
        from + (to - from) * 0.5 * (1.0 - (std::f64::consts::PI * x).cos())
    }

    /// The rate at time `t_s` (now or ahead) of the part of the torque that is driven by time,
    /// not by the motion, as far as the present state knows it: the catch or release edge
    /// under way, the release a catch has scheduled (it ends after ΔTcatch), the reset decay
    /// (4.7). What `C_FF` feeds forward; limb on hand.
    pub(super) fn time_rate_at_nm_s(&self, t_s: f64) -> f64 {
        let p = &self.p;
        let unforeseen = self.step_now_nm / self.dt_s;
        let rate = unforeseen
            + match self.state {
                State::Rest | State::Pre { .. } => 0.0,
                // Edges driven by the stretch move with the limb: nothing to foresee.
                State::Catch { .. } | State::Post { .. } if self.angle_driven() => 0.0,
                State::Catch {
                    start_s,
                    duration_s,
                    pre_end_nm,
                    amplitude_nm,
                } => {
                    let release_s = start_s + duration_s;
                    if t_s < release_s {
                        self.ramp_rate(self.ramp, t_s)
                    } else {
                        // The release edge: from the catch edge's value to `pre_end + Q·H θ̇` (4.5).
                        let from = self.ramp_at(self.ramp, release_s);
                        let to = self.released_nm(pre_end_nm, amplitude_nm);
                        self.ramp_rate((from, to, release_s), t_s)
                    }
                }
                State::Post { .. } => self.ramp_rate(self.ramp, t_s),
                State::Reset {
                    start_s,
                    terminal_nm,
                } => -p.beta_per_s * terminal_nm * (-p.beta_per_s * (t_s - start_s)).exp(), // (4.7)
            };
        match self.muscle {
            Muscle::Biceps => rate,
            Muscle::Triceps => -rate,
        }
    }

    /// (4.4)'s mean pre-catch stretch speed of the stretch that started at `start_s`,
    /// `start_deg`, at stretch `s` and time `t_s`.
    fn pre_avg_dps(&self, s: f64, t_s: f64, start_s: f64, start_deg: f64) -> f64 {
        (s - start_deg) / (t_s - start_s).max(self.dt_s)
    }

    /// (4.5)'s catch amplitude `H θ̇catch_init` at stretch speed `v_dps`.
    fn amplitude_nm(&self, v_dps: f64) -> f64 {
        self.p.h_nm_per_rad_s[self.level] * v_dps.to_radians()
    }

    /// (4.5) with δ = Q: the torque a catch that reached `catch_nm` is released to.
    fn released_nm(&self, pre_end_nm: f64, catch_nm: f64) -> f64 {
        pre_end_nm + self.p.q[self.level] * catch_nm
    }

    /// The rate, `lead_s` ahead, of the edges driven by the stretch (`onset_deg` > 0), as
    /// far as the present state and the present stretch speed foresee them: the catch a
    /// stretch fast enough for (4.4) is heading for, the catch's onset under way, the release
    /// ΔTcatch schedules, the release under way. These move with the limb, so the rate is the
    /// edge's slope over the stretch times the stretch speed; what `C_FF` feeds forward with
    /// the time-driven rate, limb on hand. Zero with the edges in time.
    pub(super) fn stretch_rate_at_nm_s(
        &self,
        t_s: f64,
        elbow_deg: f64,
        elbow_dps: f64,
        lead_s: f64,
        lead_s_per_nm: f64,
    ) -> f64 {
        if !self.angle_driven() {
            return 0.0;
        }
        let (s, v) = self.stretch(elbow_deg, elbow_dps);
        if v <= 0.0 {
            return 0.0;
        }
        let p = &self.p;
        let i = self.level;
        let onset = p.onset_deg[i];
        let lead = |size_nm: f64| lead_s + lead_s_per_nm * size_nm.abs();
        let slope = raised_cosine_slope;
        let rate = match self.state {
            State::Pre {
                start_s,
                start_deg,
                gated_out: false,
            } => {
                if self.pre_avg_dps(s, t_s, start_s, start_deg) >= p.velocity_gate_dps {
                    let amplitude_nm = self.amplitude_nm(v);
                    let ahead = s + v * lead(amplitude_nm);
                    slope(0.0, amplitude_nm, (ahead - p.catch_angle_deg[i]) / onset) * v / onset
                } else {
                    0.0
                }
            }
            State::Catch {
                start_s,
                duration_s,
                pre_end_nm,
                ..
            } => {
                let (from, to, _) = self.ramp;
                let ahead = s + v * lead(to - from);
                let x = (self.edge_far_deg.max(ahead) - self.edge_start_deg) / onset;
                let release_s = start_s + duration_s;
                let edge = (
                    pre_end_nm + self.edge_nm,
                    self.released_nm(pre_end_nm, self.edge_nm),
                );
                let release_lead_s = lead(edge.1 - edge.0);
                let release = if t_s + release_lead_s >= release_s {
                    let x = v * (t_s + release_lead_s - release_s) / onset;
                    slope(edge.0, edge.1, x) * v / onset
                } else {
                    0.0
                };
                slope(from, to, x) * v / onset + release
            }
            State::Post { .. } => {
                let (from, to, t0) = self.ramp;
                let lead_s = lead(to - from);
                let ahead = s + v * lead_s;
                let by_angle = (self.edge_far_deg.max(ahead) - self.edge_start_deg) / onset;
                let by_time =
                    (t_s + lead_s - t0) * self.edge_speed_dps / (RELEASE_TIME_FACTOR * onset);
                if by_angle >= by_time {
                    slope(from, to, by_angle) * v / onset
                } else {
                    slope(from, to, by_time) * self.edge_speed_dps / (RELEASE_TIME_FACTOR * onset)
                }
            }
            State::Rest | State::Pre { .. } | State::Reset { .. } => 0.0,
        };
        match self.muscle {
            Muscle::Biceps => rate,
            Muscle::Triceps => -rate,
        }
    }

    /// The slope of the raised-cosine edge `ramp` at `t_s` (zero outside it). A step edge
    /// (`edge_ms` 0) is its whole size in the one tick that starts at its time, so a release
    /// scheduled ahead is fed forward on the tick the look-ahead reaches it.
    fn ramp_rate(&self, ramp: (f64, f64, f64), t_s: f64) -> f64 {
        let (from, to, t0) = ramp;
        let t_edge = self.p.edge_ms[self.level] * 1e-3;
        if t_edge <= 0.0 {
            return if (0.0..self.dt_s).contains(&(t_s - t0)) {
                (to - from) / self.dt_s
            } else {
                0.0
            };
        }
        raised_cosine_slope(from, to, (t_s - t0) / t_edge) / t_edge
    }

    /// The edge: (4.5)'s step when `edge_ms` is 0, else a raised cosine over `edge_ms`.
    fn ramp_at(&self, ramp: (f64, f64, f64), t_s: f64) -> f64 {
        let (from, to, t0) = ramp;
        let t_edge = self.p.edge_ms[self.level] * 1e-3;
        if t_edge <= 0.0 {
            return to;
        }
        let x = ((t_s - t0) / t_edge).clamp(0.0, 1.0);
        from + (to - from) * 0.5 * (1.0 - (std::f64::consts::PI * x).cos())
    }

    fn stretch(&self, elbow_deg: f64, elbow_dps: f64) -> (f64, f64) {
        match self.muscle {
            Muscle::Biceps => (elbow_deg, elbow_dps),
            Muscle::Triceps => (self.p.mirror_sum_deg - elbow_deg, -elbow_dps),
        }
    }

    pub(super) fn phase(&self) -> SpPhase {
        match self.state {
            State::Rest | State::Pre { .. } => SpPhase::PreCatch,
            State::Catch { .. } if !self.catch_reported => SpPhase::CatchOnset,
            State::Catch { .. } => SpPhase::Catch,
            State::Post { .. } => SpPhase::PostCatch,
            State::Reset { .. } => SpPhase::Reset,
        }
    }

    /// One tick: limb-on-hand muscle torque and, on the catch's first tick, its onset.
    pub(super) fn step(
        &mut self,
        t_s: f64,
        elbow_deg: f64,
        elbow_dps: f64,
    ) -> (f64, Option<CatchOnset>) {
        let p = self.p;
        let i = self.level;
        let (s, v) = self.stretch(elbow_deg, elbow_dps);
        let mut onset = None;
        self.step_now_nm = 0.0;
        // **[choice]** A reversal is the examiner moving the limb back — faster than
        // `reversal_dps` *and* by more than `reversal_deg` from the furthest stretch of the
        // phase. The catch itself runs its ΔT whatever the motion: a reflex burst is not called
        // off, and a strong catch makes the limb yield against the examiner's hand.
        self.peak_deg = match self.state {
            State::Pre { .. } | State::Post { .. } => self.peak_deg.max(s),
            _ => s,
        };
        let reversed = v < -p.reversal_dps && s < self.peak_deg - p.reversal_deg;
        // Transitions.
        let prev_state = self.state;
        self.state = match self.state {
            State::Rest if v > p.motion_start_dps => State::Pre {
                start_s: t_s,
                start_deg: s,
                gated_out: false,
            },
            State::Pre { .. } | State::Post { .. } if reversed => State::Reset {
                start_s: t_s,
                terminal_nm: self.last_nm,
            },
            // The stretch starts when the limb last got moving: a limb that comes to rest (or
            // settles back a little) before the stretch re-anchors the mean speed of (4.4).
            State::Pre {
                gated_out: false, ..
            } if v <= p.motion_start_dps && s < p.catch_angle_deg[i] => State::Pre {
                start_s: t_s,
                start_deg: s,
                gated_out: false,
            },
            State::Pre {
                start_s,
                start_deg,
                gated_out: false,
            } if s >= p.catch_angle_deg[i] => {
                let avg_dps = self.pre_avg_dps(s, t_s, start_s, start_deg);
                if avg_dps >= p.velocity_gate_dps {
                    // (4.4): fast enough — catch.
                    self.catch_reported = false;
                    State::Catch {
                        start_s: t_s,
                        duration_s: p.d_deg[i] / avg_dps, // ΔTcatch = D / θ̇pre_avg
                        pre_end_nm: p.pre_damping_nm_per_dps * v,
                        amplitude_nm: self.amplitude_nm(v),
                    }
                } else {
                    // Too slow: no catch on this stretch.
                    State::Pre {
                        start_s,
                        start_deg,
                        gated_out: true,
                    }
                }
            }
            State::Catch {
                start_s,
                duration_s,
                pre_end_nm,
                amplitude_nm,
            } if t_s - start_s >= duration_s => State::Post {
                start_deg: s,
                // Q of the catch as it was reached: all of it, unless a catch driven by the
                // stretch met a limb that stopped inside its onset.
                catch_end_nm: self.released_nm(
                    pre_end_nm,
                    if self.angle_driven() {
                        self.edge_nm
                    } else {
                        amplitude_nm
                    },
                ),
            },
            State::Reset { .. } if v > p.motion_start_dps => State::Pre {
                start_s: t_s,
                start_deg: s,
                gated_out: false,
            },
            other => other,
        };

        // Torque of the (new) phase, in stretch coordinates.
        let entered = std::mem::discriminant(&prev_state) != std::mem::discriminant(&self.state);
        let mut tau = match self.state {
            State::Rest | State::Pre { .. } => {
                self.edge_nm = 0.0;
                p.pre_damping_nm_per_dps * v // (4.3)
            }
            State::Catch {
                pre_end_nm,
                amplitude_nm,
                ..
            } => {
                if entered {
                    self.ramp = (0.0, amplitude_nm, t_s - self.dt_s);
                    self.edge_start_deg = p.catch_angle_deg[i];
                    self.edge_far_deg = s;
                    self.edge_speed_dps = v.max(0.0);
                    if p.edge_ms[i] <= 0.0 && !self.angle_driven() {
                        self.step_now_nm = amplitude_nm;
                    }
                }
                self.edge_nm = self.edge_at(s, t_s, false);
                // The catch as rendered: reported where its torque has reached 90 %.
                if !self.catch_reported && self.edge_nm >= 0.9 * amplitude_nm {
                    self.catch_reported = true;
                    onset = Some(CatchOnset {
                        angle_deg: elbow_deg,
                        stretch_velocity_dps: v,
                    });
                }
                pre_end_nm + self.edge_nm // (4.5), δ = 1
            }
            State::Post {
                start_deg,
                catch_end_nm,
            } => {
                // (4.5) δ = Q, then (4.6); the edge smooths the release.
                if entered {
                    // From the torque the catch had (τpre_end + its edge) to the release.
                    let from = match prev_state {
                        State::Catch { pre_end_nm, .. } => pre_end_nm + self.edge_nm,
                        _ => self.edge_nm,
                    };
                    self.ramp = (from, catch_end_nm, t_s - self.dt_s);
                    self.edge_start_deg = s;
                    self.edge_far_deg = s;
                }
                self.edge_nm = self.edge_at(s, t_s, true);
                p.k_post_nm_per_deg[i] * (s - start_deg) + p.b_post_nm_per_dps * v + self.edge_nm
            }
            State::Reset {
                start_s,
                terminal_nm,
            } => {
                terminal_nm * (-p.beta_per_s * (t_s - start_s)).exp() // (4.7)
            }
        };
        // (4.6) software ROM bumper beyond θROM, whatever the phase.
        let rom = p.rom_deg[i];
        if s > rom {
            tau += p.k_rom_nm_per_deg * (s - rom) + p.b_rom_nm_per_dps * v.max(0.0);
        }
        if !matches!(self.state, State::Reset { .. }) {
            self.last_nm = tau;
        }
        let sign = match self.muscle {
            Muscle::Biceps => 1.0,
            Muscle::Triceps => -1.0,
        };
        (sign * tau, onset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{BehaviorParams, behavior_set};
    use std::f64::consts::PI;

    const DT: f64 = 1e-3;

    fn params() -> SpasticityParams {
        match behavior_set("arm-default").unwrap().behavior {
            BehaviorParams::Arm(a) => a.spasticity,
            BehaviorParams::Ankle(_) => unreachable!("arm set"),
        }
    }

    /// Drives the model along a raised-cosine stretch from `from` to `to` in `secs`, then
    /// back; returns the catch onsets and the torque trace (one entry per tick).
    fn stretch(
        muscle: Muscle,
        mas: u8,
        from: f64,
        to: f64,
        secs: f64,
    ) -> (Vec<CatchOnset>, Vec<f64>) {
        let (onsets, torque, _) = stretch_legs(muscle, mas, from, to, secs, 2.0);
        (onsets, torque)
    }

    fn stretch_legs(
        muscle: Muscle,
        mas: u8,
        from: f64,
        to: f64,
        secs: f64,
        legs: f64,
    ) -> (Vec<CatchOnset>, Vec<f64>, Vec<f64>) {
        let mut m = Spasticity::new(params(), muscle, mas, DT);
        let (mut onsets, mut torque, mut angle) = (vec![], vec![], vec![]);
        let n = (legs * secs / DT) as usize;
        for k in 0..n {
            let t = k as f64 * DT;
            let u = (t / secs).min(2.0);
            let (pos, vel) = if u <= 1.0 {
                (
                    from + (to - from) * (1.0 - (PI * u).cos()) / 2.0,
                    (to - from) * PI / (2.0 * secs) * (PI * u).sin(),
                )
            } else {
                (
                    to + (from - to) * (1.0 - (PI * (u - 1.0)).cos()) / 2.0,
                    (from - to) * PI / (2.0 * secs) * (PI * (u - 1.0)).sin(),
                )
            };
            let (tau, onset) = m.step(t, pos, vel);
            torque.push(tau);
            angle.push(pos);
            onsets.extend(onset);
        }
        (onsets, torque, angle)
    }

    #[test]
    fn catches_at_the_catch_angle_only_when_fast() {
        let p = params();
        for mas in 1..=4u8 {
            let (onsets, torque) = stretch(Muscle::Biceps, mas, 45.0, 150.0, 1.0);
            assert_eq!(onsets.len(), 1, "MAS {mas}");
            let want = p.catch_angle_deg[usize::from(mas - 1)];
            assert!(
                (onsets[0].angle_deg - want).abs() <= 3.0,
                "MAS {mas}: {:?}",
                onsets[0]
            );
            // The catch lifts the torque well above the pre-catch damping.
            let peak = torque.iter().cloned().fold(f64::MIN, f64::max);
            assert!(peak > 3.0, "MAS {mas} peak {peak}");
            // A slow stretch (< 60 °/s on average) never catches: inside the ROM only the
            // pre-catch damping is felt (beyond θROM the bumper pushes back).
            let (onsets, torque, angle) = stretch_legs(Muscle::Biceps, mas, 45.0, 150.0, 4.0, 2.0);
            assert!(onsets.is_empty(), "MAS {mas} slow");
            let rom = p.rom_deg[usize::from(mas - 1)];
            let peak = torque
                .iter()
                .zip(&angle)
                .filter(|(_, a)| **a < rom)
                .map(|(t, _)| *t)
                .fold(f64::MIN, f64::max);
            assert!(peak < 1.0, "MAS {mas} slow peak {peak}");
        }
    }

    /// Issue 19: (4.5) as the seed defines it. At the seed's stretch speeds (150 °/s, the
    /// protocol's 1 s stretch) the rendered torque has 90 % of the catch `H θ̇` within 3° past
    /// θcatch, drops within 3° of stretch after ΔTcatch = D / θ̇avg to within 10 % of the
    /// release `Q H θ̇`, and the catch is reported at the angle its torque arrived — at the
    /// seed's speeds, slow and fast (the onset is a function of the stretch, so its angle
    /// does not depend on the speed).
    #[test]
    fn the_catch_and_release_arrive_within_3_degrees() {
        let p = params();
        for (mas, speed_dps) in (1..=4u8).flat_map(|m| [(m, 100.0_f64), (m, 150.0), (m, 250.0)]) {
            let i = usize::from(mas - 1);
            for muscle in [Muscle::Biceps, Muscle::Triceps] {
                let mut m = Spasticity::new(p, muscle, mas, DT);
                let sign = if muscle == Muscle::Biceps { 1.0 } else { -1.0 };
                let (mut onset, mut catch_t, mut at_3deg, mut after_release) =
                    (None, None, None, None);
                let amplitude = p.h_nm_per_rad_s[i] * speed_dps.to_radians();
                let pre_end = p.pre_damping_nm_per_dps * speed_dps;
                let release = pre_end + p.q[i] * amplitude;
                let catch_deg = p.catch_angle_deg[i];
                let rom = p.rom_deg[i];
                let duration_s = p.d_deg[i] / speed_dps;
                let settle_s = 3.0 / speed_dps;
                for k in 0..1200 {
                    let t = k as f64 * DT;
                    // Stretch coordinates 45° → (ROM), at constant speed.
                    let s = (45.0 + speed_dps * t).min(rom - 1.0);
                    let v = if s < rom - 1.0 { speed_dps } else { 0.0 };
                    let (elbow, elbow_v) = match muscle {
                        Muscle::Biceps => (s, v),
                        Muscle::Triceps => (p.mirror_sum_deg - s, -v),
                    };
                    let (tau, o) = m.step(t, elbow, elbow_v);
                    let tau = sign * tau;
                    if let Some(o) = o {
                        onset = Some(o.angle_deg);
                    }
                    if catch_t.is_none()
                        && matches!(m.phase(), SpPhase::CatchOnset | SpPhase::Catch)
                    {
                        catch_t = Some(t);
                    }
                    if at_3deg.is_none() && s >= catch_deg + 3.0 {
                        at_3deg = Some(tau);
                    }
                    if let Some(t0) = catch_t
                        && after_release.is_none()
                        && t >= t0 + duration_s + settle_s
                        && v > 0.0
                    {
                        after_release = Some(tau);
                    }
                }
                let at_3deg = at_3deg.unwrap();
                assert!(
                    at_3deg - pre_end >= 0.9 * amplitude,
                    "MAS {mas} {muscle:?}: {at_3deg} Nm at θcatch + 3°, catch {amplitude}"
                );
                // Past the release, (4.6) adds the post-catch damping and stiffness.
                let want = release + p.b_post_nm_per_dps * speed_dps + p.k_post_nm_per_deg[i] * 3.0;
                // (MAS 1's release, 60° past its 110° catch, lies beyond the ROM.)
                if catch_deg + p.d_deg[i] + 3.0 < rom - 1.0 {
                    let after = after_release.expect("released inside the ROM");
                    assert!(
                        (after - want).abs() <= 0.1 * (amplitude - p.q[i] * amplitude),
                        "MAS {mas} {muscle:?} at {speed_dps} °/s: {after} Nm 3° after ΔT, release {want}"
                    );
                }
                let onset = onset.expect("a catch");
                let onset_s = match muscle {
                    Muscle::Biceps => onset,
                    Muscle::Triceps => p.mirror_sum_deg - onset,
                };
                assert!(
                    (catch_deg..=catch_deg + 3.0).contains(&onset_s),
                    "MAS {mas} {muscle:?}: reported at {onset_s}°, θcatch {catch_deg}°"
                );
            }
        }
    }

    /// The onset follows the stretch: a limb stopped 1° past θcatch holds a partial catch
    /// (the reflex grows with the stretch past its threshold); a limb held still after
    /// ΔTcatch is released all the same, within RELEASE_TIME_FACTOR times the onset's
    /// duration; with `onset_deg` 0 the set's edges are (4.5)'s steps in time again.
    #[test]
    fn the_onset_follows_the_stretch_and_a_held_limb_is_released() {
        let p = params();
        let mas = 3u8;
        let i = usize::from(mas - 1);
        let speed_dps = 150.0;
        let catch_deg = p.catch_angle_deg[i];
        let amplitude = p.h_nm_per_rad_s[i] * f64::to_radians(speed_dps);
        let pre_end = p.pre_damping_nm_per_dps * speed_dps;
        // Stretch at 150 °/s to θcatch + 1°, then hold still.
        let run = |p: SpasticityParams| {
            let mut m = Spasticity::new(p, Muscle::Biceps, mas, DT);
            let stop_deg = catch_deg + 1.0;
            let mut trace = vec![];
            for k in 0..3000 {
                let t = k as f64 * DT;
                let s = (45.0 + speed_dps * t).min(stop_deg);
                let v = if s < stop_deg { speed_dps } else { 0.0 };
                trace.push((t, m.step(t, s, v).0, m.phase()));
            }
            trace
        };
        let trace = run(p);
        let caught = trace
            .iter()
            .find(|(_, _, ph)| matches!(ph, SpPhase::CatchOnset | SpPhase::Catch))
            .unwrap()
            .0;
        // 1° of the onset: 0.5 (1 − cos(π / onset_deg)) of the catch.
        let x = 1.0 / p.onset_deg[i];
        let edge = amplitude * 0.5 * (1.0 - (std::f64::consts::PI * x).cos());
        let partial = pre_end + edge;
        let held = trace
            .iter()
            .find(|(t, _, _)| *t > caught + 0.05)
            .map(|(_, tau, _)| *tau)
            .unwrap();
        assert!(
            (held - partial).abs() < 0.05 * amplitude,
            "held 1° past θcatch: {held} Nm, expected the partial catch {partial} Nm"
        );
        // ΔT = D / mean speed after the catch; then the release runs on by time.
        let duration_s = p.d_deg[i] / speed_dps;
        let onset_s = p.onset_deg[i] / speed_dps;
        let released_by = caught + duration_s + RELEASE_TIME_FACTOR * onset_s + 0.01;
        let (_, after, phase) = *trace.iter().find(|(t, _, _)| *t >= released_by).unwrap();
        assert_eq!(phase, SpPhase::PostCatch);
        // Released to Q of the catch it reached.
        let release = pre_end + p.q[i] * edge;
        assert!(
            (after - release).abs() < 0.05 * amplitude,
            "a held limb {after} Nm at {released_by:.3} s, release {release} Nm"
        );
        // onset_deg 0: the step of v3.
        let mut steps = p;
        steps.onset_deg = [0.0; 4];
        let trace = run(steps);
        let first = trace
            .iter()
            .find(|(_, _, ph)| matches!(ph, SpPhase::CatchOnset | SpPhase::Catch))
            .unwrap()
            .1
            - pre_end;
        assert!(
            (first - amplitude).abs() < 0.05 * amplitude,
            "a step: {first} Nm on the catch's first tick, catch {amplitude} Nm"
        );
    }

    #[test]
    fn triceps_catches_on_flexion_with_negative_torque() {
        let (onsets, torque) = stretch(Muscle::Triceps, 2, 150.0, 45.0, 1.0);
        assert_eq!(onsets.len(), 1);
        assert!(
            (onsets[0].angle_deg - (195.0 - 80.0)).abs() <= 3.0,
            "{:?}",
            onsets[0]
        );
        let min = torque.iter().cloned().fold(f64::MAX, f64::min);
        assert!(min < -3.0);
        // Extension does not stretch the triceps (only the way back would).
        let (onsets, _, _) = stretch_legs(Muscle::Triceps, 2, 45.0, 150.0, 1.0, 1.0);
        assert!(onsets.is_empty());
    }

    #[test]
    fn release_drops_to_q_and_reset_decays() {
        let p = params();
        let (_, torque, angle) = stretch_legs(Muscle::Biceps, 3, 45.0, 150.0, 1.0, 2.0);
        let peak = torque.iter().cloned().fold(f64::MIN, f64::max);
        // After the catch (MAS 3: Q = 0.4, ΔT = D/θ̇avg ≈ 0.33 s) the tone is released.
        let after = torque[850];
        assert!(after < 0.6 * peak, "after {after} peak {peak}");
        // Still held at the turn: a reversal is `reversal_deg` back from the furthest stretch.
        assert!(torque[1010] > 0.5 * after, "{}", torque[1010]);
        // Once the arm has reversed, the torque decays to nothing within ~5/β.
        let reversed = (1000..angle.len())
            .find(|&k| angle[k] < 150.0 - p.reversal_deg)
            .unwrap();
        let back = torque[reversed + (5.0 / p.beta_per_s / DT) as usize + 20];
        assert!(back.abs() < 0.05, "{back}");
    }

    /// The time-driven rate `C_FF` feeds forward, now and ahead: over the catch it adds up to
    /// the catch's step (H θ̇, (4.5)); near the end of ΔTcatch, looking ahead already sees
    /// the release step; in the reset, the rate ahead is the decay (4.7) that much further on.
    #[test]
    fn the_time_driven_rate_is_known_ahead() {
        // The time-driven edges (v3's steps): `onset_deg` 0.
        let mut p = params();
        p.onset_deg = [0.0; 4];
        let secs = 1.0;
        let mut m = Spasticity::new(p, Muscle::Biceps, 3, DT);
        let (mut catch_rise, mut amplitude) = (0.0, None);
        let (mut saw_release_ahead, mut saw_reset) = (false, false);
        let (mut release_ahead, mut pre_end) = (0.0, 0.0);
        for k in 0..(2.0 * secs / DT) as usize {
            let t = k as f64 * DT;
            let u = t / secs;
            let (pos, vel) = if u <= 1.0 {
                (
                    45.0 + 105.0 * (1.0 - (PI * u).cos()) / 2.0,
                    105.0 * PI / (2.0 * secs) * (PI * u).sin(),
                )
            } else {
                (
                    150.0 - 105.0 * (1.0 - (PI * (u - 1.0)).cos()) / 2.0,
                    -105.0 * PI / (2.0 * secs) * (PI * (u - 1.0)).sin(),
                )
            };
            m.step(t, pos, vel);
            match m.state {
                State::Catch {
                    start_s,
                    duration_s,
                    amplitude_nm,
                    pre_end_nm,
                } => {
                    amplitude = Some(amplitude_nm);
                    pre_end = pre_end_nm;
                    catch_rise += m.time_rate_at_nm_s(t) * DT;
                    let left_s = start_s + duration_s - t;
                    if left_s > 0.0 && left_s < 0.030 {
                        // The catch step is long done; 10 ms ahead lies the release step.
                        assert_eq!(m.time_rate_at_nm_s(t), 0.0);
                        release_ahead += m.time_rate_at_nm_s(t + 0.010) * DT;
                        saw_release_ahead = true;
                    }
                }
                State::Reset { .. } => {
                    let now = m.time_rate_at_nm_s(t);
                    let ahead = m.time_rate_at_nm_s(t + 0.010);
                    assert!(now <= 0.0);
                    assert!((ahead - now * (-p.beta_per_s * 0.010).exp()).abs() < 1e-9);
                    saw_reset = true;
                }
                _ => {}
            }
        }
        let amplitude = amplitude.expect("MAS 3 catches on a 1 s stretch");
        assert!(
            (catch_rise - amplitude).abs() < 0.02 * amplitude,
            "{catch_rise} vs {amplitude}"
        );
        assert!(saw_release_ahead && saw_reset);
        // Seen 10 ms ahead, the release step takes the catch (τpre_end + H θ̇, δ = 1) to the
        // release τpre_end + Q H θ̇ (4.5) the post-catch phase (4.6) carries on from; the
        // phase's own b_post θ̇ is velocity-driven, not fed forward.
        let drop = pre_end + p.q[2] * amplitude - amplitude;
        assert!(
            (release_ahead - drop).abs() < 0.02 * amplitude,
            "{release_ahead} vs {drop}"
        );
    }

    /// The stretch-driven rate `C_FF` feeds forward (arm-default's onset over the stretch): at
    /// a constant stretch speed it adds up, over the stretch, to the catch's H θ̇ (4.5) and
    /// then to the release down to Q of it; taken ahead it starts before θcatch (by the lead
    /// at that speed: the drive must start building the catch before the limb gets there),
    /// for the triceps with the opposite sign; a stretch too slow for (4.4) foresees nothing.
    #[test]
    fn the_stretch_driven_rate_adds_up_to_the_catch_and_comes_ahead() {
        let p = params();
        let mas = 2u8;
        let i = usize::from(mas - 1);
        let speed_dps = 150.0;
        let lead_s = 0.010;
        for muscle in [Muscle::Biceps, Muscle::Triceps] {
            let sign = if muscle == Muscle::Biceps { 1.0 } else { -1.0 };
            let mut m = Spasticity::new(p, muscle, mas, DT);
            let (mut rise, mut fall, mut first_deg) = (0.0, 0.0, None);
            let mut amplitude = None;
            for k in 0..900 {
                let t = k as f64 * DT;
                let s = (45.0 + speed_dps * t).min(149.0);
                let v = if s < 149.0 { speed_dps } else { 0.0 };
                let (elbow, elbow_v) = match muscle {
                    Muscle::Biceps => (s, v),
                    Muscle::Triceps => (p.mirror_sum_deg - s, -v),
                };
                m.step(t, elbow, elbow_v);
                let rate = sign * m.stretch_rate_at_nm_s(t, elbow, elbow_v, 0.0, 0.0);
                let ahead = sign * m.stretch_rate_at_nm_s(t, elbow, elbow_v, lead_s, 0.0);
                assert!(rate.is_finite() && ahead.is_finite());
                if ahead != 0.0 && first_deg.is_none() {
                    first_deg = Some(s);
                }
                if let State::Catch { amplitude_nm, .. } = m.state {
                    amplitude = Some(amplitude_nm);
                }
                if rate > 0.0 {
                    rise += rate * DT;
                } else {
                    fall += rate * DT;
                }
            }
            let amplitude = amplitude.expect("a catch at 150 °/s");
            // The raised cosine sampled once a tick: within a tick's share of the onset.
            let tick_share = speed_dps * DT / p.onset_deg[i];
            assert!(
                (rise - amplitude).abs() <= tick_share * amplitude,
                "{muscle:?}: rise {rise} vs the catch {amplitude}"
            );
            let drop = (p.q[i] - 1.0) * amplitude;
            assert!(
                (fall - drop).abs() <= tick_share * amplitude,
                "{muscle:?}: fall {fall} vs the release {drop}"
            );
            let first = first_deg.expect("the catch foreseen");
            let early = p.catch_angle_deg[i] - speed_dps * lead_s;
            assert!(
                (first - early).abs() <= speed_dps * DT + 1e-9,
                "{muscle:?}: foreseen from {first}°, want {early}°"
            );
        }
        // Too slow for (4.4): no catch coming, nothing foreseen.
        let mut m = Spasticity::new(p, Muscle::Biceps, mas, DT);
        for k in 0..6000 {
            let t = k as f64 * DT;
            let s = 45.0 + 20.0 * t;
            m.step(t, s, 20.0);
            assert_eq!(m.stretch_rate_at_nm_s(t, s, 20.0, lead_s, 1e-3), 0.0);
        }
        // Edges in time (`onset_deg` 0): nothing driven by the stretch.
        let mut q = p;
        q.onset_deg = [0.0; 4];
        let mut m = Spasticity::new(q, Muscle::Biceps, mas, DT);
        for k in 0..900 {
            let t = k as f64 * DT;
            let s = (45.0 + speed_dps * t).min(149.0);
            m.step(t, s, speed_dps);
            assert_eq!(m.stretch_rate_at_nm_s(t, s, speed_dps, lead_s, 1e-3), 0.0);
        }
    }
}
