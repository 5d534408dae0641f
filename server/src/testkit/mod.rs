//! Test support (feature `testkit`, which the server's own tests and benches and the
//! end-to-end crate enable; a release build of the server has none of it):
//!
//! - [`TestClient`]: the one HTTP test client;
//! - [`RecordingLink`] and [`build_with_recording_link`]: a server whose devices are a fake
//!   gateway that acknowledges every command and remembers it;
//! - `Settings::demo_under`: a server on port 0 in a temporary directory, with the demo seed
//!   and cheap password hashing;
//! - `db::fixtures`: rows written straight into the tables, for bulk data;
//! - the few internals that tests arrange data with, re-exported under their own paths
//!   (`db`, `domain`, `auth`, `clock`, `curriculum`).

mod client;
mod link;

pub use client::{BaseUrl, TestClient};
pub use link::RecordingLink;

use crate::link::DeviceLink;
use crate::{Application, Settings};
use protocol::{TrainerKind, TrialAck};
use sqlx::SqlitePool;
use std::sync::Arc;

pub use crate::link::IngestCounters;

/// Dataset upload bounds (issue 20).
pub mod datasets {
    pub use crate::datasets::{DatasetLimits, MAX_UPLOAD_BYTES, zip_guard};
}

/// What tests reach of `crate::db`.
pub mod db {
    pub use crate::db::fixtures;
    pub use crate::db::{Scope, begin_write};
    pub mod audit {
        pub use crate::db::audit::{Verified, verify};
    }

    pub mod cohorts {
        pub use crate::db::cohorts::{add_member, create};
    }
    pub mod curriculum {
        pub use crate::db::curriculum::{cohort_progress, model, recompute_cohort, recompute_user};
    }
    pub mod devices {
        pub use crate::db::devices::upsert;
    }
    pub mod enrolments {
        pub use crate::db::enrolments::revoke;
    }
    pub mod instruments {
        pub use crate::db::instruments::{NewItem, NewResponse, create, insert_response};
    }
    pub mod fed {
        pub use crate::db::fed::{bury, pending};
    }
    pub mod sessions {
        pub use crate::db::sessions::{NewSession, create, end, mark_presented, record_judgment};
    }
    pub mod studies {
        pub use crate::db::studies::{Federation, enrol, withdraw};

        /// A study of this site only (not federated), with a new global id.
        pub async fn create(
            conn: &mut sqlx::SqliteConnection,
            code: &str,
            title: &str,
            site_id: i64,
            actor_id: i64,
            creator_is_researcher: bool,
        ) -> Result<i64, sqlx::Error> {
            create_with(
                conn,
                code,
                title,
                Federation {
                    global_id: uuid::Uuid::now_v7(),
                    federated: false,
                    sample: false,
                },
                site_id,
                actor_id,
                creator_is_researcher,
            )
            .await
        }

        pub use crate::db::studies::create as create_with;
    }
    pub mod trials {
        pub use crate::db::trials::{
            DeviceRef, InsertOutcome, TrialFilter, TrialInsert, explain_list, insert_idempotent,
            list,
        };
    }
    pub mod users {
        pub use crate::db::users::create;
    }
}

pub mod domain {
    pub use crate::domain::{Email, Page, Role, SessionMode};
}

pub mod auth {
    pub mod password {
        pub use crate::auth::password::{HashParams, hash};
    }
}

pub mod clock {
    pub use crate::clock::{ms_to_rfc3339, now_ms};
}

/// The curriculum model, for benches that time its pure evaluation.
pub mod curriculum {
    pub use crate::curriculum::{
        History, JudgmentFact, ModuleStatus, TrialFact, evaluate, statuses,
    };
}

/// A server whose device link is a [`RecordingLink`].
pub async fn build_with_recording_link(
    settings: Settings,
) -> anyhow::Result<(Application, Arc<RecordingLink>)> {
    let link = Arc::new(RecordingLink::default());
    let app =
        Application::build_with_link(settings, Some(link.clone() as Arc<dyn DeviceLink>)).await?;
    Ok((app, link))
}

impl Application {
    /// The database the server runs on.
    pub fn db(&self) -> SqlitePool {
        self.state().db.clone()
    }

    /// What the zenoh side dropped, by cause.
    pub fn ingest_counters(&self) -> Arc<IngestCounters> {
        self.state().presence.counters.clone()
    }
}

/// Registers a device at the demo site as its liveliness would; its id and its site's id.
pub async fn demo_device(
    db: &SqlitePool,
    code: &str,
    trainer: TrainerKind,
) -> anyhow::Result<(i64, i64)> {
    crate::db::devices::upsert(
        db,
        crate::seed::DEMO_SITE,
        code,
        trainer,
        crate::clock::now_ms(),
    )
    .await?;
    let mut conn = db.acquire().await?;
    Ok(crate::db::fixtures::device(&mut conn, crate::seed::DEMO_SITE, code).await?)
}

/// Enrols `site/device` with a new signing key, as `server device enroll` does; the key, to
/// seal what a fake gateway sends.
pub async fn enroll(db: &SqlitePool, site: &str, device: &str) -> identity::Signer {
    let signer = identity::Signer::generate(protocol::sealed::device_name(site, device));
    enroll_key(db, site, device, &signer).await;
    signer
}

/// Enrols `site/device` with `signer`'s key.
pub async fn enroll_key(db: &SqlitePool, site: &str, device: &str, signer: &identity::Signer) {
    crate::db::enrolments::enroll(
        db,
        site,
        device,
        None,
        &identity::public_key_hex(&signer.verifying_key()),
    )
    .await
    .expect("enrol the test device");
}

/// Offers a trial record on `key` as a gateway would, with fresh counters; the server's ack.
/// The device is enrolled with a new key first, and the record sealed with it.
pub async fn offer_trial(db: &SqlitePool, key: &str, payload: &[u8]) -> TrialAck {
    offer_trial_counted(db, key, payload).await.0
}

/// [`offer_trial`], with the fields where the record's summary disagreed with its trace (the
/// `trials_summary_corrected` of `GET /ingest`).
pub async fn offer_trial_counted(
    db: &SqlitePool,
    key: &str,
    payload: &[u8],
) -> (TrialAck, std::collections::BTreeMap<&'static str, u64>) {
    let (device, _) = protocol::keys::DeviceKey::parse(key).expect("a device trial key");
    let signer =
        identity::Signer::generate(protocol::sealed::device_name(&device.site, &device.device));
    crate::db::enrolments::enroll(
        db,
        &device.site,
        &device.device,
        None,
        &identity::public_key_hex(&signer.verifying_key()),
    )
    .await
    .expect("enrol the test device");
    let trust = crate::link::Trust::default();
    trust
        .enrolled
        .refresh(db)
        .await
        .expect("read the enrolments");
    let sealed = signer.seal(key, payload.to_vec());
    let (ack, trials) = crate::link::offer_trial(db, &trust, key, &protocol::encode(&sealed)).await;
    (ack, trials.corrections())
}
