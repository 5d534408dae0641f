//! Pseudonymous participant ids for study exports: `S-` + the first 12 bytes (hex) of
//! HMAC-SHA256(study secret, "nmt-participant:" + user id). The secret is per study, made on
//! the first export and kept server-side (`study_export_keys`), so the same participant has
//! the same id in every download of that study and different ids in different studies, and
//! nobody without the secret can link an id back to a user by hashing candidate ids.

use hmac::{Hmac, Mac};
use sha2::Sha256;

pub fn participant_id(secret: &[u8], user_id: &str) -> String {
    // HMAC takes keys of any length, so this never fails.
    let Ok(mut mac) = Hmac::<Sha256>::new_from_slice(secret) else {
        return "S-invalid-key".to_owned();
    };
    mac.update(b"nmt-participant:");
    mac.update(user_id.as_bytes());
    let tag = mac.finalize().into_bytes();
    let mut out = String::from("S-");
    for b in &tag[..12] {
        out.push_str(&format!("{b:02x}"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyed_stable_and_distinct() {
        let k1 = [7_u8; 32];
        let k2 = [8_u8; 32];
        let a = participant_id(&k1, "12");
        assert_eq!(a, participant_id(&k1, "12"));
        assert_ne!(a, participant_id(&k1, "13"));
        assert_ne!(a, participant_id(&k2, "12"));
        assert_eq!(a.len(), 2 + 24);
        assert!(!a.contains("12"));
    }

    #[test]
    fn matches_rfc_4231_style_hmac() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?".
        let mut mac = Hmac::<Sha256>::new_from_slice(b"Jefe").unwrap();
        mac.update(b"what do ya want for nothing?");
        let hex: String = mac
            .finalize()
            .into_bytes()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(
            hex,
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }
}
