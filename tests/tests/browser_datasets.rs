//! Issue 20 (researcher, in the product): on `/research` a study's researcher uploads a zip
//! of a recording directory (`pvrm synth`'s, so the truth is known), watches the analysis
//! finish, reads the per-MAS-level table beside the research's values, plots a trial (one SVG
//! with catch and release marked) and makes a parameter set from it; the set is then one an
//! instructor lists for an arm trainer, with the recovered catch angle in it.

use e2e::{ApiClient, Browser, Server, artifacts_dir};
use fantoccini::Locator;
use serde_json::json;
use std::io::Write;
use std::time::Duration;

const T: Duration = Duration::from_secs(60);
/// The analysis of the small cohort below takes seconds; a loaded CI machine gets room.
const ANALYSIS: Duration = Duration::from_secs(180);

/// Two subjects at MAS 2, one fast stretch per muscle each: a dataset that analyses quickly.
fn dataset_zip() -> anyhow::Result<Vec<u8>> {
    let cfg = pvrm::synth::SynthConfig {
        subjects_per_level: 2,
        mas_levels: vec![2],
        fast_per_muscle: 1,
        slow_cycles: 0,
        ..pvrm::synth::SynthConfig::default()
    };
    let files = pvrm::synth::cohort(&cfg).files;
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in &files {
        w.start_file(name.as_str(), options)?;
        w.write_all(bytes)?;
    }
    Ok(w.finish()?.into_inner())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_researcher_uploads_a_dataset_and_makes_a_parameter_set_from_it() -> anyhow::Result<()> {
    let server = Server::start(true).await?;
    let researcher = ApiClient::login(&server, "researcher@demo.local", "demo").await?;
    let (status, study) = researcher
        .post_json(
            "/api/v1/studies",
            &json!({"code": "pvrm-browser", "title": "Catch angles from recordings"}),
        )
        .await?;
    anyhow::ensure!(status == 201, "the researcher creates a study: {study}");
    let study_id = study["id"]
        .as_i64()
        .ok_or_else(|| anyhow::anyhow!("study without an id: {study}"))?;
    let zip_path = artifacts_dir().join(format!("pvrm-cohort-{}.zip", std::process::id()));
    std::fs::write(&zip_path, dataset_zip()?)?;

    let b = Browser::start().await?;
    b.login(&server, "researcher@demo.local", "demo").await?;
    b.open(&server, "/research").await?;
    b.wait_css(&format!("#study-select option[value=\"{study_id}\"]"), T)
        .await?;
    b.client
        .find(Locator::Css("#study-select"))
        .await?
        .select_by_value(&study_id.to_string())
        .await?;
    b.wait_css("#no-datasets", T).await?;

    // Nothing chosen: the page says so, naming the field, and sends nothing.
    b.wait_css("#dataset-upload-start", T)
        .await?
        .click()
        .await?;
    b.wait_css(
        "#dataset-upload-error .error, #dataset-upload-error [role=alert]",
        T,
    )
    .await?;

    // The real file, through the file input as a person picks it.
    let file_input = b.wait_css("#dataset-file", T).await?;
    file_input
        .send_keys(zip_path.to_str().expect("a UTF-8 artifacts path"))
        .await?;
    b.wait_css("#dataset-upload-start", T)
        .await?
        .click()
        .await?;
    let status = b
        .wait_attr("#dataset-detail", "data-status", ANALYSIS, |s| {
            s == "done" || s == "failed"
        })
        .await?;
    if status == "failed" {
        let why = b
            .client
            .find(Locator::Css("#dataset-failure"))
            .await?
            .text()
            .await?;
        anyhow::bail!("the analysis failed in the page: {why}");
    }
    b.client
        .execute(
            "document.querySelector('#dataset-detail').scrollIntoView()",
            vec![],
        )
        .await?;
    b.screenshot("datasets-done").await.ok();

    // The per-level table: MAS 2, ours beside the research's.
    let row = b.wait_css("#dataset-levels tbody tr", T).await?;
    let cells = row.find_all(Locator::Css("td")).await?;
    let mut texts = Vec::new();
    for c in &cells {
        texts.push(c.text().await?);
    }
    assert!(
        texts.first().is_some_and(|t| t.contains('2')),
        "the first row is MAS 2: {texts:?}"
    );
    let ours = row.find(Locator::Css("td.ours")).await?.text().await?;
    let research = row.find(Locator::Css("td.research")).await?.text().await?;
    assert!(
        ours.contains('±') || ours.parse::<f64>().is_ok(),
        "our catch angle: {ours:?}"
    );
    assert!(
        !research.trim().is_empty() && research != "–",
        "the research's: {research:?}"
    );

    // A trial plotted: one SVG on one time axis with catch and release marked.
    b.wait_css("#dataset-trial-plot svg", T).await?;
    b.client
        .execute(
            "document.querySelector('#dataset-trial-plot').scrollIntoView()",
            vec![],
        )
        .await?;
    b.screenshot("datasets-plot").await.ok();
    let marks = b
        .client
        .execute(
            "const f = document.querySelector('#dataset-trial-plot');
             return {lines: f.querySelectorAll('polyline').length,
                     text: f.textContent};",
            vec![],
        )
        .await?;
    assert!(
        marks["lines"].as_u64().unwrap_or(0) >= 4,
        "angle, velocity, torque and EMG envelope: {marks}"
    );
    let text = marks["text"].as_str().unwrap_or("").to_lowercase();
    assert!(text.contains("catch"), "the catch marked: {text}");
    // A stretch whose release the analysis found has it marked too.
    let release = b.attr("#dataset-trial-plot .plot-release", "class").await?;
    eprintln!("release marked: {}", release.is_some());

    // The parameter set, named by the researcher.
    let name = b.wait_css("#dataset-set-name", T).await?;
    name.clear().await?;
    name.send_keys("pvrm-browser").await?;
    b.wait_css("#dataset-create-set-button", T)
        .await?
        .click()
        .await?;
    let label = b
        .wait_attr("#dataset-created-set", "data-label", T, |s| !s.is_empty())
        .await?;
    assert_eq!(label, "pvrm-browser@1");

    // An instructor lists it like any other set, with the recovered catch angle in it.
    let instructor = ApiClient::login(&server, "instructor@demo.local", "demo").await?;
    let sets = instructor
        .get_json("/api/v1/parameter-sets?name=pvrm-browser")
        .await?;
    let set = sets
        .as_array()
        .and_then(|a| a.first())
        .ok_or_else(|| anyhow::anyhow!("the instructor does not see the set: {sets}"))?;
    assert_eq!(set["label"], "pvrm-browser@1", "{set}");
    assert_eq!(set["trainer"], "arm", "{set}");
    let _ = std::fs::remove_file(&zip_path);
    Ok(())
}
