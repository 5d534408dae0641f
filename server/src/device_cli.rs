//! `server device enroll | revoke | list` and `server router enroll | config`: a site's devices
//! and routers, from the command line.

use anyhow::{Context, bail};
use clap::Subcommand;
use protocol::TrainerKind;
use std::path::PathBuf;

#[derive(Debug, Clone, Subcommand)]
pub enum ServerCommand {
    /// Enrol, revoke and list the devices that may speak on the site's bus.
    #[command(subcommand)]
    Device(DeviceCommand),
    /// The site's zenoh router: its credentials, and its configuration with the access rules
    /// of the enrolled devices.
    #[command(subcommand)]
    Router(RouterCommand),
}

#[derive(Debug, Clone, Subcommand)]
pub enum RouterCommand {
    /// Issue the site router's credentials (certificate `router.SITE`, its key, the site CA).
    Enroll {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        #[arg(long)]
        site: String,
        /// A name or address gateways and servers reach the router by (repeatable); loopback
        /// is always in the certificate.
        #[arg(long)]
        host: Vec<String>,
        /// Where to write the credentials (a directory).
        #[arg(long)]
        out: PathBuf,
    },
    /// Write the router's json5 (for `router --config` or `zenohd -c`): its endpoints, mutual
    /// TLS with its credentials, and access rules naming every device enrolled now. Run it
    /// again, and restart the router, after enrolling or revoking a device.
    Config {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        #[arg(long)]
        site: String,
        /// The directory `server router enroll` wrote.
        #[arg(long)]
        credentials: PathBuf,
        /// Where the router listens for gateways and the server (repeatable), e.g.
        /// `tls/0.0.0.0:7447`.
        #[arg(long, required = true)]
        listen: Vec<String>,
        /// Where the router connects (repeatable): the site server's listener, or nothing when
        /// the server connects to the router (`server --zenoh-connect`).
        #[arg(long)]
        connect: Vec<String>,
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Debug, Clone, Subcommand)]
pub enum DeviceCommand {
    /// Issue a device's credentials (certificate, keys, the site CA) and record it as enrolled.
    /// Enrolling a device again rotates its keys: the old ones are refused from then on.
    Enroll {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        #[arg(long)]
        site: String,
        /// The device id; repeat the flag to enrol several (each gets `OUT/<device>/`).
        #[arg(long, required = true)]
        device: Vec<String>,
        #[arg(long)]
        trainer: Option<TrainerKind>,
        /// Where to write the credentials (a directory; with several devices, one per device
        /// inside it). Give it to `gateway run --credentials`.
        #[arg(long)]
        out: PathBuf,
    },
    /// End a device's enrolment: its links are refused from the server's next start, and its
    /// records at once.
    Revoke {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        site: String,
        device: String,
        #[arg(long, default_value = "revoked by an operator")]
        reason: String,
    },
    /// Every enrolment, current and past.
    List {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
    },
}

pub async fn run(command: ServerCommand) -> anyhow::Result<()> {
    let command = match command {
        ServerCommand::Device(c) => c,
        ServerCommand::Router(c) => return router(c).await,
    };
    match command {
        DeviceCommand::Enroll {
            data_dir,
            site,
            device,
            trainer,
            out,
        } => {
            let db = crate::db::connect(&data_dir).await?;
            let several = device.len() > 1;
            for d in &device {
                let dir = if several { out.join(d) } else { out.clone() };
                crate::pki::enroll(&db, &data_dir, &site, d, trainer, &dir)
                    .await
                    .with_context(|| format!("failed to enrol {site}/{d}"))?;
                println!("enrolled {site}/{d}: credentials in {}", dir.display());
            }
            db.close().await;
        }
        DeviceCommand::Revoke {
            data_dir,
            site,
            device,
            reason,
        } => {
            let db = crate::db::connect(&data_dir).await?;
            let done = crate::db::enrolments::revoke(&db, &site, &device, &reason).await?;
            db.close().await;
            if !done {
                bail!("{site}/{device} has no current enrolment");
            }
            println!("revoked {site}/{device}: {reason}");
        }
        DeviceCommand::List { data_dir } => {
            let db = crate::db::connect(&data_dir).await?;
            let rows = crate::db::enrolments::list(&db).await?;
            db.close().await;
            println!(
                "{:<12} {:<16} {:<6} {:<10} {:<8} key",
                "site", "device", "kind", "enrolled", "state"
            );
            for r in rows {
                let state = match (&r.revoked_at_ms, &r.revoked_reason) {
                    (None, _) => "current".to_owned(),
                    (Some(_), Some(why)) => format!("revoked ({why})"),
                    (Some(_), None) => "revoked".to_owned(),
                };
                println!(
                    "{:<12} {:<16} {:<6} {:<10} {:<8} {}…",
                    r.site_code,
                    r.device_code,
                    r.trainer.as_deref().unwrap_or("-"),
                    crate::clock::ms_to_rfc3339(r.enrolled_at_ms)
                        .get(..10)
                        .unwrap_or(""),
                    state,
                    &r.signing_key_hex[..16.min(r.signing_key_hex.len())]
                );
            }
        }
    }
    Ok(())
}

async fn router(command: RouterCommand) -> anyhow::Result<()> {
    match command {
        RouterCommand::Enroll {
            data_dir,
            site,
            host,
            out,
        } => {
            crate::pki::enroll_router(&data_dir, &site, &host, &out)
                .with_context(|| format!("failed to enrol site {site}'s router"))?;
            println!(
                "enrolled {}: credentials in {}",
                protocol::sealed::router_name(&site),
                out.display()
            );
        }
        RouterCommand::Config {
            data_dir,
            site,
            credentials,
            listen,
            connect,
            out,
        } => {
            let creds = identity::Credentials::load(&credentials).with_context(|| {
                format!("cannot use the credentials in {}", credentials.display())
            })?;
            if creds.role != (identity::Role::Router { site: site.clone() }) {
                bail!(
                    "{} holds {}'s credentials, not site {site}'s router's",
                    credentials.display(),
                    creds.role.name()
                );
            }
            let db = crate::db::connect(&data_dir).await?;
            let rows = crate::db::enrolments::list(&db).await?;
            db.close().await;
            let devices: Vec<(String, String)> = rows
                .into_iter()
                .filter(|r| r.revoked_at_ms.is_none() && r.site_code == site)
                .map(|r| (r.site_code, r.device_code))
                .collect();
            let n = devices.len();
            let text = bus::router_json5(
                &format!(
                    "Site {site}'s zenoh router, written by `server router config` at {}.\n\
                     Admits {n} enrolled device(s) by certificate name, and server.{site}.\n\
                     Run `server router config` again, and restart the router, after enrolling or\n\
                     revoking a device (between, revocation still holds end to end: the server\n\
                     refuses the revoked device's sealed records).\n\
                     Run with `router --config FILE` or the stock `zenohd -c FILE`.",
                    crate::clock::ms_to_rfc3339(crate::clock::now_ms())
                ),
                &listen,
                &connect,
                &bus::Tls {
                    ca: creds.ca_path(),
                    cert: creds.cert_path(),
                    key: creds.key_path(),
                },
                &bus::access::AccessPolicy::Router {
                    site: site.clone(),
                    devices,
                },
            );
            // What is written must be what a router accepts: checked beside it, then moved in.
            // (zenoh reads a configuration by its extension.)
            let draft = out.with_extension("draft.json5");
            std::fs::write(&draft, text)
                .with_context(|| format!("failed to write {}", draft.display()))?;
            if let Err(e) = bus::router_config(&draft, false) {
                let _ = std::fs::remove_file(&draft);
                return Err(e).context("these settings do not make a router");
            }
            std::fs::rename(&draft, &out)
                .with_context(|| format!("failed to write {}", out.display()))?;
            println!(
                "wrote {}: site {site}'s router, {n} enrolled device(s)",
                out.display()
            );
        }
    }
    Ok(())
}
