//! `central`: the coordinating centre of multi-site studies. It receives the studies'
//! de-identified records from the site servers over zenoh and keeps them in PostgreSQL.
//!
//! ```text
//! central site add --database-url URL --site S --name NAME --server-key HEX
//! central study add --database-url URL --id UUID --code C --title T --sites a,b [--on-withdrawal delete|exclude]
//! central serve --database-url URL --credentials DIR [--zenoh-listen tls/HOST:PORT] [--zenoh-connect …] [--http ADDR] [--public-url URL]
//! central person add --database-url URL --email E --name N --role researcher|admin [--password-file F]
//! central study researcher --database-url URL --study UUID --email E
//! central credentials --pki DIR --hub HUB --out DIR [--hosts name,…]
//! central router credentials --pki DIR --hub HUB --out DIR [--hosts name,…]
//! central router config --credentials DIR --sites a,b --trust-bundle FILE --listen tls/… [--connect …] --out FILE
//! ```
//! Every flag is also an `NMT_CENTRAL_…` environment variable.

use anyhow::Context;
use central::link::{LinkSettings, bus_settings};
use central::{Counters, OnWithdrawal, SiteKeys, Trust, ingest, store};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(
    name = "central",
    about = "The coordinating centre of multi-site studies"
)]
struct Cli {
    /// PostgreSQL, e.g. `postgres://user:password@127.0.0.1:5432/central`.
    #[arg(long, env = "NMT_CENTRAL_DATABASE_URL", global = true)]
    database_url: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Receive the sites' records until stopped.
    Serve {
        /// Central's credentials directory (certificate from the federation's authority).
        #[arg(long, env = "NMT_CENTRAL_CREDENTIALS")]
        credentials: PathBuf,
        #[arg(
            long = "zenoh-connect",
            env = "NMT_CENTRAL_ZENOH_CONNECT",
            value_delimiter = ','
        )]
        connect: Vec<String>,
        #[arg(
            long = "zenoh-listen",
            env = "NMT_CENTRAL_ZENOH_LISTEN",
            value_delimiter = ','
        )]
        listen: Vec<String>,
        /// The CA certificates to trust, one PEM bundle (default: the credentials' CA).
        #[arg(long, env = "NMT_CENTRAL_TRUST_BUNDLE")]
        trust_bundle: Option<PathBuf>,
        /// Allow plain `tcp/` endpoints on 127.0.0.0/8.
        #[arg(long, env = "NMT_CENTRAL_INSECURE_LOOPBACK")]
        insecure_loopback: bool,
        /// Where researchers' HTTP listens (behind the hospital's TLS proxy in production);
        /// port 0 takes a free one, which is printed.
        #[arg(long, env = "NMT_CENTRAL_HTTP", default_value = "127.0.0.1:8090")]
        http: std::net::SocketAddr,
        /// The address researchers reach central by; an `https://` one marks the session
        /// cookie Secure. Default: `http://` and `--http`.
        #[arg(long, env = "NMT_CENTRAL_PUBLIC_URL")]
        public_url: Option<String>,
    },
    /// The study's aggregator router, which joins the sites' links and central.
    Router {
        #[command(subcommand)]
        command: RouterCommand,
    },
    /// Central's own accounts: researchers (who read their studies) and admins (every study).
    Person {
        #[command(subcommand)]
        command: PersonCommand,
    },
    /// Issues central's credentials from the federation's authority (made in `--pki`, key
    /// 0600, on first use): the certificate `central.HUB` and the key central seals acks with.
    Credentials {
        /// The federation authority's directory (keep it off the network).
        #[arg(long)]
        pki: PathBuf,
        /// The federation's id (1–64 of `a-z 0-9 - _`).
        #[arg(long)]
        hub: String,
        #[arg(long)]
        out: PathBuf,
        /// Names and addresses the sites' routers reach central by.
        #[arg(long, value_delimiter = ',')]
        hosts: Vec<String>,
    },
    /// Sites.
    Site {
        #[command(subcommand)]
        command: SiteCommand,
    },
    /// Studies.
    Study {
        #[command(subcommand)]
        command: StudyCommand,
    },
}

#[derive(Debug, Subcommand)]
enum SiteCommand {
    /// Registers a site with its server's public signing key (or replaces the key).
    Add {
        #[arg(long)]
        site: String,
        #[arg(long)]
        name: String,
        /// The site server's Ed25519 public key, hex (64 digits).
        #[arg(long)]
        server_key: String,
    },
    /// Revokes a site: its records are refused from then on (`add` again to restore it).
    Revoke {
        #[arg(long)]
        site: String,
    },
}

#[derive(Debug, Subcommand)]
enum RouterCommand {
    /// Issues the aggregator router's credentials (`router.HUB`) from the federation's
    /// authority.
    Credentials {
        #[arg(long)]
        pki: PathBuf,
        #[arg(long)]
        hub: String,
        #[arg(long)]
        out: PathBuf,
        /// Names and addresses the site routers, site servers and central reach it by.
        #[arg(long, value_delimiter = ',')]
        hosts: Vec<String>,
    },
    /// Writes the aggregator router's json5 (for `router --config` or `zenohd -c`): mutual TLS
    /// with its credentials, and access rules that let each site offer records on its own
    /// federation key only and central answer them. Write it again, and restart the router,
    /// when a site joins.
    Config {
        /// The directory `central router credentials` wrote.
        #[arg(long)]
        credentials: PathBuf,
        /// The participating sites' codes.
        #[arg(long, value_delimiter = ',', required = true)]
        sites: Vec<String>,
        /// One PEM file with every CA the router trusts: the federation's authority and each
        /// site's CA (their servers and routers connect with certificates of their site).
        #[arg(long)]
        trust_bundle: PathBuf,
        #[arg(long, required = true)]
        listen: Vec<String>,
        #[arg(long)]
        connect: Vec<String>,
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Debug, Subcommand)]
enum PersonCommand {
    /// Adds a person. The password is read from `--password-file`, or from
    /// `NMT_CENTRAL_PASSWORD`; never from the command line, where `ps` would show it.
    Add {
        #[arg(long)]
        email: String,
        #[arg(long)]
        name: String,
        #[arg(long, value_parser = ["researcher", "admin"])]
        role: String,
        #[arg(long)]
        password_file: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum StudyCommand {
    /// Registers a study under its global id, with the sites that take part.
    Add {
        #[arg(long)]
        id: uuid::Uuid,
        #[arg(long)]
        code: String,
        #[arg(long)]
        title: String,
        #[arg(long, value_delimiter = ',')]
        sites: Vec<String>,
        /// What a participant's withdrawal does to their records here.
        #[arg(long, default_value = "delete", value_parser = ["delete", "exclude"])]
        on_withdrawal: String,
    },
    /// Lets a person read a study's pooled records.
    Researcher {
        #[arg(long)]
        study: uuid::Uuid,
        #[arg(long)]
        email: String,
    },
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .init();
    let cli = Cli::parse();
    if let Command::Credentials {
        pki,
        hub,
        out,
        hosts,
    } = &cli.command
    {
        return issue_credentials(pki, hub, out, hosts);
    }
    if let Command::Router { command } = &cli.command {
        return router(command);
    }
    let url = cli
        .database_url
        .context("--database-url (or NMT_CENTRAL_DATABASE_URL) is required")?;
    let pool = store::connect(&url).await?;
    let operator = format!("operator:{}", whoami());
    match cli.command {
        Command::Credentials { .. } | Command::Router { .. } => unreachable!("handled above"),
        Command::Site {
            command:
                SiteCommand::Add {
                    site,
                    name,
                    server_key,
                },
        } => {
            protocol::fed::record_key(&site).context("invalid --site")?;
            identity::public_key_from_hex(&server_key)
                .context("--server-key is not an Ed25519 public key in hex")?;
            store::add_site(&pool, &site, &name, &server_key.to_lowercase(), &operator).await?;
            println!("site {site} registered");
        }
        Command::Site {
            command: SiteCommand::Revoke { site },
        } => {
            if !store::revoke_site(&pool, &site, &operator).await? {
                anyhow::bail!("no site {site} is registered");
            }
            println!("site {site} revoked");
        }
        Command::Study {
            command:
                StudyCommand::Add {
                    id,
                    code,
                    title,
                    sites,
                    on_withdrawal,
                },
        } => {
            let w = if on_withdrawal == "exclude" {
                OnWithdrawal::Exclude
            } else {
                OnWithdrawal::Delete
            };
            let sites: Vec<&str> = sites.iter().map(String::as_str).collect();
            store::add_study(&pool, id, &code, &title, w, &sites, &operator).await?;
            println!("study {code} ({id}) registered");
        }
        Command::Person {
            command:
                PersonCommand::Add {
                    email,
                    name,
                    role,
                    password_file,
                },
        } => {
            let role = central::people::Role::parse(&role).context("invalid --role")?;
            let password = match password_file {
                Some(f) => std::fs::read_to_string(&f)
                    .with_context(|| format!("failed to read {}", f.display()))?
                    .trim_end_matches(['\r', '\n'])
                    .to_owned(),
                None => std::env::var("NMT_CENTRAL_PASSWORD")
                    .context("give --password-file, or the password in NMT_CENTRAL_PASSWORD")?,
            };
            if password.len() < 12 || password.len() > 1024 {
                anyhow::bail!("a password is 12 to 1024 bytes");
            }
            let email = email.trim().to_lowercase();
            if !email.contains('@') || email.len() > 254 {
                anyhow::bail!("--email is not an e-mail address");
            }
            let hash = webauth::password::hash(password, central::http::HASH_PARAMS).await?;
            let id = central::people::add(&pool, &email, &name, role, &hash, &operator)
                .await
                .context("failed to add the person (is the e-mail address taken?)")?;
            println!("person {id} ({email}, {}) added", role.as_str());
        }
        Command::Study {
            command: StudyCommand::Researcher { study, email },
        } => {
            if !central::people::add_researcher(&pool, study, &email, &operator).await? {
                anyhow::bail!("no person {email}, or no study {study}");
            }
            println!("{email} reads study {study}");
        }
        Command::Serve {
            credentials,
            connect,
            listen,
            trust_bundle,
            insecure_loopback,
            http,
            public_url,
        } => {
            let creds = identity::Credentials::load(&credentials)
                .context("failed to read central's credentials")?;
            let keys = SiteKeys::default();
            let sites = keys.refresh(&pool).await?;
            // A rotated or revoked site key takes effect on seals at once; a new site needs a
            // restart for its queryable and access rule (see central/README.md).
            keys.spawn_refresh(pool.clone());
            let link = LinkSettings {
                connect,
                listen,
                insecure_loopback,
                trust_bundle,
            };
            let session = bus_settings(&link, &creds, &sites).open().await?;
            let trust = Trust {
                sites: keys,
                signer: creds.signer().clone(),
            };
            let counters = Arc::new(Counters::default());
            let listener = tokio::net::TcpListener::bind(http)
                .await
                .with_context(|| format!("failed to listen on {http}"))?;
            let bound = listener
                .local_addr()
                .context("failed to read the HTTP address")?;
            let public_url = public_url.unwrap_or_else(|| format!("http://{bound}"));
            let web = central::http::HttpState::new(pool.clone(), public_url.clone());
            tracing::info!(sites = sites.len(), "central is receiving study records");
            println!("central: researchers' HTTP at {public_url} (listening on {bound})");
            let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
            let web = tokio::spawn(central::http::serve(listener, web, async move {
                let _ = stop_rx.await;
            }));
            tokio::select! {
                r = ingest::run(session, sites, trust, pool, counters) => r?,
                r = web => r.context("the HTTP task failed")?.context("the HTTP server failed")?,
                _ = shutdown() => tracing::info!("stopping"),
            }
            let _ = stop_tx.send(());
        }
    }
    Ok(())
}

/// The file in central's credentials directory holding its public signing key in hex.
const PUBLIC_KEY_FILE: &str = "central.pub";

fn issue_credentials(
    pki: &std::path::Path,
    hub: &str,
    out: &std::path::Path,
    hosts: &[String],
) -> anyhow::Result<()> {
    use identity::{Credentials, Holder, Role, Signer, SiteCa};
    protocol::fed::record_key(hub).context("invalid --hub")?;
    let ca =
        SiteCa::open_or_create(pki, hub).context("failed to open the federation's authority")?;
    let issued = ca.issue(&Holder::Central {
        hub: hub.to_owned(),
        hosts: hosts.to_vec(),
    })?;
    let role = Role::Central {
        hub: hub.to_owned(),
    };
    let signer = Signer::generate(role.name());
    Credentials::write(out, &role, &issued, ca.cert_pem(), &signer, None)
        .with_context(|| format!("failed to write the credentials to {}", out.display()))?;
    // What each site server is given (`server --central-key FILE`), beside the CA certificate
    // it trusts central's link by (`--central-ca`, the `ca.pem` here).
    let key_hex = identity::public_key_hex(&signer.verifying_key());
    let pub_path = out.join(PUBLIC_KEY_FILE);
    std::fs::write(&pub_path, format!("{key_hex}\n"))
        .with_context(|| format!("failed to write {}", pub_path.display()))?;
    println!(
        "central's credentials ({}) written to {}; its public signing key ({}): {}",
        role.name(),
        out.display(),
        pub_path.display(),
        key_hex
    );
    Ok(())
}

fn router(command: &RouterCommand) -> anyhow::Result<()> {
    use identity::{Credentials, Holder, Role, SiteCa};
    match command {
        RouterCommand::Credentials {
            pki,
            hub,
            out,
            hosts,
        } => {
            protocol::fed::record_key(hub).context("invalid --hub")?;
            let ca = SiteCa::open_or_create(pki, hub)
                .context("failed to open the federation's authority")?;
            let issued = ca.issue(&Holder::Router {
                site: hub.clone(),
                hosts: hosts.clone(),
            })?;
            let role = Role::Router { site: hub.clone() };
            // A router signs nothing; every credentials directory has a key all the same.
            let signer = identity::Signer::generate(role.name());
            Credentials::write(out, &role, &issued, ca.cert_pem(), &signer, None)
                .with_context(|| format!("failed to write the credentials to {}", out.display()))?;
            println!(
                "the aggregator router's credentials ({}) written to {}",
                role.name(),
                out.display()
            );
        }
        RouterCommand::Config {
            credentials,
            sites,
            trust_bundle,
            listen,
            connect,
            out,
        } => {
            let creds = Credentials::load(credentials).with_context(|| {
                format!("cannot use the credentials in {}", credentials.display())
            })?;
            let Role::Router { site: hub } = &creds.role else {
                anyhow::bail!(
                    "{} holds {}'s credentials, not an aggregator router's",
                    credentials.display(),
                    creds.role.name()
                );
            };
            for s in sites {
                protocol::fed::record_key(s).with_context(|| format!("invalid site `{s}`"))?;
            }
            let trust = std::fs::canonicalize(trust_bundle)
                .with_context(|| format!("cannot read {}", trust_bundle.display()))?;
            let text = bus::router_json5(
                &format!(
                    "The aggregator router of hub {hub}, written by `central router config`.\n\
                     Sites {}: each may offer records on its own nmt/fed/v1/SITE/record only;\n\
                     central.{hub} answers them. Nothing else is admitted.\n\
                     Run with `router --config FILE` or the stock `zenohd -c FILE`.",
                    sites.join(", ")
                ),
                listen,
                connect,
                &bus::Tls {
                    ca: trust,
                    cert: creds.cert_path(),
                    key: creds.key_path(),
                },
                &bus::access::AccessPolicy::Aggregator {
                    hub: hub.clone(),
                    sites: sites.clone(),
                },
            );
            // What is written must be what a router accepts: checked beside it, then moved in.
            let draft = out.with_extension("draft.json5");
            std::fs::write(&draft, text)
                .with_context(|| format!("failed to write {}", draft.display()))?;
            if let Err(e) = bus::router_config(&draft, false) {
                let _ = std::fs::remove_file(&draft);
                return Err(e).context("these settings do not make a router");
            }
            std::fs::rename(&draft, out)
                .with_context(|| format!("failed to write {}", out.display()))?;
            println!(
                "wrote {}: the aggregator router of hub {hub}, sites {}",
                out.display(),
                sites.join(", ")
            );
        }
    }
    Ok(())
}

async fn shutdown() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .expect("can listen for SIGTERM");
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
}

fn whoami() -> String {
    std::env::var("USER").unwrap_or_else(|_| "unknown".into())
}
