//! Helpers for the cross-process tests in `tests/tests/`.

use std::net::TcpListener;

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
