//! The edges of the hardware side, where files, devices and sockets are opened (anyhow with
//! context): [`open_physical`] builds the [`HwTrainer`] a hardware file describes,
//! [`calibrate`] is `gateway calibrate` and [`run_virtual_trainer`] is
//! `gateway virtual-trainer`.

use super::SimTrainer;
use super::c620::{self, EscId, EscState};
use super::calibrate::{CountAverages, spring_check};
use super::can::{CanBus, UnixDgramBus, UnixDgramDevice};
use super::physical::HwTrainer;
use super::serial::SerialLink;
use super::socket_can::SocketCanBus;
use super::virtual_devices::{Pty, VirtualDevices};
use crate::params::physical::{
    CanSection, CanTransportKind, PhysicalFile, SerialSection, VirtualSection,
};
use crate::plant::trainee::ManeuverScript;
use anyhow::Context;
use protocol::{Maneuver, TrainerKind};
use std::io::Write;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Ring room for sensor packets between the reader thread and the loop (~40 ms at 1.5 kHz).
const PACKET_RING: usize = 64;

/// Opens the CAN transport and the serial link a hardware file names.
pub fn open_physical(file: &PhysicalFile, current_limit_a: f64) -> anyhow::Result<HwTrainer> {
    let bus = open_bus(file)?;
    let serial = open_serial(file)?;
    HwTrainer::new(file, current_limit_a, bus, serial).context("invalid ESC id")
}

fn open_serial(file: &PhysicalFile) -> anyhow::Result<SerialLink> {
    let serial = SerialLink::spawn(file.serial.device.clone(), file.serial.baud, PACKET_RING)
        .context("cannot start the serial reader thread")?;
    if !serial
        .status
        .connected
        .load(std::sync::atomic::Ordering::Relaxed)
    {
        anyhow::bail!(
            "cannot open the sensor board at {} (plugged in? in the dialout group?)",
            file.serial.device.display()
        );
    }
    Ok(serial)
}

fn open_bus(file: &PhysicalFile) -> anyhow::Result<Box<dyn CanBus>> {
    Ok(match file.can.transport {
        CanTransportKind::Socketcan => {
            let iface = file.can.interface.as_deref().unwrap_or("can0");
            Box::new(SocketCanBus::open(iface).with_context(|| {
                format!(
                    "cannot open the SocketCAN interface {iface} (is it up? `ip link set {iface} up type can bitrate 1000000`)"
                )
            })?)
        }
        CanTransportKind::UnixDatagram => {
            let peer = file
                .can
                .socket
                .as_deref()
                .context("can.socket is required with transport = \"unix-datagram\"")?;
            let own = own_socket_path(peer);
            Box::new(UnixDgramBus::connect(&own, peer).with_context(|| {
                format!(
                    "cannot reach the virtual C620 at {} (is `gateway virtual-trainer` running?)",
                    peer.display()
                )
            })?)
        }
    })
}

/// What `gateway calibrate` is asked to do.
#[derive(Debug, Clone)]
pub struct CalibrateSpec {
    pub path: PathBuf,
    /// How long each measurement averages.
    pub seconds: f64,
    /// A known torque for the spring-constant check (none: offsets only).
    pub known_load_nm: Option<f64>,
    /// Time given to apply the load.
    pub load_wait_s: f64,
    pub tolerance_pct: f64,
}

/// Averages the sensor board's counts for `seconds` while commanding zero current.
fn measure(
    bus: &mut dyn CanBus,
    serial: &mut SerialLink,
    esc: &mut EscState,
    seconds: f64,
) -> CountAverages {
    let mut avg = CountAverages::default();
    let until = Instant::now() + Duration::from_secs_f64(seconds.max(0.0));
    while Instant::now() < until {
        let _ = bus.send(&c620::encode_command(esc.esc, 0.0));
        while let Ok(Some(f)) = bus.recv() {
            if let Some(id) = f.standard_id() {
                let _ = esc.accept(id, f.payload());
            }
        }
        while let Ok(p) = serial.packets.pop() {
            avg.add(&p);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    avg
}

/// `gateway calibrate --physical FILE`: the zero offsets of the encoders, the FSRs and the
/// load cell at rest, optionally the spring constant against a known load; writes the
/// offsets into the file (the previous file kept as `FILE.bak`).
pub fn calibrate(spec: &CalibrateSpec) -> anyhow::Result<()> {
    let path = &spec.path;
    let mut file = PhysicalFile::load(path)
        .with_context(|| format!("cannot use the hardware file {}", path.display()))?;
    let hw = crate::params::sim_hardware(file.trainer)?.hw;
    let mut bus = open_bus(&file)?;
    let mut serial = open_serial(&file)?;
    let mut esc = EscState::new(EscId::new(file.can.esc_id)?);
    println!(
        "calibrating {} ({} trainer): rest at {:.1} deg, spring relaxed, foot neutral and untouched, tendon unloaded",
        path.display(),
        file.trainer,
        file.calibration.rest_angle_deg
    );
    let rest = measure(bus.as_mut(), &mut serial, &mut esc, spec.seconds);
    anyhow::ensure!(
        rest.count() > 0,
        "no sensor packet from {} in {:.1} s",
        file.serial.device.display(),
        spec.seconds
    );
    if esc.last().is_none() {
        println!(
            "warning: no feedback from ESC {} (the motor side is not checked)",
            file.can.esc_id
        );
    }
    let p = hw.plant;
    let q_rest =
        ((file.calibration.rest_angle_deg - p.angle_offset_deg) / p.angle_sign).to_radians();
    let cal = rest
        .zero_offsets(&file.calibration, q_rest)
        .context("no readings at rest")?;
    println!(
        "  {} packets: joint zero {:.1} counts, spring zero {:.1}, inversion zero {:.1}, load cell zero {:.1}, FSR zeros {:?}",
        rest.count(),
        cal.joint_zero_counts,
        cal.spring_zero_counts,
        cal.inversion_zero_counts,
        cal.load_cell_zero_counts,
        cal.fsr_zero_counts.map(|z| z.round())
    );
    let mut spring_failed = None;
    if let Some(load_nm) = spec.known_load_nm {
        println!(
            "  lock the motor side and apply {load_nm} Nm at the joint; measuring in {:.0} s",
            spec.load_wait_s
        );
        let _ = measure(bus.as_mut(), &mut serial, &mut esc, spec.load_wait_s);
        let loaded = measure(bus.as_mut(), &mut serial, &mut esc, spec.seconds);
        match spring_check(&cal, &loaded, load_nm, p.spring_stiffness_nm_per_rad) {
            Some(c) => {
                println!(
                    "  spring: {:.5} rad under {load_nm} Nm → {:.1} Nm/rad, the hardware set says {:.1} ({:+.1} %)",
                    c.deflection_rad, c.measured_nm_per_rad, c.expected_nm_per_rad, c.deviation_pct
                );
                if c.deviation_pct.abs() > spec.tolerance_pct {
                    spring_failed = Some(c.deviation_pct);
                }
            }
            None => spring_failed = Some(f64::NAN),
        }
    }
    file.calibration = cal;
    file.check(&path.display().to_string())?;
    let backup = path.with_extension("toml.bak");
    std::fs::copy(path, &backup)
        .with_context(|| format!("cannot keep the previous file as {}", backup.display()))?;
    let text = format!(
        "# Calibrated by `gateway calibrate` ({} packets at rest); the previous file is {}.\n{}",
        rest.count(),
        backup.display(),
        file.to_toml()
    );
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    println!("  wrote the offsets to {}", path.display());
    if let Some(dev) = spring_failed {
        anyhow::bail!(
            "the spring-constant check failed ({dev:+.1} %, tolerance {} %): check the spring, the lever and the load",
            spec.tolerance_pct
        );
    }
    Ok(())
}

/// The gateway's own end of a unix-datagram bus: beside the peer's, named by process.
fn own_socket_path(peer: &Path) -> PathBuf {
    let mut name = peer.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".gateway-{}", std::process::id()));
    peer.with_file_name(name)
}

/// `gateway virtual-trainer`: a virtual C620 on a unix-datagram CAN transport and a virtual
/// sensor board on a pseudo-terminal, around one simulated trainer; prints (and writes to
/// `out`) the hardware file that connects `gateway run --physical` to them, then serves
/// until killed. Its trainee socket takes maneuver names, and `fault:WORD` (see [`inject`]).
/// `lockstep`: the plant steps once per command frame, answered at once (a run comparable tick
/// for tick with `SimTrainer`'s); else free-running on its own 1 kHz clock, as the hardware.
pub fn run_virtual_trainer(
    trainer: TrainerKind,
    dir: Option<PathBuf>,
    out: Option<PathBuf>,
    seed: u64,
    lockstep: bool,
) -> anyhow::Result<()> {
    let dir = dir.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("nmt-virtual-{trainer}-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let can_path = dir.join("c620.sock");
    let trainee_path = dir.join("trainee.sock");
    // Lockstep: sleep in the socket until the gateway's next command (a frame per tick).
    let device = if lockstep {
        UnixDgramDevice::bind_waiting(&can_path, Duration::from_millis(1))
    } else {
        UnixDgramDevice::bind(&can_path)
    }
    .with_context(|| format!("cannot bind {}", can_path.display()))?;
    let _ = std::fs::remove_file(&trainee_path);
    let trainee = UnixDatagram::bind(&trainee_path)
        .with_context(|| format!("cannot bind {}", trainee_path.display()))?;
    trainee.set_nonblocking(true)?;
    let pty = Pty::open().context("cannot open a pseudo-terminal")?;
    let mut file = PhysicalFile::research_default(
        trainer,
        CanSection {
            transport: CanTransportKind::UnixDatagram,
            interface: None,
            socket: Some(can_path),
            esc_id: 1,
        },
        SerialSection {
            device: pty.path.clone(),
            baud: 115_200,
        },
    );
    file.virtual_trainee = Some(VirtualSection {
        trainee_socket: trainee_path,
    });
    let text = format!(
        "# Written by `gateway virtual-trainer --trainer {trainer}`: a virtual C620 on a\n\
         # unix-datagram CAN transport (struct can_frame per datagram) and a virtual sensor\n\
         # board on the pseudo-terminal {}.\n{}",
        pty.path.display(),
        file.to_toml()
    );
    if let Some(out) = &out {
        std::fs::write(out, &text).with_context(|| format!("cannot write {}", out.display()))?;
    }
    let mut stdout = std::io::stdout().lock();
    stdout.write_all(text.as_bytes())?;
    stdout.flush()?;
    drop(stdout);

    let hw = crate::params::sim_hardware(trainer)?.hw;
    let start_deg = match trainer {
        TrainerKind::Arm => Maneuver::PassiveStretch.start_deg(),
        TrainerKind::Ankle => 0.0,
    };
    let sim = SimTrainer::new(trainer, hw, start_deg, true, seed);
    let mut virt = VirtualDevices::new(sim, &file, Box::new(device), pty)?;
    // The devices keep a 1 kHz pace as the real ones do on their own MCUs, and in lockstep
    // must answer each command before the loop's next tick: without the rt loop's standing a
    // busy machine leaves gaps of milliseconds (stale faults, and in lockstep an ESC missing
    // every few ticks, so that the fault never clears).
    for w in crate::os::elevate_current_thread() {
        tracing::warn!("virtual trainer: {w}");
    }
    tracing::info!(dir = %dir.display(), "virtual trainer ready");
    let mut buf = [0u8; 64];
    loop {
        // Lockstep: one command (waited for up to 1 ms in the socket), then the trainee
        // socket; a loop over every waiting command would never get back to it at 1 kHz.
        if lockstep {
            virt.poll_one();
        } else {
            virt.serve(Instant::now());
        }
        while let Ok(n) = trainee.recv(&mut buf) {
            // Trimmed: a datagram typed at a shell (`socat`) ends in a newline.
            let word = std::str::from_utf8(&buf[..n]).unwrap_or("").trim();
            if let Some(fault) = word.strip_prefix("fault:") {
                inject(&mut virt, fault);
                continue;
            }
            match word.parse::<Maneuver>() {
                Ok(m) => {
                    tracing::info!(maneuver = %m, "the virtual trainee begins");
                    virt.begin_maneuver(m);
                }
                Err(_) => tracing::warn!("unknown maneuver {word:?} on the trainee socket"),
            }
        }
        if !lockstep {
            // Sleep to the next step (commands wait in the socket meanwhile).
            let due = virt.next_step().unwrap_or_else(Instant::now);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
    }
}

/// A fault the virtual devices show on request (a datagram `fault:WORD` on the trainee
/// socket; for benches and the end-to-end fault test): `esc-silent`, `over-temperature`,
/// `crc-burst` (the next 200 packets), `bus-off`, `unplug` (the board's pty goes away for
/// good), `clear` (all but `unplug`).
fn inject(virt: &mut VirtualDevices, fault: &str) {
    match fault {
        "esc-silent" => virt.faults.esc_silent = true,
        "over-temperature" => virt.faults.temperature_c = Some(95),
        "crc-burst" => virt.faults.corrupt_packets = 200,
        "bus-off" => virt.send_error_frame(super::can::CAN_ERR_BUSOFF, 0),
        "unplug" => virt.unplug_board(),
        "clear" => {
            virt.faults = Default::default();
            virt.send_error_frame(super::can::CAN_ERR_RESTARTED, 0);
        }
        other => {
            tracing::warn!("unknown fault {other:?} on the trainee socket");
            return;
        }
    }
    tracing::info!(fault, "the virtual devices show a fault");
}
