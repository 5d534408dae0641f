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
