//! A blind test hides its condition from the trainee, and the live trace would give it away:
//! while a classification test runs on a device, a student's live view gets a `withheld`
//! notice and then nothing, while the instructor's keeps streaming; when the test ends the
//! student's view resumes. Also the contract's `POST /api/v1/devices/{id}/commands`.

use e2e::live::{Arrival, Login};
use e2e::{Server, eventually, start_gateway};
use protocol::LiveMessage;
use serde_json::json;
use std::time::Duration;

fn frames(all: &[Arrival]) -> usize {
    all.iter()
        .filter(|a| matches!(a.message, LiveMessage::Frame(_)))
        .count()
}

fn leaks(all: &[Arrival]) -> usize {
    all.iter()
        .filter(|a| matches!(a.message, LiveMessage::Frame(_) | LiveMessage::Event(_)))
        .count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trainees_live_view_is_withheld_during_a_blind_test() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let _gw = start_gateway(&server, "demo", "arm-w", "arm", &[])?;
    let student = Login::new(&server, "student@demo.local", "demo").await?;
    let instructor = Login::new(&server, "instructor@demo.local", "demo").await?;
    eventually(Duration::from_secs(60), "arm-w online", || {
        let i = &instructor;
        async move {
            let (_, d) = i.get("/api/v1/devices").await?;
            Ok(d.as_array()
                .into_iter()
                .flatten()
                .any(|d| d["id"] == "arm-w" && d["online"] == true)
                .then_some(()))
        }
    })
    .await?;

    let mut s_ws = student.live("arm-w").await?;
    let mut i_ws = instructor.live("arm-w").await?;
    let before = s_ws.collect(Duration::from_secs(1)).await?;
    assert!(
        frames(&before) >= 20,
        "the student sees the trace before the test: {} frames",
        frames(&before)
    );

    // The instructor starts a classification test for the student and presents the first item.
    let session = instructor
        .post_ok(
            "/api/v1/sessions",
            json!({"trainee_id": student.user_id, "device": "arm-w",
                   "mode": "classification", "protocol": "arm-classification"}),
        )
        .await?;
    let id = session["id"].as_str().expect("session id").to_owned();
    let presented = instructor
        .post_ok(&format!("/api/v1/sessions/{id}/next"), json!({}))
        .await?;
    assert_eq!(presented["position"], 1, "{presented}");

    // The student is told, then gets nothing; the instructor keeps streaming.
    let notice = loop {
        let a = s_ws
            .next(Duration::from_secs(5))
            .await?
            .expect("a withheld notice within 5 s");
        match a.message {
            LiveMessage::Withheld { reason } => break reason,
            LiveMessage::Frame(_) | LiveMessage::Event(_) | LiveMessage::Lost { .. } => continue,
            LiveMessage::Resumed => panic!("resumed before the test ended"),
        }
    };
    assert_eq!(notice, "blind_test");
    let _ = i_ws.collect(Duration::from_millis(200)).await?; // drain the backlog
    let (s_during, i_during) = tokio::join!(
        s_ws.collect(Duration::from_secs(2)),
        i_ws.collect(Duration::from_secs(2))
    );
    let (s_during, i_during) = (s_during?, i_during?);
    assert_eq!(
        leaks(&s_during),
        0,
        "the student saw frames or events during the test"
    );
    assert!(
        frames(&i_during) >= 50,
        "the instructor's view streams: {} frames",
        frames(&i_during)
    );

    // Only stop and e-stop reach a device under test, through the contract's route too.
    let (status, body) = student
        .post(
            "/api/v1/devices/arm-w/commands",
            json!({"cmd": "select_condition", "condition": "healthy", "parameter_set": null}),
        )
        .await?;
    assert_eq!(status, 409, "{body}");
    assert_eq!(body["error"]["field"], "cmd");

    instructor
        .post_ok(&format!("/api/v1/sessions/{id}/end"), json!({}))
        .await?;
    let mut resumed = false;
    let after = s_ws.collect(Duration::from_secs(2)).await?;
    for a in &after {
        if matches!(a.message, LiveMessage::Resumed) {
            resumed = true;
        }
    }
    assert!(resumed, "the student's view resumes when the test ends");
    assert!(
        frames(&after) >= 20,
        "frames flow again: {}",
        frames(&after)
    );

    // After the test, the contract's command route takes a condition change.
    let reply = student
        .post_ok(
            "/api/v1/devices/arm-w/commands",
            json!({"cmd": "select_condition", "condition": "lr-2", "parameter_set": null}),
        )
        .await?;
    assert_eq!(reply["ok"], true, "{reply}");
    let (status, body) = student
        .post("/api/v1/devices/nope-9/commands", json!({"cmd": "e_stop"}))
        .await?;
    assert_eq!(status, 404, "{body}");
    Ok(())
}
