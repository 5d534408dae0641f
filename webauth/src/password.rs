//! Argon2id password hashing. Hashing is slow on purpose, so it runs on the blocking pool,
//! and at most [`CONCURRENT_HASHES`] at once: each takes `memory_kib` of memory (19 MiB), and a
//! burst of logins must not take the machine's memory or every blocking thread.

use anyhow::Context;
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString};
use argon2::{Algorithm, Argon2, Params, Version};

/// Argon2id cost parameters.
#[derive(Debug, Clone, Copy)]
pub struct HashParams {
    pub memory_kib: u32,
    pub iterations: u32,
}

impl HashParams {
    fn hasher(self) -> anyhow::Result<Argon2<'static>> {
        let params = Params::new(self.memory_kib, self.iterations, 1, None)
            .map_err(|e| anyhow::anyhow!("invalid argon2 parameters: {e}"))?;
        Ok(Argon2::new(Algorithm::Argon2id, Version::V0x13, params))
    }
}

/// How many hashes (or verifications) run at once; the others wait their turn.
pub const CONCURRENT_HASHES: usize = 2;

static HASHING: tokio::sync::Semaphore = tokio::sync::Semaphore::const_new(CONCURRENT_HASHES);

/// Hashes a password into a PHC string (`$argon2id$v=19$m=…`).
pub async fn hash(password: String, params: HashParams) -> anyhow::Result<String> {
    let _turn = HASHING
        .acquire()
        .await
        .context("the hashing gate is closed")?;
    tokio::task::spawn_blocking(move || {
        let salt = SaltString::generate(&mut rand::rngs::OsRng);
        params
            .hasher()?
            .hash_password(password.as_bytes(), &salt)
            .map(|h| h.to_string())
            .map_err(|e| anyhow::anyhow!("failed to hash a password: {e}"))
    })
    .await
    .context("the hashing task failed")?
}

/// Checks a password against a stored PHC string. With no stored hash (unknown user, or an
/// invitation not yet accepted) a dummy hash is checked instead, so timing does not tell.
pub async fn verify(
    password: String,
    stored: Option<String>,
    params: HashParams,
) -> anyhow::Result<bool> {
    let _turn = HASHING
        .acquire()
        .await
        .context("the hashing gate is closed")?;
    tokio::task::spawn_blocking(move || {
        let hasher = params.hasher()?;
        match stored {
            Some(phc) => {
                let parsed = PasswordHash::new(&phc)
                    .map_err(|e| anyhow::anyhow!("a stored password hash is malformed: {e}"))?;
                // The stored hash carries its own parameters; verify with them.
                Ok(Argon2::default()
                    .verify_password(password.as_bytes(), &parsed)
                    .is_ok())
            }
            None => {
                let salt = SaltString::generate(&mut rand::rngs::OsRng);
                let _ = hasher.hash_password(password.as_bytes(), &salt);
                Ok(false)
            }
        }
    })
    .await
    .context("the verifying task failed")?
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHEAP: HashParams = HashParams {
        memory_kib: 256,
        iterations: 1,
    };

    #[tokio::test]
    async fn hashes_verify_only_their_password() {
        let h = hash("correct horse".into(), CHEAP).await.unwrap();
        assert!(h.starts_with("$argon2id$"));
        assert!(
            verify("correct horse".into(), Some(h.clone()), CHEAP)
                .await
                .unwrap()
        );
        assert!(!verify("wrong".into(), Some(h), CHEAP).await.unwrap());
        assert!(!verify("x".into(), None, CHEAP).await.unwrap());
    }
}
