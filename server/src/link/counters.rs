//! What the zenoh side drops, counted by cause and logged once per kind, so that a flood of
//! bad payloads costs a counter increment and never a task or a flooded log.

use protocol::DecodeError;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// Counts of payloads that were dropped, by cause.
#[derive(Debug, Default)]
pub struct IngestCounters {
    pub malformed: AtomicU64,
    pub wrong_version: AtomicU64,
    pub shape: AtomicU64,
    pub bad_key: AtomicU64,
    pub mismatched_state: AtomicU64,
    pub state_unanswered: AtomicU64,
    /// Events and state replies whose seal did not verify against the enrolled key.
    pub bad_seal: AtomicU64,
}

impl IngestCounters {
    pub fn count_decode_error(&self, e: &DecodeError) {
        let c = match e {
            DecodeError::Malformed(_) => &self.malformed,
            DecodeError::WrongVersion { .. } => &self.wrong_version,
            DecodeError::Shape(_) => &self.shape,
        };
        c.fetch_add(1, Ordering::Relaxed);
    }

    /// Total dropped payloads.
    pub fn dropped(&self) -> u64 {
        [
            &self.malformed,
            &self.wrong_version,
            &self.shape,
            &self.bad_key,
            &self.mismatched_state,
            &self.bad_seal,
        ]
        .iter()
        .map(|c| c.load(Ordering::Relaxed))
        .sum()
    }
}

/// Logs the first occurrence of each kind of problem, so a flood of bad payloads cannot flood
/// the log; the counters keep the totals.
#[derive(Default)]
pub(crate) struct LogOnce {
    seen: Mutex<std::collections::HashSet<String>>,
}

impl LogOnce {
    pub(crate) fn warn(&self, kind: &str, message: &str) {
        let mut seen = self.seen.lock().unwrap_or_else(|p| p.into_inner());
        if seen.insert(kind.to_owned()) {
            tracing::warn!(
                kind,
                "{message} (further payloads of this kind are counted, not logged)"
            );
        }
    }
}
