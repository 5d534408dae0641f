//! The autopilot: the virtual trainee runs the trainer's maneuvers one trial after another
//! (start trial → maneuver → end trial → pause → next), so a demo shows live activity. It
//! issues its commands through [`Engine::command`], the same path as the async side.

use super::engine::{Engine, EventSink, RtCommand};
use crate::plant::trainee::Maneuver;

/// Pause between two autopilot trials, in ticks.
pub const PAUSE_TICKS: u64 = 1500;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Autopilot {
    next: usize,
    /// Tick at which the current phase ends.
    until_tick: u64,
    running: bool,
    pending: Option<Maneuver>,
}

impl Default for Autopilot {
    fn default() -> Self {
        Self::new()
    }
}

impl Autopilot {
    pub fn new() -> Self {
        Self {
            next: 0,
            until_tick: 500,
            running: false,
            pending: None,
        }
    }

    /// The maneuver the trainer should begin before the next read, if one was just started.
    pub fn take_pending_maneuver(&mut self) -> Option<Maneuver> {
        self.pending.take()
    }

    /// Called by the engine at the end of every tick.
    pub(crate) fn after_tick(&mut self, engine: &mut Engine, sink: &mut impl EventSink) {
        let now = engine.tick();
        if now < self.until_tick {
            return;
        }
        if self.running {
            if engine.trial_id().is_some() {
                engine.autopilot_command(RtCommand::StopTrial, &mut self.pending, sink);
            }
            self.running = false;
            self.until_tick = now + PAUSE_TICKS;
        } else if engine.trial_id().is_none() && !engine.safety().tripped() {
            let cycle = Maneuver::autopilot_cycle(engine.condition());
            let m = cycle[self.next % cycle.len()];
            self.next += 1;
            let id = engine.new_trial_id();
            engine.autopilot_command(
                RtCommand::StartTrial {
                    trial_id: id,
                    maneuver: Some(m),
                },
                &mut self.pending,
                sink,
            );
            self.running = true;
            self.until_tick = now + (m.duration_s() * 1000.0) as u64;
        } else {
            // Someone else's trial is running, or the trainer is faulted: wait.
            self.until_tick = now + PAUSE_TICKS;
        }
    }
}
