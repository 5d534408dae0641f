//! Small discrete-time filters shared by the gateway's behaviour models, controllers and plant
//! and by technique feedback (the tap-force filter).
//!
//! Every filter is a plain `Copy` struct with a `step` that takes one sample and returns one:
//! no allocation, no I/O, safe to run inside the 1 kHz loop. Continuous designs are
//! discretised with the bilinear (Tustin) transform at the loop's sample period.
//!
//! The surface: [`Biquad`], [`Butterworth4`], [`Ema`], [`FilteredDerivative`], [`DelayLine`].

#![forbid(unsafe_code)]

use std::f64::consts::PI;

/// A second-order section `y = (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²) · x`
/// (transposed direct form II).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    b0: f64,
    b1: f64,
    b2: f64,
    a1: f64,
    a2: f64,
    s1: f64,
    s2: f64,
}

impl Biquad {
    /// The identity filter.
    pub fn identity() -> Self {
        Self {
            b0: 1.0,
            b1: 0.0,
            b2: 0.0,
            a1: 0.0,
            a2: 0.0,
            s1: 0.0,
            s2: 0.0,
        }
    }

    /// Discretises `H(s) = (n2 s² + n1 s + n0) / (d2 s² + d1 s + d0)` with Tustin at period
    /// `dt_s`.
    pub fn from_s(num: [f64; 3], den: [f64; 3], dt_s: f64) -> Self {
        let k = 2.0 / dt_s;
        let [n2, n1, n0] = num;
        let [d2, d1, d0] = den;
        let k2 = k * k;
        let a0 = d2 * k2 + d1 * k + d0;
        Self {
            b0: (n2 * k2 + n1 * k + n0) / a0,
            b1: (2.0 * n0 - 2.0 * n2 * k2) / a0,
            b2: (n2 * k2 - n1 * k + n0) / a0,
            a1: (2.0 * d0 - 2.0 * d2 * k2) / a0,
            a2: (d2 * k2 - d1 * k + d0) / a0,
            s1: 0.0,
            s2: 0.0,
        }
    }

    /// A second-order low-pass with unit DC gain, cut-off `fc_hz` (pre-warped) and quality `q`.
    pub fn lowpass(fc_hz: f64, q: f64, dt_s: f64) -> Self {
        let wc = prewarp(fc_hz, dt_s);
        Self::from_s([0.0, 0.0, wc * wc], [1.0, wc / q, wc * wc], dt_s)
    }

    /// Runs one sample through the filter.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let y = self.b0 * x + self.s1;
        self.s1 = self.b1 * x - self.a1 * y + self.s2;
        self.s2 = self.b2 * x - self.a2 * y;
        y
    }

    /// Sets the internal state as if `x` had been the input forever (steady state).
    pub fn settle(&mut self, x: f64) {
        let dc = (self.b0 + self.b1 + self.b2) / (1.0 + self.a1 + self.a2);
        let y = dc * x;
        self.s2 = self.b2 * x - self.a2 * y;
        self.s1 = self.b1 * x - self.a1 * y + self.s2;
    }

    pub fn reset(&mut self) {
        self.s1 = 0.0;
        self.s2 = 0.0;
    }
}

/// Pre-warped analogue angular frequency for a cut-off `fc_hz` under Tustin at `dt_s`.
fn prewarp(fc_hz: f64, dt_s: f64) -> f64 {
    // Clamp just below Nyquist so a bad parameter cannot produce tan(π/2).
    let f = fc_hz.clamp(1e-6, 0.49 / dt_s);
    2.0 / dt_s * (PI * f * dt_s).tan()
}

/// A 4th-order Butterworth low-pass as two cascaded second-order sections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Butterworth4 {
    a: Biquad,
    b: Biquad,
}

impl Butterworth4 {
    pub fn new(fc_hz: f64, dt_s: f64) -> Self {
        // Pole-pair qualities of the 4th-order Butterworth polynomial.
        Self {
            a: Biquad::lowpass(fc_hz, 0.541_196_100_146_197, dt_s),
            b: Biquad::lowpass(fc_hz, 1.306_562_964_876_376_5, dt_s),
        }
    }
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        self.b.step(self.a.step(x))
    }
    pub fn reset(&mut self) {
        self.a.reset();
        self.b.reset();
    }
}

/// Exponential moving average `y = λ y + (1 − λ) x` with forgetting factor λ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ema {
    lambda: f64,
    y: f64,
}

impl Ema {
    pub fn new(forgetting: f64) -> Self {
        Self {
            lambda: forgetting.clamp(0.0, 0.999_999),
            y: 0.0,
        }
    }
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        self.y = self.lambda * self.y + (1.0 - self.lambda) * x;
        self.y
    }
    pub fn reset(&mut self) {
        self.y = 0.0;
    }
}

/// Differentiates a signal by backward difference followed by a 2nd-order Butterworth
/// low-pass; used for velocities and accelerations of quantised encoder readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilteredDerivative {
    dt_s: f64,
    prev: Option<f64>,
    lp: Biquad,
}

impl FilteredDerivative {
    pub fn new(fc_hz: f64, dt_s: f64) -> Self {
        Self {
            dt_s,
            prev: None,
            lp: Biquad::lowpass(fc_hz, std::f64::consts::FRAC_1_SQRT_2, dt_s),
        }
    }
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let d = match self.prev {
            Some(p) => (x - p) / self.dt_s,
            None => 0.0,
        };
        self.prev = Some(x);
        self.lp.step(d)
    }
    pub fn reset(&mut self) {
        self.prev = None;
        self.lp.reset();
    }
}

/// A fixed-length delay line of up to [`DelayLine::MAX`] samples (no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayLine {
    buf: [f64; Self::MAX],
    len: usize,
    head: usize,
}

impl DelayLine {
    /// The longest delay the line can hold, in samples (0.5 s at 1 kHz).
    pub const MAX: usize = 512;

    /// A delay of `samples` ticks, clamped to `MAX`.
    pub fn new(samples: usize) -> Self {
        Self {
            buf: [0.0; Self::MAX],
            len: samples.min(Self::MAX),
            head: 0,
        }
    }
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        if self.len == 0 {
            return x;
        }
        let y = self.buf[self.head];
        self.buf[self.head] = x;
        self.head = (self.head + 1) % self.len;
        y
    }
    pub fn reset(&mut self) {
        self.buf = [0.0; Self::MAX];
        self.head = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn gain_at(mut f: impl FnMut(f64) -> f64, hz: f64) -> f64 {
        let n = 4000;
        let mut peak: f64 = 0.0;
        for i in 0..n {
            let y = f((2.0 * PI * hz * i as f64 * DT).sin());
            if i > n / 2 {
                peak = peak.max(y.abs());
            }
        }
        peak
    }

    #[test]
    fn butterworth_is_3db_down_at_its_cutoff_and_unity_at_dc() {
        let mut f = Butterworth4::new(20.0, DT);
        assert!((gain_at(|x| f.step(x), 20.0) - 0.707).abs() < 0.03);
        let mut f = Butterworth4::new(20.0, DT);
        let mut y = 0.0;
        for _ in 0..2000 {
            y = f.step(1.0);
        }
        assert!((y - 1.0).abs() < 1e-6);
        let mut f = Butterworth4::new(20.0, DT);
        assert!(gain_at(|x| f.step(x), 80.0) < 0.01);
    }

    #[test]
    fn delay_line_delays_by_its_length() {
        let mut d = DelayLine::new(40);
        let out: Vec<f64> = (0..100).map(|i| d.step(i as f64)).collect();
        assert_eq!(out[39], 0.0);
        assert_eq!(out[40], 0.0);
        assert_eq!(out[41], 1.0);
        assert_eq!(out[99], 59.0);
    }

    #[test]
    fn filtered_derivative_of_a_ramp_is_its_slope() {
        let mut d = FilteredDerivative::new(30.0, DT);
        let mut v = 0.0;
        for i in 0..500 {
            v = d.step(3.0 * i as f64 * DT);
        }
        assert!((v - 3.0).abs() < 1e-6);
    }
}
