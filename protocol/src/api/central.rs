//! Central's REST types (`central serve --http`): a researcher's login and the studies they
//! read. The pooled reports are the `analytics` crate's reports, per site and pooled.

use serde::{Deserialize, Serialize};
use uuid::Uuid;

/// `POST /api/v1/auth/login` at central answers this, as does `GET /api/v1/auth/me`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CentralMe {
    pub id: i64,
    pub email: String,
    pub name: String,
    /// `researcher` (reads the studies they belong to) or `admin` (reads every study).
    pub role: String,
    /// Send this as `X-CSRF-Token` on every POST, PUT, PATCH and DELETE.
    pub csrf_token: String,
}

/// One study as central holds it: `GET /api/v1/studies` (the reader's) and `/studies/{id}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CentralStudy {
    pub id: Uuid,
    pub code: String,
    pub title: String,
    /// `delete` or `exclude`: what a withdrawal does to the participant's records here.
    pub on_withdrawal: String,
    pub sites: Vec<CentralSiteCounts>,
}

/// What central has received from one site of a study. Withdrawn participants are counted
/// apart and their records are in no other figure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CentralSiteCounts {
    pub site: String,
    pub participants: i64,
    pub withdrawn: i64,
    pub trials: i64,
    pub judgments: i64,
    pub responses: i64,
    /// RFC 3339: the last record received from the site for this study.
    pub last_received_at: Option<String>,
}
