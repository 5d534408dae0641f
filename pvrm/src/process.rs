//! One trial's signals, from raw streams to elbow kinematics and muscle torque on one time
//! base (seed 5.5), and the sEMG chain. Pure: slices in, vectors out.

use crate::align::{self, AlignError, ClockMap};
use crate::filter::{self, FilterError, Sos};
use crate::format::{EMG_HZ, EmgStream, FT_HZ, IMU_HZ, ImuStream, RigStreams, SubjectInfo};

/// The processing constants the research fixes, and the ones it leaves open (**[choice]**).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ProcessConfig {
    /// Low-pass of angles, velocities and accelerations. The seed (5.5) says 4 Hz;
    /// **[choice]** the default is 15 Hz, the force's: (5.3) subtracts If,E·φ̈f from the 15 Hz
    /// τclinician, and a 4 Hz φ̈f leaves the catch's deceleration (4–15 Hz) in τmuscle as an
    /// error of the order of the catch itself, and moves a sharp velocity peak (the catch
    /// angle) ~60 ms early. [`ProcessConfig::LITERAL`] is the seed's 4 Hz; `pvrm/README.md`
    /// shows what each recovers on synthetic cohorts.
    pub kinematics_cutoff_hz: f64,
    /// ... and for forces and torques: 15 Hz (seed 5.5).
    pub force_cutoff_hz: f64,
    pub butterworth_order: usize,
    /// sEMG notch at the mains frequency, 50 Hz (China, seed 5.5).
    pub notch_hz: f64,
    /// **[choice]** The notch's quality factor (the seed gives none): 30, a 1.7 Hz wide notch.
    pub notch_q: f64,
    /// sEMG band-pass, 10–500 Hz, 4th-order Butterworth (seed 5.5; **[choice]** "4th order"
    /// read as SciPy's `N = 4`, i.e. 4 pole pairs).
    pub emg_band_hz: [f64; 2],
    /// **[choice]** The rectified sEMG is judged on its centred moving mean over 100 ms: the
    /// raw rectified signal crosses zero every few ms and never "stays above" anything.
    pub emg_envelope_s: f64,
}

impl ProcessConfig {
    /// The seed's filters as written: kinematics at 4 Hz.
    pub const LITERAL: ProcessConfig = ProcessConfig {
        kinematics_cutoff_hz: 4.0,
        force_cutoff_hz: 15.0,
        butterworth_order: 4,
        notch_hz: 50.0,
        notch_q: 30.0,
        emg_band_hz: [10.0, 500.0],
        emg_envelope_s: 0.1,
    };
}

impl Default for ProcessConfig {
    fn default() -> Self {
        Self {
            kinematics_cutoff_hz: 15.0,
            force_cutoff_hz: 15.0,
            butterworth_order: 4,
            notch_hz: 50.0,
            notch_q: 30.0,
            emg_band_hz: [10.0, 500.0],
            emg_envelope_s: 0.1,
        }
    }
}

/// **[choice]** Forearm + hand segment parameters from the anthropometric table (seed [107],
/// read as Winter's
/// *Biomechanics and Motor Control of Human Movement*, table 4.1, "forearm and hand",
/// elbow axis → ulnar styloid): mass 0.022 of body mass, centre of mass 0.682 of the segment
/// from the elbow, radius of gyration about the elbow 0.827 of the segment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Segment {
    pub mass_kg: f64,
    pub com_m: f64,
    pub inertia_elbow_kgm2: f64,
}

pub const FOREARM_HAND_MASS_FRACTION: f64 = 0.022;
pub const FOREARM_HAND_COM_FRACTION: f64 = 0.682;
pub const FOREARM_HAND_GYRATION_ELBOW_FRACTION: f64 = 0.827;
pub const G_MPS2: f64 = 9.81;

impl Segment {
    pub fn forearm_hand(body_mass_kg: f64, forearm_length_m: f64) -> Self {
        let mass_kg = FOREARM_HAND_MASS_FRACTION * body_mass_kg;
        let rho = FOREARM_HAND_GYRATION_ELBOW_FRACTION * forearm_length_m;
        Self {
            mass_kg,
            com_m: FOREARM_HAND_COM_FRACTION * forearm_length_m,
            inertia_elbow_kgm2: mass_kg * rho * rho,
        }
    }
}

/// A stretch trial on the F/T sensor's time base.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrialSeries {
    pub t_s: Vec<f64>,
    /// θE = φf − φu: 180° is a straight arm (seed 5.5, fig. 5.2).
    pub elbow_angle_deg: Vec<f64>,
    /// θ̇E = ωf − ωu.
    pub elbow_velocity_dps: Vec<f64>,
    pub forearm_angle_deg: Vec<f64>,
    /// φ̈f, differentiated from the filtered ωf.
    pub forearm_accel_dps2: Vec<f64>,
    /// (5.1) τclinician = τy + Fz·Lf.
    pub torque_clinician_nm: Vec<f64>,
    /// (5.3) τmuscle = τclinician − If,E·φ̈f − m·g·LfCOM·cos φf; positive toward flexion.
    pub torque_muscle_nm: Vec<f64>,
    /// Each stream's clock map onto the F/T clock: upper IMU, forearm IMU, sEMG.
    pub clock_maps: [ClockMap; 3],
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProcessError {
    #[error(transparent)]
    Align(#[from] AlignError),
    #[error("{file}: {source}")]
    Filter { file: String, source: FilterError },
}

fn filter_err(file: &str) -> impl Fn(FilterError) -> ProcessError + '_ {
    move |source| ProcessError::Filter {
        file: file.to_string(),
        source,
    }
}

/// Filtered inclination, rate and angular acceleration of one IMU, on its own clock.
struct ImuKinematics {
    angle_deg: Vec<f64>,
    rate_dps: Vec<f64>,
    accel_dps2: Vec<f64>,
}

/// **[choice]** The gyroscope's bias is what its mean rate has that the inclination's net
/// change over the trial does not: `bias = mean(ω) − (φ_end − φ_start) / duration`.
pub fn gyro_bias_dps(t_s: &[f64], angle_deg: &[f64], gyro_dps: &[f64]) -> f64 {
    let n = t_s.len();
    if n < 2 {
        return 0.0;
    }
    let duration = t_s[n - 1] - t_s[0];
    let mean = gyro_dps.iter().sum::<f64>() / n as f64;
    mean - (angle_deg[n - 1] - angle_deg[0]) / duration
}

fn imu_kinematics(s: &ImuStream, lp: &Sos) -> Result<ImuKinematics, ProcessError> {
    let e = filter_err(&s.file);
    let bias = gyro_bias_dps(&s.t_s, &s.angle_deg, &s.gyro_dps);
    let rate: Vec<f64> = s.gyro_dps.iter().map(|w| w - bias).collect();
    let angle_deg = lp.filtfilt(&s.angle_deg).map_err(&e)?;
    let rate_dps = lp.filtfilt(&rate).map_err(&e)?;
    // φ̈ by numerical differentiation of the filtered rate (seed 5.5), then the 4 Hz filter
    // the seed applies to accelerations too.
    let accel = filter::gradient(&rate_dps, 1.0 / IMU_HZ);
    let accel_dps2 = lp.filtfilt(&accel).map_err(&e)?;
    Ok(ImuKinematics {
        angle_deg,
        rate_dps,
        accel_dps2,
    })
}

/// The filters of a configuration, designed once per analysis.
#[derive(Debug, Clone, PartialEq)]
pub struct Filters {
    pub kinematics: Sos,
    pub force: Sos,
    pub notch: Sos,
    pub band: Sos,
    pub envelope_samples: usize,
}

impl Filters {
    pub fn new(c: &ProcessConfig) -> Result<Self, FilterError> {
        Ok(Self {
            kinematics: filter::butter_lowpass(
                c.butterworth_order,
                c.kinematics_cutoff_hz,
                IMU_HZ,
            )?,
            force: filter::butter_lowpass(c.butterworth_order, c.force_cutoff_hz, FT_HZ)?,
            notch: filter::iirnotch(c.notch_hz, c.notch_q, EMG_HZ)?,
            band: filter::butter_bandpass(
                c.butterworth_order,
                c.emg_band_hz[0],
                c.emg_band_hz[1],
                EMG_HZ,
            )?,
            envelope_samples: ((c.emg_envelope_s * EMG_HZ).round() as usize) | 1,
        })
    }
}

/// The sEMG chain of seed 5.5 on one channel: detrend, 50 Hz notch, 10–500 Hz band-pass,
/// rectify; then the **[choice]** 100 ms moving-mean envelope.
pub fn emg_envelope(x: &[f64], f: &Filters) -> Result<Vec<f64>, FilterError> {
    emg_chain(x, f).map(|r| filter::moving_mean(&r, f.envelope_samples))
}

/// **[choice]** V_MVC of one MVIC trial: the largest 1 s mean of the rectified sEMG (a
/// sustained maximum; the 100 ms envelope's peak would sit on a noise excursion and put 70 %
/// of it above what a held contraction's envelope keeps).
pub fn mvic_level(x: &[f64], f: &Filters) -> Result<f64, FilterError> {
    let r = emg_chain(x, f)?;
    let w = (EMG_HZ.round() as usize) | 1;
    Ok(filter::moving_mean(&r, w.min(r.len().max(1)) | 1)
        .into_iter()
        .fold(0.0, f64::max))
}

/// The chain up to the rectified signal, and then the envelope, with the default
/// configuration's filters: what the SciPy reference checks.
pub fn emg_envelope_chain(x: &[f64]) -> Result<(Vec<f64>, Vec<f64>), FilterError> {
    let f = Filters::new(&ProcessConfig::default())?;
    let r = emg_chain(x, &f)?;
    let e = filter::moving_mean(&r, f.envelope_samples);
    Ok((r, e))
}

fn emg_chain(x: &[f64], f: &Filters) -> Result<Vec<f64>, FilterError> {
    let d = filter::detrend_linear(x);
    let n = f.notch.filtfilt(&d)?;
    let b = f.band.filtfilt(&n)?;
    Ok(b.iter().map(|v| v.abs()).collect()) // rectified
}

/// A trial's sEMG envelopes, on the EMG's own samples, timed on the reference clock.
#[derive(Debug, Clone, PartialEq)]
pub struct EmgEnvelopes {
    pub t_s: Vec<f64>,
    pub biceps_mv: Vec<f64>,
    pub triceps_mv: Vec<f64>,
}

pub fn emg_envelopes(
    s: &EmgStream,
    map: ClockMap,
    f: &Filters,
) -> Result<EmgEnvelopes, ProcessError> {
    let e = filter_err(&s.file);
    Ok(EmgEnvelopes {
        t_s: s.t_s.iter().map(|t| map.apply(*t)).collect(),
        biceps_mv: emg_envelope(&s.biceps_mv, f).map_err(&e)?,
        triceps_mv: emg_envelope(&s.triceps_mv, f).map_err(&e)?,
    })
}

/// The EMG's clock map onto the F/T clock of the same trial.
pub fn emg_clock(rig: &RigStreams, emg: &EmgStream) -> Result<ClockMap, AlignError> {
    let reference = align::sync_edges(&rig.ft.t_s, &rig.ft.sync);
    let edges = align::sync_edges(&emg.t_s, &emg.sync);
    align::clock_map(
        &emg.file,
        &edges,
        1.0 / EMG_HZ,
        &rig.ft.file,
        &reference,
        1.0 / FT_HZ,
    )
}

/// Kinematics and torques of one stretch trial on the F/T time base (seed 5.5).
pub fn trial_series(
    rig: &RigStreams,
    emg: &EmgStream,
    subject: &SubjectInfo,
    f: &Filters,
) -> Result<TrialSeries, ProcessError> {
    let ft = &rig.ft;
    let reference = align::sync_edges(&ft.t_s, &ft.sync);
    if reference.is_empty() {
        return Err(AlignError::NoEdges {
            file: ft.file.clone(),
        }
        .into());
    }
    let map_of = |s: &ImuStream| {
        let edges = align::sync_edges(&s.t_s, &s.sync);
        align::clock_map(
            &s.file,
            &edges,
            1.0 / IMU_HZ,
            &ft.file,
            &reference,
            1.0 / FT_HZ,
        )
    };
    // **[choice]** The PVRM stamps its IMUs and its F/T sensor with one clock (one
    // microcontroller), so they share a time base as recorded; their sync edges only check
    // that (an edge known to ±half an IMU period would misplace the 100 Hz kinematics by up to
    // 5 ms against the torque, more than the rig's own clock ever does). Only the wireless
    // sEMG, on its own clock, is mapped through the edges.
    let rig_clock = |s: &ImuStream| -> Result<ClockMap, AlignError> {
        let m = map_of(s)?;
        if m.offset_s.abs() > 1.5 / IMU_HZ || m.scale != 1.0 {
            return Err(AlignError::RigClock {
                file: s.file.clone(),
                offset_ms: 1e3 * m.offset_s,
            });
        }
        Ok(ClockMap::IDENTITY)
    };
    let map_u = rig_clock(&rig.imu_upper)?;
    let map_f = rig_clock(&rig.imu_forearm)?;
    let map_e = emg_clock(rig, emg)?;

    let ku = imu_kinematics(&rig.imu_upper, &f.kinematics)?;
    let kf = imu_kinematics(&rig.imu_forearm, &f.kinematics)?;
    let tu: Vec<f64> = rig.imu_upper.t_s.iter().map(|t| map_u.apply(*t)).collect();
    let tf: Vec<f64> = rig
        .imu_forearm
        .t_s
        .iter()
        .map(|t| map_f.apply(*t))
        .collect();

    // The common base: the F/T samples that every stream covers.
    let start = tu[0].max(tf[0]).max(ft.t_s[0]);
    let end = tu[tu.len() - 1]
        .min(tf[tf.len() - 1])
        .min(ft.t_s[ft.t_s.len() - 1]);
    let first = ft.t_s.partition_point(|t| *t < start);
    let last = ft.t_s.partition_point(|t| *t <= end);
    if last <= first + 1 {
        return Err(AlignError::NoOverlap.into());
    }
    let e = filter_err(&ft.file);
    let fz = f.force.filtfilt(&ft.fz_n).map_err(&e)?;
    let ty = f.force.filtfilt(&ft.ty_nm).map_err(&e)?;
    let t_s = ft.t_s[first..last].to_vec();

    let phi_u = align::interpolate(&tu, &ku.angle_deg, &t_s);
    let omega_u = align::interpolate(&tu, &ku.rate_dps, &t_s);
    let phi_f = align::interpolate(&tf, &kf.angle_deg, &t_s);
    let omega_f = align::interpolate(&tf, &kf.rate_dps, &t_s);
    let alpha_f = align::interpolate(&tf, &kf.accel_dps2, &t_s);

    let seg = Segment::forearm_hand(subject.body_mass_kg, subject.forearm_length_m);
    let n = t_s.len();
    let mut elbow_angle_deg = Vec::with_capacity(n);
    let mut elbow_velocity_dps = Vec::with_capacity(n);
    let mut torque_clinician_nm = Vec::with_capacity(n);
    let mut torque_muscle_nm = Vec::with_capacity(n);
    for k in 0..n {
        elbow_angle_deg.push(phi_f[k] - phi_u[k]); // θE = φf − φu
        elbow_velocity_dps.push(omega_f[k] - omega_u[k]); // θ̇E = ωf − ωu
        let j = first + k;
        let clinician = ty[j] + fz[j] * subject.lf_m; // (5.1)
        let muscle = clinician
            - seg.inertia_elbow_kgm2 * alpha_f[k].to_radians()
            - seg.mass_kg * G_MPS2 * seg.com_m * phi_f[k].to_radians().cos(); // (5.3)
        torque_clinician_nm.push(clinician);
        torque_muscle_nm.push(muscle);
    }
    Ok(TrialSeries {
        t_s,
        elbow_angle_deg,
        elbow_velocity_dps,
        forearm_angle_deg: phi_f,
        forearm_accel_dps2: alpha_f,
        torque_clinician_nm,
        torque_muscle_nm,
        clock_maps: [map_u, map_f, map_e],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn winter_forearm_hand_segment() {
        let s = Segment::forearm_hand(75.0, 0.27);
        assert!((s.mass_kg - 1.65).abs() < 1e-12);
        assert!((s.com_m - 0.18414).abs() < 1e-9);
        // Close to the trainer's rendered forearm (IH = 0.071 kg·m², mH = 1.63 kg, (4.12)).
        assert!((s.inertia_elbow_kgm2 - 0.0822).abs() < 1e-3, "{s:?}");
    }

    #[test]
    fn gyro_bias_is_the_rate_the_angle_does_not_show() {
        let t: Vec<f64> = (0..101).map(|i| i as f64 * 0.01).collect();
        let angle: Vec<f64> = t.iter().map(|t| 10.0 * t).collect();
        let gyro: Vec<f64> = t.iter().map(|_| 10.0 + 1.5).collect();
        assert!((gyro_bias_dps(&t, &angle, &gyro) - 1.5).abs() < 1e-9);
    }
}
