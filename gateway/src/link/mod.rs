//! The zenoh link: liveliness, the `state` and `cmd` queryables, trace and event publishing,
//! and the trial spool. The only gateway module that touches the network; the rt thread never
//! waits on anything here.

use anyhow::Context;
use clap::Args;
use protocol::keys::{DeviceKey, leaf};
use protocol::{ConditionId, DeviceState, SCHEMA_VERSION, TrainerKind};
use std::sync::{Arc, Mutex};
use tokio::signal::unix::{SignalKind, signal};

#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// Site code, the first chunk of this device's key space.
    #[arg(long, env = "NMT_SITE")]
    pub site: String,
    /// Device id, unique within the site.
    #[arg(long, env = "NMT_DEVICE")]
    pub device: String,
    /// Which trainer this is: `ankle` or `arm`.
    #[arg(long, env = "NMT_TRAINER")]
    pub trainer: TrainerKind,
    /// Zenoh endpoint to connect to (the server's listener or a site router).
    #[arg(long, env = "NMT_CONNECT", default_value = "tcp/127.0.0.1:7447")]
    pub connect: String,
    /// The local trial spool (SQLite file).
    #[arg(long, env = "NMT_SPOOL")]
    pub spool: Option<std::path::PathBuf>,
    /// Let the virtual trainee run maneuvers one trial after another.
    #[arg(long)]
    pub autopilot: bool,
}

/// A zenoh peer configuration with explicit endpoints and multicast scouting off, so nothing
/// leaves loopback unless a deployment says so.
pub fn zenoh_config(connect: &[String], listen: &[String]) -> anyhow::Result<zenoh::Config> {
    let mut config = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("invalid zenoh setting {k} = {v}: {e}"))
    };
    set(&mut config, "mode", "\"peer\"".into())?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    set(
        &mut config,
        "connect/endpoints",
        serde_json::to_string(connect)?,
    )?;
    set(&mut config, "listen/endpoints", serde_json::to_string(listen)?)?;
    Ok(config)
}

/// What the async side knows of the device, answered on the `state` queryable.
struct Shared {
    state: DeviceState,
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let key = DeviceKey::new(&args.site, &args.device).context("invalid --site or --device")?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("failed to start the async runtime")?;
    runtime.block_on(run_async(args, key))
}

async fn run_async(args: RunArgs, key: DeviceKey) -> anyhow::Result<()> {
    let default_condition = match args.trainer {
        TrainerKind::Ankle => ConditionId::Clonus,
        TrainerKind::Arm => ConditionId::Healthy,
    };
    let shared = Arc::new(Mutex::new(Shared {
        state: DeviceState {
            v: SCHEMA_VERSION,
            site: key.site.clone(),
            device: key.device.clone(),
            trainer: args.trainer,
            condition: default_condition,
            parameter_set: format!("{}-default", args.trainer),
            jitter_pct: 0.0,
            trial_id: None,
            estopped: false,
            fault: None,
            tick: 0,
        },
    }));

    let config = zenoh_config(std::slice::from_ref(&args.connect), &[])?;
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("failed to open the zenoh session: {e}"))?;
    tracing::info!(device = %key.key(""), connect = %args.connect, "zenoh session open");

    let state_q = session
        .declare_queryable(key.key(leaf::STATE))
        .await
        .map_err(|e| anyhow::anyhow!("failed to declare the state queryable: {e}"))?;
    let shared_q = shared.clone();
    let state_task = tokio::spawn(async move {
        while let Ok(query) = state_q.recv_async().await {
            let bytes = {
                let s = shared_q.lock().expect("state lock poisoned");
                protocol::encode(&s.state)
            };
            if let Err(e) = query.reply(query.key_expr().clone(), bytes).await {
                tracing::warn!("failed to answer a state query: {e}");
            }
        }
    });

    // Declared last, so that whoever sees us alive can already query our state.
    let token = session
        .liveliness()
        .declare_token(key.key(leaf::ALIVE))
        .await
        .map_err(|e| anyhow::anyhow!("failed to declare the liveliness token: {e}"))?;
    tracing::info!("gateway {} is alive", key.key(leaf::ALIVE));

    let mut term = signal(SignalKind::terminate()).context("failed to watch SIGTERM")?;
    let mut int = signal(SignalKind::interrupt()).context("failed to watch SIGINT")?;
    tokio::select! {
        _ = term.recv() => tracing::info!("SIGTERM: shutting down"),
        _ = int.recv() => tracing::info!("SIGINT: shutting down"),
    }
    drop(token);
    state_task.abort();
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("failed to close the zenoh session: {e}"))?;
    Ok(())
}
