//! A trace at rest: the `cbor+zstd` form of [`TraceColumns`] that a trial record carries in
//! `trace_zstd` and the server stores. One encoder and one bounded decoder, used by the
//! gateway (which writes traces) and the server (which reads them back).
//!
//! The functions that compress live behind the `codec` feature because zstd is C code that
//! does not build for wasm; the web app never needs them.

use crate::trial::TraceColumns;

/// The name of the encoding, as the server stores it beside the bytes.
pub const TRACE_ENCODING: &str = "cbor+zstd";

/// The largest trace a decoder inflates: a 10-minute trial at 1 kHz is ≈ 20 MB, so this
/// refuses only a corrupt or hostile frame (a few bytes may claim gigabytes). It bounds what
/// one decode can hold in memory; the server decodes at most two offered traces at once.
pub const MAX_TRACE_BYTES: usize = 32 * 1024 * 1024;

/// Why stored trace bytes are not a trace.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("unknown trace encoding `{0}`")]
    Encoding(String),
    #[error("the trace does not decompress: {0}")]
    Zstd(#[from] std::io::Error),
    #[error("the trace decompresses to more than {max_bytes} bytes")]
    TooLarge { max_bytes: usize },
    #[error("the trace does not decode: {0}")]
    Decode(#[from] crate::wire::DecodeError),
    #[error("the trace's columns have different lengths")]
    Ragged,
}

impl TraceColumns {
    /// Checks that every column a CSV row reads (`tick` through `phase`) has one value per
    /// sample.
    pub fn check_rectangular(&self) -> Result<(), TraceError> {
        let n = self.tick.len();
        let lens = [
            self.angle_deg.len(),
            self.velocity_dps.len(),
            self.torque_desired_nm.len(),
            self.torque_user_nm.len(),
            self.torque_estimated_nm.len(),
            self.motor_current_a.len(),
            self.phase.len(),
        ];
        if lens.iter().any(|l| *l != n) {
            return Err(TraceError::Ragged);
        }
        Ok(())
    }
}

/// The trace as a trial record carries it: zstd-compressed (level 3) CBOR.
#[cfg(feature = "codec")]
pub fn encode_trace(columns: &TraceColumns) -> Vec<u8> {
    let cbor = crate::wire::encode(columns);
    // Level 3 compresses a 1 kHz trace several-fold in well under a millisecond per second
    // of trace; compressing an in-memory buffer cannot fail.
    zstd::encode_all(cbor.as_slice(), 3).expect("zstd of an in-memory buffer")
}

/// Reverses [`encode_trace`], inflating at most [`MAX_TRACE_BYTES`].
#[cfg(feature = "codec")]
pub fn decode_trace(zstd_bytes: &[u8]) -> Result<TraceColumns, TraceError> {
    decode_trace_within(zstd_bytes, MAX_TRACE_BYTES)
}

/// [`decode_trace`] of bytes stored under `encoding` (only [`TRACE_ENCODING`] is known).
#[cfg(feature = "codec")]
pub fn decode_stored_trace(encoding: &str, bytes: &[u8]) -> Result<TraceColumns, TraceError> {
    if encoding != TRACE_ENCODING {
        return Err(TraceError::Encoding(encoding.to_owned()));
    }
    decode_trace(bytes)
}

/// Streams the zstd frame through a reader that stops one byte past `max_bytes`, so a frame
/// that claims more is refused after at most that much memory, then decodes the CBOR.
#[cfg(feature = "codec")]
fn decode_trace_within(zstd_bytes: &[u8], max_bytes: usize) -> Result<TraceColumns, TraceError> {
    use std::io::Read;
    let decoder = zstd::stream::read::Decoder::new(zstd_bytes)?;
    let mut cbor = Vec::new();
    decoder.take(max_bytes as u64 + 1).read_to_end(&mut cbor)?;
    if cbor.len() > max_bytes {
        return Err(TraceError::TooLarge { max_bytes });
    }
    Ok(crate::wire::decode_within(&cbor, max_bytes)?)
}

#[cfg(all(test, feature = "codec"))]
mod tests {
    use super::*;
    use crate::wire::SCHEMA_VERSION;

    fn trace() -> TraceColumns {
        TraceColumns {
            v: SCHEMA_VERSION,
            tick: (100..3100).collect(),
            angle_deg: (0..3000).map(|i| (i as f32 * 0.01).sin()).collect(),
            velocity_dps: vec![0.0; 3000],
            torque_desired_nm: vec![0.1; 3000],
            torque_user_nm: vec![0.0; 3000],
            torque_estimated_nm: vec![0.0; 3000],
            motor_current_a: vec![0.5; 3000],
            phase: vec![1; 3000],
            ..Default::default()
        }
    }

    #[test]
    fn traces_compress_and_decode_back() {
        let t = trace();
        let z = encode_trace(&t);
        assert!(
            z.len() < crate::wire::encode(&t).len() / 2,
            "{} bytes",
            z.len()
        );
        assert_eq!(decode_trace(&z).unwrap(), t);
        assert_eq!(decode_stored_trace(TRACE_ENCODING, &z).unwrap(), t);
        assert!(matches!(
            decode_stored_trace("json", &z),
            Err(TraceError::Encoding(_))
        ));
        assert!(matches!(
            decode_trace(b"not zstd"),
            Err(TraceError::Zstd(_))
        ));
        let not_cbor = zstd::encode_all(&b"\xff\xff"[..], 3).unwrap();
        assert!(matches!(
            decode_trace(&not_cbor),
            Err(TraceError::Decode(_))
        ));
    }

    #[test]
    fn a_zstd_bomb_is_refused_at_the_cap() {
        // 256 MiB of zeros compress to a few kilobytes.
        let zeros = vec![0u8; 1 << 20];
        let mut enc = zstd::stream::write::Encoder::new(Vec::new(), 3).unwrap();
        for _ in 0..256 {
            std::io::Write::write_all(&mut enc, &zeros).unwrap();
        }
        let bomb = enc.finish().unwrap();
        assert!(bomb.len() < 64 * 1024, "{} bytes", bomb.len());
        // The decoder stops one byte past the cap: with a 1 MiB cap it holds at most 1 MiB
        // (not 256) before refusing.
        assert!(matches!(
            decode_trace_within(&bomb, 1 << 20),
            Err(TraceError::TooLarge { max_bytes }) if max_bytes == 1 << 20
        ));
        assert!(matches!(
            decode_trace(&bomb),
            Err(TraceError::TooLarge {
                max_bytes: MAX_TRACE_BYTES
            })
        ));
    }

    #[test]
    fn ragged_columns_are_found() {
        let mut t = trace();
        assert!(t.check_rectangular().is_ok());
        t.phase.pop();
        assert!(matches!(t.check_rectangular(), Err(TraceError::Ragged)));
    }
}
