//! The sensor board's serial link (USB CDC, or a pseudo-terminal for the virtual board): a
//! reader thread off the rt thread opens the device with the `serialport` crate, decodes the
//! byte stream ([`Decoder`]) and pushes each packet into an `rtrb` ring the rt thread drains
//! without waiting. What the rt thread needs to know besides the packets — CRC failures,
//! framing errors, whether the device is there — it reads from [`SerialStatus`]'s atomics.
//!
//! A vanished device (USB unplugged, the pty's master closed: the read fails or returns 0
//! bytes) is reported at once (`connected = false`); the thread keeps trying to reopen it
//! every `REOPEN_MS`.

use super::sensor_packet::{Decoder, SensorPacket};
use rtrb::{Consumer, Producer, RingBuffer};
use std::io::Read;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

const REOPEN_MS: u64 = 100;
/// How long one read waits for bytes before the thread checks its stop flag.
const READ_TIMEOUT_MS: u64 = 20;

/// What the reader thread publishes.
#[derive(Debug, Default)]
pub struct SerialStatus {
    pub connected: AtomicBool,
    pub crc_failures: AtomicU64,
    pub framing_errors: AtomicU64,
    pub packets: AtomicU64,
    pub lost: AtomicU64,
    /// Packets dropped because the ring was full (the rt thread fell behind).
    pub ring_full: AtomicU64,
    pub disconnects: AtomicU64,
    stop: AtomicBool,
}

/// The rt thread's end of the link.
pub struct SerialLink {
    pub packets: Consumer<SensorPacket>,
    pub status: Arc<SerialStatus>,
    thread: Option<JoinHandle<()>>,
}

impl SerialLink {
    /// Starts the reader on `path` (opened at `baud`; USB CDC ignores the rate). Returns once
    /// the first open has been tried, so a missing device is known before the loop starts.
    pub fn spawn(path: PathBuf, baud: u32, ring_capacity: usize) -> std::io::Result<Self> {
        let (tx, packets) = RingBuffer::new(ring_capacity.max(4));
        let status = Arc::new(SerialStatus::default());
        let st = status.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("serial-reader".into())
            .spawn(move || reader(path, baud, tx, &st, ready_tx))?;
        let _ = ready_rx.recv_timeout(Duration::from_secs(2));
        Ok(Self {
            packets,
            status,
            thread: Some(thread),
        })
    }
}

impl SerialLink {
    /// A link without a reader thread, "connected": the returned producer stands in for the
    /// thread (benches and tests that feed packets directly).
    pub fn detached(ring_capacity: usize) -> (Self, Producer<SensorPacket>) {
        let (tx, packets) = RingBuffer::new(ring_capacity.max(4));
        let status = Arc::new(SerialStatus::default());
        status.connected.store(true, Ordering::Relaxed);
        (
            Self {
                packets,
                status,
                thread: None,
            },
            tx,
        )
    }
}

impl Drop for SerialLink {
    fn drop(&mut self) {
        self.status.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn open(path: &std::path::Path, baud: u32) -> Option<serialport::TTYPort> {
    serialport::new(path.to_string_lossy(), baud)
        .timeout(Duration::from_millis(READ_TIMEOUT_MS))
        .open_native()
        .ok()
}

fn reader(
    path: PathBuf,
    baud: u32,
    mut tx: Producer<SensorPacket>,
    st: &SerialStatus,
    ready: std::sync::mpsc::Sender<()>,
) {
    // The loop reads what this thread decodes within a tick or two, or calls it stale: on a
    // busy computer a reader at normal priority waits milliseconds behind compilers and
    // databases (seen as stale faults every second on a loaded 2-core machine).
    for w in crate::os::elevate_feeder_thread() {
        tracing::warn!("serial reader: {w}");
    }
    let mut decoder = Decoder::default();
    let mut port = open(&path, baud);
    st.connected.store(port.is_some(), Ordering::Relaxed);
    let _ = ready.send(());
    let mut buf = [0u8; 512];
    while !st.stop.load(Ordering::Relaxed) {
        let Some(p) = port.as_mut() else {
            std::thread::sleep(Duration::from_millis(REOPEN_MS));
            port = open(&path, baud);
            if port.is_some() {
                decoder.resync();
                st.connected.store(true, Ordering::Relaxed);
            }
            continue;
        };
        let n = match p.read(&mut buf) {
            Ok(0) => None,
            Ok(n) => Some(n),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => Some(0),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Some(0),
            Err(_) => None,
        };
        let Some(n) = n else {
            // EOF or an error: the device is gone (a pty whose master closed reads EIO).
            port = None;
            st.connected.store(false, Ordering::Relaxed);
            st.disconnects.fetch_add(1, Ordering::Relaxed);
            continue;
        };
        for &b in &buf[..n] {
            if let Some(Ok(packet)) = decoder.push(b)
                && tx.push(packet).is_err()
            {
                st.ring_full.fetch_add(1, Ordering::Relaxed);
            }
        }
        let c = decoder.counts;
        st.crc_failures.store(c.crc_failures, Ordering::Relaxed);
        st.framing_errors.store(c.framing_errors, Ordering::Relaxed);
        st.packets.store(c.packets, Ordering::Relaxed);
        st.lost.store(c.lost, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn wait_for(mut cond: impl FnMut() -> bool) -> bool {
        for _ in 0..400 {
            if cond() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    /// Through a real pseudo-terminal: packets arrive in the ring, a corrupted one is counted,
    /// and closing the master (the board unplugged) reads as a disconnect.
    #[test]
    fn packets_through_a_pty_then_a_disconnect() {
        let (mut master, slave) = serialport::TTYPort::pair().expect("a pty");
        let path = PathBuf::from(serialport::SerialPort::name(&slave).expect("pty name"));
        let mut link = SerialLink::spawn(path, 115_200, 64).unwrap();
        assert!(link.status.connected.load(Ordering::Relaxed));
        let mut p = SensorPacket {
            joint_counts: 1234,
            ..Default::default()
        };
        for seq in 0..10u16 {
            p.sequence = seq;
            let mut w = p.encode();
            if seq == 5 {
                w[7] ^= 0x40;
            }
            master.write_all(&w).unwrap();
        }
        master.flush().unwrap();
        let mut got = vec![];
        assert!(wait_for(|| {
            while let Ok(p) = link.packets.pop() {
                got.push(p.sequence);
            }
            got.len() == 9
        }));
        assert_eq!(got, vec![0, 1, 2, 3, 4, 6, 7, 8, 9]);
        // The counters are published after the packets of a read.
        assert!(wait_for(|| link.status.lost.load(Ordering::Relaxed) == 1));
        // The flipped bit broke the CRC or, where it hit a COBS code, the framing.
        let refused = link.status.crc_failures.load(Ordering::Relaxed)
            + link.status.framing_errors.load(Ordering::Relaxed);
        assert_eq!(refused, 1);
        drop(master);
        drop(slave);
        assert!(
            wait_for(|| !link.status.connected.load(Ordering::Relaxed)),
            "the closed pty reads as a disconnect"
        );
        assert_eq!(link.status.disconnects.load(Ordering::Relaxed), 1);
    }
}
