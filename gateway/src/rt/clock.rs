//! The loop's clock and its waits: `clock_gettime` through the vDSO, absolute
//! `clock_nanosleep`, spinning, and the hybrid wait's adaptive [`SpinMargin`].

#![allow(unsafe_code)] // libc clock calls; each has its SAFETY comment.

use super::config::WaitStrategy;

/// The loop period.
pub(super) const PERIOD_NS: u64 = 1_000_000;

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
pub(super) struct SpinMargin {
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
    pub(super) const START_NS: u64 = 200_000;
    pub(super) const MIN_NS: u64 = 100_000;
    /// Never spin for more than 30 % of the period.
    pub(super) const MAX_NS: u64 = 300_000;
    pub(super) const CONTENDED_FRACTION: f64 = 0.01;
    const HEADROOM_NS: u64 = 30_000;
    /// Quantile-tracking step: up 19 steps on a late sample, down 1 on an early one (p95).
    const STEP_NS: u64 = 100;
    /// The contention estimate averages over about a second of ticks.
    const FRACTION_WEIGHT: f64 = 1.0 / 1024.0;

    pub(super) fn margin_ns(&self) -> u64 {
        if self.contended() {
            0
        } else {
            (self.q95_ns + Self::HEADROOM_NS).clamp(Self::MIN_NS, Self::MAX_NS)
        }
    }

    /// Whether the machine is too busy for spinning to pay.
    pub(super) fn contended(&self) -> bool {
        self.overshoot_fraction > Self::CONTENDED_FRACTION
    }

    /// Learns from one sleep: `overshoot_ns` is how far past its own wake-up time
    /// (deadline − margin) the sleep returned.
    pub(super) fn learn(&mut self, overshoot_ns: u64) {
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

/// Waits for `deadline` (CLOCK_MONOTONIC ns); returns the nanoseconds spent spinning.
pub(crate) fn wait_until_ns(deadline: u64, wait: WaitStrategy, margin: &mut SpinMargin) -> u64 {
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
pub(crate) fn spin_until_ns(deadline: u64) -> u64 {
    let spin_from = now_ns();
    let mut t = spin_from;
    while t < deadline {
        std::hint::spin_loop();
        t = now_ns();
    }
    t.saturating_sub(spin_from)
}

pub(crate) fn sleep_until_ns(deadline: u64) {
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
pub(crate) fn clock_ns(clock: libc::clockid_t) -> u64 {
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

pub(crate) fn now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

pub(crate) fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

pub(crate) fn wall_ns() -> u64 {
    clock_ns(libc::CLOCK_REALTIME)
}

pub(crate) fn wall_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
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
