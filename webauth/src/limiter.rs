//! Login rate limiting: attempts are counted per e-mail address and per client address in a
//! sliding window; past the limit, logins are refused (429) until the window moves on.
//!
//! An attempt is counted when it begins ([`LoginLimiter::begin`]), before the password is
//! verified, and forgiven only when it succeeds: N concurrent wrong logins cannot all pass the
//! check before the first failure is recorded.

use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub struct LoginLimiter {
    max_failures: usize,
    window: Duration,
    failures: Mutex<HashMap<String, VecDeque<Instant>>>,
}

/// How many keys may be tracked before old ones are pruned.
const PRUNE_AT: usize = 10_000;

/// An attempt counted by [`LoginLimiter::begin`]; it stays counted unless it succeeds.
#[derive(Debug, Clone, Copy)]
#[must_use]
pub struct Attempt {
    at: Instant,
}

impl LoginLimiter {
    pub fn new(max_failures: u32, window: Duration) -> Self {
        LoginLimiter {
            max_failures: usize::try_from(max_failures).unwrap_or(usize::MAX).max(1),
            window,
            failures: Mutex::new(HashMap::new()),
        }
    }

    /// Counts an attempt under every key, unless one is over the limit already:
    /// `Err(retry_after)` then, and nothing is counted. The check and the count are one step.
    pub fn begin(&self, keys: &[String]) -> Result<Attempt, Duration> {
        let now = Instant::now();
        let mut map = self.failures.lock().unwrap_or_else(|p| p.into_inner());
        Self::over(&mut map, keys, now, self.max_failures, self.window).map_or(Ok(()), Err)?;
        Self::prune(&mut map, now, self.window);
        for k in keys {
            map.entry(k.clone()).or_default().push_back(now);
        }
        Ok(Attempt { at: now })
    }

    /// The attempt succeeded: it no longer counts under any key, and `forgive` (the e-mail
    /// address) is cleared of its earlier failures.
    pub fn succeeded(&self, keys: &[String], attempt: Attempt, forgive: Option<&str>) {
        let mut map = self.failures.lock().unwrap_or_else(|p| p.into_inner());
        for k in keys {
            if let Some(q) = map.get_mut(k)
                && let Some(i) = q.iter().rposition(|t| *t == attempt.at)
            {
                q.remove(i);
            }
        }
        if let Some(k) = forgive {
            map.remove(k);
        }
    }

    /// `Err(retry_after)` when any of the keys is over the limit.
    #[cfg(test)]
    pub fn check(&self, keys: &[String]) -> Result<(), Duration> {
        let now = Instant::now();
        let mut map = self.failures.lock().unwrap_or_else(|p| p.into_inner());
        Self::over(&mut map, keys, now, self.max_failures, self.window).map_or(Ok(()), Err)
    }

    fn over(
        map: &mut HashMap<String, VecDeque<Instant>>,
        keys: &[String],
        now: Instant,
        max_failures: usize,
        window: Duration,
    ) -> Option<Duration> {
        let mut wait = None::<Duration>;
        for k in keys {
            if let Some(q) = map.get_mut(k) {
                Self::expire(q, now, window);
                if q.len() >= max_failures {
                    let oldest = q.front().copied().unwrap_or(now);
                    let retry = window.saturating_sub(now.duration_since(oldest));
                    wait = Some(wait.map_or(retry, |w| w.max(retry)));
                }
            }
        }
        wait
    }

    fn prune(map: &mut HashMap<String, VecDeque<Instant>>, now: Instant, window: Duration) {
        if map.len() > PRUNE_AT {
            map.retain(|_, q| {
                Self::expire(q, now, window);
                !q.is_empty()
            });
        }
    }

    fn expire(q: &mut VecDeque<Instant>, now: Instant, window: Duration) {
        while q.front().is_some_and(|t| now.duration_since(*t) >= window) {
            q.pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_after_the_limit_and_forgives_on_success() {
        let l = LoginLimiter::new(2, Duration::from_secs(60));
        let keys = vec!["email:a".to_string(), "ip:1".to_string()];
        assert!(l.check(&keys).is_ok());
        let _failed = l.begin(&keys).unwrap();
        assert!(l.check(&keys).is_ok());
        let _failed = l.begin(&keys).unwrap();
        assert!(l.check(&keys).is_err());
        assert!(l.begin(&keys).is_err(), "past the limit nothing is tried");
        assert!(l.check(&["email:b".to_string()]).is_ok());
        l.succeeded(&[], Attempt { at: Instant::now() }, Some("email:a"));
        // The client address is still over its limit.
        assert!(l.check(&keys).is_err());
        assert!(l.check(&["email:a".to_string()]).is_ok());
    }

    #[test]
    fn attempts_count_before_they_are_verified() {
        // Ten concurrent attempts, none verified yet: only the limit's worth begin.
        let l = LoginLimiter::new(3, Duration::from_secs(60));
        let keys = vec!["email:a".to_string()];
        let begun = (0..10).filter(|_| l.begin(&keys).is_ok()).count();
        assert_eq!(begun, 3);
    }

    #[test]
    fn a_successful_attempt_does_not_count_against_its_address() {
        let l = LoginLimiter::new(2, Duration::from_secs(60));
        for user in ["a", "b", "c", "d"] {
            let keys = vec![format!("email:{user}"), "ip:1".to_string()];
            let ok = l.begin(&keys).unwrap();
            l.succeeded(&keys, ok, Some(&keys[0]));
        }
        assert!(l.check(&["ip:1".to_string()]).is_ok());
    }

    #[test]
    fn the_window_moves_on() {
        let l = LoginLimiter::new(1, Duration::from_millis(20));
        let keys = vec!["k".to_string()];
        let _failed = l.begin(&keys).unwrap();
        assert!(l.check(&keys).is_err());
        std::thread::sleep(Duration::from_millis(30));
        assert!(l.check(&keys).is_ok());
    }
}
