//! The CAN bus seam: [`CanBus`] (the gateway's end: non-blocking send of a C620 command,
//! non-blocking receive of any frame) and its transports:
//!
//! - [`SocketCanBus`](super::socketcan::SocketCanBus): a Linux SocketCAN interface (`can0`,
//!   `vcan0`) through the `socketcan` crate — what a real trainer uses;
//! - [`InProcBus`]: two `rtrb` rings, for tests in one process (the device end is
//!   [`InProcDevice`]);
//! - [`UnixDgramBus`]: a unix-datagram socket carrying each frame in the kernel's 16-byte
//!   `struct can_frame` layout, so `gateway virtual-trainer` (another process) can stand in
//!   for the C620 where SocketCAN is missing (the device end is [`UnixDgramDevice`]).
//!
//! The gateway's end can only send a [`CommandFrame`], so it cannot put anything but `0x200`
//! or `0x1FF` on the bus. Frames are plain `Copy` values: no transport allocates per frame.
//!
//! **Why the rt thread may call `send`/`recv`:** on a socket they are one non-blocking
//! `sendto`/`recvfrom` syscall each (`O_NONBLOCK`; `EAGAIN` is "nothing"), which never waits
//! and allocates nothing; a reader thread would only add a hop of latency to the 1 kHz loop's
//! current feedback. This is the one I/O the rt thread does, and only through this trait.

use super::c620::CommandFrame;
use rtrb::{Consumer, Producer, RingBuffer};
use std::io::ErrorKind;
use std::os::unix::net::UnixDatagram;
use std::path::Path;

/// `CAN_EFF_FLAG`, `CAN_RTR_FLAG`, `CAN_ERR_FLAG` of `linux/can.h`.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Error classes of `linux/can/error.h` (in the error frame's id word).
pub const CAN_ERR_CRTL: u32 = 0x0000_0004;
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
pub const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
/// `data[1]` of a controller-problem error frame.
pub const CAN_ERR_CRTL_RX_PASSIVE: u8 = 0x10;
pub const CAN_ERR_CRTL_TX_PASSIVE: u8 = 0x20;
/// The controller is back to error-active (kernels since 4.x report it).
pub const CAN_ERR_CRTL_ACTIVE: u8 = 0x40;

/// One classic CAN frame as the kernel has it: the id word with its flags, length, data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawFrame {
    pub id_word: u32,
    pub len: u8,
    pub data: [u8; 8],
}

/// A bus problem reported by an error frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusProblem {
    BusOff,
    ErrorPassive,
    /// The controller was restarted after a bus-off.
    Restarted,
    /// The controller's error counters fell back: error-active again.
    BackToActive,
    /// Any other error class (arbitration lost, protocol violation, no ack, …).
    Other,
}

impl RawFrame {
    /// A standard data frame (the device side's constructor; the gateway sends
    /// [`CommandFrame`]s).
    pub fn data_frame(can_id: u16, data: &[u8]) -> Self {
        let mut d = [0u8; 8];
        let n = data.len().min(8);
        d[..n].copy_from_slice(&data[..n]);
        Self {
            id_word: u32::from(can_id & 0x7FF),
            len: n as u8,
            data: d,
        }
    }
    pub fn from_command(f: &CommandFrame) -> Self {
        Self::data_frame(f.can_id(), &f.data)
    }
    pub fn is_error(&self) -> bool {
        self.id_word & CAN_ERR_FLAG != 0
    }
    /// The 11-bit identifier of a standard data frame; `None` for extended, remote and error
    /// frames (nothing on the C620's bus uses them).
    pub fn standard_id(&self) -> Option<u16> {
        if self.id_word & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG) != 0 {
            None
        } else {
            Some((self.id_word & 0x7FF) as u16)
        }
    }
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len.min(8))]
    }
    /// What an error frame reports (`None` for other frames).
    pub fn bus_problem(&self) -> Option<BusProblem> {
        if !self.is_error() {
            return None;
        }
        let class = self.id_word & 0x1FFF_FFFF;
        Some(if class & CAN_ERR_BUSOFF != 0 {
            BusProblem::BusOff
        } else if class & CAN_ERR_CRTL != 0
            && self.data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE) != 0
        {
            BusProblem::ErrorPassive
        } else if class & CAN_ERR_CRTL != 0 && self.data[1] & CAN_ERR_CRTL_ACTIVE != 0 {
            BusProblem::BackToActive
        } else if class & CAN_ERR_RESTARTED != 0 {
            BusProblem::Restarted
        } else {
            BusProblem::Other
        })
    }
    /// The kernel's `struct can_frame` (16 bytes, native-endian id word).
    pub fn to_wire(&self) -> [u8; 16] {
        let mut b = [0u8; 16];
        b[0..4].copy_from_slice(&self.id_word.to_ne_bytes());
        b[4] = self.len.min(8);
        b[8..16].copy_from_slice(&self.data);
        b
    }
    /// Reads `struct can_frame`; `None` unless exactly 16 bytes with a length of at most 8.
    pub fn from_wire(b: &[u8]) -> Option<Self> {
        let b: &[u8; 16] = b.try_into().ok()?;
        if b[4] > 8 {
            return None;
        }
        let mut data = [0u8; 8];
        data.copy_from_slice(&b[8..16]);
        Some(Self {
            id_word: u32::from_ne_bytes([b[0], b[1], b[2], b[3]]),
            len: b[4],
            data,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CanError {
    #[error("the CAN transmit queue is full")]
    TxFull,
    #[error("the other end of the CAN transport is gone")]
    Closed,
    #[error("CAN I/O error: {0:?}")]
    Io(ErrorKind),
}

fn io_error(e: &std::io::Error) -> CanError {
    match e.kind() {
        ErrorKind::WouldBlock => CanError::TxFull,
        ErrorKind::ConnectionRefused | ErrorKind::NotFound | ErrorKind::BrokenPipe => {
            CanError::Closed
        }
        k => CanError::Io(k),
    }
}

/// The gateway's end of a CAN bus. Both calls return at once.
pub trait CanBus: Send {
    /// Queues one command frame; `Err(TxFull)` when the queue is full (nothing waits).
    fn send(&mut self, frame: &CommandFrame) -> Result<(), CanError>;
    /// The next received frame, `Ok(None)` when there is none now.
    fn recv(&mut self) -> Result<Option<RawFrame>, CanError>;
}

/// The gateway's end of an in-process bus.
pub struct InProcBus {
    tx: Producer<RawFrame>,
    rx: Consumer<RawFrame>,
}

/// The device's end of an in-process bus (a virtual C620, or a test injecting frames).
pub struct InProcDevice {
    tx: Producer<RawFrame>,
    rx: Consumer<RawFrame>,
}

/// An in-process bus with room for `capacity` frames each way.
pub fn in_process(capacity: usize) -> (InProcBus, InProcDevice) {
    let (gw_tx, dev_rx) = RingBuffer::new(capacity);
    let (dev_tx, gw_rx) = RingBuffer::new(capacity);
    (
        InProcBus {
            tx: gw_tx,
            rx: gw_rx,
        },
        InProcDevice {
            tx: dev_tx,
            rx: dev_rx,
        },
    )
}

impl CanBus for InProcBus {
    fn send(&mut self, frame: &CommandFrame) -> Result<(), CanError> {
        if self.tx.is_abandoned() {
            return Err(CanError::Closed);
        }
        self.tx
            .push(RawFrame::from_command(frame))
            .map_err(|_| CanError::TxFull)
    }
    fn recv(&mut self) -> Result<Option<RawFrame>, CanError> {
        match self.rx.pop() {
            Ok(f) => Ok(Some(f)),
            Err(_) if self.rx.is_abandoned() => Err(CanError::Closed),
            Err(_) => Ok(None),
        }
    }
}

/// The device side of a bus: any frame out (feedback, error frames), any frame in.
pub trait DeviceBus: Send {
    fn send_raw(&mut self, frame: &RawFrame) -> Result<(), CanError>;
    fn recv_raw(&mut self) -> Result<Option<RawFrame>, CanError>;
}

impl DeviceBus for InProcDevice {
    fn send_raw(&mut self, frame: &RawFrame) -> Result<(), CanError> {
        self.tx.push(*frame).map_err(|_| CanError::TxFull)
    }
    fn recv_raw(&mut self) -> Result<Option<RawFrame>, CanError> {
        match self.rx.pop() {
            Ok(f) => Ok(Some(f)),
            Err(_) if self.rx.is_abandoned() => Err(CanError::Closed),
            Err(_) => Ok(None),
        }
    }
}

/// A unix-datagram CAN transport: one 16-byte `struct can_frame` per datagram, non-blocking.
pub struct UnixDgramBus {
    socket: UnixDatagram,
}

impl UnixDgramBus {
    /// Binds `own` (removing a stale file) and connects to the device's socket `peer`.
    pub fn connect(own: &Path, peer: &Path) -> std::io::Result<Self> {
        let _ = std::fs::remove_file(own);
        let socket = UnixDatagram::bind(own)?;
        socket.connect(peer)?;
        socket.set_nonblocking(true)?;
        Ok(Self { socket })
    }
}

fn dgram_recv(socket: &UnixDatagram) -> Result<Option<RawFrame>, CanError> {
    let mut buf = [0u8; 32];
    loop {
        match socket.recv(&mut buf) {
            // A datagram of another size is not a frame: dropped, the next one is read.
            Ok(n) => match RawFrame::from_wire(&buf[..n]) {
                Some(f) => return Ok(Some(f)),
                None => continue,
            },
            Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
            Err(e) => return Err(io_error(&e)),
        }
    }
}

impl CanBus for UnixDgramBus {
    fn send(&mut self, frame: &CommandFrame) -> Result<(), CanError> {
        self.socket
            .send(&RawFrame::from_command(frame).to_wire())
            .map(|_| ())
            .map_err(|e| io_error(&e))
    }
    fn recv(&mut self) -> Result<Option<RawFrame>, CanError> {
        dgram_recv(&self.socket)
    }
}

/// The device end of a [`UnixDgramBus`]: bound at a path, answering whoever last wrote.
pub struct UnixDgramDevice {
    socket: UnixDatagram,
    peer: Option<std::os::unix::net::SocketAddr>,
}

impl UnixDgramDevice {
    pub fn bind(path: &Path) -> std::io::Result<Self> {
        let _ = std::fs::remove_file(path);
        let socket = UnixDatagram::bind(path)?;
        socket.set_nonblocking(true)?;
        Ok(Self { socket, peer: None })
    }

    /// A device whose `recv_raw` waits up to `timeout` for a frame (a lockstep device that
    /// sleeps until the gateway's next command instead of polling). A send waits no longer
    /// either: a gateway that stopped reading costs the device a frame, not a stall.
    pub fn bind_waiting(path: &Path, timeout: std::time::Duration) -> std::io::Result<Self> {
        let _ = std::fs::remove_file(path);
        let socket = UnixDatagram::bind(path)?;
        socket.set_read_timeout(Some(timeout))?;
        socket.set_write_timeout(Some(timeout))?;
        Ok(Self { socket, peer: None })
    }
}

impl DeviceBus for UnixDgramDevice {
    fn send_raw(&mut self, frame: &RawFrame) -> Result<(), CanError> {
        let Some(peer) = &self.peer else {
            return Ok(()); // Nobody listens yet: a real bus would carry it to no one too.
        };
        let Some(path) = peer.as_pathname() else {
            return Ok(());
        };
        match self.socket.send_to(&frame.to_wire(), path) {
            Ok(_) => Ok(()),
            Err(e) => match io_error(&e) {
                // The gateway went away: forget it until it writes again.
                CanError::Closed => {
                    self.peer = None;
                    Ok(())
                }
                other => Err(other),
            },
        }
    }
    fn recv_raw(&mut self) -> Result<Option<RawFrame>, CanError> {
        let mut buf = [0u8; 32];
        loop {
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => {
                    self.peer = Some(from);
                    if let Some(f) = RawFrame::from_wire(&buf[..n]) {
                        return Ok(Some(f));
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Ok(None);
                }
                Err(e) => return Err(io_error(&e)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::c620::{EscId, encode_command};

    #[test]
    fn error_frames_are_classified() {
        let err = |class: u32, d1: u8| RawFrame {
            id_word: CAN_ERR_FLAG | class,
            len: 8,
            data: [0, d1, 0, 0, 0, 0, 0, 0],
        };
        assert_eq!(
            err(CAN_ERR_BUSOFF, 0).bus_problem(),
            Some(BusProblem::BusOff)
        );
        assert_eq!(
            err(CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE).bus_problem(),
            Some(BusProblem::ErrorPassive)
        );
        assert_eq!(
            err(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE).bus_problem(),
            Some(BusProblem::ErrorPassive)
        );
        // A controller warning (0x04 = TX warning) is not yet error-passive.
        assert_eq!(
            err(CAN_ERR_CRTL, 0x04).bus_problem(),
            Some(BusProblem::Other)
        );
        assert_eq!(
            err(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE).bus_problem(),
            Some(BusProblem::BackToActive)
        );
        assert_eq!(
            err(CAN_ERR_RESTARTED, 0).bus_problem(),
            Some(BusProblem::Restarted)
        );
        let data = RawFrame::data_frame(0x201, &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(data.bus_problem(), None);
        assert_eq!(data.standard_id(), Some(0x201));
        assert_eq!(err(CAN_ERR_BUSOFF, 0).standard_id(), None);
        let ext = RawFrame {
            id_word: CAN_EFF_FLAG | 0x201,
            ..data
        };
        assert_eq!(ext.standard_id(), None);
    }

    #[test]
    fn wire_layout_is_struct_can_frame() {
        let f = RawFrame::data_frame(0x1FF, &[0xAA, 0xBB]);
        let w = f.to_wire();
        assert_eq!(&w[0..4], &0x1FFu32.to_ne_bytes());
        assert_eq!(w[4], 2);
        assert_eq!(&w[8..10], &[0xAA, 0xBB]);
        assert_eq!(RawFrame::from_wire(&w), Some(f));
        assert_eq!(RawFrame::from_wire(&w[..15]), None);
        let mut bad = w;
        bad[4] = 9;
        assert_eq!(RawFrame::from_wire(&bad), None);
    }

    fn exchange(gw: &mut dyn CanBus, dev: &mut dyn DeviceBus) {
        let cmd = encode_command(EscId::new(1).unwrap(), 2.0);
        gw.send(&cmd).unwrap();
        let mut got = None;
        for _ in 0..1000 {
            got = dev.recv_raw().unwrap();
            if got.is_some() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_micros(100));
        }
        let got = got.expect("the device received the command");
        assert_eq!(got.standard_id(), Some(0x200));
        assert_eq!(got.payload(), &cmd.data);
        let fb = RawFrame::data_frame(0x201, &[0, 1, 0, 2, 0, 3, 30, 0]);
        dev.send_raw(&fb).unwrap();
        let mut back = None;
        for _ in 0..1000 {
            back = gw.recv().unwrap();
            if back.is_some() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_micros(100));
        }
        assert_eq!(back, Some(fb));
        assert_eq!(gw.recv().unwrap(), None, "nothing more: returns at once");
    }

    #[test]
    fn in_process_bus_carries_frames_both_ways() {
        let (mut gw, mut dev) = in_process(8);
        exchange(&mut gw, &mut dev);
        // Full: refuses instead of waiting.
        let cmd = encode_command(EscId::new(1).unwrap(), 0.0);
        for _ in 0..8 {
            gw.send(&cmd).unwrap();
        }
        assert_eq!(gw.send(&cmd), Err(CanError::TxFull));
        drop(dev);
        assert_eq!(gw.recv(), Err(CanError::Closed));
    }

    #[test]
    fn unix_datagram_bus_carries_frames_both_ways() {
        let dir = tempfile::tempdir().unwrap();
        let dev_path = dir.path().join("c620.sock");
        let mut dev = UnixDgramDevice::bind(&dev_path).unwrap();
        let mut gw = UnixDgramBus::connect(&dir.path().join("gw.sock"), &dev_path).unwrap();
        exchange(&mut gw, &mut dev);
    }
}
