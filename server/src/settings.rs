//! Typed settings: command-line flags, each also an `NMT_…` environment variable.

use clap::Parser;
use std::net::IpAddr;
use std::path::PathBuf;

#[derive(Debug, Clone, Parser)]
#[command(
    name = "server",
    version,
    about = "The trainer platform's server",
    args_conflicts_with_subcommands = true
)]
pub struct Settings {
    /// Without a subcommand the server runs; `server device ...` manages enrolments.
    #[command(subcommand)]
    pub command: Option<crate::device_cli::ServerCommand>,

    /// HTTP port (0 picks a free one).
    #[arg(long, env = "NMT_PORT", default_value_t = 8080)]
    pub port: u16,

    /// Address the HTTP server binds to.
    #[arg(long, env = "NMT_HOST", default_value = "127.0.0.1")]
    pub host: IpAddr,

    /// Directory of the SQLite database (`nmt.sqlite`), created when missing.
    #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
    pub data_dir: PathBuf,

    /// The web bundle to serve (index.html, js, wasm; `.gz` siblings are served when present).
    #[arg(long, env = "NMT_WEB_DIR", default_value = "web/dist")]
    pub web_dir: PathBuf,

    /// Zenoh endpoint the server's peer listens on; gateways connect here. `tls/` with the
    /// site CA's certificate (made in the data dir at first start); `tcp/` only with
    /// `--insecure-loopback`.
    #[arg(long, env = "NMT_ZENOH_LISTEN", default_value = "tls/127.0.0.1:7447")]
    pub zenoh_listen: String,

    /// The sites this server serves (repeat the flag, or comma separated); it hears only their
    /// devices. Default: the sites in its database (`demo` with `--seed-demo`). The first is
    /// the one whose certificate the zenoh listener presents.
    #[arg(long = "site", env = "NMT_SITES", value_delimiter = ',')]
    pub sites: Vec<String>,

    /// Host names or addresses devices reach the server by, added to its certificate when it
    /// is first made (loopback is always in it).
    #[arg(long = "zenoh-host", env = "NMT_ZENOH_HOSTS", value_delimiter = ',')]
    pub zenoh_hosts: Vec<String>,

    /// Allow plain TCP zenoh endpoints, on 127.0.0.0/8 only (development).
    #[arg(long, env = "NMT_INSECURE_LOOPBACK")]
    pub insecure_loopback: bool,

    /// A zenoh json5 configuration to start from (routers, extra endpoints).
    #[arg(long, env = "NMT_ZENOH_CONFIG")]
    pub zenoh_config: Option<PathBuf>,

    /// Zenoh endpoints to connect to as well (a site router, for instance), comma separated.
    #[arg(long, env = "NMT_ZENOH_CONNECT", value_delimiter = ',')]
    pub zenoh_connect: Vec<String>,

    /// Run without zenoh (no ingest; commands to devices fail). For API-only use and tests.
    #[arg(long, env = "NMT_NO_ZENOH")]
    pub no_zenoh: bool,

    /// Seed the demo site and its four users (password `demo`). Idempotent. Refused unless the
    /// server listens only on loopback (HTTP and zenoh), or `--i-know-this-is-a-demo` is given.
    #[arg(long, env = "NMT_SEED_DEMO")]
    pub seed_demo: bool,

    /// The site code `--seed-demo` seeds (a multi-site demo runs one server per site).
    #[arg(long, env = "NMT_DEMO_SITE", default_value = crate::seed::DEMO_SITE)]
    pub demo_site: String,

    /// Allow `--seed-demo` on a server reachable from other machines (a demo on a network,
    /// with the well-known password `demo`).
    #[arg(long, env = "NMT_I_KNOW_THIS_IS_A_DEMO")]
    pub i_know_this_is_a_demo: bool,

    /// Lifetime of a login session, in hours.
    #[arg(long, env = "NMT_SESSION_TTL_HOURS", default_value_t = 12)]
    pub session_ttl_hours: u32,

    /// A login session unused for this many minutes ends (0: only the absolute lifetime).
    #[arg(long, env = "NMT_SESSION_IDLE_MINUTES", default_value_t = 30)]
    pub session_idle_minutes: u32,

    /// Mark the session cookie `Secure` (set this when serving over HTTPS).
    #[arg(long, env = "NMT_SECURE_COOKIES")]
    pub secure_cookies: bool,

    /// Origins besides this server's own that may open the live WebSocket (e.g.
    /// `https://nmt.hospital.example` when the app is served under another name), comma
    /// separated. A handshake from any other origin is refused.
    #[arg(
        long = "allowed-origin",
        env = "NMT_ALLOWED_ORIGINS",
        value_delimiter = ','
    )]
    pub allowed_origins: Vec<String>,

    /// Reverse proxies (CIDR, comma separated) whose `X-Forwarded-For` names the client the
    /// rate limiters key on. Off by default: the socket's peer address is the client.
    #[arg(
        long = "trusted-proxy",
        env = "NMT_TRUSTED_PROXIES",
        value_delimiter = ','
    )]
    pub trusted_proxies: Vec<crate::domain::Cidr>,

    /// How a trial's commit is made durable before its ack: `full` fsyncs the WAL first, so a
    /// power cut cannot lose a trial the gateway has deleted; `normal` (the rest of the
    /// database's setting) only to measure what `full` costs.
    #[arg(long, env = "NMT_TRIAL_SYNC", default_value_t = crate::db::trials::TrialSync::Full)]
    pub trial_sync: crate::db::trials::TrialSync,

    /// An export whose query sends nothing for this many seconds is cut off (the client sees
    /// an aborted transfer) and its pool connection returned.
    #[arg(long, env = "NMT_EXPORT_STALL_SECONDS", default_value_t = 60)]
    pub export_stall_seconds: u64,

    /// Failed logins allowed per e-mail address and per client address within the window.
    #[arg(long, env = "NMT_LOGIN_MAX_FAILURES", default_value_t = 5)]
    pub login_max_failures: u32,

    /// The login rate-limit window, in seconds.
    #[arg(long, env = "NMT_LOGIN_WINDOW_SECS", default_value_t = 300)]
    pub login_window_secs: u64,

    /// Argon2id memory cost in KiB (19 MiB is OWASP's minimum; tests use less).
    #[arg(long, env = "NMT_ARGON2_MEMORY_KIB", default_value_t = 19 * 1024)]
    pub argon2_memory_kib: u32,

    /// Argon2id iterations.
    #[arg(long, env = "NMT_ARGON2_ITERATIONS", default_value_t = 2)]
    pub argon2_iterations: u32,

    /// Largest request body accepted, in bytes.
    #[arg(long, env = "NMT_MAX_BODY_BYTES", default_value_t = 1024 * 1024)]
    pub max_body_bytes: usize,

    /// Time a device gets to answer a command or a state query, in milliseconds.
    #[arg(long, env = "NMT_DEVICE_TIMEOUT_MS", default_value_t = 3000)]
    pub device_timeout_ms: u64,

    /// Largest total a dataset upload's zip may expand to, in MiB (the zip itself is at most
    /// 256 MiB; each file at most 256 MiB; the ratio at most 100:1).
    #[arg(long, env = "NMT_DATASET_MAX_EXPANDED_MIB", default_value_t = 2048)]
    pub dataset_max_expanded_mib: u64,

    /// How long one dataset's analysis may run, in seconds, before it is stopped and failed.
    #[arg(long, env = "NMT_DATASET_TIME_LIMIT_SECS", default_value_t = 600)]
    pub dataset_time_limit_secs: u64,

    /// The coordinating centre's hub id: federated studies' records are offered to central
    /// (`central.{hub}`) on `nmt/fed/v1/{site}/record`. Needs `--central-key`; reach central
    /// through `--zenoh-connect` (central's endpoint, or the site router's uplink).
    #[arg(long, env = "NMT_CENTRAL_HUB", requires = "central_key")]
    pub central_hub: Option<String>,

    /// Central's public signing key, the file `central credentials` writes (`central.pub`:
    /// 64 hex digits). Only acks sealed under it take a record out of the outbox.
    #[arg(long, env = "NMT_CENTRAL_KEY", requires = "central_hub")]
    pub central_key: Option<PathBuf>,

    /// The federation authority's certificate (`ca.pem` of central's credentials), trusted on
    /// the zenoh link beside the site CA, for a direct link to central.
    #[arg(long, env = "NMT_CENTRAL_CA", requires = "central_hub")]
    pub central_ca: Option<PathBuf>,
}

impl Settings {
    /// Whether every listener is on loopback: the HTTP host, and the zenoh endpoint unless
    /// zenoh is off.
    pub fn listens_only_on_loopback(&self) -> bool {
        let zenoh_loopback = || {
            let addr = self
                .zenoh_listen
                .split_once('/')
                .map_or(self.zenoh_listen.as_str(), |(_, a)| a);
            let host = addr
                .rsplit_once(':')
                .map_or(addr, |(h, _)| h)
                .trim_matches(['[', ']']);
            host == "localhost" || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
        };
        self.host.is_loopback() && (self.no_zenoh || zenoh_loopback())
    }

    /// Defaults as if no flag was given (no environment either): the base for tests.
    pub fn defaults() -> Self {
        Settings::parse_from_defaults()
    }

    /// A self-contained demo server for tests and benchmarks: port 0, data and web dirs under
    /// `root`, no zenoh, the demo site seeded, password hashing cheap enough for tests.
    #[cfg(feature = "testkit")]
    pub fn demo_under(root: &std::path::Path) -> Self {
        let mut s = Settings::defaults();
        s.port = 0;
        s.data_dir = root.join("data");
        s.web_dir = root.join("web");
        s.no_zenoh = true;
        s.seed_demo = true;
        s.argon2_memory_kib = 64;
        s.argon2_iterations = 1;
        s
    }

    fn parse_from_defaults() -> Self {
        Settings {
            command: None,
            port: 8080,
            host: IpAddr::from([127, 0, 0, 1]),
            data_dir: PathBuf::from("./data"),
            web_dir: PathBuf::from("web/dist"),
            zenoh_listen: "tls/127.0.0.1:7447".into(),
            sites: Vec::new(),
            zenoh_hosts: Vec::new(),
            insecure_loopback: false,
            zenoh_config: None,
            zenoh_connect: Vec::new(),
            no_zenoh: false,
            seed_demo: false,
            demo_site: crate::seed::DEMO_SITE.into(),
            i_know_this_is_a_demo: false,
            session_ttl_hours: 12,
            session_idle_minutes: 30,
            secure_cookies: false,
            allowed_origins: Vec::new(),
            trusted_proxies: Vec::new(),
            export_stall_seconds: 60,
            trial_sync: crate::db::trials::TrialSync::Full,
            login_max_failures: 5,
            login_window_secs: 300,
            argon2_memory_kib: 19 * 1024,
            argon2_iterations: 2,
            max_body_bytes: 1024 * 1024,
            device_timeout_ms: 3000,
            dataset_max_expanded_mib: 2048,
            dataset_time_limit_secs: 600,
            central_hub: None,
            central_key: None,
            central_ca: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_the_command_line_defaults() {
        let parsed = Settings::try_parse_from(["server"]).unwrap();
        let d = Settings::defaults();
        // Environment variables may be set where tests run; compare what they cannot change.
        if std::env::vars().all(|(k, _)| !k.starts_with("NMT_")) {
            assert_eq!(format!("{parsed:?}"), format!("{d:?}"));
        }
        let p = Settings::try_parse_from(["server", "--port", "9000", "--seed-demo"]).unwrap();
        assert_eq!(p.port, 9000);
        assert!(p.seed_demo);
    }

    #[test]
    fn loopback_only_means_every_listener() {
        let parse =
            |args: &[&str]| Settings::try_parse_from([&["server"][..], args].concat()).unwrap();
        assert!(parse(&[]).listens_only_on_loopback());
        assert!(parse(&["--zenoh-listen", "tls/[::1]:7447"]).listens_only_on_loopback());
        assert!(!parse(&["--host", "0.0.0.0"]).listens_only_on_loopback());
        assert!(!parse(&["--zenoh-listen", "tls/0.0.0.0:7447"]).listens_only_on_loopback());
        assert!(!parse(&["--zenoh-listen", "tls/10.1.2.3:7447"]).listens_only_on_loopback());
        assert!(
            parse(&["--zenoh-listen", "tls/0.0.0.0:7447", "--no-zenoh"]).listens_only_on_loopback()
        );
    }

    #[test]
    fn trials_are_acked_after_a_durable_commit_unless_told_otherwise() {
        use crate::db::trials::TrialSync;
        let parse = |args: &[&str]| Settings::try_parse_from([&["server"][..], args].concat());
        if std::env::var_os("NMT_TRIAL_SYNC").is_none() {
            assert_eq!(parse(&[]).unwrap().trial_sync, TrialSync::Full);
        }
        let normal = parse(&["--trial-sync", "normal"]).unwrap();
        assert_eq!(normal.trial_sync, TrialSync::Normal);
        let err = parse(&["--trial-sync", "off"]).unwrap_err().to_string();
        assert!(err.contains("full or normal"), "{err}");
    }
}
