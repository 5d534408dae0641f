//! A trial's trace as CSV. At rest a trace is zstd-compressed CBOR of
//! `protocol::TraceColumns` (`cbor+zstd`); one trace is a few seconds at 1 kHz, so it is
//! decoded whole and then written out row by row.

use super::stream::csv_record;
use protocol::{TraceColumns, TraceError};

/// The stored trace, decoded (bounded) and checked to have a value in every column a row
/// reads.
pub fn decode(encoding: &str, data: &[u8]) -> Result<TraceColumns, TraceError> {
    let t = protocol::decode_stored_trace(encoding, data)?;
    t.check_rectangular()?;
    Ok(t)
}

pub const HEADER: [&str; 9] = [
    "tick",
    "t_s",
    "angle_deg",
    "velocity_dps",
    "torque_desired_nm",
    "torque_user_nm",
    "torque_estimated_nm",
    "motor_current_a",
    "phase",
];

/// Appends rows `range` of the trace (`t_s` from the first sample, 1 tick = 1 ms).
pub fn write_rows(out: &mut String, t: &TraceColumns, range: std::ops::Range<usize>) {
    let first = t.tick.first().copied().unwrap_or(0);
    for i in range {
        let fields = [
            t.tick[i].to_string(),
            format!("{:.3}", (t.tick[i] - first) as f64 / 1000.0),
            t.angle_deg[i].to_string(),
            t.velocity_dps[i].to_string(),
            t.torque_desired_nm[i].to_string(),
            t.torque_user_nm[i].to_string(),
            t.torque_estimated_nm[i].to_string(),
            t.motor_current_a[i].to_string(),
            t.phase[i].to_string(),
        ];
        csv_record(out, fields.iter().map(|s| Some(s.as_str())));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_through_zstd_and_cbor() {
        let t = TraceColumns {
            v: protocol::wire::SCHEMA_VERSION,
            tick: vec![100, 101, 103],
            angle_deg: vec![1.0, 1.5, 2.0],
            velocity_dps: vec![0.0, 500.0, 250.0],
            torque_desired_nm: vec![0.1, 0.2, 0.3],
            torque_user_nm: vec![0.0; 3],
            torque_estimated_nm: vec![0.0; 3],
            motor_current_a: vec![0.5; 3],
            phase: vec![0, 1, 1],
            ..Default::default()
        };
        let bytes = protocol::encode_trace(&t);
        let back = decode("cbor+zstd", &bytes).unwrap();
        assert_eq!(back, t);
        let mut s = String::new();
        write_rows(&mut s, &back, 0..back.len());
        assert_eq!(s.lines().count(), 3);
        assert!(s.starts_with("100,0.000,1,0,0.1,"), "{s}");
        assert!(s.lines().nth(2).unwrap().starts_with("103,0.003,2,250,"));
        assert!(matches!(
            decode("json", &bytes),
            Err(TraceError::Encoding(_))
        ));
        assert!(decode("cbor+zstd", b"not zstd").is_err());
    }
}
