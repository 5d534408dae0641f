//! The `central` program's offline commands.

use std::process::Command;

fn central() -> Command {
    Command::new(env!("CARGO_BIN_EXE_central"))
}

#[test]
fn credentials_are_issued_by_the_federations_authority() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("central");
    let st = central()
        .args(["credentials", "--hub", "hub-1", "--pki"])
        .arg(dir.path().join("pki"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let creds = identity::Credentials::load(&out).unwrap();
    assert_eq!(
        creds.role,
        identity::Role::Central {
            hub: "hub-1".into()
        }
    );
    assert_eq!(creds.signer().name(), "central.hub-1");
    let printed = String::from_utf8_lossy(&st.stdout).into_owned();
    assert!(
        printed.contains(&identity::public_key_hex(&creds.signer().verifying_key())),
        "{printed}"
    );
    let bad = central()
        .args(["credentials", "--hub", "Hub One", "--pki"])
        .arg(dir.path().join("pki2"))
        .arg("--out")
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("invalid --hub"));
}

#[test]
fn commands_that_need_the_store_say_so() {
    let st = central()
        .args([
            "site",
            "add",
            "--site",
            "a",
            "--name",
            "A",
            "--server-key",
            "00",
        ])
        .env_remove("NMT_CENTRAL_DATABASE_URL")
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("--database-url"));
}
