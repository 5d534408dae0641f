//! The zenoh bus as the gateway and the server join it: [`BusSettings`] (mode, the endpoints
//! to connect to and listen on, multicast scouting) becomes a `zenoh::Config` in one place,
//! [`BusSettings::to_config`], and [`BusSettings::open`] opens the session. Errors are
//! [`BusError`]. Transport security and access control belong here too, so that both
//! programs get them from the same settings.
//!
//! Endpoints are always explicit: multicast scouting is off unless a deployment turns it on,
//! so nothing leaves loopback unless the settings say so.

#![forbid(unsafe_code)]

use std::fmt;

/// How the session takes part in the zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Talks directly to the peers and routers it connects to or that connect to it.
    #[default]
    Peer,
    /// Talks only through the router it connects to.
    Client,
    /// Routes for others.
    Router,
}

impl Mode {
    /// zenoh's name of the mode.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Where a program's zenoh session connects and listens.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct BusSettings {
    pub mode: Mode,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on (none: only outgoing connections).
    pub listen: Vec<String>,
    /// Multicast scouting for peers on the local network.
    pub multicast_scouting: bool,
}

/// Why the settings do not make a zenoh session.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("invalid zenoh setting {key} = {value}: {reason}")]
    Setting {
        key: &'static str,
        value: String,
        reason: String,
    },
    #[error("failed to open the zenoh session: {0}")]
    Open(String),
}

impl BusSettings {
    /// A peer with explicit endpoints and multicast scouting off.
    pub fn peer(connect: Vec<String>, listen: Vec<String>) -> Self {
        BusSettings {
            mode: Mode::Peer,
            connect,
            listen,
            multicast_scouting: false,
        }
    }

    /// The zenoh configuration of these settings (zenoh's defaults for everything else).
    pub fn to_config(&self) -> Result<zenoh::Config, BusError> {
        let mut config = zenoh::Config::default();
        set(&mut config, "mode", json(&self.mode.as_str()))?;
        set(
            &mut config,
            "scouting/multicast/enabled",
            json(&self.multicast_scouting),
        )?;
        set(&mut config, "connect/endpoints", json(&self.connect))?;
        set(&mut config, "listen/endpoints", json(&self.listen))?;
        Ok(config)
    }

    /// Opens a session with [`BusSettings::to_config`].
    pub async fn open(&self) -> Result<zenoh::Session, BusError> {
        zenoh::open(self.to_config()?)
            .await
            .map_err(|e| BusError::Open(e.to_string()))
    }
}

fn json<T: serde::Serialize + ?Sized>(value: &T) -> String {
    // Strings, booleans and lists of strings always serialise.
    serde_json::to_string(value).expect("plain JSON value")
}

fn set(config: &mut zenoh::Config, key: &'static str, value: String) -> Result<(), BusError> {
    config
        .insert_json5(key, &value)
        .map_err(|e| BusError::Setting {
            key,
            value,
            reason: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(config: &zenoh::Config, key: &str) -> String {
        config.get_json(key).unwrap()
    }

    #[test]
    fn a_peer_has_its_endpoints_and_no_multicast() {
        let s = BusSettings::peer(
            vec!["tcp/127.0.0.1:7447".into()],
            vec!["tcp/127.0.0.1:0".into()],
        );
        let c = s.to_config().unwrap();
        assert_eq!(get(&c, "mode"), "\"peer\"");
        assert_eq!(get(&c, "scouting/multicast/enabled"), "false");
        assert_eq!(get(&c, "connect/endpoints"), "[\"tcp/127.0.0.1:7447\"]");
        assert_eq!(get(&c, "listen/endpoints"), "[\"tcp/127.0.0.1:0\"]");
    }

    #[test]
    fn a_bad_endpoint_names_the_setting() {
        let s = BusSettings::peer(vec!["nonsense".into()], vec![]);
        let e = s.to_config().unwrap_err();
        assert!(
            matches!(
                &e,
                BusError::Setting {
                    key: "connect/endpoints",
                    ..
                }
            ),
            "{e}"
        );
    }
}
