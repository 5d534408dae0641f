//! The hardware boundary: the [`Trainer`] trait (lifecycle `start` → `read`/`write` each tick →
//! `stop`) and its implementations: [`SimTrainer`], the simulated SEA plant with the virtual
//! trainee holding it, and `physical::HwTrainer`, the research's trainer (the C620 over a
//! [`can::CanBus`], the sensor board over [`serial::SerialLink`]). The rt loop and the
//! `simulate` command drive any `Trainer` through the same per-tick step.
//!
//! Pure codecs (`c620`, `sensor_packet`, `calibrate`) do no I/O; `can`, `socket_can` and
//! `serial` are the transports; `edge` opens what a hardware file names; `virtual_devices`
//! speak the real wire protocols from a simulated trainer, for tests and a bench.

pub mod c620;
pub mod calibrate;
pub mod can;
pub mod edge;
pub mod physical;
pub mod sensor_packet;
pub mod serial;
pub mod socket_can;
pub mod virtual_devices;

use crate::params::HwParams;
use crate::plant::trainee::Trainee;
use crate::plant::{Hand, SeaPlant, Truth};
use protocol::Maneuver;
use protocol::TrainerKind;

/// One tick's sensor readings, joint-side units (see `plant`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sensors {
    /// Increments with every fresh reading; a stuck value means stale data.
    pub sequence: u64,
    /// AMT22 absolute encoder, joint angle `q`.
    pub joint_angle_rad: f64,
    /// Motor encoder, reflected to the joint.
    pub motor_angle_rad: f64,
    /// AS5311 spring deflection, reflected to the joint.
    pub spring_deflection_rad: f64,
    pub motor_current_a: f64,
    /// The eight forefoot FSRs (ankle only).
    pub fsr_n: [f64; 8],
    /// AS5048 inversion/eversion angle (ankle only), inversion negative.
    pub inversion_deg: f64,
    /// Tendon load-cell ADC counts (ankle only).
    pub tap_adc: f64,
    /// Where the hammer landed relative to the sweet spot (along, across), mm.
    pub tap_position_mm: [f64; 2],
}

impl Sensors {
    pub fn all_finite(&self) -> bool {
        [
            self.joint_angle_rad,
            self.motor_angle_rad,
            self.spring_deflection_rad,
            self.motor_current_a,
            self.inversion_deg,
            self.tap_adc,
        ]
        .iter()
        .chain(self.fsr_n.iter())
        .all(|x| x.is_finite())
    }
    pub fn max_fsr_n(&self) -> f64 {
        self.fsr_n.iter().cloned().fold(0.0, f64::max)
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MotorCommand {
    pub current_a: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum HwError {
    #[error("the trainer has not been started")]
    NotStarted,
    #[error("no sensor reading this tick")]
    Dropout,
    #[error("the trainer's bus failed: {0}")]
    Bus(&'static str),
    #[error("hardware fault: {}", .0.as_str())]
    Fault(HwFault),
}

impl HwError {
    /// The hardware fault this error reports, if it is one.
    pub fn fault(&self) -> Option<HwFault> {
        match self {
            HwError::Fault(f) => Some(*f),
            _ => None,
        }
    }
}

/// A fault a hardware driver detects itself (the safety supervisor records it as the cause).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HwFault {
    /// The ESC reports a temperature at or above the file's limit.
    OverTemperature,
    /// The CAN controller went bus-off.
    CanBusOff,
    /// The CAN controller went error-passive.
    CanErrorPassive,
    /// No feedback from the ESC within the file's timeout, or the CAN transport is gone.
    EscMissing,
    /// Too many sensor packets refused (CRC or framing) within the file's window.
    SerialCrcBurst,
    /// The sensor board's serial device is gone.
    SerialDisconnected,
}

impl HwFault {
    pub fn as_str(self) -> &'static str {
        match self {
            HwFault::OverTemperature => "over_temperature",
            HwFault::CanBusOff => "can_bus_off",
            HwFault::CanErrorPassive => "can_error_passive",
            HwFault::EscMissing => "esc_missing",
            HwFault::SerialCrcBurst => "serial_crc_burst",
            HwFault::SerialDisconnected => "serial_disconnected",
        }
    }
}

/// Faults a test or a demo can inject into the simulated trainer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimFault {
    /// `read` fails for this many ticks.
    Dropout { ticks: u32 },
    /// The joint angle reads NaN for this many ticks.
    NotANumber { ticks: u32 },
    /// The joint encoder's reading jumps by this much (and stays offset until cleared).
    EncoderJump { deg: f64 },
    /// The sequence number stops advancing for this many ticks.
    Stale { ticks: u32 },
    /// The next `read` blocks this long (the loop overruns).
    Stall { ms: u32 },
    /// Removes a lasting fault (the encoder offset).
    Clear,
}

/// A trainer: sensors in, motor command out, with a lifecycle.
pub trait Trainer: Send {
    fn kind(&self) -> TrainerKind;
    fn start(&mut self) -> Result<(), HwError>;
    fn read(&mut self) -> Result<Sensors, HwError>;
    /// Applies the command; on the simulated trainer this also advances the plant one tick.
    fn write(&mut self, cmd: MotorCommand) -> Result<(), HwError>;
    /// Leaves the motor unpowered.
    fn stop(&mut self);
    /// The virtual trainee starts a maneuver (real hardware: a person does; ignored).
    fn begin_maneuver(&mut self, _m: Maneuver) {}
    /// The simulation's ground truth (none on hardware).
    fn truth(&self) -> Option<Truth> {
        None
    }
    /// Injects a fault (simulated trainers only).
    fn inject(&mut self, _f: SimFault) {}
}

/// The simulated trainer: plant + virtual trainee, advanced 1 ms per `write`.
#[derive(Debug, Clone)]
pub struct SimTrainer {
    kind: TrainerKind,
    hw: HwParams,
    plant: SeaPlant,
    trainee: Trainee,
    dt_s: f64,
    t_s: f64,
    sequence: u64,
    started: bool,
    dropout_ticks: u32,
    nan_ticks: u32,
    stale_ticks: u32,
    stall_ms: u32,
    encoder_offset_rad: f64,
}

impl SimTrainer {
    /// A trainer at rest at the clinical angle `angle_deg`. `imperfect` switches the plant's
    /// friction, backlash, quantisation and noise on; `seed` makes the noise reproducible.
    pub fn new(
        kind: TrainerKind,
        hw: HwParams,
        angle_deg: f64,
        imperfect: bool,
        seed: u64,
    ) -> Self {
        let dt_s = 1e-3;
        Self {
            kind,
            hw,
            plant: SeaPlant::new(hw.plant, dt_s, angle_deg, imperfect, seed),
            trainee: Trainee::new(hw.trainee, angle_deg),
            dt_s,
            t_s: 0.0,
            sequence: 0,
            started: false,
            dropout_ticks: 0,
            nan_ticks: 0,
            stale_ticks: 0,
            stall_ms: 0,
            encoder_offset_rad: 0.0,
        }
    }

    pub fn plant(&self) -> &SeaPlant {
        &self.plant
    }
    pub fn trainee(&self) -> &Trainee {
        &self.trainee
    }
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    fn hand(&self) -> (Hand, crate::plant::trainee::Action) {
        let a = self.trainee.act(self.t_s);
        let s = self.hw.plant.angle_sign;
        let per_deg = 180.0 / std::f64::consts::PI;
        (
            Hand {
                target_q_rad: self.plant.joint_rad(a.target_deg),
                target_qd_rad_s: s * a.target_dps.to_radians(),
                stiffness_nm_per_rad: a.stiffness_nm_per_deg * per_deg,
                damping_nm_s_per_rad: a.damping_nm_per_dps * per_deg,
                limit_nm: a.limit_nm,
            },
            a,
        )
    }
}

impl Trainer for SimTrainer {
    fn kind(&self) -> TrainerKind {
        self.kind
    }

    fn start(&mut self) -> Result<(), HwError> {
        self.started = true;
        Ok(())
    }

    fn read(&mut self) -> Result<Sensors, HwError> {
        if !self.started {
            return Err(HwError::NotStarted);
        }
        if self.stall_ms > 0 {
            // Fault injection only: the bus blocks, so the loop overruns.
            std::thread::sleep(std::time::Duration::from_millis(u64::from(self.stall_ms)));
            self.stall_ms = 0;
        }
        if self.dropout_ticks > 0 {
            self.dropout_ticks -= 1;
            return Err(HwError::Dropout);
        }
        if self.stale_ticks > 0 {
            self.stale_ticks -= 1;
        } else {
            self.sequence += 1;
        }
        let r = self.plant.read();
        let (_, a) = self.hand();
        let mut joint = r.joint_angle_rad + self.encoder_offset_rad;
        if self.nan_ticks > 0 {
            self.nan_ticks -= 1;
            joint = f64::NAN;
        }
        Ok(Sensors {
            sequence: self.sequence,
            joint_angle_rad: joint,
            motor_angle_rad: r.motor_angle_rad,
            spring_deflection_rad: r.spring_deflection_rad,
            motor_current_a: r.motor_current_a,
            fsr_n: [a.fsr_n; 8],
            inversion_deg: a.inversion_deg,
            tap_adc: a.tap_force_n * self.hw.plant.load_cell_counts_per_n,
            tap_position_mm: a.tap_position_mm,
        })
    }

    fn write(&mut self, cmd: MotorCommand) -> Result<(), HwError> {
        if !self.started {
            return Err(HwError::NotStarted);
        }
        let limb_deg = self.plant.clinical_deg(self.plant.truth().q_rad);
        self.trainee.feel(self.t_s, self.dt_s, limb_deg);
        let (hand, _) = self.hand();
        self.plant.step(cmd.current_a, &hand);
        self.t_s += self.dt_s;
        Ok(())
    }

    fn stop(&mut self) {
        self.started = false;
    }

    fn begin_maneuver(&mut self, m: Maneuver) {
        let angle = self.plant.clinical_deg(self.plant.truth().q_rad);
        self.trainee.begin(m, self.t_s, angle);
    }

    fn truth(&self) -> Option<Truth> {
        Some(self.plant.truth())
    }

    fn inject(&mut self, f: SimFault) {
        match f {
            SimFault::Dropout { ticks } => self.dropout_ticks = ticks,
            SimFault::NotANumber { ticks } => self.nan_ticks = ticks,
            SimFault::EncoderJump { deg } => self.encoder_offset_rad += deg.to_radians(),
            SimFault::Stale { ticks } => self.stale_ticks = ticks,
            SimFault::Stall { ms } => self.stall_ms = ms,
            SimFault::Clear => self.encoder_offset_rad = 0.0,
        }
    }
}
