//! `web-status`: the status service (see the library docs).
//!
//! ```sh
//! web-status                       # 127.0.0.1:8080, Zenoh peer to the stations' loopback defaults
//! web-status --listen 0.0.0.0:9000 --config deploy/configs/web-status.toml
//! ```

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use web_status::config::WebStatusConfig;
use web_status::http::router;
use web_status::registry::Registry;
use web_status::security::Security;
use web_status::state::AppState;

/// Serves station health, Prometheus metrics and a JSON API, from what the stations publish
/// over Zenoh.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// The service's configuration (TOML: `listen`, `stale_after_s`, `[zenoh]`, `[auth]`,
    /// `[limits]`, `[cors]`); the bearer token may also come from `TELEHAPTIC_WEB_TOKEN`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Overrides the configuration's listen address.
    #[arg(long)]
    listen: Option<SocketAddr>,
    /// Logs as JSON lines; `RUST_LOG` filters.
    #[arg(long)]
    log_json: bool,
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .expect("a SIGTERM handler");
    tokio::select! {
        _ = ctrl_c => {}
        _ = term.recv() => {}
    }
}

#[allow(unsafe_code)]
fn main() -> Result<()> {
    // One thread for all of Zenoh's I/O, as in the stations and the router: Zenoh 1.10's TLS
    // link is a data race on several threads (eclipse-zenoh/zenoh#2557), and web-status joins
    // a two-site deployment over TLS. HTTP keeps tokio's multi-threaded runtime.
    // SAFETY: first statement of `main`, before any other thread exists.
    unsafe { protocol::zenoh_link::use_station_runtime() };
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?
        .block_on(serve())
}

async fn serve() -> Result<()> {
    let args = Args::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    if args.log_json {
        logs.json().init();
    } else {
        logs.init();
    }
    let mut config = match &args.config {
        Some(path) => WebStatusConfig::from_file(path).context("web-status configuration")?,
        None => WebStatusConfig::default(),
    };
    if let Some(listen) = args.listen {
        config.listen = listen;
    }
    let token = config
        .auth
        .token(std::env::var(web_status::config::TOKEN_ENV).ok())
        .context("web-status bearer token")?;
    if token.is_none() {
        tracing::warn!(
            "no bearer token configured (auth.token_file or {}): control and downloads are refused",
            web_status::config::TOKEN_ENV
        );
    }
    let security = Security::new(
        token,
        config.auth.protect_status,
        config.limits.status_per_s,
        config.limits.heavy_per_s,
    )
    .with_recordings(
        config.limits.recordings_per_s,
        config.limits.recordings_total_per_s,
        config.auth.open_recordings,
    );
    let key_path = config
        .operator
        .key_file
        .clone()
        .unwrap_or_else(protocol::operator::default_key_path);
    let operator = protocol::operator::OperatorKey::read_or_create(&key_path)
        .context("web-status operator key ([operator] key_file)")?;
    let state = AppState::new(
        Registry::new(Duration::from_secs_f64(config.stale_after_s)),
        security,
    )
    .with_operator(operator, config.operator.origin.clone())
    .with_limits(
        Duration::from_secs_f64(config.limits.query_timeout_s),
        config.limits.export_bytes,
        config.limits.export_decoded_bytes,
    )
    .with_loopback_hosts_only(config.listen.ip().is_loopback());
    let discovery = web_status::discovery::start(&config.zenoh, &state)
        .await
        .context("joining Zenoh")?;
    let listener = tokio::net::TcpListener::bind(config.listen)
        .await
        .with_context(|| format!("listening on {}", config.listen))?;
    tracing::info!(
        address = %listener.local_addr()?,
        zenoh = ?config.zenoh.connect,
        token = state.security.has_token(),
        "web-status serving"
    );
    let app = router(
        state.clone(),
        config.limits.body_bytes,
        &config.cors.allowed_origins,
    )
    .layer(tower_http::timeout::RequestBodyTimeoutLayer::new(
        Duration::from_secs_f64(config.limits.request_timeout_s),
    ));
    let limits = web_status::listener::ConnectionLimits {
        max_connections: web_status::listener::fit_open_files(config.limits.max_connections),
        header_timeout: Duration::from_secs_f64(config.limits.header_timeout_s),
    };
    web_status::listener::serve(listener, app, limits, shutdown_signal())
        .await
        .context("serving HTTP")?;
    drop(discovery);
    Ok(())
}
