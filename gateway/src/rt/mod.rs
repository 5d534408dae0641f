//! The real-time loop: a dedicated thread ticking at 1 kHz against a [`Trainer`], and the
//! handle the async side (the zenoh link) uses to talk to it without ever blocking it.
//!
//! # Interface for the link
//! ```text
//! let mut rt = rt::spawn(RtConfig::simulated(TrainerKind::Arm, ConditionId::SpBiceps(2))?
//!                  .with_autopilot(true))?;
//! rt.samples  : rtrb::Consumer<Sample>   — one per tick (tick, angle_deg, velocity_dps,
//!                                           torque_desired/user/estimated_nm, motor_current_a,
//!                                           phase); the loop drops (and counts) when full
//! rt.events   : rtrb::Consumer<RtEvent>  — trial started/ended (with its TrialSummary),
//!                                           clonus triggered/beat/sustained, valid/invalid tap,
//!                                           catch, fault, fault cleared, e-stop, refusals
//! rt.send(RtCommand::…)                  — select condition + parameter set, start/stop trial
//!                                           (trial id + maneuver), set jitter %, e-stop, reset
//! rt.select(condition, &param_set)       — the same, building the command for you
//! rt.stats() -> LoopStats                — ticks, misses, lateness/compute percentiles, drops
//! rt.stop() -> LoopReport                — stop, join, full histograms
//! ```
//! Every command is applied between two ticks and answered by an event (`ConditionSelected`,
//! `TrialStarted`, `TrialEnded`, `EStop`, `EStopReset` or `Refused`), so the link can
//! acknowledge commands from the event stream. `RtEventKind::protocol_kind` and `detail` map
//! events onto `protocol::Event`.
//!
//! # Timing
//! [`WaitStrategy::Hybrid`] (the default) sleeps with `clock_nanosleep(CLOCK_MONOTONIC,
//! TIMER_ABSTIME)` to a margin before the deadline and spins on `clock_gettime` for the rest;
//! the margin adapts to how late the sleeps wake (so a busy machine costs more spinning, an
//! idle one little). [`WaitStrategy::Sleep`] sleeps to the deadline itself;
//! [`WaitStrategy::Spin`] never sleeps (a core given to the loop: on a VM a sleeping loop's
//! misses come from the virtual CPU's halt and wake-up, which spinning avoids). Timer slack is
//! set to 1 ns.
//! `SCHED_FIFO` and `mlockall` when permitted, a plain warning (in [`LoopReport::warnings`]
//! and the log, before the loop starts) when not. A tick that wakes a full period late is a
//! deadline miss; far behind, the loop re-synchronises and counts the skipped ticks.
//!
//! **Invariant:** inside the loop nothing allocates, locks, awaits or does I/O: the engine is
//! inline data, the rings are pre-allocated, histograms are pre-sized, and statistics are
//! published through atomics.

pub mod autopilot;
pub mod engine;

pub use engine::{
    DT_S, Engine, EngineConfig, EngineError, EventSink, Refusal, RtCommand, RtEvent, RtEventKind,
    Sample, TrialSummary, tick_once,
};

use crate::control::ControllerKind;
use crate::hw::{SimTrainer, Trainer};
use crate::params::{HwParams, ParamError, ParamSet};
use hdrhistogram::Histogram;
use protocol::{ConditionId, TrainerKind};
use rtrb::{Consumer, Producer, RingBuffer};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

const PERIOD_NS: u64 = 1_000_000;

#[derive(Debug, thiserror::Error)]
pub enum RtError {
    #[error(transparent)]
    Params(#[from] ParamError),
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error("the command ring is full; try again")]
    CommandRingFull,
    #[error("cannot spawn the rt thread: {0}")]
    Spawn(std::io::Error),
    #[error("the rt thread panicked")]
    Panicked,
    #[error("the trainer failed to start: {0}")]
    Trainer(#[from] crate::hw::HwError),
}

/// How to start the loop.
#[derive(Debug, Clone)]
pub struct RtConfig {
    pub trainer: TrainerKind,
    pub condition: ConditionId,
    pub params: ParamSet,
    pub hw: HwParams,
    pub controller: ControllerKind,
    pub autopilot: bool,
    pub jitter_pct: f64,
    /// Seeds the plant noise, the jitter draws and the trial ids.
    pub seed: u64,
    /// Try SCHED_FIFO and mlockall.
    pub realtime: bool,
    /// Plant friction, backlash, quantisation and noise.
    pub imperfect: bool,
    pub sample_capacity: usize,
    pub event_capacity: usize,
    pub command_capacity: usize,
    /// How the loop waits for each deadline.
    pub wait: WaitStrategy,
}

/// How the rt loop waits for the next tick's deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// `clock_nanosleep` to the deadline: no CPU spent waiting, at the mercy of the scheduler.
    Sleep,
    /// `clock_nanosleep` to an adaptive margin before the deadline, then spin.
    #[default]
    Hybrid,
    /// Spin on the clock for the whole period: a core given to the loop. Never sleeping keeps
    /// a virtual CPU from halting, whose wake-up (not the scheduler) is what makes a sleeping
    /// loop miss on a VM; it costs the whole core, and a busier machine preempts it.
    Spin,
}

impl WaitStrategy {
    pub fn as_str(self) -> &'static str {
        match self {
            WaitStrategy::Sleep => "sleep",
            WaitStrategy::Hybrid => "hybrid",
            WaitStrategy::Spin => "spin",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown wait strategy `{0}` (expected sleep, hybrid or spin)")]
pub struct UnknownWait(pub String);

impl std::str::FromStr for WaitStrategy {
    type Err = UnknownWait;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sleep" => Ok(WaitStrategy::Sleep),
            "hybrid" => Ok(WaitStrategy::Hybrid),
            "spin" => Ok(WaitStrategy::Spin),
            _ => Err(UnknownWait(s.to_string())),
        }
    }
}

/// The hybrid wait's spin margin: a running estimate of the 95th percentile of how late the
/// sleeps wake (stochastic quantile tracking, no memory), plus headroom, kept within
/// [`SpinMargin::MIN_NS`, `SpinMargin::MAX_NS`].
///
/// Sleeps that overshoot even the largest margin are the scheduler running someone else:
/// spinning cannot help those, and on a contended machine the spinning only costs the thread
/// its standing with the fair scheduler (measured: more misses than plain sleeping). So while
/// more than [`SpinMargin::CONTENDED_FRACTION`] of recent sleeps overshoot the cap, the
/// margin is zero and the hybrid wait is a plain sleep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpinMargin {
    q95_ns: u64,
    /// Exponentially weighted fraction of sleeps that overshot [`SpinMargin::MAX_NS`].
    overshoot_fraction: f64,
}

impl Default for SpinMargin {
    fn default() -> Self {
        Self {
            q95_ns: Self::START_NS - Self::HEADROOM_NS,
            overshoot_fraction: 0.0,
        }
    }
}

impl SpinMargin {
    pub const START_NS: u64 = 200_000;
    pub const MIN_NS: u64 = 100_000;
    /// Never spin for more than 30 % of the period.
    pub const MAX_NS: u64 = 300_000;
    pub const CONTENDED_FRACTION: f64 = 0.01;
    const HEADROOM_NS: u64 = 30_000;
    /// Quantile-tracking step: up 19 steps on a late sample, down 1 on an early one (p95).
    const STEP_NS: u64 = 100;
    /// The contention estimate averages over about a second of ticks.
    const FRACTION_WEIGHT: f64 = 1.0 / 1024.0;

    pub fn margin_ns(&self) -> u64 {
        if self.contended() {
            0
        } else {
            (self.q95_ns + Self::HEADROOM_NS).clamp(Self::MIN_NS, Self::MAX_NS)
        }
    }

    /// Whether the machine is too busy for spinning to pay.
    pub fn contended(&self) -> bool {
        self.overshoot_fraction > Self::CONTENDED_FRACTION
    }

    /// Learns from one sleep: `overshoot_ns` is how far past its own wake-up time
    /// (deadline − margin) the sleep returned.
    pub fn learn(&mut self, overshoot_ns: u64) {
        if overshoot_ns > self.q95_ns {
            self.q95_ns += 19 * Self::STEP_NS;
        } else {
            self.q95_ns = self.q95_ns.saturating_sub(Self::STEP_NS);
        }
        // Keep the estimate where the margin can follow it.
        self.q95_ns = self.q95_ns.min(Self::MAX_NS);
        let hit = if overshoot_ns > Self::MAX_NS {
            1.0
        } else {
            0.0
        };
        self.overshoot_fraction += (hit - self.overshoot_fraction) * Self::FRACTION_WEIGHT;
    }
}

/// CPU spent by the rt thread over the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct CpuCost {
    pub wait: WaitStrategy,
    /// Thread CPU time / wall time, in percent of one core.
    pub cpu_pct: f64,
    /// Time spent spinning before deadlines, in percent of wall time.
    pub spin_pct: f64,
    /// The hybrid margin when the loop stopped, µs (0 for `sleep`).
    pub final_margin_us: f64,
}

impl RtConfig {
    /// A simulated trainer with the built-in default behaviour set and hardware.
    pub fn simulated(trainer: TrainerKind, condition: ConditionId) -> Result<Self, ParamError> {
        Ok(Self {
            trainer,
            condition,
            params: crate::params::default_behavior(trainer)?,
            hw: crate::params::sim_hardware(trainer)?.hw,
            controller: ControllerKind::FbFfDobHg,
            autopilot: false,
            jitter_pct: 0.0,
            seed: 1,
            realtime: true,
            imperfect: true,
            sample_capacity: 4096,
            event_capacity: 1024,
            command_capacity: 64,
            wait: WaitStrategy::default(),
        })
    }

    pub fn with_autopilot(mut self, on: bool) -> Self {
        self.autopilot = on;
        self
    }
}

/// A snapshot of the loop's statistics (lateness and compute in microseconds).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct LoopStats {
    pub ticks: u64,
    pub deadline_misses: u64,
    pub dropped_samples: u64,
    pub dropped_events: u64,
    pub late_p50_us: f64,
    pub late_p99_us: f64,
    pub late_p999_us: f64,
    pub late_max_us: f64,
    pub compute_p50_us: f64,
    pub compute_p99_us: f64,
    pub compute_max_us: f64,
    pub realtime: bool,
    pub estopped: bool,
    pub faulted: bool,
}

#[derive(Default)]
struct Shared {
    stop: AtomicBool,
    ticks: AtomicU64,
    misses: AtomicU64,
    dropped_samples: AtomicU64,
    dropped_events: AtomicU64,
    late_p50_ns: AtomicU64,
    late_p99_ns: AtomicU64,
    late_p999_ns: AtomicU64,
    late_max_ns: AtomicU64,
    compute_p50_ns: AtomicU64,
    compute_p99_ns: AtomicU64,
    compute_max_ns: AtomicU64,
    realtime: AtomicBool,
    estopped: AtomicBool,
    faulted: AtomicBool,
    /// Wall clock (ns since the Unix epoch) at which tick 0 would have been sampled, as seen
    /// at the latest tick's wake-up: tick `t` was sampled at `epoch_unix_ns + t × 1 ms`. One
    /// atomic, so a reader never sees a torn pair; 0 until the first tick.
    epoch_unix_ns: AtomicU64,
}

impl Shared {
    fn snapshot(&self) -> LoopStats {
        let us = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64 / 1e3;
        LoopStats {
            ticks: self.ticks.load(Ordering::Relaxed),
            deadline_misses: self.misses.load(Ordering::Relaxed),
            dropped_samples: self.dropped_samples.load(Ordering::Relaxed),
            dropped_events: self.dropped_events.load(Ordering::Relaxed),
            late_p50_us: us(&self.late_p50_ns),
            late_p99_us: us(&self.late_p99_ns),
            late_p999_us: us(&self.late_p999_ns),
            late_max_us: us(&self.late_max_ns),
            compute_p50_us: us(&self.compute_p50_ns),
            compute_p99_us: us(&self.compute_p99_ns),
            compute_max_us: us(&self.compute_max_ns),
            realtime: self.realtime.load(Ordering::Relaxed),
            estopped: self.estopped.load(Ordering::Relaxed),
            faulted: self.faulted.load(Ordering::Relaxed),
        }
    }
}

/// What the loop reports when it stops.
#[derive(Debug)]
pub struct LoopReport {
    pub stats: LoopStats,
    /// Wake-up lateness per tick, nanoseconds.
    pub lateness_ns: Histogram<u64>,
    /// Compute time per tick (commands + read + step + write), nanoseconds.
    pub compute_ns: Histogram<u64>,
    pub cpu: CpuCost,
    pub warnings: Vec<String>,
}

/// The async side's handle on a running loop.
pub struct RtHandle {
    pub samples: Consumer<Sample>,
    pub events: Consumer<RtEvent>,
    commands: Producer<RtCommand>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<LoopReport>>,
    trainer: TrainerKind,
}

impl RtHandle {
    /// Queues a command for the next tick boundary; never blocks.
    pub fn send(&mut self, cmd: RtCommand) -> Result<(), RtError> {
        self.commands
            .push(cmd)
            .map_err(|_| RtError::CommandRingFull)
    }

    /// Selects a condition and parameter set (validated here, applied between two ticks).
    pub fn select(&mut self, condition: ConditionId, set: &ParamSet) -> Result<(), RtError> {
        if set.trainer() != self.trainer || condition.trainer() != self.trainer {
            return Err(RtError::Engine(EngineError::WrongTrainer {
                set: set.id().to_string(),
                found: set.trainer(),
                wanted: self.trainer,
            }));
        }
        self.send(RtCommand::SelectCondition {
            condition,
            set: set.id(),
            params: set.behavior,
        })
    }

    pub fn trainer(&self) -> TrainerKind {
        self.trainer
    }

    pub fn stats(&self) -> LoopStats {
        self.shared.snapshot()
    }

    /// The wall-clock time (ns since the Unix epoch) at which `tick` was sampled, once the loop
    /// has run a tick.
    pub fn tick_unix_ns(&self, tick: u64) -> Option<u64> {
        match self.shared.epoch_unix_ns.load(Ordering::Relaxed) {
            0 => None,
            epoch => Some(epoch + tick * PERIOD_NS),
        }
    }

    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stops the loop (motor off) and joins the thread.
    pub fn stop(mut self) -> Result<LoopReport, RtError> {
        self.shared.stop.store(true, Ordering::Relaxed);
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| RtError::Panicked),
            None => Err(RtError::Panicked),
        }
    }
}

impl Drop for RtHandle {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Waits for `deadline` (CLOCK_MONOTONIC ns); returns the nanoseconds spent spinning.
fn wait_until_ns(deadline: u64, wait: WaitStrategy, margin: &mut SpinMargin) -> u64 {
    match wait {
        WaitStrategy::Sleep => {
            sleep_until_ns(deadline);
            0
        }
        WaitStrategy::Hybrid => {
            let wake_at = deadline.saturating_sub(margin.margin_ns());
            if now_ns() < wake_at {
                sleep_until_ns(wake_at);
                let woke = now_ns();
                margin.learn(woke.saturating_sub(wake_at));
            }
            // Contended: the sleep itself went to the deadline; nothing left to spin.
            spin_until_ns(deadline)
        }
        WaitStrategy::Spin => spin_until_ns(deadline),
    }
}

/// Spins on the clock until `deadline`; returns the nanoseconds spent.
fn spin_until_ns(deadline: u64) -> u64 {
    let spin_from = now_ns();
    let mut t = spin_from;
    while t < deadline {
        std::hint::spin_loop();
        t = now_ns();
    }
    t.saturating_sub(spin_from)
}

fn sleep_until_ns(deadline: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            break;
        }
    }
}

/// Reads a clock in ns. Through the vDSO for the monotonic and real-time clocks: no
/// allocation, lock or syscall, so the rt thread may call it every tick.
fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clocks used here exist on Linux.
    unsafe {
        libc::clock_gettime(clock, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

fn wall_ns() -> u64 {
    clock_ns(libc::CLOCK_REALTIME)
}

fn wall_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// Tries SCHED_FIFO and mlockall; returns the warnings for what was not permitted.
fn elevate() -> (bool, Vec<String>) {
    let mut warnings = vec![];
    // SAFETY: prctl with PR_SET_TIMERSLACK takes a plain integer; 1 ns asks the kernel not to
    // coalesce our wake-ups (the default slack of a normal thread is 50 µs).
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
    // SAFETY: plain syscalls with valid arguments.
    let locked = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0;
    if !locked {
        warnings.push(format!(
            "mlockall not permitted ({}); pages may fault in the loop",
            std::io::Error::last_os_error()
        ));
    }
    let param = libc::sched_param { sched_priority: 80 };
    // SAFETY: `param` is valid for the call; pid 0 is the calling thread.
    let fifo = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
    if !fifo {
        warnings.push(format!(
            "SCHED_FIFO not permitted ({}); running at normal priority",
            std::io::Error::last_os_error()
        ));
    }
    (fifo, warnings)
}

/// The fair scheduler's slice the loop asks for without privileges (EEVDF, Linux ≥ 6.12): a
/// short slice gives the thread an early virtual deadline, so its wake-ups preempt CPU-bound
/// neighbours instead of queueing behind them.
const SHORT_SLICE_NS: u64 = 100_000;

/// Asks for a short EEVDF slice for the calling thread (SCHED_OTHER, nice unchanged); needs no
/// privilege. Returns a warning when the kernel refuses (older kernels ignore the field).
fn request_short_slice() -> Option<String> {
    // SAFETY: getpriority on the calling thread with valid arguments.
    let nice = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
    let attr = libc::sched_attr {
        size: std::mem::size_of::<libc::sched_attr>() as u32,
        sched_policy: libc::SCHED_OTHER as u32,
        sched_flags: 0,
        sched_nice: nice,
        sched_priority: 0,
        sched_runtime: SHORT_SLICE_NS,
        sched_deadline: 0,
        sched_period: 0,
    };
    // SAFETY: `attr` is a valid, fully initialised sched_attr of the size it declares; pid 0
    // is the calling thread.
    let r = unsafe {
        libc::syscall(
            libc::SYS_sched_setattr,
            0 as libc::pid_t,
            &attr as *const libc::sched_attr,
            0 as libc::c_uint,
        )
    };
    (r != 0).then(|| {
        format!(
            "short scheduler slice not granted ({})",
            std::io::Error::last_os_error()
        )
    })
}

struct RingSink<'a> {
    ring: &'a mut Producer<RtEvent>,
    dropped: u64,
}

impl EventSink for RingSink<'_> {
    fn emit(&mut self, e: RtEvent) {
        if self.ring.push(e).is_err() {
            self.dropped += 1;
        }
    }
}

/// Starts the loop on a simulated trainer described by `cfg`.
pub fn spawn(cfg: RtConfig) -> Result<RtHandle, RtError> {
    let start_deg = match cfg.trainer {
        TrainerKind::Arm => 45.0,
        TrainerKind::Ankle => 0.0,
    };
    let trainer = SimTrainer::new(cfg.trainer, cfg.hw, start_deg, cfg.imperfect, cfg.seed);
    spawn_with(cfg, Box::new(trainer))
}

/// Starts the loop on any trainer.
pub fn spawn_with(cfg: RtConfig, mut trainer: Box<dyn Trainer>) -> Result<RtHandle, RtError> {
    let mut engine = Engine::new(
        EngineConfig {
            trainer: cfg.trainer,
            hw: cfg.hw,
            controller: cfg.controller,
            seed: cfg.seed,
        },
        cfg.condition,
        &cfg.params,
    )?;
    let mut setup_sink: Vec<RtEvent> = vec![];
    engine.command(
        RtCommand::SetJitter {
            jitter_pct: cfg.jitter_pct,
        },
        trainer.as_mut(),
        &mut setup_sink,
    );
    engine.set_wall_clock_ms(wall_ms());
    if cfg.autopilot {
        engine.enable_autopilot(wall_ms());
    }
    let (samples_tx, samples) = RingBuffer::new(cfg.sample_capacity.max(16));
    let (mut events_tx, events) = RingBuffer::new(cfg.event_capacity.max(16));
    for e in setup_sink {
        let _ = events_tx.push(e);
    }
    let (commands, commands_rx) = RingBuffer::new(cfg.command_capacity.max(4));
    let shared = Arc::new(Shared::default());
    let sh = shared.clone();
    let realtime = cfg.realtime;
    let wait = cfg.wait;
    trainer.start()?;
    let thread = std::thread::Builder::new()
        .name("rt-loop".into())
        .spawn(move || {
            let mut engine = engine;
            run_loop(
                &mut engine,
                trainer.as_mut(),
                samples_tx,
                events_tx,
                commands_rx,
                &sh,
                (realtime, wait),
            )
        })
        .map_err(RtError::Spawn)?;
    Ok(RtHandle {
        samples,
        events,
        commands,
        shared,
        thread: Some(thread),
        trainer: cfg.trainer,
    })
}

fn run_loop(
    engine: &mut Engine,
    trainer: &mut dyn Trainer,
    mut samples: Producer<Sample>,
    mut events: Producer<RtEvent>,
    mut commands: Consumer<RtCommand>,
    shared: &Shared,
    (realtime, wait): (bool, WaitStrategy),
) -> LoopReport {
    let (elevated, mut warnings) = if realtime {
        elevate()
    } else {
        // SAFETY: as in `elevate`.
        unsafe {
            libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
        }
        (false, vec![])
    };
    if !elevated {
        warnings.extend(request_short_slice());
    }
    for w in &warnings {
        tracing::warn!("rt loop: {w}");
    }
    shared.realtime.store(elevated, Ordering::Relaxed);
    // Pre-sized: recording never allocates (values beyond 10 s saturate).
    let mut lateness = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)
        .unwrap_or_else(|_| Histogram::new(3).unwrap_or_else(|_| unreachable_histogram()));
    let mut compute = lateness.clone();
    let (mut late_max, mut comp_max, mut misses, mut dropped_samples) = (0u64, 0u64, 0u64, 0u64);
    let mut sink = RingSink {
        ring: &mut events,
        dropped: 0,
    };
    let mut margin = SpinMargin::default();
    let mut spin_ns = 0u64;
    let cpu_start = thread_cpu_ns();
    let wall_start = now_ns();
    let mut next = wall_start;
    while !shared.stop.load(Ordering::Relaxed) {
        next += PERIOD_NS;
        spin_ns += wait_until_ns(next, wait, &mut margin);
        let woke = now_ns();
        let late = woke.saturating_sub(next);
        if late >= PERIOD_NS {
            // Woke after the next deadline had already passed.
            let behind = late / PERIOD_NS;
            misses += behind;
            if behind > 10 {
                // Far behind: re-synchronise instead of running a burst of catch-up ticks.
                next = woke;
            }
        }
        while let Ok(cmd) = commands.pop() {
            engine.command(cmd, trainer, &mut sink);
        }
        let sample = tick_once(engine, trainer, late as f64 / 1e3, &mut sink);
        shared.epoch_unix_ns.store(
            wall_ns().saturating_sub(sample.tick * PERIOD_NS),
            Ordering::Relaxed,
        );
        if samples.push(sample).is_err() {
            dropped_samples += 1;
        }
        let spent = now_ns().saturating_sub(woke);
        lateness.saturating_record(late.max(1));
        compute.saturating_record(spent.max(1));
        late_max = late_max.max(late);
        comp_max = comp_max.max(spent);
        let ticks = engine.tick();
        shared.ticks.store(ticks, Ordering::Relaxed);
        shared.misses.store(misses, Ordering::Relaxed);
        shared
            .dropped_samples
            .store(dropped_samples, Ordering::Relaxed);
        shared.dropped_events.store(sink.dropped, Ordering::Relaxed);
        shared
            .estopped
            .store(engine.safety().estopped(), Ordering::Relaxed);
        shared
            .faulted
            .store(engine.safety().fault().is_some(), Ordering::Relaxed);
        if ticks.is_multiple_of(1000) {
            publish(shared, &lateness, &compute, late_max, comp_max);
        }
    }
    trainer.stop();
    publish(shared, &lateness, &compute, late_max, comp_max);
    let wall = now_ns().saturating_sub(wall_start).max(1) as f64;
    let cpu = CpuCost {
        wait,
        cpu_pct: 100.0 * thread_cpu_ns().saturating_sub(cpu_start) as f64 / wall,
        spin_pct: 100.0 * spin_ns as f64 / wall,
        final_margin_us: match wait {
            WaitStrategy::Sleep => 0.0,
            WaitStrategy::Hybrid => margin.margin_ns() as f64 / 1e3,
            WaitStrategy::Spin => PERIOD_NS as f64 / 1e3,
        },
    };
    LoopReport {
        stats: shared.snapshot(),
        lateness_ns: lateness,
        compute_ns: compute,
        cpu,
        warnings,
    }
}

fn unreachable_histogram() -> Histogram<u64> {
    // Both constructors above only fail for invalid bounds, which are constants here.
    Histogram::new_with_max(u64::MAX / 4, 3).expect("a histogram with constant bounds")
}

fn publish(
    shared: &Shared,
    late: &Histogram<u64>,
    comp: &Histogram<u64>,
    late_max: u64,
    comp_max: u64,
) {
    shared
        .late_p50_ns
        .store(late.value_at_quantile(0.5), Ordering::Relaxed);
    shared
        .late_p99_ns
        .store(late.value_at_quantile(0.99), Ordering::Relaxed);
    shared
        .late_p999_ns
        .store(late.value_at_quantile(0.999), Ordering::Relaxed);
    shared.late_max_ns.store(late_max, Ordering::Relaxed);
    shared
        .compute_p50_ns
        .store(comp.value_at_quantile(0.5), Ordering::Relaxed);
    shared
        .compute_p99_ns
        .store(comp.value_at_quantile(0.99), Ordering::Relaxed);
    shared.compute_max_ns.store(comp_max, Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spin_margin_follows_the_95th_percentile_of_the_sleep_overshoot() {
        // Sleeps that wake 0..200 µs late, uniformly: p95 = 190 µs, margin 220 µs.
        let mut m = SpinMargin::default();
        for k in 0..200_000u64 {
            m.learn((k * 7919) % 200_000);
        }
        let got = m.margin_ns();
        assert!((205_000..=235_000).contains(&got), "{got}");
        // Quiet wake-ups bring it down to the floor; huge overshoots are capped.
        for _ in 0..10_000 {
            m.learn(5_000);
        }
        assert_eq!(m.margin_ns(), SpinMargin::MIN_NS);
        // Overshoots beyond the cap now and then (0.5 %) keep the spin at its cap ...
        for k in 0..10_000 {
            m.learn(if k % 200 == 0 { 5_000_000 } else { 280_000 });
        }
        assert!(!m.contended());
        assert_eq!(m.margin_ns(), SpinMargin::MAX_NS);
        // ... but a contended machine (5 % of sleeps far late) turns the spinning off.
        for k in 0..10_000 {
            m.learn(if k % 20 == 0 { 5_000_000 } else { 280_000 });
        }
        assert!(m.contended());
        assert_eq!(m.margin_ns(), 0);
        assert_eq!("hybrid".parse::<WaitStrategy>(), Ok(WaitStrategy::Hybrid));
        assert_eq!("spin".parse::<WaitStrategy>(), Ok(WaitStrategy::Spin));
        assert!("busy".parse::<WaitStrategy>().is_err());
    }
}
