//! Sealing and opening `protocol::Sealed` messages with Ed25519 (RFC 8032, `ed25519-dalek`).

use ed25519_dalek::{Signature, Signer as _, SigningKey, VerifyingKey};
use protocol::SCHEMA_VERSION;
use protocol::sealed::{Sealed, signed_bytes};
use std::collections::{HashMap, VecDeque};
use uuid::Uuid;

/// Why a sealed message was not believed. [`SealError::kind`] names the counter it goes to.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SealError {
    #[error("signed by `{found}` where `{expected}` was expected")]
    WrongSigner { expected: String, found: String },
    #[error("`{0}` is not enrolled")]
    UnknownSigner(String),
    #[error("`{0}` was revoked")]
    Revoked(String),
    #[error("the signature does not verify")]
    BadSignature,
    #[error("sealed {age_ms} ms from now, outside the accepted window")]
    Stale { age_ms: i64 },
    #[error("a nonce seen before: a replay")]
    Replayed,
}

impl SealError {
    pub fn kind(&self) -> &'static str {
        match self {
            SealError::WrongSigner { .. } => "wrong_signer",
            SealError::UnknownSigner(_) => "not_enrolled",
            SealError::Revoked(_) => "revoked",
            SealError::BadSignature => "bad_signature",
            SealError::Stale { .. } => "stale",
            SealError::Replayed => "replayed",
        }
    }
}

/// Where a receiver finds the enrolled public key of a signer.
pub trait Keyring {
    fn key_of(&self, signer: &str) -> Result<VerifyingKey, SealError>;
}

impl Keyring for HashMap<String, VerifyingKey> {
    fn key_of(&self, signer: &str) -> Result<VerifyingKey, SealError> {
        self.get(signer)
            .copied()
            .ok_or_else(|| SealError::UnknownSigner(signer.to_owned()))
    }
}

/// One party's signing key, under the name its certificate carries.
#[derive(Clone)]
pub struct Signer {
    name: String,
    key: SigningKey,
}

impl std::fmt::Debug for Signer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Signer")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl Signer {
    pub fn new(name: String, key: SigningKey) -> Self {
        Signer { name, key }
    }

    /// A new random key under `name` (enrolment, tests).
    pub fn generate(name: String) -> Self {
        Signer::new(name, SigningKey::generate(&mut rand::rngs::OsRng))
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn verifying_key(&self) -> VerifyingKey {
        self.key.verifying_key()
    }

    pub(crate) fn signing_key(&self) -> &SigningKey {
        &self.key
    }

    /// Seals `body` for the zenoh key `key_expr`, with a new nonce.
    pub fn seal(&self, key_expr: &str, body: Vec<u8>) -> Sealed {
        self.seal_with_nonce(key_expr, body, Uuid::now_v7())
    }

    /// Seals a reply: it carries the nonce of the request it answers.
    pub fn seal_with_nonce(&self, key_expr: &str, body: Vec<u8>, nonce: Uuid) -> Sealed {
        let at_unix_ms = now_unix_ms();
        let sig = self.key.sign(&signed_bytes(
            key_expr, &self.name, at_unix_ms, nonce, &body,
        ));
        Sealed {
            v: SCHEMA_VERSION,
            signer: self.name.clone(),
            at_unix_ms,
            nonce,
            body,
            sig: sig.to_bytes().to_vec(),
        }
    }
}

/// Checks that `sealed` was signed by `expected_signer`, whose enrolled key `keyring` holds,
/// for `key_expr`; returns the body to decode.
pub fn open<'a>(
    sealed: &'a Sealed,
    key_expr: &str,
    expected_signer: &str,
    keyring: &impl Keyring,
) -> Result<&'a [u8], SealError> {
    if sealed.signer != expected_signer {
        return Err(SealError::WrongSigner {
            expected: expected_signer.to_owned(),
            found: sealed.signer.clone(),
        });
    }
    let key = keyring.key_of(&sealed.signer)?;
    let sig_bytes: [u8; 64] = sealed
        .sig
        .as_slice()
        .try_into()
        .map_err(|_| SealError::BadSignature)?;
    let sig = Signature::from_bytes(&sig_bytes);
    let msg = signed_bytes(
        key_expr,
        &sealed.signer,
        sealed.at_unix_ms,
        sealed.nonce,
        &sealed.body,
    );
    key.verify_strict(&msg, &sig)
        .map_err(|_| SealError::BadSignature)?;
    Ok(&sealed.body)
}

/// Refuses commands sealed too long ago (or in the future) and nonces seen before: what a
/// command's receiver keeps so a recorded `reset_e_stop` cannot be played again.
pub struct ReplayGuard {
    window_ms: u64,
    capacity: usize,
    seen: HashMap<Uuid, u64>,
    order: VecDeque<(Uuid, u64)>,
}

impl ReplayGuard {
    pub fn new(window_ms: u64, capacity: usize) -> Self {
        ReplayGuard {
            window_ms,
            capacity,
            seen: HashMap::new(),
            order: VecDeque::new(),
        }
    }

    pub fn check(&mut self, sealed: &Sealed, now_ms: u64) -> Result<(), SealError> {
        let age_ms = now_ms as i64 - sealed.at_unix_ms as i64;
        if age_ms.unsigned_abs() > self.window_ms {
            return Err(SealError::Stale { age_ms });
        }
        while let Some(&(n, at)) = self.order.front() {
            if now_ms.saturating_sub(at) > self.window_ms || self.order.len() >= self.capacity {
                self.order.pop_front();
                self.seen.remove(&n);
            } else {
                break;
            }
        }
        if self.seen.contains_key(&sealed.nonce) {
            return Err(SealError::Replayed);
        }
        self.seen.insert(sealed.nonce, sealed.at_unix_ms);
        self.order.push_back((sealed.nonce, sealed.at_unix_ms));
        Ok(())
    }
}

/// A public signing key as stored in the server's database and in credential files.
pub fn public_key_hex(key: &VerifyingKey) -> String {
    key.as_bytes().iter().map(|b| format!("{b:02x}")).collect()
}

pub fn public_key_from_hex(hex: &str) -> Option<VerifyingKey> {
    let hex = hex.trim();
    if hex.len() != 64 || !hex.is_ascii() {
        return None;
    }
    let mut bytes = [0u8; 32];
    for (i, b) in bytes.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).ok()?;
    }
    VerifyingKey::from_bytes(&bytes).ok()
}

pub fn now_unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring(s: &Signer) -> HashMap<String, VerifyingKey> {
        [(s.name().to_owned(), s.verifying_key())]
            .into_iter()
            .collect()
    }

    #[test]
    fn a_sealed_body_opens_only_on_its_key_and_for_its_signer() {
        let dev = Signer::generate("demo/arm-1".into());
        let keys = ring(&dev);
        let s = dev.seal("nmt/v1/demo/arm-1/trial", b"record".to_vec());
        assert_eq!(
            open(&s, "nmt/v1/demo/arm-1/trial", "demo/arm-1", &keys).unwrap(),
            b"record"
        );
        assert_eq!(
            open(&s, "nmt/v1/demo/arm-2/trial", "demo/arm-1", &keys).unwrap_err(),
            SealError::BadSignature
        );
        assert!(matches!(
            open(&s, "nmt/v1/demo/arm-1/trial", "demo/arm-2", &keys).unwrap_err(),
            SealError::WrongSigner { .. }
        ));
    }

    #[test]
    fn tampering_and_strangers_are_refused() {
        let dev = Signer::generate("demo/arm-1".into());
        let keys = ring(&dev);
        let mut s = dev.seal("k", b"record".to_vec());
        s.body[0] ^= 1;
        assert_eq!(
            open(&s, "k", "demo/arm-1", &keys).unwrap_err(),
            SealError::BadSignature
        );
        let mut s = dev.seal("k", b"record".to_vec());
        s.sig.truncate(10);
        assert_eq!(
            open(&s, "k", "demo/arm-1", &keys).unwrap_err(),
            SealError::BadSignature
        );
        // Same name, another key: an impostor.
        let impostor = Signer::generate("demo/arm-1".into());
        let s = impostor.seal("k", b"record".to_vec());
        assert_eq!(
            open(&s, "k", "demo/arm-1", &keys).unwrap_err(),
            SealError::BadSignature
        );
        let stranger = Signer::generate("demo/arm-9".into());
        let s = stranger.seal("k", b"x".to_vec());
        assert_eq!(
            open(&s, "k", "demo/arm-9", &keys).unwrap_err().kind(),
            "not_enrolled"
        );
    }

    #[test]
    fn replays_and_stale_seals_are_refused() {
        let srv = Signer::generate("server.demo".into());
        let mut guard = ReplayGuard::new(30_000, 1024);
        let s = srv.seal("k", b"e_stop".to_vec());
        let now = now_unix_ms();
        guard.check(&s, now).unwrap();
        assert_eq!(guard.check(&s, now).unwrap_err(), SealError::Replayed);
        let old = srv.seal("k", b"e_stop".to_vec());
        assert_eq!(guard.check(&old, now + 60_000).unwrap_err().kind(), "stale");
    }

    #[test]
    fn public_keys_round_trip_as_hex() {
        let s = Signer::generate("x".into());
        let hex = public_key_hex(&s.verifying_key());
        assert_eq!(public_key_from_hex(&hex), Some(s.verifying_key()));
        assert_eq!(public_key_from_hex("zz"), None);
        assert_eq!(public_key_from_hex(&"g".repeat(64)), None);
    }
}
