//! Login rate limiting: failed attempts are counted per e-mail address and per client address
//! in a sliding window; past the limit, logins are refused (429) until the window moves on.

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

impl LoginLimiter {
    pub fn new(max_failures: u32, window: Duration) -> Self {
        LoginLimiter {
            max_failures: usize::try_from(max_failures).unwrap_or(usize::MAX).max(1),
            window,
            failures: Mutex::new(HashMap::new()),
        }
    }

    /// `Err(retry_after)` when any of the keys is over the limit.
    pub fn check(&self, keys: &[String]) -> Result<(), Duration> {
        let now = Instant::now();
        let mut map = self.failures.lock().unwrap_or_else(|p| p.into_inner());
        let mut wait = None::<Duration>;
        for k in keys {
            if let Some(q) = map.get_mut(k) {
                Self::expire(q, now, self.window);
                if q.len() >= self.max_failures {
                    let oldest = q.front().copied().unwrap_or(now);
                    let retry = self.window.saturating_sub(now.duration_since(oldest));
                    wait = Some(wait.map_or(retry, |w| w.max(retry)));
                }
            }
        }
        wait.map_or(Ok(()), Err)
    }

    pub fn record_failure(&self, keys: &[String]) {
        let now = Instant::now();
        let mut map = self.failures.lock().unwrap_or_else(|p| p.into_inner());
        if map.len() > PRUNE_AT {
            let window = self.window;
            map.retain(|_, q| {
                Self::expire(q, now, window);
                !q.is_empty()
            });
        }
        for k in keys {
            map.entry(k.clone()).or_default().push_back(now);
        }
    }

    pub fn record_success(&self, key: &str) {
        let mut map = self.failures.lock().unwrap_or_else(|p| p.into_inner());
        map.remove(key);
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
        l.record_failure(&keys);
        assert!(l.check(&keys).is_ok());
        l.record_failure(&keys);
        assert!(l.check(&keys).is_err());
        assert!(l.check(&["email:b".to_string()]).is_ok());
        l.record_success("email:a");
        // The client address is still over its limit.
        assert!(l.check(&keys).is_err());
        assert!(l.check(&["email:a".to_string()]).is_ok());
    }

    #[test]
    fn the_window_moves_on() {
        let l = LoginLimiter::new(1, Duration::from_millis(20));
        let keys = vec!["k".to_string()];
        l.record_failure(&keys);
        assert!(l.check(&keys).is_err());
        std::thread::sleep(Duration::from_millis(30));
        assert!(l.check(&keys).is_ok());
    }
}
