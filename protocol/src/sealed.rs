//! Sealed messages: a CBOR body signed end to end by its sender's enrolled Ed25519 key.
//!
//! The link (mutual TLS and zenoh access control) decides who may connect and on which keys.
//! Routers sit between a device and its server once sites are linked, and the server never sees
//! the device's certificate, so trial records, events, state replies, commands, command replies
//! and acks also carry a [`Sealed`] envelope the receiver checks against the enrolled key before
//! acting (the `identity` crate signs and verifies; this is only the wire shape).
//!
//! What is signed ([`signed_bytes`]) binds the body to the zenoh key it travels on, to the signer
//! and to the moment and nonce of sealing, so a record cannot be replayed on another device's
//! key, and a command cannot be replayed later.

use serde::{Deserialize, Serialize};
use uuid::Uuid;

/// A signed body. `body` is the CBOR of the message (a `TrialRecord`, a `CommandEnvelope`...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sealed {
    pub v: u32,
    /// Who signed: a device's certificate name `site/device`, or `server.site` for a site's server.
    pub signer: String,
    /// When it was sealed, ms since the Unix epoch (sender's clock).
    pub at_unix_ms: u64,
    /// Unique per sealing; a reply carries the nonce of the request it answers.
    pub nonce: Uuid,
    #[serde(with = "serde_bytes")]
    pub body: Vec<u8>,
    /// Ed25519 signature (64 bytes) over [`signed_bytes`].
    #[serde(with = "serde_bytes")]
    pub sig: Vec<u8>,
}

/// Domain separation: these bytes are never a valid signature of anything else.
const DOMAIN: &[u8] = b"nmt/v1 sealed\0";

/// The bytes the signature covers: domain, key expression, signer, time, nonce, body, each
/// length-prefixed so that no two different tuples give the same bytes.
pub fn signed_bytes(
    key_expr: &str,
    signer: &str,
    at_unix_ms: u64,
    nonce: Uuid,
    body: &[u8],
) -> Vec<u8> {
    let mut out =
        Vec::with_capacity(DOMAIN.len() + key_expr.len() + signer.len() + body.len() + 48);
    out.extend_from_slice(DOMAIN);
    for part in [key_expr.as_bytes(), signer.as_bytes()] {
        out.extend_from_slice(&(part.len() as u64).to_le_bytes());
        out.extend_from_slice(part);
    }
    out.extend_from_slice(&at_unix_ms.to_le_bytes());
    out.extend_from_slice(nonce.as_bytes());
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
    out
}

/// The certificate common name, and signer name, of a device.
pub fn device_name(site: &str, device: &str) -> String {
    format!("{site}/{device}")
}

/// The certificate common name, and signer name, of a site's server. A `.` never appears in a
/// site or device id, so this cannot be any device's name.
pub fn server_name(site: &str) -> String {
    format!("server.{site}")
}

/// The certificate common name of a site's zenoh router, which carries the site's traffic
/// but signs nothing: end to end, a router is trusted with no message.
pub fn router_name(site: &str) -> String {
    format!("router.{site}")
}

/// The certificate common name, and signer name, of the coordinating centre of the federation
/// `hub` (`central` receives the sites' study records and seals its acks under this name).
pub fn central_name(hub: &str) -> String {
    format!("central.{hub}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_signed_bytes_separate_their_parts() {
        let n = Uuid::nil();
        let a = signed_bytes("k/ab", "c", 1, n, b"x");
        let b = signed_bytes("k/a", "bc", 1, n, b"x");
        assert_ne!(a, b);
        assert_ne!(
            signed_bytes("k", "s", 1, n, b"x"),
            signed_bytes("k", "s", 2, n, b"x")
        );
    }

    #[test]
    fn names_of_servers_and_devices_never_collide() {
        assert_eq!(device_name("demo", "arm-1"), "demo/arm-1");
        assert_eq!(server_name("demo"), "server.demo");
        assert!(!server_name("demo").contains('/'));
    }
}
