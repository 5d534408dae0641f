//! `HwTrainer` on the virtual devices, in one process: the C620 frames over the in-process CAN
//! bus, the sensor board's packets through a real pseudo-terminal and the serial reader
//! thread, driven tick by tick through `rt::tick_once` in lockstep with the virtual plant.
//!
//! - Rendering: spasticity (arm, passive stretch) and clonus (ankle, fast dorsiflexion and
//!   hold) track with the same RMSE as on `SimTrainer` within 10 %.
//! - Faults: ESC feedback stops, ESC over-temperature, CAN bus-off and error-passive, a CRC
//!   failure burst, the serial device removed → the motor command is zero within two ticks
//!   of the first tick that could see it, the fault is an event, the loop keeps ticking (and
//!   recovers where the fault goes away).
//! - The real rt thread on the same path, the devices free-running on their own thread.

use gateway::control::ControllerKind;
use gateway::hw::can::{
    self, CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE, CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_RESTARTED,
};
use gateway::hw::physical::HwTrainer;
use gateway::hw::serial::SerialLink;
use gateway::hw::virtual_devices::{Pty, VirtualDevices};
use gateway::hw::{SimTrainer, Trainer};
use gateway::params::physical::{CanSection, CanTransportKind, PhysicalFile, SerialSection};
use gateway::plant::trainee::ManeuverScript;
use gateway::rt::{Engine, EngineConfig, RtCommand, RtEvent, RtEventKind, Sample, tick_once};
use gateway::sim::{self, SimSpec};
use protocol::{ConditionId, Maneuver};
use std::time::{Duration, Instant};

struct Rig {
    engine: Engine,
    hw: HwTrainer,
    virt: VirtualDevices,
    events: Vec<RtEvent>,
    samples: Vec<Sample>,
    felt_nm: Vec<f64>,
    /// Holds the CAN socket's directory.
    _dir: tempfile::TempDir,
}

fn spec(condition: ConditionId, maneuver: Maneuver) -> SimSpec {
    SimSpec::new(condition, maneuver, ControllerKind::FbFfDobHg).unwrap()
}

/// Which CAN transport a rig runs on.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Transport {
    /// The in-process bus handed to the driver.
    InProcess,
    /// What `gateway virtual-trainer` offers: the unix-datagram transport, the driver opened
    /// from the hardware file by the edge `gateway run --physical` uses.
    UnixDatagram,
}

fn rig(condition: ConditionId, maneuver: Maneuver) -> Rig {
    rig_on(condition, maneuver, Transport::InProcess)
}

fn rig_on(condition: ConditionId, maneuver: Maneuver, transport: Transport) -> Rig {
    let spec = spec(condition, maneuver);
    let kind = condition.trainer();
    let pty = Pty::open().expect("a pseudo-terminal");
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("c620.sock");
    let file = PhysicalFile::research_default(
        kind,
        CanSection {
            transport: CanTransportKind::UnixDatagram,
            interface: None,
            socket: Some(socket.clone()),
            esc_id: 1,
        },
        SerialSection {
            device: pty.path.clone(),
            baud: 115_200,
        },
    );
    file.check("rig").unwrap();
    let sim = SimTrainer::new(
        kind,
        spec.hw,
        maneuver.start_deg(),
        spec.imperfect,
        spec.seed,
    );
    let limit_a = spec.hw.plant.current_limit_a;
    let (mut virt, hw) = match transport {
        Transport::InProcess => {
            let (bus, device) = can::in_process(64);
            let mut virt = VirtualDevices::new(sim, &file, Box::new(device), pty).unwrap();
            virt.prime();
            let serial =
                SerialLink::spawn(file.serial.device.clone(), file.serial.baud, 64).unwrap();
            let hw = HwTrainer::new(&file, limit_a, Box::new(bus), serial).unwrap();
            (virt, hw)
        }
        Transport::UnixDatagram => {
            let device = can::UnixDgramDevice::bind(&socket).unwrap();
            let virt = VirtualDevices::new(sim, &file, Box::new(device), pty).unwrap();
            let hw = gateway::hw::edge::open_physical(&file, limit_a).unwrap();
            (virt, hw)
        }
    };
    // `start` waits for the ESC and the board, commanding zero current: answer it.
    let starting = std::thread::spawn(move || {
        let mut hw = hw;
        hw.start().map(|()| hw)
    });
    while !starting.is_finished() {
        virt.poll();
        std::thread::sleep(Duration::from_micros(200));
    }
    let mut hw = starting
        .join()
        .unwrap()
        .expect("the virtual ESC and board answer");
    virt.poll();
    let mut engine = Engine::new(
        EngineConfig {
            trainer: kind,
            hw: spec.hw,
            controller: spec.controller,
            seed: spec.seed,
        },
        condition,
        &spec.params,
    )
    .unwrap();
    let mut events = vec![];
    let trial_id = engine.new_trial_id();
    engine.command(
        RtCommand::StartTrial {
            trial_id,
            maneuver: Some(maneuver),
        },
        &mut hw,
        &mut events,
    );
    virt.begin_maneuver(maneuver);
    Rig {
        engine,
        hw,
        virt,
        events,
        samples: vec![],
        felt_nm: vec![],
        _dir: dir,
    }
}

impl Rig {
    /// One lockstep tick: wait until the reader has judged the board's last packet (or the
    /// device is gone), tick, let the virtual devices answer the command.
    fn tick(&mut self) -> Sample {
        let (seen, _) = self.hw.serial_seen();
        let until = Instant::now() + Duration::from_millis(500);
        loop {
            let (now, connected) = self.hw.serial_seen();
            if now > seen || !connected || self.hw.pending_packets() > 0 {
                break;
            }
            if Instant::now() > until {
                break; // The board is silent: the tick goes ahead, as the real loop's would.
            }
            std::thread::yield_now();
        }
        let s = tick_once(&mut self.engine, &mut self.hw, 0.0, &mut self.events);
        self.virt.poll();
        self.felt_nm
            .push(self.virt.truth().map_or(f64::NAN, |t| t.felt_torque_nm));
        self.samples.push(s);
        s
    }

    fn faults(&self) -> Vec<(u64, String)> {
        self.events
            .iter()
            .filter_map(|e| match &e.kind {
                RtEventKind::Fault(f) => Some((e.tick, f.as_str().to_string())),
                _ => None,
            })
            .collect()
    }
}

fn rmse(samples: &[Sample], torque: impl Fn(usize, &Sample) -> f64) -> f64 {
    let sum: f64 = samples
        .iter()
        .enumerate()
        .map(|(i, s)| (s.torque_desired_nm - torque(i, s)).powi(2))
        .sum();
    (sum / samples.len() as f64).sqrt()
}

/// (measured RMSE, felt RMSE) of a run: the passive-stretch window for spasticity, the whole
/// trial for clonus.
fn rmses(condition: ConditionId, samples: &[Sample], felt: Option<&[f64]>) -> (f64, f64) {
    let mut with_felt: Vec<Sample> = samples.to_vec();
    if let Some(f) = felt {
        for (s, f) in with_felt.iter_mut().zip(f) {
            s.torque_user_nm = *f;
        }
    }
    match condition {
        ConditionId::SpBiceps(_) => (
            sim::tracking_rmse_measured_nm(condition, &with_felt),
            sim::tracking_rmse_nm(condition, &with_felt),
        ),
        _ => (
            rmse(&with_felt, |_, s| s.torque_estimated_nm),
            rmse(&with_felt, |_, s| s.torque_user_nm),
        ),
    }
}

fn compare(condition: ConditionId, maneuver: Maneuver) {
    compare_on(condition, maneuver, Transport::InProcess);
}

fn compare_on(condition: ConditionId, maneuver: Maneuver, transport: Transport) {
    let spec = spec(condition, maneuver);
    let reference = sim::run(&spec).unwrap();
    let (sim_measured, sim_felt) = rmses(condition, &reference.samples, None);

    let mut r = rig_on(condition, maneuver, transport);
    let n = (maneuver.duration_s() * 1000.0).round() as usize;
    for _ in 0..n {
        r.tick();
    }
    assert!(
        r.faults().is_empty(),
        "no fault on a healthy run: {:?}",
        r.faults()
    );
    let (hw_measured, hw_felt) = rmses(condition, &r.samples, Some(&r.felt_nm));
    println!(
        "{transport:?}: {condition} {maneuver}: RMSE measured SimTrainer {sim_measured:.4} Nm, HwTrainer \
         {hw_measured:.4} Nm ({:+.1} %); felt SimTrainer {sim_felt:.4} Nm, HwTrainer \
         {hw_felt:.4} Nm ({:+.1} %)",
        100.0 * (hw_measured / sim_measured - 1.0),
        100.0 * (hw_felt / sim_felt - 1.0),
    );
    for (what, hw, sim) in [
        ("measured", hw_measured, sim_measured),
        ("felt", hw_felt, sim_felt),
    ] {
        assert!(
            hw.is_finite() && (hw / sim - 1.0).abs() <= 0.10,
            "{condition}: {what} RMSE {hw:.4} Nm on the hardware path vs {sim:.4} Nm simulated"
        );
    }
    // The rendering is the condition's, not just a similar number.
    let peak = |s: &[Sample]| {
        s.iter()
            .map(|s| s.torque_desired_nm.abs())
            .fold(0.0, f64::max)
    };
    let (p_hw, p_sim) = (peak(&r.samples), peak(&reference.samples));
    assert!(
        (p_hw / p_sim - 1.0).abs() < 0.10,
        "peak desired torque {p_hw} vs {p_sim}"
    );
    if condition == ConditionId::Clonus {
        let beats = |ev: &[RtEvent]| {
            ev.iter()
                .filter(|e| matches!(e.kind, RtEventKind::ClonusBeat { .. }))
                .count()
        };
        let (b_hw, b_sim) = (beats(&r.events), beats(&reference.events));
        assert!(
            b_sim > 0 && b_hw.abs_diff(b_sim) <= 1,
            "clonus beats {b_hw} vs {b_sim}"
        );
    }
}

#[test]
fn spasticity_renders_as_on_the_simulated_trainer() {
    compare(ConditionId::SpBiceps(2), Maneuver::PassiveStretch);
}

#[test]
fn clonus_renders_as_on_the_simulated_trainer() {
    compare(ConditionId::Clonus, Maneuver::FastDorsiflexHold);
}

/// The same over the transport and the edge `gateway run --physical` uses with
/// `gateway virtual-trainer` (unix-datagram CAN, the driver opened from the hardware file).
#[test]
fn both_conditions_render_alike_over_the_virtual_trainers_transport() {
    compare_on(
        ConditionId::SpBiceps(2),
        Maneuver::PassiveStretch,
        Transport::UnixDatagram,
    );
    compare_on(
        ConditionId::Clonus,
        Maneuver::FastDorsiflexHold,
        Transport::UnixDatagram,
    );
}

/// Runs healthy, injects a fault, and checks the ticks from the first tick whose input
/// carries it (`lag` ticks later: a device's state shows in its next answer, a bus event at
/// once) to the first zero command and to the fault event.
fn fault_case(
    name: &str,
    lag: u64,
    inject: impl Fn(&mut VirtualDevices),
    clear: Option<&dyn Fn(&mut VirtualDevices)>,
    want: &str,
) {
    let mut r = rig(ConditionId::SpBiceps(2), Maneuver::PassiveStretch);
    let at = 600;
    for _ in 0..at {
        r.tick();
    }
    assert!(
        r.faults().is_empty(),
        "{name}: healthy before: {:?}",
        r.faults()
    );
    let before = r.samples.last().unwrap().motor_command_a;
    assert!(
        before != 0.0,
        "{name}: the motor is driven before the fault"
    );
    inject(&mut r.virt);
    let first = r.samples.len() as u64 + lag;
    for _ in 0..20 {
        r.tick();
    }
    let zero_at = r.samples[first as usize..]
        .iter()
        .position(|s| s.motor_command_a == 0.0)
        .expect("the command goes to zero");
    let faults = r.faults();
    let (fault_tick, kind) = faults.first().cloned().expect("a fault event");
    println!(
        "{name}: fault `{kind}` at tick +{}, command zero at tick +{zero_at}",
        fault_tick - first
    );
    assert!(
        zero_at <= 2,
        "{name}: command zero {zero_at} ticks after the fault"
    );
    assert_eq!(kind, want, "{name}");
    assert!(fault_tick - first <= 2);
    assert!(
        r.samples[first as usize + zero_at..]
            .iter()
            .all(|s| s.motor_command_a == 0.0),
        "{name}: stays zero while the fault lasts"
    );
    // The loop lives on: it keeps ticking, and recovers once the fault is gone.
    if let Some(clear) = clear {
        clear(&mut r.virt);
        for _ in 0..400 {
            r.tick();
        }
        assert!(
            r.events.iter().any(|e| e.kind == RtEventKind::FaultCleared),
            "{name}: the fault clears"
        );
        assert!(
            r.samples.last().unwrap().motor_command_a != 0.0,
            "{name}: driven again"
        );
    } else {
        for _ in 0..400 {
            r.tick();
        }
        assert!(
            r.samples
                .iter()
                .rev()
                .take(400)
                .all(|s| s.motor_command_a == 0.0)
        );
    }
    assert_eq!(r.samples.len(), at + 420);
}

#[test]
fn esc_feedback_stops() {
    fault_case(
        "ESC feedback stops",
        1,
        |v| v.faults.esc_silent = true,
        Some(&|v| v.faults.esc_silent = false),
        "esc_missing",
    );
}

#[test]
fn esc_over_temperature() {
    fault_case(
        "ESC over-temperature",
        1,
        |v| v.faults.temperature_c = Some(95),
        Some(&|v| v.faults.temperature_c = None),
        "over_temperature",
    );
}

#[test]
fn can_bus_off_and_error_passive() {
    fault_case(
        "CAN bus-off",
        0,
        |v| v.send_error_frame(CAN_ERR_BUSOFF, 0),
        Some(&|v| v.send_error_frame(CAN_ERR_RESTARTED, 0)),
        "can_bus_off",
    );
    fault_case(
        "CAN error-passive",
        0,
        |v| v.send_error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE),
        Some(&|v| v.send_error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE)),
        "can_error_passive",
    );
}

#[test]
fn crc_failure_burst() {
    fault_case(
        "CRC-failure burst",
        1,
        |v| v.faults.corrupt_packets = 50,
        Some(&|_| {}),
        "serial_crc_burst",
    );
}

#[test]
fn serial_device_removed() {
    fault_case(
        "serial device removed",
        0,
        |v| v.unplug_board(),
        None,
        "serial_disconnected",
    );
}

/// The real rt thread (`rt::spawn_with`) on `HwTrainer`, the virtual devices free-running on
/// their own thread and clock as the real ones do (not in lockstep): a trial runs, an ESC
/// over-temperature then zeroes the command on the tick of its fault event, the loop keeps
/// ticking, and the fault clears when the ESC cools down.
#[test]
fn the_real_loop_on_the_hardware_path() {
    use gateway::rt::{RtConfig, WaitStrategy};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};

    let (condition, maneuver) = (ConditionId::SpBiceps(2), Maneuver::PassiveStretch);
    let kind = condition.trainer();
    let dir = tempfile::tempdir().unwrap();
    let trainee_path = dir.path().join("trainee.sock");
    let trainee = std::os::unix::net::UnixDatagram::bind(&trainee_path).unwrap();
    trainee.set_nonblocking(true).unwrap();
    let pty = Pty::open().unwrap();
    let mut file = PhysicalFile::research_default(
        kind,
        CanSection {
            transport: CanTransportKind::UnixDatagram,
            interface: None,
            socket: Some("/nonexistent".into()),
            esc_id: 1,
        },
        SerialSection {
            device: pty.path.clone(),
            baud: 115_200,
        },
    );
    file.virtual_trainee = Some(gateway::params::physical::VirtualSection {
        trainee_socket: trainee_path,
    });
    let mut cfg = RtConfig::simulated(kind, condition).unwrap();
    cfg.realtime = false;
    cfg.wait = WaitStrategy::Sleep;
    let (bus, device) = can::in_process(256);
    let sim = SimTrainer::new(kind, cfg.hw, 45.0, true, 1);
    let mut virt = VirtualDevices::new(sim, &file, Box::new(device), pty).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let temperature = Arc::new(AtomicU8::new(0));
    let (st, tc) = (stop.clone(), temperature.clone());
    let devices = std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        while !st.load(Ordering::Relaxed) {
            let t = tc.load(Ordering::Relaxed);
            virt.faults.temperature_c = (t > 0).then_some(t);
            if let Ok(n) = trainee.recv(&mut buf)
                && let Ok(m) = std::str::from_utf8(&buf[..n]).unwrap().parse::<Maneuver>()
            {
                virt.begin_maneuver(m);
            }
            virt.serve(Instant::now());
            let due = virt.next_step().unwrap_or_else(Instant::now);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
    });
    let serial = SerialLink::spawn(file.serial.device.clone(), 115_200, 64).unwrap();
    let hw = HwTrainer::new(&file, cfg.hw.plant.current_limit_a, Box::new(bus), serial).unwrap();
    let mut rt = gateway::rt::spawn_with(cfg, Box::new(hw)).unwrap();
    let (mut samples, mut events): (Vec<Sample>, Vec<RtEvent>) = (vec![], vec![]);
    fn pump_into(
        rt: &mut gateway::rt::RtHandle,
        samples: &mut Vec<Sample>,
        events: &mut Vec<RtEvent>,
        ms: u64,
    ) {
        let until = Instant::now() + Duration::from_millis(ms);
        while Instant::now() < until {
            while let Ok(s) = rt.samples.pop() {
                samples.push(s);
            }
            while let Ok(e) = rt.events.pop() {
                events.push(e);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    rt.send(RtCommand::StartTrial {
        trial_id: uuid::Uuid::now_v7(),
        maneuver: Some(maneuver),
    })
    .unwrap();
    pump_into(&mut rt, &mut samples, &mut events, 1200);
    // On this shared machine the device thread itself is sometimes descheduled for a few
    // milliseconds (a `stale` fault, as a board that stops would be); an over-temperature
    // during that fault is not a new event, so the injection is tried up to twenty times,
    // each time into a loop that has been healthy for 100 ticks.
    for _ in 0..20 {
        // Inject only into a healthy loop: the last 100 ticks unfaulted.
        for _ in 0..100 {
            let healthy = samples.len() > 100
                && samples[samples.len() - 100..]
                    .iter()
                    .all(|s| s.phase != protocol::Phase::Fault);
            if healthy {
                break;
            }
            pump_into(&mut rt, &mut samples, &mut events, 20);
        }
        temperature.store(95, Ordering::Relaxed);
        pump_into(&mut rt, &mut samples, &mut events, 300);
        temperature.store(0, Ordering::Relaxed);
        pump_into(&mut rt, &mut samples, &mut events, 600);
        let seen = events
            .iter()
            .any(|e| matches!(&e.kind, RtEventKind::Fault(f) if f.as_str() == "over_temperature"));
        if seen {
            break;
        }
    }
    let report = rt.stop().unwrap();
    stop.store(true, Ordering::Relaxed);
    devices.join().unwrap();

    let faults: Vec<&RtEvent> = events
        .iter()
        .filter(|e| matches!(e.kind, RtEventKind::Fault(_)))
        .collect();
    println!(
        "real loop: {} ticks, {} deadline misses, faults {:?}",
        report.stats.ticks,
        report.stats.deadline_misses,
        faults.iter().map(|e| (e.tick, &e.kind)).collect::<Vec<_>>()
    );
    let over = faults
        .iter()
        .find(|e| matches!(&e.kind, RtEventKind::Fault(f) if f.as_str() == "over_temperature"))
        .expect("an over-temperature fault event");
    let at = samples.iter().position(|s| s.tick == over.tick).unwrap();
    assert_eq!(samples[at].motor_command_a, 0.0, "zero on the fault's tick");
    assert!(
        samples[at.saturating_sub(5)..at]
            .iter()
            .any(|s| s.motor_command_a != 0.0),
        "driven before the fault"
    );
    assert!(events.iter().any(|e| e.kind == RtEventKind::FaultCleared));
    assert!(
        samples.last().unwrap().tick > over.tick + 500,
        "the loop lives on"
    );
}
