//! Zenoh key expressions, all under the version prefix `nmt/v1`.
//!
//! `nmt/v1/{site}/{device}/trace` batched samples, `.../event` events, `.../state`
//! (queryable), `.../cmd` (queryable), `.../alive` (liveliness token), `.../trial` trial
//! records offered for storage, acknowledged on `.../trial/ack`.

/// The prefix every key of this protocol version lives under.
pub const PREFIX: &str = "nmt/v1";

/// Matches every key of this protocol version.
pub const ALL: &str = "nmt/v1/**";

/// Matches every liveliness token.
pub const ALL_ALIVE: &str = "nmt/v1/*/*/alive";

/// The leaf names under a device's key space.
pub mod leaf {
    pub const TRACE: &str = "trace";
    pub const EVENT: &str = "event";
    pub const STATE: &str = "state";
    pub const CMD: &str = "cmd";
    pub const ALIVE: &str = "alive";
    pub const TRIAL: &str = "trial";
}

/// A device's address in the key space.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct DeviceKey {
    pub site: String,
    pub device: String,
}

impl DeviceKey {
    /// Builds a key, refusing chunks that would break the key expression grammar.
    pub fn new(site: &str, device: &str) -> Result<Self, KeyError> {
        check_chunk("site", site)?;
        check_chunk("device", device)?;
        Ok(DeviceKey {
            site: site.to_owned(),
            device: device.to_owned(),
        })
    }

    /// `nmt/v1/{site}/{device}/{leaf}`.
    pub fn key(&self, leaf: &str) -> String {
        format!("{PREFIX}/{}/{}/{leaf}", self.site, self.device)
    }

    /// Splits `nmt/v1/{site}/{device}/{leaf...}` into the device and the rest.
    pub fn parse(key: &str) -> Option<(DeviceKey, &str)> {
        let rest = key.strip_prefix(PREFIX)?.strip_prefix('/')?;
        let mut parts = rest.splitn(3, '/');
        let site = parts.next()?;
        let device = parts.next()?;
        let leaf = parts.next()?;
        let dk = DeviceKey::new(site, device).ok()?;
        Some((dk, leaf))
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid {field} `{value}`: use 1–64 characters from a–z, 0–9, `-` and `_`")]
pub struct KeyError {
    pub field: &'static str,
    pub value: String,
}

fn check_chunk(field: &'static str, value: &str) -> Result<(), KeyError> {
    let ok = !value.is_empty()
        && value.len() <= 64
        && value
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-' || b == b'_');
    if ok {
        Ok(())
    } else {
        Err(KeyError {
            field,
            value: value.to_owned(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        let dk = DeviceKey::new("demo", "arm-1").unwrap();
        let k = dk.key(leaf::TRACE);
        assert_eq!(k, "nmt/v1/demo/arm-1/trace");
        let (back, leaf) = DeviceKey::parse(&k).unwrap();
        assert_eq!(back, dk);
        assert_eq!(leaf, "trace");
        assert_eq!(
            DeviceKey::parse("nmt/v1/demo/arm-1/trial/ack").unwrap().1,
            "trial/ack"
        );
    }

    #[test]
    fn bad_chunks_are_refused() {
        for bad in ["", "a/b", "*", "**", "A", "x y", &"a".repeat(65)] {
            assert!(DeviceKey::new(bad, "d").is_err(), "{bad}");
        }
        assert!(DeviceKey::parse("other/v1/a/b/trace").is_none());
        assert!(DeviceKey::parse("nmt/v1/a").is_none());
    }
}
