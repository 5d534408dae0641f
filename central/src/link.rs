//! Central's zenoh session: mutual TLS with its own credentials (issued by the federation's
//! authority), and an access policy that lets each registered site's server, or the site's
//! router, offer records on that site's own key only (`bus::access::AccessPolicy::Central`).

use bus::access::AccessPolicy;
use bus::{BusSettings, Tls};
use identity::Credentials;

/// Where central's session connects and listens.
#[derive(Debug, Clone, Default)]
pub struct LinkSettings {
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    /// Allow `tcp/` on 127.0.0.0/8 (tests and development that say so).
    pub insecure_loopback: bool,
    /// A bundle of the CA certificates central trusts (the federation's, and for sites that
    /// connect directly, theirs); the credentials' own CA when unset.
    pub trust_bundle: Option<std::path::PathBuf>,
}

/// The bus settings of central's session for `sites`.
pub fn bus_settings(link: &LinkSettings, creds: &Credentials, sites: &[String]) -> BusSettings {
    let mut s = BusSettings::peer(link.connect.clone(), link.listen.clone());
    // Behind a study's aggregator router (connect, no listener) central is the router's
    // client: every site's offers then come through the router, which routes between a peer
    // and a client without relying on peers meeting (sites' and central's certificates come
    // from different authorities, so they never could).
    if link.listen.is_empty() && !link.connect.is_empty() {
        s.mode = bus::Mode::Client;
    }
    s.insecure_loopback = link.insecure_loopback;
    s.tls = Some(Tls {
        ca: link.trust_bundle.clone().unwrap_or_else(|| creds.ca_path()),
        cert: creds.cert_path(),
        key: creds.key_path(),
    });
    let hub = match &creds.role {
        identity::Role::Central { hub } => hub.clone(),
        // Credentials of another role do not make a central; the TLS name check refuses them
        // anyway, and an empty hub admits no aggregator.
        _ => String::new(),
    };
    s.access = Some(AccessPolicy::Central {
        hub,
        sites: sites.to_vec(),
    });
    s
}
