//! Builds the application from [`Settings`]: database (migrated), optional demo seed, zenoh
//! peer and its tasks, HTTP listener. `port()` tells where it listens (tests bind port 0), and
//! `run_until_stopped()` serves until SIGINT/SIGTERM or [`Application::stop_handle`] fires,
//! then shuts down cleanly.

use crate::auth::limiter::LoginLimiter;
use crate::auth::password::HashParams;
use crate::link::{self, DeviceLink, DisabledLink, LiveHub, Presence, TrialCounters, ZenohLink};
use crate::settings::Settings;
use crate::state::{AppState, AuthConfig};
use anyhow::Context;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::Notify;

pub struct Application {
    port: u16,
    listener: TcpListener,
    router: axum::Router,
    state: AppState,
    zenoh: Option<link::SessionCell>,
    stop: Arc<Notify>,
    /// Held while the server runs: `server restore` refuses to replace its database.
    _data_dir_lock: crate::db::backup::DataDirLock,
}

/// `--site` as given, else the sites the database knows; at least one.
async fn served_sites(settings: &Settings, db: &sqlx::SqlitePool) -> anyhow::Result<Vec<String>> {
    let mut sites = settings.sites.clone();
    if sites.is_empty() {
        sites = crate::db::enrolments::site_codes(db).await?;
    }
    for s in &sites {
        protocol::keys::DeviceKey::new(s, "server").context("invalid --site")?;
    }
    if sites.is_empty() {
        anyhow::bail!(
            "no site to serve: give --site CODE (or --seed-demo for the demo site), or --no-zenoh"
        );
    }
    Ok(sites)
}

impl Application {
    pub async fn build(settings: Settings) -> anyhow::Result<Self> {
        Self::build_with_link(settings, None).await
    }

    /// Like [`Application::build`], with a device link chosen by the caller (tests pass a
    /// fake gateway); `None` uses zenoh, or no link with `--no-zenoh`.
    pub(crate) async fn build_with_link(
        settings: Settings,
        link: Option<Arc<dyn DeviceLink>>,
    ) -> anyhow::Result<Self> {
        if settings.seed_demo
            && !settings.i_know_this_is_a_demo
            && !settings.listens_only_on_loopback()
        {
            anyhow::bail!(
                "--seed-demo creates users with the password `demo`: it is refused on a server \
                 other machines can reach. Listen on loopback only, or add --i-know-this-is-a-demo"
            );
        }
        std::fs::create_dir_all(&settings.data_dir).with_context(|| {
            format!(
                "failed to create the data directory {}",
                settings.data_dir.display()
            )
        })?;
        let data_dir_lock = crate::db::backup::hold_data_dir(&settings.data_dir).await?;
        let db = crate::db::connect(&settings.data_dir).await?;
        let abandoned = crate::db::datasets::fail_unfinished(&db)
            .await
            .context("failed to close the datasets the last run left unanalysed")?;
        if abandoned > 0 {
            tracing::warn!(
                abandoned,
                "datasets left unanalysed by the last run marked failed"
            );
        }
        let hash_params = HashParams {
            memory_kib: settings.argon2_memory_kib,
            iterations: settings.argon2_iterations,
        };
        if settings.seed_demo {
            crate::seed::seed_demo(&db, hash_params, &settings.demo_site)
                .await
                .context("failed to seed the demo data")?;
        }
        let presence = Presence::default();
        let live = LiveHub::default();
        let trials = Arc::new(TrialCounters::default());
        let device_timeout = Duration::from_millis(settings.device_timeout_ms);

        let central = match (&settings.central_hub, &settings.central_key) {
            (Some(hub), Some(key)) => {
                protocol::fed::record_key(hub).context("invalid --central-hub")?;
                if settings.no_zenoh {
                    anyhow::bail!(
                        "--central-hub delivers over zenoh: it cannot go with --no-zenoh"
                    );
                }
                Some(link::Central {
                    hub: hub.clone(),
                    key: crate::pki::central_key(key).context("invalid --central-key")?,
                })
            }
            _ => None,
        };
        let federation = Arc::new(crate::state::FederationState {
            hub: central.as_ref().map(|c| c.hub.clone()),
            stats: Arc::default(),
        });
        let zenoh = if settings.no_zenoh {
            None
        } else {
            let sites = served_sites(&settings, &db).await?;
            // Central takes a site's records sealed as `server.{site}`, and this server holds
            // one identity, its first site's: the others' records would wait for ever.
            if central.is_some() && sites.len() > 1 {
                anyhow::bail!(
                    "--central-hub delivers one site's study records, sealed as server.{}, but this \
                     server serves {}: give --site with the one site it federates (one server per \
                     federated site)",
                    sites[0],
                    sites.join(", ")
                );
            }
            let scope = link::SiteScope::new(sites.clone());
            let own =
                crate::pki::ensure_server(&settings.data_dir, &sites[0], &settings.zenoh_hosts)?;
            let enrolled = link::Enrolled::default();
            enrolled
                .refresh(&db)
                .await
                .context("failed to read the device enrolments")?;
            enrolled.spawn_refresh(db.clone());
            let trust = link::Trust {
                enrolled: enrolled.clone(),
                signer: Some(own.signer().clone()),
            };
            let bundle = match &settings.central_ca {
                Some(ca) => Some(
                    crate::pki::trust_bundle(&settings.data_dir, &own, ca)
                        .context("invalid --central-ca")?,
                ),
                None => None,
            };
            let bus = link::bus_settings(
                &settings,
                Some(&own),
                &scope,
                &enrolled,
                central
                    .as_ref()
                    .map(|c| (c.hub.as_str(), bundle.as_deref())),
            );
            let tasks = link::Tasks {
                scope: scope.clone(),
                trust: trust.clone(),
                db: db.clone(),
                presence: presence.clone(),
                live: live.clone(),
                trials: trials.clone(),
                device_timeout,
                trial_sync: settings.trial_sync,
            };
            let session = link::start_session(bus, enrolled.clone(), tasks).await?;
            if let Some(c) = central {
                tracing::info!(hub = %c.hub, site = %sites[0], "delivering federated study records to central");
                link::spawn_federation(
                    &session,
                    sites[0].clone(),
                    own.signer().clone(),
                    c,
                    &db,
                    &federation.stats,
                );
            }
            tracing::info!(
                listen = settings.zenoh_listen,
                sites = %sites.join(","),
                devices = enrolled.devices(&scope).len(),
                "zenoh peer open"
            );
            Some((session, trust))
        };
        let link: Arc<dyn DeviceLink> = match (link, &zenoh) {
            (Some(l), _) => l,
            (None, Some((session, trust))) => Arc::new(ZenohLink::new(
                session.clone(),
                device_timeout,
                trust.clone(),
            )),
            (None, None) => Arc::new(DisabledLink),
        };

        let state = AppState {
            db,
            auth: Arc::new(AuthConfig {
                session_ttl: Duration::from_secs(u64::from(settings.session_ttl_hours) * 3600),
                session_idle: Duration::from_secs(u64::from(settings.session_idle_minutes) * 60),
                secure_cookies: settings.secure_cookies,
                hash_params,
            }),
            sessions: Arc::default(),
            limiter: Arc::new(LoginLimiter::new(
                settings.login_max_failures,
                Duration::from_secs(settings.login_window_secs),
            )),
            presence,
            link,
            live,
            datasets: crate::datasets::DatasetLimits {
                zip: crate::datasets::zip_guard::ZipLimits {
                    max_total_bytes: settings.dataset_max_expanded_mib.saturating_mul(1 << 20),
                    ..Default::default()
                },
                time_limit: Duration::from_secs(settings.dataset_time_limit_secs),
            },
            trials,
            http: Arc::new(crate::state::HttpConfig {
                hsts: settings.secure_cookies,
                allowed_origins: settings.allowed_origins.clone(),
                trusted_proxies: settings.trusted_proxies.clone(),
                csp: crate::api::hardening::csp_for(&settings.web_dir),
                export_stall: Duration::from_secs(settings.export_stall_seconds.max(1)),
                origin_refused: Default::default(),
            }),
            federation,
        };
        let router = crate::api::router(state.clone(), &settings.web_dir, settings.max_body_bytes);
        let addr = SocketAddr::new(settings.host, settings.port);
        let listener = TcpListener::bind(addr)
            .await
            .with_context(|| format!("failed to bind {addr}"))?;
        let port = listener
            .local_addr()
            .context("failed to read the bound address")?
            .port();
        Ok(Application {
            port,
            listener,
            router,
            state,
            zenoh: zenoh.map(|(session, _)| session),
            stop: Arc::new(Notify::new()),
            _data_dir_lock: data_dir_lock,
        })
    }

    pub fn port(&self) -> u16 {
        self.port
    }

    #[cfg(feature = "testkit")]
    pub(crate) fn state(&self) -> &AppState {
        &self.state
    }

    /// Notifying this stops the server as a signal would.
    pub fn stop_handle(&self) -> Arc<Notify> {
        self.stop.clone()
    }

    pub async fn run_until_stopped(self) -> anyhow::Result<()> {
        let stop = self.stop.clone();
        let service = self
            .router
            .into_make_service_with_connect_info::<SocketAddr>();
        axum::serve(self.listener, service)
            .with_graceful_shutdown(async move {
                tokio::select! {
                    () = shutdown_signal() => {}
                    () = stop.notified() => {}
                }
                tracing::info!("shutting down");
            })
            .await
            .context("the HTTP server failed")?;
        if let Some(session) = self.zenoh
            && let Err(e) = session.current().close().await
        {
            tracing::warn!(error = %e, "failed to close the zenoh session");
        }
        self.state.db.close().await;
        tracing::info!("stopped");
        Ok(())
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {}
        () = terminate => {}
    }
}
