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
//! rt.events   : rtrb::Consumer<RtEvent>  — trial started/ended (with its TrialEnd),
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

mod autopilot;
mod clock;
mod command;
mod config;
mod engine;
mod event;
mod sample;
mod stats;
mod thread;
mod trial;

pub use crate::os::survive_file_size_limit;
pub use autopilot::{AutopilotOrder, AutopilotView, OPERATOR_HOLD_TICKS, PAUSE_TICKS};
pub use command::{Refusal, RtCommand};
pub use config::{RtConfig, UnknownWait, WaitStrategy};
pub use engine::{DT_S, Engine, EngineConfig, EngineError, tick_once};
pub use event::{EventSink, RtEvent, RtEventKind, TrialEnd};
pub use sample::Sample;
pub use stats::{CpuCost, LoopReport, LoopStats};
pub use thread::{RtHandle, spawn, spawn_with};

use crate::params::ParamError;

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
