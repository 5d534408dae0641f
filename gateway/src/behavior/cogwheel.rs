//! Cogwheel rigidity (4.2): the lead-pipe tone switched on and off by a rectified sinusoid,
//! `τmuscle = τLR · |sin(ωt)|`, smoothed by an exponential moving average (forgetting 0.75).
//!
//! **[choice]** `frequency_hz` counts cogs: `|sin(π f t)|` has `f` bumps per second, so the
//! torque is modulated at the seed's 6 Hz tremor frequency.

use super::lead_pipe::LeadPipe;
use crate::params::{CogwheelParams, LeadPipeParams};
use dsp::Ema;
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Cogwheel {
    lead_pipe: LeadPipe,
    frequency_hz: f64,
    scale: f64,
    ema: Ema,
    rate_ema: Ema,
    time_rate_nm_s: f64,
}

impl Cogwheel {
    pub(super) fn new(p: CogwheelParams, lp: LeadPipeParams, updrs: u8) -> Self {
        let level = usize::from(updrs.clamp(1, 3) - 1);
        Self {
            lead_pipe: LeadPipe::new(lp, updrs),
            frequency_hz: p.frequency_hz,
            scale: p.scale[level],
            ema: Ema::new(p.ema_forgetting),
            rate_ema: Ema::new(p.ema_forgetting),
            time_rate_nm_s: 0.0,
        }
    }

    /// Muscle torque (limb on hand) at time `t_s` and elbow velocity `velocity_dps`; the
    /// time-driven rate ([`Self::time_rate_nm_s`]) is the modulation's `rate_lead_s` ahead.
    pub(super) fn step(&mut self, t_s: f64, velocity_dps: f64, rate_lead_s: f64) -> f64 {
        let tone_nm = self.scale * self.lead_pipe.torque_nm(velocity_dps);
        let raw = tone_nm * (PI * self.frequency_hz * t_s).sin().abs(); // (4.2)
        // The time-driven rate (the modulation's, at the tone of this speed), through the same
        // EMA: the part `C_FF` feeds forward; the speed-dependent part stays in feedback. The
        // modulation is a clock, so its rate is known ahead: it is taken `rate_lead_s` early
        // to make up for the actuator's lag (`ControlParams::ff_lead_ms`).
        let phase = PI * self.frequency_hz * (t_s + rate_lead_s);
        let rate = tone_nm * PI * self.frequency_hz * phase.cos() * phase.sin().signum();
        self.time_rate_nm_s = self.rate_ema.step(rate);
        self.ema.step(raw)
    }

    /// Rate of the time-driven part of the last torque (the 6 Hz modulation).
    pub(super) fn time_rate_nm_s(&self) -> f64 {
        self.time_rate_nm_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dominant frequency of a signal by a direct DFT scan between 1 and 20 Hz.
    pub(crate) fn dominant_hz(x: &[f64], dt: f64) -> f64 {
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let mut best = (0.0, 0.0);
        let mut f = 1.0;
        while f <= 20.0 {
            let (mut re, mut im) = (0.0, 0.0);
            for (k, v) in x.iter().enumerate() {
                let w = 2.0 * PI * f * k as f64 * dt;
                re += (v - mean) * w.cos();
                im += (v - mean) * w.sin();
            }
            let p = re * re + im * im;
            if p > best.1 {
                best = (f, p);
            }
            f += 0.05;
        }
        best.0
    }

    /// The seed's lead-pipe (4.1) and cogwheel (4.2) parameters.
    fn seed_params() -> (CogwheelParams, LeadPipeParams) {
        let lp = LeadPipeParams {
            velocity_threshold_dps: 66.0,
            flexion_nm: [1.2, 2.0, 2.6],
            extension_nm: [2.0, 2.5, 3.2],
        };
        let cp = CogwheelParams {
            frequency_hz: 6.0,
            ema_forgetting: 0.75,
            scale: [1.0; 3],
        };
        (cp, lp)
    }

    #[test]
    fn torque_is_modulated_at_6_hz() {
        let (cp, lp) = seed_params();
        let mut m = Cogwheel::new(cp, lp, 2);
        let dt = 1e-3;
        let trace: Vec<f64> = (0..2000)
            .map(|k| m.step(k as f64 * dt, 120.0, 0.0))
            .collect();
        let f = dominant_hz(&trace, dt);
        assert!((f - 6.0).abs() < 0.2, "modulation at {f} Hz");
        // The EMA smooths but keeps most of the depth.
        let max = trace[500..].iter().cloned().fold(f64::MIN, f64::max);
        let min = trace[500..].iter().cloned().fold(f64::MAX, f64::min);
        assert!(max > 2.0 && min < 0.5, "{min}..{max}");
    }

    /// The fed-forward rate can be taken ahead: with a lead of 10 ms it is the rate of 10 ms
    /// later (the modulation is a clock), while the torque itself is unchanged.
    #[test]
    fn the_modulation_rate_is_taken_ahead() {
        let (cp, lp) = seed_params();
        let (mut now, mut ahead) = (Cogwheel::new(cp, lp, 3), Cogwheel::new(cp, lp, 3));
        let dt = 1e-3;
        let (mut rate_now, mut rate_ahead) = (vec![], vec![]);
        for k in 0..1000 {
            let t = k as f64 * dt;
            let a = now.step(t, 150.0, 0.0);
            let b = ahead.step(t, 150.0, 0.010);
            assert_eq!(a, b, "the torque does not depend on the lead");
            rate_now.push(now.time_rate_nm_s());
            rate_ahead.push(ahead.time_rate_nm_s());
        }
        // Past the EMA's start-up, the leading rate is the plain one 10 ticks later.
        let worst = (100..990)
            .map(|k| (rate_ahead[k] - rate_now[k + 10]).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{worst}");
        // And it is not trivially zero: the modulation's rate reaches tens of Nm/s.
        let peak = rate_now
            .iter()
            .cloned()
            .fold(0.0, |m: f64, r| m.max(r.abs()));
        assert!(peak > 20.0, "{peak}");
    }
}
