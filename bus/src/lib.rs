//! The zenoh bus as the gateway and the server join it: [`BusSettings`] (mode, the endpoints
//! to connect to and listen on, multicast scouting) becomes a `zenoh::Config` in one place,
//! [`BusSettings::to_config`], and [`BusSettings::open`] opens the session. Errors are
//! [`BusError`]. Transport security ([`Tls`]: mutual TLS on the site CA) and access control
//! ([`access::AccessPolicy`]: who may put, declare and query which keys, by certificate name)
//! are set here too, so that both programs get them from the same settings.
//!
//! Plain TCP is refused unless [`BusSettings::insecure_loopback`] is set, and even then only on
//! 127.0.0.0/8: a trainer holds a person's limb, and anything that reaches its bus can move it.
//!
//! Endpoints are always explicit: multicast scouting is off unless a deployment turns it on,
//! so nothing leaves loopback unless the settings say so.

#![forbid(unsafe_code)]

pub mod access;

use std::fmt;
use std::path::{Path, PathBuf};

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

/// Where a program's zenoh session connects and listens, and how it proves who it is.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct BusSettings {
    pub mode: Mode,
    /// Endpoints to connect to, e.g. `tls/127.0.0.1:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on (none: only outgoing connections).
    pub listen: Vec<String>,
    /// Multicast scouting for peers on the local network.
    pub multicast_scouting: bool,
    /// Mutual TLS from the site's credentials. Without it only plain TCP on loopback is
    /// possible, and only with `insecure_loopback`.
    pub tls: Option<Tls>,
    /// Allow `tcp/` endpoints on 127.0.0.0/8 (development and tests that say so).
    pub insecure_loopback: bool,
    /// Zenoh access control: who may put, declare and query which keys.
    pub access: Option<access::AccessPolicy>,
    /// A zenoh json5 configuration to start from (routers, extra endpoints); the settings
    /// above are applied on top of it.
    pub config_file: Option<PathBuf>,
}

/// The files of a party's TLS identity (see `identity::Credentials`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tls {
    /// The site CA: the only root trusted, for both directions.
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// The largest zenoh message accepted (a trial record with its whole trace fits easily; zenoh's
/// own default is 1 GiB, which a hostile peer could make us buffer).
pub const MAX_MESSAGE_BYTES: usize = 16 * 1024 * 1024;

/// Why the settings do not make a zenoh session.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("invalid zenoh setting {key} = {value}: {reason}")]
    Setting {
        key: &'static str,
        value: String,
        reason: String,
    },
    #[error(
        "endpoint `{0}` is plain TCP: use `tls/` with credentials, or `--insecure-loopback` for a 127.0.0.0/8 address"
    )]
    PlainTcp(String),
    #[error("endpoint `{0}` is TLS but no credentials were given")]
    TlsWithoutCredentials(String),
    #[error("endpoint `{0}`: only `tls/` (and `tcp/` on loopback when insecure) are supported")]
    Protocol(String),
    #[error("zenoh configuration {path}: {reason}")]
    ConfigFile { path: PathBuf, reason: String },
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
            ..Default::default()
        }
    }

    /// The zenoh configuration of these settings (zenoh's defaults for everything else).
    pub fn to_config(&self) -> Result<zenoh::Config, BusError> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| BusError::ConfigFile {
                path: path.clone(),
                reason: e.to_string(),
            })?,
            None => zenoh::Config::default(),
        };
        set(&mut config, "mode", json(&self.mode.as_str()))?;
        set(
            &mut config,
            "scouting/multicast/enabled",
            json(&self.multicast_scouting),
        )?;
        let mut connect = endpoints(&config, "connect/endpoints");
        connect.extend(self.connect.iter().cloned());
        let mut listen = endpoints(&config, "listen/endpoints");
        listen.extend(self.listen.iter().cloned());
        for e in connect.iter().chain(&listen) {
            self.check_endpoint(e)?;
        }
        set(&mut config, "connect/endpoints", json(&connect))?;
        set(&mut config, "listen/endpoints", json(&listen))?;
        set(
            &mut config,
            "transport/link/rx/max_message_size",
            json(&MAX_MESSAGE_BYTES),
        )?;
        if let Some(tls) = &self.tls {
            let path = |p: &PathBuf| json(&p.to_string_lossy());
            // The same certificate and key whichever side opens the link.
            for (key, file) in [
                ("transport/link/tls/root_ca_certificate", &tls.ca),
                ("transport/link/tls/listen_certificate", &tls.cert),
                ("transport/link/tls/listen_private_key", &tls.key),
                ("transport/link/tls/connect_certificate", &tls.cert),
                ("transport/link/tls/connect_private_key", &tls.key),
            ] {
                set(&mut config, key, path(file))?;
            }
            set(&mut config, "transport/link/tls/enable_mtls", json(&true))?;
            set(
                &mut config,
                "transport/link/tls/verify_name_on_connect",
                json(&true),
            )?;
            // A link ends when a certificate expires, so an old device cannot linger.
            set(
                &mut config,
                "transport/link/tls/close_link_on_expiration",
                json(&true),
            )?;
        }
        if let Some(access) = &self.access {
            set(&mut config, "access_control", access.to_json())?;
        }
        Ok(config)
    }

    /// `tls/` needs credentials; `tcp/` needs `insecure_loopback` and a 127.0.0.0/8 address.
    fn check_endpoint(&self, endpoint: &str) -> Result<(), BusError> {
        let (proto, rest) = endpoint.split_once('/').unwrap_or(("", endpoint));
        match proto {
            "tls" if self.tls.is_some() => Ok(()),
            "tls" => Err(BusError::TlsWithoutCredentials(endpoint.to_owned())),
            "tcp" if self.insecure_loopback && is_loopback(rest) => Ok(()),
            "tcp" => Err(BusError::PlainTcp(endpoint.to_owned())),
            _ => Err(BusError::Protocol(endpoint.to_owned())),
        }
    }

    /// Opens a session with [`BusSettings::to_config`].
    pub async fn open(&self) -> Result<zenoh::Session, BusError> {
        zenoh::open(self.to_config()?)
            .await
            .map_err(|e| BusError::Open(e.to_string()))
    }
}

/// A site router's json5 configuration file, for our `router` or the stock `zenohd -c`: the
/// endpoints, mutual TLS on the site CA with the router's certificate, and `policy` (an
/// [`access::AccessPolicy::Router`]). `header` is written as `//` comments above it.
pub fn router_json5(
    header: &str,
    listen: &[String],
    connect: &[String],
    tls: &Tls,
    policy: &access::AccessPolicy,
) -> String {
    let path = |p: &PathBuf| p.to_string_lossy().into_owned();
    let acl: serde_json::Value =
        serde_json::from_str(&policy.to_json()).expect("the policy is JSON");
    let v = serde_json::json!({
        "mode": "router",
        "listen": { "endpoints": listen },
        "connect": { "endpoints": connect },
        // Explicit endpoints only: no multicast scouting on hospital networks.
        "scouting": { "multicast": { "enabled": false } },
        "transport": { "link": {
            "rx": { "max_message_size": MAX_MESSAGE_BYTES },
            "tls": {
                "root_ca_certificate": path(&tls.ca),
                "listen_certificate": path(&tls.cert),
                "listen_private_key": path(&tls.key),
                "connect_certificate": path(&tls.cert),
                "connect_private_key": path(&tls.key),
                "enable_mtls": true,
                "verify_name_on_connect": true,
                "close_link_on_expiration": true,
            },
        } },
        "access_control": acl,
    });
    let mut out = String::new();
    for line in header.lines() {
        out.push_str("// ");
        out.push_str(line);
        out.push('\n');
    }
    out.push_str(&serde_json::to_string_pretty(&v).expect("JSON"));
    out.push('\n');
    out
}

/// A zenoh router's configuration from its json5 file (`server router config` writes one; the
/// stock `zenohd -c` reads the same file), held to the rules every program's session follows:
/// mode `router`, `tls/` endpoints only with the site CA and a certificate configured (mutual),
/// `tcp/` only with `insecure_loopback` on 127.0.0.0/8, access control on and default-deny
/// unless `insecure_loopback`, multicast scouting off, and the bus's message-size limit.
pub fn router_config(path: &Path, insecure_loopback: bool) -> Result<zenoh::Config, BusError> {
    let mut config = zenoh::Config::from_file(path).map_err(|e| BusError::ConfigFile {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let bad = |reason: String| BusError::ConfigFile {
        path: path.to_path_buf(),
        reason,
    };
    let get = |key: &str| config.get_json(key).unwrap_or_default();
    if get("mode") != "\"router\"" {
        return Err(bad(format!("mode is {}, not \"router\"", get("mode"))));
    }
    let has = |key: &str| {
        let v = get(key);
        !v.is_empty() && v != "null"
    };
    let tls = has("transport/link/tls/root_ca_certificate")
        && has("transport/link/tls/listen_certificate")
        && has("transport/link/tls/listen_private_key")
        && get("transport/link/tls/enable_mtls") == "true";
    let checker = BusSettings {
        mode: Mode::Router,
        insecure_loopback,
        // Only whether TLS is configured matters to the endpoint check.
        tls: tls.then(|| Tls {
            ca: PathBuf::new(),
            cert: PathBuf::new(),
            key: PathBuf::new(),
        }),
        ..Default::default()
    };
    let all: Vec<String> = endpoints(&config, "listen/endpoints")
        .into_iter()
        .chain(endpoints(&config, "connect/endpoints"))
        .collect();
    if all.is_empty() {
        return Err(bad("no listen or connect endpoints".into()));
    }
    for e in &all {
        checker.check_endpoint(e)?;
    }
    if !insecure_loopback {
        if get("access_control/enabled") != "true" {
            return Err(bad("access_control is not enabled".into()));
        }
        if get("access_control/default_permission") != "\"deny\"" {
            return Err(bad(
                "access_control's default_permission is not \"deny\"".into()
            ));
        }
    }
    set(&mut config, "scouting/multicast/enabled", json(&false))?;
    set(
        &mut config,
        "transport/link/rx/max_message_size",
        json(&MAX_MESSAGE_BYTES),
    )?;
    Ok(config)
}

/// Opens a router from [`router_config`].
pub async fn open_router(path: &Path, insecure_loopback: bool) -> Result<zenoh::Session, BusError> {
    zenoh::open(router_config(path, insecure_loopback)?)
        .await
        .map_err(|e| BusError::Open(e.to_string()))
}

/// `127.x.y.z:port` (an IPv4 loopback address; names are not resolved here).
fn is_loopback(addr: &str) -> bool {
    let addr = addr.split(['?', '#']).next().unwrap_or(addr);
    addr.parse::<std::net::SocketAddrV4>()
        .is_ok_and(|a| a.ip().is_loopback())
}

fn endpoints(config: &zenoh::Config, key: &str) -> Vec<String> {
    config
        .get_json(key)
        .ok()
        .and_then(|j| serde_json::from_str::<Vec<String>>(&j).ok())
        .unwrap_or_default()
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
        let mut s = BusSettings::peer(
            vec!["tcp/127.0.0.1:7447".into()],
            vec!["tcp/127.0.0.1:0".into()],
        );
        s.insecure_loopback = true;
        let c = s.to_config().unwrap();
        assert_eq!(get(&c, "mode"), "\"peer\"");
        assert_eq!(get(&c, "scouting/multicast/enabled"), "false");
        assert_eq!(get(&c, "connect/endpoints"), "[\"tcp/127.0.0.1:7447\"]");
        assert_eq!(get(&c, "listen/endpoints"), "[\"tcp/127.0.0.1:0\"]");
        assert_eq!(
            get(&c, "transport/link/rx/max_message_size"),
            MAX_MESSAGE_BYTES.to_string()
        );
    }

    #[test]
    fn plain_tcp_needs_the_flag_and_loopback() {
        let s = BusSettings::peer(vec!["tcp/127.0.0.1:7447".into()], vec![]);
        assert!(matches!(s.to_config().unwrap_err(), BusError::PlainTcp(_)));
        let mut s = BusSettings::peer(vec![], vec!["tcp/0.0.0.0:7447".into()]);
        s.insecure_loopback = true;
        assert!(matches!(s.to_config().unwrap_err(), BusError::PlainTcp(_)));
        let mut s = BusSettings::peer(vec!["tcp/10.0.0.1:7447".into()], vec![]);
        s.insecure_loopback = true;
        assert!(matches!(s.to_config().unwrap_err(), BusError::PlainTcp(_)));
        let s = BusSettings::peer(vec!["tls/127.0.0.1:7447".into()], vec![]);
        assert!(matches!(
            s.to_config().unwrap_err(),
            BusError::TlsWithoutCredentials(_)
        ));
        let s = BusSettings::peer(vec!["udp/127.0.0.1:7447".into()], vec![]);
        assert!(matches!(s.to_config().unwrap_err(), BusError::Protocol(_)));
    }

    #[test]
    fn tls_sets_mutual_authentication_on_the_site_ca() {
        let mut s = BusSettings::peer(vec!["tls/127.0.0.1:7447".into()], vec![]);
        s.tls = Some(Tls {
            ca: "/c/ca.pem".into(),
            cert: "/c/cert.pem".into(),
            key: "/c/key.pem".into(),
        });
        let c = s.to_config().unwrap();
        assert_eq!(get(&c, "transport/link/tls/enable_mtls"), "true");
        assert_eq!(
            get(&c, "transport/link/tls/root_ca_certificate"),
            "\"/c/ca.pem\""
        );
        assert_eq!(
            get(&c, "transport/link/tls/connect_private_key"),
            "\"/c/key.pem\""
        );
    }

    #[test]
    fn a_written_router_file_reads_back_and_a_loose_one_is_refused() {
        let dir = tempfile_dir("router");
        let tls = Tls {
            ca: dir.join("ca.pem"),
            cert: dir.join("cert.pem"),
            key: dir.join("key.pem"),
        };
        let policy = access::AccessPolicy::Router {
            site: "demo".into(),
            devices: vec![("demo".into(), "arm-1".into())],
            uplink: None,
        };
        let f = dir.join("router.json5");
        let text = router_json5(
            "a site router\nregenerate after enrolment",
            &["tls/127.0.0.1:7447".into()],
            &[],
            &tls,
            &policy,
        );
        assert!(text.starts_with("// a site router\n// regenerate"));
        std::fs::write(&f, &text).unwrap();
        let c = router_config(&f, false).unwrap();
        assert_eq!(get(&c, "mode"), "\"router\"");
        assert_eq!(get(&c, "access_control/default_permission"), "\"deny\"");
        // Without access control, or on plain TCP, or not a router: refused.
        for loose in [
            text.replace(
                "\"enabled\": true,\n    \"policies\"",
                "\"enabled\": false,\n    \"policies\"",
            ),
            text.replace(
                "\"default_permission\": \"deny\"",
                "\"default_permission\": \"allow\"",
            ),
        ] {
            assert_ne!(loose, text);
            std::fs::write(&f, &loose).unwrap();
            assert!(matches!(
                router_config(&f, false),
                Err(BusError::ConfigFile { .. })
            ));
        }
        std::fs::write(&f, text.replace("tls/127.0.0.1", "tcp/127.0.0.1")).unwrap();
        assert!(matches!(
            router_config(&f, false),
            Err(BusError::PlainTcp(_))
        ));
        std::fs::write(
            &f,
            text.replace("\"mode\": \"router\"", "\"mode\": \"peer\""),
        )
        .unwrap();
        assert!(matches!(
            router_config(&f, false),
            Err(BusError::ConfigFile { .. })
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_deployment_examples_are_routers_the_bus_accepts() {
        let deploy = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh");
        for f in ["site-router.json5", "aggregator-router.json5"] {
            let c = router_config(&deploy.join(f), false).unwrap_or_else(|e| panic!("{f}: {e}"));
            assert_eq!(get(&c, "transport/link/tls/enable_mtls"), "true", "{f}");
        }
    }

    fn tempfile_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("bus-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_config_file_is_the_base_and_is_checked_too() {
        let dir = std::env::temp_dir().join(format!("bus-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("z.json5");
        std::fs::write(&f, "{ connect: { endpoints: [\"tcp/192.168.1.5:7447\"] } }").unwrap();
        let mut s = BusSettings::peer(vec![], vec![]);
        s.config_file = Some(f.clone());
        s.insecure_loopback = true;
        assert!(matches!(s.to_config().unwrap_err(), BusError::PlainTcp(_)));
        std::fs::write(&f, "{ not json5").unwrap();
        assert!(matches!(
            s.to_config().unwrap_err(),
            BusError::ConfigFile { .. }
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
