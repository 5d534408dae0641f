//! The zenoh link: liveliness, the `state` and `cmd` queryables, trace and event publishing,
//! and the trial spool. The only gateway module that touches the network; the rt thread never
//! waits on anything here.

mod deliver;
mod device;
mod frames;
mod spool;

use anyhow::Context;
use clap::Args;
use protocol::keys::{DeviceKey, leaf};
use protocol::{
    CommandEnvelope, CommandReply, ConditionId, DeviceState, SCHEMA_VERSION, TrainerKind,
};
use std::sync::{Arc, Mutex};
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::Notify;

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
    /// Zenoh endpoints to connect to (the server's listener or a site router), comma-separated
    /// or the flag repeated.
    #[arg(
        long,
        env = "NMT_CONNECT",
        default_value = "tls/127.0.0.1:7447",
        value_delimiter = ','
    )]
    pub connect: Vec<String>,
    /// The directory `server device enroll` wrote for this device: its certificate and keys,
    /// the site CA, the server's public key. Needed for `tls/` endpoints and for trials to be
    /// stored.
    #[arg(long, env = "NMT_CREDENTIALS")]
    pub credentials: Option<std::path::PathBuf>,
    /// Allow plain TCP endpoints on 127.0.0.0/8 (development; the server stores no trial
    /// without credentials).
    #[arg(long, env = "NMT_INSECURE_LOOPBACK")]
    pub insecure_loopback: bool,
    /// A zenoh json5 configuration to start from (routers, extra endpoints).
    #[arg(long, env = "NMT_ZENOH_CONFIG")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Zenoh endpoints to listen on, so that other peers (a local tool, a second server) can
    /// connect to this gateway directly. None by default.
    #[arg(long, env = "NMT_LISTEN", value_delimiter = ',')]
    pub listen: Vec<String>,
    /// The local trial spool (SQLite file).
    #[arg(long, env = "NMT_SPOOL")]
    pub spool: Option<std::path::PathBuf>,
    /// The condition the trainer renders from the start (default: clonus on the ankle, healthy
    /// on the arm); the server's select-condition command changes it. `--trials` and
    /// `--autopilot` run this condition's maneuvers.
    #[arg(long, env = "NMT_CONDITION")]
    pub condition: Option<ConditionId>,
    /// Let the virtual trainee run maneuvers one trial after another.
    #[arg(long)]
    pub autopilot: bool,
    /// Run this many scripted trials through the command path (start, maneuver, stop), one
    /// after another, then stay idle. For tests and studies; not with `--autopilot`.
    #[arg(long, conflicts_with = "autopilot")]
    pub trials: Option<u32>,
    /// How the rt loop waits for each deadline: `sleep` (default: nothing spent waiting, the
    /// right choice on a shared machine or without real-time privileges) or `hybrid` (sleep,
    /// then spin the last stretch: p99 lateness of a few µs with SCHED_FIFO on a dedicated
    /// trainer computer; see `gateway bench`).
    #[arg(long, env = "NMT_RT_WAIT", default_value = "sleep")]
    pub wait: crate::rt::WaitStrategy,
    /// Drive a physical trainer described by this hardware file (CAN interface, ESC id,
    /// serial device, ratios, calibration; see deploy/README.md) instead of the simulated one.
    #[arg(long, env = "NMT_PHYSICAL")]
    pub physical: Option<std::path::PathBuf>,
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let key = DeviceKey::new(&args.site, &args.device).context("invalid --site or --device")?;
    // A full disk or a file-size limit must stop trials with a fault, not the process.
    crate::rt::survive_file_size_limit();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("failed to start the async runtime")?;
    runtime.block_on(run_async(args, key))
}

async fn run_async(args: RunArgs, key: DeviceKey) -> anyhow::Result<()> {
    let default_condition = match (args.condition, args.trainer) {
        (Some(c), t) if c.trainer() != t => {
            anyhow::bail!(
                "--condition {c} is for the {} trainer, not the {t}",
                c.trainer()
            )
        }
        (Some(c), _) => c,
        (None, TrainerKind::Ankle) => ConditionId::Clonus,
        (None, TrainerKind::Arm) => ConditionId::Healthy,
    };
    let mut config = crate::rt::RtConfig::simulated(args.trainer, default_condition)
        .context("failed to load the built-in parameter sets")?
        .with_autopilot(args.autopilot);
    config.wait = args.wait;
    let parameter_set = config.params.id().as_str().to_owned();
    let state = Arc::new(Mutex::new(DeviceState {
        v: SCHEMA_VERSION,
        site: key.site.clone(),
        device: key.device.clone(),
        trainer: args.trainer,
        condition: default_condition,
        parameter_set,
        jitter_pct: 0.0,
        trial_id: None,
        estopped: false,
        fault: None,
        tick: 0,
    }));

    let spool_path = args
        .spool
        .clone()
        .unwrap_or_else(|| format!("{}.spool.sqlite", key.device).into());
    let spool = spool::Spool::open(&spool_path).await?;
    let backlog = spool.count().await?;
    if backlog > 0 {
        tracing::info!(backlog, spool = %spool_path.display(), "undelivered trials in the spool; delivering them");
    }

    let credentials = match &args.credentials {
        Some(dir) => Some(
            identity::Credentials::load(dir)
                .with_context(|| format!("cannot use the credentials in {}", dir.display()))?,
        ),
        None => None,
    };
    let mut bus = bus::BusSettings::peer(args.connect.clone(), args.listen.clone());
    bus.insecure_loopback = args.insecure_loopback;
    bus.config_file = args.zenoh_config.clone();
    let mut sealing = None;
    if let Some(c) = &credentials {
        let expected = protocol::sealed::device_name(&key.site, &key.device);
        if c.role.name() != expected {
            tracing::warn!(
                credentials = %c.role.name(),
                running_as = %expected,
                "these credentials are for another device: the server will refuse this gateway's trials"
            );
        }
        bus.tls = Some(bus::Tls {
            ca: c.ca_path(),
            cert: c.cert_path(),
            key: c.key_path(),
        });
        if !args.insecure_loopback {
            // Whoever connects to a listening gateway must be its site's server.
            bus.access = Some(bus::access::AccessPolicy::Device {
                site: key.site.clone(),
                device: key.device.clone(),
            });
        }
        match c.peer_key {
            Some(server_key) => {
                sealing = Some(deliver::Sealing {
                    signer: c.signer().clone(),
                    server_name: protocol::sealed::server_name(c.role.site()),
                    server_key,
                })
            }
            None => anyhow::bail!(
                "{}: no peer.pub (the server's key); enrol the device again",
                c.dir.display()
            ),
        }
    } else {
        tracing::warn!(
            "no --credentials: trials stay in the spool, the server stores only sealed records"
        );
    }
    let session = bus.open().await?;
    tracing::info!(device = %key.key(""), connect = %args.connect.join(","), "zenoh session open");

    let outputs = device::Outputs {
        trace: declare_publisher(&session, key.key(leaf::TRACE), false).await?,
        event: declare_publisher(&session, key.key(leaf::EVENT), true).await?,
        event_signer: sealing.as_ref().map(|s| s.signer.clone()),
    };

    // The state queryable answers from the pump's mirror; it never touches the rt thread.
    let state_q = session
        .declare_queryable(key.key(leaf::STATE))
        .await
        .map_err(|e| anyhow::anyhow!("failed to declare the state queryable: {e}"))?;
    let state_for_q = state.clone();
    let state_key = key.key(leaf::STATE);
    let state_sealing = sealing.clone();
    // The state names a blind test's hidden condition: with credentials only the server's
    // sealed request is answered (in `--insecure-loopback` development anyone on loopback is),
    // and the reply is sealed so the server can tell it came from this device.
    let state_needs_seal = !args.insecure_loopback;
    let state_task = tokio::spawn(async move {
        let mut replays = identity::ReplayGuard::new(COMMAND_WINDOW_MS, 4096);
        while let Ok(query) = state_q.recv_async().await {
            let request = query.payload().map(|p| p.to_bytes().into_owned());
            let nonce = match (&state_sealing, request) {
                (Some(s), Some(b)) => match open_request(&b, &state_key, s, &mut replays) {
                    Ok(n) => Some(n),
                    Err(reason) if state_needs_seal => {
                        tracing::warn!(%reason, "refused a state query");
                        continue;
                    }
                    Err(_) => None,
                },
                (Some(_), None) if state_needs_seal => {
                    tracing::warn!("refused an unsealed state query");
                    continue;
                }
                _ => None,
            };
            let body = {
                let s = state_for_q.lock().unwrap_or_else(|p| p.into_inner());
                protocol::encode(&*s)
            };
            let bytes = match &state_sealing {
                Some(s) => s.seal_reply(&state_key, body, nonce),
                None => body,
            };
            if let Err(e) = query.reply(query.key_expr().clone(), bytes).await {
                tracing::warn!("failed to answer a state query: {e}");
            }
        }
    });

    let (cmd_tx, cmd_rx) = tokio::sync::mpsc::channel::<device::CommandRequest>(16);
    let script_tx = cmd_tx.clone();
    let cmd_q = session
        .declare_queryable(key.key(leaf::CMD))
        .await
        .map_err(|e| anyhow::anyhow!("failed to declare the cmd queryable: {e}"))?;
    let cmd_key = key.key(leaf::CMD);
    let cmd_sealing = sealing.clone();
    let cmd_task = tokio::spawn(async move {
        // Commands move a limb: with credentials only the server's seal is obeyed, each once.
        let mut replays = identity::ReplayGuard::new(COMMAND_WINDOW_MS, 4096);
        while let Ok(query) = cmd_q.recv_async().await {
            let bytes = query.payload().map(|p| p.to_bytes().into_owned());
            let (command, nonce) = match (bytes, &cmd_sealing) {
                (None, _) => (Err("the command has no payload".to_owned()), None),
                (Some(b), Some(s)) => match open_command(&b, &cmd_key, s, &mut replays) {
                    Ok((env, nonce)) => (Ok(env), Some(nonce)),
                    Err(e) => (Err(e), None),
                },
                (Some(b), None) => (
                    protocol::decode::<CommandEnvelope>(&b)
                        .map_err(|e| format!("undecodable command: {e}")),
                    None,
                ),
            };
            let reply = match command {
                Err(reason) => {
                    tracing::warn!(%reason, "refused a command");
                    nack(reason)
                }
                Ok(env) => {
                    let (tx, rx) = tokio::sync::oneshot::channel();
                    let req = device::CommandRequest {
                        command: env.command,
                        reply: tx,
                    };
                    if cmd_tx.send(req).await.is_err() {
                        nack("the gateway is shutting down".into())
                    } else {
                        rx.await
                            .unwrap_or_else(|_| nack("the gateway is shutting down".into()))
                    }
                }
            };
            let body = protocol::encode(&reply);
            let bytes = match &cmd_sealing {
                Some(s) => s.seal_reply(&cmd_key, body, nonce),
                None => body,
            };
            if let Err(e) = query.reply(query.key_expr().clone(), bytes).await {
                tracing::warn!("failed to answer a command: {e}");
            }
        }
    });

    let rt = match &args.physical {
        Some(path) => {
            let file = crate::params::physical::PhysicalFile::load(path)
                .with_context(|| format!("cannot use the hardware file {}", path.display()))?;
            anyhow::ensure!(
                file.trainer == args.trainer,
                "{} describes an {} trainer, not an {}",
                path.display(),
                file.trainer,
                args.trainer
            );
            let trainer = crate::hw::edge::open_physical(&file, config.hw.plant.current_limit_a)?;
            tracing::info!(file = %path.display(), "driving the physical trainer");
            crate::rt::spawn_with(config, Box::new(trainer))
                .context("failed to start the 1 kHz loop on the physical trainer")?
        }
        None => crate::rt::spawn(config).context("failed to start the 1 kHz loop")?,
    };
    let wake = Arc::new(Notify::new());
    let stats = Arc::new(deliver::DeliveryStats::default());
    let delivery_task = tokio::spawn(deliver::run(
        session.clone(),
        sealing,
        key.key(leaf::TRIAL),
        spool.clone(),
        wake.clone(),
        stats.clone(),
        std::time::Duration::from_secs(5),
    ));
    wake.notify_one();

    let pump = device::Pump::new(
        &key.site,
        &key.device,
        args.trainer,
        rt,
        state.clone(),
        spool.clone(),
        wake.clone(),
        cmd_rx,
        outputs,
    );
    let stop = Arc::new(Notify::new());
    let pump_task = tokio::spawn(pump.run(stop.clone()));
    let script_task = args
        .trials
        .map(|n| tokio::spawn(run_script(script_tx, default_condition, n)));

    // Declared last, so that whoever sees us alive can already query our state.
    let token = session
        .liveliness()
        .declare_token(key.key(leaf::ALIVE))
        .await
        .map_err(|e| anyhow::anyhow!("failed to declare the liveliness token: {e}"))?;
    tracing::info!(
        autopilot = args.autopilot,
        "gateway {} is alive",
        key.key("")
    );

    let mut term = signal(SignalKind::terminate()).context("failed to watch SIGTERM")?;
    let mut int = signal(SignalKind::interrupt()).context("failed to watch SIGINT")?;
    tokio::select! {
        _ = term.recv() => tracing::info!("SIGTERM: finishing the trial in progress"),
        _ = int.recv() => tracing::info!("SIGINT: finishing the trial in progress"),
    }
    if let Some(t) = script_task {
        t.abort();
    }
    stop.notify_one();
    let pump = pump_task.await.context("the pump task failed")?;
    cmd_task.abort();
    let report = pump.rt.stop().context("the rt thread failed")?;
    tracing::info!(
        ticks = report.stats.ticks,
        misses = report.stats.deadline_misses,
        late_p99_us = report.stats.late_p99_us,
        trials = pump.trials_finished,
        "1 kHz loop stopped"
    );

    // Give delivery a moment to hand over what is spooled; what is left stays for next time.
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(5);
    while spool.count().await.unwrap_or(0) > 0 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    let left = spool.count().await.unwrap_or(-1);
    delivery_task.abort();
    tracing::info!(
        delivered = stats.delivered.load(std::sync::atomic::Ordering::Relaxed),
        left_in_spool = left,
        "shutting down"
    );
    drop(token);
    state_task.abort();
    spool.close().await;
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("failed to close the zenoh session: {e}"))?;
    Ok(())
}

/// Runs `n` trials through the same command path as the server's commands: start with the
/// trainer's next maneuver, let the virtual trainee perform it, stop, pause.
async fn run_script(
    commands: tokio::sync::mpsc::Sender<device::CommandRequest>,
    condition: ConditionId,
    n: u32,
) {
    use crate::plant::trainee::{ManeuverScript, autopilot_cycle};
    let cycle = autopilot_cycle(condition);
    let send = |command: protocol::Command| {
        let commands = commands.clone();
        async move {
            let (tx, rx) = tokio::sync::oneshot::channel();
            commands
                .send(device::CommandRequest { command, reply: tx })
                .await
                .ok()?;
            rx.await.ok()
        }
    };
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    for i in 0..n {
        let m = cycle[i as usize % cycle.len()];
        let reply = send(protocol::Command::StartTrial {
            trial_id: None,
            maneuver: Some(m.as_str().to_owned()),
        })
        .await;
        match reply {
            Some(r) if r.ok => {}
            other => {
                tracing::warn!(trial = i + 1, reply = ?other, "scripted trial refused; stopping the script");
                return;
            }
        }
        tokio::time::sleep(std::time::Duration::from_secs_f64(m.duration_s())).await;
        let _ = send(protocol::Command::StopTrial).await;
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    }
    tracing::info!(trials = n, "script finished");
}

/// How old (or how far ahead) a command's seal may be: clocks of a site agree within seconds.
const COMMAND_WINDOW_MS: u64 = 30_000;

/// A request sealed by this device's server, fresh and not seen before: its body and nonce.
fn open_sealed(
    bytes: &[u8],
    key: &str,
    sealing: &deliver::Sealing,
    replays: &mut identity::ReplayGuard,
) -> Result<(Vec<u8>, uuid::Uuid), String> {
    let sealed: protocol::Sealed =
        protocol::decode(bytes).map_err(|e| format!("not a sealed request: {e}"))?;
    let body = sealing
        .open_from_server(&sealed, key)
        .map_err(|e| format!("refused: {e}"))?
        .to_vec();
    replays
        .check(&sealed, identity::now_unix_ms())
        .map_err(|e| format!("refused: {e}"))?;
    Ok((body, sealed.nonce))
}

fn open_request(
    bytes: &[u8],
    key: &str,
    sealing: &deliver::Sealing,
    replays: &mut identity::ReplayGuard,
) -> Result<uuid::Uuid, String> {
    open_sealed(bytes, key, sealing, replays).map(|(_, nonce)| nonce)
}

/// A command sealed by this device's server, fresh and not seen before.
fn open_command(
    bytes: &[u8],
    key: &str,
    sealing: &deliver::Sealing,
    replays: &mut identity::ReplayGuard,
) -> Result<(CommandEnvelope, uuid::Uuid), String> {
    let (body, nonce) = open_sealed(bytes, key, sealing, replays)?;
    let env = protocol::decode::<CommandEnvelope>(&body)
        .map_err(|e| format!("undecodable command: {e}"))?;
    Ok((env, nonce))
}

fn nack(reason: String) -> CommandReply {
    CommandReply {
        v: SCHEMA_VERSION,
        ok: false,
        reason: Some(reason),
        trial_id: None,
    }
}

/// Traces are best effort (dropped under congestion rather than delaying newer ones); events
/// are reliable and never dropped.
async fn declare_publisher(
    session: &zenoh::Session,
    key: String,
    reliable: bool,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    use zenoh::qos::{CongestionControl, Priority};
    let builder = session.declare_publisher(key.clone());
    let builder = if reliable {
        builder
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
    } else {
        builder
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::DataHigh)
    };
    builder
        .await
        .map_err(|e| anyhow::anyhow!("failed to declare the publisher on {key}: {e}"))
}

/// `gateway spool ...`: the trials waiting in a spool and the ones the server refused.
#[derive(Debug, Clone, Args)]
pub struct SpoolArgs {
    /// The spool file (`gateway run --spool`).
    #[arg(long, env = "NMT_SPOOL")]
    pub spool: std::path::PathBuf,
    #[command(subcommand)]
    pub action: SpoolAction,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum SpoolAction {
    /// Pending trials and dead letters (refused for good, with the reason).
    List {
        /// JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Put a dead letter (or all of them) back in the queue, e.g. after re-enrolling.
    Retry {
        /// The trial id; all dead letters if absent.
        trial_id: Option<String>,
    },
    /// Write dead letters out as CBOR files (`<trial_id>.cbor`) into a directory.
    Export { out: std::path::PathBuf },
}

pub fn spool_command(args: SpoolArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("failed to start the async runtime")?;
    runtime.block_on(async move {
        anyhow::ensure!(args.spool.exists(), "no spool at {}", args.spool.display());
        let spool = spool::Spool::open(&args.spool).await?;
        match args.action {
            SpoolAction::List { json } => {
                let pending = spool.count().await?;
                let dead = spool.dead_letters().await?;
                if json {
                    println!(
                        "{}",
                        serde_json::json!({ "pending": pending, "dead_letters": dead })
                    );
                } else {
                    println!("{pending} trial(s) waiting for delivery");
                    println!("{} dead letter(s)", dead.len());
                    for d in &dead {
                        println!(
                            "  {}  refused {}  after {} offer(s): {}",
                            d.trial_id, d.refused_at, d.attempts, d.reason
                        );
                    }
                }
            }
            SpoolAction::Retry { trial_id } => {
                let n = spool.retry(trial_id.as_deref()).await?;
                println!("{n} trial(s) back in the queue");
            }
            SpoolAction::Export { out } => {
                std::fs::create_dir_all(&out)
                    .with_context(|| format!("failed to create {}", out.display()))?;
                let dead = spool.dead_letters().await?;
                for d in &dead {
                    let path = out.join(format!("{}.cbor", d.trial_id));
                    std::fs::write(&path, &d.payload)
                        .with_context(|| format!("failed to write {}", path.display()))?;
                }
                println!("{} dead letter(s) written to {}", dead.len(), out.display());
            }
        }
        spool.close().await;
        Ok(())
    })
}
