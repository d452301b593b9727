//! Helpers for the cross-process tests in `tests/tests/`.

pub mod checks;
pub mod netem;
pub mod twin;

use std::net::TcpListener;
use std::process::Command;

/// A loopback TCP port that was free a moment ago.
///
/// # Panics
/// If the OS has no free port to give.
#[must_use]
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// The `tests/python` directory.
#[must_use]
pub fn python_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("python")
}

/// The path of a workspace binary, built first with the profile the tests run under, so a
/// cross-process test never runs a stale binary. Every binary of the workspace is built at
/// once (once per test process): one feature resolution for all of them, where a build per
/// package rebuilt Zenoh for each package's own feature set (85 s for the router alone). With
/// the workspace's tests as well (`--tests`), so that the features are those `cargo test
/// --workspace` resolved (dev-dependencies included) and its artifacts are reused: `--bins`
/// alone resolved without dev-dependencies (`libc`, `rand`, `serde`... with other features)
/// and rebuilt nearly every crate (CI's five drills, the first tests to build, took 669 s; 74 s
/// here with everything built).
///
/// # Panics
/// If cargo cannot build them.
#[must_use]
pub fn workspace_binary(package: &str, bin: &str) -> std::path::PathBuf {
    static BUILT: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_owned();
    let release = !cfg!(debug_assertions);
    let built = BUILT.get_or_init(|| {
        let mut cargo =
            std::process::Command::new(std::env::var("CARGO").unwrap_or("cargo".into()));
        cargo
            .current_dir(&root)
            .args(["build", "--quiet", "--workspace", "--bins", "--tests"]);
        // Without the variables `cargo test` set for this test (`CARGO_PKG_*`,
        // `CARGO_MANIFEST_DIR`, ...): build scripts that watch any of them would otherwise see
        // a changed environment and rebuild their crates (rustls, quinn, Zenoh) on every run.
        for (key, _) in std::env::vars_os() {
            let key = key.to_string_lossy();
            if key.starts_with("CARGO_") && key != "CARGO_HOME" && key != "CARGO_TARGET_DIR" {
                cargo.env_remove(key.as_ref());
            }
        }
        if release {
            cargo.arg("--release");
        }
        match cargo.status() {
            Ok(s) if s.success() => Ok(()),
            Ok(s) => Err(format!("cargo build --workspace --bins --tests: {s}")),
            Err(e) => Err(format!("running cargo: {e}")),
        }
    });
    if let Err(why) = built {
        panic!("building {package}'s {bin}: {why}");
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map_or_else(|| root.join("target"), std::path::PathBuf::from);
    target
        .join(if release { "release" } else { "debug" })
        .join(bin)
}

/// A station's `--config` file in `dir`: Zenoh listening on `listen` (and connecting to
/// `connect`), recording into `dir/<name>-recordings`.
///
/// # Panics
/// If the file cannot be written.
#[must_use]
pub fn station_config(
    dir: &std::path::Path,
    name: &str,
    listen: u16,
    connect: Option<u16>,
) -> std::path::PathBuf {
    let connect = connect.map(|p| format!("tcp/127.0.0.1:{p}"));
    station_config_with(
        dir,
        name,
        &endpoints(&format!("tcp/127.0.0.1:{listen}"), connect.as_deref()),
    )
}

/// The same with any Zenoh endpoints (`tcp/10.77.2.2:7447`; plaintext beyond loopback is
/// declared isolated, as the test namespaces are).
///
/// # Panics
/// If the file cannot be written.
#[must_use]
pub fn station_config_at(
    dir: &std::path::Path,
    name: &str,
    listen: &str,
    connect: Option<&str>,
) -> std::path::PathBuf {
    let zenoh = endpoints(listen, connect) + "insecure_plaintext = true\n";
    station_config_with(dir, name, &zenoh)
}

fn endpoints(listen: &str, connect: Option<&str>) -> String {
    let connect = connect
        .map(|e| format!("connect = [{e:?}]\n"))
        .unwrap_or_default();
    format!("listen = [{listen:?}]\n{connect}")
}

/// The operator key file of the site(s) whose configs are in `dir`: both stations of a pair
/// and the web-status watching them share it (one operator for both sites, as on loopback).
#[must_use]
pub fn operator_key(dir: &std::path::Path) -> std::path::PathBuf {
    dir.join("operator.key")
}

/// A station's `--config` file in `dir` with `zenoh` as the body of its `[zenoh]` section
/// (TOML, subsections after the keys), recording into `dir/<name>-recordings`.
///
/// # Panics
/// If the file cannot be written.
#[must_use]
pub fn station_config_with(dir: &std::path::Path, name: &str, zenoh: &str) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let recordings = dir.join(format!("{name}-recordings"));
    std::fs::write(
        &path,
        format!(
            "[recording]\ndir = {:?}\n\n[operator]\nkey_file = {:?}\n\n[zenoh]\n{zenoh}",
            recordings.display().to_string(),
            operator_key(dir).display().to_string()
        ),
    )
    .expect("write config");
    path
}

/// The recordings a station with `station_config(dir, name, ..)` wrote, oldest first.
#[must_use]
pub fn recordings(dir: &std::path::Path, name: &str) -> Vec<std::path::PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(dir.join(format!("{name}-recordings")))
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

/// A master and a slave station on their own loopback ports, sharing a trial name and a
/// temporary directory for configs and recordings.
#[derive(Debug)]
pub struct StationPair {
    /// Configs and recordings.
    pub dir: std::path::PathBuf,
    /// The trial's name.
    pub trial: String,
    master_bin: std::path::PathBuf,
    slave_bin: std::path::PathBuf,
    master_cfg: std::path::PathBuf,
    slave_cfg: std::path::PathBuf,
    /// The slave's Zenoh endpoint, for clients.
    pub slave_endpoint: String,
    /// The master's Zenoh endpoint, for clients.
    pub master_endpoint: String,
    /// Network namespaces (master's, slave's) the stations run in, if any.
    netns: Option<(String, String)>,
}

impl StationPair {
    /// Builds the station binaries and writes the configs; `tag` names the trial and directory.
    ///
    /// # Panics
    /// If building or writing fails.
    #[must_use]
    pub fn new(tag: &str) -> Self {
        let master_bin = workspace_binary("station", "master-station");
        let slave_bin = workspace_binary("station", "slave-station");
        let dir = std::env::temp_dir().join(format!("telehaptic-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("test directory");
        let (slave_port, master_port) = (free_port(), free_port());
        Self {
            slave_cfg: station_config(&dir, "slave", slave_port, None),
            master_cfg: station_config(&dir, "master", master_port, Some(slave_port)),
            slave_endpoint: format!("tcp/127.0.0.1:{slave_port}"),
            master_endpoint: format!("tcp/127.0.0.1:{master_port}"),
            trial: format!("{tag}-{}", std::process::id()),
            dir,
            master_bin,
            slave_bin,
            netns: None,
        }
    }

    /// A pair in network namespaces: the slave listening on `slave_listen` in `slave_ns`, the
    /// master in `master_ns` reaching it at `master_connect` (through a relay, say).
    #[must_use]
    pub fn in_namespaces(
        tag: &str,
        namespaces: (&str, &str),
        slave_listen: &str,
        master_listen: &str,
        master_connect: &str,
    ) -> Self {
        let mut pair = Self::new(tag);
        pair.slave_cfg = station_config_at(&pair.dir, "slave", slave_listen, None);
        pair.master_cfg =
            station_config_at(&pair.dir, "master", master_listen, Some(master_connect));
        pair.slave_endpoint = slave_listen.to_owned();
        pair.master_endpoint = master_listen.to_owned();
        pair.inside(namespaces)
    }

    /// The same pair run in network namespaces (master's, slave's), with `ip netns exec`.
    #[must_use]
    pub fn inside(mut self, (master_ns, slave_ns): (&str, &str)) -> Self {
        self.netns = Some((master_ns.to_owned(), slave_ns.to_owned()));
        self
    }

    /// A pair whose `[zenoh]` sections are `master_zenoh` and `slave_zenoh` (see
    /// [`station_config_with`]): behind routers, say.
    #[must_use]
    pub fn with_zenoh(tag: &str, master_zenoh: &str, slave_zenoh: &str) -> Self {
        let mut pair = Self::new(tag);
        pair.master_cfg = station_config_with(&pair.dir, "master", master_zenoh);
        pair.slave_cfg = station_config_with(&pair.dir, "slave", slave_zenoh);
        pair
    }

    /// The same pair with both control loops at `rate_hz` (`[realtime] rate_hz`).
    #[must_use]
    pub fn at_rate(self, rate_hz: f64) -> Self {
        self.with_realtime(&format!("rate_hz = {rate_hz:?}"))
    }

    /// The same pair with `body` as both stations' `[realtime]` section.
    ///
    /// # Panics
    /// If the configs cannot be rewritten.
    #[must_use]
    pub fn with_realtime(self, body: &str) -> Self {
        for cfg in [&self.master_cfg, &self.slave_cfg] {
            let text = std::fs::read_to_string(cfg).expect("read config");
            std::fs::write(cfg, format!("{text}\n[realtime]\n{body}\n")).expect("write config");
        }
        self
    }

    fn command(
        &self,
        bin: &std::path::Path,
        cfg: &std::path::Path,
        args: &[&str],
        netns: Option<&str>,
    ) -> Command {
        let mut c = match netns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(bin);
                c
            }
            None => Command::new(bin),
        };
        c.args(["--trial", &self.trial, "--json", "--config"])
            .arg(cfg)
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        c
    }

    /// A `master-station` command with `args` added.
    #[must_use]
    pub fn master(&self, args: &[&str]) -> Command {
        let ns = self.netns.as_ref().map(|n| n.0.as_str());
        self.command(&self.master_bin, &self.master_cfg, args, ns)
    }

    /// A `slave-station` command with `args` added.
    #[must_use]
    pub fn slave(&self, args: &[&str]) -> Command {
        let ns = self.netns.as_ref().map(|n| n.1.as_str());
        self.command(&self.slave_bin, &self.slave_cfg, args, ns)
    }
}

impl Drop for StationPair {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A finished station's JSON summary.
///
/// # Panics
/// If the station failed or printed no JSON summary.
#[must_use]
pub fn summary(name: &str, out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{name} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{name}: no JSON summary ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// Reads a recording with the Python `mcap` package (`tests/python/read_recording.py`).
///
/// # Panics
/// If Python or the package is missing, or the script fails.
#[must_use]
pub fn python_read_recording(path: &std::path::Path) -> serde_json::Value {
    let out = Command::new("python3")
        .arg(python_dir().join("read_recording.py"))
        .arg(path)
        .output()
        .expect("python3 with mcap (pip install mcap==1.6.0; .ci/run installs it)");
    assert!(
        out.status.success(),
        "read_recording.py failed on {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON line")
}

/// `CLOCK_MONOTONIC` now (ns): the clock the stations stamp their records with.
#[must_use]
pub fn monotonic_ns() -> u64 {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// Why namespace tests cannot run here, if they cannot: they need root and `ip netns`.
///
/// # Panics
/// If they cannot run while `TELEHAPTIC_REQUIRE_NETNS` is set (`.ci/run` sets it), so that CI
/// never passes a namespace test it skipped.
#[must_use]
pub fn netns_unavailable() -> Option<String> {
    let why = netns_probe();
    if let Some(why) = &why
        && std::env::var_os("TELEHAPTIC_REQUIRE_NETNS").is_some()
    {
        panic!("namespace tests must run here (TELEHAPTIC_REQUIRE_NETNS is set), but: {why}");
    }
    why
}

fn netns_probe() -> Option<String> {
    // One name per call: the tests of one binary probe at once (a shared name made one of
    // them see `File exists` and skip).
    static PROBES: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    if !nix::unistd::Uid::effective().is_root() {
        return Some("needs root (network namespaces); CI runs as root".into());
    }
    let n = PROBES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let probe = format!("th-probe-{}-{n}", std::process::id());
    let ok = Command::new("ip")
        .args(["netns", "add", &probe])
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        let _ = Command::new("ip").args(["netns", "del", &probe]).status();
    }
    (!ok).then(|| "`ip netns add` failed (iproute2 missing, or no CAP_NET_ADMIN)".into())
}

/// A child process that is killed if the test ends (or panics) before it was waited for, so a
/// failing test leaves no station spinning on the cores the next test needs.
#[derive(Debug)]
pub struct Running {
    child: Option<std::process::Child>,
}

impl Running {
    /// Spawns `command`.
    ///
    /// # Panics
    /// If it cannot be started.
    #[must_use]
    pub fn spawn(command: &mut Command) -> Self {
        Self {
            child: Some(command.spawn().expect("starting a child process")),
        }
    }

    /// Its process id.
    #[must_use]
    pub fn pid(&self) -> nix::unistd::Pid {
        let child = self.child.as_ref().expect("running");
        nix::unistd::Pid::from_raw(i32::try_from(child.id()).expect("a pid"))
    }

    /// Sends `signal`.
    ///
    /// # Panics
    /// If the signal cannot be sent.
    pub fn signal(&self, signal: nix::sys::signal::Signal) {
        nix::sys::signal::kill(self.pid(), signal).expect("signalling a child");
    }

    /// Asks it to stop (SIGINT: a station finishes its recording and prints its summary), then
    /// collects what it printed.
    ///
    /// # Panics
    /// If it cannot be waited for.
    #[must_use]
    pub fn interrupt_and_wait(self) -> std::process::Output {
        self.signal(nix::sys::signal::Signal::SIGINT);
        self.wait()
    }

    /// Asks both to stop at once (SIGINT to each, then waits for each): two paired stations
    /// end together, so neither runs on without its peer while the other finishes (a station
    /// holds on the watchdog, 20 ms, once its peer is silent).
    ///
    /// # Panics
    /// If either cannot be signalled or waited for.
    #[must_use]
    pub fn interrupt_both_and_wait(
        a: Self,
        b: Self,
    ) -> (std::process::Output, std::process::Output) {
        a.signal(nix::sys::signal::Signal::SIGINT);
        b.signal(nix::sys::signal::Signal::SIGINT);
        (a.wait(), b.wait())
    }

    /// The first line it prints on stdout (waits for it), e.g. a service saying it is up;
    /// the rest of its stdout is then no longer collected.
    ///
    /// # Panics
    /// If its stdout was not piped or it ended without printing a line.
    #[must_use]
    pub fn first_stdout_line(&mut self) -> String {
        use std::io::BufRead;
        let stdout = self
            .child
            .as_mut()
            .and_then(|c| c.stdout.take())
            .expect("a piped stdout");
        let mut line = String::new();
        std::io::BufReader::new(stdout)
            .read_line(&mut line)
            .expect("reading a child's stdout");
        assert!(!line.is_empty(), "the child ended without printing a line");
        line
    }

    /// Whether it is still running (it has not exited or been killed).
    ///
    /// # Panics
    /// If its state cannot be read.
    #[must_use]
    pub fn is_running(&mut self) -> bool {
        let child = self.child.as_mut().expect("not yet waited for");
        child.try_wait().expect("reading a child's state").is_none()
    }

    /// Waits for it to end by itself and collects what it printed.
    ///
    /// # Panics
    /// If it cannot be waited for.
    #[must_use]
    pub fn wait(mut self) -> std::process::Output {
        self.child
            .take()
            .expect("running")
            .wait_with_output()
            .expect("waiting for a child")
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Runs `deploy/zenoh/gen-certs.sh out args…` (a lab CA and every certificate into `out`).
///
/// # Panics
/// If bash or openssl is missing, or the script fails (its error is in the message).
pub fn gen_certs(out: &std::path::Path, args: &[&str]) {
    let made = Command::new("bash")
        .arg(netem::repo().join("deploy/zenoh/gen-certs.sh"))
        .arg(out)
        .args(args)
        .output()
        .expect("bash and openssl");
    assert!(
        made.status.success(),
        "gen-certs.sh: {}",
        String::from_utf8_lossy(&made.stderr)
    );
}

/// `deploy/zenoh/router.json5` as the site router `name` (its certificate in `certs`, from
/// `deploy/zenoh/gen-certs.sh`), listening on `listen` (`tls/127.0.0.1:7447`) and connecting
/// to the routers at `connect`, inside network namespace `netns` if given; returns once it
/// says it is up.
///
/// # Panics
/// If it cannot start or says nothing.
#[must_use]
pub fn site_router(
    certs: &std::path::Path,
    name: &str,
    listen: &str,
    connect: &[String],
    netns: Option<&str>,
) -> Running {
    let path = |f: &str| format!("{:?}", certs.join(f).display().to_string());
    let (pem, key) = (path(&format!("{name}.pem")), path(&format!("{name}.key")));
    let bin = workspace_binary("router", "telehaptic-router");
    let mut command = match netns {
        Some(ns) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns]).arg(bin);
            c
        }
        None => Command::new(bin),
    };
    let tls = |key: &str, value: &str| format!("transport/link/tls/{key}:{value}");
    command
        .arg("--config")
        .arg(netem::repo().join("deploy/zenoh/router.json5"))
        .args(["--cfg", &format!("listen/endpoints:[{listen:?}]")])
        .args(["--cfg", &format!("connect/endpoints:{connect:?}")])
        .args(["--cfg", &tls("root_ca_certificate", &path("ca.pem"))])
        .args(["--cfg", &tls("listen_certificate", &pem)])
        .args(["--cfg", &tls("listen_private_key", &key)])
        .args(["--cfg", &tls("connect_certificate", &pem)])
        .args(["--cfg", &tls("connect_private_key", &key)])
        .stdout(std::process::Stdio::piped());
    let mut running = Running::spawn(&mut command);
    let up: serde_json::Value =
        serde_json::from_str(&running.first_stdout_line()).expect("the router's JSON line");
    assert!(up["zid"].is_string(), "{up}");
    running
}
