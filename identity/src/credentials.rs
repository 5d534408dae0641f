//! A credentials directory: everything one party needs to join the site's bus.
//!
//! | file            | what                                                        |
//! |-----------------|-------------------------------------------------------------|
//! | `identity.json` | role, site, device (and trainer) the files are for          |
//! | `ca.pem`        | the site CA's certificate: the only root trusted            |
//! | `cert.pem`      | this party's certificate, issued by the site CA             |
//! | `key.pem`       | its TLS private key (0600)                                  |
//! | `signing.key`   | its Ed25519 key for sealed messages, PKCS#8 PEM (0600)      |
//! | `peer.pub`      | a device's: the server's public signing key (hex)           |

use crate::ca::{Issued, write_private};
use crate::seal::{Signer, public_key_from_hex, public_key_hex};
use crate::{IdentityError, io};
use ed25519_dalek::pkcs8::{DecodePrivateKey, EncodePrivateKey};
use ed25519_dalek::{SigningKey, VerifyingKey};
use protocol::keys::DeviceKey;
use protocol::sealed::{central_name, device_name, router_name, server_name};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Whose credentials these are.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "role", rename_all = "snake_case")]
pub enum Role {
    Device {
        site: String,
        device: String,
        /// `arm` or `ankle`, when enrolment said.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        trainer: Option<String>,
    },
    Server {
        site: String,
    },
    /// A site's zenoh router: it joins links and signs nothing (its `signing.key` is unused).
    Router {
        site: String,
    },
    /// The coordinating centre of the federation `hub`: it seals its acks to the sites.
    Central {
        hub: String,
    },
}

impl Role {
    /// The name in the certificate and on sealed messages.
    pub fn name(&self) -> String {
        match self {
            Role::Device { site, device, .. } => device_name(site, device),
            Role::Server { site } => server_name(site),
            Role::Router { site } => router_name(site),
            Role::Central { hub } => central_name(hub),
        }
    }

    pub fn site(&self) -> &str {
        match self {
            Role::Device { site, .. }
            | Role::Server { site }
            | Role::Router { site }
            | Role::Central { hub: site } => site,
        }
    }
}

pub struct Credentials {
    pub dir: PathBuf,
    pub role: Role,
    signer: Signer,
    /// A device's: the key its server seals acks and commands with.
    pub peer_key: Option<VerifyingKey>,
}

const IDENTITY: &str = "identity.json";
const CA: &str = "ca.pem";
const CERT: &str = "cert.pem";
const KEY: &str = "key.pem";
const SIGNING: &str = "signing.key";
const PEER: &str = "peer.pub";
/// Larger files are not credentials; refuse before reading them.
const MAX_FILE_BYTES: u64 = 64 * 1024;

impl Credentials {
    /// Writes a credentials directory (created if missing; secrets 0600).
    pub fn write(
        dir: &Path,
        role: &Role,
        issued: &Issued,
        ca_pem: &str,
        signing: &Signer,
        peer_key: Option<&VerifyingKey>,
    ) -> Result<(), IdentityError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let put = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).map_err(io(&p))
        };
        let identity = serde_json::to_string_pretty(role).expect("a role serialises");
        put(IDENTITY, &format!("{identity}\n"))?;
        put(CA, ca_pem)?;
        put(CERT, &issued.cert_pem)?;
        write_private(&dir.join(KEY), &issued.key_pem)?;
        let pem = signing
            .signing_key()
            .to_pkcs8_pem(Default::default())
            .map_err(|e| IdentityError::Invalid {
                path: dir.join(SIGNING),
                reason: e.to_string(),
            })?;
        write_private(&dir.join(SIGNING), &pem)?;
        match peer_key {
            Some(k) => put(PEER, &format!("{}\n", public_key_hex(k)))?,
            None => {
                let _ = std::fs::remove_file(dir.join(PEER));
            }
        }
        Ok(())
    }

    /// Reads a credentials directory back, checking that every file is there and well formed.
    pub fn load(dir: &Path) -> Result<Credentials, IdentityError> {
        let identity_path = dir.join(IDENTITY);
        let role: Role =
            serde_json::from_str(&read(&identity_path)?).map_err(|e| IdentityError::Invalid {
                path: identity_path.clone(),
                reason: e.to_string(),
            })?;
        match &role {
            Role::Device { site, device, .. } => {
                DeviceKey::new(site, device)?;
            }
            Role::Server { site } | Role::Router { site } | Role::Central { hub: site } => {
                DeviceKey::new(site, "server")?;
            }
        }
        for name in [CA, CERT, KEY] {
            let p = dir.join(name);
            let text = read(&p)?;
            if !text.contains("-----BEGIN ") {
                return Err(IdentityError::Invalid {
                    path: p,
                    reason: "not a PEM file".into(),
                });
            }
        }
        let signing_path = dir.join(SIGNING);
        let key = SigningKey::from_pkcs8_pem(&read(&signing_path)?).map_err(|e| {
            IdentityError::Invalid {
                path: signing_path.clone(),
                reason: e.to_string(),
            }
        })?;
        let peer_path = dir.join(PEER);
        let peer_key = if peer_path.exists() {
            Some(
                public_key_from_hex(&read(&peer_path)?).ok_or_else(|| IdentityError::Invalid {
                    path: peer_path.clone(),
                    reason: "not a 32-byte Ed25519 public key in hex".into(),
                })?,
            )
        } else {
            None
        };
        Ok(Credentials {
            dir: dir.to_path_buf(),
            signer: Signer::new(role.name(), key),
            role,
            peer_key,
        })
    }

    pub fn ca_path(&self) -> PathBuf {
        self.dir.join(CA)
    }
    pub fn cert_path(&self) -> PathBuf {
        self.dir.join(CERT)
    }
    pub fn key_path(&self) -> PathBuf {
        self.dir.join(KEY)
    }

    pub fn signer(&self) -> &Signer {
        &self.signer
    }
}

fn read(path: &Path) -> Result<String, IdentityError> {
    let meta = std::fs::metadata(path).map_err(io(path))?;
    if meta.len() > MAX_FILE_BYTES {
        return Err(IdentityError::Invalid {
            path: path.to_path_buf(),
            reason: format!("{} bytes is too large for a credential file", meta.len()),
        });
    }
    std::fs::read_to_string(path).map_err(io(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Holder, SiteCa};

    #[test]
    fn a_device_directory_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let ca = SiteCa::open_or_create(&dir.path().join("pki"), "demo").unwrap();
        let issued = ca.issue(&Holder::device("demo", "arm-1").unwrap()).unwrap();
        let role = Role::Device {
            site: "demo".into(),
            device: "arm-1".into(),
            trainer: Some("arm".into()),
        };
        let signer = Signer::generate(role.name());
        let server = Signer::generate("server.demo".into());
        let out = dir.path().join("arm-1");
        Credentials::write(
            &out,
            &role,
            &issued,
            ca.cert_pem(),
            &signer,
            Some(&server.verifying_key()),
        )
        .unwrap();
        let back = Credentials::load(&out).unwrap();
        assert_eq!(back.role, role);
        assert_eq!(back.signer().name(), "demo/arm-1");
        assert_eq!(back.signer().verifying_key(), signer.verifying_key());
        assert_eq!(back.peer_key, Some(server.verifying_key()));
        use std::os::unix::fs::PermissionsExt;
        for secret in [KEY, SIGNING] {
            let mode = std::fs::metadata(out.join(secret))
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(mode & 0o777, 0o600, "{secret}");
        }
    }

    #[test]
    fn a_broken_directory_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let e = Credentials::load(dir.path()).err().unwrap().to_string();
        assert!(e.contains("identity.json"), "{e}");
        std::fs::write(
            dir.path().join(IDENTITY),
            r#"{"role":"device","site":"demo","device":"x/y"}"#,
        )
        .unwrap();
        let e = Credentials::load(dir.path()).err().unwrap().to_string();
        assert!(e.contains("invalid device"), "{e}");
    }
}
