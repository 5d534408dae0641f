//! The loop itself: [`spawn`] starts the rt thread on a trainer, [`RtHandle`] is the async
//! side's end of its rings, and `run_loop` waits for each deadline, applies queued commands
//! and runs [`tick_once`].

use super::RtError;
use super::clock::{PERIOD_NS, SpinMargin, now_ns, thread_cpu_ns, wait_until_ns, wall_ms, wall_ns};
use super::command::RtCommand;
use super::config::{RtConfig, WaitStrategy};
use super::engine::{Engine, EngineConfig, EngineError, tick_once};
use super::event::{EventSink, RtEvent};
use super::sample::Sample;
use super::stats::{CpuCost, LoopReport, LoopStats, Shared, publish, unreachable_histogram};
use crate::hw::{SimTrainer, Trainer};
use crate::params::ParamSet;
use hdrhistogram::Histogram;
use protocol::{ConditionId, TrainerKind};
use rtrb::{Consumer, Producer, RingBuffer};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;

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
        crate::os::elevate()
    } else {
        crate::os::set_timer_slack();
        (false, vec![])
    };
    if !elevated {
        warnings.extend(crate::os::request_short_slice());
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
