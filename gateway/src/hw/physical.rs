//! [`HwTrainer`]: a physical trainer of the research behind [`Trainer`] — the C620 over a
//! [`CanBus`] and the sensor board over its serial link ([`SerialLink`]).
//!
//! Each `read` drains the CAN receive queue (bounded, non-blocking) and the sensor ring,
//! checks the fault conditions and composes [`Sensors`] in joint-side units with the hardware
//! file's ratios and calibration; `sequence` advances only on a tick that brought a fresh
//! sensor packet, so the safety supervisor sees a board that stops as stale. A fault the
//! driver detects itself (over-temperature, CAN bus-off or error-passive, a missing ESC, a
//! CRC-failure burst, the serial device gone) makes `read` return [`HwError::Fault`] for as
//! long as it lasts: the engine zeroes the command on that very tick and records the event,
//! and `write` sends zero current on its own while the fault lasts.
//!
//! The motor's rotor encoder is relative: on the first tick with both ESC feedback and a
//! sensor packet the driver homes it, taking the motor angle (joint side) as joint angle +
//! spring deflection.
//!
//! **Invariant:** after `start`, `read` and `write` never allocate, lock or wait: the CAN
//! calls are non-blocking (see `can.rs`), the serial link is a lock-free ring and atomics.

use super::c620::{self, EscId, EscState};
use super::can::{BusProblem, CanBus, CanError};
use super::sensor_packet::{FLAG_AMT22_ERROR, FLAG_AS5048_ERROR, FLAG_AS5311_ERROR, SensorPacket};
use super::serial::SerialLink;
use super::{HwError, HwFault, MotorCommand, Sensors, Trainer};
use crate::params::physical::{Calibration, Limits, PhysicalFile, Ratios};
use protocol::{Maneuver, TrainerKind};
use std::os::unix::net::UnixDatagram;
use std::sync::atomic::Ordering;

/// At most this many CAN frames are taken per tick (a babbling bus cannot stall the loop).
const MAX_FRAMES_PER_TICK: usize = 32;
/// Over-temperature clears this far below the limit.
const TEMPERATURE_HYSTERESIS_C: f64 = 5.0;
/// The longest CRC-burst window, in ticks (the per-tick counts live in a fixed array).
const MAX_WINDOW: usize = 1000;
/// How long `start` waits for the ESC and the sensor board.
const START_TIMEOUT_MS: u32 = 2000;

/// Counters of what the driver has seen (for the log and the tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HwCounters {
    pub can_frames: u64,
    pub bad_feedback: u64,
    pub other_frames: u64,
    pub error_frames: u64,
    pub tx_full: u64,
    pub packets: u64,
}

pub struct HwTrainer {
    kind: TrainerKind,
    ratios: Ratios,
    limits: Limits,
    cal: Calibration,
    current_limit_a: f64,
    esc_timeout_ticks: u32,
    can: Box<dyn CanBus>,
    esc: EscState,
    serial: SerialLink,
    trainee: Option<UnixDatagram>,
    started: bool,
    last_packet: Option<SensorPacket>,
    sequence: u64,
    motor_offset_rad: Option<f64>,
    bus_off: bool,
    error_passive: bool,
    can_closed: bool,
    over_temperature: bool,
    refused_seen: u64,
    refused_per_tick: [u16; MAX_WINDOW],
    refused_in_window: u64,
    window_at: usize,
    counters: HwCounters,
}

impl HwTrainer {
    /// A driver on the given bus and serial link, configured by the hardware file `file`;
    /// `current_limit_a` is the parameter set's limit (the lower of it and the file's wins).
    pub fn new(
        file: &PhysicalFile,
        current_limit_a: f64,
        can: Box<dyn CanBus>,
        serial: SerialLink,
    ) -> Result<Self, c620::C620Error> {
        let esc = EscId::new(file.can.esc_id)?;
        let trainee = match &file.virtual_trainee {
            Some(v) => {
                let s = UnixDatagram::unbound().ok();
                if let Some(s) = &s {
                    let _ = s.connect(&v.trainee_socket);
                    let _ = s.set_nonblocking(true);
                }
                s
            }
            None => None,
        };
        Ok(Self {
            kind: file.trainer,
            ratios: file.ratios,
            limits: file.limits,
            cal: file.calibration,
            current_limit_a: current_limit_a.min(file.limits.current_limit_a).max(0.0),
            esc_timeout_ticks: file.limits.esc_timeout_ms,
            can,
            esc: EscState::new(esc),
            serial,
            trainee,
            started: false,
            last_packet: None,
            sequence: 0,
            motor_offset_rad: None,
            bus_off: false,
            error_passive: false,
            can_closed: false,
            over_temperature: false,
            refused_seen: 0,
            refused_per_tick: [0; MAX_WINDOW],
            refused_in_window: 0,
            window_at: 0,
            counters: HwCounters::default(),
        })
    }

    pub fn counters(&self) -> HwCounters {
        self.counters
    }

    /// Sensor packets waiting in the ring (tests step in lockstep on it).
    pub fn pending_packets(&self) -> usize {
        self.serial.packets.slots()
    }

    /// Bytes' worth of verdicts from the serial reader: packets taken plus packets refused
    /// (tests step in lockstep on it), and whether the device is there.
    pub fn serial_seen(&self) -> (u64, bool) {
        let st = &self.serial.status;
        (
            st.packets.load(Ordering::Relaxed)
                + st.crc_failures.load(Ordering::Relaxed)
                + st.framing_errors.load(Ordering::Relaxed),
            st.connected.load(Ordering::Relaxed),
        )
    }

    /// The last ESC feedback, if any.
    pub fn last_feedback(&self) -> Option<c620::Feedback> {
        self.esc.last()
    }

    fn drain_can(&mut self) {
        for _ in 0..MAX_FRAMES_PER_TICK {
            match self.can.recv() {
                Ok(Some(f)) => {
                    self.counters.can_frames += 1;
                    if let Some(p) = f.bus_problem() {
                        self.counters.error_frames += 1;
                        match p {
                            BusProblem::BusOff => self.bus_off = true,
                            BusProblem::ErrorPassive => self.error_passive = true,
                            BusProblem::Restarted => {
                                self.bus_off = false;
                                self.error_passive = false;
                            }
                            BusProblem::BackToActive => self.error_passive = false,
                            BusProblem::Other => {}
                        }
                        continue;
                    }
                    let Some(id) = f.standard_id() else {
                        self.counters.other_frames += 1;
                        continue;
                    };
                    match self.esc.accept(id, f.payload()) {
                        Ok(true) => {}
                        Ok(false) => self.counters.other_frames += 1,
                        Err(_) => self.counters.bad_feedback += 1,
                    }
                }
                Ok(None) => break,
                Err(CanError::Closed) => {
                    self.can_closed = true;
                    break;
                }
                Err(_) => break,
            }
        }
    }

    /// Takes every packet in the ring, keeps the newest (the least latency); true if there
    /// was one. After a late tick the catch-up ticks that follow it back to back find none:
    /// three of them in a row (the loop ≥ 3 ms behind) are `stale`, on purpose.
    fn drain_serial(&mut self) -> bool {
        let mut fresh = false;
        while let Ok(p) = self.serial.packets.pop() {
            self.last_packet = Some(p);
            self.counters.packets += 1;
            fresh = true;
        }
        fresh
    }

    /// Slides the CRC-burst window by one tick; true when the burst limit is reached.
    fn crc_burst(&mut self) -> bool {
        let st = &self.serial.status;
        let refused =
            st.crc_failures.load(Ordering::Relaxed) + st.framing_errors.load(Ordering::Relaxed);
        let new = refused.saturating_sub(self.refused_seen);
        self.refused_seen = refused;
        let window = (self.limits.crc_burst_window_ms as usize).clamp(1, MAX_WINDOW);
        self.window_at = (self.window_at + 1) % window;
        let slot = &mut self.refused_per_tick[self.window_at];
        self.refused_in_window -= u64::from(*slot);
        *slot = new.min(u64::from(u16::MAX)) as u16;
        self.refused_in_window += u64::from(*slot);
        self.refused_in_window >= u64::from(self.limits.crc_burst_failures)
    }

    /// The first fault that holds this tick, in order of how directly it endangers the
    /// command path.
    fn fault(&mut self, crc_burst: bool) -> Option<HwFault> {
        if let Some(f) = self.esc.last() {
            let t = f64::from(f.temperature_c);
            if t >= self.limits.max_temperature_c {
                self.over_temperature = true;
            } else if t < self.limits.max_temperature_c - TEMPERATURE_HYSTERESIS_C {
                self.over_temperature = false;
            }
        }
        if !self.serial.status.connected.load(Ordering::Relaxed) {
            Some(HwFault::SerialDisconnected)
        } else if self.bus_off {
            Some(HwFault::CanBusOff)
        } else if self.error_passive {
            Some(HwFault::CanErrorPassive)
        } else if self.can_closed || self.esc.is_stale(self.esc_timeout_ticks) {
            Some(HwFault::EscMissing)
        } else if self.over_temperature {
            Some(HwFault::OverTemperature)
        } else if crc_burst {
            Some(HwFault::SerialCrcBurst)
        } else {
            None
        }
    }

    fn sensors(&mut self, p: &SensorPacket) -> Sensors {
        let c = &self.cal;
        let nan_if = |flag: u8, x: f64| if p.flags & flag != 0 { f64::NAN } else { x };
        let joint = nan_if(FLAG_AMT22_ERROR, c.joint_rad(p.joint_counts));
        let spring = nan_if(FLAG_AS5311_ERROR, c.spring_rad(p.spring_counts));
        let rotor = self.ratios.motor_joint_rad(self.esc.rotor_rad());
        if self.motor_offset_rad.is_none() && joint.is_finite() && spring.is_finite() {
            self.motor_offset_rad = Some(joint + spring - rotor);
        }
        let feedback = self.esc.last();
        let mut fsr_n = [0.0; 8];
        for (i, f) in fsr_n.iter_mut().enumerate() {
            *f = c.fsr_n(i, p.fsr_counts[i]);
        }
        Sensors {
            sequence: self.sequence,
            joint_angle_rad: joint,
            motor_angle_rad: rotor + self.motor_offset_rad.unwrap_or(0.0),
            spring_deflection_rad: spring,
            motor_current_a: feedback
                .map_or(0.0, |f| self.ratios.motor_sign * f.torque_current_a()),
            fsr_n,
            inversion_deg: nan_if(FLAG_AS5048_ERROR, c.inversion_deg(p.inversion_counts)),
            tap_adc: c.tap_adc(p.load_cell_counts),
            tap_position_mm: [
                f64::from(p.tap_position_dmm[0]) / 10.0,
                f64::from(p.tap_position_dmm[1]) / 10.0,
            ],
        }
    }

    fn send_current(&mut self, current_a: f64) {
        let frame = c620::encode_command(self.esc.esc, current_a);
        match self.can.send(&frame) {
            Ok(()) => {}
            Err(CanError::TxFull) => self.counters.tx_full += 1,
            Err(CanError::Closed) => self.can_closed = true,
            Err(CanError::Io(_)) => {}
        }
    }
}

impl Trainer for HwTrainer {
    fn kind(&self) -> TrainerKind {
        self.kind
    }

    /// Waits (before the loop starts, so waiting is allowed here) up to `START_TIMEOUT_MS`
    /// for the ESC's feedback and the first sensor packet, commanding zero current meanwhile.
    fn start(&mut self) -> Result<(), HwError> {
        for _ in 0..START_TIMEOUT_MS {
            self.send_current(0.0);
            std::thread::sleep(std::time::Duration::from_millis(1));
            self.drain_can();
            while let Ok(p) = self.serial.packets.pop() {
                self.last_packet = Some(p);
            }
            if self.esc.last().is_some() && self.last_packet.is_some() {
                self.started = true;
                return Ok(());
            }
        }
        Err(if self.esc.last().is_none() {
            HwError::Fault(HwFault::EscMissing)
        } else if self.serial.status.connected.load(Ordering::Relaxed) {
            // The device is there but sends no valid packet.
            HwError::Dropout
        } else {
            HwError::Fault(HwFault::SerialDisconnected)
        })
    }

    fn read(&mut self) -> Result<Sensors, HwError> {
        if !self.started {
            return Err(HwError::NotStarted);
        }
        self.drain_can();
        self.esc.end_tick();
        let fresh = self.drain_serial();
        let burst = self.crc_burst();
        if let Some(f) = self.fault(burst) {
            if f == HwFault::EscMissing {
                // The rotor may have turned any amount unseen: home again when it is back.
                self.motor_offset_rad = None;
            }
            return Err(HwError::Fault(f));
        }
        let Some(p) = self.last_packet else {
            return Err(HwError::Dropout);
        };
        if fresh {
            self.sequence += 1;
        }
        Ok(self.sensors(&p))
    }

    fn write(&mut self, cmd: MotorCommand) -> Result<(), HwError> {
        if !self.started {
            return Err(HwError::NotStarted);
        }
        let faulted = self.fault_now();
        let lim = self.current_limit_a;
        let current_a = if faulted || !cmd.current_a.is_finite() {
            0.0
        } else {
            cmd.current_a.clamp(-lim, lim)
        };
        self.send_current(self.ratios.motor_sign * current_a);
        if self.can_closed {
            return Err(HwError::Fault(HwFault::EscMissing));
        }
        Ok(())
    }

    fn stop(&mut self) {
        if self.started {
            self.send_current(0.0);
        }
        self.started = false;
    }

    /// On the virtual trainer only: tells the virtual trainee which maneuver to perform (one
    /// non-blocking datagram at a trial's start; a person does this on a real trainer).
    fn begin_maneuver(&mut self, m: Maneuver) {
        if let Some(s) = &self.trainee {
            let _ = s.send(m.as_str().as_bytes());
        }
    }
}

impl HwTrainer {
    /// Whether a fault already known this tick holds (without sliding the CRC window again).
    fn fault_now(&self) -> bool {
        !self.serial.status.connected.load(Ordering::Relaxed)
            || self.bus_off
            || self.error_passive
            || self.can_closed
            || self.esc.is_stale(self.esc_timeout_ticks)
            || self.over_temperature
            || self.refused_in_window >= u64::from(self.limits.crc_burst_failures)
    }
}
