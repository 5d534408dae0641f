//! What a person's login rests on, shared by the site server and central so that both hold
//! the same rules: argon2id hashes on a bounded blocking pool (`password`), 256-bit random
//! tokens of which only the SHA-256 is stored (`token`), and a sliding-window limit on failed
//! logins per address and per client (`limiter`). Sessions, CSRF and the policy of who may
//! read what stay with each program, because their stores differ.

pub mod limiter;
pub mod password;
pub mod token;
