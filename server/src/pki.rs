//! The site's keys in the data dir, and enrolment.
//!
//! `pki/{site}/ca.pem` and `ca.key` (0600) are the site CA, made at first start;
//! `pki/{site}/server/` holds the server's own credentials (certificate for the zenoh listener,
//! signing key for acks and commands). `server device enroll` issues a device's credentials
//! from the same CA and records its public signing key; `revoke` ends that key.

use anyhow::Context;
use identity::{Credentials, Holder, Role, Signer, SiteCa};
use sqlx::SqlitePool;
use std::path::{Path, PathBuf};

fn site_dir(data_dir: &Path, site: &str) -> PathBuf {
    data_dir.join("pki").join(site)
}

/// The server's credentials for `site`, made (with the CA, if new) when missing. `hosts` are
/// the extra names and addresses devices reach the server by, put in its certificate.
pub(crate) fn ensure_server(
    data_dir: &Path,
    site: &str,
    hosts: &[String],
) -> anyhow::Result<Credentials> {
    let dir = site_dir(data_dir, site);
    let own = dir.join("server");
    if own.join("identity.json").exists() {
        return Credentials::load(&own).context("the server's credentials are damaged");
    }
    let ca = SiteCa::open_or_create(&dir, site).context("failed to create the site CA")?;
    let issued = ca.issue(&Holder::Server {
        site: site.to_owned(),
        hosts: hosts.to_vec(),
    })?;
    let role = Role::Server {
        site: site.to_owned(),
    };
    let signer = Signer::generate(role.name());
    Credentials::write(&own, &role, &issued, ca.cert_pem(), &signer, None)?;
    tracing::info!(site, dir = %dir.display(), "made the site CA and the server's certificate");
    Ok(Credentials::load(&own)?)
}

/// Issues the site router's credentials into `out` (from the site CA, made if new).
pub(crate) fn enroll_router(
    data_dir: &Path,
    site: &str,
    hosts: &[String],
    out: &Path,
) -> anyhow::Result<()> {
    protocol::keys::DeviceKey::new(site, "router").context("invalid --site")?;
    ensure_server(data_dir, site, &[])?;
    let ca = SiteCa::open_or_create(&site_dir(data_dir, site), site)?;
    let issued = ca.issue(&Holder::Router {
        site: site.to_owned(),
        hosts: hosts.to_vec(),
    })?;
    let role = Role::Router {
        site: site.to_owned(),
    };
    // A router signs nothing; the key is there because every credentials directory has one.
    let signer = Signer::generate(role.name());
    Credentials::write(out, &role, &issued, ca.cert_pem(), &signer, None)
        .with_context(|| format!("failed to write the credentials to {}", out.display()))?;
    Ok(())
}

/// Issues `device`'s credentials into `out` and records its key as the current one.
pub(crate) async fn enroll(
    db: &SqlitePool,
    data_dir: &Path,
    site: &str,
    device: &str,
    trainer: Option<protocol::TrainerKind>,
    out: &Path,
) -> anyhow::Result<()> {
    let server = ensure_server(data_dir, site, &[])?;
    let ca = SiteCa::open_or_create(&site_dir(data_dir, site), site)?;
    let holder = Holder::device(site, device)?;
    let issued = ca.issue(&holder)?;
    let role = Role::Device {
        site: site.to_owned(),
        device: device.to_owned(),
        trainer: trainer.map(|t| t.as_str().to_owned()),
    };
    let signer = Signer::generate(role.name());
    Credentials::write(
        out,
        &role,
        &issued,
        ca.cert_pem(),
        &signer,
        Some(&server.signer().verifying_key()),
    )
    .with_context(|| format!("failed to write the credentials to {}", out.display()))?;
    crate::db::enrolments::enroll(
        db,
        site,
        device,
        trainer.map(|t| t.as_str()),
        &identity::public_key_hex(&signer.verifying_key()),
    )
    .await
    .context("failed to record the enrolment")?;
    Ok(())
}

/// Larger files are not a key or a certificate; refused before they are read.
const MAX_TRUST_FILE_BYTES: u64 = 64 * 1024;

fn read_small(path: &Path, what: &str) -> anyhow::Result<String> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("cannot read {what} {}", path.display()))?
        .len();
    if len > MAX_TRUST_FILE_BYTES {
        anyhow::bail!("{what} {} is {len} bytes: too large", path.display());
    }
    std::fs::read_to_string(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

/// Central's public signing key from the file `central credentials` writes (`central.pub`,
/// 64 hex digits).
pub(crate) fn central_key(path: &Path) -> anyhow::Result<ed25519_dalek::VerifyingKey> {
    let text = read_small(path, "central's key")?;
    identity::public_key_from_hex(text.trim()).with_context(|| {
        format!(
            "{} is not an Ed25519 public key in hex (64 digits)",
            path.display()
        )
    })
}

/// `pki/trust.pem`: the site CA and the federation authority's certificate, the CAs the zenoh
/// link trusts when it reaches central directly; written at each start from both files.
pub(crate) fn trust_bundle(
    data_dir: &Path,
    own: &Credentials,
    central_ca: &Path,
) -> anyhow::Result<PathBuf> {
    let site_ca = read_small(&own.ca_path(), "the site CA's certificate")?;
    let hub_ca = read_small(central_ca, "the federation authority's certificate")?;
    if !hub_ca.contains("-----BEGIN CERTIFICATE-----") {
        anyhow::bail!("{} is not a PEM certificate", central_ca.display());
    }
    let path = data_dir.join("pki").join("trust.pem");
    let mut bundle = site_ca;
    if !bundle.ends_with('\n') {
        bundle.push('\n');
    }
    bundle.push_str(&hub_ca);
    std::fs::write(&path, bundle).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}
