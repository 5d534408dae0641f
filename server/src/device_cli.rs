//! `server device enroll | revoke | list` and `server router enroll | config`: a site's devices
//! and routers, from the command line; `server backup | restore`: copies of the database.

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
    /// An online, consistent copy of the database, safe while the server runs (`VACUUM
    /// INTO`); checked with `PRAGMA integrity_check` before it is renamed into place.
    Backup {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        /// The copy to write (a new file).
        #[arg(long, visible_alias = "out")]
        to: PathBuf,
    },
    /// The audit log: `verify` recomputes its hash chain.
    #[command(subcommand)]
    Audit(AuditCommand),
    /// Accounts from the command line: `create` makes the first administrator.
    #[command(subcommand)]
    Admin(AdminCommand),
    /// The federation outbox to central: what waits, and what central refused for good.
    #[command(subcommand)]
    Federation(FederationCommand),
    /// Put a backup back as the database, with the server stopped. The database it replaces is
    /// kept under `DATA_DIR/backups/`.
    Restore {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        /// A file `server backup` wrote.
        file: PathBuf,
    },
}

#[derive(Debug, Clone, Subcommand)]
pub enum AuditCommand {
    /// Recompute the audit log's hash chain; fails (exit 1) at the first row that does not fit.
    Verify {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
    },
}

#[derive(Debug, Clone, Subcommand)]
pub enum FederationCommand {
    /// The outbox's depth and the dead letters, newest first, with central's reasons.
    Status {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        /// Dead letters listed, newest first.
        #[arg(long, default_value_t = 50)]
        limit: i64,
        /// The admin endpoint's JSON (`GET /api/v1/federation`, without the delivery counters)
        /// instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Put dead letters back at the end of the outbox, once what central refused is put right:
    /// one by its record id, or `--all`. The running server offers them on its next round.
    Retry {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        /// The record id, as `status` lists it.
        #[arg(long, required_unless_present = "all", conflicts_with = "all")]
        record: Option<String>,
        #[arg(long)]
        all: bool,
    },
}

#[derive(Debug, Clone, Subcommand)]
pub enum AdminCommand {
    /// Create an administrator. The password is read from stdin (one line) when stdin is not
    /// a terminal, else prompted for, without echo, twice.
    Create {
        #[arg(long, env = "NMT_DATA_DIR", default_value = "./data")]
        data_dir: PathBuf,
        #[arg(long)]
        email: String,
        #[arg(long, default_value = "Administrator")]
        name: String,
        /// The administrator's site (created if new).
        #[arg(long, default_value = "main")]
        site: String,
        /// Argon2id memory cost in KiB, as the server's `--argon2-memory-kib`.
        #[arg(long, env = "NMT_ARGON2_MEMORY_KIB", default_value_t = 19 * 1024)]
        argon2_memory_kib: u32,
        #[arg(long, env = "NMT_ARGON2_ITERATIONS", default_value_t = 2)]
        argon2_iterations: u32,
    },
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
        /// Carry the site server's study records to this hub's aggregator router
        /// (`router.HUB`, reached through a `--connect` endpoint), on the site's own federation
        /// key only.
        #[arg(long, requires = "uplink_ca")]
        uplink_hub: Option<String>,
        /// The federation authority's CA certificate (central's `ca.pem`), trusted beside the
        /// site CA for the uplink; written with it into `OUT.trust.pem`.
        #[arg(long, requires = "uplink_hub")]
        uplink_ca: Option<PathBuf>,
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
        ServerCommand::Audit(AuditCommand::Verify { data_dir }) => {
            let db = crate::db::connect(&data_dir).await?;
            let v = crate::db::audit::verify(&db).await?;
            db.close().await;
            if let Some((id, why)) = v.broken {
                bail!(
                    "the audit log is not intact at row {id}: {why} ({} rows verified before it)",
                    v.chained
                );
            }
            println!(
                "audit log intact: {} chained rows verified ({} rows from before the chain)",
                v.chained, v.before_chain
            );
            return Ok(());
        }
        ServerCommand::Federation(c) => return federation(c).await,
        ServerCommand::Admin(AdminCommand::Create {
            data_dir,
            email,
            name,
            site,
            argon2_memory_kib,
            argon2_iterations,
        }) => {
            let params = crate::auth::password::HashParams {
                memory_kib: argon2_memory_kib,
                iterations: argon2_iterations,
            };
            let password = read_new_password()?;
            let db = crate::db::connect(&data_dir).await?;
            let made =
                crate::seed::create_admin(&db, params, &email, &name, &site, &password).await;
            db.close().await;
            let user = made?;
            println!(
                "created administrator {} (id {}) at site {site}",
                user.email, user.id
            );
            return Ok(());
        }
        ServerCommand::Backup { data_dir, to } => {
            let r = crate::db::backup::backup(&data_dir, &to).await?;
            println!(
                "backup {}: {} bytes, schema {}, {} trials, {} users; integrity ok",
                r.path.display(),
                r.bytes,
                r.schema_version,
                r.trials,
                r.users
            );
            return Ok(());
        }
        ServerCommand::Restore { data_dir, file } => {
            let r = crate::db::backup::restore(&data_dir, &file).await?;
            println!(
                "restored {} from {}: schema {}, {} trials, {} users (migrations to this server's \
                 schema run at its next start)",
                r.path.display(),
                file.display(),
                r.schema_version,
                r.trials,
                r.users
            );
            return Ok(());
        }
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
            uplink_hub,
            uplink_ca,
        } => {
            if let Some(h) = &uplink_hub {
                protocol::fed::record_key(h).context("invalid --uplink-hub")?;
            }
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
            // With an uplink the router trusts the federation's authority too (zenoh reads
            // every certificate of the root file).
            let trust = match &uplink_ca {
                None => creds.ca_path(),
                Some(ca) => {
                    let bundle = out.with_extension("trust.pem");
                    let text = format!(
                        "{}\n{}",
                        std::fs::read_to_string(creds.ca_path())
                            .context("failed to read the site CA")?,
                        std::fs::read_to_string(ca)
                            .with_context(|| format!("failed to read {}", ca.display()))?
                    );
                    std::fs::write(&bundle, text)
                        .with_context(|| format!("failed to write {}", bundle.display()))?;
                    std::fs::canonicalize(&bundle)?
                }
            };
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
                    ca: trust.clone(),
                    cert: creds.cert_path(),
                    key: creds.key_path(),
                },
                &bus::access::AccessPolicy::Router {
                    site: site.clone(),
                    devices,
                    uplink: uplink_hub.clone(),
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
                "wrote {}: site {site}'s router, {n} enrolled device(s){}",
                out.display(),
                uplink_hub
                    .as_deref()
                    .map(|h| format!(", uplink to router.{h} for the study records"))
                    .unwrap_or_default()
            );
        }
    }
    Ok(())
}

/// A new password: one line of stdin when it is not a terminal, else prompted for twice with
/// the terminal's echo off.
fn read_new_password() -> anyhow::Result<crate::domain::NewPassword> {
    use std::io::{BufRead as _, IsTerminal as _, Write as _};
    let stdin = std::io::stdin();
    let read_line = || -> anyhow::Result<String> {
        let mut line = String::new();
        stdin.lock().read_line(&mut line)?;
        Ok(line.trim_end_matches(['\r', '\n']).to_owned())
    };
    let raw = if stdin.is_terminal() {
        let echo = |on: bool| {
            let _ = std::process::Command::new("stty")
                .arg(if on { "echo" } else { "-echo" })
                .stdin(std::process::Stdio::inherit())
                .status();
        };
        let ask = |prompt: &str| -> anyhow::Result<String> {
            eprint!("{prompt}");
            std::io::stderr().flush()?;
            echo(false);
            let line = read_line();
            echo(true);
            eprintln!();
            line
        };
        let first = ask("password for the new administrator: ")?;
        if ask("again: ")? != first {
            bail!("the two passwords differ");
        }
        first
    } else {
        read_line()?
    };
    crate::domain::NewPassword::parse(&raw).map_err(|e| anyhow::anyhow!("password: {}", e.0))
}

/// Opens the database of an existing data directory: a mistyped `--data-dir` must not answer
/// from a new, empty database made on the spot.
async fn existing_db(data_dir: &std::path::Path) -> anyhow::Result<sqlx::SqlitePool> {
    let file = data_dir.join(crate::db::DB_FILE);
    if !file.exists() {
        bail!(
            "no database at {} (is --data-dir the server's data directory?)",
            file.display()
        );
    }
    crate::db::connect(data_dir).await
}

async fn federation(c: FederationCommand) -> anyhow::Result<()> {
    match c {
        FederationCommand::Status {
            data_dir,
            limit,
            json,
        } => {
            if !(1..=10_000).contains(&limit) {
                bail!("--limit must be between 1 and 10000, not {limit}");
            }
            let db = existing_db(&data_dir).await?;
            let (depth, dead, letters) = crate::db::fed::status(&db, limit).await?;
            db.close().await;
            if json {
                let view = serde_json::json!({
                    "outbox_depth": depth,
                    "dead_letter_count": dead,
                    "dead_letters": letters.iter().map(|d| serde_json::json!({
                        "record_id": d.record_id,
                        "kind": d.kind,
                        "study_id": d.study_id,
                        "reason": d.reason,
                        "buried_at": crate::clock::ms_to_rfc3339(d.buried_at_ms),
                    })).collect::<Vec<_>>(),
                });
                println!("{}", serde_json::to_string_pretty(&view)?);
                return Ok(());
            }
            println!("{depth} records wait for central; {dead} dead letters");
            for d in &letters {
                println!(
                    "{}  {:<11} study {:<5} {}  {}",
                    d.record_id,
                    d.kind,
                    d.study_id,
                    crate::clock::ms_to_rfc3339(d.buried_at_ms),
                    d.reason
                );
            }
            if dead > i64::try_from(letters.len()).unwrap_or(i64::MAX) {
                println!("(the newest {} shown; --limit shows more)", letters.len());
            }
            Ok(())
        }
        FederationCommand::Retry {
            data_dir,
            record,
            all,
        } => {
            let db = existing_db(&data_dir).await?;
            let r = crate::db::fed::requeue_dead(&db, record.as_deref().filter(|_| !all), None)
                .await
                .context("failed to move the dead letters back")?;
            db.close().await;
            if let Some(id) = &record
                && r.requeued.is_empty()
                && r.superseded.is_empty()
            {
                bail!("no dead letter {id} (`server federation status` lists them)");
            }
            for id in &r.requeued {
                println!("requeued {id}");
            }
            for id in &r.superseded {
                println!("left {id}: the outbox holds a newer record of the same entity");
            }
            println!(
                "{} back in the outbox, {} left as dead letters",
                r.requeued.len(),
                r.superseded.len()
            );
            Ok(())
        }
    }
}
