//! The three namespaces of `deploy/netem/` with `telehaptic-relay` between master and slave,
//! exactly as a researcher brings them up (`up.sh`, `down.sh`), for the tests that need a real
//! network path between processes.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::workspace_binary;

/// The workspace root.
#[must_use]
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_owned()
}

/// `deploy/netem/up.sh` on creation, `down.sh` when dropped (also after a panic).
///
/// The addresses are `lib.sh`'s: master 10.77.1.2, slave 10.77.2.2, and the relay on
/// 10.77.1.1 forwarding each of `ports` to the slave's side.
#[derive(Debug)]
pub struct Netem {
    prefix: String,
    state: PathBuf,
    relay: PathBuf,
}

impl Netem {
    /// Brings the namespaces up with `TH_PREFIX=prefix`, the relay applying `profile` on
    /// `ports` (`7447,7450`), `relay_opts` passed to `up.sh`.
    ///
    /// # Panics
    /// If `up.sh` fails (its error is in the message).
    #[must_use]
    pub fn up(prefix: &str, profile: &Path, ports: &str, relay_opts: &[&str]) -> Self {
        let relay = workspace_binary("relay", "telehaptic-relay");
        let net = Self {
            prefix: prefix.to_owned(),
            state: PathBuf::from(format!("/run/telehaptic-netem-{prefix}")),
            relay,
        };
        let out = Command::new("bash")
            .arg(repo().join("deploy/netem/up.sh"))
            .arg("--profile")
            .arg(profile)
            .args(["--ports", ports, "--mode", "relay", "--relay"])
            .arg(&net.relay)
            .args(relay_opts)
            .env("TH_PREFIX", prefix)
            .output()
            .expect("bash");
        assert!(
            out.status.success(),
            "up.sh failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        net
    }

    /// The namespace `which` (`master`, `wan`, `slave`).
    #[must_use]
    pub fn ns(&self, which: &str) -> String {
        format!("{}-{which}", self.prefix)
    }

    /// One command to the relay's control socket (`set delay=150ms`, `load FILE`, `stats`);
    /// its answer.
    ///
    /// # Panics
    /// If the relay refuses it.
    #[must_use]
    pub fn ctl(&self, args: &[&str]) -> String {
        let out = Command::new(&self.relay)
            .arg("ctl")
            .arg("--socket")
            .arg(self.state.join("relay.sock"))
            .args(args)
            .output()
            .expect("telehaptic-relay ctl");
        let answer = String::from_utf8_lossy(&out.stdout).trim().to_owned();
        assert!(
            out.status.success() && !answer.starts_with("error"),
            "ctl {args:?}: {answer}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        answer
    }
}

impl Drop for Netem {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(repo().join("deploy/netem/down.sh"))
            .env("TH_PREFIX", &self.prefix)
            .status();
    }
}

/// Runs `f` on a thread of its own that has entered the network namespace `ns`
/// (`/run/netns/<ns>`, made by `ip netns add`), so that its sockets are inside it.
///
/// # Panics
/// If the namespace cannot be entered, or `f` panics.
pub fn in_netns<T: Send + 'static>(
    ns: &str,
    f: impl FnOnce() -> T + Send + 'static,
) -> std::thread::JoinHandle<T> {
    let path = PathBuf::from("/run/netns").join(ns);
    std::thread::spawn(move || {
        let file = std::fs::File::open(&path)
            .unwrap_or_else(|e| panic!("opening {}: {e}", path.display()));
        // The network namespace is per thread: only this one moves.
        nix::sched::setns(&file, nix::sched::CloneFlags::CLONE_NEWNET)
            .unwrap_or_else(|e| panic!("entering {}: {e}", path.display()));
        f()
    })
}

/// `GET path` from an HTTP/1.0 server at `addr`: the status code and the body.
///
/// # Errors
/// The connection failed or the answer is not HTTP.
pub fn http_get(addr: std::net::SocketAddr, path: &str) -> std::io::Result<(u16, String)> {
    use std::io::{Read, Write};
    let mut stream =
        std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_secs(2))?;
    stream.set_read_timeout(Some(std::time::Duration::from_secs(5)))?;
    write!(stream, "GET {path} HTTP/1.0\r\nHost: {addr}\r\n\r\n")?;
    let mut text = String::new();
    stream.read_to_string(&mut text)?;
    let bad = || std::io::Error::new(std::io::ErrorKind::InvalidData, "not an HTTP answer");
    let (head, body) = text.split_once("\r\n\r\n").ok_or_else(bad)?;
    let code = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .ok_or_else(bad)?;
    Ok((code, body.to_owned()))
}
