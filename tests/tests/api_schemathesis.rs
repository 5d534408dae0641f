//! schemathesis (PyPI) against the server's own OpenAPI document with a logged-in admin
//! session: every documented operation is called with generated input (valid and invalid),
//! and no response may be a 5xx. The server also must not have logged an internal error.
//!
//! `NMT_SCHEMATHESIS_EXAMPLES` sets the examples per operation (default 12, about a minute
//! on 2 cores; server/scripts/schemathesis.sh runs longer campaigns by hand).

use e2e::live::Login;
use e2e::{Server, artifacts_dir, python};
use std::process::Command;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn schemathesis_finds_no_server_error() -> anyhow::Result<()> {
    // Fast password hashing and no login lockout: the fuzzer logs in with random credentials.
    // SAFETY: set before any thread of ours reads the environment; the server inherits it.
    unsafe {
        std::env::set_var("NMT_ARGON2_MEMORY_KIB", "1024");
        std::env::set_var("NMT_ARGON2_ITERATIONS", "1");
        std::env::set_var("NMT_LOGIN_MAX_FAILURES", "1000000");
    }
    let server = Server::start(true).await?;
    let admin = Login::new(&server, "admin@demo.local", "demo").await?;
    let examples = std::env::var("NMT_SCHEMATHESIS_EXAMPLES").unwrap_or_else(|_| "12".into());
    let schemathesis = python()?.with_file_name("schemathesis");
    let report = artifacts_dir().join("schemathesis");
    let out = tokio::task::spawn_blocking({
        let url = server.url("");
        let (cookie, csrf) = (admin.cookie.clone(), admin.csrf.clone());
        move || {
            Command::new(schemathesis)
                .arg("run")
                .arg(format!("{url}/api/v1/openapi.json"))
                .args(["--url", &url])
                .args(["--header", &format!("Cookie: {cookie}")])
                .args(["--header", &format!("X-CSRF-Token: {csrf}")])
                // Logging out, changing the password, revoking sessions or resetting a password
                // (the fuzzer finds the admin's own id) would end the session the rest of the
                // run uses; a zip body is one schemathesis cannot generate (no serializer for
                // application/zip; server/tests/api/datasets.rs tries hostile zips instead).
                .args([
                    "--exclude-path-regex",
                    r"^/api/v1/(auth/logout|auth/password|users/\{id\}/(sessions|password-reset)|studies/\{id\}/datasets)$",
                ])
                .args(["--checks", "not_a_server_error"])
                .args(["--max-examples", &examples, "--seed", "1", "--no-color"])
                .args(["--workers", "2"])
                .arg("--report-dir")
                .arg(&report)
                .args(["--report", "junit"])
                .output()
        }
    })
    .await??;
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    let log = server.proc.log_tail_all();
    let internal: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("request failed") || l.contains("panicked"))
        .take(20)
        .collect();
    assert!(
        internal.is_empty(),
        "the server logged internal errors:\n{}",
        internal.join("\n")
    );
    assert!(
        out.status.success(),
        "schemathesis found failures (exit {})",
        out.status
    );
    Ok(())
}
