//! Domain types, parsed once at the edge: a value of one of these types is valid by
//! construction. Each deserialises through its `parse`, so a JSON rejection names the field.

use protocol::UnknownValue;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use utoipa::ToSchema;

/// Why a raw value is not a valid domain value. The field is filled in by the caller (serde's
/// path, or the extractor) so the message itself stays field-agnostic.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct DomainError(pub String);

fn err(msg: impl Into<String>) -> DomainError {
    DomainError(msg.into())
}

macro_rules! string_newtype {
    ($name:ident) => {
        impl $name {
            pub fn as_str(&self) -> &str {
                &self.0
            }
        }
        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }
        impl TryFrom<String> for $name {
            type Error = DomainError;
            fn try_from(s: String) -> Result<Self, DomainError> {
                $name::parse(&s)
            }
        }
        impl From<$name> for String {
            fn from(v: $name) -> String {
                v.0
            }
        }
    };
}

/// A lower-cased e-mail address with one `@`, a non-empty local part and a dotted domain.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(try_from = "String", into = "String")]
#[schema(value_type = String, format = "email")]
pub struct Email(String);
string_newtype!(Email);

impl Email {
    pub fn parse(raw: &str) -> Result<Self, DomainError> {
        let s = raw.trim().to_lowercase();
        let bad = || err(format!("`{raw}` is not an e-mail address"));
        if s.len() > 254 || s.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(bad());
        }
        let (local, domain) = s.split_once('@').ok_or_else(bad)?;
        if local.is_empty()
            || domain.contains('@')
            || !domain.contains('.')
            || domain.starts_with('.')
            || domain.ends_with('.')
        {
            return Err(bad());
        }
        Ok(Email(s))
    }
}

/// A password as typed: 1–1024 bytes (the upper bound keeps hashing cheap to refuse).
#[derive(Clone, Deserialize, ToSchema)]
#[serde(try_from = "String")]
#[schema(value_type = String, format = Password)]
pub struct Password(String);

impl Password {
    pub fn parse(raw: &str) -> Result<Self, DomainError> {
        if raw.is_empty() {
            return Err(err("the password is empty"));
        }
        if raw.len() > 1024 {
            return Err(err("the password is longer than 1024 bytes"));
        }
        Ok(Password(raw.to_owned()))
    }
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for Password {
    type Error = DomainError;
    fn try_from(s: String) -> Result<Self, DomainError> {
        Password::parse(&s)
    }
}

impl fmt::Debug for Password {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Password(***)")
    }
}

/// A new password chosen by a user: at least 8 characters.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(try_from = "String")]
#[schema(value_type = String, format = Password)]
pub struct NewPassword(Password);

/// The shortest password one may choose.
pub const MIN_PASSWORD_CHARS: usize = 12;

/// Passwords of at least [`MIN_PASSWORD_CHARS`] that are still among the first guessed
/// (breach lists' most common), refused whatever their case.
const COMMON_PASSWORDS: &[&str] = &[
    "123456789012",
    "1234567890123",
    "12345678901234",
    "123456123456",
    "111111111111",
    "000000000000",
    "123123123123",
    "qwertyuiopas",
    "qwertyuiop123",
    "qwerty123456",
    "1q2w3e4r5t6y",
    "1qaz2wsx3edc",
    "abcdefghijkl",
    "abc123abc123",
    "password1234",
    "password12345",
    "password123!",
    "passwordpassword",
    "iloveyou1234",
    "letmein12345",
    "welcome12345",
    "welcome123456",
    "administrator",
    "adminadmin123",
    "changeme1234",
    "trustno1trustno1",
    "monkey123456",
    "football1234",
    "baseball1234",
    "sunshine1234",
    "princess1234",
    "dragon123456",
    "superman1234",
    "starwars1234",
    "whatever1234",
    "hospital1234",
    "hospital12345",
    "neurology123",
    "doctor123456",
    "nurse1234567",
    "correcthorsebatterystaple",
];

impl NewPassword {
    pub fn parse(raw: &str) -> Result<Self, DomainError> {
        if raw.chars().count() < MIN_PASSWORD_CHARS {
            return Err(err("choose a password of at least 12 characters"));
        }
        let folded = raw.to_lowercase();
        let one_char = raw.chars().all(|c| raw.starts_with(c));
        if one_char || COMMON_PASSWORDS.contains(&folded.as_str()) {
            return Err(err(
                "this password is among the most commonly guessed: choose another",
            ));
        }
        Ok(NewPassword(Password::parse(raw)?))
    }
    pub fn expose(&self) -> &str {
        self.0.expose()
    }
}

impl TryFrom<String> for NewPassword {
    type Error = DomainError;
    fn try_from(s: String) -> Result<Self, DomainError> {
        NewPassword::parse(&s)
    }
}

/// A site or device code: the zenoh key chunk rules (1–64 of `a-z 0-9 - _`).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(try_from = "String", into = "String")]
#[schema(value_type = String, pattern = "^[a-z0-9_-]{1,64}$")]
pub struct SiteCode(String);
string_newtype!(SiteCode);

fn is_key_chunk(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-' || b == b'_')
}

impl SiteCode {
    pub fn parse(raw: &str) -> Result<Self, DomainError> {
        if is_key_chunk(raw) {
            Ok(SiteCode(raw.to_owned()))
        } else {
            Err(err(format!(
                "`{raw}` is not a code: use 1–64 characters from a–z, 0–9, `-` and `_`"
            )))
        }
    }
}

/// A short code for an instrument, item, study or parameter set (same rules as [`SiteCode`]).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(try_from = "String", into = "String")]
#[schema(value_type = String, pattern = "^[a-z0-9_-]{1,64}$")]
pub struct Code(String);
string_newtype!(Code);

impl Code {
    pub fn parse(raw: &str) -> Result<Self, DomainError> {
        SiteCode::parse(raw).map(|c| Code(c.0))
    }
}

/// Free text shown to people (names, titles, prompts): trimmed, 1–500 characters, no control
/// characters.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(try_from = "String", into = "String")]
#[schema(value_type = String)]
pub struct Text(String);
string_newtype!(Text);

impl Text {
    pub fn parse(raw: &str) -> Result<Self, DomainError> {
        let s = raw.trim();
        if s.is_empty() {
            return Err(err("must not be empty"));
        }
        if s.chars().count() > 500 {
            return Err(err("must be at most 500 characters"));
        }
        if s.chars().any(|c| c.is_control() && c != '\n') {
            return Err(err("must not contain control characters"));
        }
        Ok(Text(s.to_owned()))
    }
}

/// A point on a five-point Likert scale, 1–5.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(try_from = "i64", into = "i64")]
#[schema(value_type = i64)]
pub struct LikertScore(u8);

impl LikertScore {
    pub fn parse(raw: i64) -> Result<Self, DomainError> {
        match u8::try_from(raw) {
            Ok(v @ 1..=5) => Ok(LikertScore(v)),
            _ => Err(err(format!("a Likert score is 1–5, not {raw}"))),
        }
    }
    pub fn get(self) -> u8 {
        self.0
    }
}

impl TryFrom<i64> for LikertScore {
    type Error = DomainError;
    fn try_from(v: i64) -> Result<Self, DomainError> {
        LikertScore::parse(v)
    }
}

impl From<LikertScore> for i64 {
    fn from(v: LikertScore) -> i64 {
        i64::from(v.0)
    }
}

pub use protocol::{Configuration, Degree, JobTitle, Role, SessionMode, TestProtocol};

/// Parsing for `protocol`'s closed vocabularies (`Role`, `SessionMode`, ...): their own
/// `FromStr`, with the refusal worded as every other domain error.
pub trait ParseWord: Sized {
    fn parse(raw: &str) -> Result<Self, DomainError>;
}

impl<T: FromStr<Err = UnknownValue>> ParseWord for T {
    fn parse(raw: &str) -> Result<Self, DomainError> {
        raw.parse().map_err(|e: UnknownValue| {
            err(format!(
                "unknown value `{}` (expected one of: {})",
                e.found, e.expected
            ))
        })
    }
}

/// Page parameters shared by every list endpoint: `limit` 1–500 (default 50), `offset` ≥ 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Page {
    pub limit: i64,
    pub offset: i64,
}

impl Page {
    pub const DEFAULT_LIMIT: i64 = 50;
    pub const MAX_LIMIT: i64 = 500;

    pub fn parse(
        limit: Option<i64>,
        offset: Option<i64>,
    ) -> Result<Self, (&'static str, DomainError)> {
        let limit = limit.unwrap_or(Self::DEFAULT_LIMIT);
        if !(1..=Self::MAX_LIMIT).contains(&limit) {
            return Err((
                "limit",
                err(format!("limit is 1–{}, not {limit}", Self::MAX_LIMIT)),
            ));
        }
        let offset = offset.unwrap_or(0);
        if offset < 0 {
            return Err(("offset", err(format!("offset is ≥ 0, not {offset}"))));
        }
        Ok(Page { limit, offset })
    }
}

/// An IP network (`10.0.0.0/8`, `::1/128`; a bare address is a /32 or /128).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cidr {
    net: std::net::IpAddr,
    prefix: u8,
}

impl std::str::FromStr for Cidr {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (addr, prefix) = s.split_once('/').unwrap_or((s, ""));
        let net: std::net::IpAddr = addr
            .trim()
            .parse()
            .map_err(|_| format!("`{s}` is not an IP network (like 10.0.0.0/8)"))?;
        let max = if net.is_ipv4() { 32 } else { 128 };
        let prefix = if prefix.is_empty() {
            max
        } else {
            prefix
                .parse::<u8>()
                .ok()
                .filter(|p| *p <= max)
                .ok_or_else(|| format!("`{s}`: the prefix length must be 0..={max}"))?
        };
        Ok(Cidr { net, prefix })
    }
}

impl std::fmt::Display for Cidr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.net, self.prefix)
    }
}

impl Cidr {
    pub fn contains(&self, ip: std::net::IpAddr) -> bool {
        let ip = match ip {
            std::net::IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(ip, std::net::IpAddr::V4),
            v4 => v4,
        };
        match (self.net, ip) {
            (std::net::IpAddr::V4(n), std::net::IpAddr::V4(a)) => {
                let m = u32::MAX
                    .checked_shl(32 - u32::from(self.prefix))
                    .unwrap_or(0);
                u32::from(n) & m == u32::from(a) & m
            }
            (std::net::IpAddr::V6(n), std::net::IpAddr::V6(a)) => {
                let m = u128::MAX
                    .checked_shl(128 - u32::from(self.prefix))
                    .unwrap_or(0);
                u128::from(n) & m == u128::from(a) & m
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    fn cidr(s: &str) -> Cidr {
        s.parse().unwrap()
    }

    #[test]
    fn a_cidr_contains_its_addresses_and_no_others() {
        assert!(cidr("10.0.0.0/8").contains("10.200.1.2".parse().unwrap()));
        assert!(!cidr("10.0.0.0/8").contains("11.0.0.1".parse().unwrap()));
        assert!(cidr("192.168.1.7").contains("192.168.1.7".parse().unwrap()));
        assert!(!cidr("192.168.1.7").contains("192.168.1.8".parse().unwrap()));
        assert!(cidr("0.0.0.0/0").contains("8.8.8.8".parse().unwrap()));
        assert!(cidr("fd00::/8").contains("fd12::1".parse().unwrap()));
        assert!(!cidr("fd00::/8").contains("fe80::1".parse().unwrap()));
        assert!(cidr("127.0.0.1/32").contains("::ffff:127.0.0.1".parse().unwrap()));
        assert!(!cidr("::1/128").contains("127.0.0.1".parse().unwrap()));
        for bad in ["10.0.0.0/33", "nonsense", "::1/129", "10.0.0.0/x"] {
            assert!(bad.parse::<Cidr>().is_err(), "{bad}");
        }
    }

    use super::*;

    #[test]
    fn new_passwords_follow_the_policy() {
        for refused in [
            "short",
            "elevenchars",
            "Password1234",
            "aaaaaaaaaaaaaa",
            "123456789012",
        ] {
            assert!(NewPassword::parse(refused).is_err(), "{refused}");
        }
        for accepted in ["long enough now", "tendon reflex grade 3"] {
            assert!(NewPassword::parse(accepted).is_ok(), "{accepted}");
        }
    }

    fn check<T: std::fmt::Debug>(r: Result<T, DomainError>, ok: bool) {
        assert_eq!(r.is_ok(), ok, "{r:?}");
    }

    #[test]
    fn emails() {
        check(Email::parse("Student@Demo.Local"), true);
        assert_eq!(Email::parse(" A@b.co ").unwrap().as_str(), "a@b.co");
        for bad in [
            "", "a", "@b.co", "a@b", "a@@b.co", "a b@c.de", "a@.com", "a@com.",
        ] {
            check(Email::parse(bad), false);
        }
    }

    #[test]
    fn likert_scores_are_one_to_five() {
        for v in 1..=5 {
            check(LikertScore::parse(v), true);
        }
        for v in [0, 6, -1, 256, i64::MAX] {
            check(LikertScore::parse(v), false);
        }
    }

    #[test]
    fn codes_follow_key_chunk_rules() {
        check(SiteCode::parse("demo-1_a"), true);
        for bad in ["", "Demo", "a/b", "*", "a b", &"x".repeat(65)] {
            check(SiteCode::parse(bad), false);
        }
    }

    #[test]
    fn enums_parse_their_names_only() {
        assert_eq!(Role::parse("admin").unwrap(), Role::Admin);
        assert_eq!(
            Role::parse("root").unwrap_err().0,
            "unknown value `root` (expected one of: student, instructor, researcher, admin)"
        );
        assert_eq!(
            serde_json::to_string(&JobTitle::PhysicalTherapist).unwrap(),
            "\"physical_therapist\""
        );
    }

    #[test]
    fn pages_are_bounded() {
        assert!(Page::parse(None, None).is_ok());
        assert_eq!(Page::parse(Some(0), None).unwrap_err().0, "limit");
        assert_eq!(Page::parse(Some(501), None).unwrap_err().0, "limit");
        assert_eq!(Page::parse(Some(10), Some(-1)).unwrap_err().0, "offset");
    }
}
