//! Wall-clock time as the database stores it: UTC milliseconds since the Unix epoch.

use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;

/// Now, in milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    i64::try_from(OffsetDateTime::now_utc().unix_timestamp_nanos() / 1_000_000).unwrap_or(i64::MAX)
}

/// Formats stored milliseconds as RFC 3339 (`2025-01-02T03:04:05.678Z`).
pub fn ms_to_rfc3339(ms: i64) -> String {
    OffsetDateTime::from_unix_timestamp_nanos(i128::from(ms) * 1_000_000)
        .ok()
        .and_then(|t| t.format(&Rfc3339).ok())
        .unwrap_or_else(|| ms.to_string())
}

/// Parses an RFC 3339 time into milliseconds since the Unix epoch.
pub fn rfc3339_to_ms(s: &str) -> Option<i64> {
    let t = OffsetDateTime::parse(s, &Rfc3339).ok()?;
    i64::try_from(t.unix_timestamp_nanos() / 1_000_000).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_round_trips_milliseconds() {
        for ms in [0_i64, 1_700_000_000_123, 1] {
            assert_eq!(rfc3339_to_ms(&ms_to_rfc3339(ms)), Some(ms));
        }
        assert_eq!(rfc3339_to_ms("yesterday"), None);
    }
}
