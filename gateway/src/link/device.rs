//! The pump between the rt thread and zenoh, on the async side.
//!
//! Every 5 ms it drains the rt rings: samples become 50 Hz trace frames on `…/trace` and, while
//! a trial runs, the trial's full-rate trace; rt events become `protocol::Event`s on
//! `…/event` and keep the `state` mirror current; a finished trial becomes a
//! `protocol::TrialRecord` that is spooled (durably) before delivery is woken. Commands from
//! the `cmd` queryable arrive on a channel, are validated here, handed to the rt thread, and
//! answered from the event that the rt thread emits for them.

use super::frames::FrameBatcher;
use super::spool::Spool;
use crate::params;
use crate::record::{TickSample, TraceRecorder, wire_summary};
use crate::rt::{Refusal, RtCommand, RtEvent, RtEventKind, RtHandle, Sample, TrialEnd};
use protocol::Maneuver;
use protocol::{
    Command, CommandReply, ConditionId, DeviceState, Event, SCHEMA_VERSION, TrainerKind,
    TrialRecord,
};
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{Notify, mpsc, oneshot};
use uuid::Uuid;

/// How long a command may wait for the rt thread's answer: the rt thread answers within a
/// tick, but this task sees it only when it runs, which a loaded machine delays (fifty
/// gateways starting at once on 2 cores timed out at 500 ms). Below the server's own wait
/// (`server --device-timeout-ms`, 3 s), so that the server hears this answer, not silence.
const COMMAND_TIMEOUT: Duration = Duration::from_millis(2000);

/// A command from the queryable, with where its reply goes.
pub(super) struct CommandRequest {
    pub command: Command,
    pub reply: oneshot::Sender<CommandReply>,
}

/// What the pump publishes to.
pub(super) struct Outputs {
    pub trace: zenoh::pubsub::Publisher<'static>,
    pub event: zenoh::pubsub::Publisher<'static>,
    /// Events are sealed (trace frames rely on the link alone: protocol/README.md).
    pub event_signer: Option<identity::Signer>,
}

impl Outputs {
    /// Publishes an event on `…/event`, sealed when the gateway has credentials.
    async fn publish_event(&self, ev: &Event) -> zenoh::Result<()> {
        let body = protocol::encode(ev);
        let payload = match &self.event_signer {
            Some(signer) => protocol::encode(&signer.seal(self.event.key_expr().as_str(), body)),
            None => body,
        };
        self.event.put(payload).await
    }
}

/// Which event answers a command in flight.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Expect {
    Selected,
    Started(Uuid),
    Ended,
    EStop,
    EStopReset,
}

impl Expect {
    /// Whether the rt thread refuses the command awaiting this answer with `r`
    /// (`Engine::command`).
    fn refusable_by(self, r: Refusal) -> bool {
        match r {
            Refusal::TrialRunning => matches!(self, Expect::Selected | Expect::Started(_)),
            Refusal::WrongTrainer => self == Expect::Selected,
            Refusal::ManeuverForOtherTrainer => matches!(self, Expect::Started(_)),
            Refusal::NoTrial => self == Expect::Ended,
            Refusal::Faulted => self == Expect::EStopReset,
            Refusal::BadJitter => false,
        }
    }
}

struct Pending {
    expect: Expect,
    reply: oneshot::Sender<CommandReply>,
    deadline: Instant,
    trial_id: Option<Uuid>,
}

/// A trial being recorded.
struct Recording {
    trial_id: Uuid,
    start_tick: u64,
    started_at: String,
    trace: TraceRecorder,
    /// The summary, once the rt thread has ended the trial; the record is written when every
    /// sample up to its end tick has been drained.
    ended: Option<TrialEnd>,
}

pub(super) struct Pump {
    pub site: String,
    pub device: String,
    pub trainer: TrainerKind,
    pub rt: RtHandle,
    pub state: Arc<Mutex<DeviceState>>,
    pub spool: Spool,
    pub delivery: Arc<Notify>,
    pub commands: mpsc::Receiver<CommandRequest>,
    pub outputs: Outputs,
    batcher: FrameBatcher,
    recording: Option<Recording>,
    pending: Option<Pending>,
    samples: Vec<Sample>,
    events: VecDeque<RtEvent>,
    /// Trials finished since start.
    pub trials_finished: u64,
    /// Why the spool could not take the last trial: no new trial starts until a restart, since
    /// a trial that cannot be kept should not be practised.
    spool_broken: Option<String>,
}

impl Pump {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        site: &str,
        device: &str,
        trainer: TrainerKind,
        rt: RtHandle,
        state: Arc<Mutex<DeviceState>>,
        spool: Spool,
        delivery: Arc<Notify>,
        commands: mpsc::Receiver<CommandRequest>,
        outputs: Outputs,
    ) -> Self {
        Pump {
            site: site.to_owned(),
            device: device.to_owned(),
            trainer,
            rt,
            state,
            spool,
            delivery,
            commands,
            outputs,
            batcher: FrameBatcher::new(device),
            recording: None,
            pending: None,
            samples: Vec::with_capacity(4096),
            events: VecDeque::with_capacity(256),
            trials_finished: 0,
            spool_broken: None,
        }
    }

    /// Runs until `stop` is notified. Then ends a trial in progress, records it, and returns.
    pub(super) async fn run(mut self, stop: Arc<Notify>) -> Self {
        let mut every = tokio::time::interval(Duration::from_millis(5));
        every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = every.tick() => self.drain().await,
                Some(req) = self.commands.recv(), if self.pending.is_none() => {
                    self.start_command(req);
                }
                _ = stop.notified() => break,
            }
        }
        // SIGTERM: finish the trial in progress so that nothing practised is lost.
        if self.recording.is_some() {
            let _ = self.rt.send(RtCommand::StopTrial);
            let deadline = Instant::now() + Duration::from_secs(5);
            while self.recording.is_some() && Instant::now() < deadline {
                tokio::time::sleep(Duration::from_millis(5)).await;
                self.drain().await;
            }
        }
        if let Some(mut frame) = self.batcher.flush() {
            frame.first_tick_unix_ns = self.rt.tick_unix_ns(frame.first_tick);
            let _ = self.outputs.trace.put(protocol::encode(&frame)).await;
        }
        self
    }

    /// Validates a command and hands it to the rt thread; replies at once when it is refused.
    fn start_command(&mut self, req: CommandRequest) {
        let nack = |reply: oneshot::Sender<CommandReply>, reason: String| {
            let _ = reply.send(CommandReply {
                v: SCHEMA_VERSION,
                ok: false,
                reason: Some(reason),
                trial_id: None,
            });
        };
        let (rt_cmd, expect, trial_id) = match &req.command {
            Command::SelectCondition {
                condition,
                parameter_set,
                parameter_set_toml,
            } => {
                if condition.trainer() != self.trainer {
                    return nack(
                        req.reply,
                        format!(
                            "condition `{condition}` is for the {} trainer; this is the {} trainer",
                            condition.trainer(),
                            self.trainer
                        ),
                    );
                }
                let set = match params::selected_set(
                    self.trainer,
                    parameter_set.as_deref(),
                    parameter_set_toml.as_deref(),
                ) {
                    Ok(s) => s,
                    Err(e @ params::ParamError::WrongTrainer { .. }) => {
                        return nack(req.reply, e.to_string());
                    }
                    Err(e) => return nack(req.reply, format!("parameter_set: {e}")),
                };
                (
                    RtCommand::SelectCondition {
                        condition: *condition,
                        set: set.id(),
                        params: set.behavior,
                    },
                    Expect::Selected,
                    None,
                )
            }
            Command::StartTrial { trial_id, maneuver } => {
                if let Some(why) = &self.spool_broken {
                    return nack(
                        req.reply,
                        format!("trials are stopped: the spool cannot be written ({why})"),
                    );
                }
                let maneuver = match maneuver.as_deref().map(str::parse::<Maneuver>) {
                    None => None,
                    Some(Ok(m)) => Some(m),
                    Some(Err(e)) => return nack(req.reply, format!("maneuver: {e}")),
                };
                let id = trial_id.unwrap_or_else(Uuid::now_v7);
                (
                    RtCommand::StartTrial {
                        trial_id: id,
                        maneuver,
                    },
                    Expect::Started(id),
                    Some(id),
                )
            }
            Command::StopTrial => (RtCommand::StopTrial, Expect::Ended, None),
            Command::SetJitter { jitter_pct } => {
                if !jitter_pct.is_finite() || !(0.0..=50.0).contains(jitter_pct) {
                    return nack(
                        req.reply,
                        format!("jitter_pct must be between 0 and 50, not {jitter_pct}"),
                    );
                }
                if self.recording.is_some() {
                    return nack(req.reply, "a trial is running; stop it first".into());
                }
                // Accepted without an answering event: the rt thread only refuses values
                // outside the range checked above.
                if self
                    .rt
                    .send(RtCommand::SetJitter {
                        jitter_pct: f64::from(*jitter_pct),
                    })
                    .is_err()
                {
                    return nack(req.reply, "the device is busy; try again".into());
                }
                self.lock_state().jitter_pct = *jitter_pct;
                let _ = req.reply.send(CommandReply {
                    v: SCHEMA_VERSION,
                    ok: true,
                    reason: None,
                    trial_id: None,
                });
                return;
            }
            Command::EStop => (RtCommand::EStop, Expect::EStop, None),
            Command::ResetEStop => (RtCommand::ResetEStop, Expect::EStopReset, None),
        };
        if self.rt.send(rt_cmd).is_err() {
            return nack(req.reply, "the device is busy; try again".into());
        }
        self.pending = Some(Pending {
            expect,
            reply: req.reply,
            deadline: Instant::now() + COMMAND_TIMEOUT,
            trial_id,
        });
    }

    fn lock_state(&self) -> std::sync::MutexGuard<'_, DeviceState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Drains both rings and handles what came out, in tick order.
    async fn drain(&mut self) {
        // Events first: every sample up to the newest event's tick is then in the sample ring
        // (or arrives on the next drain, which `Recording::ended` waits for).
        while let Ok(e) = self.rt.events.pop() {
            self.events.push_back(e);
        }
        self.samples.clear();
        while let Ok(s) = self.rt.samples.pop() {
            self.samples.push(s);
        }
        let samples = std::mem::take(&mut self.samples);
        for s in &samples {
            while self.events.front().is_some_and(|e| e.tick <= s.tick) {
                let e = self.events.pop_front().expect("front exists");
                self.on_event(e).await;
            }
            self.on_sample(s).await;
        }
        self.samples = samples;
        // Events newer than every drained sample (the rt thread raced ahead) wait for their
        // samples, except when the loop is not producing samples at all.
        if self.samples.is_empty() {
            while let Some(e) = self.events.pop_front() {
                self.on_event(e).await;
            }
        }
        self.finish_recording_if_complete().await;
        if let Some(p) = &self.pending
            && Instant::now() > p.deadline
        {
            let p = self.pending.take().expect("checked");
            let _ = p.reply.send(CommandReply {
                v: SCHEMA_VERSION,
                ok: false,
                reason: Some("the device did not answer in time".into()),
                trial_id: None,
            });
        }
        let stats = self.rt.stats();
        let spool_ok = self.spool_broken.is_none();
        let mut st = self.lock_state();
        st.tick = stats.ticks;
        st.estopped = stats.estopped;
        if !stats.faulted && spool_ok {
            st.fault = None;
        }
    }

    async fn on_sample(&mut self, s: &Sample) {
        let ts = TickSample::from_sample(s);
        let trial_id = match &mut self.recording {
            Some(r)
                if s.tick >= r.start_tick
                    && r.ended.as_ref().is_none_or(|e| s.tick <= e.end_tick) =>
            {
                r.trace.push(&ts);
                Some(r.trial_id)
            }
            _ => None,
        };
        if let Some(mut frame) = self.batcher.push(&ts, trial_id) {
            frame.first_tick_unix_ns = self.rt.tick_unix_ns(frame.first_tick);
            if let Err(e) = self.outputs.trace.put(protocol::encode(&frame)).await {
                tracing::debug!("trace frame not published: {e}");
            }
        }
    }

    async fn on_event(&mut self, e: RtEvent) {
        match &e.kind {
            RtEventKind::Fault(f) => {
                tracing::warn!(tick = e.tick, fault = f.as_str(), "fault: torque off");
            }
            RtEventKind::FaultCleared => tracing::info!(tick = e.tick, "fault cleared"),
            _ => {}
        }
        if let Some(kind) = e.kind.protocol_kind() {
            let ev = Event {
                v: SCHEMA_VERSION,
                device: self.device.clone(),
                tick: e.tick,
                kind,
                trial_id: e.trial_id,
                detail: e.kind.detail(),
            };
            if let Err(err) = self.outputs.publish_event(&ev).await {
                tracing::debug!("event not published: {err}");
            }
        }
        let answered = match e.kind {
            RtEventKind::ConditionSelected { condition, set } => {
                let mut st = self.lock_state();
                st.condition = condition;
                st.parameter_set = set.as_str().to_owned();
                drop(st);
                Some((Expect::Selected, true, None))
            }
            RtEventKind::TrialStarted { .. } => {
                let id = e.trial_id.unwrap_or_else(Uuid::now_v7);
                self.recording = Some(Recording {
                    trial_id: id,
                    start_tick: e.tick,
                    started_at: now_rfc3339(),
                    trace: TraceRecorder::new(),
                    ended: None,
                });
                self.lock_state().trial_id = Some(id);
                Some((Expect::Started(id), true, None))
            }
            RtEventKind::TrialEnded(end) => {
                if let Some(r) = &mut self.recording
                    && r.trial_id == end.trial_id
                {
                    r.ended = Some(end);
                }
                self.lock_state().trial_id = None;
                Some((Expect::Ended, true, None))
            }
            RtEventKind::EStop => {
                self.lock_state().estopped = true;
                Some((Expect::EStop, true, None))
            }
            RtEventKind::EStopReset => {
                self.lock_state().estopped = false;
                Some((Expect::EStopReset, true, None))
            }
            RtEventKind::Fault(f) => {
                self.lock_state().fault = Some(f.as_str().to_owned());
                None
            }
            // A refusal answers the pending command only if that command can be refused so:
            // a late refusal of a command whose reply already timed out must not be taken
            // for the next command's.
            RtEventKind::Refused(r) => self
                .pending
                .as_ref()
                .filter(|p| p.expect.refusable_by(r))
                .map(|p| (p.expect, false, Some(r.as_str().replace('_', " ")))),
            _ => None,
        };
        if let Some((what, ok, reason)) = answered
            && let Some(p) = self.pending.take()
        {
            if p.expect == what {
                let _ = p.reply.send(CommandReply {
                    v: SCHEMA_VERSION,
                    ok,
                    reason,
                    trial_id: if ok { p.trial_id } else { None },
                });
            } else {
                self.pending = Some(p);
            }
        }
    }

    /// Writes the record of an ended trial once all its samples are in.
    async fn finish_recording_if_complete(&mut self) {
        let last_tick = self.samples.last().map(|s| s.tick);
        let complete = match &self.recording {
            Some(r) => match &r.ended {
                Some(end) => last_tick.is_none_or(|t| t >= end.end_tick),
                None => false,
            },
            None => false,
        };
        if !complete {
            return;
        }
        let r = self.recording.take().expect("checked");
        let summary = r.ended.expect("checked");
        let (columns, trace_zstd) = r.trace.finish();
        let record = TrialRecord {
            v: SCHEMA_VERSION,
            trial_id: r.trial_id,
            site: self.site.clone(),
            device: self.device.clone(),
            trainer: self.trainer,
            condition: summary.condition,
            parameter_set: summary.parameter_set.as_str().to_owned(),
            jitter_pct: summary.jitter_pct as f32,
            jitter: jitter_map(summary.condition, &summary.jitter_factors),
            maneuver: summary.maneuver,
            started_at: r.started_at,
            first_tick: columns.tick.first().copied().unwrap_or(summary.start_tick),
            last_tick: columns.tick.last().copied().unwrap_or(summary.end_tick),
            sample_count: columns.len() as u64,
            tick_gaps: columns.tick_gaps(),
            summary: wire_summary(&summary, &columns),
            trace_zstd,
        };
        match self.spool.put(&record).await {
            Ok(()) => {
                self.trials_finished += 1;
                tracing::info!(
                    trial = %record.trial_id,
                    condition = %record.condition,
                    samples = record.sample_count,
                    gaps = record.tick_gaps,
                    "trial spooled"
                );
                self.delivery.notify_one();
            }
            // The spool is the only copy: stop taking trials and say so on the bus, rather
            // than practise trials that cannot be kept.
            Err(e) => {
                let why = format!("{e:#}");
                tracing::error!(trial = %record.trial_id, error = %why, "the spool cannot be written: the trial is lost and no new trial will start");
                let ev = Event {
                    v: SCHEMA_VERSION,
                    device: self.device.clone(),
                    tick: record.last_tick,
                    kind: protocol::EventKind::Fault,
                    trial_id: Some(record.trial_id),
                    detail: Some(format!("spool_unwritable: {why}")),
                };
                let _ = self.outputs.publish_event(&ev).await;
                self.lock_state().fault = Some("spool_unwritable".into());
                self.spool_broken = Some(why);
            }
        }
    }
}

fn jitter_map(condition: ConditionId, factors: &[f64; 4]) -> BTreeMap<String, f64> {
    crate::behavior::jitter::keys(condition)
        .iter()
        .zip(factors)
        .filter(|(k, _)| !k.is_empty())
        .map(|(k, f)| ((*k).to_owned(), *f))
        .collect()
}

fn now_rfc3339() -> String {
    time::OffsetDateTime::now_utc()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_else(|_| "1970-01-01T00:00:00Z".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refusal_answers_only_a_command_that_can_be_refused_so() {
        // A stop's late "no trial is running" must not refuse the condition sent after it.
        assert!(!Expect::Selected.refusable_by(Refusal::NoTrial));
        assert!(Expect::Ended.refusable_by(Refusal::NoTrial));
        assert!(Expect::Selected.refusable_by(Refusal::TrialRunning));
        assert!(Expect::Started(Uuid::nil()).refusable_by(Refusal::TrialRunning));
        assert!(!Expect::Ended.refusable_by(Refusal::TrialRunning));
        assert!(!Expect::EStop.refusable_by(Refusal::Faulted));
        assert!(Expect::EStopReset.refusable_by(Refusal::Faulted));
    }
}
