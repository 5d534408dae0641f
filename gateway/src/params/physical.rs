//! The hardware file of a physical trainer (`gateway run --physical FILE`): which CAN
//! transport and ESC, which serial device, the drivetrain's ratios, the fault limits and the
//! sensors' calibration. Parsed once at the edge into [`PhysicalFile`] (ranges checked beside
//! each field, errors naming the key); the numbers are `Copy` so the rt thread owns them, and
//! [`Calibration`] / [`Ratios`] hold the pure conversions between the sensors' counts and the
//! joint-side units of `hw::Sensors` (the virtual devices use the inverse ones).

use super::ParamError;
use super::check::Check;
use protocol::TrainerKind;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

/// The M3508's planetary gearbox, rotor turns per output turn (19.2:1).
pub const M3508_GEAR_RATIO: f64 = 3591.0 / 187.0;
/// AMT22 and AS5048: counts per turn (14 bit).
pub const ABS_COUNTS_PER_TURN: f64 = 16384.0;
/// AS5311: 2 mm per pole pair, 4096 counts per pole pair.
pub const AS5311_M_PER_COUNT: f64 = 2e-3 / 4096.0;

checked_params! {
    /// The drivetrain between the M3508's rotor and the joint.
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
    #[serde(deny_unknown_fields)]
    pub struct Ratios {
        /// The M3508's planetary gearbox, 3591/187 ≈ 19.2.
        pub gear_ratio: f64 = range(1.0, 100.0),
        /// Belt (and linkage) after the gearbox: 3.2 on the ankle, 5 on the arm.
        pub stage_ratio: f64 = range(0.1, 100.0),
        /// +1 when positive current turns the joint toward +q.
        pub motor_sign: f64 = sign(),
    }
}

checked_params! {
    /// What becomes a fault.
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
    #[serde(deny_unknown_fields)]
    pub struct Limits {
        /// The most current ever sent (the parameter set's limit applies too; the lower wins).
        pub current_limit_a: f64 = range(0.1, 20.0),
        /// ESC feedback older than this is a missing ESC.
        pub esc_timeout_ms: u32 = count(1, 100),
        /// ESC temperature at or above this is an over-temperature (clears 5 °C below).
        pub max_temperature_c: f64 = range(20.0, 125.0),
        /// This many refused sensor packets (CRC or framing) …
        pub crc_burst_failures: u32 = count(1, 1000),
        /// … within this window is a CRC-failure burst.
        pub crc_burst_window_ms: u32 = count(1, 1000),
    }
}

checked_params! {
    /// Zero offsets and scales of the sensors (`gateway calibrate` writes the offsets).
    #[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
    #[serde(deny_unknown_fields)]
    pub struct Calibration {
        /// AMT22 counts at q = 0.
        pub joint_zero_counts: f64 = range(-16384.0, 16384.0),
        pub joint_sign: f64 = sign(),
        /// AS5311 counts with the spring relaxed.
        pub spring_zero_counts: f64 = range(-1e9, 1e9),
        /// The lever the spring cage's linear deflection acts on: deflection rad = x / lever.
        pub spring_lever_m: f64 = range(1e-3, 1.0),
        pub spring_sign: f64 = sign(),
        /// AS5048 counts at neutral inversion.
        pub inversion_zero_counts: f64 = range(0.0, 16383.0),
        pub inversion_sign: f64 = sign(),
        /// FSR force per ADC count above its zero.
        pub fsr_n_per_count: f64 = range(0.0, 10.0),
        pub fsr_zero_counts: [f64; 8] = each(0.0, 65535.0),
        /// Load-cell ADC counts at rest (the behaviour set applies F = 0.56·ADC − 0.011).
        pub load_cell_zero_counts: f64 = range(0.0, 65535.0),
        /// The clinical joint angle the trainer rests at during `gateway calibrate`.
        pub rest_angle_deg: f64 = range(-180.0, 180.0),
    }
}

/// Maps a difference of absolute-encoder counts into [−8192, 8192).
fn wrap_abs(counts: f64) -> f64 {
    (counts + ABS_COUNTS_PER_TURN / 2.0).rem_euclid(ABS_COUNTS_PER_TURN) - ABS_COUNTS_PER_TURN / 2.0
}

impl Calibration {
    pub fn joint_rad(&self, counts: u16) -> f64 {
        self.joint_sign * wrap_abs(f64::from(counts) - self.joint_zero_counts) * TAU
            / ABS_COUNTS_PER_TURN
    }
    pub fn joint_counts(&self, q_rad: f64) -> u16 {
        let c =
            (self.joint_sign * q_rad * ABS_COUNTS_PER_TURN / TAU + self.joint_zero_counts).round();
        c.rem_euclid(ABS_COUNTS_PER_TURN) as u16
    }
    pub fn spring_rad(&self, counts: i32) -> f64 {
        self.spring_sign * (f64::from(counts) - self.spring_zero_counts) * AS5311_M_PER_COUNT
            / self.spring_lever_m
    }
    pub fn spring_counts(&self, deflection_rad: f64) -> i32 {
        let c = self.spring_sign * deflection_rad * self.spring_lever_m / AS5311_M_PER_COUNT
            + self.spring_zero_counts;
        c.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
    pub fn inversion_deg(&self, counts: u16) -> f64 {
        self.inversion_sign * wrap_abs(f64::from(counts) - self.inversion_zero_counts) * 360.0
            / ABS_COUNTS_PER_TURN
    }
    pub fn inversion_counts(&self, deg: f64) -> u16 {
        let c = (self.inversion_sign * deg * ABS_COUNTS_PER_TURN / 360.0
            + self.inversion_zero_counts)
            .round();
        c.rem_euclid(ABS_COUNTS_PER_TURN) as u16
    }
    pub fn fsr_n(&self, i: usize, counts: u16) -> f64 {
        (f64::from(counts) - self.fsr_zero_counts[i % 8]).max(0.0) * self.fsr_n_per_count
    }
    pub fn fsr_counts(&self, i: usize, force_n: f64) -> u16 {
        if self.fsr_n_per_count <= 0.0 {
            return self.fsr_zero_counts[i % 8] as u16;
        }
        (force_n.max(0.0) / self.fsr_n_per_count + self.fsr_zero_counts[i % 8])
            .round()
            .clamp(0.0, 65535.0) as u16
    }
    /// Load-cell counts above rest, what `Sensors::tap_adc` carries.
    pub fn tap_adc(&self, counts: u16) -> f64 {
        f64::from(counts) - self.load_cell_zero_counts
    }
    pub fn load_cell_counts(&self, tap_adc: f64) -> u16 {
        (tap_adc + self.load_cell_zero_counts)
            .round()
            .clamp(0.0, 65535.0) as u16
    }
}

impl Ratios {
    /// Rotor turns per joint turn.
    pub fn total(&self) -> f64 {
        self.gear_ratio * self.stage_ratio
    }
    /// Rotor angle (rad, before the gearbox) → motor angle reflected to the joint.
    pub fn motor_joint_rad(&self, rotor_rad: f64) -> f64 {
        self.motor_sign * rotor_rad / self.total()
    }
    pub fn rotor_rad(&self, motor_joint_rad: f64) -> f64 {
        self.motor_sign * motor_joint_rad * self.total()
    }
}

/// Which CAN transport, as the file names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CanTransportKind {
    /// A Linux SocketCAN interface (`interface = "can0"`).
    Socketcan,
    /// A unix-datagram socket carrying `struct can_frame`s (`socket = …`): the virtual
    /// trainer's stand-in for a bus between two processes.
    UnixDatagram,
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CanSection {
    pub transport: CanTransportKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interface: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub socket: Option<PathBuf>,
    /// 1‥8, the C620's LED blink count.
    pub esc_id: u8,
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SerialSection {
    /// `/dev/ttyACM0` (better: the udev symlink `/dev/nmt-sensor-board`), or a pty.
    pub device: PathBuf,
    #[serde(default = "default_baud")]
    pub baud: u32,
}

fn default_baud() -> u32 {
    115_200
}

/// Present only when the file connects to `gateway virtual-trainer`: where the virtual
/// trainee hears which maneuver to perform (a person does that on a real trainer).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualSection {
    pub trainee_socket: PathBuf,
}

/// A parsed, checked hardware file.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicalFile {
    pub trainer: TrainerKind,
    pub can: CanSection,
    pub serial: SerialSection,
    pub ratios: Ratios,
    pub limits: Limits,
    pub calibration: Calibration,
    #[serde(default, rename = "virtual", skip_serializing_if = "Option::is_none")]
    pub virtual_trainee: Option<VirtualSection>,
}

impl PhysicalFile {
    /// Parses and checks a file's text; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Self, ParamError> {
        let f: PhysicalFile = toml::from_str(text).map_err(|e| ParamError::Syntax {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        f.check(file)?;
        Ok(f)
    }

    pub fn load(path: &Path) -> Result<Self, ParamError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ParamError::Io {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&file, &text)
    }

    pub fn check(&self, file: &str) -> Result<(), ParamError> {
        let c = Check { file };
        self.ratios.check_ranges(&c, "ratios")?;
        self.limits.check_ranges(&c, "limits")?;
        self.calibration.check_ranges(&c, "calibration")?;
        if !(1..=8).contains(&self.can.esc_id) {
            return Err(c.invalid(
                "can.esc_id",
                format!("must be within [1, 8], got {}", self.can.esc_id),
            ));
        }
        match self.can.transport {
            CanTransportKind::Socketcan if self.can.interface.is_none() => {
                return Err(c.invalid(
                    "can.interface",
                    "is required with transport = \"socketcan\"".into(),
                ));
            }
            CanTransportKind::UnixDatagram if self.can.socket.is_none() => {
                return Err(c.invalid(
                    "can.socket",
                    "is required with transport = \"unix-datagram\"".into(),
                ));
            }
            _ => {}
        }
        Ok(())
    }

    /// The file as TOML (what `gateway virtual-trainer` prints and `calibrate` writes).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The defaults for a trainer of the research (ratios, limits; calibration at zero
    /// offsets), on the given transports.
    pub fn research_default(trainer: TrainerKind, can: CanSection, serial: SerialSection) -> Self {
        let (stage_ratio, lever_m, rest_angle_deg) = match trainer {
            // The ankle's 3.2:1 belt (the plant's torque constant: 0.3 Nm/A × 3.214).
            TrainerKind::Ankle => (3.214, 0.049, 0.0),
            // The arm's N = 5 (seed 4.14).
            TrainerKind::Arm => (5.0, 0.049, 45.0),
        };
        Self {
            trainer,
            can,
            serial,
            ratios: Ratios {
                gear_ratio: M3508_GEAR_RATIO,
                stage_ratio,
                motor_sign: 1.0,
            },
            limits: Limits {
                current_limit_a: 20.0,
                esc_timeout_ms: 2,
                max_temperature_c: 80.0,
                crc_burst_failures: 3,
                crc_burst_window_ms: 100,
            },
            calibration: Calibration {
                joint_zero_counts: 0.0,
                joint_sign: 1.0,
                spring_zero_counts: 0.0,
                spring_lever_m: lever_m,
                spring_sign: 1.0,
                inversion_zero_counts: 8192.0,
                inversion_sign: 1.0,
                fsr_n_per_count: 0.01,
                fsr_zero_counts: [0.0; 8],
                load_cell_zero_counts: 100.0,
                rest_angle_deg,
            },
            virtual_trainee: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PhysicalFile {
        PhysicalFile::research_default(
            TrainerKind::Ankle,
            CanSection {
                transport: CanTransportKind::Socketcan,
                interface: Some("can0".into()),
                socket: None,
                esc_id: 1,
            },
            SerialSection {
                device: "/dev/ttyACM0".into(),
                baud: 115_200,
            },
        )
    }

    fn check_err(edit: impl Fn(&mut String), want: &str) {
        let mut text = sample().to_toml();
        edit(&mut text);
        let err = PhysicalFile::parse("trainer.toml", &text)
            .unwrap_err()
            .to_string();
        assert!(err.contains(want), "{err}");
    }

    #[test]
    fn round_trips_and_refuses_bad_values() {
        let f = sample();
        assert_eq!(PhysicalFile::parse("t", &f.to_toml()).unwrap(), f);
        check_err(
            |t| *t = t.replace("esc_id = 1", "esc_id = 9"),
            "`can.esc_id` must be within [1, 8]",
        );
        check_err(
            |t| *t = t.replace("interface = \"can0\"\n", ""),
            "`can.interface` is required",
        );
        check_err(
            |t| *t = t.replace("current_limit_a = 20.0", "current_limit_a = 50.0"),
            "`limits.current_limit_a` must be within [0.1, 20]",
        );
        check_err(
            |t| *t = t.replace("joint_sign = 1.0", "joint_sign = 0.5"),
            "`calibration.joint_sign` must be 1 or -1",
        );
        check_err(|t| t.push_str("\n[extra]\nx = 1\n"), "unknown field");
    }

    #[test]
    fn conversions_invert() {
        let mut c = sample().calibration;
        c.joint_zero_counts = 1000.0;
        c.joint_sign = -1.0;
        for q in [-1.0, -0.3, 0.0, 0.2, 1.5, 2.9] {
            let back = c.joint_rad(c.joint_counts(q));
            assert!((back - q).abs() <= TAU / 16384.0, "{q} → {back}");
        }
        for d in [-0.05, 0.0, 1e-4, 0.03] {
            let back = c.spring_rad(c.spring_counts(d));
            assert!((back - d).abs() < 1e-5, "{d} → {back}");
        }
        for deg in [-30.0, 0.0, 12.5] {
            assert!((c.inversion_deg(c.inversion_counts(deg)) - deg).abs() < 0.03);
        }
        assert_eq!(c.fsr_n(0, c.fsr_counts(0, 4.0)), 4.0);
        assert_eq!(c.tap_adc(c.load_cell_counts(250.0)), 250.0);
        let r = sample().ratios;
        assert!((r.motor_joint_rad(r.rotor_rad(0.7)) - 0.7).abs() < 1e-12);
        assert!((r.total() - 3591.0 / 187.0 * 3.214).abs() < 1e-9);
    }
}
