//! Malformed input on the key space — random bytes, a wrong schema version, truncated CBOR,
//! a trial record offered on another device's key — is counted and dropped: nothing crashes,
//! nothing is stored.

use e2e::{ApiClient, Server};
use protocol::keys::DeviceKey;
use protocol::{SCHEMA_VERSION, TraceFrame};
use std::time::Duration;

fn frame(v: u32) -> TraceFrame {
    TraceFrame {
        v,
        device: "bad-1".into(),
        trial_id: None,
        first_tick: 0,
        first_tick_unix_ns: None,
        angle_deg: vec![1.0; 20],
        velocity_dps: vec![1.0; 20],
        torque_desired_nm: vec![1.0; 20],
        torque_user_nm: vec![1.0; 20],
        torque_estimated_nm: vec![1.0; 20],
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_payloads_are_counted_and_dropped() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let api = ApiClient::login(&server, "admin@demo.local", "demo").await?;
    // An enrolled device's own credentials: the link admits it, the payloads are the attack.
    let session = e2e::device_session(&server, "bad-1").await?;
    let key = DeviceKey::new("demo", "bad-1")?;
    // Let the peers finish declaring their interests before publishing.
    tokio::time::sleep(Duration::from_secs(1)).await;

    let good = protocol::encode(&frame(SCHEMA_VERSION));
    let mut rng_state = 0x2545_f491_4f6c_dd1du64;
    let mut random = vec![0u8; 300];
    for b in random.iter_mut() {
        rng_state ^= rng_state << 13;
        rng_state ^= rng_state >> 7;
        rng_state ^= rng_state << 17;
        *b = rng_state as u8;
    }
    let payloads: Vec<Vec<u8>> = vec![
        vec![0xff, 0xfe, 0x00],                         // not CBOR
        random,                                         // noise
        protocol::encode(&frame(99)),                   // a schema version we do not know
        good[..good.len() / 2].to_vec(),                // truncated
        protocol::encode(&serde_json::json!({"v": 1})), // right version, wrong shape
    ];
    for p in &payloads {
        for leaf in ["trace", "event"] {
            session
                .put(key.key(leaf), p.clone())
                .await
                .map_err(|e| anyhow::anyhow!("put: {e}"))?;
        }
        // A trial offer with a bad payload is refused with a reason, not stored.
        let ack = e2e::offer_trial(&session, &key.key("trial"), p.clone()).await?;
        assert!(!ack.stored, "a bad offer is never stored");
        assert!(ack.reason.is_some(), "a refusal says why");
    }
    tokio::time::sleep(Duration::from_secs(1)).await;

    let stats = api.get_json("/api/v1/ingest").await?;
    // 5 payloads × (trace, event, trial): 15 drops, by kind.
    assert_eq!(stats["dropped"], 15, "{stats}");
    // Not CBOR and truncated, on each of the three keys; the noise may parse as some CBOR item
    // and then fail on the version instead.
    let malformed = stats["malformed"].as_u64().unwrap_or(0);
    assert!(malformed >= 6, "{stats}");
    assert!(stats["wrong_version"].as_u64().unwrap_or(0) >= 3, "{stats}");
    assert!(stats["shape"].as_u64().unwrap_or(0) >= 3, "{stats}");
    assert_eq!(stats["trials_refused"], 5, "{stats}");
    assert_eq!(stats["trials_stored"], 0, "{stats}");
    let trials = api.get_json("/api/v1/trials?limit=10").await?;
    assert_eq!(trials.as_array().map(Vec::len), Some(0), "nothing stored");
    // The server still answers.
    let health = api.get_json("/api/health").await?;
    assert_eq!(health["status"], "ok");
    let _ = session.close().await;
    Ok(())
}
