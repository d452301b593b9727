//! Helpers for the cross-process tests in `tests/tests/`.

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

/// The path of a workspace binary, built first (once per test process) with the profile the
/// tests run under, so a cross-process test never runs a stale binary.
///
/// # Panics
/// If cargo cannot build it.
#[must_use]
pub fn workspace_binary(package: &str, bin: &str) -> std::path::PathBuf {
    use std::sync::Mutex;
    static BUILD: Mutex<()> = Mutex::new(());
    let _one_at_a_time = BUILD
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_owned();
    let release = !cfg!(debug_assertions);
    let mut cargo = std::process::Command::new(std::env::var("CARGO").unwrap_or("cargo".into()));
    cargo
        .current_dir(&root)
        .args(["build", "--quiet", "-p", package, "--bin", bin]);
    if release {
        cargo.arg("--release");
    }
    let status = cargo.status().expect("running cargo");
    assert!(
        status.success(),
        "cargo build -p {package} --bin {bin} failed"
    );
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
    station_config_at(
        dir,
        name,
        &format!("tcp/127.0.0.1:{listen}"),
        connect.map(|p| format!("tcp/127.0.0.1:{p}")).as_deref(),
    )
}

/// The same with any Zenoh endpoints (`tcp/10.77.2.2:7447`).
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
    let connect = connect
        .map(|e| format!("connect = [{e:?}]\n"))
        .unwrap_or_default();
    let path = dir.join(format!("{name}.toml"));
    let recordings = dir.join(format!("{name}-recordings"));
    std::fs::write(
        &path,
        format!(
            "[zenoh]\nlisten = [{listen:?}]\n{connect}\n[recording]\ndir = {:?}\n",
            recordings.display().to_string()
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
        let master_bin = workspace_binary("master-station", "master-station");
        let slave_bin = workspace_binary("slave-station", "slave-station");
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
        (master_ns, slave_ns): (&str, &str),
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
        pair.netns = Some((master_ns.to_owned(), slave_ns.to_owned()));
        pair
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
#[must_use]
pub fn netns_unavailable() -> Option<String> {
    if !nix::unistd::Uid::effective().is_root() {
        return Some("needs root (network namespaces); CI runs as root".into());
    }
    let probe = format!("th-probe-{}", std::process::id());
    let ok = Command::new("ip")
        .args(["netns", "add", &probe])
        .status()
        .is_ok_and(|s| s.success());
    let _ = Command::new("ip").args(["netns", "del", &probe]).status();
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
