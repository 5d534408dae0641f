//! A throwaway PostgreSQL server for the tests and the demo: Debian's `postgresql` binaries,
//! `initdb` into a fresh directory under the system's temporary directory, `postgres` on a free
//! port of 127.0.0.1 with its Unix socket in that directory, password authentication
//! (SCRAM-SHA-256) for the one superuser [`USER`], stopped (fast shutdown) and removed when the
//! [`PgServer`] is dropped.
//!
//! PostgreSQL refuses to run as root. When this process is root (CI is), `initdb` and
//! `postgres` run as an unprivileged user instead: `NMT_PG_USER`, else `postgres` (the user
//! Debian's package creates), else `nobody`; the directory is handed to that user. The
//! binaries are found in `NMT_PG_BIN`, else the newest `/usr/lib/postgresql/*/bin`, else on
//! `PATH`. `cargo xtask test` installs the package when it is missing.
//!
//! The server is started from a thread of its own that lives as long as the [`PgServer`], and
//! asks the kernel to send it SIGINT when that thread ends (`PR_SET_PDEATHSIG`), so a test
//! process that is killed does not leave a PostgreSQL server behind.

use std::io::{Read, Write};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The superuser `initdb` makes (its password is random, in [`PgServer::url`]).
pub const USER: &str = "nmt";

/// Why a server could not be started or used.
#[derive(Debug)]
pub struct PgError(String);

impl std::fmt::Display for PgError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for PgError {}

fn err(msg: impl Into<String>) -> PgError {
    PgError(msg.into())
}

/// How the server runs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Options {
    /// Keep PostgreSQL's durability (fsync, synchronous commit). Tests leave it off: they never
    /// survive the machine, and it makes every commit wait for the disk.
    pub durable: bool,
}

/// A running PostgreSQL server; stopped and its directory removed on drop.
pub struct PgServer {
    child: Child,
    dir: PathBuf,
    port: u16,
    password: String,
    bin: PathBuf,
    /// Dropping it lets the keeper thread end (see the module docs).
    _keeper: std::sync::mpsc::Sender<()>,
}

impl PgServer {
    /// `initdb` and start a server with the test defaults.
    pub fn start() -> Result<PgServer, PgError> {
        Self::start_with(Options::default())
    }

    pub fn start_with(options: Options) -> Result<PgServer, PgError> {
        let bin = bin_dir()?;
        let runas = run_as()?;
        let dir = make_dir(runas)?;
        let result = (|| {
            let password = random_hex(16);
            let pwfile = dir.join("pwfile");
            write_owned(&pwfile, &format!("{password}\n"), runas)?;
            let mut initdb = Command::new(bin.join("initdb"));
            initdb
                .arg("-D")
                .arg(dir.join("data"))
                .args(["-U", USER, "--auth=scram-sha-256", "-E", "UTF8"])
                .args(["--no-locale", "--no-sync", "--no-instructions"])
                .arg(format!("--pwfile={}", pwfile.display()));
            let out = as_user(&mut initdb, runas, &dir)
                .stdin(Stdio::null())
                .output()
                .map_err(|e| {
                    err(format!(
                        "failed to run {}: {e}",
                        bin.join("initdb").display()
                    ))
                })?;
            let _ = std::fs::remove_file(&pwfile);
            if !out.status.success() {
                return Err(err(format!(
                    "initdb failed ({}): {}{}",
                    out.status,
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                )));
            }
            let sock = dir.join("sock");
            std::fs::create_dir(&sock).map_err(|e| err(format!("{}: {e}", sock.display())))?;
            chown(&sock, runas)?;
            // A port free a moment ago can be taken before postgres binds it: try a few.
            let mut last = String::new();
            for _ in 0..5 {
                let port = free_port()?;
                match launch(&bin, &dir, port, options, runas) {
                    Ok((child, keeper)) => {
                        return Ok(PgServer {
                            child,
                            dir: dir.clone(),
                            port,
                            password: password.clone(),
                            bin: bin.clone(),
                            _keeper: keeper,
                        });
                    }
                    Err(Launch::PortTaken(log)) => last = log,
                    Err(Launch::Failed(e)) => return Err(e),
                }
            }
            Err(err(format!("postgres could not bind a free port: {last}")))
        })();
        if result.is_err() {
            let _ = std::fs::remove_dir_all(&dir);
        }
        result
    }

    pub fn port(&self) -> u16 {
        self.port
    }

    /// The URL of the `postgres` database, as sqlx and libpq read it.
    pub fn url(&self) -> String {
        self.url_for("postgres")
    }

    /// The URL of database `name` on this server.
    pub fn url_for(&self, name: &str) -> String {
        format!(
            "postgres://{USER}:{}@127.0.0.1:{}/{name}",
            self.password, self.port
        )
    }

    /// Creates database `name` (letters, digits and `_`) with `psql`, and returns its URL.
    pub fn create_database(&self, name: &str) -> Result<String, PgError> {
        if name.is_empty() || !name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
            return Err(err(format!("`{name}` is not a plain database name")));
        }
        let out = Command::new(self.bin.join("psql"))
            .args(["-h", "127.0.0.1", "-p", &self.port.to_string(), "-U", USER])
            .args(["-d", "postgres", "-v", "ON_ERROR_STOP=1", "-q", "-c"])
            .arg(format!("CREATE DATABASE {name}"))
            .env("PGPASSWORD", &self.password)
            .stdin(Stdio::null())
            .output()
            .map_err(|e| err(format!("failed to run psql: {e}")))?;
        if !out.status.success() {
            return Err(err(format!(
                "CREATE DATABASE {name} failed: {}",
                String::from_utf8_lossy(&out.stderr)
            )));
        }
        Ok(self.url_for(name))
    }

    /// The server's log so far (for failure messages).
    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("postgres.log")).unwrap_or_default()
    }
}

impl Drop for PgServer {
    fn drop(&mut self) {
        // SIGINT is PostgreSQL's fast shutdown: clients are disconnected, the server exits.
        signal(&self.child, libc::SIGINT);
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if Instant::now() > deadline => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

enum Launch {
    PortTaken(String),
    Failed(PgError),
}

/// Starts `postgres` on `port` from a keeper thread and waits until it accepts connections.
fn launch(
    bin: &Path,
    dir: &Path,
    port: u16,
    options: Options,
    runas: Option<(u32, u32)>,
) -> Result<(Child, std::sync::mpsc::Sender<()>), Launch> {
    let log_path = dir.join("postgres.log");
    let log = std::fs::File::create(&log_path)
        .map_err(|e| Launch::Failed(err(format!("{}: {e}", log_path.display()))))?;
    let mut cmd = Command::new(bin.join("postgres"));
    cmd.arg("-D")
        .arg(dir.join("data"))
        .args(["-p", &port.to_string()])
        .args(["-c", "listen_addresses=127.0.0.1"])
        .arg("-c")
        .arg(format!(
            "unix_socket_directories={}",
            dir.join("sock").display()
        ))
        .args(["-c", "max_connections=200", "-c", "shared_buffers=32MB"]);
    if !options.durable {
        cmd.args(["-c", "fsync=off", "-c", "synchronous_commit=off"])
            .args(["-c", "full_page_writes=off"]);
    }
    as_user(&mut cmd, runas, dir)
        .stdin(Stdio::null())
        .stdout(Stdio::from(
            log.try_clone()
                .map_err(|e| Launch::Failed(err(e.to_string())))?,
        ))
        .stderr(Stdio::from(log))
        // Its own process group: a Ctrl-C at the terminal reaches the demo, which stops
        // PostgreSQL last, after what uses it.
        .process_group(0);
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: prctl and getppid are async-signal-safe and touch no memory of ours.
    unsafe {
        cmd.pre_exec(move || {
            // prctl is variadic: every argument is passed as the kernel reads it, unsigned long.
            let sig = libc::SIGINT as libc::c_ulong;
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                sig,
                0 as libc::c_ulong,
                0 as libc::c_ulong,
                0 as libc::c_ulong,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died before the request was made.
            if libc::getppid() != parent {
                return Err(std::io::Error::other("the parent is gone"));
            }
            Ok(())
        });
    }
    let (child_tx, child_rx) = std::sync::mpsc::channel();
    let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
    std::thread::Builder::new()
        .name(format!("postgres-{port}"))
        .spawn(move || {
            let _ = child_tx.send(cmd.spawn());
            // Lives until the PgServer is dropped (or the process ends): the server's
            // parent-death signal is tied to this thread.
            let _ = stop_rx.recv();
        })
        .map_err(|e| Launch::Failed(err(format!("failed to start a thread: {e}"))))?;
    let mut child = child_rx
        .recv()
        .map_err(|_| Launch::Failed(err("the keeper thread ended")))?
        .map_err(|e| Launch::Failed(err(format!("failed to start postgres: {e}"))))?;
    let deadline = Instant::now() + Duration::from_secs(60);
    let pid_file = dir.join("data").join("postmaster.pid");
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            let log = std::fs::read_to_string(&log_path).unwrap_or_default();
            if log.contains("could not bind") || log.contains("already in use") {
                return Err(Launch::PortTaken(log));
            }
            return Err(Launch::Failed(err(format!(
                "postgres exited ({status}): {log}"
            ))));
        }
        // The eighth line of postmaster.pid is the server's status (PostgreSQL ≥ 10).
        let ready = std::fs::read_to_string(&pid_file)
            .map(|s| s.lines().nth(7).is_some_and(|l| l.trim() == "ready"))
            .unwrap_or(false);
        if ready && std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
            return Ok((child, stop_tx));
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            let log = std::fs::read_to_string(&log_path).unwrap_or_default();
            return Err(Launch::Failed(err(format!(
                "postgres did not become ready within 60 s: {log}"
            ))));
        }
        std::thread::sleep(Duration::from_millis(25));
    }
}

/// Sets the user, the working directory and a plain environment for a PostgreSQL program.
fn as_user<'a>(cmd: &'a mut Command, runas: Option<(u32, u32)>, dir: &Path) -> &'a mut Command {
    cmd.current_dir(dir)
        .env_remove("PGDATA")
        .env("LC_ALL", "C")
        .env("TZ", "UTC");
    if let Some((uid, gid)) = runas {
        // std drops the supplementary groups when root changes user.
        cmd.gid(gid).uid(uid);
    }
    cmd
}

/// The directory holding `initdb` and `postgres`.
pub fn bin_dir() -> Result<PathBuf, PgError> {
    if let Some(d) = std::env::var_os("NMT_PG_BIN") {
        return Ok(PathBuf::from(d));
    }
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let v = e.file_name().to_str()?.parse::<u32>().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").is_file().then_some((v, bin))
        })
        .collect();
    versions.sort();
    if let Some((_, bin)) = versions.pop() {
        return Ok(bin);
    }
    if let Some(path) = std::env::var_os("PATH") {
        for d in std::env::split_paths(&path) {
            let initdb = d.join("initdb");
            if initdb.is_file() {
                // Debian links /usr/local/bin/initdb to the versioned directory.
                let real = std::fs::canonicalize(&initdb).unwrap_or(initdb);
                if let Some(parent) = real.parent() {
                    return Ok(parent.to_path_buf());
                }
            }
        }
    }
    Err(err(
        "PostgreSQL is not installed (no initdb): `apt-get install postgresql` \
         (`cargo xtask test` does), or set NMT_PG_BIN to the directory of initdb and postgres",
    ))
}

/// The uid and gid PostgreSQL runs as when this process is root; `None` otherwise.
fn run_as() -> Result<Option<(u32, u32)>, PgError> {
    // SAFETY: geteuid has no preconditions and cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        return Ok(None);
    }
    let passwd = std::fs::read_to_string("/etc/passwd").unwrap_or_default();
    let find = |name: &str| {
        passwd.lines().find_map(|l| {
            let f: Vec<&str> = l.split(':').collect();
            (f.len() >= 4 && f[0] == name)
                .then(|| Some((f[2].parse().ok()?, f[3].parse().ok()?)))
                .flatten()
        })
    };
    let wanted = std::env::var("NMT_PG_USER").ok();
    let candidates: Vec<&str> = match &wanted {
        Some(u) => vec![u.as_str()],
        None => vec!["postgres", "nobody"],
    };
    for name in &candidates {
        if let Some(ids) = find(name) {
            return Ok(Some(ids));
        }
    }
    Err(err(format!(
        "running as root, and none of the users {candidates:?} exists to run PostgreSQL as \
         (it refuses root): create one with `useradd --system postgres` or set NMT_PG_USER"
    )))
}

/// A new directory under the temporary directory, owned by the user PostgreSQL runs as.
fn make_dir(runas: Option<(u32, u32)>) -> Result<PathBuf, PgError> {
    static N: AtomicU32 = AtomicU32::new(0);
    let base = std::env::temp_dir();
    for _ in 0..100 {
        let d = base.join(format!(
            "nmt-pg-{}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed),
            random_hex(4)
        ));
        match std::fs::create_dir(&d) {
            Ok(()) => {
                let _ = std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700));
                chown(&d, runas)?;
                return Ok(d);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(err(format!("{}: {e}", d.display()))),
        }
    }
    Err(err("could not make a temporary directory"))
}

fn chown(path: &Path, runas: Option<(u32, u32)>) -> Result<(), PgError> {
    if let Some((uid, gid)) = runas {
        std::os::unix::fs::chown(path, Some(uid), Some(gid))
            .map_err(|e| err(format!("chown {}: {e}", path.display())))?;
    }
    Ok(())
}

fn write_owned(path: &Path, text: &str, runas: Option<(u32, u32)>) -> Result<(), PgError> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(|e| err(format!("{}: {e}", path.display())))?;
    f.write_all(text.as_bytes())
        .map_err(|e| err(format!("{}: {e}", path.display())))?;
    chown(path, runas)
}

fn free_port() -> Result<u16, PgError> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| err(format!("no free port: {e}")))
}

fn random_hex(bytes: usize) -> String {
    let mut buf = vec![0u8; bytes];
    let ok = std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut buf))
        .is_ok();
    if !ok {
        // Not a secret worth more than a test server's lifetime; still unpredictable enough.
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        for (i, b) in buf.iter_mut().enumerate() {
            *b = (t >> ((i % 16) * 8)) as u8 ^ (std::process::id() as u8);
        }
    }
    buf.iter().map(|b| format!("{b:02x}")).collect()
}

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: sending a signal to our own child, which we have not reaped yet.
    unsafe {
        libc::kill(child.id() as libc::pid_t, sig);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_server_starts_accepts_a_database_and_is_gone_after_drop() {
        let pg = PgServer::start().unwrap();
        let url = pg.create_database("demo_1").unwrap();
        assert!(url.ends_with("/demo_1"), "{url}");
        assert!(pg.create_database("x; DROP").is_err());
        let port = pg.port();
        let dir = pg.dir.clone();
        assert!(std::net::TcpStream::connect(("127.0.0.1", port)).is_ok());
        // Root never owns the files: PostgreSQL would have refused to start.
        drop(pg);
        assert!(!dir.exists(), "{} is left behind", dir.display());
        assert!(std::net::TcpStream::connect(("127.0.0.1", port)).is_err());
    }

    #[test]
    fn two_servers_run_side_by_side() {
        let a = PgServer::start().unwrap();
        let b = PgServer::start().unwrap();
        assert_ne!(a.port(), b.port());
        assert_ne!(a.url(), b.url());
    }
}
