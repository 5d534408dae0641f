//! Offline, zero-phase filtering (seed 5.5): Butterworth designs as second-order sections,
//! SciPy's `sosfiltfilt`, `iirnotch`, linear `detrend`, `numpy.gradient` and the EMG envelope.
//!
//! Each function follows the SciPy/NumPy routine it is named after closely enough that their
//! outputs agree to 1e-9 on the committed fixture (`tests/reference/pvrm_reference.py` →
//! `pvrm/tests/fixtures/scipy_reference.json`, checked by `pvrm/tests/scipy_reference.rs`):
//! the same analogue prototype, pre-warping and bilinear transform as `scipy.signal.butter`,
//! the same odd extension, pad length and initial conditions as `sosfiltfilt`. The section
//! pairing differs from `zpk2sos` (the product, hence the output, is the same to rounding).
//!
//! **[choice]** Everything here is zero-phase (forward-backward) because the analysis is
//! offline: a causal filter would delay the 4 Hz kinematics by tens of ms against the torque
//! and move the catch. Where the gateway filters causally it uses `dsp::Butterworth4`, the
//! same Butterworth design (Tustin with pre-warping) run once forward.

use std::f64::consts::PI;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Why a filter could not be designed or applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error(
        "cut-off {cutoff_hz} Hz must lie strictly between 0 and the Nyquist frequency {nyquist_hz} Hz"
    )]
    Cutoff { cutoff_hz: f64, nyquist_hz: f64 },
    #[error("filter order must be even and between 2 and 12, got {0}")]
    Order(usize),
    #[error("a zero-phase filter needs more than {padlen} samples, got {len}")]
    TooShort { len: usize, padlen: usize },
}

/// One second-order section `(b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`, SciPy's row
/// `[b0, b1, b2, 1, a1, a2]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    pub b: [f64; 3],
    pub a: [f64; 3],
}

/// A cascade of second-order sections (SciPy's `sos` array).
#[derive(Debug, Clone, PartialEq)]
pub struct Sos {
    pub sections: Vec<Section>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct C {
    re: f64,
    im: f64,
}

impl C {
    const fn new(re: f64, im: f64) -> Self {
        Self { re, im }
    }
    fn real(re: f64) -> Self {
        Self { re, im: 0.0 }
    }
    fn norm_sqr(self) -> f64 {
        self.re * self.re + self.im * self.im
    }
    /// The principal square root (as `numpy.sqrt` on complex numbers).
    fn sqrt(self) -> Self {
        let r = self.norm_sqr().sqrt();
        let re = ((r + self.re) / 2.0).max(0.0).sqrt();
        let im = ((r - self.re) / 2.0).max(0.0).sqrt();
        Self::new(re, if self.im < 0.0 { -im } else { im })
    }
}
impl Add for C {
    type Output = C;
    fn add(self, o: C) -> C {
        C::new(self.re + o.re, self.im + o.im)
    }
}
impl Sub for C {
    type Output = C;
    fn sub(self, o: C) -> C {
        C::new(self.re - o.re, self.im - o.im)
    }
}
impl Mul for C {
    type Output = C;
    fn mul(self, o: C) -> C {
        C::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}
impl Div for C {
    type Output = C;
    fn div(self, o: C) -> C {
        let d = o.norm_sqr();
        C::new(
            (self.re * o.re + self.im * o.im) / d,
            (self.im * o.re - self.re * o.im) / d,
        )
    }
}
impl Neg for C {
    type Output = C;
    fn neg(self) -> C {
        C::new(-self.re, -self.im)
    }
}

/// The analogue Butterworth prototype's poles (`scipy.signal.buttap`).
fn buttap(order: usize) -> Vec<C> {
    let n = order as f64;
    (0..order)
        .map(|i| {
            let m = -n + 1.0 + 2.0 * i as f64;
            let theta = PI * m / (2.0 * n);
            -C::new(theta.cos(), theta.sin())
        })
        .collect()
}

fn check_order(order: usize) -> Result<(), FilterError> {
    if !(2..=12).contains(&order) || !order.is_multiple_of(2) {
        return Err(FilterError::Order(order));
    }
    Ok(())
}

/// SciPy designs digital filters with the bilinear transform at `fs = 2` (frequencies as a
/// fraction of Nyquist), pre-warping each edge: `2·fs·tan(π·Wn/fs)`.
fn warp(cutoff_hz: f64, fs_hz: f64) -> Result<f64, FilterError> {
    let nyquist_hz = fs_hz / 2.0;
    if !(cutoff_hz > 0.0 && cutoff_hz < nyquist_hz && cutoff_hz.is_finite()) {
        return Err(FilterError::Cutoff {
            cutoff_hz,
            nyquist_hz,
        });
    }
    let wn = cutoff_hz / nyquist_hz;
    Ok(4.0 * (PI * wn / 2.0).tan())
}

/// Digital poles (bilinear at fs = 2, `scipy.signal.bilinear_zpk`) paired into sections with
/// the given zeros per section; `gain` goes into the first section, as SciPy puts it.
fn sections_from_poles(analog_poles: &[C], zeros_b: &[[f64; 3]], gain: f64) -> Sos {
    let fs2 = C::real(4.0);
    let mut upper: Vec<C> = analog_poles
        .iter()
        .map(|&p| (fs2 + p) / (fs2 - p))
        .filter(|p| p.im > 0.0)
        .collect();
    // Poles farthest from the unit circle first, as `zpk2sos` orders its sections.
    upper.sort_by(|x, y| {
        let dx = 1.0 - x.norm_sqr().sqrt();
        let dy = 1.0 - y.norm_sqr().sqrt();
        dy.total_cmp(&dx)
    });
    let sections = upper
        .iter()
        .zip(zeros_b)
        .enumerate()
        .map(|(i, (p, b))| {
            let g = if i == 0 { gain } else { 1.0 };
            Section {
                b: [g * b[0], g * b[1], g * b[2]],
                a: [1.0, -2.0 * p.re, p.norm_sqr()],
            }
        })
        .collect();
    Sos { sections }
}

/// `scipy.signal.butter(order, cutoff_hz, 'low', fs=fs_hz, output='sos')`.
pub fn butter_lowpass(order: usize, cutoff_hz: f64, fs_hz: f64) -> Result<Sos, FilterError> {
    check_order(order)?;
    let wo = warp(cutoff_hz, fs_hz)?;
    let poles: Vec<C> = buttap(order).into_iter().map(|p| p * C::real(wo)).collect();
    // lp2lp: k = wo^N; bilinear: k · Re(1 / Π(fs2 − p)).
    let mut den = C::real(1.0);
    for &p in &poles {
        den = den * (C::real(4.0) - p);
    }
    let gain = wo.powi(order as i32) * (C::real(1.0) / den).re;
    // Every zero at z = −1.
    let zeros = vec![[1.0, 2.0, 1.0]; order / 2];
    Ok(sections_from_poles(&poles, &zeros, gain))
}

/// `scipy.signal.butter(order, [low_hz, high_hz], 'bandpass', fs=fs_hz, output='sos')`: as in
/// SciPy, `order` is the prototype's, so the band-pass has `2·order` poles.
pub fn butter_bandpass(
    order: usize,
    low_hz: f64,
    high_hz: f64,
    fs_hz: f64,
) -> Result<Sos, FilterError> {
    check_order(order)?;
    let lo = warp(low_hz, fs_hz)?;
    let hi = warp(high_hz, fs_hz)?;
    if hi <= lo {
        return Err(FilterError::Cutoff {
            cutoff_hz: low_hz,
            nyquist_hz: high_hz,
        });
    }
    let bw = hi - lo;
    let wo2 = C::real(lo * hi);
    // lp2bp_zpk: each prototype pole p → p·bw/2 ± sqrt((p·bw/2)² − wo²); k = bw^N.
    let mut poles = Vec::with_capacity(2 * order);
    for p in buttap(order) {
        let p_lp = p * C::real(bw / 2.0);
        let root = (p_lp * p_lp - wo2).sqrt();
        poles.push(p_lp + root);
        poles.push(p_lp - root);
    }
    // bilinear: N zeros at s = 0 → z = 1, N at z = −1; k · Re(Π(fs2 − z) / Π(fs2 − p)).
    let mut den = C::real(1.0);
    for &p in &poles {
        den = den * (C::real(4.0) - p);
    }
    let gain = bw.powi(order as i32) * (C::real(4f64.powi(order as i32)) / den).re;
    let zeros = vec![[1.0, 0.0, -1.0]; order];
    Ok(sections_from_poles(&poles, &zeros, gain))
}

/// `scipy.signal.iirnotch(w0_hz, q, fs=fs_hz)` as one section.
pub fn iirnotch(w0_hz: f64, q: f64, fs_hz: f64) -> Result<Sos, FilterError> {
    let nyquist_hz = fs_hz / 2.0;
    if !(w0_hz > 0.0 && w0_hz < nyquist_hz && q > 0.0 && q.is_finite()) {
        return Err(FilterError::Cutoff {
            cutoff_hz: w0_hz,
            nyquist_hz,
        });
    }
    let w0 = w0_hz / nyquist_hz * PI;
    let bw = w0 / q;
    // SciPy: beta = sqrt(1 − gb²)/gb · tan(bw/2) with gb = 1/√2, i.e. tan(bw/2).
    let gb = std::f64::consts::FRAC_1_SQRT_2;
    let beta = ((1.0 - gb * gb).sqrt() / gb) * (bw / 2.0).tan();
    let gain = 1.0 / (1.0 + beta);
    Ok(Sos {
        sections: vec![Section {
            b: [gain, -2.0 * w0.cos() * gain, gain],
            a: [1.0, -2.0 * gain * w0.cos(), 2.0 * gain - 1.0],
        }],
    })
}

impl Sos {
    /// `sosfilt_zi`: each section's steady state for a unit step, scaled by the DC gain of
    /// the sections before it.
    fn zi(&self) -> Vec<[f64; 2]> {
        let mut scale = 1.0;
        self.sections
            .iter()
            .map(|s| {
                let [b0, b1, b2] = s.b;
                let [_, a1, a2] = s.a;
                // lfilter_zi for a biquad: (I − Aᵀ) zi = b[1:] − a[1:]·b0, solved by hand.
                let r0 = b1 - a1 * b0;
                let r1 = b2 - a2 * b0;
                let z0 = (r0 + r1) / (1.0 + a1 + a2);
                let z1 = r1 - a2 * z0;
                let zi = [scale * z0, scale * z1];
                scale *= (b0 + b1 + b2) / (1.0 + a1 + a2);
                zi
            })
            .collect()
    }

    /// `sosfilt` with initial state `zi` (transposed direct form II per section), in place.
    fn run(&self, x: &mut [f64], mut zi: Vec<[f64; 2]>) {
        for v in x.iter_mut() {
            let mut s = *v;
            for (sec, z) in self.sections.iter().zip(zi.iter_mut()) {
                let y = sec.b[0] * s + z[0];
                z[0] = sec.b[1] * s - sec.a[1] * y + z[1];
                z[1] = sec.b[2] * s - sec.a[2] * y;
                s = y;
            }
            *v = s;
        }
    }

    /// SciPy's default pad length for `sosfiltfilt`.
    pub fn padlen(&self) -> usize {
        let n = self.sections.len();
        let b2_zero = self.sections.iter().filter(|s| s.b[2] == 0.0).count();
        let a2_zero = self.sections.iter().filter(|s| s.a[2] == 0.0).count();
        3 * (2 * n + 1 - b2_zero.min(a2_zero))
    }

    /// The causal filter from rest (`sosfilt` without initial conditions).
    pub fn filter(&self, x: &[f64]) -> Vec<f64> {
        let mut y = x.to_vec();
        self.run(&mut y, vec![[0.0; 2]; self.sections.len()]);
        y
    }

    /// `scipy.signal.sosfiltfilt(sos, x)` with its defaults (`padtype='odd'`, SciPy's
    /// `padlen`): zero phase, the magnitude response squared.
    pub fn filtfilt(&self, x: &[f64]) -> Result<Vec<f64>, FilterError> {
        let padlen = self.padlen();
        let n = x.len();
        if n <= padlen {
            return Err(FilterError::TooShort { len: n, padlen });
        }
        // Odd extension: 2·x[0] − x[padlen..1], x, 2·x[n−1] − x[n−2..n−1−padlen].
        let mut ext = Vec::with_capacity(n + 2 * padlen);
        ext.extend((1..=padlen).rev().map(|i| 2.0 * x[0] - x[i]));
        ext.extend_from_slice(x);
        ext.extend((1..=padlen).map(|i| 2.0 * x[n - 1] - x[n - 1 - i]));
        let zi = self.zi();
        let x0 = ext[0];
        self.run(
            &mut ext,
            zi.iter().map(|z| [z[0] * x0, z[1] * x0]).collect(),
        );
        ext.reverse();
        let y0 = ext[0];
        self.run(
            &mut ext,
            zi.iter().map(|z| [z[0] * y0, z[1] * y0]).collect(),
        );
        ext.reverse();
        Ok(ext[padlen..padlen + n].to_vec())
    }
}

/// `scipy.signal.detrend(x, type='linear')`: the least-squares line removed.
pub fn detrend_linear(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let t_mean = (n as f64 - 1.0) / 2.0;
    let x_mean = x.iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, v) in x.iter().enumerate() {
        let t = i as f64 - t_mean;
        sxy += t * (v - x_mean);
        sxx += t * t;
    }
    let slope = sxy / sxx;
    x.iter()
        .enumerate()
        .map(|(i, v)| v - x_mean - slope * (i as f64 - t_mean))
        .collect()
}

/// `numpy.gradient(x, dt)`: central differences inside, one-sided at the ends.
pub fn gradient(x: &[f64], dt_s: f64) -> Vec<f64> {
    let n = x.len();
    match n {
        0 => vec![],
        1 => vec![0.0],
        _ => (0..n)
            .map(|i| {
                if i == 0 {
                    (x[1] - x[0]) / dt_s
                } else if i == n - 1 {
                    (x[n - 1] - x[n - 2]) / dt_s
                } else {
                    (x[i + 1] - x[i - 1]) / (2.0 * dt_s)
                }
            })
            .collect(),
    }
}

/// `numpy.convolve(x, ones(w)/w, mode='same')` for an odd window `w`: the centred moving
/// mean, zeros beyond the ends (the EMG envelope).
pub fn moving_mean(x: &[f64], window: usize) -> Vec<f64> {
    let w = window.max(1) | 1;
    let half = w / 2;
    let n = x.len();
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    let mut acc = 0.0;
    for v in x {
        acc += v;
        prefix.push(acc);
    }
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half + 1).min(n);
            (prefix[hi] - prefix[lo]) / w as f64
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(hz: f64, fs: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| (2.0 * PI * hz * i as f64 / fs).sin())
            .collect()
    }

    fn amplitude(x: &[f64]) -> f64 {
        let mid = &x[x.len() / 4..3 * x.len() / 4];
        mid.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    #[test]
    fn lowpass_zero_phase_is_3db_squared_at_the_cutoff_and_unity_at_dc() {
        let sos = butter_lowpass(4, 4.0, 100.0).unwrap();
        let y = sos.filtfilt(&sine(4.0, 100.0, 2000)).unwrap();
        assert!((amplitude(&y) - 0.5).abs() < 0.01, "{}", amplitude(&y));
        let y = sos.filtfilt(&[2.5; 200]).unwrap();
        assert!(y.iter().all(|v| (v - 2.5).abs() < 1e-9));
        // Zero phase: a filtered sine peaks where the input does.
        let x = sine(1.0, 100.0, 1000);
        let y = sos.filtfilt(&x).unwrap();
        let argmax = |v: &[f64]| (200..300).max_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap();
        assert_eq!(argmax(&x), argmax(&y));
    }

    #[test]
    fn bandpass_passes_the_band_and_notch_removes_the_mains() {
        let bp = butter_bandpass(4, 10.0, 500.0, 1600.0).unwrap();
        assert_eq!(bp.sections.len(), 4);
        assert!((amplitude(&bp.filtfilt(&sine(100.0, 1600.0, 4000)).unwrap()) - 1.0).abs() < 0.01);
        assert!(amplitude(&bp.filtfilt(&sine(1.0, 1600.0, 8000)).unwrap()) < 0.01);
        let notch = iirnotch(50.0, 30.0, 1600.0).unwrap();
        assert!(amplitude(&notch.filtfilt(&sine(50.0, 1600.0, 8000)).unwrap()) < 0.01);
        assert!(amplitude(&notch.filtfilt(&sine(150.0, 1600.0, 8000)).unwrap()) > 0.98);
    }

    #[test]
    fn bad_designs_and_short_signals_are_refused() {
        assert!(butter_lowpass(4, 60.0, 100.0).is_err());
        assert!(butter_lowpass(3, 4.0, 100.0).is_err());
        assert!(butter_lowpass(4, f64::NAN, 100.0).is_err());
        let sos = butter_lowpass(4, 4.0, 100.0).unwrap();
        assert_eq!(sos.padlen(), 15);
        assert_eq!(
            sos.filtfilt(&[0.0; 15]),
            Err(FilterError::TooShort {
                len: 15,
                padlen: 15
            })
        );
    }

    #[test]
    fn detrend_gradient_and_moving_mean() {
        let x: Vec<f64> = (0..50).map(|i| 3.0 + 0.5 * i as f64).collect();
        assert!(detrend_linear(&x).iter().all(|v| v.abs() < 1e-12));
        let g = gradient(&x, 0.01);
        assert!(g.iter().all(|v| (v - 50.0).abs() < 1e-9));
        let m = moving_mean(&[1.0; 10], 3);
        assert_eq!(m[0], 2.0 / 3.0);
        assert_eq!(m[5], 1.0);
    }
}
