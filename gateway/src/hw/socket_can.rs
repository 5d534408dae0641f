//! The SocketCAN transport: a raw CAN socket on a Linux interface (`can0` on a trainer, `vcan0`
//! for a bench), through the `socketcan` crate, non-blocking, with error frames switched on so
//! that a bus-off or error-passive controller reaches the driver as a frame.
//!
//! `recv` reads one kernel `struct can_frame` into a stack value (`read_raw_frame`), `send`
//! writes one from a stack value: no allocation per frame.

use super::c620::CommandFrame;
use super::can::{CanBus, CanError, RawFrame};
use ::socketcan::{CanDataFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions, StandardId};
use std::io::ErrorKind;

pub struct SocketCanBus {
    socket: CanSocket,
}

impl SocketCanBus {
    /// Opens `interface` (it must be up: `ip link set can0 up type can bitrate 1000000`).
    pub fn open(interface: &str) -> std::io::Result<Self> {
        let socket = CanSocket::open(interface)?;
        socket.set_nonblocking(true)?;
        socket.set_error_filter_accept_all()?;
        Ok(Self { socket })
    }
}

fn io_error(e: &std::io::Error) -> CanError {
    match e.kind() {
        ErrorKind::WouldBlock => CanError::TxFull,
        // ENETDOWN / ENODEV: the interface went down or away.
        _ if matches!(e.raw_os_error(), Some(libc::ENETDOWN) | Some(libc::ENODEV)) => {
            CanError::Closed
        }
        k => CanError::Io(k),
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CommandFrame) -> Result<(), CanError> {
        // The id is 0x200 or 0x1FF (a `CommandGroup`), always a valid standard id.
        let id = StandardId::new(frame.can_id()).ok_or(CanError::Io(ErrorKind::InvalidInput))?;
        let f = CanDataFrame::new(id, &frame.data).ok_or(CanError::Io(ErrorKind::InvalidInput))?;
        self.socket.write_frame(&f).map_err(|e| io_error(&e))
    }

    fn recv(&mut self) -> Result<Option<RawFrame>, CanError> {
        match self.socket.read_raw_frame() {
            Ok(f) => {
                let len = f.can_dlc.min(8);
                Ok(Some(RawFrame {
                    id_word: f.can_id,
                    len,
                    data: f.data,
                }))
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(io_error(&e)),
        }
    }
}
