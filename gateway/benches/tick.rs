//! Per-tick compute of each behaviour model, the controller, the plant, and the whole
//! `tick_once` (read → safety → estimate → model → controller → limits → write), and the
//! hardware path (`HwTrainer`: CAN decode + packet conversion + command encode + rings).
//! Run: `CARGO_TARGET_DIR=/work/target-gw cargo bench -p gateway --bench tick`.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use gateway::behavior::{Model, ModelInput};
use gateway::control::{ControllerKind, Estimate, SeaController};
use gateway::hw::c620;
use gateway::hw::can::{self, DeviceBus};
use gateway::hw::physical::HwTrainer;
use gateway::hw::sensor_packet::{Decoder, SensorPacket};
use gateway::hw::serial::SerialLink;
use gateway::hw::virtual_devices::{Pty, VirtualDevices};
use gateway::hw::{MotorCommand, SimTrainer, Trainer};
use gateway::params::physical::{CanSection, CanTransportKind, PhysicalFile, SerialSection};
use gateway::params::{default_behavior, sim_hardware};
use gateway::plant::trainee::{ManeuverScript, autopilot_cycle};
use gateway::plant::{Hand, SeaPlant};
use gateway::rt::{Engine, EngineConfig, RtCommand, RtEvent, tick_once};
use protocol::Maneuver;
use protocol::{ConditionId, TrainerKind};

fn models(c: &mut Criterion) {
    for condition in [
        ConditionId::Clonus,
        ConditionId::Dtr(4),
        ConditionId::Healthy,
        ConditionId::LeadPipe(2),
        ConditionId::Cogwheel(2),
        ConditionId::SpBiceps(4),
    ] {
        let set = default_behavior(condition.trainer()).unwrap();
        let mut m = Model::new(condition, &set.behavior, 1e-3).unwrap();
        let mut k = 0u64;
        c.bench_function(&format!("model/{condition}"), |b| {
            b.iter(|| {
                k += 1;
                let t = k as f64 * 1e-3;
                let input = ModelInput {
                    t_s: t,
                    angle_deg: 90.0 + 50.0 * (t * 3.0).sin(),
                    velocity_dps: 150.0 * (t * 3.0).cos(),
                    interaction_torque_nm: 3.5,
                    max_fsr_n: 3.0,
                    ..Default::default()
                };
                black_box(m.step(black_box(&input)))
            })
        });
    }
}

fn controller_and_plant(c: &mut Criterion) {
    let hw = sim_hardware(TrainerKind::Arm).unwrap().hw;
    for kind in ControllerKind::ALL {
        let mut ctl = SeaController::new(kind, &hw.control, &hw.plant, 1e-3);
        let e = Estimate {
            q_rad: 1.0,
            qd_rad_s: 2.0,
            qdd_rad_s2: 3.0,
            motor_rad_s: 2.1,
            spring_torque_nm: 1.5,
            interaction_torque_nm: 1.4,
        };
        c.bench_function(&format!("controller/{kind}"), |b| {
            b.iter(|| black_box(ctl.step(black_box(2.0), black_box(1.5), None, 0.0, black_box(&e))))
        });
    }
    let mut plant = SeaPlant::new(hw.plant, 1e-3, 90.0, true, 1);
    let hand = Hand {
        target_q_rad: 1.5,
        stiffness_nm_per_rad: 57.0,
        damping_nm_s_per_rad: 1.0,
        limit_nm: 8.0,
        ..Default::default()
    };
    c.bench_function("plant/arm step (10 substeps) + read", |b| {
        b.iter(|| {
            plant.step(black_box(0.5), &hand);
            black_box(plant.read())
        })
    });
}

/// The high-gain engine of `condition` on its simulated trainer (imperfections on), started,
/// at `maneuver`'s start angle.
fn engine_on(condition: ConditionId, maneuver: Maneuver) -> (Engine, SimTrainer) {
    let trainer = condition.trainer();
    let hw = sim_hardware(trainer).unwrap().hw;
    let set = default_behavior(trainer).unwrap();
    let cfg = EngineConfig {
        trainer,
        hw,
        controller: ControllerKind::FbFfDobHg,
        seed: 1,
    };
    let engine = Engine::new(cfg, condition, &set).unwrap();
    let mut sim = SimTrainer::new(trainer, hw, maneuver.start_deg(), true, 1);
    sim.start().unwrap();
    (engine, sim)
}

fn whole_tick(c: &mut Criterion) {
    for (condition, maneuver) in [
        (ConditionId::SpBiceps(4), Maneuver::PassiveStretch),
        (ConditionId::Clonus, Maneuver::FastDorsiflexHold),
    ] {
        let (mut engine, mut sim) = engine_on(condition, maneuver);
        let mut events: Vec<RtEvent> = Vec::with_capacity(1 << 20);
        let id = engine.new_trial_id();
        engine.command(
            RtCommand::StartTrial {
                trial_id: id,
                maneuver: Some(maneuver),
            },
            &mut sim,
            &mut events,
        );
        c.bench_function(&format!("tick_once/{condition}"), |b| {
            b.iter(|| {
                if events.len() > (1 << 19) {
                    events.clear();
                }
                black_box(tick_once(&mut engine, &mut sim, 0.0, &mut events))
            })
        });
    }
}

/// The distribution criterion does not give: every tick of whole trials (each condition's
/// first autopilot maneuver, run back to back), timed one by one, p50 / p99 / p99.9 / max.
/// The timer itself (`Instant::now`, vDSO) adds a few tens of ns to each figure.
fn tick_quantiles(_c: &mut Criterion) {
    for condition in [
        ConditionId::Clonus,
        ConditionId::Dtr(4),
        ConditionId::Healthy,
        ConditionId::LeadPipe(3),
        ConditionId::Cogwheel(3),
        ConditionId::SpBiceps(4),
        ConditionId::SpTriceps(4),
    ] {
        let maneuver = autopilot_cycle(condition)[0];
        let (mut engine, mut sim) = engine_on(condition, maneuver);
        let mut events: Vec<RtEvent> = Vec::with_capacity(1 << 16);
        let ticks = (maneuver.duration_s() * 1000.0) as usize;
        let mut ns: Vec<u64> = Vec::with_capacity(20 * ticks);
        for _ in 0..20 {
            let id = engine.new_trial_id();
            let start = RtCommand::StartTrial {
                trial_id: id,
                maneuver: Some(maneuver),
            };
            engine.command(start, &mut sim, &mut events);
            for _ in 0..ticks {
                let t0 = std::time::Instant::now();
                black_box(tick_once(&mut engine, &mut sim, 0.0, &mut events));
                ns.push(t0.elapsed().as_nanos() as u64);
            }
            engine.command(RtCommand::StopTrial, &mut sim, &mut events);
            events.clear();
        }
        ns.sort_unstable();
        let q = |p: f64| ns[((ns.len() - 1) as f64 * p) as usize] as f64 / 1e3;
        println!(
            "tick_once/{condition} ({maneuver}, {} ticks): p50 {:.2} µs  p99 {:.2} µs  p99.9 {:.2} µs  max {:.1} µs",
            ns.len(),
            q(0.5),
            q(0.99),
            q(0.999),
            q(1.0)
        );
    }
}

fn quantiles(ns: &mut [u64]) -> String {
    ns.sort_unstable();
    let q = |p: f64| ns[((ns.len() - 1) as f64 * p) as usize] as f64 / 1e3;
    format!(
        "p50 {:.2} µs  p99 {:.2} µs  p99.9 {:.2} µs  max {:.1} µs",
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0)
    )
}

fn hw_file(kind: TrainerKind, device: std::path::PathBuf) -> PhysicalFile {
    PhysicalFile::research_default(
        kind,
        CanSection {
            transport: CanTransportKind::UnixDatagram,
            interface: None,
            socket: Some("/nonexistent".into()),
            esc_id: 1,
        },
        SerialSection {
            device,
            baud: 115_200,
        },
    )
}

/// The hardware path's own per-tick cost on the rt thread — draining one C620 feedback frame
/// from the CAN bus (decode, unwrap), one sensor packet from the ring (counts → joint side),
/// the fault checks, and encoding the current command — beside the whole tick on
/// `SimTrainer` and on `HwTrainer` (the virtual devices answering between ticks, untimed).
/// The reader thread's COBS/CRC decode of a packet is timed apart (it is not the rt thread's).
fn hw_quantiles(_c: &mut Criterion) {
    let kind = TrainerKind::Arm;
    let hw = sim_hardware(kind).unwrap().hw;
    // The path alone: a frame and a packet waiting, then read + write.
    {
        let file = hw_file(kind, "/unused".into());
        let (bus, mut device) = can::in_process(64);
        let (serial, mut packets) = SerialLink::detached(64);
        let mut trainer =
            HwTrainer::new(&file, hw.plant.current_limit_a, Box::new(bus), serial).unwrap();
        let esc = c620::EscId::new(1).unwrap();
        let feed =
            |device: &mut can::InProcDevice, packets: &mut rtrb::Producer<SensorPacket>, k: u64| {
                let fb = c620::Feedback {
                    esc,
                    rotor_angle_counts: ((k * 37) % 8192) as u16,
                    speed_rpm: 500,
                    torque_current_counts: 800,
                    temperature_c: 35,
                };
                let (id, data) = c620::encode_feedback(&fb);
                let _ = device.send_raw(&can::RawFrame::data_frame(id, &data));
                let _ = packets.push(SensorPacket {
                    sequence: k as u16,
                    joint_counts: 2048 + (k % 100) as u16,
                    spring_counts: (k % 50) as i32,
                    ..Default::default()
                });
            };
        feed(&mut device, &mut packets, 0);
        trainer.start().unwrap();
        let mut ns = Vec::with_capacity(100_000);
        for k in 1..100_000u64 {
            feed(&mut device, &mut packets, k);
            let t0 = std::time::Instant::now();
            let r = black_box(trainer.read());
            let _ = black_box(trainer.write(MotorCommand { current_a: 1.5 }));
            ns.push(t0.elapsed().as_nanos() as u64);
            assert!(r.is_ok());
            while device.recv_raw().ok().flatten().is_some() {}
        }
        println!(
            "hw path (CAN decode + packet → Sensors + faults + command encode + rings, {} ticks): {}",
            ns.len(),
            quantiles(&mut ns)
        );
        let wire = SensorPacket::default().encode();
        let mut d = Decoder::default();
        let mut ns = Vec::with_capacity(100_000);
        for _ in 0..100_000 {
            let t0 = std::time::Instant::now();
            for &b in &wire {
                black_box(d.push(b));
            }
            ns.push(t0.elapsed().as_nanos() as u64);
        }
        println!(
            "reader thread: COBS + CRC decode of one 38-byte packet: {}",
            quantiles(&mut ns)
        );
    }
    // Whole ticks, side by side.
    for (condition, maneuver) in [
        (ConditionId::SpBiceps(4), Maneuver::PassiveStretch),
        (ConditionId::Clonus, Maneuver::FastDorsiflexHold),
    ] {
        let trainer = condition.trainer();
        let hw = sim_hardware(trainer).unwrap().hw;
        let ticks = (maneuver.duration_s() * 1000.0) as usize;
        let runs = 5;
        let (mut engine, mut sim) = engine_on(condition, maneuver);
        let mut events: Vec<RtEvent> = Vec::with_capacity(1 << 16);
        let mut ns_sim = Vec::with_capacity(runs * ticks);
        for _ in 0..runs {
            let id = engine.new_trial_id();
            let start = RtCommand::StartTrial {
                trial_id: id,
                maneuver: Some(maneuver),
            };
            engine.command(start, &mut sim, &mut events);
            for _ in 0..ticks {
                let t0 = std::time::Instant::now();
                black_box(tick_once(&mut engine, &mut sim, 0.0, &mut events));
                ns_sim.push(t0.elapsed().as_nanos() as u64);
            }
            engine.command(RtCommand::StopTrial, &mut sim, &mut events);
            events.clear();
        }
        let mut ns_hw = Vec::with_capacity(runs * ticks);
        for _ in 0..runs {
            let pty = Pty::open().unwrap();
            let file = hw_file(trainer, pty.path.clone());
            let (bus, device) = can::in_process(64);
            let sim = SimTrainer::new(trainer, hw, maneuver.start_deg(), true, 1);
            let mut virt = VirtualDevices::new(sim, &file, Box::new(device), pty).unwrap();
            virt.prime();
            let serial = SerialLink::spawn(file.serial.device.clone(), 115_200, 64).unwrap();
            let mut hwt =
                HwTrainer::new(&file, hw.plant.current_limit_a, Box::new(bus), serial).unwrap();
            hwt.start().unwrap();
            virt.poll();
            let (mut engine, _) = engine_on(condition, maneuver);
            let id = engine.new_trial_id();
            let start = RtCommand::StartTrial {
                trial_id: id,
                maneuver: Some(maneuver),
            };
            engine.command(start, &mut hwt, &mut events);
            virt.begin_maneuver(maneuver);
            for _ in 0..ticks {
                let until = std::time::Instant::now() + std::time::Duration::from_millis(500);
                while hwt.pending_packets() == 0 && std::time::Instant::now() < until {
                    std::thread::yield_now();
                }
                let t0 = std::time::Instant::now();
                black_box(tick_once(&mut engine, &mut hwt, 0.0, &mut events));
                ns_hw.push(t0.elapsed().as_nanos() as u64);
                virt.poll();
            }
            events.clear();
        }
        println!(
            "tick_once/{condition} on SimTrainer (plant step included): {}",
            quantiles(&mut ns_sim)
        );
        println!(
            "tick_once/{condition} on HwTrainer (hw path included, plant stepped by the virtual devices, untimed): {}",
            quantiles(&mut ns_hw)
        );
    }
}

criterion_group!(
    benches,
    models,
    controller_and_plant,
    whole_tick,
    tick_quantiles,
    hw_quantiles
);
criterion_main!(benches);
