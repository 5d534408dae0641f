//! Fault injection on the real 1 kHz loop: sensor dropout, NaN, encoder jump, stale data,
//! loop overrun and e-stop each take the motor command to zero within two ticks, are recorded
//! as an event with their tick, and the loop keeps running (and recovers).

use gateway::hw::SimFault;
use gateway::rt::{self, RtCommand, RtConfig, RtEvent, RtEventKind, RtHandle, Sample};
use protocol::Maneuver;
use protocol::{ConditionId, TrainerKind};
use std::time::{Duration, Instant};

struct Probe {
    rt: RtHandle,
    samples: Vec<Sample>,
    events: Vec<RtEvent>,
}

impl Probe {
    fn pump_for(&mut self, d: Duration) {
        let until = Instant::now() + d;
        while Instant::now() < until {
            while let Ok(s) = self.rt.samples.pop() {
                self.samples.push(s);
            }
            while let Ok(e) = self.rt.events.pop() {
                self.events.push(e);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn wait_for(
        &mut self,
        what: &str,
        pred: impl Fn(&RtEventKind) -> bool,
        from: usize,
    ) -> RtEvent {
        for _ in 0..700 {
            if let Some(e) = self.events[from..].iter().find(|e| pred(&e.kind)) {
                return e.clone();
            }
            self.pump_for(Duration::from_millis(10));
        }
        panic!("no {what} event; got {:?}", &self.events[from..]);
    }

    /// The command is zero from at most two ticks after `tick` for `ticks` ticks.
    fn assert_off_within_two_ticks(&mut self, tick: u64, ticks: u64, what: &str) {
        self.pump_for(Duration::from_millis(ticks + 30));
        let window: Vec<&Sample> = self
            .samples
            .iter()
            .filter(|s| s.tick >= tick + 2 && s.tick < tick + ticks)
            .collect();
        assert!(!window.is_empty(), "{what}: no samples after tick {tick}");
        for s in window {
            assert_eq!(
                s.motor_command_a, 0.0,
                "{what}: command at tick {} (fault at {tick})",
                s.tick
            );
        }
    }
}

#[test]
fn every_fault_turns_the_torque_off_and_the_loop_keeps_running() {
    let mut cfg = RtConfig::simulated(TrainerKind::Arm, ConditionId::LeadPipe(2)).unwrap();
    cfg.realtime = false;
    let mut p = Probe {
        rt: rt::spawn(cfg).unwrap(),
        samples: vec![],
        events: vec![],
    };
    p.pump_for(Duration::from_millis(200));
    let id = uuid::Uuid::now_v7();
    p.rt.send(RtCommand::StartTrial {
        trial_id: id,
        maneuver: Some(Maneuver::Rest),
    })
    .unwrap();
    // The controller is driving the motor before each fault. Without real-time priority on a
    // busy machine the loop may overrun at first and fault itself off; it clears on its own,
    // so wait (boundedly) for a stretch of driven ticks rather than sampling one moment.
    let mut driven = false;
    for _ in 0..100 {
        p.pump_for(Duration::from_millis(50));
        driven = !p.rt.stats().faulted
            && p.samples.len() >= 50
            && p.samples
                .iter()
                .rev()
                .take(50)
                .any(|s| s.motor_command_a != 0.0);
        if driven {
            break;
        }
    }
    assert!(
        driven,
        "the motor was never driven after the trial started; events {:?}",
        p.events
    );

    let faults = [
        (SimFault::Dropout { ticks: 5 }, "sensor_dropout"),
        (SimFault::NotANumber { ticks: 5 }, "non_finite"),
        (SimFault::EncoderJump { deg: 6.0 }, "encoder_jump"),
        (SimFault::Stale { ticks: 10 }, "stale"),
        (SimFault::Stall { ms: 25 }, "overrun"),
    ];
    for (fault, name) in faults {
        // Inject into a healthy loop, so the event is this fault's.
        while p.rt.stats().faulted {
            p.pump_for(Duration::from_millis(20));
        }
        let from = p.events.len();
        p.rt.send(RtCommand::Inject(fault)).unwrap();
        let ev = p.wait_for(
            name,
            |k| matches!(k, RtEventKind::Fault(f) if f.as_str() == name),
            from,
        );
        p.assert_off_within_two_ticks(ev.tick, 30, name);
        if matches!(fault, SimFault::EncoderJump { .. }) {
            // The unpowered arm may sag; repair the encoder so the reading is plausible again.
            p.rt.send(RtCommand::Inject(SimFault::Clear)).unwrap();
        }
        // It clears once the readings are healthy again, and the loop never stopped.
        p.wait_for(
            "fault_cleared",
            |k| matches!(k, RtEventKind::FaultCleared),
            from,
        );
        p.pump_for(Duration::from_millis(100));
        assert!(p.rt.is_running(), "{name}");
    }

    let from = p.events.len();
    p.rt.send(RtCommand::EStop).unwrap();
    let ev = p.wait_for("e_stop", |k| matches!(k, RtEventKind::EStop), from);
    p.assert_off_within_two_ticks(ev.tick, 100, "e-stop");
    p.rt.send(RtCommand::ResetEStop).unwrap();
    p.wait_for(
        "e_stop_reset",
        |k| matches!(k, RtEventKind::EStopReset),
        from,
    );
    let before = p.rt.stats().ticks;
    p.pump_for(Duration::from_millis(100));
    assert!(p.rt.stats().ticks > before + 50);
    let report = p.rt.stop().unwrap();
    assert!(report.stats.ticks > 1000);
}

#[test]
fn the_autopilot_runs_trials_with_summaries() {
    let mut cfg = RtConfig::simulated(TrainerKind::Ankle, ConditionId::Dtr(2))
        .unwrap()
        .with_autopilot(true);
    cfg.realtime = false;
    let mut p = Probe {
        rt: rt::spawn(cfg).unwrap(),
        samples: vec![],
        events: vec![],
    };
    let ended = p.wait_for(
        "trial_ended",
        |k| matches!(k, RtEventKind::TrialEnded(_)),
        0,
    );
    let RtEventKind::TrialEnded(end) = ended.kind else {
        unreachable!()
    };
    assert_eq!(end.condition, ConditionId::Dtr(2));
    assert_eq!(end.maneuver, Some(Maneuver::Tap));
    assert!(end.samples > 1000);
    assert!(end.summary.reflex_triggered.is_some());
    assert!(
        p.events
            .iter()
            .any(|e| matches!(e.kind, RtEventKind::TrialStarted { .. }))
    );
    // Sample ticks are contiguous: nothing was dropped while the link drained the ring.
    let ticks: Vec<u64> = p.samples.iter().map(|s| s.tick).collect();
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1));
}
