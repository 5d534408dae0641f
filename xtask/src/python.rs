//! The Python tools the interoperability tests use (`tests/python/requirements.txt`: cbor2 and
//! eclipse-zenoh for a client we did not write, schemathesis for the API fuzz run), installed
//! from PyPI into a virtualenv at `target/pyenv`, and `tests/python/requirements-nodeps.txt`
//! without their dependencies (a package carried only for a file it ships: axe-core's
//! `axe.min.js` for the accessibility test). Reinstalled only when the requirements change.

use crate::run::{output, run_cmd, which};
use crate::say;
use anyhow::{Context, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Makes `target/pyenv` hold the pinned requirements; returns its interpreter.
pub fn ensure_tools(root: &Path) -> anyhow::Result<PathBuf> {
    let requirements = root.join("tests/python/requirements.txt");
    let nodeps = root.join("tests/python/requirements-nodeps.txt");
    let mut wanted = String::new();
    for file in [&requirements, &nodeps] {
        wanted += &std::fs::read_to_string(file)
            .with_context(|| format!("failed to read {}", file.display()))?;
    }
    let venv = root.join("target/pyenv");
    let python = venv.join("bin/python");
    let stamp = venv.join("requirements.installed");
    if python.exists() && std::fs::read_to_string(&stamp).ok().as_deref() == Some(&wanted) {
        return Ok(python);
    }
    let system = ["python3", "python"]
        .into_iter()
        .find_map(which)
        .context("the interoperability tests need Python 3 (python3 with venv and pip)")?;
    if output(Command::new(&system).args(["-c", "import venv, ensurepip"])).is_none() {
        bail!(
            "{} lacks the venv or ensurepip module; on Debian: apt-get install python3-venv",
            system.display()
        );
    }
    say(format!(
        "installing the Python test tools ({}) into {}",
        wanted
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
            .collect::<Vec<_>>()
            .join(", "),
        venv.display()
    ));
    std::fs::create_dir_all(root.join("target"))?;
    run_cmd(Command::new(&system).arg("-m").arg("venv").arg(&venv))?;
    for (file, flags, what) in [
        (&requirements, &[][..], "the Python test tools"),
        (&nodeps, &["--no-deps"][..], "the files-only test packages"),
    ] {
        run_cmd(
            Command::new(&python)
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                ])
                .args(flags)
                .arg("-r")
                .arg(file),
        )
        .with_context(|| format!("pip install of {what} failed (PyPI must be reachable)"))?;
    }
    std::fs::write(&stamp, &wanted)?;
    Ok(python)
}
