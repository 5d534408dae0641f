//! Who a trainer or a server is, and how the other side can tell.
//!
//! - [`SiteCa`]: the site's certificate authority, kept in the server's data dir (created at
//!   first start, private key mode 0600), which issues device and server certificates;
//! - [`Credentials`]: what `server device enroll` writes for a device (and the server keeps for
//!   itself): certificate, TLS key, CA certificate, Ed25519 signing key, and the peer's public
//!   signing key, each a file in one directory, read back with [`Credentials::load`];
//! - [`Signer`] and [`open`]: the end-to-end seal of `protocol::Sealed` messages.
//!
//! Certificates name their holder in the subject's common name: `site/device` for a device,
//! `server.site` for a site's server (`protocol::sealed::{device_name, server_name}`); zenoh's
//! access control matches those names, and the same names sign sealed messages.

#![forbid(unsafe_code)]

mod ca;
mod credentials;
mod seal;

pub use ca::{Holder, Issued, SiteCa};
pub use credentials::{Credentials, Role};
pub use seal::{
    Keyring, ReplayGuard, SealError, Signer, now_unix_ms, open, public_key_from_hex, public_key_hex,
};

/// Why an identity operation failed.
#[derive(Debug, thiserror::Error)]
pub enum IdentityError {
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Invalid {
        path: std::path::PathBuf,
        reason: String,
    },
    #[error("certificate: {0}")]
    Certificate(#[from] rcgen::Error),
    #[error("invalid name: {0}")]
    Name(#[from] protocol::keys::KeyError),
}

pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> IdentityError + '_ {
    move |source| IdentityError::Io {
        path: path.to_path_buf(),
        source,
    }
}
