//! Achilles deep tendon reflex, DTR 2–4 (seed ch. 3).
//!
//! Before a tap the foot renders its own dynamics and a joint impedance ((3.1), (3.2)). The
//! load cell's ADC is calibrated (`F = 0.56·ADC − 0.011`) and low-passed by a 4th-order
//! Butterworth at 20 Hz; a tap is valid when the filtered force passes the level's threshold
//! while the ankle is between 10° DF and neutral and the hammer is on the 2 cm × 1 cm sweet
//! spot. A valid tap feeds the reflex model the mock input (13 N for 15 ms), not the raw
//! signal: 40 ms delay → gain G → p/(s+p) → ωn²/(s²+2ζωn s+ωn²) (fig. 3.3A), and (3.3) adds
//! the reflex torque (plantarflexion, positive) to the pre-tap terms. DTR 4 adds two 6 Hz
//! clonus beats.

use super::{ModelEvent, ModelInput, Rendered, TapReject};
use crate::params::DtrParams;
use dsp::{Biquad, Butterworth4, DelayLine};
use protocol::Phase;
use std::f64::consts::PI;

const G: f64 = 9.81;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TendonReflex {
    p: DtrParams,
    dt_s: f64,
    /// Index 0, 1, 2 for DTR 2, 3, 4.
    level: usize,
    force_filter: Butterworth4,
    in_tap: bool,
    tap_decided: bool,
    tap_peak_n: f64,
    /// A tap decided at its threshold crossing whose event waits for the filtered force's
    /// peak: the verdict (`None` = valid) and the ankle angle at the crossing.
    pending: Option<(Option<TapReject>, f64)>,
    refractory_until_s: f64,
    mock_ticks_left: u32,
    delay: DelayLine,
    first_order: Biquad,
    second_order: Biquad,
    accepted_at_s: Option<f64>,
    reflex_nm: f64,
}

impl TendonReflex {
    /// `level` is the DTR grade, 2–4 (clamped).
    pub fn new(p: DtrParams, level: u8, dt_s: f64) -> Self {
        let pole = p.first_order_pole_rad_s;
        let wn = p.omega_n_rad_s;
        Self {
            p,
            dt_s,
            level: usize::from(level.clamp(2, 4) - 2),
            force_filter: Butterworth4::new(p.tap_filter_hz, dt_s),
            in_tap: false,
            tap_decided: false,
            tap_peak_n: 0.0,
            pending: None,
            refractory_until_s: f64::NEG_INFINITY,
            mock_ticks_left: 0,
            delay: DelayLine::new((p.delay_ms * 1e-3 / dt_s).round() as usize),
            // p/(s+p), written as a biquad with zero s² terms.
            first_order: Biquad::from_s([0.0, 0.0, pole], [0.0, 1.0, pole], dt_s),
            second_order: Biquad::from_s(
                [0.0, 0.0, wn * wn],
                [1.0, 2.0 * p.zeta * wn, wn * wn],
                dt_s,
            ),
            accepted_at_s: None,
            reflex_nm: 0.0,
        }
    }

    /// The calibrated, filtered tap force (N) of the last step.
    pub fn reflex_torque_nm(&self) -> f64 {
        self.reflex_nm
    }

    /// (3.1) `τd = If θ̈ − mf g l cos θ + τimp`, (3.2) `τimp = Kp(θeq − θ) − Kd θ̇`, with the
    /// seed's signs: τd is the torque command the ankle's SEA tracks with its spring torque
    /// (2.4) (`sim-ankle.toml` [control]). At the −5° tap posture it is 3.30 − 0.72 = 2.58 Nm
    /// of plantarflexion (1.82 Nm at neutral): the benchtop's "roughly 2 Nm" with the foot
    /// held near neutral (seed 3.4). Read with the spring torque as the command, the signs
    /// make sense: the trainer's foot carries its own weight and inertia (matched to If, mf,
    /// section 3.3D), so the spring takes them off and the hand feels `τimp` plus the
    /// foot's real dynamics. v1 flipped both terms (reading them as the trainee's torque)
    /// and rendered 4.0 Nm at −5°.
    fn pre_tap_nm(&self, i: &ModelInput) -> f64 {
        let p = &self.p;
        let th = i.angle_deg.to_radians();
        let inertia = p.foot_inertia_kgm2 * i.accel_dps2.to_radians();
        let gravity = -p.foot_mass_kg * G * p.foot_com_m * th.cos();
        let impedance = p.kp_nm_per_deg * (p.equilibrium_deg - i.angle_deg)
            - p.kd_nm_s_per_rad * i.velocity_dps.to_radians(); // (3.2)
        inertia + gravity + impedance // (3.1)
    }

    fn judge(&self, i: &ModelInput) -> Option<TapReject> {
        let p = &self.p;
        if i.t_s < self.refractory_until_s {
            return Some(TapReject::Refractory);
        }
        if !(p.tap_angle_min_deg..=p.tap_angle_max_deg).contains(&i.angle_deg) {
            return Some(TapReject::OffAngle);
        }
        let [along, across] = i.tap_position_mm;
        if along.abs() > p.sweet_spot_length_mm / 2.0 || across.abs() > p.sweet_spot_width_mm / 2.0
        {
            return Some(TapReject::OffSpot);
        }
        None
    }

    pub fn step(&mut self, i: &ModelInput) -> (Rendered, Option<ModelEvent>) {
        let p = self.p;
        let mut event = None;
        let force_n = self
            .force_filter
            .step(p.adc_gain_n_per_count * i.tap_adc + p.adc_offset_n);
        let threshold_n = p.tap_threshold_n[self.level];
        if !self.in_tap && force_n > p.tap_release_n {
            self.in_tap = true;
            self.tap_decided = false;
            self.tap_peak_n = force_n;
        }
        if self.in_tap {
            // The filtered force has turned down (or the tap is over): its peak is known, and
            // the decided tap's event carries it — not the force at the threshold crossing.
            if let Some((verdict, angle_deg)) = self.pending
                && (force_n < self.tap_peak_n || force_n < p.tap_release_n)
            {
                self.pending = None;
                let peak_force_n = self.tap_peak_n;
                event = Some(match verdict {
                    None => ModelEvent::ValidTap {
                        peak_force_n,
                        angle_deg,
                    },
                    Some(reason) => ModelEvent::InvalidTap {
                        reason,
                        peak_force_n,
                        angle_deg,
                    },
                });
            }
            self.tap_peak_n = self.tap_peak_n.max(force_n);
            if !self.tap_decided && force_n > threshold_n {
                // Decided at the crossing: a valid tap starts the mock input now, so the
                // reflex's 40 ms delay counts from here.
                self.tap_decided = true;
                let verdict = self.judge(i);
                if verdict.is_none() {
                    self.mock_ticks_left = (p.mock_duration_ms * 1e-3 / self.dt_s).round() as u32;
                    self.refractory_until_s = i.t_s + p.tap_refractory_ms * 1e-3;
                    self.accepted_at_s = Some(i.t_s);
                    event = Some(ModelEvent::TapAccepted {
                        angle_deg: i.angle_deg,
                    });
                }
                self.pending = Some((verdict, i.angle_deg));
            }
            if force_n < p.tap_release_n {
                self.in_tap = false;
                if !self.tap_decided {
                    event = Some(ModelEvent::InvalidTap {
                        reason: TapReject::TooWeak,
                        peak_force_n: self.tap_peak_n,
                        angle_deg: i.angle_deg,
                    });
                }
            }
        }

        // The mock input, not the measured force, drives the reflex model.
        let mock_n = if self.mock_ticks_left > 0 {
            self.mock_ticks_left -= 1;
            p.mock_force_n
        } else {
            0.0
        };
        let delayed = self.delay.step(mock_n);
        let gained = p.gain_nm_per_n[self.level] * delayed;
        self.reflex_nm = self.second_order.step(self.first_order.step(gained));

        // DTR 4: two clonus beats superimposed after the reflex peak.
        let mut beats_nm = 0.0;
        if self.level == 2
            && let Some(t0) = self.accepted_at_s
        {
            let tb = i.t_s - t0 - p.dtr4_clonus_start_ms * 1e-3;
            let dur = f64::from(p.dtr4_clonus_beats) / p.dtr4_clonus_frequency_hz;
            if tb >= 0.0 && tb < dur {
                beats_nm =
                    p.dtr4_clonus_amplitude_nm * (2.0 * PI * p.dtr4_clonus_frequency_hz * tb).sin();
            }
        }
        let reflex_total = self.reflex_nm + beats_nm;
        let torque_nm = self.pre_tap_nm(i) + reflex_total; // (3.3)
        let active = self.accepted_at_s.is_some_and(|t0| i.t_s - t0 < 1.0);
        (
            Rendered {
                torque_nm,
                muscle_torque_nm: torque_nm,
                time_rate_nm_s: None,
                stretch_rate_nm_s: 0.0,
                phase: if active { Phase::Reflex } else { Phase::PreTap },
            },
            event,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{BehaviorParams, behavior_set};

    const DT: f64 = 1e-3;

    fn params() -> DtrParams {
        match behavior_set("ankle-day2").unwrap().behavior {
            BehaviorParams::Ankle(a) => a.dtr,
            BehaviorParams::Arm(_) => unreachable!("ankle set"),
        }
    }

    /// Taps a still foot at `angle_deg` with a 15 ms half-sine of `peak_n` at t = 0.5 s and
    /// returns (reflex torque above baseline per tick, events).
    fn tap(
        level: u8,
        angle_deg: f64,
        peak_n: f64,
        pos_mm: [f64; 2],
    ) -> (Vec<f64>, Vec<(usize, ModelEvent)>) {
        let p = params();
        let mut m = TendonReflex::new(p, level, DT);
        let mut out = vec![];
        let mut events = vec![];
        let mut baseline = None;
        for k in 0..2500 {
            let t = k as f64 * DT;
            let dt_tap = t - 0.5;
            let force = if (0.0..0.015).contains(&dt_tap) {
                peak_n * (PI * dt_tap / 0.015).sin()
            } else {
                0.0
            };
            // The simulated load cell's sensitivity (see sim-ankle.toml): the calibration
            // was fitted on filtered impact peaks, so it reads a 15 ms tap's true peak.
            let adc = force * 4.1;
            let (r, e) = m.step(&ModelInput {
                t_s: t,
                angle_deg,
                tap_adc: adc,
                tap_position_mm: pos_mm,
                ..Default::default()
            });
            if k == 499 {
                baseline = Some(r.torque_nm);
            }
            out.push(r.torque_nm - baseline.unwrap_or(r.torque_nm));
            if let Some(e) = e {
                events.push((k, e));
            }
        }
        (out, events)
    }

    fn peak(xs: &[f64]) -> (usize, f64) {
        xs.iter()
            .enumerate()
            .fold((0, f64::MIN), |a, (i, &x)| if x > a.1 { (i, x) } else { a })
    }

    #[test]
    fn dtr2_peaks_at_2_nm_and_the_levels_keep_their_ratios() {
        let (t2, e2) = tap(2, -5.0, 20.0, [0.0, 0.0]);
        assert!(matches!(e2[0].1, ModelEvent::TapAccepted { .. }), "{e2:?}");
        assert!(matches!(e2[1].1, ModelEvent::ValidTap { .. }), "{e2:?}");
        let (k2, p2) = peak(&t2);
        assert!((p2 - 2.0).abs() <= 0.1, "DTR 2 peak {p2}");
        // Rise ≈ 200 ms after the 40 ms delay (fig. 3.7).
        let accepted = e2[0].0;
        let rise_ms = (k2 - accepted) as f64;
        assert!(
            (200.0..=280.0).contains(&rise_ms),
            "peak {rise_ms} ms after the tap"
        );
        let (t3, _) = tap(3, -5.0, 20.0, [0.0, 0.0]);
        let (_, p3) = peak(&t3);
        assert!((p3 / p2 - 8.0 / 6.0).abs() < 0.02, "DTR3/DTR2 {}", p3 / p2);
        // DTR 4's ratio is measured on the reflex before its clonus beats start.
        let (t4, _) = tap(4, -5.0, 20.0, [0.0, 0.0]);
        let (_, p4) = peak(&t4[..accepted + 290]);
        assert!((p4 / p2 - 16.5 / 6.0).abs() < 0.05, "DTR4/DTR2 {}", p4 / p2);
    }

    /// Issue 19: (3.1) with the seed's signs. At the −5° tap posture, still, the pre-tap
    /// command is `Kp(θeq − θ) − mf g l cos θ` = 0.15·22 − 1.06·9.81·0.07·cos 5° = 2.58 Nm
    /// (the benchtop's "roughly 2 Nm"; 4.0 Nm with the terms flipped); a dorsiflexing
    /// acceleration (negative θ̈) lowers it by If·θ̈.
    #[test]
    fn the_pre_tap_torque_has_the_seeds_signs() {
        let p = params();
        let m = TendonReflex::new(p, 2, DT);
        let at = |accel_dps2: f64| {
            m.pre_tap_nm(&ModelInput {
                angle_deg: -5.0,
                accel_dps2,
                ..Default::default()
            })
        };
        let want = p.kp_nm_per_deg * (p.equilibrium_deg + 5.0)
            - p.foot_mass_kg * G * p.foot_com_m * 5f64.to_radians().cos();
        assert!((want - 2.58).abs() < 0.01, "{want}");
        assert!(
            (at(0.0) - want).abs() <= 0.1 * want,
            "{} vs {want}",
            at(0.0)
        );
        let inertia = at(-1000.0) - at(0.0);
        assert!(
            (inertia + p.foot_inertia_kgm2 * 1000f64.to_radians()).abs() < 1e-9,
            "{inertia}"
        );
    }

    /// Issue 19: the valid tap's event reports the filtered force's peak (what the technique
    /// metric and the seed's "peak tap force" mean), not the force when it crossed 13 N.
    #[test]
    fn a_valid_tap_reports_its_peak_force() {
        let (_, e) = tap(2, -5.0, 30.0, [0.0, 0.0]);
        // The same 20 Hz Butterworth over the same calibrated signal gives the peak.
        let p = params();
        let mut f = Butterworth4::new(p.tap_filter_hz, DT);
        let filtered_peak = (0..2500)
            .map(|k| {
                let dt_tap = k as f64 * DT - 0.5;
                let force = if (0.0..0.015).contains(&dt_tap) {
                    30.0 * (PI * dt_tap / 0.015).sin()
                } else {
                    0.0
                };
                f.step(p.adc_gain_n_per_count * force * 4.1 + p.adc_offset_n)
            })
            .fold(f64::MIN, f64::max);
        let valid: Vec<f64> = e
            .iter()
            .filter_map(|(_, ev)| match ev {
                ModelEvent::ValidTap { peak_force_n, .. } => Some(*peak_force_n),
                _ => None,
            })
            .collect();
        assert_eq!(valid.len(), 1, "{e:?}");
        assert!(
            (valid[0] - filtered_peak).abs() < 1e-9,
            "{} vs peak {filtered_peak}",
            valid[0]
        );
        assert!(filtered_peak > 20.0, "{filtered_peak}");
        // Off the spot the refusal carries the peak too.
        let (_, e) = tap(2, -5.0, 30.0, [15.0, 0.0]);
        assert!(
            matches!(e[0].1, ModelEvent::InvalidTap { peak_force_n, .. } if (peak_force_n - filtered_peak).abs() < 1e-9),
            "{e:?}"
        );
    }

    #[test]
    fn nothing_starts_before_the_40_ms_delay() {
        let (t2, e2) = tap(2, -5.0, 20.0, [0.0, 0.0]);
        let accepted = e2[0].0;
        for (k, x) in t2.iter().enumerate().take(accepted + 40) {
            assert!(
                x.abs() < 1e-9,
                "torque {x} at tick {k}, tap accepted at {accepted}"
            );
        }
        assert!(t2[accepted + 45] > 0.0);
    }

    #[test]
    fn dtr4_adds_two_6_hz_beats() {
        let (t2, e) = tap(2, -5.0, 20.0, [0.0, 0.0]);
        let (t4, _) = tap(4, -5.0, 20.0, [0.0, 0.0]);
        let accepted = e[0].0;
        // Remove the smooth reflex (scaled DTR 2) to leave the superimposed beats.
        let scale = 16.5 / 6.0;
        let resid: Vec<f64> = t4.iter().zip(&t2).map(|(a, b)| a - scale * b).collect();
        let window = &resid[accepted + 250..accepted + 700];
        let mut crossings = vec![];
        for k in 1..window.len() {
            if window[k - 1] <= 0.0 && window[k] > 0.0 {
                crossings.push(k);
            }
        }
        let max = window.iter().cloned().fold(f64::MIN, f64::max);
        assert!((1.5..=2.0).contains(&max), "beat amplitude {max}");
        // Two full beats: the upward crossings at their starts are one period (≈167 ms) apart.
        assert!(crossings.len() >= 2, "{crossings:?}");
        let period_ms = (crossings[1] - crossings[0]) as f64;
        assert!(
            (period_ms - 1000.0 / 6.0).abs() < 10.0,
            "period {period_ms}"
        );
    }

    #[test]
    fn weak_off_angle_and_off_spot_taps_trigger_nothing() {
        for (angle, force, pos, reason) in [
            (-5.0, 9.0, [0.0, 0.0], TapReject::TooWeak),
            (5.0, 20.0, [0.0, 0.0], TapReject::OffAngle),
            (-12.0, 20.0, [0.0, 0.0], TapReject::OffAngle),
            (-5.0, 20.0, [15.0, 0.0], TapReject::OffSpot),
        ] {
            let (t, e) = tap(2, angle, force, pos);
            assert!(t.iter().all(|x| x.abs() < 1e-9), "{angle} {force} {pos:?}");
            assert_eq!(e.len(), 1, "{e:?}");
            assert!(
                matches!(e[0].1, ModelEvent::InvalidTap { reason: r, .. } if r == reason),
                "{e:?}"
            );
        }
    }
}
