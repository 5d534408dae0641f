//! The autopilot: the virtual trainee runs the trainer's maneuvers one trial after another
//! (start trial → maneuver → end trial → pause → next), so a demo shows live activity.
//!
//! It is a command source: each tick it looks at an [`AutopilotView`] of the engine and may
//! return an [`AutopilotOrder`]; `tick_once` applies the order through the same
//! `Engine::command` path as the async side's commands. It never touches the engine itself.

use crate::plant::trainee::{ManeuverScript, autopilot_cycle};
use protocol::{ConditionId, Maneuver};

/// Pause between two autopilot trials, in ticks.
pub const PAUSE_TICKS: u64 = 1500;

/// How long the autopilot keeps off the trainer after someone else selected a condition or
/// started or stopped a trial, in ticks. A test's `next` stops one trial, selects and starts
/// another: an autopilot trial started in that gap would refuse the test its condition.
pub const OPERATOR_HOLD_TICKS: u64 = 30_000;

/// What the autopilot looks at, once per tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutopilotView {
    pub tick: u64,
    pub condition: ConditionId,
    pub trial_running: bool,
    /// The safety supervisor is faulted or e-stopped.
    pub tripped: bool,
}

/// What the autopilot wants done before the next tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutopilotOrder {
    /// Start a trial (with a fresh trial id) of this maneuver.
    Start(Maneuver),
    /// Stop the running trial.
    Stop,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Autopilot {
    next: usize,
    /// Tick at which the current phase ends.
    until_tick: u64,
    running: bool,
}

impl Default for Autopilot {
    fn default() -> Self {
        Self::new()
    }
}

impl Autopilot {
    pub(super) fn new() -> Self {
        Self {
            next: 0,
            until_tick: 500,
            running: false,
        }
    }

    /// Someone else commands the trainer: no autopilot trial for [`OPERATOR_HOLD_TICKS`].
    pub(super) fn yield_to_operator(&mut self, now: u64) {
        self.running = false;
        self.until_tick = now + OPERATOR_HOLD_TICKS;
    }

    /// Called at the end of every tick, before the tick counter advances.
    pub(super) fn next_order(&mut self, v: &AutopilotView) -> Option<AutopilotOrder> {
        let now = v.tick;
        if now < self.until_tick {
            return None;
        }
        if self.running {
            self.running = false;
            self.until_tick = now + PAUSE_TICKS;
            v.trial_running.then_some(AutopilotOrder::Stop)
        } else if !v.trial_running && !v.tripped {
            let cycle = autopilot_cycle(v.condition);
            let m = cycle[self.next % cycle.len()];
            self.next += 1;
            self.running = true;
            self.until_tick = now + (m.duration_s() * 1000.0) as u64;
            Some(AutopilotOrder::Start(m))
        } else {
            // Someone else's trial is running, or the trainer is faulted: wait.
            self.until_tick = now + PAUSE_TICKS;
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(tick: u64, trial_running: bool) -> AutopilotView {
        AutopilotView {
            tick,
            condition: ConditionId::Healthy,
            trial_running,
            tripped: false,
        }
    }

    #[test]
    fn it_starts_nothing_in_the_gap_between_an_operators_stop_and_start() {
        let mut a = Autopilot::new();
        // An operator's trial runs past the autopilot's first start time: it waits.
        assert_eq!(a.next_order(&view(500, true)), None);
        // The operator stops that trial; the autopilot would be due again at 2000.
        a.yield_to_operator(1990);
        for t in 1990..(1990 + OPERATOR_HOLD_TICKS) {
            assert_eq!(a.next_order(&view(t, false)), None, "tick {t}");
        }
        // Left alone for the whole hold, it takes the trainer back.
        assert!(matches!(
            a.next_order(&view(1990 + OPERATOR_HOLD_TICKS, false)),
            Some(AutopilotOrder::Start(_))
        ));
    }

    #[test]
    fn an_operator_stopping_an_autopilot_trial_ends_its_run() {
        let mut a = Autopilot::new();
        assert!(matches!(
            a.next_order(&view(500, false)),
            Some(AutopilotOrder::Start(_))
        ));
        a.yield_to_operator(700);
        // Its own trial is gone; it does not ask to stop the operator's next one.
        let until = 700 + OPERATOR_HOLD_TICKS;
        assert_eq!(a.next_order(&view(until, true)), None);
    }
}
