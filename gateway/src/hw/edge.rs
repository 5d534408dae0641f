//! The edges of the hardware side, where files, devices and sockets are opened (anyhow with
//! context): [`open_physical`] builds the [`HwTrainer`] a hardware file describes, and
//! [`run_virtual_trainer`] is `gateway virtual-trainer`.

use super::SimTrainer;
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
use std::time::Duration;

/// Ring room for sensor packets between the reader thread and the loop (~40 ms at 1.5 kHz).
const PACKET_RING: usize = 64;

/// Opens the CAN transport and the serial link a hardware file names.
pub fn open_physical(file: &PhysicalFile, current_limit_a: f64) -> anyhow::Result<HwTrainer> {
    let bus: Box<dyn CanBus> = match file.can.transport {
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
    };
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
    HwTrainer::new(file, current_limit_a, bus, serial).context("invalid ESC id")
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
/// until killed.
pub fn run_virtual_trainer(
    trainer: TrainerKind,
    dir: Option<PathBuf>,
    out: Option<PathBuf>,
    seed: u64,
) -> anyhow::Result<()> {
    let dir = dir.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("nmt-virtual-{trainer}-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let can_path = dir.join("c620.sock");
    let trainee_path = dir.join("trainee.sock");
    let device = UnixDgramDevice::bind(&can_path)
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
    tracing::info!(dir = %dir.display(), "virtual trainer ready");
    let mut buf = [0u8; 64];
    loop {
        let steps = virt.poll();
        while let Ok(n) = trainee.recv(&mut buf) {
            let word = std::str::from_utf8(&buf[..n]).unwrap_or("");
            match word.parse::<Maneuver>() {
                Ok(m) => {
                    tracing::info!(maneuver = %m, "the virtual trainee begins");
                    virt.begin_maneuver(m);
                }
                Err(_) => tracing::warn!("unknown maneuver {word:?} on the trainee socket"),
            }
        }
        if steps == 0 {
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}
