//! `gateway` — runs one trainer: the 1 kHz haptic loop, its safety supervisor, and the zenoh
//! link to the server.
//!
//! Run `cargo run -p gateway --release -- --help` for the subcommands (`run`, `simulate`,
//! `ablation`, `benchtop`, `bench`, `calibrate`, `virtual-trainer`); `../shared/contract.md`
//! documents them.

use anyhow::Context;
use clap::{Args, Parser, Subcommand, ValueEnum};
use gateway::control::ControllerKind;
use gateway::sim;
use protocol::Maneuver;
use protocol::{ConditionId, TrainerKind};
use std::io::Write;

#[derive(Parser)]
#[command(
    name = "gateway",
    version,
    about = "Trainer gateway: 1 kHz haptic loop + zenoh link"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a gateway on a (simulated) trainer, publishing over zenoh.
    Run(gateway::link::RunArgs),
    /// The trial spool: what waits for delivery, and the dead letters the server refused.
    Spool(gateway::link::SpoolArgs),
    /// Run one trial of the rt code path on the simulated trainer, faster than real time.
    Simulate(SimulateArgs),
    /// The seed's table 4.4 controller ablation on the simulated arm.
    Ablation(AblationArgs),
    /// The seed's benchtop results (chirp, torque estimation, DTR tracking and lag, no-tap,
    /// percent error) reproduced on the simulated trainers, each beside the seed's figure.
    Benchtop(BenchtopArgs),
    /// The real 1 kHz loop on this machine: compute time, wake-up lateness, deadline misses.
    Bench(BenchArgs),
    /// Zero the encoders, FSRs and load cell of a physical trainer at rest (and check the
    /// spring constant against a known load); writes the offsets into its hardware file.
    Calibrate(CalibrateArgs),
    /// A virtual C620 and sensor board around a simulated trainer, speaking the real wire
    /// protocols; prints the hardware file for `gateway run --physical`.
    VirtualTrainer(VirtualTrainerArgs),
}

#[derive(Args)]
struct CalibrateArgs {
    /// The trainer's hardware file (read, then rewritten with the new offsets).
    #[arg(long)]
    physical: std::path::PathBuf,
    /// How long each measurement averages, seconds.
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
    /// Check the spring constant: a known torque applied at the joint, motor side locked.
    #[arg(long)]
    known_load_nm: Option<f64>,
    /// Seconds given to apply the known load.
    #[arg(long, default_value_t = 5.0)]
    load_wait_seconds: f64,
    /// Largest deviation of the measured spring constant from the hardware set's, percent.
    #[arg(long, default_value_t = 10.0)]
    tolerance_pct: f64,
}

#[derive(Args)]
struct VirtualTrainerArgs {
    #[arg(long)]
    trainer: TrainerKind,
    /// Where the sockets go (default: a new directory under the temporary directory).
    #[arg(long)]
    dir: Option<std::path::PathBuf>,
    /// Also write the hardware file here.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Step the plant once per command frame and answer at once, in lockstep with the loop
    /// (to compare a run with the simulated trainer's tick for tick), instead of running on
    /// the devices' own 1 kHz clock as the hardware does.
    #[arg(long)]
    lockstep: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Json,
    Csv,
    Table,
}

#[derive(Args)]
struct SimulateArgs {
    #[arg(long)]
    trainer: TrainerKind,
    #[arg(long)]
    condition: ConditionId,
    #[arg(long)]
    maneuver: Maneuver,
    /// The controller; defaults to the one a running gateway uses on this trainer (the
    /// research's: `fb-ff` on the ankle, `fb-ff-dob-hg` on the arm).
    #[arg(long)]
    controller: Option<ControllerKind>,
    /// Length of the run; defaults to the maneuver's own length.
    #[arg(long)]
    seconds: Option<f64>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Per-trial random variation of the model parameters, percent.
    #[arg(long, default_value_t = 0.0)]
    jitter: f64,
    /// A behaviour parameter set: a built-in name (`ankle-day1`, `arm-default@1`) or a file.
    #[arg(long)]
    params: Option<String>,
    /// A hardware set file (plant, trainee, controller gains, safety) instead of the built-in.
    #[arg(long)]
    hardware: Option<std::path::PathBuf>,
    /// Switch the plant's friction, backlash, quantisation and noise off (diagnosis only).
    #[arg(long)]
    ideal: bool,
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

#[derive(Args)]
struct AblationArgs {
    #[arg(long, default_value_t = 3)]
    trials: u32,
    /// An arm hardware set file instead of the built-in `sim-arm`.
    #[arg(long)]
    hardware: Option<std::path::PathBuf>,
    /// An arm behaviour parameter set (a built-in name or a file) instead of `arm-default`.
    #[arg(long)]
    params: Option<String>,
    /// Switch the plant's friction, backlash, quantisation and noise off (diagnosis only)
    #[arg(long)]
    ideal: bool,
    #[arg(long, value_enum, default_value = "table")]
    format: Format,
}

#[derive(Args)]
struct BenchtopArgs {
    #[arg(long, value_enum, default_value = "table")]
    format: Format,
}

#[derive(Args)]
struct BenchArgs {
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    #[arg(long, default_value = "arm")]
    trainer: TrainerKind,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Do not try SCHED_FIFO / mlockall (measure an unprivileged loop).
    #[arg(long)]
    no_rt: bool,
    /// How the loop waits for each deadline: `hybrid` (sleep, then spin the last stretch),
    /// `sleep` (sleep to the deadline) or `spin` (spin the whole period: a core for the loop).
    #[arg(long, default_value = "hybrid")]
    wait: gateway::rt::WaitStrategy,
}

fn load_params(spec: &str, trainer: TrainerKind) -> anyhow::Result<gateway::params::ParamSet> {
    let path = std::path::Path::new(spec);
    let set = if path.exists() {
        match gateway::params::load_file(path)? {
            gateway::params::Loaded::Behavior(p) => p,
            gateway::params::Loaded::Hardware(_) => {
                anyhow::bail!("{spec} is a hardware set, not a behaviour set")
            }
        }
    } else {
        gateway::params::behavior_set(spec)?
    };
    anyhow::ensure!(
        set.trainer() == trainer,
        "parameter set {} is for the {} trainer",
        set.id(),
        set.trainer()
    );
    Ok(set)
}

fn simulate(a: SimulateArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.condition.trainer() == a.trainer,
        "condition {} is rendered by the {} trainer, not the {}",
        a.condition,
        a.condition.trainer(),
        a.trainer
    );
    let controller = a
        .controller
        .unwrap_or_else(|| ControllerKind::research(a.trainer));
    let mut spec = sim::SimSpec::new(a.condition, a.maneuver, controller)?;
    spec.seconds = a.seconds;
    spec.seed = a.seed;
    spec.jitter_pct = a.jitter;
    spec.imperfect = !a.ideal;
    if let Some(path) = &a.hardware {
        match gateway::params::load_file(path)? {
            gateway::params::Loaded::Hardware(h) => {
                anyhow::ensure!(
                    h.trainer == a.trainer,
                    "{} is for the {} trainer",
                    path.display(),
                    h.trainer
                );
                spec.hw = h.hw;
            }
            gateway::params::Loaded::Behavior(_) => {
                anyhow::bail!("{} is a behaviour set", path.display())
            }
        }
    }
    if let Some(p) = &a.params {
        spec.params = load_params(p, a.trainer)?;
    }
    let run = sim::run(&spec)?;
    let mut out: Box<dyn Write> = match &a.out {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p)
                .with_context(|| format!("failed to create {}", p.display()))?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    match a.format {
        Format::Json | Format::Table => {
            let doc = serde_json::json!({
                "summary": sim::SummaryJson::new(&run, &spec.params),
                "samples": run.samples,
            });
            serde_json::to_writer(&mut out, &doc)?;
            writeln!(out)?;
        }
        Format::Csv => {
            writeln!(
                out,
                "tick,t_s,angle_deg,velocity_dps,torque_desired_nm,torque_user_nm,torque_estimated_nm,motor_current_a,phase"
            )?;
            for s in &run.samples {
                writeln!(
                    out,
                    "{},{:.3},{:.4},{:.3},{:.4},{:.4},{:.4},{:.4},{}",
                    s.tick,
                    s.t_s,
                    s.angle_deg,
                    s.velocity_dps,
                    s.torque_desired_nm,
                    s.torque_user_nm,
                    s.torque_estimated_nm,
                    s.motor_current_a,
                    s.phase.as_str()
                )?;
            }
        }
    }
    out.flush()?;
    Ok(())
}

fn ablation(a: AblationArgs) -> anyhow::Result<()> {
    let hw = match &a.hardware {
        Some(path) => match gateway::params::load_file(path)? {
            gateway::params::Loaded::Hardware(h) if h.trainer == TrainerKind::Arm => Some(h.hw),
            _ => anyhow::bail!("{} is not an arm hardware set", path.display()),
        },
        None => None,
    };
    let behavior = match &a.params {
        Some(p) => Some(load_params(p, TrainerKind::Arm)?),
        None => None,
    };
    let rows = sim::ablation_with(a.trials, None, hw, behavior.as_ref(), !a.ideal)?;
    match a.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&rows)?),
        _ => print!("{}", sim::ablation_table(&rows)),
    }
    Ok(())
}

fn bench(a: BenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.seconds > 0.0 && a.seconds <= 3600.0,
        "--seconds must be in (0, 3600]"
    );
    let condition = match a.trainer {
        TrainerKind::Arm => ConditionId::SpBiceps(2),
        TrainerKind::Ankle => ConditionId::Clonus,
    };
    let mut cfg = gateway::rt::RtConfig::simulated(a.trainer, condition)?.with_autopilot(true);
    cfg.realtime = !a.no_rt;
    cfg.wait = a.wait;
    let mut rt = gateway::rt::spawn(cfg)?;
    let until = std::time::Instant::now() + std::time::Duration::from_secs_f64(a.seconds);
    // Drain the rings like the link would, so nothing is dropped.
    while std::time::Instant::now() < until {
        while rt.samples.pop().is_ok() {}
        while rt.events.pop().is_ok() {}
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let report = rt.stop()?;
    let q = |h: &hdrhistogram::Histogram<u64>, p: f64| h.value_at_quantile(p) as f64 / 1e3;
    let l = &report.lateness_ns;
    let c = &report.compute_ns;
    let s = report.stats;
    let miss_pct = 100.0 * s.deadline_misses as f64 / s.ticks.max(1) as f64;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "ticks": s.ticks, "deadline_misses": s.deadline_misses, "miss_pct": miss_pct,
                "realtime": s.realtime, "warnings": report.warnings,
                "lateness_us": {"p50": q(l, 0.5), "p99": q(l, 0.99), "p999": q(l, 0.999), "max": l.max() as f64 / 1e3},
                "compute_us": {"p50": q(c, 0.5), "p99": q(c, 0.99), "p999": q(c, 0.999), "max": c.max() as f64 / 1e3},
                "dropped_samples": s.dropped_samples, "dropped_events": s.dropped_events,
                "wait": report.cpu.wait, "cpu_pct": report.cpu.cpu_pct,
                "spin_pct": report.cpu.spin_pct, "final_margin_us": report.cpu.final_margin_us,
            })
        );
    } else {
        println!(
            "gateway bench: {} ticks at 1 kHz on the simulated {} trainer ({:.0} s)",
            s.ticks, a.trainer, a.seconds
        );
        println!(
            "  SCHED_FIFO: {}  wait: {}",
            if s.realtime { "yes" } else { "no" },
            report.cpu.wait.as_str()
        );
        for w in &report.warnings {
            println!("  warning: {w}");
        }
        println!(
            "  wake-up lateness us: p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}",
            q(l, 0.5),
            q(l, 0.99),
            q(l, 0.999),
            l.max() as f64 / 1e3
        );
        println!(
            "  tick compute us:     p50 {:.2}  p99 {:.2}  p99.9 {:.2}  max {:.1}",
            q(c, 0.5),
            q(c, 0.99),
            q(c, 0.999),
            c.max() as f64 / 1e3
        );
        println!("  deadline misses: {} ({miss_pct:.3} %)", s.deadline_misses);
        println!(
            "  rt thread CPU: {:.1} % of a core (spinning {:.1} %, final margin {:.0} us)",
            report.cpu.cpu_pct, report.cpu.spin_pct, report.cpu.final_margin_us
        );
        println!(
            "  dropped samples/events: {}/{}",
            s.dropped_samples, s.dropped_events
        );
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    match cli.command {
        Cmd::Run(args) => gateway::link::run(args),
        Cmd::Spool(args) => gateway::link::spool_command(args),
        Cmd::Simulate(a) => simulate(a),
        Cmd::Ablation(a) => ablation(a),
        Cmd::Benchtop(a) => {
            let rows = gateway::benchtop::benchtop()?;
            match a.format {
                Format::Json => println!("{}", serde_json::to_string_pretty(&rows)?),
                _ => print!("{}", gateway::benchtop::benchtop_table(&rows)),
            }
            Ok(())
        }
        Cmd::Bench(a) => bench(a),
        Cmd::Calibrate(a) => gateway::hw::edge::calibrate(&gateway::hw::edge::CalibrateSpec {
            path: a.physical,
            seconds: a.seconds,
            known_load_nm: a.known_load_nm,
            load_wait_s: a.load_wait_seconds,
            tolerance_pct: a.tolerance_pct,
        }),
        Cmd::VirtualTrainer(a) => {
            gateway::hw::edge::run_virtual_trainer(a.trainer, a.dir, a.out, a.seed, a.lockstep)
        }
    }
}
