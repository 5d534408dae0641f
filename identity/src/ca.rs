//! The site certificate authority: an ECDSA P-256 key and a self-signed CA certificate in a
//! directory of the server's data dir, created on first use.

use crate::{IdentityError, io};
use protocol::keys::DeviceKey;
use protocol::sealed::{central_name, device_name, router_name, server_name};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair,
    KeyUsagePurpose, SanType,
};
use std::path::{Path, PathBuf};
use time::{Duration, OffsetDateTime};

/// Whom a certificate is for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Holder {
    /// A trainer's gateway: common name `site/device`.
    Device { site: String, device: String },
    /// A site's server: common name `server.site`, and the names it is reached by.
    Server { site: String, hosts: Vec<String> },
    /// A site's zenoh router: common name `router.site`, and the names it is reached by.
    Router { site: String, hosts: Vec<String> },
    /// The coordinating centre of a federation of sites: common name `central.hub`, issued
    /// by the federation's own authority (a `SiteCa` whose site is the hub's id).
    Central { hub: String, hosts: Vec<String> },
}

impl Holder {
    pub fn device(site: &str, device: &str) -> Result<Self, IdentityError> {
        let k = DeviceKey::new(site, device)?;
        Ok(Holder::Device {
            site: k.site,
            device: k.device,
        })
    }

    /// The certificate's subject common name.
    pub fn common_name(&self) -> String {
        match self {
            Holder::Device { site, device } => device_name(site, device),
            Holder::Server { site, .. } => server_name(site),
            Holder::Router { site, .. } => router_name(site),
            Holder::Central { hub, .. } => central_name(hub),
        }
    }

    pub fn site(&self) -> &str {
        match self {
            Holder::Device { site, .. }
            | Holder::Server { site, .. }
            | Holder::Router { site, .. }
            | Holder::Central { hub: site, .. } => site,
        }
    }
}

/// A freshly issued certificate and its private key, both PEM.
#[derive(Debug, Clone)]
pub struct Issued {
    pub cert_pem: String,
    pub key_pem: String,
}

pub struct SiteCa {
    site: String,
    key: KeyPair,
    /// The certificate as issued certificates name their issuer (same subject, same key).
    issuer: rcgen::Certificate,
    cert_pem: String,
}

const CA_CERT: &str = "ca.pem";
const CA_KEY: &str = "ca.key";
/// A device certificate lasts two years: rotate (enrol again) before then.
const DEVICE_DAYS: i64 = 730;
const CA_DAYS: i64 = 3650;

impl SiteCa {
    /// Loads the site's CA from `dir`, or creates it there (the key with mode 0600).
    pub fn open_or_create(dir: &Path, site: &str) -> Result<SiteCa, IdentityError> {
        DeviceKey::new(site, "ca")?;
        let cert_path = dir.join(CA_CERT);
        let key_path = dir.join(CA_KEY);
        if key_path.exists() {
            let key_pem = std::fs::read_to_string(&key_path).map_err(io(&key_path))?;
            let cert_pem = std::fs::read_to_string(&cert_path).map_err(io(&cert_path))?;
            let key = KeyPair::from_pem(&key_pem).map_err(|e| IdentityError::Invalid {
                path: key_path.clone(),
                reason: e.to_string(),
            })?;
            let issuer = ca_params(site, OffsetDateTime::now_utc()).self_signed(&key)?;
            return Ok(SiteCa {
                site: site.to_owned(),
                key,
                issuer,
                cert_pem,
            });
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let key = KeyPair::generate()?;
        let issuer = ca_params(site, OffsetDateTime::now_utc()).self_signed(&key)?;
        let cert_pem = issuer.pem();
        write_private(&key_path, &key.serialize_pem())?;
        std::fs::write(&cert_path, &cert_pem).map_err(io(&cert_path))?;
        Ok(SiteCa {
            site: site.to_owned(),
            key,
            issuer,
            cert_pem,
        })
    }

    pub fn site(&self) -> &str {
        &self.site
    }

    /// The CA certificate, PEM, as peers trust it.
    pub fn cert_pem(&self) -> &str {
        &self.cert_pem
    }

    /// Issues a certificate (and a new key) for `holder`, who must belong to this site.
    pub fn issue(&self, holder: &Holder) -> Result<Issued, IdentityError> {
        if holder.site() != self.site {
            return Err(IdentityError::Invalid {
                path: PathBuf::from(CA_CERT),
                reason: format!(
                    "this is site {}'s authority; it does not issue for site {}",
                    self.site,
                    holder.site()
                ),
            });
        }
        let key = KeyPair::generate()?;
        let mut params = CertificateParams::new(Vec::<String>::new())?;
        params
            .distinguished_name
            .push(DnType::CommonName, holder.common_name());
        params
            .distinguished_name
            .push(DnType::OrganizationName, format!("nmt site {}", self.site));
        let now = OffsetDateTime::now_utc();
        params.not_before = now - Duration::hours(1);
        params.not_after = now + Duration::days(DEVICE_DAYS);
        params.serial_number = Some(rand::random::<[u8; 16]>().to_vec().into());
        params.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        // Both ends of a zenoh link may listen or connect, so every certificate serves both.
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ClientAuth,
            ExtendedKeyUsagePurpose::ServerAuth,
        ];
        params.use_authority_key_identifier_extension = true;
        let mut sans = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
        if let Holder::Server { hosts, .. }
        | Holder::Router { hosts, .. }
        | Holder::Central { hosts, .. } = holder
        {
            sans.extend(hosts.iter().cloned());
        }
        sans.dedup();
        for host in sans {
            params
                .subject_alt_names
                .push(match host.parse::<std::net::IpAddr>() {
                    Ok(ip) => SanType::IpAddress(ip),
                    Err(_) => SanType::DnsName(host.try_into()?),
                });
        }
        let cert = params.signed_by(&key, &self.issuer, &self.key)?;
        Ok(Issued {
            cert_pem: cert.pem(),
            key_pem: key.serialize_pem(),
        })
    }
}

fn ca_params(site: &str, now: OffsetDateTime) -> CertificateParams {
    let mut params = CertificateParams::default();
    params
        .distinguished_name
        .push(DnType::CommonName, format!("nmt site {site} CA"));
    params
        .distinguished_name
        .push(DnType::OrganizationName, format!("nmt site {site}"));
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    params.not_before = now - Duration::hours(1);
    params.not_after = now + Duration::days(CA_DAYS);
    params
}

/// Writes a secret readable by its owner only (0600 from the moment it exists).
pub(crate) fn write_private(path: &Path, contents: &str) -> Result<(), IdentityError> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .map_err(io(path))?;
    f.write_all(contents.as_bytes()).map_err(io(path))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_authority_is_made_once_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let a = SiteCa::open_or_create(dir.path(), "demo").unwrap();
        let b = SiteCa::open_or_create(dir.path(), "demo").unwrap();
        assert_eq!(a.cert_pem(), b.cert_pem());
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(dir.path().join(CA_KEY))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
        let issued = b.issue(&Holder::device("demo", "arm-1").unwrap()).unwrap();
        assert!(issued.cert_pem.starts_with("-----BEGIN CERTIFICATE-----"));
    }

    #[test]
    fn another_site_is_refused_and_bad_names_too() {
        let dir = tempfile::tempdir().unwrap();
        let ca = SiteCa::open_or_create(dir.path(), "demo").unwrap();
        assert!(
            ca.issue(&Holder::device("other", "arm-1").unwrap())
                .is_err()
        );
        assert!(Holder::device("demo", "Arm 1").is_err());
        assert!(SiteCa::open_or_create(dir.path(), "a/b").is_err());
    }
}
