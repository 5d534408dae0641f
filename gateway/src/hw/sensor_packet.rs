//! The sensor board's packet (Teensy 3.5 → gateway over USB CDC), as a pure codec: no I/O, no
//! clock, no allocation. The format is documented in `deploy/firmware/README.md`, and
//! `deploy/firmware/sensor_board/sensor_board.ino` produces it.
//!
//! ```text
//! payload (34 bytes, little-endian):
//!   0      u8   version (1)
//!   1..3   u16  sequence (wraps)
//!   3..5   u16  AMT22 joint angle, 0..16383 per turn
//!   5..9   i32  AS5311 spring deflection, counts of 2 mm / 4096 (multi-pole, firmware-unwrapped)
//!   9..11  u16  AS5048 inversion angle, 0..16383 per turn
//!   11..27 u16  ×8 FSR ADC counts (Interlink 400/402 dividers)
//!   27..29 u16  1171-100N load cell ADC counts
//!   29..33 i16  ×2 tap position (along, across), 0.1 mm (0, 0 without a position sensor)
//!   33     u8   flags: bit 0 AMT22 error, bit 1 AS5311 field out of range, bit 2 AS5048 error
//! then CRC-16/CCITT-FALSE of the payload (u16, little-endian) → 36 bytes,
//! COBS-encoded (no zero byte inside) and ended by one 0x00 → 38 bytes on the wire.
//! ```
//! [`Decoder`] takes any byte stream: garbage, a cut packet or an overlong run is counted and
//! dropped, and it resynchronises on the next `0x00`.

/// Payload bytes before the CRC.
pub const PAYLOAD_LEN: usize = 34;
/// Payload + CRC.
pub const FRAME_LEN: usize = PAYLOAD_LEN + 2;
/// COBS adds one byte per 254 (one here); plus the 0x00 delimiter.
pub const WIRE_LEN: usize = FRAME_LEN + 2;
pub const VERSION: u8 = 1;

pub const FLAG_AMT22_ERROR: u8 = 0x01;
pub const FLAG_AS5311_ERROR: u8 = 0x02;
pub const FLAG_AS5048_ERROR: u8 = 0x04;

/// One packet's readings, in the sensors' own counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SensorPacket {
    pub sequence: u16,
    pub joint_counts: u16,
    pub spring_counts: i32,
    pub inversion_counts: u16,
    pub fsr_counts: [u16; 8],
    pub load_cell_counts: u16,
    pub tap_position_dmm: [i16; 2],
    pub flags: u8,
}

/// CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection, no final xor
/// (check value of "123456789": 0x29B1).
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// COBS-encodes `src` into `dst` (without the delimiter); returns the length written, `None`
/// if `dst` is too small.
pub fn cobs_encode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    if dst.len() < src.len() + src.len() / 254 + 1 {
        return None;
    }
    let mut code_at = 0;
    let mut out = 1;
    let mut code = 1u8;
    for (i, &b) in src.iter().enumerate() {
        if b == 0 {
            dst[code_at] = code;
            code_at = out;
            out += 1;
            code = 1;
        } else {
            dst[out] = b;
            out += 1;
            code += 1;
            if code == 0xFF {
                // A full block implies no zero after it; a new block only if more follows.
                dst[code_at] = code;
                if i + 1 == src.len() {
                    return Some(out);
                }
                code_at = out;
                out += 1;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    Some(out)
}

/// COBS-decodes `src` (without the delimiter) into `dst`; `None` on a zero byte, a code
/// running past the end, or a `dst` too small.
pub fn cobs_decode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    let (mut i, mut out) = (0, 0);
    while i < src.len() {
        let code = usize::from(src[i]);
        if code == 0 || i + code > src.len() {
            return None;
        }
        i += 1;
        for _ in 1..code {
            let b = src[i];
            if b == 0 {
                return None;
            }
            *dst.get_mut(out)? = b;
            out += 1;
            i += 1;
        }
        if code < 0xFF && i < src.len() {
            *dst.get_mut(out)? = 0;
            out += 1;
        }
    }
    Some(out)
}

impl SensorPacket {
    pub fn payload(&self) -> [u8; PAYLOAD_LEN] {
        let mut p = [0u8; PAYLOAD_LEN];
        p[0] = VERSION;
        p[1..3].copy_from_slice(&self.sequence.to_le_bytes());
        p[3..5].copy_from_slice(&self.joint_counts.to_le_bytes());
        p[5..9].copy_from_slice(&self.spring_counts.to_le_bytes());
        p[9..11].copy_from_slice(&self.inversion_counts.to_le_bytes());
        for (i, c) in self.fsr_counts.iter().enumerate() {
            p[11 + 2 * i..13 + 2 * i].copy_from_slice(&c.to_le_bytes());
        }
        p[27..29].copy_from_slice(&self.load_cell_counts.to_le_bytes());
        p[29..31].copy_from_slice(&self.tap_position_dmm[0].to_le_bytes());
        p[31..33].copy_from_slice(&self.tap_position_dmm[1].to_le_bytes());
        p[33] = self.flags;
        p
    }

    /// The packet as it goes on the wire: COBS(payload ‖ CRC) ‖ 0x00.
    pub fn encode(&self) -> [u8; WIRE_LEN] {
        let mut frame = [0u8; FRAME_LEN];
        let payload = self.payload();
        frame[..PAYLOAD_LEN].copy_from_slice(&payload);
        frame[PAYLOAD_LEN..].copy_from_slice(&crc16(&payload).to_le_bytes());
        let mut wire = [0u8; WIRE_LEN];
        // WIRE_LEN − 1 bytes always hold the COBS form of FRAME_LEN bytes.
        let n = cobs_encode(&frame, &mut wire[..WIRE_LEN - 1]).unwrap_or(0);
        debug_assert_eq!(n, WIRE_LEN - 1);
        wire
    }

    /// The packet with its CRC inverted (the virtual board's fault injection).
    pub fn encode_with_bad_crc(&self) -> [u8; WIRE_LEN] {
        let mut frame = [0u8; FRAME_LEN];
        let payload = self.payload();
        frame[..PAYLOAD_LEN].copy_from_slice(&payload);
        frame[PAYLOAD_LEN..].copy_from_slice(&(!crc16(&payload)).to_le_bytes());
        let mut wire = [0u8; WIRE_LEN];
        let _ = cobs_encode(&frame, &mut wire[..WIRE_LEN - 1]);
        wire
    }

    fn from_payload(p: &[u8; PAYLOAD_LEN]) -> Self {
        let u16_at = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
        let i16_at = |i: usize| i16::from_le_bytes([p[i], p[i + 1]]);
        let mut fsr_counts = [0u16; 8];
        for (i, c) in fsr_counts.iter_mut().enumerate() {
            *c = u16_at(11 + 2 * i);
        }
        Self {
            sequence: u16_at(1),
            joint_counts: u16_at(3),
            spring_counts: i32::from_le_bytes([p[5], p[6], p[7], p[8]]),
            inversion_counts: u16_at(9),
            fsr_counts,
            load_cell_counts: u16_at(27),
            tap_position_dmm: [i16_at(29), i16_at(31)],
            flags: p[33],
        }
    }
}

/// Why a delimited frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    #[error("the frame is not valid COBS or has the wrong length")]
    Framing,
    #[error("the CRC does not match")]
    Crc,
    #[error("packet version {0} is not 1")]
    Version(u8),
    #[error("a frame ran past {max} bytes without a delimiter", max = MAX_FRAME)]
    Overlong,
}

/// The longest run of bytes the decoder keeps before a delimiter.
const MAX_FRAME: usize = 64;

/// What the decoder has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderCounts {
    pub packets: u64,
    pub crc_failures: u64,
    pub framing_errors: u64,
    /// Packets missing between two sequence numbers.
    pub lost: u64,
}

/// A streaming decoder over a fixed buffer.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    overlong: bool,
    last_sequence: Option<u16>,
    pub counts: DecoderCounts,
}

impl Default for Decoder {
    fn default() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            overlong: false,
            last_sequence: None,
            counts: DecoderCounts::default(),
        }
    }
}

impl Decoder {
    /// Drops a partly received frame (after a reconnect); the counts are kept.
    pub fn resync(&mut self) {
        self.len = 0;
        self.overlong = false;
        self.last_sequence = None;
    }

    /// Feeds one byte; on a delimiter, returns the decoded packet or why it was refused.
    pub fn push(&mut self, b: u8) -> Option<Result<SensorPacket, PacketError>> {
        if b != 0 {
            if self.len < MAX_FRAME {
                self.buf[self.len] = b;
                self.len += 1;
            } else {
                self.overlong = true;
            }
            return None;
        }
        let len = std::mem::take(&mut self.len);
        if std::mem::take(&mut self.overlong) {
            self.counts.framing_errors += 1;
            return Some(Err(PacketError::Overlong));
        }
        if len == 0 {
            return None; // Back-to-back delimiters: an idle line.
        }
        let r = decode_frame(&self.buf[..len]);
        match r {
            Ok(p) => {
                self.counts.packets += 1;
                if let Some(last) = self.last_sequence {
                    let gap = p.sequence.wrapping_sub(last).wrapping_sub(1);
                    // A backwards or huge jump is a board restart, not a loss.
                    if gap < 0x8000 {
                        self.counts.lost += u64::from(gap);
                    }
                }
                self.last_sequence = Some(p.sequence);
            }
            Err(PacketError::Crc) => self.counts.crc_failures += 1,
            Err(_) => self.counts.framing_errors += 1,
        }
        Some(r)
    }
}

/// Decodes one delimited frame (COBS form, without the 0x00).
pub fn decode_frame(cobs: &[u8]) -> Result<SensorPacket, PacketError> {
    let mut frame = [0u8; MAX_FRAME];
    let n = cobs_decode(cobs, &mut frame).ok_or(PacketError::Framing)?;
    if n != FRAME_LEN {
        return Err(PacketError::Framing);
    }
    let payload: &[u8; PAYLOAD_LEN] = frame[..PAYLOAD_LEN]
        .try_into()
        .map_err(|_| PacketError::Framing)?;
    let crc = u16::from_le_bytes([frame[PAYLOAD_LEN], frame[PAYLOAD_LEN + 1]]);
    if crc != crc16(payload) {
        return Err(PacketError::Crc);
    }
    if payload[0] != VERSION {
        return Err(PacketError::Version(payload[0]));
    }
    Ok(SensorPacket::from_payload(payload))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CRC of `recorded_packet_bytes`'s payload.
    const CRC_LO: u8 = 0xC1;
    const CRC_HI: u8 = 0x87;

    fn sample() -> SensorPacket {
        SensorPacket {
            sequence: 0xFFFF,
            joint_counts: 16383,
            spring_counts: -123_456,
            inversion_counts: 8192,
            fsr_counts: [0, 1, 255, 256, 4095, 0x0100, 0x00FF, 65535],
            load_cell_counts: 1000,
            tap_position_dmm: [-80, 25],
            flags: 0,
        }
    }

    fn feed(d: &mut Decoder, bytes: &[u8]) -> Vec<Result<SensorPacket, PacketError>> {
        bytes.iter().filter_map(|&b| d.push(b)).collect()
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn cobs_known_vectors() {
        // From the COBS paper / Wikipedia's examples.
        let check = |raw: &[u8], enc: &[u8]| {
            let mut out = [0u8; 300];
            let n = cobs_encode(raw, &mut out).unwrap();
            assert_eq!(&out[..n], enc, "encode {raw:02x?}");
            let mut back = [0u8; 300];
            let m = cobs_decode(enc, &mut back).unwrap();
            assert_eq!(&back[..m], raw, "decode {enc:02x?}");
        };
        check(&[0x00], &[0x01, 0x01]);
        check(&[0x00, 0x00], &[0x01, 0x01, 0x01]);
        check(&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33]);
        check(&[0x11, 0x22, 0x33, 0x44], &[0x05, 0x11, 0x22, 0x33, 0x44]);
        check(&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01]);
        let run: Vec<u8> = (1..=254).collect();
        let mut enc = vec![0xFF];
        enc.extend(&run);
        check(&run, &enc);
        // Hostile input: a code past the end, a zero inside.
        let mut out = [0u8; 16];
        assert_eq!(cobs_decode(&[0x05, 0x11], &mut out), None);
        assert_eq!(cobs_decode(&[0x03, 0x00, 0x11], &mut out), None);
        assert_eq!(cobs_decode(&[0xFF; 40], &mut out), None, "dst too small");
    }

    #[test]
    fn round_trip_every_field() {
        let p = sample();
        let wire = p.encode();
        assert_eq!(wire.len(), WIRE_LEN);
        assert_eq!(wire[WIRE_LEN - 1], 0);
        assert!(wire[..WIRE_LEN - 1].iter().all(|&b| b != 0));
        let mut d = Decoder::default();
        assert_eq!(feed(&mut d, &wire), vec![Ok(p)]);
    }

    #[test]
    fn recorded_packet_bytes() {
        // A packet as the firmware writes it (sequence 1, joint 0x1234, all else zero but the
        // version), pinned byte for byte so that firmware and gateway cannot drift apart:
        // COBS groups [01 01] [34 12], 28 empty groups, the CRC, the delimiter.
        let p = SensorPacket {
            sequence: 1,
            joint_counts: 0x1234,
            ..Default::default()
        };
        let mut want = vec![0x03, 0x01, 0x01, 0x03, 0x34, 0x12];
        want.extend(std::iter::repeat_n(0x01, 28));
        want.extend([0x03, CRC_LO, CRC_HI, 0x00]);
        assert_eq!(p.encode().to_vec(), want);
        assert_eq!(decode_frame(&want[..WIRE_LEN - 1]), Ok(p));
    }

    #[test]
    fn garbage_crc_and_overlong_are_counted_and_resynced() {
        let p = sample();
        let mut d = Decoder::default();
        let mut stream = vec![0x42, 0x13, 0x00]; // Garbage, then a delimiter.
        stream.extend(p.encode());
        let mut bad = p.encode();
        bad[10] ^= 0x01; // One flipped bit: the CRC catches it.
        stream.extend(bad);
        stream.extend([0x55; 100]); // An overlong run.
        stream.push(0);
        let mut next = p;
        next.sequence = 2; // 0xFFFF → 2 lost 0 and 1.
        stream.extend(next.encode());
        let got = feed(&mut d, &stream);
        assert_eq!(
            got,
            vec![
                Err(PacketError::Framing),
                Ok(p),
                Err(PacketError::Crc),
                Err(PacketError::Overlong),
                Ok(next)
            ]
        );
        assert_eq!(
            d.counts,
            DecoderCounts {
                packets: 2,
                crc_failures: 1,
                framing_errors: 2,
                lost: 2
            }
        );
        // A cut packet followed by a whole one: the whole one still decodes.
        let w = p.encode();
        let mut cut = w[..20].to_vec();
        cut.push(0);
        cut.extend(w);
        let got = feed(&mut d, &cut);
        assert_eq!(got.len(), 2);
        assert!(got[0].is_err());
        assert_eq!(got[1], Ok(p));
    }

    #[test]
    fn wrong_version_is_refused() {
        let p = sample();
        let mut payload = p.payload();
        payload[0] = 2;
        let mut frame = [0u8; FRAME_LEN];
        frame[..PAYLOAD_LEN].copy_from_slice(&payload);
        frame[PAYLOAD_LEN..].copy_from_slice(&crc16(&payload).to_le_bytes());
        let mut cobs = [0u8; 64];
        let n = cobs_encode(&frame, &mut cobs).unwrap();
        assert_eq!(decode_frame(&cobs[..n]), Err(PacketError::Version(2)));
    }

    #[test]
    fn random_bytes_never_panic() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut d = Decoder::default();
        for _ in 0..200_000 {
            let b: u8 = if rng.gen_bool(0.05) { 0 } else { rng.r#gen() };
            let _ = d.push(b);
        }
        assert_eq!(
            d.counts.packets, 0,
            "random bytes pass the CRC only by a 2^-16 chance"
        );
    }
}
