//! `gateway calibrate`'s arithmetic, pure: averages of the sensors' counts at rest give the
//! zero offsets, and a deflection under a known load checks the spring constant.

use super::sensor_packet::SensorPacket;
use crate::params::physical::{ABS_COUNTS_PER_TURN, Calibration};
use std::f64::consts::TAU;

/// Running sums of packets' counts (absolute encoders unwrapped around their first reading,
/// so a rest position on the 16383 → 0 seam averages right).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CountAverages {
    n: u64,
    first_joint: Option<f64>,
    first_inversion: Option<f64>,
    joint: f64,
    inversion: f64,
    spring: f64,
    fsr: [f64; 8],
    load_cell: f64,
}

fn near(first: f64, counts: u16) -> f64 {
    let half = ABS_COUNTS_PER_TURN / 2.0;
    first + (f64::from(counts) - first + half).rem_euclid(ABS_COUNTS_PER_TURN) - half
}

impl CountAverages {
    pub fn add(&mut self, p: &SensorPacket) {
        let fj = *self.first_joint.get_or_insert(f64::from(p.joint_counts));
        let fi = *self
            .first_inversion
            .get_or_insert(f64::from(p.inversion_counts));
        self.n += 1;
        self.joint += near(fj, p.joint_counts);
        self.inversion += near(fi, p.inversion_counts);
        self.spring += f64::from(p.spring_counts);
        for (s, c) in self.fsr.iter_mut().zip(p.fsr_counts) {
            *s += f64::from(c);
        }
        self.load_cell += f64::from(p.load_cell_counts);
    }
    pub fn count(&self) -> u64 {
        self.n
    }
    fn mean(&self, sum: f64) -> f64 {
        sum / self.n.max(1) as f64
    }
    pub fn spring_counts(&self) -> f64 {
        self.mean(self.spring)
    }

    /// The calibration with every zero offset taken from these rest readings: the joint
    /// rests at `q_rest_rad`, the spring is relaxed, the foot neutral and untouched, the
    /// tendon unloaded. `None` without readings.
    pub fn zero_offsets(&self, cal: &Calibration, q_rest_rad: f64) -> Option<Calibration> {
        if self.n == 0 {
            return None;
        }
        let mut c = *cal;
        let joint = self.mean(self.joint) - cal.joint_sign * q_rest_rad * ABS_COUNTS_PER_TURN / TAU;
        c.joint_zero_counts = (joint + ABS_COUNTS_PER_TURN / 2.0).rem_euclid(ABS_COUNTS_PER_TURN)
            - ABS_COUNTS_PER_TURN / 2.0;
        c.inversion_zero_counts = self.mean(self.inversion).rem_euclid(ABS_COUNTS_PER_TURN);
        c.spring_zero_counts = self.mean(self.spring);
        for (z, s) in c.fsr_zero_counts.iter_mut().zip(self.fsr) {
            *z = self.mean(s);
        }
        c.load_cell_zero_counts = self.mean(self.load_cell);
        Some(c)
    }
}

/// The spring constant measured under a known load against the hardware set's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpringCheck {
    pub deflection_rad: f64,
    pub measured_nm_per_rad: f64,
    pub expected_nm_per_rad: f64,
    pub deviation_pct: f64,
}

/// `loaded`: readings while `load_nm` acts on the joint with the motor held (calibrated
/// `cal`, so the spring's zero is the relaxed one).
pub fn spring_check(
    cal: &Calibration,
    loaded: &CountAverages,
    load_nm: f64,
    expected_nm_per_rad: f64,
) -> Option<SpringCheck> {
    if loaded.count() == 0 {
        return None;
    }
    let x = loaded
        .spring_counts()
        .round()
        .clamp(f64::from(i32::MIN), f64::from(i32::MAX));
    let deflection_rad = cal.spring_rad(x as i32);
    if deflection_rad.abs() < 1e-9 {
        return None;
    }
    let measured = (load_nm / deflection_rad).abs();
    Some(SpringCheck {
        deflection_rad,
        measured_nm_per_rad: measured,
        expected_nm_per_rad,
        deviation_pct: 100.0 * (measured / expected_nm_per_rad - 1.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::physical::{CanSection, CanTransportKind, PhysicalFile, SerialSection};
    use protocol::TrainerKind;

    fn truth() -> Calibration {
        let mut c = PhysicalFile::research_default(
            TrainerKind::Ankle,
            CanSection {
                transport: CanTransportKind::Socketcan,
                interface: Some("can0".into()),
                socket: None,
                esc_id: 1,
            },
            SerialSection {
                device: "/dev/null".into(),
                baud: 115_200,
            },
        )
        .calibration;
        c.joint_zero_counts = -20.0; // Rest sits on the 16383 → 0 seam.
        c.spring_zero_counts = 1234.0;
        c.inversion_zero_counts = 16380.0;
        c.fsr_zero_counts = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0];
        c.load_cell_zero_counts = 321.0;
        c
    }

    #[test]
    fn zero_offsets_from_rest_readings() {
        let t = truth();
        let q_rest = 0.0;
        let mut avg = CountAverages::default();
        for k in 0..100 {
            let wobble = (k % 3) as f64 - 1.0;
            let mut fsr_counts = [0u16; 8];
            for (i, f) in fsr_counts.iter_mut().enumerate() {
                *f = t.fsr_zero_counts[i] as u16;
            }
            avg.add(&SensorPacket {
                joint_counts: t.joint_counts(q_rest + wobble * TAU / 16384.0),
                spring_counts: t.spring_counts(0.0),
                inversion_counts: t.inversion_counts(wobble * 0.02),
                fsr_counts,
                load_cell_counts: t.load_cell_counts(0.0),
                ..Default::default()
            });
        }
        let mut start = t;
        start.joint_zero_counts = 0.0;
        start.spring_zero_counts = 0.0;
        let got = avg.zero_offsets(&start, q_rest).unwrap();
        assert!(
            (got.joint_zero_counts - t.joint_zero_counts).abs() < 0.5,
            "{got:?}"
        );
        assert!((got.inversion_zero_counts - t.inversion_zero_counts).abs() < 0.5);
        assert_eq!(got.spring_zero_counts, t.spring_zero_counts);
        assert_eq!(got.fsr_zero_counts, t.fsr_zero_counts);
        assert_eq!(got.load_cell_zero_counts, t.load_cell_zero_counts);
        assert_eq!(CountAverages::default().zero_offsets(&start, 0.0), None);
    }

    #[test]
    fn spring_constant_under_a_known_load() {
        let t = truth();
        let k = 1650.0;
        let load_nm = 5.0;
        let mut loaded = CountAverages::default();
        for _ in 0..10 {
            loaded.add(&SensorPacket {
                spring_counts: t.spring_counts(load_nm / k),
                ..Default::default()
            });
        }
        let c = spring_check(&t, &loaded, load_nm, k).unwrap();
        assert!(c.deviation_pct.abs() < 1.0, "{c:?}");
        let soft = spring_check(&t, &loaded, load_nm, 2.0 * k).unwrap();
        assert!((soft.deviation_pct + 50.0).abs() < 1.0, "{soft:?}");
    }
}
