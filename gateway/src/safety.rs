//! The safety supervisor: torque clamp, slew limit, stale / non-finite / dropped sensor
//! watchdog, encoder-jump check, loop-overrun check, software ROM bumper and e-stop.
//!
//! **Invariant:** on the tick a fault is detected the motor command is zero (no slew limit on
//! the way down), and it stays zero until the fault has been absent for `clear_after_ticks`
//! (faults) or an explicit reset (e-stop). Each transition is reported once, so the caller
//! can record it as an event. A pure struct: no I/O, no allocation.

use crate::hw::HwFault;
use crate::params::SafetyParams;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The trainer returned no reading.
    SensorDropout,
    /// A reading was NaN or infinite.
    NonFinite,
    /// The sensor sequence number did not advance.
    Stale,
    /// The joint angle jumped further between two ticks than the limb can move.
    EncoderJump,
    /// The joint left the ROM by more than the fault margin.
    RomExceeded,
    /// The loop woke up later than the overrun limit.
    Overrun,
    /// The hardware driver detected a fault of its own (over-temperature, CAN bus-off, …).
    Hardware(HwFault),
}

impl FaultKind {
    pub fn as_str(self) -> &'static str {
        match self {
            FaultKind::SensorDropout => "sensor_dropout",
            FaultKind::NonFinite => "non_finite",
            FaultKind::Stale => "stale",
            FaultKind::EncoderJump => "encoder_jump",
            FaultKind::RomExceeded => "rom_exceeded",
            FaultKind::Overrun => "overrun",
            FaultKind::Hardware(h) => h.as_str(),
        }
    }
}

/// What the supervisor sees of one tick's readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// `None` when the read failed.
    pub sequence: Option<u64>,
    /// What the hardware driver reported when the read failed with a fault of its own.
    pub hw_fault: Option<HwFault>,
    pub all_finite: bool,
    /// Clinical joint angle.
    pub angle_deg: f64,
    /// How late the loop woke up this tick.
    pub late_us: f64,
}

/// A transition the caller should record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    Fault(FaultKind),
    Cleared,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Safety {
    p: SafetyParams,
    dt_s: f64,
    /// Clinical angle = offset + sign·q; the bumper's torque is in q's direction.
    angle_sign: f64,
    fault: Option<FaultKind>,
    estopped: bool,
    healthy_ticks: u32,
    last_sequence: Option<u64>,
    same_sequence: u32,
    last_angle_deg: Option<f64>,
    last_torque_nm: f64,
}

impl Safety {
    pub fn new(p: SafetyParams, angle_sign: f64, dt_s: f64) -> Self {
        Self {
            p,
            dt_s,
            angle_sign,
            fault: None,
            estopped: false,
            healthy_ticks: 0,
            last_sequence: None,
            same_sequence: 0,
            last_angle_deg: None,
            last_torque_nm: 0.0,
        }
    }

    pub fn fault(&self) -> Option<FaultKind> {
        self.fault
    }
    pub fn estopped(&self) -> bool {
        self.estopped
    }
    /// True when the motor must be off.
    pub fn tripped(&self) -> bool {
        self.fault.is_some() || self.estopped
    }

    pub fn estop(&mut self) {
        self.estopped = true;
        self.last_torque_nm = 0.0;
    }

    /// Resets the e-stop; refused (false) while a fault is active.
    pub fn reset_estop(&mut self) -> bool {
        if self.fault.is_some() {
            return false;
        }
        self.estopped = false;
        true
    }

    fn detect(&mut self, o: &Observation) -> Option<FaultKind> {
        let Some(seq) = o.sequence else {
            return Some(
                o.hw_fault
                    .map_or(FaultKind::SensorDropout, FaultKind::Hardware),
            );
        };
        if !o.all_finite || !o.angle_deg.is_finite() {
            return Some(FaultKind::NonFinite);
        }
        if self.last_sequence == Some(seq) {
            self.same_sequence += 1;
        } else {
            self.same_sequence = 0;
        }
        self.last_sequence = Some(seq);
        if self.same_sequence >= self.p.stale_ticks {
            return Some(FaultKind::Stale);
        }
        let jump = self
            .last_angle_deg
            .is_some_and(|a| (o.angle_deg - a).abs() > self.p.max_angle_step_deg);
        self.last_angle_deg = Some(o.angle_deg);
        if jump {
            return Some(FaultKind::EncoderJump);
        }
        if o.angle_deg > self.p.rom_max_deg + self.p.rom_fault_margin_deg
            || o.angle_deg < self.p.rom_min_deg - self.p.rom_fault_margin_deg
        {
            return Some(FaultKind::RomExceeded);
        }
        if o.late_us > self.p.overrun_us {
            return Some(FaultKind::Overrun);
        }
        None
    }

    /// Checks one tick's readings; returns the transition to record, if any.
    pub fn observe(&mut self, o: &Observation) -> Option<Transition> {
        match (self.detect(o), self.fault) {
            (Some(f), None) => {
                self.fault = Some(f);
                self.healthy_ticks = 0;
                self.last_torque_nm = 0.0;
                Some(Transition::Fault(f))
            }
            (Some(f), Some(_)) => {
                // Still (or again) faulty: restart the healthy count, keep the first cause.
                let _ = f;
                self.healthy_ticks = 0;
                None
            }
            (None, Some(_)) => {
                self.healthy_ticks += 1;
                if self.healthy_ticks >= self.p.clear_after_ticks {
                    self.fault = None;
                    Some(Transition::Cleared)
                } else {
                    None
                }
            }
            (None, None) => None,
        }
    }

    /// The software ROM bumper: a torque (in the joint's positive direction) pushing the limb
    /// back inside `[rom_min + margin, rom_max − margin]`.
    pub fn bumper_nm(&self, angle_deg: f64) -> f64 {
        let hi = self.p.rom_max_deg - self.p.bumper_margin_deg;
        let lo = self.p.rom_min_deg + self.p.bumper_margin_deg;
        let clinical = if angle_deg > hi {
            -self.p.bumper_stiffness_nm_per_deg * (angle_deg - hi)
        } else if angle_deg < lo {
            self.p.bumper_stiffness_nm_per_deg * (lo - angle_deg)
        } else {
            0.0
        };
        self.angle_sign * clinical
    }

    /// Limits a desired (rendered) torque to what the trainee may be asked to feel.
    pub fn limit_rendered(&self, desired_nm: f64) -> f64 {
        let lim = self.p.rendered_limit_nm.unwrap_or(self.p.torque_limit_nm);
        desired_nm.clamp(-lim, lim)
    }

    /// Limits a motor torque command: zero when tripped, else clamped and slew-limited.
    pub fn limit(&mut self, torque_nm: f64) -> f64 {
        if self.tripped() || !torque_nm.is_finite() {
            self.last_torque_nm = 0.0;
            return 0.0;
        }
        let lim = self.p.torque_limit_nm;
        let step = self.p.slew_limit_nm_per_s * self.dt_s;
        let t = torque_nm
            .clamp(-lim, lim)
            .clamp(self.last_torque_nm - step, self.last_torque_nm + step);
        self.last_torque_nm = t;
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::sim_hardware;
    use protocol::TrainerKind;

    fn safety() -> Safety {
        Safety::new(
            sim_hardware(TrainerKind::Ankle).unwrap().hw.safety,
            1.0,
            1e-3,
        )
    }

    /// The rendered torque is held to what the trainee may be asked to feel, below the
    /// motor's limit where the set gives one (the arm: 20 Nm felt, 30 Nm for the drive), and
    /// to the motor's limit where it does not (the ankle).
    #[test]
    fn the_rendered_torque_has_its_own_limit() {
        let arm = sim_hardware(TrainerKind::Arm).unwrap().hw.safety;
        let mut s = Safety::new(arm, 1.0, 1e-3);
        let felt = arm.rendered_limit_nm.expect("the arm sets one");
        assert!(felt < arm.torque_limit_nm);
        assert_eq!(s.limit_rendered(25.0), felt);
        assert_eq!(s.limit_rendered(-25.0), -felt);
        assert_eq!(s.limit_rendered(3.0), 3.0);
        for _ in 0..10 {
            s.limit(25.0);
        }
        assert_eq!(s.limit(25.0), 25.0, "the motor may use its headroom");
        let ankle = safety();
        let lim = ankle.p.torque_limit_nm;
        assert_eq!(ankle.limit_rendered(lim + 5.0), lim);
    }

    fn ok(seq: u64, angle: f64) -> Observation {
        Observation {
            sequence: Some(seq),
            hw_fault: None,
            all_finite: true,
            angle_deg: angle,
            late_us: 10.0,
        }
    }

    fn check(bad: Observation, want: FaultKind) {
        let mut s = safety();
        for k in 0..10 {
            assert_eq!(s.observe(&ok(k, 0.0)), None);
            s.limit(5.0);
        }
        assert_eq!(s.observe(&bad), Some(Transition::Fault(want)));
        assert_eq!(s.limit(5.0), 0.0, "zero on the tick of the fault");
        let mut cleared = false;
        for k in 100..400 {
            cleared |= s.observe(&ok(k, 0.0)) == Some(Transition::Cleared);
        }
        assert!(cleared, "{want:?} clears after healthy ticks");
        assert!(s.limit(5.0) > 0.0);
    }

    #[test]
    fn every_fault_zeroes_the_command_and_clears() {
        check(
            Observation {
                sequence: None,
                ..ok(0, 0.0)
            },
            FaultKind::SensorDropout,
        );
        check(
            Observation {
                sequence: None,
                hw_fault: Some(HwFault::CanBusOff),
                ..ok(0, 0.0)
            },
            FaultKind::Hardware(HwFault::CanBusOff),
        );
        check(
            Observation {
                all_finite: false,
                ..ok(50, 0.0)
            },
            FaultKind::NonFinite,
        );
        check(ok(50, 12.0), FaultKind::EncoderJump);
        check(
            Observation {
                late_us: 50_000.0,
                ..ok(50, 0.0)
            },
            FaultKind::Overrun,
        );
        let mut s = safety();
        for _ in 0..3 {
            s.observe(&ok(1, 0.0));
        }
        assert_eq!(
            s.observe(&ok(1, 0.0)),
            Some(Transition::Fault(FaultKind::Stale))
        );
    }

    #[test]
    fn clamp_slew_and_estop() {
        let mut s = safety();
        s.observe(&ok(0, 0.0));
        // 3000 Nm/s at 1 kHz: 3 Nm per tick.
        assert_eq!(s.limit(100.0), 3.0);
        for _ in 0..20 {
            s.limit(100.0);
        }
        assert_eq!(s.limit(100.0), 17.0, "clamped at the ankle's 17 Nm");
        s.estop();
        assert_eq!(s.limit(10.0), 0.0);
        assert!(s.reset_estop());
        assert!(s.limit(10.0) <= 3.0);
        // The bumper pushes back beyond the ROM.
        assert!(s.bumper_nm(33.0) < 0.0 && s.bumper_nm(-33.0) > 0.0 && s.bumper_nm(0.0) == 0.0);
    }
}
