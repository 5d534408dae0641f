//! The rt thread's invariant "the tick never allocates", held by a test: a counting global
//! allocator counts allocations made on the ticking thread while whole simulated trials run
//! through `rt::tick_once` (the step the real loop and `simulate` both call), with commands
//! applied between ticks as the loop applies them, and events going into a pre-allocated ring
//! as in the real loop. Setup (parameter parsing, building the engine) may allocate; nothing
//! after the first command may.

use gateway::control::ControllerKind;
use gateway::hw::{SimTrainer, Trainer};
use gateway::params::{default_behavior, sim_hardware};
use gateway::plant::trainee::ManeuverScript;
use gateway::rt::{Engine, EngineConfig, EventSink, RtCommand, RtEvent, Sample, tick_once};
use protocol::{ConditionId, Maneuver};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts allocations and reallocations made while the current thread's `COUNTING` is on.
struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note_allocation() {
    // `try_with`: the allocator also runs while thread-locals are torn down.
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only
// `const`-initialised thread-locals of `Cell`s, which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Events into a pre-allocated ring, as the rt loop's sink does.
struct Ring {
    tx: rtrb::Producer<RtEvent>,
    dropped: u64,
}

impl EventSink for Ring {
    fn emit(&mut self, e: RtEvent) {
        if self.tx.push(e).is_err() {
            self.dropped += 1;
        }
    }
}

/// Runs `ticks` ticks of `condition` (with `maneuver` as a commanded trial unless the
/// autopilot drives) and returns the allocations made on this thread after setup.
fn allocations_while_ticking(
    condition: ConditionId,
    maneuver: Option<Maneuver>,
    autopilot: bool,
    ticks: usize,
) -> u64 {
    let trainer_kind = condition.trainer();
    let hw = sim_hardware(trainer_kind).unwrap().hw;
    let set = default_behavior(trainer_kind).unwrap();
    let cfg = EngineConfig {
        trainer: trainer_kind,
        hw,
        controller: ControllerKind::FbFfDobHg,
        seed: 7,
    };
    let mut engine = Engine::new(cfg, condition, &set).unwrap();
    // Where `rt::spawn` starts a trainer when no maneuver says otherwise.
    let rest_deg = match trainer_kind {
        protocol::TrainerKind::Arm => 45.0,
        protocol::TrainerKind::Ankle => 0.0,
    };
    let start_deg = maneuver.map_or(rest_deg, |m| m.start_deg());
    let mut trainer = SimTrainer::new(trainer_kind, hw, start_deg, true, 7);
    trainer.start().unwrap();
    engine.set_wall_clock_ms(1_800_000_000_000);
    if autopilot {
        engine.enable_autopilot(1_800_000_000_000);
    }
    let (tx, mut rx) = rtrb::RingBuffer::new(4096);
    let mut sink = Ring { tx, dropped: 0 };
    let mut samples: Vec<Sample> = Vec::with_capacity(ticks);
    let trial_id = engine.new_trial_id();

    COUNTING.with(|c| c.set(true));
    engine.command(
        RtCommand::SetJitter { jitter_pct: 10.0 },
        &mut trainer,
        &mut sink,
    );
    if !autopilot {
        let start = RtCommand::StartTrial { trial_id, maneuver };
        engine.command(start, &mut trainer, &mut sink);
    }
    for _ in 0..ticks {
        samples.push(tick_once(&mut engine, &mut trainer, 0.0, &mut sink));
    }
    if !autopilot {
        engine.command(RtCommand::StopTrial, &mut trainer, &mut sink);
    }
    COUNTING.with(|c| c.set(false));

    assert_eq!(samples.len(), ticks);
    assert_eq!(sink.dropped, 0, "the event ring overflowed");
    let mut ended = 0;
    while let Ok(e) = rx.pop() {
        ended += usize::from(e.kind.protocol_kind() == Some(protocol::EventKind::TrialEnded));
    }
    assert!(ended >= 1, "{condition}: no trial ended");
    ALLOCATIONS.with(|n| n.replace(0))
}

#[test]
fn a_whole_trial_of_each_model_ticks_without_allocating() {
    for (condition, maneuver) in [
        (ConditionId::Clonus, Maneuver::FastDorsiflexHold),
        (ConditionId::Dtr(4), Maneuver::Tap),
        (ConditionId::SpBiceps(3), Maneuver::PassiveStretch),
        (ConditionId::SpTriceps(2), Maneuver::PassiveStretch),
        (ConditionId::LeadPipe(2), Maneuver::PassiveStretch),
        (ConditionId::Cogwheel(2), Maneuver::SlowStretch),
        (ConditionId::Healthy, Maneuver::Rest),
    ] {
        let ticks = (maneuver.duration_s() * 1000.0) as usize;
        let n = allocations_while_ticking(condition, Some(maneuver), false, ticks);
        assert_eq!(
            n, 0,
            "{condition} {maneuver}: {n} allocations while ticking"
        );
    }
}

#[test]
fn the_autopilot_runs_trials_without_allocating() {
    for condition in [ConditionId::Dtr(2), ConditionId::Cogwheel(1)] {
        let n = allocations_while_ticking(condition, None, true, 12_000);
        assert_eq!(
            n, 0,
            "{condition} on autopilot: {n} allocations while ticking"
        );
    }
}

/// The hardware path: `HwTrainer` on the in-process CAN bus and a real pty, the virtual
/// devices answering between ticks (not counted: they are not the rt thread), through a
/// whole trial and a CAN bus-off and restart on the way.
#[test]
fn a_whole_trial_on_the_hardware_path_ticks_without_allocating() {
    use gateway::hw::can::{self, CAN_ERR_BUSOFF, CAN_ERR_RESTARTED};
    use gateway::hw::physical::HwTrainer;
    use gateway::hw::serial::SerialLink;
    use gateway::hw::virtual_devices::{Pty, VirtualDevices};
    use gateway::params::physical::{CanSection, CanTransportKind, PhysicalFile, SerialSection};
    let (condition, maneuver) = (ConditionId::SpBiceps(3), Maneuver::PassiveStretch);
    let kind = condition.trainer();
    let hw = sim_hardware(kind).unwrap().hw;
    let set = default_behavior(kind).unwrap();
    let pty = Pty::open().unwrap();
    let file = PhysicalFile::research_default(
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
    let (bus, device) = can::in_process(64);
    let sim = SimTrainer::new(kind, hw, maneuver.start_deg(), true, 7);
    let mut virt = VirtualDevices::new(sim, &file, Box::new(device), pty).unwrap();
    virt.prime();
    let serial = SerialLink::spawn(file.serial.device.clone(), 115_200, 64).unwrap();
    let mut trainer =
        HwTrainer::new(&file, hw.plant.current_limit_a, Box::new(bus), serial).unwrap();
    trainer.start().unwrap();
    virt.poll();
    let cfg = EngineConfig {
        trainer: kind,
        hw,
        controller: ControllerKind::FbFfDobHg,
        seed: 7,
    };
    let mut engine = Engine::new(cfg, condition, &set).unwrap();
    let (tx, mut rx) = rtrb::RingBuffer::new(4096);
    let mut sink = Ring { tx, dropped: 0 };
    let ticks = (maneuver.duration_s() * 1000.0) as usize;
    let mut samples: Vec<Sample> = Vec::with_capacity(ticks);
    let trial_id = engine.new_trial_id();
    let start = RtCommand::StartTrial {
        trial_id,
        maneuver: Some(maneuver),
    };
    COUNTING.with(|c| c.set(true));
    engine.command(start, &mut trainer, &mut sink);
    COUNTING.with(|c| c.set(false));
    virt.begin_maneuver(maneuver);
    for k in 0..ticks {
        match k {
            1000 => virt.send_error_frame(CAN_ERR_BUSOFF, 0),
            1010 => virt.send_error_frame(CAN_ERR_RESTARTED, 0),
            _ => {}
        }
        let until = std::time::Instant::now() + std::time::Duration::from_millis(500);
        while trainer.pending_packets() == 0 && std::time::Instant::now() < until {
            std::thread::yield_now();
        }
        COUNTING.with(|c| c.set(true));
        let s = tick_once(&mut engine, &mut trainer, 0.0, &mut sink);
        COUNTING.with(|c| c.set(false));
        samples.push(s);
        virt.poll();
    }
    COUNTING.with(|c| c.set(true));
    engine.command(RtCommand::StopTrial, &mut trainer, &mut sink);
    COUNTING.with(|c| c.set(false));
    let mut faults = 0;
    while let Ok(e) = rx.pop() {
        faults += usize::from(matches!(e.kind, gateway::rt::RtEventKind::Fault(_)));
    }
    assert_eq!(faults, 1, "the bus-off was seen");
    let n = ALLOCATIONS.with(|n| n.replace(0));
    assert_eq!(n, 0, "{n} allocations while ticking on the hardware path");
}

#[test]
fn the_counter_sees_an_allocation_on_its_own_thread() {
    COUNTING.with(|c| c.set(true));
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(8));
    COUNTING.with(|c| c.set(false));
    drop(v);
    assert_eq!(ALLOCATIONS.with(|n| n.replace(0)), 1);
}
