//! Helpers for the end-to-end tests: start the real server and gateway binaries on loopback,
//! and drive a real headless Chromium over WebDriver.
//!
//! The binaries are found in `NMT_BIN_DIR` (set by `cargo xtask test`) or next to the test
//! executable's `target/<profile>/`; the web bundle in `NMT_WEB_DIST` or `web/dist`.

pub mod charts;
pub mod federation;
pub mod live;
pub mod offer;

/// A throwaway PostgreSQL server (`pgtest::PgServer::start()`), for the tests that run
/// `central`; the same harness central's own tests use.
pub use pgtest;

use anyhow::{Context, bail};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is one level below the workspace root")
        .to_path_buf()
}

/// Where the test writes screenshots and logs: `target/e2e/`.
pub fn artifacts_dir() -> PathBuf {
    let dir = bin_dir()
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| workspace_root().join("target"))
        .join("e2e");
    std::fs::create_dir_all(&dir).expect("can create target/e2e");
    dir
}

/// Directory holding the `server` and `gateway` binaries.
pub fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("NMT_BIN_DIR") {
        return PathBuf::from(d);
    }
    // target/<profile>/deps/e2e-<hash> → target/<profile>
    let exe = std::env::current_exe().expect("current_exe");
    exe.parent()
        .and_then(Path::parent)
        .expect("test binary lives in target/<profile>/deps")
        .to_path_buf()
}

pub fn binary(name: &str) -> anyhow::Result<PathBuf> {
    let p = bin_dir().join(name);
    if !p.is_file() {
        bail!(
            "{} not found: build it first (`cargo build -p server -p gateway -p router -p sample`; `cargo xtask test` does)",
            p.display()
        );
    }
    Ok(p)
}

pub fn web_dist() -> anyhow::Result<PathBuf> {
    let d = std::env::var_os("NMT_WEB_DIST")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("web").join("dist"));
    if !d.join("index.html").is_file() {
        bail!(
            "no web bundle in {}: run `cargo xtask web` first (`cargo xtask test` does)",
            d.display()
        );
    }
    Ok(d)
}

/// The Python interpreter that has the PyPI packages the interoperability tests use
/// (`cbor2`, `eclipse-zenoh`): `NMT_PYTHON`, or the virtualenv `cargo xtask test` makes in
/// `target/pyenv`.
pub fn python() -> anyhow::Result<PathBuf> {
    if let Some(p) = std::env::var_os("NMT_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let venv = workspace_root().join("target/pyenv/bin/python");
    if venv.exists() {
        return Ok(venv);
    }
    bail!(
        "no Python with cbor2 and eclipse-zenoh: run `cargo xtask test` (it makes target/pyenv), \
         or set NMT_PYTHON to an interpreter that has them"
    )
}

/// A TCP port that was free a moment ago on 127.0.0.1.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("can bind an ephemeral port")
}

/// A child process that is killed when dropped, with its output in a log file.
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
}

impl Proc {
    pub fn spawn(name: &str, cmd: &mut Command) -> anyhow::Result<Proc> {
        let log = artifacts_dir().join(format!("{name}-{}.log", std::process::id()));
        let file = std::fs::File::create(&log)?;
        let child = cmd
            .stdout(Stdio::from(file.try_clone()?))
            .stderr(Stdio::from(file))
            .stdin(Stdio::null())
            .env("NO_COLOR", "1")
            .spawn()
            .with_context(|| format!("failed to start {name}"))?;
        Ok(Proc {
            name: name.to_owned(),
            child,
            log,
        })
    }

    /// The process's output so far, for failure messages.
    pub fn log_tail(&self) -> String {
        let s = std::fs::read_to_string(&self.log).unwrap_or_default();
        let start = s.len().saturating_sub(4000);
        let start = (start..s.len())
            .find(|i| s.is_char_boundary(*i))
            .unwrap_or(s.len());
        s[start..].to_owned()
    }

    pub fn signal(&self, sig: libc::c_int) {
        // SAFETY: sending a signal to our own child.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, sig);
        }
    }

    /// The whole log (for parsing what a process reported).
    pub fn log_tail_all(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// SIGTERM, then wait up to `timeout` for a clean exit.
    pub fn terminate(&mut self, timeout: Duration) -> anyhow::Result<std::process::ExitStatus> {
        self.signal(libc::SIGTERM);
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(st) = self.child.try_wait()? {
                return Ok(st);
            }
            if Instant::now() > deadline {
                bail!("{} did not exit within {timeout:?} of SIGTERM", self.name);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

static QUIET_LOG_TAILS: AtomicBool = AtomicBool::new(false);

/// Programs stopped from now on keep their logs to themselves: a benchmark prints figures, not
/// fifty gateways' last lines.
pub fn quiet_log_tails() {
    QUIET_LOG_TAILS.store(true, Ordering::Relaxed);
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        // The end of each program's log goes to the test's stderr, which the runner shows
        // only for a failing test: a CI failure then carries the server's and gateways' view.
        if !self.name.starts_with("chromedriver") && !QUIET_LOG_TAILS.load(Ordering::Relaxed) {
            let tail = self.log_tail();
            let start = tail.len().saturating_sub(1500);
            let start = (start..tail.len())
                .find(|i| tail.is_char_boundary(*i))
                .unwrap_or(tail.len());
            eprintln!(
                "--- end of {} ({}) ---\n{}",
                self.name,
                self.log.display(),
                &tail[start..]
            );
        }
    }
}

/// A running server on loopback with its own data dir.
pub struct Server {
    pub proc: Proc,
    pub port: u16,
    pub zenoh_endpoint: String,
    pub data_dir: PathBuf,
    /// Flags given beside the usual ones (kept for a restart).
    pub extra_args: Vec<String>,
}

impl Server {
    pub async fn start(seed_demo: bool) -> anyhow::Result<Server> {
        let data_dir = artifacts_dir().join(format!("data-{}-{}", std::process::id(), free_port()));
        std::fs::create_dir_all(&data_dir)?;
        Self::start_in(&data_dir, seed_demo).await
    }

    pub async fn start_in(data_dir: &Path, seed_demo: bool) -> anyhow::Result<Server> {
        Self::start_with(data_dir, seed_demo, &[]).await
    }

    /// [`Server::start_in`] with more flags (`--central-hub …`), given again on a restart.
    pub async fn start_with(
        data_dir: &Path,
        seed_demo: bool,
        extra_args: &[String],
    ) -> anyhow::Result<Server> {
        let proto = if plain_bus() { "tcp" } else { "tls" };
        let zenoh_endpoint = format!("{proto}/127.0.0.1:{}", free_port());
        Self::launch(
            free_port(),
            zenoh_endpoint,
            data_dir.to_path_buf(),
            seed_demo,
            extra_args.to_vec(),
        )
        .await
    }

    /// Starts the server binary and waits until `/api/health` answers.
    async fn launch(
        port: u16,
        zenoh_endpoint: String,
        data_dir: PathBuf,
        seed_demo: bool,
        extra_args: Vec<String>,
    ) -> anyhow::Result<Server> {
        enrol_test_devices(&data_dir)?;
        let mut cmd = Command::new(binary("server")?);
        cmd.arg("--port")
            .arg(port.to_string())
            .arg("--data-dir")
            .arg(&data_dir)
            .arg("--zenoh-listen")
            .arg(&zenoh_endpoint)
            .arg("--web-dir")
            .arg(web_dist()?)
            .env("RUST_LOG", log_filter());
        if seed_demo {
            cmd.arg("--seed-demo");
        }
        if plain_bus() {
            cmd.arg("--insecure-loopback");
        }
        cmd.args(&extra_args);
        let proc = Proc::spawn(&format!("server-{port}-{}", free_port()), &mut cmd)?;
        let mut server = Server {
            proc,
            port,
            zenoh_endpoint,
            data_dir,
            extra_args,
        };
        server.wait_healthy(Duration::from_secs(60)).await?;
        Ok(server)
    }

    /// SIGKILLs the server, waits `down`, and starts it again on the same ports and data.
    pub async fn kill_and_restart(self, down: Duration) -> anyhow::Result<Server> {
        let port = self.port;
        let stopped = self.kill_and_hold();
        tokio::time::sleep(down).await;
        stopped.start_again(port).await
    }

    /// SIGKILLs the server and keeps what is needed to start it again on the same ports.
    pub fn kill_and_hold(mut self) -> StoppedServer {
        self.proc.signal(libc::SIGKILL);
        let _ = self.proc.child.wait();
        StoppedServer {
            zenoh_endpoint: self.zenoh_endpoint.clone(),
            data_dir: self.data_dir.clone(),
            extra_args: std::mem::take(&mut self.extra_args),
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://127.0.0.1:{}{path}", self.port)
    }

    async fn wait_healthy(&mut self, timeout: Duration) -> anyhow::Result<()> {
        let client = reqwest::Client::new();
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(st) = self.proc.child.try_wait()? {
                bail!(
                    "server exited before it was healthy ({st}):\n{}",
                    self.proc.log_tail()
                );
            }
            // The answer must be our server's: a port that was free a moment ago may have gone
            // to another test's server, which would answer while ours fails to bind. Ours
            // logs that it listens once its ports are its own.
            if let Ok(r) = client.get(self.url("/api/health")).send().await
                && r.status().is_success()
                && self.proc.log_tail_all().contains("server listening")
                && self.proc.child.try_wait()?.is_none()
            {
                return Ok(());
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        bail!(
            "server not healthy within {timeout:?}:\n{}",
            self.proc.log_tail()
        )
    }
}

/// `NMT_E2E_PLAIN_BUS=1`: server and gateways speak plain TCP on loopback
/// (`--insecure-loopback`; records are still sealed), to measure what TLS costs beside it.
pub fn plain_bus() -> bool {
    std::env::var_os("NMT_E2E_PLAIN_BUS").is_some_and(|v| v == "1")
}

/// The devices the end-to-end tests run, enrolled at site `demo` before the server first
/// starts (a device enrolled later is admitted too, after the server reopens its session).
pub const TEST_DEVICES: &[&str] = &[
    "arm-1", "arm-2", "ankle-1", "ankle-k", "ankle-t", "arm-k", "arm-lat", "arm-s", "arm-t",
    "arm-w", "arm-p", "bad-1", "ankle-d", "arm-u", "arm-hw", "ankle-hw",
];

/// Gateways of the ingest load bench, enrolled with the others.
pub const LOAD_DEVICES: usize = 50;

/// Where `server device enroll` wrote a test device's credentials.
pub fn credentials_dir(data_dir: &Path, device: &str) -> PathBuf {
    data_dir.join("credentials").join(device)
}

/// Enrols [`TEST_DEVICES`] and the load bench's gateways with the real `server device enroll`,
/// once per data dir.
fn enrol_test_devices(data_dir: &Path) -> anyhow::Result<()> {
    if data_dir.join("credentials").exists() {
        return Ok(());
    }
    let load: Vec<String> = (0..LOAD_DEVICES).map(|i| format!("load-{i:02}")).collect();
    let mut cmd = Command::new(binary("server")?);
    cmd.args(["device", "enroll", "--site", "demo", "--data-dir"])
        .arg(data_dir)
        .arg("--out")
        .arg(data_dir.join("credentials"));
    for d in TEST_DEVICES
        .iter()
        .copied()
        .chain(load.iter().map(String::as_str))
    {
        cmd.args(["--device", d]);
    }
    let out = cmd.output()?;
    if !out.status.success() {
        bail!(
            "server device enroll failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(())
}

/// Runs `server device <args>` on a data dir (revoke, list...); its stdout.
pub fn server_device(data_dir: &Path, args: &[&str]) -> anyhow::Result<String> {
    let out = Command::new(binary("server")?)
        .arg("device")
        .args(args)
        .arg("--data-dir")
        .arg(data_dir)
        .output()?;
    if !out.status.success() {
        bail!(
            "server device {args:?} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The log filter of the programs a test starts: `NMT_E2E_RUST_LOG` when set (to see zenoh's
/// access-control decisions, say), else info with zenoh's warnings.
pub fn log_filter() -> String {
    std::env::var("NMT_E2E_RUST_LOG").unwrap_or_else(|_| "info,zenoh=warn".into())
}

/// A killed server's address and data, to start it again.
pub struct StoppedServer {
    pub zenoh_endpoint: String,
    pub data_dir: PathBuf,
    pub extra_args: Vec<String>,
}

impl StoppedServer {
    pub async fn start_again(self, port: u16) -> anyhow::Result<Server> {
        Server::launch(
            port,
            self.zenoh_endpoint,
            self.data_dir,
            true,
            self.extra_args,
        )
        .await
    }
}

/// Our `router` on a json5 file (`server router config` writes one), once it listens.
pub async fn start_router(config: &Path) -> anyhow::Result<Proc> {
    let mut cmd = Command::new(binary("router")?);
    cmd.arg("--config")
        .arg(config)
        .env("RUST_LOG", log_filter());
    let mut router = Proc::spawn(&format!("router-{}", free_port()), &mut cmd)?;
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if router.log_tail_all().contains("router listening") {
            return Ok(router);
        }
        if let Some(st) = router.child.try_wait()? {
            bail!("the router exited ({st}):\n{}", router.log_tail());
        }
        if Instant::now() > deadline {
            bail!(
                "the router did not listen within 30 s:\n{}",
                router.log_tail()
            );
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A gateway connecting to `zenoh_endpoint`, with its spool in `data_dir`.
pub fn start_gateway_to(
    zenoh_endpoint: &str,
    data_dir: &Path,
    site: &str,
    device: &str,
    trainer: &str,
    extra: &[&str],
) -> anyhow::Result<Proc> {
    let mut cmd = Command::new(binary("gateway")?);
    cmd.args([
        "run",
        "--site",
        site,
        "--device",
        device,
        "--trainer",
        trainer,
    ])
    .arg("--connect")
    .arg(zenoh_endpoint);
    // The device's own credentials unless the test brings others (or none).
    let creds = credentials_dir(data_dir, device);
    if !extra
        .iter()
        .any(|a| a.starts_with("--credentials") || *a == "--no-credentials")
        && creds.exists()
    {
        cmd.arg("--credentials").arg(creds);
    }
    if plain_bus() {
        cmd.arg("--insecure-loopback");
    }
    cmd.arg("--spool")
        .arg(data_dir.join(format!("{device}.spool.sqlite")))
        .args(extra.iter().filter(|a| **a != "--no-credentials"))
        .env("RUST_LOG", log_filter());
    Proc::spawn(&format!("gateway-{device}-{}", free_port()), &mut cmd)
}

/// A gateway on a simulated trainer, connected to a server's zenoh listener.
pub fn start_gateway(
    server: &Server,
    site: &str,
    device: &str,
    trainer: &str,
    extra: &[&str],
) -> anyhow::Result<Proc> {
    start_gateway_to(
        &server.zenoh_endpoint,
        &server.data_dir,
        site,
        device,
        trainer,
        extra,
    )
}

/// A logged-in HTTP client (cookie jar + CSRF token): the server's one test client.
pub use server::testkit::TestClient as ApiClient;

impl server::testkit::BaseUrl for Server {
    fn base_url(&self) -> String {
        self.url("")
    }
}

/// Polls `check` until it returns `Some`, or fails after `timeout` with `what`.
pub async fn eventually<T, F, Fut>(timeout: Duration, what: &str, mut check: F) -> anyhow::Result<T>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = anyhow::Result<Option<T>>>,
{
    let deadline = Instant::now() + timeout;
    let mut last_err = None;
    while Instant::now() < deadline {
        match check().await {
            Ok(Some(v)) => return Ok(v),
            Ok(None) => {}
            Err(e) => last_err = Some(e),
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    match last_err {
        Some(e) => Err(e.context(format!("timed out waiting for {what}"))),
        None => bail!("timed out after {timeout:?} waiting for {what}"),
    }
}

/// axe-core's `axe.min.js` (4.12, as `axe-playwright-python` ships it; `cargo xtask test`
/// installs `tests/python/requirements-nodeps.txt` into the test virtualenv).
pub fn axe_source() -> anyhow::Result<String> {
    let python = python()?;
    let out = Command::new(&python)
        .args([
            "-c",
            "import sysconfig; print(sysconfig.get_paths()['purelib'])",
        ])
        .output()?;
    anyhow::ensure!(
        out.status.success(),
        "{} found no site-packages",
        python.display()
    );
    let dir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    let file = dir.join("axe_playwright_python").join("axe.min.js");
    std::fs::read_to_string(&file).map_err(|e| {
        anyhow::anyhow!(
            "{}: {e} (`cargo xtask test` installs tests/python/requirements-nodeps.txt)",
            file.display()
        )
    })
}

/// Headless Debian Chromium driven by Debian's chromedriver over WebDriver.
pub struct Browser {
    pub client: fantoccini::Client,
    _driver: Proc,
    _profile: PathBuf,
}

impl Drop for Browser {
    /// Chromium is chromedriver's child, not ours: killing the driver leaves it running, so
    /// it is found by its own profile directory and killed too.
    fn drop(&mut self) {
        let _ = Command::new("pkill")
            .arg("-KILL")
            .arg("-f")
            .arg(format!("--user-data-dir={}", self._profile.display()))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
    }
}

impl Browser {
    pub async fn start() -> anyhow::Result<Browser> {
        let port = free_port();
        let driver = Proc::spawn(
            &format!("chromedriver-{port}"),
            Command::new("chromedriver").arg(format!("--port={port}")),
        )
        .context(
            "chromedriver not installed? `cargo xtask test` installs Debian's chromium-driver",
        )?;
        let profile = artifacts_dir().join(format!("chrome-profile-{}-{port}", std::process::id()));
        std::fs::create_dir_all(&profile)?;
        let args = vec![
            "--headless".to_string(),
            "--no-sandbox".into(),
            "--disable-gpu".into(),
            "--disable-dev-shm-usage".into(),
            "--disable-background-networking".into(),
            "--disable-component-update".into(),
            "--disable-sync".into(),
            "--disable-quic".into(),
            "--no-first-run".into(),
            "--window-size=1280,900".into(),
            format!("--user-data-dir={}", profile.display()),
        ];
        let mut caps = serde_json::Map::new();
        caps.insert(
            "goog:chromeOptions".into(),
            serde_json::json!({"args": args, "binary": chromium_binary()}),
        );
        let url = format!("http://127.0.0.1:{port}");
        let deadline = Instant::now() + Duration::from_secs(30);
        let client = loop {
            match fantoccini::ClientBuilder::new(
                hyper_util::client::legacy::connect::HttpConnector::new(),
            )
            .capabilities(caps.clone())
            .connect(&url)
            .await
            {
                Ok(c) => break c,
                Err(e) if Instant::now() < deadline => {
                    let _ = e;
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
                Err(e) => {
                    bail!(
                        "could not start a Chromium session: {e}\n{}",
                        driver.log_tail()
                    )
                }
            }
        };
        Ok(Browser {
            client,
            _driver: driver,
            _profile: profile,
        })
    }

    /// The texts of the error boxes on the page and its address, for a failed wait's message.
    async fn page_errors(&self) -> String {
        let url = self
            .client
            .current_url()
            .await
            .map(|u| u.to_string())
            .unwrap_or_default();
        let errors = self
            .client
            .execute(
                "return Array.from(document.querySelectorAll('.error')).map(e => (e.getAttribute('data-code') || '') + ': ' + e.innerText.trim());",
                vec![],
            )
            .await
            .ok()
            .and_then(|v| serde_json::from_value::<Vec<String>>(v).ok())
            .unwrap_or_default();
        format!("(page {url}; errors shown: {errors:?})")
    }

    /// The page as a person sees it at laptop and tablet width: axe-core finds no violation,
    /// then at 1366 and at 820 px the page never scrolls sideways and a screenshot with `element`
    /// in view goes to `target/e2e/{name}-{width}.png`. The window is left at 1366 px.
    pub async fn checked_shots(&self, element: &str, name: &str) -> anyhow::Result<()> {
        let axe = axe_source()?;
        let violations = self.axe_violations(&axe, name).await?;
        anyhow::ensure!(
            violations.is_empty(),
            "accessibility violations on {name}:\n{}",
            violations.join("\n")
        );
        for width in [1366u32, 820] {
            self.client.set_window_size(width, 1000).await?;
            tokio::time::sleep(Duration::from_millis(300)).await;
            self.scroll_to(element).await?;
            let shot = self.screenshot(&format!("{name}-{width}")).await?;
            eprintln!("screenshot: {}", shot.display());
            let sideways = self
                .client
                .execute(
                    "return document.documentElement.scrollWidth - document.documentElement.clientWidth;",
                    vec![],
                )
                .await?;
            anyhow::ensure!(
                sideways.as_i64().unwrap_or(1) <= 0,
                "{name}: the page scrolls sideways by {sideways} px at {width} px"
            );
        }
        self.client.set_window_size(1366, 1000).await?;
        Ok(())
    }

    /// Scrolls the first element matching `css` into view (before a screenshot).
    pub async fn scroll_to(&self, css: &str) -> anyhow::Result<()> {
        self.client
            .execute(
                "const e = document.querySelector(arguments[0]); if (e) e.scrollIntoView({block: 'center'});",
                vec![serde_json::json!(css)],
            )
            .await?;
        Ok(())
    }

    /// Saves a PNG screenshot under `target/e2e/` and returns its path.
    pub async fn screenshot(&self, name: &str) -> anyhow::Result<PathBuf> {
        let png = self.client.screenshot().await?;
        let path = artifacts_dir().join(format!("{name}.png"));
        std::fs::write(&path, png)?;
        Ok(path)
    }

    /// Opens `path` of `server` in this browser.
    pub async fn open(&self, server: &Server, path: &str) -> anyhow::Result<()> {
        self.client.goto(&server.url(path)).await?;
        Ok(())
    }

    /// Waits up to `timeout` for an element matching `css`.
    pub async fn wait_css(
        &self,
        css: &str,
        timeout: Duration,
    ) -> anyhow::Result<fantoccini::elements::Element> {
        let found = self
            .client
            .wait()
            .at_most(timeout)
            .for_element(fantoccini::Locator::Css(css))
            .await;
        match found {
            Ok(el) => Ok(el),
            Err(e) => bail!(
                "no `{css}` on the page within {timeout:?}: {e} {}",
                self.page_errors().await
            ),
        }
    }

    /// Logs in through the login form and waits for the role-aware menu.
    pub async fn login(&self, server: &Server, email: &str, password: &str) -> anyhow::Result<()> {
        self.open(server, "/login").await?;
        let t = Duration::from_secs(20);
        let field = self.wait_css("#email", t).await?;
        field.clear().await?;
        field.send_keys(email).await?;
        let pw = self.wait_css("#password", t).await?;
        pw.clear().await?;
        pw.send_keys(password).await?;
        self.wait_css("button#login", t).await?.click().await?;
        self.wait_css("nav#nav", t)
            .await
            .with_context(|| format!("logging in as {email}"))?;
        Ok(())
    }

    /// An attribute of the first element matching `css`, `None` if there is no such element
    /// or attribute.
    pub async fn attr(&self, css: &str, name: &str) -> anyhow::Result<Option<String>> {
        match self.client.find(fantoccini::Locator::Css(css)).await {
            Ok(el) => Ok(el.attr(name).await?),
            Err(e) if e.is_no_such_element() => Ok(None),
            Err(e) => Err(e.into()),
        }
    }

    /// Polls until the attribute `name` of `css` satisfies `ok`, returning its value.
    pub async fn wait_attr(
        &self,
        css: &str,
        name: &str,
        timeout: Duration,
        ok: impl Fn(&str) -> bool,
    ) -> anyhow::Result<String> {
        let what = format!("`{name}` of `{css}`");
        let r = eventually(timeout, &what, || {
            let ok = &ok;
            async move { Ok(self.attr(css, name).await?.filter(|v| ok(v.as_str()))) }
        })
        .await;
        match r {
            Ok(v) => Ok(v),
            Err(e) => {
                let last = self.attr(css, name).await.ok().flatten();
                Err(e.context(format!("last value {last:?} {}", self.page_errors().await)))
            }
        }
    }

    /// The pixels of a canvas as a data URL (PNG), to compare two moments.
    pub async fn canvas_data_url(&self, css: &str) -> anyhow::Result<String> {
        let v = self
            .client
            .execute(
                "const c = document.querySelector(arguments[0]); return c ? c.toDataURL() : null;",
                vec![serde_json::json!(css)],
            )
            .await?;
        v.as_str()
            .map(str::to_owned)
            .with_context(|| format!("no canvas `{css}`"))
    }

    /// A request made by the page itself (its session cookie; the CSRF token from
    /// `GET /api/v1/auth/me` on state-changing methods), so that what the server lets *this
    /// browser's user* do is checked, not what the menu shows. Returns status and JSON body.
    pub async fn fetch(
        &self,
        method: &str,
        path: &str,
        body: Option<serde_json::Value>,
    ) -> anyhow::Result<(u16, serde_json::Value)> {
        const JS: &str = r#"
            const [method, path, body, done] = arguments;
            (async () => {
                const headers = {"Accept": "application/json"};
                if (method !== "GET") {
                    const me = await fetch("/api/v1/auth/me").then(r => r.json());
                    headers["X-CSRF-Token"] = me.csrf_token || "";
                    headers["Content-Type"] = "application/json";
                }
                const r = await fetch(path, {method, headers, body: body === null ? undefined : JSON.stringify(body)});
                const text = await r.text();
                let json = null;
                try { json = text ? JSON.parse(text) : null; } catch (e) { json = text; }
                done({status: r.status, body: json});
            })().catch(e => done({status: 0, body: String(e)}));
        "#;
        let v = self
            .client
            .execute_async(
                JS,
                vec![
                    serde_json::json!(method),
                    serde_json::json!(path),
                    body.unwrap_or(serde_json::Value::Null),
                ],
            )
            .await?;
        let status = v["status"].as_u64().context("fetch gave no status")? as u16;
        Ok((status, v["body"].clone()))
    }

    /// Runs axe-core (`axe`: [`axe_source`]) on the page as it is, with the WCAG 2.1 A and AA
    /// rules; one line per violation: `page`, rule, impact, help and up to six elements.
    pub async fn axe_violations(&self, axe: &str, page: &str) -> anyhow::Result<Vec<String>> {
        let present = self
            .client
            .execute("return typeof axe !== 'undefined';", vec![])
            .await?;
        if present != serde_json::Value::Bool(true) {
            self.client
                .execute(&format!("{axe}\n;return true;"), vec![])
                .await?;
        }
        let found = self
            .client
            .execute_async(
                r#"const done = arguments[arguments.length - 1];
                   axe.run(document, {runOnly: {type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa']}})
                     .then(r => done(r.violations.map(v => ({
                         id: v.id, impact: v.impact, help: v.help,
                         nodes: v.nodes.slice(0, 6).map(n => n.target.join(' '))}))))
                     .catch(e => done([{id: 'axe-error', impact: 'critical', help: String(e), nodes: []}]));"#,
                vec![],
            )
            .await?;
        Ok(found
            .as_array()
            .cloned()
            .unwrap_or_default()
            .iter()
            .map(|v| {
                format!(
                    "{page}: {} ({}): {} at {}",
                    v["id"].as_str().unwrap_or("?"),
                    v["impact"].as_str().unwrap_or("?"),
                    v["help"].as_str().unwrap_or(""),
                    v["nodes"]
                )
            })
            .collect())
    }

    pub async fn close(self) -> anyhow::Result<()> {
        self.client.clone().close().await?;
        Ok(())
    }
}

fn chromium_binary() -> String {
    for c in ["/usr/bin/chromium", "/usr/bin/chromium-browser"] {
        if Path::new(c).is_file() {
            return c.to_owned();
        }
    }
    "chromium".to_owned()
}

/// A raw zenoh session as the enrolled test device `device` (its credentials from the server's
/// data dir, mutual TLS): for tests that send what a real gateway never would.
pub async fn device_session(server: &Server, device: &str) -> anyhow::Result<zenoh::Session> {
    device_session_to(&server.zenoh_endpoint, &server.data_dir, device).await
}

/// [`device_session`] to a zenoh endpoint, with the credentials from a server's data dir.
pub async fn device_session_to(
    zenoh_endpoint: &str,
    data_dir: &Path,
    device: &str,
) -> anyhow::Result<zenoh::Session> {
    let creds = credentials_dir(data_dir, device);
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh setting {k}: {e}"))
    };
    set("mode", "\"peer\"".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    set("connect/endpoints", format!("[\"{zenoh_endpoint}\"]"))?;
    // zenoh presents a client certificate only with mTLS on.
    set("transport/link/tls/enable_mtls", "true".into())?;
    for (k, f) in [
        ("root_ca_certificate", "ca.pem"),
        ("connect_certificate", "cert.pem"),
        ("connect_private_key", "key.pem"),
    ] {
        set(
            &format!("transport/link/tls/{k}"),
            format!("\"{}\"", creds.join(f).display()),
        )?;
    }
    zenoh::open(c)
        .await
        .map_err(|e| anyhow::anyhow!("zenoh open: {e}"))
}

/// Offers `payload` on a `trial` key and returns the server's ack, checking that the server
/// sealed it.
pub async fn offer_trial(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
) -> anyhow::Result<protocol::TrialAck> {
    let replies = session
        .get(key)
        .payload(payload)
        .timeout(Duration::from_secs(20))
        .await
        .map_err(|e| anyhow::anyhow!("get: {e}"))?;
    let reply = replies
        .recv_async()
        .await
        .map_err(|e| anyhow::anyhow!("no reply: {e}"))?;
    let sealed: protocol::Sealed = protocol::decode(
        &reply
            .result()
            .map_err(|_| anyhow::anyhow!("error reply"))?
            .payload()
            .to_bytes(),
    )?;
    anyhow::ensure!(
        sealed.signer.starts_with("server."),
        "the ack is sealed by {}, not a server",
        sealed.signer
    );
    Ok(protocol::decode(&sealed.body)?)
}

/// Whether the server shows `device` online.
pub async fn is_online(api: &ApiClient, device: &str) -> anyhow::Result<bool> {
    let d = api.get_json("/api/v1/devices").await?;
    Ok(d.as_array()
        .is_some_and(|a| a.iter().any(|d| d["id"] == device && d["online"] == true)))
}
