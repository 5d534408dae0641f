//! `cargo xtask web`: compile `web` for wasm32, bind it with wasm-bindgen (the library, at the
//! version pinned in Cargo.lock, so no downloader is involved), optionally shrink it with
//! Debian's `wasm-opt`, and write `web/dist/` with gzip copies for the server to send.

use crate::run::{cargo, have, output, run_cmd};
use crate::{say, target_dir, workspace_root};
use anyhow::{Context, bail};
use clap::Args;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Debug, Clone, Args)]
pub struct WebArgs {
    /// Skip wasm-opt even when it is installed.
    #[arg(long)]
    pub no_opt: bool,
}

const TARGET: &str = "wasm32-unknown-unknown";
const PROFILE: &str = "wasm-release";

/// Sizes of the bundle, for people and for the issue notes.
pub struct BundleSize {
    pub wasm_raw: u64,
    pub wasm_gzip: u64,
    pub total_raw: u64,
    pub total_gzip: u64,
}

pub fn ensure_wasm_target() -> anyhow::Result<()> {
    let installed = output(Command::new("rustup").args(["target", "list", "--installed"]));
    match installed {
        Some(list) if list.lines().any(|l| l.trim() == TARGET) => Ok(()),
        Some(_) => {
            say(format!(
                "the {TARGET} target is missing; adding it with rustup"
            ));
            run_cmd(Command::new("rustup").args(["target", "add", TARGET]))
        }
        None => {
            say("rustup not found; assuming the toolchain already has the wasm32 target");
            Ok(())
        }
    }
}

pub fn build(args: &WebArgs) -> anyhow::Result<BundleSize> {
    ensure_wasm_target()?;
    let root = workspace_root();
    say(format!("compiling the web app for {TARGET} ({PROFILE})"));
    run_cmd(cargo().current_dir(&root).args([
        "build",
        "-p",
        "web",
        "--target",
        TARGET,
        "--profile",
        PROFILE,
    ]))?;
    let wasm_in = target_dir().join(TARGET).join(PROFILE).join("web.wasm");
    if !wasm_in.is_file() {
        bail!("expected the compiled app at {}", wasm_in.display());
    }

    let dist = root.join("web").join("dist");
    if dist.exists() {
        fs::remove_dir_all(&dist).with_context(|| format!("failed to clear {}", dist.display()))?;
    }
    fs::create_dir_all(&dist).with_context(|| format!("failed to create {}", dist.display()))?;

    let version = locked_bindgen_version(&root)?;
    say(format!(
        "binding with wasm-bindgen {version} (the wasm-bindgen-cli-support crate, as locked)"
    ));
    let mut bindgen = wasm_bindgen_cli_support::Bindgen::new();
    bindgen
        .input_path(&wasm_in)
        .out_name("web")
        .web(true)
        .context("failed to select wasm-bindgen's web target")?
        .typescript(false)
        .generate(&dist)
        .context("wasm-bindgen failed")?;

    let wasm_out = dist.join("web_bg.wasm");
    if args.no_opt {
        say("skipping wasm-opt (--no-opt)");
    } else if have("wasm-opt") {
        say("shrinking with wasm-opt -Oz");
        let tmp = dist.join("web_bg.opt.wasm");
        run_cmd(
            Command::new("wasm-opt")
                .arg("-Oz")
                .arg("--enable-bulk-memory")
                .arg("--enable-nontrapping-float-to-int")
                .arg("--enable-sign-ext")
                .arg("--enable-mutable-globals")
                .arg(&wasm_out)
                .arg("-o")
                .arg(&tmp),
        )?;
        fs::rename(&tmp, &wasm_out)?;
    } else {
        say("wasm-opt not installed (Debian package `binaryen`); keeping the unoptimised wasm");
    }

    write_index(
        &root.join("web").join("index.html"),
        &dist.join("index.html"),
    )?;
    let css = root.join("web").join("style.css");
    if css.is_file() {
        fs::copy(&css, dist.join("style.css"))?;
    }
    let assets = root.join("web").join("assets");
    if assets.is_dir() {
        copy_dir(&assets, &dist.join("assets"))?;
    }

    let size = precompress(&dist)?;
    say(format!(
        "wrote {}: wasm {} KiB raw / {} KiB gzip; whole bundle {} KiB raw / {} KiB gzip",
        dist.display(),
        size.wasm_raw / 1024,
        size.wasm_gzip / 1024,
        size.total_raw / 1024,
        size.total_gzip / 1024
    ));
    Ok(size)
}

/// The wasm-bindgen version in Cargo.lock, checked against the bindgen library we link: the
/// JS glue and the wasm's custom section must come from the same version or the app won't load.
fn locked_bindgen_version(root: &Path) -> anyhow::Result<String> {
    let lock = fs::read_to_string(root.join("Cargo.lock")).context("failed to read Cargo.lock")?;
    let find = |name: &str| -> Option<String> {
        let needle = format!("name = \"{name}\"\nversion = \"");
        let start = lock.find(&needle)? + needle.len();
        let end = start + lock[start..].find('"')?;
        Some(lock[start..end].to_owned())
    };
    let runtime = find("wasm-bindgen").context("wasm-bindgen is not in Cargo.lock")?;
    let cli = find("wasm-bindgen-cli-support")
        .context("wasm-bindgen-cli-support is not in Cargo.lock")?;
    if runtime != cli {
        bail!(
            "Cargo.lock has wasm-bindgen {runtime} but wasm-bindgen-cli-support {cli}; \
             pin both to the same version in the workspace Cargo.toml"
        );
    }
    Ok(runtime)
}

const BOOTSTRAP_MARKER: &str = "<!-- nmt:bootstrap -->";
const BOOTSTRAP: &str = r#"<script type="module">import init from "/web.js"; init({ module_or_path: "/web_bg.wasm" });</script>"#;

fn write_index(src: &Path, dst: &Path) -> anyhow::Result<()> {
    let html = if src.is_file() {
        fs::read_to_string(src).with_context(|| format!("failed to read {}", src.display()))?
    } else {
        say("web/index.html missing; writing a minimal one");
        format!(
            "<!doctype html><html><head><meta charset=\"utf-8\"><title>NMT</title></head><body>{BOOTSTRAP_MARKER}</body></html>"
        )
    };
    let html = if html.contains(BOOTSTRAP_MARKER) {
        html.replace(BOOTSTRAP_MARKER, BOOTSTRAP)
    } else if html.contains("web.js") {
        html
    } else {
        html.replace("</body>", &format!("{BOOTSTRAP}</body>"))
    };
    fs::write(dst, html).with_context(|| format!("failed to write {}", dst.display()))
}

fn copy_dir(from: &Path, to: &Path) -> anyhow::Result<()> {
    fs::create_dir_all(to)?;
    for entry in fs::read_dir(from)? {
        let entry = entry?;
        let dst = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &dst)?;
        } else {
            fs::copy(entry.path(), dst)?;
        }
    }
    Ok(())
}

/// Writes `name.gz` beside every html/js/wasm/css file and adds up the sizes.
fn precompress(dist: &Path) -> anyhow::Result<BundleSize> {
    let mut size = BundleSize {
        wasm_raw: 0,
        wasm_gzip: 0,
        total_raw: 0,
        total_gzip: 0,
    };
    let mut files: Vec<PathBuf> = Vec::new();
    collect(dist, &mut files)?;
    for f in files {
        let ext = f.extension().and_then(|e| e.to_str()).unwrap_or("");
        if !matches!(ext, "html" | "js" | "wasm" | "css" | "svg" | "json") {
            continue;
        }
        let raw = fs::read(&f)?;
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
        gz.write_all(&raw)?;
        let gz = gz.finish()?;
        let mut gz_path = f.clone().into_os_string();
        gz_path.push(".gz");
        fs::write(&gz_path, &gz)?;
        size.total_raw += raw.len() as u64;
        size.total_gzip += gz.len() as u64;
        if ext == "wasm" {
            size.wasm_raw += raw.len() as u64;
            size.wasm_gzip += gz.len() as u64;
        }
    }
    Ok(size)
}

fn collect(dir: &Path, out: &mut Vec<PathBuf>) -> anyhow::Result<()> {
    for entry in fs::read_dir(dir)? {
        let entry = entry?;
        if entry.file_type()?.is_dir() {
            collect(&entry.path(), out)?;
        } else {
            out.push(entry.path());
        }
    }
    Ok(())
}
