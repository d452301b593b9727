//! Serving the router over HTTP/1 with the bounds `axum::serve` does not set: a cap on open
//! connections (new ones beyond it are closed at once, before a byte is read) and a header
//! read timeout (a connection that sends no complete request head within it, including an
//! idle keep-alive connection, is closed). The open-file limit is raised to fit the cap.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::ConnectInfo;
use hyper_util::rt::{TokioIo, TokioTimer};
use tower::ServiceExt;

/// The connection bounds.
#[derive(Debug, Clone, Copy)]
pub struct ConnectionLimits {
    /// Connections open at once.
    pub max_connections: usize,
    /// How long a request's head may take to arrive (and a connection may idle).
    pub header_timeout: Duration,
}

/// File descriptors kept for everything but HTTP connections (Zenoh's sockets, logs).
const OTHER_FILES: u64 = 256;

/// Raises the soft open-file limit so that `limits.max_connections` connections fit; returns
/// the cap that fits (lower than asked when the hard limit does not allow it).
#[must_use]
pub fn fit_open_files(max_connections: usize) -> usize {
    use nix::sys::resource::{Resource, getrlimit, setrlimit};
    let want = max_connections as u64 + OTHER_FILES;
    let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE) else {
        return max_connections;
    };
    if soft < want {
        let raised = want.min(hard);
        if let Err(e) = setrlimit(Resource::RLIMIT_NOFILE, raised, hard) {
            tracing::warn!(error = %e, "could not raise the open-file limit");
        }
    }
    let (soft, _) = getrlimit(Resource::RLIMIT_NOFILE).unwrap_or((soft, hard));
    let fits = soft.saturating_sub(OTHER_FILES).max(1) as usize;
    if fits < max_connections {
        tracing::warn!(
            asked = max_connections,
            fits,
            "limits.max_connections lowered to fit the open-file limit"
        );
    }
    fits.min(max_connections)
}

/// Serves `app` on `listener` until `shutdown` completes; each request carries its client's
/// address as [`ConnectInfo`].
///
/// # Errors
/// None in practice: accept errors (a full file table) are logged and retried.
pub async fn serve(
    listener: tokio::net::TcpListener,
    app: Router,
    limits: ConnectionLimits,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<()> {
    let open = Arc::new(tokio::sync::Semaphore::new(limits.max_connections));
    let mut shutdown = std::pin::pin!(shutdown);
    let (mut refused, mut said_at) = (0_u64, None::<Instant>);
    loop {
        let (stream, client) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    tracing::warn!(error = %e, "accepting a connection failed");
                    tokio::time::sleep(Duration::from_millis(10)).await;
                    continue;
                }
            },
            () = &mut shutdown => return Ok(()),
        };
        let Ok(slot) = open.clone().try_acquire_owned() else {
            refused += 1;
            if said_at.is_none_or(|t| t.elapsed() > Duration::from_secs(10)) {
                tracing::warn!(
                    refused,
                    max = limits.max_connections,
                    "connection cap reached: closing new connections"
                );
                said_at = Some(Instant::now());
            }
            drop(stream);
            continue;
        };
        let _ = stream.set_nodelay(true);
        let app = app.clone();
        tokio::spawn(async move {
            let _slot = slot;
            let service = hyper::service::service_fn(
                move |mut req: hyper::Request<hyper::body::Incoming>| {
                    req.extensions_mut()
                        .insert(ConnectInfo::<SocketAddr>(client));
                    app.clone().oneshot(req.map(axum::body::Body::new))
                },
            );
            let connection = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(limits.header_timeout)
                .serve_connection(TokioIo::new(stream), service);
            if let Err(e) = connection.await {
                tracing::debug!(%client, error = %e, "connection ended");
            }
        });
    }
}
