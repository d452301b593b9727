//! `telehaptic-router`: a site's Zenoh router (`--help` for the options).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "A Zenoh router for a Telehaptic site (router-mode session; TLS and access control from its JSON5 configuration)."
)]
struct Args {
    /// Zenoh JSON5 configuration (`deploy/zenoh/router.json5`); Zenoh's defaults if none, which
    /// run only with `--insecure-loopback` and loopback `--cfg listen/endpoints`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override one setting, `KEY:VALUE` with a JSON5 value (repeatable), as `zenohd --cfg`:
    /// `--cfg 'listen/endpoints:["tls/0.0.0.0:7447"]'`.
    #[arg(long = "cfg")]
    overrides: Vec<String>,
    /// Check the configuration and exit without opening the session.
    #[arg(long)]
    check: bool,
    /// Allow plaintext listeners and no access control, on loopback listen endpoints only
    /// (tests and a one-host lab). Without it the router refuses to start unless every
    /// listener is TLS with mutual authentication and access control is enabled.
    #[arg(long)]
    insecure_loopback: bool,
}

#[allow(unsafe_code)]
fn main() -> Result<()> {
    // One thread for all of Zenoh's I/O, as in the stations. Zenoh 1.10's TLS link reads and
    // writes one rustls stream from two tasks through an `UnsafeCell` (eclipse-zenoh/zenoh
    // #2557, open): on several worker threads that is a data race, and here it crashed the
    // router within seconds of a 2 kHz station pair (SIGILL in rustls's `check_error` on the
    // tx thread). On one thread the two tasks never run at once.
    // SAFETY: first statement of `main`, before any other thread exists.
    unsafe { protocol::zenoh_link::use_station_runtime() };
    let args = Args::parse();
    let config = router::router_config(args.config.as_deref(), &args.overrides)
        .context("router configuration refused")?;
    router::require_closed(&config, args.insecure_loopback)
        .context("router configuration refused")?;
    if args.insecure_loopback {
        eprintln!(
            "telehaptic-router: --insecure-loopback: plaintext and no access control allowed on loopback"
        );
    }
    if args.check {
        println!("configuration ok");
        return Ok(());
    }
    let listen = config.get_json("listen/endpoints").unwrap_or_default();
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone()).context("installing signal handlers")?;
    }
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("opening the router session (are the listen endpoints free and the certificates readable?)")?;
    let listen: serde_json::Value = serde_json::from_str(&listen).unwrap_or_default();
    // One line for scripts and tests: the router is up (its listeners are bound), and where.
    println!(
        "{}",
        serde_json::json!({ "zid": session.info().zid().wait().to_string(), "listen": listen })
    );
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
    }
    session
        .close()
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("closing the router session")?;
    Ok(())
}
