//! The enrolled signing keys, as the zenoh side checks sealed records against them, and the
//! sites this server serves.
//!
//! Read from `device_enrolments` at start and again whenever the table changes (checked every
//! two seconds), so `server device enroll` and `revoke`, run beside a running server, take
//! effect on sealed records without a restart.

use ed25519_dalek::VerifyingKey;
use identity::{Keyring, SealError};
use protocol::keys::PREFIX;
use protocol::sealed::device_name;
use sqlx::SqlitePool;
use std::collections::{HashMap, HashSet};
use std::sync::{Arc, RwLock};
use std::time::Duration;

#[derive(Clone, Default)]
pub(crate) struct Enrolled {
    inner: Arc<RwLock<Keys>>,
}

#[derive(Default)]
struct Keys {
    current: HashMap<String, VerifyingKey>,
    /// Names whose latest enrolment is revoked (not rotated), for a clearer refusal.
    revoked: HashSet<String>,
    generation: (i64, i64),
}

impl Keyring for Enrolled {
    fn key_of(&self, signer: &str) -> Result<VerifyingKey, SealError> {
        let keys = self.inner.read().unwrap_or_else(|p| p.into_inner());
        if let Some(k) = keys.current.get(signer) {
            return Ok(*k);
        }
        if keys.revoked.contains(signer) {
            return Err(SealError::Revoked(signer.to_owned()));
        }
        Err(SealError::UnknownSigner(signer.to_owned()))
    }
}

impl Enrolled {
    /// Reads the table again if it changed; true when it did.
    pub(crate) async fn refresh(&self, db: &SqlitePool) -> anyhow::Result<bool> {
        let generation = crate::db::enrolments::generation(db).await?;
        if self
            .inner
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .generation
            == generation
            && generation != (0, 0)
        {
            return Ok(false);
        }
        let rows = crate::db::enrolments::list(db).await?;
        let mut keys = Keys {
            generation,
            ..Default::default()
        };
        for r in rows {
            let name = device_name(&r.site_code, &r.device_code);
            if r.revoked_at_ms.is_none() {
                match identity::public_key_from_hex(&r.signing_key_hex) {
                    Some(k) => {
                        keys.revoked.remove(&name);
                        keys.current.insert(name, k);
                    }
                    None => {
                        tracing::error!(device = %name, "an enrolled key is not a valid Ed25519 key; ignored")
                    }
                }
            } else if r.revoked_reason.as_deref() != Some("rotated") {
                keys.current.remove(&name);
                keys.revoked.insert(name);
            }
        }
        *self.inner.write().unwrap_or_else(|p| p.into_inner()) = keys;
        Ok(true)
    }

    /// The devices currently enrolled at `sites`, for the access policy.
    pub(crate) fn devices(&self, sites: &SiteScope) -> Vec<(String, String)> {
        let keys = self.inner.read().unwrap_or_else(|p| p.into_inner());
        let mut out: Vec<(String, String)> = keys
            .current
            .keys()
            .filter_map(|n| n.split_once('/'))
            .filter(|(s, _)| sites.serves(s))
            .map(|(s, d)| (s.to_owned(), d.to_owned()))
            .collect();
        out.sort();
        out
    }

    /// Keeps the keys current until the process ends.
    pub(crate) fn spawn_refresh(&self, db: SqlitePool) {
        let me = self.clone();
        tokio::spawn(async move {
            let mut every = tokio::time::interval(Duration::from_secs(2));
            loop {
                every.tick().await;
                match me.refresh(&db).await {
                    Ok(true) => tracing::info!("device enrolments changed; keys reloaded"),
                    Ok(false) => {}
                    Err(e) => tracing::warn!(error = %e, "cannot read the device enrolments"),
                }
            }
        });
    }
}

/// The sites a server hears. With one site its zenoh declarations name it; with several they
/// use a wildcard and what is not ours is dropped unanswered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct SiteScope {
    sites: Vec<String>,
}

impl SiteScope {
    pub(crate) fn new(sites: Vec<String>) -> Self {
        SiteScope { sites }
    }

    pub(crate) fn serves(&self, site: &str) -> bool {
        self.sites.iter().any(|s| s == site)
    }

    /// The key expression of `leaf` on every device of the served sites.
    pub(crate) fn key(&self, leaf: &str) -> String {
        match self.sites.as_slice() {
            [one] => format!("{PREFIX}/{one}/*/{leaf}"),
            _ => format!("{PREFIX}/*/*/{leaf}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_site_is_named_several_use_a_wildcard() {
        let one = SiteScope::new(vec!["demo".into()]);
        assert_eq!(one.key("trial"), "nmt/v1/demo/*/trial");
        assert!(one.serves("demo") && !one.serves("other"));
        let two = SiteScope::new(vec!["a".into(), "b".into()]);
        assert_eq!(two.key("trace"), "nmt/v1/*/*/trace");
    }
}
