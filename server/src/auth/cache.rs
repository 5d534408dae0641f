//! A short-lived, bounded in-memory cache of session lookups, so that a busy reader (a page
//! polling its history, the load a cohort dashboard makes) does not cost a database query per
//! request just to learn who it is.
//!
//! Staleness is bounded by [`SessionCache::TTL`]: an entry is trusted for at most that long
//! after it was read from `auth_sessions`. Logging out evicts the session at once, and a
//! change to a user evicts every session of that user, so the cache never outlives a logout
//! and never serves a changed profile. Expiry of a session is checked by the query the cache
//! fronts, so a session may live at most `TTL` past its expiry instant.

use super::Actor;
use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub struct SessionCache {
    entries: Mutex<HashMap<String, (Actor, Instant)>>,
}

impl Default for SessionCache {
    fn default() -> Self {
        SessionCache {
            entries: Mutex::new(HashMap::new()),
        }
    }
}

impl SessionCache {
    /// How long a looked-up session is trusted without asking the database again.
    pub const TTL: Duration = Duration::from_secs(2);
    /// At most this many sessions are held; when full, the cache starts over.
    pub const CAPACITY: usize = 50_000;

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, (Actor, Instant)>> {
        self.entries.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The cached actor of a session digest, if it was read less than `TTL` ago.
    pub fn get(&self, digest: &str) -> Option<Actor> {
        let map = self.lock();
        map.get(digest)
            .filter(|(_, at)| at.elapsed() < Self::TTL)
            .map(|(a, _)| a.clone())
    }

    pub fn put(&self, digest: &str, actor: &Actor) {
        let mut map = self.lock();
        if map.len() >= Self::CAPACITY {
            map.retain(|_, (_, at)| at.elapsed() < Self::TTL);
            if map.len() >= Self::CAPACITY {
                map.clear();
            }
        }
        map.insert(digest.to_owned(), (actor.clone(), Instant::now()));
    }

    /// Forgets one session (logout).
    pub fn evict(&self, digest: &str) {
        self.lock().remove(digest);
    }

    /// Forgets every session of a user (their profile or password changed).
    pub fn evict_user(&self, user_id: i64) {
        self.lock().retain(|_, (a, _)| a.user_id != user_id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::Role;

    fn actor(user_id: i64) -> Actor {
        Actor {
            user_id,
            email: format!("u{user_id}@x.test"),
            name: "U".into(),
            role: Role::Student,
            site_id: 1,
            site_code: "demo".into(),
            csrf_token: "t".into(),
            session_digest: format!("d{user_id}"),
        }
    }

    #[test]
    fn a_session_is_served_from_memory_until_evicted() {
        let c = SessionCache::default();
        assert!(c.get("d1").is_none());
        c.put("d1", &actor(1));
        c.put("d2", &actor(2));
        assert_eq!(c.get("d1").map(|a| a.user_id), Some(1));
        c.evict("d1");
        assert!(c.get("d1").is_none());
        c.evict_user(2);
        assert!(c.get("d2").is_none());
    }

    #[test]
    fn entries_older_than_the_ttl_are_not_served() {
        let c = SessionCache::default();
        c.put("d1", &actor(1));
        if let Some((_, at)) = c.lock().get_mut("d1") {
            *at -= SessionCache::TTL + Duration::from_millis(1);
        }
        assert!(c.get("d1").is_none());
    }
}
