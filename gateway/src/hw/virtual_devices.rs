//! Virtual devices that speak the real wire protocols from one simulated trainer: a virtual
//! C620 (CAN feedback frames with the real scaling, quantisation and 13-bit wrapping rotor
//! angle) and a virtual sensor board (COBS/CRC packets written into a pseudo-terminal), both
//! from the same [`SimTrainer`] (plant + virtual trainee), for tests and for a bench without
//! hardware (`gateway virtual-trainer`).
//!
//! Two ways to drive them:
//! - [`VirtualDevices::poll`], lockstep: each command frame for its ESC applies the current,
//!   advances the plant one millisecond and answers with a feedback frame and one packet of
//!   the same instant, so a run is comparable tick for tick with `SimTrainer`'s (the
//!   single-process tests step the loop and the devices alternately);
//! - [`VirtualDevices::serve`], free-running as the real devices are: the plant advances on
//!   its own 1 kHz clock with the last commanded current held, and each step publishes a
//!   feedback frame and a packet (the real C620 streams at 1 kHz, the Teensy at 1.5 kHz) —
//!   what `gateway virtual-trainer` does, where the loop is another process and may be late.

use super::c620::{self, EscId, Feedback};
use super::can::{CAN_ERR_FLAG, DeviceBus, RawFrame};
use super::sensor_packet::{FLAG_AMT22_ERROR, SensorPacket};
use super::{SimTrainer, Trainer};
use crate::params::physical::{Calibration, PhysicalFile, Ratios};
use crate::plant::Truth;
use protocol::Maneuver;
use serialport::{SerialPort, TTYPort};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Faults the virtual devices can be told to show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VirtualFaults {
    /// The C620 stops answering (its power or CAN wire is cut).
    pub esc_silent: bool,
    /// Overrides the C620's temperature byte.
    pub temperature_c: Option<u8>,
    /// This many of the next packets go out with a broken CRC.
    pub corrupt_packets: u32,
}

/// A pseudo-terminal standing in for the board's USB CDC device: the master (the board's
/// side) and the slave, held open so that its raw settings stay while nobody else has it.
pub struct Pty {
    master: TTYPort,
    _slave: TTYPort,
    pub path: PathBuf,
}

impl Pty {
    pub fn open() -> std::io::Result<Self> {
        let (mut master, slave) = TTYPort::pair().map_err(std::io::Error::other)?;
        let path = PathBuf::from(slave.name().unwrap_or_default());
        // A full pty (nobody reading) drops packets instead of stalling the plant.
        master
            .set_timeout(Duration::ZERO)
            .map_err(std::io::Error::other)?;
        Ok(Self {
            master,
            _slave: slave,
            path,
        })
    }
}

/// The virtual C620 and sensor board around one simulated trainer.
pub struct VirtualDevices {
    sim: SimTrainer,
    esc: EscId,
    ratios: Ratios,
    cal: Calibration,
    can: Box<dyn DeviceBus>,
    board: Option<Pty>,
    packet_sequence: u16,
    temperature_c: u8,
    pub faults: VirtualFaults,
    /// Packets the pty could not take (nobody reading).
    pub dropped_packets: u64,
    pub steps: u64,
    held_current_a: f64,
    next_step: Option<Instant>,
}

impl VirtualDevices {
    pub fn new(
        mut sim: SimTrainer,
        file: &PhysicalFile,
        can: Box<dyn DeviceBus>,
        board: Pty,
    ) -> Result<Self, c620::C620Error> {
        let _ = sim.start();
        Ok(Self {
            sim,
            esc: EscId::new(file.can.esc_id)?,
            ratios: file.ratios,
            cal: file.calibration,
            can,
            board: Some(board),
            packet_sequence: 0,
            temperature_c: 32,
            faults: VirtualFaults::default(),
            dropped_packets: 0,
            steps: 0,
            held_current_a: 0.0,
            next_step: None,
        })
    }

    /// Sends the present state (feedback and a packet) without advancing the plant.
    pub fn prime(&mut self) {
        self.publish();
    }

    /// Handles every command frame waiting on the bus: for this ESC's group, applies the
    /// current, advances the plant one tick and publishes. Returns how many steps it took.
    pub fn poll(&mut self) -> usize {
        let mut steps = 0;
        while self.poll_one() {
            steps += 1;
        }
        steps
    }

    /// Lockstep, one command at a time: takes frames until a command for this ESC's group,
    /// applies it, advances the plant one tick and publishes; false when the bus ran dry
    /// first. (On a bus whose receive waits, the caller gets control back after each
    /// command, to look at its other inputs between ticks.)
    pub fn poll_one(&mut self) -> bool {
        while let Ok(Some(f)) = self.can.recv_raw() {
            if let Some(current_a) = self.command_current_a(&f) {
                let _ = self.sim.write(super::MotorCommand { current_a });
                self.steps += 1;
                self.publish();
                return true;
            }
        }
        false
    }

    /// The current a command frame gives this ESC, if it is one for its group.
    fn command_current_a(&self, f: &RawFrame) -> Option<f64> {
        let id = f.standard_id()?;
        let (group, counts) = c620::decode_command(id, f.payload())?;
        (group == self.esc.group())
            .then(|| self.ratios.motor_sign * c620::counts_to_current_a(counts[self.esc.slot()]))
    }

    /// Free-running: takes the commands waiting (the last one holds), then advances the plant
    /// one tick per millisecond of `now` since the last step, publishing after each (at most
    /// five at once; further behind, it resynchronises). Returns the steps taken.
    pub fn serve(&mut self, now: Instant) -> usize {
        while let Ok(Some(f)) = self.can.recv_raw() {
            if let Some(a) = self.command_current_a(&f) {
                self.held_current_a = a;
            }
        }
        let period = Duration::from_millis(1);
        let next = self.next_step.get_or_insert(now);
        let mut steps = 0;
        while *next <= now && steps < 5 {
            *next += period;
            steps += 1;
        }
        if now > *next + 10 * period {
            *next = now + period;
        }
        for _ in 0..steps {
            let _ = self.sim.write(super::MotorCommand {
                current_a: self.held_current_a,
            });
            self.steps += 1;
            self.publish();
        }
        steps
    }

    /// When the next free-running step is due.
    pub fn next_step(&self) -> Option<Instant> {
        self.next_step
    }

    fn publish(&mut self) {
        let Ok(s) = self.sim.read() else { return };
        let truth = self.sim.truth().unwrap_or_default();
        if !self.faults.esc_silent {
            let rotor_counts = self.ratios.rotor_rad(s.motor_angle_rad)
                * c620::ROTOR_COUNTS_PER_TURN as f64
                / std::f64::consts::TAU;
            let rpm = self.ratios.rotor_rad(truth.motor_rad_s) * 60.0 / std::f64::consts::TAU;
            let fb = Feedback {
                esc: self.esc,
                rotor_angle_counts: (rotor_counts.round() as i64)
                    .rem_euclid(c620::ROTOR_COUNTS_PER_TURN)
                    as u16,
                speed_rpm: rpm.round().clamp(-32768.0, 32767.0) as i16,
                torque_current_counts: c620::current_to_counts(
                    self.ratios.motor_sign * s.motor_current_a,
                ),
                temperature_c: self.faults.temperature_c.unwrap_or(self.temperature_c),
            };
            let (id, data) = c620::encode_feedback(&fb);
            let _ = self.can.send_raw(&RawFrame::data_frame(id, &data));
        }
        let c = &self.cal;
        let mut fsr_counts = [0u16; 8];
        for (i, f) in fsr_counts.iter_mut().enumerate() {
            *f = c.fsr_counts(i, s.fsr_n[i]);
        }
        let mut packet = SensorPacket {
            sequence: self.packet_sequence,
            joint_counts: c.joint_counts(s.joint_angle_rad),
            spring_counts: c.spring_counts(s.spring_deflection_rad),
            inversion_counts: c.inversion_counts(s.inversion_deg),
            fsr_counts,
            load_cell_counts: c.load_cell_counts(s.tap_adc),
            tap_position_dmm: [
                (s.tap_position_mm[0] * 10.0)
                    .round()
                    .clamp(-32768.0, 32767.0) as i16,
                (s.tap_position_mm[1] * 10.0)
                    .round()
                    .clamp(-32768.0, 32767.0) as i16,
            ],
            flags: 0,
        };
        if !s.joint_angle_rad.is_finite() {
            packet.flags |= FLAG_AMT22_ERROR;
        }
        self.packet_sequence = self.packet_sequence.wrapping_add(1);
        let wire = if self.faults.corrupt_packets > 0 {
            self.faults.corrupt_packets -= 1;
            packet.encode_with_bad_crc()
        } else {
            packet.encode()
        };
        if let Some(b) = &mut self.board
            && b.master.write_all(&wire).is_err()
        {
            self.dropped_packets += 1;
        }
    }

    /// The virtual trainee starts a maneuver.
    pub fn begin_maneuver(&mut self, m: Maneuver) {
        self.sim.begin_maneuver(m);
    }

    pub fn truth(&self) -> Option<Truth> {
        self.sim.truth()
    }

    /// Puts an error frame on the bus, as the kernel does for a controller problem
    /// (`class`: `CAN_ERR_BUSOFF`, `CAN_ERR_CRTL`, …; `data1`: the controller status byte).
    pub fn send_error_frame(&mut self, class: u32, data1: u8) {
        let f = RawFrame {
            id_word: CAN_ERR_FLAG | class,
            len: 8,
            data: [0, data1, 0, 0, 0, 0, 0, 0],
        };
        let _ = self.can.send_raw(&f);
    }

    /// The board is unplugged: the pty goes away (the gateway's read fails).
    pub fn unplug_board(&mut self) {
        self.board = None;
    }
}
