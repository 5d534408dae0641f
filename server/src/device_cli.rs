//! `server device enroll | revoke | list`: a site's devices, from the command line.

use anyhow::{Context, bail};
use clap::Subcommand;
use protocol::TrainerKind;
use std::path::PathBuf;

#[derive(Debug, Clone, Subcommand)]
pub enum ServerCommand {
    /// Enrol, revoke and list the devices that may speak on the site's bus.
    #[command(subcommand)]
    Device(DeviceCommand),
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
    let ServerCommand::Device(command) = command;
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
