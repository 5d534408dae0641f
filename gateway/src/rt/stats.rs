//! What the loop measures about itself: [`LoopStats`] published through atomics while it
//! runs, and the [`LoopReport`] with full histograms when it stops.

use super::config::WaitStrategy;
use hdrhistogram::Histogram;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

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
pub(crate) struct Shared {
    pub(crate) stop: AtomicBool,
    pub(crate) ticks: AtomicU64,
    pub(crate) misses: AtomicU64,
    pub(crate) dropped_samples: AtomicU64,
    pub(crate) dropped_events: AtomicU64,
    pub(crate) late_p50_ns: AtomicU64,
    pub(crate) late_p99_ns: AtomicU64,
    pub(crate) late_p999_ns: AtomicU64,
    pub(crate) late_max_ns: AtomicU64,
    pub(crate) compute_p50_ns: AtomicU64,
    pub(crate) compute_p99_ns: AtomicU64,
    pub(crate) compute_max_ns: AtomicU64,
    pub(crate) realtime: AtomicBool,
    pub(crate) estopped: AtomicBool,
    pub(crate) faulted: AtomicBool,
    /// Wall clock (ns since the Unix epoch) at which tick 0 would have been sampled, as seen
    /// at the latest tick's wake-up: tick `t` was sampled at `epoch_unix_ns + t × 1 ms`. One
    /// atomic, so a reader never sees a torn pair; 0 until the first tick.
    pub(crate) epoch_unix_ns: AtomicU64,
}

impl Shared {
    pub(crate) fn snapshot(&self) -> LoopStats {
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

pub(crate) fn unreachable_histogram() -> Histogram<u64> {
    // Both constructors above only fail for invalid bounds, which are constants here.
    Histogram::new_with_max(u64::MAX / 4, 3).expect("a histogram with constant bounds")
}

pub(crate) fn publish(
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
